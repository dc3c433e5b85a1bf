"""The interface every tracker source implements, and the clock type sources are given."""

from __future__ import annotations

from collections.abc import Callable, Iterator
from typing import Any

from tracker.arm import Rig
from tracker.poses import PoseSamples, is_pose_rig
from tracker.samples import Samples

__all__ = ["Clock", "Source"]

Clock = Callable[[], int]
"""A monotonic clock in integer nanoseconds, such as ``time.monotonic_ns``."""


class Source:
    """The interface of every tracker source.

    Attributes
    ----------
    url : str
    rig : tracker.arm.Rig
        Turns counts into eye positions (``rig.eyes_from_counts``); a pose source's is a
        :class:`~tracker.poses.PoseRig` and its samples are :class:`~tracker.poses.PoseSamples`
        carrying the eyes (:func:`tracker.eye_positions` takes either).
    rate_hz : float
        Nominal sample rate.
    n_joints : int
    exhausted : bool
        True once a finite source has yielded everything.
    """

    url: str
    rig: Rig
    rate_hz: float
    exhausted: bool = False
    #: Resolution of the sample timestamps (0: exact, as for synthetic streams).
    timestamp_resolution_ns: int = 0

    @property
    def n_joints(self) -> int:
        return 0 if is_pose_rig(self.rig) else int(self.rig.arm.n_joints)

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
        if is_pose_rig(self.rig):
            return PoseSamples.concat(parts)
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

