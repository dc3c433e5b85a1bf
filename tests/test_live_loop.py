"""The live loop of ``latency-lab session`` (issue 13): frames and frameslices drawn just before
they are shown, their deadlines on an injected clock, the baseline they give, ``--present`` and
``--baseline``, and real sessions (headless, and a window under Xvfb) that record it."""

from __future__ import annotations

import hashlib
import json
import os
import subprocess
import sys
from types import SimpleNamespace

import numpy as np
import pytest
from helpers import short_study

from latency_lab.live import (
    ALIGN_SWAPS,
    MARGIN_NS,
    REANCHOR_NS,
    BaselineFileError,
    LivePresenter,
    PresentError,
    load_baseline,
    parse_present,
)
from protocols import read_header, read_trial_log
from renderer_sim import RenderConfig
from renderer_sim.frame_timing import summarize_frames
from renderer_sim.live import PoseBuffer
from renderer_sim.sinks import HeadlessSink, PresentInfo

URL = "synthetic://sway?amplitude_m=0.15&freq_hz=0.5&rate_hz=5000"


# --------------------------------------------------------------------------- parsing
@pytest.mark.parametrize(("spec", "want"), [("vsync", ("vsync", 1)), ("auto", ("auto", 0)),
                                        ("frameslices:1", ("frameslices", 1)),
                                        ("frameslices:16", ("frameslices", 16))])
def test_parse_present_forms(spec, want):
    assert parse_present(spec) == want


@pytest.mark.parametrize("spec", ["frameslices:0", "frameslices:-2", "frameslices:1.5",
                                  "frameslices:", "frameslices:481", "vsync:2", "tear", ""])
def test_parse_present_refuses(spec):
    with pytest.raises(PresentError, match=r"--present .*frameslices:N") as e:
        parse_present(spec)
    assert "\n" not in str(e.value)


def _photodiode(**kw):
    doc = {"format": "latency-lab photodiode", "version": 1, "median_ms": 11.5,
           "p95_ms": 14.0, "iqr_ms": 1.0, "sd_ms": 0.8, "n": 120, "n_flashes": 121,
           "pairing_rate": 0.99}
    doc.update(kw)
    return json.dumps({k: v for k, v in doc.items() if v is not None})


def test_load_baseline_reads_a_photodiode_result_with_its_hash(tmp_path):
    p = tmp_path / "photodiode.json"
    p.write_text(_photodiode())
    b = load_baseline(p)
    assert (b["median_ms"], b["p95_ms"], b["n"]) == (11.5, 14.0, 120)
    assert b["sha256"] == hashlib.sha256(p.read_bytes()).hexdigest()
    assert b["path"] == str(p.resolve())


@pytest.mark.parametrize(("text", "match"), [
    (None, "no such photodiode result"), ("{", "not JSON"), ("[1]", "JSON object"),
    (_photodiode(median_ms="x"), "median_ms"), (_photodiode(p95_ms=None), "p95_ms"),
    (_photodiode(n=None), "'n'"), (_photodiode(median_ms=15.0), "below median_ms"),
    (_photodiode(format="other"), "format")])
def test_load_baseline_refuses_bad_files(tmp_path, text, match):
    p = tmp_path / "photodiode.json"
    if text is not None:
        p.write_text(text)
    with pytest.raises(BaselineFileError, match=match) as e:
        load_baseline(p)
    assert str(p) in str(e.value) and "\n" not in str(e.value)


# --------------------------------------------------------------------------- the loop
class FakeClock:
    """Host time that moves only when the loop sleeps (or a sink says a present took time)."""

    def __init__(self, t: int = 5_000_000_000):
        self.t = t
        self.sleeps: list[int] = []

    def __call__(self) -> int:
        return self.t

    def sleep(self, s: float) -> None:
        self.t += max(round(s * 1e9), 1)


class SlowSink(HeadlessSink):
    """A headless sink whose n-th present takes ``costs_ns[n]`` (then 0) on the fake clock."""

    def __init__(self, clock: FakeClock, costs_ns: list[int]):
        super().__init__(keep=1, clock=clock)
        self.fake, self.costs = clock, list(costs_ns)

    def present(self, frame):
        t0 = self.fake.t
        self.fake.t += self.costs.pop(0) if self.costs else 0
        info = super().present(frame)
        return PresentInfo(info.index, t0, self.fake.t)


