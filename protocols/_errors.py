"""Exceptions raised by the protocols package.

Library code raises; only the CLI chooses exit codes. Errors about bad input (a study config,
a trial log) derive from ``ValueError`` as well as :class:`ProtocolError`, so callers can catch
them by meaning.
"""

from __future__ import annotations

__all__ = ["ProtocolError"]


class ProtocolError(Exception):
    """Base class of every error (and abort) the protocols package raises on purpose."""
