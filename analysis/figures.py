"""Report figures, drawn with matplotlib's Agg backend (no display needed), for print.

Every figure is written twice from one drawing: ``NAME.png`` at :data:`DPI` (300) and
``NAME.svg`` (vector, text kept as text), at journal column widths (:data:`SINGLE_IN`,
3.5 in, or :data:`DOUBLE_IN`, 7 in) with 6-8 pt type, laid out by matplotlib's constrained
layout so that no label is cut off; axis limits leave a margin and markers at an edge are
not clipped (a point at 0 ms is drawn whole).

* ``staircases_sub-<id>``: one panel per session and staircase (or per group key, e.g. a
  condition: ``group=``), correct and wrong responses, the counted reversals, and the
  reversal and ML thresholds;
* ``psychometric_sub-<id>``: psignifit-style, one panel per session: proportion correct per
  level with the marker AREA proportional to the trials there (and a legend for it), the
  fit, the threshold with its interval (a horizontal bar at the threshold's proportion
  correct), the guess rate (0.5) and the upper asymptote 1 - lambda;
* ``thresholds``: each participant's thresholds with their intervals (dot plot, one panel
  per method); flagged estimates are drawn hollow and listed under the plot; the group mean
  and SD of the estimates the group statistics use, and a reference result where one is
  asked for;
* ``paired``: thresholds between sessions, one line per participant (only where a
  participant has several sessions); ``paired_conditions``: the same between conditions
  (a study with conditions), one line per participant and session;
* a study with conditions draws its staircase panels per condition and one psychometric
  figure per participant and condition (``psychometric_sub-<id>_<condition>``);
* ``learning``: thresholds across sessions with the within-participant slope (only where a
  participant has several sessions).

The simulator's figures (``latency-lab replay``, the demo's frame strip) are drawn the same
way, in :mod:`analysis.sim_figures`.
"""

from __future__ import annotations

import math
import textwrap
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from pathlib import Path
from typing import TYPE_CHECKING, Any, BinaryIO

import numpy as np
import pandas as pd

from analysis.flags import flag_codes
from analysis.load import SessionData, StaircaseTrack
from labio import write_atomic
from protocols import PsychometricFit

if TYPE_CHECKING:
    from matplotlib.axes import Axes
    from matplotlib.figure import Figure

__all__ = ["DOUBLE_IN", "DPI", "FORMATS", "SINGLE_IN", "learning_figure", "outside_canvas",
           "paired_figure", "psychometric_figure", "staircase_figure", "svg_path",
           "threshold_figure"]

#: Raster resolution of the PNGs (dots per inch).
DPI = 300
#: Journal column widths (inches): single and double column.
SINGLE_IN = 3.5
DOUBLE_IN = 7.0
#: What each figure is written as (the first is the path the functions return).
FORMATS = ("png", "svg")
_COLORS = ("#1f77b4", "#ff7f0e", "#2ca02c", "#9467bd", "#8c564b", "#e377c2", "#17becf",
           "#bcbd22")
#: Type sizes (points) at print size; SVG text stays text; no clock in the files.
_STYLE: dict[str, Any] = {
    "font.size": 7.0, "axes.titlesize": 7.0, "axes.labelsize": 7.0,
    "xtick.labelsize": 6.5, "ytick.labelsize": 6.5, "legend.fontsize": 6.0,
    "figure.titlesize": 8.0, "figure.labelsize": 7.0, "axes.linewidth": 0.6,
    "xtick.major.width": 0.6, "ytick.major.width": 0.6, "lines.linewidth": 1.0,
    "lines.markersize": 4.0, "legend.frameon": False, "svg.fonttype": "none",
    "svg.hashsalt": "latency-lab", "axes.spines.top": False, "axes.spines.right": False,
}
#: Marker area (points^2) per trial is chosen so that the level with the most trials gets
#: this area.
_MAX_AREA = 110.0


def svg_path(png: Path) -> Path:
    """The SVG written beside the PNG ``png``."""
    return Path(png).with_suffix(".svg")


@contextmanager
def _style() -> Iterator[None]:
    import matplotlib

    with matplotlib.rc_context(_STYLE):  # type: ignore[arg-type]
        yield


