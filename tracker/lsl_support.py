"""pylsl, imported only where LSL is used, quiet, and with one-line errors where it is missing.

:func:`import_pylsl` imports pylsl on first use (``import tracker`` needs only numpy and
pyserial) and sets liblsl's log level to fatal errors only, so that the CLI's stderr stays
one line: liblsl would print INFO lines at start-up and an ERR line whenever a stream breaks
off, which the sources report themselves. A user's own liblsl configuration
(``LSLAPICFG``, ``lsl_api.cfg``) or ``LATENCY_LAB_DEBUG`` leaves liblsl's logging as it is.

:func:`local_clock_offset` measures the offset from ``pylsl.local_clock()`` to the host's
monotonic clock, in integer nanoseconds.
"""

from __future__ import annotations

import contextlib
import os
import time
from types import ModuleType

import numpy as np

from tracker._errors import TrackerError

__all__ = ["INSTALL_HINT", "LslNotInstalledError", "import_pylsl", "local_clock_offset"]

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


def local_clock_offset(n: int = 64) -> tuple[int, int]:
    """``(offset_ns, jitter_ns)``: ``time.monotonic_ns() - pylsl.local_clock()`` in ns.

    Each of ``n`` readings brackets ``local_clock()`` between two ``monotonic_ns()`` calls;
    the offset is the median over the quarter with the narrowest brackets (the readings a
    preemption did not stretch), the jitter the standard deviation of all ``n``.
    """
    pylsl = import_pylsl()
    lc = pylsl.local_clock
    offs = np.empty(n, dtype=np.int64)
    width = np.empty(n, dtype=np.int64)
    for i in range(n):
        a = time.monotonic_ns()
        t = lc()
        b = time.monotonic_ns()
        offs[i] = (a + b) // 2 - round(t * 1e9)
        width[i] = b - a
    best = offs[np.argsort(width, kind="stable")[: max(1, n // 4)]]
    return int(np.median(best)), round(float(np.std(offs)))
