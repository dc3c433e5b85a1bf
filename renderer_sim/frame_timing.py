"""Frame timing records: what each presented frame (or frameslice) cost and when it showed.

The live presenter makes one :class:`FrameTiming` per frame or slice it presents;
:func:`summarize_frames` turns an interval's records into the figures a trial log keeps
(frames presented, frames or slices that missed their deadline, the median and p95
presentation lag, the present mode). Pure: no clock, no GL.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np

from renderer_sim._errors import RendererInputError

__all__ = ["FrameTiming", "summarize_frames"]


@dataclass(frozen=True)
class FrameTiming:
    """One presented frame or frameslice.

    Attributes
    ----------
    t_present_ns : int
        Host clock when the present returned (or the slice's draw was done), ns.
    lag_ns : int or None
        Measured presentation lag of what it showed, ns: the estimated photon time of its
        lines minus the time of the pose they were drawn with, beyond the injected latency
        (None where the sink gives no time, e.g. a file sink).
    missed : bool
        The frame or slice was done after its deadline (a dropped frame, a torn slice).
    slice : int
        0 for a whole frame; the slice number within its frame in frameslice mode.
    render_ns : int
        The time to draw it, ns (0 where not measured).
    presented : bool
        False for a slice the scheduler skipped (it could no longer be done in time; its
        lines kept the previous present): it counts as missed, not as presented.
    """

    t_present_ns: int
    lag_ns: int | None
    missed: bool = False
    slice: int = 0
    render_ns: int = 0
    presented: bool = True


def summarize_frames(records: Sequence[FrameTiming], mode: str) -> dict[str, Any]:
    """An interval's records as ``frames_presented`` (skipped slices left out),
    ``frames_missed`` (skipped slices included),
    ``present_lag_median_ms``, ``present_lag_p95_ms`` (None without any lag) and
    ``present_mode`` (``mode``, e.g. ``"vsync"`` or ``"frameslices:16"``)."""
    if not isinstance(mode, str) or not mode:
        raise RendererInputError(f"the present mode must be a non-empty string, got {mode!r}")
    lags = np.array([r.lag_ns for r in records if r.lag_ns is not None], dtype=np.float64)
    return {
        "frames_presented": sum(1 for r in records if r.presented),
        "frames_missed": sum(1 for r in records if r.missed),
        "present_lag_median_ms": float(np.median(lags)) / 1e6 if lags.size else None,
        "present_lag_p95_ms": float(np.percentile(lags, 95)) / 1e6 if lags.size else None,
        "present_mode": mode,
    }
