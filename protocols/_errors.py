"""Exceptions raised by the protocols package.

Library code raises; only the CLI chooses exit codes. Every error the package raises on purpose
derives from :class:`ProtocolError`. Errors about bad input (a study config, a trial log, a
parameter, a fit's data) derive from ``ValueError`` as well, and those about session folders
from ``FileExistsError`` or ``FileNotFoundError``, so that callers can catch them by meaning.
:class:`AbortSession` is not an error of the input: an observer or a presenter raises it to end
a session cleanly, so it is deliberately not a ``ValueError``.
"""

from __future__ import annotations

import os

__all__ = [
    "AbortSession",
    "ConfigError",
    "ProtocolError",
    "ProtocolInputError",
    "SessionExistsError",
    "SessionNotFoundError",
    "TrialLogError",
]


class ProtocolError(Exception):
    """Base class of every error (and abort) the protocols package raises on purpose."""


class ProtocolInputError(ProtocolError, ValueError):
    """A parameter is invalid: of a psychometric function, a fit, a staircase, an observer."""


class ConfigError(ProtocolError, ValueError):
    """A bad study or staircase configuration; the message names the field, and the file and
    table when it was read from one."""


class TrialLogError(ProtocolError, ValueError):
    """A trial log or session header is malformed; the message names the file and line."""

    def __init__(self, path: str | os.PathLike[str], message: str, *, line: int | None = None,
                 field: str | None = None):
        self.path = str(path)
        self.line = line
        self.field = field
        where = self.path if line is None else f"{self.path}:{line}"
        what = f" (field {field!r})" if field else ""
        super().__init__(f"{where}: {message}{what}")


class SessionExistsError(ProtocolError, FileExistsError):
    """A new session would be written where a session is already recorded."""


class SessionNotFoundError(ProtocolError, FileNotFoundError):
    """There is no recorded session where one was to be resumed."""


class AbortSession(ProtocolError):
    """Raised by an observer (or a presenter) to end the session cleanly."""
