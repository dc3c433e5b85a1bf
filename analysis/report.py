"""``latency-lab analyze``: a data directory into thresholds, group statistics, figures, reports.

:func:`analyze` writes, into ``REPORT_DIR``:

``thresholds.csv``
    One row per participant, session, staircase (``0``, ``1``, ... or ``all``) and method
    (``reversals``, ``ml_<function>``): ``participant, session, staircase, method,
    threshold_ms, ci_low_ms, ci_high_ms, flags``, then ``sd_ms, n_trials, n_reversals,
    p_threshold, slope, lapse, deviance, deviance_p, true_threshold_ms`` (the last only for
    simulated studies), ..., ``excluded`` (why the group statistics left the row out; empty
    where they use it). ``flags``: :mod:`analysis.flags`. ``n/a``: undefined or not
    applicable (never 0).
``summary.csv``
    Group statistics per method and session (:func:`analysis.group.group_summary`), of the
    estimates left after the exclusions (:mod:`analysis.exclusions`; by default every
    flagged estimate is left out), with ``n_excluded`` and ``excluded`` saying which.
``learning.csv``
    The within-participant slope of threshold over sessions, per method.
``comparisons.csv``
    Only for a study with conditions: per participant, session and pair of conditions the
    likelihood-ratio tests of a shared threshold (and slope) with their bootstrap p-values,
    and the threshold difference with its interval; a ``group`` row per pair (the mean
    paired difference, its interval, a paired t test, Cohen's d_z): :mod:`analysis.compare`.
    ``thresholds.csv``, ``summary.csv`` and ``learning.csv`` name each row's ``condition``
    (empty without conditions).
``summary.json``
    All of the above plus the options, the reference asked for (``paper`` and
    ``reference``: null unless ``--reference-ms`` or the study config gives one), the
    exclusions, the notes, the warnings (what was cut short, also at the top of both
    reports) and versions.
``figures/``
    The figures (:mod:`analysis.figures`), each as a PNG at 300 dpi and an SVG; the paired
    and learning plots only where a participant has several sessions.
``report.md`` and ``report.html``
    The human report; the HTML embeds its figures' PNGs (it needs no other file) and links
    their SVGs; the Markdown links both.
``bids/``
    The BIDS export, a dataset of its own (:mod:`analysis.bids`).

Every file is written whole to a temporary name and renamed, so a crash leaves the previous
report or the new one, not half of either. The data directory is only read.
"""

from __future__ import annotations

import base64
import html
import json
import math
import os
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd

from analysis import figures as figs
from analysis._errors import AnalysisFileNotFoundError, DataError
from analysis.bids import check_bids_dir, export_bids
from analysis.compare import COMPARISON_COLUMNS, comparisons_table
from analysis.estimates import (
    THRESHOLD_COLUMNS,
    TOTAL_COLUMNS,
    AnalysisOptions,
    condition_of,
    fit_key,
    session_thresholds,
)
from analysis.exclusions import Exclusions, mark_excluded
from analysis.flags import FLAGS
from analysis.group import group_summary, learning
from analysis.load import StudyData, load_data
from labio import write_atomic, write_text_atomic
from protocols import PsychometricFit
from protocols.schema import software_version

__all__ = ["AnalysisResult", "analyze"]

Progress = Callable[[int, int, str], Any]


