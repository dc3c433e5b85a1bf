"""``latency-lab analyze DATA_DIR --out REPORT_DIR``: thresholds, group statistics, report."""

from __future__ import annotations

import argparse
import contextlib
import math
import sys

from analysis import AnalysisOptions, AnalysisResult, analyze
from analysis.exclusions import Exclusion, Exclusions, load_exclusions
from analysis.flags import FLAGS
from latency_lab.errors import CLIError, user_path
from latency_lab.outdir import MANIFEST, OutputFolder, add_force_argument, command_arguments
from latency_lab.progress import progress

__all__ = ["add_arguments", "exclusions_from_args", "parse_lapse", "parse_reference",
           "print_group"]


def parse_lapse(text: str) -> float | tuple[float, float]:
    """``free`` (0 to 0.06), ``LO:HI`` (free between), or a number (fixed)."""
    t = text.strip().lower()
    if t == "free":
        return (0.0, 0.06)
    try:
        if ":" in t:
            lo, hi = (float(v) for v in t.split(":", 1))
            return (lo, hi)
        return float(t)
    except ValueError:
        raise CLIError(f"--lapse {text!r}: expected 'free', LO:HI or a number") from None


def parse_reference(text: str) -> tuple[float, ...]:
    """``--reference-ms MEAN,SD`` or ``MEAN,SD,N``: a published group result to show."""
    try:
        vals = tuple(float(v) for v in text.split(","))
        if len(vals) not in (2, 3) or not all(math.isfinite(v) for v in vals) or vals[1] < 0:
            raise ValueError
        if len(vals) == 3:
            if not vals[2].is_integer() or vals[2] < 1:
                raise ValueError
            return (vals[0], vals[1], int(vals[2]))
        return vals
    except ValueError:
        raise CLIError(f"--reference-ms {text!r}: expected MEAN,SD or MEAN,SD,N in ms (e.g. "
                       f"15.0,3.1 or 15.0,3.1,12), SD >= 0") from None


def _ids(text: str | None) -> list[str]:
    return [t.strip() for t in (text or "").split(",") if t.strip()]


