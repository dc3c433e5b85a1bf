"""The Immersion MicroScribe HCI protocol: packet layout, encoders and a vectorised parser.

This follows chapter 4 of Immersion's MicroScribe-3D SDK manual.

Session
-------
The host repeatedly sends ASCII ``"IMMC"``; the device echoes ``"IMMC"`` once it has matched
the host's baud rate (it tries 9600, 14400, 19200, 28800, 38400, 57600 and 115200 baud). The
host then sends ``"BEGIN"`` once and the device replies ``"MSCR"`` followed by a NUL byte.
``"E"`` or ``"END"`` ends the session: the device echoes 0xC5 and returns to baud detection.

Command byte
------------
=====  ==================================================================================
bit    meaning
=====  ==================================================================================
7      unused by the host; set in the device's echo of the command (the *marker* bit)
6      special configuration command (see below)
5      timestamp flag: the report carries the 14-bit timestamp
4      reserved
3–2    analog controllers: 00 none, 01 controllers 0–1, 10 controllers 0–3, 11 controllers 0–7
1–0    joint angles: 00 none, 01 angles 0–4, 11 angles 0–5, 10 angles 0–6
=====  ==================================================================================

Examples from the manual: 0xA2 is a timestamped report of angles 0–6; 0x0F reports angles 0–5
and all eight controllers, without a timestamp.

Normal response packet (bit 6 clear)
------------------------------------
All multi-byte values are sent MSB first, seven bits per byte, so that every byte but the first
has its MSB clear:

1. the command byte with bit 7 set — the **only** byte with the MSB set in a normal packet,
   which is what lets the host find packet starts again after damage;
2. the button status (7 bits);
3. if bit 5: the 14-bit timestamp as two bytes, high 7 bits then low 7 bits. It counts ticks
   of ~1.111 ms (900 Hz) and wraps modulo 2**14, about every 18 s;
4. if any controllers: each controller's high 7 bits as one byte, then **one** extra byte with
   the least significant bits of controllers 0–6, controller 0 in the leftmost data bit (bit 6)
   — controller 7's LSB is not sent, so controllers are 8-bit values of which the host sees
   bits 7..1 for controller 7;
5. each angle as two bytes (high 7, low 7): an unsigned 14-bit encoder count. Counts keep
   increasing when a joint turns past a full revolution, so the field wraps modulo 2**14;
   unwrapping is done elsewhere (``tracker.unwrap``).

:func:`packet_length` gives the total length; :func:`encode_packet` / :func:`encode_packets`
build packets and :class:`HciParser` decodes a stream of them.

Configuration commands (bit 6 set)
----------------------------------
The reply starts with the command byte | 0x80; its data are plain 8-bit bytes, not 7-bit
fields, so they can contain bytes with the MSB set. They are therefore **not** parsed by
:class:`HciParser`: a host reads a configuration reply by its known length (or up to the NUL of
a string reply) while no report stream is running.

=====  =======================  ==================================================================
code   command                  reply
=====  =======================  ==================================================================
0xC0   Get Physical Parameters  C0, count (36), 18 big-endian int16: ALPHA0..5 (−32768 = −180°,
                                deg = v·180/32768), A0..5 and D0..5 in thousandths of an inch
0xC2   Home                     C2
0xC4   Set Baud Rate (1 arg)    C4
0xC5   End                      C5
0xC6   Get Max Field Values     C6, buttons, timestamp max (2), 8 controller bytes, extra A/D
                                byte, 6 angle maxima (2 each, = pulses/rev − 1): 25 bytes
0xC8   Product name             C8, NUL-terminated ASCII (``"MicroScribe-3D"``)
0xC9   Product ID               C9, ``"MSCR"``
0xCA   Model name               CA, ``"DX"``
0xCB   Serial number            CB, NUL-terminated ASCII
0xCC   Comment                  CC, ``"Standard"``
0xCD   Parameter format         CD, ``"Format DH0.5"``
0xCE   Firmware version         CE, NUL-terminated ASCII
0xCF   Report Motion (24 args)  CF; the device then sends packets of the given command on its
                                own. Arguments: minimum delay between packets (2 bytes,
                                big-endian, ~1 ms ticks), the command byte to respond with, a
                                button mask, 8 controller minimum changes, 6 angle minimum changes
                                (2 bytes each). All-zero thresholds give a fixed rate set by the
                                delay.
0xD2   Insert Marker (1 arg)    D2, the marker byte
0xD3   Get Extended Params      D3, count (2), big-endian int16 BETA (the manual's table shows
                                C0 as the echo; this module uses D3)
=====  =======================  ==================================================================

No checksum
-----------
HCI has no checksum and no length field. A flipped data bit that keeps the MSB clear yields a
well-formed packet with a wrong value and **cannot be detected**; neither can a lost or extra
MSB-clear byte once the packet has its full length. The parser detects damage only through the
marker bit and packet lengths: a marker byte that arrives before a packet is complete (the
packet was cut short), and a marker byte that is not the header of an expected command.
"""

from __future__ import annotations

import math
import operator
from collections.abc import Iterable, Sequence
from enum import IntEnum
from typing import Any, NamedTuple

import numpy as np
from numpy.lib.stride_tricks import sliding_window_view

from tracker.framing import Frames, ParseStats