@dataclass
class AnalysisResult:
    """What :func:`analyze` computed and where it wrote it.

    Attributes
    ----------
    thresholds, summary, learning : pandas.DataFrame
    study : StudyData
    out_dir : Path
    files : dict of str to Path
        Every file written, by role.
    seconds : float
    exclusions : Exclusions
        What the group statistics left out (explicit exclusions, flags).
    reference : dict or None
        The reference result shown beside the group's (``mean_ms``, ``sd_ms``, ``n``), if
        one was asked for.
    """

    thresholds: pd.DataFrame
    summary: pd.DataFrame
    learning: pd.DataFrame
    study: StudyData
    out_dir: Path
    options: AnalysisOptions
    files: dict[str, Path] = field(default_factory=dict)
    seconds: float = 0.0
    exclusions: Exclusions = field(default_factory=Exclusions)
    reference: dict[str, Any] | None = None
    comparisons: pd.DataFrame = field(
        default_factory=lambda: pd.DataFrame(columns=list(COMPARISON_COLUMNS)))

    @property
    def conditions(self) -> list[str]:
        """The study's condition names in order ([] where it has none)."""
        out: list[str] = []
        for sd in self.study.sessions:
            out += [c for c in getattr(sd.study, "condition_names", ()) or () if c not in out]
        return out

    def exclusion_lines(self) -> list[str]:
        """What the group statistics left out and why, one line each (the reports' and the
        terminal's Exclusions)."""
        ex = self.exclusions
        out = [f"{e.label}{'' if e.session is not None else ' (every session)'}: excluded"
               + (f", {e.reason}" if e.reason else ", no reason given")
               + (f" [{e.source}]" if e.source else "") for e in ex.entries]
        codes = ex.excluding_codes()
        if codes is None:
            out.append("Flagged estimates are left out of the group statistics "
                       "(--include-flagged keeps them).")
        elif codes:
            out.append(f"Estimates with the flags {', '.join(sorted(codes))} are left out of "
                       f"the group statistics (--exclude-flags); other flagged ones are kept.")
        else:
            out.append("Flagged estimates are kept in the group statistics "
                       "(--include-flagged).")
        comb = self.thresholds[self.thresholds["staircase"] == "all"]
        for method, g in comb.groupby("method", sort=False):
            left = g[g["excluded"].fillna("").astype(str) != ""] if "excluded" in g else g[:0]
            if len(left):
                out.append(f"{method}: {len(left)} of {len(g)} estimates left out: " + "; ".join(
                    f"sub-{r['participant']}/ses-{r['session']} ({r['excluded']})"
                    for r in left.to_dict("records")))
            else:
                out.append(f"{method}: none of {len(g)} estimates left out.")
        return out

    def group_row(self, method: str | None = None) -> dict[str, Any]:
        """The group statistics of ``method`` (default the ML method) over participants."""
        m = method or self.options.method
        s = self.summary[self.summary["method"] == m]
        pick = s[s["session"] == "all"] if (s["session"] == "all").any() else s.head(1)
        return {str(k): v for k, v in pick.iloc[0].to_dict().items()} if len(pick) else {}


def _csv(df: pd.DataFrame, path: Path) -> Path:
    """A table as CSV, ``n/a`` where a value is undefined or not applicable."""
    return write_text_atomic(path, df.to_csv(index=False, float_format="%.6g", na_rep="n/a"))


def _jsonable(v: Any) -> Any:
    if isinstance(v, dict):
        return {str(k): _jsonable(x) for k, x in v.items()}
    if isinstance(v, list | tuple):
        return [_jsonable(x) for x in v]
    if isinstance(v, np.generic):
        v = v.item()
    if isinstance(v, float) and not math.isfinite(v):
        return None
    if v is pd.NA or (isinstance(v, float) and math.isnan(v)):
        return None
    if isinstance(v, Path):
        return str(v)
    return v


def _records(df: pd.DataFrame) -> list[dict[str, Any]]:
    return [_jsonable({k: (None if (isinstance(v, float) and math.isnan(v)) else v)
                       for k, v in r.items()}) for r in df.to_dict("records")]


def _truth(study: StudyData) -> dict[tuple[str, int, str], float]:
    """The true thresholds of a simulated study by participant, session and condition
    ("" where the truth names none)."""
    if not study.truth:
        return {}
    out = {}
    for t in study.truth.get("truth", []):
        try:
            out[(str(t["participant"]), int(t["session"]), str(t.get("condition") or ""))] = \
                float(t["threshold_ms"])
        except (KeyError, TypeError, ValueError):
            raise DataError(f"{study.root / 'simulation.json'}: a truth entry lacks "
                            f"participant, session or threshold_ms") from None
    return out


def _fmt(v: Any, nd: int = 2) -> str:
    if v is None or v is pd.NA or (isinstance(v, float) and math.isnan(v)):
        return "n/a"
    if isinstance(v, float):
        return f"{v:.{nd}f}"
    return str(v)


def _plural(n: int, word: str) -> str:
    return f"{n} {word}{'' if n == 1 else 's'}"


def _count(study: StudyData) -> str:
    return (f"{_plural(len(study.sessions), 'session')}, "
            f"{_plural(len(study.participants), 'participant')}")


def _md_table(df: pd.DataFrame, cols: list[str]) -> str:
    head = "| " + " | ".join(cols) + " |\n|" + "|".join("---" for _ in cols) + "|\n"
    body = "".join("| " + " | ".join(_fmt(r[c]) for c in cols) + " |\n"
                   for r in df.to_dict("records"))
    return head + body


