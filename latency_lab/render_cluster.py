"""``latency-lab render --workers N`` / ``--scheduler ADDRESS``: a display rendered on
dask.distributed, the engine the design sweeps use (:mod:`latency_lab.sweep`).

:class:`RenderCluster` starts a LocalCluster of N worker processes (one thread each), or
connects to the scheduler at ADDRESS (within dask's connect timeout,
``distributed.comm.timeouts.connect``, e.g. ``DASK_DISTRIBUTED__COMM__TIMEOUTS__CONNECT=5s``),
and splits the modules over the workers present at the start
(:func:`~renderer_sim.mixed_reality.distributed.assign_modules`: striped). The job (scene,
display, options) is scattered to every worker once; each frame the client reads the camera
picture once, scatters it to the workers and submits one task per worker, pinned to it, that
renders its modules on the worker's cached renderer
(:func:`~renderer_sim.mixed_reality.distributed.render_modules`). The client puts the images
back in module order.

Failures are one line: a scheduler that does not answer (exit 1, naming the address and the
timeout), a malformed address (exit 2), a worker that leaves while frames are outstanding
(:class:`WorkerLost`, exit 1: the task pinned to it cannot finish; a LocalCluster's nanny
restarts the process under another address, which does not count), and a task's own error
(a bad scene as the library raises it).
"""

from __future__ import annotations

import contextlib
import logging
import os
import time
import uuid
from collections.abc import Iterator
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from latency_lab.errors import CLIError
from renderer_sim.mixed_reality.distributed import RenderJob, assign_modules, render_modules

__all__ = ["FrameResult", "RenderCluster", "WorkerLost", "connect_timeout_s", "describe",
           "maybe_cluster"]

#: How often the client looks for lost workers while it waits for a frame, seconds.
POLL_S = 0.2


class WorkerLost(CLIError):
    """A worker that held part of a frame left the cluster (exit 1)."""

    def __init__(self, message: str, worker: str):
        super().__init__(message, 1)
        self.worker = worker


@dataclass
class FrameResult:
    """One frame from the cluster."""

    t_s: float
    #: (M, H, W, 3) uint8, in the order of the modules asked for.
    images: np.ndarray
    #: Per task: worker, pid, modules, setup_s, render_s, ...
    tasks: list[dict[str, Any]] = field(default_factory=list)
    #: Client-side seconds: scatter of the picture, submit to last result, assembly.
    scatter_s: float = 0.0
    wait_s: float = 0.0
    assembly_s: float = 0.0
    wall_s: float = 0.0

    @property
    def render_s(self) -> float:
        """The slowest worker's render time (its GL work, setup excluded)."""
        return max(t["render_s"] for t in self.tasks)

    @property
    def overhead_s(self) -> float:
        """What the frame cost beyond the slowest worker's rendering: scheduling, transfer
        of the picture and the images, assembly (and any setup)."""
        return max(0.0, self.wall_s - self.render_s)


def connect_timeout_s() -> float:
    """dask's connect timeout (``distributed.comm.timeouts.connect``), seconds."""
    import dask
    from dask.utils import parse_timedelta

    return float(parse_timedelta(dask.config.get("distributed.comm.timeouts.connect")))


