"""The GLSL pixel kernel (renderer_sim.gl_kernel) on llvmpipe through EGL: bit for bit the
numpy reference, in the kernel, in whole JITRenderer frames and in replay --save-frames."""

from __future__ import annotations

import subprocess
import sys

import numpy as np
import pytest
from hyp import examples
from hypothesis import given, settings
from hypothesis import strategies as st

from renderer_sim import JITRenderer, PoseTimeline, RenderConfig, kernels
from renderer_sim._errors import MissingDependencyError, RendererInputError
from renderer_sim.gl_kernel import GLKernel


@st.composite
def cases(draw):
    n = draw(st.integers(1, 12))
    h = draw(st.integers(1, 6))
    w = draw(st.integers(1, 40))
    rng = np.random.default_rng(draw(st.integers(0, 2**32 - 1)))
    lf = rng.integers(0, 256, (n, h, w), dtype=np.uint8)
    nch = draw(st.sampled_from([1, 3]))
    hr = draw(st.integers(h, h + 3))
    wr = draw(st.integers(max(1, w - 5), w + 6))  # odd widths, views wider than the raster
    x_off = (wr - w) // 2
    xa, xb = max(0, -x_off), min(w, wr - x_off)
    m = draw(st.integers(1, hr))
    lines = rng.choice(hr, size=m, replace=False).astype(np.int64)
    rows = rng.integers(0, h, m).astype(np.int64)
    # 8..16 as the numba test; 24 is the most the shader allows for 128 views.
    frac = draw(st.sampled_from([8, 12, 16, 24]))
    wb = draw(st.integers(1, min(frac, 10)))
    one = 1 << frac
    s0 = rng.integers(-2 * one, (n + 1) * one, m).astype(np.int64)
    scale = draw(st.sampled_from(["small", "zero", "steep", "far"]))
    if scale == "small":
        ds = rng.integers(-one // 2, one // 2, m).astype(np.int64)
    elif scale == "zero":
        ds = np.zeros(m, np.int64)
    elif scale == "steep":  # at most one unclamped pixel a line
        ds = rng.choice([-1, 1], m) * rng.integers(n * one, 2**40, m)
    else:  # eyes far outside the light field on both sides: every pixel clamped
        s0 = rng.choice([-1, 1], m) * rng.integers(2**40, 2**60, m)
        ds = rng.integers(-one, one, m).astype(np.int64)
    chan = rng.integers(0, nch, m).astype(np.int64)
    nearest = draw(st.booleans())
    return lf, (hr, wr, nch), lines, rows, s0, ds, chan, x_off, xa, xb, frac, wb, nearest


@settings(max_examples=examples(80), deadline=None)
@given(c=cases())
def test_gl_equals_numpy_bit_for_bit(gl_ctx, c):
    lf, shape, lines, rows, s0, ds, chan, x_off, xa, xb, frac, wb, nearest = c
    ref = np.full(shape, 7, dtype=np.uint8)
    want = kernels.render_lines_fixed(lf, ref, lines, rows, s0, ds, chan, x_off, xa, xb,
                                      frac, wb, nearest, kernel="numpy")
    k = GLKernel(lf, gl_ctx)
    try:
        got = np.full(shape, 7, dtype=np.uint8)
        counts = k.draw_lines(got, lines, rows, s0, ds, chan, x_off, xa, xb, frac, wb, nearest)
    finally:
        k.release()
    np.testing.assert_array_equal(got, ref)
    np.testing.assert_array_equal(counts, want)
    assert gl_ctx.error == "GL_NO_ERROR"


def test_the_widest_fraction_allowed_is_exact_and_one_more_is_refused(gl):
    rng = np.random.default_rng(3)
    lf = rng.integers(0, 256, (128, 2, 16), dtype=np.uint8)
    frac = 24  # 127 * 2**24 + 2**23 < 2**31
    top = 127 << frac
    s0 = np.array([top - 5 * (1 << 20), 0, top, -1, top + 1], np.int64)
    ds = np.array([1 << 19, 3, -(1 << 22), 1 << 10, -(1 << 10)], np.int64)
    lines = np.arange(5, dtype=np.int64)
    rows = lines % 2
    chan = np.zeros(5, np.int64)
    k = GLKernel(lf, gl)
    try:
        for nearest in (False, True):
            a = np.zeros((5, 16, 1), np.uint8)
            b = a.copy()
            ca = kernels.render_lines_fixed(lf, a, lines, rows, s0, ds, chan, 0, 0, 16, frac, 8,
                                            nearest, kernel="numpy")
            cb = k.draw_lines(b, lines, rows, s0, ds, chan, 0, 0, 16, frac, 8, nearest)
            np.testing.assert_array_equal(a, b)
            np.testing.assert_array_equal(ca, cb)
        out = np.zeros((5, 16, 1), np.uint8)
        with pytest.raises(RendererInputError, match="frac_bits=25"):
            k.draw_lines(out, lines, rows, s0, ds, chan, 0, 0, 16, 25, 8)
        with pytest.raises(RendererInputError, match="weight_bits"):
            k.draw_lines(out, lines, rows, s0, ds, chan, 0, 0, 16, 16, 24)
        with pytest.raises(RendererInputError, match=r"^s0"):
            k.draw_lines(out, lines, rows, s0 + (1 << 62), ds, chan, 0, 0, 16, 16, 8)
        with pytest.raises(RendererInputError, match=r"^ds"):
            k.draw_lines(out, lines, rows, s0, ds + (1 << 59), chan, 0, 0, 16, 16, 8)
        with pytest.raises(RendererInputError, match="rows"):
            k.draw_lines(out, lines, rows + 2, s0, ds, chan, 0, 0, 16, 16, 8)
    finally:
        k.release()


def test_draw_to_a_framebuffer_writes_each_entrys_channel_at_its_raster_line(gl):
    rng = np.random.default_rng(5)
    lf = rng.integers(0, 256, (9, 4, 21), dtype=np.uint8)
    hr, wr = 6, 25
    lines = np.array([0, 2, 3, 5], np.int64)
    rows = np.array([1, 0, 3, 2], np.int64)
    chan = np.array([0, 1, 0, 2], np.int64)
    one = 1 << 16
    s0 = np.array([-one, 3 * one + 77, 8 * one - 5, 4 * one], np.int64)
    ds = np.array([one // 3, -one // 7, 1234, 0], np.int64)
    ref = np.zeros((hr, wr, 4), np.uint8)
    ref[..., 3] = 255
    want = kernels.render_lines_fixed(lf, ref, lines, rows, s0, ds, chan, 2, 0, 21, 16, 8,
                                      False, kernel="numpy")
    k = GLKernel(lf, gl)
    tex = gl.texture((wr, hr), 4)
    fbo = gl.framebuffer([tex])
    try:
        fbo.clear(0.0, 0.0, 0.0, 1.0)
        counts = k.draw_to(fbo, lines, rows, s0, ds, chan, 2, 0, 21, 16, 8, False)
        img = np.frombuffer(fbo.read(components=4), np.uint8).reshape(hr, wr, 4)[::-1]
        np.testing.assert_array_equal(img, ref)
        np.testing.assert_array_equal(counts, want)
    finally:
        gl.detect_framebuffer(0).use()
        fbo.release()
        tex.release()
        k.release()


def _timeline(x_m: float) -> PoseTimeline:
    t = np.arange(0, 120_000_000, 500_000, dtype=np.int64)
    sway = x_m + 0.04 * np.sin(t / 2e7)
    left = np.column_stack([sway - 0.032, np.zeros(t.size), 0.45 + 0.1 * np.cos(t / 3e7)])
    return PoseTimeline(t, left, left + [0.064, 0.0, 0.0])


@pytest.mark.parametrize("stereo", [None, "line", "field"])
@pytest.mark.parametrize("blend", ["linear", "nearest"])
def test_a_gl_frame_equals_the_numpy_frame(gl, default_lf, stereo, blend):
    for x_m in (0.0, -0.9, 0.9):  # centred, and clamped eyes beyond both ends of the cameras
        tl = _timeline(x_m)
        logs, imgs = [], []
        for kernel in ("numpy", "gl"):
            r = JITRenderer(default_lf, RenderConfig(kernel=kernel, stereo=stereo, blend=blend),
                            gl_ctx=gl)
            res = [r.render_frame(tl, f) for f in range(2)]
            imgs.append([x.image.copy() for x in res if x.image is not None])
            logs.append([x.log.clamped for x in res])
        for a, b in zip(*imgs, strict=True):
            np.testing.assert_array_equal(a, b)
        for a, b in zip(*logs, strict=True):
            np.testing.assert_array_equal(a, b)
        if x_m:
            assert logs[1][0].sum() > 0


def test_gl_needs_moderngl(monkeypatch):
    import importlib.util

    real = importlib.util.find_spec
    monkeypatch.setattr(importlib.util, "find_spec",
                        lambda name, *a: None if name == "moderngl" else real(name, *a))
    with pytest.raises(MissingDependencyError, match=r"moderngl.*pip install"):
        RenderConfig(kernel="gl")
    monkeypatch.setitem(sys.modules, "moderngl", None)
    with pytest.raises(MissingDependencyError, match=r"moderngl.*pip install"):
        GLKernel(np.zeros((2, 1, 1), np.uint8))


def test_replay_kernel_gl_writes_the_frames_numba_writes(tmp_path, gl_ctx):
    from latency_lab.cli import main
    from renderer_sim.display import read_png

    trace = tmp_path / "sway.trace.csv"
    synth = "synthetic://sway?amplitude_m=0.15&freq_hz=0.5&rate_hz=5000&duration_s=0.3"
    assert main(["tracker", "record", "--source", synth, "--duration", "0.3", "--out",
                 str(trace)]) == 0
    from latency_lab.commands.replay import replay

    outs = {k: tmp_path / k for k in ("numba", "gl")}
    replay(trace, 15.0, duration_s=0.2, out_dir=outs["numba"], save_frames=True,
           stereo="line", plots=False, kernel="numba")
    proc = subprocess.run([sys.executable, "-m", "latency_lab", "replay", str(trace),
                           "--latency-ms", "15", "--duration", "0.2", "--save-frames",
                           "--stereo", "line", "--kernel", "gl", "--out", str(outs["gl"])],
                          capture_output=True, text=True, timeout=120)
    assert proc.returncode == 0, proc.stderr
    a = sorted((outs["numba"] / "frames").glob("*.png"))
    b = sorted((outs["gl"] / "frames").glob("*.png"))
    assert len(a) == len(b) >= 5
    for pa, pb in zip(a, b, strict=True):
        np.testing.assert_array_equal(read_png(pa), read_png(pb))


def _random_entries(rng, n, h, w, m, frac=16):
    one = 1 << frac
    rows = rng.integers(0, h, m).astype(np.int64)
    s0 = rng.integers(-2 * one, (n + 1) * one, m).astype(np.int64)
    ds = rng.integers(-one // 2, one // 2, m).astype(np.int64)
    return rows, s0, ds


def test_more_entries_than_one_uniform_block_chunk_draw_exactly(gl):
    # The latch table is bound one uniform-block chunk at a time (4096 entries on llvmpipe):
    # entries on both sides of every chunk boundary, in the compact target and in a raster one.
    rng = np.random.default_rng(11)
    n, h, w = 5, 3, 7
    lf = rng.integers(0, 256, (n, h, w), dtype=np.uint8)
    k = GLKernel(lf, gl)
    chunk = k._chunk
    m = 2 * chunk + 37
    lines = np.arange(m, dtype=np.int64)
    rows, s0, ds = _random_entries(rng, n, h, w, m)
    chan = rng.integers(0, 3, m).astype(np.int64)
    try:
        ref = np.zeros((m, w, 3), np.uint8)
        want = kernels.render_lines_fixed(lf, ref, lines, rows, s0, ds, chan, 0, 0, w, 16, 8,
                                          False, kernel="numpy")
        got = np.zeros_like(ref)
        counts = k.draw_lines(got, lines, rows, s0, ds, chan, 0, 0, w, 16, 8, False)
        np.testing.assert_array_equal(got, ref)
        np.testing.assert_array_equal(counts, want)

        fh = chunk + 300
        sub = np.concatenate([[0], np.arange(chunk - 40, chunk + 40), [fh - 1]]).astype(np.int64)
        ref = np.zeros((fh, w, 4), np.uint8)
        ref[..., 3] = 255
        want = kernels.render_lines_fixed(lf, ref, sub, rows[:sub.size], s0[:sub.size],
                                          ds[:sub.size], chan[:sub.size], 0, 0, w, 16, 8,
                                          False, kernel="numpy")
        tex = gl.texture((w, fh), 4)
        fbo = gl.framebuffer([tex])
        try:
            fbo.clear(0.0, 0.0, 0.0, 1.0)
            counts = k.draw_to(fbo, sub, rows[:sub.size], s0[:sub.size], ds[:sub.size],
                               chan[:sub.size], 0, 0, w, 16, 8, False)
            img = np.frombuffer(fbo.read(components=4), np.uint8).reshape(fh, w, 4)[::-1]
            np.testing.assert_array_equal(img, ref)
            np.testing.assert_array_equal(counts, want)
        finally:
            gl.detect_framebuffer(0).use()
            fbo.release()
            tex.release()
    finally:
        k.release()


def test_one_kernel_draws_exactly_with_each_fixed_point_in_turn(gl):
    # The shader is compiled per (frac_bits, weight_bits, nearest) and kept: switching back
    # and forth on one kernel must use the right one each time.
    rng = np.random.default_rng(12)
    n, h, w = 9, 4, 23
    lf = rng.integers(0, 256, (n, h, w), dtype=np.uint8)
    m = 4
    lines = np.arange(m, dtype=np.int64)
    chan = np.zeros(m, np.int64)
    k = GLKernel(lf, gl)
    try:
        for frac, wb, nearest in [(16, 8, False), (12, 3, False), (16, 8, True), (24, 10, False),
                                  (12, 3, True), (16, 8, False)]:
            rows, s0, ds = _random_entries(rng, n, h, w, m, frac)
            ref = np.zeros((m, w, 1), np.uint8)
            want = kernels.render_lines_fixed(lf, ref, lines, rows, s0, ds, chan, 0, 0, w, frac,
                                              wb, nearest, kernel="numpy")
            got = np.zeros_like(ref)
            counts = k.draw_lines(got, lines, rows, s0, ds, chan, 0, 0, w, frac, wb, nearest)
            np.testing.assert_array_equal(got, ref, err_msg=f"{frac} {wb} {nearest}")
            np.testing.assert_array_equal(counts, want)
    finally:
        k.release()


def test_pack_table_fields():
    from renderer_sim.gl_kernel import latch_table, pack_table

    lines = np.array([0, 1, 2], np.int64)
    rows = np.array([0, 65535, 7], np.int64)
    s0 = np.array([-5, 3 << 16, 200 << 16], np.int64)
    ds = np.array([1 << 10, 0, -(1 << 12)], np.int64)
    chan = np.array([0, 3, 2], np.int64)
    table, _ = latch_table(128, lines, rows, s0, ds, chan, 0, 16384, 16)
    p = pack_table(table).astype(np.int64)
    np.testing.assert_array_equal(p[:, 0] & 0xFFFF, rows)
    np.testing.assert_array_equal((p[:, 0] >> 16) & 1, table[:, 1, 2] != 0)
    np.testing.assert_array_equal((p[:, 0] >> 17) & 1, 1)
    np.testing.assert_array_equal(p[:, 0] >> 18, chan)
    np.testing.assert_array_equal(p[:, 1] & 0xFFFF, table[:, 1, 0])
    np.testing.assert_array_equal(p[:, 1] >> 16, table[:, 1, 1])
    np.testing.assert_array_equal(p[:, 2:], table[:, 0, 1:3])
