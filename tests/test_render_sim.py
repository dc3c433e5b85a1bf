"""The JIT renderer simulator: policies, host loop, log, metrics, stereo, reuse, bad input."""

from __future__ import annotations

import numpy as np
import pytest

from renderer_sim.geometry import FixedPoint, eye_coefficients
from renderer_sim.lightfield import LightField, LightFieldGeometry, synthetic_lightfield
from renderer_sim.simulator import JITRenderer, RenderConfig, intensity_rmse
from renderer_sim.timeline import HostLoop, PoseTimeline, parse_policy
from renderer_sim.timing import VGA_60

IPD = 0.063


def sway_timeline(seconds=1.0, latency_ns=0, amp=0.15, f=0.5, z=0.6, rate=5000):
    t = np.arange(0, int(seconds * 1e9), 10**9 // rate, dtype=np.int64)
    ts = t - latency_ns  # the pose shown at t was true at t - L
    x = amp * np.sin(2 * np.pi * f * ts / 1e9)
    c = np.column_stack([x, np.zeros_like(x), np.full_like(x, z)])
    half = np.array([IPD / 2, 0, 0])
    return PoseTimeline(t, c - half, c + half, sample_t_ns=ts)


@pytest.fixture(scope="module")
def small_lf():
    return synthetic_lightfield(n_views=64, height=128, width=160)


def test_scanline_log_follows_hsync_host_loop_and_photon_times(small_lf):
    tl = sway_timeline(latency_ns=15_000_000)
    r = JITRenderer(small_lf, RenderConfig(kernel="numpy"))
    res = r.render_frame(tl, 10)
    log = res.log
    m = VGA_60
    np.testing.assert_array_equal(log.latch_t_ns, m.ticks_to_ns(m.hsync_tick(10, log.line)))
    # The newest host update usable at the latch (200 us period, 200 us delay).
    np.testing.assert_array_equal(log.update_t_ns,
                                  (log.latch_t_ns - 200_000) // 200_000 * 200_000)
    np.testing.assert_array_equal(log.photon_t_ns,
                                  m.ticks_to_ns(m.pixel_tick(10, log.line, r.xa + r.x_off)))
    # Motion-to-photon latency = photon - sample = injected 15 ms + host loop + scan.
    np.testing.assert_array_equal(log.latency_first_ns, log.photon_t_ns - log.sample_t_ns)
    np.testing.assert_array_equal(log.injected_latency_ns, 15_000_000)
    assert 15.2 < res.summary["latency_mean_ms"] < 15.5


def test_policies_order_latency_and_error(small_lf):
    tl = sway_timeline()
    out = {}
    for pol in ("pixel", "scanline", "lines:16", "frame:0", "frame:2"):
        r = JITRenderer(small_lf, RenderConfig(policy=pol, kernel="numpy"))
        out[pol] = r.render_frame(tl, 20).summary
    assert out["pixel"]["latency_mean_ms"] == 0.0 and out["pixel"]["s_err_rms"] < 1e-4
    lat = [out[p]["latency_mean_ms"] for p in ("scanline", "lines:16", "frame:0", "frame:2")]
    assert lat == sorted(lat)
    err = [out[p]["s_err_rms"] for p in ("pixel", "scanline", "lines:16", "frame:2")]
    assert err == sorted(err)
    # frame:2 takes its pose two frames (33 ms) before the frame.
    assert 33.0 < out["frame:2"]["latency_mean_ms"] - out["frame:0"]["latency_mean_ms"] < 34.0


def test_lines_policy_latches_every_nth_line_only(small_lf):
    r = JITRenderer(small_lf, RenderConfig(policy="lines:8", kernel="numpy"))
    log = r.render_frame(sway_timeline(), 3).log
    latch_line = VGA_60.hsync_tick(3, log.line - log.line % 8)
    np.testing.assert_array_equal(log.latch_t_ns, VGA_60.ticks_to_ns(latch_line))


def test_numba_and_numpy_render_the_same_frames_and_logs(small_lf):
    tl = sway_timeline(latency_ns=7_500_000)
    for stereo in (None, "line", "field"):
        a = JITRenderer(small_lf, RenderConfig(stereo=stereo, kernel="numpy"))
        b = JITRenderer(small_lf, RenderConfig(stereo=stereo, kernel="numba"))
        for f in (4, 5):
            ra, rb = a.render_frame(tl, f), b.render_frame(tl, f)
            np.testing.assert_array_equal(ra.image, rb.image)
            for k, v in ra.log.as_columns().items():
                np.testing.assert_array_equal(v, getattr(rb.log, k), err_msg=k)


def test_stereo_interlaces_red_and_green(small_lf):
    tl = sway_timeline()
    r = JITRenderer(small_lf, RenderConfig(stereo="line"))
    img = r.render_frame(tl, 6).image
    lines = r.lines
    even, odd = lines[lines % 2 == 0], lines[lines % 2 == 1]
    assert img[even][..., 0].any() and not img[even][..., 1:].any()
    assert img[odd][..., 1].any() and not img[odd][..., [0, 2]].any()
    rf = JITRenderer(small_lf, RenderConfig(stereo="field"))
    a = rf.render_frame(tl, 6).image.copy()
    b = rf.render_frame(tl, 7).image
    assert a[..., 0].any() and not a[..., 1].any()
    assert b[..., 1].any() and not b[..., 0].any()  # the field eye flips every frame


def test_still_head_reuses_every_line_and_keeps_the_image(small_lf):
    t = np.arange(0, 10**9, 200_000, dtype=np.int64)
    c = np.tile([0.01, 0.0, 0.6], (t.size, 1))
    half = np.array([IPD / 2, 0, 0])
    tl = PoseTimeline(t, c - half, c + half)
    r = JITRenderer(small_lf, RenderConfig())
    first = r.render_frame(tl, 3).image.copy()
    res = r.render_frame(tl, 4)
    assert res.summary["reused_lines"] == r.lines.size
    np.testing.assert_array_equal(res.image, first)
    fresh = JITRenderer(small_lf, RenderConfig(reuse_lines=False)).render_frame(tl, 4).image
    np.testing.assert_array_equal(fresh, first)


def test_metrics_only_matches_full_render(small_lf):
    tl = sway_timeline(latency_ns=15_000_000)
    r = JITRenderer(small_lf, RenderConfig())
    full = [r.render_frame(tl, f).summary for f in range(5, 9)]
    m = r.metrics(tl, range(5, 9))
    for i, s in enumerate(full):
        for k in ("latency_mean_ms", "latency_max_ms", "s_err_rms", "swim_rms_px"):
            assert m[k][i] == pytest.approx(s[k], rel=1e-12, abs=1e-12), k
    only = r.render_frame(tl, 5, metrics_only=True)
    assert only.image is None and only.summary["s_err_rms"] == pytest.approx(full[0]["s_err_rms"])


def test_eye_at_a_camera_shows_that_view_exactly(small_lf):
    g = small_lf.geometry
    k = 20
    cam = np.array([g.camera_x_m(k), 0.0, g.capture_z_m])
    t = np.arange(0, 10**8, 200_000, dtype=np.int64)
    c = np.tile(cam, (t.size, 1))
    tl = PoseTimeline(t, c, c)  # both "eyes" at the camera: mono shows view k
    r = JITRenderer(small_lf, RenderConfig())
    img = r.render_frame(tl, 2).image
    view = img[r.lines[:, None], np.arange(r.xa, r.xb)[None, :] + r.x_off]
    np.testing.assert_array_equal(view, small_lf.data[k][r.rows])
    # The analytic ideal image agrees with the stored view to within its rounding.
    ideal = r.ideal_image(2, tl)
    assert intensity_rmse(img, ideal, r.view_mask()) < 0.3


def test_out_of_range_s_is_clamped_and_counted(small_lf):
    t = np.arange(0, 10**8, 200_000, dtype=np.int64)
    c = np.tile([3.0, 0.0, 0.6], (t.size, 1))  # far to the side: s beyond the last view
    r = JITRenderer(small_lf, RenderConfig())
    res = r.render_frame(PoseTimeline(t, c, c), 2)
    assert res.summary["clamped_pixels"] == r.lines.size * (r.xb - r.xa)
    np.testing.assert_array_equal(res.image[r.lines[0], r.xa + r.x_off:r.xb + r.x_off],
                                  small_lf.data[-1, r.rows[0]])


def test_eight_hours_in_the_times_are_exact(small_lf):
    f = 8 * 3600 * 60
    t0 = VGA_60.ticks_to_ns(VGA_60.line_start_tick(f - 3, 0))
    t = np.arange(t0, t0 + 10**8, 200_000, dtype=np.int64)
    c = np.tile([0.0, 0.0, 0.6], (t.size, 1))
    for kernel in ("numpy", "numba"):
        r = JITRenderer(small_lf, RenderConfig(kernel=kernel))
        log = r.render_frame(PoseTimeline(t, c, c), f).log
        expect = [((f * 525 + y) * 800 - 800 + 640 + 16) * 10**9 // 25_175_000
                  for y in log.line.tolist()]
        assert log.latch_t_ns.tolist() == expect


def test_colour_light_field_renders_rgb_mono(small_lf):
    rgb = np.stack([small_lf.data, 255 - small_lf.data, small_lf.data // 2], axis=-1)
    lf = LightField(rgb, small_lf.geometry)
    r = JITRenderer(lf, RenderConfig())
    img = r.render_frame(sway_timeline(), 2).image
    grey = JITRenderer(small_lf, RenderConfig()).render_frame(sway_timeline(), 2).image
    np.testing.assert_array_equal(img[..., 0], grey)
    np.testing.assert_array_equal(img[..., 2], JITRenderer(
        LightField(small_lf.data // 2, small_lf.geometry)).render_frame(sway_timeline(), 2).image)


def test_float_reference_renderer_within_one_lsb(default_lf):
    tl = sway_timeline()
    fx = JITRenderer(default_lf, RenderConfig()).render_frame(tl, 12).image.astype(int)
    fl = JITRenderer(default_lf, RenderConfig(fixed=None)).render_frame(tl, 12).image.astype(int)
    assert np.abs(fx - fl).max() <= 1


def test_light_field_files(tmp_path, small_lf):
    p = tmp_path / "lf.npy"
    small_lf.save_npy(p)
    lf = LightField.from_npy(p)
    assert isinstance(lf.data, np.memmap)
    np.testing.assert_array_equal(lf.data, small_lf.data)
    from renderer_sim.display import PngSequenceWriter

    with PngSequenceWriter(tmp_path / "views") as w:
        for v in small_lf.data[:5]:
            w.write(v)
    lf2 = LightField.from_folder(tmp_path / "views")
    np.testing.assert_array_equal(lf2.data, small_lf.data[:5])


@pytest.mark.parametrize(("make", "msg"), [
    (lambda: LightField(np.zeros((4, 8, 8), np.float32)), "uint8"),
    (lambda: LightField(np.zeros((4, 8), np.uint8)), r"\(N, H, W\)"),
    (lambda: LightField(np.zeros((1, 8, 8), np.uint8)), "at least 2 views"),
    (lambda: LightField(np.zeros((4, 8, 8, 2), np.uint8)), "colour"),
    (lambda: LightField(np.zeros((4, 8, 8), np.uint8), LightFieldGeometry(n_views=5)),
     "does not match"),
    (lambda: PoseTimeline(np.array([0, 5, 5]), np.zeros((3, 3)), np.zeros((3, 3))),
     "t_ns must strictly increase: entry 2"),
    (lambda: PoseTimeline(np.array([0, 5]), np.array([[0, 0, np.nan], [0, 0, 1]]),
                          np.zeros((2, 3))), "left_m holds a non-finite value at entry 0"),
    (lambda: PoseTimeline(np.array([0.0, 1.0]), np.zeros((2, 3)), np.zeros((2, 3))),
     "integer nanoseconds"),
    (lambda: parse_policy("every:3"), "pixel, scanline, lines:N or frame:K"),
    (lambda: RenderConfig(stereo="top-bottom"), "stereo"),
    (lambda: HostLoop(period_ns=0), "period_ns"),
])
def test_bad_input_names_the_field(make, msg):
    with pytest.raises(ValueError, match=msg):
        make()


def test_fixed_point_flags_and_host_loop_delay_are_configurable(small_lf):
    tl = sway_timeline()
    slow = JITRenderer(small_lf, RenderConfig(host=HostLoop(period_ns=1_000_000,
                                                            delay_ns=2_000_000)))
    fast = JITRenderer(small_lf, RenderConfig())
    assert (slow.render_frame(tl, 9).summary["latency_mean_ms"]
            > fast.render_frame(tl, 9).summary["latency_mean_ms"] + 2.0)
    coarse = JITRenderer(small_lf, RenderConfig(fixed=FixedPoint(frac_bits=8, weight_bits=4)))
    assert coarse.render_frame(tl, 9).log.s0_fx.max() < 64 * 256
    s0, _, _ = eye_coefficients(np.array([0.0, 0.0, 0.6]), small_lf.geometry)
    assert 0 < s0 < 64


def test_pixel_latency_is_photon_minus_sample_for_every_pixel(small_lf):
    tl = sway_timeline(latency_ns=10_000_000)
    r = JITRenderer(small_lf, RenderConfig())
    log = r.render_frame(tl, 7).log
    lat = r.pixel_latency_ns(log)
    assert lat.shape == (r.lines.size, r.xb - r.xa)
    np.testing.assert_array_equal(lat[:, 0], log.latency_first_ns)
    np.testing.assert_array_equal(lat[:, -1], log.latency_last_ns)
    # Along a line latency grows by one pixel clock (39.7 ns) per pixel.
    assert set(np.diff(lat, axis=1).ravel().tolist()) <= {39, 40}


def test_renderer_sim_imports_no_tracker():
    import subprocess
    import sys

    code = ("import sys, renderer_sim, renderer_sim.display, renderer_sim.live; "
            "bad = [m for m in sys.modules if m == 'tracker' or m.startswith('tracker.')]; "
            "sys.exit(1 if bad else 0)")
    assert subprocess.run([sys.executable, "-c", code], timeout=60).returncode == 0
