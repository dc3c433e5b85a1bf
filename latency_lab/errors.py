"""The application's own error, :class:`CLIError`: a bad command line or bad input.

The subcommands raise it and :mod:`latency_lab.cli` reports it as one line with its exit code.
It lives apart from the CLI so that the subcommand modules, which the CLI imports, need not
import the CLI back. :func:`user_path` turns a failure to open a path the user gave into one.
"""

from __future__ import annotations

import os
from collections.abc import Iterator
from contextlib import contextmanager

__all__ = ["BAD_PATH_ERRORS", "CLIError", "one_line", "user_path"]

#: The OSErrors that say a path is wrong: missing, already there, a folder where a file was
#: meant (or the reverse), or not allowed. Other OSErrors (a full disk, an I/O error) are
#: runtime faults of the machine, not bad input.
BAD_PATH_ERRORS: tuple[type[OSError], ...] = (FileNotFoundError, FileExistsError,
                                              IsADirectoryError, NotADirectoryError,
                                              PermissionError)


class CLIError(Exception):
    """An error the CLI reports as one line, with an exit code (2 by default)."""

    def __init__(self, message: str, code: int = 2):
        super().__init__(message)
        self.code = code


def one_line(exc: BaseException) -> str:
    """The one line that reports ``exc``: ``PATH: strerror`` for an OSError that names its
    file, else the first line of its message (its type's name if it has none)."""
    if isinstance(exc, OSError) and exc.filename and exc.strerror:
        return f"{exc.filename}: {exc.strerror}"
    msg = str(exc).strip().splitlines()
    return msg[0] if msg else type(exc).__name__


@contextmanager
def user_path(*paths: str | os.PathLike[str]) -> Iterator[None]:
    """Open, read or create the user's ``paths`` inside: a :data:`BAD_PATH_ERRORS` failure
    becomes a :class:`CLIError` (exit 2) whose line names the file (the first of ``paths``
    where the error itself names none)."""
    try:
        yield
    except BAD_PATH_ERRORS as exc:
        msg, names = one_line(exc), [os.fspath(p) for p in paths]
        if names and not exc.filename and not any(n in msg for n in names):
            msg = f"{names[0]}: {msg}"
        raise CLIError(msg) from exc
