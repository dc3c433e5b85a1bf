"""Vector-quantised light fields (renderer_sim.vq): the kernel decodes per fetched sample and
draws bit for bit what the uncompressed kernel draws from the decoded field; the codebook is
lossless where the field has no more distinct blocks than codewords; bad input is refused."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from renderer_sim import kernels2, vq
from tests.hyp import examples
from tests.test_lightfield2_kernels import cases


def _block_of(draw):
    return draw(st.sampled_from(["2x2x2x2", "4x4", "1x2x2x2", (2, 1, 1, 4), (1, 1, 1, 1)]))


@settings(max_examples=examples(80), deadline=None)
@given(c=cases(), data=st.data())
def test_the_vq_kernel_draws_the_decoded_field_bit_for_bit(c, data):
    lf, shape, lines, rows, s0, ds, t0, dt, chan, x_off, xa, xb, frac, wb, nearest = c
    block = _block_of(data.draw)
    n_codes = data.draw(st.sampled_from([2, 5, 64, 300]))
    plane = vq.train_vq(lf, n_codes, block=block, iterations=1, seed=3)
    dec = plane.decode()
    assert dec.shape == lf.shape and dec.dtype == np.uint8
    x = np.arange(xa, xb)
    s = s0[:, None] + ds[:, None] * x[None, :] + (x[None, :] % 3) * 17
    t = t0[:, None] + dt[:, None] * x[None, :] - (x[None, :] % 5) * 29
    for kernel in ("numpy", "numba"):
        want = np.full(shape, 7, np.uint8)
        got = np.full(shape, 7, np.uint8)
        cw = kernels2.render_lines_fixed2(dec, want, lines, rows, s0, ds, t0, dt, chan, x_off,
                                          xa, xb, frac, wb, nearest, kernel="numpy")
        cg = vq.render_lines_fixed2_vq(plane, got, lines, rows, s0, ds, t0, dt, chan, x_off,
                                       xa, xb, frac, wb, nearest, kernel=kernel)
        np.testing.assert_array_equal(got, want)
        np.testing.assert_array_equal(cg, cw)
        want[:] = 7
        got[:] = 7
        cw = kernels2.render_pixels_fixed2(dec, want, lines, rows, s, t, chan, x_off, xa, xb,
                                           frac, wb, nearest, kernel="numpy")
        cg = vq.render_pixels_fixed2_vq(plane, got, lines, rows, s, t, chan, x_off, xa, xb,
                                        frac, wb, nearest, kernel=kernel)
        np.testing.assert_array_equal(got, want)
        np.testing.assert_array_equal(cg, cw)


def test_a_field_of_few_distinct_blocks_is_coded_losslessly():
    rng = np.random.default_rng(1)
    words = rng.integers(0, 256, (6, 16), dtype=np.uint8)
    pick = rng.integers(0, 6, (2, 3, 4, 5))
    # (R, C, H, W) = (4, 6, 8, 10) made of 2x2x2x2 blocks drawn from six words
    blocks = words[pick].reshape(2, 3, 4, 5, 2, 2, 2, 2)
    lf = np.ascontiguousarray(blocks.transpose(0, 4, 1, 5, 2, 6, 3, 7).reshape(4, 6, 8, 10))
    p = vq.train_vq(lf, 16, block="2x2x2x2")
    assert p.n_codes <= 6 and p.index.dtype == np.uint8
    np.testing.assert_array_equal(p.decode(), lf)
    assert p.mse == 0.0


def test_more_codewords_lose_less_and_the_ratio_is_counted():
    y, x = np.mgrid[0:32, 0:32]
    lf = np.empty((4, 8, 32, 32), np.uint8)
    for j in range(4):
        for i in range(8):
            lf[j, i] = (128 + 100 * np.sin((x + 2 * i) / 5.0) * np.cos((y + 3 * j) / 7.0)
                        ).astype(np.uint8)
    errs = []
    for k in (4, 32, 256):
        p = vq.train_vq(lf, k, block="2x2x2x2", seed=0)
        d = p.decode().astype(float) - lf
        errs.append(float(np.mean(d * d)))
        assert p.mse == pytest.approx(errs[-1], rel=1e-6)
        assert p.nbytes == p.index.size + p.codebook.size
        assert p.ratio == pytest.approx(lf.size / p.nbytes)
    assert errs[0] > errs[1] > errs[2]
    big = vq.train_vq(lf, 300, block="4x4", sample=500)
    assert big.index.dtype == np.uint16 and big.index.shape == (4, 8, 8, 8)


def test_training_is_deterministic_for_a_seed():
    lf = np.random.default_rng(5).integers(0, 256, (2, 4, 6, 6), dtype=np.uint8)
    a = vq.train_vq(lf, 8, seed=11)
    b = vq.train_vq(lf, 8, seed=11)
    np.testing.assert_array_equal(a.codebook, b.codebook)
    np.testing.assert_array_equal(a.index, b.index)


@pytest.mark.parametrize(("call", "match"), [
    (lambda: vq.parse_block("3x3"), "powers of two"),
    (lambda: vq.parse_block("axb"), "like '2x2x2x2'"),
    (lambda: vq.parse_block((16, 16, 2, 1)), "at most 256"),
    (lambda: vq.train_vq(np.zeros((2, 2, 2), np.uint8)), r"\(R, C, H, W\) uint8"),
    (lambda: vq.train_vq(np.zeros((2, 2, 2, 2), np.float32)), r"\(R, C, H, W\) uint8"),
    (lambda: vq.train_vq(np.zeros((2, 2, 2, 2), np.uint8), 1), "n_codes"),
    (lambda: vq.VQPlane(np.zeros((2, 16), np.uint8), np.full((1, 1, 1, 1), 5, np.uint8),
                        (2, 2, 2, 2), (2, 2, 2, 2)), "codeword 5 of 2"),
    (lambda: vq.VQPlane(np.zeros((2, 8), np.uint8), np.zeros((1, 1, 1, 1), np.uint8),
                        (2, 2, 2, 2), (2, 2, 2, 2)), "codebook"),
    (lambda: vq.VQPlane(np.zeros((2, 16), np.uint8), np.zeros((1, 1, 1), np.uint8),
                        (2, 2, 2, 2), (2, 2, 2, 2)), "index must be"),
    (lambda: vq.render_lines_fixed2_vq(np.zeros((1, 2, 1, 1), np.uint8),
                                       np.zeros((1, 1, 1), np.uint8), np.array([0]),
                                       np.array([0]), np.array([0]), np.array([0]),
                                       np.array([0]), np.array([0]), np.array([0]), 0, 0, 1,
                                       8, 4), "needs a VQPlane"),
])
def test_bad_input_is_refused_in_one_line(call, match):
    with pytest.raises(ValueError, match=match) as e:
        call()
    assert "\n" not in str(e.value)


# ------------------------------------------------------------------------------- renderer
def _small_field():
    from renderer_sim.lightfield2 import LightFieldGeometry2, synthetic_lightfield2

    g = LightFieldGeometry2(n_rows=6, n_cols=10, width_px=48, height_px=40,
                            pixel_pitch_m=0.3 / 48, camera_spacing_m=0.64 / 10,
                            row_spacing_m=0.32 / 6)
    return synthetic_lightfield2("planes", geometry=g)


@pytest.mark.parametrize(("policy", "stereo"), [("scanline", None), ("frame:1", None),
                                                ("pixel", None), ("scanline", "line")])
def test_the_vq_renderer_draws_the_decoded_fields_frames(policy, stereo):
    """Every policy, mono and stereo: the VQ renderer's frames are bit for bit those of the
    2-axis renderer on the decoded field, and its metrics those of the uncompressed one."""
    from latency_lab.bench.lightfield2 import sway_xy
    from renderer_sim import RenderConfig
    from renderer_sim.lightfield2 import LightField2
    from renderer_sim.simulator2 import JITRenderer2

    lf = _small_field()
    planes = vq.compress_lightfield(lf, 32, block="2x2x2x2")
    dec = LightField2(planes[0].decode(), lf.geometry)
    tl = sway_xy(1.0)
    for kernel in ("numba", "numpy"):
        cfg = RenderConfig(policy=policy, stereo=stereo, kernel=kernel)
        r = vq.VQRenderer2(lf, cfg, planes=planes)
        ref = JITRenderer2(dec, cfg)
        truth = JITRenderer2(lf, cfg)
        for f in (3, 4):
            a, b, c = r.render_frame(tl, f), ref.render_frame(tl, f), truth.render_frame(tl, f)
            np.testing.assert_array_equal(a.image, b.image)
            assert a.summary == c.summary  # the metrics are the field's, not the codebook's
        assert r.vq_nbytes == planes[0].nbytes < lf.data.nbytes


def test_a_lossless_codebook_renders_the_uncompressed_frames():
    from latency_lab.bench.lightfield2 import sway_xy
    from renderer_sim import RenderConfig
    from renderer_sim.lightfield2 import LightField2
    from renderer_sim.simulator2 import JITRenderer2

    g = _small_field().geometry
    lf = LightField2(np.full((6, 10, 40, 48), 90, np.uint8), g)
    lf.data[:, :, ::4] = 200  # rows of a few distinct 2x2x2x2 blocks
    r = vq.VQRenderer2(lf, RenderConfig(), n_codes=8)
    assert r.vq_planes[0].mse == 0.0
    tl = sway_xy(1.0)
    np.testing.assert_array_equal(r.render_frame(tl, 2).image,
                                  JITRenderer2(lf, RenderConfig()).render_frame(tl, 2).image)


def test_the_vq_renderer_refuses_what_it_cannot_draw():
    from renderer_sim import RenderConfig

    lf = _small_field()
    with pytest.raises(ValueError, match="fixed point"):
        vq.VQRenderer2(lf, RenderConfig(fixed=None))
    with pytest.raises(ValueError, match="kernel='numba' or 'numpy'"):
        vq.VQRenderer2(lf, RenderConfig(kernel="gl"))
    wrong = vq.compress_lightfield(_small_field(), 4)
    wrong = [vq.train_vq(wrong[0].decode()[:, :5].copy(), 4)]
    with pytest.raises(ValueError, match="do not match the field"):
        vq.VQRenderer2(lf, RenderConfig(), planes=wrong)
    with pytest.raises(ValueError, match="compresses a LightField2"):
        vq.compress_lightfield(np.zeros((2, 2, 2, 2), np.uint8))


def test_the_bench_row_is_registered_and_reports_its_goal():
    from latency_lab.bench.vq import bench_vq
    from latency_lab.commands.bench import BENCHMARKS, PLOTS

    assert "renderer.vq" in BENCHMARKS and "renderer.vq" in PLOTS
    rows = bench_vq(quick=True, repeat=1, shape=(4, 8, 16, 24))
    assert [r["codebook"] for r in rows] == ["none", "16 x 2x2x2x2", "64 x 2x2x2x2",
                                             "256 x 2x2x2x2"]
    base, *coded = rows
    assert base["psnr_db"] == float("inf") and base["compression_ratio"] == 1.0
    for r in coded:
        assert r["compression_ratio"] > 1 and r["megabytes"] < base["megabytes"]
        assert 0 < r["psnr_db"] < float("inf") and r["realtime_factor"] > 0
        assert isinstance(r["goal_met"], bool)
    assert coded[0]["field_psnr_db"] < coded[-1]["field_psnr_db"]  # more words, less loss