def _presenter(present: str, costs_ns: list[int] | None = None, latency_ns: int = 0):
    """A presenter on a fake clock: the tracker is a pose every 0.2 ms up to now, delayed by
    ``latency_ns`` (no reader thread)."""
    clock = FakeClock()
    pres = LivePresenter(URL, clock=clock, sleep=clock.sleep, echo=lambda s: None,
                         present=present, save_traces=False)
    buf = PoseBuffer()
    step = 200_000
    state = {"next": clock.t - 100 * step}

    def pump() -> int:
        t = np.arange(state["next"], clock.t + 1, step, dtype=np.int64)
        if t.size:
            x = 0.1 * np.sin(2 * np.pi * 0.5 * t / 1e9)
            c = np.column_stack([x, np.zeros_like(x), np.full_like(x, 0.6)])
            buf.push(t, c - [0.03, 0, 0], c + [0.03, 0, 0], sample_t_ns=t - latency_ns)
            state["next"] = int(t[-1]) + step
        return int(t.size)

    pres._pump = pump
    pres.pump = SimpleNamespace(buffer=buf, silent_ns=lambda now: 0)
    pres.sink = SlowSink(clock, costs_ns or [])
    pres._choose_present()
    pres._setup_renderer(RenderConfig(), clock.t)
    pump()
    return pres, clock, step


def _line_start(pres, frame: int, line: int) -> int:
    """When the mode's raster reaches ``line`` of ``frame`` (the scheduler's deadlines come
    from a raster clock fed these frame starts: within 2 ns of them)."""
    m = pres.renderer.config.mode
    return pres.renderer.t0_ns + (frame * m.v_total + line) * m.h_total * 10**9 // m.pixel_clock_hz


def _expected_lag(pres, frame: int, rows: slice, pose_t: int) -> float:
    live = pres.live
    r = live.renderer
    m = r.config.mode
    lines = r.lines[rows]
    ph0 = r.t0_ns + m.ticks_to_ns(m.pixel_tick(frame, lines, r.xa + r.x_off))
    ph1 = r.t0_ns + m.ticks_to_ns(m.pixel_tick(frame, lines, r.xb - 1 + r.x_off))
    return float(np.mean(ph0 + 0.5 * (ph1 - ph0) - pose_t))


def test_vsync_frames_start_at_the_deadline_less_draw_time_and_margin():
    pres, clock, step = _presenter("vsync", latency_ns=7_500_000)
    start = clock.t
    summaries: list = []
    pres._frames(start + 300_000_000, summaries, start)
    rec = pres._interval_timings
    assert len(rec) == len(summaries) >= 16 and not any(r.missed for r in rec)
    live = pres.live
    m = pres.renderer.config.mode
    f0 = live.complete_frame(rec[0].t_present_ns) + 2  # the blank ends the frame before
    for i, r in enumerate(rec):
        f = f0 + i
        # The first draw waits with the first-draw estimate; then draws take no time here.
        lead = (3_000_000 if i == 0 else 0) + MARGIN_NS
        vblank = _line_start(pres, f - 1, m.v_active)  # the blank before the frame
        assert abs(r.t_present_ns - (vblank - lead)) <= 2 and r.slice == 0
        pose_t = r.t_present_ns - (r.t_present_ns - (start - 100 * step)) % step
        assert r.lag_ns == round(_expected_lag(pres, f, slice(None), pose_t))
    # The injected latency stays exact: it is the pose's own, beyond the lag.
    lat = [s["latency_mean_ms"] for s in summaries[1:]]
    lags = [r.lag_ns / 1e6 for r in rec[1:]]
    assert np.allclose(np.array(lat) - np.array(lags), 7.5, atol=1e-5)
    # Whole frames at 60 Hz: the vertical blank and half a scan-out, a little more.
    assert 9.0 < np.median(lags) < 10.5