class RenderCluster:
    """A dask cluster to render on (see the module notes); a context manager.

    Parameters
    ----------
    workers : int, optional
        Start a LocalCluster of this many worker processes.
    scheduler : str, optional
        Or use the scheduler at this address (``tcp://host:8786``).
    """

    def __init__(self, *, workers: int | None = None, scheduler: str | None = None):
        if (workers is None) == (scheduler is None):
            raise CLIError("render: give --workers N or --scheduler ADDRESS, not both")
        if workers is not None and workers < 1:
            raise CLIError(f"render: --workers must be an integer >= 1, got {workers}")
        self.n_requested = workers
        self.scheduler = scheduler
        self.client: Any = None
        self.cluster: Any = None
        self.workers: list[str] = []
        self._job: Any = None
        self._stack = contextlib.ExitStack()

    # -- start and stop -----------------------------------------------------------------
    def __enter__(self) -> RenderCluster:
        try:
            self._start()
        except BaseException:
            self.close()
            raise
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    def _start(self) -> None:
        try:
            # Optional (the [sweep] extra) and heavy: only a cluster render needs it.
            from distributed import Client, LocalCluster
        except ImportError:  # pragma: no cover - dev installs have it
            raise CLIError("render --workers/--scheduler needs dask.distributed: pip install "
                           "'latency-lab[sweep]'", 1) from None
        quiet = logging.getLogger("distributed")
        level = quiet.level
        quiet.setLevel(logging.CRITICAL)  # a worker's loss is reported as one line, below
        self._stack.callback(quiet.setLevel, level)
        if self.scheduler:
            timeout = connect_timeout_s()
            try:
                self.client = Client(self.scheduler, timeout=f"{timeout}s")
            except ValueError as e:
                raise CLIError(f"render: --scheduler {self.scheduler!r} is not a dask "
                               f"scheduler address ({e}); e.g. tcp://host:8786") from None
            except OSError:
                raise CLIError(
                    f"render: --scheduler {self.scheduler}: no dask scheduler answered within "
                    f"{timeout:g} s (dask's distributed.comm.timeouts.connect); start one "
                    f"(dask scheduler) or check the address", 1) from None
            try:
                self.client.wait_for_workers(1, timeout=timeout)
            except TimeoutError:
                raise CLIError(f"render: --scheduler {self.scheduler}: the scheduler has no "
                               f"workers (waited {timeout:g} s); start some (dask worker "
                               f"{self.scheduler} --nthreads 1)", 1) from None
        else:
            n = int(self.n_requested or 1)
            try:
                self.cluster = LocalCluster(
                    n_workers=n, threads_per_worker=1, processes=True, dashboard_address=None,
                    silence_logs=logging.CRITICAL,
                    scheduler_kwargs={"dashboard_address": "127.0.0.1:0"})
            except Exception as e:  # dask's own errors, e.g. a worker that fails to start
                raise CLIError(f"render: --workers {n}: the local dask cluster did not "
                               f"start ({type(e).__name__}: {e})", 1) from None
            self.client = Client(self.cluster)
        self.workers = sorted(self.client.scheduler_info(n_workers=-1)["workers"])

    def close(self) -> None:
        client, cluster = self.client, self.cluster
        self.client = self.cluster = None
        if client is not None:
            if cluster is None and self.workers:  # someone else's workers: free our GL
                with contextlib.suppress(Exception):
                    from renderer_sim.mixed_reality.distributed import release_cached

                    alive = set(client.scheduler_info(n_workers=-1)["workers"])
                    client.run(release_cached, workers=[w for w in self.workers
                                                        if w in alive])
            with contextlib.suppress(Exception):
                client.close()
        if cluster is not None:
            with contextlib.suppress(Exception):
                cluster.close()
        self._stack.close()

    # -- rendering ----------------------------------------------------------------------
    def start_job(self, job_kw: dict[str, Any], modules: list[int],
                  workers: list[str] | None = None) -> list[tuple[str, list[int]]]:
        """Send the job (:class:`RenderJob`'s fields but ``key``) to the workers, once, and
        split ``modules`` over them (``workers``: a subset to use; default all). Returns
        ``[(worker, its modules)]``."""
        use = list(workers) if workers is not None else list(self.workers)
        parts = assign_modules(list(modules), len(use))
        self.assignment = list(zip(use, parts, strict=False))
        job = RenderJob(key=uuid.uuid4().hex, **job_kw)
        self._job = self.client.scatter(job, broadcast=True, hash=False,
                                        workers=[w for w, _ in self.assignment])
        return self.assignment

    def render(self, t_s: float, picture: np.ndarray | None = None, *,
               label: str = "") -> FrameResult:
        """One frame: every worker's modules at ``t_s`` with the camera ``picture``."""
        return self.collect(self.submit(t_s, picture), label=label)

    def submit(self, t_s: float, picture: np.ndarray | None = None,
               only: list[int] | None = None) -> dict[str, Any]:
        """Submit a frame's tasks (``only``: those of these indices of the assignment, one
        after another for :meth:`collect`); returns what :meth:`collect` waits for."""
        t0 = time.perf_counter()
        pic = None
        targets = [self.assignment[i] for i in (only if only is not None
                                                 else range(len(self.assignment)))]
        try:
            if picture is not None:
                pic = self.client.scatter(picture, broadcast=True, hash=False,
                                          workers=[w for w, _ in targets])
            t1 = time.perf_counter()
            futs = [self.client.submit(render_modules, self._job, mods, t_s, pic, workers=[w],
                                       allow_other_workers=False, pure=False)
                    for w, mods in targets]
        except Exception as e:
            _raise_if_lost(e, f"t = {t_s:g} s")
            raise
        return {"t_s": t_s, "futures": futs, "targets": targets, "t0": t0,
                "scatter_s": t1 - t0, "picture": pic}

    def collect(self, sub: dict[str, Any], *, label: str = "") -> FrameResult:
        """Wait for a submitted frame; :class:`WorkerLost` if a worker it needs leaves."""
        from distributed import wait

        futs, targets = sub["futures"], sub["targets"]
        what = label or f"t = {sub['t_s']:g} s"
        t1 = time.perf_counter()
        while True:
            try:
                wait(futs, timeout=POLL_S)
                break
            except TimeoutError:
                pass
            except Exception as e:
                _raise_if_lost(e, what)
                raise
            alive = set(self.client.scheduler_info(n_workers=-1)["workers"])
            for (w, mods), f in zip(targets, futs, strict=True):
                if w not in alive and f.status != "finished":
                    raise WorkerLost(
                        f"render: dask worker {w} left while rendering "
                        f"{what} (modules {_span(mods)})", w
                    ) from None
        try:
            results = self.client.gather(futs)
        except Exception as e:
            _raise_if_lost(e, what)
            raise
        t2 = time.perf_counter()
        images = np.concatenate([r.pop("images") for r in results])
        order = np.argsort([k for r in results for k in r["modules"]], kind="stable")
        images = images[order]
        t3 = time.perf_counter()
        return FrameResult(t_s=sub["t_s"], images=images, tasks=results,
                           scatter_s=sub["scatter_s"], wait_s=t2 - t1, assembly_s=t3 - t2,
                           wall_s=t3 - sub["t0"])