def _html_table(df: pd.DataFrame, cols: list[str]) -> str:
    head = "".join(f"<th>{html.escape(c)}</th>" for c in cols)
    body = "".join("<tr>" + "".join(f"<td>{html.escape(_fmt(r[c]))}</td>" for c in cols)
                   + "</tr>" for r in df.to_dict("records"))
    return f"<table><thead><tr>{head}</tr></thead><tbody>{body}</tbody></table>"


def _group_line(res: AnalysisResult) -> str:
    g = res.group_row()
    if not g:
        return "No group result."
    sd = _fmt(g.get("sd_ms"), 1)
    ci = (f", {int(res.options.ci_level * 100)} % CI of the mean [{_fmt(g['ci_low_ms'], 1)}, "
          f"{_fmt(g['ci_high_ms'], 1)}] ms" if g.get("ci_low_ms") is not None
          and not pd.isna(g.get("ci_low_ms")) else "")
    n = int(g["n"])
    who = f"{n} participant{'s' if n != 1 else ''}"
    mean = _fmt(g.get("mean_ms"), 1)
    left = int(g.get("n_excluded") or 0)
    out = (f"Group threshold ({g['method']}): {mean} ms, SD {sd} ms across {who}{ci}"
           + (f"; {left} estimate{'s' if left != 1 else ''} left out (see Exclusions)"
              if left else "") + ".")
    ref = res.reference
    if ref is not None:
        rn = f" across {ref['n']} participants" if ref.get("n") else ""
        out += f" Reference: {ref['mean_ms']:.1f} ms, SD {ref['sd_ms']:.1f} ms{rn}."
    return out


def _methods(o: AnalysisOptions, study: StudyData) -> list[str]:
    used = sorted({s.study.reversals_used for s in study.sessions})
    k = o.reversals if o.reversals else (
        f"{'/'.join(map(str, used))} (the study config's reversals_used)")
    lapse = (f"free in [{o.lapse[0]:g}, {o.lapse[1]:g}]" if isinstance(o.lapse, tuple)
             else f"fixed at {o.lapse:g}")
    return [
        f"reversals: the mean of each staircase's last {k} counted reversals, skipping the "
        f"first {o.skip}; staircase 'all' is the mean of the staircases. No interval: "
        f"successive reversals are correlated, so one from their SD would be too narrow.",
        f"{o.method}: maximum-likelihood fit of all main-phase trials (and of each "
        f"staircase's), guess rate 0.5, lapse rate {lapse}, the threshold at the staircases' "
        f"target proportion correct and bounded by their floor and ceiling. "
        f"{o.ci_level:.0%} intervals: {'expanded ' if o.expanded else ''}{o.ci_kind} "
        f"bootstrap, {o.n_boot} samples per set. Goodness of fit: the deviance and its "
        f"parametric-bootstrap p-value (Wichmann & Hill 2001).",
    ]


def _warnings_md(warnings: list[str]) -> list[str]:
    """The report's warnings section, at the top: what was cut short (empty if nothing)."""
    if not warnings:
        return []
    return ["## Warnings", "", f"**{len(warnings)} warning(s): read them before the results.**", "",
            *[f"* {w}" for w in warnings], ""]


def _warnings_html(warnings: list[str]) -> list[str]:
    if not warnings:
        return []
    return ["<h2>Warnings</h2><p><strong>" + f"{len(warnings)} warning(s): data were cut "
            "short.</strong></p><ul class='warnings'>"
            + "".join(f"<li>{html.escape(w)}</li>" for w in warnings) + "</ul>"]


def _baseline_table(study: StudyData) -> pd.DataFrame:
    """One row per session: its baseline (``session.json``), spread, refresh rate, and its
    flagged trials and missed frames (main phase)."""
    rows = []
    for sd in study.sessions:
        m = sd.main
        missed = sum(int(pd.to_numeric(m[c], errors="coerce").fillna(0).sum())
                     for c in ("frames_missed_interval1", "frames_missed_interval2")
                     if c in m)
        rows.append({"participant": sd.participant, "session": sd.session,
                     "baseline_ms": sd.baseline_ms, "baseline_iqr_ms": sd.baseline_iqr_ms,
                     "refresh_hz": sd.refresh_hz, "flagged_trials": sd.flagged_trials,
                     "frames_missed": missed})
    return pd.DataFrame(rows, columns=["participant", "session", "baseline_ms",
                                       "baseline_iqr_ms", "refresh_hz", "flagged_trials",
                                       "frames_missed"])


