"""``latency-lab bench``: benchmarks that print figures and never fail on speed.

Each benchmark yields rows: flat dicts with a ``name``. Speeds are medians of several
repeats, and each comes with its baseline from the same run (frames per second against the
5 kHz tracker rate; the numba kernels against the numpy reference), because these machines
are noisy. ``--json`` prints one JSON object per row on stdout instead of the table.

Benchmarks (:data:`BENCHMARKS`; each module documents its rows)
------------------------------------------------------------------
``renderer``
    The JIT renderer simulator (:mod:`latency_lab.bench.renderer`): rows with ``name``
    (mono or stereo), ``policy``, ``kernel`` (numba, numpy or metrics-only), ``seconds``,
    ``realtime_factor``, ``mpix_per_s`` and ``error``, for the kernels, the update policies
    and the blend modes.
``renderer.lightfield_2axis``
    The 2-axis (vertical-parallax) JIT renderer: run time against error, numba against numpy,
    beside one row of its views (:mod:`latency_lab.bench.lightfield2`).
``renderer.vq``
    Vector-quantised 2-axis light fields: compression ratio, PSNR against the uncompressed
    frames and real-time factor per codebook (:mod:`latency_lab.bench.vq`).
``renderer.sequence``
    Motion sequences of 1-axis light fields: time per frame and real-time factor against the
    content-time error per content policy, numba against numpy (:mod:`latency_lab.bench.sequence`).
``renderer.persistence``
    The display-response stage (CRT decay, sample and hold, LCD transitions, strobing): time
    per frame against its error by quadrature samples (:mod:`latency_lab.bench.persistence`).
``protocols.staircase_bias``
    The default staircase design against simulated observers of known threshold
    (:mod:`latency_lab.bench.protocols`).
``protocols.efficiency``
    Trials each method needs for a 95 % CI half-width of 3 ms at the default observer: the
    2-down-1-up staircases (reversal average, psychometric fit) against the psi method
    (:mod:`latency_lab.bench.protocols`).
``analysis.*``, ``simulate.scaling``
    ``analysis.fit``, ``.psignifit``, ``.coverage``, ``.bootstrap_cost`` and ``.report``:
    the speed of a fit with its interval (goal <= 0.2 s, against psignifit 4), agreement
    with psignifit (goal within 1 ms), interval coverage over simulated datasets (goal
    92-98 %), run time against CI error per bootstrap count, a whole report, and a sweep on
    1, 2, ... dask workers (:mod:`latency_lab.bench.analysis`). ``.psignifit`` has Bayesian
    rows too (``method=bayes``: threshold and credible-interval ends within 1 ms of
    psignifit's), and ``analysis.bayes_fit`` times one Bayesian fit (goal <= 0.2 s and >= 10x
    faster than psignifit).
``analysis.conditions``
    Simulated two-condition studies: the likelihood-ratio test's false-positive rate at no
    difference (goal 5 % +/- 2 %) and its power at a 5 ms difference
    (:mod:`latency_lab.bench.conditions`).
``tracker.stream_parse``, ``tracker.hci_parse``, ``tracker.pty_stream``, ``tracker.pty_idle``
    The two parsers on a damaged buffer of 10^6 frames, and the emulator streaming at 5 kHz
    over a real pseudo-terminal to the serial source (:mod:`latency_lab.bench.tracker`).
``mixed_reality.*``
    ``mixed_reality.tessellation``, ``.features``, ``.large``, ``.skips`` and
    ``.distributed`` (the large display on 1-8 dask workers), ``.skybox`` (the skybox as
    geometry against the lookup, checker probe): the mixed-reality renderer's
    speed and accuracy (:mod:`latency_lab.bench.mixed_reality`); ``.observer_view``, the
    observer's view against a pinhole eye (:mod:`latency_lab.bench.mr_observer`); ``.brdf``,
    Blinn-Phong against Cook-Torrance (:mod:`latency_lab.bench.mr_brdf`);
    ``.camera_lighting``, K lights from the camera against Monte Carlo
    (:mod:`latency_lab.bench.mr_camera_lighting`); ``.cameras``, several cameras blended into
    one environment map (:mod:`latency_lab.bench.mr_cameras`).
``live.cpu_loaded``
    The numba kernel's real-time factor idle and with one busy core, before and after issue
    13's schedule, in the same run (:mod:`latency_lab.bench.live_cpu`).
``live.gl_kernel``
    The GLSL pixel kernel on this GL: ``bitexact_vs_numpy``, ``ms_per_frame_mono`` and
    ``ms_per_frame_stereo`` (640x480; goal <= 4 ms on llvmpipe), ``gl_renderer``
    (:mod:`latency_lab.bench.live_gl`).
``live.frameslices``
    Beam-raced frameslices on the virtual raster at 60, 144 and 240 Hz with N = 1 (vsync),
    4, 8, 16, 32: ``mean_ms`` and ``p95_ms`` motion to photon beyond the tracker's delay,
    ``missed_slices`` (goal <= 2 ms at 240 Hz/16 against >= 8 ms vsync at 60 Hz)
    (:mod:`latency_lab.bench.live_slices`).
``tracker.lsl``
    ``lsl://`` push-to-pose-buffer delay (p50, p99 at 1 and 5 kHz) and clock-mapping error
    (:mod:`latency_lab.bench.lsl_in`).
``session.lsl_outlets``
    What ``--lsl-poses``/``--lsl-markers`` cost (:mod:`latency_lab.bench.lsl_out`).
``live.window_in_place``
    A live window's frame drawn in place by the GL kernel against read back and uploaded,
    same run (needs an X display: ``xvfb-run``; :mod:`latency_lab.bench.live_window`).
``fuzz.trace``, ``fuzz.trial_log``, ``fuzz.study``, ``fuzz.scene``
    The file readers under atheris for a fixed budget: executions, crashes, seconds
    (:mod:`latency_lab.bench.fuzz`).
"""

