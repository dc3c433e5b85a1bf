"""Latency injection: a delay line over a pose timeline, exact in integer nanoseconds.

At host time ``t`` the delay line yields the pose of time ``t - L``. With *sample-and-hold*
(the default, what a real host loop does) that is the newest sample taken at or before
``t - L``; with *linear* interpolation it is the pose interpolated between the two samples
that bracket ``t - L`` (held at the newest sample when ``t - L`` lies beyond it, never
extrapolated).

``L`` can be fixed, changed per interval with :meth:`DelayLine.set_latency` (a step schedule
in host time), and jittered: each query then draws its own ``L`` from a seeded generator.

Every query can be logged with both the true pose (the newest sample at ``t``) and the delayed
pose, with their sample times, so that the latency actually applied can be audited afterwards.

Memory stays bounded for sessions hours long: samples older than the largest latency that a
query can still ask for are dropped.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Literal

import numpy as np

from tracker._errors import TrackerInputError

__all__ = ["DelayLine", "Delayed"]


@dataclass(frozen=True)
class Delayed:
    """The result of a delay-line query, one row per query time.

    Attributes
    ----------
    t_ns : (M,) int64
        Host query times.
    latency_ns : (M,) int64
        Latency applied to each query.
    sample_t_ns : (M,) int64
        Time the delayed pose is of: the held sample's time, or for ``linear`` the time
        ``t - L`` interpolated at (the newest sample's where the pose is held beyond it);
        -1 where no sample existed yet.
    pose : (M, K) float64
        Delayed pose.
    true_t_ns : (M,) int64
        Time of the newest sample at or before ``t_ns``, -1 if none.
    true_pose : (M, K) float64
        The newest pose at ``t_ns`` (no latency).
    valid : (M,) bool
        False where ``t - L`` is earlier than the first sample still held (the pose is then
        the oldest sample, held backwards, and ``sample_t_ns`` is -1).
    """

    t_ns: np.ndarray
    latency_ns: np.ndarray
    sample_t_ns: np.ndarray
    pose: np.ndarray
    true_t_ns: np.ndarray
    true_pose: np.ndarray
    valid: np.ndarray

    def __len__(self) -> int:
        return self.t_ns.shape[0]

    @staticmethod
    def concat(parts: list[Delayed]) -> Delayed:
        if not parts:
            raise TrackerInputError("nothing to concatenate")
        return Delayed(*(np.concatenate([getattr(p, f) for p in parts]) for f in
                         ("t_ns", "latency_ns", "sample_t_ns", "pose", "true_t_ns",
                          "true_pose", "valid")))


class DelayLine:
    """A delay line over pose samples.

    Parameters
    ----------
    pose_dim : int
        Number of values per pose (e.g. 6 for left and right eye xyz).
    latency_ns : int
        Initial latency, ``>= 0``.
    mode : {"hold", "linear"}
        Sample-and-hold (a real host loop) or linear interpolation.
    jitter_ns : int
        Standard deviation (``normal``) or half-width (``uniform``) of per-query jitter added
        to the scheduled latency; 0 disables jitter. Jittered latencies are clipped at 0.
    jitter : {"normal", "uniform"}
    rng : numpy.random.Generator, optional
        Required when ``jitter_ns > 0`` (inject it; the delay line never uses global state).
    max_latency_ns : int, optional
        The largest latency (including jitter) that will be asked for; samples older than
        that behind the newest query are discarded. Default: 1 s.
    log : bool
        Keep every query result; fetch them with :meth:`drain_log`.
    """

    def __init__(
        self,
        pose_dim: int,
        latency_ns: int = 0,
        *,
        mode: Literal["hold", "linear"] = "hold",
        jitter_ns: int = 0,
        jitter: Literal["normal", "uniform"] = "normal",
        rng: np.random.Generator | None = None,
        max_latency_ns: int = 1_000_000_000,
        log: bool = False,
    ):
        if pose_dim < 1:
            raise TrackerInputError(f"pose_dim must be >= 1, got {pose_dim}")
        if mode not in ("hold", "linear"):
            raise TrackerInputError(f"mode must be 'hold' or 'linear', got {mode!r}")
        if jitter not in ("normal", "uniform"):
            raise TrackerInputError(f"jitter must be 'normal' or 'uniform', got {jitter!r}")
        if jitter_ns < 0:
            raise TrackerInputError(f"jitter_ns must be >= 0, got {jitter_ns}")
        if jitter_ns > 0 and rng is None:
            raise TrackerInputError("jitter_ns > 0 needs rng (a numpy.random.Generator)")
        if max_latency_ns < 0:
            raise TrackerInputError(f"max_latency_ns must be >= 0, got {max_latency_ns}")
        self.pose_dim = int(pose_dim)
        self.mode = mode
        self.jitter_ns = int(jitter_ns)
        self.jitter = jitter
        self.rng = rng
        self.max_latency_ns = int(max_latency_ns)
        self._t = np.zeros(0, dtype=np.int64)
        self._p = np.zeros((0, self.pose_dim), dtype=np.float64)
        # Latency schedule: steps (from_t_ns, latency_ns); the first applies from -inf.
        self._sched_t = np.array([np.iinfo(np.int64).min], dtype=np.int64)
        self._sched_l = np.array([self._check_latency(latency_ns)], dtype=np.int64)
        self._last_query: int | None = None
        self._log: list[Delayed] | None = [] if log else None

    def _check_latency(self, latency_ns: int) -> int:
        latency_ns = int(latency_ns)
        if latency_ns < 0:
            raise TrackerInputError(f"latency_ns must be >= 0, got {latency_ns}")
        if latency_ns > self.max_latency_ns:
            raise TrackerInputError(
                f"latency_ns {latency_ns} exceeds max_latency_ns {self.max_latency_ns}"
            )
        return latency_ns

    # -- input -------------------------------------------------------------------------
    def push(self, t_ns: np.ndarray, pose: np.ndarray) -> None:
        """Append samples; ``t_ns`` (N,) int64 strictly increasing, ``pose`` (N, pose_dim)."""
        t_ns = np.asarray(t_ns)
        if t_ns.dtype.kind not in "iu":
            raise TrackerInputError(f"t_ns must be integer nanoseconds, got dtype {t_ns.dtype}")
        t_ns = t_ns.astype(np.int64)
        pose = np.asarray(pose, dtype=np.float64)
        if pose.ndim != 2 or pose.shape != (t_ns.shape[0], self.pose_dim):
            raise TrackerInputError(
                f"pose must be ({t_ns.shape[0]}, {self.pose_dim}), got {pose.shape}")
        if t_ns.size == 0:
            return
        if np.any(np.diff(t_ns) <= 0) or (self._t.size and t_ns[0] <= self._t[-1]):
            raise TrackerInputError("sample times must strictly increase")
        if not np.isfinite(pose).all():
            raise TrackerInputError("poses must be finite")
        self._t = np.concatenate([self._t, t_ns])
        self._p = np.concatenate([self._p, pose])
        self._trim()

    def _trim(self) -> None:
        """Drop samples no query can reach any more (keep one before the horizon)."""
        if self._last_query is None or self._t.size < 4096:
            return
        horizon = self._last_query - self.max_latency_ns - 1
        k = int(np.searchsorted(self._t, horizon, side="right")) - 1
        if k > self._t.size // 2:
            self._t = self._t[k:].copy()
            self._p = self._p[k:].copy()

    # -- latency schedule -------------------------------------------------------------
    def set_latency(self, latency_ns: int, *, from_t_ns: int | None = None) -> None:
        """Apply ``latency_ns`` to queries at host times ``>= from_t_ns``.

        Without ``from_t_ns`` the new latency applies from just after the latest query, so
        it takes effect for the next one. Steps must be added in time order.
        """
        latency_ns = self._check_latency(latency_ns)
        if from_t_ns is None:
            from_t_ns = (self._last_query + 1) if self._last_query is not None else int(
                np.iinfo(np.int64).min)
        from_t_ns = int(from_t_ns)
        if from_t_ns < self._sched_t[-1]:
            raise TrackerInputError("latency steps must be added in time order")
        if from_t_ns == self._sched_t[-1]:
            self._sched_l[-1] = latency_ns
        else:
            self._sched_t = np.append(self._sched_t, np.int64(from_t_ns))
            self._sched_l = np.append(self._sched_l, np.int64(latency_ns))
        # Keep the schedule short: steps before the last query's step are never used again.
        if self._last_query is not None and self._sched_t.size > 64:
            k = int(np.searchsorted(self._sched_t, self._last_query, side="right")) - 1
            self._sched_t, self._sched_l = self._sched_t[k:], self._sched_l[k:]

    @property
    def latency_ns(self) -> int:
        """The latency of the newest schedule step."""
        return int(self._sched_l[-1])

    def scheduled_latency(self, t_ns: np.ndarray) -> np.ndarray:
        """The scheduled latency (without jitter) at host times ``t_ns``."""
        t_ns = np.asarray(t_ns, dtype=np.int64)
        i = np.searchsorted(self._sched_t, t_ns, side="right") - 1
        return self._sched_l[np.maximum(i, 0)]

    # -- output ------------------------------------------------------------------------
    def query(self, t_ns: np.ndarray | int) -> Delayed:
        """Delayed poses at host times ``t_ns`` (M,) int64, non-decreasing."""
        t_ns = np.atleast_1d(np.asarray(t_ns))
        if t_ns.dtype.kind not in "iu":
            raise TrackerInputError(f"t_ns must be integer nanoseconds, got dtype {t_ns.dtype}")
        t_ns = t_ns.astype(np.int64)
        if np.any(np.diff(t_ns) < 0) or (
            self._last_query is not None and t_ns.size and t_ns[0] < self._last_query
        ):
            raise TrackerInputError("query times must not decrease")
        if self._t.size == 0:
            raise TrackerInputError("the delay line holds no samples yet")
        lat = self.scheduled_latency(t_ns)
        if self.jitter_ns:
            assert self.rng is not None
            if self.jitter == "normal":
                j = np.rint(self.rng.normal(0.0, self.jitter_ns, t_ns.shape)).astype(np.int64)
            else:
                j = self.rng.integers(-self.jitter_ns, self.jitter_ns, t_ns.shape,
                                      endpoint=True, dtype=np.int64)
            lat = np.clip(lat + j, 0, self.max_latency_ns)
        target = t_ns - lat

        true_i = np.searchsorted(self._t, t_ns, side="right") - 1
        i = np.searchsorted(self._t, target, side="right") - 1
        valid = i >= 0
        ic = np.maximum(i, 0)
        sample_t = self._t[ic]
        if self.mode == "hold":
            pose = self._p[ic]
        else:
            j2 = np.minimum(ic + 1, self._t.size - 1)
            t0, t1 = self._t[ic], self._t[j2]
            span = t1 - t0
            # Integer numerator and denominator; one float division per query.
            num = np.where(valid & (span > 0), target - t0, 0)
            w = np.where(span > 0, num / np.where(span > 0, span, 1), 0.0)[:, None]
            pose = self._p[ic] * (1.0 - w) + self._p[j2] * w
            # The interpolated pose is that of time t - L itself (exact integer ns); held
            # beyond the newest sample, it is that sample's.
            sample_t = np.where(span > 0, target, sample_t)
        tic = np.maximum(true_i, 0)
        out = Delayed(
            t_ns=t_ns,
            latency_ns=lat,
            sample_t_ns=np.where(valid, sample_t, -1),
            pose=pose,
            true_t_ns=np.where(true_i >= 0, self._t[tic], -1),
            true_pose=self._p[tic],
            valid=valid,
        )
        if t_ns.size:
            self._last_query = int(t_ns[-1])
        if self._log is not None:
            self._log.append(out)
        self._trim()
        return out

    def drain_log(self) -> Delayed | None:
        """Return and clear the logged queries (None when logging is off or nothing logged)."""
        if not self._log:
            return None
        out = Delayed.concat(self._log)
        self._log.clear()
        return out

    @property
    def n_held(self) -> int:
        """Samples currently held (bounded for long sessions)."""
        return int(self._t.size)
