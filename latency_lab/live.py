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

Baseline latency
----------------
The simulated JIT display is shown on a conventional monitor: a frame can be presented only
after its simulated scan-out has ended (each line latches its own viewpoint), and the
window's swap then waits for the monitor. Before the session starts the presenter runs the
loop for a second and measures, for every presented frame, the host time at which the swap
(and ``glFinish``) returned, the GPU's draw time from GL timestamp queries, and the
simulated photon times of the frame's lines. The **baseline latency** recorded in the
session header (``display.baseline_latency_ms``) is the median of *swap completion minus the
mean simulated photon time*: the delay the real display adds on top of the simulated
display's own latency. Limits: the swap's return marks the vertical blank only with vsync on
a real display (on Xvfb there is none, and the figure is the copy time); the scan-out of the
physical panel and its pixel response are not seen by any clock here (a photodiode is needed
for those); timings are on the host's monotonic clock, GPU times converted to it.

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
import queue
import threading
import time
from collections.abc import Callable, Iterator
from pathlib import Path
from typing import Any

import numpy as np
from PIL import Image, ImageDraw, ImageFont

from latency_lab.pipeline import default_lightfield, write_interval_trace
from latency_lab.pump import PosePump
from protocols import AbortSession, IntervalInfo, IntervalResult, QueueKeySource
from renderer_sim import JITRenderer, LiveRenderer, RenderConfig
from renderer_sim.display import HeadlessSink, Sink, Window
from tracker import Samples, Source, TrackerError, open_source, parse_source_url

__all__ = ["LivePresenter", "TrackerReader", "text_frame"]

Clock = Callable[[], int]
Sleep = Callable[[float], object]

