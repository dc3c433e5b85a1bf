"""``latency-lab render``: a mixed-reality scene's module images for an HPO display.

Writes ``module_NNN.png`` (what the display's optical modules take as input) and
``manifest.json`` (the display, the scene, the render statistics) into ``--out``; optionally
simulated observer views (``view_<x>.png``), a 1-axis light field for the JIT simulator
(``lightfield.npy`` + ``lightfield.json``) and a Looking Glass quilt of its views.
"""

from __future__ import annotations

import argparse
import contextlib
import math
import sys
import time
from collections.abc import Iterator

import numpy as np

from labio import write_atomic
from latency_lab.commands._render_frames import (
    add_frame_arguments,
    check_arguments,
    render_frames,
    wanted,
)
from latency_lab.errors import CLIError, user_path
from latency_lab.outdir import OutputFolder, add_force_argument, command_arguments
from renderer_sim.images import encode_png
from renderer_sim.lightfield import LightFieldGeometry
from renderer_sim.mixed_reality import ReferenceTracer, get_display, load_scene
from renderer_sim.mixed_reality import scene_names as builtin_scenes
from renderer_sim.mixed_reality.calibration import Calibration
from renderer_sim.mixed_reality.camera import open_camera
from renderer_sim.mixed_reality.camera_lighting import renderer_for
from renderer_sim.mixed_reality.colour import psnr
from renderer_sim.mixed_reality.hpo import HPODisplay
from renderer_sim.mixed_reality.imagemetrics import edge_error_px
from renderer_sim.mixed_reality.limits import (
    MAX_TRIANGLES,
    ResourceLimitError,
    check_bytes,
    lightfield_bytes,
    max_triangles,
    view_framebuffer_bytes,
)
from renderer_sim.mixed_reality.outputs import (
    check_eye,
    observer_view,
    quilt_name,
    save_lightfield,
    write_module_images,
)
from renderer_sim.mixed_reality.outputs import quilt as make_quilt

__all__ = ["DEFAULT_MAX_MEMORY_GB", "add_arguments", "parse_modules"]

#: ``--max-memory-gb``'s default: the memory a render may plan to use, GiB.
DEFAULT_MAX_MEMORY_GB = 4.0


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.description = ("Render a mixed-reality scene (a built-in name or a .toml/.json scene "
                     "file) into one image per optical module of an HPO display, on OpenGL "
                     "through headless EGL.")
    p.add_argument("scene", nargs="?", help="a built-in scene (see --list-scenes) or a file")
    p.add_argument("--list-scenes", action="store_true",
                   help="print the built-in scenes' names, one per line, and exit")
    p.add_argument("--display", default="small", metavar="PRESET",
                   help="display preset: small (16 x 320x240) or large (200 x 640x400)")
    p.add_argument("--out", metavar="DIR",
                   help="output directory: new, empty or an earlier render's (replaced "
                        "whole); never inside participant data")
    add_force_argument(p, "render")
    p.add_argument("--modules", metavar="LIST",
                   help="modules to render, e.g. 0-3,8 (default: all)")
    p.add_argument("--tessellation", type=float, metavar="METRES",
                   help="maximum edge length on this display (default: the scene's, scaled); "
                        "'inf' turns tessellation off")
    p.add_argument("--camera", metavar="SOURCE",
                   help="camera feed: synthetic, synthetic:WxH, video:PATH, webcam[:N] "
                        "(default: the scene's)")
    p.add_argument("--time", type=float, default=0.0, metavar="S",
                   help="time of the camera frame, seconds (default 0)")
    p.add_argument("--calibration", metavar="FILE",
                   help="per-module displacement maps (.npz), or 'synthetic' for made-up ones")
    p.add_argument("--views", metavar="X,...",
                   help="also write what eyes at these x (metres) on the observer line see")
    p.add_argument("--view-mode", choices=("blend", "nearest"), default="blend",
                   help="--views as the display shows them, neighbouring modules blended over "
                        "the screen's diffusion profile (blend, the default), or each column "
                        "from the nearest module's ray alone (nearest)")
    p.add_argument("--lightfield", type=int, metavar="N",
                   help="also write a 1-axis light field of N views for the JIT simulator; "
                        "with --frames: one a frame, a light-field sequence that replay draws")
    p.add_argument("--lightfield-size", default="256x192", metavar="WxH",
                   help="view size of --lightfield (default 256x192)")
    p.add_argument("--quilt", metavar="COLSxROWS",
                   help="with --lightfield: also write a Looking Glass quilt, e.g. 8x6")
    p.add_argument("--reference", action="store_true",
                   help="also ray-trace the rendered modules along the exact LUT rays "
                        "(reference_NNN.png) and report the renderer's PSNR and edge error "
                        "against them")
    p.add_argument("--no-skip", action="store_true",
                   help="turn off the renderer's skips (for comparison; same images, slower)")
    p.add_argument("--max-memory-gb", type=float, default=DEFAULT_MAX_MEMORY_GB, metavar="GB",
                   help="refuse a render whose images, light field and framebuffers are "
                        f"estimated to need more memory than this (default "
                        f"{DEFAULT_MAX_MEMORY_GB:g})")
    p.add_argument("--max-triangles", type=int, default=MAX_TRIANGLES, metavar="N",
                   help="refuse a scene whose meshes, built or tessellated, would have more "
                        f"triangles than this (default {MAX_TRIANGLES})")
    add_frame_arguments(p)  # --workers, --scheduler, --frames, --fps
    p.set_defaults(func=_cmd)


