"""``latency-lab session``: a participant session in real time.

The loop
--------
A live tracker source (serial, an emulator on a pty, or synthetic motion paced by the clock)
is read on a background thread. Its samples become eye poses through the arm's forward
kinematics and go into the delay line, which applies the latency of the current interval;
the delayed poses fill a pose buffer, from which the JIT simulator renders each frame with
per-scanline viewpoints and presents it at the monitor's refresh (or into a headless sink).
The protocol (``protocols.SessionRunner``) asks for instructions, practice trials, the cues
of each interval, the response, breaks and the end screen; every trial is fsynced to the
trial log before the next starts, and each interval's tracker trace is saved.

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
message; when samples come back (a lost serial link is reopened every half second) the
interval is presented again from its start, so no trial is lost; after ``--recover-s``
(default 10 s) without samples the session aborts cleanly, saved and resumable.
"""

from __future__ import annotations

import argparse
import contextlib
import queue
import shutil
import sys
import threading
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np

__all__ = ["LivePresenter", "parse_observer", "register", "text_frame"]

DEFAULT_TRACKER = "synthetic://sway?amplitude_m=0.15&freq_hz=0.5&rate_hz=5000"
#: The reader thread's batching interval.
READ_BATCH_S = 0.004
#: A frame is rendered this long after its simulated scan-out ends, so that the tracker
#: samples for its last lines have arrived (transport and batching delay).
RENDER_MARGIN_NS = 10_000_000


def text_frame(text: str, width: int, height: int, *, size: int = 26) -> np.ndarray:
    """A grey frame with ``text`` centred (lines split on newlines), uint8 (H, W)."""
    from PIL import Image, ImageDraw, ImageFont

    img = Image.new("L", (width, height), 24)
    draw = ImageDraw.Draw(img)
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
        w = draw.textlength(ln, font=font)
        draw.text(((width - w) / 2, y), ln, fill=235, font=font)
        y += step
    return np.asarray(img, dtype=np.uint8)


class _Dropout(Exception):
    pass


