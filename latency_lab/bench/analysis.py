"""Benchmarks of the fits and the analysis (``latency-lab bench --only analysis.*``).

``analysis.fit``
    One participant's fit plus its default 95 % interval (the expanded parametric bootstrap,
    1000 samples per set) on a simulated session of the default design, per function; the
    goal is at most 0.2 s. Alongside, the plain 1000-sample parametric interval, and the
    ratio to psignifit 4's time for one fit of the same kind of data (live when psignifit
    is installed, else the time recorded by ``scripts/psignifit_reference.py``).
``analysis.fit_scaling``
    Fit plus interval on 100, 1,000 and 10,000 trials (a 2IFC Weibull observer on 15 levels):
    the default (expanded parametric) interval and the non-parametric one, each drawn from
    the binomial counts per level, so neither grows with the trials; psignifit 4's one fit
    of the same data beside them where it is installed (goal: at least 30x faster in every
    row).
``analysis.psignifit``
    Agreement with psignifit 4's ``threshold(0.707)`` on the recorded reference datasets
    (``tests/data/psignifit_fits.json``): the largest and median differences per function;
    the goal is within 1 ms. Rows ``method=ml`` are the ML fit; ``method=bayes`` (psignifit's
    default beta-binomial) and ``bayes_binomial`` (eta fixed at 0) are
    :func:`protocols.bayes.fit_bayes` against psignifit's threshold and the ends of its 95 %
    credible interval (``ci_max_abs_diff_ms``; ends psignifit puts past the stimulus range
    are compared at the range's end, ``ci_ends_beyond_range`` counts them).
``analysis.bayes_fit``
    One participant's Bayesian fit (:func:`protocols.bayes.fit_bayes`, its MAP threshold,
    posterior median and credible interval) on the session of ``analysis.fit``, against
    psignifit 4's one fit of the same data (live where installed, else as recorded); the goal
    is at most 0.2 s and at least 10x faster than psignifit.
``analysis.coverage``
    Over 500 simulated datasets (60 with ``--quick``), how often each 95 % interval covers
    the true threshold; the goal for the default interval is 92-98 %.
``analysis.bootstrap_cost``
    Run time against CI error (RMS distance of the interval's ends from a 20 000-sample
    reference) for 100, 300, 1000 and 3000 bootstrap samples.
``analysis.report``
    ``analyze`` of a simulated study of 12 participants: fits, figures, reports, export.
``simulate.scaling``
    One sweep of 8 simulated sessions (the whole pipeline each) on a dask LocalCluster of 1,
    2, ... worker processes: seconds and the speed-up over one worker.
"""

from __future__ import annotations

import importlib.util
import json
import os
import statistics
import tempfile
import time
import warnings
from pathlib import Path
from typing import Any

import numpy as np

from analysis import AnalysisOptions, analyze
from analysis.validate import bootstrap_cost, ci_coverage, simulate_staircases
from latency_lab._version import __version__
from latency_lab.sweep import parse_grid, run_sweep
from protocols import StudyConfig, fit_psychometric, simulate_study
from protocols.bayes import fit_bayes

__all__ = ["bench_bayes_fit", "bench_bootstrap_cost", "bench_coverage", "bench_fit",
           "bench_psignifit",
           "bench_report", "bench_sweep_scaling"]

_REF = Path(__file__).resolve().parents[2] / "tests" / "data" / "psignifit_fits.json"
FIT_GOAL_S = 0.2


def _reference() -> dict[str, Any] | None:
    try:
        return json.loads(_REF.read_text())
    except (OSError, ValueError):
        return None


def _psignifit_seconds(fn: str, data: dict[str, Any], repeat: int) -> tuple[float | None, str]:
    """psignifit's time for one fit: live (median of runs) if it is installed, else recorded."""
    try:
        # Optional, and not a dependency: the figure recorded in the reference file serves.
        import psignifit  # type: ignore[import-not-found]
    except ImportError:
        ref = _reference()
        if not ref:
            return None, "unavailable"
        key = "weibull" if fn == "weibull" else "normal"
        secs = [d["psignifit"][key]["seconds"] for d in ref["datasets"]]
        return (float(statistics.median(secs)),
                f"recorded by scripts/psignifit_reference.py ({key})")
    arr = np.column_stack([data["levels_ms"], data["n_correct"], data["n_trials"]])
    if fn == "weibull":
        arr = arr[arr[:, 0] > 0]
        arr[:, 0] = np.log(arr[:, 0])
        rng = (float(np.log(0.5)), float(np.log(100.0)))
    else:
        rng = (0.0, 100.0)
    sig = {"weibull": "weibull", "logistic": "logistic", "normal": "norm"}[fn]
    times = []
    for _ in range(max(1, min(repeat, 3))):
        t0 = time.perf_counter()
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            psignifit.psignifit(arr, sigmoid=sig, experiment_type="2AFC",
                                stimulus_range=rng, verbose=False)
        times.append(time.perf_counter() - t0)
    return float(statistics.median(times)), f"live, this run (median of {len(times)})"


