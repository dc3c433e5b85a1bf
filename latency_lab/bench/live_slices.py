"""Beam-raced frameslices on the virtual raster (``bench --only live.frameslices``).

``live.frameslices``
    One row per refresh rate (60, 144, 240 Hz; VGA line counts, 800x525 total, 640x480
    visible) and slice count N (1 = ``vsync``, 4, 8, 16, 32 = ``frameslices:N``): the
    scheduler of :mod:`renderer_sim.frameslices` runs against an exact raster whose vblank
    timestamps have 20 us of jitter, and every displayed line's motion-to-photon latency
    beyond the tracker's own delay is its photon time minus the time of the pose it was drawn
    with minus that delay (the tracker is taken as continuous: no sampling period).
    Fields: ``refresh_hz``, ``slices``, ``present``, ``mean_ms``, ``p95_ms``,
    ``missed_slices`` (done after their deadline, or skipped), ``slices_drawn``,
    ``draw_ms`` (the numba kernel's time for the slice's 640-wide lines at its throughput:
    its measured median time for a whole 640x480 frame, ``kernel_frame_ms``, this run,
    times the slice's share of the lines), ``slice_call_ms`` (one kernel call for just the
    slice's lines, measured: on a loaded machine the thread start-up dominates it),
    ``overhead_ms`` (a stated per-present cost added to ``draw_ms``: the latch-table upload
    and the swap), ``frames``. Each slice's draw time is lognormal (sigma 0.25) around
    ``draw_ms + overhead_ms``. Goal: ``mean_ms`` <= 2 at 240 Hz with 16 slices, against >= 8
    for vsync at 60 Hz in the same run (``goal_met`` on those two rows).
"""

from __future__ import annotations

import statistics
import time
from collections.abc import Callable
from typing import Any

import numpy as np

from renderer_sim import kernels
from renderer_sim.frameslices import VirtualRaster, simulate
from renderer_sim.timing import VGA_60, VideoMode

__all__ = ["OVERHEAD_NS", "bench_frameslices", "slice_draw_ns"]

#: Stated cost of one present besides the kernel: the latch-table upload and the swap, ns.
OVERHEAD_NS = 100_000
RATES = (60, 144, 240)
SLICES = (1, 4, 8, 16, 32)
TRACKER_DELAY_NS = 1_000_000


def _mode(hz: int) -> VideoMode:
    if hz == 60:
        return VGA_60
    return VideoMode(f"vga{hz}", 800 * 525 * hz, 640, 16, 96, 48, 480, 10, 2, 33)


def slice_draw_ns(lines: int, *, repeat: int = 5, width: int = 640) -> int:
    """Median wall time of the numba kernel drawing ``lines`` lines of ``width`` pixels
    (fixed point, per-line latch, 128 views), ns."""
    rng = np.random.default_rng(0)
    lf = rng.integers(0, 256, (128, 64, width), dtype=np.uint8)
    out = np.zeros((480, width, 1), dtype=np.uint8)
    y = np.arange(lines, dtype=np.int64)
    rows = y % 64
    s0 = np.full(lines, 60 << 16, dtype=np.int64)
    ds = np.full(lines, 3, dtype=np.int64)
    chan = np.zeros(lines, dtype=np.int64)
    kind = "numba" if kernels.HAVE_NUMBA else "numpy"

    def run() -> None:
        kernels.render_lines_fixed(lf, out, y, rows, s0, ds, chan, 0, 0, width, 16, 8,
                                   kernel=kind)

    run()  # compile
    times = []
    for _ in range(max(repeat, 3)):
        inner = 20
        t0 = time.perf_counter_ns()
        for _ in range(inner):
            run()
        times.append((time.perf_counter_ns() - t0) // inner)
    return int(statistics.median(times))


def _lognormal(median_ns: int) -> Callable[[np.random.Generator], int]:
    return lambda g: int(g.lognormal(np.log(median_ns), 0.25))


def bench_frameslices(*, quick: bool = False, repeat: int = 5) -> list[dict[str, Any]]:
    """The rows described in the module notes."""
    seconds = 0.5 if quick else 2.0
    frame_ns = slice_draw_ns(480, repeat=repeat)
    call = {n: slice_draw_ns(480 // n, repeat=repeat) for n in SLICES}
    draw = {n: frame_ns * (480 // n) // 480 for n in SLICES}
    rows = []
    for hz in RATES:
        mode = _mode(hz)
        frames = int(seconds * hz)
        for n in SLICES:
            median = draw[n] + OVERHEAD_NS
            present = "vsync" if n == 1 else f"frameslices:{n}"
            t0 = time.perf_counter()
            res = simulate(VirtualRaster(mode, t0_ns=10**12, jitter_ns=20_000, seed=hz),
                           present, frames=frames,
                           draw_ns=_lognormal(median),
                           tracker_delay_ns=TRACKER_DELAY_NS, seed=n)
            row: dict[str, Any] = {
                "refresh_hz": hz, "slices": n, "present": present,
                "mean_ms": round(res.mean_ms, 4), "p95_ms": round(res.p95_ms, 4),
                "missed_slices": res.slices_missed, "slices_drawn": res.slices_drawn,
                "draw_ms": round(draw[n] / 1e6, 4), "kernel_frame_ms": round(frame_ns / 1e6, 4),
                "slice_call_ms": round(call[n] / 1e6, 4), "overhead_ms": OVERHEAD_NS / 1e6,
                "frames": frames, "seconds": round(time.perf_counter() - t0, 3),
            }
            if (hz, n) == (60, 1):
                row["goal_met"] = res.mean_ms >= 8.0
            elif (hz, n) == (240, 16):
                row["goal_met"] = res.mean_ms <= 2.0
            rows.append(row)
    return rows