def _baseline_notes(res: AnalysisResult) -> list[str]:
    """What the baseline section says beside its table."""
    none = [f"sub-{s.participant}/ses-{s.session}" for s in res.study.sessions
            if s.baseline_ms is None]
    out = ["The baseline is each session's own latency, measured before it began "
           "(session.json display.baseline_latency_ms); thresholds are injected latency "
           "on top of it."]
    if res.options.total_latency:
        out.append("Total latency (--total-latency): the baseline plus the injected latency, "
                   "in the total:<method> rows of summary.csv and the total_* columns of "
                   "thresholds.csv.")
    if none:
        out.append(f"{len(none)} session(s) without a baseline in session.json "
                   f"({', '.join(none)}): their total latency is left empty.")
    return out


def _cond(res: AnalysisResult, cols: list[str], after: str) -> list[str]:
    """``cols`` with ``condition`` after ``after`` where the study has conditions."""
    if not res.conditions:
        return cols
    i = cols.index(after) + 1
    return [*cols[:i], "condition", *cols[i:]]


_COMPARE_COLS = ["participant", "session", "condition_a", "condition_b", "threshold_a_ms",
                 "threshold_b_ms", "difference_ms", "ci_low_ms", "ci_high_ms", "lr_threshold",
                 "p_boot_threshold", "lr_threshold_slope", "p_boot_threshold_slope", "d_z",
                 "d_z_ci_low", "d_z_ci_high", "p_t", "flags"]


def _conditions_text(res: AnalysisResult) -> list[str]:
    """What the Conditions section says above its table."""
    o = res.options
    return [
        f"Conditions: {', '.join(res.conditions)}. Each condition's thresholds are fitted "
        f"from its own staircases (rows 'all' per condition in thresholds.csv; group "
        f"statistics per condition in summary.csv).",
        f"Within each participant, condition B is compared with A ({o.method}): a "
        f"likelihood-ratio test of one shared threshold (slopes and lapse rates apart, df 1) "
        f"and of a shared threshold and slope (df 2) against separate fits, its p-value "
        f"(p_boot) from a parametric bootstrap of the shared model, {o.compare_boot} data "
        f"sets (Palamedes' model comparison); difference_ms is B - A with its "
        f"{o.ci_level:.0%} bootstrap interval. Rows 'group': the mean paired difference of "
        f"the estimates the group statistics use, its t interval, a paired t test (p_t) and "
        f"Cohen's d_z with its interval. All columns: comparisons.csv.",
    ]


def _conditions_md(res: AnalysisResult) -> list[str]:
    if not res.conditions:
        return []
    return ["## Conditions", "", *[f"* {t}" for t in _conditions_text(res)], "",
            _md_table(res.comparisons, _COMPARE_COLS)]


def _conditions_html(res: AnalysisResult) -> list[str]:
    if not res.conditions:
        return []
    return ["<h2>Conditions</h2><ul>" + "".join(f"<li>{html.escape(t)}</li>"
                                               for t in _conditions_text(res)) + "</ul>",
            _html_table(res.comparisons, _COMPARE_COLS)]


def _report_md(res: AnalysisResult, fig_files: dict[str, Path]) -> str:
    o = res.options
    comb = res.thresholds[res.thresholds["staircase"] == "all"]
    lines = [
        "# Latency threshold report", "",
        f"Data: `{res.study.root}` ({_count(res.study)}).", "",
        _group_line(res), "",
        *_warnings_md(res.study.warnings),
        "## Methods", "",
        *[f"* {m}" for m in _methods(o, res.study)], "",
        "## Group", "",
        _md_table(res.summary, _cond(res, ["method", "session", "n", "mean_ms", "sd_ms",
                                           "ci_low_ms", "ci_high_ms", "median_ms",
                                           "n_excluded", "flags"], "method")),
        *_conditions_md(res),
        "## Exclusions", "",
        *[f"* {n}" for n in res.exclusion_lines()], "",
        "## Baseline per session", "",
        *[f"* {n}" for n in _baseline_notes(res)], "",
        _md_table(_baseline_table(res.study), ["participant", "session", "baseline_ms",
                                               "baseline_iqr_ms", "refresh_hz",
                                               "flagged_trials", "frames_missed"]),
        "## Learning across sessions", "",
        _md_table(res.learning, ["method", "n_participants", "n_thresholds",
                                 "slope_ms_per_session", "ci_low", "ci_high", "p_value",
                                 "flags"]),
        "## Thresholds", "",
        _md_table(comb, _cond(res, ["participant", "session", "method", "threshold_ms",
                                    "ci_low_ms", "ci_high_ms", "flags", "excluded"],
                              "session")),
        "All rows, per staircase too: `thresholds.csv`. Flags: " + _FLAG_NOTE, "",
        "## Figures", "",
    ]
    lines += [_FIG_NOTE, ""]
    for name, p in fig_files.items():
        rel = _rel(res, p)
        svg = figs.svg_path(p)
        lines += [f"![{name}]({rel})", ""]
        if svg.is_file():
            lines += [f"{name}: [PNG, {figs.DPI} dpi]({rel}), [SVG]({_rel(res, svg)})", ""]
    if res.study.notes:
        lines += ["## Notes", ""] + [f"* {n}" for n in res.study.notes] + [""]
    lines += [f"Analysed in {res.seconds:.1f} s with latency-lab "
              f"{software_version()}.", ""]
    return "\n".join(lines)