__all__ = [
    "ANALOG_MASK",
    "ANGLE_MASK",
    "ANGLE_MODULUS",
    "BAUD_RATES",
    "BEGIN",
    "BEGIN_REPLY",
    "CONFIG_BIT",
    "END",
    "END_REPLY",
    "END_SHORT",
    "MARKER_BIT",
    "MAX_ANGLES",
    "MAX_CONTROLLERS",
    "RESERVED_BIT",
    "SYNC",
    "TIMESTAMP_BIT",
    "TIMESTAMP_HZ",
    "TIMESTAMP_MODULUS",
    "AnalogSelect",
    "AngleSelect",
    "ConfigCommand",
    "HciParser",
    "MaxFields",
    "angle_count",
    "command_byte",
    "config_reply_length",
    "controller_count",
    "decode_ext_physical_params",
    "decode_max_fields",
    "decode_physical_params",
    "decode_report_motion",
    "decode_string_reply",
    "encode_ext_physical_params",
    "encode_max_fields",
    "encode_packet",
    "encode_packets",
    "encode_physical_params",
    "encode_report_motion",
    "encode_string_reply",
    "has_timestamp",
    "packet_length",
]

# --- session -------------------------------------------------------------------------------
SYNC = b"IMMC"
"""Sent repeatedly by the host during baud detection; echoed by the device once in sync."""
BEGIN = b"BEGIN"
"""Sent once by the host after the sync echo."""
BEGIN_REPLY = b"MSCR\x00"
"""The device's reply to :data:`BEGIN`."""
END = b"END"
"""Ends the session (:data:`END_SHORT` also works)."""
END_SHORT = b"E"
"""Short form of :data:`END`."""
END_REPLY = b"\xc5"
"""The device's echo of an end request."""
BAUD_RATES = (9600, 14400, 19200, 28800, 38400, 57600, 115200)
"""The rates the device tries during baud detection."""

# --- command byte --------------------------------------------------------------------------
MARKER_BIT = 0x80
"""Bit 7: set only in the first byte of a packet."""
CONFIG_BIT = 0x40
"""Bit 6: special configuration command."""
TIMESTAMP_BIT = 0x20
"""Bit 5: the report carries the timestamp."""
RESERVED_BIT = 0x10
"""Bit 4: reserved."""
ANALOG_MASK = 0x0C
"""Bits 3–2: which analog controllers are reported (:class:`AnalogSelect`)."""
ANGLE_MASK = 0x03
"""Bits 1–0: which joint angles are reported (:class:`AngleSelect`)."""

TIMESTAMP_HZ = 900.0
"""Timestamp tick rate (one tick is ~1.111 ms)."""
TIMESTAMP_MODULUS = 1 << 14
"""The timestamp wraps modulo this (about every 18.2 s)."""
ANGLE_MODULUS = 1 << 14
"""Angle fields wrap modulo this."""
MAX_ANGLES = 7
"""Most angles one packet can carry."""
MAX_CONTROLLERS = 8
"""Most analog controllers one packet can carry."""


class AnalogSelect(IntEnum):
    """Values of the analog-controller field (bits 3–2) of the command byte."""

    NONE = 0x00
    CTRL_0_1 = 0x04
    CTRL_0_3 = 0x08
    CTRL_0_7 = 0x0C


class AngleSelect(IntEnum):
    """Values of the joint-angle field (bits 1–0) of the command byte."""

    NONE = 0x00
    ANGLES_0_4 = 0x01
    ANGLES_0_6 = 0x02
    ANGLES_0_5 = 0x03


class ConfigCommand(IntEnum):
    """Special configuration command codes (bit 6 set)."""

    GET_PHYSICAL_PARAMS = 0xC0
    HOME = 0xC2
    SET_BAUD_RATE = 0xC4
    END = 0xC5
    GET_MAX_FIELDS = 0xC6
    PRODUCT_NAME = 0xC8
    PRODUCT_ID = 0xC9
    MODEL_NAME = 0xCA
    SERIAL_NUMBER = 0xCB
    COMMENT = 0xCC
    PARAM_FORMAT = 0xCD
    VERSION = 0xCE
    REPORT_MOTION = 0xCF
    INSERT_MARKER = 0xD2
    GET_EXT_PHYSICAL_PARAMS = 0xD3


_STRING_CODES = frozenset(range(0xC8, 0xCF))
_REPLY_LENGTHS = {
    ConfigCommand.GET_PHYSICAL_PARAMS: 38,
    ConfigCommand.HOME: 1,
    ConfigCommand.SET_BAUD_RATE: 1,
    ConfigCommand.END: 1,
    ConfigCommand.GET_MAX_FIELDS: 25,
    ConfigCommand.REPORT_MOTION: 1,
    ConfigCommand.INSERT_MARKER: 2,
    ConfigCommand.GET_EXT_PHYSICAL_PARAMS: 4,
}
_ANGLES_BY_SEL = (0, 5, 7, 6)
_CTRLS_BY_SEL = (0, 2, 4, 8)
_ANGLE_SEL = {0: 0, 5: 1, 7: 2, 6: 3}
_CTRL_SEL = {0: 0, 2: 1, 4: 2, 8: 3}
_ANGLE_SCALE = 32768 / 180.0  # int16 units per degree


# --- validation helpers --------------------------------------------------------------------
def _check_int(value: object, name: str, lo: int, hi: int) -> int:
    try:
        v = operator.index(value)  # type: ignore[arg-type]
    except TypeError:
        raise ValueError(f"{name} must be an integer, got {value!r}") from None
    if not lo <= v <= hi:
        raise ValueError(f"{name} = {v} is out of range [{lo}, {hi}]")
    return v


def _check_array(value: object, name: str, lo: int, hi: int, shape: tuple[int, ...]) -> np.ndarray:
    arr = np.asarray(value)
    if arr.shape != shape:
        raise ValueError(f"{name} has shape {arr.shape}, expected {shape}")
    if arr.size == 0:
        return arr.astype(np.int64)
    if arr.dtype.kind not in "iu":
        raise ValueError(f"{name} must hold integers, got dtype {arr.dtype}")
    bad = (arr < lo) | (arr > hi)
    if bad.any():
        where = tuple(int(i) for i in np.argwhere(bad)[0])
        idx = where[0] if len(where) == 1 else where
        raise ValueError(f"{name}[{idx}] = {arr[where]} is out of range [{lo}, {hi}]")
    return arr.astype(np.int64)


