"""renderer_sim.mixed_reality: light-field rendering for HPO projector-array displays.

The display model and its observer-to-screen ray lookup table (:mod:`.hpo`), and ray casting
along those exact rays (:mod:`.raytrace`: a numpy reference, and the same on moderngl through
headless EGL with the LUT as float32 textures), and the per-vertex HPO projection with the
error of rasterising it linearly (:mod:`.projection`). The rasterising renderer
(tessellation, shadows, camera reflections) builds on them.
"""

from renderer_sim.mixed_reality.hpo import PRESETS, HPODisplay, get_display

__all__ = ["PRESETS", "HPODisplay", "get_display"]
