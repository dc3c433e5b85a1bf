"""renderer_sim.raster_clock: refresh period and phase from vblank timestamps, to the ns."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from renderer_sim._errors import RendererError, RendererInputError
from renderer_sim.frameslices import VirtualRaster
from renderer_sim.raster_clock import RasterClock, ScanPosition
from renderer_sim.timing import MODES, VGA_60, VideoMode
from tests.hyp import examples


def vga(hz: int) -> VideoMode:
    """VGA counts (800x525 total) at exactly ``hz``."""
    return VideoMode(f"vga{hz}", 800 * 525 * hz, 640, 16, 96, 48, 480, 10, 2, 33)


def fed(raster: VirtualRaster, frames: range, **kw) -> RasterClock:
    clk = RasterClock(raster.mode, clock=lambda: 0, stamp_line=raster.stamp_line, **kw)
    for f in frames:
        s = raster.stamp(f)
        if s is not None:
            clk.add_vblank(s)
    return clk


def test_exact_timestamps_give_every_line_to_the_ns():
    r = VirtualRaster(VGA_60, t0_ns=123_456_789_012)
    clk = fed(r, range(100))
    assert abs(clk.period_exact_ns - VGA_60.frame_ns) < 0.05  # stamps are floored to the ns
    assert isinstance(clk.period_ns, int) and clk.period_ns == round(VGA_60.frame_ns)
    for f in (99, 100, 101, 150):
        for y in (0, 1, 239, 479, 480, 524):
            got = clk.line_ns(f, y)
            assert isinstance(got, int)
            assert abs(got - r.line_ns(f, y)) <= 1
    assert clk.frames_missed == clk.outliers == clk.refits == 0


def test_position_next_line_and_next_vblank_against_the_raster():
    m = MODES["1080p144"]
    r = VirtualRaster(m, t0_ns=5_000_000_000)
    clk = fed(r, range(70))
    rng = np.random.default_rng(1)
    for t in rng.integers(r.line_ns(70, 0), r.line_ns(90, 0), 200):
        t = int(t)
        p = clk.position(t)
        assert isinstance(p, ScanPosition) and 0 <= p.fraction < 1
        f = r.frame_at(t)
        assert p.frame == f
        # the true line, unless t is within 1 ns of a line boundary
        true_line = next(y for y in range(m.v_total) if r.line_ns(f, y + 1) > t)
        if min(abs(t - r.line_ns(f, true_line)), abs(t - r.line_ns(f, true_line + 1))) > 1:
            assert p.line == true_line
        assert abs(clk.next_vblank_ns(t) - r.next_vblank_ns(t)) <= 1
        nl = clk.next_line_ns(300, t)
        assert nl >= t and nl - t <= clk.period_ns
        assert abs(nl - r.line_ns(clk.position(nl).frame, 300)) <= 1
    assert clk.position() == clk.position(0)  # the injected clock answers "now"


def test_stamp_line_at_the_start_of_the_vertical_blank():
    r = VirtualRaster(VGA_60, t0_ns=10**9, stamp_line=VGA_60.v_active)
    clk = fed(r, range(40))
    assert abs(clk.frame_start_ns(45) - r.frame_start_ns(45)) <= 1
    assert abs(clk.next_vblank_ns(r.line_ns(45, 10)) - r.line_ns(45, 480)) <= 1


@settings(max_examples=examples(30), deadline=None)
@given(hz=st.integers(50, 240), jitter=st.integers(0, 300_000), t0=st.integers(0, 10**15),
       seed=st.integers(0, 2**31), outliers=st.sets(st.integers(5, 95), max_size=3))
def test_jittered_timestamps_with_outliers(hz, jitter, t0, seed, outliers):
    m = vga(hz)
    r = VirtualRaster(m, t0_ns=t0, jitter_ns=jitter, seed=seed)
    clk = RasterClock(m, clock=lambda: 0)
    for f in range(100):
        s = r.stamp(f)
        assert s is not None
        if f in outliers:
            s += m.frame_ticks * 10**9 // m.pixel_clock_hz // 3  # a third of a period late
        clk.add_vblank(s)
    # an outlier is left out of the fit: its frame counts as one whose vblank was missed
    assert clk.outliers == len(outliers) == clk.frames_missed and clk.refits == 0
    tol = jitter + 2  # ten frames past the window, within the timestamps' own jitter
    for f in (100, 101, 110):
        assert abs(clk.frame_start_ns(f) - r.frame_start_ns(f)) <= tol
    assert abs(clk.period_exact_ns - m.frame_ns) <= jitter / 16 + 1


def test_missed_vblanks_count_frames_not_a_longer_period():
    r = VirtualRaster(VGA_60, t0_ns=7, jitter_ns=20_000, dropped={20, 40, 41, 70, 71, 72, 73})
    clk = fed(r, range(120))
    assert clk.frames_missed == 7 and clk.outliers == 0 and clk.refits == 0
    assert abs(clk.period_exact_ns - VGA_60.frame_ns) < 2_000
    t = r.line_ns(121, 100)
    assert clk.position(t).frame == 121
    assert abs(clk.frame_start_ns(121) - r.frame_start_ns(121)) <= 20_000


def test_missed_vblank_first_in_the_stream():
    r = VirtualRaster(VGA_60, dropped={1, 2})
    clk = fed(r, range(10))
    assert clk.frames_missed == 2 and clk.position(r.line_ns(12, 3)).frame == 12


@pytest.mark.parametrize("jitter", [0, 50_000])
def test_rate_change_60_to_144_and_back_refits(jitter):
    m60, m144 = vga(60), vga(144)
    r = VirtualRaster(m60, t0_ns=10**12, jitter_ns=jitter, rate_change=(200, m144))
    clk = RasterClock(m60, clock=lambda: 0)
    for f in range(200 + 100):
        clk.add_vblank(r.stamp(f))
    assert clk.refits == 1 and clk.outliers == 0 and clk.frames_missed == 0
    assert clk.refresh_hz == pytest.approx(144, rel=1e-4 if jitter else 1e-8)
    p = clk.position(r.line_ns(310, 50))
    assert p.frame == 310 and abs(p.line - 50) <= (1 if not jitter else 5)
    assert abs(clk.frame_start_ns(305) - r.frame_start_ns(305)) <= max(jitter, 1)
    # and back down: 144 -> 60 Hz
    r2 = VirtualRaster(m144, t0_ns=0, rate_change=(100, m60))
    clk2 = fed(r2, range(160))
    assert clk2.refits == 1 and clk2.refresh_hz == pytest.approx(60, rel=1e-8)
    assert abs(clk2.frame_start_ns(170) - r2.frame_start_ns(170)) <= 1


def test_starts_at_another_rate_than_the_mode_says():
    r = VirtualRaster(vga(144))
    clk = RasterClock(VGA_60, clock=lambda: 0)  # nominal 59.94 Hz, display really 144 Hz
    for f in range(20):
        clk.add_vblank(r.stamp(f))
    assert clk.refits == 0 and clk.refresh_hz == pytest.approx(144, rel=1e-8)
    assert abs(clk.frame_start_ns(25) - r.frame_start_ns(25)) <= 1


def test_an_hour_of_frames_does_not_drift():
    """216 000 jittered 60 Hz timestamps from t0 = 10**15 ns: every answer stays an integer
    within the jitter of the truth, at the start and the end of the hour alike."""
    m = vga(60)
    n = 60 * 3600
    j = 50_000
    t0 = 10**15
    f = np.arange(n, dtype=np.int64)
    exact = t0 + m.ticks_to_ns(f * m.frame_ticks)
    stamps = exact + np.random.default_rng(3).integers(-j, j + 1, n)
    clk = RasterClock(m, clock=lambda: 0)
    errs = []
    for i, s in enumerate(stamps.tolist()):
        clk.add_vblank(s)
        if i % 20_000 == 19_999 or i == n - 1:
            got = clk.frame_start_ns(i + 1)
            assert isinstance(got, int) and isinstance(clk.period_ns, int)
            errs.append(abs(got - int(t0 + m.ticks_to_ns((i + 1) * m.frame_ticks))))
    assert max(errs) <= j // 2 and clk.frames_missed == 0 and clk.refits == 0
    last = int(t0 + m.ticks_to_ns(n * m.frame_ticks + 240 * m.h_total))
    p = clk.position(last)
    assert p.frame == n and abs(p.line - 240) <= 2


def test_bad_use():
    clk = RasterClock(VGA_60, clock=lambda: 0)
    with pytest.raises(RendererError, match="no fit yet; feed at least 4"):
        clk.position(0)
    for t in (100, 200, 300):
        assert not clk.add_vblank(t)  # held until four agree
    assert clk.add_vblank(400) and clk.period_ns == 100
    with pytest.raises(RendererInputError, match="integer ns"):
        clk.add_vblank(1.5)  # type: ignore[arg-type]
    with pytest.raises(RendererInputError, match="window"):
        RasterClock(VGA_60, window=2)
    with pytest.raises(RendererInputError, match="stamp_line"):
        RasterClock(VGA_60, stamp_line=525)
    with pytest.raises(RendererInputError, match="VideoMode"):
        RasterClock("vga60")  # type: ignore[arg-type]
    assert not clk.add_vblank(400)  # not after the last one: held back
    with pytest.raises(RendererInputError, match="line must be"):
        clk.next_line_ns(525, 0)