def _check_normal(cmd: object) -> int:
    c = _check_int(cmd, "cmd", 0, 0xFF)
    if c & CONFIG_BIT:
        raise ValueError(
            f"cmd = 0x{c:02X} has the configuration bit (bit 6) set; it is not a report command"
        )
    return c


# --- command byte --------------------------------------------------------------------------
def angle_count(cmd: int) -> int:
    """Number of joint angles a normal report of ``cmd`` carries (0, 5, 6 or 7).

    Parameters
    ----------
    cmd : int
        Command byte (bit 7 is ignored).

    Returns
    -------
    int
        From bits 1–0: 00 → 0, 01 → 5, 11 → 6, 10 → 7.

    Raises
    ------
    ValueError
        If ``cmd`` is not a byte or has the configuration bit set.
    """
    return _ANGLES_BY_SEL[_check_normal(cmd) & ANGLE_MASK]


def controller_count(cmd: int) -> int:
    """Number of analog controllers a normal report of ``cmd`` carries (0, 2, 4 or 8).

    Parameters
    ----------
    cmd : int
        Command byte (bit 7 is ignored).

    Returns
    -------
    int
        From bits 3–2: 00 → 0, 01 → 2, 10 → 4, 11 → 8.

    Raises
    ------
    ValueError
        If ``cmd`` is not a byte or has the configuration bit set.
    """
    return _CTRLS_BY_SEL[(_check_normal(cmd) & ANALOG_MASK) >> 2]


def has_timestamp(cmd: int) -> bool:
    """Whether a normal report of ``cmd`` carries the timestamp (bit 5).

    Parameters
    ----------
    cmd : int
        Command byte.

    Returns
    -------
    bool
    """
    return bool(_check_normal(cmd) & TIMESTAMP_BIT)


def packet_length(cmd: int) -> int:
    """Total length in bytes of a normal report packet of ``cmd``, header and buttons included.

    Parameters
    ----------
    cmd : int
        Command byte (bit 7 is ignored).

    Returns
    -------
    int
        ``2 + (2 if timestamp) + (controllers + 1 if any controllers) + 2 * angles``.

    Raises
    ------
    ValueError
        If ``cmd`` is not a byte or has the configuration bit set.
    """
    c = _check_normal(cmd)
    n_ctrl = _CTRLS_BY_SEL[(c & ANALOG_MASK) >> 2]
    n_ang = _ANGLES_BY_SEL[c & ANGLE_MASK]
    return 2 + (2 if c & TIMESTAMP_BIT else 0) + (n_ctrl + 1 if n_ctrl else 0) + 2 * n_ang


def command_byte(n_angles: int = 6, n_controllers: int = 0, *, timestamp: bool = True) -> int:
    """Build a report command byte (with bit 7 set, as the device echoes it).

    Parameters
    ----------
    n_angles : {0, 5, 6, 7}
        Number of joint angles to report.
    n_controllers : {0, 2, 4, 8}
        Number of analog controllers to report.
    timestamp : bool, default True
        Whether to report the timestamp.

    Returns
    -------
    int
        E.g. ``command_byte(7)`` is 0xA2 and ``command_byte(6, 8, timestamp=False)`` is 0x8F.

    Raises
    ------
    ValueError
        If ``n_angles`` or ``n_controllers`` is not a supported count.
    """
    if n_angles not in _ANGLE_SEL:
        raise ValueError(f"n_angles = {n_angles!r} is not one of 0, 5, 6, 7")
    if n_controllers not in _CTRL_SEL:
        raise ValueError(f"n_controllers = {n_controllers!r} is not one of 0, 2, 4, 8")
    return (
        MARKER_BIT
        | (TIMESTAMP_BIT if timestamp else 0)
        | (_CTRL_SEL[n_controllers] << 2)
        | _ANGLE_SEL[n_angles]
    )


# --- normal packets ------------------------------------------------------------------------
def encode_packet(
    cmd: int,
    *,
    buttons: int = 0,
    timestamp: int | None = None,
    angles: Sequence[int] = (),
    controllers: Sequence[int] = (),
) -> bytes:
    """Encode one normal report packet (per-frame encoder, e.g. for a device emulator).

    Parameters
    ----------
    cmd : int
        The report command byte (bit 7 may be set or not; the header always has it set).
    buttons : int, default 0
        Button status, 0..127.
    timestamp : int, optional
        The 14-bit timestamp, 0..16383. Required if and only if ``cmd`` has the timestamp bit.
    angles : sequence of int
        ``angle_count(cmd)`` raw angle counts, each 0..16383 (the caller wraps them).
    controllers : sequence of int
        ``controller_count(cmd)`` controller values, each 0..255. Controller 7's LSB is not
        transmitted; the receiver sees it as 0.

    Returns
    -------
    bytes
        ``packet_length(cmd)`` bytes.

    Raises
    ------
    ValueError
        Naming the field (``cmd``, ``buttons``, ``timestamp``, ``angles``, ``angles[i]``,
        ``controllers``, ``controllers[i]``) that is missing, of the wrong length or out of
        range.
    """
    c = _check_normal(cmd)
    out = bytearray((c | MARKER_BIT, _check_int(buttons, "buttons", 0, 0x7F)))
    if c & TIMESTAMP_BIT:
        if timestamp is None:
            raise ValueError(f"timestamp is required: cmd = 0x{c:02X} has the timestamp bit")
        ts = _check_int(timestamp, "timestamp", 0, TIMESTAMP_MODULUS - 1)
        out += bytes((ts >> 7, ts & 0x7F))
    elif timestamp is not None:
        raise ValueError(f"timestamp given but cmd = 0x{c:02X} has no timestamp bit")
    n_ctrl = controller_count(c)
    ctrl = list(controllers)
    if len(ctrl) != n_ctrl:
        raise ValueError(f"controllers has {len(ctrl)} values, cmd = 0x{c:02X} reports {n_ctrl}")
    if n_ctrl:
        vals = [_check_int(v, f"controllers[{i}]", 0, 0xFF) for i, v in enumerate(ctrl)]
        out += bytes(v >> 1 for v in vals)
        extra = 0
        for i, v in enumerate(vals[:7]):
            extra |= (v & 1) << (6 - i)
        out.append(extra)
    n_ang = angle_count(c)
    ang = list(angles)
    if len(ang) != n_ang:
        raise ValueError(f"angles has {len(ang)} values, cmd = 0x{c:02X} reports {n_ang}")
    for i, v in enumerate(ang):
        a = _check_int(v, f"angles[{i}]", 0, ANGLE_MODULUS - 1)
        out += bytes((a >> 7, a & 0x7F))
    return bytes(out)


