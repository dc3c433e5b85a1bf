"""The chunked-parser base shared by the two serial framings (HCI and the stream frame).

A parser is fed the byte stream in chunks of any size. Bytes whose fate depends on data not yet
received are *carried* to the next chunk; every frame keeps its absolute *offset* in the whole
input; :meth:`ChunkedParser.flush` decides the carried bytes as if the stream ended. Bytes
that belong to no returned frame are counted as discarded, and each run of such bytes as one
resync, in :class:`~tracker.framing.ParseStats`. A framing supplies ``_process``: given the
carried bytes plus the new chunk, find its frames and call :meth:`ChunkedParser._settle`.
"""

from __future__ import annotations

import numpy as np

from tracker.framing import Frames, ParseStats

__all__ = ["ChunkedParser", "count_runs"]


def count_runs(
    starts: np.ndarray, ends: np.ndarray, resolved: int, prev: bool
) -> tuple[int, bool]:
    """Runs of bytes outside the sorted, disjoint intervals ``[starts, ends)`` in ``[0, resolved)``.

    ``prev`` says whether the byte just before position 0 was outside any interval (a run that
    continues from the previous chunk is not counted again). Returns the number of new runs and
    whether the last resolved byte is outside any interval.
    """
    if resolved == 0:
        return 0, prev
    if starts.size == 0:
        return (0 if prev else 1), True
    runs = int(np.count_nonzero(starts[1:] > ends[:-1]))
    if starts[0] > 0 and not prev:
        runs += 1
    last_out = bool(ends[-1] < resolved)
    return runs + last_out, last_out


class ChunkedParser:
    """Carry, offsets, ``feed``/``flush`` and byte accounting of a streaming parser.

    Parameters
    ----------
    extra : dict of str to int
        The framing's own counters, kept in ``stats.extra``.

    Attributes
    ----------
    stats : ParseStats
        Running counts (``bytes_in``, ``bytes_discarded`` and ``resyncs`` are kept here; the
        framing counts its frames).
    n_joints : int
        Columns of ``Frames.counts`` (set by the framing).
    """

    n_joints: int

    def __init__(self, extra: dict[str, int]) -> None:
        self.stats = ParseStats(extra=extra)
        self._carry = np.zeros(0, dtype=np.uint8)
        self._base = 0  # absolute offset of self._carry[0]
        self._prev_discarded = False

    @property
    def buffered(self) -> int:
        """Bytes received but not yet decided (held for the next chunk)."""
        return int(self._carry.size)

    def feed(self, data: bytes | bytearray | memoryview) -> Frames:
        """Parse the next chunk of the byte stream.

        Parameters
        ----------
        data : bytes-like
            The next bytes, in arrival order; any length, any content.

        Returns
        -------
        Frames
            The frames completed by this chunk (see the framing's class for the columns).
        """
        chunk = np.frombuffer(data, dtype=np.uint8)
        self.stats.bytes_in += chunk.size
        buf = np.concatenate((self._carry, chunk)) if self._carry.size else chunk
        return self._process(buf, final=False)

    def flush(self) -> Frames:
        """Decide the held-back bytes as if the stream ended here; the parser stays usable.

        Returns
        -------
        Frames
            Any frames found in the held-back bytes.
        """
        return self._process(self._carry, final=True)

    def _process(self, b: np.ndarray, final: bool) -> Frames:
        """Frames in ``b`` (the carried bytes, then the chunk); ``final`` at end of stream."""
        raise NotImplementedError

    def _settle(self, b: np.ndarray, starts: np.ndarray, ends: np.ndarray, resolved: int) -> int:
        """Account for ``b[:resolved]`` and carry ``b[resolved:]`` to the next chunk.

        ``[starts, ends)`` are the sorted, disjoint frames returned from ``b``. Returns the
        absolute offset of ``b[0]``.
        """
        st = self.stats
        st.bytes_discarded += resolved - int((ends - starts).sum())
        runs, self._prev_discarded = count_runs(starts, ends, resolved, self._prev_discarded)
        st.resyncs += runs
        base = self._base
        self._carry = b[resolved:].copy()
        self._base = base + resolved
        return base
