"""The synthetic source: encoder counts from a motion model, through inverse kinematics."""

from __future__ import annotations

import time

import numpy as np

from tracker._errors import TrackerInputError
from tracker.arm import Rig
from tracker.motion import Motion, eyes_from_head
from tracker.samples import Samples
from tracker.sources.base import Clock, Source

__all__ = ["SyntheticSource"]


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
        motion: Motion,
        rig: Rig,
        *,
        rate_hz: int = 5000,
        duration_s: float | None = None,
        realtime: bool = False,
        clock: Clock | None = None,
        chunk: int = 5000,
        url: str = "synthetic://",
    ):
        if not 1 <= rate_hz <= 1_000_000:
            raise TrackerInputError(f"rate_hz must be in [1, 1e6], got {rate_hz}")
        if duration_s is not None and not duration_s > 0:
            raise TrackerInputError(f"duration_s must be > 0, got {duration_s}")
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

    def sample_times(self, k0: int, n: int) -> np.ndarray:
        """Exact int64 times of samples ``k0 .. k0 + n - 1``."""
        k = np.arange(k0, k0 + n, dtype=np.int64)
        sec, rem = np.divmod(k, self.rate_hz)
        return sec * 1_000_000_000 + (rem * 1_000_000_000) // self.rate_hz

    def generate(self, k0: int, n: int) -> Samples:
        """Generate samples ``k0 .. k0 + n - 1`` (no pacing)."""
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

