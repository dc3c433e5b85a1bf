"""``latency-lab tracker emulate --protocol photodiode``: a sensor board watching the X screen."""

from __future__ import annotations

import argparse
import json
import signal

from latency_lab.commands._emulate_port import open_port, sigterm_stops
from latency_lab.errors import CLIError
from tracker._xscreen import ScreenRegion, ScreenUnavailable
from tracker.photodiode_emulator import SensorEmulator

__all__ = ["emulate_photodiode", "parse_region"]


def parse_region(text: str, flag: str = "--region") -> tuple[int, int, int, int]:
    """``"X,Y,W,H"`` to four integers (W, H positive, X, Y not negative)."""
    parts = text.split(",")
    try:
        x, y, w, h = (int(p) for p in parts)
    except ValueError:
        raise CLIError(f"{flag} must be X,Y,W,H (four integers, pixels), got {text!r}") \
            from None
    if x < 0 or y < 0 or w < 1 or h < 1:
        raise CLIError(f"{flag} must have X, Y >= 0 and W, H >= 1, got {text!r}")
    return x, y, w, h


def emulate_photodiode(args: argparse.Namespace) -> int:
    prog = "tracker emulate --protocol photodiode"
    if args.duration is not None and args.duration <= 0:
        raise CLIError(f"{prog}: --duration must be positive")
    if not args.lag_ms >= 0:
        raise CLIError(f"{prog}: --lag-ms must be >= 0, got {args.lag_ms:g}")
    if not 0 < args.threshold < 255:
        raise CLIError(f"{prog}: --threshold must be in (0, 255), got {args.threshold:g}")
    if not args.beat_ms > 0:
        raise CLIError(f"{prog}: --beat-ms must be positive, got {args.beat_ms:g}")
    if not -1000 <= args.drift_ppm <= 1000:
        raise CLIError(f"{prog}: --drift-ppm must be in [-1000, 1000], got {args.drift_ppm:g}")
    if args.link and not args.pty:
        raise CLIError(f"{prog}: --link needs --pty")
    region = parse_region(args.region)
    baud = args.baud or 115200
    if baud <= 0:
        raise CLIError(f"{prog}: --baud must be positive")
    try:
        screen = ScreenRegion(*region)
    except ScreenUnavailable as exc:
        raise CLIError(f"{prog}: {exc}", 1) from None

    stop, old = sigterm_stops()
    try:
        port = open_port(args, baud)
    except BaseException:
        signal.signal(signal.SIGTERM, old)
        screen.close()
        raise
    emu: SensorEmulator | None = None
    code = 0
    try:
        if args.pty:
            print(port.path, flush=True)
        emu = SensorEmulator(port, screen, lag_ms=args.lag_ms, threshold=args.threshold,
                             beat_ms=args.beat_ms, duration_s=args.duration,
                             drift_ppm=args.drift_ppm)
        emu.run()
    except KeyboardInterrupt:
        code = 0 if stop["now"] else 130
    except ScreenUnavailable as exc:
        raise CLIError(f"{prog}: {exc}", 1) from None
    finally:
        signal.signal(signal.SIGTERM, signal.SIG_IGN)
        port.close(drain_s=0.5)
        screen.close()
        signal.signal(signal.SIGTERM, old)
        if emu is not None:
            summary = {"emulator": {"protocol": "photodiode", "baud": baud,
                                    "device": port.path, "lag_ms": args.lag_ms,
                                    "region": list(region), **emu.stats.as_dict()}}
            print(json.dumps(summary), flush=True)
    return code
