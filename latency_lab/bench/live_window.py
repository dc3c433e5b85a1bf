"""``live.window_in_place``: a live window's frame drawn in place by the GL kernel against
drawn, read back and uploaded again, in the same run.

A real window (pyglet + moderngl, vsync off) shows 640x480 frames of the paper's
128x512x512 light field (a sway, 0.45 m from the screen, every line redrawn): ``in_place``
is :meth:`renderer_sim.live.LiveRenderer.draw_now` with the GL kernel made in the window's
context (it draws into the window's frame target and shows it), ``readback`` the same GL
kernel in a context of its own, whose frame is read back to the CPU and uploaded into the
window. Fields: ``in_place_ms_per_frame`` and ``readback_ms_per_frame`` (medians of
``repeat`` blocks of 40 frames, alternating, the first block of each dropped), their
``ratio``, ``gl_renderer`` and the per-block samples. The window needs an X display: run
it as ``xvfb-run latency-lab bench --only live.window_in_place`` on a machine without one;
with none the row says so in ``error``. It runs in a child process: a process that has made
a headless EGL context (``live.gl_kernel``) cannot then make a window's.
"""

from __future__ import annotations

import json
import os
import subprocess
import sys
from typing import Any

__all__ = ["bench_window_in_place"]


def _measure(blocks: int) -> dict[str, Any]:
    """Run in the child (see the module notes)."""
    import statistics
    import time

    import numpy as np

    from latency_lab.pipeline import default_lightfield
    from renderer_sim import JITRenderer, RenderConfig
    from renderer_sim.live import LiveRenderer, PoseBuffer
    from renderer_sim.window import Window

    lf = default_lightfield()
    buf = PoseBuffer()
    t = np.arange(0, 20_000_000_000, 200_000, dtype=np.int64)
    x = 0.12 * np.sin(2 * np.pi * 0.7 * t / 1e9)
    c = np.column_stack([x, np.zeros_like(x), np.full_like(x, 0.45)])
    buf.push(t, c - np.array([0.03, 0, 0]), c + np.array([0.03, 0, 0]))
    win = Window(640, 480, vsync=False, title="latency-lab-bench")
    try:
        cfg = RenderConfig(kernel="gl", reuse_lines=False)
        runs = {"in_place": LiveRenderer(JITRenderer(lf, cfg, gl_ctx=win.gl_context), win),
                "readback": LiveRenderer(JITRenderer(lf, cfg), win)}
        if not runs["in_place"].draws_in_place or runs["readback"].draws_in_place:
            raise RuntimeError("live.window_in_place: the two paths are not the ones measured")
        ms: dict[str, list[float]] = {k: [] for k in runs}
        f = 10
        for block in range(blocks + 1):
            for name, live in runs.items():
                t0 = time.perf_counter()
                for _ in range(40):
                    f += 1
                    live.draw_now(buf, f)
                if block:
                    ms[name].append((time.perf_counter() - t0) / 40 * 1e3)
        med = {k: statistics.median(v) for k, v in ms.items()}
        return {"in_place_ms_per_frame": round(med["in_place"], 3),
                "readback_ms_per_frame": round(med["readback"], 3),
                "ratio": round(med["in_place"] / med["readback"], 3),
                "gl_renderer": win.gl_renderer, "blocks": blocks,
                "in_place_samples": [round(v, 3) for v in ms["in_place"]],
                "readback_samples": [round(v, 3) for v in ms["readback"]]}
    finally:
        win.close()


def bench_window_in_place(quick: bool = False, repeat: int = 5) -> list[dict[str, Any]]:
    """The ``live.window_in_place`` row (see the module notes)."""
    row: dict[str, Any] = {"name": "live.window_in_place", "width": 640, "height": 480}
    if not os.environ.get("DISPLAY"):
        row["error"] = ("no X display (DISPLAY is not set): run under xvfb-run, or on a "
                        "machine with a display")
        return [row]
    blocks = max(2, repeat if not quick else 2)
    code = ("import json; from latency_lab.bench.live_window import _measure; "
            f"print(json.dumps(_measure({blocks})))")
    p = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                       timeout=600, check=False)
    if p.returncode != 0:
        tail = (p.stderr.strip().splitlines() or ["no output"])[-1]
        row["error"] = f"the measuring child exited {p.returncode}: {tail}"
        return [row]
    row.update(json.loads(p.stdout.strip().splitlines()[-1]))
    return [row]