def parse_modules(spec: str | None, n: int) -> list[int]:
    """``"0-3,8"`` to ``[0, 1, 2, 3, 8]``, checked against ``n`` modules."""
    if spec is None:
        return list(range(n))
    out: list[int] = []
    for part in spec.split(","):
        part = part.strip()
        try:
            if "-" in part:
                a, b = (int(x) for x in part.split("-", 1))
                if a > b:
                    raise ValueError
                out.extend(range(a, b + 1))
            else:
                out.append(int(part))
        except ValueError:
            raise CLIError(f"--modules: {part!r} is not a module number or range "
                           f"(e.g. 0-3,8)") from None
    bad = [k for k in out if not 0 <= k < n]
    if bad:
        raise CLIError(f"--modules: module {bad[0]} is outside 0-{n - 1}")
    return sorted(set(out))


def _size(spec: str, what: str) -> tuple[int, int]:
    try:
        a, b = (int(x) for x in spec.lower().split("x"))
    except ValueError:
        raise CLIError(f"{what}: expected AxB, got {spec!r}") from None
    if a < 1 or b < 1:
        raise CLIError(f"{what}: sizes must be >= 1, got {spec!r}")
    return a, b


@contextlib.contextmanager
def _limit_hint() -> Iterator[None]:
    """A resource limit's error, with the option that raises it."""
    try:
        yield
    except ResourceLimitError as e:
        remedy = {"bytes": f"; raise the limit with --max-memory-gb (the default is "
                           f"{DEFAULT_MAX_MEMORY_GB:g})",
                  "triangles": f"; or raise the limit with --max-triangles (the default is "
                               f"{MAX_TRIANGLES})"}.get(e.unit, "")
        raise CLIError(f"render: {e}{remedy}") from None


