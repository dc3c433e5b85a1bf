"""What both emulators of ``latency-lab tracker emulate`` (the tracker's and the photodiode
board's) do around their run: SIGTERM as a clean stop, and the port they talk on."""

from __future__ import annotations

import argparse
import signal
from collections.abc import Callable
from types import FrameType
from typing import Any

from latency_lab.errors import user_path
from tracker.emulator import PtyPort, SerialPort, open_pty

__all__ = ["open_port", "sigterm_stops"]


def sigterm_stops() -> tuple[dict[str, bool], Callable[..., Any] | int | None]:
    """From now on SIGTERM raises KeyboardInterrupt, with ``stop["now"]`` set (a clean stop,
    exit 0, where Ctrl-C is 130). Returns ``(stop, the old handler)`` to restore after.
    Installed before any link exists, so that the link is removed however the run ends."""
    stop = {"now": False}

    def _on_signal(signum: int, frame: FrameType | None) -> None:
        stop["now"] = True
        raise KeyboardInterrupt

    return stop, signal.signal(signal.SIGTERM, _on_signal)


def open_port(args: argparse.Namespace, baud: int) -> PtyPort | SerialPort:
    """The port of ``--pty`` (linked at ``--link``) or of ``--url`` at ``baud``."""
    if not args.pty:
        return SerialPort(args.url, baud)
    if args.link:
        with user_path(args.link):  # the link's folder may be missing or not writable
            return open_pty(args.link)
    return open_pty()