def _figure(width: float, height: float, **kw: Any) -> Figure:
    """A figure (no pyplot state) with constrained layout.

    matplotlib is imported here, not at the top: it is heavy (about half a second) and only
    the figures need it, so loading and fitting data never pay for it.
    """
    from matplotlib.figure import Figure
    from matplotlib.layout_engine import ConstrainedLayoutEngine

    return Figure(figsize=(width, height), layout=ConstrainedLayoutEngine(w_pad=0.03,
                                                                          h_pad=0.03), **kw)


def _save(fig: Figure, path: Path) -> Path:
    """Write the figure in each of :data:`FORMATS`, whole (:func:`labio.write_atomic`):
    ``path`` (a PNG at :data:`DPI`) and its SVG beside it. Returns ``path``."""
    path = Path(path).with_suffix(".png")
    with _style():
        # lay it out once (in figure fractions, the same at any dpi) and keep that layout
        # for every format, instead of constrained layout's passes at each save
        fig.draw_without_rendering()
        fig.set_layout_engine(None)  # None, not "none": savefig would draw once more
        for fmt in FORMATS:
            def write(f: BinaryIO, fmt: str = fmt) -> None:
                meta = {"Software": None} if fmt == "png" else {"Date": None}
                fig.savefig(f, dpi=DPI, format=fmt, metadata=meta)

            write_atomic(path.with_suffix(f".{fmt}"), write)
    return path


def outside_canvas(fig: Figure, tol_px: float = 0.5) -> list[str]:
    """What of the figure lies outside its canvas once drawn: each visible, non-empty text
    artist whose window extent leaves the figure, and the figure's tight bounding box if it
    does (empty when everything is inside)."""
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.text import Text

    with _style():
        canvas = FigureCanvasAgg(fig)
        canvas.draw()
        r = canvas.get_renderer()
        box = fig.bbox
        # tick labels: matplotlib keeps some beyond the view limits that it does not draw;
        # the drawn ones are in the tight bounding box checked below
        ticks = {id(lab) for ax in fig.axes for axis in (ax.xaxis, ax.yaxis)
                 for tk in (*axis.get_major_ticks(), *axis.get_minor_ticks())
                 for lab in (tk.label1, tk.label2)}
        bad = []
        for t in fig.findobj(Text):
            if id(t) in ticks or not t.get_visible() or not t.get_text().strip():
                continue
            e = t.get_window_extent(r)
            if (e.x0 < box.x0 - tol_px or e.y0 < box.y0 - tol_px or e.x1 > box.x1 + tol_px
                    or e.y1 > box.y1 + tol_px):
                bad.append(f"text {t.get_text()!r} at {e.bounds} outside {box.bounds}")
        tb = fig.get_tightbbox(r)
        inch = fig.bbox_inches
        eps = tol_px / fig.dpi
        if tb is not None and (tb.x0 < inch.x0 - eps or tb.y0 < inch.y0 - eps
                               or tb.x1 > inch.x1 + eps or tb.y1 > inch.y1 + eps):
            bad.append(f"tight bounding box {tb.bounds} outside the canvas {inch.bounds}")
    return bad


def _limits(lo: float, hi: float, frac: float = 0.05) -> tuple[float, float]:
    """``(lo, hi)`` widened by ``frac`` of the span on each side (1 unit if it is empty)."""
    span = hi - lo if hi > lo else max(abs(hi), 1.0)
    return lo - frac * span, hi + frac * span


def _size_counts(max_n: int) -> list[int]:
    """Up to three round trial counts for the marker-size legend (e.g. 5, 20, 50)."""
    nice = [1, 2, 5, 10, 20, 50, 100, 200, 500, 1000, 2000, 5000, 10000]
    le = [c for c in nice if c <= max(max_n, 1)]
    return le[-3:]


def _flag_text(v: object) -> str:
    return "" if v is None or (isinstance(v, float) and math.isnan(v)) else str(v).strip()


def _num(v: object) -> float:
    try:
        f = float(v)  # type: ignore[arg-type]
    except (TypeError, ValueError):
        return math.nan
    return f


