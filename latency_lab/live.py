"""The live presenter of ``latency-lab session``: a real tracker, in real time, into a display.

The loop
--------
A live tracker source (serial, an emulator on a pty, or synthetic motion paced by the clock)
is read on a background thread (:class:`TrackerReader`). Each batch goes through the pose
pump (:class:`~latency_lab.pump.PosePump`: the time base, the arm's forward kinematics and
the delay line, which applies the latency of the current interval) into a pose buffer, from
which the JIT simulator renders each frame with per-scanline viewpoints and presents it at
the monitor's refresh (or into a headless sink). The protocol (``protocols.SessionRunner``)
asks for instructions, practice trials, the cues of each interval, the response, breaks and
the end screen; every trial is fsynced to the trial log before the next starts, and each
interval's tracker trace is saved.

Keys: 1/2 or the arrow keys answer; Escape pauses, and a second Escape aborts cleanly with
everything so far saved (``--resume`` continues).

Drawing just in time
--------------------
Where the scan-out is comes from a :class:`~renderer_sim.raster_clock.RasterClock`, and
which frame or slice to draw next, when, and by when, from a
:class:`~renderer_sim.frameslices.SliceScheduler` on it. On a real display the raster clock
is fitted to the driver's own vblank timestamps where it has them (GLX_OML_sync_control,
:meth:`Window.last_vblank`, polled at every draw), else to the vertical blanks that vsync'd
swap returns show (30 blank frames before the session, then every vsync present's return;
with vsync off, frameslices, the fit is extrapolated), and the simulated raster is kept on
it (:meth:`JITRenderer.reanchor` when the two drift apart by more than ``REANCHOR_NS``: a
display's refresh is never exactly the mode's). Under Xvfb or headless the display is
virtual: the raster clock is fed the video mode's own frame starts, as a driver would report
them. Each frame -- or, in frameslice mode, each of its N horizontal slices -- has a
deadline: the vertical blank before the frame (vsync), or the raster reaching the slice's
first line (frameslices: the swap, with vsync off, must come before the raster reaches the
slice). The loop sleeps until ``deadline - draw time - MARGIN_NS`` (the scheduler's
draw-time estimate: the 90th percentile of the last draws, measured), then draws -- a slice
draws only its own lines -- from the newest pose available at that moment (through the delay
line, so the injected latency stays exact) and presents. A slice that can no longer be done
in time is skipped and counted as missed; the scheduler starts afresh after every pause in
presenting (a text screen, a response). The motion to photon of a line is its photon time
minus the time of the pose it shows: the pose drawn, or, for a line the raster reached
before the present (a missed deadline), the pose of the previous present of that line. Every
present gives a :class:`~renderer_sim.frame_timing.FrameTiming` (the lag beyond the injected
latency, the mean over the frame's or slice's lines; missed deadlines; the draw time); an
interval's records are kept in ``LivePresenter._interval_timings``.

Present modes (``--present``): ``vsync`` (whole frames, swaps wait for the vertical blank),
``frameslices:N`` (vsync off, a whole frame presented N times per refresh, each just before
the raster reaches its slice: a real display tears there, so each slice is seen from its own
newest pose), ``auto`` (frameslices where tearing is possible: a window on a display that
reports a refresh rate; vsync headless, where nothing is shown, and under Xvfb or another
display that reports none, where there is no scan-out to race).

Baseline latency
----------------
Before the session starts the presenter runs the loop for a second. The **baseline latency**
recorded in the session header (``display.baseline_latency_ms``) is the median over the
presented frames (or slices) of their lag: the mean over the lines of photon time minus the
time of the pose shown, beyond the injected latency -- the session's own motion to photon.
``baseline_p95_ms`` is its 95th percentile, ``baseline_missed`` the presents that missed their
deadline. Limits: the photon times are those of the raster model (the mode's line timing on
the fitted refresh); the panel's own scan-out delay and pixel response are not seen by any
clock here. A photodiode result (``latency-lab calibrate photodiode``) given as
``--baseline FILE`` replaces the figure (``display.baseline_source`` says which was used;
the loop's own estimate is kept as ``swap_baseline_ms``).

Faults
------
A tracker that stops sending for ``--dropout-ms`` (default 300 ms) pauses the interval with a
message; when samples come back the interval is presented again from its start, so no trial
is lost; after ``--recover-s`` (default 10 s) without samples the session aborts cleanly,
saved and resumable. A lost serial link is reopened by the source itself
(``SerialSource(reconnect_s=)``, for ``--recover-s`` unless the URL sets ``reconnect_s``).

Time comes from the injected ``clock`` (host nanoseconds) and waits go through the injected
``sleep``, everywhere.
"""

from __future__ import annotations

import contextlib
import hashlib
import queue
import threading
import time
from collections.abc import Callable, Iterator
from pathlib import Path
from typing import Any

import numpy as np
from PIL import Image, ImageDraw, ImageFont

from latency_lab.conditions import ConditionSetup
from latency_lab.pipeline import default_lightfield, stage_info, write_interval_trace
from latency_lab.pump import PosePump
from latency_lab.stimulus import Stage
from protocols import AbortSession, IntervalInfo, IntervalResult, QueueKeySource
from renderer_sim import (
    JITRenderer,
    LiveRenderer,
    RenderConfig,
    RendererError,
    RendererInputError,
)
from renderer_sim.display import HeadlessSink, Sink, Window
from renderer_sim.frame_timing import FrameTiming, summarize_frames
from renderer_sim.frameslices import SlicePlan, SliceScheduler
from renderer_sim.frameslices import parse_present as _parse_present
from renderer_sim.raster_clock import RasterClock
from renderer_sim.sinks import PresentInfo
from tracker import (
    Samples,
    Source,
    TrackerError,
    load_photodiode_result,
    open_source,
    parse_source_url,
)