class LivePresenter:
    """The session's presenter: live tracker -> delay line -> JIT simulator -> window.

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
        Silence that counts as a dropout; how long to wait for the tracker to come back.
    """

    def __init__(self, url: str, *, renderer_config: dict[str, Any] | None = None,
                 window: Any = None, keys: Any = None, wait_for_keys: bool = False,
                 dropout_ms: float = 300.0, recover_s: float = 10.0,
                 clock: Callable[[], int] = time.monotonic_ns, echo: Callable[[str], Any] = print,
                 save_traces: bool = True):
        self.url = url
        self.window = window
        self.keys = keys
        self.wait_for_keys = wait_for_keys
        self.dropout_ns = int(dropout_ms * 1e6)
        self.recover_s = float(recover_s)
        self.clock = clock
        self.echo = echo
        self.save_traces = save_traces
        self.renderer_config = dict(renderer_config or {})
        self.display_info: dict[str, Any] = {}
        self.notices: list[str] = []
        self._q: queue.Queue[Any] = queue.Queue()
        self._stop = threading.Event()
        self._thread: threading.Thread | None = None
        self._source: Any = None
        self._offset: int | None = None
        self._last_t = -(2**62)
        self._last_rx = 0
        self._error: BaseException | None = None
        self._rec: list[tuple[Any, np.ndarray, np.ndarray]] | None = None
        self._rec_from = 0
        self._esc = 0  # Escapes pressed and not yet acted on
        self._responding = False

    # -- set-up ---------------------------------------------------------------------------
    def open(self, *, first_sample_timeout_s: float = 10.0) -> None:
        """Open the tracker, start reading, build the renderer and measure the baseline."""
        from latency_lab.pipeline import _default_lf
        from renderer_sim import JITRenderer, LiveRenderer, PoseBuffer, RenderConfig
        from renderer_sim.display import HeadlessSink
        from tracker import DelayLine

        self._source = self._open_source()
        self.rig = self._source.rig
        self.rate_hz = float(self._source.rate_hz)
        self._thread = threading.Thread(target=self._reader, name="tracker", daemon=True)
        self._thread.start()
        deadline = time.monotonic() + first_sample_timeout_s
        while self._last_rx == 0:
            # The reader thread retries a silent or lost link; only the deadline gives up.
            if time.monotonic() > deadline:
                if self._error is not None:
                    raise self._error
                raise TimeoutError(f"{self.url}: no tracker samples within "
                                   f"{first_sample_timeout_s:g} s")
            self._pump()
            time.sleep(0.01)
        cfg = RenderConfig(**self.renderer_config)
        self.renderer = JITRenderer(_default_lf(), cfg, t0_ns=self.clock())
        self.sink = self.window if self.window is not None else HeadlessSink(keep=1)
        self.buffer = PoseBuffer()
        self.live = LiveRenderer(self.renderer, self.sink, clock=self.clock)
        self.delay = DelayLine(6, 0, max_latency_ns=2_000_000_000)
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

    def _open_source(self) -> Any:
        from tracker import open_source

        realtime = True if self.url.startswith(("synthetic:", "replay:")) else None
        return open_source(self.url, realtime=realtime, clock=self.clock)

    def _reader(self) -> None:
        while not self._stop.is_set():
            # Read in batches of a few ms: one read per sample would spend the GIL on
            # per-call overhead (and, for synthetic motion, on inverse kinematics).
            time.sleep(READ_BATCH_S)
            try:
                s = self._source.read(timeout_s=0.05)
            except Exception as e:  # a lost link: reopen it until the presenter gives up
                self._error = e
                with contextlib.suppress(Exception):  # closing a dead port
                    self._source.close()
                while not self._stop.is_set():
                    time.sleep(0.5)
                    try:
                        self._source = self._open_source()
                        self._error = None
                        break
                    except Exception as e2:
                        self._error = e2
                continue
            if len(s):
                self._q.put((s, self.clock()))  # stamped on arrival, on the reader thread
            if getattr(self._source, "exhausted", False):
                return

    def close(self) -> None:
        self._stop.set()
        if self._thread is not None:
            self._thread.join(timeout=2)
        if self._source is not None:
            with contextlib.suppress(Exception):
                self._source.close()

    # -- the pose pipeline ----------------------------------------------------------------
    def _pump(self) -> int:
        """Move received samples through FK and the delay line into the pose buffer."""
        n = 0
        while True:
            try:
                s, t_read = self._q.get_nowait()
            except queue.Empty:
                return n
            now = self.clock()
            t = np.asarray(s.t_ns, np.int64)
            if self._offset is None:
                # Sources on their own time base (synthetic, replayed: samples released when
                # due, the first at once) are shifted once, by the first batch's arrival.
                self._offset = (0 if abs(int(t[-1]) - t_read) < 1_000_000_000
                                else t_read - int(t[-1]))
            t = t + self._offset
            keep = t > self._last_t
            if not keep.all():
                s, t = s[keep], t[keep]
            if t.size == 0:
                continue
            left, right, _ = self.rig.eyes_from_counts(s.counts)
            self._last_t = int(t[-1])
            self._last_rx = now
            if not hasattr(self, "delay"):
                continue  # still opening: only the first sample matters
            self.delay.push(t, np.hstack([left, right]))
            d = self.delay.query(t)
            v = d.valid
            if v.any():
                self.buffer.push(t[v], d.pose[v, :3], d.pose[v, 3:], sample_t_ns=d.sample_t_ns[v])
            if self._rec is not None:
                from tracker import Samples

                r = t >= self._rec_from  # the interval's own samples, not the ISI's
                if r.any():
                    self._rec.append((Samples(
                        t[r], np.asarray(s.recv_t_ns)[r] + self._offset,
                        np.asarray(s.device_t_ns)[r], np.asarray(s.seq)[r],
                        np.asarray(s.counts)[r]), left[r], right[r]))
            n += int(t.size)

    def _frames(self, until_ns: int, collect: list[dict[str, float]] | None,
                from_ns: int, check_dropout: bool = True) -> None:
        while True:
            now = self.clock()
            if now >= until_ns:
                return
            self._pump()
            if check_dropout and (self._error is not None
                                  or now - self._last_rx > self.dropout_ns):
                raise _Dropout
            out = (self.live.step(self.buffer, now_ns=now - RENDER_MARGIN_NS)
                   if len(self.buffer) else None)
            if out is None:
                if self.window is not None:
                    self.window.dispatch_events()
                time.sleep(0.001)
            elif collect is not None:
                res, _ = out
                if int(res.log.latch_t_ns.min()) >= from_ns:
                    collect.append(res.summary)
            if self._esc:
                self._esc -= 1
                self._pause()

    # -- baseline -------------------------------------------------------------------------
    def measure_baseline(self, seconds: float = 1.0) -> dict[str, Any]:
        """Run the loop for ``seconds`` and measure what the real display adds (module notes)."""
        end = self.clock() + int(seconds * 1e9)
        lag, present, gpu, render = [], [], [], []
        while self.clock() < end:
            self._pump()
            now = self.clock()
            t0 = time.perf_counter_ns()
            out = (self.live.step(self.buffer, now_ns=now - RENDER_MARGIN_NS)
                   if len(self.buffer) else None)
            if out is None:
                time.sleep(0.001)
                continue
            res, info = out
            render.append((time.perf_counter_ns() - t0) / 1e6)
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
        deadline = None if timeout_s is None else time.monotonic() + timeout_s
        if self.keys is not None:
            self.keys.clear()
        while deadline is None or time.monotonic() < deadline:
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
                time.sleep(0.01)
        return None

    def _pause(self) -> None:
        from protocols import AbortSession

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
                time.sleep(0.005)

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

    def present_interval(self, info: Any) -> Any:
        from protocols import AbortSession, IntervalResult

        self._end_response()
        if self._esc:
            self._esc -= 1
            self._pause()
        lat_ns = round(info.latency_ms * 1e6)
        while True:
            self._pump()
            start = self.clock()
            self.delay.set_latency(lat_ns, from_t_ns=max(start, self._last_t + 1))
            summaries: list[dict[str, float]] = []
            self._rec = [] if self.save_traces else None
            self._rec_from = start
            try:
                self._frames(start + round(info.duration_s * 1e9), summaries, start)
            except _Dropout:
                self._rec = None
                self._recover(info)
                continue  # the interval starts again: no trial is lost
            break
        rec, self._rec = self._rec, None
        trace = None
        if rec and self.save_traces:
            trace = info.trace_path
            self._write_trace(Path(info.session_dir) / trace, rec, info)
        if info.interval == 1 and info.isi_s > 0:
            self._screen("")
            self._frames(self.clock() + round(info.isi_s * 1e9), None, 0, check_dropout=False)
        if not summaries:
            raise AbortSession(f"no frame was rendered in the {info.duration_s:g} s interval")
        measured = float(np.mean([s["latency_mean_ms"] for s in summaries]))
        swim = float(np.sqrt(np.mean([s["swim_rms_px"] ** 2 for s in summaries])))
        return IntervalResult(info.latency_ms, measured, swim, trace,
                              {"frames": len(summaries)})

    def _recover(self, info: Any) -> None:
        from protocols import AbortSession

        why = str(self._error) if self._error is not None else "no samples"
        msg = (f"The tracker stopped ({why}). Waiting for it to come back; Escape stops the "
               f"session.")
        self.notices.append(f"trial {info.trial} interval {info.interval}: tracker dropout "
                            f"({why})")
        self.echo(f"[tracker] {msg}")
        self._screen(msg)
        deadline = time.monotonic() + self.recover_s
        seen = self._last_rx
        while time.monotonic() < deadline:
            if self._pump() and self._last_rx > seen and self._error is None:
                self.echo("[tracker] back: the interval starts again")
                self.notices.append(f"trial {info.trial}: tracker back, interval repeated")
                return
            if self.window is not None:
                self.window.dispatch_events()
            if self._esc:
                raise AbortSession("aborted with Escape while the tracker was lost")
            time.sleep(0.01)
        raise AbortSession(f"the tracker did not come back within {self.recover_s:g} s "
                           f"({why}); everything so far is saved: resume with --resume")

    def _write_trace(self, path: Path, rec: list, info: Any) -> None:
        from tracker import Samples, TraceWriter

        s = Samples.concat([r[0] for r in rec], rec[0][0].counts.shape[1])
        left = np.concatenate([r[1] for r in rec])
        right = np.concatenate([r[2] for r in rec])
        path.parent.mkdir(parents=True, exist_ok=True)
        with TraceWriter(path, rig=self.rig, rate_hz=self.rate_hz, source=self.url,
                         overwrite=True, extra_meta={"trial": info.trial,
                                                     "interval": info.interval,
                                                     "latency_ms": info.latency_ms}) as w:
            w.write(s, left, right)


