"""Fit speed (issue 15, "Fits stay fast on large datasets"): the ML optimiser stops when a
step-like fit crawls (protocols._fitcore STALL_GAIN), instead of running to its cap."""

from __future__ import annotations

import numpy as np

from protocols import fit_psychometric
from protocols._fitcore import CODES, STALL_GAIN, fit_one
from protocols.psychometric import to_u


def test_a_crawling_refit_stops_near_its_optimum():
    # A 100-trial dataset whose fit has its slope at the upper bound (a step function), and
    # a bootstrap-like sample of it: Fisher scoring crept along for > 200 iterations.
    # (bench analysis.fit_scaling's 100-trial dataset).
    rng = np.random.default_rng(8)
    levels = np.arange(2.0, 62.0, 4.0)
    x = rng.choice(levels, 100)
    y = rng.random(100) < 0.5 + 0.48 * (1 - np.exp(-((x / 15.0) ** 3.5)))
    fit = fit_psychometric(x, y, stimulus_range=(0, 100))
    assert abs(fit.params["slope"] - 30.0) < 1e-9  # at its bound
    n = fit.n_trials
    k = np.array([4, 1, 7, 1, 7, 12, 10, 2, 5, 7, 4, 3, 4, 8, 7])
    u = to_u("weibull", fit.levels)
    start = fit._theta()  # the estimate it refits from
    th = start.copy()
    f, its, status = fit_one(CODES["weibull"], u, n, k, 0.5, fit.p_threshold, fit._lo,
                             fit._hi, th, 200)
    ref = start.copy()
    f_ref, _, _ = fit_one(CODES["weibull"], u, n, k, 0.5, fit.p_threshold, fit._lo, fit._hi,
                          ref, 5000)
    assert status == 0 and its < 100, its
    assert 0 <= f - f_ref < 100 * STALL_GAIN
    assert abs(np.exp(th[0]) - np.exp(ref[0])) < 0.05  # ms