def _check_ranges_and_memory(args: argparse.Namespace, display: HPODisplay,
                             modules: list[int], views: list[float], lf_size: tuple[int, int],
                             quilt: tuple[int, int] | None) -> float:
    """--time, --views and the memory estimate, before any long step; returns the byte
    limit of --max-memory-gb. Views that see part of the screen get a warning on stderr."""
    if not (math.isfinite(args.time) and args.time >= 0):
        raise CLIError(f"render: --time must be a time >= 0 (seconds into the camera feed), "
                       f"got {args.time:g}")
    for x in views:
        try:
            warning = check_eye(display, x)
        except ValueError as e:
            raise CLIError(f"render: --views: {e}") from None
        if warning:
            print(f"latency-lab render: warning: --views: {warning}", file=sys.stderr)
    gb = args.max_memory_gb
    if not (math.isfinite(gb) and gb > 0):
        raise CLIError(f"render: --max-memory-gb must be a number of GB > 0, got {gb:g}")
    mw, mh = display.module_w, display.module_h
    parts = {"module images": 2 * len(modules) * mw * mh * 3,  # the frames and their stack
             "framebuffer": view_framebuffer_bytes(mw, mh),
             "observer views": len(views) * mw * mh * 3,
             "references": len(modules) * mw * mh * 3 if args.reference else 0}
    what = f"rendering {len(modules)} modules of the {display.name} display"
    if args.lightfield:
        lf_w, lf_h = lf_size
        what += f" and a {args.lightfield}-view light field of {lf_w}x{lf_h}"
        parts["light field"] = lightfield_bytes(args.lightfield, lf_w, lf_h)
        parts["light-field framebuffer"] = view_framebuffer_bytes(lf_w, lf_h)
        if quilt:
            parts["quilt"] = lightfield_bytes(quilt[0] * quilt[1], lf_w, lf_h)
    with _limit_hint():
        check_bytes(what, parts, gb * 2**30)
    return gb * 2**30


def _cmd(args: argparse.Namespace) -> int:
    if args.list_scenes:
        print("\n".join(builtin_scenes()))
        return 0
    if not args.scene or not args.out:
        raise CLIError("render: give a SCENE and --out DIR (or --list-scenes)")
    if args.max_triangles < 1:
        raise CLIError(f"render: --max-triangles must be an integer >= 1, "
                       f"got {args.max_triangles}")
    # Every mesh is built and tessellated within the limit; any estimate over a limit is a
    # one-line error that names the option raising it.
    with _limit_hint(), max_triangles(args.max_triangles):
        return _render(args)