# --------------------------------------------------------------------------- the CLI
def parse_observer(spec: str, *, keys: Any = None, on_pause: Any = None,
                   on_resume: Any = None) -> tuple[Any, bool]:
    """``keyboard`` or ``simulated[:threshold=15,slope=3.5,lapse=0.02,seed=0,function=..]``.

    Returns ``(observer, waits_for_keys)``.
    """
    from protocols import KeyboardObserver, SimulatedObserver, TerminalKeySource

    name, _, rest = spec.partition(":")
    if name == "keyboard":
        if rest:
            raise ValueError(f"--observer keyboard takes no parameters, got {rest!r}")
        return KeyboardObserver(keys if keys is not None else TerminalKeySource(),
                                on_pause=on_pause, on_resume=on_resume), True
    if name == "simulated":
        kw: dict[str, Any] = {"threshold_ms": 15.0, "slope": 3.5, "lapse": 0.02, "seed": 0}
        names = {"threshold": "threshold_ms", "threshold_ms": "threshold_ms", "slope": "slope",
                 "lapse": "lapse", "seed": "seed", "function": "function"}
        for part in filter(None, rest.split(",")):
            k, eq, v = part.partition("=")
            if not eq or k not in names:
                raise ValueError(f"--observer simulated: unknown parameter {part!r}; valid: "
                                 f"threshold, slope, lapse, seed, function")
            try:
                kw[names[k]] = v if k == "function" else (int(v) if k == "seed" else float(v))
            except ValueError:
                raise ValueError(f"--observer simulated: {k}={v!r} is not a number") from None
        return SimulatedObserver(**kw), False
    raise ValueError(f"--observer {spec!r}: choose keyboard or simulated[:threshold=..,"
                     f"slope=..,lapse=..,seed=..]")


