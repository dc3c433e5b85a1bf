"""Tracker sources: one interface for synthetic, recorded and serial encoder streams, by URL.

URLs
----
``synthetic://MODEL?param=value&...``
    Generated motion (see :mod:`tracker.motion`): ``sway``, ``minjerk``, ``random`` or
    ``still``. The model's parameters go in the query with their units in their names, e.g.
    ``synthetic://sway?amplitude_m=0.15&freq_hz=0.5&rate_hz=5000&seed=1``. Common parameters:
    ``rate_hz`` (default 5000), ``duration_s`` (default: endless), ``seed``, ``ipd_m``,
    ``realtime`` (0/1: pace by the clock instead of as fast as possible). The head path is
    turned into joint angles by inverse kinematics and quantised to encoder counts, exactly as
    a real arm would report it.
``replay://PATH``
    A recorded trace (:mod:`tracker.trace`). ``realtime=1`` replays at the original timing
    (``speed`` scales it); the default is as fast as possible.
``serial://DEVICE?baud=...&protocol=hci|stream``
    A serial port, e.g. ``serial:///dev/ttyUSB0?baud=2000000&protocol=stream``. Any other
    pyserial URL works too (``loop://``, ``socket://host:port``, ``rfc2217://``, ``spy://``):
    the parameters of ours (``protocol``, ``baud``, ``n_joints``, ``timeout_s``,
    ``reconnect_s``, ``rate_hz``, ``motion_delay_ms``) are taken out and the rest is passed to
    pyserial.

Every source yields :class:`~tracker.samples.Samples` from ``read()``, with counts unwrapped
and time in int64 nanoseconds. ``rig`` gives the arm model that turns the counts into eye
positions.
"""

from __future__ import annotations

import contextlib
import dataclasses
import os
import time
from collections import deque
from collections.abc import Callable, Iterator
from typing import Any
from urllib.parse import parse_qsl, urlencode, urlsplit

import numpy as np

from tracker._errors import DisconnectedError, PortError, SourceURLError, TrackerError
from tracker.samples import Samples
from tracker.unwrap import CounterUnwrapper, SequenceUnwrapper, TimestampUnwrapper

__all__ = [
    "PYSERIAL_SCHEMES",
    "SCHEMES",
    "ClockMapper",
    "ReplaySource",
    "SerialSource",
    "Source",
    "SyntheticSource",
    "open_source",
    "parse_source_url",
]

Clock = Callable[[], int]

SCHEMES = ("synthetic", "replay", "serial")
#: pyserial's own URL handlers, accepted as transports for the serial source.
PYSERIAL_SCHEMES = ("loop", "socket", "rfc2217", "spy", "hwgrep", "alt", "cp2110")
_SERIAL_PARAMS = ("protocol", "baud", "n_joints", "timeout_s", "reconnect_s", "rate_hz",
                  "motion_delay_ms")


# --------------------------------------------------------------------------- URL parsing
def parse_source_url(url: str) -> tuple[str, str, dict[str, str]]:
    """Split a source URL into ``(scheme, target, params)``.

    Raises
    ------
    SourceURLError
        For an unknown scheme (the message lists the valid ones), a missing target or a
        repeated parameter.
    """
    if not isinstance(url, str) or not url:
        raise SourceURLError("empty tracker source URL")
    if "://" not in url:
        raise SourceURLError(
            f"{url!r} is not a source URL; use one of: {_scheme_list()} "
            "(a trace file is replay://PATH)"
        )
    parts = urlsplit(url)
    scheme = parts.scheme.lower()
    if scheme not in SCHEMES and scheme not in PYSERIAL_SCHEMES:
        raise SourceURLError(f"unknown source scheme {parts.scheme!r} in {url!r}; valid "
                             f"schemes: {_scheme_list()}")
    target = parts.netloc + parts.path
    pairs = parse_qsl(parts.query, keep_blank_values=True)
    params: dict[str, str] = {}
    for k, v in pairs:
        if k in params:
            raise SourceURLError(f"parameter {k!r} is given twice in {url!r}")
        params[k] = v
    if scheme in ("synthetic", "replay", "serial") and not target:
        raise SourceURLError(f"{url!r} names no {'model' if scheme == 'synthetic' else 'path'}")
    return scheme, target, params


def _scheme_list() -> str:
    return ", ".join(f"{s}://" for s in (*SCHEMES, *PYSERIAL_SCHEMES))


