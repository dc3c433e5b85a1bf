"""A photodiode sensor board that watches a patch of the real X screen, with a lag added.

:class:`SensorEmulator` polls the mean brightness of a screen region
(:class:`tracker._xscreen.ScreenRegion`, ``XGetImage`` of the root window) as fast as it can
(a few kHz here), and answers as the board of :mod:`tracker.photodiode` would: when the
brightness crosses the threshold it sends a rising or falling crossing, and every
``beat_ms`` a beat. The emulated light reaches the sensor ``lag_ms`` after it reached the
screen: a crossing seen at host time ``t`` is stamped ``t + lag`` on the board's counter and
sent then, as a real board sends a crossing the moment it happens. The board's counter runs
from 0 µs at the start, ``drift_ppm`` fast, and wraps at 2**32 µs.

Transports are those of :mod:`tracker.emulator` (a pty of its own, or any pyserial URL); the
clock and the sleep are injected, and so is the screen (anything with ``mean() -> float``).
"""

from __future__ import annotations

import time
from collections import deque
from collections.abc import Callable
from dataclasses import dataclass
from typing import Protocol

from tracker._errors import TrackerInputError
from tracker.photodiode import BEAT, FALLING, RISING, encode_sensor_frame

__all__ = ["SensorEmulator", "SensorEmulatorStats"]

_T_MOD = 1 << 32
_SEQ_MOD = 1 << 16


class _Screen(Protocol):
    def mean(self) -> float: ...


class _Port(Protocol):
    def write(self, data: bytes) -> int: ...


@dataclass
class SensorEmulatorStats:
    """What the emulated board did."""

    polls: int = 0
    crossings_sent: int = 0
    beats_sent: int = 0
    bytes_sent: int = 0
    seconds: float = 0.0

    def as_dict(self) -> dict[str, float | int]:
        d: dict[str, float | int] = dict(self.__dict__)
        d["poll_hz"] = self.polls / self.seconds if self.seconds > 0 else 0.0
        return d


class SensorEmulator:
    """A photodiode board watching ``screen``, speaking the sensor frame on ``port``.

    Parameters
    ----------
    port : object with ``write(bytes) -> int``
    screen : object with ``mean() -> float``
        Brightness 0..255 of the patch the sensor covers.
    lag_ms : float
        Added between the screen changing and the board's crossing (>= 0).
    threshold : float
        Brightness (0..255) whose crossing the board reports; default 128.
    beat_ms : float
        Interval of the clock beats; default 10 ms.
    duration_s : float, optional
        Stop after this long (default: run until interrupted).
    drift_ppm : float
        The board counter's rate error (> 0: fast), for testing the host's drift fit.
    poll_s : float
        Pause between polls (default 0.1 ms; each poll itself takes tens of µs).
    clock, sleep : callables
        Monotonic ns clock, and a sleep in seconds.
    """

    def __init__(self, port: _Port, screen: _Screen, *, lag_ms: float, threshold: float = 128.0,
                 beat_ms: float = 10.0, duration_s: float | None = None,
                 drift_ppm: float = 0.0, poll_s: float = 0.0001,
                 clock: Callable[[], int] = time.monotonic_ns,
                 sleep: Callable[[float], None] = time.sleep):
        if not lag_ms >= 0:
            raise TrackerInputError(f"lag_ms must be >= 0, got {lag_ms}")
        if not 0 < threshold < 255:
            raise TrackerInputError(f"threshold must be in (0, 255), got {threshold}")
        if not beat_ms > 0:
            raise TrackerInputError(f"beat_ms must be positive, got {beat_ms}")
        if duration_s is not None and not duration_s > 0:
            raise TrackerInputError(f"duration_s must be positive, got {duration_s}")
        if not -1000 <= drift_ppm <= 1000:
            raise TrackerInputError(f"drift_ppm must be in [-1000, 1000], got {drift_ppm}")
        self.port, self.screen = port, screen
        self.lag_ns = round(lag_ms * 1e6)
        self.threshold = float(threshold)
        self.beat_ns = round(beat_ms * 1e6)
        self.duration_ns = None if duration_s is None else round(duration_s * 1e9)
        self.rate = 1.0 + drift_ppm * 1e-6
        self.poll_s = float(poll_s)
        self.clock, self.sleep = clock, sleep
        self.stats = SensorEmulatorStats()
        self._seq = 0
        self._t0 = 0

    def _counter_us(self, host_ns: int) -> int:
        return int((host_ns - self._t0) * self.rate) // 1000 % _T_MOD

    def _send(self, kind: int, host_ns: int, level: float) -> None:
        frame = encode_sensor_frame(kind, self._seq, self._counter_us(host_ns),
                                    min(0xFFFF, max(0, round(level * 257))))
        self._seq = (self._seq + 1) % _SEQ_MOD
        self.stats.bytes_sent += self.port.write(frame)

    def run(self) -> SensorEmulatorStats:
        """Poll and answer until the duration ends (or the caller interrupts)."""
        st = self.stats
        self._t0 = t0 = self.clock()
        level = self.screen.mean()
        lit = level >= self.threshold
        pending: deque[tuple[int, int, float]] = deque()  # (due host ns, kind, level)
        next_beat = t0
        try:
            while True:
                t_a = self.clock()
                if self.duration_ns is not None and t_a - t0 >= self.duration_ns:
                    break
                level = self.screen.mean()
                t_seen = (t_a + self.clock()) // 2
                st.polls += 1
                now_lit = level >= self.threshold
                if now_lit != lit:
                    lit = now_lit
                    pending.append((t_seen + self.lag_ns, RISING if lit else FALLING, level))
                now = self.clock()
                while pending and pending[0][0] <= now:
                    due, kind, lv = pending.popleft()
                    self._send(kind, due, lv)
                    st.crossings_sent += 1
                if now >= next_beat:
                    self._send(BEAT, now, level)
                    st.beats_sent += 1
                    next_beat = max(next_beat + self.beat_ns, now)
                if self.poll_s > 0:
                    self.sleep(self.poll_s)
        finally:
            st.seconds = (self.clock() - t0) / 1e9
        return st
