"""Latency accounting (issue 13, section 6), on analytic cases whose answer is known without
the code: lines latched before the first pose, lines clamped to an edge view, and the time a
linearly interpolated delayed pose is of."""

from __future__ import annotations

import numpy as np
import pytest

from renderer_sim import RendererInputError
from renderer_sim.lightfield import synthetic_lightfield
from renderer_sim.simulator import FLAG_NO_POSE_YET, JITRenderer, RenderConfig
from renderer_sim.timeline import HostLoop, PoseTimeline
from renderer_sim.timing import VGA_60
from tracker import DelayLine

KERNELS = ["numpy", "numba"]
L0_NS = 5_000_000  # every pose on the timeline is exactly 5 ms old
STEP_NS = 1_000  # poses every microsecond: a line's pose is at most 1 us older than its latch


@pytest.fixture(scope="module")
def lf():
    return synthetic_lightfield(n_views=64, height=128, width=160)


def _timeline(t_first_ns: int, t_end_ns: int, x: float = 0.0, z: float = 0.6) -> PoseTimeline:
    t = np.arange(t_first_ns, t_end_ns, STEP_NS, dtype=np.int64)
    c = np.tile([x, 0.0, z], (t.size, 1))
    return PoseTimeline(t, c, c, sample_t_ns=t - L0_NS)


def _renderer(lf, kernel, policy="scanline", **kw) -> JITRenderer:
    # An update every ns with no delay: each line uses the pose at its own latch time.
    return JITRenderer(lf, RenderConfig(policy=policy, kernel=kernel,
                                        host=HostLoop(period_ns=1, delay_ns=0), **kw))


def _scanline_latency_ms(r: JITRenderer) -> float:
    """photon - sample for the scanline policy, from the video timing alone: a line latches at
    the previous line's horizontal sync (after its active pixels and front porch) and its
    pixels xa .. xb-1 leave one a tick later each; the pose is L0 old at the latch."""
    m = VGA_60
    ticks = m.h_total - m.h_active - m.h_front + r.xa + r.x_off + (r.xb - 1 - r.xa) / 2
    return (L0_NS + ticks * 1e9 / m.pixel_clock_hz) / 1e6


@pytest.mark.parametrize("kernel", KERNELS)
def test_lines_latched_before_the_first_pose_are_left_out_of_the_latency(lf, kernel):
    r = _renderer(lf, kernel)
    frame_ns = VGA_60.frame_ticks * 1e9 / VGA_60.pixel_clock_hz
    t_first = int(3.5 * frame_ns)  # the first pose comes in the middle of frame 3
    tl = _timeline(t_first, int(6.5 * frame_ns))
    want = _scanline_latency_ms(r)
    met = r.metrics(tl, range(3, 6))
    # the lines of frame 3 that latch before the first pose (the latch is the raster's time)
    early = int(np.count_nonzero(r.latch_ns(3) < t_first))
    assert 0 < early < r.lines.size
    np.testing.assert_array_equal(met["no_pose_lines"], [early, 0, 0])
    # every counted line is L0 + the scan-out, to within the 1 us pose spacing
    np.testing.assert_allclose(met["latency_mean_ms"], want, atol=1e-3)
    res = r.render_frame(tl, 3, metrics_only=True)
    assert res.summary["no_pose_lines"] == early
    assert res.summary["latency_mean_ms"] == pytest.approx(want, abs=1e-3)
    assert np.count_nonzero(res.log.flags & FLAG_NO_POSE_YET) == early
    run = r.run_summary(met)
    assert run["no_pose_lines"] == early and run["frames"] == 3
    assert run["latency_mean_ms"] == pytest.approx(want, abs=1e-3)
    assert r.run_summary([r.render_frame(tl, f).summary for f in range(3, 6)]) == \
        pytest.approx(run, abs=1e-9)


@pytest.mark.parametrize("kernel", KERNELS)
def test_a_frame_pipeline_leaves_out_its_frames_without_a_pose_and_refuses_a_run_of_them(
        lf, kernel):
    r = _renderer(lf, kernel, policy="frame:2")
    frame_ns = VGA_60.frame_ticks * 1e9 / VGA_60.pixel_clock_hz
    tl = _timeline(0, int(8 * frame_ns))
    met = r.metrics(tl, range(8))
    # frame f shows what latched at the hsync before frame f-2's first line: frames 0-2
    # latch before t = 0, frames 3-7 after it
    none = np.asarray(met["no_pose_lines"]) == r.lines.size
    np.testing.assert_array_equal(none, [True] * 3 + [False] * 5)
    assert np.isnan(met["latency_mean_ms"][:3]).all() and np.isnan(met["latency_max_ms"][:3]).all()
    # two frames plus the scan-out of the frame: K frames, then line y's pixels
    m = VGA_60
    per = (L0_NS + (2 * m.frame_ticks + m.h_total - m.h_active - m.h_front
                    + float(np.mean(r.lines)) * m.h_total + r.xa + r.x_off
                    + (r.xb - 1 - r.xa) / 2) * 1e9 / m.pixel_clock_hz) / 1e6
    np.testing.assert_allclose(met["latency_mean_ms"][3:], per, atol=1e-3)
    run = r.run_summary(met)
    assert run["latency_mean_ms"] == pytest.approx(per, abs=1e-3)
    assert run["no_pose_lines"] == 3 * r.lines.size
    with pytest.raises(RendererInputError, match="no line of the 3 frames latched a pose"):
        r.run_summary(r.metrics(tl, range(3)))