def test_frameslices_draw_each_slice_just_before_the_raster_reaches_it():
    pres, clock, step = _presenter("frameslices:4")
    start = clock.t
    pres._frames(start + 300_000_000, [], start)
    rec = pres._interval_timings
    assert [r.slice for r in rec[:8]] in ([0, 1, 2, 3, 0, 1, 2, 3], [1, 2, 3, 0, 1, 2, 3, 0],
                                          [2, 3, 0, 1, 2, 3, 0, 1], [3, 0, 1, 2, 3, 0, 1, 2])
    assert not any(r.missed for r in rec[1:]) and all(r.presented for r in rec)
    bounds = [(0, 120), (120, 240), (240, 360), (360, 480)]  # 480 lines, all drawn
    assert pres.scheduler.bounds == tuple(bounds)
    for r in rec[1:]:
        f = pres.live.complete_frame(r.t_present_ns + MARGIN_NS + 1000) + 1  # 1 µs: ns floors
        a, b = bounds[r.slice]
        dl = _line_start(pres, f, a)  # the raster reaching the slice's first line
        assert abs(r.t_present_ns - (dl - MARGIN_NS)) <= 2
        pose_t = r.t_present_ns - (r.t_present_ns - (start - 100 * step)) % step
        assert r.lag_ns == round(_expected_lag(pres, f, slice(a, b), pose_t))
    # A quarter of the scan-out instead of half of it and the blank.
    assert np.median([r.lag_ns for r in rec]) / 1e6 < 3.2


def test_a_slow_present_misses_and_its_lines_show_the_previous_pose():
    # The warm-up draw, four quick ones, then one that takes longer than a refresh.
    pres, clock, _ = _presenter("vsync", costs_ns=[0] * 5 + [20_000_000])
    start = clock.t
    pres._frames(start + 400_000_000, [], start)
    rec = pres._interval_timings
    period = pres.renderer.config.mode.frame_ns
    assert [r.missed for r in rec[:6]] == [False] * 5 + [True]
    # The missed frame's lines still showed the previous present: one refresh older.
    assert abs(rec[5].lag_ns - (rec[4].lag_ns + period)) < 0.3e6
    assert rec[5].render_ns == 20_000_000
    # The refreshes it overran (the blank it was late for, and the next, which the
    # estimate, now 20 ms, could no longer reach) were skipped: missed, not presented.
    assert [(r.missed, r.presented, r.lag_ns) for r in rec[6:8]] == [(True, False, None)] * 2
    assert summarize_frames(rec[:8], "vsync")["frames_presented"] == 6
    assert summarize_frames(rec[:8], "vsync")["frames_missed"] == 3
    # The estimate learnt the slow draw: nothing after it misses.
    assert len(rec) > 15 and not any(r.missed for r in rec[8:])


class FakeDisplay:
    """A window on a display whose vertical blanks start at ``phase + k * period`` on the
    fake clock: a vsync'd swap returns at the next one, an unsynced one at once."""

    refresh_hz = 60.0
    gl_renderer = "fake"
    timer_queries = False

    def __init__(self, clock: FakeClock, period_ns: float, phase_ns: int):
        self.fake, self.period, self.phase = clock, period_ns, phase_ns
        self.vsync, self.count, self.returns = True, 0, []

    def blank_after(self, t: int) -> int:
        k = int(np.ceil((t - self.phase) / self.period))
        return self.phase + round(k * self.period)

    def set_vsync(self, on: bool) -> None:
        self.vsync = on

    def present(self, frame) -> PresentInfo:
        t0 = self.fake.t
        if self.vsync:
            self.fake.t = self.blank_after(t0 + 1)
        self.count += 1
        self.returns.append(self.fake.t)
        return PresentInfo(self.count, t0, self.fake.t)

    def dispatch_events(self) -> None:
        pass


def _on_display(period_ns: float, present: str = "vsync"):
    pres, clock, _ = _presenter(present)
    disp = FakeDisplay(clock, period_ns, clock.t + 3_000_000)
    pres.window = pres.sink = disp
    pres._choose_present()
    desc, raster = pres._align_raster(RenderConfig())
    return pres, clock, disp, desc, raster


def test_the_raster_clock_is_fitted_to_the_swap_returns_and_kept_on_the_display():
    m = RenderConfig().mode
    period = m.frame_ns * 1.003  # a display a little slower than the mode (0.3%)
    pres, clock, disp, desc, raster = _on_display(period)
    assert desc.startswith("display: raster clock fitted") and disp.count == ALIGN_SWAPS
    assert abs(raster.period_exact_ns - period) < 1.0
    pres._setup_renderer(RenderConfig(), clock.t, raster)
    r = pres.renderer

    def starts(f):  # frame f's first line: the simulated raster's, and the display's
        # (raster frame 0 is the frame of the first swap return, at the end of its lines)
        true = disp.returns[0] + round(f * period - period * m.v_active / m.v_total)
        return r.t0_ns + int(m.ticks_to_ns(f * m.frame_ticks)), true

    sim, true = starts(0)
    assert abs(sim - true) <= 2  # the simulated raster starts on the display's
    start = clock.t
    pres._frames(start + 3_000_000_000, [], start)
    rec = pres._interval_timings
    assert len(rec) > 170 and not any(r.missed for r in rec[1:])
    # Every present returned at one of the display's blanks, and the loop fed them back.
    blanks = {disp.phase + round(k * period) for k in range(400)}
    assert all(r.t_present_ns in blanks for r in rec)
    assert raster.stamps >= ALIGN_SWAPS + len(rec)
    # The simulated raster was kept on the display's: without that its photon times would
    # drift 50 µs a frame (9 ms over the run), and the lag with them.
    f = pres.live.last_frame  # the last frame drawn: the simulated raster was put there
    sim, true = starts(f)
    assert f > 180 and abs(sim - true) <= REANCHOR_NS + 2
    lags = np.array([r.lag_ns for r in rec[1:]], dtype=np.float64) / 1e6
    assert abs(np.median(lags[:30]) - np.median(lags[-30:])) < 0.1