def encode_packets(
    cmd: int,
    timestamps: np.ndarray | None,
    angles: np.ndarray,
    buttons: np.ndarray | None = None,
    *,
    controllers: np.ndarray | None = None,
) -> bytes:
    """Encode ``N`` normal report packets of one command at once (vectorised).

    Parameters
    ----------
    cmd : int
        The report command byte.
    timestamps : (N,) array_like of int or None
        14-bit timestamps, 0..16383; must be None if ``cmd`` has no timestamp bit.
    angles : (N, K) array_like of int
        Raw angle counts, 0..16383, ``K = angle_count(cmd)`` (K = 0 gives an (N, 0) array).
    buttons : (N,) array_like of int, optional
        Button status, 0..127; zeros if None.
    controllers : (N, C) array_like of int, optional
        Controller values, 0..255, ``C = controller_count(cmd)``; zeros if None.

    Returns
    -------
    bytes
        ``N * packet_length(cmd)`` bytes, identical to joining :func:`encode_packet` of each
        row.

    Raises
    ------
    ValueError
        Naming the array that is missing, of the wrong shape or dtype, or out of range (with
        the index of the first offending element).
    """
    c = _check_normal(cmd)
    n_ang = angle_count(c)
    n_ctrl = controller_count(c)
    ang_arr = np.asarray(angles)
    if ang_arr.ndim != 2:
        raise ValueError(f"angles must be a 2-D (N, {n_ang}) array, got shape {ang_arr.shape}")
    n = ang_arr.shape[0]
    ang = _check_array(ang_arr, "angles", 0, ANGLE_MODULUS - 1, (n, n_ang))
    length = packet_length(c)
    rows = np.zeros((n, length), dtype=np.uint8)
    rows[:, 0] = c | MARKER_BIT
    if buttons is not None:
        rows[:, 1] = _check_array(buttons, "buttons", 0, 0x7F, (n,))
    col = 2
    if c & TIMESTAMP_BIT:
        if timestamps is None:
            raise ValueError(f"timestamps are required: cmd = 0x{c:02X} has the timestamp bit")
        ts = _check_array(timestamps, "timestamps", 0, TIMESTAMP_MODULUS - 1, (n,))
        rows[:, 2] = ts >> 7
        rows[:, 3] = ts & 0x7F
        col = 4
    elif timestamps is not None:
        raise ValueError(f"timestamps given but cmd = 0x{c:02X} has no timestamp bit")
    if n_ctrl:
        if controllers is not None:
            ctrl = _check_array(controllers, "controllers", 0, 0xFF, (n, n_ctrl))
            rows[:, col : col + n_ctrl] = ctrl >> 1
            m = min(n_ctrl, 7)
            rows[:, col + n_ctrl] = ((ctrl[:, :m] & 1) << (6 - np.arange(m))).sum(axis=1)
        col += n_ctrl + 1
    elif controllers is not None and np.asarray(controllers).size:
        raise ValueError(f"controllers given but cmd = 0x{c:02X} reports none")
    if n_ang:
        rows[:, col : col + 2 * n_ang : 2] = ang >> 7
        rows[:, col + 1 : col + 2 * n_ang : 2] = ang & 0x7F
    return rows.tobytes()


