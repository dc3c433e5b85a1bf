"""HCI configuration commands (bit 6 set) and the codecs of the device's replies to them.

A configuration reply starts with the command byte | 0x80 and carries plain 8-bit data, so it
is read by its known length (:func:`config_reply_length`), or up to the NUL of a string reply,
while no report stream runs; the table of commands is in the :mod:`tracker.hci` docstring.
Each ``encode_*`` builds what a device sends (an emulator) and each ``decode_*`` reads it (a
host); :func:`encode_report_motion` is the other way round, a host's request.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from enum import IntEnum
from typing import Any, NamedTuple

from tracker._checks import check_int, check_length
from tracker._errors import TrackerInputError
from tracker.hci.packets import CONFIG_BIT, TIMESTAMP_MODULUS, check_report_command

__all__ = [
    "CONFIG_ARG_LENGTHS",
    "ConfigCommand",
    "MaxFields",
    "config_reply_length",
    "decode_ext_physical_params",
    "decode_max_fields",
    "decode_physical_params",
    "decode_report_motion",
    "decode_string_reply",
    "encode_ext_physical_params",
    "encode_max_fields",
    "encode_physical_params",
    "encode_report_motion",
    "encode_string_reply",
]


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
CONFIG_ARG_LENGTHS: dict[int, int] = {
    ConfigCommand.SET_BAUD_RATE: 1,
    ConfigCommand.REPORT_MOTION: 24,
    ConfigCommand.INSERT_MARKER: 1,
}
"""Argument bytes that follow a configuration command from the host (the others take none)."""
_ANGLE_SCALE = 32768 / 180.0  # int16 units per degree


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
    c = check_int(code, name, 0, 0xFF)
    try:
        return int(ConfigCommand(c))
    except ValueError:
        raise TrackerInputError(
            f"{name} = 0x{c:02X} is not a known "
            "configuration command"
        ) from None


def _check_reply(data: object, code: int, length: int, what: str) -> bytes:
    try:
        raw = bytes(data)  # type: ignore[call-overload]
    except TypeError:
        raise TrackerInputError(f"{what} reply must be bytes, got {type(data).__name__}") from None
    if not raw:
        raise TrackerInputError(f"{what} reply is empty")
    if raw[0] != code:
        raise TrackerInputError(
            f"{what} reply starts with 0x{raw[0]:02X}, "
            f"expected echo 0x{code:02X}"
        )
    if len(raw) != length:
        raise TrackerInputError(f"{what} reply is {len(raw)} bytes, expected {length}")
    return raw


def _to_int16(value: float, name: str, scale: float) -> int:
    if not math.isfinite(value):
        raise TrackerInputError(f"{name} = {value!r} is not finite")
    v = round(value * scale)
    if not -32768 <= v <= 32767:
        raise TrackerInputError(
            f"{name} = {value!r} does not fit the int16 "
            f"field (scale {scale:g})"
        )
    return v


def _wrap_deg(value: object, name: str) -> float:
    try:
        v = float(value)  # type: ignore[arg-type]
    except (TypeError, ValueError):
        raise TrackerInputError(f"{name} must be a number, got {value!r}") from None
    if not math.isfinite(v):
        raise TrackerInputError(f"{name} = {value!r} is not finite")
    # Angles are circular: +180° is sent as -180°, the field's one end.
    w = (v + 180.0) % 360.0 - 180.0
    return -180.0 if round(w * _ANGLE_SCALE) >= 32768 else w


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
    for i, v in enumerate(check_length(alpha_deg, "alpha_deg", 6)):
        deg = _wrap_deg(v, f"alpha_deg[{i}]")
        out += _to_int16(deg, f"alpha_deg[{i}]", _ANGLE_SCALE).to_bytes(2, "big", signed=True)
    for name, vals in (("a_in", a_in), ("d_in", d_in)):
        for i, v in enumerate(check_length(vals, name, 6)):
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
        raise TrackerInputError(f"physical parameters count byte is {raw[1]}, expected 36")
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
        raise TrackerInputError(f"extended physical parameters count byte is {raw[1]}, expected 2")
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
    out = bytearray((ConfigCommand.GET_MAX_FIELDS, check_int(buttons, "buttons", 0, 0xFF)))
    out += check_int(timestamp, "timestamp", 0, 0xFFFF).to_bytes(2, "big")
    ctrl = check_length(controllers, "controllers", 8)
    out += bytes(check_int(v, f"controllers[{i}]", 0, 0xFF) for i, v in enumerate(ctrl))
    out.append(check_int(ad_extra, "ad_extra", 0, 0xFF))
    ang = check_length(angles, "angles", 6)
    for i, v in enumerate(ang):
        out += check_int(v, f"angles[{i}]", 0, 0xFFFF).to_bytes(2, "big")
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
        raise TrackerInputError(f"code = 0x{c:02X} is not a string command (0xC8..0xCE)")
    try:
        raw = text.encode("ascii")
    except (UnicodeEncodeError, AttributeError):
        raise TrackerInputError(f"text must be an ASCII str, got {text!r}") from None
    if b"\x00" in raw:
        raise TrackerInputError("text contains a NUL byte")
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
        raise TrackerInputError(f"string reply must be bytes, got {type(data).__name__}") from None
    if not raw:
        raise TrackerInputError("string reply is empty")
    if raw[0] not in _STRING_CODES:
        raise TrackerInputError(f"string reply starts with 0x{raw[0]:02X}, not a string command")
    nul = raw.find(b"\x00", 1)
    if nul < 0:
        raise TrackerInputError("string reply has no terminating NUL")
    if nul != len(raw) - 1:
        raise TrackerInputError(f"string reply has {len(raw) - 1 - nul} bytes after the NUL")
    try:
        text = raw[1:nul].decode("ascii")
    except UnicodeDecodeError:
        raise TrackerInputError("string reply text is not ASCII") from None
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
    out += check_int(min_delay_ticks, "min_delay_ticks", 0, 0xFFFF).to_bytes(2, "big")
    out.append(check_report_command(cmd))
    out.append(check_int(button_mask, "button_mask", 0, 0xFF))
    ct = check_length(controller_thresh, "controller_thresh", 8)
    out += bytes(check_int(v, f"controller_thresh[{i}]", 0, 0xFF) for i, v in enumerate(ct))
    at = check_length(angle_thresh, "angle_thresh", 6)
    for i, v in enumerate(at):
        out += check_int(v, f"angle_thresh[{i}]", 0, 0xFFFF).to_bytes(2, "big")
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
        raise TrackerInputError(
            "report motion args must be bytes, got "
            f"{type(args).__name__}"
        ) from None
    if len(raw) == 25 and raw[0] == ConfigCommand.REPORT_MOTION:
        raw = raw[1:]
    if len(raw) != 24:
        raise TrackerInputError(f"report motion args are {len(raw)} bytes, expected 24")
    if raw[2] & CONFIG_BIT:
        raise TrackerInputError(f"report motion cmd = 0x{raw[2]:02X} has the configuration bit set")
    return {
        "min_delay_ticks": int.from_bytes(raw[0:2], "big"),
        "cmd": raw[2],
        "button_mask": raw[3],
        "controller_thresh": tuple(raw[4:12]),
        "angle_thresh": tuple(
            int.from_bytes(raw[12 + 2 * i : 14 + 2 * i], "big") for i in range(6)
        ),
    }
