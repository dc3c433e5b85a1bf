"""Pose sources: trackers that report poses, not arm encoder counts.

An arm source's samples hold counts, and its :class:`~tracker.arm.Rig` turns them into eye
positions by forward kinematics. A pose source (an LSL stream from an optical tracker or a
headset, an XDF recording, a trace recorded from either) measures the poses itself, so its
samples carry the eye positions directly and the forward kinematics is skipped:

* :class:`PoseSamples` is :class:`~tracker.Samples` with ``eyes`` (N, 6): left eye x, y, z,
  then right eye x, y, z, metres, display coordinates. Its ``counts`` are (N, 0).
* :class:`PoseRig` is the rig of a pose source: it has no counts to turn into poses (its
  ``mount.ipd_m`` is the interpupillary distance used to place the eyes about a head pose).
  A :class:`~tracker.TraceWriter` given one writes a trace with no ``count_*`` columns.
* :func:`eye_positions` is the one way from a batch of samples to eye positions: the
  samples' own eyes where they carry them, else the rig's forward kinematics.
* :func:`eyes_from_layout` turns a tracker's channels (a head pose as position and
  quaternion, a 4x4 matrix, or the two eye positions) into eye positions.

Head frame: ``x`` from the left eye to the right eye, ``y`` up, ``z`` backwards (out of the
back of the head); at the identity rotation the head is level and faces the screen (display
``-z``). The head position is the midpoint between the eyes.
"""

from __future__ import annotations

import re
from dataclasses import dataclass
from typing import Any

import numpy as np

from tracker._errors import TrackerInputError
from tracker.arm import Rig
from tracker.motion import eyes_from_head
from tracker.samples import Samples

__all__ = [
    "LAYOUTS",
    "LAYOUT_CHANNELS",
    "PoseRig",
    "PoseSamples",
    "eye_positions",
    "eyes_from_layout",
    "is_pose_rig",
    "pose_rig",
    "resolve_layout",
]

#: Channel layouts of a pose stream, with their channel counts.
LAYOUTS: dict[str, int] = {"head": 7, "matrix": 16, "eyes": 6}
#: The canonical channel labels of each layout, in the default (undeclared) order.
LAYOUT_CHANNELS: dict[str, tuple[str, ...]] = {
    "head": ("x", "y", "z", "qw", "qx", "qy", "qz"),
    "matrix": tuple(f"m{r}{c}" for r in range(4) for c in range(4)),
    "eyes": ("left_x", "left_y", "left_z", "right_x", "right_y", "right_z"),
}


@dataclass(frozen=True)
class PoseRig(Rig):
    """The rig of a pose source: no encoder counts; the samples carry the eye poses.

    It is a :class:`~tracker.arm.Rig` (the default arm, unused) so that code written for arm
    sources (``source.rig``, the trace header) takes it unchanged; ``mount.ipd_m`` is the
    interpupillary distance the source places the eyes with.
    """

    def eyes_from_counts(self, counts: Any) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        raise TrackerInputError(
            "a pose source has no encoder counts: its samples carry the eye poses "
            "(use tracker.eye_positions(samples, rig))")


def pose_rig(ipd_m: float = 0.063) -> PoseRig:
    """A :class:`PoseRig` with interpupillary distance ``ipd_m`` (metres)."""
    base = Rig.default(ipd_m=ipd_m)
    return PoseRig(arm=base.arm, mount=base.mount, base_to_world=base.base_to_world,
                   nominal_angles=base.nominal_angles)


def is_pose_rig(rig: Rig) -> bool:
    """Whether ``rig`` belongs to a pose source (its samples carry eyes, no counts)."""
    return isinstance(rig, PoseRig)


