"""``latency-lab simulate --grid``: design sweeps, distributed with dask.distributed.

Each **design** is one combination of the ``--grid`` values:

``steps``
    The step schedule, e.g. ``8/4/2`` (ms; the last repeats).
``reversals``
    Reversals after which each staircase stops.
``used``
    Reversals averaged for the reversal estimate.
``slope``, ``lapse``
    The simulated observers' Weibull slope and lapse rate.
``motion``
    The head motion profile: ``sway``, ``minjerk``, ``random`` or ``still``.

For every design, ``--participants`` simulated participants (thresholds drawn like the
paper's, 15.0 +- 3.1 ms) each run one session through the real session runner with the delay
line and the JIT simulator in the loop (metrics only; the observer answers from the latency
the renderer measured), and the session is analysed as ``analyze`` would. One task is one
participant of one design; tasks go to a dask.distributed cluster: a LocalCluster of
``--workers`` processes by default, or the scheduler at ``--scheduler ADDRESS``.

The result per design: bias, SD and RMSE of the reversal and ML estimates against the true
thresholds, the coverage of the ML fit's 95 % interval, and the trials per session; written
to ``designs.csv`` (and every participant to ``participants.csv``), ``sweep.json`` and the
figure ``sweep.png``.
"""

from __future__ import annotations

import dataclasses
import itertools
import json
import logging
import math
import os
import tempfile
import time
import warnings
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from dataclasses import dataclass
from functools import cache
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd
from matplotlib.figure import Figure

from analysis import AnalysisOptions, load_data, session_thresholds
from latency_lab._version import __version__
from latency_lab.errors import CLIError
from latency_lab.pipeline import EyeTrack, SimulatedDisplay, default_renderer
from protocols import (
    SessionRunner,
    SimulatedObserver,
    StaircaseConfig,
    StudyConfig,
    draw_participants,
)
from protocols.simulate import SimulatedParticipant
from renderer_sim import JITRenderer

__all__ = ["GRID_KEYS", "Design", "captured_messages", "estimate_sweep_seconds",
           "format_duration", "parse_grid", "run_participant", "run_sweep"]

#: The cost model of :func:`estimate_sweep_seconds` (measured on one core of a laptop-class
#: CPU): seconds per session (the session, the delay line, the simulator and its analysis),
#: seconds per bootstrap sample of its fit, and the cluster's start with each worker's first
#: task (the kernels compile).
TASK_S, BOOT_S, START_S = 1.0, 4e-5, 8.0

GRID_KEYS = ("steps", "reversals", "used", "slope", "lapse", "motion")
MOTIONS = ("sway", "minjerk", "random", "still")


@dataclass(frozen=True)
class Design:
    """One staircase design and observer population (see the module notes)."""

    steps: tuple[float, ...] = (8.0, 4.0, 2.0)
    reversals: int = 16
    used: int = 10
    slope: float = 3.5
    lapse: float = 0.02
    motion: str = "sway"

    def label(self) -> str:
        return (f"steps={'/'.join(f'{s:g}' for s in self.steps)} reversals={self.reversals} "
                f"used={self.used} slope={self.slope:g} lapse={self.lapse:g} "
                f"motion={self.motion}")

    def study(self) -> StudyConfig:
        base = StudyConfig()
        cfgs = tuple(dataclasses.replace(c, step_sizes_ms=self.steps, n_reversals=self.reversals)
                     for c in base.staircases if isinstance(c, StaircaseConfig))
        return dataclasses.replace(base, staircases=cfgs, reversals_used=self.used)


