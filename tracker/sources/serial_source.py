"""The serial source: a live arm over a serial transport, speaking HCI or the stream frame.

The source opens the port (a device path or any pyserial URL), runs the HCI handshake where the
protocol needs one, parses the bytes as they arrive, unwraps counters, sequence numbers and
device timestamps, and maps device time onto the host clock. A silence or a port error is a
:class:`~tracker.DisconnectedError`, or, with ``reconnect_s``, a reconnect.

Reading blocks in the port (pyserial's read with a short timeout): it wakes as soon as a byte
arrives, and it takes no CPU while the link is silent.
"""

from __future__ import annotations

import contextlib
import os
import time
from typing import Any

import numpy as np
import serial

from tracker import hci
from tracker._errors import DisconnectedError, PortError, SourceURLError, TrackerError
from tracker.arm import Rig
from tracker.framing import Frames
from tracker.samples import Samples
from tracker.sources.base import Clock, Source
from tracker.sources.clock import ClockMapper
from tracker.stream import StreamParser
from tracker.unwrap import CounterUnwrapper, SequenceUnwrapper, TimestampUnwrapper

__all__ = ["SerialSource"]

# HCI angles and timestamps are both 14-bit fields; the timestamp ticks at 900 Hz.
_HCI_BITS = hci.TIMESTAMP_MODULUS.bit_length() - 1
_HCI_TICK_HZ = int(hci.TIMESTAMP_HZ)
#: Longest a blocking read of the port waits before the source looks at its deadlines again.
_WAIT_S = 0.05


