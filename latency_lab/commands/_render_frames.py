"""``latency-lab render``'s cluster and animation paths: ``--workers N`` / ``--scheduler
ADDRESS`` (the modules rendered on dask.distributed, :mod:`latency_lab.render_cluster`) and
``--frames N --fps F`` (an animation: frame ``i`` at ``t = --time + i / F``, the scene's
``[animation]`` applied, :mod:`renderer_sim.mixed_reality.animation`).

Output (through the output policy, :mod:`latency_lab.outdir`: nothing stands in ``--out``
until every frame is written):

* one still frame on a cluster: as a single-process render, ``module_NNN.png``,
  ``manifest.json`` (its ``extra.cluster`` names the workers and their modules,
  ``extra.rendered_by`` the worker of each module) and the ``--views``;
* ``--frames N``: ``frame_0000/`` ... each with its ``module_NNN.png``, ``manifest.json`` and
  views, and a top-level ``manifest.json`` (``format`` ``latency-lab.mr-animation``): the
  frames and their times, the fps, the camera and how many of its frames the client read,
  the cluster and who rendered what.
* ``--frames N --lightfield K`` (in one process): a light-field sequence, each
  ``frame_NNNN/`` also holding that frame's ``lightfield.npy`` + ``lightfield.json`` (the
  views at its time, ``render --lightfield``'s geometry), and the top-level ``manifest.json``
  in :class:`renderer_sim.sequence.LightFieldSequence`'s format (``format``
  ``latency-lab.lightfield-sequence``, ``frames`` the count, ``fps`` exact as ``"num/den"``;
  the animation's fields beside them, the per-frame list as ``frame_times``): what
  ``LightFieldSequence.from_folder`` reads and ``latency-lab replay --lightfield`` draws.

On a cluster the client reads each camera frame once and scatters it to the workers.
"""

from __future__ import annotations

import argparse
import collections
import dataclasses
import json
import math
import time
from pathlib import Path
from typing import Any

import numpy as np

from labio import write_atomic
from latency_lab.commands._render_seq import SequenceOut
from latency_lab.errors import CLIError, user_path
from latency_lab.outdir import OutputFolder
from renderer_sim.images import encode_png
from renderer_sim.mixed_reality.animation import Animator
from renderer_sim.mixed_reality.calibration import Calibration
from renderer_sim.mixed_reality.camera import CameraFeed, open_camera
from renderer_sim.mixed_reality.camera_lighting import renderer_for
from renderer_sim.mixed_reality.hpo import HPODisplay
from renderer_sim.mixed_reality.outputs import observer_view, write_module_images
from renderer_sim.mixed_reality.scene import MRScene

__all__ = ["ANIMATION_FORMAT", "CountingFeed", "add_frame_arguments", "check_arguments",
           "render_frames", "wanted"]

#: ``format`` of an animation's top-level ``manifest.json``.
ANIMATION_FORMAT = "latency-lab.mr-animation"
DEFAULT_FPS = 30.0
#: Frames in flight on a cluster: the next frame's picture goes out while one renders.
PIPELINE = 2


def add_frame_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("--workers", type=int, metavar="N",
                   help="render on a local dask.distributed cluster of N worker processes, "
                        "each with its own EGL context (the modules split between them)")
    p.add_argument("--scheduler", metavar="ADDRESS",
                   help="render on the workers of this dask scheduler (tcp://host:8786) "
                        "instead")
    p.add_argument("--frames", type=int, metavar="N",
                   help="render an animation of N frames (frame_NNNN/ folders), the scene's "
                        "[animation] applied at each frame's time")
    p.add_argument("--fps", type=float, metavar="F",
                   help=f"with --frames: frames per second (default {DEFAULT_FPS:g}); frame i "
                        f"is at --time + i / F")


def wanted(args: argparse.Namespace) -> bool:
    """Whether this render takes the cluster or animation path."""
    return (args.frames is not None or args.workers is not None
            or args.scheduler is not None)


