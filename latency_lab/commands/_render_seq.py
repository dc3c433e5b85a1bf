"""``latency-lab render SCENE --frames N --fps F --lightfield K``: a light-field sequence.

Each animation frame's folder ``frame_NNNN/`` also gets that frame's 1-axis light field
(``lightfield.npy`` + ``lightfield.json``: ``K`` views of ``--lightfield-size`` at the frame's
time, the scene's ``[animation]`` applied, with ``render --lightfield``'s geometry,
:func:`renderer_sim.sequence_demo.lightfield_geometry`), and the top-level ``manifest.json``
the fields :meth:`renderer_sim.sequence.LightFieldSequence.from_folder` reads: ``format``
``latency-lab.lightfield-sequence``, ``version``, ``frames`` (the count) and ``fps`` exact as
``"num/den"``. Content frame ``i`` of the sequence is the scene at ``--time + i / F``.
"""

from __future__ import annotations

import argparse
from pathlib import Path
from typing import Any

from latency_lab.stimulus_seq import SEQUENCE_FORMAT
from renderer_sim.mixed_reality.hpo import HPODisplay
from renderer_sim.mixed_reality.outputs import save_lightfield
from renderer_sim.sequence import ContentClock
from renderer_sim.sequence_demo import lightfield_geometry

__all__ = ["SequenceOut"]


class SequenceOut:
    """Writes a render's light-field sequence, frame by frame (module notes)."""

    def __init__(self, args: argparse.Namespace, display: HPODisplay, fps: float,
                 max_bytes: float):
        from latency_lab.commands.render import _size

        self.n_views = int(args.lightfield)
        self.width, self.height = _size(args.lightfield_size, "--lightfield-size")
        self.display = display
        self.max_bytes = max_bytes
        self.geometry = lightfield_geometry(display, self.n_views, self.width, self.height)
        self.xs = [float(self.geometry.camera_x_m(k)) for k in range(self.n_views)]
        f = ContentClock.from_fps(fps).fps
        self.fps = f"{f.numerator}/{f.denominator}"

    def check(self, renderer: Any) -> None:
        """The views' framebuffer, within the GL's limits, before any frame renders."""
        from latency_lab.commands.render import _limit_hint

        with _limit_hint():
            renderer.check_views(self.n_views, self.width, self.height, max_bytes=None)

    def write(self, renderer: Any, where: Path, t_s: float) -> None:
        """The views at ``t_s`` (the animation applied) into ``where``."""
        d = self.display
        data = renderer.render_views(self.xs, capture_z_m=d.observer_d_m, width=self.width,
                                     height=self.height,
                                     pixel_pitch_m=self.geometry.pixel_pitch_m,
                                     capture_y_m=d.observer_h_m, t_s=t_s,
                                     max_bytes=self.max_bytes)
        save_lightfield(where, data, self.geometry)

    def manifest(self, frames_meta: list[dict[str, Any]]) -> dict[str, Any]:
        """What the top-level manifest changes and adds for the sequence."""
        return {"format": SEQUENCE_FORMAT, "version": 1, "frames": len(frames_meta),
                "fps": self.fps, "frame_times": frames_meta,
                "lightfield": {"n_views": self.n_views, "width_px": self.width,
                               "height_px": self.height}}