def _eyes_timeline(left_x: float, right_x: float, z: float) -> PoseTimeline:
    t = np.arange(0, 10**8, 200_000, dtype=np.int64)
    lft = np.tile([left_x, 0.0, z], (t.size, 1))
    rgt = np.tile([right_x, 0.0, z], (t.size, 1))
    return PoseTimeline(t, lft, rgt)


@pytest.mark.parametrize("kernel", KERNELS)
@pytest.mark.parametrize("fixed", [True, False])
def test_lines_outside_the_camera_range_are_counted_as_clamped(lf, kernel, fixed):
    g = lf.geometry
    # On the capture line an eye at camera k sees view k on the whole line (ds = 0): the
    # left eye at camera 1 is inside, the right eye one spacing left of camera 0 sees view -1.
    tl = _eyes_timeline(g.camera_x_m(1), g.camera_x_m(0) - g.camera_spacing_m, g.capture_z_m)
    kw = {} if fixed else {"fixed": None}
    r = _renderer(lf, kernel if fixed else "numpy", stereo="line", **kw)
    odd = int(np.count_nonzero(r.lines % 2 == 1))  # line stereo: odd lines show the right eye
    res = r.render_frame(tl, 2)
    assert res.summary["clamped_lines"] == odd
    assert res.summary["clamped_pixels"] == odd * (r.xb - r.xa)  # the kernel agrees
    np.testing.assert_array_equal(res.log.view_clamped, r.lines % 2 == 1)
    assert r.render_frame(tl, 2, metrics_only=True).summary["clamped_lines"] == odd
    met = r.metrics(tl, range(2, 4))
    np.testing.assert_array_equal(met["clamped_lines"], [odd, odd])
    assert r.run_summary(met)["clamped_lines"] == 2 * odd
    # both eyes inside (cameras 1 and N-2): nothing is clamped
    inside = _eyes_timeline(g.camera_x_m(1), g.camera_x_m(g.n_views - 2), g.capture_z_m)
    assert r.render_frame(inside, 2).summary["clamped_lines"] == 0
    assert r.render_frame(inside, 2).summary["clamped_pixels"] == 0
    np.testing.assert_array_equal(r.metrics(inside, range(2, 3))["clamped_lines"], [0])


def test_the_pixel_policy_counts_clamped_lines(lf):
    g = lf.geometry
    tl = _eyes_timeline(g.camera_x_m(0) - g.camera_spacing_m, g.camera_x_m(0)
                        - g.camera_spacing_m, g.capture_z_m)
    r = JITRenderer(lf, RenderConfig(policy="pixel", kernel="numpy"))
    res = r.render_frame(tl, 2)
    assert res.summary["clamped_lines"] == r.lines.size
    assert res.summary["clamped_pixels"] == r.lines.size * (r.xb - r.xa)


def test_linear_delay_reports_the_time_its_pose_is_of():
    t = np.arange(0, 2_000_000, 200_000, dtype=np.int64)  # 5 kHz
    pose = t[:, None].astype(np.float64)  # the pose is its own time
    lat = 750_000  # 3.75 sample periods
    dl = DelayLine(1, lat, mode="linear", max_latency_ns=10**7)
    dl.push(t, pose)
    q = np.array([600_000, 700_000, 912_345, 950_000, 1_000_000, 2_700_000], dtype=np.int64)
    d = dl.query(q)
    # bracketed: the pose of t - L exactly, and its time (on a sample: that sample's);
    # beyond the newest sample: that sample, held; before the first: none
    np.testing.assert_array_equal(d.sample_t_ns, [-1, -1, 162_345, 200_000, 250_000,
                                                  1_800_000])
    np.testing.assert_allclose(d.pose[2:, 0], [162_345.0, 200_000.0, 250_000.0, 1_800_000.0])
    np.testing.assert_array_equal((q - d.sample_t_ns)[2:5], [lat, lat, lat])
    assert d.sample_t_ns.dtype == np.int64
    hold = DelayLine(1, lat, max_latency_ns=10**7)
    hold.push(t, pose)
    np.testing.assert_array_equal(hold.query(q).sample_t_ns,
                                  [-1, -1, 0, 200_000, 200_000, 1_800_000])


@pytest.fixture(scope="module")
def track():
    from latency_lab.pipeline import EyeTrack

    return EyeTrack.from_source("synthetic://sway?seed=1&duration_s=2")


def _interval(track, policy: str, tmp_path, latency_ms: float = 10.0):
    from latency_lab.pipeline import SimulatedDisplay, default_renderer
    from protocols import IntervalInfo

    d = SimulatedDisplay(track, renderer=default_renderer(policy=policy), seed=3)
    return d.present_interval(IntervalInfo(1, "main", 1, latency_ms, 1.0, 0.5, "x", tmp_path))


@pytest.mark.parametrize("k", [1, 2, 3])
def test_a_session_interval_measures_a_frame_pipeline_from_its_posed_frames(track, tmp_path, k):
    scan = _interval(track, "scanline", tmp_path)
    deep = _interval(track, f"frame:{k}", tmp_path)
    # frame:K adds K frames and the mean line's scan-out (VGA 800 x 525 ticks at 25.175 MHz)
    # to the per-scanline latency, both from the same window of the track (same seed)
    want = (k * 525 + 239.5) * 800 / 25_175.0
    assert deep.measured_latency_ms - scan.measured_latency_ms == pytest.approx(want, abs=0.01)
    assert deep.extra["no_pose_lines"] >= k * 480 and deep.extra["clamped_lines"] == 0