@dataclass(frozen=True)
class PoseSamples(Samples):
    """Samples of a pose source: :class:`~tracker.Samples` with no counts and the eye poses.

    Attributes
    ----------
    eyes : (N, 6) ndarray of float64
        Left eye x, y, z, right eye x, y, z, metres, display coordinates.
    """

    eyes: np.ndarray

    def __post_init__(self) -> None:
        super().__post_init__()
        n = self.t_ns.shape[0]
        e = self.eyes
        if not isinstance(e, np.ndarray) or e.shape != (n, 6) or e.dtype != np.float64:
            raise ValueError(f"PoseSamples.eyes must be ({n}, 6) float64, got "
                             f"{getattr(e, 'shape', None)} {getattr(e, 'dtype', None)}")

    @classmethod
    def from_eyes(cls, t_ns: np.ndarray, recv_t_ns: np.ndarray, device_t_ns: np.ndarray,
                  seq: np.ndarray, eyes: np.ndarray) -> PoseSamples:
        n = len(t_ns)
        return cls(t_ns, recv_t_ns, device_t_ns, seq, np.zeros((n, 0), dtype=np.int64),
                   np.ascontiguousarray(eyes, dtype=np.float64))

    @classmethod
    def empty(cls, n_joints: int = 0) -> PoseSamples:
        z = np.zeros(0, dtype=np.int64)
        return cls.from_eyes(z, z.copy(), z.copy(), z.copy(), np.zeros((0, 6)))

    @classmethod
    def concat(cls, parts: list[Samples], n_joints: int = 0) -> PoseSamples:
        ps = [p for p in parts if len(p)]
        if not ps:
            return cls.empty()
        if not all(isinstance(p, PoseSamples) for p in ps):
            raise TrackerInputError("cannot join pose samples with encoder samples")
        return cls(*(np.concatenate([getattr(p, f) for p in ps]) for f in
                     ("t_ns", "recv_t_ns", "device_t_ns", "seq", "counts", "eyes")))

    def __getitem__(self, idx: slice | np.ndarray) -> PoseSamples:
        return PoseSamples(self.t_ns[idx], self.recv_t_ns[idx], self.device_t_ns[idx],
                           self.seq[idx], self.counts[idx], self.eyes[idx])


def eye_positions(samples: Samples, rig: Rig) -> tuple[np.ndarray, np.ndarray]:
    """Left and right eye positions (N, 3) of ``samples``: their own eyes for a pose source
    (:class:`PoseSamples`), else ``rig``'s forward kinematics of their counts."""
    if isinstance(samples, PoseSamples):
        return samples.eyes[:, :3], samples.eyes[:, 3:]
    if is_pose_rig(rig) and not len(samples):
        return np.zeros((0, 3)), np.zeros((0, 3))
    left, right, _ = rig.eyes_from_counts(samples.counts)
    return left, right


def _quat_right(q: np.ndarray) -> np.ndarray:
    """The rotated x axis (first column of the rotation matrix) of unit quaternions (w, x,
    y, z), (N, 4) -> (N, 3)."""
    w, x, y, z = q.T
    return np.column_stack([1 - 2 * (y * y + z * z), 2 * (x * y + w * z), 2 * (x * z - w * y)])


def eyes_from_layout(values: np.ndarray, layout: str, ipd_m: float) -> np.ndarray:
    """Eye positions (N, 6) from a pose stream's channels (N, C) in ``layout``'s canonical
    order (:data:`LAYOUT_CHANNELS`), positions in metres.

    ``head``: position and quaternion (w, x, y, z; normalised here); ``matrix``: the 4x4
    head-to-display transform, row-major (rotation in the upper left, position in the last
    column); ``eyes``: the two eye positions. A row that is not a pose (a non-finite value, a
    zero quaternion) gives NaN, for the caller to drop.
    """
    v = np.asarray(values, dtype=np.float64)
    n_ch = LAYOUTS[layout]
    if v.ndim != 2 or v.shape[1] != n_ch:
        raise TrackerInputError(f"layout {layout} needs {n_ch} channels, got {v.shape}")
    if layout == "eyes":
        return v.copy()
    if layout == "head":
        centre = v[:, :3]
        q = v[:, 3:7]
        norm = np.linalg.norm(q, axis=1, keepdims=True)
        with np.errstate(invalid="ignore", divide="ignore"):
            q = q / np.where(norm > 1e-9, norm, np.nan)
        right = _quat_right(q)
    else:
        m = v.reshape(-1, 4, 4)
        centre = m[:, :3, 3]
        right = m[:, :3, 0]
        norm = np.linalg.norm(right, axis=1, keepdims=True)
        with np.errstate(invalid="ignore", divide="ignore"):
            right = right / np.where(norm > 1e-9, norm, np.nan)
    left, rt = eyes_from_head(centre, right, ipd_m)
    return np.hstack([left, rt])


