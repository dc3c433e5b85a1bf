"""``live.cpu_loaded``: the CPU path's numba kernel idle and with one busy core, in the same run.

The CPU path is the fallback of a live session, so it must not collapse when another process
takes a core. Each row renders the renderer bench's mono workload (640x480 VGA, hardware fixed
point, per-scanline latch, the paper's 128x512x512 light field, a sinusoidal sway) with the
numba kernel, in a child process of its own (the OpenMP wait policy is fixed when the threads
start), and alternates, ``repeat`` times: a block of frames with nothing else running, then
the same block while a busy process runs, a pure-Python ``while True: pass`` subprocess pinned
to no CPU, which the row starts before the block and kills after it.

Rows (``variant``):

``before``
    The schedule before issue 13: numba's even split of the lines over the threads
    (``LATENCY_LAB_KERNEL_CHUNK_LINES=0``) and GNU OpenMP's default spinning wait
    (``GOMP_SPINCOUNT=300000``).
``after``
    The kernel as configured: lines handed out in chunks from a shared queue, threads from
    the affinity mask, sleeping waits (see :mod:`renderer_sim.kernels`), or whatever the
    environment of this run sets.

Fields: ``realtime_factor_idle`` and ``realtime_factor_loaded`` (simulated seconds per wall
second; medians of the blocks), ``loaded_over_idle`` (goal >= 0.4, ``meets_goal``),
``threads``, ``chunk_lines``, ``omp_wait_policy``, ``gomp_spincount``, ``threading_layer``,
``frames`` (per block), ``repeats``, the per-block samples, and ``busy_process``.
"""

from __future__ import annotations

import json
import os
import statistics
import subprocess
import sys
import time
from typing import Any

__all__ = ["GOAL_LOADED_OVER_IDLE", "bench_cpu_loaded"]

Row = dict[str, Any]

#: The issue's goal: the loaded factor is at least this share of the idle one.
GOAL_LOADED_OVER_IDLE = 0.4

BUSY_PROCESS = ("one pure-Python 'while True: pass' subprocess, pinned to no CPU, started "
                "before and killed after each loaded block by this row")

_VARIANTS: tuple[tuple[str, dict[str, str | None]], ...] = (
    ("before", {"LATENCY_LAB_KERNEL_CHUNK_LINES": "0", "LATENCY_LAB_KERNEL_THREADS": None,
                "OMP_WAIT_POLICY": None, "GOMP_SPINCOUNT": "300000"}),
    ("after", {}),
)


def _spinner() -> subprocess.Popen[bytes]:
    return subprocess.Popen([sys.executable, "-c", "while True: pass"],
                            stdin=subprocess.DEVNULL, stdout=subprocess.DEVNULL)


def _measure(frames: int, repeat: int) -> Row:
    """Run in the child: alternate idle and loaded blocks; the factors and the settings."""
    import numba

    from latency_lab.bench.renderer import sway_timeline
    from renderer_sim import JITRenderer, RenderConfig, kernels, synthetic_lightfield

    lf = synthetic_lightfield()
    cfg = RenderConfig(kernel="numba")
    r = JITRenderer(lf, cfg)
    start = 100
    tl = sway_timeline((start + frames + 10) / 59.94 + 1)
    frame_s = cfg.mode.frame_ns / 1e9
    for f in range(start - 5, start):  # compile, allocate, start the threads
        r.render_frame(tl, f)

    def block() -> float:
        t0 = time.perf_counter()
        for f in range(start, start + frames):
            r.render_frame(tl, f)
        return frames * frame_s / (time.perf_counter() - t0)

    idle, loaded = [], []
    for _ in range(repeat):
        idle.append(block())
        busy = _spinner()
        try:
            time.sleep(0.2)  # let the busy process get going
            loaded.append(block())
        finally:
            busy.kill()
            busy.wait()
    return {"idle": idle, "loaded": loaded, "threads": kernels.kernel_threads(),
            "chunk_lines": kernels.kernel_chunk_lines(),
            "threading_layer": numba.threading_layer(),
            "omp_wait_policy": os.environ.get("OMP_WAIT_POLICY", ""),
            "gomp_spincount": os.environ.get("GOMP_SPINCOUNT", ""),
            "available_cpus": kernels.available_cpus()}


def _run_child(env_changes: dict[str, str | None], frames: int, repeat: int) -> Row:
    env = dict(os.environ)
    for k, v in env_changes.items():
        if v is None:
            env.pop(k, None)
        else:
            env[k] = v
    code = ("import json; from latency_lab.bench.live_cpu import _measure; "
            f"print(json.dumps(_measure({frames}, {repeat})))")
    p = subprocess.run([sys.executable, "-c", code], env=env, capture_output=True, text=True,
                       timeout=900, check=False)
    if p.returncode != 0:
        tail = (p.stderr.strip().splitlines() or ["no output"])[-1]
        raise RuntimeError(f"live.cpu_loaded: the measuring child exited {p.returncode}: "
                           f"{tail}")
    out: Row = json.loads(p.stdout.strip().splitlines()[-1])
    return out


def bench_cpu_loaded(*, quick: bool = False, repeat: int = 5) -> list[Row]:
    """The ``before`` and ``after`` rows (see the module docstring)."""
    frames = 30 if quick else 120
    repeat = max(3, repeat)
    rows: list[Row] = []
    for variant, env in _VARIANTS:
        m = _run_child(env, frames, repeat)
        idle = statistics.median(m["idle"])
        loaded = statistics.median(m["loaded"])
        ratio = loaded / idle
        rows.append({
            "variant": variant, "kernel": "numba",
            "realtime_factor_idle": round(idle, 2),
            "realtime_factor_loaded": round(loaded, 2),
            "loaded_over_idle": round(ratio, 3),
            "goal_loaded_over_idle": GOAL_LOADED_OVER_IDLE,
            "meets_goal": bool(ratio >= GOAL_LOADED_OVER_IDLE),
            "threads": m["threads"], "chunk_lines": m["chunk_lines"],
            "available_cpus": m["available_cpus"],
            "threading_layer": m["threading_layer"],
            "omp_wait_policy": m["omp_wait_policy"], "gomp_spincount": m["gomp_spincount"],
            "frames": frames, "repeats": repeat,
            "idle_samples": [round(x, 2) for x in m["idle"]],
            "loaded_samples": [round(x, 2) for x in m["loaded"]],
            "busy_process": BUSY_PROCESS,
            "workload": "640x480 VGA mono, fixed point, scanline latch, 128x512x512 light field",
        })
    return rows
