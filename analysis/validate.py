"""Validation of the fits by simulation: interval coverage, and the cost of bootstrap precision.

:func:`simulate_staircases` runs a study design against a simulated observer in memory (the
same :class:`protocols.Staircase` as real sessions); :func:`ci_coverage` fits many such
datasets and counts how often each kind of 95 % interval covers the observer's true
threshold; :func:`bootstrap_cost` measures the run time of an interval against its Monte Carlo
error for several bootstrap counts. ``latency-lab bench --only analysis.coverage`` and
``--only analysis.bootstrap_cost`` print them.
"""

from __future__ import annotations

import time
from collections.abc import Sequence
from typing import Any, Literal

import numpy as np

from analysis._errors import AnalysisInputError
from protocols import StudyConfig, fit_psychometric
from protocols.psi import procedure_from_config
from protocols.psychometric import Function
from protocols.staircase import StaircaseConfig
from protocols.validate import grid_observer, run_staircase

__all__ = ["INTERVAL_KINDS", "bootstrap_cost", "ci_coverage", "simulate_staircases"]

IntervalKind = Literal["expanded", "parametric", "nonparametric"]
#: The intervals :func:`ci_coverage` can count: the default (expanded parametric), the plain
#: parametric percentile interval and the non-parametric one.
INTERVAL_KINDS: tuple[IntervalKind, ...] = ("expanded", "parametric", "nonparametric")


def simulate_staircases(study: StudyConfig, threshold_ms: float, slope: float, lapse: float,
                        rng: np.random.Generator, *, function: Function = "weibull"
                        ) -> tuple[np.ndarray, np.ndarray]:
    """Levels and responses of one simulated session's staircases (run one after another)."""
    p_correct = grid_observer(threshold_ms, slope, lapse=lapse, function=function)
    trials = []
    for cfg in study.staircases:
        if isinstance(cfg, StaircaseConfig):
            trials += run_staircase(cfg, p_correct, rng).history
            continue
        s = procedure_from_config(cfg)  # a psi procedure: one draw per trial, as run_staircase
        while not s.finished:
            s.update(bool(rng.random() < p_correct(s.level)))
        trials += s.history
    return np.array([r.level_ms for r in trials]), np.array([r.correct for r in trials])


def ci_coverage(n_datasets: int = 500, *, study: StudyConfig | None = None,
                threshold_ms: float = 15.0, sd_ms: float = 3.1, slope: float = 3.5,
                lapse: float = 0.02, n_boot: int = 1000, level: float = 0.95,
                seed: int = 0, kinds: Sequence[IntervalKind] = INTERVAL_KINDS
                ) -> dict[str, Any]:
    """How often each interval covers the true threshold, over simulated datasets.

    Each dataset's observer has a threshold drawn from N(``threshold_ms``, ``sd_ms``) (at
    least 2 ms), a Weibull slope and a lapse rate; the fit has its defaults (Weibull, lapse
    free in [0, 0.06], threshold at 70.7 %). ``kinds`` picks the intervals (default all of
    :data:`INTERVAL_KINDS`); each costs ``n_boot`` refits per dataset, the expanded one
    ``3 * n_boot`` (it includes the parametric one's).

    Returns
    -------
    dict
        ``coverage_expanded`` (the default interval), ``coverage_parametric`` (plain
        percentile), ``coverage_nonparametric`` (those of ``kinds``), ``bias_ms``,
        ``rmse_ms``, the median widths, ``datasets``, ``seconds``.
    """
    unknown = [k for k in kinds if k not in INTERVAL_KINDS]
    if unknown or not kinds:
        raise AnalysisInputError(f"kinds must name some of {', '.join(INTERVAL_KINDS)}, got "
                                 f"{list(kinds)!r}")
    study = study or StudyConfig()
    rng = np.random.default_rng([seed, 77])
    hits = dict.fromkeys(kinds, 0)
    widths: dict[str, list[float]] = {k: [] for k in hits}
    err = []
    t0 = time.perf_counter()
    for i in range(n_datasets):
        th = max(2.0, float(rng.normal(threshold_ms, sd_ms)))
        x, y = simulate_staircases(study, th, slope, lapse, rng)
        f = fit_psychometric(x, y, stimulus_range=study.stimulus_range_ms, n_boot=n_boot,
                             seed=seed + i)
        err.append(f.threshold() - th)
        for kind in hits:
            lo, hi = (f.ci(level=level, kind="nonparametric") if kind == "nonparametric"
                      else f.ci(level=level, expanded=kind == "expanded"))
            hits[kind] += lo <= th <= hi
            widths[kind].append(hi - lo)
    e = np.array(err)
    out: dict[str, Any] = {f"coverage_{k}": v / n_datasets for k, v in hits.items()}
    out.update({f"median_width_{k}_ms": float(np.median(v)) for k, v in widths.items()})
    out.update(bias_ms=float(e.mean()), rmse_ms=float(np.sqrt((e**2).mean())),
               datasets=n_datasets, level=level, n_boot=n_boot,
               seconds=time.perf_counter() - t0)
    return out


def bootstrap_cost(counts: tuple[int, ...] = (100, 300, 1000, 3000), *, datasets: int = 3,
                   replicates: int = 10, reference: int = 20000, seed: int = 0,
                   study: StudyConfig | None = None) -> list[dict[str, Any]]:
    """Run time of the default interval against its Monte Carlo error, per bootstrap count.

    For each of ``datasets`` simulated sessions, the interval is computed ``replicates`` times
    with different bootstrap seeds at each count, and once with ``reference`` samples; the
    error is the RMS difference of the interval's ends from the reference's.
    """
    study = study or StudyConfig()
    rng = np.random.default_rng([seed, 78])
    data = [simulate_staircases(study, 15.0, 3.5, 0.02, rng) for _ in range(datasets)]
    refs = []
    for d, (x, y) in enumerate(data):
        f = fit_psychometric(x, y, stimulus_range=study.stimulus_range_ms, n_boot=reference,
                             seed=10_000 + d)
        refs.append(np.array(f.ci()))
    rows = []
    for n in counts:
        sq = []
        times = []
        for d, (x, y) in enumerate(data):
            for r in range(replicates):
                t0 = time.perf_counter()
                f = fit_psychometric(x, y, stimulus_range=study.stimulus_range_ms, n_boot=n,
                                     seed=1000 * d + r)
                ci = np.array(f.ci())
                times.append(time.perf_counter() - t0)
                sq.append(((ci - refs[d]) ** 2).mean())
        rows.append({"n_boot": n, "seconds_median": float(np.median(times)),
                     "ci_error_ms": float(np.sqrt(np.mean(sq))),
                     "datasets": datasets, "replicates": replicates, "reference": reference})
    return rows
