"""renderer_sim.mixed_reality: light-field rendering for HPO projector-array displays.

The display model and its observer-to-screen ray lookup table (:mod:`.hpo`) land first; the
moderngl renderer (per-vertex HPO transform, lighting, shadows, camera reflections) builds on
them.
"""

from renderer_sim.mixed_reality.hpo import PRESETS, HPODisplay, get_display

__all__ = ["PRESETS", "HPODisplay", "get_display"]