_FLAG_NOTE = ("; ".join(f"{k}: {v}" for k, v in FLAGS.items())
              + ". The goodness-of-fit p-value is the parametric bootstrap's (Wichmann & Hill "
              "2001), not the chi-square approximation.")

_FIG_NOTE = (f"Each figure is in figures/ as a PNG at {figs.DPI} dpi and as an SVG (vector), "
             f"at journal column widths ({figs.SINGLE_IN:g} or {figs.DOUBLE_IN:g} in).")


def _rel(res: AnalysisResult, p: Path) -> str:
    """``p`` relative to the report folder (as the reports link it), else as it is."""
    try:
        return p.resolve().relative_to(res.out_dir.resolve()).as_posix()
    except ValueError:
        return p.as_posix()


_CSS = ("body{font-family:system-ui,sans-serif;max-width:60rem;margin:2rem auto;padding:0 1rem;"
        "color:#222}table{border-collapse:collapse;font-size:.85rem;margin:.5rem 0 1.5rem}"
        "td,th{border:1px solid #ccc;padding:.2rem .5rem;text-align:right}th{background:#eee}"
        "img{max-width:100%;border:1px solid #ddd;margin:.5rem 0}code{background:#f4f4f4}")


def _report_html(res: AnalysisResult, fig_files: dict[str, Path]) -> str:
    comb = res.thresholds[res.thresholds["staircase"] == "all"]
    parts = [f"<!doctype html><html><head><meta charset='utf-8'><title>Latency threshold "
             f"report</title><style>{_CSS}</style></head><body>",
             "<h1>Latency threshold report</h1>",
             f"<p>Data: <code>{html.escape(str(res.study.root))}</code> "
             f"({_count(res.study)}).</p>",
             f"<p><strong>{html.escape(_group_line(res))}</strong></p>",
             *_warnings_html(res.study.warnings),
             "<h2>Methods</h2><ul>" + "".join(
                 f"<li>{html.escape(m)}</li>" for m in _methods(res.options, res.study))
             + "</ul>",
             "<h2>Group</h2>",
             _html_table(res.summary, _cond(res, ["method", "session", "n", "mean_ms",
                                                  "sd_ms", "ci_low_ms", "ci_high_ms",
                                                  "median_ms", "n_excluded", "flags"],
                                            "method")),
             *_conditions_html(res),
             "<h2>Exclusions</h2><ul>" + "".join(
                 f"<li>{html.escape(n)}</li>" for n in res.exclusion_lines()) + "</ul>",
             "<h2>Baseline per session</h2><ul>" + "".join(
                 f"<li>{html.escape(n)}</li>" for n in _baseline_notes(res)) + "</ul>",
             _html_table(_baseline_table(res.study), ["participant", "session", "baseline_ms",
                                                      "baseline_iqr_ms", "refresh_hz",
                                                      "flagged_trials", "frames_missed"]),
             "<h2>Learning across sessions</h2>",
             _html_table(res.learning, ["method", "n_participants", "n_thresholds",
                                        "slope_ms_per_session", "ci_low", "ci_high",
                                        "p_value", "flags"]),
             "<h2>Thresholds</h2>",
             _html_table(comb, _cond(res, ["participant", "session", "method",
                                           "threshold_ms", "ci_low_ms", "ci_high_ms",
                                           "flags", "excluded"], "session")),
             f"<p>Flags: {html.escape(_FLAG_NOTE)}</p>",
             "<h2>Figures</h2>"]
    parts.append(f"<p>{html.escape(_FIG_NOTE)}</p>")
    for name, p in fig_files.items():
        data = base64.b64encode(p.read_bytes()).decode("ascii")
        svg = figs.svg_path(p)
        link = (f" (<a href='{html.escape(_rel(res, svg))}'>SVG</a>, "
                f"<a href='{html.escape(_rel(res, p))}'>PNG</a>)" if svg.is_file() else "")
        parts.append(f"<figure><img alt='{html.escape(name)}' "
                     f"src='data:image/png;base64,{data}'><figcaption>"
                     f"{html.escape(name)}{link}</figcaption></figure>")
    if res.study.notes:
        parts.append("<h2>Notes</h2><ul>" + "".join(f"<li>{html.escape(n)}</li>"
                                                    for n in res.study.notes) + "</ul>")
    parts.append(f"<p><small>Analysed in {res.seconds:.1f} s with latency-lab "
                 f"{html.escape(software_version())}.</small></p></body></html>\n")
    return "\n".join(parts)


