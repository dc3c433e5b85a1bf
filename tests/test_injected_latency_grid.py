"""The injected latency is exactly the nominal one on the whole default staircase grid (issue
13: sample-and-hold on the 5 kHz grid made every odd multiple of 0.1 ms 0.1 ms long, 7.5 ms
came out as 7.6 ms). The expected values come from the grid alone, not from the code."""

from __future__ import annotations

import numpy as np
import pytest

from latency_lab.pipeline import EyeTrack, default_renderer, interval_timelines
from protocols.config import DEFAULT_STAIRCASE

URL = "synthetic://sway?amplitude_m=0.15&freq_hz=0.5&rate_hz=5000&duration_s=2"


def _grid_ns() -> list[int]:
    c = DEFAULT_STAIRCASE
    n = round((c.ceiling_ms - c.floor_ms) / c.base_step_ms)
    return [round((c.floor_ms + k * c.base_step_ms) * 1e6) for k in range(n + 1)]


@pytest.fixture(scope="module")
def track():
    return EyeTrack.from_source(URL)


def test_every_level_of_the_default_grid_delays_the_pose_by_exactly_its_latency(track):
    grid = _grid_ns()
    assert len(grid) == 201 and grid[15] == 7_500_000 and grid[-1] == 100_000_000
    n, start = 500, 600  # 0.1 s of samples, after a pre-roll longer than the largest level
    for lat in grid:
        delayed, _truth, _ = interval_timelines(track, start, n, lat, pre=start)
        # The pose shown at query time t is the head's at t - L exactly: its time, and the
        # pose itself (the true path between two samples is the straight line between them).
        assert np.array_equal(delayed.sample_t_ns, delayed.t_ns - lat), lat
        k, rem = divmod(lat, 200_000)
        t0 = track.t_ns[start] - track.t_ns[start]
        assert t0 == 0
        i = np.arange(start, start + n) - k
        want = track.left_m[i] if rem == 0 else (
            track.left_m[i - 1] + (track.left_m[i] - track.left_m[i - 1]) * (1 - rem / 2e5))
        np.testing.assert_allclose(delayed.left_m, want, rtol=0, atol=1e-12)


@pytest.mark.parametrize("lat_ms", [0.5, 7.5, 15.5, 99.5, 8.0])
def test_the_renderer_measures_the_nominal_latency_above_the_reference(track, lat_ms):
    r = default_renderer()
    n, start = 5000, 600  # one second: whole frames

    def measured(lat_ns: int) -> float:
        delayed, truth, _ = interval_timelines(track, start, n, lat_ns, pre=start)
        met = r.metrics(delayed, range(50), truth=truth)
        return r.run_summary(met)["latency_mean_ms"]

    assert measured(round(lat_ms * 1e6)) - measured(0) == pytest.approx(lat_ms, abs=1e-6)
