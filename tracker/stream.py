"""A high-rate encoder-stream frame for FPGA/MCU counter boards, and its vectorised parser.

Why a second framing
--------------------
The MicroScribe HCI protocol (:mod:`tracker.hci`) cannot reach the 5 kHz a latency experiment
needs: a six-angle HCI packet is 14 bytes (16 with a timestamp), 140–160 bit-times with 8N1,
i.e. ~1.2–1.4 ms at its top rate of 115200 baud. This module defines our own frame for counter
boards that sit on a fast UART (or a USB CDC link), with a sync word, a sequence number, a
microsecond device clock and a CRC.

Frame layout
------------
All multi-byte fields are **little-endian**.

======  ======  ==========  ===============================================================
offset  size    field       meaning
======  ======  ==========  ===============================================================
0       1       sync0       0xA5
1       1       sync1       0x5A
2       1       ver_n       ``(version << 4) | n_counts``; version = 1, n_counts in 1..15
3       2       seq         uint16 sequence number, +1 per frame, wraps modulo 2**16
5       4       t_us        uint32 device timestamp in microseconds, wraps every 2**32 µs
                            (~71.6 min)
9       2·n     counts      n_counts × uint16 encoder counters (wrapping counters)
9+2n    2       crc         CRC-16/CCITT-FALSE over bytes 2 .. 8+2n (``ver_n`` to the last
                            count byte): poly 0x1021, init 0xFFFF, no reflection, no xorout
======  ======  ==========  ===============================================================

The frame is ``11 + 2·n_counts`` bytes long (:func:`frame_length`). Values are raw: the sender
wraps its counters to the field widths, the host unwraps them (``tracker.unwrap``);
:func:`encode_frame` rejects out-of-range values instead of wrapping them silently.

Rate arithmetic
---------------
With 8N1 each byte costs 10 bit-times. A six-count frame is 23 bytes = 230 bit-times, so at
2 Mbaud it runs at 2,000,000 / 230 ≈ 8695 frames/s (≈ 17391 frames/s at 4 Mbaud). The 5 kHz
requirement needs at most 400 bit-times per frame at 2 Mbaud, i.e. at most 40 bytes, so every
``n_counts`` up to 14 meets it at 2 Mbaud and above (n = 15 is 41 bytes: 4878 frames/s at
2 Mbaud, 9756 at 4 Mbaud). At 1 Mbaud a six-count frame gives only 4348 frames/s.

Parsing
-------
:class:`StreamParser` takes ``bytes`` chunks (it never touches a port) and is vectorised with
numpy per chunk: it finds every sync word in the carried tail plus the new chunk, checks
``ver_n``, verifies the CRC of all candidates at once (grouped by ``n``) and accepts CRC-valid
candidates greedily in order of position without overlap. A candidate that starts inside an
accepted frame is ignored (it is frame content that happens to look like a sync word). A
candidate whose frame runs past the end of the data, or a trailing 0xA5, is carried to the next
chunk; bytes consumed by an accepted frame are never scanned again. The result is identical
whether the bytes arrive in one chunk or split anywhere. Damage is counted in
:class:`~tracker.framing.ParseStats`, never raised; after any garbage the next intact frame is
found (the search restarts at every sync word, not after the damaged frame's claimed length).
"""

from __future__ import annotations

import binascii
from collections.abc import Sequence

import numpy as np
from numpy.lib.stride_tricks import sliding_window_view

from tracker._checks import check_int, check_int_array
from tracker._chunked import ChunkedParser
from tracker._errors import TrackerInputError
from tracker.framing import Frames

__all__ = [
    "HEADER_LEN",
    "MAX_COUNTS",
    "SYNC",
    "VERSION",
    "StreamParser",
    "crc16_ccitt",
    "crc16_ccitt_rows",
    "encode_frame",
    "encode_frames",
    "frame_length",
]

SYNC = b"\xa5\x5a"
"""The two sync bytes that open every frame."""
VERSION = 1
"""Frame format version carried in the high nibble of ``ver_n``."""
MAX_COUNTS = 15
"""Largest number of counters in one frame (the low nibble of ``ver_n``)."""
HEADER_LEN = 9
"""Bytes before the first counter: sync (2), ver_n (1), seq (2), t_us (4)."""