def _render(args: argparse.Namespace) -> int:
    display = get_display(args.display)
    modules = parse_modules(args.modules, display.n_modules)
    check_arguments(args)  # --workers, --scheduler, --frames, --fps
    with user_path(args.scene):
        scene = load_scene(args.scene)
    views = []
    if args.views:
        try:
            views = [float(x) for x in args.views.split(",")]
        except ValueError:
            raise CLIError(f"render: --views: not a list of numbers: {args.views!r}") from None
        if not all(math.isfinite(x) for x in views):
            raise CLIError("render: --views must be finite")
    if views and len(modules) != display.n_modules:
        raise CLIError("render: --views needs every module (leave out --modules)")
    if args.reference and args.calibration:
        raise CLIError("render: --reference compares unwarped images; leave out --calibration")
    if args.quilt and not args.lightfield:
        raise CLIError("render: --quilt goes with --lightfield N")
    if args.lightfield is not None and args.lightfield < 2:
        raise CLIError("render: --lightfield needs at least 2 views")
    lf_w, lf_h = _size(args.lightfield_size, "--lightfield-size")
    quilt = _size(args.quilt, "--quilt") if args.quilt else None
    if quilt and quilt[0] * quilt[1] < args.lightfield:
        raise CLIError(f"render: a {args.quilt} quilt holds fewer than {args.lightfield} views")
    max_bytes = _check_ranges_and_memory(args, display, modules, views, (lf_w, lf_h), quilt)
    # --out is checked before the long steps: a camera, a render
    folder = OutputFolder(args.out, "render", force=args.force,
                          arguments=command_arguments(args))
    if wanted(args):  # on a dask cluster, or an animation
        return render_frames(args, scene, display, modules, views, folder, max_bytes)
    camera = None
    if args.camera:
        with user_path(args.camera):  # video:PATH
            camera = open_camera(args.camera, max_bytes=max_bytes)
    calibration = None
    if args.calibration == "synthetic":
        calibration = Calibration.synthetic(display)
    elif args.calibration:
        with user_path(args.calibration):
            calibration = Calibration.load(args.calibration)
    t0 = time.perf_counter()
    try:
        with renderer_for(scene, display, tessellation_m=args.tessellation, camera=camera,
                          calibration=calibration, skip=not args.no_skip) as r:
            if args.lightfield:
                with _limit_hint():  # the GL's largest framebuffer, before any module
                    r.check_views(args.lightfield, lf_w, lf_h, max_bytes=None)
            images = np.stack([r.render_module(k, args.time) for k in modules])
            seconds = time.perf_counter() - t0
            lf = None
            if args.lightfield:
                pitch = display.screen_w_m / lf_w
                zone = display.full_view_zone_m() or display.viewing_zone_m()
                spacing = (zone[1] - zone[0]) / (args.lightfield - 1)
                geom = LightFieldGeometry(
                    n_views=args.lightfield, width_px=lf_w, height_px=lf_h,
                    pixel_pitch_m=pitch, capture_z_m=display.observer_d_m,
                    camera_spacing_m=spacing, capture_x0_m=zone[0])
                xs = [float(geom.camera_x_m(k)) for k in range(args.lightfield)]
                lf = (r.render_views(xs, capture_z_m=display.observer_d_m, width=lf_w,
                                     height=lf_h, pixel_pitch_m=pitch,
                                     capture_y_m=display.observer_h_m, t_s=args.time,
                                     max_bytes=max_bytes), geom)
            stats = r.stats.as_dict()
            scale = r.scale
        psnrs = edges = None
        if args.reference:
            tracer = ReferenceTracer(scene, display, camera=camera)
            try:
                refs = [tracer.module_image(display, k, args.time) for k in modules]
            finally:
                tracer.close()
            psnrs = [psnr(a, b) for a, b in zip(images, refs, strict=True)]
            edges = [edge_error_px(a, b) for a, b in zip(images, refs, strict=True)]
    finally:
        if camera is not None:
            camera.close()
    extra = {"scene": scene.name, "scene_scale": scale, "modules": modules,
             "features": scene.features(),
             "tessellation_m": args.tessellation, "camera_time_s": args.time,
             "calibration": args.calibration, "stats": stats,
             "view_mode": args.view_mode if views else None,
             "psnr_db_vs_reference": psnrs, "edge_error_px_vs_reference": edges}
    with user_path(args.out), folder.writing() as tmp:  # every file goes under --out
        write_module_images(tmp, list(images), display=display, extra=extra,
                            modules=modules)
        written = [f"{len(modules)} module images"]
        if views:
            for x in views:
                img = observer_view(display, images, x, blend=args.view_mode == "blend")
                write_atomic(tmp / f"view_{x:+.4f}.png", encode_png(img))
            written.append(f"{len(views)} observer view{'s' if len(views) != 1 else ''}")
        if lf is not None:
            data, geom = lf
            save_lightfield(tmp, data, geom)
            written.append(f"a {geom.n_views}-view light field")
            if quilt:
                q = make_quilt(data, *quilt)
                write_atomic(tmp / quilt_name("quilt", quilt[0], quilt[1], lf_w / lf_h),
                             encode_png(q))
                written.append("a quilt")
        if psnrs is not None:
            width = len(str(display.n_modules - 1))
            for k, img in zip(modules, refs, strict=True):
                write_atomic(tmp / f"reference_{k:0{max(3, width)}d}.png",
                             encode_png(img))
            written.append(f"references (PSNR {min(psnrs):.1f} dB at worst, median "
                           f"{float(np.median(psnrs)):.1f} dB; edge error "
                           f"{max(edges or [0.0]):.1f} px at worst)")
    print(f"render: {scene.name} on the {display.name} display: {', '.join(written)} "
          f"({stats['modules_skipped']} modules saw nothing) in {seconds:.2f} s -> {args.out}")
    return 0

