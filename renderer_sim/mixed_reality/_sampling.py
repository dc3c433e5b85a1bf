"""GL ``LINEAR`` texture filtering in numpy, shared by the reference's texture lookups."""

from __future__ import annotations

from collections.abc import Callable

import numpy as np


def bilinear(fetch: Callable[[np.ndarray, np.ndarray], np.ndarray], x: np.ndarray,
             y: np.ndarray, width: int, height: int, *, repeat: bool = False) -> np.ndarray:
    """Blend the four texels around texel coordinates ``(x, y)`` (texel centres at integers),
    as GL's ``LINEAR`` filter does. ``fetch(rows, cols)`` returns the (..., C) float64 texel
    values; indices wrap (``REPEAT``) or clamp to the edge texels (``CLAMP_TO_EDGE``).
    """
    x0 = np.floor(x)
    y0 = np.floor(y)
    fx = (x - x0)[..., None]
    fy = (y - y0)[..., None]
    x0 = x0.astype(np.int64)
    y0 = y0.astype(np.int64)
    x1, y1 = x0 + 1, y0 + 1
    if repeat:
        x0, x1, y0, y1 = (np.mod(x0, width), np.mod(x1, width), np.mod(y0, height),
                          np.mod(y1, height))
    else:
        x0, x1 = np.clip(x0, 0, width - 1), np.clip(x1, 0, width - 1)
        y0, y1 = np.clip(y0, 0, height - 1), np.clip(y1, 0, height - 1)
    with np.errstate(under="ignore"):
        top = fetch(y0, x0) * (1.0 - fx) + fetch(y0, x1) * fx
        bottom = fetch(y1, x0) * (1.0 - fx) + fetch(y1, x1) * fx
        return top * (1.0 - fy) + bottom * fy