_SYNC0, _SYNC1 = SYNC
_SEQ_MOD = 1 << 16
_T_MAX = (1 << 32) - 1
_COUNT_MAX = (1 << 16) - 1


def _make_crc_tables() -> tuple[np.ndarray, np.ndarray]:
    """Byte-wise and 16-bit-wise tables of the MSB-first CRC with polynomial 0x1021."""
    t8 = np.zeros(256, dtype=np.uint16)
    for i in range(256):
        c = i << 8
        for _ in range(8):
            c = ((c << 1) ^ 0x1021) if c & 0x8000 else (c << 1)
        t8[i] = c & 0xFFFF
    # Processing a big-endian 16-bit word w from register c is processing two zero bytes from
    # register c ^ w (the CRC is linear), so t16[x] = x · 2**16 mod P.
    x = np.arange(1 << 16, dtype=np.uint32)
    c1 = ((x << 8) & 0xFFFF) ^ t8[x >> 8]
    c2 = ((c1 << 8) & 0xFFFF) ^ t8[c1 >> 8]
    return t8, c2.astype(np.uint16)


_CRC_T8, _CRC_T16 = _make_crc_tables()


def frame_length(n_counts: int) -> int:
    """Total length in bytes of a frame with ``n_counts`` counters.

    Parameters
    ----------
    n_counts : int
        Number of counters, 1..15.

    Returns
    -------
    int
        ``11 + 2 * n_counts``.

    Raises
    ------
    ValueError
        If ``n_counts`` is not an integer in 1..15.
    """
    n = check_int(n_counts, "n_counts", 1, MAX_COUNTS)
    return HEADER_LEN + 2 * n + 2


def crc16_ccitt(data: bytes | bytearray | memoryview, init: int = 0xFFFF) -> int:
    """CRC-16/CCITT-FALSE of a byte string (poly 0x1021, no reflection, no xorout).

    Parameters
    ----------
    data : bytes-like
        The bytes to check.
    init : int, default 0xFFFF
        Initial register value (pass a previous result to continue a running CRC).

    Returns
    -------
    int
        The 16-bit CRC; ``crc16_ccitt(b"123456789") == 0x29B1``.

    Notes
    -----
    This is :func:`binascii.crc_hqx` (the same MSB-first CRC with polynomial 0x1021) started
    from ``init``.
    """
    return binascii.crc_hqx(data, init & 0xFFFF)


def crc16_ccitt_rows(rows: np.ndarray) -> np.ndarray:
    """Vectorised CRC-16/CCITT-FALSE of every row of an ``(M, L)`` uint8 array.

    Table-driven, 16 bits per step: one table look-up per pair of columns for all rows at once.

    Parameters
    ----------
    rows : (M, L) array_like of uint8
        ``M`` messages of ``L`` bytes each.

    Returns
    -------
    (M,) ndarray of uint16
        The CRC of each row.

    Raises
    ------
    ValueError
        If ``rows`` is not two-dimensional.
    """
    rows = np.asarray(rows, dtype=np.uint8)
    if rows.ndim != 2:
        raise TrackerInputError(f"rows must be a 2-D (M, L) array, got shape {rows.shape}")
    m, length = rows.shape
    # Column-major copy so that each step reads a contiguous column.
    cols = np.asfortranarray(rows)
    crc = np.full(m, 0xFFFF, dtype=np.uint16)
    for j in range(0, length - 1, 2):
        word = (cols[:, j].astype(np.uint16) << 8) | cols[:, j + 1]
        crc = _CRC_T16[crc ^ word]
    if length % 2:
        crc = (crc << 8) ^ _CRC_T8[(crc >> 8) ^ cols[:, length - 1]]
    return crc


