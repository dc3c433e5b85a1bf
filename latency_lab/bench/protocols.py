"""Benchmarks of the staircases (``bench --only protocols.*``).

``protocols.staircase_bias``
    The default staircase design against simulated observers of known threshold (15 ms,
    Weibull slope 3.5): bias and SD of the threshold estimate against the number of
    reversals (goal: |bias| <= 1 ms at the default design), and the run time.
``protocols.efficiency``
    Trials against precision at the default observer (threshold 15 ms, Weibull slope 3.5,
    lapse 0.02), over simulated sessions of a fixed number of trials: the 2-down-1-up default
    (two interleaved staircases from 40 and 0 ms; the mean of their reversal averages, the
    first two reversals skipped, the last 10 used; and the psychometric fit of their pooled
    trials with its bootstrap CI) against the psi method (one procedure, posterior mean and
    95 % credible interval). One row per method and trial count: ``bias_ms``, ``sd_ms``,
    ``rmse_ms``, ``halfwidth95_ms`` (1.96 SD: the half-width a 95 % CI needs), the mean
    reported CI half-width and its coverage; then one row per method with
    ``trials_for_halfwidth_3ms`` (interpolated, log-log) and psi's ratio to the staircases
    (expected about 0.5), and psi's ``ms_per_trial`` (update and next level; goal < 10 ms).
"""

from __future__ import annotations

import itertools
import math
import time
from typing import Any

import numpy as np

from protocols.estimate import staircase_threshold
from protocols.fit import fit_psychometric
from protocols.psi import Psi, PsiConfig
from protocols.staircase import StaircaseConfig
from protocols.validate import grid_observer, run_staircase, staircase_bias

__all__ = ["bench_efficiency", "bench_staircase_bias", "efficiency", "trials_for_halfwidth"]


def bench_staircase_bias(*, quick: bool = False, repeat: int = 1) -> list[dict[str, Any]]:
    """Bias and SD of the default design's estimate against the number of reversals."""
    runs = 200 if quick else 2000
    rows = []
    for n_rev, used in ((8, 4), (12, 8), (16, 10), (20, 14), (24, 18)):
        r = staircase_bias(runs=runs, seed=3, n_reversals=n_rev, reversals_used=used)
        rows.append({"n_reversals": n_rev, "reversals_used": used,
                     "default_design": n_rev == 16,
                     "bias_ms": round(r["bias_ms"], 3), "sd_ms": round(r["sd_ms"], 3),
                     "bias_high_start_ms": round(r["staircase_bias_ms"][0], 3),
                     "bias_low_start_ms": round(r["staircase_bias_ms"][1], 3),
                     "trials_per_session": round(r["trials_mean"], 1), "runs": runs,
                     "seconds": round(r["seconds"], 3),
                     "goal_abs_bias_le_1ms_met": abs(r["bias_ms"]) <= 1.0})
    return rows


def _summary(est: list[float], truth: float) -> dict[str, Any]:
    e = np.asarray([v for v in est if math.isfinite(v)])
    if e.size < 2:
        return {"bias_ms": None, "sd_ms": None, "rmse_ms": None, "halfwidth95_ms": None}
    sd = float(e.std(ddof=1))
    return {"bias_ms": round(float(e.mean() - truth), 3), "sd_ms": round(sd, 3),
            "rmse_ms": round(float(np.sqrt(((e - truth) ** 2).mean())), 3),
            "halfwidth95_ms": round(1.96 * sd, 3)}


