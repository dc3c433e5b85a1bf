"""Renderer benchmarks: run time against error for the JIT simulator's kernels and policies.

Every row has ``name`` (``mono`` or ``stereo``), ``policy``, ``kernel`` (``numba``,
``numpy`` or ``metrics-only``), ``seconds`` (wall time of the timed run, the median of the
repeats), ``realtime_factor`` (simulated seconds per wall second), ``mpix_per_s``
(pixel-clock ticks simulated per wall second, in millions: 25.175 at real time on VGA) and
``error`` with its ``error_unit``. ``table`` says which comparison the row belongs to:

``kernels``
    Hardware-exact fixed point, per-scanline latch, 640x480 VGA, the paper's 128x512x512
    light field: the numba kernel and the numpy reference, mono and stereo. ``error`` is the
    grey-level RMSE against the per-pixel (ideal just-in-time) policy; ``bitexact_vs_numpy``
    compares the frames the two kernels drew.
``metrics``
    Metrics-only mode (no pixels fetched): the fused numba loop (kernel ``metrics-only``) and
    its numpy reference (kernel ``numpy``, ``metrics_only`` true). ``error`` is the RMS
    registration error in view units against the true eye.
``policies``
    Every update policy, numba, mono; ``error`` against the per-pixel policy as the truth.
``blend``
    Nearest against linear view blending, scanline, numba, mono; ``error`` against the exact
    analytic image for the true eye at every pixel's photon time.

The head sways sinusoidally (0.15 m at 0.5 Hz, 0.47 m/s peak) at 0.5 m from the screen, with
no injected latency: the error each policy shows is its own.
"""

from __future__ import annotations

import statistics
import time
from collections.abc import Callable
from functools import partial
from typing import Any, Literal

import numpy as np

from latency_lab.pipeline import drawn
from renderer_sim import (
    JITRenderer,
    PoseTimeline,
    RenderConfig,
    intensity_rmse,
    synthetic_lightfield,
)

__all__ = ["renderer_rows", "sway_timeline"]

IPD_M = 0.063

Stereo = Literal["line", "field"] | None
Kernel = Literal["numba", "numpy"]


def sway_timeline(seconds: float, *, z_m: float = 0.5, rate_hz: int = 5000) -> PoseTimeline:
    """Eye poses of a sinusoidal sway sampled at ``rate_hz`` (exact integer ns)."""
    n = int(seconds * rate_hz) + 1
    k = np.arange(n, dtype=np.int64)
    t = k * 1_000_000_000 // rate_hz
    x = 0.15 * np.sin(2 * np.pi * 0.5 * t / 1e9)
    c = np.column_stack([x, np.zeros(n), np.full(n, z_m)])
    half = np.array([IPD_M / 2, 0.0, 0.0])
    return PoseTimeline(t, c - half, c + half)


def _timed(fn: Callable[[], Any], repeat: int) -> float:
    times = []
    for _ in range(repeat):
        t0 = time.perf_counter()
        fn()
        times.append(time.perf_counter() - t0)
    return statistics.median(times)