class OMLDisplay(FakeDisplay):
    """A display whose driver reports its vblanks (GLX_OML_sync_control): the last end of a
    vertical blank (the first line's scan-out, ``phase + k * period + blank``) and its count.
    """

    def __init__(self, clock, period_ns, phase_ns, m):
        super().__init__(clock, period_ns, phase_ns)
        self.blank_ns = period_ns * (m.v_total - m.v_active) / m.v_total
        self.seen: list[int] = []

    def last_vblank(self):
        k = int(np.floor((self.fake.t - self.phase - self.blank_ns) / self.period))
        self.seen.append(k)
        return self.phase + round(k * self.period + self.blank_ns), k


def test_frameslices_on_the_drivers_vblank_timestamps():
    m = RenderConfig().mode
    period = m.frame_ns * 0.998
    pres, clock, _ = _presenter("frameslices:4")
    disp = OMLDisplay(clock, period, clock.t + 2_000_000, m)
    pres.window = pres.sink = disp
    pres._choose_present()
    desc, raster = pres._align_raster(RenderConfig())
    assert desc.startswith("display: raster clock fitted to the driver's vblank timestamps")
    assert abs(raster.period_exact_ns - period) < 1.0
    pres._setup_renderer(RenderConfig(), clock.t, raster)
    fed = raster.stamps
    start = clock.t
    pres._frames(start + 2_000_000_000, [], start)
    rec = pres._interval_timings
    assert len(rec) > 4 * 110 and not any(r.missed for r in rec[1:])
    assert raster.stamps > fed + 110  # a new timestamp every frame, polled at the draws
    # The raster clock's line 0 is the display's (the end of its blank), and the simulated
    # raster follows it to within REANCHOR_NS.
    f = pres.live.last_frame
    # Raster frame 0 is the frame of the first timestamp fed, the driver's count then.
    want = disp.phase + round((disp.seen[0] + f) * period + disp.blank_ns)
    assert abs(raster.frame_start_ns(f) - want) <= 2
    sim = pres.renderer.t0_ns + int(m.ticks_to_ns(f * m.frame_ticks))
    assert abs(sim - want) <= REANCHOR_NS + 2


def test_the_inter_stimulus_interval_is_blank(tmp_path):
    """Between a trial's two intervals the window shows a blank screen for isi_s, not the
    first interval's stimulus (at its latency) for isi_s longer."""
    from protocols import IntervalInfo

    m = RenderConfig().mode
    pres, clock, disp, _, raster = _on_display(m.frame_ns)
    shown: list[tuple[int, bool]] = []  # (time, blank) of every present
    present = disp.present

    def record(frame):
        info = present(frame)
        shown.append((info.t_flip_done_ns, bool(np.all(frame == frame.flat[0]))))
        return info

    disp.present = record
    pres._setup_renderer(RenderConfig(), clock.t, raster)
    pres.pump.set_latency = lambda *a, **k: None
    pres.pump.stop_capture = lambda: None
    start = clock.t
    res = pres.present_interval(IntervalInfo(1, "main", 1, 5.0, 0.2, 0.3, "t.csv", tmp_path))
    assert res.extra["frames"] >= 10
    end = start + 200_000_000
    after = [blank for t, blank in shown if t > end + m.frame_ns]
    assert after and all(after)  # only the blank screen after the interval ...
    assert clock.t - end >= 300_000_000 - m.frame_ns  # ... for the ISI
    assert not any(blank for t, blank in shown if t <= end)  # the stimulus before


