"""Report figures, drawn with matplotlib's Agg backend (no display needed).

* ``staircases_sub-<id>.png``: each session's staircase tracks, correct and wrong responses,
  the counted reversals, and the reversal and ML thresholds;
* ``psychometric_sub-<id>.png``: each session's proportion correct per level (marker area by
  trials), the fitted function, and the threshold with its interval;
* ``thresholds.png``: the distribution of participants' thresholds, beside a reference
  result (e.g. the paper's 15.0 +- 3.1 ms) where one is asked for;
* ``learning.png``: thresholds across sessions, one line per participant, with the
  within-participant slope (drawn only where a participant has several sessions).
"""

from __future__ import annotations

from pathlib import Path
from types import ModuleType
from typing import TYPE_CHECKING, Any

import numpy as np
import pandas as pd

from analysis.load import SessionData
from labio import write_atomic
from protocols import PsychometricFit

if TYPE_CHECKING:
    from matplotlib.figure import Figure

__all__ = ["learning_figure", "psychometric_figure", "staircase_figure",
           "threshold_figure"]

_DPI = 90
_COLORS = ("#1f77b4", "#ff7f0e", "#2ca02c", "#9467bd", "#8c564b", "#e377c2")


def _plt() -> ModuleType:
    """pyplot on the Agg backend.

    Imported here, not at the top: matplotlib is heavy (about half a second) and only the
    figures need it, so loading and fitting data (``load_data``, ``session_thresholds``, the
    sweep workers) never pay for it.
    """
    import matplotlib

    matplotlib.use("Agg", force=False)
    import matplotlib.pyplot as plt

    return plt


def _save(fig: Figure, path: Path) -> Path:
    """Write the figure as a PNG, whole (:func:`labio.write_atomic`), and close it."""
    write_atomic(path, lambda f: fig.savefig(f, dpi=_DPI, format="png"))
    _plt().close(fig)
    return path


def staircase_figure(sessions: list[SessionData], rows: pd.DataFrame, method: str,
                     path: Path) -> Path:
    """Staircase tracks of one participant's sessions (one panel each)."""
    plt = _plt()
    h = 2.6 * len(sessions)
    fig, axes = plt.subplots(len(sessions), 1, figsize=(7.5, h), squeeze=False)
    fig.subplots_adjust(left=0.09, right=0.98, top=1 - 0.3 / h, bottom=0.45 / h,
                        hspace=0.9 / 2.6)
    for ax, sd in zip(axes[:, 0], sessions, strict=True):
        for tr in sd.tracks:
            c = _COLORS[tr.index % len(_COLORS)]
            x = np.arange(tr.levels_ms.size)
            ax.plot(x, tr.levels_ms, "-", color=c, lw=1, alpha=0.8,
                    label=f"staircase {tr.index}")
            ok = tr.correct.astype(bool)
            ax.plot(x[ok], tr.levels_ms[ok], "o", color=c, ms=3.5)
            ax.plot(x[~ok], tr.levels_ms[~ok], "o", mfc="white", mec=c, ms=3.5)
            if tr.reversal_trials.size:
                ax.plot(tr.reversal_trials, tr.reversal_levels_ms, "s", mfc="none", mec="k",
                        ms=7, mew=0.8)
        sel = rows[(rows["session"] == sd.session) & (rows["staircase"] == "all")]
        for meth, style in (("reversals", "--"), (method, "-")):
            r = sel[sel["method"] == meth]
            if len(r) and pd.notna(r["threshold_ms"].iloc[0]):
                ax.axhline(float(r["threshold_ms"].iloc[0]), color="0.3", ls=style, lw=1,
                           label=f"{meth}: {float(r['threshold_ms'].iloc[0]):.1f} ms")
        ax.set_title(f"sub-{sd.participant} ses-{sd.session}  (filled: correct, open: wrong, "
                     f"squares: reversals)", fontsize=9)
        ax.set_xlabel("trial within staircase")
        ax.set_ylabel("latency (ms)")
        ax.legend(fontsize=7, loc="upper right")
    return _save(fig, path)


def psychometric_figure(sessions: list[SessionData], fits: dict[tuple[int, str],
                        PsychometricFit], path: Path, *, ci: dict[int, tuple[float, float]]
                        ) -> Path:
    """Binned proportion correct and the fitted function, one panel per session."""
    plt = _plt()
    n = len(sessions)
    cols = min(n, 3)
    nrows = (n + cols - 1) // cols
    h = 2.9 * nrows
    fig, axes = plt.subplots(nrows, cols, figsize=(3.6 * cols, h), squeeze=False)
    fig.subplots_adjust(left=0.45 / (3.6 * cols), right=0.98, top=1 - 0.3 / h,
                        bottom=0.45 / h, hspace=0.75 / 2.9, wspace=0.75 / 3.6)
    for ax in axes.ravel()[n:]:
        ax.set_visible(False)
    for ax, sd in zip(axes.ravel(), sessions, strict=False):
        fit = fits.get((sd.session, "all"))
        if fit is None or fit.n == 0:
            ax.set_title(f"ses-{sd.session}: no trials", fontsize=9)
            continue
        pc = fit.n_correct / np.maximum(fit.n_trials, 1)
        ax.scatter(fit.levels, pc, s=8 + 4 * fit.n_trials, c="#1f77b4", alpha=0.6,
                   edgecolors="none")
        hi_x = max(float(fit.levels.max()) * 1.2, fit.threshold() * 2)
        xs = np.linspace(0, hi_x, 300)
        ax.plot(xs, fit.predict(xs), "k-", lw=1.2)
        t = fit.threshold()
        lo, hi = ci.get(sd.session, (t, t))
        ax.errorbar([t], [fit.p_threshold], xerr=[[t - lo], [hi - t]], fmt="o", color="C3",
                    capsize=3, ms=4)
        ax.axhline(0.5, color="0.7", lw=0.8, ls=":")
        ax.set_ylim(0.3, 1.04)
        ax.set_xlim(0, hi_x)
        ax.set_title(f"sub-{sd.participant} ses-{sd.session}: {t:.1f} ms "
                     f"[{lo:.1f}, {hi:.1f}]", fontsize=9)
        ax.set_xlabel("latency (ms)")
        ax.set_ylabel("proportion correct")
    return _save(fig, path)


