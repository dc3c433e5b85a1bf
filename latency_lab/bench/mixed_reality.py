"""Benchmarks of the mixed-reality renderer (``latency-lab bench --only mixed_reality.*``).

All on the ``small`` preset, headless through EGL (llvmpipe on the CPU machines).

``mixed_reality.tessellation``
    For each built-in scene and each maximum edge length (``tessellation``, metres on the
    display, null for none): ``seconds`` per module (median over the modules measured),
    ``psnr_db`` of the module images against the ray-traced reference
    (:class:`~renderer_sim.mixed_reality.reference.ReferenceTracer`, the exact LUT rays
    through the untessellated scene) and ``geometric_error_px``, the largest distance between
    where the linear rasteriser puts a point of an edge and where the exact HPO projection
    puts it (:func:`~renderer_sim.mixed_reality.projection.edge_error_px`, over every edge
    of the tessellated meshes). ``edge_error_px`` is the edge position error of the images
    against the reference (:func:`~renderer_sim.mixed_reality.imagemetrics.edge_error_px`,
    the 99th percentile of the distances between their edge maps), and
    ``probe_edge_error_px`` / ``probe_psnr_db`` the same for the scene's geometry probe
    (:func:`~renderer_sim.mixed_reality.imagemetrics.geometry_probe`: a checker normal map
    on every surface, so that flat areas have edges too; this is what catches ``plain``
    untessellated, which PSNR scores 43 dB). The scene's default level has
    ``"default": true``; the goal is at least 35 dB there.
``mixed_reality.features``
    Module-pixels shaded per second for each scene's feature set (which shader variants it
    compiles), rendering every module.
``mixed_reality.large``
    The ``large`` preset (200 modules of 640 x 400, 51.2 Mpixel): seconds for every module of
    each built-in scene (one frame of the whole display; 20 modules with ``--quick``), frames
    per second and module-pixels per second, on the ``renderer`` it reports (llvmpipe on the
    CPU machines; the goal on one GPU is 30 fps), and the PSNR and ``edge_error_px`` of
    three modules against the reference.
``mixed_reality.skips``
    What each skip saves (:data:`~renderer_sim.mixed_reality.raster.SKIPS`): every module of
    each scene rendered with no skips, with each skip alone and with all of them, with the
    speed-up over none; the goal is at least 2x on the ``plain`` scene (no shadows, no
    reflections). Also an off-axis variant of ``plain`` that many modules do not see, for
    the frustum culling.
``mixed_reality.distributed``
    The ``large`` preset (museum case; every 10th module with ``--quick``) on dask.distributed
    (:mod:`latency_lab.render_cluster`): ``seconds_per_frame`` in one process (``mode``
    ``one_process``, the baseline), on 1 and 2 worker processes of this machine (``local``,
    sharing its cores: the client's wall time per frame) and on 1, 2, 4 and 8 simulated
    remote workers (``simulated_remote``: a LocalCluster whose workers render their share of
    a frame one at a time, as if each had its own machine; the frame takes the slowest
    share's ``render_s`` plus ``transfer_s``, every share's scheduling, picture scatter and
    image transfer as the client measured it, summed because one client link takes them all,
    plus ``assembly_s``, the client putting the modules in order). ``overhead_s`` is what a
    frame costs beyond rendering; ``image_mb_per_frame`` what comes back over the wire.
``mixed_reality.skybox``
    The skybox as geometry (paper §3.1, the default) against the lookup at infinity, in the
    checker-probe case on the ``small`` and ``large`` presets (``small`` only with
    ``--quick``; :func:`~renderer_sim.mixed_reality.skybox_check.compare_skybox_modes`):
    observer views at five eyes against a pinhole eye ray-traced the same mode's way,
    ``skybox_geometry_psnr_db`` / ``skybox_lookup_psnr_db`` and
    ``skybox_geometry_edge_error_px`` / ``skybox_lookup_edge_error_px``; each mode's module
    images against the reference's (``*_module_psnr_db``, 100 for identical images) and
    seconds per module.
"""

from __future__ import annotations

