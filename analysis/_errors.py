"""Exceptions raised by the analysis package.

Library code raises; only the CLI chooses exit codes. Errors about bad input (a data folder, a
trial log, an option) derive from ``ValueError`` as well as :class:`AnalysisError`.
"""

from __future__ import annotations

__all__ = ["AnalysisError"]


class AnalysisError(Exception):
    """Base class of every error the analysis package raises on purpose."""