from __future__ import annotations

import argparse
import csv
import json
import os
import platform
import sys
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

from matplotlib.figure import Figure

from latency_lab._version import __version__
from latency_lab.bench import analysis as bench_analysis
from latency_lab.bench import conditions as bench_conditions
from latency_lab.bench import fuzz as bench_fuzz
from latency_lab.bench import lightfield2 as bench_lightfield2
from latency_lab.bench import live_cpu as bench_live_cpu
from latency_lab.bench import live_gl as bench_live_gl
from latency_lab.bench import live_slices as bench_live_slices
from latency_lab.bench import live_window as bench_live_window
from latency_lab.bench import lsl_in as bench_lsl_in
from latency_lab.bench import lsl_out as bench_lsl_out
from latency_lab.bench import mixed_reality as bench_mr
from latency_lab.bench import mr_brdf as bench_mr_brdf
from latency_lab.bench import mr_camera_lighting as bench_mr_camera_lighting
from latency_lab.bench import mr_cameras as bench_mr_cameras
from latency_lab.bench import mr_observer as bench_mr_observer
from latency_lab.bench import persistence as bench_persistence
from latency_lab.bench import protocols as bench_protocols
from latency_lab.bench import renderer as bench_renderer
from latency_lab.bench import sequence as bench_sequence
from latency_lab.bench import tracker as bench_tracker
from latency_lab.bench import vq as bench_vq
from latency_lab.errors import CLIError, user_path
from latency_lab.outdir import OutputFolder, add_force_argument, command_arguments

__all__ = ["BENCHMARKS", "PLOTS", "add_arguments", "run_benchmarks", "select_benchmarks",
           "write_results"]

Row = dict[str, Any]
#: A benchmark: ``f(quick=..., repeat=...)`` returns its rows.
Benchmark = Callable[..., list[Row]]


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.description = ("Run benchmarks; figures are medians of repeats, with their baselines "
                     "from the same run.")
    p.add_argument("--only", action="append", metavar="NAME",
                   help=f"run only this benchmark, or a group such as 'live' (every live.*; "
                        f"repeatable): {', '.join(BENCHMARKS)}")
    p.add_argument("--quick", action="store_true", help="smaller sizes, for a fast look")
    p.add_argument("--repeat", type=int, default=5, help="repeats per timing (default 5)")
    p.add_argument("--json", action="store_true",
                   help="print one JSON object per result row on stdout (no table)")
    p.add_argument("--out", metavar="DIR",
                   help="also write DIR/bench.csv (every row) and run-time-against-error "
                        "plots (DIR/<benchmark>.png); DIR is new, empty or an earlier "
                        "bench's (replaced whole)")
    add_force_argument(p, "bench", "--out DIR")
    p.set_defaults(func=_cmd)


def select_benchmarks(only: list[str] | None) -> list[str]:
    """The benchmarks ``--only`` names, in order: a full name, or a group (``live`` is every
    ``live.*``); None is all of them. :class:`CLIError` for a name that matches none."""
    if not only:
        return list(BENCHMARKS)
    out: list[str] = []
    for name in only:
        match = [name] if name in BENCHMARKS else [b for b in BENCHMARKS
                                                     if b.startswith(name + ".")]
        if not match:
            groups = sorted({b.partition(".")[0] for b in BENCHMARKS if "." in b})
            raise CLIError(f"bench: unknown benchmark {name!r}; choose from "
                           f"{', '.join(BENCHMARKS)} (or a group: {', '.join(groups)})")
        out.extend(m for m in match if m not in out)
    return out


