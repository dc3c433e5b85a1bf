"""``latency-lab simulate``: a simulated study written as real session data."""

from __future__ import annotations

import argparse
import json
import math
import sys
from collections.abc import Sequence
from typing import Any

import numpy as np

from latency_lab._version import __version__
from latency_lab.errors import CLIError, user_path
from latency_lab.outdir import OutputFolder, add_force_argument, command_arguments
from latency_lab.progress import progress
from latency_lab.sweep import format_duration, parse_grid, run_sweep, write_sweep
from protocols import StudyConfig, draw_participants, load_study, simulate_study
from protocols.simulate import check_threshold, thresholds_above_ceiling

__all__ = ["DEFAULT_MAX_MINUTES", "SESSION_S", "add_arguments"]

#: ``--max-minutes``'s default: the longest run simulate starts without being told to.
DEFAULT_MAX_MINUTES = 60.0
#: Seconds a simulated session takes without --grid (no display in the loop), generously.
SESSION_S = 0.1


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.description = ("Run N simulated participants (thresholds drawn like the paper's: mean "
                     "15.0 ms, SD 3.1 ms) through the real session code; the data directory "
                     "has the same format as real sessions.")
    p.add_argument("--out", required=True, metavar="DIR",
                   help="data directory to write (with --grid: the sweep's results): new, "
                        "empty or an earlier simulate's (replaced whole); never one that "
                        "holds real sessions")
    add_force_argument(p, "simulate", note="; never participant data")
    p.add_argument("--grid", action="append", metavar="NAME=V1,V2,...",
                   help="sweep designs (repeatable): steps=8/4/2,4/2 reversals=12,16 "
                        "used=8,10 slope=2,3.5 lapse=0,0.02 motion=sway,minjerk; each "
                        "participant of each design runs through the delay line and the JIT "
                        "simulator, distributed with dask.distributed")
    p.add_argument("--workers", type=int, default=None, metavar="W",
                   help="LocalCluster worker processes (default: the CPUs)")
    p.add_argument("--scheduler", metavar="ADDRESS",
                   help="use this dask scheduler (tcp://host:8786) instead of a LocalCluster")
    p.add_argument("--bootstrap", type=int, default=1000, metavar="N",
                   help="bootstrap samples per interval in the sweep's fits")
    p.add_argument("--participants", type=int, default=12, metavar="N")
    p.add_argument("--mean-ms", type=float, default=15.0)
    p.add_argument("--sd-ms", type=float, default=3.1)
    p.add_argument("--slope", type=float, default=3.5, help="Weibull slope (default 3.5)")
    p.add_argument("--lapse", type=float, default=0.02)
    p.add_argument("--sessions", type=int, default=1)
    p.add_argument("--learning-ms", type=float, default=0.0,
                   help="threshold drop per session (the paper saw thresholds fall)")
    p.add_argument("--config", metavar="study.toml", help="the study design (default: built in)")
    p.add_argument("--condition-effect", action="append", default=[], metavar="NAME=MS",
                   help="with a study of [[conditions]]: each participant's threshold in "
                        "condition NAME is MS higher (repeatable; a known difference to "
                        "compare the conditions against)")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--json", action="store_true", help="print the results as JSON")
    p.add_argument("--max-minutes", type=float, default=DEFAULT_MAX_MINUTES, metavar="MIN",
                   help="refuse a run estimated to take longer than this, before it starts "
                        f"(default {DEFAULT_MAX_MINUTES:g})")
    p.set_defaults(func=_cmd)


