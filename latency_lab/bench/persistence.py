"""``renderer.persistence``: the display-response stage (:mod:`renderer_sim.persistence`),
run time against error.

The workload is the renderer bench's: 640x480 VGA frames of the paper's 128x512x512 light
field, per-scanline latch, a 0.15 m, 0.5 Hz sway, 0.5 m from the screen. For each response
(``crt:1.5``, ``hold``, ``hold:4,6``, ``strobe:0.25``) and each number of quadrature samples
(8, 32, 96 -- the default -- and 384), a row gives ``ms_per_frame`` (the stage alone, the
median over the repeats of 10 frames) and ``max_error_px``: the largest difference, over
every line of the frames, of the perceived error from the same stage at 4096 samples (the
reference of the row). ``realtime_factor`` is the refresh period over ``ms_per_frame``;
``persist_error_rms_px``, ``persist_blur_rms_px`` and ``persist_delay_ms`` are the figures at
the reference, with the frames' own ``swim_rms_px`` (the impulse response's) beside them.
"""

from __future__ import annotations

import statistics
import time
from typing import Any

import numpy as np

from latency_lab.bench.renderer import sway_timeline
from latency_lab.pipeline import default_lightfield
from renderer_sim import JITRenderer, RenderConfig
from renderer_sim.persistence import parse_response, perceived

__all__ = ["RESPONSES", "SAMPLES", "bench_persistence"]

RESPONSES = ("crt:1.5", "hold", "hold:4,6", "strobe:0.25")
SAMPLES = (8, 32, 96, 384)
REFERENCE_SAMPLES = 4096


def bench_persistence(quick: bool = False, repeat: int = 5) -> list[dict[str, Any]]:
    cfg = RenderConfig(kernel="numpy")
    r = JITRenderer(default_lightfield(), cfg)
    tl = sway_timeline(1.0)
    frames = range(20, 24 if quick else 30)
    logs = [r.render_frame(tl, f, metrics_only=True).log for f in frames]
    pitch = r.lf.geometry.pixel_pitch_m
    swim = float(np.sqrt(np.mean(np.concatenate([lg.swim_px for lg in logs]) ** 2)))
    period_ms = cfg.mode.frame_ns / 1e6
    rows = []
    for spec in RESPONSES:
        resp = parse_response(spec)
        ref = [perceived(lg, tl, cfg, pitch, resp, samples=REFERENCE_SAMPLES) for lg in logs]
        ref_err = np.concatenate([p.error_px for p in ref])
        for k in SAMPLES:
            times = []
            for _ in range(max(1, repeat)):
                t0 = time.perf_counter()
                got = [perceived(lg, tl, cfg, pitch, resp, samples=k) for lg in logs]
                times.append((time.perf_counter() - t0) * 1e3 / len(logs))
            ms = statistics.median(times)
            err = np.concatenate([p.error_px for p in got])
            rows.append({
                "name": "renderer.persistence", "response": spec, "samples": k,
                "ms_per_frame": round(ms, 3), "realtime_factor": round(period_ms / ms, 1),
                "max_error_px": float(np.abs(err - ref_err).max()),
                "reference_samples": REFERENCE_SAMPLES,
                "persist_error_rms_px": float(np.sqrt(np.mean(ref_err ** 2))),
                "persist_blur_rms_px": float(np.sqrt(np.mean(np.concatenate(
                    [p.blur_px for p in ref]) ** 2))),
                "persist_delay_ms": ref[0].delay_ms, "swim_rms_px": swim,
                "frames": len(logs)})
    return rows
