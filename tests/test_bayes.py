"""The Bayesian fits (protocols.bayes): psignifit 4's priors and grid, its threshold(0.707)
and credible interval within 1 ms on recorded data, the posterior against a hand computation,
the interval's width with the data, overdispersion, and degenerate data."""

from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np
import pytest
from hyp import examples
from hypothesis import given, settings
from hypothesis import strategies as st
from scipy import stats

from protocols import ProtocolInputError, psychometric
from protocols.bayes import _mass, _Model, fit_bayes
from protocols.psychometric import link_inverse

DATA = Path(__file__).parent / "data"
REF = json.loads((DATA / "psignifit_fits.json").read_text())
RANGE = tuple(REF["stimulus_range_ms"])
#: psignifit's Weibull is fitted on log stimuli from ln 0.5 ms (the staircase's base step).
WEIBULL_RANGE = (0.5, RANGE[1])


def _fit(d, fn, **kw):
    return fit_bayes(d["levels_ms"], d["n_correct"], n_trials=d["n_trials"], function=fn,
                     stimulus_range=WEIBULL_RANGE if fn == "weibull" else RANGE, **kw)


@pytest.mark.parametrize("fn", ["weibull", "normal"])
def test_matches_psignifit_threshold_and_credible_interval_within_1_ms(fn):
    """Recorded by scripts/psignifit_reference.py (psignifit 4.3, 2AFC, its default
    beta-binomial); the bench row analysis.psignifit checks all 40 datasets. psignifit's
    interval ends beyond the stimulus range (it extrapolates, e.g. to 975 ms on a 100 ms
    range) are compared at the range's end, where fit_bayes reports them."""
    diffs = []
    for d in REF["datasets"][:8]:
        r = d["psignifit"][fn]
        f = _fit(d, fn)
        diffs.append(f.threshold(0.707) - r["threshold_0707_ms"])
        diffs += list(np.subtract(f.ci(0.707), np.clip(r["ci95_0707_ms"], *f.stimulus_range)))
    assert np.abs(diffs).max() < 1.0, diffs


def test_matches_psignifit_binomial_fit_within_1_ms():
    """overdispersion=False against psignifit with eta fixed at 0."""
    for d in REF["datasets"][8:12]:
        for fn in ("weibull", "normal"):
            r = d["psignifit"][fn]["binomial"]
            f = _fit(d, fn, overdispersion=False)
            assert f.params["eta"] == 0.0 and f.grid["eta"].size == 1
            assert abs(f.threshold(0.707) - r["threshold_0707_ms"]) < 1.0
            ref = np.clip(r["ci95_0707_ms"], *f.stimulus_range)
            assert np.abs(np.subtract(f.ci(0.707), ref)).max() < 1.0


def test_the_posterior_of_a_tiny_grid_by_hand():
    """The mass on a 2 x 2 x 3 x 2 grid against scipy's binomial and beta-binomial pmfs times
    the priors and trapezoid weights, normalised (the binomial coefficients cancel)."""
    levels = np.array([4.0, 10.0, 20.0])
    n = np.array([6, 8, 5])
    k = np.array([3, 6, 5])
    r0, r1 = 0.0, 40.0
    cw = float(link_inverse("normal", 0.95) - link_inverse("normal", 0.05))
    model = _Model(1, levels, n, k, 0.5, r0, r1, cw, 0.0)
    etas, lams = np.array([0.0, 0.4]), np.array([0.0, 0.1])
    ms, ws = np.array([5.0, 10.0, 30.0]), np.array([8.0, 20.0])
    mass, i_max = _mass(model, (etas, lams, ms, ws))
    by_hand = np.empty((2, 2, 3, 2))
    for a, eta in enumerate(etas):
        for b, lam in enumerate(lams):
            for c, m in enumerate(ms):
                for e, w in enumerate(ws):
                    psi = 0.5 + (0.5 - lam) * stats.norm.cdf(levels, m, w / cw)
                    if eta == 0:
                        like = np.prod(stats.binom.pmf(k, n, psi))
                    else:
                        nu = 1 / eta ** 2 - 1
                        like = np.prod(stats.betabinom.pmf(k, n, psi * nu, (1 - psi) * nu))
                    prior = (stats.beta.pdf(eta, 1, 10) * stats.beta.pdf(lam, 1, 10)
                             * 1.0 * (1.0 if 0.8 < w < 40 else 0.0))
                    # the threshold prior is flat inside the range; width 1 inside (2 wmin, s)
                    by_hand[a, b, c, e] = like * prior
    wts = np.multiply.outer(np.multiply.outer(np.multiply.outer(
        [0.2, 0.2], [0.05, 0.05]), [2.5, 5.0, 10.0]), [6.0, 6.0])
    by_hand *= wts
    by_hand /= by_hand.sum()
    np.testing.assert_allclose(mass, by_hand, rtol=1e-9, atol=1e-15)
    assert i_max == np.unravel_index(np.argmax(by_hand / wts), by_hand.shape)