import math
import statistics
import tempfile
import time
from collections.abc import Callable
from dataclasses import replace
from functools import partial
from typing import TYPE_CHECKING, Any

import numpy as np

from renderer_sim.mixed_reality import (
    MRScene,
    ReferenceTracer,
    Renderer,
    get_display,
    load_scene,
    scene_names,
)
from renderer_sim.mixed_reality.colour import psnr
from renderer_sim.mixed_reality.gl import GLUnavailable, create_context
from renderer_sim.mixed_reality.imagemetrics import edge_error_px as image_edge_error_px
from renderer_sim.mixed_reality.imagemetrics import geometry_probe
from renderer_sim.mixed_reality.projection import edge_error_px
from renderer_sim.mixed_reality.raster import SKIPS
from renderer_sim.mixed_reality.scene import BUILTIN_SCENES, parse_scene

if TYPE_CHECKING:  # moderngl is optional (the [render] extra); the GL code imports it itself
    import moderngl

__all__ = ["bench_distributed", "bench_features", "bench_large", "bench_skips",
           "bench_skybox", "bench_tessellation"]

Row = dict[str, Any]

LEVELS = (math.inf, 0.08, 0.04, 0.02, 0.01, 0.005)


def _on_gl(rows: Callable[[moderngl.Context], list[Row]]) -> list[Row]:
    """``rows(ctx)`` on a new headless GL context, released after; where this machine has no
    OpenGL, one row that says why the benchmark was skipped."""
    try:
        ctx = create_context()
    except GLUnavailable as e:
        return [{"skipped": str(e)}]
    try:
        return rows(ctx)
    finally:
        ctx.release()


def _time_modules(r: Renderer, modules: list[int], repeat: int) -> tuple[float, np.ndarray]:
    """Median seconds per module (each module timed ``repeat`` times), and the images."""
    r.render_module(modules[0])  # warm up: first-use compilation in the driver
    per, images = [], []
    for k in modules:
        ts = []
        for _ in range(repeat):
            t0 = time.perf_counter()
            img = r.render_module(k)
            ts.append(time.perf_counter() - t0)
        per.append(statistics.median(ts))
        images.append(img)
    return statistics.median(per), np.stack(images)


def _geometric_error(r: Renderer, modules: list[int]) -> float:
    worst = 0.0
    for obj in r.objects:
        m = obj.mesh  # as the renderer tessellated it
        e = np.sort(np.stack([m.faces, np.roll(m.faces, -1, axis=1)], axis=2).reshape(-1, 2),
                    axis=1)
        e = np.unique(e, axis=0)
        a, b = m.positions[e[:, 0]], m.positions[e[:, 1]]
        for k in modules:
            worst = max(worst, float(edge_error_px(r.display, k, a, b, samples=17).max()))
    return worst


def _features(r: Renderer) -> str:
    return "+".join(k for k, v in r.scene.features().items() if v) or "plain"


def bench_tessellation(*, quick: bool = False, repeat: int = 3) -> list[Row]:
    return _on_gl(partial(_tessellation, quick=quick, repeat=repeat))


def _tessellation(ctx: moderngl.Context, *, quick: bool, repeat: int) -> list[Row]:
    display = get_display("small")
    modules = [0, 15] if quick else [0, 5, 10, 15]
    levels = (math.inf, 0.04, 0.01) if quick else LEVELS
    rows = []
    for name in scene_names():
        scene = load_scene(name)
        ref = ReferenceTracer(scene, display)
        try:
            t0 = time.perf_counter()
            refs = np.stack([ref.module_image(display, k) for k in modules])
            ref_s = (time.perf_counter() - t0) / len(modules)
        finally:
            ref.close()
        with tempfile.TemporaryDirectory() as tmp:
            probe = geometry_probe(scene, tmp)
            pref = ReferenceTracer(probe, display)
            try:
                probe_refs = np.stack([pref.module_image(display, k) for k in modules])
            finally:
                pref.close()
            probe_imgs = {}
            for level in sorted(set(levels) | {pref.scene.tessellation_m}, reverse=True):
                with Renderer(probe, display, ctx=ctx, tessellation_m=level) as r:
                    probe_imgs[level] = r.render(modules=modules)
        default = ref.scene.tessellation_m  # the scene as fitted to the display
        for level in sorted(set(levels) | {default}, reverse=True):
            with Renderer(scene, display, ctx=ctx, tessellation_m=level) as r:
                sec, imgs = _time_modules(r, modules, max(1, repeat))
                pimgs = probe_imgs[level]
                rows.append({
                    "scene": name,
                    "tessellation": None if math.isinf(level) else level,
                    "default": bool(level == default),
                    "triangles": r.stats.triangles, "seconds": sec,
                    "psnr_db": psnr(imgs, refs),
                    "edge_error_px": image_edge_error_px(imgs, refs),
                    "probe_psnr_db": psnr(pimgs, probe_refs),
                    "probe_edge_error_px": image_edge_error_px(pimgs, probe_refs),
                    "geometric_error_px": _geometric_error(r, modules),
                    "reference_seconds": ref_s, "modules": modules,
                    "features": _features(r)})
    return rows


