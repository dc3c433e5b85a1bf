"""Frames: the one array format in which rendered images leave the renderer.

A frame is a ``uint8`` numpy array, grey ``(H, W)`` or RGB ``(H, W, 3)`` (red/green anaglyph
stereo uses R and G), rows top to bottom. :func:`check_frame` is the one check every sink,
writer and encoder applies; :func:`fit_rect` is where a frame goes in a larger target (a
window's framebuffer), aspect ratio kept.
"""

from __future__ import annotations

from typing import Any

import numpy as np

from renderer_sim._errors import RendererInputError

__all__ = ["check_frame", "fit_rect"]


def check_frame(frame: Any) -> np.ndarray:
    """Validate a frame and return it as a C-contiguous array.

    Parameters
    ----------
    frame : (H, W) or (H, W, 3) uint8 ndarray
        Grey or RGB pixel values, rows top to bottom, H and W at least 1.

    Returns
    -------
    ndarray
        ``frame`` itself when already C-contiguous, else a C-contiguous copy.

    Raises
    ------
    RendererInputError
        If ``frame`` is not a numpy array, not ``uint8``, not ``(H, W)`` or ``(H, W, 3)``,
        or empty. The message says which, e.g. ``frame must be uint8, got float64``.
    """
    if not isinstance(frame, np.ndarray):
        raise RendererInputError(f"frame must be a numpy array, got {type(frame).__name__}")
    if frame.dtype != np.uint8:
        raise RendererInputError(f"frame must be uint8, got {frame.dtype}")
    if not (frame.ndim == 2 or (frame.ndim == 3 and frame.shape[2] == 3)):
        raise RendererInputError(f"frame must be (H, W) or (H, W, 3), got {frame.shape}")
    if frame.shape[0] == 0 or frame.shape[1] == 0:
        raise RendererInputError(f"frame must not be empty, got {frame.shape}")
    return np.ascontiguousarray(frame)


def fit_rect(src_w: int, src_h: int, dst_w: int, dst_h: int) -> tuple[int, int, int, int]:
    """The largest rectangle of the source's aspect ratio that fits, centred, in the target.

    Parameters
    ----------
    src_w, src_h : int
        Source (frame) size, pixels, at least 1.
    dst_w, dst_h : int
        Target (framebuffer) size, pixels, at least 1.

    Returns
    -------
    (x, y, w, h) : tuple of int
        Left and top offset and size of the rectangle, pixels, with the origin at the target's
        top-left corner. The side that limits the fit spans the target exactly; the other is
        the source's aspect ratio rounded to the nearest pixel (at least 1), centred, with
        black bars either side (the extra pixel of an odd margin goes to the right or bottom).
        An integer scale factor (e.g. a 32x16 frame in a 64x64 window) gives an exact one.
    """
    for name, v in (("src_w", src_w), ("src_h", src_h), ("dst_w", dst_w), ("dst_h", dst_h)):
        if int(v) != v or v < 1:
            raise RendererInputError(f"{name} must be a positive integer, got {v!r}")
    src_w, src_h, dst_w, dst_h = int(src_w), int(src_h), int(dst_w), int(dst_h)
    if dst_w * src_h <= dst_h * src_w:  # width limits: full width, bars top and bottom
        w = dst_w
        h = max(1, min(dst_h, (src_h * dst_w + src_w // 2) // src_w))
    else:  # height limits: full height, bars left and right
        h = dst_h
        w = max(1, min(dst_w, (src_w * dst_h + src_h // 2) // src_h))
    return (dst_w - w) // 2, (dst_h - h) // 2, w, h