def _with_total(thr: pd.DataFrame) -> pd.DataFrame:
    """``thr`` with :data:`TOTAL_COLUMNS`: baseline plus injected (empty without a baseline)."""
    thr = thr.copy()
    b = pd.to_numeric(thr["baseline_ms"], errors="coerce")
    for src, dst in zip(("threshold_ms", "ci_low_ms", "ci_high_ms"), TOTAL_COLUMNS,
                        strict=True):
        thr[dst] = pd.to_numeric(thr[src], errors="coerce") + b
    return thr


def _with_total_rows(summ: pd.DataFrame, thr: pd.DataFrame, level: float) -> pd.DataFrame:
    """``summ`` and, per method, ``total:<method>`` rows: the group statistics of the total
    thresholds of the sessions with a baseline (the others are left out, and said so)."""
    comb = thr[thr["staircase"].astype(str) == "all"]
    have = comb[comb["total_threshold_ms"].notna()].copy()
    if have.empty:
        return summ
    have["threshold_ms"] = have["total_threshold_ms"]
    have["method"] = "total:" + have["method"].astype(str)
    tot = group_summary(have, level=level)
    left = comb[comb["total_threshold_ms"].isna()]
    for i, r in tot.iterrows():
        sel = left[left["method"] == str(r["method"]).removeprefix("total:")]
        if r["session"] != "all":
            sel = sel[sel["session"].astype(str) == r["session"]]
        if len(sel):
            note = f"{len(sel)} session(s) without a baseline left out"
            tot.at[i, "flags"] = "; ".join(f for f in (r["flags"], note) if f)
    return pd.concat([summ, tot], ignore_index=True)


def _several_sessions(study: StudyData) -> bool:
    """Whether a participant has more than one session (a learning plot has a slope)."""
    seen: set[str] = set()
    for s in study.sessions:
        if s.participant in seen:
            return True
        seen.add(s.participant)
    return False


def _config_reference(study: StudyData) -> dict[str, Any] | None:
    """The reference the sessions' study config names (``analysis.reference_ms`` =
    ``[mean, sd]`` or ``[mean, sd, n]`` in ``session.json``'s config), or None."""
    for sd in study.sessions:
        cfg = sd.header.get("config")
        a = cfg.get("analysis") if isinstance(cfg, dict) else None
        r = a.get("reference_ms") if isinstance(a, dict) else None
        if r is None:
            continue
        try:
            return AnalysisOptions(reference=tuple(r)).reference_dict
        except (TypeError, ValueError):
            raise DataError(f"{sd.path / 'session.json'}: config.analysis.reference_ms "
                            f"{r!r} is not [mean_ms, sd_ms] or [mean_ms, sd_ms, n]") from None
    return None


