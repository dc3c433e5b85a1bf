"""Driving the simulator from a live pose feed, frame by frame, into a display sink.

A live session pushes poses into a :class:`PoseBuffer` as they arrive (from the tracker,
through the delay line), and calls :meth:`LiveRenderer.step` once per display refresh. The
simulated raster runs on the host clock from ``t0_ns``; a frame can be rendered only once
its whole scan-out interval has passed (every line needs the poses up to its own latch), so
``step`` renders the newest *complete* frame and presents it. The simulation itself adds no
latency beyond its model; the display that shows the result adds its own presentation delay,
which a session measures and records as its baseline.
"""

from __future__ import annotations

import time

import numpy as np

from renderer_sim._errors import RendererInputError
from renderer_sim.simulator import FrameResult, JITRenderer
from renderer_sim.sinks import Clock, PresentInfo, Sink
from renderer_sim.timeline import PoseTimeline

__all__ = ["LiveRenderer", "PoseBuffer"]


class PoseBuffer:
    """Eye poses pushed as they arrive, kept for a bounded window of host time.

    Parameters
    ----------
    keep_ns : int
        How much history to keep behind the newest pose (default 2 s: enough for the
        frame-pipeline policies and any injected latency up to about a second).
    """

    def __init__(self, keep_ns: int = 2_000_000_000):
        if keep_ns <= 0:
            raise RendererInputError(f"keep_ns must be positive, got {keep_ns}")
        self.keep_ns = int(keep_ns)
        self._t = np.zeros(0, dtype=np.int64)
        self._s = np.zeros(0, dtype=np.int64)
        self._l = np.zeros((0, 3))
        self._r = np.zeros((0, 3))

    def push(self, t_ns: np.ndarray, left_m: np.ndarray, right_m: np.ndarray,
             sample_t_ns: np.ndarray | None = None) -> None:
        """Append poses (t_ns strictly after the newest held)."""
        t = np.atleast_1d(np.asarray(t_ns, dtype=np.int64))
        if t.size == 0:
            return
        left = np.asarray(left_m, dtype=np.float64).reshape(t.size, 3)
        right = np.asarray(right_m, dtype=np.float64).reshape(t.size, 3)
        s = t if sample_t_ns is None else np.atleast_1d(np.asarray(sample_t_ns, np.int64))
        if self._t.size and t[0] <= self._t[-1]:
            raise RendererInputError(f"pose times must increase: {t[0]} after {self._t[-1]}")
        # Validate through PoseTimeline (monotonic, finite, sample <= t) before keeping.
        PoseTimeline(t, left, right, sample_t_ns=s)
        self._t = np.concatenate([self._t, t])
        self._s = np.concatenate([self._s, s])
        self._l = np.concatenate([self._l, left])
        self._r = np.concatenate([self._r, right])
        cut = int(np.searchsorted(self._t, self._t[-1] - self.keep_ns, side="left"))
        if cut > 0:
            self._t, self._s = self._t[cut:], self._s[cut:]
            self._l, self._r = self._l[cut:], self._r[cut:]

    def __len__(self) -> int:
        return int(self._t.size)

    @property
    def newest_ns(self) -> int | None:
        return int(self._t[-1]) if self._t.size else None

    def timeline(self) -> PoseTimeline:
        """The poses held, as a timeline."""
        if not self._t.size:
            raise RendererInputError("the pose buffer is empty")
        return PoseTimeline(self._t, self._l, self._r, sample_t_ns=self._s)


class LiveRenderer:
    """Renders the newest complete frame from a :class:`PoseBuffer` and presents it.

    Parameters
    ----------
    renderer : JITRenderer
        Its ``t0_ns`` anchors the simulated raster on the host clock.
    sink : renderer_sim.sinks.Sink, optional
        A window, a PNG or video writer, or a headless sink; None presents nothing.
    clock : callable
        Host monotonic clock in ns.
    metrics_only : bool
        Skip the pixels (and the sink): the log and metrics only.
    """

    def __init__(self, renderer: JITRenderer, sink: Sink | None = None, *,
                 clock: Clock = time.monotonic_ns, metrics_only: bool = False):
        self.renderer = renderer
        self.sink = sink
        self.clock = clock
        self.metrics_only = metrics_only
        self.last_frame: int | None = None
        m = renderer.config.mode
        self._frame_ticks = m.frame_ticks
        self._mode = m

    def complete_frame(self, now_ns: int) -> int:
        """Index of the newest frame whose scan-out has ended by ``now_ns`` (may be < 0)."""
        ticks = int(self._mode.ns_to_ticks(now_ns - self.renderer.t0_ns))
        return ticks // self._frame_ticks - 1

    def step(self, buffer: PoseBuffer, *, now_ns: int | None = None
             ) -> tuple[FrameResult, PresentInfo | None] | None:
        """Render and present the newest complete frame not yet shown.

        Returns ``(FrameResult, PresentInfo or None)``, or None when no new frame is complete
        or the buffer is still empty.
        """
        now = self.clock() if now_ns is None else int(now_ns)
        f = self.complete_frame(now)
        if f < 0 or (self.last_frame is not None and f <= self.last_frame) or not len(buffer):
            return None
        res = self.renderer.render_frame(buffer.timeline(), f, metrics_only=self.metrics_only)
        info = None
        if self.sink is not None and res.image is not None:
            info = self.sink.present(res.image)
        self.last_frame = f
        return res, info
