"""The protocols.efficiency bench row: registered, its rows, and its interpolation."""

from __future__ import annotations

import pytest

from latency_lab.bench.protocols import efficiency, trials_for_halfwidth
from latency_lab.commands.bench import BENCHMARKS, PLOTS, select_benchmarks


def test_registered_in_the_bench():
    assert "protocols.efficiency" in BENCHMARKS
    assert "protocols.efficiency" in select_benchmarks(["protocols"])
    assert "protocols.efficiency" in PLOTS


def test_rows_per_method_and_trial_count():
    rows = efficiency((20, 30), runs=4, seed=1, fit_ci=False, n_boot=50)
    assert [(r["method"], r["trials"]) for r in rows] == [
        (m, n) for n in (20, 30) for m in ("staircase_reversals", "staircase_fit", "psi")]
    for r in rows:
        assert r["runs"] == 4
        assert r["sd_ms"] is None or r["halfwidth95_ms"] == pytest.approx(1.96 * r["sd_ms"],
                                                                          abs=2e-3)
    psi = [r for r in rows if r["method"] == "psi"]
    assert all(r["ms_per_trial"] > 0 and r["reported_ci_coverage"] is not None for r in psi)


def test_trials_for_halfwidth_interpolates_log_log():
    rows = [{"method": "m", "trials": n, "halfwidth95_ms": h}
            for n, h in ((40, 6.0), (160, 3.0 / 1.0), (80, 4.0))]
    assert trials_for_halfwidth(rows, "m", 3.0) == 160.0
    # halfway in log between 40 (6 ms) and 80 (4 ms): h = sqrt(24)
    assert trials_for_halfwidth(rows, "m", 24 ** 0.5) == pytest.approx(56.6, abs=0.1)
    assert trials_for_halfwidth(rows, "m", 2.0) is None
    assert trials_for_halfwidth(rows, "m", 7.0) == 40.0


def test_trials_for_halfwidth_reads_the_reported_intervals_too():
    rows = [{"method": "m", "trials": n, "halfwidth95_ms": 1.0, "reported_ci_halfwidth_ms": h}
            for n, h in ((40, 6.0), (80, 4.0), (160, 3.0))]
    assert trials_for_halfwidth(rows, "m", 3.0, key="reported_ci_halfwidth_ms") == 160.0
    assert trials_for_halfwidth(rows, "m", 3.0) == 40.0  # the spread: there already
    rows.append({"method": "r", "trials": 40, "halfwidth95_ms": 2.0,
                 "reported_ci_halfwidth_ms": None})  # reversal averages report no interval
    assert trials_for_halfwidth(rows, "r", 3.0, key="reported_ci_halfwidth_ms") is None