def _parse_value(key: str, text: str) -> Any:
    try:  # a ValueError in here, from a conversion or a check, is a bad value
        if key == "steps":
            steps = tuple(float(v) for v in text.split("/"))
            if not steps or any(not s > 0 for s in steps):
                raise ValueError
            return steps
        if key in ("reversals", "used"):
            count = int(text)
            if count < 1:
                raise ValueError
            return count
        if key == "slope":
            slope = float(text)
            if not slope > 0:
                raise ValueError
            return slope
        if key == "lapse":
            lapse = float(text)
            if not 0 <= lapse < 0.5:
                raise ValueError
            return lapse
    except ValueError:
        raise CLIError(f"--grid {key}: bad value {text!r}") from None
    if text not in MOTIONS:
        raise CLIError(f"--grid motion: {text!r} is not one of {', '.join(MOTIONS)}")
    return text


def parse_grid(specs: list[str]) -> list[Design]:
    """``["steps=8/4/2,4/2", "slope=2,3.5"]`` -> the designs of their cartesian product."""
    axes: dict[str, list[Any]] = {}
    for spec in specs:
        key, eq, vals = spec.partition("=")
        key = key.strip()
        if not eq or key not in GRID_KEYS:
            raise CLIError(f"--grid {spec!r}: expected NAME=V1,V2,... with NAME one of "
                           f"{', '.join(GRID_KEYS)}")
        if key in axes:
            raise CLIError(f"--grid {key} is given twice")
        values = [_parse_value(key, v.strip()) for v in vals.split(",") if v.strip()]
        if not values:
            raise CLIError(f"--grid {key}: no values")
        axes[key] = values
    designs = []
    keys = list(axes)
    for combo in itertools.product(*(axes[k] for k in keys)):
        d = Design(**dict(zip(keys, combo, strict=True)))
        if d.used > d.reversals:
            raise CLIError(f"--grid: used={d.used} exceeds reversals={d.reversals}")
        designs.append(d)
    return designs or [Design()]


@cache
def _track(motion: str) -> EyeTrack:
    """The head motion of a design, made once per process (a dask worker reuses it)."""
    return EyeTrack.from_source(f"synthetic://{motion}?rate_hz=5000&duration_s=30")


@cache
def _renderer() -> JITRenderer:
    """The renderer every participant in this process shares."""
    return default_renderer()


def run_participant(design: Design, participant: SimulatedParticipant, *,
                    n_boot: int = 1000) -> dict[str, Any]:
    """One simulated session of ``design`` through the whole pipeline, analysed."""
    t0 = time.perf_counter()
    _one_thread_in_workers()
    study = design.study()
    # A worker's warnings (numba's, numpy's) come back with the row, not raw on its stderr.
    with warnings.catch_warnings(record=True) as caught, \
            tempfile.TemporaryDirectory(prefix="latency-lab-sweep-") as tmp:
        warnings.simplefilter("always")
        pres = SimulatedDisplay(_track(design.motion), _renderer(), seed=participant.seed)
        obs = SimulatedObserver(participant.threshold_ms, design.slope, lapse=design.lapse,
                                seed=participant.seed + 1)
        res = SessionRunner(study, participant=participant.participant, session=1,
                            data_dir=tmp, observer=obs, presenter=pres,
                            seed=participant.seed * 7 + 1, software_version=__version__).run()
        sd = load_data(tmp).sessions[0]
        rows, _ = session_thresholds(sd, AnalysisOptions(n_boot=n_boot,
                                                         per_staircase_fits=False))
    rev = next(r for r in rows if r["method"] == "reversals" and r["staircase"] == "all")
    ml = next(r for r in rows if r["method"] == "ml_weibull")
    truth = participant.threshold_ms
    return {"design": design.label(), "participant": participant.participant,
            # A staircase with no reversal has no reversal threshold (None): NaN here, and
            # the summary counts it apart.
            "true_threshold_ms": truth, "reversal_ms": _ms(rev["threshold_ms"]),
            "ml_ms": _ms(ml["threshold_ms"]), "ml_ci_low_ms": ml["ci_low_ms"],
            "ml_ci_high_ms": ml["ci_high_ms"],
            "covered": bool(ml["ci_low_ms"] <= truth <= ml["ci_high_ms"]),
            "trials": res.n_trials, "flags": "; ".join(f for f in (rev["flags"], ml["flags"])
                                                       if f),
            "seconds": time.perf_counter() - t0, "worker_pid": os.getpid(),
            "warnings": [_warning_line(w) for w in caught]}


