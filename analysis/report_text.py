"""The human report of ``latency-lab analyze``: ``report.md`` and ``report.html`` from an
:class:`~analysis.report.AnalysisResult` (the tables, the group line, the methods, the
warnings, the baselines, the conditions and the figures). :mod:`analysis.report` computes;
this module only writes text.
"""

from __future__ import annotations

import base64
import html
import math
from pathlib import Path
from typing import TYPE_CHECKING, Any

import pandas as pd

from analysis import figures as figs
from analysis.estimates import AnalysisOptions
from analysis.flags import FLAGS
from analysis.load import StudyData
from protocols.schema import software_version

if TYPE_CHECKING:
    from analysis.report import AnalysisResult

__all__ = ["report_html", "report_md"]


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


def report_md(res: AnalysisResult, fig_files: dict[str, Path]) -> str:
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


def report_html(res: AnalysisResult, fig_files: dict[str, Path]) -> str:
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