#: The reader thread's batching interval.
READ_BATCH_S = 0.004
#: A frame is rendered this long after its simulated scan-out ends, so that the tracker
#: samples for its last lines have arrived (transport and batching delay).
RENDER_MARGIN_NS = 10_000_000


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
    """

    def __init__(self, url: str, *, renderer_config: dict[str, Any] | None = None,
                 window: Window | None = None, keys: QueueKeySource | None = None,
                 wait_for_keys: bool = False, dropout_ms: float = 300.0,
                 recover_s: float = 10.0, clock: Clock = time.monotonic_ns,
                 sleep: Sleep = time.sleep, echo: Callable[[str], Any] = print,
                 save_traces: bool = True):
        self.url = url
        self.window = window
        self.keys = keys
        self.wait_for_keys = wait_for_keys
        self.dropout_ns = int(dropout_ms * 1e6)
        self.recover_s = float(recover_s)
        self.clock = clock
        self.sleep = sleep
        self.echo = echo
        self.save_traces = save_traces
        self.renderer_config = dict(renderer_config or {})
        RenderConfig(**self.renderer_config)  # a bad policy fails now, not after the tracker
        self.display_info: dict[str, Any] = {}
        self.notices: list[str] = []
        self._reader: TrackerReader | None = None
        self._esc = 0  # Escapes pressed and not yet acted on
        self._responding = False

    # -- set-up ---------------------------------------------------------------------------
    def open(self, *, first_sample_timeout_s: float = 10.0) -> None:
        """Open the tracker, start reading, build the renderer and measure the baseline."""
        realtime = True if self.url.startswith(("synthetic:", "replay:")) else None
        source = open_source(source_url(self.url, self.recover_s), realtime=realtime,
                             clock=self.clock)
        self.rig = source.rig
        self.rate_hz = float(source.rate_hz)
        self.pump = PosePump(self.rig)
        self._reader = reader = TrackerReader(source, clock=self.clock, sleep=self.sleep)
        reader.start()
        deadline = self.clock() + round(first_sample_timeout_s * 1e9)
        while self.pump.last_rx_ns == 0:
            # The source waits out a silent or lost link; only the deadline gives up.
            if self.clock() > deadline:
                if reader.error is not None:
                    raise reader.error
                raise TimeoutError(f"{self.url}: no tracker samples within "
                                   f"{first_sample_timeout_s:g} s")
            self._pump()
            self.sleep(0.01)
        cfg = RenderConfig(**self.renderer_config)
        self.renderer = JITRenderer(default_lightfield(), cfg, t0_ns=self.clock())
        self.sink: Sink = self.window if self.window is not None else HeadlessSink(keep=1)
        self.live = LiveRenderer(self.renderer, self.sink, clock=self.clock)
        self.pump.begin()
        if self.window is not None:
            self.window.on_key(self._on_key)
        self.display_info = {
            "mode": "window" if self.window is not None else "headless",
            "video_mode": cfg.mode.name, "refresh_hz": cfg.mode.refresh_hz,
            "policy": str(cfg.policy), "tracker": self.url, "tracker_rate_hz": self.rate_hz,
        }
        if self.window is not None:
            self.display_info.update(window_refresh_hz=self.window.refresh_hz,
                                     gl_renderer=self.window.gl_renderer,
                                     timer_queries=self.window.timer_queries)
        self.display_info.update(self.measure_baseline())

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

    def _frames(self, until_ns: int, collect: list[dict[str, float]] | None,
                from_ns: int, check_dropout: bool = True) -> None:
        while True:
            now = self.clock()
            if now >= until_ns:
                return
            self._pump()
            if check_dropout and (self._tracker_error is not None
                                  or self.pump.silent_ns(now) > self.dropout_ns):
                raise _Dropout
            out = (self.live.step(self.pump.buffer, now_ns=now - RENDER_MARGIN_NS)
                   if len(self.pump.buffer) else None)
            if out is None:
                if self.window is not None:
                    self.window.dispatch_events()
                self.sleep(0.001)
            elif collect is not None:
                res, _ = out
                if int(res.log.latch_t_ns.min()) >= from_ns:
                    collect.append(res.summary)
            if self._esc:
                self._esc -= 1
                self._pause()

    # -- baseline -------------------------------------------------------------------------
    def measure_baseline(self, seconds: float = 1.0) -> dict[str, Any]:
        """Run the loop for ``seconds`` and measure what the real display adds (module notes).

        One frame is drawn first and not counted: it compiles the kernels (seconds on a busy
        machine), which is start-up, not the display's latency.
        """
        warm_until = self.clock() + int(max(seconds, 10.0) * 1e9)
        while self.clock() < warm_until:
            self._pump()
            if len(self.pump.buffer) and self.live.step(
                    self.pump.buffer, now_ns=self.clock() - RENDER_MARGIN_NS) is not None:
                break
            self.sleep(0.001)
        end = self.clock() + int(seconds * 1e9)
        lag, present, gpu, render = [], [], [], []
        while self.clock() < end:
            self._pump()
            now = self.clock()
            out = (self.live.step(self.pump.buffer, now_ns=now - RENDER_MARGIN_NS)
                   if len(self.pump.buffer) else None)
            if out is None:
                self.sleep(0.001)
                continue
            res, info = out
            render.append((self.clock() - now) / 1e6)
            if info is not None:
                lag.append((info.t_flip_done_ns - float(res.log.photon_t_ns.mean())) / 1e6)
                present.append((info.t_flip_done_ns - info.t_submit_ns) / 1e6)
                if info.gpu_elapsed_ns is not None:
                    gpu.append(info.gpu_elapsed_ns / 1e6)

        def med(v: list[float]) -> float | None:
            return float(np.median(v)) if v else None

        return {
            "baseline_latency_ms": med(lag), "baseline_p95_ms": (float(np.percentile(lag, 95))
                                                                 if lag else None),
            "baseline_frames": len(lag), "present_ms": med(present), "gpu_draw_ms": med(gpu),
            "render_ms": med(render),
            "baseline_method": "median of swap completion minus the frame's mean simulated "
                               "photon time, over one second of frames (latency-lab session "
                               "docs: method and limits)",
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
        self._screen("Paused. Press any key to go on, or Escape again to stop.")
        if self.window is None and self.keys is None:
            raise AbortSession("aborted with Escape")
        k = self._wait_key()
        if k == "escape":
            raise AbortSession("aborted with a second Escape")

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
        while True:
            self._pump()
            start = self.clock()
            self.pump.set_latency(lat_ns, now_ns=start)
            summaries: list[dict[str, float]] = []
            if self.save_traces:
                self.pump.start_capture(start)
            try:
                self._frames(start + round(info.duration_s * 1e9), summaries, start)
            except _Dropout:
                self.pump.stop_capture()  # the interval starts again, and so does its trace
                self._recover(info)
                continue  # no trial is lost
            break
        captured = self.pump.stop_capture()
        trace = None
        if captured is not None:
            trace = info.trace_path
            write_interval_trace(Path(info.session_dir) / trace, captured.samples,
                                 captured.left_m, captured.right_m, rig=self.rig,
                                 rate_hz=self.rate_hz, source=self.url, info=info)
        if info.interval == 1 and info.isi_s > 0:
            self._screen("")
            self._frames(self.clock() + round(info.isi_s * 1e9), None, 0, check_dropout=False)
        if not summaries:
            raise AbortSession(f"no frame was rendered in the {info.duration_s:g} s interval")
        run = self.renderer.run_summary(summaries)  # lines before the first pose left out
        measured = run["latency_mean_ms"]
        swim = float(np.sqrt(np.mean([s["swim_rms_px"] ** 2 for s in summaries])))
        return IntervalResult(info.latency_ms, measured, swim, trace,
                              {"frames": len(summaries), "no_pose_lines": run["no_pose_lines"],
                               "clamped_lines": run["clamped_lines"]})

    def _recover(self, info: IntervalInfo) -> None:
        err = self._tracker_error
        why = str(err) if err is not None else "no samples"
        msg = (f"The tracker stopped ({why}). Waiting for it to come back; Escape stops the "
               f"session.")
        self.notices.append(f"trial {info.trial} interval {info.interval}: tracker dropout "
                            f"({why})")
        self.echo(f"[tracker] {msg}")
        self._screen(msg)
        deadline = self.clock() + round(self.recover_s * 1e9)
        seen = self.pump.last_rx_ns
        while self.clock() < deadline:
            if (self._pump() and self.pump.last_rx_ns > seen
                    and self._tracker_error is None):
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
