"""Beam-raced frameslices: the presentation mode, the slice scheduler and a virtual raster.

With vsync off, a frame split into ``N`` horizontal slices can be drawn slice by slice, each
with its own lines' latch table, just before the raster reaches it (Blur Busters' "beam
racing"): the modern equivalent of the paper's per-hsync register load.

- :func:`parse_present` reads ``--present vsync|frameslices:N|auto`` into a
  :class:`PresentMode`.
- :class:`SliceScheduler` takes a :class:`~renderer_sim.raster_clock.RasterClock` and the
  mode and says which slice to draw next, when to start it and its deadline (the raster
  reaching the slice's first line; for vsync, the start of the vertical blank before the
  frame). It keeps a running estimate of the draw time (a high quantile of the recent draws)
  and counts every slice that missed (done after its deadline, or skipped because it could
  not be done in time). Pure: timestamps in, deadlines out; the window drives it.
- :class:`VirtualRaster` is an exact raster (every line's time known to the ns, optional
  timestamp jitter, dropped vblank reports, a change of refresh rate), and
  :func:`simulate` runs the scheduler against it, returning for every displayed line its
  photon time and the time of the pose it was drawn with.

Photon time of a line: the scan-out of its first pixel. A present shows, on every line it
covers, from the moment it is done (tearing) or from the next vertical blank (vsync); a line
shows the latest present covering it that was visible when the raster reached it.
"""

from __future__ import annotations

from collections import deque
from collections.abc import Callable, Iterable
from dataclasses import dataclass

import numpy as np

from renderer_sim._errors import RendererInputError
from renderer_sim.frame_timing import FrameTiming
from renderer_sim.raster_clock import RasterClock
from renderer_sim.timing import VGA_60, VideoMode

__all__ = [
    "PRESENT_FORMS",
    "PresentMode",
    "SimResult",
    "SlicePlan",
    "SliceRecord",
    "SliceScheduler",
    "VirtualRaster",
    "parse_present",
    "simulate",
]

#: The valid ``--present`` forms, for messages.
PRESENT_FORMS = "vsync, frameslices:N (N an integer, 1 <= N <= the active lines) or auto"


@dataclass(frozen=True)
class PresentMode:
    """A presentation mode.

    Attributes
    ----------
    kind : str
        ``"vsync"``, ``"frameslices"`` or ``"auto"`` (not yet resolved: see :meth:`resolve`).
    slices : int
        1 for vsync, N for frameslices, 0 for auto.
    """

    kind: str
    slices: int

    def __post_init__(self) -> None:
        ok = {"vsync": self.slices == 1, "frameslices": self.slices >= 1,
              "auto": self.slices == 0}
        if not ok.get(self.kind, False):
            raise RendererInputError(f"invalid present mode {self.kind!r} with {self.slices} "
                                     f"slices; --present takes {PRESENT_FORMS}")

    def __str__(self) -> str:
        return f"frameslices:{self.slices}" if self.kind == "frameslices" else self.kind

    @property
    def tearing(self) -> bool:
        """Presents show at once (vsync off)."""
        return self.kind == "frameslices"

    def resolve(self, *, can_tear: bool, slices: int = 16) -> PresentMode:
        """The mode that runs: ``auto`` is ``frameslices:slices`` where tearing is possible
        and ``vsync`` elsewhere; other modes are themselves."""
        if self.kind != "auto":
            return self
        return PresentMode("frameslices", slices) if can_tear else PresentMode("vsync", 1)


def parse_present(text: str, *, mode: VideoMode = VGA_60) -> PresentMode:
    """``vsync``, ``frameslices:N`` or ``auto`` as a :class:`PresentMode`; a
    :class:`RendererInputError` naming ``--present`` and the valid forms for anything else
    (N of 0, negative, not an integer, or more than ``mode.v_active`` lines)."""
    s = text.strip().lower() if isinstance(text, str) else None
    if s in ("vsync", "auto"):
        return PresentMode(s, 1 if s == "vsync" else 0)
    if s is not None and s.startswith("frameslices:"):
        n_text = s.partition(":")[2].strip()
        if n_text.isdigit() and 1 <= int(n_text) <= mode.v_active:
            return PresentMode("frameslices", int(n_text))
        raise RendererInputError(
            f"--present {text!r}: N must be an integer from 1 to {mode.v_active} (the active "
            f"lines of {mode.name}); --present takes {PRESENT_FORMS}")
    raise RendererInputError(f"--present {text!r} is not a present mode; --present takes "
                             f"{PRESENT_FORMS}")


