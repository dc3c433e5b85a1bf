"""A 2-axis light field from the mixed-reality renderer: pinhole views on a camera grid.

:func:`render_views_2axis` renders the views of a
:class:`~renderer_sim.lightfield2.LightFieldGeometry2` with
:meth:`Renderer.render_views <renderer_sim.mixed_reality.raster.Renderer.render_views>`, one
camera row at a time (``capture_y_m`` of the row, the row's camera x): a
:class:`~renderer_sim.lightfield2.LightField2` of (rows, cols, H, W, 3) uint8, row 0 the top
camera row, each view's focal plane the screen, as the 2-axis JIT renderer reads it.
"""

from __future__ import annotations

import numpy as np

from renderer_sim._errors import RendererInputError
from renderer_sim.lightfield2 import LightField2, LightFieldGeometry2
from renderer_sim.mixed_reality.limits import DEFAULT_MAX_BYTES
from renderer_sim.mixed_reality.raster import Renderer

__all__ = ["render_views_2axis"]


def render_views_2axis(renderer: Renderer, geometry: LightFieldGeometry2, *, t_s: float = 0.0,
                       max_bytes: float | None = DEFAULT_MAX_BYTES, name: str = ""
                       ) -> LightField2:
    """The views of every camera of ``geometry`` (checked first for the whole grid: the GL's
    largest framebuffer and ``max_bytes`` of memory)."""
    g = geometry
    if g.screen_x_m != 0.0 or g.screen_y_m != 0.0:
        raise RendererInputError(f"the views are centred on the screen: geometry.screen_x_m and "
                                 f"screen_y_m must be 0, got ({g.screen_x_m:g}, "
                                 f"{g.screen_y_m:g}); move the cameras instead")
    renderer.check_views(g.n_rows * g.n_cols, g.width_px, g.height_px, max_bytes=max_bytes)
    xs = [float(g.camera_x_m(c)) for c in range(g.n_cols)]
    data = np.empty((g.n_rows, g.n_cols, g.height_px, g.width_px, 3), dtype=np.uint8)
    for r in range(g.n_rows):
        data[r] = renderer.render_views(xs, capture_z_m=g.capture_z_m, width=g.width_px,
                                        height=g.height_px, pixel_pitch_m=g.pixel_pitch_m,
                                        capture_y_m=float(g.camera_y_m(r)), t_s=t_s,
                                        max_bytes=None)
    return LightField2(data, g, name=name)
