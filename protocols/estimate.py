"""Threshold estimates from staircase reversals.

The classic estimate of a transformed up-down staircase is the mean of the levels at its last
reversals (Levitt 1971); the first reversals, made while the steps are still large, are
skipped. ``analysis`` re-exports :func:`reversal_threshold`.

:func:`staircase_threshold` is the one rule for a staircase's reported threshold, shared by
the session runner (``latency-lab session`` prints it, ``session.json`` records it) and
``latency-lab analyze``: a staircase without a counted reversal (after the skipped ones) has
no threshold, NaN (written ``null`` / ``n/a``), never 0 nor the mean of the levels it visited.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from protocols._errors import ProtocolInputError

__all__ = ["ReversalEstimate", "reversal_threshold", "staircase_threshold",
           "staircase_threshold_text"]


@dataclass(frozen=True)
class ReversalEstimate:
    """Mean and SD of the reversal levels used, how many, and why it may be unreliable.

    ``flag`` is "" when the estimate used the requested number of reversals, else a short
    reason ("too few reversals: 5 of 8", "no reversals").
    """

    threshold_ms: float
    sd_ms: float
    n_used: int
    flag: str = ""

    @property
    def defined(self) -> bool:
        """Whether there is a threshold (:func:`staircase_threshold` gives NaN where not)."""
        return math.isfinite(self.threshold_ms)


def reversal_threshold(levels_ms: Sequence[float] | np.ndarray, *, last: int | None = 8,
                       skip: int = 0) -> ReversalEstimate:
    """Mean of the last ``last`` reversal levels, after skipping the first ``skip``.

    Parameters
    ----------
    levels_ms : sequence of float
        Reversal levels in the order they happened.
    last : int or None
        How many of the final reversals to average (None: all after ``skip``).
    skip : int
        Reversals to discard at the start.

    Returns
    -------
    ReversalEstimate
        With fewer reversals than asked for, all available (after ``skip``) are used and the
        estimate is flagged; with none, the threshold is the mean of all levels given (or
        0 when there are none) and flagged, never a bare NaN.

    Notes
    -----
    :math:`\\hat t = \\frac{1}{K}\\sum_{i=n-K+1}^{n} r_i`, SD with ``ddof=1`` (0 for K = 1).
    """
    r = np.asarray(levels_ms, dtype=np.float64)
    if r.ndim != 1:
        raise ProtocolInputError(f"levels_ms must be 1-D, got shape {r.shape}")
    if not np.isfinite(r).all():
        raise ProtocolInputError("levels_ms must be finite")
    if skip < 0 or (last is not None and last < 1):
        raise ProtocolInputError("skip must be >= 0 and last >= 1")
    pool = r[skip:]
    if pool.size == 0:
        t = float(r.mean()) if r.size else 0.0
        return ReversalEstimate(t, 0.0, 0, "no reversals" if r.size == 0 else
                                f"too few reversals: none after skipping {skip}")
    want = pool.size if last is None else last
    used = pool[-want:]
    flag = "" if used.size >= want else f"too few reversals: {used.size} of {want}"
    sd = float(used.std(ddof=1)) if used.size > 1 else 0.0
    return ReversalEstimate(float(used.mean()), sd, int(used.size), flag)


def staircase_threshold(reversal_levels_ms: Sequence[float] | np.ndarray, *, n_trials: int,
                        last: int | None = 8, skip: int = 0) -> ReversalEstimate:
    """A staircase's reversal threshold under the one rule for degenerate staircases.

    The mean of the last ``last`` counted reversals after skipping ``skip``
    (:func:`reversal_threshold`), except:

    * no trials: no threshold (NaN, SD NaN), flag ``"no trials"``;
    * no counted reversal after the skipped ones: no threshold (NaN, SD NaN), flag
      ``"no reversals"`` (or ``"too few reversals: none after skipping k"``): a staircase
      that never turned says only that the threshold lies beyond where it went;
    * fewer reversals than ``last``: the mean of those there are, flagged
      ``"too few reversals: n of K"``; the SD is NaN with one reversal.

    Both ``latency-lab session`` and ``latency-lab analyze`` report through this function, so
    they agree on every log.
    """
    if n_trials < 0:
        raise ProtocolInputError(f"n_trials must be >= 0, got {n_trials}")
    est = reversal_threshold(reversal_levels_ms, last=last, skip=skip)
    if n_trials == 0:
        return ReversalEstimate(math.nan, math.nan, 0, "no trials")
    if est.n_used == 0:
        return ReversalEstimate(math.nan, math.nan, 0, est.flag)
    if est.n_used == 1:
        return ReversalEstimate(est.threshold_ms, math.nan, 1, est.flag)
    return est


def staircase_threshold_text(threshold_ms: float | None, flag: str = "") -> str:
    """A staircase threshold as ``session`` and ``analyze`` print it: ``"12.5 ms"``, with its
    flag in parentheses, and ``"n/a"`` where :func:`staircase_threshold` gives none (NaN, or
    ``null`` in ``session.json``)."""
    undefined = threshold_ms is None or not math.isfinite(threshold_ms)
    text = "n/a" if undefined else f"{threshold_ms:.1f} ms"
    return f"{text} ({flag})" if flag else text
