"""The demo stimulus: a spinning object rendered as a light-field sequence by the
mixed-reality renderer; each content frame is the still render at its time, the object
turns between frames, the folder round-trips, and the sequence renderer draws it."""

from __future__ import annotations

import numpy as np
import pytest

from renderer_sim import RendererInputError
from renderer_sim.seq_render import SequenceRenderer
from renderer_sim.sequence import LightFieldSequence
from renderer_sim.simulator import RenderConfig
from renderer_sim.timeline import PoseTimeline

pytest.importorskip("moderngl")


def test_spinning_sequence(gl, tmp_path):
    from renderer_sim.mixed_reality.animation import Animator
    from renderer_sim.mixed_reality.hpo import get_display
    from renderer_sim.mixed_reality.raster import Renderer
    from renderer_sim.sequence_demo import (
        lightfield_geometry,
        render_sequence,
        spinning_scene,
        spinning_sequence,
    )

    seq = spinning_sequence(3, 4, n_views=4, width=40, height=30, spin_deg_s=120.0, ctx=gl,
                            out=tmp_path / "spin")
    assert seq.data.shape == (3, 4, 30, 40, 3) and str(seq.clock.fps) == "4"
    # the object turns (30 degrees a frame): the frames differ, in the middle of the view
    assert np.abs(seq.data[1].astype(int) - seq.data[0]).max() > 40
    d = get_display("small")
    g = lightfield_geometry(d, 4, 40, 30)
    assert seq.geometry == g
    # frame 2 is the still render of the spun scene at t = 0.5 s
    scene = spinning_scene(120.0)
    with Renderer(scene, d, ctx=gl) as r:
        Animator(r).apply(0.5)
        still = r.render_views([float(g.camera_x_m(k)) for k in range(4)],
                               capture_z_m=d.observer_d_m, width=40, height=30,
                               pixel_pitch_m=g.pixel_pitch_m, capture_y_m=d.observer_h_m,
                               t_s=0.5)
        with pytest.raises(RendererInputError, match="n_frames"):
            render_sequence(r, 0, 4, 4, 40, 30)
    np.testing.assert_array_equal(seq.data[2], still)
    back = LightFieldSequence.from_folder(tmp_path / "spin")
    np.testing.assert_array_equal(back.data, seq.data)
    assert back.clock == seq.clock
    # the sequence renderer draws it, content frame by content frame
    e = np.array([[float(g.camera_x_m(1)), d.observer_h_m, d.observer_d_m]])
    tl = PoseTimeline(np.array([0]), e, e)
    jr = SequenceRenderer(back, RenderConfig(), content_policy="frame")
    res = jr.render_frame(tl, 40)  # 0.667 s: content frame 2 at 4 fps
    assert (res.log.content_frame == 2).all()
    assert res.image is not None and res.image.shape[2] == 3