def threshold_figure(thresholds: pd.DataFrame, method: str, path: Path, *,
                     reference: dict[str, Any] | None = None) -> Path:
    """Participants' thresholds (staircase ``all``) by method, with a reference result
    (``mean_ms``, ``sd_ms``, optional ``n``; e.g. the paper's) where one is given."""
    plt = _plt()
    comb = thresholds[(thresholds["staircase"] == "all")
                      & pd.to_numeric(thresholds["threshold_ms"], errors="coerce").notna()]
    comb = comb.assign(threshold_ms=pd.to_numeric(comb["threshold_ms"]))
    methods = [m for m in ("reversals", method) if (comb["method"] == m).any()]
    fig, ax = plt.subplots(figsize=(6.5, 3.4))
    fig.subplots_adjust(left=0.16, right=0.98, top=0.91, bottom=0.14)
    rng = np.random.default_rng(0)
    for i, m in enumerate(methods):
        per = comb[comb["method"] == m].groupby("participant")["threshold_ms"].mean()
        v = per.to_numpy(float)
        y = i + rng.uniform(-0.12, 0.12, v.size)
        ax.plot(v, y, "o", color=_COLORS[i], alpha=0.75, ms=5)
        mu = float(v.mean())
        sd = float(v.std(ddof=1)) if v.size > 1 else 0.0  # drawn as no bar; labelled n/a
        ax.errorbar([mu], [i + 0.3], xerr=[[sd], [sd]], fmt="D", color=_COLORS[i], capsize=4,
                    label=f"{m}: {mu:.1f} ± {f'{sd:.1f}' if v.size > 1 else 'n/a'} ms "
                          f"(n={v.size})")
    names = list(methods)
    if reference is not None:
        y0 = len(methods)
        n = f" (n={reference['n']})" if reference.get("n") else ""
        ax.errorbar([reference["mean_ms"]], [y0], xerr=[[reference["sd_ms"]],
                                                         [reference["sd_ms"]]], fmt="D",
                    color="k", capsize=4,
                    label=f"reference: {reference['mean_ms']} ± {reference['sd_ms']} ms{n}")
        names.append("reference")
    ax.set_yticks(range(len(names)), names)
    ax.set_xlabel("latency threshold (ms)")
    ax.set_title("Participants' thresholds (mean over sessions; bars: ± 1 SD)", fontsize=9)
    ax.set_ylim(-0.5, len(names) + 0.4)
    ax.legend(fontsize=7, loc="upper left", ncol=2, frameon=False)
    return _save(fig, path)


def learning_figure(thresholds: pd.DataFrame, learn: pd.DataFrame, method: str,
                    path: Path) -> Path:
    """Thresholds across sessions, one line per participant, and the pooled slope."""
    plt = _plt()
    comb = thresholds[(thresholds["staircase"] == "all") & (thresholds["method"] == method)]
    comb = comb.assign(threshold_ms=pd.to_numeric(comb["threshold_ms"], errors="coerce"))
    fig, ax = plt.subplots(figsize=(6.5, 3.4))
    fig.subplots_adjust(left=0.1, right=0.98, top=0.91, bottom=0.14)
    for i, (p, g) in enumerate(comb.groupby("participant")):
        g = g.sort_values("session")
        ax.plot(g["session"], g["threshold_ms"], "o-", color=_COLORS[i % len(_COLORS)],
                alpha=0.6, lw=1, ms=4, label=str(p) if i < 12 else None)
    lr = learn[learn["method"] == method]
    title = f"{method} thresholds across sessions"
    if len(lr) and lr["ci_low"].notna().iloc[0]:
        b = float(lr["slope_ms_per_session"].iloc[0])
        lo, hi = float(lr["ci_low"].iloc[0]), float(lr["ci_high"].iloc[0])
        ses = np.sort(comb["session"].unique())
        mid = float(comb["threshold_ms"].mean())
        sm = float(comb["session"].mean())
        ax.plot(ses, mid + b * (ses - sm), "k--", lw=2,
                label=f"slope {b:+.2f} ms/session [{lo:+.2f}, {hi:+.2f}]")
    elif len(lr):
        title += f" ({lr['flags'].iloc[0]})"
    ax.set_xlabel("session")
    ax.set_ylabel("threshold (ms)")
    ax.set_xticks(sorted(comb["session"].unique()))
    ax.set_title(title, fontsize=9)
    ax.legend(fontsize=6, ncol=4, loc="upper right", frameon=False)
    return _save(fig, path)
