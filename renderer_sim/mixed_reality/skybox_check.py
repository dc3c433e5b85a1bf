"""The skybox's two modes against the reference, in the case that tells them apart: a
checker probe seen in observer views.

:func:`checker_probe` writes a cube map (``.npy``) of a latitude-longitude checker, whose
sharp edges show where an environment lands; :func:`checker_scene` puts it behind a small
matte ball as a skybox in either mode. :func:`compare_skybox_modes` renders that scene's
module images in each mode, composes observer views for eyes on the observer line
(:func:`~renderer_sim.mixed_reality.outputs.observer_view`, each screen column from the
module whose ray lands nearest the eye), and scores them against the reference seen by a
pinhole eye at the same place (:func:`eye_reference`: the ray tracer along the rays from the
eye through each screen pixel, :func:`~renderer_sim.mixed_reality.outputs.eye_rays`, the
skybox drawn the same mode's way), with PSNR and the edge
position error (:func:`~renderer_sim.mixed_reality.imagemetrics.edge_error_px`). The module
images are scored against the reference's module images too, so that each mode is also
checked against its own ray-traced version.
"""

from __future__ import annotations

import os
import time
from typing import TYPE_CHECKING, Any

import numpy as np

from renderer_sim.mixed_reality.colour import psnr
from renderer_sim.mixed_reality.environment import face_directions, save_probe
from renderer_sim.mixed_reality.hpo import HPODisplay
from renderer_sim.mixed_reality.imagemetrics import edge_error_px
from renderer_sim.mixed_reality.outputs import eye_rays, observer_view
from renderer_sim.mixed_reality.raster import Renderer
from renderer_sim.mixed_reality.reference import ReferenceTracer
from renderer_sim.mixed_reality.scene import MRScene, parse_scene
from renderer_sim.mixed_reality.skybox import SKYBOX_MODES

if TYPE_CHECKING:
    import moderngl

__all__ = ["CHECKER_PROBE_FILE", "checker_probe", "checker_scene", "compare_skybox_modes",
           "default_eyes", "eye_reference"]

#: The file :func:`checker_probe` writes, in its folder.
CHECKER_PROBE_FILE = "checker-probe.npy"


def checker_probe(path: str | os.PathLike[str], *, cell_deg: float = 4.0, size: int = 128,
                  bright: float = 1.0, dark: float = 0.05) -> str:
    """Write a cube map of a checker in longitude (about y, 0 towards -z) and latitude,
    ``cell_deg`` squares of linear radiance ``bright`` and ``dark``; return the path."""
    d = face_directions(size).astype(np.float64)
    lon = np.degrees(np.arctan2(d[..., 0], -d[..., 2]))
    lat = np.degrees(np.arcsin(np.clip(d[..., 1], -1.0, 1.0)))
    odd = (np.floor(lon / cell_deg) + np.floor(lat / cell_deg)) % 2 == 1
    faces = np.where(odd[..., None], bright, dark) * np.ones(3)
    save_probe(path, faces.astype(np.float32))
    return os.fspath(path)


def checker_scene(probe_path: str, mode: str) -> MRScene:
    """A small matte ball in front of the checker probe's skybox, drawn ``mode``'s way."""
    return parse_scene({
        "name": f"checker-skybox-{mode}", "ambient": [0.5, 0.5, 0.5],
        "environment": {"probe": probe_path, "intensity": 1.0, "skybox": True,
                        "skybox_mode": mode},
        "materials": {"m": {"albedo": [0.6, 0.3, 0.2], "specular": 0.0}},
        "objects": [{"name": "ball", "mesh": "sphere", "params": {"radius": 0.012},
                     "material": "m", "position": [0.07, -0.05, -0.02]}],
    }, source=f"checker skybox ({mode})")


def default_eyes(display: HPODisplay, n: int = 5) -> list[float]:
    """``n`` eye positions spread over the inner part of the zone from which the whole screen
    is seen (or of the viewing zone where there is none)."""
    zone = display.full_view_zone_m() or display.viewing_zone_m()
    lo, hi = zone
    pad = 0.1 * (hi - lo)
    return [float(x) for x in np.linspace(lo + pad, hi - pad, n)]


def eye_reference(tracer: ReferenceTracer, display: HPODisplay, eye_x: float) -> np.ndarray:
    """What a pinhole eye at ``eye_x`` on the observer line sees through each module pixel's
    screen point, ray-traced: (H, W, 3) uint8, row 0 at the top."""
    o, d = eye_rays(display, eye_x)
    return tracer.encode(tracer.shade(o, d)).reshape(display.module_h, display.module_w, 3)


def compare_skybox_modes(display: HPODisplay, folder: str | os.PathLike[str], *,
                         ctx: moderngl.Context | None = None, eyes: list[float] | None = None,
                         modules: list[int] | None = None, cell_deg: float = 4.0
                         ) -> dict[str, Any]:
    """Both modes in the checker-probe case (see the module notes). Returns per mode
    (``geometry``, ``lookup``): ``observer_psnr_db`` and ``observer_edge_error_px`` of the
    observer views against the pinhole eye, ``module_psnr_db`` and ``module_edge_error_px``
    of ``modules`` (default: four spread over the display) against the reference's module
    images, and ``seconds_per_module``; plus the ``eyes`` and ``modules`` used."""
    probe = checker_probe(os.path.join(os.fspath(folder), CHECKER_PROBE_FILE),
                          cell_deg=cell_deg)
    eyes = default_eyes(display) if eyes is None else [float(x) for x in eyes]
    n = display.n_modules
    check = sorted({0, n // 3, (2 * n) // 3, n - 1}) if modules is None else list(modules)
    out: dict[str, Any] = {"eyes_m": eyes, "modules": check, "cell_deg": cell_deg}
    for mode in SKYBOX_MODES:
        scene = checker_scene(probe, mode)
        with Renderer(scene, display, ctx=ctx) as r:
            r.render_module(0)  # warm up
            t0 = time.perf_counter()
            imgs = r.render()
            sec = (time.perf_counter() - t0) / n
        tracer = ReferenceTracer(scene, display)
        try:
            views = np.stack([observer_view(display, imgs, x) for x in eyes])
            truth = np.stack([eye_reference(tracer, display, x) for x in eyes])
            refs = np.stack([tracer.module_image(display, k) for k in check])
        finally:
            tracer.close()
        out[mode] = {"observer_psnr_db": psnr(views, truth),
                     "observer_edge_error_px": edge_error_px(views, truth),
                     "module_psnr_db": psnr(imgs[check], refs),
                     "module_edge_error_px": edge_error_px(imgs[check], refs),
                     "seconds_per_module": sec}
    return out