def renderer_rows(*, quick: bool = False, repeat: int = 3) -> list[dict[str, Any]]:
    """All renderer rows (see the module docstring)."""
    lf = synthetic_lightfield()  # 128 x 512 x 512, the paper's size
    frames_fast = 30 if quick else 240
    frames_slow = 2 if quick else 6
    err_frames = list(range(40, 42)) if quick else list(range(40, 44))
    metric_frames = 3000 if quick else 30000
    metric_frames_np = 120 if quick else 600
    seconds = (max(metric_frames, frames_fast) + 100) / 59.94 + 1
    tl = sway_timeline(seconds)
    frame_s = RenderConfig().mode.frame_ns / 1e9
    clock_mhz = RenderConfig().mode.pixel_clock_hz / 1e6
    rows: list[dict[str, Any]] = []

    def row(table: str, name: str, policy: str, kernel: str, wall: float, n_frames: int,
            error: float, unit: str, **extra: Any) -> dict[str, Any]:
        rtf = n_frames * frame_s / wall
        r = {"name": name, "policy": policy, "kernel": kernel, "seconds": round(wall, 6),
             "realtime_factor": round(rtf, 2), "mpix_per_s": round(rtf * clock_mhz, 1),
             "error": float(error), "error_unit": unit, "table": table, "frames": n_frames}
        r.update(extra)
        rows.append(r)
        return r

    truth_cache: dict[Stereo, list[np.ndarray]] = {}

    def truth(stereo: Stereo) -> list[np.ndarray]:
        if stereo not in truth_cache:
            r = JITRenderer(lf, RenderConfig(policy="pixel", stereo=stereo))
            truth_cache[stereo] = [drawn(r.render_frame(tl, f)).copy() for f in err_frames]
        return truth_cache[stereo]

    def err_vs(ref: list[np.ndarray], r: JITRenderer) -> tuple[float, list[np.ndarray]]:
        imgs = [drawn(r.render_frame(tl, f)).copy() for f in err_frames]
        mask = r.view_mask()
        e = float(np.sqrt(np.mean([intensity_rmse(a, b.astype(np.float64), mask) ** 2
                                   for a, b in zip(imgs, ref, strict=True)])))
        return e, imgs

    def time_frames(r: JITRenderer, n: int, start: int = 100) -> float:
        for f in range(start - 5, start):  # warm: compile, allocate, start threads
            r.render_frame(tl, f)

        def go() -> None:
            for f in range(start, start + n):
                r.render_frame(tl, f)

        return _timed(go, repeat)

    # -- kernels: numba against the numpy reference, mono and stereo
    stereos: tuple[tuple[Stereo, str], ...] = ((None, "mono"), ("line", "stereo"))
    for stereo, name in stereos:
        imgs = {}
        kernels: tuple[tuple[Kernel, int], ...] = (("numba", frames_fast), ("numpy", frames_slow))
        for kernel, n in kernels:
            r = JITRenderer(lf, RenderConfig(stereo=stereo, kernel=kernel))
            wall = time_frames(r, n)
            e, imgs[kernel] = err_vs(truth(stereo), r)
            row("kernels", name, "scanline", kernel, wall, n, e, "grey RMSE vs pixel policy")
        exact = all(np.array_equal(a, b) for a, b in zip(imgs["numba"], imgs["numpy"],
                                                          strict=True))
        rows[-2]["bitexact_vs_numpy"] = exact
        rows[-1]["bitexact_vs_numpy"] = exact

    # -- metrics only: the fused loop and its numpy reference
    metric_runs: tuple[tuple[Kernel, int, str], ...] = (
        ("numba", metric_frames, "metrics-only"), ("numpy", metric_frames_np, "numpy"))
    for kernel, n, label in metric_runs:
        r = JITRenderer(lf, RenderConfig(kernel=kernel))
        r.metrics(tl, range(10, 20))
        fr = range(100, 100 + n)
        wall = _timed(partial(r.metrics, tl, fr), repeat)
        m = r.metrics(tl, fr)
        row("metrics", "mono", "scanline", label, wall, n,
            float(np.sqrt(np.mean(m["s_err_rms"] ** 2))), "view RMS vs true eye",
            metrics_only=True, latency_mean_ms=float(m["latency_mean_ms"].mean()),
            swim_rms_px=float(np.sqrt(np.mean(m["swim_rms_px"] ** 2))))

    # -- policies against the per-pixel truth
    for policy in ("pixel", "scanline", "lines:8", "lines:48", "frame:0", "frame:1",
                   "frame:2"):
        r = JITRenderer(lf, RenderConfig(policy=policy))
        n = frames_slow if policy == "pixel" else frames_fast
        wall = time_frames(r, n)
        e, _ = err_vs(truth(None), r)
        s = r.render_frame(tl, err_frames[0]).summary
        row("policies", "mono", policy, "numba", wall, n, e, "grey RMSE vs pixel policy",
            latency_mean_ms=s["latency_mean_ms"], s_err_rms=s["s_err_rms"],
            swim_rms_px=s["swim_rms_px"])

    # -- blend modes against the exact analytic image
    for blend in ("nearest", "linear"):
        r = JITRenderer(lf, RenderConfig(blend=blend))
        wall = time_frames(r, frames_fast)
        errs = []
        for f in err_frames:
            img = drawn(r.render_frame(tl, f))
            errs.append(intensity_rmse(img, r.ideal_image(f, tl), r.view_mask()))
        row("blend", "mono", "scanline", "numba", wall, frames_fast,
            float(np.sqrt(np.mean(np.square(errs)))), "grey RMSE vs exact ideal image",
            blend=blend)
    return rows
