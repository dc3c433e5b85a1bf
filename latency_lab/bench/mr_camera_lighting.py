"""``mixed_reality.camera_lighting``: K directional lights from the camera against the
environment integrated by Monte Carlo.

The ``plain`` scene lit only by the synthetic camera's room (its own light removed, ambient
0.01, exposure 3, ``camera.mix`` 1), on a 4-module display of 160 x 120 (modules 1 and 2),
headless through EGL (llvmpipe on the CPU machines). One row per K in 1, 4, 16, 64: the
median-cut lights (:class:`~renderer_sim.mixed_reality.camera_lighting.CameraLitRenderer`,
as many of them casting shadows as the texture units allow: ``n_shadowed``) against
:class:`~renderer_sim.mixed_reality.reference_mc.MonteCarloEnvironment` (``mc_samples``
directions, each with a shadow ray) at the same camera frame: ``psnr_db``;
``seconds_per_update``, the median time of a light update (the reflection map, the cut and
the smoothing) over ``repeat`` camera frames; ``seconds_per_module``, one module drawn after
an update (the shadow maps re-rendered included). The reference's time per module is in
``mc_seconds_per_module``.
"""

from __future__ import annotations

import copy
import statistics
import time
from functools import partial
from typing import TYPE_CHECKING, Any

import numpy as np

from latency_lab.bench.mixed_reality import _on_gl
from renderer_sim.mixed_reality.camera_lighting import CameraLitRenderer
from renderer_sim.mixed_reality.colour import psnr
from renderer_sim.mixed_reality.hpo import HPODisplay
from renderer_sim.mixed_reality.reference_mc import MonteCarloEnvironment
from renderer_sim.mixed_reality.scene import BUILTIN_SCENES, MRScene, parse_scene

if TYPE_CHECKING:
    import moderngl

__all__ = ["DISPLAY", "bench_camera_lighting", "camera_lit_plain"]

Row = dict[str, Any]

DISPLAY = HPODisplay("camera-lighting", 4, 160, 120, screen_w_m=0.2, screen_h_m=0.15,
                     module_z_m=0.3, module_span_m=0.48, observer_d_m=1.0, diffusion_deg=7.0)
KS = (1, 4, 16, 64)


def camera_lit_plain() -> MRScene:
    """``plain`` lit only by the camera (see the module notes)."""
    d = copy.deepcopy(BUILTIN_SCENES["plain"])
    d.update({"name": "plain-camera-lit", "lights": [], "ambient": [0.01, 0.01, 0.01],
              "exposure": 3.0, "camera": {"source": "synthetic", "mix": 1.0}})
    return parse_scene(d, source="plain-camera-lit")


def bench_camera_lighting(*, quick: bool = False, repeat: int = 3) -> list[Row]:
    """``mixed_reality.camera_lighting``: see the module notes."""
    return _on_gl(partial(_rows, quick=quick, repeat=repeat))


def _rows(ctx: moderngl.Context, *, quick: bool, repeat: int) -> list[Row]:
    scene = camera_lit_plain()
    modules = [1] if quick else [1, 2]
    n_mc = 256 if quick else 1024
    t_frame = 0.5
    mc = MonteCarloEnvironment(scene, DISPLAY, n_samples=n_mc)
    try:
        t0 = time.perf_counter()
        refs = np.stack([mc.module_image(DISPLAY, k, t_frame) for k in modules])
        mc_s = (time.perf_counter() - t0) / len(modules)
    finally:
        mc.close()
    rows = []
    for k in KS:
        r = CameraLitRenderer(scene, DISPLAY, k=k, ctx=ctx, smoothing=0.0)
        try:
            r.render_module(modules[0], 0.0)  # warm up: compile, first shadow pass
            updates, draws = [], []
            for i in range(max(1, repeat)):
                t = 0.1 * (i + 1)
                r.update_lights(t)
                updates.append(r.update_s)
                t0 = time.perf_counter()
                r.render_module(modules[0], t)
                draws.append(time.perf_counter() - t0)
            r.update_lights(t_frame)
            imgs = np.stack([r.render_module(m, t_frame) for m in modules])
            n_shadowed = sum(lt.shadows for lt in r.scene.lights)
        finally:
            r.release()
        rows.append({"k": k, "scene": scene.name, "display": DISPLAY.name, "modules": modules,
                     "psnr_db": psnr(imgs, refs), "seconds_per_update":
                     statistics.median(updates), "seconds_per_module": statistics.median(draws),
                     "n_shadowed": n_shadowed, "mc_samples": n_mc,
                     "mc_seconds_per_module": mc_s,
                     "renderer": ctx.info.get("GL_RENDERER", "?")})
    return rows
