"""The worker's side of rendering a display on a dask.distributed cluster.

The client (:mod:`latency_lab.render_cluster`) sends every worker one :class:`RenderJob` (the
scene, the display, the options; scattered once) and then, per frame, one task
(:func:`render_modules`) with the modules that worker renders, the frame time and the camera
picture the client read (scattered once per frame, as the paper distributes the camera image).

A worker process keeps one :class:`~renderer_sim.mixed_reality.raster.Renderer` per job: its
own EGL context, its copy of the scene and its shadow maps, made by the job's first task and
reused by the next ones (:data:`_CACHE`; a new job releases the old one's). All its GL work
runs on one thread of its own (:data:`_GL`), whatever thread dask gives the task, because a
GL context is current on one thread. The renderer's camera is a :class:`GivenFrames` feed:
it shows the picture the task brought, so a worker never opens the client's camera.

Frames are pure functions of their time (:mod:`~renderer_sim.mixed_reality.animation`), so
the images of a module are the same bytes whichever worker renders it, in whatever order,
as a single process renders them.
"""

from __future__ import annotations

import os
import threading
import time
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass
from typing import Any

import numpy as np

from renderer_sim._errors import RendererInputError
from renderer_sim.mixed_reality.animation import Animator
from renderer_sim.mixed_reality.calibration import Calibration
from renderer_sim.mixed_reality.camera import CameraFeed
from renderer_sim.mixed_reality.camera_lighting import renderer_for
from renderer_sim.mixed_reality.hpo import HPODisplay
from renderer_sim.mixed_reality.scene import MRScene

__all__ = ["GivenFrames", "RenderJob", "assign_modules", "release_cached", "render_modules"]


@dataclass(frozen=True, eq=False)
class RenderJob:
    """What every worker needs to make its renderer (sent once per render)."""

    #: Unique per render: a worker's cached renderer belongs to one job.
    key: str
    scene: MRScene
    display: HPODisplay
    tessellation_m: float | None = None
    calibration: Calibration | None = None
    skip: bool = True
    #: ``(name, width, height)`` of the client's camera, when frames come with pictures.
    camera: tuple[str, int, int] | None = None


class GivenFrames(CameraFeed):
    """A camera feed that shows the picture it was given for a time (:meth:`give`)."""

    def __init__(self, name: str, width: int, height: int):
        self.name, self.width, self.height = name, int(width), int(height)
        self._t: float | None = None
        self._frame: np.ndarray | None = None

    def give(self, t_s: float, frame: np.ndarray) -> None:
        self._t, self._frame = t_s, frame

    def frame(self, t_s: float) -> np.ndarray:
        if self._frame is None or self._t != t_s:
            raise RendererInputError(f"no camera picture was sent for t = {t_s:g} s")
        return self._frame


def assign_modules(modules: list[int], n_workers: int) -> list[list[int]]:
    """``modules`` over ``n_workers`` workers, striped (module ``modules[i]`` to worker
    ``i % n``), so that neighbouring modules, which cost about the same, spread evenly; a
    worker with none is left out."""
    if n_workers < 1:
        raise RendererInputError(f"need at least one worker, got {n_workers}")
    parts = [modules[i::n_workers] for i in range(n_workers)]
    return [p for p in parts if p]


class _Entry:
    def __init__(self, job: RenderJob):
        self.feed = GivenFrames(*job.camera) if job.camera is not None else None
        self.renderer = renderer_for(job.scene, job.display,
                                     tessellation_m=job.tessellation_m, camera=self.feed,
                                     calibration=job.calibration, skip=job.skip)
        self.animator = Animator(self.renderer)

    def release(self) -> None:
        self.renderer.release()


#: The worker process's renderers, by job key (at most :data:`_KEEP`).
_CACHE: dict[str, _Entry] = {}
_KEEP = 1
#: The one thread that owns the worker's GL contexts.
_GL = ThreadPoolExecutor(max_workers=1, thread_name_prefix="mr-gl")
_LOCK = threading.Lock()


def _worker_address() -> str:
    try:
        from distributed import get_worker  # only present on a dask worker

        return str(get_worker().address)
    except (ImportError, ValueError):
        return f"pid:{os.getpid()}"


def _render(job: RenderJob, modules: list[int], t_s: float,
            picture: np.ndarray | None) -> dict[str, Any]:
    t0 = time.perf_counter()
    entry = _CACHE.get(job.key)
    made = entry is None
    if entry is None:
        while len(_CACHE) >= _KEEP:
            _CACHE.pop(next(iter(_CACHE))).release()
        entry = _CACHE[job.key] = _Entry(job)
    t1 = time.perf_counter()
    if picture is not None and entry.feed is not None:
        entry.feed.give(t_s, picture)
    entry.animator.apply(t_s)
    images = np.stack([entry.renderer.render_module(k, t_s) for k in modules])
    t2 = time.perf_counter()
    st = entry.renderer.stats
    return {"images": images, "modules": list(modules), "t_s": t_s, "pid": os.getpid(),
            "setup_s": t1 - t0 if made else 0.0, "render_s": t2 - t1, "made_renderer": made,
            "camera_uploads": st.camera_uploads, "shadow_passes": st.shadow_passes,
            "modules_skipped": st.modules_skipped, "modules_rendered": st.modules_rendered}


def render_modules(job: RenderJob, modules: list[int], t_s: float,
                   picture: np.ndarray | None = None) -> dict[str, Any]:
    """A dask task: ``modules``' images at ``t_s`` on this worker's renderer for ``job``
    (made on the first task), with the camera ``picture`` the client read for ``t_s``.

    Returns ``{"images": (M, H, W, 3) uint8, "modules", "worker", "pid", "setup_s",
    "render_s", "made_renderer", ...}`` (the renderer's counters so far).
    """
    with _LOCK:
        out = _GL.submit(_render, job, modules, t_s, picture).result()
    out["worker"] = _worker_address()
    return out


def release_cached() -> int:
    """Release this process's cached renderers (a dask ``client.run`` target); returns how
    many there were."""
    def drop() -> int:
        n = len(_CACHE)
        while _CACHE:
            _CACHE.popitem()[1].release()
        return n

    with _LOCK:
        return _GL.submit(drop).result()