def analyze(data_dir: str | os.PathLike[str], out_dir: str | os.PathLike[str],
            options: AnalysisOptions | None = None, *, progress: Progress | None = None,
            figures: bool = True, bids: bool = True,
            extra_figures: dict[str, Path] | None = None,
            strict: bool = False,
            data_name: str | os.PathLike[str] | None = None,
            exclusions: Exclusions | None = None,
            bids_dir: str | os.PathLike[str] | None = None,
            bids_ignore: Sequence[str] = ()) -> AnalysisResult:
    """Analyse every session of ``data_dir`` and write the report to ``out_dir``.

    Parameters
    ----------
    data_dir, out_dir : path-like
        ``out_dir`` is created; it must not be ``data_dir``.
    options : AnalysisOptions, optional
    progress : callable, optional
        ``(done, total, what)``: sessions loaded, sessions fitted, participants drawn.
    figures, bids : bool
        Draw the figures; write the BIDS export.
    extra_figures : dict of str to Path, optional
        More PNG figures (by caption) to put in the reports, e.g. the demo's frame strip;
        files outside ``out_dir`` are copied into ``out_dir/figures``.
    strict : bool
        Refuse data with warnings (``StudyData.warnings``: a torn trial log, a session that
        did not complete) before anything is written, instead of flagging them in the reports.
    data_name : path-like, optional
        How the reports name the data directory (and ``StudyData.root`` of the result),
        where ``data_dir`` is only where it is now, e.g. a temporary folder that is renamed
        into place afterwards (default: ``data_dir``).
    exclusions : Exclusions, optional
        What the group statistics leave out (default: every flagged estimate); checked
        against the data before anything is written.
    bids_dir : path-like, optional
        Where the BIDS export goes (default ``out_dir/bids``); it must be new or empty.
    bids_ignore : sequence of str
        Files in the BIDS root that are not BIDS (a ``.bidsignore``), e.g. a manifest.

    Raises
    ------
    DataError, protocols.TrialLogError
        Bad data (see :func:`analysis.load.load_data`), naming the file; an exclusion of a
        participant or session that is not in the data; a ``bids_dir`` that is not empty.
    AnalysisFileNotFoundError
        An extra figure that does not exist.
    """
    t0 = time.perf_counter()
    opts = options or AnalysisOptions()
    data = Path(data_dir)
    out = Path(out_dir)
    if out.resolve() == data.resolve():
        raise DataError(f"{out}: the report directory must not be the data directory")
    study = load_data(data, progress=None if progress is None else
                      (lambda d, n: progress(d, n, "loading sessions")))
    if data_name is not None:
        study.root = Path(data_name)
    if strict and study.warnings:
        more = len(study.warnings) - 1
        raise DataError(f"{study.warnings[0]}{f' (and {more} more warnings)' if more else ''}"
                        "; strict=True (on the command line --strict) makes warnings errors: "
                        "fix the data or analyse without it")
    ex = exclusions or Exclusions()
    ex.check(study)
    ref = opts.reference_dict or _config_reference(study)
    bids_root = Path(bids_dir) if bids_dir is not None else out / "bids"
    if bids:
        check_bids_dir(bids_root)
    truth = _truth(study)
    rows: list[dict[str, Any]] = []
    fits: dict[tuple[str, int, str], PsychometricFit] = {}
    n = len(study.sessions)
    if progress is not None:
        progress(0, n, "fitting")
    for i, sd in enumerate(study.sessions):
        r, f = session_thresholds(sd, opts, true_threshold_ms=truth.get((sd.participant,
                                                                          sd.session, "")))
        for row in r:  # a condition's own truth
            row["true_threshold_ms"] = truth.get((sd.participant, sd.session,
                                                  str(row.get("condition") or "")),
                                                 row["true_threshold_ms"])
        rows += r
        for k, v in f.items():
            fits[(sd.participant, sd.session, k)] = v
        if progress is not None:
            progress(i + 1, n, "fitting")
    thr = pd.DataFrame(rows, columns=list(THRESHOLD_COLUMNS))
    thr["staircase"] = thr["staircase"].astype(str)
    if not truth:
        thr = thr.drop(columns=["true_threshold_ms"])
    thr = mark_excluded(thr, ex)
    if opts.total_latency:
        thr = _with_total(thr)
    summ = group_summary(thr, level=opts.ci_level)
    if opts.total_latency:
        summ = _with_total_rows(summ, thr, opts.ci_level)
    learn = learning(thr, level=opts.ci_level)
    out.mkdir(parents=True, exist_ok=True)
    res = AnalysisResult(thr, summ, learn, study, out, opts, exclusions=ex, reference=ref)
    res.files["thresholds"] = _csv(thr, out / "thresholds.csv")
    res.files["summary"] = _csv(summ, out / "summary.csv")
    res.files["learning"] = _csv(learn, out / "learning.csv")
    if res.conditions:
        res.comparisons = comparisons_table(study, thr, fits, opts, n_boot=opts.compare_boot)
        res.files["comparisons"] = _csv(res.comparisons, out / "comparisons.csv")

    fig_files: dict[str, Path] = {}
    if figures:
        fd = out / "figures"
        ml = thr[thr["method"] == opts.method]
        if progress is not None:
            progress(0, len(study.participants), "figures")
        for i, p in enumerate(study.participants):
            ses = [s for s in study.sessions if s.participant == p]
            prow = thr[thr["participant"] == p]
            group = None
            if res.conditions:
                def group(tr: Any, sd: Any = ses[0]) -> str:
                    return condition_of(sd.study, tr.index)
            fig_files[f"staircases sub-{p}"] = figs.staircase_figure(
                ses, prow, opts.method, fd / f"staircases_sub-{p}.png", group=group)
            for cond in res.conditions or [""]:
                pf = {(s.session, "all"): fits[(p, s.session, fit_key(cond))] for s in ses
                      if (p, s.session, fit_key(cond)) in fits}
                cis = {}
                flg: dict[int, str] = {}
                for s in ses:
                    sel = ml[(ml["participant"] == p) & (ml["session"] == s.session)
                             & (ml["staircase"] == "all") & (ml["condition"] == cond)]
                    if len(sel):
                        cis[s.session] = (float(sel["ci_low_ms"].iloc[0]),
                                          float(sel["ci_high_ms"].iloc[0]))
                        f = sel["flags"].iloc[0]
                        flg[s.session] = f if isinstance(f, str) else ""
                tag = f"_{cond}" if cond else ""
                fig_files[f"psychometric sub-{p}" + (f" {cond}" if cond else "")] = \
                    figs.psychometric_figure(ses, pf, fd / f"psychometric_sub-{p}{tag}.png",
                                             ci=cis, flags=flg,
                                             **({"title": cond} if cond else {}))
            if progress is not None:
                progress(i + 1, len(study.participants), "figures")
        fig_files["threshold distribution"] = figs.threshold_figure(
            thr, opts.method, fd / "thresholds.png", reference=ref)
        if len(res.conditions) > 1:
            fig_files["thresholds between conditions"] = figs.paired_figure(
                thr, opts.method, fd / "paired_conditions.png", by="condition",
                order=res.conditions)
        if _several_sessions(study):
            fig_files["thresholds between sessions"] = figs.paired_figure(
                thr, opts.method, fd / "paired.png")
            fig_files["learning"] = figs.learning_figure(thr, learn, opts.method,
                                                         fd / "learning.png")
    for cap, src in (extra_figures or {}).items():
        src = Path(src)
        if not src.is_file():
            raise AnalysisFileNotFoundError(f"{src}: no such figure")
        dst = src
        if not src.resolve().is_relative_to(out.resolve()):
            dst = write_atomic(out / "figures" / src.name, src.read_bytes())
            if figs.svg_path(src).is_file():  # its vector version goes with it
                write_atomic(figs.svg_path(dst), figs.svg_path(src).read_bytes())
        fig_files[cap] = dst
    res.files.update({f"figure:{k}": v for k, v in fig_files.items()})
    if bids:
        res.files.update({f"bids:{k}": v for k, v in export_bids(
            study, bids_root, bidsignore=bids_ignore).items()})
    res.seconds = time.perf_counter() - t0
    res.files["report_md"] = write_text_atomic(out / "report.md", _report_md(res, fig_files))
    res.files["report_html"] = write_text_atomic(out / "report.html", _report_html(
        res, fig_files))
    summary = {
        "format": "latency-lab-analysis", "version": 1,
        "software_version": software_version(), "data_dir": str(study.root),
        "options": opts.to_dict(), "sessions": len(study.sessions),
        "participants": study.participants, "paper": ref, "reference": ref,
        "exclusions": {"entries": [{"participant": e.participant, "session": e.session,
                                    "reason": e.reason, "source": e.source}
                                   for e in ex.entries],
                       "flags": (None if ex.excluding_codes() is None
                                 else sorted(ex.excluding_codes() or ())),
                       "lines": res.exclusion_lines()},
        "group": _records(summ), "learning": _records(learn), "notes": study.notes,
        **({"conditions": res.conditions, "comparisons": _records(res.comparisons)}
           if res.conditions else {}),
        "warnings": study.warnings,
        "seconds": res.seconds,
    }
    if truth:
        comb = thr[(thr["staircase"] == "all")]
        summary["truth"] = {
            m: {"bias_ms": float((g["threshold_ms"] - g["true_threshold_ms"]).mean()),
                "rmse_ms": float(np.sqrt(((g["threshold_ms"]
                                           - g["true_threshold_ms"]) ** 2).mean())),
                **({"ci_coverage": float(((g["ci_low_ms"] <= g["true_threshold_ms"])
                                          & (g["true_threshold_ms"] <= g["ci_high_ms"]))
                                         .mean())} if g["ci_low_ms"].notna().all() else {})}
            for m, g in comb.groupby("method")}
    res.files["summary_json"] = write_text_atomic(out / "summary.json",
                                            json.dumps(_jsonable(summary), indent=2) + "\n")
    return res