def test_an_interval_without_a_single_new_pose_is_a_dropout(tmp_path):
    """A tracker that stops just as an interval begins leaves the interval without a frame
    of its own before the silence reaches --dropout-ms: that is a dropout (recovered, or
    the session aborted as 'did not come back'), not 'no frame was rendered'."""
    from protocols import AbortSession, IntervalInfo

    pres, clock, _ = _presenter("vsync")
    pump_poses = pres._pump
    pump_poses()
    stopped_at = clock.t
    pres._pump = lambda: 0  # the tracker has stopped: nothing new arrives
    pres.pump.last_rx_ns = stopped_at
    pres.pump.set_latency = lambda *a, **k: None
    pres.pump.stop_capture = lambda: None
    pres.recover_s = 0.2
    clock.t += 1_000_000  # the interval starts after the last sample
    with pytest.raises(AbortSession, match="did not come back"):
        pres.present_interval(IntervalInfo(1, "main", 1, 5.0, 0.2, 0.0, "t.csv", tmp_path))
    assert any("tracker dropout" in n for n in pres.notices)


def test_an_interval_whose_tracker_stops_just_after_onset_is_a_dropout(tmp_path):
    """One last sample just after the onset, then silence: still no frame of the interval's
    own poses, and the tracker is silent at its end, so a dropout, not 'no frame was
    rendered' (the CI failure of stop 21, on a loaded machine)."""
    from protocols import AbortSession, IntervalInfo

    pres, clock, _ = _presenter("vsync")
    pres._pump()
    state = {"sent": False}

    def one_more_then_silence() -> int:
        if not state["sent"]:  # one sample is taken at the onset (its pose is not new)
            state["sent"] = True
            pres.pump.last_rx_ns = clock.t + 1
            return 1
        return 0

    pres._pump = one_more_then_silence
    pres.pump.silent_ns = lambda now: now - pres.pump.last_rx_ns
    pres.pump.set_latency = lambda *a, **k: None
    pres.pump.stop_capture = lambda: None
    pres.recover_s = 0.2
    clock.t += 1_000_000
    with pytest.raises(AbortSession, match="did not come back"):
        pres.present_interval(IntervalInfo(1, "main", 1, 5.0, 0.2, 0.0, "t.csv", tmp_path))
    assert any("tracker dropout" in n for n in pres.notices)


@pytest.mark.parametrize(("period_scale", "why"), [
    (0.06, "virtual: the swaps did not wait for the vertical blank"),
    (1.02, "virtual: the display's period")])
def test_a_display_that_is_not_the_modes_keeps_the_virtual_raster(period_scale, why):
    m = RenderConfig().mode
    pres, _, _, desc, raster = _on_display(m.frame_ns * period_scale)
    assert raster is None and desc.startswith(why)
    if period_scale > 1:
        assert any("choose a matching mode" in n for n in pres.notices)


# --------------------------------------------------------------------------- real sessions
SHORT = short_study()


def _session(tmp_path, *args, env=None):
    cfg = tmp_path / "short.toml"
    cfg.write_text(SHORT)
    data = tmp_path / "data"
    p = subprocess.run([sys.executable, "-m", "latency_lab", "session", "--participant", "L1",
                        "--observer", "simulated:threshold=12,seed=1", "--config", str(cfg),
                        "--data", str(data), *args], capture_output=True, text=True,
                       timeout=240, env=env)
    return p, data / "sub-L1" / "ses-1"


def _timing_columns(rows):
    for r in rows:
        for k in (1, 2):
            if f"frames_presented_interval{k}" in r:
                assert r[f"frames_presented_interval{k}"] >= 1
                assert r[f"present_lag_median_ms_interval{k}"] is not None


@pytest.mark.subprocess
@pytest.mark.slow
def test_headless_session_measures_itself_far_below_the_old_baseline(tmp_path):
    p, folder = _session(tmp_path, "--display", "headless", "--present", "frameslices:4")
    assert p.returncode == 0, p.stderr
    assert "present mode: frameslices:4 (asked for); raster: virtual: headless" in p.stderr
    disp = read_header(folder)["display"]
    assert disp["present_mode"] == "frameslices:4" and disp["baseline_source"] == "swap"
    assert disp["draws_in_place"] is False  # headless: nothing to draw into
    # The old loop measured 21 to 57 ms (and 23 ms on a loaded 2-core machine where this
    # loop measured 9 to 13 ms): now each quarter of the (virtual) raster is drawn just
    # before it, from the newest pose; what is left is an eighth of the scan-out, the draw
    # time and the tracker's batching (6 to 9 ms in this session's runs). The bound is the
    # old loop's best, with margin for a machine running the suite on both cores (18.4 ms
    # was seen there once).
    assert disp["baseline_frames"] >= 80 and disp["baseline_latency_ms"] < 21
    rows = read_trial_log(folder).rows
    assert rows
    _timing_columns(rows)
    extra = [r["measured_latency_ms"] - r["latency_ms"] for r in rows]
    assert all(0 < e < 60 for e in extra), extra


