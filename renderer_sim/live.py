"""Driving the simulator from a live pose feed, frame by frame, into a display sink.

A live session pushes poses into a :class:`PoseBuffer` as they arrive (from the tracker,
through the delay line), and calls :meth:`LiveRenderer.step` once per display refresh. The
simulated raster runs on the host clock from ``t0_ns``; a frame can be rendered only once
its whole scan-out interval has passed (every line needs the poses up to its own latch), so
``step`` renders the newest *complete* frame and presents it. The simulation itself adds no
latency beyond its model; the display that shows the result adds its own presentation delay,
which a session measures and records as its baseline.

A live session does better with :meth:`LiveRenderer.draw_now`: with the simulated raster
aligned to the real display's refresh, it draws frame ``f`` (or one frameslice of it) *just
before* the display scans it out. A line whose latch lies after the newest pose held takes
that newest pose, so under the ``scanline`` policy every line is drawn from the newest pose
available at that moment (``frame:K`` and ``lines:N`` still latch where their policy says).
The raster helpers (:meth:`~LiveRenderer.vblank_ns`, :meth:`~LiveRenderer.line_photon_ns`,
:meth:`~LiveRenderer.slice_bounds`) give the deadlines.

With the GL kernel (``RenderConfig(kernel="gl")``) made in a window's context
(``JITRenderer(gl_ctx=window.gl_context)``), :meth:`~LiveRenderer.draw_now` draws the lines in
place, into the window's frame target (:meth:`renderer_sim.window.Window.frame_target`), and
presents that: no pixel comes back to the CPU and none goes up again. The pixels are the same,
bit for bit (the GL kernel is exact); the result's ``image`` is then None.
"""

from __future__ import annotations

import dataclasses
import itertools
import time
from typing import Any

import numpy as np

from renderer_sim._errors import RendererInputError
from renderer_sim.simulator import EYE_RIGHT, FrameResult, JITRenderer, LineLog, _summary
from renderer_sim.sinks import Clock, PresentInfo, Sink
from renderer_sim.timeline import PoseTimeline