def check_arguments(args: argparse.Namespace) -> None:
    """The cluster and animation flags, before anything starts (exit 2)."""
    if args.fps is not None and args.frames is None:
        raise CLIError("render: --fps goes with --frames N")
    if not wanted(args):
        return
    if args.workers is not None and args.scheduler is not None:
        raise CLIError("render: give --workers N or --scheduler ADDRESS, not both")
    if args.workers is not None and args.workers < 1:
        raise CLIError(f"render: --workers must be an integer >= 1 (worker processes), got "
                       f"{args.workers}")
    if args.scheduler is not None and not args.scheduler.strip():
        raise CLIError("render: --scheduler needs an address, e.g. tcp://host:8786")
    if args.frames is not None and args.frames < 1:
        raise CLIError(f"render: --frames must be an integer >= 1, got {args.frames}")
    if args.fps is not None and not (math.isfinite(args.fps) and args.fps > 0):
        raise CLIError(f"render: --fps must be a rate > 0 frames per second, got {args.fps:g}")
    flags = "--frames" if args.frames is not None else "--workers/--scheduler"
    if args.lightfield and args.frames is None:
        raise CLIError(f"render: --lightfield renders one still frame in one process; leave "
                       f"out {flags}")
    if args.lightfield and (args.workers is not None or args.scheduler is not None):
        raise CLIError("render: --frames N --lightfield K renders a light-field sequence in "
                       "one process; leave out --workers/--scheduler")
    if args.lightfield and args.quilt:
        raise CLIError("render: --quilt goes with a still --lightfield; leave it out with "
                       "--frames N")
    if args.reference:
        raise CLIError(f"render: --reference ray-traces one still frame in one process; "
                       f"leave out {flags}")


class CountingFeed(CameraFeed):
    """A camera feed that counts the frames read from it (``reads``)."""

    def __init__(self, feed: CameraFeed):
        self.feed = feed
        self.name, self.width, self.height = feed.name, feed.width, feed.height
        self.reads = 0

    def frame(self, t_s: float) -> np.ndarray:
        self.reads += 1
        return self.feed.frame(t_s)

    def close(self) -> None:
        self.feed.close()


