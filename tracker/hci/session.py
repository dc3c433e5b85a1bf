"""The HCI session: its start-up strings, and the host's side of the start-up handshake.

The host sends :data:`SYNC` until the device echoes it (the device is matching the host's baud
rate meanwhile), then :data:`BEGIN`, which the device answers with :data:`BEGIN_REPLY`.
:func:`handshake` does that on an open port, then asks for the device's identity strings,
field maxima and DH parameters (:mod:`tracker.hci.config`) and returns them with the
:class:`~tracker.arm.ArmModel` they describe. :data:`END` (or :data:`END_SHORT`) ends the
session; the device answers :data:`END_REPLY` and returns to baud detection.
"""

from __future__ import annotations

import dataclasses
import time
from collections.abc import Callable
from typing import Any, TypeVar

import serial

from tracker._errors import DisconnectedError, TrackerError
from tracker.arm import ArmModel
from tracker.hci.config import (
    ConfigCommand,
    config_reply_length,
    decode_ext_physical_params,
    decode_max_fields,
    decode_physical_params,
    decode_string_reply,
)

__all__ = [
    "BAUD_RATES",
    "BEGIN",
    "BEGIN_REPLY",
    "END",
    "END_REPLY",
    "END_SHORT",
    "SYNC",
    "handshake",
]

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

_PRODUCT_ID = BEGIN_REPLY.rstrip(b"\x00").decode("ascii")
_SYNC_TRY_NS = 50_000_000  # how long to wait for the echo of one SYNC before sending another
_IDENTITY = (
    (ConfigCommand.PRODUCT_NAME, "product_name"),
    (ConfigCommand.MODEL_NAME, "model"),
    (ConfigCommand.SERIAL_NUMBER, "serial_number"),
    (ConfigCommand.COMMENT, "comment"),
    (ConfigCommand.PARAM_FORMAT, "param_format"),
    (ConfigCommand.VERSION, "firmware_version"),
)

_T = TypeVar("_T")