__all__ = ["BaselineFileError", "LivePresenter", "PresentError", "TrackerReader",
           "baseline_spread", "load_baseline", "parse_present", "text_frame"]

Clock = Callable[[], int]
Sleep = Callable[[float], object]

#: The reader thread's batching interval.
READ_BATCH_S = 0.004
#: The loop before issue 13 rendered a frame this long after its simulated scan-out ended
#: (kept for reference: the loop now draws just before the scan-out, see the module notes).
RENDER_MARGIN_NS = 10_000_000
#: The loop wakes this long before ``deadline - draw time`` (sleep overshoot, jitter).
MARGIN_NS = 1_000_000
#: The draw-time estimate: the DRAW_QUANTILE of the last DRAW_HISTORY draws.
DRAW_HISTORY = 32
DRAW_QUANTILE = 0.9
#: The draw-time estimate before any draw was measured.
FIRST_DRAW_NS = 3_000_000
#: The N that ``--present auto`` takes where it chooses frameslices.
AUTO_SLICES = 4
#: A display whose fitted refresh differs from the video mode's by more than this keeps the
#: virtual raster (the mode's timing cannot be put on it).
REFRESH_TOLERANCE = 0.005
#: Vsync'd swaps of a blank frame timed before the session to fit the raster clock.
ALIGN_SWAPS = 30
#: The simulated raster is moved onto the display's raster clock when they differ by more.
REANCHOR_NS = 20_000


_NEVER = -(2**62)  # the pose time of a line never shown


class PresentError(ValueError):
    """A ``--present`` value that is not a present mode."""


class BaselineFileError(ValueError):
    """A ``--baseline`` file that cannot be used (missing, not JSON, bad fields)."""


def parse_present(spec: str) -> tuple[str, int]:
    """``vsync`` -> ``("vsync", 1)``, ``frameslices:N`` -> ``("frameslices", N)``, ``auto``
    -> ``("auto", 0)``, by :func:`renderer_sim.frameslices.parse_present` (N from 1 to the
    video mode's active lines); anything else raises :class:`PresentError` with its one-line
    message naming ``--present`` and the valid forms."""
    try:
        mode = _parse_present(spec)
    except RendererInputError as e:
        raise PresentError(str(e)) from None
    return mode.kind, mode.slices


def load_baseline(path: str | Path) -> dict[str, Any]:
    """A photodiode result (``photodiode.json``) for ``--baseline``: its ``median_ms``,
    ``p95_ms`` and ``n``, with ``path`` and the file's ``sha256``.

    The file is read and checked by :func:`tracker.load_photodiode_result` (format, version,
    finite non-negative figures, ``median_ms <= p95_ms``, flash counts, pairing rate); any
    fault is a :class:`BaselineFileError` with its one-line message (naming the file and the
    field).
    """
    p = Path(path)
    try:
        doc = load_photodiode_result(p)
        raw = p.read_bytes()
    except (TrackerError, OSError) as e:
        msg = str(e) if isinstance(e, TrackerError) else f"{p}: {e.strerror or e}"
        raise BaselineFileError(msg) from None
    return {"median_ms": float(doc["median_ms"]), "p95_ms": float(doc["p95_ms"]),
            "n": int(doc["n"]), "path": str(p.resolve()),
            "sha256": hashlib.sha256(raw).hexdigest()}


def text_frame(text: str, width: int, height: int, *, size: int = 26) -> np.ndarray:
    """A grey frame with ``text`` centred (lines split on newlines), uint8 (H, W)."""
    img = Image.new("L", (width, height), 24)
    draw = ImageDraw.Draw(img)
    font: ImageFont.FreeTypeFont | ImageFont.ImageFont
    try:
        font = ImageFont.load_default(size=size)
    except TypeError:  # pragma: no cover - Pillow < 10.1
        font = ImageFont.load_default()
    lines = []
    for para in text.split("\n"):
        words, cur = para.split(), ""
        for w in words:
            trial = f"{cur} {w}".strip()
            if draw.textlength(trial, font=font) > width * 0.85 and cur:
                lines.append(cur)
                cur = w
            else:
                cur = trial
        lines.append(cur)
    step = int(size * 1.35)
    y = (height - step * len(lines)) // 2
    for ln in lines:
        line_w = draw.textlength(ln, font=font)
        draw.text(((width - line_w) / 2, y), ln, fill=235, font=font)
        y += step
    return np.asarray(img, dtype=np.uint8)


class TrackerReader:
    """A tracker source read in batches, each stamped with the host time of its arrival.

    :meth:`start` reads on a background thread; :meth:`read_once` is one step of it. The
    source does its own reconnecting (``SerialSource(reconnect_s=)``): the reader only reads.
    When the source ends or fails (it gave up reconnecting, or a bug), the reader stops and
    keeps the exception in :attr:`error`.
    """

    def __init__(self, source: Source, *, clock: Clock, sleep: Sleep,
                 batch_s: float = READ_BATCH_S):
        self.source = source
        self.clock = clock
        self.sleep = sleep
        self.batch_s = batch_s
        self.error: BaseException | None = None
        self._q: queue.SimpleQueue[tuple[Samples, int]] = queue.SimpleQueue()
        self._stop = threading.Event()
        self._thread: threading.Thread | None = None

    def start(self) -> None:
        self._thread = threading.Thread(target=self._run, name="tracker", daemon=True)
        self._thread.start()

    def _run(self) -> None:
        while not self._stop.is_set() and self.read_once():
            pass

    def read_once(self) -> bool:
        """Wait out the batching interval, read and queue what came; False once the source
        has ended or failed."""
        # Read in batches of a few ms: one read per sample would spend the GIL on per-call
        # overhead (and, for synthetic motion, on inverse kinematics).
        self.sleep(self.batch_s)
        try:
            s = self.source.read(timeout_s=0.05)
        except Exception as e:  # the main thread decides: a tracker fault or a bug
            self.error = e
            return False
        if len(s):
            self._q.put((s, self.clock()))  # stamped on arrival, on the reader thread
        return not self.source.exhausted

    def batches(self) -> Iterator[tuple[Samples, int]]:
        """The batches read since the last call, each with its arrival time."""
        while True:
            try:
                yield self._q.get_nowait()
            except queue.Empty:
                return

    def close(self) -> None:
        self._stop.set()
        if self._thread is not None:
            self._thread.join(timeout=2)
        with contextlib.suppress(Exception):  # closing a dead port may fail in any way
            self.source.close()


