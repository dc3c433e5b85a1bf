"""Bench ``renderer.sequence``: the light-field sequence renderer's run time against its
content-time error, per content policy, numba against the numpy reference.

The sequence is the analytic :class:`~renderer_sim.lightfield.PlanesScene` whose textures
scroll at ``SCROLL_PX_S`` view pixels per second, sampled at 24 content frames per second
(film; 30 would be nearly commensurate with the display's 59.94 Hz): 24 frames of 64 views
of 256 × 256 (96 MiB; ``--quick``: 12 of 32 × 128 × 128).
The display is VGA at 59.94 Hz; the head sways (0.15 m at 0.5 Hz) at 0.5 m.

Rows: ``content_policy`` (frame, line, blend), ``kernel``, ``seconds`` (median wall time of the
timed frames), ``ms_per_frame``, ``realtime_factor``, ``error`` (grey RMSE against the exact
image of the scene at the true content time and eye, ``error_unit``), ``content_err_rms_ms`` /
``content_err_max_ms``, ``s_err_rms``, ``bitexact_vs_numpy``; a ``1-axis (one frame)`` row, the
1-axis renderer on content frame 0 (the baseline of speed); and ``latency_applies`` rows
(metrics only, 3000 frames, 50 ms injected): the viewpoint and content errors when the latency
delays the viewpoint, the content or both.
"""

from __future__ import annotations

import time
from typing import Any

import numpy as np

from latency_lab.bench.lightfield2 import IPD_M, time_frames
from latency_lab.pipeline import drawn
from renderer_sim import JITRenderer, PoseTimeline, RenderConfig, intensity_rmse
from renderer_sim.lightfield import LightFieldGeometry, PlanesScene
from renderer_sim.seq_render import SequenceRenderer, split_latency
from renderer_sim.sequence import LightFieldSequence

__all__ = ["SCROLL_PX_S", "bench_sequence", "scrolling_sequence", "sway_x"]

#: How fast the scene's textures scroll, view pixels per second.
SCROLL_PX_S = 120.0


def sway_x(seconds: float, *, latency_ns: int = 0, z_m: float = 0.5,
           rate_hz: int = 5000) -> PoseTimeline:
    """A sway across (0.15 m, 0.5 Hz), delayed by ``latency_ns`` (sample times earlier)."""
    n = int(seconds * rate_hz) + 1
    t = np.arange(n, dtype=np.int64) * 1_000_000_000 // rate_hz
    ts = t - latency_ns
    c = np.column_stack([0.15 * np.sin(2 * np.pi * 0.5 * ts / 1e9), np.zeros(n),
                         np.full(n, z_m)])
    half = np.array([IPD_M / 2, 0.0, 0.0])
    return PoseTimeline(t, c - half, c + half, sample_t_ns=ts)


def scrolling_sequence(n_frames: int, n_views: int, size: int, *, fps: int = 24
                       ) -> LightFieldSequence:
    """The PlanesScene scrolling at :data:`SCROLL_PX_S`, sampled at ``fps`` (exact scene)."""
    g = LightFieldGeometry(n_views=n_views, width_px=size, height_px=size,
                           pixel_pitch_m=0.3 / size, camera_spacing_m=0.64 / n_views)
    planes = PlanesScene(g)

    def scene(s: Any, x: Any, y: Any, t_s: Any) -> np.ndarray:
        return planes(s, np.asarray(x, np.float64) - SCROLL_PX_S * np.asarray(t_s), y)

    data = np.empty((n_frames, n_views, size, size), dtype=np.uint8)
    x = np.arange(size)[None, :]
    y = np.arange(size)[:, None]
    for f in range(n_frames):
        for k in range(n_views):
            data[f, k] = np.rint(scene(np.float64(k), x, y, f / fps))
    return LightFieldSequence(data, g, fps=fps, scene=scene, name="scrolling planes")


