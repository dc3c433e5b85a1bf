"""Mapping a device's timestamps onto the host clock."""

from __future__ import annotations

from collections import deque

import numpy as np

__all__ = ["ClockMapper"]


class ClockMapper:
    """Maps device timestamps onto the host clock.

    The offset ``host - device`` of the frame that arrived fastest is the best estimate of the
    clocks' true offset plus the minimum transport delay. The mapper keeps the minimum of
    ``recv_t_ns - device_t_ns`` over a sliding window (so slow drift between the clocks is
    followed) and maps ``t_ns = device_t_ns + offset``, forced to increase strictly.

    Parameters
    ----------
    window_ns : int
        Length of the sliding window (default 10 s), kept as 1-s blocks.
    """

    def __init__(self, window_ns: int = 10_000_000_000, block_ns: int = 1_000_000_000):
        self.window_ns = int(window_ns)
        self.block_ns = int(block_ns)
        self._blocks: deque[tuple[int, int]] = deque()  # (block index, min offset)
        self._last_t: int | None = None

    def reset(self) -> None:
        self._blocks.clear()

    def __call__(self, device_t_ns: np.ndarray, recv_t_ns: np.ndarray) -> np.ndarray:
        device_t_ns = np.asarray(device_t_ns, dtype=np.int64)
        recv_t_ns = np.asarray(recv_t_ns, dtype=np.int64)
        if device_t_ns.size == 0:
            return device_t_ns.copy()
        off = recv_t_ns - device_t_ns
        blk = recv_t_ns // self.block_ns
        for b in np.unique(blk):
            m = int(off[blk == b].min())
            if self._blocks and self._blocks[-1][0] == b:
                self._blocks[-1] = (int(b), min(self._blocks[-1][1], m))
            else:
                self._blocks.append((int(b), m))
        newest = self._blocks[-1][0]
        nblk = max(1, self.window_ns // self.block_ns)
        while self._blocks and self._blocks[0][0] <= newest - nblk:
            self._blocks.popleft()
        offset = min(m for _, m in self._blocks)
        t = device_t_ns + offset
        # Never later than arrival, and strictly increasing.
        t = _strictly_increasing(np.minimum(t, recv_t_ns), self._last_t)
        self._last_t = int(t[-1])
        return t


def _strictly_increasing(t: np.ndarray, prev: int | None) -> np.ndarray:
    """Smallest strictly increasing sequence ``>= t`` that starts above ``prev``."""
    n = t.size
    idx = np.arange(n, dtype=np.int64)
    floor = t - idx
    if prev is not None:
        floor = np.maximum(floor, prev + 1)
    return np.maximum.accumulate(floor) + idx

