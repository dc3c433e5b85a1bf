"""The application's own error: :class:`CLIError`, a bad command line or bad input.

The subcommands raise it and :mod:`latency_lab.cli` reports it as one line with its exit code.
It lives apart from the CLI so that the subcommand modules, which the CLI imports, need not
import the CLI back.
"""

from __future__ import annotations

__all__ = ["CLIError"]


class CLIError(Exception):
    """An error the CLI reports as one line, with an exit code (2 by default)."""

    def __init__(self, message: str, code: int = 2):
        super().__init__(message)
        self.code = code