def source_url(url: str, reconnect_s: float) -> str:
    """``url`` with ``reconnect_s`` added for a serial source that does not set its own."""
    scheme, _, params = parse_source_url(url)
    if scheme in ("synthetic", "replay") or "reconnect_s" in params:
        return url
    return f"{url}{'&' if '?' in url else '?'}reconnect_s={reconnect_s:g}"


class _Dropout(Exception):
    pass


def baseline_spread(lag_ms: list[float], flips_ns: list[int], mode_hz: float
                    ) -> dict[str, Any]:
    """The baseline's spread and the display's refresh rate, for ``session.json``:
    ``baseline_iqr_ms`` (75th minus 25th percentile), ``baseline_sd_ms`` (ddof 1),
    ``baseline_min_ms``/``baseline_max_ms``, and ``display_refresh_hz``: from the median
    interval between present times where there are at least two presents, else the video
    mode's (``display_refresh_source`` says which)."""
    v = np.asarray(lag_ms, dtype=np.float64)
    out: dict[str, Any] = {
        "baseline_iqr_ms": (float(np.percentile(v, 75) - np.percentile(v, 25)) if v.size
                            else None),
        "baseline_sd_ms": float(v.std(ddof=1)) if v.size > 1 else None,
        "baseline_min_ms": float(v.min()) if v.size else None,
        "baseline_max_ms": float(v.max()) if v.size else None,
    }
    d = np.diff(np.asarray(flips_ns, dtype=np.float64))
    d = d[d > 0]
    if d.size:
        out.update(display_refresh_hz=1e9 / float(np.median(d)),
                   display_refresh_source="the median interval between present times")
    else:
        out.update(display_refresh_hz=float(mode_hz), display_refresh_source="the video mode")
    return out