def _one_participant() -> tuple[np.ndarray, np.ndarray, dict[str, Any]]:
    """One simulated session of the default design at the default observer (15 ms, Weibull
    3.5, lapse 0.02): its levels and responses, and its counts per level."""
    x, y = simulate_staircases(StudyConfig(), 15.0, 3.5, 0.02, np.random.default_rng(5))
    lv = np.unique(x)
    return x, y, {"levels_ms": lv, "n_correct": [int(y[x == v].sum()) for v in lv],
                  "n_trials": [int((x == v).sum()) for v in lv]}


def bench_fit(*, quick: bool = False, repeat: int = 5) -> list[dict[str, Any]]:
    x, y, data = _one_participant()
    rows = []
    for fn in ("weibull", "logistic", "normal"):
        fit_psychometric(x, y, function=fn, stimulus_range=(0, 100)).ci()  # compile, warm
        ts, tp = [], []
        for r in range(repeat):
            t0 = time.perf_counter()
            f = fit_psychometric(x, y, function=fn, stimulus_range=(0, 100), seed=r)
            lo, hi = f.ci()
            ts.append(time.perf_counter() - t0)
            t0 = time.perf_counter()
            g = fit_psychometric(x, y, function=fn, stimulus_range=(0, 100), seed=r)
            g.ci(expanded=False)
            tp.append(time.perf_counter() - t0)
        med = statistics.median(ts)
        psig, how = ((None, "skipped (--quick)") if quick
                     else _psignifit_seconds(fn, data, repeat))
        rows.append({
            "function": fn, "trials": int(x.size), "threshold_ms": round(f.threshold(), 3),
            "ci_low_ms": round(lo, 3), "ci_high_ms": round(hi, 3),
            "seconds_fit_and_default_ci": med,
            "seconds_fit_and_plain_ci_1000": statistics.median(tp),
            "goal_seconds": FIT_GOAL_S, "goal_met": med <= FIT_GOAL_S,
            "psignifit_seconds_one_fit": psig, "psignifit_timing": how,
            "speedup_vs_psignifit": (psig / med) if psig else None,
        })
    return rows


def bench_fit_scaling(*, quick: bool = False, repeat: int = 3) -> list[dict[str, Any]]:
    """The ``analysis.fit_scaling`` rows (module notes)."""
    rng = np.random.default_rng(8)
    levels = np.arange(2.0, 62.0, 4.0)
    fit_psychometric(levels, np.ones(levels.size)).ci()  # compile
    rows = []
    for ntr in (100, 1000, 10_000):
        x = rng.choice(levels, ntr)
        y = rng.random(ntr) < 0.5 + 0.48 * (1 - np.exp(-((x / 15.0) ** 3.5)))
        lv = np.unique(x)
        data = {"levels_ms": lv, "n_correct": [int(y[x == v].sum()) for v in lv],
                "n_trials": [int((x == v).sum()) for v in lv]}
        ts, tn = [], []
        for r in range(max(1, repeat)):
            t0 = time.perf_counter()
            f = fit_psychometric(x, y, stimulus_range=(0, 100), seed=r)
            f.ci()
            ts.append(time.perf_counter() - t0)
            t0 = time.perf_counter()
            g = fit_psychometric(x, y, stimulus_range=(0, 100), seed=r)
            g.ci(kind="nonparametric", expanded=False)
            tn.append(time.perf_counter() - t0)
        med = statistics.median(ts)
        psig, how = ((None, "skipped (--quick)") if quick
                     else _psignifit_live(data, repeat))
        rows.append({"trials": ntr, "levels": int(lv.size),
                     "threshold_ms": round(f.threshold(), 3),
                     "seconds_fit_and_default_ci": med,
                     "seconds_fit_and_nonparametric_ci": statistics.median(tn),
                     "psignifit_seconds_one_fit": psig, "psignifit_timing": how,
                     "speedup_vs_psignifit": (psig / med) if psig else None,
                     "goal": "at least 30x faster than one psignifit fit",
                     "goal_met": (psig / med >= 30) if psig else None})
    return rows