@pytest.mark.subprocess
@pytest.mark.slow
def test_window_session_under_xvfb_with_frameslices_and_a_photodiode_baseline(tmp_path, xvfb):
    pd = tmp_path / "photodiode.json"
    pd.write_text(_photodiode(median_ms=12.25, p95_ms=15.5, n=60))
    env = dict(os.environ, DISPLAY=xvfb)
    p, folder = _session(tmp_path, "--display", "window", "--present", "frameslices:2",
                         "--baseline", str(pd), "--kernel", "gl", env=env)
    assert p.returncode == 0, p.stderr
    assert "present mode: frameslices:2 (asked for)" in p.stderr
    disp = read_header(folder)["display"]
    assert disp["present_mode"] == "frameslices:2"
    # The GL kernel made in the window's context draws the slices in place.
    assert disp["kernel"] == "gl" and disp["draws_in_place"] is True
    assert disp["raster"].startswith("virtual: the display reports no refresh rate")
    assert disp["baseline_source"] == "file" and disp["baseline_latency_ms"] == 12.25
    assert disp["baseline_sha256"] == hashlib.sha256(pd.read_bytes()).hexdigest()
    assert disp["swap_baseline_ms"] is not None and disp["swap_baseline_ms"] > 0
    rows = read_trial_log(folder).rows
    assert rows
    _timing_columns(rows)
    assert any(r.get("present_mode_interval1") == "frameslices:2" for r in rows) or \
        "present_mode_interval1" not in rows[0]


class StubWindow:
    def __init__(self, refresh_hz):
        self.refresh_hz = refresh_hz
        self.vsync_calls: list[bool] = []

    def set_vsync(self, on):
        self.vsync_calls.append(on)


@pytest.mark.parametrize(("window", "present", "mode", "why"), [
    (None, "auto", "vsync", "auto: headless"),
    (StubWindow(None), "auto", "vsync", "auto: the display reports no refresh rate"),
    (StubWindow(144.0), "auto", "frameslices:4", "auto: the display refreshes at 144 Hz"),
    (StubWindow(60.0), "vsync", "vsync", "asked for"),
    (StubWindow(None), "frameslices:8", "frameslices:8", "asked for")])
def test_the_present_mode_that_runs_and_why(window, present, mode, why):
    pres = LivePresenter(URL, window=window, present=present)
    got, reason = pres._choose_present()
    assert got == mode == pres.present_mode and reason.startswith(why)
    if window is not None:
        assert window.vsync_calls == [mode == "vsync"]


@pytest.mark.slow
def test_a_headless_session_on_the_gl_kernel_records_it(tmp_path):
    short = tmp_path / "short.toml"
    short.write_text("[staircase]\nstep_sizes_ms = [8, 4]\nn_reversals = 2\nn_trials = 3\n"
                     "[[staircases]]\nstart_ms = 20\n[trial]\ninterval_s = 0.2\n"
                     "isi_s = 0.05\ncue = false\n[session]\npractice_trials = 0\n")
    data = tmp_path / "data"
    r = subprocess.run([sys.executable, "-m", "latency_lab", "session", "--participant", "G1",
                        "--display", "headless", "--observer", "simulated:threshold=12,seed=4",
                        "--config", str(short), "--data", str(data), "--kernel", "gl"],
                       capture_output=True, text=True, timeout=180)
    assert r.returncode == 0, r.stderr
    disp = read_header(data / "sub-G1" / "ses-1")["display"]
    assert disp["kernel"] == "gl" and disp["baseline_frames"] > 10
    bad = subprocess.run([sys.executable, "-m", "latency_lab", "session", "--participant", "G1",
                          "--display", "headless", "--kernel", "vulkan"],
                         capture_output=True, text=True, timeout=60)
    assert bad.returncode == 2 and len(bad.stderr.strip().splitlines()) == 1
