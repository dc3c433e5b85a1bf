"""The ``latency-lab`` command line.

Subcommands are registered by the modules that implement them (``register(subparsers)``).
Every error reaches the user as one line on stderr:

* exit 2: a usage error or bad input (a malformed trace, a bad URL, a missing or busy port);
* exit 1: a runtime fault (a device that disconnects, a failed write);
* exit 130: interrupted with Ctrl-C.

Set ``LATENCY_LAB_DEBUG=1`` to see the traceback of an unexpected error.
"""

from __future__ import annotations

import argparse
import os
import sys
import traceback
from collections.abc import Sequence

from latency_lab._version import __version__
from latency_lab.errors import CLIError

__all__ = ["CLIError", "build_parser", "main"]  # CLIError: re-exported from its old place

PROG = "latency-lab"


class _Parser(argparse.ArgumentParser):
    """An ArgumentParser whose errors are one line, naming the subcommand."""

    def error(self, message: str) -> None:  # type: ignore[override]
        raise CLIError(f"{self.prog}: {message} (see '{self.prog} --help')", 2)


def build_parser() -> argparse.ArgumentParser:
    from latency_lab.commands import (
        analyze,
        bench,
        demo,
        render,
        replay,
        session,
        simulate,
        tracker,
    )

    parser = _Parser(
        prog=PROG,
        description="Latency-perception experiments on light-field displays.",
    )
    parser.add_argument("--version", action="version", version=f"{PROG} {__version__}")
    sub = parser.add_subparsers(dest="command", metavar="COMMAND", parser_class=_Parser)
    sub.required = True
    demo.register(sub)
    analyze.register(sub)
    replay.register(sub)
    session.register(sub)
    bench.register(sub)
    simulate.register(sub)
    render.register(sub)
    tracker.register(sub)
    return parser


def _exit_code(exc: BaseException) -> int | None:
    """Exit code for an expected error, or None for a bug."""
    from renderer_sim.mixed_reality.raytrace import GLUnavailable
    from tracker import DisconnectedError, PortError, TrackerError

    if isinstance(exc, CLIError):
        return exc.code
    if isinstance(exc, GLUnavailable):  # names the Debian packages to install
        return 1
    if isinstance(exc, DisconnectedError):
        return 1
    if isinstance(exc, PortError | ValueError | FileNotFoundError | FileExistsError |
                  IsADirectoryError | NotADirectoryError | PermissionError):
        return 2
    if isinstance(exc, TrackerError | OSError):
        return 1
    return None


def _message(exc: BaseException) -> str:
    if isinstance(exc, OSError) and exc.filename and exc.strerror:
        return f"{exc.filename}: {exc.strerror}"
    msg = str(exc).strip().splitlines()
    return msg[0] if msg else type(exc).__name__


def main(argv: Sequence[str] | None = None) -> int:
    """Run the CLI; returns the exit status."""
    try:
        parser = build_parser()
        args = parser.parse_args(argv)
        return int(args.func(args) or 0)
    except KeyboardInterrupt:
        print(f"{PROG}: interrupted", file=sys.stderr)
        return 130
    except SystemExit as e:  # --help and --version exit through here
        return int(e.code or 0) if isinstance(e.code, int | None) else 2
    except BrokenPipeError:
        return 1
    except Exception as exc:
        code = _exit_code(exc)
        if code is None:
            if os.environ.get("LATENCY_LAB_DEBUG"):
                traceback.print_exc()
            print(f"{PROG}: internal error: {type(exc).__name__}: {_message(exc)} "
                  "(set LATENCY_LAB_DEBUG=1 for the traceback)", file=sys.stderr)
            return 1
        print(f"{PROG}: error: {_message(exc)}", file=sys.stderr)
        return code
