"""renderer_sim.frameslices: the present mode, the slice scheduler on a virtual raster."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from renderer_sim._errors import RendererInputError
from renderer_sim.frame_timing import summarize_frames
from renderer_sim.frameslices import (
    PresentMode,
    SliceScheduler,
    VirtualRaster,
    parse_present,
    simulate,
)
from renderer_sim.raster_clock import RasterClock
from renderer_sim.timing import MODES, VGA_60, VideoMode
from tests.hyp import examples


def vga(hz: int) -> VideoMode:
    return VideoMode(f"vga{hz}", 800 * 525 * hz, 640, 16, 96, 48, 480, 10, 2, 33)


def lognormal(median_ns: float, sigma: float = 0.2):
    return lambda g: int(g.lognormal(np.log(median_ns), sigma))


# ---------------------------------------------------------------------- --present
def test_parse_present_valid_forms():
    assert parse_present("vsync") == PresentMode("vsync", 1)
    assert parse_present("auto") == PresentMode("auto", 0)
    assert parse_present("frameslices:16") == PresentMode("frameslices", 16)
    assert parse_present("frameslices:480").slices == 480
    assert parse_present("frameslices:1080", mode=MODES["1080p240"]).slices == 1080
    assert str(parse_present("frameslices:8")) == "frameslices:8"
    assert str(parse_present("vsync")) == "vsync" and parse_present("vsync").tearing is False
    auto = parse_present("auto")
    assert auto.resolve(can_tear=True) == PresentMode("frameslices", 16)
    assert auto.resolve(can_tear=True, slices=4) == PresentMode("frameslices", 4)
    assert auto.resolve(can_tear=False) == PresentMode("vsync", 1)
    assert parse_present("vsync").resolve(can_tear=True) == PresentMode("vsync", 1)


@pytest.mark.parametrize("text", ["frameslices:0", "frameslices:-1", "frameslices:1.5",
                                  "frameslices:x", "frameslices:", "frameslices:481",
                                  "vsinc", "", "frameslices"])
def test_parse_present_refuses_bad_forms(text):
    with pytest.raises(RendererInputError) as e:
        parse_present(text)
    msg = str(e.value)
    assert "--present" in msg and "vsync, frameslices:N" in msg and "auto" in msg
    assert "\n" not in msg


def test_scheduler_refuses_unresolved_auto_and_too_many_slices():
    clk = RasterClock(VGA_60, clock=lambda: 0)
    with pytest.raises(RendererInputError, match="resolve"):
        SliceScheduler(clk, "auto")
    with pytest.raises(RendererInputError, match="more slices"):
        SliceScheduler(clk, PresentMode("frameslices", 481))


# ---------------------------------------------------------------------- exact latency
@settings(max_examples=examples(8), deadline=None)
@given(hz=st.sampled_from([60, 144, 240]), n=st.sampled_from([2, 4, 8, 16]),
       draw=st.integers(20_000, 150_000), delay=st.integers(0, 3_000_000),
       t0=st.integers(0, 10**14))
def test_predicted_latency_is_exact_to_the_ns(hz, n, draw, delay, t0):
    """Every displayed line's photon time is the raster's own, its pose the draw start of the
    slice that covers it minus the tracker delay; the latency follows to the ns."""
    m = vga(hz)
    r = VirtualRaster(m, t0_ns=t0)
    res = simulate(r, f"frameslices:{n}", frames=12, draw_ns=draw, tracker_delay_ns=delay)
    assert res.slices_missed == 0 and res.slices_drawn > 0
    # photon times computed independently from the mode
    exact = t0 + m.ticks_to_ns(res.frame * m.frame_ticks + res.line * m.h_total)
    assert np.array_equal(res.photon_ns, exact)
    # the draw that covers each line: same frame (numbering starts at frame 0), same slice
    start = {(rec.plan.frame, rec.plan.slice): rec.start_ns for rec in res.records}
    bounds = [(i * 480 // n, (i + 1) * 480 // n) for i in range(n)]
    sl = np.searchsorted([b for _, b in bounds], res.line, side="right")
    want = np.array([exact[i] - start[(int(f), int(s))]
                     for i, (f, s) in enumerate(zip(res.frame, sl, strict=True))])
    assert np.array_equal(res.latency_ns, want)
    assert np.array_equal(res.pose_ns, exact - want - delay)
    # the scheduler's own prediction of each slice's first line, from fitted timestamps
    for rec in res.records:
        p = rec.plan
        assert abs(p.photon_first_ns - r.line_ns(p.frame, p.first_line)) <= 2
        assert abs(p.deadline_ns - p.photon_first_ns) == 0
        assert rec.end_ns is not None and rec.end_ns <= p.deadline_ns


def test_vsync_shows_from_the_next_frame_and_lines_beyond_it():
    m = VGA_60
    r = VirtualRaster(m, t0_ns=0)
    res = simulate(r, "vsync", frames=10, draw_ns=200_000, margin_ns=100_000)
    assert res.slices_missed == 0
    for i, rec in enumerate(res.records):
        p = rec.plan
        assert abs(p.deadline_ns - r.line_ns(p.frame - 1, m.v_active)) <= 2
        assert rec.start_ns is not None
        # budget: the estimate (the initial 0.5 ms before any draw) + margin
        assert p.deadline_ns - rec.start_ns == (600_000 if i == 0 else 300_000)
    # a line of frame F shows the frame-F draw: blank + its lines + the budget
    i = np.flatnonzero(res.line == 0)[-1]
    f = int(res.frame[i])
    blank = r.line_ns(f, 0) - r.line_ns(f - 1, 480)
    assert res.latency_ns[i] == pytest.approx(blank + 300_000, abs=2)


def test_misses_are_counted_when_draws_exceed_their_slice():
    """One draw in ten takes 1 ms at 240 Hz with 16 slices (0.24 ms apart): each of those is
    done after its deadline, and the scheduler skips the slices it can no longer make."""
    r = VirtualRaster(vga(240))
    k = [0]

    def draw(_g):
        k[0] += 1
        return 1_000_000 if k[0] % 10 == 0 else 50_000

    res = simulate(r, "frameslices:16", frames=60, draw_ns=draw, quantile=0.5)
    late = [rec for rec in res.records if rec.end_ns is not None and rec.missed]
    skipped = [rec for rec in res.records if rec.end_ns is None]
    assert late and skipped
    assert all(rec.end_ns - rec.start_ns == 1_000_000 for rec in late)
    assert all(rec.end_ns > rec.plan.deadline_ns for rec in late)
    assert res.slices_missed == len(late) + len(skipped)
    on_time = [rec for rec in res.records if rec.end_ns is not None and not rec.missed]
    assert all(rec.end_ns <= rec.plan.deadline_ns for rec in on_time)
    # the late slice's lines showed older content: latency above a slice's worth there
    assert res.latency_ns.max() > 1_000_000
    # the same run with short draws misses nothing
    ok = simulate(r, "frameslices:16", frames=60, draw_ns=50_000)
    assert ok.slices_missed == 0


def test_vsync_60_against_frameslices_16_at_240():
    draw = lognormal(120_000)
    v = simulate(VirtualRaster(VGA_60, jitter_ns=20_000), "vsync", frames=60, draw_ns=draw,
                 tracker_delay_ns=1_000_000)
    s = simulate(VirtualRaster(vga(240), jitter_ns=20_000), "frameslices:16", frames=120,
                 draw_ns=draw, tracker_delay_ns=1_000_000)
    assert v.mean_ms >= 8.0
    assert s.mean_ms <= 2.0
    assert s.p95_ms < v.p95_ms


def test_scheduler_survives_dropped_vblanks_and_a_rate_change():
    r = VirtualRaster(vga(60), jitter_ns=10_000, dropped={20, 33, 34},
                      rate_change=(40, vga(144)))
    res = simulate(r, "frameslices:8", frames=150, draw_ns=100_000)
    # the refit costs a few frames of misses at most, then every slice is on time again
    late = [rec for rec in res.records if rec.missed]
    assert len(late) <= 3 * 8
    tail = res.records[-8 * 50:]
    assert not any(rec.missed for rec in tail)
    assert res.mean_ms < 1.0


def test_records_as_frame_timings():
    r = VirtualRaster(VGA_60)
    clk = RasterClock(VGA_60, clock=lambda: 0)
    for f in range(10):
        clk.add_vblank(r.stamp(f))
    sch = SliceScheduler(clk, "frameslices:4", margin_ns=0, initial_draw_ns=100_000)
    now = r.line_ns(10, 0)
    plan = sch.next_slice(now)
    assert (plan.frame, plan.slice) == (10, 1) and plan.start_ns >= now
    rec = sch.record(plan, plan.start_ns, plan.start_ns + 50_000, pose_ns=plan.start_ns)
    assert not rec.missed and sch.draw_estimate_ns == 50_000
    late = sch.next_slice(plan.start_ns + 50_000)
    rec2 = sch.record(late, late.start_ns, late.deadline_ns + 1, pose_ns=late.start_ns)
    assert rec2.missed and sch.missed == 1
    skip_to = sch.next_slice(r.line_ns(11, 300))  # slices 3 of 10 .. 2 of 11 are skipped
    assert (skip_to.frame, skip_to.slice) == (11, 3) and sch.skipped == 4 and sch.missed == 5
    timings = [x.timing(clk.period_ns) for x in sch.drain()]
    assert sch.records == []
    s = summarize_frames(timings, str(sch.present))
    assert s["frames_presented"] == 2 and s["frames_missed"] == 5  # 4 skipped, not presented
    assert [t.presented for t in timings] == [True, True] + [False] * 4
    assert s["present_mode"] == "frameslices:4"
    assert timings[0].lag_ns == (plan.photon_first_ns + plan.photon_last_ns) // 2 - plan.start_ns
    with pytest.raises(RendererInputError, match="before it starts"):
        sch.record(skip_to, 10, 5)


def test_bench_rows(monkeypatch):
    from latency_lab.bench import live_slices

    monkeypatch.setattr(live_slices, "RATES", (60, 240))
    monkeypatch.setattr(live_slices, "SLICES", (1, 16))
    # the kernel timing is measured for real by the row; a fixed figure keeps the test fast
    monkeypatch.setattr(live_slices, "slice_draw_ns", lambda lines, repeat: 2_000 * lines)
    rows = live_slices.bench_frameslices(quick=True, repeat=1)
    assert [(r["refresh_hz"], r["slices"], r["present"]) for r in rows] == [
        (60, 1, "vsync"), (60, 16, "frameslices:16"), (240, 1, "vsync"),
        (240, 16, "frameslices:16")]
    for r in rows:
        assert {"mean_ms", "p95_ms", "missed_slices", "draw_ms", "overhead_ms"} <= set(r)
        assert r["mean_ms"] > 0 and r["draw_ms"] > 0
    assert "goal_met" in rows[0] and "goal_met" in rows[3] and "goal_met" not in rows[1]
    assert rows[0]["goal_met"] is (rows[0]["mean_ms"] >= 8.0)


def test_a_span_slices_only_the_lines_drawn_and_restart_forgets_the_last_plan():
    r = VirtualRaster(VGA_60)
    clk = RasterClock(VGA_60, clock=lambda: 0)
    for f in range(10):
        clk.add_vblank(r.stamp(f))
    sch = SliceScheduler(clk, "frameslices:3", margin_ns=0, initial_draw_ns=0,
                         span=(100, 400))
    assert sch.bounds == ((100, 200), (200, 300), (300, 400))
    plan = sch.next_slice(r.line_ns(10, 150))
    assert (plan.frame, plan.slice, plan.first_line) == (10, 1, 200)
    assert abs(plan.deadline_ns - r.line_ns(10, 200)) <= 2  # the raster at its first line
    # Much later, after a pause: without restart every slice between is skipped ...
    later = r.line_ns(20, 150)
    sch.next_slice(later)
    assert sch.skipped == 29 and sch.missed == 29
    # ... with restart none is: the next run starts where the raster is.
    sch.restart()
    again = sch.next_slice(r.line_ns(30, 150))
    assert (again.frame, again.slice) == (30, 1) and sch.skipped == 29
    for bad in [(0, 0), (-1, 10), (10, 481), (5.0, 10)]:
        with pytest.raises(RendererInputError, match="span must be"):
            SliceScheduler(clk, "frameslices:3", span=bad)
    with pytest.raises(RendererInputError, match="more slices than the 2 active lines"):
        SliceScheduler(clk, "frameslices:3", span=(10, 12))


def test_a_blocking_swap_is_timed_to_its_submit_and_missed_by_its_return():
    r = VirtualRaster(VGA_60)
    clk = RasterClock(VGA_60, clock=lambda: 0, stamp_line=VGA_60.v_active)
    for f in range(10):
        clk.add_vblank(r.line_ns(f, VGA_60.v_active))
    sch = SliceScheduler(clk, "vsync", margin_ns=0, initial_draw_ns=1_000_000)
    plan = sch.next_slice(r.line_ns(10, 0))
    submit = plan.start_ns + 400_000
    # The swap returns at the blank (on time): the estimate learns the 0.4 ms to the submit.
    rec = sch.record(plan, plan.start_ns, submit, done_ns=plan.deadline_ns)
    assert not rec.missed and sch.draw_estimate_ns == 400_000
    nxt = sch.next_slice(plan.deadline_ns)
    rec = sch.record(nxt, nxt.start_ns, nxt.start_ns + 1, done_ns=nxt.deadline_ns + 1)
    assert rec.missed and sch.draw_estimate_ns == 400_000