def slice_bounds(v_active: int, n: int) -> tuple[tuple[int, int], ...]:
    """``n`` slices of ``v_active`` lines as ``(first_line, end_line)``, sizes within one."""
    edges = [i * v_active // n for i in range(n + 1)]
    return tuple((edges[i], edges[i + 1]) for i in range(n))


@dataclass(frozen=True)
class SlicePlan:
    """A slice to draw.

    Attributes
    ----------
    frame, slice : int
        The raster clock's frame number and the slice within the frame.
    first_line, end_line : int
        Its lines, ``first_line <= y < end_line``.
    start_ns : int
        When to start drawing it (never before the time :meth:`SliceScheduler.next_slice`
        was asked at).
    deadline_ns : int
        It must be done by then: the raster reaching ``first_line`` (tearing), or the start
        of the vertical blank before the frame (vsync).
    photon_first_ns, photon_last_ns : int
        Predicted scan-out of its first and last lines when it is on time.
    """

    frame: int
    slice: int
    first_line: int
    end_line: int
    start_ns: int
    deadline_ns: int
    photon_first_ns: int
    photon_last_ns: int


@dataclass(frozen=True)
class SliceRecord:
    """What happened to a planned slice: drawn from ``start_ns`` to ``end_ns`` (both None
    when it was skipped); ``missed`` when done after its deadline or skipped."""

    plan: SlicePlan
    start_ns: int | None
    end_ns: int | None
    missed: bool
    pose_ns: int | None = None

    def timing(self, period_ns: int) -> FrameTiming:
        """As a :class:`~renderer_sim.frame_timing.FrameTiming` (a skipped slice has no
        draw: present time is its deadline, render time 0). The lag is the predicted photon
        time of the slice's middle line minus the pose time, a frame later when it missed."""
        p = self.plan
        lag = None
        if self.pose_ns is not None:
            mid = (p.photon_first_ns + p.photon_last_ns) // 2
            lag = mid + (period_ns if self.missed else 0) - self.pose_ns
        done = self.end_ns if self.end_ns is not None else p.deadline_ns
        drawn = self.start_ns is not None and self.end_ns is not None
        render = (self.end_ns - self.start_ns
                  if self.start_ns is not None and self.end_ns is not None else 0)
        return FrameTiming(done, lag, self.missed, p.slice, render, presented=drawn)


def _check_int(name: str, v: object, lo: int) -> int:
    if isinstance(v, bool) or not isinstance(v, int | np.integer) or v < lo:
        raise RendererInputError(f"{name} must be an integer >= {lo}, got {v!r}")
    return int(v)


class SliceScheduler:
    """Which slice to draw next, when to start it and by when it must be done.

    Parameters
    ----------
    raster : RasterClock
    present : PresentMode or str
        ``vsync`` (one slice, done before the vertical blank; it shows from the next frame's
        first line) or ``frameslices:N`` (tearing; slice ``i`` done before the raster
        reaches its first line). ``auto`` must be resolved first.
    margin_ns : int
        Added to the draw-time estimate: a slice starts ``estimate + margin`` before its
        deadline.
    quantile : float
        The draw-time estimate is this quantile of the last ``history`` draw times.
    initial_draw_ns : int
        The estimate before any draw has been recorded.
    clock : callable () -> int, optional
        For :meth:`next_slice` without a time; default the raster clock's.
    span : (int, int), optional
        The raster lines the slices cover, ``first <= y < end`` (default: every active line,
        ``(0, v_active)``): a picture smaller than the mode is sliced over its own lines.
    """

    def __init__(self, raster: RasterClock, present: PresentMode | str, *,
                 margin_ns: int = 100_000, quantile: float = 0.95, history: int = 64,
                 initial_draw_ns: int = 500_000, clock: Callable[[], int] | None = None,
                 span: tuple[int, int] | None = None) -> None:
        if isinstance(present, str):
            present = parse_present(present, mode=raster.mode)
        if present.kind == "auto":
            raise RendererInputError("SliceScheduler needs a resolved present mode; call "
                                     "PresentMode.resolve(can_tear=...) on 'auto' first")
        first, end = (0, raster.mode.v_active) if span is None else span
        if not (isinstance(first, int | np.integer) and isinstance(end, int | np.integer)
                and 0 <= first < end <= raster.mode.v_active):
            raise RendererInputError(f"span must be (first, end) lines with 0 <= first < end "
                                     f"<= {raster.mode.v_active}, got {span!r}")
        if present.slices > end - first:
            raise RendererInputError(f"--present {present}: more slices than the "
                                     f"{end - first} active lines")
        if not 0.0 < quantile <= 1.0:
            raise RendererInputError(f"quantile must be in (0, 1], got {quantile!r}")
        self.raster = raster
        self.present = present
        self.margin_ns = _check_int("margin_ns", margin_ns, 0)
        self.quantile = float(quantile)
        self._draws: deque[int] = deque(maxlen=_check_int("history", history, 1))
        self._initial = _check_int("initial_draw_ns", initial_draw_ns, 0)
        self._clock = clock if clock is not None else (lambda: raster._now(None))
        self.bounds = tuple((int(first) + a, int(first) + b)
                            for a, b in slice_bounds(int(end - first), present.slices))
        self._estimate = self._initial
        self._last: int | None = None  # global index frame * N + slice of the last plan
        self.records: list[SliceRecord] = []
        self.drawn = 0
        self.missed = 0
        self.skipped = 0

    # -- estimates and deadlines -----------------------------------------------------
    @property
    def draw_estimate_ns(self) -> int:
        """The running draw-time estimate (``quantile`` of the recent draws), ns."""
        return self._estimate

    @property
    def budget_ns(self) -> int:
        """Draw-time estimate plus margin: how long before its deadline a slice starts."""
        return self._estimate + self.margin_ns

    def deadline_ns(self, frame: int, slice_: int) -> int:
        """When slice ``slice_`` of ``frame`` must be done, ns."""
        m = self.raster.mode
        if not self.present.tearing:
            return self.raster.line_ns(frame - 1, m.v_active)
        return self.raster.line_ns(frame, self.bounds[slice_][0])

    def start_ns(self, frame: int, slice_: int) -> int:
        """When to start drawing slice ``slice_`` of ``frame`` (deadline minus budget), ns."""
        return self.deadline_ns(frame, slice_) - self.budget_ns

    def _plan(self, g: int, now: int) -> SlicePlan:
        n = self.present.slices
        f, s = divmod(g, n)
        a, b = self.bounds[s]
        return SlicePlan(f, s, a, b, max(self.start_ns(f, s), now), self.deadline_ns(f, s),
                         self.raster.line_ns(f, a), self.raster.line_ns(f, b - 1))

    def _first_feasible(self, t: int) -> int:
        """The first slice (global index) whose deadline is at or after ``t``."""
        n, m = self.present.slices, self.raster.mode
        p = self.raster.position(t)
        if not self.present.tearing:
            f = p.frame + 1 if p.line < m.v_active else p.frame + 2
            return f if self.deadline_ns(f, 0) >= t else f + 1
        for s, (a, _) in enumerate(self.bounds):
            if a > p.line:
                g = p.frame * n + s
                break
        else:
            g = (p.frame + 1) * n
        while self.deadline_ns(*divmod(g - 1, n)) >= t:  # a slice at the very line
            g -= 1
        return g

    def next_slice(self, now_ns: int | None = None) -> SlicePlan:
        """The next slice to draw, asked at ``now_ns`` (default: the clock). It follows the
        last plan; slices that can no longer be done by their deadline (from now, with the
        draw-time estimate) are skipped and counted as missed."""
        now = int(self._clock()) if now_ns is None else int(now_ns)
        n = self.present.slices
        g_ok = self._first_feasible(now + self._estimate)
        if self._last is None:
            g = g_ok
            while self.start_ns(*divmod(g, n)) < now:
                g += 1
        else:
            g = max(self._last + 1, g_ok)
            for k in range(self._last + 1, g):
                plan = self._plan(k, now)
                self.records.append(SliceRecord(plan, None, None, True))
                self.missed += 1
                self.skipped += 1
        self._last = g
        return self._plan(g, now)

    def restart(self) -> None:
        """Forget the last plan (keeping the draw-time estimate): the next
        :meth:`next_slice` starts a new run of presents, and the slices since the last one
        are not counted as skipped (a pause, a text screen)."""
        self._last = None

    def record(self, plan: SlicePlan, start_ns: int, end_ns: int, *,
               pose_ns: int | None = None, done_ns: int | None = None) -> SliceRecord:
        """Record that ``plan`` was drawn from ``start_ns`` to ``end_ns`` (with the pose of
        time ``pose_ns``, if given); updates the draw-time estimate and the miss count.

        ``done_ns`` is when the slice was out, if not ``end_ns``: a vsync swap that blocks
        until the vertical blank is drawn by its submit (``end_ns``, which the estimate
        learns) and out at its return. It missed when out after its deadline."""
        start, end = int(start_ns), int(end_ns)
        if end < start:
            raise RendererInputError(f"slice draw ends ({end}) before it starts ({start})")
        self._draws.append(end - start)
        self._estimate = int(np.quantile(np.fromiter(self._draws, dtype=np.int64),
                                         self.quantile, method="higher"))
        done = end if done_ns is None else int(done_ns)
        rec = SliceRecord(plan, start, end, done > plan.deadline_ns,
                          None if pose_ns is None else int(pose_ns))
        self.records.append(rec)
        self.drawn += 1
        self.missed += rec.missed
        return rec

    def drain(self) -> list[SliceRecord]:
        """The records so far (drawn and skipped slices, in order), and forget them."""
        out, self.records = self.records, []
        return out


# ---------------------------------------------------------------------------- virtual raster
_M64 = (1 << 64) - 1


def _mix(x: np.ndarray) -> np.ndarray:
    """splitmix64 of uint64 values (a deterministic per-frame jitter)."""
    with np.errstate(over="ignore"):
        z = x + np.uint64(0x9E3779B97F4A7C15)
        z = (z ^ (z >> np.uint64(30))) * np.uint64(0xBF58476D1CE4E5B9)
        z = (z ^ (z >> np.uint64(27))) * np.uint64(0x94D049BB133111EB)
        return z ^ (z >> np.uint64(31))


class VirtualRaster:
    """An exact raster: frame ``f``'s line ``y`` starts at ``t0_ns + mode.ticks_to_ns(
    f * frame_ticks + y * h_total)``, to the ns.

    Parameters
    ----------
    mode : VideoMode
    t0_ns : int
        Start of frame 0.
    jitter_ns : int
        Reported timestamps are off by a deterministic uniform integer in
        ``[-jitter_ns, jitter_ns]`` per frame (the raster itself is exact).
    seed : int
    dropped : iterable of int
        Frames whose vblank is not reported.
    rate_change : (frame, VideoMode), optional
        From that frame on the raster runs in the other mode (same ``v_active``).
    stamp_line : int
        The line a reported timestamp marks (0: the first visible line).
    """

    def __init__(self, mode: VideoMode, *, t0_ns: int = 0, jitter_ns: int = 0, seed: int = 0,
                 dropped: Iterable[int] = (), rate_change: tuple[int, VideoMode] | None = None,
                 stamp_line: int = 0) -> None:
        self.mode = mode
        self.t0_ns = int(t0_ns)
        self.jitter_ns = _check_int("jitter_ns", jitter_ns, 0)
        self.seed = int(seed)
        self.dropped = frozenset(int(f) for f in dropped)
        self.stamp_line = _check_int("stamp_line", stamp_line, 0)
        if rate_change is not None:
            c, m2 = rate_change
            _check_int("rate_change frame", c, 1)
            if m2.v_active != mode.v_active:
                raise RendererInputError("VirtualRaster rate_change must keep the active lines "
                                         f"({mode.v_active}), got {m2.v_active}")
            self._change: tuple[int, VideoMode, int] | None = (
                int(c), m2, self.t0_ns + int(mode.ticks_to_ns(int(c) * mode.frame_ticks)))
        else:
            self._change = None

    def mode_of(self, frame: int) -> VideoMode:
        if self._change is not None and frame >= self._change[0]:
            return self._change[1]
        return self.mode

    def line_ns(self, frame: int, line: int) -> int:
        """Exact start of ``line`` of ``frame``, ns (lines past ``v_active`` are the blank)."""
        if self._change is not None and frame >= self._change[0]:
            c, m, tc = self._change
            return tc + int(m.ticks_to_ns((frame - c) * m.frame_ticks + line * m.h_total))
        m = self.mode
        return self.t0_ns + int(m.ticks_to_ns(frame * m.frame_ticks + line * m.h_total))

    def lines_ns(self, frames: np.ndarray, lines: np.ndarray) -> np.ndarray:
        """:meth:`line_ns` of arrays (broadcast), int64."""
        f = np.asarray(frames, dtype=np.int64)
        y = np.asarray(lines, dtype=np.int64)
        m = self.mode
        out = self.t0_ns + m.ticks_to_ns(f * m.frame_ticks + y * m.h_total)
        if self._change is not None:
            c, m2, tc = self._change
            late = tc + m2.ticks_to_ns((f - c) * m2.frame_ticks + y * m2.h_total)
            out = np.where(f >= c, late, out)
        return np.asarray(out, dtype=np.int64)

    def frame_start_ns(self, frame: int) -> int:
        return self.line_ns(frame, 0)

    def frame_at(self, t_ns: int) -> int:
        """The frame whose scan (visible lines and blank) contains ``t_ns``."""
        m, base, tb = self.mode, 0, self.t0_ns
        if self._change is not None and t_ns >= self._change[2]:
            base, m, tb = self._change
        f = base + int(m.ns_to_ticks(int(t_ns) - tb)) // m.frame_ticks
        while self.frame_start_ns(f + 1) <= t_ns:
            f += 1
        while self.frame_start_ns(f) > t_ns:
            f -= 1
        return f

    def next_vblank_ns(self, t_ns: int) -> int:
        """The start of the first vertical blank at or after ``t_ns``."""
        f = self.frame_at(t_ns)
        c = self.line_ns(f, self.mode_of(f).v_active)
        return c if c >= t_ns else self.line_ns(f + 1, self.mode_of(f + 1).v_active)

    def event_ns(self, frame: int) -> int:
        """When frame ``frame``'s timestamped event really happens (its ``stamp_line``)."""
        return self.line_ns(frame, self.stamp_line)

    def stamp(self, frame: int) -> int | None:
        """The timestamp reported for ``frame`` (jittered), None when it was dropped."""
        if frame in self.dropped:
            return None
        t = self.event_ns(frame)
        if self.jitter_ns:
            h = int(_mix(np.array([((self.seed << 40) ^ frame) & _M64], dtype=np.uint64))[0])
            t += h % (2 * self.jitter_ns + 1) - self.jitter_ns
        return t


# ---------------------------------------------------------------------------- simulation
@dataclass(frozen=True)
class SimResult:
    """Every displayed line of a :func:`simulate` run.

    Attributes
    ----------
    present : PresentMode
    frame, line : (L,) int64
        The virtual raster's frame and line.
    photon_ns : (L,) int64
        Exact scan-out of the line's first pixel.
    pose_ns : (L,) int64
        The time of the pose the line's content was drawn with.
    tracker_delay_ns : int
    records : tuple of SliceRecord
    slices_drawn, slices_missed : int
    """

    present: PresentMode
    frame: np.ndarray
    line: np.ndarray
    photon_ns: np.ndarray
    pose_ns: np.ndarray
    tracker_delay_ns: int
    records: tuple[SliceRecord, ...]
    slices_drawn: int
    slices_missed: int

    @property
    def latency_ns(self) -> np.ndarray:
        """Motion-to-photon latency of each line beyond the tracker's own delay, ns."""
        return self.photon_ns - self.pose_ns - self.tracker_delay_ns

    @property
    def mean_ms(self) -> float:
        return float(np.mean(self.latency_ns)) / 1e6

    @property
    def p95_ms(self) -> float:
        return float(np.percentile(self.latency_ns, 95)) / 1e6


DrawTime = int | Callable[[np.random.Generator], int]


def simulate(raster: VirtualRaster, present: PresentMode | str, *, frames: int,
             draw_ns: DrawTime, tracker_delay_ns: int = 0, tracker_period_ns: int = 0,
             margin_ns: int = 100_000, quantile: float = 0.95, seed: int = 0,
             warmup_frames: int = 8, report_delay_ns: int = 0,
             clock_kw: dict[str, int] | None = None) -> SimResult:
    """Run a :class:`SliceScheduler` against ``raster`` for ``frames`` frames after
    ``warmup_frames`` frames of vblank timestamps.

    Each slice is drawn in ``draw_ns`` (an int, or a function of a numpy Generator), one at a
    time, with the pose of the tracker sample available at its start: the latest sample
    time ``ts`` (a multiple of ``tracker_period_ns``; any time when 0) with
    ``ts + tracker_delay_ns <= start``. A vblank timestamp reaches the raster clock
    ``report_delay_ns`` after its event. Lines are counted from the frame after the first
    draw to the last frame that began before the run ended.
    """
    if isinstance(present, str):
        present = parse_present(present, mode=raster.mode)
    frames = _check_int("frames", frames, 1)
    warm = _check_int("warmup_frames", warmup_frames, 2)
    delay = _check_int("tracker_delay_ns", tracker_delay_ns, 0)
    period = _check_int("tracker_period_ns", tracker_period_ns, 0)
    rep = _check_int("report_delay_ns", report_delay_ns, 0)
    rng = np.random.default_rng(seed)
    draw: Callable[[], int] = ((lambda: int(draw_ns)) if isinstance(draw_ns, int | np.integer)
                               else (lambda: int(draw_ns(rng))))
    now = raster.event_ns(warm) + rep
    clk = RasterClock(raster.mode, clock=lambda: now, stamp_line=raster.stamp_line,
                      **(clock_kw or {}))
    sched = SliceScheduler(clk, present, margin_ns=margin_ns, quantile=quantile,
                           clock=lambda: now)
    next_stamp = 0

    def feed(t: int) -> None:
        nonlocal next_stamp
        while raster.event_ns(next_stamp) + rep <= t:
            s = raster.stamp(next_stamp)
            if s is not None:
                clk.add_vblank(s)
            next_stamp += 1

    feed(now)
    end_t = raster.frame_start_ns(warm + 1 + frames)
    vis: list[int] = []
    sl: list[int] = []
    pose: list[int] = []
    while now < end_t:
        plan = sched.next_slice(now)
        start = plan.start_ns
        feed(start)
        d = draw()
        if d < 0:
            raise RendererInputError(f"draw_ns gave a negative draw time {d}")
        end = start + d
        p = start - delay
        if period:
            p = (p // period) * period
        sched.record(plan, start, end, pose_ns=p)
        vis.append(end if present.tearing else raster.next_vblank_ns(end))
        sl.append(plan.slice)
        pose.append(p)
        now = end
        feed(now)
    first = raster.frame_at(vis[0]) + 1 if vis else warm + 1
    last = raster.frame_at(end_t) - 1
    vis_a, sl_a, pose_a = (np.asarray(x, dtype=np.int64) for x in (vis, sl, pose))
    fr_out, ln_out, ph_out, po_out = [], [], [], []
    fr = np.arange(first, last + 1, dtype=np.int64)
    for s, (a, b) in enumerate(sched.bounds):
        sel = sl_a == s
        v, q = vis_a[sel], pose_a[sel]
        order = np.argsort(v, kind="stable")
        v, q = v[order], q[order]
        f2, y2 = np.meshgrid(fr, np.arange(a, b, dtype=np.int64), indexing="ij")
        ff, yy = f2.ravel(), y2.ravel()
        t = raster.lines_ns(ff, yy)
        i = np.searchsorted(v, t, side="right") - 1
        ok = i >= 0
        fr_out.append(ff[ok])
        ln_out.append(yy[ok])
        ph_out.append(t[ok])
        po_out.append(q[i[ok]])
    cat = (np.concatenate(x) if x else np.zeros(0, np.int64)
           for x in (fr_out, ln_out, ph_out, po_out))
    f_a, l_a, ph_a, po_a = cat
    order = np.lexsort((l_a, f_a))
    return SimResult(present, f_a[order], l_a[order], ph_a[order], po_a[order], delay,
                     tuple(sched.records), sched.drawn, sched.missed)