class _Params:
    """Typed access to URL query parameters, with errors that name the parameter."""

    def __init__(self, url: str, params: dict[str, str]):
        self.url = url
        self.params = dict(params)
        self.used: set[str] = set()

    def _raw(self, name: str) -> str | None:
        self.used.add(name)
        return self.params.get(name)

    def float(self, name: str, default: float | None) -> float | None:
        raw = self._raw(name)
        if raw is None:
            return default
        try:
            v = float(raw)
        except ValueError:
            raise SourceURLError(
                f"parameter {name}={raw!r} in {self.url!r} is not a number") from None
        if not np.isfinite(v):
            raise SourceURLError(f"parameter {name}={raw!r} in {self.url!r} must be finite")
        return v

    def int(self, name: str, default: int | None) -> int | None:
        raw = self._raw(name)
        if raw is None:
            return default
        try:
            return int(raw)
        except ValueError:
            raise SourceURLError(
                f"parameter {name}={raw!r} in {self.url!r} is not an integer") from None

    def bool(self, name: str, default: bool) -> bool:
        raw = self._raw(name)
        if raw is None:
            return default
        if raw.lower() in ("1", "true", "yes", "on"):
            return True
        if raw.lower() in ("0", "false", "no", "off"):
            return False
        raise SourceURLError(f"parameter {name}={raw!r} in {self.url!r} must be 0 or 1")

    def str(
        self, name: str, default: str | None, choices: tuple[str, ...] | None = None
    ) -> str | None:
        raw = self._raw(name)
        if raw is None:
            return default
        if choices is not None and raw not in choices:
            raise SourceURLError(f"parameter {name}={raw!r} in {self.url!r} must be one of "
                                 f"{', '.join(choices)}")
        return raw

    def check_unused(self, allowed_extra: tuple[str, ...] = ()) -> None:
        unknown = sorted(set(self.params) - self.used - set(allowed_extra))
        if unknown:
            valid = ", ".join(sorted(self.used | set(allowed_extra)))
            raise SourceURLError(f"unknown parameter {unknown[0]!r} in {self.url!r}; valid "
                                 f"parameters here: {valid}")


# --------------------------------------------------------------------------- base class
class Source:
    """The interface of every tracker source.

    Attributes
    ----------
    url : str
    rig : tracker.arm.Rig
        Turns counts into eye positions (``rig.eyes_from_counts``).
    rate_hz : float
        Nominal sample rate.
    n_joints : int
    exhausted : bool
        True once a finite source has yielded everything.
    """

    url: str
    rig: Any
    rate_hz: float
    exhausted: bool = False
    #: Resolution of the sample timestamps (0: exact, as for synthetic streams).
    timestamp_resolution_ns: int = 0

    @property
    def n_joints(self) -> int:
        return int(self.rig.arm.n_joints)

    def read(self, max_samples: int | None = None, timeout_s: float | None = None) -> Samples:
        """Return the samples available now (possibly none), up to ``max_samples``.

        ``timeout_s`` bounds how long to wait for at least one sample (live and paced
        sources); 0 polls.
        """
        raise NotImplementedError

    def read_all(self, chunk: int = 65536) -> Samples:
        """Everything a finite source yields, in one batch."""
        parts = []
        while not self.exhausted:
            parts.append(self.read(chunk))
        return Samples.concat(parts, self.n_joints)

    def __iter__(self) -> Iterator[Samples]:
        while not self.exhausted:
            s = self.read()
            if len(s):
                yield s

    @property
    def stats(self) -> dict[str, Any]:
        return {}

    def close(self) -> None:
        pass

    def __enter__(self) -> Source:
        return self

    def __exit__(self, *exc: Any) -> None:
        self.close()