def efficiency(trial_counts: tuple[int, ...], *, runs: int, seed: int = 0,
               threshold_ms: float = 15.0, slope: float = 3.5, lapse: float = 0.02,
               fit_ci: bool = True, n_boot: int = 1000) -> list[dict[str, Any]]:
    """Simulated sessions of each trial count for each method (module notes): one row per
    method and count, with bias, SD, RMSE, the 95 % half-width the SD implies, and the
    reported intervals' mean half-width and coverage."""
    p_correct = grid_observer(threshold_ms, slope, lapse=lapse)
    rows: list[dict[str, Any]] = []
    for n in trial_counts:
        rng = np.random.default_rng([seed, n])
        per: dict[str, dict[str, list[float]]] = {
            m: {"est": [], "hw": [], "cover": []}
            for m in ("staircase_reversals", "staircase_fit", "psi")}
        seconds = dict.fromkeys(per, 0.0)
        psi_times: list[float] = []
        half = n // 2
        cfgs = [StaircaseConfig(start_ms=s, n_reversals=None, n_trials=half, max_trials=half)
                for s in (40.0, 0.0)]
        for _ in range(runs):
            t0 = time.perf_counter()
            stairs = [run_staircase(c, p_correct, rng) for c in cfgs]
            ests = [staircase_threshold(s.reversal_levels_ms, n_trials=s.n_trials, last=10,
                                        skip=2).threshold_ms for s in stairs]
            fin = [e for e in ests if math.isfinite(e)]
            per["staircase_reversals"]["est"].append(float(np.mean(fin)) if fin else math.nan)
            t1 = time.perf_counter()
            seconds["staircase_reversals"] += t1 - t0
            levels = [r.level_ms for s in stairs for r in s.history]
            correct = [r.correct for s in stairs for r in s.history]
            fit = fit_psychometric(levels, correct, stimulus_range=(0.0, 100.0), n_boot=n_boot,
                                   seed=int(rng.integers(2**31)))
            per["staircase_fit"]["est"].append(fit.threshold())
            if fit_ci:
                lo, hi = fit.ci()
                per["staircase_fit"]["hw"].append((hi - lo) / 2)
                per["staircase_fit"]["cover"].append(float(lo <= threshold_ms <= hi))
            t2 = time.perf_counter()
            seconds["staircase_fit"] += t2 - t1
            p = Psi(PsiConfig(start_ms=40.0, n_trials=n))
            while not p.finished:
                r = bool(rng.random() < p_correct(p.level))
                u0 = time.perf_counter()
                p.update(r)
                psi_times.append(time.perf_counter() - u0)
            e = p.estimate()
            per["psi"]["est"].append(e.threshold_ms)
            per["psi"]["hw"].append((e.ci_high_ms - e.ci_low_ms) / 2)
            per["psi"]["cover"].append(float(e.ci_low_ms <= threshold_ms <= e.ci_high_ms))
            seconds["psi"] += time.perf_counter() - t2
        for method, d in per.items():
            row: dict[str, Any] = {"method": method, "trials": n, "runs": runs,
                                   **_summary(d["est"], threshold_ms),
                                   "undefined": sum(not math.isfinite(v) for v in d["est"])}
            row["reported_ci_halfwidth_ms"] = (round(float(np.mean(d["hw"])), 3)
                                               if d["hw"] else None)
            row["reported_ci_coverage"] = (round(float(np.mean(d["cover"])), 3)
                                           if d["cover"] else None)
            row["seconds_per_session"] = round(seconds[method] / runs, 4)
            if method == "psi":
                row["ms_per_trial"] = round(1e3 * float(np.median(psi_times)), 3)
                row["ms_per_trial_p95"] = round(1e3 * float(np.percentile(psi_times, 95)), 3)
            rows.append(row)
    return rows


def trials_for_halfwidth(rows: list[dict[str, Any]], method: str, target_ms: float, *,
                         key: str = "halfwidth95_ms") -> float | None:
    """The trial count at which ``key`` (the spread's 95 % half-width, or the reported
    intervals' ``reported_ci_halfwidth_ms``) falls to ``target_ms``, interpolated log-log
    between the simulated counts (None outside them)."""
    pts = sorted((r["trials"], r[key]) for r in rows
                 if r["method"] == method and r.get(key))
    for (n0, h0), (n1, h1) in itertools.pairwise(pts):
        if h0 >= target_ms >= h1 and h0 != h1:
            f = (math.log(h0) - math.log(target_ms)) / (math.log(h0) - math.log(h1))
            return round(math.exp(math.log(n0) + f * (math.log(n1) - math.log(n0))), 1)
    if pts and pts[0][1] <= target_ms:
        return float(pts[0][0])  # already there at the fewest trials simulated
    return None


def _ratio(a: float | None, b: float | None) -> float | None:
    return round(a / b, 3) if a and b else None


def bench_efficiency(*, quick: bool = False, repeat: int = 1) -> list[dict[str, Any]]:
    """Trials each method needs for a 95 % CI half-width of 3 ms (module notes)."""
    counts = (40, 80, 160) if quick else (40, 60, 80, 120, 160, 240, 320)
    runs = 40 if quick else 150
    rows = efficiency(counts, runs=runs, seed=7, n_boot=200 if quick else 1000)
    target = 3.0
    methods = ("staircase_reversals", "staircase_fit", "psi")
    need = {m: trials_for_halfwidth(rows, m, target) for m in methods}
    # The same at looser precisions: where psi's advantage is largest.
    looser = {t: {m: trials_for_halfwidth(rows, m, t) for m in methods} for t in (4.0, 5.0)}
    # The interval a lab reports: the fit's (expanded parametric bootstrap) or psi's
    # credible interval, 3 ms either side.
    rep = {m: trials_for_halfwidth(rows, m, target, key="reported_ci_halfwidth_ms")
           for m in ("staircase_fit", "psi")}
    for method, n in need.items():
        summary: dict[str, Any] = {"method": method, "summary": True,
                                   "target_halfwidth95_ms": target,
                                   "trials_for_halfwidth_3ms": n}
        if method != "psi" and n and need["psi"]:
            summary["psi_over_this"] = round(need["psi"] / n, 3)
        if method in rep:
            summary["trials_for_reported_ci_halfwidth_3ms"] = rep[method]
            if method != "psi" and (r := _ratio(rep["psi"], rep[method])) is not None:
                summary["psi_over_this_reported_ci"] = r
        for t, by in looser.items():
            summary[f"trials_for_halfwidth_{t:g}ms"] = by[method]
            if method != "psi" and (r := _ratio(by["psi"], by[method])) is not None:
                summary[f"psi_over_this_{t:g}ms"] = r
        if method == "psi":
            times = [r["ms_per_trial"] for r in rows if r["method"] == "psi"]
            summary["ms_per_trial"] = max(times)
            summary["goal_ms_per_trial_lt_10_met"] = max(times) < 10
        rows.append(summary)
    return rows