def register(sub: Any) -> None:
    p = sub.add_parser(
        "session", help="run a participant session (live tracker, delay line, JIT display)",
        description="Run one session of the study in real time: the tracker feeds the delay "
                    "line, the JIT simulator renders each frame with per-scanline viewpoints "
                    "and presents it in a window (or headless); 1/2 or the arrow keys answer, "
                    "Escape pauses and a second Escape aborts with everything saved.")
    p.add_argument("--participant", required=True, metavar="ID")
    p.add_argument("--session", type=int, default=1, metavar="N")
    p.add_argument("--config", metavar="study.toml", help="the study design (default: built in)")
    p.add_argument("--tracker", default=DEFAULT_TRACKER, metavar="URL",
                   help="tracker source URL (default: synthetic sway paced by the clock)")
    p.add_argument("--observer", default="keyboard", metavar="SPEC",
                   help="keyboard (default) or simulated[:threshold=15,slope=3.5,lapse=0.02,"
                        "seed=0]")
    p.add_argument("--display", choices=("window", "headless"), default="window")
    p.add_argument("--data", default="data", metavar="DIR", help="data directory (./data)")
    p.add_argument("--resume", action="store_true", help="continue a crashed or aborted session")
    p.add_argument("--force", action="store_true",
                   help="start over: the existing session folder is kept, renamed aside")
    p.add_argument("--fullscreen", action="store_true")
    p.add_argument("--update", default="scanline", metavar="POLICY",
                   help="viewpoint update policy (default scanline, the hardware)")
    p.add_argument("--dropout-ms", type=float, default=300.0)
    p.add_argument("--recover-s", type=float, default=10.0)
    p.set_defaults(func=_cmd)