def _cmd(args: argparse.Namespace) -> int:
    names = select_benchmarks(args.only)
    if args.repeat < 1:
        raise CLIError("bench: --repeat must be >= 1")
    # --out is checked before the benchmarks run
    folder = (OutputFolder(args.out, "bench", force=args.force,
                           arguments=command_arguments(args)) if args.out else None)
    if args.json:
        def emit(row: Row) -> None:
            print(json.dumps(row), flush=True)

        rows = run_benchmarks(names, quick=args.quick, repeat=args.repeat, emit=emit,
                              echo=lambda m: print(m, file=sys.stderr, flush=True))
    else:
        rows = run_benchmarks(names, quick=args.quick, repeat=args.repeat, emit=_print_row,
                              echo=lambda m: print(m, flush=True))
    if folder is not None:
        with user_path(args.out), folder.writing() as tmp:
            files = [folder.final(f) for f in write_results(rows, tmp)]
        print(f"bench: wrote {', '.join(str(f) for f in files)}",
              file=sys.stderr if args.json else sys.stdout)
    return 0


#: (time column, error column, label columns) of each benchmark's run-time-against-error plot.
PLOTS: dict[str, tuple[str, str, tuple[str, ...]]] = {
    "renderer": ("realtime_factor", "error", ("name", "policy", "kernel")),
    "renderer.vq": ("realtime_factor", "psnr_db", ("codebook",)),
    "renderer.lightfield_2axis": ("realtime_factor", "error", ("field", "stereo", "policy",
                                                               "kernel")),
    "renderer.sequence": ("realtime_factor", "content_err_rms_ms", ("content_policy", "kernel")),
    "analysis.bootstrap_cost": ("seconds_median", "ci_error_ms", ("n_boot",)),
    "simulate.scaling": ("seconds", "speedup_vs_1_worker", ("workers",)),
    "protocols.staircase_bias": ("trials_per_session", "bias_ms", ("n_reversals",)),
    "protocols.efficiency": ("trials", "halfwidth95_ms", ("method",)),
    "mixed_reality.tessellation": ("seconds", "psnr_db", ("scene", "tessellation")),
}


def write_results(rows: list[Row], out_dir: str | os.PathLike[str]) -> list[Path]:
    """``bench.csv`` with every row (the union of the columns), and one plot per benchmark
    listed in :data:`PLOTS` that ran."""
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    cols: list[str] = []
    for r in rows:
        cols += [k for k in r if k not in cols]
    path = out / "bench.csv"
    with open(path, "w", newline="", encoding="utf-8") as fh:
        w = csv.DictWriter(fh, fieldnames=cols)
        w.writeheader()
        for r in rows:
            w.writerow({k: json.dumps(v) if isinstance(v, list | dict) else v
                        for k, v in r.items()})
    files = [path]
    for name, (tcol, ecol, labels) in PLOTS.items():
        sel = [r for r in rows if r.get("name") == name and tcol in r and ecol in r
               and isinstance(r[tcol], int | float) and isinstance(r[ecol], int | float)]
        if not sel:
            continue
        fig = Figure(figsize=(6.5, 4))
        ax = fig.subplots()
        fig.subplots_adjust(left=0.12, right=0.97, top=0.9, bottom=0.13)
        ax.plot([r[tcol] for r in sel], [r[ecol] for r in sel], "o")
        for r in sel:
            ax.annotate(" ".join(str(r.get(k, "")) for k in labels), (r[tcol], r[ecol]),
                        fontsize=6, xytext=(3, 3), textcoords="offset points")
        if name in ("renderer", "renderer.lightfield_2axis"):
            ax.set_xscale("log")
        ax.set_xlabel(tcol)
        ax.set_ylabel(ecol + (f" ({sel[0]['error_unit']})" if "error_unit" in sel[0] else ""))
        ax.set_title(f"{name}: run time against error", fontsize=9)
        p = out / f"{name}.png"
        fig.savefig(p, dpi=90)
        files.append(p)
    return files


def _print_row(row: Row) -> None:
    head = "  ".join(f"{k}={_fmt(row[k])}" for k in ("name", "policy", "kernel") if k in row)
    print(head, flush=True)
    for k, v in row.items():
        if k not in ("name", "policy", "kernel", "software_version"):
            print(f"    {k:32s} {_fmt(v)}", flush=True)


