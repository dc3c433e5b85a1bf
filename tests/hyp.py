"""Hypothesis example counts that follow the profile (see conftest.py).

A test that needs its own count writes ``@settings(max_examples=examples(40))``: 40 under the
``ci`` and ``dev`` profiles, ten times that under ``nightly``.
"""

from __future__ import annotations

import os

PROFILE = os.environ.get("HYPOTHESIS_PROFILE", "ci")
_SCALE = {"ci": 1, "dev": 1, "nightly": 10}
if PROFILE not in _SCALE:
    raise RuntimeError(f"HYPOTHESIS_PROFILE={PROFILE!r}: expected one of {sorted(_SCALE)}")


def examples(n: int) -> int:
    """The number of examples for a test that runs ``n`` under the ``ci`` profile."""
    return n * _SCALE[PROFILE]
