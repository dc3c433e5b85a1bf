"""pylsl, imported only where LSL is used, quiet, and with one-line errors where it is missing.

:func:`import_pylsl` imports pylsl on first use (``import tracker`` needs only numpy and
pyserial) and sets liblsl's log level to fatal errors only, so that the CLI's stderr stays
one line: liblsl would print INFO lines at start-up and an ERR line whenever a stream breaks
off, which the sources report themselves. A user's own liblsl configuration
(``LSLAPICFG``, ``lsl_api.cfg``) or ``LATENCY_LAB_DEBUG`` leaves liblsl's logging as it is.

:func:`bracket_offset` measures how far a clock (``pylsl.local_clock()``) is from the host's
monotonic clock, from reads bracketed by two monotonic reads; :func:`local_clock_offset` is
that for liblsl's clock, in integer nanoseconds. The pose sources (``lsl://``) and the
session's outlets (``latency_lab.lsl_out``) both measure with it.
"""

from __future__ import annotations

import contextlib
import os
import time
from collections.abc import Callable
from types import ModuleType

import numpy as np

from tracker._errors import TrackerError

__all__ = ["INSTALL_HINT", "LslNotInstalledError", "bracket_offset", "import_pylsl",
           "local_clock_offset"]

INSTALL_HINT = "pip install 'latency-lab[lsl]'"
_QUIET = "[log]\nlevel = -3\n"
_configured = False


class LslNotInstalledError(TrackerError, ImportError):
    """pylsl (or pyxdf) is not installed."""


def import_pylsl() -> ModuleType:
    """The pylsl module, its liblsl set to log fatal errors only (see the module notes)."""
    global _configured
    try:
        import pylsl
    except (ImportError, RuntimeError, OSError) as e:  # pylsl raises RuntimeError without liblsl
        raise LslNotInstalledError(
            f"the Lab Streaming Layer (pylsl) is not installed or has no liblsl ({e}): "
            f"{INSTALL_HINT}") from None
    if not _configured:
        _configured = True
        if not (os.environ.get("LSLAPICFG") or os.environ.get("LATENCY_LAB_DEBUG")
                or os.path.exists("lsl_api.cfg")):
            with contextlib.suppress(Exception):  # an old liblsl: noisy, not broken
                pylsl.set_config_content(_QUIET)
    return pylsl


def import_pyxdf() -> ModuleType:
    """The pyxdf module, or a one-line error naming the extra that installs it."""
    try:
        import pyxdf
    except ImportError as e:
        raise LslNotInstalledError(f"pyxdf is not installed ({e}): {INSTALL_HINT}") from None
    return pyxdf


def bracket_offset(clock_s: Callable[[], float],
                   monotonic_ns: Callable[[], int] = time.monotonic_ns, n: int = 64
                   ) -> tuple[float, int, int]:
    """``(offset_s, width_ns, jitter_ns)``: ``clock_s() - monotonic`` in seconds.

    Each of ``n`` readings brackets ``clock_s()`` between two ``monotonic_ns()`` calls and
    takes it as read at the bracket's middle; the offset is the median over the quarter with
    the narrowest brackets (the readings a preemption did not stretch), ``width_ns`` the
    narrowest bracket (how well one reading can place the clock), ``jitter_ns`` the standard
    deviation of all ``n`` readings.
    """
    offs = np.empty(n, dtype=np.float64)
    width = np.empty(n, dtype=np.int64)
    for i in range(n):
        a = monotonic_ns()
        t = clock_s()
        b = monotonic_ns()
        offs[i] = t - (a + b) / 2e9
        width[i] = b - a
    best = offs[np.argsort(width, kind="stable")[: max(1, n // 4)]]
    return float(np.median(best)), int(width.min()), round(float(np.std(offs)) * 1e9)


def local_clock_offset(n: int = 64) -> tuple[int, int]:
    """``(offset_ns, jitter_ns)``: ``time.monotonic_ns() - pylsl.local_clock()`` in ns
    (:func:`bracket_offset`)."""
    off_s, _, jitter = bracket_offset(import_pylsl().local_clock, n=n)
    return -round(off_s * 1e9), jitter
