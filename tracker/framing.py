"""Containers shared by the serial framings (``tracker.hci`` and ``tracker.stream``).

A parser turns bytes into :class:`Frames`, a batch of decoded frames held as arrays, and keeps
its running counts in :class:`ParseStats`. Values in a ``Frames`` batch are *raw*: counters and
timestamps as the wire carries them, before wrap-around is unwrapped (see ``tracker.unwrap``).
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

__all__ = ["Frames", "ParseStats"]


@dataclass(frozen=True)
class Frames:
    """A batch of decoded frames.

    Attributes
    ----------
    counts : (N, J) ndarray of int64
        Raw encoder counts, one column per joint, modulo the field width of the framing
        (2**14 for HCI, 2**16 for the stream frame).
    device_ticks : (N,) ndarray of int64
        Raw device timestamp in the framing's own ticks (HCI: 14-bit, ~1.111 ms; stream:
        32-bit microseconds), or -1 where the frame carries none.
    seq : (N,) ndarray of int64
        Raw sequence number (stream: 16-bit), or -1 where the framing has none (HCI).
    buttons : (N,) ndarray of int64
        Button bits (HCI); 0 for framings without buttons.
    offset : (N,) ndarray of int64
        Byte offset of each frame's first byte in the parser's whole input, counted from the
        first byte ever fed. Tests use it to match recovered frames to sent ones.
    """

    counts: np.ndarray
    device_ticks: np.ndarray
    seq: np.ndarray
    buttons: np.ndarray
    offset: np.ndarray

    def __post_init__(self) -> None:
        n = len(self.offset)
        for name in ("device_ticks", "seq", "buttons", "offset"):
            arr = getattr(self, name)
            if arr.shape != (n,):
                raise ValueError(f"Frames.{name} has shape {arr.shape}, expected ({n},)")
        if self.counts.ndim != 2 or self.counts.shape[0] != n:
            raise ValueError(f"Frames.counts has shape {self.counts.shape}, expected ({n}, J)")

    def __len__(self) -> int:
        return len(self.offset)

    @classmethod
    def empty(cls, n_joints: int) -> Frames:
        """A batch of no frames with ``n_joints`` count columns."""
        z = np.zeros(0, dtype=np.int64)
        return cls(np.zeros((0, n_joints), dtype=np.int64), z, z.copy(), z.copy(), z.copy())

    @classmethod
    def concat(cls, batches: list[Frames], n_joints: int) -> Frames:
        """Join batches in order; an empty list gives an empty batch."""
        batches = [b for b in batches if len(b)]
        if not batches:
            return cls.empty(n_joints)
        return cls(
            np.concatenate([b.counts for b in batches]),
            np.concatenate([b.device_ticks for b in batches]),
            np.concatenate([b.seq for b in batches]),
            np.concatenate([b.buttons for b in batches]),
            np.concatenate([b.offset for b in batches]),
        )


@dataclass
class ParseStats:
    """Running counts kept by a parser. Corruption is counted, never fatal.

    Attributes
    ----------
    bytes_in : int
        Bytes fed so far.
    frames_ok : int
        Frames decoded and returned.
    frames_bad : int
        Damaged frames detected: a stream frame whose sync word was found but whose CRC,
        version or length failed; an HCI packet cut short by the next marker byte, or one
        whose header was not among the expected ones.
    frames_lost : int
        Frames known to be missing from sequence-number gaps (stream framing only).
    bytes_discarded : int
        Bytes that belonged to no good frame (garbage, damaged frames, resync skips).
    resyncs : int
        Times the parser lost frame alignment and searched for the next frame start.
    """

    bytes_in: int = 0
    frames_ok: int = 0
    frames_bad: int = 0
    frames_lost: int = 0
    bytes_discarded: int = 0
    resyncs: int = 0
    extra: dict[str, int] = field(default_factory=dict)

    def as_dict(self) -> dict[str, int]:
        d = {
            "bytes_in": self.bytes_in,
            "frames_ok": self.frames_ok,
            "frames_bad": self.frames_bad,
            "frames_lost": self.frames_lost,
            "bytes_discarded": self.bytes_discarded,
            "resyncs": self.resyncs,
        }
        d.update(self.extra)
        return d