class LivePresenter:
    """The session's presenter: live tracker -> pose pump -> JIT simulator -> window.

    Parameters
    ----------
    url : str
        Tracker source. Synthetic and replayed sources are paced by the clock.
    renderer_config : dict, optional
        ``renderer_sim.RenderConfig`` fields (default: VGA, per scanline, fixed point).
    window : renderer_sim.display.Window, optional
        Present into this window; None renders headless (frames kept in memory).
    keys : protocols.QueueKeySource, optional
        Where the window's key presses go (the keyboard observer reads them).
    wait_for_keys : bool
        Whether instruction and break screens wait for a key (a keyboard participant).
    dropout_ms, recover_s : float
        Silence that counts as a dropout; how long to wait for the tracker to come back (and
        how long a serial source tries to reconnect).
    clock, sleep : callable
        Host monotonic nanoseconds, and waiting for seconds.
    echo : callable
        Where the messages for an operator go (headless).
    present : str
        ``vsync``, ``frameslices:N`` or ``auto`` (module notes; :func:`parse_present`).
    baseline : dict, optional
        A photodiode result from :func:`load_baseline`, recorded as the baseline instead of
        the loop's own estimate.
    stage : latency_lab.stimulus.Stage, optional
        The study's light field and geometry (default: the built-in light field), recorded in
        ``display_info`` (``stimulus``, ``geometry``); its video mode and host loop go in
        ``renderer_config``.
    conditions : dict, optional
        Condition name -> :class:`latency_lab.conditions.ConditionSetup` (its update policy,
        tracker URL and stage). Each interval is presented with its condition's
        (:attr:`IntervalInfo.condition`; a trial of no condition, practice, with the
        session's own): the renderer is switched between intervals (one per policy and light
        field, made once, on the same raster), and the tracker is reopened where the URL
        differs (a head-motion profile). ``display_info["conditions"]`` records them.
    """

    #: Called as ``on_event(name, t_ns, fields)`` at the presenter's events (the session's
    #: ``--lsl-markers``): ``interval_onset`` (the latency takes effect; again after a
    #: dropout), ``interval_offset``, ``dropout``, ``tracker_back``, ``pause``, ``resume``.
    on_event: Callable[[str, int, dict[str, Any]], Any] | None = None

    def __init__(self, url: str, *, renderer_config: dict[str, Any] | None = None,
                 window: Window | None = None, keys: QueueKeySource | None = None,
                 wait_for_keys: bool = False, dropout_ms: float = 300.0,
                 recover_s: float = 10.0, clock: Clock = time.monotonic_ns,
                 sleep: Sleep = time.sleep, echo: Callable[[str], Any] = print,
                 save_traces: bool = True, present: str = "vsync",
                 baseline: dict[str, Any] | None = None, stage: Stage | None = None,
                 conditions: dict[str, ConditionSetup] | None = None):
        self.url = url
        self.stage = stage
        self.conditions = dict(conditions or {})
        self._base = ConditionSetup("", str(RenderConfig(**dict(renderer_config or {})).policy),
                                    url, stage)
        self._renderers: dict[tuple[str, int], JITRenderer] = {}
        self._condition = ""
        self.present_kind, self.slices = parse_present(present)
        self.baseline_file = baseline
        self.window = window
        self.keys = keys
        self.wait_for_keys = wait_for_keys
        self.dropout_ns = int(dropout_ms * 1e6)
        self.recover_s = float(recover_s)
        self.rate_hz = 0.0  # the tracker's, once it is opened
        self.clock = clock
        self.sleep = sleep
        self.echo = echo
        self.save_traces = save_traces
        self.renderer_config = dict(renderer_config or {})
        RenderConfig(**self.renderer_config)  # a bad policy fails now, not after the tracker
        self.display_info: dict[str, Any] = {}
        #: What ``present_mode_interval*`` records: how frames reach the display.
        self.present_mode = "vsync" if window is not None else "headless"
        self.notices: list[str] = []
        self._reader: TrackerReader | None = None
        self._esc = 0  # Escapes pressed and not yet acted on
        self._responding = False
        #: The FrameTiming of every frame or slice presented in the current interval.
        self._interval_timings: list[FrameTiming] = []
        self._present_infos: list[PresentInfo] = []  # the baseline run's
        self._shown_pose_ns: np.ndarray | None = None  # per drawn line, on the display
        self.present_mode = "vsync"
        self._aligned = False  # the raster is fitted to a real display's vertical blanks
        self._virtual_fed = -1  # the last frame whose start the virtual display reported
        #: The window's driver vblank timestamps (Window.last_vblank), where it has them.
        self._vblank_query: Callable[[], tuple[int, int] | None] | None = None
        self._last_msc: int | None = None

    # -- set-up ---------------------------------------------------------------------------
    def _open_tracker(self, url: str, timeout_s: float) -> None:
        """Open the tracker at ``url``, start reading, and wait for its first sample."""
        realtime = True if url.startswith(("synthetic:", "replay:")) else None
        source = open_source(source_url(url, self.recover_s), realtime=realtime,
                             clock=self.clock)
        self.url = url
        self.rig = source.rig
        self.rate_hz = float(source.rate_hz)
        self.pump = PosePump(self.rig)
        self._reader = reader = TrackerReader(source, clock=self.clock, sleep=self.sleep)
        reader.start()
        deadline = self.clock() + round(timeout_s * 1e9)
        while self.pump.last_rx_ns == 0:
            # The source waits out a silent or lost link; only the deadline gives up.
            if self.clock() > deadline:
                if reader.error is not None:
                    raise reader.error
                raise TimeoutError(f"{url}: no tracker samples within {timeout_s:g} s")
            self._pump()
            self.sleep(0.01)

    def open(self, *, first_sample_timeout_s: float = 10.0) -> None:
        """Open the tracker, start reading, build the renderer and measure the baseline."""
        self._first_timeout_s = first_sample_timeout_s
        self._open_tracker(self.url, first_sample_timeout_s)
        cfg = RenderConfig(**self.renderer_config)
        self.sink: Sink = self.window if self.window is not None else HeadlessSink(keep=1)
        mode, why = self._choose_present()
        raster, clock = self._align_raster(cfg)
        self._setup_renderer(cfg, self.clock(), clock)
        mode = self.present_mode
        self.pump.begin()
        if self.window is not None:
            self.window.on_key(self._on_key)
        self.display_info = {
            "mode": "window" if self.window is not None else "headless",
            "video_mode": cfg.mode.name, "refresh_hz": cfg.mode.refresh_hz,
            "policy": str(cfg.policy), "kernel": cfg.kernel, "tracker": self.url,
            "tracker_rate_hz": self.rate_hz,
            "present_mode": mode, "present_mode_reason": why, "raster": raster,
            "draws_in_place": self.live.draws_in_place,
        }
        if clock is not None:
            self.display_info.update(raster_refresh_hz=clock.refresh_hz,
                                     raster_frames_missed=clock.frames_missed,
                                     raster_outliers=clock.outliers)
        self.display_info.update(self.stage.info() if self.stage is not None
                                 else stage_info(self.renderer))
        if self.conditions:
            self.display_info["conditions"] = {
                name: {"policy": c.policy, "tracker": c.url,
                       "stimulus": (c.stage.info()["stimulus"] if c.stage is not None
                                    else self.display_info.get("stimulus"))}
                for name, c in self.conditions.items()}
        if self.window is not None:
            self.display_info.update(window_refresh_hz=self.window.refresh_hz,
                                     gl_renderer=self.window.gl_renderer,
                                     timer_queries=self.window.timer_queries)
        self.display_info.update(self.measure_baseline())
        self.display_info["baseline_source"] = "swap"
        if self.baseline_file is not None:
            b = self.baseline_file
            self.display_info.update(
                swap_baseline_ms=self.display_info["baseline_latency_ms"],
                swap_baseline_p95_ms=self.display_info["baseline_p95_ms"],
                baseline_latency_ms=b["median_ms"], baseline_p95_ms=b["p95_ms"],
                baseline_n=b["n"], baseline_source="file", baseline_file=b["path"],
                baseline_sha256=b["sha256"],
                baseline_method="photodiode: the median of flash-to-light-sensor times "
                                "(latency-lab calibrate photodiode)")

    def _setup_renderer(self, cfg: RenderConfig, now_ns: int,
                        raster: RasterClock | None = None) -> None:
        """The renderer, its raster clock and slice scheduler, and the loop's state.

        ``raster`` is a display's fitted raster clock (its frame 0, the frame of its first
        vblank, is the simulated raster's); None makes a virtual display whose raster starts
        at ``now_ns``, reported to a raster clock frame by frame."""
        lf = self.stage.lightfield if self.stage is not None else default_lightfield()
        m = cfg.mode
        self._aligned = raster is not None
        t0 = raster.frame_start_ns(0) if raster is not None else int(now_ns)
        # The GL kernel in the window's own context draws in place: no readback, no upload.
        gl_ctx = (getattr(self.window, "gl_context", None)
                  if self.window is not None and cfg.kernel == "gl" else None)
        self.renderer = JITRenderer(lf, cfg, t0_ns=t0, gl_ctx=gl_ctx)
        self._renderers = {(str(cfg.policy), id(self.stage)): self.renderer}
        self.live = LiveRenderer(self.renderer, self.sink, clock=self.clock)
        self.raster = raster if raster is not None else RasterClock(m, clock=self.clock)
        self._virtual_fed = -1
        if raster is None:
            self._feed_virtual(t0)
        lines = self.renderer.lines
        if self.present_mode != "vsync":
            self.slices = min(self.slices, int(lines.size))
            self.present_mode = f"frameslices:{self.slices}"
        self._bind_lines()

    def _bind_lines(self) -> None:
        """The drawn lines, the slice scheduler and the shown poses of ``self.renderer``."""
        lines = self.renderer.lines
        self._lines0 = int(lines[0])
        self._span = (self._lines0, int(lines[-1]) + 1)  # the drawn lines are contiguous
        self.scheduler = self._new_scheduler()
        self._shown_pose_ns = None

    def _use_condition(self, name: str, latency_ns: int = 0) -> None:
        """Present the next interval with condition ``name``'s policy, light field and
        tracker ("" or an unknown name: the session's own). A reopened tracker is read for
        the interval's latency (and 50 ms) first, so that its first frames have a pose."""
        if name == self._condition:
            return
        setup = self.conditions.get(name, self._base)
        self._condition = name
        if setup.url != self.url:  # another head-motion profile: reopen the tracker
            on_poses = getattr(self.pump, "on_poses", None)
            if self._reader is not None:
                self._reader.close()
            self._open_tracker(setup.url, getattr(self, "_first_timeout_s", 10.0))
            if on_poses is not None:
                self.pump.on_poses = on_poses
            self.pump.begin()
            self._wait_until(self.clock() + latency_ns + 50_000_000)
        key = (setup.policy, id(setup.stage))
        r = self._renderers.get(key)
        if r is None:
            cfg = RenderConfig(**{**self.renderer_config, "policy": setup.policy})
            stage = setup.stage if setup.stage is not None else self.stage
            lf = stage.lightfield if stage is not None else default_lightfield()
            gl_ctx = (getattr(self.window, "gl_context", None)
                      if self.window is not None and cfg.kernel == "gl" else None)
            r = self._renderers[key] = JITRenderer(lf, cfg, t0_ns=self.renderer.t0_ns,
                                                   gl_ctx=gl_ctx)
        if r is not self.renderer:
            r.reanchor(self.renderer.t0_ns)  # the same raster
            self.renderer = r
            self.live = LiveRenderer(r, self.sink, clock=self.clock)
            self._bind_lines()

    def _new_scheduler(self) -> SliceScheduler:
        """A slice scheduler on the raster clock, with no draw measured yet."""
        return SliceScheduler(self.raster, self.present_mode, margin_ns=MARGIN_NS,
                              quantile=DRAW_QUANTILE, history=DRAW_HISTORY,
                              initial_draw_ns=FIRST_DRAW_NS, clock=self.clock,
                              span=self._span)

    def _feed_virtual(self, now: int) -> None:
        """The virtual display reports its vertical blanks as a driver would: the video
        mode's frame starts from the simulated raster's tick 0, up to ``now`` (the first
        four at once, to seed the raster clock; after a long pause only the last window)."""
        m = self.renderer.config.mode
        last = max(self.live.complete_frame(now) + 1, 3)
        self._virtual_fed = max(self._virtual_fed, last - 64)
        while self._virtual_fed < last:
            self._virtual_fed += 1
            self.raster.add_vblank(self.renderer.t0_ns
                                   + int(m.ticks_to_ns(self._virtual_fed * m.frame_ticks)))

    def _reanchor(self, frame: int) -> None:
        """Keep the simulated raster on a display's raster clock at ``frame``."""
        m = self.renderer.config.mode
        want = self.raster.frame_start_ns(frame) - int(m.ticks_to_ns(frame * m.frame_ticks))
        if abs(want - self.renderer.t0_ns) > REANCHOR_NS:
            self.renderer.reanchor(want)

    def _choose_present(self) -> tuple[str, str]:
        """The present mode that runs, and why (``auto``); the window's vsync set to it."""
        kind, n = self.present_kind, self.slices
        why = "asked for"
        if kind == "auto":
            if self.window is None:
                kind, why = "vsync", "auto: headless, nothing is shown and nothing can tear"
            elif self.window.refresh_hz is None:
                kind, why = "vsync", ("auto: the display reports no refresh rate (Xvfb or "
                                      "another virtual display): there is no scan-out to race")
            else:
                kind, n = "frameslices", AUTO_SLICES
                why = (f"auto: the display refreshes at {self.window.refresh_hz:g} Hz and "
                       f"tears with vsync off")
        self.slices = n
        self.present_mode = "vsync" if kind == "vsync" else f"frameslices:{n}"
        if self.window is not None:
            self.window.set_vsync(kind == "vsync")
        return self.present_mode, why

    def _align_raster(self, cfg: RenderConfig) -> tuple[str, RasterClock | None]:
        """The display's raster clock, fitted to the returns of vsync'd swaps of blank
        frames (a swap returns at the start of a vertical blank), and what the raster is;
        None (a virtual raster) headless, with no refresh to see, or where the fit is not
        the video mode's refresh."""
        w = self.window
        if w is None:
            return "virtual: headless", None
        if w.refresh_hz is None:
            return "virtual: the display reports no refresh rate (Xvfb?)", None
        m = cfg.mode
        vsync = w.vsync
        w.set_vsync(True)
        blank = np.zeros((m.v_active, m.h_active), dtype=np.uint8)
        # The driver's own vblank timestamps where it has them (OML_sync_control: the end of
        # the blank, line 0), else the returns of vsync'd swaps (the start of the blank).
        query = getattr(w, "last_vblank", None)
        self._vblank_query = query if callable(query) and query() is not None else None
        oml = self._vblank_query is not None
        clock = RasterClock(m, clock=self.clock, stamp_line=0 if oml else m.v_active)
        self._last_msc = None
        for _ in range(ALIGN_SWAPS):
            t_flip = int(w.present(blank).t_flip_done_ns)
            if not oml:
                clock.add_vblank(t_flip)
            else:
                self._poll_vblank(clock)
        w.set_vsync(vsync)
        try:
            period = clock.period_exact_ns
        except RendererError:  # no timestamps agreed with one another
            return "virtual: the swap returns are not periodic", None
        if period < m.frame_ns / 2:
            return "virtual: the swaps did not wait for the vertical blank", None
        if abs(period / m.frame_ns - 1) > REFRESH_TOLERANCE:
            self.notices.append(f"the display refreshes every {period / 1e6:.3f} ms, the "
                                f"video mode {m.name} every {m.frame_ns / 1e6:.3f} ms: "
                                "photon times are the mode's (choose a matching mode)")
            return (f"virtual: the display's period {period / 1e6:.3f} ms is not the mode's",
                    None)
        if oml:
            return ("display: raster clock fitted to the driver's vblank timestamps "
                    "(GLX_OML_sync_control)"), clock
        return "display: raster clock fitted to vsync swap returns", clock

    def _poll_vblank(self, clock: RasterClock) -> None:
        """Feed ``clock`` the driver's last vblank timestamp if it is a new one."""
        assert self._vblank_query is not None
        got = self._vblank_query()
        if got is not None and got[1] != self._last_msc:
            self._last_msc = got[1]
            clock.add_vblank(int(got[0]))

    def close(self) -> None:
        if self._reader is not None:
            self._reader.close()

    # -- the pose pipeline ----------------------------------------------------------------
    @property
    def _tracker_error(self) -> BaseException | None:
        """Why the reader stopped, if it did; a failure that is not the tracker's is a bug,
        raised here on the main thread."""
        err = self._reader.error if self._reader is not None else None
        if err is not None and not isinstance(err, TrackerError):
            raise err
        return err

    def _pump(self) -> int:
        """Move the samples received through the pose pump; returns how many it took."""
        n = 0
        if self._reader is not None:
            for s, t_read in self._reader.batches():
                n += self.pump.feed(s, t_read, self.clock())
        return n

    def _wait_until(self, t_ns: int) -> None:
        """Sleep until ``t_ns``, keeping the tracker pipeline and the window going."""
        while True:
            left = t_ns - self.clock()
            if left <= 0:
                return
            if left > 3_000_000:
                self._pump()
                if self.window is not None:
                    self.window.dispatch_events()
            self.sleep(min(left, 2_000_000) / 1e9)

    def _draw_slot(self, plan: SlicePlan, from_ns: int,
                   collect: list[dict[str, float]] | None,
                   timing: list[FrameTiming] | None = None) -> None:
        """Draw and present the planned frame or slice now, and account for what it shows."""
        t_wake = self.clock()
        self._pump()
        frame, deadline = plan.frame, plan.deadline_ns
        a, b = plan.first_line - self._lines0, plan.end_line - self._lines0
        if self._aligned:
            self._reanchor(frame)
        vsync = self.present_mode == "vsync"
        res, info = self.live.draw_now(self.pump.buffer, frame,
                                       lines=None if vsync else (a, b))
        t_end = self.clock()
        # When the picture was out: the present's return. On a display-aligned raster a
        # vsync swap returns at the vertical blank that shows it, so the draw is timed to the
        # submit, and a return within half a refresh of the blank is on time.
        t_out = info.t_flip_done_ns if info else t_end
        blocking = vsync and self._aligned and info is not None
        t_drawn = max(info.t_submit_ns if blocking and info else t_out, t_wake)
        if blocking and info is not None:
            t_out = min(t_out, max(deadline, t_out - int(self.renderer.config.mode.frame_ns / 2)))
            if self._vblank_query is None:
                self.raster.add_vblank(int(info.t_flip_done_ns))  # the display's own vblank
        if self._aligned and self._vblank_query is not None:
            self._poll_vblank(self.raster)
        rec = self.scheduler.record(plan, t_wake, t_drawn, done_ns=t_out)
        skipped = [r for r in self.scheduler.drain() if r.start_ns is None]
        log = res.log  # the slice's lines (frameslices) or the whole frame's
        pose = log.sample_t_ns + log.injected_latency_ns  # the time of each line's pose
        ph0 = log.photon_t_ns
        ph_mid = ph0 + 0.5 * ((log.latency_last_ns + log.sample_t_ns) - ph0)
        visible = (self.live.vblank_ns(frame) if not rec.missed else 2**62) if vsync \
            else t_out
        if self._shown_pose_ns is None:
            self._shown_pose_ns = np.full(self.renderer.lines.size, _NEVER, dtype=np.int64)
        prev = self._shown_pose_ns[a:b]
        prev = np.where(prev == _NEVER, pose, prev)  # a line not shown before: its own pose
        # A line the raster reached before the picture was out shows its previous present.
        lag = np.where(ph0 >= visible, ph_mid - pose, ph_mid - prev)
        self._shown_pose_ns[a:b] = pose
        if info is not None:
            self._present_infos.append(info)
        if collect is None or int(pose.min()) < from_ns:
            return
        records = [FrameTiming(t_present_ns=r.plan.deadline_ns, lag_ns=None, missed=True,
                               slice=r.plan.slice, presented=False) for r in skipped]
        records.append(FrameTiming(t_present_ns=int(info.t_flip_done_ns if info else t_end),
                                   lag_ns=round(float(lag.mean())), missed=rec.missed,
                                   slice=plan.slice, render_ns=int(t_end - t_wake)))
        self._interval_timings.extend(records)
        if timing is not None:
            timing.extend(records)
        collect.append(res.summary)

    def _frames(self, until_ns: int, collect: list[dict[str, float]] | None,
                from_ns: int, check_dropout: bool = True, *,
                timing: list[FrameTiming] | None = None) -> None:
        """Present frames (or slices) until ``until_ns``, each drawn just before its deadline
        (module notes); with ``collect``, the summaries of those drawn from poses at or after
        ``from_ns`` go there and their FrameTiming into :attr:`_interval_timings` (and into
        ``timing``, where given), with the slices skipped among them."""
        self.scheduler.restart()  # what was not presented before now was not missed
        while True:
            now = self.clock()
            if now >= until_ns:
                return
            self._pump()
            if check_dropout and (self._tracker_error is not None
                                  or self.pump.silent_ns(now) > self.dropout_ns):
                raise _Dropout
            if not len(self.pump.buffer):
                if self.window is not None:
                    self.window.dispatch_events()
                self.sleep(0.001)
                continue
            if not self._aligned:
                self._feed_virtual(now)
            plan = self.scheduler.next_slice(now)
            if plan.start_ns >= until_ns:
                self._wait_until(until_ns)
                return
            self._wait_until(plan.start_ns)
            self._draw_slot(plan, from_ns, collect, timing)
            if self._esc:
                self._esc -= 1
                self._pause()
                self.scheduler.restart()

    # -- baseline -------------------------------------------------------------------------
    def measure_baseline(self, seconds: float = 1.0) -> dict[str, Any]:
        """Run the loop for ``seconds`` and measure the session's own latency (module notes).

        One frame is drawn first and not counted: it compiles the kernels (seconds on a busy
        machine), which is start-up, not the display's latency.
        """
        warm_until = self.clock() + int(max(seconds, 10.0) * 1e9)
        while self.clock() < warm_until and not len(self.pump.buffer):
            self._pump()
            self.sleep(0.001)
        if len(self.pump.buffer):
            self.live.draw_now(self.pump.buffer, self.live.complete_frame(self.clock()) + 1)
        self.scheduler = self._new_scheduler()  # the warm-up draw's time is not a draw's
        self._interval_timings = []
        self._present_infos = []
        summaries: list[dict[str, float]] = []
        start = self.clock()
        self._frames(start + int(seconds * 1e9), summaries, start, check_dropout=False)
        rec, infos = self._interval_timings, self._present_infos
        self._interval_timings = []
        lag = [r.lag_ns / 1e6 for r in rec if r.lag_ns is not None]
        present = [(i.t_flip_done_ns - i.t_submit_ns) / 1e6 for i in infos]
        gpu = [i.gpu_elapsed_ns / 1e6 for i in infos if i.gpu_elapsed_ns is not None]
        render = [r.render_ns / 1e6 for r in rec]

        def med(v: list[float]) -> float | None:
            return float(np.median(v)) if v else None

        # One present per refresh in vsync mode: their spacing is the refresh.
        flips = [i.t_flip_done_ns for i in infos] if self.present_mode == "vsync" else []
        return {
            **baseline_spread(lag, flips, self.renderer.config.mode.refresh_hz),
            "baseline_latency_ms": med(lag), "baseline_p95_ms": (float(np.percentile(lag, 95))
                                                                 if lag else None),
            "baseline_frames": len(lag), "baseline_missed": sum(r.missed for r in rec),
            "present_ms": med(present), "gpu_draw_ms": med(gpu), "render_ms": med(render),
            "baseline_method": "median over one second of presented frames (or slices) of "
                               "the mean over their lines of photon time minus the time of "
                               "the pose shown, beyond the injected latency; photon times "
                               "from the raster model (latency-lab session docs: method and "
                               "limits)",
        }

    # -- keys and screens -----------------------------------------------------------------
    def _on_key(self, name: str, t_ns: int) -> None:
        # While a response is awaited every key (Escape too) goes to the keyboard observer,
        # which pauses on the first Escape and aborts on the second; otherwise Escape pauses
        # whatever the presenter is doing.
        if name == "escape" and not self._responding:
            self._esc += 1
            return
        if self.keys is not None:
            self.keys.push(name, t_ns)

    def _end_response(self) -> None:
        """Leaving a response: an Escape that arrived with or after the answer still counts."""
        if (self._responding and self.keys is not None
                and any(name == "escape" for name, _ in self.keys.drain())):
            self._esc += 1
        self._responding = False

    def idle(self) -> None:
        """Keep the tracker pipeline and the window's events going while waiting."""
        self._pump()
        if self.window is not None:
            self.window.dispatch_events()

    def paused_screen(self) -> None:
        self._screen("Paused. Press 1 or 2 to go on, or Escape again to stop.")

    def respond_screen(self) -> None:
        self._screen("Which interval had the latency? 1 or 2")

    def _screen(self, text: str) -> None:
        if self.window is None:
            return
        m = self.renderer.config.mode
        self.window.present(text_frame(text, m.h_active, m.v_active))

    def _wait_key(self, timeout_s: float | None = None) -> str | None:
        """Wait for a key (Escape included); keeps the tracker pipeline running."""
        deadline = None if timeout_s is None else self.clock() + round(timeout_s * 1e9)
        if self.keys is not None:
            self.keys.clear()
        while deadline is None or self.clock() < deadline:
            self._pump()
            if self.window is not None:
                self.window.dispatch_events()
            if self._esc:
                self._esc -= 1
                return "escape"
            if self.keys is not None:
                ev = self.keys.get(0.01)
                if ev is not None:
                    return ev[0]
            else:
                self.sleep(0.01)
        return None

    def _pause(self) -> None:
        self._event("pause", None)
        self._screen("Paused. Press any key to go on, or Escape again to stop.")
        if self.window is None and self.keys is None:
            raise AbortSession("aborted with Escape")
        k = self._wait_key()
        if k == "escape":
            raise AbortSession("aborted with a second Escape")
        self._event("resume", None)

    def _event(self, name: str, info: IntervalInfo | None, at: int | None = None,
               **fields: Any) -> None:
        """Tell :attr:`on_event` of ``name`` at host time ``at`` (default: now), with the
        interval's fields."""
        if self.on_event is not None:
            if info is not None:
                fields = {"trial": info.trial, "phase": info.phase, "interval": info.interval,
                          "latency_ms": info.latency_ms, **fields}
            self.on_event(name, self.clock() if at is None else at, fields)

    # -- the presenter protocol -----------------------------------------------------------
    def show(self, kind: str, text: str) -> None:
        self._end_response()
        self._responding = kind == "respond"
        if kind == "respond" and self.keys is not None:
            self.keys.clear()  # only keys after the prompt answer
        if kind in ("instructions", "break", "end", "pause", "resume") and self.window is None:
            self.echo(f"[{kind}] {text}")
        self._screen(text if kind != "cue" else text.upper())
        if kind == "cue":
            t_end = self.clock() + 400_000_000
            while self.clock() < t_end:
                self._pump()
                if self.window is not None:
                    self.window.dispatch_events()
                self.sleep(0.005)

    def wait_continue(self, kind: str) -> None:
        self._end_response()
        if not self.wait_for_keys:
            return
        self._screen({"instructions": "Press a key to begin.",
                      "break": "Take a short break. Press a key to go on."}.get(kind,
                                                                                "Press a key."))
        while True:
            k = self._wait_key()
            if k != "escape":
                return
            self._pause()
            return

    def present_interval(self, info: IntervalInfo) -> IntervalResult:
        self._end_response()
        if self._esc:
            self._esc -= 1
            self._pause()
        lat_ns = round(info.latency_ms * 1e6)
        self._use_condition(info.condition, lat_ns)
        while True:
            self._pump()
            start = self.clock()
            self.pump.set_latency(lat_ns, now_ns=start)
            self._event("interval_onset", info, at=start)
            summaries: list[dict[str, float]] = []
            timing: list[FrameTiming] = []
            if self.save_traces:
                self.pump.start_capture(start)
            try:
                self._frames(start + round(info.duration_s * 1e9), summaries, start,
                             timing=timing)
                if not summaries and self._went_quiet(start):
                    # No frame to show and the tracker silent: it stopped as the interval
                    # began, before the silence reached --dropout-ms. A dropout too.
                    raise _Dropout
            except _Dropout:
                self.pump.stop_capture()  # the interval starts again, and so does its trace
                self._recover(info)
                continue  # no trial is lost
            break
        self._event("interval_offset", info)
        captured = self.pump.stop_capture()
        trace = None
        if captured is not None:
            trace = info.trace_path
            write_interval_trace(Path(info.session_dir) / trace, captured.samples,
                                 captured.left_m, captured.right_m, rig=self.rig,
                                 rate_hz=self.rate_hz, source=self.url, info=info)
        if info.interval == 1 and info.isi_s > 0:
            # The inter-stimulus interval is blank (it showed the first interval's stimulus,
            # at its latency, for isi_s more): the tracker and the window's events go on.
            self._screen("")
            self._wait_until(self.clock() + round(info.isi_s * 1e9))
        if not summaries:
            raise AbortSession(f"no frame was rendered in the {info.duration_s:g} s interval")
        run = self.renderer.run_summary(summaries)  # lines before the first pose left out
        measured = run["latency_mean_ms"]
        swim = float(np.sqrt(np.mean([s["swim_rms_px"] ** 2 for s in summaries])))
        ft = summarize_frames(timing, self.present_mode)
        render = [r.render_ns for r in timing if r.render_ns]
        return IntervalResult(info.latency_ms, measured, swim, trace,
                              {"frames": len(summaries), "no_pose_lines": run["no_pose_lines"],
                               "clamped_lines": run["clamped_lines"]}, **ft,
                              render_median_ms=(float(np.median(render)) / 1e6 if render
                                                else None))

    def _went_quiet(self, start_ns: int) -> bool:
        """Whether the tracker sent nothing since ``start_ns`` or is silent now, for longer
        than four of its sample periods (20 ms at least), once what waits is taken."""
        self._pump()
        quiet_ns = max(round(4e9 / self.rate_hz) if self.rate_hz > 0 else 0, 20_000_000)
        return (self.pump.last_rx_ns < start_ns or self._tracker_error is not None
                or self.pump.silent_ns(self.clock()) > quiet_ns)

    def _recover(self, info: IntervalInfo) -> None:
        err = self._tracker_error
        why = str(err) if err is not None else "no samples"
        msg = (f"The tracker stopped ({why}). Waiting for it to come back; Escape stops the "
               f"session.")
        self.notices.append(f"trial {info.trial} interval {info.interval}: tracker dropout "
                            f"({why})")
        self.echo(f"[tracker] {msg}")
        self._event("dropout", info, reason=why)
        self._screen(msg)
        deadline = self.clock() + round(self.recover_s * 1e9)
        seen = self.pump.last_rx_ns
        while self.clock() < deadline:
            if (self._pump() and self.pump.last_rx_ns > seen
                    and self._tracker_error is None):
                self._event("tracker_back", info)
                self.echo("[tracker] back: the interval starts again")
                self.notices.append(f"trial {info.trial}: tracker back, interval repeated")
                return
            if self.window is not None:
                self.window.dispatch_events()
            if self._esc:
                raise AbortSession("aborted with Escape while the tracker was lost")
            self.sleep(0.01)
        raise AbortSession(f"the tracker did not come back within {self.recover_s:g} s "
                           f"({why}); everything so far is saved: resume with --resume")
