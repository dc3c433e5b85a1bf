"""Unwrapping of wrapping counters: encoder counts, sequence numbers and device timestamps.

Wire formats carry counters modulo a field width (14 bits in HCI, 16 or 32 bits in the stream
frame). The host keeps int64 values that never wrap. Two rules are used:

* **Nearest step** (:class:`CounterUnwrapper`): between consecutive samples a counter moves by
  less than half its field, so the step is the wrapped difference taken in
  ``[-2**(bits-1), 2**(bits-1))``. This suits encoder counts, which move both ways.
* **Forward step with a host clock** (:class:`TimestampUnwrapper`): a device clock only moves
  forward, but a gap in the data (a dropout, a paused host) can be longer than one wrap. The
  host's own monotonic clock says how much time really passed, which fixes the number of whole
  wraps the wrapped difference cannot see.

Everything is integer arithmetic on int64: no float ever touches a count or a timestamp.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

from tracker._errors import TrackerInputError

__all__ = ["CounterUnwrapper", "SequenceUnwrapper", "TimestampUnwrapper", "unwrap_nearest"]


def unwrap_nearest(raw: np.ndarray, bits: int, start: int | np.ndarray | None = None) -> np.ndarray:
    """Unwrap a wrapped counter along axis 0 by the nearest-step rule.

    Parameters
    ----------
    raw : (N, ...) array_like of int
        Raw counter values, each in ``[0, 2**bits)``.
    bits : int
        Field width.
    start : int or (...) array_like, optional
        The unwrapped value of the sample *before* ``raw[0]``. When given, ``raw[0]`` is
        unwrapped relative to it; otherwise ``raw[0]`` is taken as it is.

    Returns
    -------
    (N, ...) ndarray of int64

    Notes
    -----
    With ``M = 2**bits`` and ``h = M / 2``, each step is
    ``d_k = ((raw_k - raw_{k-1} + h) mod M) - h``, so ``-h <= d_k < h``, and the result is the
    running sum of the steps. A true step of ``h`` or more cannot be told from one of ``d - M``.
    """
    raw = np.asarray(raw, dtype=np.int64)
    m = np.int64(1) << np.int64(bits)
    h = m >> np.int64(1)
    if raw.shape[0] == 0:
        return raw.copy()
    if start is None:
        first = raw[:1]
    else:
        s = np.asarray(start, dtype=np.int64)
        first = s + ((raw[:1] - s + h) % m - h)
    steps = (np.diff(raw, axis=0) + h) % m - h
    return np.concatenate([first, first + np.cumsum(steps, axis=0)], axis=0)


class CounterUnwrapper:
    """Stateful nearest-step unwrapper for encoder counts, fed batch by batch.

    Parameters
    ----------
    bits : int
        Field width of the raw counts (14 for HCI angles, 16 for stream-frame counters).
    reference : sequence of int, optional
        Where to place the very first sample: it is unwrapped to the value nearest to
        ``reference`` (e.g. the arm's home counts), so that unwrapped counts use the same
        origin as the arm model. Without it the first raw value is used as it is.
    """

    def __init__(self, bits: int, reference: Sequence[int] | np.ndarray | None = None):
        if not 2 <= bits <= 62:
            raise TrackerInputError(f"bits must be in [2, 62], got {bits}")
        self.bits = int(bits)
        self._last: np.ndarray | None = (
            None if reference is None else np.asarray(reference, dtype=np.int64)
        )

    def __call__(self, raw: np.ndarray) -> np.ndarray:
        """Unwrap ``raw`` of shape (N, J), continuing from the previous batch."""
        raw = np.asarray(raw, dtype=np.int64)
        if raw.shape[0] == 0:
            return raw.copy()
        out = unwrap_nearest(raw, self.bits, start=self._last)
        self._last = out[-1].copy()
        return out

    @property
    def last(self) -> np.ndarray | None:
        """The most recent unwrapped sample, or the reference before any data."""
        return None if self._last is None else self._last.copy()


class SequenceUnwrapper:
    """Unwraps a frame sequence number that steps forward by one per frame sent.

    Parameters
    ----------
    bits : int
        Field width (16 for the stream frame).

    Notes
    -----
    The step between received frames is ``(raw_k - raw_{k-1}) mod 2**bits``, taken in
    ``[1, 2**bits]`` (a repeated value counts as a full wrap, not as zero, because a frame is
    never sent twice). ``lost`` accumulates ``step - 1``: the frames known to be missing.
    """

    def __init__(self, bits: int = 16):
        self.bits = int(bits)
        self._last: int | None = None
        self.lost = 0

    def __call__(self, raw: np.ndarray) -> np.ndarray:
        raw = np.asarray(raw, dtype=np.int64)
        if raw.size == 0:
            return raw.copy()
        m = np.int64(1) << np.int64(self.bits)
        if self._last is None:
            start, prev = raw[0], raw[:1]
            steps = (np.diff(raw) - 1) % m + 1
            out = np.concatenate([[start], start + np.cumsum(steps)])
        else:
            prev = np.array([self._last % m], dtype=np.int64)
            steps = (np.diff(np.concatenate([prev, raw])) - 1) % m + 1
            out = self._last + np.cumsum(steps)
        self.lost += int(np.sum(steps - 1))
        self._last = int(out[-1])
        return out


class TimestampUnwrapper:
    """Unwraps a device timestamp that wraps, using the host clock to count whole wraps.

    Parameters
    ----------
    bits : int
        Field width of the raw timestamp (14 for HCI, 32 for the stream frame).
    tick_hz : int
        Ticks per second of the device clock (900 for HCI's ~1.111 ms tick, 1_000_000 for
        the stream frame's microseconds).

    Notes
    -----
    For consecutive samples with wrapped tick difference ``d = (raw_k - raw_{k-1}) mod M`` and
    host arrival times ``h_k``, the host-elapsed time in device ticks is
    ``e = floor((h_k - h_{k-1}) · tick_hz / 10**9)`` and the number of extra whole wraps is
    ``w = max(0, floor((e - d + M/2) / M))`` (the nearest whole number); the unwrapped tick
    count advances by ``d + w·M``. Without host times ``w = 0``. This tolerates host jitter
    of up to half a wrap (9 s for HCI). Device time in
    nanoseconds is ``ticks · 10**9 // tick_hz``: exact for every tick, never accumulated.
    """

    def __init__(self, bits: int, tick_hz: int):
        if tick_hz <= 0:
            raise TrackerInputError(f"tick_hz must be positive, got {tick_hz}")
        self.bits = int(bits)
        self.tick_hz = int(tick_hz)
        self._ticks: int | None = None
        self._raw: int | None = None
        self._host: int | None = None

    def ticks_to_ns(self, ticks: np.ndarray) -> np.ndarray:
        """Unwrapped ticks to nanoseconds (floor, exact integer arithmetic)."""
        ticks = np.asarray(ticks, dtype=np.int64)
        g = np.gcd(1_000_000_000, self.tick_hz)
        num, den = 1_000_000_000 // g, self.tick_hz // g
        # ticks * num // den without overflow for any realistic session (num <= 1e9).
        q, r = np.divmod(ticks, den)
        return q * num + (r * num) // den

    def __call__(
        self, raw: np.ndarray, host_t_ns: np.ndarray | None = None
    ) -> tuple[np.ndarray, np.ndarray]:
        """Unwrap a batch.

        Parameters
        ----------
        raw : (N,) array_like of int
            Raw timestamps.
        host_t_ns : (N,) array_like of int64, optional
            Host arrival times of the same samples.

        Returns
        -------
        ticks : (N,) ndarray of int64
            Unwrapped device ticks, continuing from earlier batches.
        t_ns : (N,) ndarray of int64
            The same in nanoseconds.
        """
        raw = np.asarray(raw, dtype=np.int64)
        n = raw.shape[0]
        if n == 0:
            z = np.zeros(0, dtype=np.int64)
            return z, z.copy()
        m = np.int64(1) << np.int64(self.bits)
        host = None if host_t_ns is None else np.asarray(host_t_ns, dtype=np.int64)
        if host is not None and host.shape != raw.shape:
            raise TrackerInputError(f"host_t_ns has shape {host.shape}, expected {raw.shape}")

        if self._raw is None:
            prev_raw = raw[:1]
            prev_host = None if host is None else host[:1]
            start = raw[0]
        else:
            prev_raw = np.array([self._raw], dtype=np.int64)
            prev_host = None if (host is None or self._host is None) else np.array([self._host])
            start = self._ticks
        seq_raw = np.concatenate([prev_raw, raw])
        d = np.diff(seq_raw) % m
        if self._raw is None:
            d[0] = 0
        if host is not None and prev_host is not None:
            seq_host = np.concatenate([prev_host, host])
            dh = np.diff(seq_host)
            # Host-elapsed time in device ticks, split to stay inside int64 for any gap:
            # dh * tick_hz / 1e9 = (dh // 1e9) * tick_hz + (dh % 1e9) * tick_hz // 1e9.
            sec, rem = np.divmod(dh, 1_000_000_000)
            dh_ticks = sec * self.tick_hz + (rem * self.tick_hz) // 1_000_000_000
            # Whole wraps beyond the wrapped difference, rounded to nearest, never negative.
            w = np.maximum(0, (dh_ticks - d + m // 2) // m)
            d = d + w * m
        ticks = start + np.cumsum(d)
        self._ticks = int(ticks[-1])
        self._raw = int(raw[-1])
        if host is not None:
            self._host = int(host[-1])
        return ticks, self.ticks_to_ns(ticks)
