"""The 2-axis GL kernel: bit-exact with the numpy reference under hypothesis (the grid's edges,
clamping, nearest), a JITRenderer2 frame with kernel='gl' equals numpy's, and what the 32-bit
shader cannot draw is refused in one line."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings

pytest.importorskip("moderngl")

from renderer_sim import kernels2
from renderer_sim.gl_kernel2 import GLKernel2
from renderer_sim.lightfield2 import synthetic_lightfield2
from renderer_sim.simulator import RenderConfig
from renderer_sim.simulator2 import JITRenderer2
from tests.hyp import examples
from tests.test_lightfield2_kernels import cases
from tests.test_lightfield2_render import sway


@settings(max_examples=examples(40), deadline=None)
@given(c=cases())
def test_gl_equals_numpy_bit_for_bit(gl_ctx, c):
    lf, shape, lines, rows, s0, ds, t0, dt, chan, x_off, xa, xb, frac, wb, nearest = c
    wb = min(wb, 11)
    dt = np.zeros_like(dt)
    want = np.full(shape, 7, dtype=np.uint8)
    cw = kernels2.render_lines_fixed2(lf, want, lines, rows, s0, ds, t0, dt, chan, x_off, xa,
                                      xb, frac, wb, nearest, kernel="numpy")
    got = np.full(shape, 7, dtype=np.uint8)
    k = GLKernel2(lf, gl_ctx)
    try:
        cg = k.draw_lines(got, lines, rows, s0, ds, t0, dt, chan, x_off, xa, xb, frac, wb,
                          nearest)
    finally:
        k.release()
    np.testing.assert_array_equal(got, want)
    np.testing.assert_array_equal(cg, cw)
    assert gl_ctx.error == "GL_NO_ERROR"


@pytest.mark.parametrize("kw", [{}, {"stereo": "line"}, {"blend": "nearest"},
                                {"policy": "lines:5"}])
def test_a_gl_frame_equals_the_numpy_frame(gl, kw):
    lf = synthetic_lightfield2("planes", n_rows=5, n_cols=7, height=60, width=80)
    tl = sway(ay=0.2)
    a = JITRenderer2(lf, RenderConfig(kernel="gl", **kw), gl_ctx=gl)
    b = JITRenderer2(lf, RenderConfig(kernel="numpy", **kw))
    for f in range(3):
        ra, rb = a.render_frame(tl, f), b.render_frame(tl, f)
        np.testing.assert_array_equal(ra.image, rb.image)
        np.testing.assert_array_equal(ra.log.clamped, rb.log.clamped)
    assert a._gl and all(type(k).__name__ == "GLKernel2" for k in a._gl)  # drawn on the GPU


def test_what_the_shader_cannot_draw_is_refused(gl):
    lf = np.zeros((2, 3, 4, 5), np.uint8)
    k = GLKernel2(lf, gl)
    out = np.zeros((4, 5, 1), np.uint8)
    z = np.array([0])
    try:
        with pytest.raises(ValueError, match=r"^weight_bits=12: .*<= 11.*numba"):
            k.draw_lines(out, z, z, z, z, z, z, z, 0, 0, 5, 16, 12)
        with pytest.raises(ValueError, match=r"^dt: .*constant t"):
            k.draw_lines(out, z, z, z, z, z, z + 1, z, 0, 0, 5, 16, 8)
    finally:
        k.release()
    with pytest.raises(ValueError, match=r"\(rows, cols >= 2, H, W\).*\(3, 4, 5\)"):
        GLKernel2(np.zeros((3, 4, 5), np.uint8), gl)


def test_replay_kernel_gl_writes_the_frames_numba_writes(tmp_path, gl_ctx):
    from latency_lab.cli import main
    from renderer_sim.display import read_png
    from tests.test_lightfield2_cli import STUDY, SYNTH

    lf = synthetic_lightfield2("planes", n_rows=6, n_cols=16, height=160, width=192)
    from renderer_sim.lightfield2 import LightField2, LightFieldGeometry2

    g = LightFieldGeometry2(n_rows=6, n_cols=16, width_px=192, height_px=160,
                            pixel_pitch_m=0.3 / 192, camera_spacing_m=0.01)
    LightField2(lf.data, g).save_npy(tmp_path / "lf2.npy")
    (tmp_path / "study.toml").write_text(STUDY)
    trace = tmp_path / "t.csv"
    assert main(["tracker", "record", "--source", SYNTH, "--duration", "1", "--out",
                 str(trace)]) == 0
    frames = {}
    for k in ("gl", "numba"):
        assert main(["replay", str(trace), "--latency-ms", "10", "--config",
                     str(tmp_path / "study.toml"), "--lightfield", str(tmp_path / "lf2.npy"),
                     "--out", str(tmp_path / k), "--kernel", k, "--save-frames",
                     "--duration", "0.3"]) == 0
        frames[k] = sorted((tmp_path / k / "frames").glob("*.png"))
    assert len(frames["gl"]) == len(frames["numba"]) > 5
    for a, b in zip(frames["gl"], frames["numba"], strict=True):
        np.testing.assert_array_equal(read_png(a), read_png(b))