def _psignifit_live(data: dict[str, Any], repeat: int) -> tuple[float | None, str]:
    """psignifit's one Weibull fit of ``data``, live, where it is installed (no recorded
    figure stands for these datasets)."""
    if importlib.util.find_spec("psignifit") is None:
        return None, "psignifit is not installed (pip install psignifit)"
    return _psignifit_seconds("weibull", data, repeat)


def bench_psignifit(*, quick: bool = False, repeat: int = 1) -> list[dict[str, Any]]:
    ref = _reference()
    if ref is None:
        return [{"error": f"no reference file {_REF}"}]
    lo, hi = ref["stimulus_range_ms"]
    by_fn: dict[str, list[float]] = {}
    for d in ref["datasets"][: 10 if quick else None]:
        for fn, r in d["psignifit"].items():
            f = fit_psychometric(d["levels_ms"], d["n_correct"], n_trials=d["n_trials"],
                                 function=fn, stimulus_range=(lo, hi))
            by_fn.setdefault(fn, []).append(f.threshold(0.707) - r["threshold_0707_ms"])
    rows: list[dict[str, Any]] = []
    for fn, diffs in by_fn.items():
        a = np.abs(np.array(diffs))
        rows.append({"function": fn, "method": "ml", "datasets": len(diffs),
                     "max_abs_diff_ms": float(a.max()), "median_abs_diff_ms": float(
                         np.median(a)), "mean_diff_ms": float(np.mean(diffs)),
                     "goal_ms": 1.0, "goal_met": bool(a.max() < 1.0),
                     "psignifit_version": ref.get("psignifit_version")})
    return rows + _bayes_rows(ref, quick)


def _bayes_rows(ref: dict[str, Any], quick: bool) -> list[dict[str, Any]]:
    """The Bayesian rows of ``analysis.psignifit``: protocols.bayes.fit_bayes against
    psignifit's threshold(0.707) and its 95 % credible interval (both with psignifit's
    default beta-binomial, and with eta fixed at 0), where the reference file has them."""
    lo, hi = ref["stimulus_range_ms"]
    rows: list[dict[str, Any]] = []
    for od in (True, False):
        th: dict[str, list[float]] = {}
        ends: dict[str, list[float]] = {}
        clipped: dict[str, int] = {}
        for d in ref["datasets"][: 10 if quick else None]:
            for fn, r in d["psignifit"].items():
                r = r if od else r.get("binomial", {})
                if "ci95_0707_ms" not in r:
                    continue
                f = fit_bayes(d["levels_ms"], d["n_correct"], n_trials=d["n_trials"],
                              function=fn, overdispersion=od,
                              stimulus_range=(max(lo, hi / 200.0) if fn == "weibull" else lo,
                                              hi))
                th.setdefault(fn, []).append(f.threshold(0.707) - r["threshold_0707_ms"])
                # psignifit extrapolates interval ends past the stimulus range (to 975 ms
                # on a 100 ms range); fit_bayes reports them at the range's end.
                ref_ci = np.clip(r["ci95_0707_ms"], *f.stimulus_range)
                clipped[fn] = clipped.get(fn, 0) + int(np.sum(ref_ci != r["ci95_0707_ms"]))
                ends.setdefault(fn, []).extend(np.subtract(f.ci(0.707), ref_ci).tolist())
        for fn in th:
            a, e = np.abs(th[fn]), np.abs(ends[fn])
            rows.append({"function": fn, "method": "bayes" if od else "bayes_binomial",
                         "datasets": len(a), "max_abs_diff_ms": float(a.max()),
                         "median_abs_diff_ms": float(np.median(a)),
                         "mean_diff_ms": float(np.mean(th[fn])),
                         "ci_max_abs_diff_ms": float(e.max()),
                         "ci_median_abs_diff_ms": float(np.median(e)),
                         "ci_ends_beyond_range": clipped[fn],
                         "goal_ms": 1.0, "goal_met": bool(a.max() < 1.0 and e.max() < 1.0),
                         "psignifit_version": ref.get("psignifit_version")})
    return rows


