"""The batch of encoder samples that every tracker source yields."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

__all__ = ["Samples"]


@dataclass(frozen=True)
class Samples:
    """Encoder samples in time order, with wrap-around already unwrapped.

    Attributes
    ----------
    t_ns : (N,) ndarray of int64
        When the sample was taken, on the host's clock (ns). For synthetic and replayed streams
        this is the stream's own time; for a serial device it is the device timestamp mapped
        onto the host clock (see ``tracker.sources.ClockMapper``).
    recv_t_ns : (N,) ndarray of int64
        When the host received the sample (ns, host clock). Equal to ``t_ns`` for synthetic
        streams; ``recv_t_ns - t_ns`` is the transport latency.
    device_t_ns : (N,) ndarray of int64
        The device's own timestamp, unwrapped (ns), or ``t_ns`` where the device sends none.
    seq : (N,) ndarray of int64
        Unwrapped frame sequence number (a running sample index where the framing has none).
    counts : (N, J) ndarray of int64
        Unwrapped encoder counts per joint.
    """

    t_ns: np.ndarray
    recv_t_ns: np.ndarray
    device_t_ns: np.ndarray
    seq: np.ndarray
    counts: np.ndarray

    def __post_init__(self) -> None:
        n = self.t_ns.shape[0]
        for name in ("t_ns", "recv_t_ns", "device_t_ns", "seq"):
            a = getattr(self, name)
            if a.shape != (n,) or a.dtype != np.int64:
                raise ValueError(f"Samples.{name} must be ({n},) int64, got {a.shape} {a.dtype}")
        if self.counts.ndim != 2 or self.counts.shape[0] != n or self.counts.dtype != np.int64:
            raise ValueError(
                f"Samples.counts must be ({n}, J) int64, "
                f"got {self.counts.shape} {self.counts.dtype}"
            )

    def __len__(self) -> int:
        return self.t_ns.shape[0]

    @property
    def n_joints(self) -> int:
        return self.counts.shape[1]

    @classmethod
    def empty(cls, n_joints: int) -> Samples:
        z = np.zeros(0, dtype=np.int64)
        return cls(z, z.copy(), z.copy(), z.copy(), np.zeros((0, n_joints), dtype=np.int64))

    @classmethod
    def concat(cls, parts: list[Samples], n_joints: int) -> Samples:
        parts = [p for p in parts if len(p)]
        if not parts:
            return cls.empty(n_joints)
        return cls(
            *(np.concatenate([getattr(p, f) for p in parts]) for f in
              ("t_ns", "recv_t_ns", "device_t_ns", "seq", "counts"))
        )

    def __getitem__(self, idx: slice | np.ndarray) -> Samples:
        return Samples(
            self.t_ns[idx], self.recv_t_ns[idx], self.device_t_ns[idx], self.seq[idx],
            self.counts[idx],
        )
