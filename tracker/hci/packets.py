"""HCI report commands and normal report packets: the command byte, packet layout, encoders.

The layout is in the :mod:`tracker.hci` docstring (chapter 4 of Immersion's MicroScribe-3D SDK
manual). :func:`packet_length` gives a packet's length from its command byte;
:func:`encode_packet` and :func:`encode_packets` build packets, one at a time (a device
emulator) or many at once (benchmark buffers); :class:`~tracker.hci.HciParser` decodes them.
"""

from __future__ import annotations

from collections.abc import Sequence
from enum import IntEnum

import numpy as np

from tracker._checks import check_int, check_int_array
from tracker._errors import TrackerInputError

__all__ = [
    "ANALOG_MASK",
    "ANGLE_MASK",
    "ANGLE_MODULUS",
    "CONFIG_BIT",
    "MARKER_BIT",
    "MAX_ANGLES",
    "MAX_CONTROLLERS",
    "RESERVED_BIT",
    "TIMESTAMP_BIT",
    "TIMESTAMP_HZ",
    "TIMESTAMP_MODULUS",
    "AnalogSelect",
    "AngleSelect",
    "angle_count",
    "check_report_command",
    "command_byte",
    "controller_count",
    "encode_packet",
    "encode_packets",
    "has_timestamp",
    "packet_length",
]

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


_ANGLES_BY_SEL = (0, 5, 7, 6)
_CTRLS_BY_SEL = (0, 2, 4, 8)
_ANGLE_SEL = {0: 0, 5: 1, 7: 2, 6: 3}
_CTRL_SEL = {0: 0, 2: 1, 4: 2, 8: 3}


def check_report_command(cmd: object) -> int:
    """``cmd`` as a byte whose configuration bit (bit 6) is clear: a report command."""
    c = check_int(cmd, "cmd", 0, 0xFF)
    if c & CONFIG_BIT:
        raise TrackerInputError(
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
    return _ANGLES_BY_SEL[check_report_command(cmd) & ANGLE_MASK]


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
    return _CTRLS_BY_SEL[(check_report_command(cmd) & ANALOG_MASK) >> 2]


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
    return bool(check_report_command(cmd) & TIMESTAMP_BIT)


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
    c = check_report_command(cmd)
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
        raise TrackerInputError(f"n_angles = {n_angles!r} is not one of 0, 5, 6, 7")
    if n_controllers not in _CTRL_SEL:
        raise TrackerInputError(f"n_controllers = {n_controllers!r} is not one of 0, 2, 4, 8")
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
    c = check_report_command(cmd)
    out = bytearray((c | MARKER_BIT, check_int(buttons, "buttons", 0, 0x7F)))
    if c & TIMESTAMP_BIT:
        if timestamp is None:
            raise TrackerInputError(f"timestamp is required: cmd = 0x{c:02X} has the timestamp bit")
        ts = check_int(timestamp, "timestamp", 0, TIMESTAMP_MODULUS - 1)
        out += bytes((ts >> 7, ts & 0x7F))
    elif timestamp is not None:
        raise TrackerInputError(f"timestamp given but cmd = 0x{c:02X} has no timestamp bit")
    n_ctrl = controller_count(c)
    ctrl = list(controllers)
    if len(ctrl) != n_ctrl:
        raise TrackerInputError(
            f"controllers has {len(ctrl)} values, cmd = "
            f"0x{c:02X} reports {n_ctrl}"
        )
    if n_ctrl:
        vals = [check_int(v, f"controllers[{i}]", 0, 0xFF) for i, v in enumerate(ctrl)]
        out += bytes(v >> 1 for v in vals)
        extra = 0
        for i, v in enumerate(vals[:7]):
            extra |= (v & 1) << (6 - i)
        out.append(extra)
    n_ang = angle_count(c)
    ang = list(angles)
    if len(ang) != n_ang:
        raise TrackerInputError(f"angles has {len(ang)} values, cmd = 0x{c:02X} reports {n_ang}")
    for i, v in enumerate(ang):
        a = check_int(v, f"angles[{i}]", 0, ANGLE_MODULUS - 1)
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
    c = check_report_command(cmd)
    n_ang = angle_count(c)
    n_ctrl = controller_count(c)
    ang_arr = np.asarray(angles)
    if ang_arr.ndim != 2:
        raise TrackerInputError(
            f"angles must be a 2-D (N, {n_ang}) array, "
            f"got shape {ang_arr.shape}"
        )
    n = ang_arr.shape[0]
    ang = check_int_array(ang_arr, "angles", 0, ANGLE_MODULUS - 1, shape=(n, n_ang))
    length = packet_length(c)
    rows = np.zeros((n, length), dtype=np.uint8)
    rows[:, 0] = c | MARKER_BIT
    if buttons is not None:
        rows[:, 1] = check_int_array(buttons, "buttons", 0, 0x7F, shape=(n,))
    col = 2
    if c & TIMESTAMP_BIT:
        if timestamps is None:
            raise TrackerInputError(
                f"timestamps are required: cmd = 0x{c:02X} "
                "has the timestamp bit"
            )
        ts = check_int_array(timestamps, "timestamps", 0, TIMESTAMP_MODULUS - 1, shape=(n,))
        rows[:, 2] = ts >> 7
        rows[:, 3] = ts & 0x7F
        col = 4
    elif timestamps is not None:
        raise TrackerInputError(f"timestamps given but cmd = 0x{c:02X} has no timestamp bit")
    if n_ctrl:
        if controllers is not None:
            ctrl = check_int_array(controllers, "controllers", 0, 0xFF, shape=(n, n_ctrl))
            rows[:, col : col + n_ctrl] = ctrl >> 1
            m = min(n_ctrl, 7)
            rows[:, col + n_ctrl] = ((ctrl[:, :m] & 1) << (6 - np.arange(m))).sum(axis=1)
        col += n_ctrl + 1
    elif controllers is not None and np.asarray(controllers).size:
        raise TrackerInputError(f"controllers given but cmd = 0x{c:02X} reports none")
    if n_ang:
        rows[:, col : col + 2 * n_ang : 2] = ang >> 7
        rows[:, col + 1 : col + 2 * n_ang : 2] = ang & 0x7F
    return rows.tobytes()