def _warning_line(w: warnings.WarningMessage) -> str:
    text = str(w.message).strip().splitlines()
    return f"{w.category.__name__}: {text[0] if text else ''} ({w.filename}:{w.lineno})"


class _Capture(logging.Handler):
    def __init__(self, into: list[str]):
        super().__init__(logging.WARNING)
        self.into = into

    def emit(self, record: logging.LogRecord) -> None:
        text = record.getMessage().strip().splitlines()
        self.into.append(f"{record.name} {record.levelname}: {text[0] if text else ''}")


@contextmanager
def captured_messages(loggers: tuple[str, ...] = ("distributed", "tornado", "asyncio")
                      ) -> Iterator[list[str]]:
    """Inside, Python warnings and the ``loggers``' records of WARNING and above go into the
    list it yields, one line each, instead of onto stderr; the handlers are restored after."""
    into: list[str] = []
    handler = _Capture(into)
    saved = []
    for name in loggers:
        lg = logging.getLogger(name)
        saved.append((lg, lg.handlers[:], lg.propagate))
        lg.handlers[:] = [handler]
        lg.propagate = False
    try:
        with warnings.catch_warnings(record=True) as caught:
            warnings.simplefilter("always")
            try:
                yield into
            finally:
                into.extend(_warning_line(w) for w in caught)
    finally:
        for lg, handlers, propagate in saved:
            lg.handlers[:] = handlers
            lg.propagate = propagate


def estimate_sweep_seconds(tasks: int, n_boot: int, workers: int) -> float:
    """The wall-clock seconds a sweep of ``tasks`` sessions with ``n_boot`` bootstrap samples
    each should take on ``workers`` worker processes (see :data:`TASK_S`)."""
    per_task = TASK_S + BOOT_S * n_boot
    return START_S + math.ceil(tasks / max(1, workers)) * per_task


def format_duration(seconds: float) -> str:
    """``75`` -> ``"75 s"``, ``600`` -> ``"10 min"``, ``1e5`` -> ``"27.8 h"``."""
    if seconds < 90:
        return f"{seconds:.0f} s"
    if seconds < 90 * 60:
        return f"{seconds / 60:.0f} min"
    return f"{seconds / 3600:.3g} h"


def _check_estimate(tasks: int, n_boot: int, workers: int, max_seconds: float | None) -> None:
    if max_seconds is None:
        return
    est = estimate_sweep_seconds(tasks, n_boot, workers)
    if est > max_seconds:
        raise CLIError(f"simulate --grid: {tasks} sessions with {n_boot} bootstrap samples "
                       f"each would take about {format_duration(est)} on {workers} worker"
                       f"{'s' if workers != 1 else ''} (about "
                       f"{TASK_S + BOOT_S * n_boot:.2g} s a session), over the limit of "
                       f"{max_seconds / 60:g} min; use fewer designs, --participants or "
                       f"--bootstrap, more --workers, or raise the limit with --max-minutes")


def _one_thread_in_workers() -> None:
    """In a dask worker, the compiled kernels use one thread: the cluster parallelises over
    tasks, and kernels spreading over every core would make the workers fight for them."""
    try:
        # distributed is optional (the [sweep] extra): without it there is no worker.
        from distributed import get_worker

        get_worker()
    except (ImportError, ValueError):
        return
    # numba is optional for the renderer (it falls back to numpy), and only set here.
    import numba

    numba.set_num_threads(1)


def _nan(v: float | None) -> float:
    """NaN for an undefined statistic (None), for a figure (matplotlib skips NaN)."""
    return float("nan") if v is None else float(v)


def _ms(v: Any) -> float:
    """A threshold in ms, NaN where there is none (None)."""
    return float("nan") if v is None else float(v)