def _count_runs(
    starts: np.ndarray, ends: np.ndarray, resolved: int, prev: bool
) -> tuple[int, bool]:
    """Runs of bytes outside the sorted, disjoint intervals ``[starts, ends)`` in ``[0, resolved)``.

    ``prev`` says whether the byte before position 0 was outside any interval (such a run
    continues and is not counted again). Returns the new runs and whether the last resolved
    byte is outside any interval.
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


class HciParser:
    """Streaming, vectorised parser of normal HCI report packets.

    Parameters
    ----------
    expect : int or iterable of int, optional
        The report command byte(s) the host requested; bit 7 is ignored. Packets with any other
        header count as bad and are skipped to the next marker byte. None accepts every normal
        header (bit 6 clear).

    Attributes
    ----------
    stats : ParseStats
        Running counts. ``frames_bad`` = ``extra["cut_short"]`` (a marker byte, or the end of
        data at :meth:`flush`, arrived before the packet was complete) + ``extra
        ["unexpected_header"]`` (a marker byte that is not an expected header, configuration
        headers included). ``bytes_discarded`` counts bytes in no returned packet, ``resyncs``
        the runs of such bytes. ``frames_lost`` stays 0 (HCI has no sequence number).
    expect : frozenset of int or None
        The accepted header bytes (with bit 7 set).
    n_joints : int
        Columns of ``Frames.counts``: the largest angle count among the expected commands
        (7 if ``expect`` is None). A packet with fewer angles fills the rest with -1.
    last_controllers : (N, 8) ndarray of int64
        Controller values of the packets of the last batch returned, -1 where a packet does not
        carry that controller. Controller 7's LSB is never sent, so its value is even.

    Notes
    -----
    A packet is emitted as soon as its header and ``packet_length - 1`` MSB-clear bytes have
    arrived; MSB-clear bytes after a complete packet and before the next marker byte are
    discarded. Only an incomplete packet at the end of a chunk is held back (:attr:`buffered`).
    """

    def __init__(self, expect: int | Iterable[int] | None = None) -> None:
        exp_tab = np.zeros(256, dtype=bool)
        len_tab = np.zeros(256, dtype=np.int64)
        for h in range(0x80, 0x100):
            if not h & CONFIG_BIT:
                len_tab[h] = packet_length(h)
        if expect is None:
            self.expect: frozenset[int] | None = None
            exp_tab[len_tab > 0] = True
            self.n_joints = MAX_ANGLES
        else:
            codes = [expect] if isinstance(expect, int | np.integer) else list(expect)
            if not codes:
                raise ValueError("expect is empty; pass None to accept every report command")
            heads = {_check_normal(c) | MARKER_BIT for c in codes}
            self.expect = frozenset(heads)
            exp_tab[sorted(heads)] = True
            self.n_joints = max(angle_count(h) for h in heads)
        self._exp_tab = exp_tab
        self._len_tab = len_tab
        self.stats = ParseStats(extra={"cut_short": 0, "unexpected_header": 0})
        self.last_controllers = np.zeros((0, MAX_CONTROLLERS), dtype=np.int64)
        self._carry = np.zeros(0, dtype=np.uint8)
        self._base = 0
        self._prev_discarded = False

    @property
    def buffered(self) -> int:
        """Bytes of an incomplete packet held for the next chunk."""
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
            The packets completed by this chunk: ``counts`` (N, n_joints) raw 14-bit angles,
            ``device_ticks`` the 14-bit timestamp or -1, ``seq`` -1, ``buttons`` the button
            byte, ``offset`` the absolute offset of the header byte. Their controllers are in
            :attr:`last_controllers`.
        """
        chunk = np.frombuffer(data, dtype=np.uint8)
        self.stats.bytes_in += chunk.size
        buf = np.concatenate((self._carry, chunk)) if self._carry.size else chunk
        return self._process(buf, final=False)

    def flush(self) -> Frames:
        """End of stream: an incomplete held-back packet counts as cut short.

        Returns
        -------
        Frames
            Always empty (a complete packet is never held back); returned for symmetry with
            :meth:`feed`.
        """
        return self._process(self._carry, final=True)

    def _process(self, b: np.ndarray, final: bool) -> Frames:
        st = self.stats
        n = b.size
        if n == 0:
            self.last_controllers = np.zeros((0, MAX_CONTROLLERS), dtype=np.int64)
            return Frames.empty(self.n_joints)
        marks = np.flatnonzero(b >= MARKER_BIT)
        resolved = n
        if marks.size:
            nxt = np.empty_like(marks)
            nxt[:-1] = marks[1:]
            nxt[-1] = n
            heads = b[marks]
            exp = self._exp_tab[heads]
            plen = self._len_tab[heads]
            complete = exp & (nxt - marks >= plen)
            cut = exp & ~complete
            if not final and cut[-1]:
                cut[-1] = False  # the last packet may still complete
                resolved = int(marks[-1])
            n_cut = int(np.count_nonzero(cut))
            n_unexp = int(marks.size - np.count_nonzero(exp))
            st.extra["cut_short"] += n_cut
            st.extra["unexpected_header"] += n_unexp
            st.frames_bad += n_cut + n_unexp
            starts = marks[complete]
            heads = heads[complete]
            lens = plen[complete]
        else:
            starts = marks
            heads = b[:0]
            lens = marks
        ends = starts + lens
        st.bytes_discarded += resolved - int(lens.sum())
        runs, self._prev_discarded = _count_runs(starts, ends, resolved, self._prev_discarded)
        st.resyncs += runs
        base = self._base
        self._carry = b[resolved:].copy()
        self._base = base + resolved

        n_out = starts.size
        counts = np.full((n_out, self.n_joints), -1, dtype=np.int64)
        ticks = np.full(n_out, -1, dtype=np.int64)
        buttons = np.empty(n_out, dtype=np.int64)
        ctrl_out = np.full((n_out, MAX_CONTROLLERS), -1, dtype=np.int64)
        if n_out:
            present = np.flatnonzero(np.bincount(heads, minlength=256))
            for h in present.tolist():
                sel: Any = slice(None) if present.size == 1 else np.flatnonzero(heads == h)
                length = int(self._len_tab[h])
                rows = sliding_window_view(b, length)[starts[sel]]
                _decode_rows(h, rows, sel, counts, ticks, buttons, ctrl_out)
        st.frames_ok += n_out
        self.last_controllers = ctrl_out
        return Frames(
            counts=counts,
            device_ticks=ticks,
            seq=np.full(n_out, -1, dtype=np.int64),
            buttons=buttons,
            offset=starts.astype(np.int64) + base,
        )