def bench_bayes_fit(*, quick: bool = False, repeat: int = 5) -> list[dict[str, Any]]:
    """``analysis.bayes_fit``: one participant's Bayesian fit (module notes)."""
    x, y, data = _one_participant()
    rows = []
    for fn in ("weibull", "normal"):
        rng = (0.5, 100.0) if fn == "weibull" else (0.0, 100.0)
        fit_bayes(x, y, function=fn, stimulus_range=rng).ci()  # compile, warm
        ts = []
        for _ in range(max(1, 2 if quick else repeat)):
            t0 = time.perf_counter()
            f = fit_bayes(x, y, function=fn, stimulus_range=rng)
            lo, hi = f.ci()
            f.threshold(estimate="median")
            ts.append(time.perf_counter() - t0)
        med = statistics.median(ts)
        psig, how = ((None, "skipped (--quick)") if quick
                     else _psignifit_seconds(fn, data, repeat))
        rows.append({
            "function": fn, "trials": int(x.size), "threshold_ms": round(f.threshold(), 3),
            "median_ms": round(f.threshold(estimate="median"), 3),
            "ci_low_ms": round(lo, 3), "ci_high_ms": round(hi, 3),
            "eta": round(f.params["eta"], 4), "seconds_fit_and_ci": med,
            "goal_seconds": FIT_GOAL_S, "psignifit_seconds_one_fit": psig,
            "psignifit_timing": how, "speedup_vs_psignifit": (psig / med) if psig else None,
            "goal": "at most 0.2 s and at least 10x faster than psignifit",
            "goal_met": (med <= FIT_GOAL_S and psig / med >= 10) if psig else None,
        })
    return rows


def bench_coverage(*, quick: bool = False, repeat: int = 1) -> list[dict[str, Any]]:
    r = ci_coverage(60 if quick else 500, seed=1)
    r["goal"] = "default (expanded) 95 % interval covers 92-98 %"
    r["goal_met"] = 0.92 <= r["coverage_expanded"] <= 0.98
    return [r]


def bench_bootstrap_cost(*, quick: bool = False, repeat: int = 1) -> list[dict[str, Any]]:
    if quick:
        return bootstrap_cost((100, 300), datasets=1, replicates=3, reference=3000)
    return bootstrap_cost()


def bench_report(*, quick: bool = False, repeat: int = 1) -> list[dict[str, Any]]:
    n = 3 if quick else 12
    with tempfile.TemporaryDirectory() as tmp:
        t0 = time.perf_counter()
        simulate_study(Path(tmp) / "data", participants=None, n=n, seed=2,
                       software_version=__version__)
        t_sim = time.perf_counter() - t0
        t0 = time.perf_counter()
        res = analyze(Path(tmp) / "data", Path(tmp) / "report",
                      AnalysisOptions(n_boot=1000))
        t_an = time.perf_counter() - t0
        t0 = time.perf_counter()
        analyze(Path(tmp) / "data", Path(tmp) / "report2", AnalysisOptions(n_boot=1000),
                figures=False, bids=False)
        t_fit = time.perf_counter() - t0
    g = res.group_row()
    return [{"participants": n, "sessions": len(res.study.sessions),
             "seconds_simulate": t_sim, "seconds_analyze": t_an,
             "seconds_analyze_without_figures": t_fit, "group_mean_ms": g.get("mean_ms"),
             "group_sd_ms": g.get("sd_ms")}]


def bench_sweep_scaling(*, quick: bool = False, repeat: int = 1) -> list[dict[str, Any]]:
    """The same sweep on a LocalCluster of 1, 2, ... workers (up to the CPUs)."""
    designs = parse_grid(["reversals=6", "used=4"] if quick else [])
    n = 4 if quick else 8
    rows = []
    base = None
    for w in range(1, max(1, os.cpu_count() or 1) + 1):
        res = run_sweep(designs, participants=n, seed=5, workers=w, n_boot=200)
        secs = res["seconds"]
        per = [r["seconds"] for r in res["participants"]]
        base = base or secs
        rows.append({"workers": w, "sessions": res["tasks"], "seconds": secs,
                     "seconds_per_session_median": float(np.median(per)),
                     "speedup_vs_1_worker": base / secs,
                     "note": "includes starting the cluster and each worker's set-up"})
    return rows
