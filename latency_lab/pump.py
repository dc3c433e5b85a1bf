"""The live pose pump: tracker samples in, delayed eye poses out, for the session's renderer.

:class:`PosePump` is what happens to each batch of samples that a live tracker source
delivers, with no thread, clock or file of its own (the caller passes the times), so that it
can be tested by feeding it samples:

1. **Time base.** A source on the host's clock (a serial arm, whose device time is mapped to
   host time) is used as it is. A source on its own time base (synthetic motion, a replayed
   trace: samples released when due, the first at once) is shifted once, by the first
   batch's arrival. Samples at or before the newest one already taken are dropped (a
   reconnected source may repeat some).
2. **Forward kinematics.** The arm's counts become left and right eye positions (a pose
   source's samples, :class:`tracker.poses.PoseSamples`, carry them: nothing is computed).
3. **Delay line.** Once :meth:`PosePump.begin` is called (the renderer exists), the poses go
   through the delay line at the current interval's latency, and the delayed poses into the
   :class:`~renderer_sim.PoseBuffer` the renderer draws from.
4. **Trace capture.** Between :meth:`~PosePump.start_capture` and
   :meth:`~PosePump.stop_capture`, the samples of the interval (from its onset, not the
   inter-stimulus interval's) and their eye positions are kept for the interval's trace.

The pump also keeps when the last sample arrived, so that the presenter can tell a dropout
(:meth:`PosePump.silent_ns`).
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from renderer_sim import PoseBuffer
from tracker import DelayLine, Rig, Samples
from tracker.poses import PoseSamples, eye_positions

__all__ = ["Capture", "PosePump"]

#: A source whose first batch is stamped within this of its arrival is on the host's clock.
SAME_CLOCK_NS = 1_000_000_000


@dataclass(frozen=True)
class Capture:
    """The samples of one interval, on the session's time base, with their eye positions.

    Attributes
    ----------
    samples : tracker.Samples
    left_m, right_m : (N, 3) float64
        Eye positions in display coordinates, metres.
    """

    samples: Samples
    left_m: np.ndarray
    right_m: np.ndarray


class PosePump:
    """Tracker samples -> time base -> forward kinematics -> delay line -> pose buffer.

    Parameters
    ----------
    rig : tracker.Rig
        The arm whose counts the samples hold (a pose source's ``PoseRig``: the samples
        carry the eyes).
    max_latency_ns : int
        The largest latency the delay line can apply.

    Attributes
    ----------
    delay : tracker.DelayLine
    buffer : renderer_sim.PoseBuffer
        The delayed poses, once :meth:`begin` was called.
    last_t_ns : int
        Time of the newest sample taken, on the session's time base.
    last_rx_ns : int
        Host time at which the newest sample was taken; 0 before the first.
    on_poses : callable or None
        Called, once :meth:`begin` was called, with each batch's ``(t_ns, left_m, right_m,
        delayed, valid)``: its times, true eye positions (N, 3), the delay line's output
        (N, 6: left then right) and where that is valid (the session's ``--lsl-poses``
        outlet). It runs on the render thread: it must only queue.
    """

    on_poses: Callable[[np.ndarray, np.ndarray, np.ndarray, np.ndarray, np.ndarray],
                       object] | None = None

    def __init__(self, rig: Rig, *, max_latency_ns: int = 2_000_000_000):
        self.rig = rig
        # Linear: the delayed pose is that of time t - L exactly. Hold would take the sample
        # before it: on the 5 kHz grid an odd multiple of 0.1 ms then comes out 0.1 ms long.
        self.delay = DelayLine(6, 0, mode="linear", max_latency_ns=max_latency_ns)
        self.buffer = PoseBuffer()
        self.last_t_ns = -(2**62)
        self.last_rx_ns = 0
        self._offset_ns: int | None = None
        self._delaying = False
        self._capture: list[Capture] | None = None
        self._capture_from_ns = 0

    def begin(self) -> None:
        """Feed the delay line and the pose buffer from now on (before, only the time base
        and the arrival of samples are kept)."""
        self._delaying = True

    def feed(self, samples: Samples, t_read_ns: int, now_ns: int) -> int:
        """Take one batch, read from the source at host time ``t_read_ns`` and pumped at
        ``now_ns``; returns the number of samples taken."""
        t = np.asarray(samples.t_ns, np.int64)
        if t.size == 0:
            return 0
        if self._offset_ns is None:
            self._offset_ns = (0 if abs(int(t[-1]) - t_read_ns) < SAME_CLOCK_NS
                               else t_read_ns - int(t[-1]))
        t = t + self._offset_ns
        keep = t > self.last_t_ns
        s = samples
        if not keep.all():
            s, t = samples[keep], t[keep]
        if t.size == 0:
            return 0
        left, right = eye_positions(s, self.rig)
        self.last_t_ns = int(t[-1])
        self.last_rx_ns = now_ns
        if not self._delaying:
            return int(t.size)
        self.delay.push(t, np.hstack([left, right]))
        d = self.delay.query(t)
        v = d.valid
        if self.on_poses is not None:
            self.on_poses(t, left, right, d.pose, v)
        if v.any():
            self.buffer.push(t[v], d.pose[v, :3], d.pose[v, 3:], sample_t_ns=d.sample_t_ns[v])
        if self._capture is not None:
            r = t >= self._capture_from_ns  # the interval's own samples, not the ISI's
            if r.any():
                fields = (t[r], np.asarray(s.recv_t_ns)[r] + self._offset_ns,
                          np.asarray(s.device_t_ns)[r], np.asarray(s.seq)[r],
                          np.asarray(s.counts)[r])
                part = (PoseSamples(*fields, np.asarray(s.eyes)[r])
                        if isinstance(s, PoseSamples) else Samples(*fields))
                self._capture.append(Capture(part, left[r], right[r]))
        return int(t.size)

    def silent_ns(self, now_ns: int) -> int:
        """How long no sample has been taken, at host time ``now_ns``."""
        return now_ns - self.last_rx_ns

    def set_latency(self, latency_ns: int, *, now_ns: int) -> None:
        """Apply ``latency_ns`` to every sample after ``now_ns`` and after the newest taken."""
        self.delay.set_latency(latency_ns, from_t_ns=max(now_ns, self.last_t_ns + 1))

    def start_capture(self, from_ns: int) -> None:
        """Keep the samples from ``from_ns`` on (an interval's onset) for its trace."""
        self._capture = []
        self._capture_from_ns = from_ns

    def stop_capture(self) -> Capture | None:
        """The samples kept since :meth:`start_capture`, joined; None if there were none (or
        no capture was running)."""
        parts, self._capture = self._capture, None
        if not parts:
            return None
        n_joints = parts[0].samples.counts.shape[1]
        joined = (PoseSamples.concat([p.samples for p in parts])
                  if isinstance(parts[0].samples, PoseSamples)
                  else Samples.concat([p.samples for p in parts], n_joints))
        return Capture(joined,
                       np.concatenate([p.left_m for p in parts]),
                       np.concatenate([p.right_m for p in parts]))
