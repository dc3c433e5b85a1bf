"""``latency-lab bench --only mixed_reality.cameras``: several cameras blended into one
environment map (:mod:`renderer_sim.mixed_reality.camera_rig`), against the reference.

Museum-case on the small display with N = 1 (the display's own camera, today's pinhole
lookup), 2, 3 and 4 synthetic cameras (the display's, then cameras looking right, left and
up, 90° each), at the default cube size and at half of it. Rows: ``cameras``, ``cube_size``
(None for one camera), ``update_s`` (the median time to blend a new camera frame into the
cube and upload it), ``seconds_per_module`` (the median over repeats of two modules, a new
camera frame each time), ``psnr_db`` of those modules against the reference ray tracer (its
own per-camera lookup, no cube map), and ``renderer``.
"""

from __future__ import annotations

import copy
import statistics
import time
from typing import Any

import numpy as np

from renderer_sim.mixed_reality import ReferenceTracer, Renderer, get_display
from renderer_sim.mixed_reality.camera_rig import RIG_SIZE, CameraRig, open_rig
from renderer_sim.mixed_reality.colour import psnr
from renderer_sim.mixed_reality.gl import GLUnavailable, create_context
from renderer_sim.mixed_reality.scene import BUILTIN_SCENES, MRScene, parse_scene

__all__ = ["bench_cameras", "rig_scene"]

#: The extra cameras, in the order they are added: right, left, up.
EXTRA = ({"source": "synthetic:160x120", "direction": [1.0, 0.0, 0.6], "fov_deg": 90.0},
         {"source": "synthetic:160x120", "direction": [-1.0, 0.3, 0.6], "fov_deg": 90.0},
         {"source": "synthetic:160x120", "direction": [0.0, 1.0, 0.4], "up": [0.0, 0.0, -1.0],
          "fov_deg": 90.0})


def rig_scene(n: int) -> MRScene:
    """Museum-case with ``n`` cameras (1: the scene as it is)."""
    d = copy.deepcopy(BUILTIN_SCENES["museum-case"])
    if n > 1:
        cam = d.pop("camera")
        d["camera"] = {k: v for k, v in cam.items() if k != "source"}
        d["cameras"] = [{"source": cam["source"], "fov_deg": cam["fov_deg"]},
                        *EXTRA[:n - 1]]
    return parse_scene(d, source=f"museum-case with {n} camera{'s' if n > 1 else ''}")


def bench_cameras(*, quick: bool = False, repeat: int = 3) -> list[dict[str, Any]]:
    try:
        ctx = create_context()
    except GLUnavailable as e:
        return [{"skipped": str(e)}]
    display = get_display("small")
    modules = [3, 12]
    rows: list[dict[str, Any]] = []
    try:
        for n in (1, 3) if quick else (1, 2, 3, 4):
            scene = rig_scene(n)
            for size in ((None,) if n == 1 else (RIG_SIZE,) if quick
                         else (RIG_SIZE, RIG_SIZE // 2)):
                rig: CameraRig | None = None if size is None else open_rig(scene.camera.rig,
                                                                           size)
                try:
                    with Renderer(scene, display, ctx=ctx, camera=rig) as r:
                        imgs = r.render(modules=modules)  # warm: compile, plans, upload
                        times, ups = [], []
                        for i in range(max(1, repeat)):
                            t = (i + 1) / 30
                            t0 = time.perf_counter()
                            if rig is not None:
                                r.camera_tex = rig.upload(ctx, r.camera_tex, t)
                                ups.append(time.perf_counter() - t0)
                            r.render(t_s=t, modules=modules)
                            times.append((time.perf_counter() - t0) / len(modules))
                        renderer = ctx.info.get("GL_RENDERER", "?")
                    ref = ReferenceTracer(scene, display)
                    try:
                        want = np.stack([ref.module_image(display, k) for k in modules])
                    finally:
                        ref.close()
                finally:
                    if rig is not None:
                        rig.close()
                rows.append({"scene": "museum-case", "cameras": n, "cube_size": size,
                             "update_s": statistics.median(ups) if ups else None,
                             "seconds_per_module": statistics.median(times),
                             "psnr_db": psnr(imgs, want), "renderer": renderer})
    finally:
        ctx.release()
    return rows
