"""``latency-lab calibrate photodiode``: measure what the participant sees with a light sensor.

The command opens a window (``--display window``) whose top-left corner holds a patch, flashes
the patch ``--period-ms`` apart for ``--seconds``, and records the host time each flash frame's
present returned (and each dark frame after it). Meanwhile a thread reads the sensor board
(:mod:`tracker.photodiode_source`, any pyserial URL), stamping each frame's arrival. Then the
board clock is fitted to the host clock, the crossings are paired with the flashes
(:mod:`tracker.photodiode_pairing`) and ``photodiode.json`` is written atomically.

Exit status: 2 for bad input (a bad flag, an output file that exists without ``--force``, a
sensor URL that does not open); 1 for a sensor that sends nothing, or that saw none of the
flashes before they timed out (the set-up is at fault, not the command line: the sensor is
not on the patch, or its threshold is wrong). Nothing is written then.
"""

from __future__ import annotations

import argparse
import datetime as _dt
import json
import os
import sys
import threading
import time
from pathlib import Path
from typing import Any

import numpy as np

from latency_lab._version import __version__
from latency_lab.errors import CLIError, user_path
from tracker._errors import TrackerError
from tracker.photodiode import FALLING, RISING
from tracker.photodiode_pairing import fit_board_clock, pair_flashes, photodiode_result
from tracker.photodiode_source import PhotodiodeSource, SensorEvents

__all__ = ["add_arguments"]

_PROG = "calibrate photodiode"


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.description = "Measure the display's latency with a light sensor."
    sub = p.add_subparsers(dest="calibrate_command", metavar="WHAT")
    sub.required = True
    ph = sub.add_parser(
        "photodiode", help="flash a patch and time it with a photodiode sensor board",
        description="Flash a patch in the top-left corner of a window at known times, read "
                    "the sensor board's threshold crossings (the frame documented in the "
                    "README), pair them with the flashes and write photodiode.json: median, "
                    "p95, spread and the pairing rate of the lags. Exit 1 if the sensor sees "
                    "no flash (nothing is written).")
    ph.add_argument("--sensor", required=True, metavar="URL",
                    help="the sensor board: a device path, a pyserial URL or "
                         "serial://DEVICE?baud=N")
    ph.add_argument("--display", default="window", choices=("window",),
                    help="where to flash the patch (default window)")
    ph.add_argument("--seconds", type=float, default=10.0, metavar="S",
                    help="how long to flash (default 10)")
    ph.add_argument("--out", default="photodiode.json", metavar="FILE",
                    help="the result (default photodiode.json)")
    ph.add_argument("--force", action="store_true", help="replace FILE if it exists")
    ph.add_argument("--size", default="640x480", metavar="WxH",
                    help="window size, pixels (default 640x480)")
    ph.add_argument("--patch", type=int, default=64, metavar="PX",
                    help="side of the square patch in the top-left corner (default 64)")
    ph.add_argument("--period-ms", type=float, default=500.0, metavar="MS",
                    help="time from one flash to the next; each is lit for half (default 500)")
    ph.add_argument("--max-lag-ms", type=float, default=200.0, metavar="MS",
                    help="the longest lag to wait for after a flash (default 200)")
    ph.add_argument("--baud", type=int, default=115200, help="link speed (default 115200)")
    ph.set_defaults(func=_photodiode)


def _size(text: str) -> tuple[int, int]:
    try:
        w, h = (int(v) for v in text.lower().split("x"))
    except ValueError:
        raise CLIError(f"{_PROG}: --size must be WxH in pixels, e.g. 640x480, got {text!r}") \
            from None
    if w < 1 or h < 1:
        raise CLIError(f"{_PROG}: --size must be positive, got {text!r}")
    return w, h


def _check(args: argparse.Namespace) -> tuple[int, int]:
    if not args.seconds > 0:
        raise CLIError(f"{_PROG}: --seconds must be positive, got {args.seconds:g}")
    if not args.period_ms >= 20:
        raise CLIError(f"{_PROG}: --period-ms must be at least 20, got {args.period_ms:g}")
    if not 0 < args.max_lag_ms < args.period_ms / 2:
        raise CLIError(f"{_PROG}: --max-lag-ms must be positive and below half of "
                       f"--period-ms ({args.period_ms / 2:g}), got {args.max_lag_ms:g}")
    if args.seconds * 1000 < args.period_ms:
        raise CLIError(f"{_PROG}: --seconds {args.seconds:g} is shorter than one flash "
                       f"period (--period-ms {args.period_ms:g})")
    if args.baud <= 0:
        raise CLIError(f"{_PROG}: --baud must be positive, got {args.baud}")
    w, h = _size(args.size)
    if not 1 <= args.patch <= min(w, h):
        raise CLIError(f"{_PROG}: --patch must be 1..{min(w, h)} pixels (the window is "
                       f"{w}x{h}), got {args.patch}")
    return w, h


def _check_out(path: Path, force: bool) -> None:
    """Refuse an existing FILE without --force, a folder, or a missing folder (exit 2)."""
    if path.is_dir():
        raise CLIError(f"{path}: is a folder; --out names the result file")
    if path.exists() and not force:
        raise CLIError(f"{path}: exists; pass --force to replace it, or choose another --out")
    if not path.parent.is_dir():
        raise CLIError(f"{path}: the folder {str(path.parent)!r} does not exist")