def _summarise(designs: list[Design], rows: list[dict[str, Any]]) -> list[dict[str, Any]]:
    out = []
    for d in designs:
        rs = [r for r in rows if r["design"] == d.label()]
        if not rs:
            continue
        t = np.array([r["true_threshold_ms"] for r in rs])
        row: dict[str, Any] = {"design": d.label(), **{k: (list(v) if isinstance(v, tuple)
                                                           else v)
                                                       for k, v in dataclasses.asdict(d).items()},
                               "participants": len(rs)}
        row["steps"] = "/".join(f"{s:g}" for s in d.steps)
        for name, key in (("reversal", "reversal_ms"), ("ml", "ml_ms")):
            e = np.array([r[key] for r in rs], dtype=np.float64) - t
            e = e[np.isfinite(e)]  # estimates that do not exist are left out, and counted
            row[f"{name}_missing"] = len(rs) - int(e.size)
            row[f"{name}_bias_ms"] = float(e.mean()) if e.size else None
            row[f"{name}_sd_ms"] = float(e.std(ddof=1)) if e.size > 1 else None
            row[f"{name}_rmse_ms"] = float(np.sqrt((e**2).mean())) if e.size else None
        row["ml_ci_coverage"] = float(np.mean([r["covered"] for r in rs]))
        row["trials_mean"] = float(np.mean([r["trials"] for r in rs]))
        out.append(row)
    return out


def run_sweep(designs: list[Design], *, participants: int = 12, seed: int = 0,
              scheduler: str | None = None, workers: int | None = None, n_boot: int = 1000,
              progress: Callable[[int, int, str], Any] | None = None,
              max_seconds: float | None = None) -> dict[str, Any]:
    """Run every (design, participant) task on a dask.distributed cluster; see the notes.

    With ``max_seconds``, a sweep that :func:`estimate_sweep_seconds` expects to take longer
    is refused (a :class:`CLIError` naming the estimate) before any task starts. dask's
    warnings and log messages, and the workers' Python warnings, do not reach stderr: they
    are the result's ``"messages"``, one line each.

    Returns ``{"designs": [...], "participants": [...], "seconds", "workers", "scheduler",
    "tasks", "messages"}``.
    """
    try:
        # Optional (the [sweep] extra) and heavy: only a sweep needs it (_run_tasks uses it).
        import distributed  # noqa: F401
    except ImportError:  # pragma: no cover - dev installs have it
        raise CLIError("simulate --grid needs dask.distributed: pip install "
                       "'latency-lab[sweep]'", 1) from None
    if participants < 1:
        raise CLIError("--participants must be >= 1")
    people = draw_participants(participants, seed=seed)
    tasks = [(d, p) for d in designs for p in people]
    if not scheduler:  # a LocalCluster's size is known before it starts
        n = workers or min(len(tasks), os.cpu_count() or 1)
        _check_estimate(len(tasks), n_boot, n, max_seconds)
    with captured_messages() as messages:
        res = _run_tasks(tasks, scheduler, workers, n_boot, progress, max_seconds)
    rows = res.pop("rows")
    for r in rows:
        messages.extend(r.pop("warnings", []))
    order = {(d.label(), p.participant): i for i, (d, p) in enumerate(tasks)}
    rows.sort(key=lambda r: order[(r["design"], r["participant"])])
    return {"designs": _summarise(designs, rows), "participants": rows, **res,
            "scheduler": scheduler or "LocalCluster", "tasks": len(tasks),
            "messages": list(dict.fromkeys(messages))}


