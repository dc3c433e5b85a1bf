"""``latency-lab bench --only mixed_reality.observer_view``: what an eye on the observer line
sees of the display, against what a pinhole eye at the same place sees of the scene.

For each display preset, built-in scene and eye position ``eye_x`` (metres on the observer
line, inside the zone that sees the whole screen), the modules that the view uses are
rendered in GL (:func:`~renderer_sim.mixed_reality.outputs.modules_seen`) and put together
as the eye sees them (:func:`~renderer_sim.mixed_reality.outputs.observer_view`): the nearest
module per column (``nearest``) and blended over the screen's diffusion profile (``blend``).
The truth is the reference ray tracer's image of a pinhole eye through every screen pixel
(:func:`~renderer_sim.mixed_reality.outputs.eye_rays`,
:meth:`~renderer_sim.mixed_reality.reference.ReferenceTracer.shade`): independent of the
shader and of the module images. ``psnr_db`` and ``edge_error_px`` compare the two. What is
left is the display's own horizontal-parallax error: each column shows the ray of a module
whose origin on the observer line is up to half a module spacing from the eye, which a point
off the screen plane shows as a shift. The goal is at least 35 dB on the ``large`` preset
(about 0.044 m between neighbouring rays on the observer line); the ``small`` preset's 16
modules (0.18 m apart) cannot reach it and are there for contrast.
"""

from __future__ import annotations

import time
from typing import TYPE_CHECKING, Any

import numpy as np

from renderer_sim.mixed_reality import ReferenceTracer, Renderer, get_display, load_scene
from renderer_sim.mixed_reality.colour import psnr
from renderer_sim.mixed_reality.gl import GLUnavailable, create_context
from renderer_sim.mixed_reality.imagemetrics import edge_error_px
from renderer_sim.mixed_reality.outputs import eye_rays, modules_seen, observer_view

if TYPE_CHECKING:
    import moderngl

__all__ = ["GOAL_DB", "bench_observer_view", "eye_image"]

Row = dict[str, Any]

#: The goal on the large preset, dB against a pinhole eye.
GOAL_DB = 35.0
#: Eye positions (m on the observer line): the centre, off a ray, and towards the zone's edge.
EYES = {"small": (0.0, 0.05, 0.3), "large": (0.0, 0.05, 0.3, 0.6)}
SCENES = ("museum-case", "still-life", "plain")


def eye_image(tracer: ReferenceTracer, display: Any, eye_x: float) -> np.ndarray:
    """The reference's (H, W, 3) uint8 image of a pinhole eye at ``eye_x`` through every
    screen pixel."""
    o, d = eye_rays(display, eye_x)
    return tracer.encode(tracer.shade(o, d)).reshape(display.module_h, display.module_w, 3)


def bench_observer_view(*, quick: bool = False, repeat: int = 1,
                        displays: tuple[str, ...] = ("small", "large")) -> list[Row]:
    del repeat  # one render per view: the figure is an error, not a time
    try:
        ctx = create_context()
    except GLUnavailable as e:
        return [{"skipped": str(e)}]
    try:
        return _rows(ctx, quick=quick, displays=displays)
    finally:
        ctx.release()


def _rows(ctx: moderngl.Context, *, quick: bool, displays: tuple[str, ...]) -> list[Row]:
    rows: list[Row] = []
    for dname in displays:
        display = get_display(dname)
        eyes = EYES[dname][1:2] if quick else EYES[dname]
        for sname in SCENES[:1] if quick else SCENES:
            scene = load_scene(sname)
            tracer = ReferenceTracer(scene, display)
            try:
                with Renderer(scene, display, ctx=ctx) as r:
                    for x in eyes:
                        need = modules_seen(display, x, blend=True)
                        t0 = time.perf_counter()
                        imgs = np.zeros((display.n_modules, display.module_h,
                                         display.module_w, 3), np.uint8)
                        imgs[need] = r.render(modules=need)
                        render_s = time.perf_counter() - t0
                        truth = eye_image(tracer, display, x)
                        for mode in ("nearest", "blend"):
                            view = observer_view(display, imgs, x, blend=mode == "blend")
                            db = psnr(view, truth)
                            rows.append({
                                "display": dname, "scene": sname, "eye_x_m": x, "view": mode,
                                "modules_rendered": len(need), "render_s": render_s,
                                "psnr_db": db, "edge_error_px": edge_error_px(view, truth),
                                "goal_db": GOAL_DB if dname == "large" else None,
                                "goal_met": bool(db >= GOAL_DB) if dname == "large" else None,
                                "renderer": ctx.info.get("GL_RENDERER", "?")})
            finally:
                tracer.close()
    return rows
