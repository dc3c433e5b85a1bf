"""The output buffer, line reuse and stereo rules that every JIT renderer's draw step shares
(:class:`~renderer_sim.simulator.JITRenderer` and its 2-axis, VQ and sequence renderers):
only the kernel call between :func:`begin` and :func:`end` differs.

A line is drawn again only where its *key* (the registers it latches, its content, its
channel) differs from what the same buffer holds; the renderer remembers the keys drawn last
as ``renderer._prev = (buffer, *keys, channel)``. A stereo line shows one eye only: where
its channel changed since the buffer was drawn (field stereo flips every frame), the channel
it showed before is cleared; a caller's own buffer holds what is unknown, so its lines are
cleared whole. Lines not drawn (``only``) keep their old keys, or none yet.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np

from renderer_sim._errors import RendererInputError

__all__ = ["LineDraw", "begin", "end", "never_equal"]


def never_equal(a: np.ndarray) -> np.ndarray:
    """Keys that match no line's (a line not drawn yet must be drawn when its turn comes)."""
    if np.issubdtype(a.dtype, np.floating):
        return np.full(a.shape, np.nan)
    return np.full(a.shape, np.iinfo(a.dtype).min, dtype=a.dtype)


@dataclass
class LineDraw:
    """One draw step: the buffer (``out``, and as (H, W, C) ``buf3``), each line's channel,
    the lines to draw (``todo``; their indices ``idx``), the keys and what the buffer held."""

    out: np.ndarray
    buf3: np.ndarray
    chan: np.ndarray
    todo: np.ndarray
    idx: np.ndarray
    own: bool
    key: tuple[np.ndarray, ...]
    prev: tuple[np.ndarray, ...] | None

    @property
    def reused(self) -> np.ndarray:
        return ~self.todo


def begin(r: Any, eye: np.ndarray, regs: tuple[np.ndarray, ...], out: np.ndarray | None,
          only: np.ndarray | None, *, reuse: bool = True) -> LineDraw:
    """Start a draw of renderer ``r``'s lines (module notes): ``regs`` are the per-line keys
    beside the channel; ``reuse`` False draws every line (per-pixel registers)."""
    from renderer_sim.simulator import EYE_RIGHT  # the module that imports this one

    cfg = r.config
    own = out is None
    if out is None:
        if r._buf is None:
            r._buf = np.zeros(r.shape, dtype=np.uint8)
        out = r._buf
    elif out.shape != r.shape or out.dtype != np.uint8:
        raise RendererInputError(f"out must be uint8 of shape {r.shape}, got {out.dtype} "
                                 f"{out.shape}")
    buf3 = out.reshape(out.shape[0], out.shape[1], -1)
    chan = np.where(eye == EYE_RIGHT, 1, 0).astype(np.int64) if cfg.stereo else \
        np.zeros(eye.size, dtype=np.int64)
    key = (*regs, chan)
    prev = r._prev if (r._prev is not None and r._prev[0] is out
                       and len(r._prev) == len(key) + 1) else None
    todo = np.ones(r.lines.size, dtype=bool)
    if cfg.reuse_lines and own and reuse and prev is not None:
        todo = ~np.logical_and.reduce([k == p for k, p in zip(key, prev[1:], strict=True)])
    if only is not None:
        todo &= only
    if cfg.stereo is not None:
        if prev is not None:
            pc = prev[-1]
            flip = np.flatnonzero(todo & (pc != chan) & (pc >= 0))
            if flip.size:
                buf3[r.lines[flip], :, pc[flip]] = 0
        elif not own:
            buf3[r.lines[todo], :, :] = 0  # a caller's buffer: its content is unknown
    return LineDraw(out, buf3, chan, todo, np.flatnonzero(todo), own, key, prev)


def end(r: Any, dr: LineDraw, only: np.ndarray | None) -> None:
    """Remember what renderer ``r``'s own buffer now holds (module notes)."""
    if not dr.own:
        return
    if only is None:
        r._prev = (dr.out, *(k.copy() for k in dr.key))
    else:  # undrawn lines hold what they held: their old keys, or none yet
        olds = dr.prev[1:] if dr.prev is not None else tuple(never_equal(k) for k in dr.key)
        r._prev = (dr.out, *(np.where(dr.todo, k, o) for k, o in zip(dr.key, olds,
                                                                      strict=True)))