def _cmd(args: argparse.Namespace) -> int:
    if args.participants < 1 or args.sessions < 1:
        raise CLIError("simulate: --participants and --sessions must be >= 1")
    if not (math.isfinite(args.max_minutes) and args.max_minutes > 0):
        raise CLIError(f"simulate: --max-minutes must be > 0, got {args.max_minutes:g}")
    if args.grid:
        return _sweep(args)
    if args.workers is not None or args.scheduler:
        raise CLIError("simulate: --workers and --scheduler go with --grid")
    folder = _folder(args)
    study = StudyConfig()
    if args.config:
        with user_path(args.config):
            study = load_study(args.config)
    effects = _effects(args.condition_effect, study, args.config)
    n = args.participants * args.sessions
    if n * SESSION_S > args.max_minutes * 60:
        raise CLIError(f"simulate: {n} sessions would take about "
                       f"{format_duration(n * SESSION_S)}, over the limit of {args.max_minutes:g} "
                       f"min; use fewer --participants or --sessions, or raise the limit with "
                       f"--max-minutes")
    try:
        check_threshold(args.mean_ms, study)
    except ValueError as e:
        raise CLIError(f"simulate: --mean-ms: {e}") from None
    people = draw_participants(args.participants, mean_ms=args.mean_ms, sd_ms=args.sd_ms,
                               slope=args.slope, lapse=args.lapse, seed=args.seed)
    above, ceiling = thresholds_above_ceiling(people, study)
    if above:
        print(f"latency-lab simulate: warning: {above} of {len(people)} drawn thresholds are "
              f"above the staircases' ceiling of {ceiling:g} ms (--mean-ms {args.mean_ms:g}, "
              f"--sd-ms {args.sd_ms:g}): their estimates cannot be right", file=sys.stderr)
    with user_path(args.out), folder.writing() as tmp:  # every file is under --out
        res = simulate_study(tmp, study, participants=people, sessions=args.sessions,
                             learning_ms_per_session=args.learning_ms, seed=args.seed,
                             software_version=__version__, condition_effects_ms=effects)
        folders = [str(folder.final(run.folder)) for run in res]
    rows: list[dict[str, Any]] = []
    k = 0
    for p in people:
        for s in range(1, args.sessions + 1):
            run = res[k]
            k += 1
            true = max(1.0, p.threshold_ms - args.learning_ms * (s - 1))
            for cond in study.conditions or (None,):
                ths = run.thresholds_ms
                row: dict[str, Any] = {"participant": p.participant, "session": s}
                if cond is not None:  # its own staircases, its own truth
                    ths = [ths[i] for i in cond.staircases]
                    row["condition"] = cond.name
                    true = max(1.0, p.threshold_ms - args.learning_ms * (s - 1)
                               + effects.get(cond.name, 0.0))
                rows.append({**row, "true_threshold_ms": round(true, 3),
                             "estimate_ms": _mean_ms(ths), "trials": run.n_trials,
                             "folder": folders[k - 1]})
    first = study.condition_names[0] if study.conditions else None
    est = np.array([r["estimate_ms"] for r in rows if r["session"] == 1
                    and r["estimate_ms"] is not None and r.get("condition") == first],
                   dtype=np.float64)
    group: dict[str, Any] = {"n": int(est.size), "mean_ms": float(est.mean()) if est.size else None,
             "sd_ms": float(est.std(ddof=1)) if est.size > 1 else None,
             "paper": {"n": 12, "mean_ms": 15.0, "sd_ms": 3.1}}
    if args.json:
        print(json.dumps({"sessions": rows, "group": group}, indent=2))
        return 0
    cw = max([len(r.get("condition", "")) for r in rows] + [9]) if study.conditions else 0
    print(f"{'participant':12s} {'session':>7s} " + (f"{'condition':{cw}s} " if cw else "")
          + f"{'true ms':>8s} {'estimate ms':>12s} {'trials':>6s}")
    for r in rows:
        print(f"{r['participant']:12s} {r['session']:7d} "
              + (f"{r['condition']:{cw}s} " if cw else "")
              + f"{r['true_threshold_ms']:8.2f} {_fmt(r['estimate_ms'], '12.2f')} "
              f"{r['trials']:6d}")
    print(f"group (session 1{f', condition {first}' if first else ''}): "
          f"{_fmt(group['mean_ms'], '.1f')} ms, SD "
          f"{_fmt(group['sd_ms'], '.1f')} ms across {group['n']} participant"
          f"{'' if group['n'] == 1 else 's'} (paper: 15.0 ms, SD 3.1 ms across 12)")
    print(f"data written to {args.out}")
    return 0