__all__ = ["LiveRenderer", "PoseBuffer", "slice_result"]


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
        self._timeline: PoseTimeline | None = None  # made on demand, until the next push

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
        self._timeline = None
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
        """The poses held, as a timeline (the same object until the next :meth:`push`)."""
        if not self._t.size:
            raise RendererInputError("the pose buffer is empty")
        if self._timeline is None:  # checked once per push: a frameslice loop asks often
            self._timeline = PoseTimeline(self._t, self._l, self._r, sample_t_ns=self._s)
        return self._timeline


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

    # -- drawing just in time (a live session's loop) ------------------------------------
    def vblank_ns(self, frame: int) -> int:
        """Host time at which the vertical blank before ``frame`` begins (the end of the
        previous frame's last active line): a vsync present must be queued by then."""
        m = self._mode
        tick = (int(frame) * m.v_total - (m.v_total - m.v_active)) * m.h_total
        return self.renderer.t0_ns + int(m.ticks_to_ns(tick))

    def line_photon_ns(self, frame: int, index: np.ndarray | int) -> np.ndarray:
        """Photon time of the first drawn pixel of drawn lines ``index`` (indices into
        ``renderer.lines``) of ``frame``, ns."""
        r = self.renderer
        lines = r.lines[np.asarray(index)]
        tick = self._mode.pixel_tick(int(frame), lines, r.xa + r.x_off)
        return r.t0_ns + self._mode.ticks_to_ns(tick)

    def slice_bounds(self, n: int) -> list[tuple[int, int]]:
        """The drawn lines split into ``n`` contiguous frameslices, as ``(start, stop)``
        indices into ``renderer.lines`` (sizes differ by at most one line)."""
        count = int(self.renderer.lines.size)
        if not isinstance(n, int | np.integer) or isinstance(n, bool) or not 1 <= n <= count:
            raise RendererInputError(f"the number of frameslices must be in 1..{count}, "
                                     f"got {n!r}")
        edges = [round(i * count / n) for i in range(int(n) + 1)]
        return list(itertools.pairwise(edges))

    def draw_now(self, buffer: PoseBuffer, frame: int, *,
                 lines: tuple[int, int] | None = None
                 ) -> tuple[FrameResult, PresentInfo | None]:
        """Draw ``frame`` now from the poses held and present it at once.

        Every line whose latch time lies after the newest pose in ``buffer`` takes the newest
        pose (under the ``scanline`` policy: all of them, when called before the frame's
        scan-out). ``lines`` = ``(start, stop)`` (drawn-line indices, e.g. from
        :meth:`slice_bounds`) names the frameslice this draw is for: only its lines are drawn
        (the others keep what earlier slices drew, so the picture presented is whole and a
        tear shows the new slice wherever the raster is), and the result's log and summary
        cover those lines only. Returns ``(FrameResult, PresentInfo or None)``;
        :attr:`last_frame` is updated.
        """
        if not len(buffer):
            raise RendererInputError("the pose buffer is empty: nothing to draw from")
        in_place = self.draws_in_place
        res = self.renderer.render_frame(buffer.timeline(), int(frame),
                                         metrics_only=self.metrics_only or in_place,
                                         lines=lines)
        info = None
        if in_place:
            res = self._draw_in_place(res, lines)
            info = self.sink.present_target()  # type: ignore[union-attr]
        elif self.sink is not None and res.image is not None:
            info = self.sink.present(res.image)
        self.last_frame = int(frame)
        if lines is not None:
            a, b = int(lines[0]), int(lines[1])
            if not 0 <= a < b <= self.renderer.lines.size:
                raise RendererInputError(f"lines must be (start, stop) within 0.."
                                         f"{self.renderer.lines.size}, got {lines!r}")
            res = slice_result(res, a, b)
        return res, info


    @property
    def draws_in_place(self) -> bool:
        """Whether :meth:`draw_now` draws into the sink's frame target (module notes): the
        GL kernel, in fixed point, on a latched policy, made in the sink's own context."""
        r, sink = self.renderer, self.sink
        cfg = r.config
        return (not self.metrics_only and sink is not None and cfg.kernel == "gl"
                and cfg.fixed is not None and r._policy.kind != "pixel"
                and hasattr(sink, "frame_target") and r._gl_ctx is not None
                and r._gl_ctx is getattr(sink, "gl_context", None))

    def _draw_in_place(self, res: FrameResult, lines: tuple[int, int] | None) -> FrameResult:
        """Draw the lines of a metrics-only result into the sink's frame target with the
        renderer's GL kernels (the coefficients are the log's), and count the clamped
        pixels as a drawn frame does."""
        r, cfg, log = self.renderer, self.renderer.config, res.log
        assert cfg.fixed is not None
        a, b = (0, r.lines.size) if lines is None else (int(lines[0]), int(lines[1]))
        h, w = r.shape[:2]
        fbo = self.sink.frame_target(w, h, 1 if r.channels == 1 else 3)  # type: ignore[union-attr]
        ly = log.line[a:b]
        if cfg.stereo is not None:  # a line shows one eye: clear the one it showed before
            top, bottom = int(ly[0]), int(ly[-1])
            fbo.clear(0.0, 0.0, 0.0, 0.0, viewport=(0, h - 1 - bottom, w, bottom - top + 1))
        n = b - a
        chan = (np.where(log.eye[a:b] == EYE_RIGHT, 1, 0).astype(np.int64) if cfg.stereo
                else np.zeros(n, dtype=np.int64))
        planes = len(r._planes)
        clamped = np.zeros(n, dtype=np.int64)
        for i in range(planes):
            ch = chan if planes == 1 else np.full(n, i, dtype=np.int64)
            clamped += r._gl_kernel(i).draw_to(
                fbo, ly, log.row[a:b], log.s0_fx[a:b], log.ds_fx[a:b], ch, r.x_off, r.xa,
                r.xb, cfg.fixed.frac_bits, cfg.fixed.weight_bits, cfg.blend == "nearest")
        log.clamped[a:b] = clamped
        log.reused[:] = True
        log.reused[a:b] = False
        return FrameResult(res.frame, None, log, _summary(log))


def slice_result(res: FrameResult, start: int, stop: int) -> FrameResult:
    """The drawn lines ``start:stop`` of a frame's result: its log cut to them and their
    summary (the image is the whole frame's)."""
    if (start, stop) == (0, res.log.line.size):
        return res
    cols: dict[str, Any] = {k: v[start:stop] for k, v in res.log.as_columns().items()}
    log: LineLog = dataclasses.replace(res.log, **cols)
    return FrameResult(res.frame, res.image, log, _summary(log))