# --------------------------------------------------------------------------- synthetic
class SyntheticSource(Source):
    """Encoder counts generated from a motion model through inverse kinematics.

    Parameters
    ----------
    motion : tracker.motion.Motion
    rig : tracker.arm.Rig
    rate_hz : int
        Samples per second; sample k is at ``k * 10**9 // rate_hz`` ns (exact).
    duration_s : float, optional
        Stop after this much stream time; endless without it.
    realtime : bool
        Release samples only when the clock reaches them (relative to the first read).
    clock : callable, optional
        Monotonic nanosecond clock (default ``time.monotonic_ns``); used only with realtime.
    chunk : int
        Samples generated per inverse-kinematics batch.
    url : str
    """

    def __init__(
        self,
        motion: Any,
        rig: Any,
        *,
        rate_hz: int = 5000,
        duration_s: float | None = None,
        realtime: bool = False,
        clock: Clock | None = None,
        chunk: int = 5000,
        url: str = "synthetic://",
    ):
        if not 1 <= rate_hz <= 1_000_000:
            raise ValueError(f"rate_hz must be in [1, 1e6], got {rate_hz}")
        if duration_s is not None and not duration_s > 0:
            raise ValueError(f"duration_s must be > 0, got {duration_s}")
        self.motion = motion
        self.rig = rig
        self.rate_hz = int(rate_hz)
        self.url = url
        self.realtime = realtime
        self.clock = clock or time.monotonic_ns
        self.chunk = int(chunk)
        self.n_total = None if duration_s is None else round(duration_s * self.rate_hz)
        self._k = 0
        self._t0: int | None = None
        self._q_last: np.ndarray | None = None
        self._buf: Samples | None = None

    def sample_times(self, k0: int, n: int) -> np.ndarray:
        """Exact int64 times of samples ``k0 .. k0 + n - 1``."""
        k = np.arange(k0, k0 + n, dtype=np.int64)
        sec, rem = np.divmod(k, self.rate_hz)
        return sec * 1_000_000_000 + (rem * 1_000_000_000) // self.rate_hz

    def generate(self, k0: int, n: int) -> Samples:
        """Generate samples ``k0 .. k0 + n - 1`` (no pacing)."""
        from tracker.motion import eyes_from_head

        t = self.sample_times(k0, n)
        centre, right = self.motion.head(t)
        left_eye, right_eye = eyes_from_head(centre, right, self.rig.mount.ipd_m)
        q0 = self._q_last if (self._q_last is not None and k0 == self._k) else None
        angles = self.rig.angles_from_eyes(left_eye, right_eye, q0=q0)
        counts = self.rig.arm.angles_to_counts(angles)
        if k0 == self._k:
            self._q_last = angles[-1].copy()
        seq = np.arange(k0, k0 + n, dtype=np.int64)
        return Samples(t, t.copy(), t.copy(), seq, counts)

    def read(self, max_samples: int | None = None, timeout_s: float | None = None) -> Samples:
        if self.exhausted:
            return Samples.empty(self.n_joints)
        n = self.chunk if max_samples is None else max(1, int(max_samples))
        if self.n_total is not None:
            n = min(n, self.n_total - self._k)
        if self.realtime:
            now = self.clock()
            if self._t0 is None:
                self._t0 = now
            due = self._due(now)
            if due <= self._k and timeout_s:
                deadline = now + int(timeout_s * 1e9)
                while due <= self._k and now < deadline:
                    time.sleep(min(0.0005, (deadline - now) / 1e9))
                    now = self.clock()
                    due = self._due(now)
            n = max(0, min(n, due - self._k))
        if n <= 0:
            return Samples.empty(self.n_joints)
        out = self.generate(self._k, n)
        self._k += n
        if self.n_total is not None and self._k >= self.n_total:
            self.exhausted = True
        return out

    def _due(self, now: int) -> int:
        """Index one past the last sample whose time has come."""
        assert self._t0 is not None
        elapsed = now - self._t0
        return int(elapsed * self.rate_hz // 1_000_000_000) + 1


# --------------------------------------------------------------------------- replay
class ReplaySource(Source):
    """Samples from a recorded trace file.

    Parameters
    ----------
    path : path-like
    realtime : bool
        Release samples at their recorded timing (scaled by ``speed``); default: at once.
    speed : float
        Playback speed factor for realtime replay.
    clock : callable, optional
    allow_truncated : bool
        Accept a trace whose last line was cut off (dropping that line).
    """

    def __init__(
        self,
        path: str | os.PathLike[str],
        *,
        realtime: bool = False,
        speed: float = 1.0,
        clock: Clock | None = None,
        allow_truncated: bool = False,
        url: str | None = None,
    ):
        from tracker.trace import read_trace

        if not speed > 0:
            raise ValueError(f"speed must be > 0, got {speed}")
        self.trace = read_trace(path, allow_truncated=allow_truncated)
        self.rig = self.trace.rig()
        self.timestamp_resolution_ns = int(self.trace.meta.get("timestamp_resolution_ns") or 0)
        self.rate_hz = self.trace.rate_hz
        self.url = url or f"replay://{path}"
        self.realtime = realtime
        self.speed = float(speed)
        self.clock = clock or time.monotonic_ns
        self._i = 0
        self._t0: int | None = None
        self.exhausted = len(self.trace.samples) == 0

    def read(self, max_samples: int | None = None, timeout_s: float | None = None) -> Samples:
        s = self.trace.samples
        if self.exhausted:
            return Samples.empty(self.n_joints)
        end = len(s) if max_samples is None else min(len(s), self._i + max(1, int(max_samples)))
        if self.realtime:
            now = self.clock()
            if self._t0 is None:
                self._t0 = now
            deadline = now + int((timeout_s or 0) * 1e9)
            while True:
                # Stream time reached so far, relative to the first sample.
                reached = s.t_ns[0] + int((now - self._t0) * self.speed)
                due = int(np.searchsorted(s.t_ns, reached, side="right"))
                if due > self._i or now >= deadline:
                    break
                time.sleep(0.0005)
                now = self.clock()
            end = min(end, due)
        out = s[self._i:end]
        self._i = max(self._i, end)
        if self._i >= len(s):
            self.exhausted = True
        return out


# --------------------------------------------------------------------------- clock mapping
class ClockMapper:
    """Maps device timestamps onto the host clock.

    The offset ``host - device`` of the frame that arrived fastest is the best estimate of the
    clocks' true offset plus the minimum transport delay. The mapper keeps the minimum of
    ``recv_t_ns - device_t_ns`` over a sliding window (so slow drift between the clocks is
    followed) and maps ``t_ns = device_t_ns + offset``, forced to increase strictly.

    Parameters
    ----------
    window_ns : int
        Length of the sliding window (default 10 s), kept as 1-s blocks.
    """

    def __init__(self, window_ns: int = 10_000_000_000, block_ns: int = 1_000_000_000):
        self.window_ns = int(window_ns)
        self.block_ns = int(block_ns)
        self._blocks: deque[tuple[int, int]] = deque()  # (block index, min offset)
        self._last_t: int | None = None

    def reset(self) -> None:
        self._blocks.clear()

    def __call__(self, device_t_ns: np.ndarray, recv_t_ns: np.ndarray) -> np.ndarray:
        device_t_ns = np.asarray(device_t_ns, dtype=np.int64)
        recv_t_ns = np.asarray(recv_t_ns, dtype=np.int64)
        if device_t_ns.size == 0:
            return device_t_ns.copy()
        off = recv_t_ns - device_t_ns
        blk = recv_t_ns // self.block_ns
        for b in np.unique(blk):
            m = int(off[blk == b].min())
            if self._blocks and self._blocks[-1][0] == b:
                self._blocks[-1] = (int(b), min(self._blocks[-1][1], m))
            else:
                self._blocks.append((int(b), m))
        newest = self._blocks[-1][0]
        nblk = max(1, self.window_ns // self.block_ns)
        while self._blocks and self._blocks[0][0] <= newest - nblk:
            self._blocks.popleft()
        offset = min(m for _, m in self._blocks)
        t = device_t_ns + offset
        # Never later than arrival, and strictly increasing.
        t = _strictly_increasing(np.minimum(t, recv_t_ns), self._last_t)
        self._last_t = int(t[-1])
        return t


def _strictly_increasing(t: np.ndarray, prev: int | None) -> np.ndarray:
    """Smallest strictly increasing sequence ``>= t`` that starts above ``prev``."""
    n = t.size
    idx = np.arange(n, dtype=np.int64)
    floor = t - idx
    if prev is not None:
        floor = np.maximum(floor, prev + 1)
    return np.maximum.accumulate(floor) + idx


# --------------------------------------------------------------------------- serial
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
    port : serial.SerialBase, optional
        An already-open port object (for in-process transports such as ``loop://``).
    """

    def __init__(
        self,
        port_url: str,
        *,
        protocol: str,
        baud: int | None = None,
        rig: Any = None,
        n_joints: int | None = None,
        timeout_s: float = 2.0,
        reconnect_s: float = 0.0,
        motion_delay_ms: int = 0,
        rate_hz: float | None = None,
        clock: Clock | None = None,
        port: Any = None,
        url: str | None = None,
    ):
        from tracker.arm import Rig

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
        self._port = port
        self._n = int(n_joints or self.rig.arm.n_joints)
        self._rate_given = bool(rate_hz)
        self.rate_hz = float(rate_hz) if rate_hz else 5000.0  # HCI: set from the link in _start
        self.device_info: dict[str, Any] = {}
        self.reconnects = 0
        self._stats_before: dict[str, int] = {}
        self._last_data_ns = self.clock()
        if self._port is None:
            self._port = self._open()
        self._start()

    # -- port handling -------------------------------------------------------------------
    def _open(self) -> Any:
        import serial

        is_url = "://" in self.port_url
        if not is_url and not os.path.exists(self.port_url):
            raise PortError(f"{self.port_url}: no such serial port")
        try:
            if is_url:
                port = serial.serial_for_url(self.port_url, baudrate=self.baud, timeout=0)
            else:
                port = serial.Serial(self.port_url, baudrate=self.baud, timeout=0,
                                     exclusive=True)
        except serial.SerialException as e:
            msg = str(e)
            if "lock" in msg.lower() or "busy" in msg.lower() or "Resource temporarily" in msg:
                raise PortError(f"{self.port_url}: port is busy (opened by another program)") from e
            raise PortError(f"{self.port_url}: cannot open serial port: {msg}") from e
        except (OSError, ValueError) as e:
            raise PortError(f"{self.port_url}: cannot open serial port: {e}") from e
        return port

    def _start(self) -> None:
        from tracker.arm import Rig

        if self.protocol == "stream":
            from tracker.stream import StreamParser

            self._parser: Any = StreamParser(n_counts=self._n)
            self._ts = TimestampUnwrapper(32, 1_000_000)
            self.timestamp_resolution_ns = 1000
            self._seq = SequenceUnwrapper(16)
            self._cnt = CounterUnwrapper(16, reference=self.rig.arm.home_counts[: self._n])
        else:
            from tracker import hci

            info, arm = _hci_connect(self._port, self.rig.arm, self.clock, self.timeout_s)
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
            self._port.write(hci.encode_report_motion(self.motion_delay_ms, cmd))
            self._parser = hci.HciParser(expect=cmd)
            self._ts = TimestampUnwrapper(14, 900)
            self.timestamp_resolution_ns = 1_000_000_000 // 900
            self._seq = None
            self._k = 0
            self._cnt = CounterUnwrapper(14, reference=self.rig.arm.home_counts[: self._n])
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
                self._start()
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
                self._port.write(b"E")  # end the session; the device returns to baud sync
        self._close_port()
        self._port = None
        self.exhausted = True

    # -- reading -------------------------------------------------------------------------
    def read(self, max_samples: int | None = None, timeout_s: float | None = None) -> Samples:
        import serial

        if self._port is None:
            raise DisconnectedError(f"{self.url}: source is closed")
        deadline = self.clock() + int((timeout_s or 0) * 1e9)
        while True:
            try:
                data = self._port.read(self._port.in_waiting or 1)  # the port never blocks
            except (serial.SerialException, OSError) as e:
                if self.reconnect_s > 0:
                    self._reconnect(f"port error ({e})")
                    continue
                raise DisconnectedError(f"{self.url}: device disconnected ({e})") from e
            now = self.clock()
            if data:
                frames = self._parser.feed(bytes(data))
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
            time.sleep(0.0002)

    def _to_samples(self, frames: Any, recv_ns: int) -> Samples:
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


def _hci_connect(port: Any, arm: Any, clock: Clock, timeout_s: float) -> tuple[dict, Any]:
    """Run the HCI start-up sequence and read the device's configuration.

    Sends "IMMC" until the device echoes it, then "BEGIN" (expects "MSCR" and a NUL), then
    reads the identity strings, field maxima and DH parameters. Returns the identity dict and
    an :class:`ArmModel` built from the device's parameters (or ``arm`` itself when they agree).
    """
    from tracker import hci

    reader = _ReplyReader(port, clock, timeout_s)
    port.reset_input_buffer()
    deadline = clock() + int(timeout_s * 1e9)
    got = b""
    while True:
        port.write(b"IMMC")
        t_try = clock() + 50_000_000
        while clock() < t_try:
            got += port.read(port.in_waiting or 1)
            if b"IMMC" in got:
                break
            time.sleep(0.001)
        if b"IMMC" in got:
            break
        if clock() > deadline:
            raise DisconnectedError(f"{getattr(port, 'name', port)}: no HCI device answered "
                                    f"the IMMC handshake within {timeout_s:g} s")
    # Drain further IMMC echoes (the device may have echoed several of our repeats).
    time.sleep(0.02)
    port.reset_input_buffer()
    port.write(b"BEGIN")
    ident = reader.until(b"\x00", "product ID after BEGIN")
    ident = ident[ident.rfind(b"IMMC") + 4:] if b"IMMC" in ident else ident
    ident_s = ident.rstrip(b"\x00").decode("ascii", "replace")
    if not ident_s.endswith("MSCR"):
        raise TrackerError(f"{getattr(port, 'name', port)}: device identified as {ident_s!r}, "
                           "not a MicroScribe ('MSCR')")
    info: dict[str, Any] = {"product_id": "MSCR"}
    cc = hci.ConfigCommand
    for code, key in ((cc.PRODUCT_NAME, "product_name"), (cc.MODEL_NAME, "model"),
                      (cc.SERIAL_NUMBER, "serial_number"), (cc.COMMENT, "comment"),
                      (cc.PARAM_FORMAT, "param_format"), (cc.VERSION, "firmware_version")):
        port.write(bytes([code]))
        got_code, text = _decode(hci.decode_string_reply, reader.until(b"\x00", key), key)
        if got_code != code:
            raise TrackerError(f"{getattr(port, 'name', port)}: asked for the {key} (0x{code:02X})"
                               f" but the device answered 0x{got_code:02X}")
        info[key] = text
    port.write(bytes([cc.GET_MAX_FIELDS]))
    maxes = _decode(hci.decode_max_fields,
                    reader.exactly(hci.config_reply_length(cc.GET_MAX_FIELDS), "field maxima"),
                    "field maxima")
    info["pulses_per_rev"] = list(maxes.pulses_per_rev)
    port.write(bytes([cc.GET_PHYSICAL_PARAMS]))
    alpha, a_in, d_in = _decode(
        hci.decode_physical_params,
        reader.exactly(hci.config_reply_length(cc.GET_PHYSICAL_PARAMS), "physical parameters"),
        "physical parameters")
    beta = 0.0
    if "beta" in str(info.get("comment", "")).lower():
        port.write(bytes([cc.GET_EXT_PHYSICAL_PARAMS]))
        beta = _decode(hci.decode_ext_physical_params,
                       reader.exactly(hci.config_reply_length(cc.GET_EXT_PHYSICAL_PARAMS),
                                      "extended physical parameters"),
                       "extended physical parameters")
    info["dh"] = {"alpha_deg": list(alpha), "a_in": list(a_in), "d_in": list(d_in),
                  "beta_deg": beta}
    n = arm.n_joints
    cpr = tuple(int(m) for m in maxes.pulses_per_rev[:n])
    new = dataclasses.replace(arm, name=f"device:{info.get('model', '')}",
                              alpha_deg=tuple(alpha), a_in=tuple(a_in), d_in=tuple(d_in),
                              beta_deg=beta, cpr=cpr)
    return info, new


def _decode(fn: Callable[[bytes], Any], data: bytes, what: str) -> Any:
    try:
        return fn(data)
    except ValueError as e:
        raise TrackerError(f"malformed {what} reply from the device: {e}") from e


class _ReplyReader:
    """Reads configuration replies with a deadline (config replies are 8-bit, unframed)."""

    def __init__(self, port: Any, clock: Clock, timeout_s: float):
        self.port, self.clock, self.timeout_ns = port, clock, int(timeout_s * 1e9)

    def exactly(self, n: int, what: str) -> bytes:
        buf = b""
        deadline = self.clock() + self.timeout_ns
        while len(buf) < n:
            buf += self.port.read(n - len(buf))
            if len(buf) < n:
                if self.clock() > deadline:
                    raise DisconnectedError(f"{getattr(self.port, 'name', self.port)}: timed "
                                            f"out reading the {what} reply")
                time.sleep(0.0005)
        return buf

    def until(self, end: bytes, what: str) -> bytes:
        buf = b""
        deadline = self.clock() + self.timeout_ns
        while not buf.endswith(end):
            b = self.port.read(1)
            if b:
                buf += b
            elif self.clock() > deadline:
                raise DisconnectedError(f"{getattr(self.port, 'name', self.port)}: timed out "
                                        f"reading the {what} reply")
            else:
                time.sleep(0.0005)
        return buf


# --------------------------------------------------------------------------- factory
def open_source(
    url: str,
    *,
    rig: Any = None,
    clock: Clock | None = None,
    realtime: bool | None = None,
) -> Source:
    """Open a tracker source by URL (see the module docstring for the URL forms).

    Parameters
    ----------
    url : str
    rig : tracker.arm.Rig, optional
        Arm rig for synthetic and serial sources (default :meth:`tracker.arm.Rig.default`);
        a replayed trace carries its own.
    clock : callable, optional
        Host monotonic clock in ns (default ``time.monotonic_ns``).
    realtime : bool, optional
        Override the URL's ``realtime`` parameter (synthetic and replay).

    Raises
    ------
    SourceURLError
        Malformed URL, unknown scheme, unknown or bad parameter.
    TraceFormatError
        A replayed trace is malformed.
    PortError
        A serial port is missing or busy.
    """
    from tracker.arm import Rig
    from tracker.motion import MOTION_MODELS

    scheme, target, params = parse_source_url(url)
    q = _Params(url, params)
    if scheme == "synthetic":
        model = MOTION_MODELS.get(target)
        if model is None:
            raise SourceURLError(f"unknown motion model {target!r} in {url!r}; valid models: "
                                 f"{', '.join(MOTION_MODELS)}")
        rate = q.int("rate_hz", 5000)
        duration = q.float("duration_s", None)
        rt = q.bool("realtime", False) if realtime is None else realtime
        q.used.add("realtime")
        ipd = q.float("ipd_m", None)
        kwargs: dict[str, Any] = {}
        for f in dataclasses.fields(model):
            if f.name in params:
                if f.type in ("bool", bool):
                    kwargs[f.name] = q.bool(f.name, True)
                elif f.type in ("int", int):
                    kwargs[f.name] = q.int(f.name, None)
                else:
                    kwargs[f.name] = q.float(f.name, None)
        seed = q.int("seed", None)
        if seed is not None and "seed" in {f.name for f in dataclasses.fields(model)}:
            kwargs["seed"] = seed
        q.check_unused()
        try:
            motion = model(**kwargs)
        except ValueError as e:
            raise SourceURLError(f"{url!r}: {e}") from None
        base = rig if rig is not None else Rig.default()
        if ipd is not None:
            try:
                base = dataclasses.replace(base, mount=dataclasses.replace(base.mount, ipd_m=ipd))
            except ValueError as e:
                raise SourceURLError(f"{url!r}: {e}") from None
        try:
            return SyntheticSource(motion, base, rate_hz=rate, duration_s=duration,
                                   realtime=rt, clock=clock, url=url)
        except ValueError as e:
            raise SourceURLError(f"{url!r}: {e}") from None
    if scheme == "replay":
        rt = q.bool("realtime", False) if realtime is None else realtime
        q.used.add("realtime")
        speed = q.float("speed", 1.0)
        allow_trunc = q.bool("allow_truncated", False)
        q.check_unused()
        if not speed > 0:
            raise SourceURLError(f"parameter speed={speed} in {url!r} must be > 0")
        return ReplaySource(target, realtime=rt, speed=speed, clock=clock,
                            allow_truncated=allow_trunc, url=url)

    # serial:// and pyserial URLs
    protocol = q.str("protocol", None, ("hci", "stream"))
    if protocol is None:
        raise SourceURLError(f"{url!r} needs protocol=hci or protocol=stream")
    baud = q.int("baud", None)
    if baud is not None and baud <= 0:
        raise SourceURLError(f"parameter baud={baud} in {url!r} must be positive")
    n_joints = q.int("n_joints", None)
    timeout_s = q.float("timeout_s", 2.0)
    reconnect_s = q.float("reconnect_s", 0.0)
    rate_hz = q.float("rate_hz", None)
    delay_ms = q.int("motion_delay_ms", 0)
    if scheme == "serial":
        q.check_unused()
        port_url = target
    else:
        rest = {k: v for k, v in params.items() if k not in _SERIAL_PARAMS}
        parts = urlsplit(url)
        port_url = f"{parts.scheme}://{parts.netloc}{parts.path}"
        if rest:
            port_url += "?" + urlencode(rest)
    return SerialSource(port_url, protocol=protocol, baud=baud, rig=rig, n_joints=n_joints,
                        timeout_s=timeout_s, reconnect_s=reconnect_s,
                        motion_delay_ms=delay_ms, rate_hz=rate_hz, clock=clock, url=url)