def _run_tasks(tasks: list[tuple[Design, SimulatedParticipant]], scheduler: str | None,
               workers: int | None, n_boot: int,
               progress: Callable[[int, int, str], Any] | None,
               max_seconds: float | None) -> dict[str, Any]:
    """The tasks on a cluster: ``{"rows", "seconds", "workers"}``."""
    from distributed import Client, LocalCluster, as_completed

    t0 = time.perf_counter()
    cluster = None
    if scheduler:
        client = Client(scheduler, timeout="10s")
    else:
        n = workers or min(len(tasks), os.cpu_count() or 1)
        one = {"NUMBA_NUM_THREADS": "1", "OMP_NUM_THREADS": "1",
               "OPENBLAS_NUM_THREADS": "1", "MKL_NUM_THREADS": "1"}
        # The scheduler's HTTP server (its health and metrics routes, there even without the
        # dashboard) on a free local port: 8787 taken by another cluster made dask warn. The
        # workers' own log lines stay silent: a task's error comes back through its result.
        cluster = LocalCluster(n_workers=n, threads_per_worker=1, processes=True,
                               dashboard_address=None, silence_logs=logging.CRITICAL, env=one,
                               scheduler_kwargs={"dashboard_address": "127.0.0.1:0"})
        client = Client(cluster)
    try:
        n_workers = len(client.scheduler_info()["workers"])
        if scheduler:
            _check_estimate(len(tasks), n_boot, n_workers, max_seconds)
        futs = [client.submit(run_participant, d, p, n_boot=n_boot, pure=False)
                for d, p in tasks]
        rows = []
        if progress is not None:
            progress(0, len(futs), "participants")
        for i, fut in enumerate(as_completed(futs)):
            rows.append(fut.result())
            if progress is not None:
                progress(i + 1, len(futs), "participants")
    finally:
        client.close()
        if cluster is not None:
            cluster.close()
    return {"rows": rows, "seconds": time.perf_counter() - t0, "workers": n_workers}


def write_sweep(res: dict[str, Any], out_dir: str | os.PathLike[str]) -> dict[str, Path]:
    """designs.csv, participants.csv, sweep.json and sweep.png into ``out_dir``."""
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    files = {"designs": out / "designs.csv", "participants": out / "participants.csv",
             "json": out / "sweep.json", "figure": out / "sweep.png"}
    pd.DataFrame(res["designs"]).to_csv(files["designs"], index=False, float_format="%.6g",
                                        na_rep="n/a")
    pd.DataFrame(res["participants"]).to_csv(files["participants"], index=False,
                                             float_format="%.6g")
    files["json"].write_text(json.dumps(res, indent=2, default=str) + "\n")
    if res.get("messages"):  # dask's and the workers' warnings, kept off the terminal
        files["log"] = out / "sweep.log"
        files["log"].write_text("\n".join(res["messages"]) + "\n")
    _figure(res["designs"], files["figure"])
    return files


def _figure(designs: list[dict[str, Any]], path: Path) -> None:
    n = len(designs)
    fig = Figure(figsize=(10, 0.45 * n + 1.8))
    ax, ax2 = fig.subplots(1, 2, sharey=True)
    fig.subplots_adjust(left=0.42, right=0.98, top=0.9, bottom=0.12 + 0.3 / max(n, 1),
                        wspace=0.08)
    y = np.arange(n)
    for off, name, c in ((-0.15, "reversal", "C0"), (0.15, "ml", "C1")):
        ax.errorbar([_nan(d[f"{name}_bias_ms"]) for d in designs], y + off,
                    xerr=[_nan(d[f"{name}_sd_ms"]) for d in designs], fmt="o", color=c, capsize=3,
                    label=f"{name} (bias ± SD)")
    ax.axvline(0, color="0.5", lw=0.8)
    ax.set_yticks(y, [d["design"].replace(" ", "\n", 2) for d in designs], fontsize=6)
    ax.set_xlabel("estimate - truth (ms)")
    ax.legend(fontsize=7)
    ax2.barh(y, [d["ml_ci_coverage"] for d in designs], color="C2", height=0.5)
    ax2.axvline(0.95, color="k", lw=0.8, ls="--")
    ax2.set_xlim(0, 1)
    ax2.set_xlabel("ML 95 % CI coverage")
    fig.suptitle("Design sweep: bias, SD and coverage per design", fontsize=9)
    fig.savefig(path, dpi=90)
