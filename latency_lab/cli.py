"""The ``latency-lab`` command line.

Each subcommand is a module of :mod:`latency_lab.commands`, listed in :data:`COMMANDS` with
its one-line help; its ``add_arguments(parser)`` gives the parser its description, arguments
and the function that runs it. Only the module of the subcommand being run is imported.

Every error reaches the user as one line on stderr, with the exit code :data:`EXIT_CODES`
gives it:

* exit 2: a usage error or bad input: a :class:`~latency_lab.errors.CLIError` (with its own
  code), an argparse error, or a library's own error (``tracker.TrackerError``,
  ``renderer_sim`` ``RendererError``, ``protocols`` ``ProtocolError``, ``analysis``
  ``AnalysisError``: a malformed trace, a bad URL, a missing or busy port, a bad config);
* exit 1: a runtime fault: a tracker that disconnects, a machine that lacks a display or
  OpenGL (the message says what to install or set), or an OSError of the system's own (a
  failed write, a full disk), reported as ``error: PATH: strerror``;
* exit 1: anything else is a bug, reported as ``internal error: TYPE: MESSAGE``; set
  ``LATENCY_LAB_DEBUG=1`` to see its traceback;
* exit 1: a dependency that is not installed (:data:`DEPENDENCIES`): the line names the
  package and the command that installs it;
* exit 130: interrupted with Ctrl-C.

Python warnings raised while a command runs (numba's performance and deprecation warnings,
numpy's, a library's) reach stderr as one line each, ``latency-lab: warning: CATEGORY:
FIRST LINE (module)``, once per message; ``LATENCY_LAB_DEBUG=1`` shows them whole. (ffmpeg's
and dask's output is captured where they run: :mod:`renderer_sim.video`,
:mod:`latency_lab.sweep`.)
"""

from __future__ import annotations

import argparse
import contextlib
import importlib
import os
import sys
import traceback
import warnings
from collections.abc import Iterable, Iterator, Sequence
from typing import TextIO

from latency_lab._version import __version__
from latency_lab.errors import CLIError, one_line

__all__ = [
    "COMMANDS",
    "DEPENDENCIES",
    "EXIT_CODES",
    "CLIError",
    "build_parser",
    "exit_code",
    "main",
    "missing_dependency",
    "one_line_warnings",
]

PROG = "latency-lab"

#: The subcommands, in the order ``--help`` lists them, with their one-line help. Each is the
#: module of that name in :mod:`latency_lab.commands`.
COMMANDS: dict[str, str] = {
    "demo": "run the main job: a complete simulated study, then its report",
    "analyze": "trial logs into thresholds, group statistics, figures and a report",
    "replay": "replay a logged tracker trace through the delay line and the simulator",
    "session": "run a participant session (live tracker, delay line, JIT display)",
    "bench": "run the benchmarks and print their figures",
    "simulate": "run a simulated study into a data directory",
    "render": "render a mixed-reality scene for an HPO light-field display",
    "tracker": "tracker devices and traces: emulate, record, inspect",
    "calibrate": "measure the display's latency with a photodiode sensor",
}

#: The errors the CLI expects, as ``module:class``, with their exit codes; the first that
#: matches wins (:func:`exit_code`). The runtime faults come before their libraries' bases.
EXIT_CODES: tuple[tuple[str, int], ...] = (
    ("tracker._errors:DisconnectedError", 1),  # the device went away while reading
    ("renderer_sim._errors:SetupError", 1),  # no display, no OpenGL, a missing extra
    ("tracker._errors:TrackerError", 2),
    ("renderer_sim._errors:RendererError", 2),
    ("protocols._errors:ProtocolError", 2),
    ("analysis._errors:AnalysisError", 2),
    ("builtins:OSError", 1),  # the system's: a failed write, a full disk
)


#: Packages that the project depends on, with the line that installs each: an import of one
#: that fails is a set-up fault (exit 1, with that line), not a bug.
DEPENDENCIES: dict[str, str] = {
    **dict.fromkeys(("numpy", "serial", "scipy", "numba", "tqdm", "PIL"),
                    "pip install latency-lab (./latency-lab installs it into .venv)"),
    **dict.fromkeys(("pandas", "matplotlib"), "pip install 'latency-lab[analysis]'"),
    **dict.fromkeys(("moderngl", "trimesh"), "pip install 'latency-lab[render]'"),
    "pyglet": "pip install 'latency-lab[window]'",
    **dict.fromkeys(("imageio", "imageio_ffmpeg"), "pip install 'latency-lab[video]'"),
    **dict.fromkeys(("dask", "distributed"), "pip install 'latency-lab[sweep]'"),
    "cv2": "pip install 'latency-lab[webcam]'",
    **dict.fromkeys(("pylsl", "pyxdf"), "pip install 'latency-lab[lsl]'"),
}


def missing_dependency(exc: BaseException) -> str | None:
    """The one-line message for an import of a dependency that is not installed, else None."""
    if not isinstance(exc, ModuleNotFoundError) or not exc.name:
        return None
    root = exc.name.partition(".")[0]
    hint = DEPENDENCIES.get(root)
    return None if hint is None else f"{root} is not installed: {hint}"


def warning_line(message: Warning | str, category: type[Warning], module: str) -> str:
    """A warning as the one line :func:`one_line_warnings` prints (without the prefix)."""
    lines = [ln.strip() for ln in str(message).strip().splitlines() if ln.strip()]
    first = lines[0] if lines else ""
    more = f" (+{len(lines) - 1} more lines; LATENCY_LAB_DEBUG=1 shows them)" \
        if len(lines) > 1 else ""
    return f"{category.__name__}: {first} ({module}){more}"