def render_frames(args: argparse.Namespace, scene: MRScene, display: HPODisplay,
                  modules: list[int], views: list[float], folder: OutputFolder,
                  max_bytes: float) -> int:
    """The cluster or animation render of ``render`` (see the module notes)."""
    from latency_lab.render_cluster import WorkerLost, describe, maybe_cluster

    animated = args.frames is not None
    fps = float(args.fps or DEFAULT_FPS)
    times = [args.time + i / fps for i in range(args.frames or 1)]
    lf_out = SequenceOut(args, display, fps, max_bytes) if args.lightfield else None
    # As the single-process renderer decides: it reads the camera only where a material
    # reflects it, or always without the skips.
    needs_camera = bool(scene.features()["camera"] or args.no_skip)
    calibration = None
    if args.calibration == "synthetic":
        calibration = Calibration.synthetic(display)
    elif args.calibration:
        with user_path(args.calibration):
            calibration = Calibration.load(args.calibration)
    feed = None
    if needs_camera:
        spec = args.camera or scene.camera.source or "synthetic"
        with user_path(spec):
            feed = CountingFeed(open_camera(spec, max_bytes=max_bytes))
    t0 = time.perf_counter()
    frames_meta: list[dict[str, Any]] = []
    rendered_by: dict[int, str] = {}
    worker_rows: dict[str, dict[str, Any]] = {}
    overhead: list[dict[str, float]] = []
    stats: dict[str, Any] = {}
    try:
        with maybe_cluster(args.workers, args.scheduler) as cl, \
                user_path(args.out), folder.writing() as tmp:
            def write(i: int, t: float, images: np.ndarray, by: dict[int, str]) -> None:
                where = tmp / f"frame_{i:04d}" if animated else tmp
                extra = {"scene": scene.name, "scene_scale": scene.fit_scale(display),
                         "modules": modules, "features": scene.features(),
                         "tessellation_m": args.tessellation, "camera_time_s": t,
                         "calibration": args.calibration, "frame": i if animated else None,
                         "rendered_by": {str(k): w for k, w in by.items()} if by else None,
                         "view_mode": getattr(args, "view_mode", "blend") if views else None}
                if not animated:
                    extra["stats"] = stats
                    extra["cluster"] = cluster_meta
                write_module_images(where, list(images), display=display, extra=extra,
                                    modules=modules)
                for x in views:
                    write_atomic(where / f"view_{x:+.4f}.png",
                                 encode_png(observer_view(
                                     display, images, x,
                                     blend=getattr(args, "view_mode", "blend") == "blend")))
                frames_meta.append({"frame": i, "t_s": t,
                                    "folder": where.name if animated else "."})

            cluster_meta: dict[str, Any] | None = None
            if cl is None:  # an animation in this process
                with renderer_for(scene, display, tessellation_m=args.tessellation,
                                  camera=feed, calibration=calibration,
                                  skip=not args.no_skip) as r:
                    anim = Animator(r)
                    if lf_out is not None:  # the GL's largest framebuffer, before any frame
                        lf_out.check(r)
                    for i, t in enumerate(times):
                        anim.apply(t)
                        write(i, t, np.stack([r.render_module(k, t) for k in modules]), {})
                        if lf_out is not None:
                            lf_out.write(r, tmp / f"frame_{i:04d}", t)
                    stats = r.stats.as_dict()
            else:
                cluster_meta = describe(cl)
                assignment = cl.start_job(
                    {"scene": scene, "display": display, "tessellation_m": args.tessellation,
                     "calibration": calibration, "skip": not args.no_skip,
                     "camera": (feed.name, feed.width, feed.height) if feed else None},
                    modules)
                cluster_meta["workers_used"] = [{"worker": w, "modules": m}
                                                for w, m in assignment]
                pending: collections.deque[tuple[int, float, dict[str, Any]]] = \
                    collections.deque()

                def finish() -> None:
                    nonlocal stats
                    i, t, sub = pending.popleft()
                    res = cl.collect(sub, label=f"frame {i} (t = {t:g} s)" if animated
                                     else "")
                    by = {k: task["worker"] for task in res.tasks for k in task["modules"]}
                    rendered_by.update(by)
                    for task in res.tasks:
                        worker_rows[task["worker"]] = {
                            k: task[k] for k in ("worker", "pid", "modules", "camera_uploads",
                                                 "shadow_passes", "modules_rendered",
                                                 "modules_skipped")}
                    overhead.append({"wall_s": res.wall_s, "render_s": res.render_s,
                                     "scatter_s": res.scatter_s, "wait_s": res.wait_s,
                                     "assembly_s": res.assembly_s,
                                     "overhead_s": res.overhead_s})
                    stats = {k: sum(w[k] for w in worker_rows.values())
                             for k in ("modules_rendered", "modules_skipped",
                                       "camera_uploads", "shadow_passes")}
                    stats["seconds"] = time.perf_counter() - t0
                    cluster_meta["per_worker"] = list(worker_rows.values())
                    write(i, t, res.images, by)

                for i, t in enumerate(times):
                    picture = None
                    if feed is not None:  # read once here, scattered to every worker
                        picture = np.ascontiguousarray(feed.frame(t), dtype=np.uint8)
                    pending.append((i, t, cl.submit(t, picture)))
                    if len(pending) >= PIPELINE:
                        finish()
                while pending:
                    finish()
            if animated:
                top = {"format": ANIMATION_FORMAT, "version": 1, "scene": scene.name,
                       "display": dataclasses.asdict(display), "modules": modules,
                       "n_frames": len(times), "fps": fps, "time_s": args.time,
                       "frames": frames_meta,
                       "animation": dataclasses.asdict(scene.animation),
                       "camera": feed.name if feed else None,
                       "camera_frames_read": feed.reads if feed else 0,
                       "cluster": cluster_meta,
                       "rendered_by": ({str(k): w for k, w in sorted(rendered_by.items())}
                                       if rendered_by else None),
                       "frame_overhead": overhead, "stats": stats}
                if lf_out is not None:  # LightFieldSequence's manifest, the animation's beside
                    top.update(lf_out.manifest(frames_meta))
                write_atomic(Path(tmp) / "manifest.json",
                             (json.dumps(top, indent=2, default=_jsonable) + "\n").encode())
            seconds = time.perf_counter() - t0
    except WorkerLost as e:
        raise CLIError(f"{e}; nothing was written to {args.out}", 1) from None
    finally:
        if feed is not None:
            feed.close()
    where = (f" on {cluster_meta['workers']} dask workers ({cluster_meta['scheduler']})"
             if cluster_meta else "")
    what = (f"{len(times)} frames of {len(modules)} module images" if animated
            else f"{len(modules)} module images")
    if views:
        what += f", {len(views)} observer view{'s' if len(views) != 1 else ''}"
        what += " a frame" if animated else ""
    if lf_out is not None:
        what += (f", a {args.lightfield}-view light field a frame (a sequence at "
                 f"{lf_out.fps} fps)")
    print(f"render: {scene.name} on the {display.name} display{where}: {what} "
          f"({stats.get('modules_skipped', 0)} module renders saw nothing) in {seconds:.2f} s "
          f"-> {args.out}")
    return 0


def _jsonable(o: Any) -> Any:
    if isinstance(o, np.generic):
        return o.item()
    if isinstance(o, np.ndarray):
        return o.tolist()
    raise TypeError(f"{type(o).__name__} is not JSON serialisable")