def _effects(specs: list[str], study: StudyConfig, config: str | None) -> dict[str, float]:
    """``--condition-effect NAME=MS`` as a dict, each name one of the study's conditions."""
    out: dict[str, float] = {}
    for spec in specs:
        name, sep, value = spec.partition("=")
        try:
            ms = float(value)
        except ValueError:
            ms = math.nan
        if not sep or not math.isfinite(ms):
            raise CLIError(f"simulate --condition-effect {spec!r}: use NAME=MS, such as "
                           "frame1=5")
        if name not in study.condition_names:
            raise CLIError(f"simulate --condition-effect {spec!r}: {name!r} is not a condition "
                           f"of {config or 'the built-in study design'} (its conditions: "
                           f"{', '.join(study.condition_names) or 'none'})")
        out[name] = ms
    return out


def _mean_ms(values: Sequence[float | None]) -> float | None:
    """The mean of a session's staircase thresholds, rounded; None where none has one (a
    staircase with no reversal has no threshold, protocols.staircase_threshold)."""
    v = [float(x) for x in values if x is not None and math.isfinite(x)]
    return round(float(np.mean(v)), 3) if v else None


def _fmt(v: float | None, spec: str) -> str:
    """A figure, or n/a where it is undefined (never 0)."""
    width = "".join(ch for ch in spec.split(".")[0] if ch.isdigit())
    return format(v, spec) if v is not None else format("n/a", f">{width or 1}")


def _folder(args: argparse.Namespace) -> OutputFolder:
    """``--out`` under the output-folder policy, checked before the study or sweep runs."""
    return OutputFolder(args.out, "simulate", force=args.force,
                        arguments=command_arguments(args),
                        tree_remedy="simulated participants go only into a folder of "
                                    "their own: choose a new or empty --out")


def _sweep(args: argparse.Namespace) -> int:
    if args.workers is not None and args.workers < 1:
        raise CLIError("simulate: --workers must be >= 1")
    if args.bootstrap < 10:
        raise CLIError(f"simulate: --bootstrap must be >= 10, got {args.bootstrap}")
    designs = parse_grid(args.grid)
    folder = _folder(args)
    with progress("simulate") as cb:
        res = run_sweep(designs, participants=args.participants, seed=args.seed,
                        scheduler=args.scheduler, workers=args.workers,
                        n_boot=args.bootstrap, progress=cb,
                        max_seconds=args.max_minutes * 60)
    with user_path(args.out), folder.writing() as tmp:
        files = {k: folder.final(v) for k, v in write_sweep(res, tmp).items()}
    if res["messages"]:  # dask's and the workers' warnings: one line here, the rest in a log
        first = res["messages"][0]
        print(f"latency-lab simulate: warning: dask and the workers reported "
              f"{len(res['messages'])} message{'s' if len(res['messages']) != 1 else ''} "
              f"(first: {first[:160]}); all in {files['log']}", file=sys.stderr)
    if args.json:
        print(json.dumps({"designs": res["designs"], "seconds": res["seconds"],
                          "workers": res["workers"]}))
        return 0
    print(f"{len(designs)} designs x {args.participants} participants = {res['tasks']} "
          f"sessions on {res['workers']} workers ({res['scheduler']}) in "
          f"{res['seconds']:.1f} s")
    w = max(len(d["design"]) for d in res["designs"])
    print(f"{'design':<{w}} {'rev bias':>8} {'rev SD':>7} {'ML bias':>8} {'ML SD':>6} "
          f"{'ML cover':>8} {'trials':>6}")
    for d in res["designs"]:
        print(f"{d['design']:<{w}} {_fmt(d['reversal_bias_ms'], '8.2f')} "
              f"{_fmt(d['reversal_sd_ms'], '7.2f')} {_fmt(d['ml_bias_ms'], '8.2f')} "
              f"{_fmt(d['ml_sd_ms'], '6.2f')} {d['ml_ci_coverage']:>8.2f} "
              f"{d['trials_mean']:>6.0f}")
    print(f"results: {files['designs']} (figure {files['figure']})")
    return 0
