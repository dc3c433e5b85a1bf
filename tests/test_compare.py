"""analysis.compare: the likelihood-ratio test of a shared threshold (and slope) between two
conditions, its parametric-bootstrap p-value, and the effect sizes."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from scipy import stats

from analysis import AnalysisError
from analysis.compare import Counts, compare_conditions, counts, paired_difference
from protocols.psychometric import psychometric
from tests.hyp import examples

LEVELS = np.array([0.0, 5, 10, 15, 20, 30, 40, 60])
N = np.full(LEVELS.size, 30)
RANGE = (0.0, 100.0)


def _counts(rng: np.random.Generator, t: float, slope: float = 3.0,
            n: np.ndarray = N) -> Counts:
    return Counts(LEVELS, n, rng.binomial(n, psychometric(LEVELS, t, slope)))


def test_identical_data_give_no_evidence():
    a = _counts(np.random.default_rng(1), 15.0)
    c = compare_conditions(a, a, stimulus_range=RANGE, n_boot=50)
    for name in ("threshold", "threshold+slope"):
        t = c.tests[name]
        assert t.lr == pytest.approx(0.0, abs=1e-6)
        assert t.p_bootstrap > 0.5
        assert t.p_chi2 > 0.99
    assert c.tests["threshold"].df == 1 and c.tests["threshold+slope"].df == 2
    assert c.difference_ms == pytest.approx(0.0)
    assert c.ci_ms[0] < 0 < c.ci_ms[1]


def test_very_different_thresholds_give_the_smallest_p():
    rng = np.random.default_rng(2)
    b = 40
    c = compare_conditions(_counts(rng, 5.0), _counts(rng, 50.0), stimulus_range=RANGE,
                           n_boot=b)
    for t in c.tests.values():
        assert t.p_bootstrap == pytest.approx(1 / (1 + b))
        assert t.lr > 20
    assert 30 < c.difference_ms < 60
    assert 0 < c.ci_ms[0] < c.difference_ms < c.ci_ms[1]
    row = c.row()
    assert row["p_boot_threshold"] == pytest.approx(1 / (1 + b))
    assert row["df_threshold_slope"] == 2 and row["n_boot"] == b


def test_the_lesser_models_share_what_they_say():
    rng = np.random.default_rng(3)
    c = compare_conditions(_counts(rng, 10.0, 2.0), _counts(rng, 20.0, 5.0),
                           stimulus_range=RANGE, n_boot=10)
    thr = c.tests["threshold"].null_params
    both = c.tests["threshold+slope"].null_params
    assert 10 < thr["threshold"] < 20
    assert thr["slope_a"] != pytest.approx(thr["slope_b"])
    assert both["slope_a"] == pytest.approx(both["slope_b"])
    # the slope test nests the threshold one: sharing more fits no better
    assert c.tests["threshold+slope"].lr >= c.tests["threshold"].lr - 1e-6


@settings(max_examples=examples(25), deadline=None)
@given(ta=st.floats(2, 80), tb=st.floats(2, 80), sa=st.floats(0.8, 8),
       seed=st.integers(0, 2**31), n=st.integers(1, 20))
def test_lr_is_never_negative(ta, tb, sa, seed, n):
    rng = np.random.default_rng(seed)
    nn = np.full(LEVELS.size, n)
    c = compare_conditions(_counts(rng, ta, sa, nn), _counts(rng, tb, 3.0, nn),
                           stimulus_range=RANGE, n_boot=5, ci_boot=10, expanded=False)
    for t in c.tests.values():
        assert t.lr >= 0 and (t.lr_boot >= 0).all()
        assert 1 / 6 - 1e-12 <= t.p_bootstrap <= 1
        assert math.isfinite(t.lr)


def test_p_values_are_uniform_under_the_null():
    """The false-positive rate at 5 % over 150 data sets of no difference (2.4 s here)."""
    rng = np.random.default_rng(4)
    ps = np.array([compare_conditions(_counts(rng, 15.0), _counts(rng, 15.0),
                                      stimulus_range=RANGE, n_boot=60, ci_boot=10,
                                      expanded=False, tests=("threshold",)
                                      ).tests["threshold"].p_bootstrap for _ in range(150)])
    rate = float((ps <= 0.05).mean())
    # 7.5 expected; binomial(150, 0.05) lies in [2, 14] with 99.7 %
    assert 2 / 150 <= rate <= 14 / 150
    assert stats.kstest(ps, "uniform").pvalue > 0.001


def test_counts_and_bad_input():
    c = counts([5, 5, 10, 10, 10], [1, 0, 1, 1, 0])
    assert c.levels.tolist() == [5, 10] and c.n_trials.tolist() == [2, 3]
    assert c.n_correct.tolist() == [1, 2]
    with pytest.raises(AnalysisError, match="n_correct"):
        Counts(np.array([1.0]), np.array([2]), np.array([3]))
    a = _counts(np.random.default_rng(5), 15.0)
    with pytest.raises(ValueError, match="test 'lapse'"):
        compare_conditions(a, a, tests=("lapse",))
    with pytest.raises(ValueError, match="no trials"):
        compare_conditions(a, Counts(LEVELS, np.zeros(LEVELS.size), np.zeros(LEVELS.size)))


def test_paired_difference_and_cohens_dz():
    d = np.array([3.0, 5.0, 4.0, 6.5, 2.0, 5.5])
    g = paired_difference(d)
    t = stats.ttest_1samp(d, 0.0)
    assert g["p_t"] == pytest.approx(t.pvalue)
    assert g["d_z"] == pytest.approx(d.mean() / d.std(ddof=1))
    assert g["d_z_ci_low"] < g["d_z"] < g["d_z_ci_high"]
    # the noncentral-t interval: at its ends the observed t is the 97.5 / 2.5 % quantile
    tt = g["d_z"] * math.sqrt(d.size)
    assert stats.nct.cdf(tt, d.size - 1, g["d_z_ci_low"] * math.sqrt(d.size)) == \
        pytest.approx(0.975, abs=1e-6)
    lo, hi = stats.t.interval(0.95, d.size - 1, d.mean(), stats.sem(d))
    assert (g["ci_low_ms"], g["ci_high_ms"]) == (pytest.approx(lo), pytest.approx(hi))
    one = paired_difference([2.0])
    assert one["mean_ms"] == 2.0 and one["sd_ms"] is None and one["d_z"] is None
    assert "one participant" in one["flags"]
    assert paired_difference([])["mean_ms"] is None


def test_the_bench_row_is_registered_and_measures_rates():
    from latency_lab.bench.conditions import simulate_comparisons
    from latency_lab.commands.bench import BENCHMARKS

    assert "analysis.conditions" in BENCHMARKS
    r = simulate_comparisons(12, 30.0, n_boot=20, seed=1)
    assert r["rate_threshold"] > 0.5  # 30 ms apart: nearly every participant rejects
    assert 20 < r["mean_difference_ms"] < 40
    for k in ("rate_threshold_slope", "rate_chi2_threshold", "se", "seconds"):
        assert math.isfinite(r[k]), k


def test_procedure_resampling_runs_the_staircases_again_under_the_lesser_model():
    from analysis.compare import _rerun
    from protocols import StaircaseConfig

    cfgs = [StaircaseConfig(start_ms=40.0, n_reversals=None, n_trials=25),
            StaircaseConfig(start_ms=0.0, n_reversals=None, n_trials=15)]
    u, n_rows, k_rows = _rerun(cfgs, 15.0, 3.5, 0.02, "weibull", 0.5, 2 ** -0.5, 40,
                               np.random.default_rng(3))
    assert (n_rows.sum(axis=1) == 40).all()  # every run: both staircases to their end
    assert ((k_rows >= 0) & (k_rows <= n_rows)).all()
    levels = np.exp(u[np.isfinite(u)])
    assert np.allclose(levels * 2, np.round(levels * 2))  # on the 0.5 ms grid
    assert len({tuple(r) for r in n_rows}) > 10  # the levels differ from run to run
    # staircase data compared with itself: no evidence of a difference either way
    rng = np.random.default_rng(4)
    from latency_lab.bench.conditions import _condition
    a = counts(*_condition(cfgs, 15.0, 3.5, 0.02, rng))
    c = compare_conditions(a, a, stimulus_range=RANGE, n_boot=30, procedures=(cfgs, cfgs))
    assert c.resampling == "procedure" and c.tests["threshold"].p_bootstrap > 0.5
    assert compare_conditions(a, a, stimulus_range=RANGE, n_boot=30).resampling == "levels"