def _decode_rows(
    h: int,
    rows: np.ndarray,
    sel: Any,
    counts: np.ndarray,
    ticks: np.ndarray,
    buttons: np.ndarray,
    ctrl_out: np.ndarray,
) -> None:
    """Decode packets of header ``h`` (rows of bytes) into the output arrays at ``sel``."""
    buttons[sel] = rows[:, 1]
    col = 2
    if h & TIMESTAMP_BIT:
        ticks[sel] = (rows[:, 2].astype(np.int64) << 7) | rows[:, 3]
        col = 4
    n_ctrl = _CTRLS_BY_SEL[(h & ANALOG_MASK) >> 2]
    if n_ctrl:
        ctrl = rows[:, col : col + n_ctrl].astype(np.int64) << 1
        m = min(n_ctrl, 7)
        extra = rows[:, col + n_ctrl].astype(np.int64)
        ctrl[:, :m] |= (extra[:, None] >> (6 - np.arange(m))) & 1
        ctrl_out[sel, :n_ctrl] = ctrl
        col += n_ctrl + 1
    n_ang = _ANGLES_BY_SEL[h & ANGLE_MASK]
    if n_ang:
        a = rows[:, col : col + 2 * n_ang].astype(np.int64)
        counts[sel, :n_ang] = (a[:, 0::2] << 7) | a[:, 1::2]


# --- configuration replies -----------------------------------------------------------------
def config_reply_length(code: int) -> int | None:
    """Length of the device's reply to a configuration command, echo byte included.

    Parameters
    ----------
    code : int
        A :class:`ConfigCommand` code.

    Returns
    -------
    int or None
        The fixed length, or None for the string replies (0xC8..0xCE), which end at a NUL.

    Raises
    ------
    ValueError
        If ``code`` is not a known configuration command.
    """
    c = _check_config_code(code, "code")
    if c in _STRING_CODES:
        return None
    return _REPLY_LENGTHS[ConfigCommand(c)]


def _check_config_code(code: object, name: str) -> int:
    c = _check_int(code, name, 0, 0xFF)
    try:
        return int(ConfigCommand(c))
    except ValueError:
        raise ValueError(f"{name} = 0x{c:02X} is not a known configuration command") from None


def _check_reply(data: object, code: int, length: int, what: str) -> bytes:
    try:
        raw = bytes(data)  # type: ignore[call-overload]
    except TypeError:
        raise ValueError(f"{what} reply must be bytes, got {type(data).__name__}") from None
    if not raw:
        raise ValueError(f"{what} reply is empty")
    if raw[0] != code:
        raise ValueError(f"{what} reply starts with 0x{raw[0]:02X}, expected echo 0x{code:02X}")
    if len(raw) != length:
        raise ValueError(f"{what} reply is {len(raw)} bytes, expected {length}")
    return raw


def _to_int16(value: float, name: str, scale: float) -> int:
    if not math.isfinite(value):
        raise ValueError(f"{name} = {value!r} is not finite")
    v = round(value * scale)
    if not -32768 <= v <= 32767:
        raise ValueError(f"{name} = {value!r} does not fit the int16 field (scale {scale:g})")
    return v


def _wrap_deg(value: object, name: str) -> float:
    try:
        v = float(value)  # type: ignore[arg-type]
    except (TypeError, ValueError):
        raise ValueError(f"{name} must be a number, got {value!r}") from None
    if not math.isfinite(v):
        raise ValueError(f"{name} = {value!r} is not finite")
    # Angles are circular: +180° is sent as -180°, the field's one end.
    w = (v + 180.0) % 360.0 - 180.0
    return -180.0 if round(w * _ANGLE_SCALE) >= 32768 else w


def _six(values: Sequence[float], name: str) -> list[float]:
    vals = list(values)
    if len(vals) != 6:
        raise ValueError(f"{name} has {len(vals)} values, expected 6")
    return vals


def encode_physical_params(
    alpha_deg: Sequence[float], a_in: Sequence[float], d_in: Sequence[float]
) -> bytes:
    """Encode the device's reply to Get Physical Parameters (0xC0).

    Parameters
    ----------
    alpha_deg : sequence of 6 float
        Link twist angles ALPHA0..5 in degrees (wrapped to [-180, 180); quantised to
        180/32768 degree).
    a_in, d_in : sequence of 6 float
        Link lengths A0..5 and offsets D0..5 in inches (quantised to 0.001 in, at most
        ±32.767 in).

    Returns
    -------
    bytes
        0xC0, 36, then 18 big-endian int16 (38 bytes).

    Raises
    ------
    ValueError
        Naming the value that is not finite or does not fit its field.
    """
    out = bytearray((ConfigCommand.GET_PHYSICAL_PARAMS, 36))
    for i, v in enumerate(_six(alpha_deg, "alpha_deg")):
        deg = _wrap_deg(v, f"alpha_deg[{i}]")
        out += _to_int16(deg, f"alpha_deg[{i}]", _ANGLE_SCALE).to_bytes(2, "big", signed=True)
    for name, vals in (("a_in", a_in), ("d_in", d_in)):
        for i, v in enumerate(_six(vals, name)):
            out += _to_int16(float(v), f"{name}[{i}]", 1000.0).to_bytes(2, "big", signed=True)
    return bytes(out)


def decode_physical_params(
    data: bytes,
) -> tuple[tuple[float, ...], tuple[float, ...], tuple[float, ...]]:
    """Decode the reply to Get Physical Parameters (0xC0).

    Parameters
    ----------
    data : bytes
        The whole 38-byte reply, echo byte included.

    Returns
    -------
    alpha_deg, a_in, d_in : tuple of 6 float
        Twist angles in degrees, lengths and offsets in inches.

    Raises
    ------
    ValueError
        If the echo byte, the count byte or the length is wrong.
    """
    raw = _check_reply(data, ConfigCommand.GET_PHYSICAL_PARAMS, 38, "physical parameters")
    if raw[1] != 36:
        raise ValueError(f"physical parameters count byte is {raw[1]}, expected 36")
    v = [int.from_bytes(raw[2 + 2 * i : 4 + 2 * i], "big", signed=True) for i in range(18)]
    alpha = tuple(x / _ANGLE_SCALE for x in v[0:6])
    a = tuple(x / 1000.0 for x in v[6:12])
    d = tuple(x / 1000.0 for x in v[12:18])
    return alpha, a, d


