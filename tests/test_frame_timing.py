"""renderer_sim.frame_timing: an interval's frame records into the trial log's figures."""

from __future__ import annotations

import pytest

from renderer_sim.frame_timing import FrameTiming, summarize_frames


def test_summary_of_known_records():
    recs = [FrameTiming(t_present_ns=i * 16_666_667, lag_ns=lag, missed=(i == 2))
            for i, lag in enumerate([10_000_000, 12_000_000, 30_000_000, None, 11_000_000])]
    s = summarize_frames(recs, "vsync")
    assert s["frames_presented"] == 5 and s["frames_missed"] == 1
    assert s["present_lag_median_ms"] == pytest.approx(11.5)  # of 10, 11, 12, 30
    assert s["present_lag_p95_ms"] == pytest.approx(12 + 0.85 * 18)  # numpy's linear rule
    assert s["present_mode"] == "vsync"
    empty = summarize_frames([], "frameslices:16")
    assert empty == {"frames_presented": 0, "frames_missed": 0, "present_lag_median_ms": None,
                     "present_lag_p95_ms": None, "present_mode": "frameslices:16"}
    with pytest.raises(ValueError, match="present mode"):
        summarize_frames(recs, "")