def _counts(threshold, n_per_level, lapse=0.02):
    levels = np.arange(2.0, 42.0, 4.0)
    p = psychometric(levels, threshold, 3.5, lapse=lapse)
    n = np.full(levels.size, n_per_level)
    return levels, np.rint(n * p).astype(int), n


def test_the_interval_shrinks_as_one_over_root_n():
    widths = []
    for n in (40, 160, 640):
        lv, k, nn = _counts(15.0, n)
        f = fit_bayes(lv, k, n_trials=nn, stimulus_range=(0.5, 100.0),
                      overdispersion=False)
        lo, hi = f.ci(method="quantile")
        assert lo < 15.0 < hi and abs(f.threshold(estimate="median") - 15.0) < 1.0
        widths.append(hi - lo)
    ratios = np.array(widths[1:]) / np.array(widths[:-1])
    assert np.all((ratios > 0.38) & (ratios < 0.65)), widths  # 1/sqrt(4) = 0.5


def test_flat_data_give_a_wide_interval():
    lv = np.arange(2.0, 42.0, 4.0)
    f = fit_bayes(lv, np.full(lv.size, 6), n_trials=np.full(lv.size, 8),
                  stimulus_range=(0.5, 100.0), function="normal")
    lo, hi = f.ci()
    assert hi - lo > 40.0 and "the credible interval reaches the stimulus range" in f.flags
    lv, k, nn = _counts(15.0, 40)
    steep = fit_bayes(lv, k, n_trials=nn, stimulus_range=(0.5, 100.0))
    assert np.diff(steep.ci()) < 0.5 * (hi - lo)


def _overdispersed(seed, eta=0.3, blocks=4, per_block=10):
    """Blocks whose probability is beta around psi with sd eta*sqrt(psi(1-psi))."""
    rng = np.random.default_rng(seed)
    levels = np.arange(4.0, 40.0, 4.0)
    psi = psychometric(levels, 15.0, 3.5, lapse=0.02)
    nu = 1 / eta ** 2 - 1
    lv, k = [], []
    for _ in range(blocks):
        p = rng.beta(psi * nu, (1 - psi) * nu)
        lv.append(levels)
        k.append(rng.binomial(per_block, p))
    return np.concatenate(lv), np.concatenate(k), np.full(levels.size * blocks, per_block)


def test_overdispersion_widens_the_interval_of_overdispersed_data():
    wider, eta_hat, cover_bb, cover_bin = [], [], 0, 0
    for seed in range(6):
        lv, k, n = _overdispersed(seed)
        bb = fit_bayes(lv, k, n_trials=n, stimulus_range=(0.5, 100.0))
        bi = fit_bayes(lv, k, n_trials=n, stimulus_range=(0.5, 100.0), overdispersion=False)
        a, b = bb.ci(method="quantile"), bi.ci(method="quantile")
        wider.append((a[1] - a[0]) / (b[1] - b[0]))
        values, mass = bb.marginal("eta")
        eta_hat.append(float(values @ mass))  # the posterior mean (the MAP is often 0)
        cover_bb += a[0] <= 15.0 <= a[1]
        cover_bin += b[0] <= 15.0 <= b[1]
    assert np.median(wider) > 1.15 and np.median(eta_hat) > 0.1, (wider, eta_hat)
    assert cover_bb >= cover_bin