def encode_ext_physical_params(beta_deg: float) -> bytes:
    """Encode the reply to Get Extended Physical Parameters (0xD3).

    Parameters
    ----------
    beta_deg : float
        The BETA angle in degrees (wrapped to [-180, 180); quantised to 180/32768 degree).

    Returns
    -------
    bytes
        0xD3, 2, big-endian int16 (4 bytes).

    Raises
    ------
    ValueError
        If ``beta_deg`` is not a finite number.
    """
    deg = _wrap_deg(beta_deg, "beta_deg")
    v = _to_int16(deg, "beta_deg", _ANGLE_SCALE)
    return bytes((ConfigCommand.GET_EXT_PHYSICAL_PARAMS, 2)) + v.to_bytes(2, "big", signed=True)


def decode_ext_physical_params(data: bytes) -> float:
    """Decode the reply to Get Extended Physical Parameters (0xD3).

    Parameters
    ----------
    data : bytes
        The whole 4-byte reply, echo byte included.

    Returns
    -------
    float
        BETA in degrees.

    Raises
    ------
    ValueError
        If the echo byte, the count byte or the length is wrong.
    """
    raw = _check_reply(
        data, ConfigCommand.GET_EXT_PHYSICAL_PARAMS, 4, "extended physical parameters"
    )
    if raw[1] != 2:
        raise ValueError(f"extended physical parameters count byte is {raw[1]}, expected 2")
    return int.from_bytes(raw[2:4], "big", signed=True) / _ANGLE_SCALE


class MaxFields(NamedTuple):
    """The reply to Get Max Field Values (0xC6): the largest value of each report field.

    Attributes
    ----------
    angles : tuple of 6 int
        Angle maxima, each pulses per revolution − 1.
    buttons : int
        Button field maximum.
    timestamp : int
        Timestamp maximum.
    controllers : tuple of 8 int
        Controller maxima.
    ad_extra : int
        Maximum of the extra A/D (LSB) byte.
    """

    angles: tuple[int, ...]
    buttons: int = 0x7F
    timestamp: int = TIMESTAMP_MODULUS - 1
    controllers: tuple[int, ...] = (0xFF,) * 8
    ad_extra: int = 0x7F

    @property
    def pulses_per_rev(self) -> tuple[int, ...]:
        """Encoder pulses per revolution of each joint (angle maximum + 1)."""
        return tuple(a + 1 for a in self.angles)


def encode_max_fields(
    angles: Sequence[int],
    *,
    buttons: int = 0x7F,
    timestamp: int = TIMESTAMP_MODULUS - 1,
    controllers: Sequence[int] = (0xFF,) * 8,
    ad_extra: int = 0x7F,
) -> bytes:
    """Encode the reply to Get Max Field Values (0xC6).

    Parameters
    ----------
    angles : sequence of 6 int
        Angle maxima (pulses per revolution − 1), each 0..65535.
    buttons : int, default 127
        Button field maximum, 0..255.
    timestamp : int, default 16383
        Timestamp maximum, 0..65535.
    controllers : sequence of 8 int, default all 255
        Controller maxima, 0..255 each.
    ad_extra : int, default 127
        Extra A/D byte maximum, 0..255.

    Returns
    -------
    bytes
        25 bytes: 0xC6, buttons, timestamp (2, big-endian), 8 controller bytes, extra A/D
        byte, 6 angle maxima (2 each, big-endian).

    Raises
    ------
    ValueError
        Naming the field of the wrong length or out of range.
    """
    out = bytearray((ConfigCommand.GET_MAX_FIELDS, _check_int(buttons, "buttons", 0, 0xFF)))
    out += _check_int(timestamp, "timestamp", 0, 0xFFFF).to_bytes(2, "big")
    ctrl = list(controllers)
    if len(ctrl) != 8:
        raise ValueError(f"controllers has {len(ctrl)} values, expected 8")
    out += bytes(_check_int(v, f"controllers[{i}]", 0, 0xFF) for i, v in enumerate(ctrl))
    out.append(_check_int(ad_extra, "ad_extra", 0, 0xFF))
    ang = list(angles)
    if len(ang) != 6:
        raise ValueError(f"angles has {len(ang)} values, expected 6")
    for i, v in enumerate(ang):
        out += _check_int(v, f"angles[{i}]", 0, 0xFFFF).to_bytes(2, "big")
    return bytes(out)


def decode_max_fields(data: bytes) -> MaxFields:
    """Decode the reply to Get Max Field Values (0xC6).

    Parameters
    ----------
    data : bytes
        The whole 25-byte reply, echo byte included.

    Returns
    -------
    MaxFields

    Raises
    ------
    ValueError
        If the echo byte or the length is wrong.
    """
    raw = _check_reply(data, ConfigCommand.GET_MAX_FIELDS, 25, "max field values")
    return MaxFields(
        angles=tuple(int.from_bytes(raw[13 + 2 * i : 15 + 2 * i], "big") for i in range(6)),
        buttons=raw[1],
        timestamp=int.from_bytes(raw[2:4], "big"),
        controllers=tuple(raw[4:12]),
        ad_extra=raw[12],
    )


