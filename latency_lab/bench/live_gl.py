"""``live.gl_kernel``: the GLSL pixel kernel (:mod:`renderer_sim.gl_kernel`) on this GL.

One row: ``gl_renderer`` (the context's GL_RENDERER: llvmpipe on a machine without a GPU),
``bitexact_vs_numpy`` (the GL frames of a real mono and a real line-stereo 640x480 frame of
the paper's 128x512x512 light field equal the numpy reference's, pixels and clamped counts),
and ``ms_per_frame_mono`` / ``ms_per_frame_stereo``: the median over the repeats of uploading
the frame's latch table, drawing it and ``ctx.finish()`` (the read-back that the offline paths
add is ``ms_readback``, a window draws without it). ``numba_ms_per_frame_mono`` is the numba
kernel on the same frame in the same run, for scale. ``goal_ms`` is the issue's: 4 ms a frame
on llvmpipe (0.2 ms on a GPU). ``lp_num_threads`` is ``LP_NUM_THREADS`` as the run saw it
(unset: llvmpipe uses every core; it changed nothing measurable on the 2-core machine, idle or
with one busy core), ``lightfield_texture_mib`` the light field's size on the GPU (stored as
view pairs, twice the light field's bytes). Where no GL context can be made the row says so in
``error`` and has no timings.
"""

from __future__ import annotations

import os
import statistics
import time
from typing import Any, Literal

import numpy as np

from latency_lab.pipeline import default_lightfield
from renderer_sim import JITRenderer, PoseTimeline, RenderConfig, SetupError, kernels

__all__ = ["bench_gl_kernel"]


def _frame(stereo: Literal["line"] | None) -> tuple[JITRenderer, dict[str, Any]]:
    """A real frame's latch table: the head sways 0.15 m at 0.5 Hz, 0.5 m from the screen."""
    t = np.arange(0, 400_000_000, 200_000, dtype=np.int64)
    x = 0.15 * np.sin(2 * np.pi * 0.5 * t / 1e9)
    left = np.column_stack([x - 0.032, np.zeros(t.size), np.full(t.size, 0.5)])
    tl = PoseTimeline(t, left, left + [0.064, 0.0, 0.0])
    r = JITRenderer(default_lightfield(), RenderConfig(kernel="numpy", stereo=stereo))
    f = 7
    tab = r.line_table(tl, np.array([f]))
    eye = r.line_eyes(f)
    chan = np.where(eye == 1, 1, 0).astype(np.int64) if stereo else np.zeros(eye.size, np.int64)
    fx = r.config.fixed
    assert fx is not None
    args = {"lines_y": r.lines, "rows": r.rows, "s0": tab.s0_fx[0], "ds": tab.ds_fx[0],
            "chan": chan, "x_off": r.x_off, "xa": r.xa, "xb": r.xb,
            "frac_bits": fx.frac_bits, "weight_bits": fx.weight_bits, "nearest": False}
    return r, args


def _median_ms(fn: Any, repeat: int) -> float:
    ts = []
    for _ in range(repeat):
        t0 = time.perf_counter()
        fn()
        ts.append((time.perf_counter() - t0) * 1e3)
    return statistics.median(ts)


def bench_gl_kernel(quick: bool = False, repeat: int = 5) -> list[dict[str, Any]]:
    """The ``live.gl_kernel`` row (see the module notes)."""
    from renderer_sim.gl_kernel import GLKernel, shared_context

    row: dict[str, Any] = {"name": "live.gl_kernel", "goal_ms": 4.0, "width": 640,
                           "height": 480}
    try:
        ctx = shared_context()
    except SetupError as e:
        row["error"] = str(e)
        return [row]
    row["gl_renderer"] = ctx.info.get("GL_RENDERER", "")
    row["lp_num_threads"] = os.environ.get("LP_NUM_THREADS", "unset")
    n_rep = max(3, repeat if quick else 4 * repeat)
    exact = True
    k = None
    try:
        frames: tuple[tuple[str, Literal["line"] | None], ...] = (("mono", None),
                                                                  ("stereo", "line"))
        for label, stereo in frames:
            r, a = _frame(stereo)
            if k is None:
                k = GLKernel(r._planes[0], ctx)
                row["lightfield_texture_mib"] = round(2 * r._planes[0].nbytes / 2**20, 1)
            shape = (r.shape[0], r.shape[1], r.channels)
            ref = np.zeros(shape, np.uint8)
            want = kernels.render_lines_fixed(r._planes[0], ref, kernel="numpy", **a)
            got = np.zeros(shape, np.uint8)
            counts = k.draw_lines(got, **a)
            exact = exact and bool(np.array_equal(got, ref) and np.array_equal(counts, want))

            def draw(k: Any = k, a: dict[str, Any] = a) -> None:
                k.render(**a)
                k.finish()

            draw()
            row[f"ms_per_frame_{label}"] = round(_median_ms(draw, n_rep), 3)
            if stereo is None:
                row["ms_readback"] = round(_median_ms(k.read, n_rep), 3)
                if kernels.HAVE_NUMBA:
                    out = np.zeros(shape, np.uint8)
                    kernels.render_lines_fixed(r._planes[0], out, kernel="numba", **a)

                    def cpu(lf: np.ndarray = r._planes[0], out: np.ndarray = out,
                            a: dict[str, Any] = a) -> None:
                        kernels.render_lines_fixed(lf, out, kernel="numba", **a)

                    row["numba_ms_per_frame_mono"] = round(_median_ms(cpu, n_rep), 3)
    finally:
        if k is not None:
            k.release()
    row["bitexact_vs_numpy"] = exact
    row["repeats"] = n_rep
    return [row]