def encode_frame(seq: int, t_us: int, counts: Sequence[int]) -> bytes:
    """Encode one frame (per-frame encoder, e.g. for a device emulator).

    Parameters
    ----------
    seq : int
        Sequence number, 0..65535 (the caller wraps it).
    t_us : int
        Device timestamp in microseconds, 0..2**32-1 (the caller wraps it).
    counts : sequence of int
        1..15 encoder counters, each 0..65535 (the caller wraps them).

    Returns
    -------
    bytes
        The ``11 + 2 * len(counts)`` byte frame.

    Raises
    ------
    ValueError
        Naming the field (``seq``, ``t_us``, ``counts`` or ``counts[i]``) that is not an
        integer or is out of range.
    """
    s = check_int(seq, "seq", 0, _SEQ_MOD - 1)
    t = check_int(t_us, "t_us", 0, _T_MAX)
    try:
        cs = list(counts)
    except TypeError:
        raise TrackerInputError(f"counts must be a sequence of integers, got {counts!r}") from None
    n = len(cs)
    if not 1 <= n <= MAX_COUNTS:
        raise TrackerInputError(f"counts has {n} values, expected 1..{MAX_COUNTS}")
    cs = [check_int(c, f"counts[{i}]", 0, _COUNT_MAX) for i, c in enumerate(cs)]
    body = bytearray(((VERSION << 4) | n,))
    body += s.to_bytes(2, "little") + t.to_bytes(4, "little")
    for c in cs:
        body += c.to_bytes(2, "little")
    crc = crc16_ccitt(body)
    return SYNC + bytes(body) + crc.to_bytes(2, "little")


def encode_frames(seq: np.ndarray, t_us: np.ndarray, counts: np.ndarray) -> bytes:
    """Encode ``N`` frames at once (vectorised; for benchmark buffers and bulk emulation).

    Parameters
    ----------
    seq : (N,) array_like of int
        Sequence numbers, 0..65535.
    t_us : (N,) array_like of int
        Device timestamps in microseconds, 0..2**32-1.
    counts : (N, n) array_like of int
        Encoder counters, 1 <= n <= 15 columns, each 0..65535.

    Returns
    -------
    bytes
        The ``N`` frames back to back, ``N * (11 + 2 n)`` bytes; identical to joining
        :func:`encode_frame` of each row.

    Raises
    ------
    ValueError
        Naming the array that has the wrong shape, a non-integer dtype or an out-of-range
        value (with the index of the first offending element).
    """
    s = check_int_array(seq, "seq", 0, _SEQ_MOD - 1, ndim=1)
    t = check_int_array(t_us, "t_us", 0, _T_MAX, ndim=1)
    c = check_int_array(counts, "counts", 0, _COUNT_MAX, ndim=2)
    n_frames, n = c.shape
    if not 1 <= n <= MAX_COUNTS:
        raise TrackerInputError(f"counts has {n} columns, expected 1..{MAX_COUNTS}")
    if s.shape != (n_frames,):
        raise TrackerInputError(f"seq has shape {s.shape}, expected ({n_frames},) to match counts")
    if t.shape != (n_frames,):
        raise TrackerInputError(f"t_us has shape {t.shape}, expected ({n_frames},) to match counts")
    length = HEADER_LEN + 2 * n + 2
    rows = np.empty((n_frames, length), dtype=np.uint8)
    rows[:, 0] = _SYNC0
    rows[:, 1] = _SYNC1
    rows[:, 2] = (VERSION << 4) | n
    rows[:, 3:5] = s.astype("<u2")[:, None].view(np.uint8)
    rows[:, 5:9] = t.astype("<u4")[:, None].view(np.uint8)
    rows[:, 9 : 9 + 2 * n] = np.ascontiguousarray(c, dtype="<u2").view(np.uint8)
    crc = crc16_ccitt_rows(rows[:, 2 : length - 2])
    rows[:, length - 2 :] = crc.astype("<u2")[:, None].view(np.uint8)
    return rows.tobytes()


