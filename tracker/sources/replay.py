"""The replay source: samples from a recorded trace file, at once or at their recorded timing."""

from __future__ import annotations

import os
import time

import numpy as np

from tracker._errors import TrackerInputError
from tracker.poses import PoseSamples
from tracker.samples import Samples
from tracker.sources.base import Clock, Source
from tracker.trace import read_trace

__all__ = ["ReplaySource"]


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
        Accept a trace whose last line was cut off (dropping that line), or an XDF file cut
        off inside a chunk (dropping the samples after the cut).
    stream : str, optional
        For an XDF recording: the pose stream (default: its only one).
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
        stream: str | None = None,
    ):
        if not speed > 0:
            raise TrackerInputError(f"speed must be > 0, got {speed}")
        self.trace = read_trace(path, allow_truncated=allow_truncated, stream=stream)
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
            return PoseSamples.empty() if self.trace.is_pose_trace else Samples.empty(
                self.n_joints)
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