def bench_sequence(*, quick: bool = False, repeat: int = 3,
                   shape: tuple[int, int, int] | None = None, n_metrics: int | None = None
                   ) -> list[dict[str, Any]]:
    """The rows (module notes); ``shape`` (frames, views, size) and ``n_metrics`` (frames of
    the metrics-only rows) override the defaults."""
    nf, nv, size = shape or ((12, 32, 128) if quick else (24, 64, 256))
    seq = scrolling_sequence(nf, nv, size)
    n_fast, n_slow = (20, 2) if quick else (120, 6)
    err_frames = list(range(40, 44) if quick else range(40, 52))
    tl = sway_x((200 + n_fast) / 59.94 + 1)
    frame_s = RenderConfig().mode.frame_ns / 1e9
    label = f"{nf}x{nv}x{size}x{size}"
    rows: list[dict[str, Any]] = []

    ideal = SequenceRenderer(seq, RenderConfig(kernel="numpy"))

    def measure(r: JITRenderer, policy: str, kernel: str, n: int) -> dict[str, Any]:
        wall = time_frames(r, tl, n, repeat)
        errs, imgs, summ = [], [], []
        for f in err_frames:
            res = r.render_frame(tl, f)
            img = drawn(res).copy()
            imgs.append(img)
            summ.append(res.summary)
            errs.append(intensity_rmse(img, ideal.ideal_image(f, tl), ideal.view_mask()))

        def rms(k: str) -> float | None:
            return float(np.sqrt(np.mean([s[k] ** 2 for s in summ]))) if k in summ[0] else None

        row = {"sequence": label if isinstance(r, SequenceRenderer) else "1-axis (one frame)",
               "content_policy": policy, "kernel": kernel, "seconds": round(wall, 6),
               "ms_per_frame": round(1e3 * wall / n, 3),
               "realtime_factor": round(n * frame_s / wall, 2),
               "error": float(np.sqrt(np.mean(np.square(errs)))),
               "error_unit": "grey RMSE vs exact ideal image", "frames": n,
               "megabytes": round(seq.nbytes / 2**20, 1),
               "content_err_rms_ms": rms("content_err_rms_ms"),
               "content_err_max_ms": (max(s["content_err_max_ms"] for s in summ)
                                      if "content_err_max_ms" in summ[0] else None),
               "s_err_rms": rms("s_err_rms"), "_imgs": imgs}
        rows.append(row)
        return row

    for policy in ("frame", "line", "blend"):
        a = measure(SequenceRenderer(seq, RenderConfig(kernel="numba"), content_policy=policy),
                    policy, "numba", n_fast)
        b = measure(SequenceRenderer(seq, RenderConfig(kernel="numpy"), content_policy=policy),
                    policy, "numpy", n_slow)
        a["bitexact_vs_numpy"] = b["bitexact_vs_numpy"] = all(
            np.array_equal(x, y) for x, y in zip(a["_imgs"], b["_imgs"], strict=True))
    measure(JITRenderer(seq.frame(0), RenderConfig(kernel="numba")), "still", "numba", n_fast)
    # What a 50 ms latency costs where it applies (metrics only, no pixels).
    lat = 50_000_000
    n_met = n_metrics or (300 if quick else 3000)
    truth = sway_x((100 + n_met) / 59.94 + 1)
    for applies in ("viewpoint", "content", "both"):
        view_ns, content_ns = split_latency(lat, applies)
        r = SequenceRenderer(seq, RenderConfig(), content_policy="line",
                             content_latency_ns=content_ns)
        delayed = sway_x((100 + n_met) / 59.94 + 1, latency_ns=view_ns)
        t0 = time.perf_counter()
        met = r.metrics(delayed, range(100, 100 + n_met), truth=truth)
        wall = time.perf_counter() - t0
        rows.append({"sequence": label, "content_policy": "line", "kernel": "metrics-only",
                     "latency_applies": applies, "injected_latency_ms": lat / 1e6,
                     "seconds": round(wall, 6), "ms_per_frame": round(1e3 * wall / n_met, 4),
                     "realtime_factor": round(n_met * frame_s / wall, 2), "frames": n_met,
                     "content_err_rms_ms": float(np.sqrt(np.mean(met["content_err_rms_ms"]
                                                                 ** 2))),
                     "content_err_max_ms": float(met["content_err_max_ms"].max()),
                     "s_err_rms": float(np.sqrt(np.mean(met["s_err_rms"] ** 2))),
                     "swim_rms_px": float(np.sqrt(np.mean(met["swim_rms_px"] ** 2)))})
    for row in rows:
        row.pop("_imgs", None)
    return rows