def run_benchmarks(names: list[str], *, quick: bool = False, repeat: int = 5,
                   emit: Callable[[Row], Any] | None = None,
                   echo: Callable[[str], Any] = print) -> list[Row]:
    """Run benchmarks by name; every result row goes to ``emit`` and into the list returned."""
    echo(f"latency-lab {__version__} bench on {platform.platform()}, {os.cpu_count()} CPUs, "
         f"Python {platform.python_version()}{' (quick)' if quick else ''}")
    rows: list[Row] = []
    for name in names:
        echo(f"{name} ...")
        t0 = time.perf_counter()
        for row in BENCHMARKS[name](quick=quick, repeat=repeat):
            row = {"name": name, **row} if "name" not in row else row
            row["software_version"] = __version__
            rows.append(row)
            if emit is not None:
                emit(row)
        echo(f"{name}: {time.perf_counter() - t0:.1f} s")
    return rows


def _fmt(v: Any) -> str:
    if isinstance(v, float):
        return f"{v:.4g}" if abs(v) < 1e5 else f"{v:.4e}"
    return str(v)


def _at_most(repeat_max: int, bench: Benchmark) -> Benchmark:
    """``bench`` with its repeats capped: its runs are long, so more would not pay."""
    def run(*, quick: bool = False, repeat: int = repeat_max) -> list[Row]:
        return bench(quick=quick, repeat=min(repeat, repeat_max))

    run.__name__ = bench.__name__
    return run


BENCHMARKS: dict[str, Benchmark] = {
    "renderer": _at_most(3, bench_renderer.renderer_rows),
    "renderer.lightfield_2axis": _at_most(3, bench_lightfield2.bench_lightfield_2axis),
    "renderer.vq": _at_most(3, bench_vq.bench_vq),
    "renderer.sequence": _at_most(3, bench_sequence.bench_sequence),
    "renderer.persistence": bench_persistence.bench_persistence,
    "analysis.fit": bench_analysis.bench_fit,
    "analysis.fit_scaling": bench_analysis.bench_fit_scaling,
    "analysis.psignifit": bench_analysis.bench_psignifit,
    "analysis.bayes_fit": bench_analysis.bench_bayes_fit,
    "analysis.coverage": bench_analysis.bench_coverage,
    "analysis.bootstrap_cost": bench_analysis.bench_bootstrap_cost,
    "analysis.report": bench_analysis.bench_report,
    "analysis.conditions": bench_conditions.bench_conditions,
    "simulate.scaling": bench_analysis.bench_sweep_scaling,
    "protocols.staircase_bias": bench_protocols.bench_staircase_bias,
    "protocols.efficiency": bench_protocols.bench_efficiency,
    "tracker.stream_parse": bench_tracker.bench_stream_parse,
    "tracker.hci_parse": bench_tracker.bench_hci_parse,
    "tracker.pty_stream": bench_tracker.bench_pty_stream,
    "tracker.pty_idle": bench_tracker.bench_pty_idle,
    "tracker.lsl": bench_lsl_in.bench_lsl,
    "live.cpu_loaded": bench_live_cpu.bench_cpu_loaded,
    "mixed_reality.tessellation": _at_most(3, bench_mr.bench_tessellation),
    "mixed_reality.features": _at_most(3, bench_mr.bench_features),
    "mixed_reality.large": _at_most(3, bench_mr.bench_large),
    "mixed_reality.skips": _at_most(3, bench_mr.bench_skips),
    "mixed_reality.distributed": _at_most(3, bench_mr.bench_distributed),
    "mixed_reality.skybox": bench_mr.bench_skybox,
    "mixed_reality.brdf": _at_most(3, bench_mr_brdf.bench_brdf),
    "mixed_reality.camera_lighting": _at_most(5, bench_mr_camera_lighting.bench_camera_lighting),
    "mixed_reality.cameras": _at_most(5, bench_mr_cameras.bench_cameras),
    "mixed_reality.observer_view": bench_mr_observer.bench_observer_view,
    "live.gl_kernel": bench_live_gl.bench_gl_kernel,
    "live.frameslices": bench_live_slices.bench_frameslices,
    "live.window_in_place": bench_live_window.bench_window_in_place,
    "session.lsl_outlets": bench_lsl_out.bench_lsl_outlets,
    # Fuzzing of the file readers, 60 s each (5 s --quick; LATENCY_LAB_FUZZ_SECONDS).
    **{f"fuzz.{t}": bench_fuzz.bench_rows(t) for t in bench_fuzz.HARNESSES},
}
