"""``mixed_reality.brdf``: Blinn-Phong against Cook-Torrance in the mixed-reality renderer.

One row per BRDF on the ``small`` preset, headless through EGL (llvmpipe on the CPU
machines): ``still-life`` as built in (every material Blinn-Phong) and ``still-life`` with its
ball, block and pillar made Cook-Torrance (a dielectric at roughness 0.3, a metal at 0.5, a
half-metal at 0.15): ``seconds`` per module (median over the modules measured, each timed
``repeat`` times), ``psnr_db`` of the module images against the ray-traced reference (its own
BRDF code, :mod:`~renderer_sim.mixed_reality.reference_brdf`), the shader ``variants`` it
compiled. The Cook-Torrance row also has the white furnace
(:mod:`~renderer_sim.mixed_reality.furnace`): ``furnace_max_albedo``, the largest
directional albedo of the specular lobe with F = 1 from the shader's GLSL over roughness
0.05-1 and views 0-89 degrees (at most 1: energy is conserved), and
``furnace_max_diff_vs_reference``, its largest difference from the reference's numpy.
"""

from __future__ import annotations

import copy
import math
from functools import partial
from typing import TYPE_CHECKING, Any

import numpy as np

from latency_lab.bench.mixed_reality import _on_gl, _time_modules
from renderer_sim.mixed_reality import ReferenceTracer, Renderer, get_display
from renderer_sim.mixed_reality.colour import psnr
from renderer_sim.mixed_reality.furnace import GLFurnace, reference_albedo
from renderer_sim.mixed_reality.scene import BUILTIN_SCENES, MRScene, parse_scene

if TYPE_CHECKING:
    import moderngl

__all__ = ["bench_brdf", "cook_torrance_still_life"]

Row = dict[str, Any]


def cook_torrance_still_life() -> MRScene:
    """``still-life`` with its ball, block and pillar Cook-Torrance."""
    d = copy.deepcopy(BUILTIN_SCENES["still-life"])
    d["name"] = "still-life-ct"
    d["materials"]["red"] = {"brdf": "cook-torrance", "albedo": [0.7, 0.12, 0.1],
                             "roughness": 0.3, "metallic": 0.0}
    d["materials"]["blue"] = {"brdf": "cook-torrance", "albedo": [0.9, 0.7, 0.3],
                              "roughness": 0.5, "metallic": 1.0}
    d["materials"]["white"] = {"brdf": "cook-torrance", "albedo": [0.8, 0.8, 0.78],
                               "roughness": 0.15, "metallic": 0.5}
    return parse_scene(d, source="still-life-ct")


def bench_brdf(*, quick: bool = False, repeat: int = 3) -> list[Row]:
    """``mixed_reality.brdf``: see the module notes."""
    return _on_gl(partial(_brdf, quick=quick, repeat=repeat))


def _brdf(ctx: moderngl.Context, *, quick: bool, repeat: int) -> list[Row]:
    display = get_display("small")
    modules = [0, 9] if quick else [0, 5, 9, 15]
    scenes = {"blinn-phong": parse_scene(BUILTIN_SCENES["still-life"], source="still-life"),
              "cook-torrance": cook_torrance_still_life()}
    rows = []
    for brdf, scene in scenes.items():
        ref = ReferenceTracer(scene, display)
        refs = np.stack([ref.module_image(display, k) for k in modules])
        with Renderer(scene, display, ctx=ctx) as r:
            seconds, imgs = _time_modules(r, modules, repeat)
            variants = sorted(r.stats.programs)
        row: Row = {"brdf": brdf, "scene": scene.name, "display": display.name,
                    "modules": modules, "seconds": seconds, "psnr_db": psnr(imgs, refs),
                    "variants": variants, "renderer": ctx.info.get("GL_RENDERER", "?")}
        if brdf == "cook-torrance":
            furnace = GLFurnace(ctx)
            try:
                worst, diff = 0.0, 0.0
                for rough in (0.05, 0.1, 0.2, 0.35, 0.5, 0.75, 1.0):
                    for deg in (0.0, 30.0, 60.0, 80.0, 89.0):
                        a = furnace.albedo(rough, math.radians(deg))
                        worst = max(worst, a)
                        diff = max(diff, abs(a - reference_albedo(rough, math.radians(deg))))
            finally:
                furnace.release()
            row["furnace_max_albedo"] = worst
            row["furnace_max_diff_vs_reference"] = diff
        rows.append(row)
    return rows