# --------------------------------------------------------------------------- staircases
def _group_rows(rows: pd.DataFrame, sd: SessionData, tracks: list[StaircaseTrack],
                key: str) -> pd.DataFrame:
    """The threshold rows that belong to one panel: the staircase's own rows for a panel of
    one staircase, ``all`` for a panel of all of them, a condition's ``all`` rows where the
    table has a ``condition`` column."""
    sel = rows[rows["session"] == sd.session]
    if len(tracks) == 1 and len(sd.tracks) > 1:
        return sel[sel["staircase"].astype(str) == str(tracks[0].index)]
    if len(tracks) == len(sd.tracks):
        return sel[sel["staircase"].astype(str) == "all"]
    if "condition" in sel:
        return sel[(sel["condition"].astype(str) == key)
                   & (sel["staircase"].astype(str) == "all")]
    return sel[:0]


def staircase_figure(sessions: list[SessionData], rows: pd.DataFrame, method: str,
                     path: Path, *, group: Callable[[StaircaseTrack], str] | None = None
                     ) -> Path:
    """Staircase tracks of one participant's sessions: one panel per session and group key.

    ``group`` maps a staircase to its panel's key (default: each staircase its own panel;
    a condition's name puts a condition's staircases together). Each panel shows its
    reversal and ``method`` thresholds from ``rows`` (the participant's threshold rows).
    """
    from matplotlib.lines import Line2D

    key_of = group or (lambda tr: f"staircase {tr.index}")
    panels: list[tuple[SessionData, str, list[StaircaseTrack]]] = []
    for sd in sessions:
        keyed: dict[str, list[StaircaseTrack]] = {}
        for tr in sd.tracks:
            keyed.setdefault(key_of(tr), []).append(tr)
        panels += [(sd, k, v) for k, v in keyed.items()] or [(sd, "no staircases", [])]
    per_ses = max(sum(1 for p in panels if p[0] is sd) for sd in sessions) if sessions else 1
    ncols = max(1, min(per_ses, 3))
    grid: list[list[tuple[SessionData, str, list[StaircaseTrack]] | None]] = []
    for sd in sessions:
        mine = [p for p in panels if p[0] is sd]
        for i in range(0, len(mine), ncols):
            row: list[Any] = list(mine[i:i + ncols])
            grid.append(row + [None] * (ncols - len(row)))
    nrows = max(len(grid), 1)
    levels = np.concatenate([np.zeros(0)] + [tr.levels_ms for sd in sessions
                                             for tr in sd.tracks]).astype(float)
    levels = levels[np.isfinite(levels)]
    ylim = _limits(float(levels.min()), float(levels.max()), 0.08) if levels.size else (
        -1.0, 1.0)
    with _style():
        fig = _figure(SINGLE_IN if ncols == 1 else DOUBLE_IN, 0.55 + 1.55 * nrows)
        axes = fig.subplots(nrows, ncols, squeeze=False, sharey=True)
        for r, row in enumerate(grid):
            for c, cell in enumerate(row):
                ax = axes[r, c]
                if cell is None:
                    ax.set_visible(False)
                    continue
                sd, key, tracks = cell
                longest = 1
                for tr in tracks:
                    col = _COLORS[tr.index % len(_COLORS)]
                    x = np.arange(tr.levels_ms.size)
                    longest = max(longest, int(tr.levels_ms.size))
                    if not x.size:  # (an empty unclipped line upsets the layout)
                        ax.text(0.5, 0.5, f"staircase {tr.index}: no trials", ha="center",
                                transform=ax.transAxes)
                        continue
                    ax.plot(x, tr.levels_ms, "-", color=col, lw=0.8, alpha=0.8)
                    ok = tr.correct.astype(bool)
                    for sel_, face in ((ok, col), (~ok, "white")):
                        if sel_.any():
                            ax.plot(x[sel_], tr.levels_ms[sel_], "o", mfc=face, mec=col,
                                    ms=2.6, mew=0.7, clip_on=False)
                    if tr.reversal_trials.size:
                        ax.plot(tr.reversal_trials, tr.reversal_levels_ms, "s", mfc="none",
                                mec="k", ms=5, mew=0.6, clip_on=False, zorder=3)
                sel = _group_rows(rows, sd, tracks, key)
                said = []
                for meth, style, short in (("reversals", "--", "rev."), (method, "-", "ML")):
                    rr = sel[sel["method"] == meth]
                    v = _num(rr["threshold_ms"].iloc[0]) if len(rr) else math.nan
                    if math.isfinite(v):
                        ax.axhline(v, color="0.25", ls=style, lw=0.8, zorder=1)
                        said.append(f"{short} {v:.1f} ms")
                ax.set_title(f"ses-{sd.session}, {key}" + (f": {', '.join(said)}"
                                                           if said else ""))
                ax.set_xlim(*_limits(0.0, float(longest - 1), 0.03))
                ax.set_ylim(*ylim)
        handles = [
            Line2D([], [], ls="none", marker="o", color="0.3", ms=3, label="correct"),
            Line2D([], [], ls="none", marker="o", mfc="white", mec="0.3", ms=3,
                   label="wrong"),
            Line2D([], [], ls="none", marker="s", mfc="none", mec="k", ms=5,
                   label="counted reversal"),
            Line2D([], [], ls="--", color="0.25", label="reversal threshold"),
            Line2D([], [], ls="-", color="0.25", label=f"{method} threshold"),
        ]
        fig.legend(handles=handles, loc="outside lower center", ncol=5)
        for c in range(ncols):  # the x label under the lowest panel of each column
            shown = [axes[r, c] for r in range(nrows) if axes[r, c].get_visible()]
            if shown:
                shown[-1].set_xlabel("trial within staircase")
        fig.supylabel("injected latency (ms)")
        if sessions:
            fig.suptitle(f"sub-{sessions[0].participant}: staircase tracks")
        return _save(fig, path)


