"""The 2-axis JIT renderer: one row of views renders today's 1-axis frames bit for bit under
every policy and path; the vertical parallax of an analytic spot lands where geometry puts it;
the vertical metrics in closed form; numba equals numpy under hypothesis."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from renderer_sim import RendererInputError
from renderer_sim.geometry import FixedPoint
from renderer_sim.lightfield import synthetic_lightfield
from renderer_sim.lightfield2 import (
    LightField2,
    LightFieldGeometry2,
    SpotScene2,
    synthetic_lightfield2,
)
from renderer_sim.simulator import JITRenderer, RenderConfig
from renderer_sim.simulator2 import T_SUMMARY_COLUMNS, JITRenderer2
from renderer_sim.timeline import PoseTimeline
from renderer_sim.timing import VideoMode
from tests.hyp import examples

IPD = 0.063


def sway(seconds=0.2, latency_ns=0, ax=0.12, ay=0.08, z=0.6, rate=5000):
    t = np.arange(0, int(seconds * 1e9), 10**9 // rate, dtype=np.int64)
    ts = t - latency_ns
    w = 2 * np.pi * 1.5 * ts / 1e9
    c = np.column_stack([ax * np.sin(w), ay * np.cos(w), z + 0.05 * np.sin(0.7 * w)])
    half = np.array([IPD / 2, 0, 0])
    return PoseTimeline(t, c - half, c + half, sample_t_ns=ts)


def still(eye):
    e = np.asarray([eye], dtype=np.float64)
    return PoseTimeline(np.array([0], dtype=np.int64), e, e)


@pytest.fixture(scope="module")
def lf1():
    return synthetic_lightfield(n_views=24, height=64, width=96)


CONFIGS = [
    {},
    {"kernel": "numpy"},
    {"policy": "lines:4"},
    {"policy": "frame:1"},
    {"policy": "pixel"},
    {"policy": "pixel", "fixed": None},
    {"stereo": "line"},
    {"stereo": "field", "policy": "lines:8"},
    {"fixed": None},
    {"blend": "nearest"},
    {"fixed": FixedPoint(s_int_bits=6, frac_bits=12, ds_int_bits=3, weight_bits=6)},
]


@pytest.mark.parametrize("kw", CONFIGS, ids=[str(c) for c in CONFIGS])
def test_one_row_renders_todays_frames_bit_for_bit(lf1, kw):
    cfg = RenderConfig(**kw)
    a = JITRenderer(lf1, cfg)
    b = JITRenderer2(LightField2.from_lightfield(lf1), cfg)
    tl = sway(latency_ns=3_000_000)
    for f in range(3):
        ra, rb = a.render_frame(tl, f), b.render_frame(tl, f)
        np.testing.assert_array_equal(ra.image, rb.image)
        for k, v in ra.log.as_columns().items():
            np.testing.assert_array_equal(v, getattr(rb.log, k), err_msg=k)
        assert {k: rb.summary[k] for k in ra.summary} == pytest.approx(ra.summary, nan_ok=True)
        for k in ra.summary:
            assert (ra.summary[k] == rb.summary[k]) or (np.isnan(ra.summary[k])
                                                        and np.isnan(rb.summary[k])), k
    if cfg.policy.kind != "pixel":
        ma, mb = a.metrics(tl, range(4)), b.metrics(tl, range(4))
        for k, v in ma.items():
            np.testing.assert_array_equal(v, mb[k], err_msg=k)


def test_colour_one_row_is_the_1axis_colour_frame():
    lf = synthetic_lightfield(n_views=8, height=16, width=24)
    rgb = np.ascontiguousarray(np.stack([lf.data, lf.data[::-1], 255 - lf.data], axis=-1))
    from renderer_sim.lightfield import LightField

    one = LightField(rgb, lf.geometry)
    tl = sway()
    for stereo in (None, "line"):
        cfg = RenderConfig(stereo=stereo)
        a = JITRenderer(one, cfg).render_frame(tl, 1).image
        b = JITRenderer2(LightField2.from_lightfield(one), cfg).render_frame(tl, 1).image
        np.testing.assert_array_equal(a, b)


def _centroid(img):
    w = np.clip(img.astype(np.float64) - 60.0, 0, None)
    ys, xs = np.mgrid[:img.shape[0], :img.shape[1]]
    return (w * xs).sum() / w.sum(), (w * ys).sum() / w.sum()


def _spot_field(**kw):
    g = LightFieldGeometry2(n_rows=12, n_cols=12, width_px=160, height_px=160,
                            pixel_pitch_m=0.3 / 160, camera_spacing_m=0.03)
    return synthetic_lightfield2("spot", geometry=g, x_m=0.03, y_m=-0.02, z_m=-0.12,
                                 sigma_m=0.005, **kw)


def test_the_stored_views_show_the_spot_where_each_camera_sees_it():
    lf = _spot_field()
    g = lf.geometry
    sc = lf.scene
    assert isinstance(sc, SpotScene2)
    for r, c in [(0, 0), (0, 11), (11, 0), (11, 11), (5, 7)]:
        cam = np.array([g.camera_x_m(c), g.camera_y_m(r), g.capture_z_m])
        px, py = sc.screen_position(cam)
        cx, cy = _centroid(lf.data[r, c])
        # pixel centres: x_m = left + (x + 1/2) p, y_m = top - (y + 1/2) p
        assert cx == pytest.approx((px - g.left_m) / g.pixel_pitch_m - 0.5, abs=0.05)
        assert cy == pytest.approx((g.top_m - py) / g.pixel_pitch_m - 0.5, abs=0.05)


@pytest.mark.parametrize("eye", [(0.0, 0.0, 0.6), (0.08, 0.1, 0.45), (-0.1, -0.12, 0.9)])
def test_the_eye_sees_the_spot_where_the_line_to_it_meets_the_screen(eye):
    lf = _spot_field()
    g = lf.geometry
    r = JITRenderer2(lf, RenderConfig(policy="pixel"))
    img = r.render_frame(still(eye), 0).image
    px, py = lf.scene.screen_position(np.array(eye))
    cx, cy = _centroid(img)
    # raster column = view column + x_off, line = view row + y_off
    assert cx == pytest.approx((px - g.left_m) / g.pixel_pitch_m - 0.5 + r.x_off, abs=0.35)
    assert cy == pytest.approx((g.top_m - py) / g.pixel_pitch_m - 0.5 + r.y_off, abs=0.35)
    # a single row of the same cameras (no vertical parallax) puts it elsewhere vertically
    if eye[1] != 0.0:
        flat = JITRenderer2(LightField2(lf.data[5:6].copy(), LightFieldGeometry2(
            n_rows=1, n_cols=12, width_px=160, height_px=160, pixel_pitch_m=g.pixel_pitch_m,
            camera_spacing_m=0.03, capture_y0_m=float(g.camera_y_m(5)))),
            RenderConfig(policy="pixel"))
        fy = _centroid(flat.render_frame(still(eye), 0).image)[1]
        assert abs(fy - cy) > 3


def test_ideal_image_is_exact_for_the_analytic_field_and_close_to_the_frame():
    lf = synthetic_lightfield2("planes", n_rows=6, n_cols=8, height=48, width=64)
    r = JITRenderer2(lf, RenderConfig(policy="pixel"))
    eye = (0.02, 0.03, 0.6)
    ideal = r.ideal_image(0, still(eye))
    # at the eye (0.02, 0.03, 0.6) = on the capture plane: one exact (s, t) over the frame
    g = lf.geometry
    s = (0.02 - g.x0_m) / g.camera_spacing_m
    t = (g.y0_m - 0.03) / g.t_spacing_m
    x = np.arange(64)[None, :]
    y = np.arange(48)[:, None]
    want = lf.scene(np.float64(s), np.float64(t), x, y)
    got = ideal[r.lines[:, None], x + r.x_off]
    np.testing.assert_allclose(got, want, atol=1e-9)
    img = r.render_frame(still(eye), 0).image
    assert np.abs(img[r.view_mask()] - ideal[r.view_mask()]).mean() < 3.0


def test_vertical_error_and_swim_in_closed_form():
    lf = synthetic_lightfield2("planes", n_rows=6, n_cols=8, height=48, width=64)
    g = lf.geometry
    r = JITRenderer2(lf, RenderConfig(fixed=None))
    shown, true = still((0.0, 0.0, 0.6)), still((0.0, 0.01, 0.6))
    res = r.render_frame(shown, 2, truth=true)
    # t moves by dy·D/e_z/spacing; a point at depth -0.1 on y = 0 by -dy·0.1/0.7 metres
    assert res.log.t_err_rms == pytest.approx(0.01 * 1.0 / g.t_spacing_m)
    assert res.log.swim_v_px == pytest.approx(-0.01 * 0.1 / 0.7 / g.pixel_pitch_m)
    assert res.summary["swim_rms_px"] == 0.0
    assert res.summary["s_err_rms"] == 0.0
    m = r.metrics(shown, [2, 3], truth=true)
    for k in T_SUMMARY_COLUMNS:
        assert m[k][0] == pytest.approx(res.summary[k]), k


def test_latency_with_vertical_motion_grows_vertical_swim():
    lf = synthetic_lightfield2("planes", n_rows=6, n_cols=8, height=48, width=64)
    r = JITRenderer2(lf)
    base = sway(ax=0.0, latency_ns=0)
    late = sway(ax=0.0, latency_ns=40_000_000)
    m0 = r.metrics(base, range(2, 8), truth=base)
    m1 = r.metrics(late, range(2, 8), truth=base)
    assert m1["swim_v_rms_px"].mean() > 5 * m0["swim_v_rms_px"].mean()
    assert m1["t_err_rms"].mean() > 5 * m0["t_err_rms"].mean()
    # frames rendered agree with metrics-only mode
    for f in (2, 5):
        s = r.render_frame(late, f, truth=base, metrics_only=True).summary
        i = f - 2
        for k in (*T_SUMMARY_COLUMNS, "clamped_lines", "s_err_rms"):
            assert m1[k][i] == pytest.approx(s[k]), k


def test_lines_off_the_view_grid_vertically_are_clamped_and_counted():
    lf = synthetic_lightfield2("planes", n_rows=3, n_cols=8, height=24, width=32)
    r = JITRenderer2(lf)
    res = r.render_frame(still((0.0, 0.5, 0.3)), 0)  # far above the top row
    assert res.log.t_clamped.all() and res.summary["clamped_lines"] == res.log.line.size
    assert res.log.clamped.sum() == res.log.line.size * (r.xb - r.xa)
    assert r.metrics(still((0.0, 0.5, 0.3)), [0])["clamped_lines"][0] == res.log.line.size


def test_bad_input_is_refused_in_one_line(lf1):
    with pytest.raises(RendererInputError, match="LightField2"):
        JITRenderer2(lf1)
    lf = synthetic_lightfield2("planes", n_rows=2, n_cols=2, height=4, width=4)
    with pytest.raises(RendererInputError, match=r"in place into a window.*1-axis only"):
        JITRenderer2(lf)._gl_kernel(0)  # LiveRenderer's in-place window drawing
    wide = FixedPoint(weight_bits=12)
    with pytest.raises(ValueError, match=r"kernel='gl' blends .* weight_bits <= 11.*=12"):
        JITRenderer2(lf, RenderConfig(kernel="gl", fixed=wide))


TINY = VideoMode("tiny", 1_000_000, 40, 2, 4, 2, 30, 1, 2, 1)


@settings(max_examples=examples(40), deadline=None)
@given(ex=st.floats(-2.0, 2.0, allow_subnormal=False),
       ey=st.floats(-2.0, 2.0, allow_subnormal=False), ez=st.floats(0.01, 5.0),
       rows=st.integers(1, 6), cols=st.integers(2, 9), stereo=st.sampled_from([None, "line"]),
       policy=st.sampled_from(["scanline", "pixel", "lines:3"]),
       frac=st.sampled_from([10, 16]), wb=st.integers(1, 10),
       nearest=st.booleans(), seed=st.integers(0, 2**31))
def test_numba_and_numpy_renderers_agree_bit_for_bit(ex, ey, ez, rows, cols, stereo, policy,
                                                      frac, wb, nearest, seed):
    rng = np.random.default_rng(seed)
    h, w = int(rng.integers(4, 40)), int(rng.integers(4, 50))
    data = rng.integers(0, 256, (rows, cols, h, w), dtype=np.uint8)
    g = LightFieldGeometry2(n_rows=rows, n_cols=cols, width_px=w, height_px=h,
                            pixel_pitch_m=0.3 / w, camera_spacing_m=float(rng.uniform(0.002, 0.1)),
                            row_spacing_m=float(rng.uniform(0.002, 0.1)))
    lf = LightField2(data, g)
    fx = FixedPoint(s_int_bits=8, frac_bits=frac, ds_int_bits=4, weight_bits=min(wb, frac))
    t = np.array([0, 10**6, 10**8], dtype=np.int64)
    e = np.array([[ex, ey, ez], [ex * 0.5, -ey, ez * 1.1], [-ex, ey * 0.3, ez]])
    tl = PoseTimeline(t, e, e + [IPD, 0, 0])
    outs = []
    for k in ("numpy", "numba"):
        cfg = RenderConfig(mode=TINY, kernel=k, fixed=fx, stereo=stereo, policy=policy,
                           blend="nearest" if nearest else "linear")
        r = JITRenderer2(lf, cfg)
        outs.append([r.render_frame(tl, f) for f in range(3)])
    for a, b in zip(*outs, strict=True):
        np.testing.assert_array_equal(a.image, b.image)
        np.testing.assert_array_equal(a.log.clamped, b.log.clamped)
        np.testing.assert_array_equal(a.log.t0_fx, b.log.t0_fx)


@pytest.mark.parametrize("stereo", [None, "field"])
def test_frameslices_draw_the_whole_frame_and_reuse_still_lines(stereo):
    lf = synthetic_lightfield2("planes", n_rows=5, n_cols=6, height=40, width=48)
    tl = sway(latency_ns=0)
    whole = JITRenderer2(lf, RenderConfig(stereo=stereo))
    sliced = JITRenderer2(lf, RenderConfig(stereo=stereo))
    n = whole.lines.size
    for f in range(3):
        want = whole.render_frame(tl, f).image.copy()
        for a, b in ((0, 13), (13, 30), (30, n)):
            res = sliced.render_frame(tl, f, lines=(a, b))
            assert res.log.reused[:a].all() and res.log.reused[b:].all()
        np.testing.assert_array_equal(res.image, want)
    # a still head: the next frame redraws no line
    st = still((0.01, 0.02, 0.6))
    whole.render_frame(st, 5)
    assert whole.render_frame(st, 6 if stereo is None else 7).log.reused.all()


def test_field_stereo_frameslices_on_a_fresh_1axis_renderer(lf1):
    # The first slices of a fresh renderer leave lines never drawn: there is no channel to
    # clear on them (an IndexError before).
    tl = sway()
    whole, sliced = (JITRenderer(lf1, RenderConfig(stereo="field")) for _ in range(2))
    n = whole.lines.size
    for f in range(2):
        want = whole.render_frame(tl, f).image.copy()
        for a, b in ((0, 13), (13, n)):
            got = sliced.render_frame(tl, f, lines=(a, b)).image
        np.testing.assert_array_equal(got, want)


@settings(max_examples=examples(30), deadline=None)
@given(lat=st.integers(0, 60_000_000), stereo=st.sampled_from([None, "line", "field"]),
       policy=st.sampled_from(["scanline", "lines:7", "frame:2"]),
       fixed=st.booleans(), z=st.floats(0.02, 3.0), ay=st.floats(0.0, 1.5))
def test_the_fused_vertical_columns_equal_the_numpy_reference(lat, stereo, policy, fixed, z,
                                                              ay):
    from renderer_sim._linetable2 import t_table_numba

    lf = synthetic_lightfield2("planes", n_rows=4, n_cols=6, height=30, width=40)
    r = JITRenderer2(lf, RenderConfig(stereo=stereo, policy=policy,
                                      fixed=FixedPoint() if fixed else None))
    tl, truth = sway(latency_ns=lat, ay=ay, z=z), sway(ay=ay, z=z)
    table = r.line_table(tl, np.arange(4), truth)
    key, tlf, trt = r._truth_arrays(tl, truth)
    a = t_table_numba(r._tspec, table.update_ns, table.eye, table.photon_first_ns,
                      table.photon_last_ns, tl.t_ns, tl.left_m, tl.right_m, key, tlf, trt)
    b = r.t_table(tl, table, truth, reference=True)
    assert a.keys() == b.keys()
    for k in a:
        np.testing.assert_array_equal(a[k], b[k], err_msg=k)


@pytest.mark.parametrize("kernel", ["numpy", "numba"])
def test_subnormal_eye_coordinates_render(lf1, kernel):
    # hypothesis found it: the numpy line table's truth interpolation underflowed (an error
    # under the tests' np.errstate) for an eye at y = 2.2e-308
    e = np.array([[0.0, 2.2250738585072014e-308, 1.0]])
    tl = PoseTimeline(np.array([0, 10**6], dtype=np.int64), np.vstack([e, e]),
                      np.vstack([e, e]) + [IPD, 0, 0])
    for r in (JITRenderer(lf1, RenderConfig(kernel=kernel)),
              JITRenderer2(LightField2.from_lightfield(lf1), RenderConfig(kernel=kernel))):
        assert r.render_frame(tl, 0).image is not None
