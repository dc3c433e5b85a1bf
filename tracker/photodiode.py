"""The photodiode sensor board's frame: threshold crossings and clock beats, with a CRC.

A light sensor taped over a patch of the screen measures what the participant sees. Its board
compares the sensor's level with a threshold and reports every crossing, time-stamped on its
own microsecond counter the moment it happens; between crossings it sends a *beat* with the
counter's value every few milliseconds, so that the host can map the board's clock onto its
own (offset and drift, :func:`tracker.photodiode_pairing.fit_board_clock`). This module is the
framing only (bytes in, frames out); :mod:`tracker.photodiode_source` reads it from a port and
:mod:`tracker.photodiode_emulator` plays a board that watches the X screen.

Frame layout
------------
Every frame is 13 bytes; multi-byte fields are **little-endian**.

======  ======  ==========  ===============================================================
offset  size    field       meaning
======  ======  ==========  ===============================================================
0       1       sync0       0xC3
1       1       sync1       0x3C
2       1       ver_kind    ``(version << 4) | kind``; version = 1; kind 0 = beat (the
                            counter now), 1 = rising crossing (dark to light), 2 = falling
                            crossing (light to dark)
3       2       seq         uint16 sequence number, +1 per frame of any kind, wraps mod 2**16
5       4       t_us        uint32 board counter in microseconds at the crossing (a beat: at
                            sending), wraps every 2**32 µs (~71.6 min)
9       2       level       uint16 sensor level at that moment (0 dark .. 65535 full scale)
11      2       crc         CRC-16/CCITT-FALSE over bytes 2 .. 10 (poly 0x1021, init 0xFFFF,
                            no reflection, no xorout), as in :mod:`tracker.stream`
======  ======  ==========  ===============================================================

A crossing frame is sent as soon as the crossing is seen; a beat is sent when it is
time-stamped. So the arrival time of a frame is never earlier than its timestamp (on the
host's clock), which is what the clock fit relies on.

Parsing
-------
:class:`PhotodiodeParser` takes ``bytes`` chunks (it never touches a port). It searches for the
sync word, checks the header and the CRC, and accepts the frame; after a damaged frame it
searches again from the byte after that sync word, so the next intact frame is always found.
Bytes whose fate depends on data not yet received (a frame that runs past the chunk, a
trailing 0xC3) are carried to the next chunk, so the result is the same however the stream is
split. Damage is counted in :class:`~tracker.framing.ParseStats`, never raised.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from tracker._checks import check_int
from tracker._errors import TrackerInputError
from tracker.framing import ParseStats
from tracker.stream import crc16_ccitt

__all__ = [
    "BEAT",
    "FALLING",
    "FRAME_LEN",
    "KIND_NAMES",
    "RISING",
    "SYNC",
    "VERSION",
    "PhotodiodeParser",
    "SensorFrames",
    "encode_sensor_frame",
]

SYNC = b"\xc3\x3c"
"""The two sync bytes that open every frame."""
VERSION = 1
"""Frame format version, the high nibble of ``ver_kind``."""
FRAME_LEN = 13
"""Bytes in every frame."""
BEAT, RISING, FALLING = 0, 1, 2
"""The frame kinds: a clock beat, a rising (dark to light) and a falling crossing."""
KIND_NAMES = {BEAT: "beat", RISING: "rising", FALLING: "falling"}

_SEQ_MOD = 1 << 16
_T_MAX = (1 << 32) - 1


def encode_sensor_frame(kind: int, seq: int, t_us: int, level: int) -> bytes:
    """Encode one frame.

    Parameters
    ----------
    kind : int
        :data:`BEAT`, :data:`RISING` or :data:`FALLING`.
    seq : int
        Sequence number, 0..65535 (the caller wraps it).
    t_us : int
        Board counter in microseconds, 0..2**32-1 (the caller wraps it).
    level : int
        Sensor level, 0..65535.

    Returns
    -------
    bytes
        The :data:`FRAME_LEN`-byte frame.

    Raises
    ------
    TrackerInputError
        Naming the field that is not an integer or is out of range (a ``ValueError``).
    """
    k = check_int(kind, "kind", 0, 2)
    s = check_int(seq, "seq", 0, _SEQ_MOD - 1)
    t = check_int(t_us, "t_us", 0, _T_MAX)
    lv = check_int(level, "level", 0, 0xFFFF)
    body = bytes(((VERSION << 4) | k,)) + s.to_bytes(2, "little") + t.to_bytes(4, "little") \
        + lv.to_bytes(2, "little")
    return SYNC + body + crc16_ccitt(body).to_bytes(2, "little")


@dataclass(frozen=True)
class SensorFrames:
    """A batch of decoded sensor frames, raw as the wire carries them.

    Attributes
    ----------
    kind : (N,) ndarray of int64
        :data:`BEAT`, :data:`RISING` or :data:`FALLING`.
    seq : (N,) ndarray of int64
        Raw 16-bit sequence numbers.
    device_ticks : (N,) ndarray of int64
        Raw 32-bit board counter, microseconds.
    level : (N,) ndarray of int64
        Sensor level, 0..65535.
    offset : (N,) ndarray of int64
        Byte offset of each frame's first byte in the parser's whole input.
    """

    kind: np.ndarray
    seq: np.ndarray
    device_ticks: np.ndarray
    level: np.ndarray
    offset: np.ndarray

    def __post_init__(self) -> None:
        n = len(self.offset)
        for name in ("kind", "seq", "device_ticks", "level"):
            if getattr(self, name).shape != (n,):
                raise TrackerInputError(f"SensorFrames.{name} has shape "
                                        f"{getattr(self, name).shape}, expected ({n},)")

    def __len__(self) -> int:
        return len(self.offset)

    @classmethod
    def empty(cls) -> SensorFrames:
        z = np.zeros(0, dtype=np.int64)
        return cls(z, z.copy(), z.copy(), z.copy(), z.copy())


class PhotodiodeParser:
    """Streaming resync parser of the sensor frame.

    Attributes
    ----------
    stats : ParseStats
        ``frames_ok``; ``frames_bad`` (a sync word whose header or CRC failed, or, counted by
        :meth:`flush`, whose frame the end of data cut short), split in ``stats.extra`` into
        ``"bad_header"``, ``"bad_crc"`` and ``"truncated"``; ``frames_lost`` from sequence
        gaps between accepted frames; ``bytes_discarded`` (bytes in no accepted frame) and
        ``resyncs`` (runs of such bytes).
    """

    def __init__(self) -> None:
        self.stats = ParseStats(extra={"bad_header": 0, "bad_crc": 0, "truncated": 0})
        self._carry = b""
        self._base = 0  # absolute offset of self._carry[0]
        self._in_run = False  # the last decided byte was discarded
        self._prev_seq: int | None = None

    @property
    def buffered(self) -> int:
        """Bytes received but not yet decided."""
        return len(self._carry)

    def feed(self, data: bytes | bytearray | memoryview) -> SensorFrames:
        """Parse the next chunk; returns the frames it completes."""
        chunk = bytes(data)
        self.stats.bytes_in += len(chunk)
        return self._process(self._carry + chunk, final=False)

    def flush(self) -> SensorFrames:
        """Decide the carried bytes as if the stream ended here; the parser stays usable."""
        return self._process(self._carry, final=True)

    def _discard(self, n: int) -> None:
        if n > 0:
            self.stats.bytes_discarded += n
            if not self._in_run:
                self.stats.resyncs += 1
                self._in_run = True

    def _process(self, b: bytes, final: bool) -> SensorFrames:
        st = self.stats
        rows: list[tuple[int, int, int, int, int]] = []
        i = 0  # first undecided byte
        pos = 0  # where to search for the next sync word
        n = len(b)
        while True:
            k = b.find(SYNC, pos)
            if k < 0:
                # A trailing first sync byte may begin a frame in the next chunk.
                end = n - 1 if (not final and n > i and b[-1] == SYNC[0]) else n
                self._discard(end - i)
                i = end
                break
            if k + FRAME_LEN > n:
                if not final:
                    self._discard(k - i)
                    i = k
                    break
                st.frames_bad += 1
                st.extra["truncated"] += 1
                pos = k + 1
                continue
            vk = b[k + 2]
            if vk >> 4 != VERSION or (vk & 0x0F) > FALLING:
                st.frames_bad += 1
                st.extra["bad_header"] += 1
                pos = k + 1
                continue
            got = int.from_bytes(b[k + 11:k + 13], "little")
            if crc16_ccitt(b[k + 2:k + 11]) != got:
                st.frames_bad += 1
                st.extra["bad_crc"] += 1
                pos = k + 1
                continue
            self._discard(k - i)
            self._in_run = False
            seq = int.from_bytes(b[k + 3:k + 5], "little")
            rows.append((vk & 0x0F, seq, int.from_bytes(b[k + 5:k + 9], "little"),
                         int.from_bytes(b[k + 9:k + 11], "little"), self._base + k))
            if self._prev_seq is not None:
                st.frames_lost += (seq - self._prev_seq - 1) % _SEQ_MOD
            self._prev_seq = seq
            i = pos = k + FRAME_LEN
        self._carry = b[i:]
        self._base += i
        st.frames_ok += len(rows)
        if not rows:
            return SensorFrames.empty()
        a = np.array(rows, dtype=np.int64)
        return SensorFrames(a[:, 0].copy(), a[:, 1].copy(), a[:, 2].copy(), a[:, 3].copy(),
                            a[:, 4].copy())
