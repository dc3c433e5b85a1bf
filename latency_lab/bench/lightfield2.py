"""Bench ``renderer.lightfield_2axis``: the 2-axis (vertical-parallax) JIT renderer's run time
against its error, numba against the numpy reference.

The field is the analytic :class:`~renderer_sim.lightfield2.PlanesScene2` sampled on 16 rows ×
32 columns of 256 × 256 views: the paper's 32 MiB (128 × 512 × 512) as a 2-axis grid
(``--quick``: 8 × 16 of 128 × 128). The head sways in x and y (0.15 m at 0.5 Hz across,
0.08 m at 0.7 Hz up and down) at 0.5 m, no injected latency: each row's error is its own.

Rows: ``field`` (``rows x cols x H x W``; ``one row``, the field's middle row alone: the
vertical parallax left out; ``1-axis (one row)``, that row drawn by today's 1-axis renderer,
the baseline of speed), ``stereo``, ``policy``, ``kernel``, ``seconds`` (median wall time of
the timed frames), ``ms_per_frame``, ``realtime_factor``, ``error`` (grey RMSE against the exact
2-axis analytic image for the true eye at every pixel's photon time, ``error_unit``; with one
row it includes the missing vertical parallax), the registration
error in both axes (``s_err_rms``, ``t_err_rms``, views) and the swim (``swim_rms_px``,
``swim_v_rms_px``), and ``bitexact_vs_numpy`` on the kernel rows (the GL kernel's row, where
moderngl and a GL 3.3 context exist, against numpy's frames; else a row with ``skipped``).
The ``metrics-only`` row times :meth:`JITRenderer2.metrics` (no pixels) over 3000 frames; its
``error`` is the vertical registration error ``t_err_rms``.
"""

from __future__ import annotations

import statistics
import time
from typing import Any

import numpy as np

from latency_lab.pipeline import drawn
from renderer_sim import (
    JITRenderer,
    LightField,
    PoseTimeline,
    RenderConfig,
    RendererError,
    intensity_rmse,
)
from renderer_sim.lightfield2 import LightField2, LightFieldGeometry2, synthetic_lightfield2
from renderer_sim.simulator2 import JITRenderer2

__all__ = ["bench_lightfield_2axis", "sway_xy", "time_frames"]

IPD_M = 0.063


def sway_xy(seconds: float, *, z_m: float = 0.5, rate_hz: int = 5000) -> PoseTimeline:
    """A sway across (0.15 m, 0.5 Hz) and up and down (0.08 m, 0.7 Hz), integer ns."""
    n = int(seconds * rate_hz) + 1
    t = np.arange(n, dtype=np.int64) * 1_000_000_000 // rate_hz
    ts = t / 1e9
    c = np.column_stack([0.15 * np.sin(2 * np.pi * 0.5 * ts),
                         0.08 * np.sin(2 * np.pi * 0.7 * ts), np.full(n, z_m)])
    half = np.array([IPD_M / 2, 0.0, 0.0])
    return PoseTimeline(t, c - half, c + half)


def time_frames(r: Any, timeline: PoseTimeline, n: int, repeat: int) -> float:
    """Median wall seconds of ``repeat`` runs of frames 100 .. 100 + n of ``r`` (any JIT
    renderer), after five warm-up frames (compile, allocate, start threads)."""
    for f in range(95, 100):
        r.render_frame(timeline, f)
    times = []
    for _ in range(max(1, repeat)):
        t0 = time.perf_counter()
        for f in range(100, 100 + n):
            r.render_frame(timeline, f)
        times.append(time.perf_counter() - t0)
    return statistics.median(times)


def _middle_row(lf: LightField2) -> LightField2:
    """The field's middle camera row alone, where it is (no vertical parallax)."""
    g = lf.geometry
    mid = g.n_rows // 2
    g1 = LightFieldGeometry2(n_rows=1, n_cols=g.n_cols, width_px=g.width_px,
                             height_px=g.height_px, pixel_pitch_m=g.pixel_pitch_m,
                             capture_z_m=g.capture_z_m, camera_spacing_m=g.camera_spacing_m,
                             capture_x0_m=g.x0_m, capture_y0_m=float(g.camera_y_m(mid)),
                             screen_x_m=g.screen_x_m, screen_y_m=g.screen_y_m)
    return LightField2(np.ascontiguousarray(lf.data[mid:mid + 1]), g1, name="one row")