def exclusions_from_args(args: argparse.Namespace) -> Exclusions:
    """The exclusions of ``--exclude``, ``--exclude-sessions``, ``--exclusions``,
    ``--exclude-flags`` and ``--include-flagged``."""
    entries = [Exclusion(p.removeprefix("sub-"), None, "", "--exclude")
               for p in _ids(args.exclude)]
    for spec in _ids(args.exclude_sessions):
        parts = spec.strip("/").split("/")
        try:
            if len(parts) != 2 or not parts[0].startswith("sub-") or \
                    not parts[1].startswith("ses-"):
                raise ValueError
            entries.append(Exclusion(parts[0][4:], int(parts[1][4:]), "",
                                     "--exclude-sessions"))
        except ValueError:
            raise CLIError(f"--exclude-sessions {spec!r}: expected sub-<participant>/ses-<n>, "
                           f"e.g. sub-P01/ses-2") from None
    if args.exclusions:
        entries += load_exclusions(args.exclusions)
    flags = None
    if args.exclude_flags is not None:
        flags = tuple(_ids(args.exclude_flags))
        if not flags:
            raise CLIError("--exclude-flags: give one or more flag codes, comma-separated: "
                           + ", ".join(FLAGS))
    return Exclusions(tuple(entries), flags, bool(args.include_flagged))


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.description = ("Read every session in DATA_DIR (sub-<id>/ses-<n>/), estimate each "
                     "session's thresholds (reversal averages and a maximum-likelihood fit "
                     "with bootstrap confidence intervals), summarise the group and the "
                     "learning across sessions, and write thresholds.csv, summary.csv, "
                     "learning.csv, summary.json, figures/, report.md, a self-contained "
                     "report.html and a BIDS-style export into REPORT_DIR.")
    p.add_argument("data_dir", metavar="DATA_DIR")
    p.add_argument("--out", required=True, metavar="REPORT_DIR",
                   help="the report folder: new, empty or an earlier analyze's (replaced "
                        "whole); never inside DATA_DIR")
    add_force_argument(p, "analyze", "REPORT_DIR")
    p.add_argument("--function", choices=("weibull", "logistic", "normal"), default="weibull",
                   help="psychometric function of the ML fit (default weibull)")
    p.add_argument("--lapse", default="free", metavar="SPEC",
                   help="lapse rate: 'free' (in [0, 0.06], the default), LO:HI, or a number "
                        "to fix it")
    p.add_argument("--p-threshold", type=float, default=None, metavar="P",
                   help="proportion correct of the threshold (default: the staircases' "
                        "target, 0.707 for 2-down-1-up)")
    p.add_argument("--bootstrap", type=int, default=1000, metavar="N",
                   help="bootstrap samples per set (default 1000)")
    p.add_argument("--compare-bootstrap", type=int, default=200, metavar="N",
                   help="bootstrap data sets of each likelihood-ratio test between conditions "
                        "(comparisons.csv, a study with [[conditions]]; default 200)")
    p.add_argument("--bayes", action="store_true",
                   help="beside each pooled ML fit, a Bayesian fit with psignifit 4's priors "
                        "and overdispersion (rows bayes_<function>: the MAP threshold, its "
                        "95%% credible interval, posterior_median_ms)")
    p.add_argument("--bayes-binomial", action="store_true",
                   help="with --bayes: a binomial model (psignifit's eta fixed at 0) instead "
                        "of its beta-binomial overdispersion")
    p.add_argument("--ci", choices=("expanded", "parametric", "nonparametric"),
                   default="expanded",
                   help="interval: the parametric bootstrap expanded over the slope (the "
                        "default), plain parametric, or non-parametric")
    p.add_argument("--ci-level", type=float, default=0.95, metavar="C")
    p.add_argument("--reversals", type=int, default=None, metavar="K",
                   help="reversals averaged (default: the study config's reversals_used)")
    p.add_argument("--skip", type=int, default=0, metavar="k",
                   help="reversals skipped at the start of each staircase")
    p.add_argument("--no-per-staircase", action="store_true",
                   help="fit only all trials together, not each staircase too")
    p.add_argument("--no-figures", action="store_true")
    p.add_argument("--no-bids", action="store_true")
    p.add_argument("--seed", type=int, default=0, help="bootstrap seed")
    p.add_argument("--total-latency", action="store_true",
                   help="also report thresholds as total latency: each session's baseline "
                        "(session.json) plus the injected latency, in total:<method> rows of "
                        "summary.csv and total_* columns of thresholds.csv (empty for a "
                        "session without a baseline)")
    p.add_argument("--include-flagged", action="store_true",
                   help="keep flagged estimates in the group statistics (by default every "
                        "flagged estimate is left out, and listed)")
    p.add_argument("--exclude-flags", metavar="CODES", default=None,
                   help="leave out of the group statistics only the estimates with one of "
                        "these flags, comma-separated (" + ", ".join(FLAGS) + ")")
    p.add_argument("--exclude", metavar="IDS", default=None,
                   help="participants to leave out of the group statistics, comma-separated "
                        "(e.g. P01,P03)")
    p.add_argument("--exclude-sessions", metavar="SESSIONS", default=None,
                   help="sessions to leave out, comma-separated (e.g. sub-P01/ses-2)")
    p.add_argument("--exclusions", metavar="FILE", default=None,
                   help="an exclusions file, TOML ([[exclude]] participant, session, reason) "
                        "or CSV (participant,session,reason), recorded with its reasons in "
                        "the report")
    p.add_argument("--reference-ms", metavar="MEAN,SD[,N]", default=None,
                   help="a published group result to show beside the group's, e.g. the "
                        "paper's 15.0,3.1,12 (default: none, unless the study config's "
                        "analysis.reference_ms names one)")
    p.add_argument("--bids-out", metavar="DIR", default=None,
                   help="write the BIDS export to DIR, its own output folder (refused if it "
                        "is not empty and not an earlier export, unless --force), instead of "
                        "REPORT_DIR/bids")
    p.add_argument("--json", action="store_true", help="print summary.json to stdout")
    p.add_argument("--strict", action="store_true",
                   help="make any warning (a torn last line of a trial log, a session that "
                        "did not complete) an error, exit status 2, before anything is "
                        "written; without it each warning is one line on stderr and is "
                        "flagged in every report")
    p.set_defaults(func=_cmd)