def _raise_if_lost(e: BaseException, what: str) -> None:
    """:class:`WorkerLost` for what dask raises when a worker died: its task is
    KilledWorker, or, where the scattered job or picture it held went with it, the futures
    are cancelled (FuturesCancelledError, CancelledError), in gather, in wait or in the next
    frame's submit, whichever a loaded machine reaches first."""
    name = type(e).__name__
    if name in ("KilledWorker", "FuturesCancelledError", "CancelledError"):
        raise WorkerLost(f"render: a dask worker left while rendering {what} ({name})",
                         "?") from None


def _span(mods: list[int]) -> str:
    if len(mods) <= 4:
        return ", ".join(map(str, mods))
    return f"{mods[0]}, {mods[1]}, ... {mods[-1]}; {len(mods)} modules"


def describe(cluster: RenderCluster) -> dict[str, Any]:
    """The cluster for a manifest."""
    return {"scheduler": cluster.scheduler or "LocalCluster",
            "workers": len(cluster.workers),
            "assignment": "striped (module i to worker i mod N)",
            "host_cpus": os.cpu_count() or 1, "connect_timeout_s": (
                connect_timeout_s() if cluster.scheduler else None)}


@contextlib.contextmanager
def maybe_cluster(workers: int | None, scheduler: str | None) -> Iterator[RenderCluster | None]:
    """A :class:`RenderCluster` when either is given, else None."""
    if workers is None and scheduler is None:
        yield None
        return
    with RenderCluster(workers=workers, scheduler=scheduler) as c:
        yield c