# --------------------------------------------------------------------------- psychometric
def psychometric_figure(sessions: list[SessionData], fits: dict[tuple[int, str],
                        PsychometricFit], path: Path, *, ci: dict[int, tuple[float, float]],
                        flags: dict[int, str] | None = None, title: str | None = None
                        ) -> Path:
    """psignifit-style plots, one panel per session: proportion correct per level (marker
    area proportional to the trials), the fit, the threshold and its interval, the guess and
    1 - lambda lines. ``flags`` (per session) is printed under a panel's title; ``title``
    (e.g. a condition's name) above the panels."""
    from matplotlib.lines import Line2D

    n = len(sessions)
    cols = 1 if n <= 1 else 2
    nrows = max(1, (n + cols - 1) // cols)
    used = [f for f in (fits.get((sd.session, "all")) for sd in sessions)
            if f is not None and f.n > 0]
    max_n = max((int(f.n_trials.max()) for f in used), default=1)
    per_trial = _MAX_AREA / max(max_n, 1)
    with _style():
        fig = _figure(SINGLE_IN if cols == 1 else DOUBLE_IN, 0.75 + 2.3 * nrows)
        axes = fig.subplots(nrows, cols, squeeze=False)
        for ax in axes.ravel()[n:]:
            ax.set_visible(False)
        for ax, sd in zip(axes.ravel(), sessions, strict=False):
            fit = fits.get((sd.session, "all"))
            if fit is None or fit.n == 0:
                ax.set_title(f"sub-{sd.participant} ses-{sd.session}: no trials")
                ax.set_axis_off()
                continue
            _psychometric_panel(ax, sd, fit, ci.get(sd.session), per_trial,
                                (flags or {}).get(sd.session, ""))
        counts = _size_counts(max_n)
        handles = [Line2D([], [], ls="none", marker="o", color="#1f77b4", alpha=0.6,
                          mec="none", ms=math.sqrt(per_trial * k), label=f"{k} trials")
                   for k in counts]
        handles += [
            Line2D([], [], color="k", label="fit"),
            Line2D([], [], color="C3", marker="o", ms=3, label="threshold, CI"),
            Line2D([], [], color="0.45", ls=":", label="guess 0.5"),
            Line2D([], [], color="0.45", ls="--", label="1 − λ (lapse)"),
        ]
        fig.legend(handles=handles, loc="outside lower center", ncol=4 if cols == 1 else 7,
                   handletextpad=0.4, columnspacing=1.0, borderaxespad=0.2)
        fig.supylabel("proportion correct")
        if title:
            fig.suptitle(f"condition {title}")
        return _save(fig, path)


def _psychometric_panel(ax: Axes, sd: SessionData, fit: PsychometricFit,
                        ci: tuple[float, float] | None, per_trial: float, flags: str) -> None:
    t = fit.threshold()
    lo, hi = ci if ci is not None else (math.nan, math.nan)
    pc = fit.n_correct / np.maximum(fit.n_trials, 1)
    lapse = float(fit.params.get("lapse", 0.0))
    ends = [float(fit.levels.max()), t] + [v for v in (lo, hi) if math.isfinite(v)]
    x_hi = max(max(ends) * 1.1, 1.0)
    x_lo = min(0.0, float(fit.levels.min()))
    xlim = _limits(x_lo, x_hi, 0.04)
    y_lo = min(0.4, float(pc.min()) - 0.06)
    ax.set_xlim(*xlim)
    ax.set_ylim(y_lo, 1.04)
    xs = np.linspace(max(x_lo, 0.0), xlim[1], 300)
    ax.axhline(fit.guess, color="0.45", ls=":", lw=0.8, zorder=1)
    ax.axhline(1.0 - lapse, color="0.45", ls="--", lw=0.8, zorder=1)
    ax.plot(xs, fit.predict(xs), "k-", lw=1.1, zorder=2)
    ax.scatter(fit.levels, pc, s=per_trial * fit.n_trials, c="#1f77b4", alpha=0.6,
               edgecolors="none", clip_on=False, zorder=3)
    ax.plot([t, t], [y_lo, fit.p_threshold], color="C3", lw=0.7, ls="-", zorder=2)
    if math.isfinite(lo) and math.isfinite(hi):
        ax.errorbar([t], [fit.p_threshold], xerr=[[max(t - lo, 0.0)], [max(hi - t, 0.0)]],
                    fmt="o", color="C3", capsize=2.5, ms=3, elinewidth=1.0, zorder=4,
                    clip_on=False)
        what = f"{t:.1f} ms [{lo:.1f}, {hi:.1f}]"
    else:
        ax.plot([t], [fit.p_threshold], "o", color="C3", ms=3, zorder=4, clip_on=False)
        what = f"{t:.1f} ms (no interval)"
    title = (f"sub-{sd.participant} ses-{sd.session}: {what}\n"
             f"p = {fit.p_threshold:.3f}, λ = {lapse:.3f}, {fit.n} trials")
    codes = flag_codes(flags)
    if codes:
        title += "\n" + "\n".join(textwrap.wrap("flags: " + ", ".join(codes), 56))
    ax.set_title(title, loc="left")
    ax.set_xlabel("injected latency (ms)")


# --------------------------------------------------------------------------- thresholds
def _combined(thresholds: pd.DataFrame) -> pd.DataFrame:
    comb = thresholds[thresholds["staircase"].astype(str) == "all"].copy()
    for c in ("threshold_ms", "ci_low_ms", "ci_high_ms"):
        comb[c] = pd.to_numeric(comb[c], errors="coerce") if c in comb else math.nan
    comb["flagged"] = [bool(_flag_text(v)) for v in comb.get("flags", [""] * len(comb))]
    comb["used"] = [not _flag_text(v) for v in comb.get("excluded", [""] * len(comb))]
    return comb[comb["threshold_ms"].notna()]


def _flag_lines(comb: pd.DataFrame, width: int, most: int = 10) -> list[str]:
    items = [f"sub-{r['participant']} ses-{r['session']} {r['method']}: "
             f"{', '.join(flag_codes(r['flags']))}"
             for r in comb[comb["flagged"]].to_dict("records")]
    if not items:
        return []
    lines = textwrap.wrap("Hollow: flagged estimates (thresholds.csv names why): "
                          + "; ".join(items), width)
    if len(lines) > most:
        lines = [*lines[:most - 1], f"... and more: {len(items)} flagged estimates in all, "
                                    "listed in thresholds.csv"]
    return lines


def _errorbar(ax: Axes, x: float, y: float, lo: float, hi: float, color: str, hollow: bool,
              horizontal: bool = True, marker: str = "o") -> None:
    kw: dict[str, Any] = {"fmt": marker, "color": color, "ms": 3.5, "capsize": 0,
                          "elinewidth": 0.9, "mew": 0.9, "clip_on": False, "zorder": 3}
    if hollow:
        kw["mfc"] = "white"
    if math.isfinite(lo) and math.isfinite(hi):
        mid = x if horizontal else y
        err = [[max(mid - lo, 0.0)], [max(hi - mid, 0.0)]]
        if horizontal:
            ax.errorbar([x], [y], xerr=err, **kw)
        else:
            ax.errorbar([x], [y], yerr=err, **kw)
    else:
        kw.pop("capsize"), kw.pop("elinewidth")
        ax.errorbar([x], [y], **kw)


def threshold_figure(thresholds: pd.DataFrame, method: str, path: Path, *,
                     reference: dict[str, Any] | None = None) -> Path:
    """Each participant's thresholds (staircase ``all``) with their intervals, one panel per
    method; flagged estimates hollow and listed; the group mean +- SD of the participants'
    means over the estimates the group statistics use; a reference result (``mean_ms``,
    ``sd_ms``, optional ``n``; e.g. the paper's) where one is given."""
    from matplotlib.layout_engine import ConstrainedLayoutEngine
    from matplotlib.lines import Line2D
    from matplotlib.patches import Patch

    comb = _combined(thresholds)
    methods = [m for m in ("reversals", method) if (comb["method"] == m).any()] or [method]
    people = sorted(comb["participant"].astype(str).unique())
    # one row offset and colour per session (and condition, in a study with conditions)
    conds = (comb["condition"].fillna("").astype(str) if "condition" in comb
             else pd.Series([""] * len(comb), index=comb.index))
    keys: list[Any] = list(zip(comb["session"], conds, strict=True))
    comb = comb.assign(key=keys)
    sessions = list(dict.fromkeys(sorted(comb["key"], key=lambda k: (k[0], ""))))
    if len({k[1] for k in sessions}) > 1:
        order = list(dict.fromkeys(conds))
        sessions = sorted(sessions, key=lambda k: (k[0], order.index(k[1])))
    several_ses = len({k[0] for k in sessions}) > 1

    def label(k: tuple[Any, str]) -> str:
        if not k[1]:
            return f"ses-{k[0]}"
        return f"{k[1]}, ses-{k[0]}" if several_ses else k[1]

    width = SINGLE_IN if len(methods) == 1 else DOUBLE_IN
    notes = _flag_lines(comb[comb["method"].isin(methods)], 105 if width > 5 else 52)
    height = 1.2 + 0.17 * max(len(people), 3) + 0.11 * len(notes)
    with _style():
        fig = _figure(width, height)
        axes = fig.subplots(1, len(methods), squeeze=False, sharey=True)[0]
        off = {s: (i - (len(sessions) - 1) / 2) * min(0.6 / max(len(sessions), 1), 0.25)
               for i, s in enumerate(sessions)}
        xs = comb["threshold_ms"].to_list()
        xs += [v for v in comb["ci_low_ms"].to_list() + comb["ci_high_ms"].to_list()
               if math.isfinite(v)]
        if reference is not None:
            xs += [reference["mean_ms"] - reference["sd_ms"],
                   reference["mean_ms"] + reference["sd_ms"]]
        xlim = _limits(min(0.0, min(xs, default=0.0)), max(xs, default=1.0), 0.04)
        for ax, m in zip(axes, methods, strict=True):
            g = comb[comb["method"] == m]
            for r in g.to_dict("records"):
                y = people.index(str(r["participant"])) + off[r["key"]]
                col = _COLORS[sessions.index(r["key"]) % len(_COLORS)]
                _errorbar(ax, float(r["threshold_ms"]), y, float(r["ci_low_ms"]),
                          float(r["ci_high_ms"]), col, bool(r["flagged"]))
            per = g[g["used"]].groupby("participant")["threshold_ms"].mean().to_numpy(float)
            if len({k[1] for k in sessions}) > 1:  # the group line of the first condition
                first = sessions[0][1]
                gg = g[g["used"] & (g["key"].map(lambda k: k[1]) == first)]
                per = gg.groupby("participant")["threshold_ms"].mean().to_numpy(float)
            if per.size:
                mu = float(per.mean())
                ax.axvline(mu, color="k", lw=0.8, zorder=1)
                if per.size > 1:
                    sd = float(per.std(ddof=1))
                    ax.axvspan(mu - sd, mu + sd, color="0.85", lw=0, zorder=0)
                    what = f"{mu:.1f} ± {sd:.1f} ms"
                else:
                    what = f"{mu:.1f} ms (SD n/a)"
                which = (f" ({sessions[0][1]})" if len({k[1] for k in sessions}) > 1
                         else "")
                ax.set_title(f"{m}: group{which} {what}, n = {per.size}")
            else:
                ax.set_title(f"{m}: no estimate left for the group")
            if reference is not None:
                rm, rs = float(reference["mean_ms"]), float(reference["sd_ms"])
                ax.axvline(rm, color="C3", lw=0.8, ls="--", zorder=1)
                ax.axvspan(rm - rs, rm + rs, facecolor="none", edgecolor="C3", hatch="////",
                           lw=0, alpha=0.5, zorder=0)
            ax.set_xlim(*xlim)
            ax.set_xlabel("latency threshold (ms)")
            ax.grid(axis="y", color="0.92", lw=0.5)
        axes[0].set_yticks(range(len(people)), [f"sub-{p}" for p in people])
        axes[0].set_ylim(len(people) - 0.5, -0.5)
        handles: list[Any] = [Line2D([], [], ls="-", marker="o", color=_COLORS[i % 8], ms=3.5,
                                     label=label(s)) for i, s in enumerate(sessions)]
        handles += [Line2D([], [], ls="none", marker="o", mfc="white", mec="0.3", ms=3.5,
                           label="flagged"),
                    Patch(facecolor="0.85", edgecolor="k", lw=0.6,
                          label="group mean ± SD (used estimates)")]
        if reference is not None:
            rn = f", n = {reference['n']}" if reference.get("n") else ""
            handles.append(Patch(facecolor="none", edgecolor="C3", hatch="////",
                                 label=f"reference {reference['mean_ms']} ± "
                                       f"{reference['sd_ms']} ms{rn}"))
        # above the panels: the list of flagged estimates goes under them
        fig.legend(handles=handles, loc="outside upper center",
                   ncol=min(len(handles), 6 if width > 5 else 3))
        if notes:
            eng = fig.get_layout_engine()
            if isinstance(eng, ConstrainedLayoutEngine):
                eng.set(rect=(0, (0.11 * len(notes) + 0.05) / height, 1,
                              1 - (0.11 * len(notes) + 0.05) / height))
            fig.text(0.01, 0.01, "\n".join(notes), fontsize=5.5, va="bottom", ha="left",
                     linespacing=1.25)
        return _save(fig, path)


def paired_figure(thresholds: pd.DataFrame, method: str, path: Path, *,
                  by: str = "session", order: list[Any] | None = None) -> Path:
    """Thresholds between the levels of ``by`` (``"session"`` or ``"condition"``, in
    ``order``, default sorted), one line per participant joining its estimates (per
    participant and session when ``by`` is the condition), with intervals; flagged estimates
    hollow; the mean of the estimates the group statistics use per level (black)."""
    from matplotlib.lines import Line2D

    comb = _combined(thresholds)
    methods = [m for m in ("reversals", method) if (comb["method"] == m).any()] or [method]
    if by in comb and by == "condition":
        comb = comb.assign(condition=comb["condition"].fillna("").astype(str))
    levels = (list(order) if order is not None else sorted(comb[by].unique())) \
        if by in comb else []
    comb = comb[comb[by].isin(levels)] if by in comb else comb
    people = sorted(comb["participant"].astype(str).unique())
    width = SINGLE_IN if len(methods) == 1 else DOUBLE_IN
    with _style():
        fig = _figure(width, 2.7)
        axes = fig.subplots(1, len(methods), squeeze=False, sharey=True)[0]
        ys = comb["threshold_ms"].to_list() + [
            v for v in comb["ci_low_ms"].to_list() + comb["ci_high_ms"].to_list()
            if math.isfinite(v)]
        ylim = _limits(min(0.0, min(ys, default=0.0)), max(ys, default=1.0), 0.05)
        jit = {p: (i - (len(people) - 1) / 2) * min(0.3 / max(len(people), 1), 0.04)
               for i, p in enumerate(people)}
        for ax, m in zip(axes, methods, strict=True):
            g = comb[comb["method"] == m]
            for i, p in enumerate(people):
                gp_all = g[g["participant"].astype(str) == p]
                lines = ([gp_all] if by == "session" else
                         [x for _, x in gp_all.groupby("session")])
                col = _COLORS[i % len(_COLORS)]
                for gp in lines:
                    gp = gp.sort_values(by, key=lambda c: c.map(levels.index))
                    x = [levels.index(v) + jit[p] for v in gp[by]]
                    ax.plot(x, gp["threshold_ms"], "-", color=col, lw=0.7, alpha=0.7,
                            zorder=2)
                    for xx, r in zip(x, gp.to_dict("records"), strict=True):
                        _errorbar(ax, xx, float(r["threshold_ms"]), float(r["ci_low_ms"]),
                                  float(r["ci_high_ms"]), col, bool(r["flagged"]),
                                  horizontal=False)
            mean = g[g["used"]].groupby(by)["threshold_ms"].mean()
            mean = mean.reindex([v for v in levels if v in mean.index])
            if len(mean):  # (an empty unclipped line upsets the layout)
                ax.plot([levels.index(v) for v in mean.index], mean.to_numpy(float), "D-",
                        color="k", ms=4, lw=1.4, zorder=4, clip_on=False)
            ax.set_xticks(range(len(levels)), [f"{by[:3]}-{v}" if by == "session" else str(v)
                                               for v in levels])
            ax.set_xlim(-0.4, len(levels) - 0.6)
            ax.set_ylim(*ylim)
            ax.set_title(f"{m}: paired by {by}")
        axes[0].set_ylabel("latency threshold (ms)")
        fig.legend(handles=[Line2D([], [], color="0.5", lw=0.7, marker="o", ms=3,
                                   label="a participant (bars: CI)"),
                            Line2D([], [], ls="none", marker="o", mfc="white", mec="0.3",
                                   ms=3.5, label="flagged"),
                            Line2D([], [], color="k", marker="D", ms=4,
                                   label="mean of used estimates")],
                   loc="outside lower center", ncol=3)
        return _save(fig, path)


def learning_figure(thresholds: pd.DataFrame, learn: pd.DataFrame, method: str,
                    path: Path) -> Path:
    """Thresholds across sessions, one line per participant, and the pooled slope."""
    comb = thresholds[(thresholds["staircase"].astype(str) == "all")
                      & (thresholds["method"] == method)]
    comb = comb.assign(threshold_ms=pd.to_numeric(comb["threshold_ms"], errors="coerce"))
    ses = np.sort(comb["session"].unique())
    with _style():
        fig = _figure(SINGLE_IN, 2.9)
        ax = fig.subplots()
        for i, (p, g) in enumerate(comb.groupby("participant")):
            g = g.sort_values("session")
            ax.plot(g["session"], g["threshold_ms"], "o-", color=_COLORS[i % len(_COLORS)],
                    alpha=0.6, lw=0.8, ms=3, clip_on=False,
                    label=f"sub-{p}" if i < 12 else None)
        lr = learn[learn["method"] == method]
        title = f"{method} thresholds across sessions"
        if len(lr) and pd.notna(lr["ci_low"].iloc[0]):
            b = float(lr["slope_ms_per_session"].iloc[0])
            lo, hi = float(lr["ci_low"].iloc[0]), float(lr["ci_high"].iloc[0])
            mid = float(comb["threshold_ms"].mean())
            sm = float(comb["session"].mean())
            slope = ax.plot(ses, mid + b * (ses - sm), "k--", lw=1.6)
            ax.legend(slope, [f"slope {b:+.2f} ms/session [{lo:+.2f}, {hi:+.2f}]"],
                      loc="upper right")
        elif len(lr):
            title += f"\n({lr['flags'].iloc[0]})"
        v = comb["threshold_ms"].dropna()
        ax.set_ylim(*_limits(min(0.0, float(v.min()) if len(v) else 0.0),
                             float(v.max()) if len(v) else 1.0, 0.05))
        if ses.size:
            ax.set_xlim(*_limits(float(ses.min()), float(ses.max()), 0.06))
            ax.set_xticks(ses)
        ax.set_xlabel("session")
        ax.set_ylabel("threshold (ms)")
        ax.set_title(title)
        fig.legend(handles=ax.get_lines()[:min(len(comb["participant"].unique()), 12)],
                   loc="outside lower center", ncol=4, fontsize=5.5, handlelength=1.5,
                   columnspacing=1.0)
        return _save(fig, path)