def bench_features(*, quick: bool = False, repeat: int = 3) -> list[Row]:
    return _on_gl(partial(_feature_rows, repeat=repeat))


def _feature_rows(ctx: moderngl.Context, *, repeat: int) -> list[Row]:
    display = get_display("small")
    rows = []
    for name in scene_names():
        with Renderer(load_scene(name), display, ctx=ctx) as r:
            r.render()
            ts = []
            for _ in range(max(1, repeat)):
                t0 = time.perf_counter()
                r.render()
                ts.append(time.perf_counter() - t0)
            sec = statistics.median(ts)
            rows.append({
                "scene": name, "features": _features(r),
                "variants": sorted(r.stats.programs), "seconds": sec,
                "module_pixels_per_s": display.pixels / sec,
                "renderer": ctx.info.get("GL_RENDERER", "?")})
    return rows


def bench_large(*, quick: bool = False, repeat: int = 3) -> list[Row]:
    return _on_gl(partial(_large, quick=quick, repeat=repeat))


def _large(ctx: moderngl.Context, *, quick: bool, repeat: int) -> list[Row]:
    display = get_display("large")
    modules = list(range(0, display.n_modules, 10)) if quick else None
    n = display.n_modules if modules is None else len(modules)
    check = [0, display.n_modules // 2, display.n_modules - 1]
    rows = []
    for name in (["museum-case"] if quick else scene_names()):
        scene = load_scene(name)
        with Renderer(scene, display, ctx=ctx) as r:
            r.render(modules=[0])
            ts = []
            for i in range(max(1, repeat if not quick else 1)):
                t0 = time.perf_counter()
                r.render(t_s=(i + 1) / 30, modules=modules)
                ts.append(time.perf_counter() - t0)
            sec = statistics.median(ts)
            imgs = r.render(modules=check)
            ref = ReferenceTracer(scene, display)
            refs = np.stack([ref.module_image(display, k) for k in check])
            ref.close()
            rows.append({
                "scene": name, "modules": n, "seconds": sec,
                "display_fps": n / display.n_modules / sec,
                "module_pixels_per_s": n * display.module_w * display.module_h / sec,
                "psnr_db": psnr(imgs, refs), "edge_error_px": image_edge_error_px(imgs, refs),
                "tessellation": r.tessellation_m,
                "default": True, "scene_scale": r.scale,
                "renderer": ctx.info.get("GL_RENDERER", "?")})
    return rows


def _offaxis_plain() -> MRScene:
    d = BUILTIN_SCENES["plain"]
    objs = [dict(o, position=[o["position"][0] + 0.09, *o["position"][1:]])
            for o in d["objects"][1:]]
    return parse_scene(dict(d, name="plain-offaxis", objects=objs),
                       source="plain, moved off axis")


def bench_skips(*, quick: bool = False, repeat: int = 3) -> list[Row]:
    return _on_gl(partial(_skips, quick=quick, repeat=repeat))


def _skips(ctx: moderngl.Context, *, quick: bool, repeat: int) -> list[Row]:
    display = get_display("small")
    scenes = [(n, load_scene(n)) for n in scene_names()] + [("plain-offaxis",
                                                             _offaxis_plain())]
    configs: list[tuple[str, tuple[str, ...]]] = ([("none", ())] + [(s, (s,)) for s in SKIPS]
                                                  + [("all", SKIPS)])
    reps = max(3, repeat) if quick else max(7, repeat)
    rows = []
    for name, scene in scenes:
        rs = [Renderer(replace(scene), display, ctx=ctx, skip=set(s)) for _, s in configs]
        try:
            imgs = [r.render() for r in rs]  # warm-up, and the images to compare
            times: list[list[float]] = [[] for _ in rs]
            for i in range(reps):  # round robin, so that drifts hit every config alike
                for j, r in enumerate(rs):
                    t0 = time.perf_counter()
                    r.render(t_s=(i + 1) / 30)  # a new camera frame each time
                    times[j].append(time.perf_counter() - t0)
            base = statistics.median(times[0])
            for (label, _), r, img, ts in zip(configs, rs, imgs, times, strict=True):
                frames = reps + 1
                st = r.stats
                sec = statistics.median(ts)
                rows.append({
                    "scene": name, "skips": label, "seconds": sec,
                    "speedup_vs_none": base / sec,
                    "max_diff_vs_none": int(np.abs(img.astype(np.int16) - imgs[0]).max()),
                    "triangles": st.triangles,
                    "shadow_passes_per_frame": st.shadow_passes / frames,
                    "draws_skipped_per_frame": st.draws_skipped / frames,
                    "triangles_culled_per_frame": st.triangles_culled / frames,
                    "camera_uploads_per_frame": st.camera_uploads / frames})
        finally:
            for r in rs:
                r.release()
    return rows


def bench_distributed(*, quick: bool = False, repeat: int = 3, display_name: str = "large",
                      local: tuple[int, ...] = (1, 2),
                      simulated: tuple[int, ...] = (1, 2, 4, 8)) -> list[Row]:
    """``mixed_reality.distributed``: the large preset's seconds per frame on dask workers
    (see the module notes); rows ``mode`` = ``one_process``, ``local`` (1 and 2 worker
    processes on this machine, sharing its cores) and ``simulated_remote`` (1, 2, 4, 8
    workers of a LocalCluster, each worker's share timed alone, as if it had a machine).
    ``display_name``, ``local`` and ``simulated`` make it smaller for the tests."""
    try:  # the workers make their own contexts; this one only says whether there is GL
        create_context().release()
    except GLUnavailable as e:
        return [{"skipped": str(e)}]
    try:
        import distributed  # noqa: F401 - the [sweep] extra
    except ImportError:  # pragma: no cover - dev installs have it
        return [{"skipped": "dask.distributed is not installed: pip install "
                            "'latency-lab[sweep]'"}]
    from latency_lab.render_cluster import RenderCluster

    display = get_display(display_name)
    step = 10 if quick and display.n_modules >= 100 else 1
    modules = list(range(0, display.n_modules, step))
    scene = load_scene("museum-case")
    reps = 1 if quick else max(1, repeat)
    times = [(i + 1) / 30 for i in range(reps)]
    base = {"scene": scene.name, "display": display.name, "modules": len(modules),
            "module_pixels": len(modules) * display.module_w * display.module_h}
    rows: list[Row] = []
    # One process, no dask: the baseline (the camera read and uploaded by the renderer).
    with Renderer(scene, display) as r:
        r.render(modules=modules[:1])
        ts = []
        for t in times:
            t0 = time.perf_counter()
            r.render(t_s=t, modules=modules)
            ts.append(time.perf_counter() - t0)
        one = statistics.median(ts)
        renderer = r.ctx.info.get("GL_RENDERER", "?")
        cam = r._feed  # the scene's synthetic camera: the pictures the client will send
        pictures = {t: np.ascontiguousarray(cam.frame(t)) for t in [0.0, *times]} \
            if cam is not None else {}
    rows.append({**base, "mode": "one_process", "workers": 0, "seconds_per_frame": one,
                 "render_s": one, "overhead_s": 0.0, "speedup_vs_one_process": 1.0,
                 "renderer": renderer})
    job = {"scene": scene, "display": display, "tessellation_m": None, "calibration": None,
           "skip": True, "camera": (cam.name, cam.width, cam.height) if cam else None}
    image_bytes = len(modules) * display.module_w * display.module_h * 3

    def row(mode: str, n: int, frames: list[dict[str, float]]) -> Row:
        med = {k: statistics.median(f[k] for f in frames) for k in frames[0]}
        return {**base, "mode": mode, "workers": n, **med,
                "speedup_vs_one_process": one / med["seconds_per_frame"],
                "image_mb_per_frame": image_bytes / 1e6, "renderer": renderer}

    for n in local:  # worker processes on this machine, all at once
        with RenderCluster(workers=n) as cl:
            cl.start_job(job, modules)
            cl.render(0.0, pictures.get(0.0))  # each worker makes its renderer
            frames = []
            for t in times:
                res = cl.render(t, pictures.get(t))
                frames.append({"seconds_per_frame": res.wall_s, "render_s": res.render_s,
                               "scatter_s": res.scatter_s, "assembly_s": res.assembly_s,
                               "overhead_s": res.overhead_s})
            rows.append(row("local", n, frames))
    with RenderCluster(workers=max(simulated)) as cl:  # simulated remote machines
        for n in simulated:
            assignment = cl.start_job(job, modules, workers=cl.workers[:n])
            for j in range(len(assignment)):  # each worker makes its renderer, alone
                cl.collect(cl.submit(0.0, pictures.get(0.0), only=[j]))
            frames = []
            for t in times:
                parts = [cl.collect(cl.submit(t, pictures.get(t), only=[j]))
                         for j in range(len(assignment))]
                t0 = time.perf_counter()
                whole = np.concatenate([p.images for p in parts])
                order = np.argsort([k for _, m in assignment for k in m], kind="stable")
                whole = whole[order]
                assembly = time.perf_counter() - t0
                render = max(p.render_s for p in parts)
                # the client's link takes every part in turn: their transfer adds up
                transfer = sum(p.wall_s - p.render_s - p.assembly_s for p in parts)
                frames.append({"seconds_per_frame": render + transfer + assembly,
                               "render_s": render, "transfer_s": transfer,
                               "scatter_s": sum(p.scatter_s for p in parts),
                               "assembly_s": assembly, "overhead_s": transfer + assembly,
                               "worker_render_s_min": min(p.render_s for p in parts)})
            rows.append(row("simulated_remote", n, frames))
    return rows


def bench_skybox(*, quick: bool = False, repeat: int = 1) -> list[Row]:
    """``mixed_reality.skybox``: a row per display (``small``; ``large`` too unless
    ``quick``), the two skybox modes in the checker-probe case (see the module notes)."""
    del repeat  # one render of every module per mode: the figures are errors
    return _on_gl(partial(_skybox, displays=("small",) if quick else ("small", "large")))


def _skybox(ctx: moderngl.Context, *, displays: tuple[str, ...]) -> list[Row]:
    from renderer_sim.mixed_reality.skybox_check import compare_skybox_modes

    rows = []
    for name in displays:
        display = get_display(name)
        with tempfile.TemporaryDirectory() as tmp:
            res = compare_skybox_modes(display, tmp, ctx=ctx)
        row: Row = {"scene": "checker-probe", "display": display.name,
                    "eyes_m": res["eyes_m"], "modules": res["modules"],
                    "cell_deg": res["cell_deg"]}
        for mode in ("geometry", "lookup"):
            m = res[mode]
            row[f"skybox_{mode}_psnr_db"] = m["observer_psnr_db"]
            row[f"skybox_{mode}_edge_error_px"] = m["observer_edge_error_px"]
            row[f"skybox_{mode}_module_psnr_db"] = min(m["module_psnr_db"], 100.0)  # 100: equal
            row[f"skybox_{mode}_seconds_per_module"] = m["seconds_per_module"]
        row["renderer"] = ctx.info.get("GL_RENDERER", "?")
        rows.append(row)
    return rows