def encode_string_reply(code: int, text: str) -> bytes:
    """Encode a string reply (0xC8..0xCE): the echo byte, ASCII text, NUL.

    Parameters
    ----------
    code : int
        One of the string commands (product name 0xC8 .. firmware version 0xCE).
    text : str
        ASCII text without NUL.

    Returns
    -------
    bytes

    Raises
    ------
    ValueError
        If ``code`` is not a string command or ``text`` is not NUL-free ASCII.
    """
    c = _check_config_code(code, "code")
    if c not in _STRING_CODES:
        raise ValueError(f"code = 0x{c:02X} is not a string command (0xC8..0xCE)")
    try:
        raw = text.encode("ascii")
    except (UnicodeEncodeError, AttributeError):
        raise ValueError(f"text must be an ASCII str, got {text!r}") from None
    if b"\x00" in raw:
        raise ValueError("text contains a NUL byte")
    return bytes((c,)) + raw + b"\x00"


def decode_string_reply(data: bytes) -> tuple[int, str]:
    """Split a string reply (0xC8..0xCE) into its code and text.

    Parameters
    ----------
    data : bytes
        The whole reply: echo byte, ASCII text, and the terminating NUL as its last byte (what
        ``serial.Serial.read_until(b"\\x00")`` returns after the echo).

    Returns
    -------
    code : int
        The echoed command code.
    text : str
        The text without the NUL.

    Raises
    ------
    ValueError
        If the echo is not a string command, the NUL is missing or not last, or the text is
        not ASCII.
    """
    try:
        raw = bytes(data)
    except TypeError:
        raise ValueError(f"string reply must be bytes, got {type(data).__name__}") from None
    if not raw:
        raise ValueError("string reply is empty")
    if raw[0] not in _STRING_CODES:
        raise ValueError(f"string reply starts with 0x{raw[0]:02X}, not a string command")
    nul = raw.find(b"\x00", 1)
    if nul < 0:
        raise ValueError("string reply has no terminating NUL")
    if nul != len(raw) - 1:
        raise ValueError(f"string reply has {len(raw) - 1 - nul} bytes after the NUL")
    try:
        text = raw[1:nul].decode("ascii")
    except UnicodeDecodeError:
        raise ValueError("string reply text is not ASCII") from None
    return raw[0], text


def encode_report_motion(
    min_delay_ticks: int,
    cmd: int,
    button_mask: int = 0,
    controller_thresh: Sequence[int] = (0,) * 8,
    angle_thresh: Sequence[int] = (0,) * 6,
) -> bytes:
    """Encode the host's Report Motion command (0xCF) with its 24 argument bytes.

    Parameters
    ----------
    min_delay_ticks : int
        Minimum delay between packets in ~1 ms ticks, 0..65535 (big-endian on the wire).
    cmd : int
        The report command the device is to respond with (bit 6 must be clear).
    button_mask : int, default 0
        Buttons whose change triggers a packet, 0..255.
    controller_thresh : sequence of 8 int, default zeros
        Minimum change of each controller that triggers a packet, 0..255.
    angle_thresh : sequence of 6 int, default zeros
        Minimum change of each angle that triggers a packet, 0..65535 (big-endian).

    Returns
    -------
    bytes
        25 bytes: 0xCF then the 24 arguments. With all thresholds zero the device reports at
        the fixed rate set by ``min_delay_ticks``.

    Raises
    ------
    ValueError
        Naming the argument of the wrong length or out of range.
    """
    out = bytearray((ConfigCommand.REPORT_MOTION,))
    out += _check_int(min_delay_ticks, "min_delay_ticks", 0, 0xFFFF).to_bytes(2, "big")
    out.append(_check_normal(cmd))
    out.append(_check_int(button_mask, "button_mask", 0, 0xFF))
    ct = list(controller_thresh)
    if len(ct) != 8:
        raise ValueError(f"controller_thresh has {len(ct)} values, expected 8")
    out += bytes(_check_int(v, f"controller_thresh[{i}]", 0, 0xFF) for i, v in enumerate(ct))
    at = list(angle_thresh)
    if len(at) != 6:
        raise ValueError(f"angle_thresh has {len(at)} values, expected 6")
    for i, v in enumerate(at):
        out += _check_int(v, f"angle_thresh[{i}]", 0, 0xFFFF).to_bytes(2, "big")
    return bytes(out)


def decode_report_motion(args: bytes) -> dict[str, Any]:
    """Decode the arguments of a Report Motion command (what a device emulator receives).

    Parameters
    ----------
    args : bytes
        The 24 argument bytes, or 25 bytes starting with the 0xCF command byte.

    Returns
    -------
    dict
        Keys ``min_delay_ticks``, ``cmd``, ``button_mask``, ``controller_thresh`` (tuple of 8)
        and ``angle_thresh`` (tuple of 6): the keyword arguments of
        :func:`encode_report_motion`.

    Raises
    ------
    ValueError
        If the length is wrong or the requested command has the configuration bit set.
    """
    try:
        raw = bytes(args)
    except TypeError:
        raise ValueError(f"report motion args must be bytes, got {type(args).__name__}") from None
    if len(raw) == 25 and raw[0] == ConfigCommand.REPORT_MOTION:
        raw = raw[1:]
    if len(raw) != 24:
        raise ValueError(f"report motion args are {len(raw)} bytes, expected 24")
    if raw[2] & CONFIG_BIT:
        raise ValueError(f"report motion cmd = 0x{raw[2]:02X} has the configuration bit set")
    return {
        "min_delay_ticks": int.from_bytes(raw[0:2], "big"),
        "cmd": raw[2],
        "button_mask": raw[3],
        "controller_thresh": tuple(raw[4:12]),
        "angle_thresh": tuple(
            int.from_bytes(raw[12 + 2 * i : 14 + 2 * i], "big") for i in range(6)
        ),
    }
