r"""Group and learning statistics over participants' thresholds.

Group
-----
For each method (and condition: ``condition``, "" in a study without conditions), the
participants' thresholds (staircase ``all``) in each session, and their
means over sessions (session ``all``): n, mean, SD (``ddof=1``), SEM, median, range and a
Student-t interval for the mean,

.. math:: \bar t \pm t_{n-1,\,(1+c)/2}\; s / \sqrt{n},

the figures the paper reports as "15.0 ms, SD 3.1 ms across 12 participants".

Learning
--------
Thresholds against session number, with each participant's own mean removed (a fixed effect
per participant), so that the slope is the within-participant change per session:

.. math::

    \hat b = \frac{\sum_{ij} (s_{ij} - \bar s_i)(t_{ij} - \bar t_i)}
                  {\sum_{ij} (s_{ij} - \bar s_i)^2},
    \qquad \mathrm{SE}(\hat b) = \sqrt{\frac{\sum_{ij} r_{ij}^2 / (N - P - 1)}{\sum_{ij}
    (s_{ij} - \bar s_i)^2}},

with N thresholds from P participants and a t interval on N - P - 1 degrees of freedom.
Participants with one session add nothing to the slope.
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np
import pandas as pd
from scipy import stats

from analysis.flags import flag_codes

__all__ = ["PAPER", "group_summary", "learning", "used_rows"]

#: The paper's group result (latency thresholds, 12 participants).
PAPER = {"mean_ms": 15.0, "sd_ms": 3.1, "n": 12}

SUMMARY_COLUMNS = ("method", "session", "n", "mean_ms", "sd_ms", "sem_ms", "ci_low_ms",
                   "ci_high_ms", "median_ms", "min_ms", "max_ms", "flags",
                   "baseline_median_ms", "baseline_n", "flagged_trials", "n_excluded",
                   "excluded", "condition")
LEARNING_COLUMNS = ("method", "n_participants", "n_thresholds", "slope_ms_per_session",
                    "ci_low", "ci_high", "p_value", "flags", "condition")


def _with_condition(df: pd.DataFrame) -> pd.DataFrame:
    """``df`` with a ``condition`` column ("" where it had none: a study without
    conditions), as text."""
    if "condition" not in df:
        return df.assign(condition="")
    return df.assign(condition=df["condition"].fillna("").astype(str))


def _describe(values: np.ndarray, level: float) -> dict[str, Any]:
    """n, mean, SD, SEM, interval, median and range; None (``n/a``) where undefined."""
    n = int(values.size)
    if n == 0:
        return {"n": 0, "mean_ms": None, "median_ms": None, "min_ms": None, "max_ms": None,
                "sd_ms": None, "sem_ms": None, "ci_low_ms": None, "ci_high_ms": None,
                "flags": "no estimates: every one was excluded"}
    out: dict[str, Any] = {"n": n, "mean_ms": float(values.mean()),
                           "median_ms": float(np.median(values)),
                           "min_ms": float(values.min()), "max_ms": float(values.max())}
    if n > 1:
        sd = float(values.std(ddof=1))
        sem = sd / math.sqrt(n)
        h = float(stats.t.ppf((1 + level) / 2, n - 1)) * sem
        out.update(sd_ms=sd, sem_ms=sem, ci_low_ms=out["mean_ms"] - h,
                   ci_high_ms=out["mean_ms"] + h, flags="")
    else:
        out.update(sd_ms=None, sem_ms=None, ci_low_ms=None, ci_high_ms=None,
                   flags="one participant: no SD or interval")
    return out


def used_rows(thresholds: pd.DataFrame, *, include_flagged: bool = False) -> pd.DataFrame:
    """The rows of staircase ``all`` that the group statistics use.

    Where ``thresholds`` has an ``excluded`` column (:func:`analysis.exclusions.mark_excluded`)
    the rows with it empty; else the rows with a threshold and, unless ``include_flagged``,
    no flags.
    """
    comb = thresholds[thresholds["staircase"].astype(str) == "all"]
    if "excluded" in comb:
        return comb[comb["excluded"].fillna("").astype(str) == ""]
    keep = pd.to_numeric(comb["threshold_ms"], errors="coerce").notna()
    if not include_flagged and "flags" in comb:
        keep &= comb["flags"].fillna("").astype(str) == ""
    return comb[keep]


def _left_out(comb: pd.DataFrame, used: pd.DataFrame) -> list[str]:
    """``sub-P/ses-n (why)`` for each row of ``comb`` not in ``used``."""
    out = []
    for i, r in comb.iterrows():
        if i in used.index:
            continue
        why = str(r.get("excluded") or "") or (
            "no estimate" if pd.isna(r["threshold_ms"]) else "flagged: " + ", ".join(
                dict.fromkeys(flag_codes(r.get("flags")))))
        out.append(f"sub-{r['participant']}/ses-{r['session']} ({why})")
    return out


def group_summary(thresholds: pd.DataFrame, *, level: float = 0.95,
                  include_flagged: bool = False) -> pd.DataFrame:
    """Group statistics per method and session (see the module notes).

    Parameters
    ----------
    thresholds : DataFrame
        Rows of ``thresholds.csv``; only staircase ``all`` is used, and of it only the rows
        :func:`used_rows` keeps: by default, flagged estimates are left out.
    level : float
        Coverage of the interval for the mean.
    include_flagged : bool
        Keep flagged estimates (where ``thresholds`` has no ``excluded`` column).

    Returns
    -------
    DataFrame with :data:`SUMMARY_COLUMNS`; ``session`` is the session number as text, or
    ``all`` for each participant's mean over sessions; ``n_excluded`` and ``excluded`` say
    which estimates were left out and why. Undefined statistics (an SD of one value, the
    mean of none) are None (``n/a``), never 0.
    """
    rows = []
    thresholds = _with_condition(thresholds)
    comb = thresholds[thresholds["staircase"].astype(str) == "all"]
    use = used_rows(thresholds, include_flagged=include_flagged)
    for (method, cond), g in comb.groupby(["method", "condition"], sort=False):
        u = use[(use["method"] == method) & (use["condition"] == cond)]
        for ses in sorted(g["session"].unique(), key=int):
            gs = g[g["session"] == ses]
            us = u[u["session"] == ses]
            left = _left_out(gs, us)
            rows.append({"method": method, "session": str(ses),
                         **_describe(pd.to_numeric(us["threshold_ms"]).to_numpy(float),
                                     level),
                         **_baselines(gs), "n_excluded": len(left),
                         "excluded": "; ".join(left), "condition": cond})
        if g["session"].nunique() > 1:
            per = (u.assign(threshold_ms=pd.to_numeric(u["threshold_ms"]))
                   .groupby("participant")["threshold_ms"].mean().to_numpy(float))
            left = _left_out(g, u)
            rows.append({"method": method, "session": "all", **_describe(per, level),
                         **_baselines(g), "n_excluded": len(left),
                         "excluded": "; ".join(left), "condition": cond})
    return pd.DataFrame(rows, columns=list(SUMMARY_COLUMNS))


def _baselines(g: pd.DataFrame) -> dict[str, Any]:
    """Over the sessions of ``g`` (one row each): the median of their baselines, how many
    had one, and their flagged trials (None where ``g`` has no such column)."""
    out: dict[str, Any] = {"baseline_median_ms": None, "baseline_n": None,
                           "flagged_trials": None}
    if "baseline_ms" in g:
        b = pd.to_numeric(g["baseline_ms"], errors="coerce").dropna().to_numpy(float)
        out.update(baseline_median_ms=float(np.median(b)) if b.size else None,
                   baseline_n=int(b.size))
    if "flagged_trials" in g:
        out["flagged_trials"] = int(pd.to_numeric(g["flagged_trials"], errors="coerce")
                                    .fillna(0).sum())
    return out


def learning(thresholds: pd.DataFrame, *, level: float = 0.95,
             include_flagged: bool = False) -> pd.DataFrame:
    """The within-participant change of threshold per session, per method, with its interval.

    Returns
    -------
    DataFrame with :data:`LEARNING_COLUMNS` (a negative slope: thresholds fell). Without
    repeated sessions the slope is None (``n/a``) and has no interval, and ``flags`` says
    why. It uses the estimates the group statistics use (:func:`used_rows`).
    """
    rows = []
    thresholds = _with_condition(thresholds)
    comb = used_rows(thresholds, include_flagged=include_flagged)
    keys = (thresholds.loc[thresholds["staircase"].astype(str) == "all",
                           ["method", "condition"]].drop_duplicates())
    for method, cond in keys.itertuples(index=False):
        g = comb[(comb["method"] == method) & (comb["condition"] == cond)]
        s = g["session"].to_numpy(float)
        t = pd.to_numeric(g["threshold_ms"]).to_numpy(float)
        pid = g["participant"].astype(str).to_numpy()
        sc = s.copy()
        tc = t.copy()
        for p in np.unique(pid):
            m = pid == p
            sc[m] -= s[m].mean()
            tc[m] -= t[m].mean()
        sxx = float((sc**2).sum())
        n_p = int(np.unique(pid).size)
        df = int(t.size - n_p - 1)
        row = {"method": method, "n_participants": n_p, "n_thresholds": int(t.size),
               "condition": cond}
        if sxx == 0:
            rows.append({**row, "slope_ms_per_session": None, "ci_low": None,
                         "ci_high": None, "p_value": None,
                         "flags": "one session per participant: no slope"})
            continue
        b = float((sc * tc).sum() / sxx)
        if df < 1:
            rows.append({**row, "slope_ms_per_session": b, "ci_low": None, "ci_high": None,
                         "p_value": None,
                         "flags": "too few repeated sessions for an interval"})
            continue
        resid = tc - b * sc
        se = math.sqrt(float((resid**2).sum()) / df / sxx)
        h = float(stats.t.ppf((1 + level) / 2, df)) * se
        p = float(2 * stats.t.sf(abs(b) / se, df)) if se > 0 else None
        rows.append({**row, "slope_ms_per_session": b, "ci_low": b - h, "ci_high": b + h,
                     "p_value": p, "flags": ""})
    return pd.DataFrame(rows, columns=list(LEARNING_COLUMNS))