def handshake(
    port: serial.Serial, arm: ArmModel, clock: Callable[[], int], timeout_s: float
) -> tuple[dict[str, Any], ArmModel]:
    """Run the HCI start-up sequence and read the device's configuration.

    Sends :data:`SYNC` until the device echoes it, then :data:`BEGIN` (expects
    :data:`BEGIN_REPLY`), then reads the identity strings, field maxima and DH parameters.

    Parameters
    ----------
    port : serial.Serial
        An open port with a short, non-zero read timeout: reads block until data arrive or
        the timeout passes.
    arm : ArmModel
        The model whose number of joints and home counts the device's parameters complete.
    clock : callable
        Monotonic clock in nanoseconds.
    timeout_s : float
        How long to wait for the sync echo, and for each reply.

    Returns
    -------
    info : dict
        ``product_id``, the identity strings (``product_name``, ``model``, ``serial_number``,
        ``comment``, ``param_format``, ``firmware_version``), ``pulses_per_rev`` and ``dh``.
    arm : ArmModel
        ``arm`` with the device's DH parameters and encoder resolutions.

    Raises
    ------
    DisconnectedError
        Nothing answered the sync within ``timeout_s``, or a reply timed out.
    TrackerError
        The device is not a MicroScribe, or a reply is malformed.
    """
    name = getattr(port, "name", port)
    reader = _ReplyReader(port, clock, timeout_s)
    port.reset_input_buffer()
    deadline = clock() + int(timeout_s * 1e9)
    got = b""
    while True:
        port.write(SYNC)
        t_try = clock() + _SYNC_TRY_NS
        while clock() < t_try:
            got += port.read(max(1, port.in_waiting))
            if SYNC in got:
                break
        if SYNC in got:
            break
        if clock() > deadline:
            raise DisconnectedError(f"{name}: no HCI device answered the "
                                    f"{SYNC.decode()} handshake within {timeout_s:g} s")
    # Drain further sync echoes (the device may have echoed several of our repeats).
    time.sleep(0.02)
    port.reset_input_buffer()
    port.write(BEGIN)
    ident = reader.until(b"\x00", "product ID after BEGIN")
    ident = ident[ident.rfind(SYNC) + len(SYNC):] if SYNC in ident else ident
    ident_s = ident.rstrip(b"\x00").decode("ascii", "replace")
    if not ident_s.endswith(_PRODUCT_ID):
        raise TrackerError(f"{name}: device identified as {ident_s!r}, "
                           f"not a MicroScribe ({_PRODUCT_ID!r})")
    info: dict[str, Any] = {"product_id": _PRODUCT_ID}
    for code, key in _IDENTITY:
        port.write(bytes([code]))
        got_code, text = _decode(decode_string_reply, reader.until(b"\x00", key), key)
        if got_code != code:
            raise TrackerError(f"{name}: asked for the {key} (0x{code:02X})"
                               f" but the device answered 0x{got_code:02X}")
        info[key] = text
    maxes = _decode(decode_max_fields,
                    reader.reply(ConfigCommand.GET_MAX_FIELDS, "field maxima"), "field maxima")
    info["pulses_per_rev"] = list(maxes.pulses_per_rev)
    alpha, a_in, d_in = _decode(
        decode_physical_params,
        reader.reply(ConfigCommand.GET_PHYSICAL_PARAMS, "physical parameters"),
        "physical parameters")
    beta = 0.0
    if "beta" in str(info.get("comment", "")).lower():
        what = "extended physical parameters"
        beta = _decode(decode_ext_physical_params,
                       reader.reply(ConfigCommand.GET_EXT_PHYSICAL_PARAMS, what), what)
    info["dh"] = {"alpha_deg": list(alpha), "a_in": list(a_in), "d_in": list(d_in),
                  "beta_deg": beta}
    n = arm.n_joints
    cpr = tuple(int(m) for m in maxes.pulses_per_rev[:n])
    new = dataclasses.replace(arm, name=f"device:{info.get('model', '')}",
                              alpha_deg=tuple(alpha), a_in=tuple(a_in), d_in=tuple(d_in),
                              beta_deg=beta, cpr=cpr)
    return info, new


def _decode(fn: Callable[[bytes], _T], data: bytes, what: str) -> _T:
    try:
        return fn(data)
    except ValueError as e:
        raise TrackerError(f"malformed {what} reply from the device: {e}") from e


class _ReplyReader:
    """Reads configuration replies with a deadline (config replies are 8-bit, unframed)."""

    def __init__(self, port: serial.Serial, clock: Callable[[], int], timeout_s: float):
        self.port, self.clock, self.timeout_ns = port, clock, int(timeout_s * 1e9)

    def _timed_out(self, what: str) -> DisconnectedError:
        return DisconnectedError(f"{getattr(self.port, 'name', self.port)}: timed out "
                                 f"reading the {what} reply")

    def reply(self, code: ConfigCommand, what: str) -> bytes:
        """Send the configuration command ``code`` and read its fixed-length reply."""
        length = config_reply_length(code)
        assert length is not None, f"0x{code:02X} has a string reply"
        self.port.write(bytes([code]))
        return self.exactly(length, what)

    def exactly(self, n: int, what: str) -> bytes:
        buf = b""
        deadline = self.clock() + self.timeout_ns
        while len(buf) < n:
            buf += self.port.read(n - len(buf))
            if len(buf) < n and self.clock() > deadline:
                raise self._timed_out(what)
        return buf

    def until(self, end: bytes, what: str) -> bytes:
        buf = b""
        deadline = self.clock() + self.timeout_ns
        while not buf.endswith(end):
            b = self.port.read(1)
            if b:
                buf += b
            elif self.clock() > deadline:
                raise self._timed_out(what)
        return buf