def _cmd(args: argparse.Namespace) -> int:
    from latency_lab.errors import CLIError
    from protocols import QueueKeySource, SessionRunner, StudyConfig, load_study, session_dir

    if args.resume and args.force:
        raise CLIError("session: give --resume or --force, not both")
    study = load_study(args.config) if args.config else StudyConfig()
    folder = session_dir(args.data, args.participant, args.session)
    exists = (folder / "trials.csv").exists() or (folder / "session.json").exists()
    if exists and not (args.resume or args.force):
        raise FileExistsError(f"{folder}: this participant's session is already recorded; "
                              f"continue it with --resume or start over with --force")
    if args.resume and not exists:
        raise FileNotFoundError(f"{folder}: no session to resume")
    if args.force and exists:
        aside = folder.with_name(f"{folder.name}.replaced-{time.strftime('%Y%m%dT%H%M%S')}")
        shutil.move(str(folder), str(aside))
        print(f"the old session was moved aside to {aside}", file=sys.stderr)
    window = None
    keys = None
    if args.display == "window":
        from renderer_sim.display import Window

        window = Window(640, 480, title=f"latency-lab session {args.participant}",
                        fullscreen=args.fullscreen)
        keys = QueueKeySource()
    try:
        parse_observer(args.observer)  # a bad spec fails before anything opens
        pres = LivePresenter(args.tracker, window=window, keys=keys,
                             wait_for_keys=args.observer == "keyboard" and window is not None,
                             dropout_ms=args.dropout_ms, recover_s=args.recover_s,
                             renderer_config={"policy": args.update})
        if keys is not None:
            keys.pump = pres.idle
        observer, _ = parse_observer(args.observer, keys=keys, on_pause=pres.paused_screen,
                                     on_resume=pres.respond_screen)
        try:
            pres.open()
            b = pres.display_info.get("baseline_latency_ms")
            print(f"baseline latency of this display: "
                  f"{'n/a' if b is None else f'{b:.2f} ms'} "
                  f"({pres.display_info.get('baseline_frames', 0)} frames)", flush=True)
            runner = SessionRunner(study, participant=args.participant, session=args.session,
                                   data_dir=args.data, observer=observer, presenter=pres)
            res = runner.resume() if args.resume else runner.run()
        finally:
            pres.close()
    finally:
        if window is not None:
            window.close()
    from protocols import read_header

    summ = read_header(res.folder).get("summary", {}).get("staircases", [])
    th = ", ".join(f"{s['threshold_ms']:.1f} ms" + (f" ({s['flag']})" if s.get("flag") else "")
                   for s in summ) or ", ".join(f"{t:.1f} ms" for t in res.thresholds_ms)
    print(f"session {res.status}: {res.n_trials} trials; staircase thresholds (reversal "
          f"averages): {th}")
    for n in pres.notices:
        print(f"note: {n}")
    print(f"data: {res.folder}")
    if res.status != "completed":
        why = read_header(res.folder).get("abort_reason", "")
        print(f"latency-lab: the session was {res.status} ({why}); everything so far is "
              f"saved: continue with --resume", file=sys.stderr)
        return 1
    return 0