_UNITS = {"m": 1.0, "meter": 1.0, "meters": 1.0, "metre": 1.0, "metres": 1.0, "cm": 0.01,
          "centimeter": 0.01, "centimeters": 0.01, "mm": 0.001, "millimeter": 0.001,
          "millimeters": 0.001, "millimetre": 0.001, "millimetres": 0.001}
#: The channels of each layout that are positions (scaled by their unit).
_POSITION = {"head": (0, 1, 2), "matrix": (3, 7, 11), "eyes": (0, 1, 2, 3, 4, 5)}


def _norm(label: str) -> str:
    return re.sub(r"[^a-z0-9]", "", label.lower())


def _canonical(label: str) -> str | None:
    """The canonical channel a declared label names (``x``, ``qw``, ``m03``, ``left_x``)."""
    s = _norm(label)
    m = re.fullmatch(r"(left|right|l|r)(?:eye)?(?:pos|position)?([xyz])", s) or re.fullmatch(
        r"(?:eye)?(left|right)(?:eye)?(?:pos|position)?([xyz])", s)
    if m:
        side = "left" if m.group(1).startswith("l") else "right"
        return f"{side}_{m.group(2)}"
    m = re.fullmatch(r"(?:head)?(?:quaternion|quat|q|orientation|rot|rotation)([wxyz])", s)
    if m:
        return f"q{m.group(1)}"
    m = re.fullmatch(r"(?:head)?(?:position|pos|p|translation|t)?([xyz])", s)
    if m:
        return m.group(1)
    m = re.fullmatch(r"(?:m|matrix)([0-3])([0-3])", s)
    if m:
        return f"m{m.group(1)}{m.group(2)}"
    return None


def _match(labels: list[str]) -> tuple[str, list[int]] | None:
    """The layout the labels declare and, per canonical channel, the stream channel."""
    canon = [_canonical(lb) for lb in labels]
    for layout, names in LAYOUT_CHANNELS.items():
        if len(labels) == len(names) and sorted(c or "" for c in canon) == sorted(names):
            return layout, [canon.index(n) for n in names]
    return None


def resolve_layout(what: str, n_channels: int, labels: list[str] | None,
                   units: list[str] | None, layout: str | None,
                   default_unit: str = "m") -> tuple[str, list[int], np.ndarray]:
    """The layout of a pose stream: ``(layout, order, scale)``, where channel ``order[i]``
    of the stream is canonical channel ``i`` (:data:`LAYOUT_CHANNELS`) and ``scale`` (per
    canonical channel) turns it into metres.

    The labels the stream declares decide where they name a layout's channels (in any
    order); else ``layout``; else the channel count where one layout has it. ``what`` names
    the stream in the one-line errors (a channel count that no layout or not ``layout``
    has, labels that contradict ``layout``, an unknown unit).
    """
    if layout is not None and layout not in LAYOUTS:
        raise TrackerInputError(f"{what}: layout={layout!r} is not one of "
                                f"{', '.join(LAYOUTS)}")
    declared = _match(labels) if labels and len(labels) == n_channels else None
    if declared is not None:
        if layout is not None and declared[0] != layout:
            raise TrackerInputError(
                f"{what}: the stream declares {declared[0]} channels ({', '.join(labels or [])})"
                f" but layout={layout} was given; drop layout= or fix the stream's labels")
        name, order = declared
    else:
        name = layout or next((k for k, v in LAYOUTS.items() if v == n_channels), "")
        if not name or LAYOUTS[name] != n_channels:
            want = (f"layout={name} needs {LAYOUTS[name]}" if name else
                    "a pose stream needs " + ", ".join(f"{v} ({k})" for k, v in LAYOUTS.items()))
            raise TrackerInputError(f"{what}: the stream has {n_channels} channels; {want}; "
                                    "choose another stream or give layout=head|matrix|eyes")
        order = list(range(n_channels))
    scale = np.ones(LAYOUTS[name])
    for i in _POSITION[name]:
        unit = (units[order[i]] if units and len(units) == n_channels and units[order[i]]
                else default_unit)
        factor = _UNITS.get(unit.strip().lower())
        if factor is None:
            raise TrackerInputError(f"{what}: unknown position unit {unit!r} (channel "
                                    f"{order[i] + 1}); use m, cm or mm")
        scale[i] = factor
    return name, order, scale
