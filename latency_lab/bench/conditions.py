"""Benchmark of the comparison between conditions (``bench --only analysis.conditions``).

``analysis.conditions``
    Simulated two-condition studies: each participant (drawn as the demo's:
    :func:`protocols.draw_participants`) runs the default design's two staircases (starts 40
    and 0 ms) in each condition, with condition B's threshold ``effect_ms`` above A's; each
    condition's trials are pooled into counts and compared with
    :func:`analysis.compare.compare_conditions` (B bootstrap data sets per test). A row per
    effect: the share of participants whose test rejects at 5 % (``rate_threshold`` for the
    shared-threshold test, ``rate_threshold_slope``, and the chi-square approximation's
    ``rate_chi2_threshold`` for reference), with its binomial standard error. At no
    difference that share is the false-positive rate (goal: 5 % +/- 2 %, with enough
    participants that the standard error is under 1 %); at 5 ms it is the test's power for
    one participant. Staircases in one session are independent given the observer, so each
    is run alone (:func:`protocols.validate.run_staircase`): the same data as interleaved.
    The bootstrap runs the staircases again (``procedures=``, as ``analyze`` does);
    ``rate_threshold_levels_resampled`` is the rate of the same test with the data sets
    drawn at the logged levels instead, which is too high for staircase data
    (:mod:`analysis.compare`, "Resampling").
"""

from __future__ import annotations

import math
import time
from typing import Any

import numpy as np

from analysis.compare import compare_conditions, counts
from protocols import StudyConfig, draw_participants
from protocols.validate import grid_observer, run_staircase

__all__ = ["bench_conditions"]


def _condition(cfgs: list[Any], threshold_ms: float, slope: float, lapse: float,
               rng: np.random.Generator) -> tuple[np.ndarray, np.ndarray]:
    p = grid_observer(threshold_ms, slope, lapse=lapse)
    levels: list[float] = []
    correct: list[float] = []
    for cfg in cfgs:
        for rec in run_staircase(cfg, p, rng).history:
            levels.append(rec.level_ms)
            correct.append(float(rec.correct))
    return np.asarray(levels), np.asarray(correct)


def simulate_comparisons(n: int, effect_ms: float, *, n_boot: int, seed: int = 0
                         ) -> dict[str, Any]:
    """``n`` simulated participants' comparisons at a true difference of ``effect_ms``."""
    study = StudyConfig()
    cfgs = list(study.staircases)
    rng = np.random.default_rng([seed, 5, int(effect_ms * 1000)])
    people = draw_participants(n, seed=seed + 1)
    p_thr, p_both, p_chi, p_lev = [], [], [], []
    diffs = []
    t0 = time.perf_counter()
    for i, who in enumerate(people):
        a = counts(*_condition(cfgs, who.threshold_ms, who.slope, who.lapse, rng))
        b = counts(*_condition(cfgs, who.threshold_ms + effect_ms, who.slope, who.lapse, rng))
        c = compare_conditions(a, b, stimulus_range=study.stimulus_range_ms, n_boot=n_boot,
                               seed=seed * 100_003 + i, ci_boot=20, expanded=False,
                               procedures=(cfgs, cfgs))
        lev = compare_conditions(a, b, stimulus_range=study.stimulus_range_ms, n_boot=n_boot,
                                 seed=seed * 100_003 + i, ci_boot=20, expanded=False,
                                 fits=(c.fit_a, c.fit_b))
        p_lev.append(lev.tests["threshold"].p_bootstrap)
        p_thr.append(c.tests["threshold"].p_bootstrap)
        p_both.append(c.tests["threshold+slope"].p_bootstrap)
        p_chi.append(c.tests["threshold"].p_chi2)
        diffs.append(c.difference_ms)
    secs = time.perf_counter() - t0

    def rate(ps: list[float]) -> float:
        return float(np.mean(np.asarray(ps) <= 0.05))

    r = rate(p_thr)
    return {"rate_threshold": r, "se": math.sqrt(max(r * (1 - r), 0.05 * 0.95) / n),
            "rate_threshold_slope": rate(p_both), "rate_chi2_threshold": rate(p_chi),
            "rate_threshold_levels_resampled": rate(p_lev),
            "mean_difference_ms": float(np.mean(diffs)),
            "sd_difference_ms": float(np.std(diffs, ddof=1)) if n > 1 else None,
            "seconds": secs, "seconds_per_comparison": secs / max(n, 1)}


def bench_conditions(*, quick: bool = False, repeat: int = 1) -> list[dict[str, Any]]:
    """The false-positive rate at no difference and the power at 5 ms (see the module)."""
    n_boot = 50 if quick else 100
    rows = []
    for effect, n in ((0.0, 100 if quick else 600), (5.0, 60 if quick else 300)):
        r = simulate_comparisons(n, effect, n_boot=n_boot, seed=11)
        row: dict[str, Any] = {"effect_ms": effect, "participants": n, "n_boot": n_boot,
                               **{k: (round(v, 4) if isinstance(v, float) else v)
                                  for k, v in r.items()}}
        if effect == 0.0:
            row["measures"] = "false-positive rate"
            row["goal_rate_5pct_pm_2pct_met"] = abs(r["rate_threshold"] - 0.05) <= 0.02
        else:
            row["measures"] = "power (one participant, alpha 0.05)"
        rows.append(row)
    return rows
