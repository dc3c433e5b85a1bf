"""Bench ``renderer.vq``: vector-quantised 2-axis light fields (:mod:`renderer_sim.vq`), the
memory seed 001 lacked, against their error and speed.

The field is the analytic :class:`~renderer_sim.lightfield2.PlanesScene2` on 32 × 32 views
of 256 × 256 (64 MiB uncompressed, twice the paper's 32 MiB; ``--quick``: 8 × 16 of
128 × 128). Every codebook is trained on it (``train_s``) and drawn per scanline by the
numba kernel, decoding each fetched sample, under the x-y sway of
``renderer.lightfield_2axis``. The uncompressed field drawn the same way, in the same run, is
the baseline of both speed and error.

Rows: ``codebook`` (``none`` for the baseline, else ``K x BLOCK``), ``megabytes`` (what the
kernel reads: index and codebook), ``compression_ratio``, ``field_psnr_db`` (the decoded
field against the original), ``psnr_db`` (the frames against the uncompressed frames, over
the pixels that show the field), ``ms_per_frame`` and ``realtime_factor`` (the median of the
repeats), ``realtime_vs_uncompressed``, and ``goal_met``: within 32 MiB, at least 35 dB and
at least 10× real time.
"""

from __future__ import annotations

import time
from typing import Any

import numpy as np

from latency_lab.pipeline import drawn
from renderer_sim import RenderConfig
from renderer_sim.lightfield2 import LightFieldGeometry2, synthetic_lightfield2
from renderer_sim.simulator2 import JITRenderer2
from renderer_sim.vq import VQRenderer2, compress_lightfield

__all__ = ["GOAL_DB", "GOAL_MIB", "GOAL_REALTIME", "bench_vq"]

GOAL_MIB = 32.0
GOAL_DB = 35.0
GOAL_REALTIME = 10.0
CODEBOOKS = ((16, "2x2x2x2"), (64, "2x2x2x2"), (256, "2x2x2x2"), (256, "4x4"))


def _psnr(a: np.ndarray, b: np.ndarray) -> float:
    d = a.astype(np.float64) - b
    mse = float(np.mean(d * d))
    return float("inf") if mse == 0 else 10 * float(np.log10(255.0**2 / mse))


def bench_vq(*, quick: bool = False, repeat: int = 3,
             shape: tuple[int, int, int, int] | None = None) -> list[dict[str, Any]]:
    """The rows (module notes); ``shape`` (rows, cols, H, W) overrides the field's size."""
    from latency_lab.bench.lightfield2 import sway_xy, time_frames

    nr, nc, h, w = shape or ((8, 16, 128, 128) if quick else (32, 32, 256, 256))
    g = LightFieldGeometry2(n_rows=nr, n_cols=nc, width_px=w, height_px=h,
                            pixel_pitch_m=0.3 / w, camera_spacing_m=0.64 / nc,
                            row_spacing_m=0.32 / nr)
    lf = synthetic_lightfield2("planes", geometry=g)
    n = 20 if quick else 120
    err_frames = (40, 41) if quick else (40, 41, 42, 43)
    tl = sway_xy((200 + n) / 59.94 + 1)
    frame_s = RenderConfig().mode.frame_ns / 1e9
    cfg = RenderConfig(kernel="numba")

    base = JITRenderer2(lf, cfg)
    mask = base.view_mask()
    truth = [drawn(base.render_frame(tl, f)).copy() for f in err_frames]
    base_s = time_frames(base, tl, n, repeat)
    label = f"{nr}x{nc}x{h}x{w}"
    rows: list[dict[str, Any]] = [{
        "field": label, "codebook": "none", "megabytes": lf.data.nbytes / 2**20,
        "compression_ratio": 1.0, "field_psnr_db": float("inf"), "psnr_db": float("inf"),
        "train_s": 0.0, "ms_per_frame": 1e3 * base_s / n,
        "realtime_factor": n * frame_s / base_s, "realtime_vs_uncompressed": 1.0,
        "goal_met": None}]
    for k, block in CODEBOOKS[:3] if quick else CODEBOOKS:
        t0 = time.perf_counter()
        planes = compress_lightfield(lf, k, block=block)
        train_s = time.perf_counter() - t0
        r = VQRenderer2(lf, cfg, planes=planes)
        frames = [drawn(r.render_frame(tl, f)).copy() for f in err_frames]  # one buffer
        db = _psnr(np.stack([f[mask] for f in frames]), np.stack([f[mask] for f in truth]))
        sec = time_frames(r, tl, n, repeat)
        mib = r.vq_nbytes / 2**20
        rtf = n * frame_s / sec
        rows.append({
            "field": label, "codebook": f"{k} x {block}", "megabytes": mib,
            "compression_ratio": lf.data.nbytes / r.vq_nbytes,
            "field_psnr_db": 10 * float(np.log10(255.0**2 / planes[0].mse)),
            "psnr_db": db, "train_s": train_s, "ms_per_frame": 1e3 * sec / n,
            "realtime_factor": rtf, "realtime_vs_uncompressed": base_s / sec,
            "goal_met": bool(mib <= GOAL_MIB and db >= GOAL_DB and rtf >= GOAL_REALTIME)})
    return rows
