"""Exceptions raised by the analysis package.

Library code raises; only the CLI chooses exit codes. Every error the package raises on purpose
derives from :class:`AnalysisError`. Errors about bad input (a data folder, a trial log, an
option) derive from ``ValueError`` as well, and a missing input file from
``FileNotFoundError``. A malformed trial log or session header is the schema's own
:class:`protocols.TrialLogError` (a :class:`protocols.ProtocolError`).
"""

from __future__ import annotations

__all__ = ["AnalysisError", "AnalysisFileNotFoundError", "AnalysisInputError", "DataError"]


class AnalysisError(Exception):
    """Base class of every error the analysis package raises on purpose."""


class DataError(AnalysisError, ValueError):
    """A data directory cannot be analysed; the message names the path and the reason."""


class AnalysisInputError(AnalysisError, ValueError):
    """An analysis option is invalid; the message names the option."""


class AnalysisFileNotFoundError(AnalysisError, FileNotFoundError):
    """A file given to the analysis (an extra figure for the report) does not exist."""
