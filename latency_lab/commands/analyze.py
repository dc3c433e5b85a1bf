"""``latency-lab analyze DATA_DIR --out REPORT_DIR``: thresholds, group statistics, report."""

from __future__ import annotations

import argparse
import math
import sys

from analysis import PAPER, AnalysisOptions, AnalysisResult, analyze
from latency_lab.errors import CLIError, user_path
from latency_lab.outdir import OutputFolder, add_force_argument, command_arguments
from latency_lab.progress import progress

__all__ = ["add_arguments", "parse_lapse", "print_group"]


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
    p.add_argument("--json", action="store_true", help="print summary.json to stdout")
    p.add_argument("--strict", action="store_true",
                   help="make any warning (a torn last line of a trial log, a session that "
                        "did not complete) an error, exit status 2, before anything is "
                        "written; without it each warning is one line on stderr and is "
                        "flagged in every report")
    p.set_defaults(func=_cmd)


def print_group(res: AnalysisResult) -> None:
    """The group table beside the paper's result."""
    rows = res.summary[res.summary["session"] == "all"]
    if rows.empty:
        rows = res.summary
    print(f"{'method':<12} {'session':>7} {'n':>3} {'mean ms':>8} {'SD ms':>6} "
          f"{'95% CI of mean':>16}")
    for r in rows.to_dict("records"):
        ci = ("" if r["ci_low_ms"] is None or (isinstance(r["ci_low_ms"], float)
                                               and math.isnan(r["ci_low_ms"]))
              else f"[{r['ci_low_ms']:.1f}, {r['ci_high_ms']:.1f}]")
        print(f"{r['method']:<12} {r['session']:>7} {r['n']:>3} {r['mean_ms']:>8.1f} "
              f"{r['sd_ms']:>6.1f} {ci:>16}")
    print(f"{'paper':<12} {'':>7} {PAPER['n']:>3} {PAPER['mean_ms']:>8.1f} "
          f"{PAPER['sd_ms']:>6.1f}")


def _cmd(args: argparse.Namespace) -> int:
    lapse = parse_lapse(args.lapse)
    opts = AnalysisOptions(
        reversals=args.reversals, skip=args.skip, function=args.function, lapse=lapse,
        p_threshold=args.p_threshold, n_boot=args.bootstrap, ci_level=args.ci_level,
        ci_kind="nonparametric" if args.ci == "nonparametric" else "parametric",
        expanded=args.ci == "expanded", per_staircase_fits=not args.no_per_staircase,
        seed=args.seed, total_latency=args.total_latency)
    folder = OutputFolder(args.out, "analyze", force=args.force,
                          arguments=command_arguments(args))
    with (progress("analyze") as cb, user_path(args.data_dir, args.out),
          folder.writing() as tmp):
        res = analyze(args.data_dir, tmp, opts, progress=cb,
                      figures=not args.no_figures, bids=not args.no_bids,
                      strict=args.strict)
        files = {k: folder.final(v) for k, v in res.files.items()}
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
