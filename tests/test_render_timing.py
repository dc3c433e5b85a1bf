"""Video timing: exact integer ticks and nanoseconds, presets, bad modes."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st

from renderer_sim.timing import MODES, VGA_60, VGA_60_PAPER, VideoMode, get_mode


def test_vga_presets_match_the_standard_and_the_paper():
    assert (VGA_60.h_total, VGA_60.v_total) == (800, 525)
    assert VGA_60.refresh_hz == pytest.approx(59.9405, abs=1e-4)
    assert VGA_60_PAPER.pixel_clock_hz == 25_000_000
    assert VGA_60_PAPER.refresh_hz == pytest.approx(25e6 / 420_000)
    for name in ("1080p60", "1080p144", "1080p240"):
        m = get_mode(name)
        assert (m.h_active, m.v_active) == (1920, 1080)
        assert m.refresh_hz == pytest.approx(float(name.split("p")[1]), rel=1e-12)


@given(mode=st.sampled_from(sorted(MODES)), ticks=st.integers(-(2**45), 2**50))
def test_ticks_to_ns_is_the_exact_integer_floor(mode, ticks):
    m = MODES[mode]
    got = int(m.ticks_to_ns(np.array([ticks]))[0])
    assert got == ticks * 10**9 // m.pixel_clock_hz  # Python ints: arbitrary precision
    back = int(m.ns_to_ticks(np.array([got]))[0])
    assert back == got * m.pixel_clock_hz // 10**9


def test_eight_hours_of_ticks_stay_exact():
    m = VGA_60
    frames = 8 * 3600 * 60  # ~ 8 h of frames
    tick = int(m.pixel_tick(frames, 479, 639))
    assert tick == ((frames * 525 + 479) * 800 + 639)
    assert int(m.ticks_to_ns(tick)) == tick * 10**9 // 25_175_000
    # Consecutive pixels 8 hours in are still 39 or 40 ns apart, never merged or skipped.
    t = m.ticks_to_ns(m.pixel_tick(frames, 100, np.arange(640)))
    assert set(np.diff(t).tolist()) <= {39, 40}


def test_hsync_latch_precedes_each_line_by_sync_and_back_porch():
    lines = np.arange(480)
    lead = VGA_60.line_start_tick(3, lines) - VGA_60.hsync_tick(3, lines)
    np.testing.assert_array_equal(lead, 96 + 48)
    # Line 0's latch lies in the previous frame's vertical blanking.
    assert VGA_60.hsync_tick(3, 0) < VGA_60.line_start_tick(3, 0) <= VGA_60.frame_ticks * 3


@pytest.mark.parametrize(("kw", "field"), [
    ({"h_active": 0}, "h_active"), ({"h_front": -1}, "h_front"), ({"v_sync": 0}, "v_sync"),
    ({"pixel_clock_hz": 25}, "refresh"), ({"h_active": 1.5}, "h_active"),
])
def test_impossible_modes_name_the_field(kw, field):
    args = dict(name="x", pixel_clock_hz=25_175_000, h_active=640, h_front=16, h_sync=96,
                h_back=48, v_active=480, v_front=10, v_sync=2, v_back=33)
    args.update(kw)
    with pytest.raises(ValueError, match=field):
        VideoMode(**args)
    with pytest.raises(ValueError, match="presets: vga60"):
        get_mode("720p")