def test_binomial_data_give_eta_near_0_and_the_same_result():
    rng = np.random.default_rng(3)
    lv = np.repeat(np.arange(4.0, 40.0, 4.0), 30)
    y = rng.random(lv.size) < psychometric(lv, 15.0, 3.5, lapse=0.02)
    bb = fit_bayes(lv, y, stimulus_range=(0.5, 100.0))
    bi = fit_bayes(lv, y, stimulus_range=(0.5, 100.0), overdispersion=False)
    assert bb.params["eta"] < 0.1
    assert abs(bb.threshold() - bi.threshold()) < 0.3
    assert abs(bb.threshold(estimate="median") - bi.threshold(estimate="median")) < 0.3
    np.testing.assert_allclose(bb.ci(method="quantile"), bi.ci(method="quantile"), atol=0.6)


@settings(max_examples=examples(15), deadline=None)
@given(st.sampled_from(["all correct", "all wrong", "one level"]),
       st.sampled_from(["weibull", "normal"]), st.integers(1, 40), st.integers(1, 5))
def test_degenerate_data_give_finite_flagged_fits(kind, fn, n, nlev):
    lv = np.linspace(5.0, 40.0, 1 if kind == "one level" else nlev)
    nn = np.full(lv.size, n)
    k = {"all correct": nn, "all wrong": np.zeros(lv.size, int),
         "one level": np.full(lv.size, (3 * n) // 4)}[kind]
    f = fit_bayes(lv, k, n_trials=nn, function=fn, stimulus_range=(0.0, 100.0))
    lo, hi = f.stimulus_range
    for est in ("map", "median", "mean"):
        assert lo <= f.threshold(estimate=est) <= hi
    for method in ("psignifit", "quantile"):
        a, b = f.ci(method=method)
        assert lo <= a <= b <= hi and math.isfinite(a) and math.isfinite(b)
    assert math.isclose(f.mass.sum(), 1.0) and np.all(f.mass >= 0)
    if kind == "one level" and lv.size == 1:
        assert any("single level" in g for g in f.flags)
    elif kind != "one level":
        assert any(kind in g for g in f.flags)


def test_bad_input():
    with pytest.raises(ProtocolInputError, match="differ in length"):
        fit_bayes([1.0, 2.0], [1])
    with pytest.raises(ProtocolInputError, match="0/1"):
        fit_bayes([1.0, 2.0], [1, 2])
    with pytest.raises(ProtocolInputError, match="stimulus_range"):
        fit_bayes([], [])
    f = fit_bayes([5.0, 10.0], [1, 1], stimulus_range=(0.0, 50.0))
    with pytest.raises(ProtocolInputError, match="method"):
        f.ci(method="hdi")  # type: ignore[arg-type]
    with pytest.raises(ProtocolInputError, match="estimate"):
        f.threshold(estimate="mode")  # type: ignore[arg-type]


def test_the_bayes_fit_bench_rows():
    from latency_lab.bench.analysis import bench_bayes_fit

    rows = bench_bayes_fit(quick=True)
    assert [r["function"] for r in rows] == ["weibull", "normal"]
    for r in rows:
        assert 0 < r["seconds_fit_and_ci"] < 5 and r["goal_met"] is None
        assert r["ci_low_ms"] <= r["threshold_ms"] <= r["ci_high_ms"]
        assert 8 < r["median_ms"] < 25  # the simulated observer's threshold is 15 ms