class _Reader(threading.Thread):
    """Reads the sensor in the background, so each frame is stamped when it arrives."""

    def __init__(self, source: PhotodiodeSource):
        super().__init__(daemon=True, name="photodiode-reader")
        self.source = source
        self.parts: list[SensorEvents] = []
        self.error: BaseException | None = None
        self._stop_now = threading.Event()

    def run(self) -> None:
        try:
            while not self._stop_now.is_set():
                ev = self.source.read(timeout_s=0.02)
                if len(ev):
                    self.parts.append(ev)
        except BaseException as exc:  # reported by the main thread
            self.error = exc

    def stop(self) -> SensorEvents:
        self._stop_now.set()
        self.join(timeout=5)
        return SensorEvents.concat(self.parts)


def _flash(args: argparse.Namespace, size: tuple[int, int], reader: _Reader
           ) -> tuple[np.ndarray, np.ndarray, dict[str, Any]]:
    """Flash the patch; the present-return times of flash onsets and offsets, window info."""
    from renderer_sim.window import Window  # the window extra: only this command needs it

    w, h = size
    dark = np.zeros((h, w), dtype=np.uint8)
    lit = dark.copy()
    lit[: args.patch, : args.patch] = 255
    period = round(args.period_ms * 1e6)
    on_ns = period // 2
    n_flash = int(args.seconds * 1000 // args.period_ms)
    ons: list[int] = []
    offs: list[int] = []
    clock = time.monotonic_ns
    with Window(w, h, title="latency-lab calibrate photodiode", vsync=True) as win:
        frame_ns = round(1e9 / (win.refresh_hz or 60.0))
        t0 = clock() + 500_000_000  # half a second of dark first: the sensor settles
        t_end = t0 + n_flash * period + round(args.max_lag_ms * 1e6) + 200_000_000
        shown = False
        while True:
            now = clock()
            if now >= t_end:
                break
            if win.has_exit:
                raise CLIError(f"{_PROG}: the window was closed before the flashes ended; "
                               "nothing written", 1)
            if reader.error is not None:
                break
            k, phase = divmod(now - t0, period)
            want = now >= t0 and k < n_flash and phase < on_ns
            info = win.present(lit if want else dark)
            if want != shown:
                (ons if want else offs).append(info.t_flip_done_ns)
                shown = want
            spare = frame_ns - (clock() - now)
            if spare > 1_000_000:  # no vsync (Xvfb): pace the frames at the refresh rate
                time.sleep(spare / 1e9)
        meta = {"size": [w, h], "patch": [0, 0, args.patch, args.patch],
                "gl_renderer": win.gl_renderer, "refresh_hz": win.refresh_hz,
                "frames": win.count}
    return np.array(ons, dtype=np.int64), np.array(offs, dtype=np.int64), meta


def _photodiode(args: argparse.Namespace) -> int:
    size = _check(args)
    out = Path(args.out)
    with user_path(args.out):
        _check_out(out, args.force)
    source = PhotodiodeSource(args.sensor, baud=args.baud)
    reader = _Reader(source)
    switch = sys.getswitchinterval()
    sys.setswitchinterval(0.0005)  # the reader stamps arrivals: let it in promptly
    try:
        reader.start()
        ons, offs, window = _flash(args, size, reader)
        events = reader.stop()
    finally:
        sys.setswitchinterval(switch)
        reader.stop()
        source.close()
    if reader.error is not None:
        if isinstance(reader.error, TrackerError):
            raise reader.error
        raise CLIError(f"{_PROG}: reading the sensor {args.sensor} failed: {reader.error}", 1)
    if len(events) == 0:
        raise CLIError(f"{_PROG}: no frame from the sensor at {args.sensor} in "
                       f"{args.seconds:g} s; is the board connected and powered? nothing "
                       "written", 1)
    clock = fit_board_clock(events.device_ns, events.recv_ns)
    host = clock.to_host(events.device_ns)
    max_lag = round(args.max_lag_ms * 1e6)
    rising = pair_flashes(ons, host[events.kind == RISING], max_lag_ns=max_lag)
    falling = pair_flashes(offs, host[events.kind == FALLING], max_lag_ns=max_lag)
    if rising.n_matched == 0:
        raise CLIError(
            f"{_PROG}: the sensor at {args.sensor} saw none of the {rising.n_flashes} flashes "
            f"within --max-lag-ms {args.max_lag_ms:g} ({rising.n_crossings} rising crossings"
            f"); put it on the {args.patch}-pixel patch in the window's top-left corner and "
            "check its threshold; nothing written", 1)
    meta = {"software_version": __version__,
            "created_utc": _dt.datetime.now(_dt.UTC).isoformat(timespec="seconds"),
            "sensor": args.sensor, "display": args.display, "window": window,
            "period_ms": args.period_ms, "max_lag_ms": args.max_lag_ms,
            "parser": source.stats}
    doc = photodiode_result(rising, clock, falling=falling, meta=meta)
    from labio import write_atomic

    with user_path(args.out):
        if out.exists() and not args.force:  # appeared while the flashes ran
            raise CLIError(f"{out}: exists; pass --force to replace it, or choose another "
                           "--out")
        write_atomic(out, (json.dumps(doc, indent=2) + "\n").encode())
    print(f"photodiode: median {doc['median_ms']:.3f} ms, p95 {doc['p95_ms']:.3f} ms, IQR "
          f"{doc['iqr_ms']:.3f} ms; {rising.n_matched}/{rising.n_flashes} flashes paired, "
          f"{rising.spurious_crossings} spurious crossings -> {os.fspath(out)}")
    return 0