def bench_lightfield_2axis(*, quick: bool = False, repeat: int = 3,
                           shape: tuple[int, int, int, int] | None = None,
                           gl: bool = True) -> list[dict[str, Any]]:
    """The rows (module notes); ``shape`` (rows, cols, H, W) overrides the field's size;
    ``gl`` False leaves out the GL kernel's row."""
    nr, nc, h, w = shape or ((8, 16, 128, 128) if quick else (16, 32, 256, 256))
    g = LightFieldGeometry2(n_rows=nr, n_cols=nc, width_px=w, height_px=h,
                            pixel_pitch_m=0.3 / w, camera_spacing_m=0.64 / nc,
                            row_spacing_m=0.32 / nr)
    lf = synthetic_lightfield2("planes", geometry=g)
    label = f"{nr}x{nc}x{h}x{w}"
    n_fast, n_slow = (20, 2) if quick else (120, 6)
    err_frames = [40, 41] if quick else [40, 41, 42, 43]
    tl = sway_xy((200 + n_fast) / 59.94 + 1)
    frame_s = RenderConfig().mode.frame_ns / 1e9
    rows: list[dict[str, Any]] = []

    ideal_r = {st: JITRenderer2(lf, RenderConfig(stereo=st)) for st in (None, "line")}

    def measure(field: LightField2 | LightField, name: str, cfg: RenderConfig, n: int
                ) -> dict[str, Any]:
        r = JITRenderer2(field, cfg) if isinstance(field, LightField2) else \
            JITRenderer(field, cfg)
        wall = time_frames(r, tl, n, repeat)
        ir = ideal_r[cfg.stereo]
        errs, imgs, summ = [], [], []
        for f in err_frames:
            res = r.render_frame(tl, f)
            img = drawn(res).copy()
            imgs.append(img)
            summ.append(res.summary)
            errs.append(intensity_rmse(img, ir.ideal_image(f, tl), ir.view_mask()))

        def rms(k: str) -> float | None:
            if k not in summ[0]:
                return None  # the 1-axis renderer has no t
            return float(np.sqrt(np.mean([s[k] ** 2 for s in summ])))

        row = {"field": name, "stereo": cfg.stereo or "mono", "policy": str(cfg.policy),
               "kernel": cfg.kernel, "seconds": round(wall, 6),
               "ms_per_frame": round(1e3 * wall / n, 3),
               "realtime_factor": round(n * frame_s / wall, 2),
               "error": float(np.sqrt(np.mean(np.square(errs)))),
               "error_unit": "grey RMSE vs exact ideal image", "frames": n,
               "megabytes": round(field.nbytes / 2**20, 1),
               "s_err_rms": rms("s_err_rms"), "t_err_rms": rms("t_err_rms"),
               "swim_rms_px": rms("swim_rms_px"), "swim_v_rms_px": rms("swim_v_rms_px"),
               "_imgs": imgs}
        rows.append(row)
        return row

    for stereo in (None, "line"):
        a = measure(lf, label, RenderConfig(stereo=stereo, kernel="numba"), n_fast)
        b = measure(lf, label, RenderConfig(stereo=stereo, kernel="numpy"), n_slow)
        same = all(np.array_equal(x, y) for x, y in zip(a["_imgs"], b["_imgs"], strict=True))
        a["bitexact_vs_numpy"] = b["bitexact_vs_numpy"] = same
        if stereo is None and gl:
            try:
                c = measure(lf, label, RenderConfig(kernel="gl"), n_fast)
            except (RendererError, RuntimeError) as e:  # no GL here: the row says why
                rows.append({"field": label, "stereo": "mono", "policy": "scanline",
                             "kernel": "gl", "skipped": f"{type(e).__name__}: {e}"})
            else:
                c["bitexact_vs_numpy"] = all(np.array_equal(x, y) for x, y in
                                             zip(c["_imgs"], b["_imgs"], strict=True))
    # metrics only: no pixels fetched, the vertical columns beside today's
    r = JITRenderer2(lf, RenderConfig())
    r.metrics(tl, range(10, 20))
    n_met = 300 if quick else 3000
    t0 = time.perf_counter()
    met = r.metrics(tl, range(100, 100 + n_met))
    wall = time.perf_counter() - t0
    rows.append({"field": label, "stereo": "mono", "policy": "scanline",
                 "kernel": "metrics-only", "seconds": round(wall, 6),
                 "ms_per_frame": round(1e3 * wall / n_met, 4),
                 "realtime_factor": round(n_met * frame_s / wall, 2),
                 "error": float(np.sqrt(np.mean(met["t_err_rms"] ** 2))),
                 "error_unit": "t view RMS vs true eye", "frames": n_met,
                 "s_err_rms": float(np.sqrt(np.mean(met["s_err_rms"] ** 2))),
                 "t_err_rms": float(np.sqrt(np.mean(met["t_err_rms"] ** 2))),
                 "swim_rms_px": float(np.sqrt(np.mean(met["swim_rms_px"] ** 2))),
                 "swim_v_rms_px": float(np.sqrt(np.mean(met["swim_v_rms_px"] ** 2))),
                 "_imgs": []})
    for policy in ("pixel", "frame:1"):
        measure(lf, label, RenderConfig(policy=policy), n_slow if policy == "pixel" else n_fast)
    one = _middle_row(lf)
    measure(one, "one row", RenderConfig(), n_fast)
    measure(one.row(0), "1-axis (one row)", RenderConfig(), n_fast)
    for row in rows:
        row.pop("_imgs", None)
    return rows