class SerialSource(Source):
    """A live arm over a serial transport, speaking HCI or the stream frame.

    Parameters
    ----------
    port_url : str
        A device path (``/dev/ttyUSB0``) or a pyserial URL (``loop://``, ``socket://...``).
    protocol : {"hci", "stream"}
    baud : int
    rig : tracker.arm.Rig, optional
        The arm model. For HCI the DH parameters and encoder resolutions are read from the
        device and replace those of this model (its home counts and head mount are kept).
        Default: :meth:`tracker.arm.Rig.default`.
    n_joints : int, optional
        Joints per frame (stream protocol); default the rig's.
    timeout_s : float
        Silence longer than this raises :class:`DisconnectedError` (or reconnects).
    reconnect_s : float
        After a disconnect, keep trying to reopen the port for this long (0: never).
    motion_delay_ms : int
        HCI: the minimum delay between motion-mode packets (0 = as fast as the link allows).
    clock : callable, optional
        Host monotonic clock in ns.
    port : serial.Serial, optional
        An already-open port object (for in-process transports such as ``loop://``). The
        source sets its read ``timeout`` (short, non-zero), as it does on a port it opens.
    """

    def __init__(
        self,
        port_url: str,
        *,
        protocol: str,
        baud: int | None = None,
        rig: Rig | None = None,
        n_joints: int | None = None,
        timeout_s: float = 2.0,
        reconnect_s: float = 0.0,
        motion_delay_ms: int = 0,
        rate_hz: float | None = None,
        clock: Clock | None = None,
        port: serial.Serial | None = None,
        url: str | None = None,
    ):
        if protocol not in ("hci", "stream"):
            raise SourceURLError(f"protocol must be 'hci' or 'stream', got {protocol!r}")
        if not timeout_s > 0:
            raise SourceURLError(f"timeout_s must be > 0, got {timeout_s}")
        if not reconnect_s >= 0:
            raise SourceURLError(f"reconnect_s must be >= 0, got {reconnect_s}")
        if not 0 <= motion_delay_ms <= 65535:
            raise SourceURLError(f"motion_delay_ms must be in [0, 65535], got {motion_delay_ms}")
        if baud is not None and baud <= 0:
            raise SourceURLError(f"baud must be positive, got {baud}")
        self.port_url = port_url
        self.protocol = protocol
        self.baud = int(baud or (115200 if protocol == "hci" else 2_000_000))
        self.rig = rig if rig is not None else Rig.default()
        self.timeout_s = float(timeout_s)
        self.reconnect_s = float(reconnect_s)
        self.motion_delay_ms = int(motion_delay_ms)
        self.clock = clock or time.monotonic_ns
        self.url = url or port_url
        self._own_port = port is None
        self._port: serial.Serial | None = port
        self._n = int(n_joints or self.rig.arm.n_joints)
        self._rate_given = bool(rate_hz)
        self.rate_hz = float(rate_hz) if rate_hz else 5000.0  # HCI: set from the link in _start
        self.device_info: dict[str, Any] = {}
        self.reconnects = 0
        self._stats_before: dict[str, int] = {}
        self._last_data_ns = self.clock()
        self._parser: StreamParser | hci.HciParser
        self._seq: SequenceUnwrapper | None
        if self._port is None:
            self._port = self._open()
        self._start(self._port)

    # -- port handling -------------------------------------------------------------------
    def _open(self) -> serial.Serial:
        is_url = "://" in self.port_url
        if not is_url and not os.path.exists(self.port_url):
            raise PortError(f"{self.port_url}: no such serial port")
        try:
            if is_url:
                port = serial.serial_for_url(self.port_url, baudrate=self.baud,
                                             timeout=_WAIT_S)
            else:
                port = serial.Serial(self.port_url, baudrate=self.baud, timeout=_WAIT_S,
                                     exclusive=True)
        except serial.SerialException as e:
            msg = str(e)
            if "lock" in msg.lower() or "busy" in msg.lower() or "Resource temporarily" in msg:
                raise PortError(f"{self.port_url}: port is busy (opened by another program)") from e
            raise PortError(f"{self.port_url}: cannot open serial port: {msg}") from e
        except (OSError, ValueError) as e:
            raise PortError(f"{self.port_url}: cannot open serial port: {e}") from e
        return port

    def _start(self, port: serial.Serial) -> None:
        _set_wait(port, _WAIT_S)
        if self.protocol == "stream":
            self._parser = StreamParser(n_counts=self._n)
            self._ts = TimestampUnwrapper(32, 1_000_000)
            self.timestamp_resolution_ns = 1000
            self._seq = SequenceUnwrapper(16)
            self._cnt = CounterUnwrapper(16, reference=self.rig.arm.home_counts[: self._n])
        else:
            info, arm = hci.handshake(port, self.rig.arm, self.clock, self.timeout_s)
            self.device_info = info
            if arm is not self.rig.arm:
                self.rig = Rig(arm=arm, mount=self.rig.mount, base_to_world=self.rig.base_to_world)
            self._n = self.rig.arm.n_joints
            cmd = hci.command_byte(self._n, 0, timestamp=True)
            if not self._rate_given:
                # Motion mode runs as fast as the link and the requested delay allow.
                link_hz = self.baud / (10 * hci.packet_length(cmd))
                self.rate_hz = (min(link_hz, 1000.0 / self.motion_delay_ms)
                                if self.motion_delay_ms else link_hz)
            port.write(hci.encode_report_motion(self.motion_delay_ms, cmd))
            self._parser = hci.HciParser(expect=cmd)
            self._ts = TimestampUnwrapper(_HCI_BITS, _HCI_TICK_HZ)
            self.timestamp_resolution_ns = 1_000_000_000 // _HCI_TICK_HZ
            self._seq = None
            self._k = 0
            self._cnt = CounterUnwrapper(_HCI_BITS,
                                         reference=self.rig.arm.home_counts[: self._n])
        self._clockmap = ClockMapper()
        self._last_data_ns = self.clock()

    def _reconnect(self, why: str) -> None:
        deadline = self.clock() + int(self.reconnect_s * 1e9)
        last_err: Exception | None = None
        self._close_port()
        while self.clock() < deadline:
            try:
                self._port = self._open()
                self._stats_before = self._merged_stats()
                self._start(self._port)
                self.reconnects += 1
                return
            except (PortError, DisconnectedError, TrackerError) as e:
                last_err = e
                time.sleep(0.05)
        raise DisconnectedError(f"{self.url}: {why}; reconnect failed within "
                                f"{self.reconnect_s:g} s ({last_err})")

    def _close_port(self) -> None:
        if self._port is not None and self._own_port:
            with contextlib.suppress(Exception):
                self._port.close()

    def close(self) -> None:
        if self._port is not None and self.protocol == "hci":
            with contextlib.suppress(Exception):  # a dead port may fail in any way
                self._port.write(hci.END_SHORT)  # the device returns to baud sync
        self._close_port()
        self._port = None
        self.exhausted = True

    # -- reading -------------------------------------------------------------------------
    def read(self, max_samples: int | None = None, timeout_s: float | None = None) -> Samples:
        if self._port is None:
            raise DisconnectedError(f"{self.url}: source is closed")
        wait_s = min(timeout_s or 0.0, _WAIT_S)
        deadline = self.clock() + int((timeout_s or 0) * 1e9)
        while True:
            port = self._port
            try:
                block = wait_s > 0 and self.clock() < deadline
                if block:
                    _set_wait(port, wait_s)
                data = _read_some(port, block)
            except (serial.SerialException, OSError) as e:
                if self.reconnect_s > 0:
                    self._reconnect(f"port error ({e})")
                    continue
                raise DisconnectedError(f"{self.url}: device disconnected ({e})") from e
            now = self.clock()
            if data:
                frames = self._parser.feed(data)
                if len(frames):
                    self._last_data_ns = now
                    return self._to_samples(frames, now)
            if now - self._last_data_ns > self.timeout_s * 1e9:
                if self.reconnect_s > 0:
                    self._reconnect(f"no data for {self.timeout_s:g} s")
                    continue
                raise DisconnectedError(f"{self.url}: no data from the device for "
                                        f"{self.timeout_s:g} s")
            if now >= deadline:
                return Samples.empty(self._n)

    def _to_samples(self, frames: Frames, recv_ns: int) -> Samples:
        n = len(frames)
        recv = np.full(n, recv_ns, dtype=np.int64)
        _, dev_ns = self._ts(frames.device_ticks, recv)
        if self._seq is not None:
            seq = self._seq(frames.seq)
        else:
            seq = np.arange(self._k, self._k + n, dtype=np.int64)
            self._k += n
        counts = self._cnt(frames.counts)
        t = self._clockmap(dev_ns, recv)
        return Samples(t, recv, dev_ns, seq, counts)

    def _merged_stats(self) -> dict[str, int]:
        d = dict(self._stats_before)
        for k, v in self._parser.stats.as_dict().items():
            d[k] = d.get(k, 0) + v
        return d

    @property
    def stats(self) -> dict[str, Any]:
        d: dict[str, Any] = dict(self._merged_stats())
        if self._seq is not None:
            d["frames_lost_seq"] = self._seq.lost
        d["reconnects"] = self.reconnects
        return d


def _set_wait(port: serial.Serial, wait_s: float) -> None:
    """Give ``port`` a read timeout of ``wait_s`` (reconfiguring it only on a change)."""
    if port.timeout != wait_s:
        port.timeout = wait_s


def _read_some(port: serial.Serial, block: bool) -> bytes:
    """The bytes ``port`` holds now. When it holds none and ``block`` is true, wait (up to the
    port's timeout) for the first byte to arrive, and take what arrived with it."""
    n = port.in_waiting
    if not n and not block:
        return b""
    data = port.read(max(1, n))
    if not n and data:
        n = port.in_waiting
        if n:
            data += port.read(n)
    return bytes(data)
