"""Exceptions raised by the tracker package.

Library code raises; only the CLI chooses exit codes. Errors that mean "the input you gave is
wrong" (a bad URL, a malformed trace, a missing port, a parameter out of range) derive from
the builtin a caller expects (``ValueError``, ``FileNotFoundError``, ``FileExistsError``,
``OSError``) as well as ``TrackerError``, so callers can catch them by meaning, and the CLI can
tell them from bugs. Each message names the file, line, field, parameter or URL at fault.
"""

from __future__ import annotations

__all__ = [
    "DisconnectedError",
    "IKError",
    "PortError",
    "SourceURLError",
    "TraceFormatError",
    "TrackerError",
    "TrackerFileExistsError",
    "TrackerFileNotFoundError",
    "TrackerInputError",
]


class TrackerError(Exception):
    """Base class of every error the tracker package raises on purpose."""


class TrackerInputError(TrackerError, ValueError):
    """A parameter given to a tracker function or class is of the wrong type, shape or range.

    The message names the parameter (or field) at fault.
    """


class TrackerFileNotFoundError(TrackerError, FileNotFoundError):
    """A file or folder named by the user (e.g. the folder of a trace to write) is missing."""


class TrackerFileExistsError(TrackerError, FileExistsError):
    """An output file exists already and overwriting it was not asked for."""


class SourceURLError(TrackerInputError):
    """A tracker source URL is malformed, has an unknown scheme or a bad query parameter."""


class TraceFormatError(TrackerInputError):
    """A trace file is malformed, truncated, non-monotonic or holds non-finite values.

    Parameters
    ----------
    path : str
        The file.
    message : str
        What is wrong.
    line : int, optional
        The 1-based line number in the file, where one is at fault.
    field : str, optional
        The column or header field at fault.
    """

    def __init__(
        self, path: str, message: str, *, line: int | None = None, field: str | None = None
    ):
        self.path = str(path)
        self.line = line
        self.field = field
        where = self.path if line is None else f"{self.path}:{line}"
        what = f" (field {field!r})" if field is not None else ""
        super().__init__(f"{where}: {message}{what}")


class PortError(TrackerError, OSError):
    """A serial port is missing, busy, or cannot be opened with the requested settings."""


class DisconnectedError(TrackerError, ConnectionError):
    """The device stopped answering or the port went away while a source was reading."""


class IKError(TrackerInputError):
    """Inverse kinematics did not converge: the target is out of reach or near a singularity."""
