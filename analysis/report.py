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
    The human report (written by :mod:`analysis.report_text`); the HTML embeds its
    figures' PNGs (it needs no other file) and links their SVGs; the Markdown links both.
``bids/``
    The BIDS export, a dataset of its own (:mod:`analysis.bids`).

Every file is written whole to a temporary name and renamed, so a crash leaves the previous
report or the new one, not half of either. The data directory is only read.
"""

from __future__ import annotations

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
from analysis.group import group_summary, learning
from analysis.load import StudyData, load_data
from analysis.report_text import report_html, report_md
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
    res.files["report_md"] = write_text_atomic(out / "report.md", report_md(res, fig_files))
    res.files["report_html"] = write_text_atomic(out / "report.html", report_html(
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
