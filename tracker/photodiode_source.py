"""The photodiode sensor board read over pyserial: crossings and beats with arrival times.

:class:`PhotodiodeSource` opens the board by a device path (``/dev/ttyACM0``), any pyserial
URL (``loop://``, ``socket://host:port``, ``rfc2217://...``) or ``serial://DEVICE?baud=N``,
parses the frames of :mod:`tracker.photodiode` as they arrive, unwraps the board counter and
the sequence number, and stamps each frame with the host time its bytes arrived. A silence
longer than ``timeout_s`` (no beat either) or a port error is a
:class:`~tracker.DisconnectedError`.
"""

from __future__ import annotations

import contextlib
import os
import time
from dataclasses import dataclass
from typing import Any
from urllib.parse import parse_qsl, urlsplit

import numpy as np
import serial

from tracker._errors import DisconnectedError, PortError, SourceURLError
from tracker.photodiode import PhotodiodeParser
from tracker.sources.base import Clock
from tracker.unwrap import SequenceUnwrapper, TimestampUnwrapper

__all__ = ["PhotodiodeSource", "SensorEvents"]

_WAIT_S = 0.02


@dataclass(frozen=True)
class SensorEvents:
    """Decoded sensor frames with host arrival times.

    Attributes
    ----------
    kind : (N,) ndarray of int64
        :data:`~tracker.photodiode.BEAT`, ``RISING`` or ``FALLING``.
    seq : (N,) ndarray of int64
        Unwrapped sequence numbers.
    device_ns : (N,) ndarray of int64
        Unwrapped board counter, ns (µs resolution).
    recv_ns : (N,) ndarray of int64
        Host clock when the frame's bytes were read.
    level : (N,) ndarray of int64
    """

    kind: np.ndarray
    seq: np.ndarray
    device_ns: np.ndarray
    recv_ns: np.ndarray
    level: np.ndarray

    def __len__(self) -> int:
        return int(self.kind.size)

    @classmethod
    def empty(cls) -> SensorEvents:
        z = np.zeros(0, dtype=np.int64)
        return cls(z, z.copy(), z.copy(), z.copy(), z.copy())

    @classmethod
    def concat(cls, parts: list[SensorEvents]) -> SensorEvents:
        parts = [p for p in parts if len(p)]
        if not parts:
            return cls.empty()
        return cls(*(np.concatenate([getattr(p, f) for p in parts])
                     for f in ("kind", "seq", "device_ns", "recv_ns", "level")))


def _split_url(url: str) -> tuple[str, int | None]:
    """``serial://DEVICE?baud=N`` to (DEVICE, N); anything else unchanged."""
    if not url.startswith("serial://"):
        return url, None
    parts = urlsplit(url)
    q = dict(parse_qsl(parts.query, keep_blank_values=True))
    unknown = sorted(set(q) - {"baud"})
    if unknown:
        raise SourceURLError(f"{url}: unknown parameter {unknown[0]!r} of a sensor URL "
                             "(only baud)")
    baud = None
    if "baud" in q:
        try:
            baud = int(q["baud"])
        except ValueError:
            raise SourceURLError(f"{url}: baud must be an integer, got {q['baud']!r}") from None
    return parts.netloc + parts.path, baud


class PhotodiodeSource:
    """A photodiode sensor board on a serial link.

    Parameters
    ----------
    url : str
        A device path, a pyserial URL or ``serial://DEVICE?baud=N``.
    baud : int
        Link speed (default 115200; a pty ignores it).
    timeout_s : float
        A silence longer than this raises :class:`DisconnectedError`.
    clock : callable, optional
        Host monotonic clock in ns.
    port : serial.Serial, optional
        An already-open port (e.g. a shared ``loop://``).

    Raises
    ------
    PortError
        If the port does not exist or cannot be opened (the message names it).
    SourceURLError
        If a ``serial://`` URL is malformed.
    """

    def __init__(self, url: str, *, baud: int = 115200, timeout_s: float = 2.0,
                 clock: Clock | None = None, port: serial.Serial | None = None):
        if not timeout_s > 0:
            raise SourceURLError(f"timeout_s must be > 0, got {timeout_s}")
        self.url = url
        device, url_baud = _split_url(url)
        self.baud = int(url_baud or baud)
        if self.baud <= 0:
            raise SourceURLError(f"{url}: baud must be positive, got {self.baud}")
        self.timeout_s = float(timeout_s)
        self.clock = clock or time.monotonic_ns
        self._own = port is None
        self._port: serial.Serial | None = port if port is not None else self._open(device)
        self._port.timeout = _WAIT_S
        self.parser = PhotodiodeParser()
        self._ts = TimestampUnwrapper(32, 1_000_000)
        self._seq = SequenceUnwrapper(16)
        self._last_data_ns = self.clock()

    def _open(self, device: str) -> serial.Serial:
        is_url = "://" in device
        if not is_url and not os.path.exists(device):
            raise PortError(f"{self.url}: no such serial port (the photodiode sensor); check "
                            "--sensor")
        try:
            if is_url:
                return serial.serial_for_url(device, baudrate=self.baud, timeout=_WAIT_S)
            return serial.Serial(device, baudrate=self.baud, timeout=_WAIT_S, exclusive=True)
        except (serial.SerialException, OSError, ValueError) as e:
            msg = " ".join(str(e).split())
            raise PortError(f"{self.url}: cannot open the photodiode sensor: {msg}") from e

    def read(self, timeout_s: float = 0.0) -> SensorEvents:
        """Frames that arrived, waiting up to ``timeout_s`` for the first.

        Raises
        ------
        DisconnectedError
            If the port fails or stays silent longer than ``timeout_s`` of the source.
        """
        if self._port is None:
            raise DisconnectedError(f"{self.url}: the sensor source is closed")
        deadline = self.clock() + int(timeout_s * 1e9)
        while True:
            port = self._port
            try:
                n = port.in_waiting
                if n:
                    data = port.read(n)
                elif timeout_s > 0:
                    data = port.read(1)
                    if data and port.in_waiting:
                        data += port.read(port.in_waiting)
                else:
                    data = b""
            except (serial.SerialException, OSError) as e:
                raise DisconnectedError(f"{self.url}: the sensor disconnected ({e})") from e
            now = self.clock()
            if data:
                self._last_data_ns = now
                fr = self.parser.feed(data)
                if len(fr):
                    recv = np.full(len(fr), now, dtype=np.int64)
                    _, dev_ns = self._ts(fr.device_ticks, recv)
                    return SensorEvents(fr.kind, self._seq(fr.seq), dev_ns, recv, fr.level)
            elif now - self._last_data_ns > self.timeout_s * 1e9:
                raise DisconnectedError(f"{self.url}: no data from the photodiode sensor for "
                                        f"{self.timeout_s:g} s; is the board connected?")
            if now >= deadline:
                return SensorEvents.empty()

    @property
    def stats(self) -> dict[str, Any]:
        d: dict[str, Any] = dict(self.parser.stats.as_dict())
        d["frames_lost_seq"] = self._seq.lost
        return d

    def close(self) -> None:
        if self._port is not None and self._own:
            with contextlib.suppress(Exception):
                self._port.close()
        self._port = None

    def __enter__(self) -> PhotodiodeSource:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()
