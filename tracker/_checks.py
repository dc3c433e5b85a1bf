"""Argument checks shared by the tracker package: integers, integer arrays, real numbers.

Every check raises :class:`~tracker._errors.TrackerInputError` (a ``ValueError``) whose message
names the argument, and the element, that is at fault; each returns the value converted to
the type the caller works with. The framings (:mod:`tracker.hci`, :mod:`tracker.stream`) use
the integer checks for wire fields, the arm model (:mod:`tracker.arm`) the real-number ones.
"""

from __future__ import annotations

import math
import operator
from collections.abc import Iterable
from typing import Any

import numpy as np

from tracker._errors import TrackerInputError

__all__ = [
    "as_float_array",
    "check_int",
    "check_int_array",
    "check_interval",
    "check_length",
    "float_rows",
    "float_scalar",
    "float_tuple",
    "int_tuple",
    "is_int",
    "is_real",
]


def is_int(v: object) -> bool:
    """Whether ``v`` is a Python or numpy integer (booleans are not)."""
    return isinstance(v, int | np.integer) and not isinstance(v, bool | np.bool_)


def is_real(v: object) -> bool:
    """Whether ``v`` is a Python or numpy integer or float (booleans are not)."""
    return isinstance(v, int | float | np.integer | np.floating) and not isinstance(
        v, bool | np.bool_
    )


# ------------------------------------------------------------------------------ integers
def check_int(value: object, name: str, lo: int, hi: int) -> int:
    """``value`` as an int in ``[lo, hi]`` (anything with ``__index__``)."""
    try:
        v = operator.index(value)  # type: ignore[arg-type]  # anything else raises TypeError, handled
    except TypeError:
        raise TrackerInputError(f"{name} must be an integer, got {value!r}") from None
    if not lo <= v <= hi:
        raise TrackerInputError(f"{name} = {v} is out of range [{lo}, {hi}]")
    return v


def check_int_array(
    value: object,
    name: str,
    lo: int,
    hi: int,
    *,
    shape: tuple[int, ...] | None = None,
    ndim: int | None = None,
) -> np.ndarray:
    """``value`` as an int64 array of the given ``shape`` (or ``ndim``), every element in
    ``[lo, hi]``; the message names the index of the first element out of range."""
    arr = np.asarray(value)
    if shape is not None and arr.shape != shape:
        raise TrackerInputError(f"{name} has shape {arr.shape}, expected {shape}")
    if ndim is not None and arr.ndim != ndim:
        raise TrackerInputError(f"{name} must be {ndim}-dimensional, got shape {arr.shape}")
    if arr.size == 0:
        return arr.astype(np.int64)
    if arr.dtype.kind not in "iu":
        raise TrackerInputError(f"{name} must hold integers, got dtype {arr.dtype}")
    bad = (arr < lo) | (arr > hi)
    if bad.any():
        where = tuple(int(i) for i in np.argwhere(bad)[0])
        idx = where[0] if len(where) == 1 else where
        raise TrackerInputError(f"{name}[{idx}] = {arr[where]} is out of range [{lo}, {hi}]")
    return arr.astype(np.int64)


def check_length(values: Iterable[Any], name: str, n: int) -> list[Any]:
    """``values`` as a list of exactly ``n`` items."""
    vals = list(values)
    if len(vals) != n:
        raise TrackerInputError(f"{name} has {len(vals)} values, expected {n}")
    return vals


def int_tuple(where: str, value: Any) -> tuple[int, ...]:
    """``value`` as a tuple of ints (each a Python or numpy integer)."""
    try:
        items = tuple(value)
    except TypeError:
        raise TrackerInputError(f"{where} must be a sequence of integers, got {value!r}") from None
    for k, v in enumerate(items):
        if not is_int(v):
            raise TrackerInputError(f"{where}[{k}] must be an integer, got {v!r}")
    return tuple(int(v) for v in items)


# ------------------------------------------------------------------------------ reals
def check_interval(
    value: float, name: str, lo: float, hi: float, unit: str = "", *, open_lo: bool = False
) -> None:
    """Raise unless ``lo <= value <= hi`` (``lo < value`` with ``open_lo``); the message
    shows the interval, e.g. ``freq_hz must be in (0, 20] Hz, got -1``."""
    above = lo < value if open_lo else lo <= value
    if not (above and value <= hi):
        left = "(" if open_lo else "["
        units = f" {unit}" if unit else ""
        raise TrackerInputError(f"{name} must be in {left}{lo:g}, {hi:g}]{units}, got {value}")


def float_scalar(where: str, value: Any) -> float:
    """``value`` as a finite float."""
    if not is_real(value) or not math.isfinite(float(value)):
        raise TrackerInputError(f"{where} must be a finite number, got {value!r}")
    return float(value)


def float_tuple(where: str, value: Any, length: int | None) -> tuple[float, ...]:
    """``value`` as a tuple of finite floats (of ``length`` items unless None)."""
    try:
        items = tuple(value)
    except TypeError:
        raise TrackerInputError(f"{where} must be a sequence of numbers, got {value!r}") from None
    if length is not None and len(items) != length:
        raise TrackerInputError(f"{where} must have {length} items, got {len(items)}")
    out = []
    for k, v in enumerate(items):
        if not is_real(v):
            raise TrackerInputError(f"{where}[{k}] must be a number, got {v!r}")
        f = float(v)
        if not math.isfinite(f):
            raise TrackerInputError(f"{where}[{k}] must be finite, got {v!r}")
        out.append(f)
    return tuple(out)


def as_float_array(name: str, value: Any) -> np.ndarray:
    """``value`` as a float64 array of finite numbers."""
    try:
        arr = np.asarray(value, dtype=np.float64)
    except (TypeError, ValueError):
        raise TrackerInputError(f"{name} must be an array of numbers") from None
    if not np.all(np.isfinite(arr)):
        raise TrackerInputError(f"{name} must be finite")
    return arr


def float_rows(name: str, value: Any, width: int) -> tuple[np.ndarray, bool]:
    """``value`` as an (N, width) float64 array, and whether it was a single (width,) row."""
    arr = as_float_array(name, value)
    if arr.shape == (width,):
        return arr[None, :], True
    if arr.ndim == 2 and arr.shape[1] == width:
        return arr, False
    raise TrackerInputError(
        f"{name} must have shape ({width},) or (N, {width}), got {arr.shape}"
    )
