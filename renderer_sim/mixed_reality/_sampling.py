"""GL ``LINEAR`` texture filtering in numpy, shared by the reference's texture lookups."""

from __future__ import annotations

from collections.abc import Callable

import numpy as np


def bilinear(fetch: Callable[[np.ndarray, np.ndarray], np.ndarray], x: np.ndarray,
             y: np.ndarray, width: int, height: int, *,
             repeat: bool | tuple[bool, bool] = False) -> np.ndarray:
    """Blend the four texels around texel coordinates ``(x, y)`` (texel centres at integers),
    as GL's ``LINEAR`` filter does. ``fetch(rows, cols)`` returns the (..., C) texel values;
    indices wrap (``REPEAT``) or clamp to the edge texels (``CLAMP_TO_EDGE``), for both axes
    or per axis with ``repeat=(in_x, in_y)``.
    """
    rx, ry = (repeat, repeat) if isinstance(repeat, bool) else repeat
    x0 = np.floor(x)
    y0 = np.floor(y)
    fx = (x - x0)[..., None]
    fy = (y - y0)[..., None]
    x0 = x0.astype(np.int64)
    y0 = y0.astype(np.int64)
    x0, x1 = _wrap(x0, width, rx)
    y0, y1 = _wrap(y0, height, ry)
    with np.errstate(under="ignore"):
        top = fetch(y0, x0) * (1.0 - fx) + fetch(y0, x1) * fx
        bottom = fetch(y1, x0) * (1.0 - fx) + fetch(y1, x1) * fx
        return top * (1.0 - fy) + bottom * fy


def _wrap(i0: np.ndarray, n: int, repeat: bool) -> tuple[np.ndarray, np.ndarray]:
    i1 = i0 + 1
    if repeat:
        return np.mod(i0, n), np.mod(i1, n)
    return np.clip(i0, 0, n - 1), np.clip(i1, 0, n - 1)
