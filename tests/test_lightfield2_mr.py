"""The mixed-reality renderer's views on a 2-axis camera grid: each view matches the
independent ray tracer from its camera (above, below and beside the centre), and the 2-axis
JIT renderer shows view (r, c) exactly to an eye at camera (r, c)."""

from __future__ import annotations

import numpy as np
import pytest

from renderer_sim.geometry import FixedPoint
from renderer_sim.lightfield2 import LightFieldGeometry2
from renderer_sim.simulator import RenderConfig
from renderer_sim.simulator2 import JITRenderer2
from renderer_sim.timeline import PoseTimeline

pytest.importorskip("moderngl")


def test_grid_views_match_the_reference_and_the_jit_renderer_shows_them(gl):
    from renderer_sim.mixed_reality.colour import psnr
    from renderer_sim.mixed_reality.hpo import get_display
    from renderer_sim.mixed_reality.raster import Renderer
    from renderer_sim.mixed_reality.reference import ReferenceTracer
    from renderer_sim.mixed_reality.scene import load_scene
    from renderer_sim.mixed_reality.views2 import render_views_2axis

    scene = load_scene("still-life")
    d = get_display("small")
    g = LightFieldGeometry2(n_rows=2, n_cols=3, width_px=64, height_px=48,
                            pixel_pitch_m=0.2 / 64, capture_z_m=1.0, camera_spacing_m=0.1,
                            row_spacing_m=0.16)
    with Renderer(scene, d, ctx=gl) as r:
        lf = render_views_2axis(r, g)
        with pytest.raises(ValueError, match=r"screen_x_m and screen_y_m must be 0"):
            render_views_2axis(r, LightFieldGeometry2(n_rows=1, n_cols=2, screen_y_m=0.1))
    assert lf.data.shape == (2, 3, 48, 64, 3)
    ref = ReferenceTracer(scene, d)
    sx, sy = np.meshgrid(g.pixel_x_m(np.arange(64)), g.pixel_y_m(np.arange(48)))
    s = np.stack([sx, sy, np.zeros_like(sx)], axis=-1).reshape(-1, 3)
    def traced(x, y):
        c = np.array([x, y, g.capture_z_m])
        dirs = s - c
        dirs /= np.linalg.norm(dirs, axis=1, keepdims=True)
        return ref.encode(ref.shade(np.broadcast_to(c, s.shape), dirs)).reshape(48, 64, 3)

    for row in range(2):
        for col in range(3):
            x, y = float(g.camera_x_m(col)), float(g.camera_y_m(row))
            # measured: 34 dB from the cameras above the centre, 50 dB from those below
            assert psnr(lf.data[row, col], traced(x, y)) > 30.0, (row, col)
            assert psnr(lf.data[row, col], traced(x, -y)) < 20.0  # rows not upside down
    # the rows differ: vertical parallax is in the views
    assert psnr(lf.data[0, 1], lf.data[1, 1]) < 30.0
    # an eye at camera (1, 2) sees view (1, 2), exactly
    e = np.array([[g.camera_x_m(2), g.camera_y_m(1), g.capture_z_m]])
    tl = PoseTimeline(np.array([0], dtype=np.int64), e, e)
    jr = JITRenderer2(lf, RenderConfig(policy="pixel", fixed=FixedPoint()))
    img = jr.render_frame(tl, 0).image
    np.testing.assert_array_equal(img[jr.lines[:, None], np.arange(64) + jr.x_off],
                                  lf.data[1, 2][jr.rows])