def _num(v: object, width: int) -> str:
    if v is None or (isinstance(v, float) and math.isnan(v)):
        return f"{'n/a':>{width}}"
    return f"{float(v):>{width}.1f}"  # type: ignore[arg-type]


def print_group(res: AnalysisResult) -> None:
    """The group table (beside the reference, where one was asked for), and what the group
    statistics left out."""
    rows = res.summary[res.summary["session"] == "all"]
    if rows.empty:
        rows = res.summary
    print(f"{'method':<12} {'session':>7} {'n':>3} {'mean ms':>8} {'SD ms':>6} "
          f"{'95% CI of mean':>16}")
    for r in rows.to_dict("records"):
        ci = ("n/a" if r["ci_low_ms"] is None or (isinstance(r["ci_low_ms"], float)
                                                  and math.isnan(r["ci_low_ms"]))
              else f"[{r['ci_low_ms']:.1f}, {r['ci_high_ms']:.1f}]")
        cond = r.get("condition")
        label = r["method"] + (f" {cond}" if isinstance(cond, str) and cond else "")
        print(f"{label:<12} {r['session']:>7} {r['n']:>3} {_num(r['mean_ms'], 8)} "
              f"{_num(r['sd_ms'], 6)} {ci:>16}")
    ref = res.reference
    if ref is not None:
        n = "" if ref.get("n") is None else ref["n"]
        print(f"{'reference':<12} {'':>7} {n:>3} {ref['mean_ms']:>8.1f} {ref['sd_ms']:>6.1f}")
    for line in res.exclusion_lines():
        print(f"excluded: {line}")


def _cmd(args: argparse.Namespace) -> int:
    lapse = parse_lapse(args.lapse)
    opts = AnalysisOptions(
        reversals=args.reversals, skip=args.skip, function=args.function, lapse=lapse,
        p_threshold=args.p_threshold, n_boot=args.bootstrap, ci_level=args.ci_level,
        ci_kind="nonparametric" if args.ci == "nonparametric" else "parametric",
        expanded=args.ci == "expanded", per_staircase_fits=not args.no_per_staircase,
        seed=args.seed, total_latency=args.total_latency,
        compare_boot=args.compare_bootstrap, bayes=args.bayes,
        overdispersion=not args.bayes_binomial,
        reference=None if args.reference_ms is None else parse_reference(args.reference_ms))
    if args.bayes_binomial and not args.bayes:
        raise CLIError("analyze --bayes-binomial chooses the Bayesian fit's model: add --bayes")
    excl = exclusions_from_args(args)
    folder = OutputFolder(args.out, "analyze", force=args.force,
                          arguments=command_arguments(args))
    bids_folder = None
    if args.bids_out is not None and not args.no_bids:
        bids_folder = OutputFolder(args.bids_out, "analyze --bids-out", force=args.force,
                                   arguments=command_arguments(args), flag="--bids-out")
        a, b = bids_folder.path, folder.path
        if a == b or b in a.parents or a in b.parents:
            raise CLIError(f"--bids-out {args.bids_out}: is, holds or lies inside the report "
                           f"folder (--out {args.out}), which is replaced whole; choose a "
                           f"folder beside it for the BIDS export")
    with (progress("analyze") as cb, user_path(args.data_dir, args.out),
          folder.writing() as tmp, contextlib.ExitStack() as stack):
        btmp = None if bids_folder is None else stack.enter_context(bids_folder.writing())
        res = analyze(args.data_dir, tmp, opts, progress=cb,
                      figures=not args.no_figures, bids=not args.no_bids,
                      strict=args.strict, exclusions=excl, bids_dir=btmp,
                      bids_ignore=(MANIFEST,) if btmp is not None else ())
        files = {k: (bids_folder.final(v) if bids_folder is not None and k.startswith("bids:")
                     else folder.final(v)) for k, v in res.files.items()}
    for w in res.study.warnings:
        print(f"latency-lab analyze: warning: {w}", file=sys.stderr)
    if args.json:
        print(files["summary_json"].read_text(), end="")
        return 0
    print_group(res)
    for n in res.study.notes:
        print(f"note: {n}")
    print(f"{len(res.study.sessions)} sessions of {len(res.study.participants)} participants "
          f"analysed in {res.seconds:.1f} s")
    print(f"report: {files['report_html']}")
    print(f"thresholds: {files['thresholds']}")
    return 0