class StreamParser(ChunkedParser):
    """Streaming, vectorised resync parser of the encoder-stream frame.

    Parameters
    ----------
    n_counts : int, optional
        If given (1..15), only frames with exactly this many counters are accepted (others
        count as bad headers) and ``Frames.counts`` has ``n_counts`` columns. If None, any
        ``n`` is accepted and ``Frames.counts`` has 15 columns, the columns a frame does not
        carry filled with -1.

    Attributes
    ----------
    stats : ParseStats
        Running counts. ``frames_bad`` counts candidates (sync word found) whose version,
        counter count, length or CRC failed, except those that start inside an accepted frame;
        ``stats.extra`` splits it into ``"bad_header"`` (version or n), ``"bad_crc"`` and
        ``"truncated"`` (the data ended inside it, counted only by :meth:`flush`).
        ``frames_lost`` is the sum over consecutive accepted frames of
        ``(seq - prev_seq - 1) mod 65536``. ``bytes_discarded`` counts bytes in no accepted
        frame, ``resyncs`` the runs of such bytes.
    n_joints : int
        Number of columns of ``Frames.counts``.

    Notes
    -----
    :meth:`feed` returns the frames completed by each chunk: ``counts`` (N, n_joints) raw
    uint16 values as int64, ``device_ticks`` the raw uint32 microsecond timestamp, ``seq`` the
    raw uint16 sequence number, ``buttons`` 0, ``offset`` the absolute byte offset.

    Bytes whose fate depends on data not yet received (a frame that runs past the end of the
    chunk, a trailing 0xA5) are held back; :attr:`buffered` says how many. They are at most
    40 bytes. Call :meth:`flush` at the end of a stream to decide them: a frame that the end of
    data cut short counts as bad (``extra["truncated"]``); frames after it in the held-back
    bytes are still found.
    """

    def __init__(self, n_counts: int | None = None) -> None:
        if n_counts is not None:
            n_counts = check_int(n_counts, "n_counts", 1, MAX_COUNTS)
        super().__init__({"bad_header": 0, "bad_crc": 0, "truncated": 0})
        self.n_counts = n_counts
        self.n_joints = n_counts if n_counts is not None else MAX_COUNTS
        self._prev_seq: int | None = None
        ok = np.zeros(256, dtype=bool)
        for n in range(1, MAX_COUNTS + 1):
            if n_counts is None or n == n_counts:
                ok[(VERSION << 4) | n] = True
        self._hdr_ok = ok
        lengths = np.zeros(256, dtype=np.int64)
        lengths[ok] = HEADER_LEN + 2 + 2 * (np.flatnonzero(ok) & 0x0F)
        self._len_tab = lengths

    def _process(self, b: np.ndarray, final: bool) -> Frames:
        st = self.stats
        n = b.size
        if n == 0:
            self._carry = b[:0].copy()
            return Frames.empty(self.n_joints)

        # --- candidates: every sync word -------------------------------------------------
        if n >= 2:
            cand = np.flatnonzero((b[:-1] == _SYNC0) & (b[1:] == _SYNC1))
        else:
            cand = np.zeros(0, dtype=np.intp)
        hdr_known = cand + 2 < n
        vn = b[np.minimum(cand + 2, n - 1)]
        hdr_ok = hdr_known & self._hdr_ok[vn]
        length = self._len_tab[vn]
        complete = hdr_ok & (cand + length <= n)
        bad_hdr = hdr_known & ~hdr_ok
        incomplete = ~hdr_known | (hdr_ok & ~complete)

        # --- CRC of all complete candidates, grouped by n ----------------------------------
        crc_ok = np.zeros(cand.size, dtype=bool)
        groups: list[tuple[int, np.ndarray, np.ndarray]] = []  # (n, candidate idx, rows)
        if complete.any():
            comp_idx = np.flatnonzero(complete)
            comp_n = vn[comp_idx] & 0x0F
            present = np.flatnonzero(np.bincount(comp_n, minlength=MAX_COUNTS + 1))
            for k in present.tolist():
                gidx = comp_idx if present.size == 1 else comp_idx[comp_n == k]
                flen = HEADER_LEN + 2 * k + 2
                rows = sliding_window_view(b, flen)[cand[gidx]]
                got = rows[:, flen - 2].astype(np.uint16) | (
                    rows[:, flen - 1].astype(np.uint16) << 8
                )
                good = crc16_ccitt_rows(rows[:, 2 : flen - 2]) == got
                crc_ok[gidx] = good
                groups.append((k, gidx, rows))
        bad_crc = complete & ~crc_ok

        # --- greedy acceptance without overlap ---------------------------------------------
        valid = np.flatnonzero(crc_ok)
        accepted = np.zeros(cand.size, dtype=bool)
        if valid.size:
            vs = cand[valid]
            ve = vs + length[valid]
            if valid.size == 1 or bool(np.all(vs[1:] >= ve[:-1])):
                accepted[valid] = True
            else:
                accepted[valid] = _greedy(vs, ve)

        # --- hold back what depends on data not yet received -------------------------------
        resolved = n
        acc_pos = np.flatnonzero(accepted)
        a_start = cand[acc_pos]
        a_end = a_start + length[acc_pos]
        if not final:
            pending = cand[incomplete]
            if b[-1] == _SYNC0:
                pending = np.append(pending, n - 1)
            if pending.size:
                free = pending[~_inside(a_start, a_end, pending)]
                if free.size:
                    resolved = int(free.min())
        # Candidates (and accepted frames) at or after `resolved` are decided next time.
        in_res = cand < resolved
        keep = a_start < resolved
        acc_pos, a_start, a_end = acc_pos[keep], a_start[keep], a_end[keep]
        accepted &= in_res

        # Candidates that start inside an accepted frame are frame content, not counted.
        counted = in_res & ~accepted & ~_inside(a_start, a_end, cand)
        n_bad_hdr = int(np.count_nonzero(counted & bad_hdr))
        n_bad_crc = int(np.count_nonzero(counted & bad_crc))
        n_trunc = int(np.count_nonzero(counted & incomplete)) if final else 0
        st.extra["bad_header"] += n_bad_hdr
        st.extra["bad_crc"] += n_bad_crc
        st.extra["truncated"] += n_trunc
        st.frames_bad += n_bad_hdr + n_bad_crc + n_trunc

        # --- byte accounting ---------------------------------------------------------------
        base = self._settle(b, a_start, a_end, resolved)

        # --- decode accepted frames --------------------------------------------------------
        n_out = acc_pos.size
        if n_out == 0:
            return Frames.empty(self.n_joints)
        out_counts = np.full((n_out, self.n_joints), -1, dtype=np.int64)
        out_seq = np.empty(n_out, dtype=np.int64)
        out_t = np.empty(n_out, dtype=np.int64)
        rank = np.cumsum(accepted) - 1
        for k, gidx, rows in groups:
            sel = accepted[gidx]
            if not sel.any():
                continue
            r = rows[sel] if not sel.all() else rows
            dest: np.ndarray | slice = rank[gidx[sel]]
            if rank[gidx[sel]].size == n_out:
                dest = slice(None)
            out_seq[dest] = r[:, 3].astype(np.int64) | (r[:, 4].astype(np.int64) << 8)
            t = r[:, 5:9].astype(np.int64)
            out_t[dest] = t[:, 0] | (t[:, 1] << 8) | (t[:, 2] << 16) | (t[:, 3] << 24)
            c = r[:, 9 : 9 + 2 * k].astype(np.int64)
            out_counts[dest, :k] = c[:, 0::2] | (c[:, 1::2] << 8)

        st.frames_ok += n_out
        if n_out > 1:
            st.frames_lost += int(((np.diff(out_seq) - 1) % _SEQ_MOD).sum())
        if self._prev_seq is not None:
            st.frames_lost += (int(out_seq[0]) - self._prev_seq - 1) % _SEQ_MOD
        self._prev_seq = int(out_seq[-1])
        return Frames(
            counts=out_counts,
            device_ticks=out_t,
            seq=out_seq,
            buttons=np.zeros(n_out, dtype=np.int64),
            offset=a_start.astype(np.int64) + base,
        )


def _inside(starts: np.ndarray, ends: np.ndarray, pos: np.ndarray) -> np.ndarray:
    """Which positions lie inside one of the sorted, disjoint intervals ``[starts, ends)``."""
    if starts.size == 0:
        return np.zeros(pos.shape, dtype=bool)
    k = np.searchsorted(starts, pos, side="right") - 1
    return (k >= 0) & (ends[np.maximum(k, 0)] > pos)


def _greedy(starts: np.ndarray, ends: np.ndarray) -> np.ndarray:
    """Accept sorted intervals greedily in order of start, skipping any that overlaps the last
    accepted one. Vectorised over clusters; a Python loop runs only inside overlapping clusters.
    """
    runmax = np.maximum.accumulate(ends)
    new = np.ones(starts.size, dtype=bool)
    new[1:] = starts[1:] >= runmax[:-1]
    accept = new.copy()
    first = np.flatnonzero(new)
    size = np.diff(np.append(first, starts.size))
    for f, sz in zip(first[size > 1].tolist(), size[size > 1].tolist(), strict=True):
        last_end = int(ends[f])
        for i in range(f + 1, f + sz):
            if starts[i] >= last_end:
                accept[i] = True
                last_end = int(ends[i])
    return accept