@contextlib.contextmanager
def one_line_warnings(stream: TextIO | None = None) -> Iterator[None]:
    """Inside, each distinct Python warning is printed once as one line on ``stream``
    (default: stderr at the time) instead of Python's two or more lines with source; the
    warning filters in force (``-W``, ``PYTHONWARNINGS``) still decide what is shown.
    With ``LATENCY_LAB_DEBUG`` set, warnings are shown as Python shows them."""
    if os.environ.get("LATENCY_LAB_DEBUG"):
        yield
        return
    seen: set[tuple[str, str]] = set()

    def show(message: Warning | str, category: type[Warning], filename: str, lineno: int,
             file: TextIO | None = None, line: str | None = None) -> None:
        module = _module_of(filename)
        text = warning_line(message, category, module)
        key = (category.__name__, text)
        if key in seen:
            return
        seen.add(key)
        out = stream if stream is not None else sys.stderr
        with contextlib.suppress(OSError, ValueError):  # a closed pipe loses a warning only
            print(f"{PROG}: warning: {text}", file=out, flush=True)

    with warnings.catch_warnings():
        warnings.showwarning = show
        yield


def _module_of(filename: str) -> str:
    """``.../site-packages/numba/core/typed_passes.py`` -> ``numba.core.typed_passes``."""
    path = os.path.normpath(filename)
    parts = path.split(os.sep)
    for anchor in ("site-packages", "dist-packages"):
        if anchor in parts:
            parts = parts[len(parts) - parts[::-1].index(anchor):]
            break
    else:
        for i, part in enumerate(parts):
            if part in ("latency_lab", "tracker", "renderer_sim", "protocols", "analysis",
                        "labio"):
                parts = parts[i:]
                break
        else:
            parts = [os.path.basename(path)]
    name = ".".join(parts)
    return name[:-3] if name.endswith(".py") else name


class _Parser(argparse.ArgumentParser):
    """An ArgumentParser whose errors are one line, naming the subcommand."""

    def error(self, message: str) -> None:  # type: ignore[override]
        raise CLIError(f"{self.prog}: {message} (see '{self.prog} --help')", 2)


def build_parser(commands: Iterable[str] | None = None) -> argparse.ArgumentParser:
    """The parser; ``commands`` names the subcommands whose arguments it gets (None: all)."""
    wanted = set(COMMANDS if commands is None else commands)
    parser = _Parser(
        prog=PROG,
        description="Latency-perception experiments on light-field displays.",
    )
    parser.add_argument("--version", action="version", version=f"{PROG} {__version__}")
    sub = parser.add_subparsers(dest="command", metavar="COMMAND", parser_class=_Parser)
    sub.required = True
    for name, help_line in COMMANDS.items():
        p = sub.add_parser(name, help=help_line)
        if name in wanted:
            # Imported here, one command at a time: all of them would load every library
            # (analysis alone takes seconds, pandas and matplotlib with it) before even
            # `tracker emulate` could open its pty.
            importlib.import_module(f"latency_lab.commands.{name}").add_arguments(p)
    return parser


def _command(argv: Sequence[str]) -> str | None:
    """The subcommand that ``argv`` names: its first word that is not an option."""
    return next((a for a in argv if not a.startswith("-")), None)


def _loaded_class(spec: str) -> type | None:
    """The class ``module:name`` if its module is imported already, else None.

    An exception can only be an instance of a class that exists, so classifying one needs no
    import: the CLI does not load a library just to find out that an error is not its own.
    """
    module, _, name = spec.partition(":")
    cls = getattr(sys.modules.get(module), name, None)
    return cls if isinstance(cls, type) else None


def exit_code(exc: BaseException) -> int | None:
    """The exit code of an expected error (see the module notes), or None for a bug."""
    if isinstance(exc, CLIError):
        return exc.code
    for spec, code in EXIT_CODES:
        cls = _loaded_class(spec)
        if cls is not None and isinstance(exc, cls):
            return code
    return None


def main(argv: Sequence[str] | None = None) -> int:
    """Run the CLI; returns the exit status."""
    args_in = list(sys.argv[1:] if argv is None else argv)
    try:
        parser = build_parser([c for c in [_command(args_in)] if c in COMMANDS])
        args = parser.parse_args(args_in)
        with one_line_warnings():
            return int(args.func(args) or 0)
    except KeyboardInterrupt:
        print(f"{PROG}: interrupted", file=sys.stderr)
        return 130
    except SystemExit as e:  # --help and --version exit through here
        return int(e.code or 0) if isinstance(e.code, int | None) else 2
    except BrokenPipeError:
        return 1
    except Exception as exc:
        missing = missing_dependency(exc)
        if missing is not None:
            print(f"{PROG}: error: {missing}", file=sys.stderr)
            return 1
        code = exit_code(exc)
        if code is None:
            if os.environ.get("LATENCY_LAB_DEBUG"):
                traceback.print_exc()
            print(f"{PROG}: internal error: {type(exc).__name__}: {one_line(exc)} "
                  "(set LATENCY_LAB_DEBUG=1 for the traceback)", file=sys.stderr)
            return 1
        print(f"{PROG}: error: {one_line(exc)}", file=sys.stderr)
        return code
