r"""Kinematics of a MicroScribe-like articulated arm used as a head tracker.

The arm is a serial chain of six links in the *modified* (Craig) Denavit–Hartenberg convention
used by Immersion's MicroScribe SDK. Five joints are actuated (base yaw, shoulder, elbow, forearm
roll, wrist); an optional sixth joint rolls the stylus about its own axis. The viewer's head is
clamped to the stylus, so the stylus frame carries the two eyes (:class:`HeadMount`), and a rigid
transform places the arm's base in display coordinates (:class:`Rig`).

:class:`ArmModel` turns encoder counts into joint angles and joint angles into the stylus frame
(forward kinematics); :class:`Rig` turns joint angles into eye positions and eye positions back
into joint angles (batched inverse kinematics).

Notes
-----
Link :math:`i` (0-based) contributes the homogeneous transform

.. math::

    T_i = R_x(\alpha_i)\, D_x(a_i)\, R_z(\theta_i)\, D_z(d_i),

where :math:`R_x, R_y, R_z` rotate about, and :math:`D_x, D_z` translate along, the current
axes. Link 2 (the elbow, whose axis is nominally parallel to the shoulder's) carries a
calibration angle :math:`\beta` about its intermediate :math:`y` axis:

.. math::

    T_2 = R_x(\alpha_2)\, D_x(a_2)\, R_y(\beta)\, R_z(\theta_2)\, D_z(d_2).

The stylus frame in base coordinates is :math:`T = T_0 T_1 \cdots T_5`; its origin is the stylus
tip. A model always holds six link rows; when only five joints are actuated the last row is a
fixed link with :math:`\theta_5 = 0`, which still carries the stylus (:math:`d_5`). Joint
:math:`i` turns about the :math:`z` axis of :math:`F_i = T_0 \cdots T_i`, through the origin of
:math:`F_i`.

Lengths are given in inches, as in the SDK's calibration tables, and reported in metres
(1 in = 0.0254 m exactly). An encoder count :math:`k` of joint :math:`i` is the angle
:math:`\theta_i = 2\pi k / \mathrm{cpr}_i` (the SDK's ``JOINT_RADIANS_FACTOR``, :math:`2\pi` over
the counter's modulus).
"""

from __future__ import annotations

import functools
import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from functools import cached_property
from typing import Any, ParamSpec, TypeVar

import numpy as np

from tracker._errors import IKError

__all__ = [
    "DEFAULT_MOUNT_OFFSET_M",
    "DEFAULT_RIGHT_AXIS",
    "INCH_M",
    "MICROSCRIBE_3DX",
    "NOMINAL_ANGLES_DEG",
    "N_LINKS",
    "ArmModel",
    "HeadMount",
    "Rig",
]

INCH_M = 0.0254
"""One inch in metres (exact)."""

N_LINKS = 6
"""Link rows in every :class:`ArmModel` (the sixth carries the stylus)."""

_ELBOW = 2  # the link that carries the calibration angle beta


_P = ParamSpec("_P")
_R = TypeVar("_R")


def _underflow_ok(fn: Callable[_P, _R]) -> Callable[_P, _R]:
    """Run ``fn`` with numpy's underflow reports off.

    Tiny angles and damped steps underflow to subnormals or zero, harmlessly; the public
    methods should not raise for that even where ``np.seterr(all="raise")`` is in force.
    """

    @functools.wraps(fn)
    def wrapper(*args: _P.args, **kwargs: _P.kwargs) -> _R:
        with np.errstate(under="ignore"):
            return fn(*args, **kwargs)

    return wrapper


# ------------------------------------------------------------------------------ validation


def _is_int(v: Any) -> bool:
    return isinstance(v, int | np.integer) and not isinstance(v, bool | np.bool_)


def _is_real(v: Any) -> bool:
    return isinstance(v, int | float | np.integer | np.floating) and not isinstance(
        v, bool | np.bool_
    )


def _float_tuple(where: str, value: Any, length: int | None) -> tuple[float, ...]:
    """``value`` as a tuple of finite floats (of ``length`` items), or ValueError naming it."""
    try:
        items = tuple(value)
    except TypeError:
        raise ValueError(f"{where} must be a sequence of numbers, got {value!r}") from None
    if length is not None and len(items) != length:
        raise ValueError(f"{where} must have {length} items, got {len(items)}")
    out = []
    for k, v in enumerate(items):
        if not _is_real(v):
            raise ValueError(f"{where}[{k}] must be a number, got {v!r}")
        f = float(v)
        if not math.isfinite(f):
            raise ValueError(f"{where}[{k}] must be finite, got {v!r}")
        out.append(f)
    return tuple(out)


def _float_scalar(where: str, value: Any) -> float:
    if not _is_real(value) or not math.isfinite(float(value)):
        raise ValueError(f"{where} must be a finite number, got {value!r}")
    return float(value)


def _int_tuple(where: str, value: Any) -> tuple[int, ...]:
    try:
        items = tuple(value)
    except TypeError:
        raise ValueError(f"{where} must be a sequence of integers, got {value!r}") from None
    for k, v in enumerate(items):
        if not _is_int(v):
            raise ValueError(f"{where}[{k}] must be an integer, got {v!r}")
    return tuple(int(v) for v in items)


def _as_float_array(name: str, value: Any) -> np.ndarray:
    try:
        arr = np.asarray(value, dtype=np.float64)
    except (TypeError, ValueError):
        raise ValueError(f"{name} must be an array of numbers") from None
    if not np.all(np.isfinite(arr)):
        raise ValueError(f"{name} must be finite")
    return arr


def _rows(name: str, value: Any, width: int) -> tuple[np.ndarray, bool]:
    """``value`` as an (N, width) float64 array, and whether it was a single (width,) row."""
    arr = _as_float_array(name, value)
    if arr.shape == (width,):
        return arr[None, :], True
    if arr.ndim == 2 and arr.shape[1] == width:
        return arr, False
    raise ValueError(f"{name} must have shape ({width},) or (N, {width}), got {arr.shape}")


def _dot(u: np.ndarray, v: np.ndarray) -> np.ndarray:
    """Dot product over axis 0 of component-major (3, n) arrays."""
    return np.einsum("kn,kn->n", u, v)


def _cross(u: np.ndarray, v: np.ndarray) -> np.ndarray:
    """Cross product over axis 0 of component-major (3, ...) arrays."""
    return np.stack(
        (u[1] * v[2] - u[2] * v[1], u[2] * v[0] - u[0] * v[2], u[0] * v[1] - u[1] * v[0])
    )


# ------------------------------------------------------------------------------ the arm


@dataclass(frozen=True)
class ArmModel:
    r"""Geometry and encoder resolution of a MicroScribe-like arm.

    Parameters
    ----------
    name : str
        A label for the model.
    alpha_deg : tuple of 6 float
        Link twists :math:`\alpha_i`, degrees.
    a_in : tuple of 6 float
        Link lengths :math:`a_i`, inches.
    d_in : tuple of 6 float
        Link offsets :math:`d_i`, inches.
    cpr : tuple of J int
        Encoder counts per revolution of each actuated joint. ``J = len(cpr)``, 5 or 6, is the
        number of actuated joints (:attr:`n_joints`).
    home_counts : tuple of J int
        The counts the device reports at its home (power-up) pose.
    beta_deg : float, default 0
        Calibration angle :math:`\beta` of link 2 about its intermediate :math:`y` axis, degrees.

    Raises
    ------
    ValueError
        Naming the field, when a tuple has the wrong length or a non-finite value, or a ``cpr``
        is not a positive integer.

    Notes
    -----
    The link transforms are in the module docstring. The six link rows always describe the
    whole chain up to the stylus tip; when :attr:`n_joints` is 5, link 5 is fixed at
    :math:`\theta_5 = 0`. Sequences given for the tuple fields are stored as tuples.
    """

    name: str
    alpha_deg: tuple[float, ...]
    a_in: tuple[float, ...]
    d_in: tuple[float, ...]
    cpr: tuple[int, ...]
    home_counts: tuple[int, ...]
    beta_deg: float = 0.0

    def __post_init__(self) -> None:
        if not isinstance(self.name, str):
            raise ValueError(f"ArmModel.name must be a str, got {self.name!r}")
        for fname in ("alpha_deg", "a_in", "d_in"):
            value = _float_tuple(f"ArmModel.{fname}", getattr(self, fname), N_LINKS)
            object.__setattr__(self, fname, value)
        cpr = _int_tuple("ArmModel.cpr", self.cpr)
        if len(cpr) not in (5, 6):
            raise ValueError(f"ArmModel.cpr must have 5 or 6 items (one a joint), got {len(cpr)}")
        for k, c in enumerate(cpr):
            if c <= 0:
                raise ValueError(f"ArmModel.cpr[{k}] must be a positive integer, got {c}")
        object.__setattr__(self, "cpr", cpr)
        home = _int_tuple("ArmModel.home_counts", self.home_counts)
        if len(home) != len(cpr):
            raise ValueError(
                f"ArmModel.home_counts must have {len(cpr)} items (one a joint, as cpr), "
                f"got {len(home)}"
            )
        object.__setattr__(self, "home_counts", home)
        object.__setattr__(self, "beta_deg", _float_scalar("ArmModel.beta_deg", self.beta_deg))

    # -------------------------------------------------------------------------- geometry

    @property
    def n_joints(self) -> int:
        """Number of actuated joints, 5 or 6."""
        return len(self.cpr)

    @property
    def a_m(self) -> np.ndarray:
        r"""Link lengths :math:`a_i` in metres, shape (6,)."""
        return np.array(self.a_in) * INCH_M

    @property
    def d_m(self) -> np.ndarray:
        r"""Link offsets :math:`d_i` in metres, shape (6,)."""
        return np.array(self.d_in) * INCH_M

    @property
    def radians_per_count(self) -> np.ndarray:
        r""":math:`2\pi/\mathrm{cpr}_i` of each joint, shape (J,)."""
        return (2.0 * math.pi) / np.array(self.cpr, dtype=np.float64)

    @property
    def home_angles(self) -> np.ndarray:
        """Joint angles of the home pose (:attr:`home_counts`) in radians, shape (J,)."""
        return self.counts_to_angles(np.array(self.home_counts, dtype=np.int64))

    @cached_property
    def _links(self) -> tuple[tuple[float, float, float, float, float, float], ...]:
        # (cos alpha, sin alpha, a [m], d [m], cos beta, sin beta) of each link
        rows = []
        for i in range(N_LINKS):
            al = math.radians(self.alpha_deg[i])
            b = math.radians(self.beta_deg) if i == _ELBOW else 0.0
            a = self.a_in[i] * INCH_M
            d = self.d_in[i] * INCH_M
            rows.append((math.cos(al), math.sin(al), a, d, math.cos(b), math.sin(b)))
        return tuple(rows)

    # -------------------------------------------------------------------------- counts

    @_underflow_ok
    def counts_to_angles(self, counts: Any) -> np.ndarray:
        """Joint angles in radians from encoder counts.

        Parameters
        ----------
        counts : array_like of int, shape (..., J)
            Encoder counts, of any sign and any number of revolutions.

        Returns
        -------
        ndarray of float64, shape (..., J)
            ``counts * 2π / cpr``. :meth:`angles_to_counts` inverts it exactly for every
            ``|count| <= 2**50``.
        """
        arr = np.asarray(counts)
        if arr.dtype.kind not in "iuf" or arr.ndim == 0 or arr.shape[-1] != self.n_joints:
            raise ValueError(
                f"counts must be numbers of shape (..., {self.n_joints}), "
                f"got dtype {arr.dtype} and shape {arr.shape}"
            )
        if arr.dtype.kind == "f" and not np.all(np.isfinite(arr)):
            raise ValueError("counts must be finite")
        # Exactness of the round trip: int64 -> float64 is exact below 2**53; the multiply
        # here and the divide in angles_to_counts are each correctly rounded, so
        # (k * s) / s = k (1 + e) with |e| <= 2**-52 (1 + 2**-53); for |k| <= 2**50 the error
        # is below 1/4 and rint() recovers k.
        return arr.astype(np.float64) * self.radians_per_count

    @_underflow_ok
    def angles_to_counts(self, angles: Any) -> np.ndarray:
        """Encoder counts, rounded to nearest, from joint angles in radians.

        Parameters
        ----------
        angles : array_like, shape (..., J)

        Returns
        -------
        ndarray of int64, shape (..., J)
        """
        arr = _as_float_array("angles", angles)
        if arr.ndim == 0 or arr.shape[-1] != self.n_joints:
            raise ValueError(f"angles must have shape (..., {self.n_joints}), got {arr.shape}")
        k = np.rint(arr / self.radians_per_count)
        if np.any(np.abs(k) >= 2.0**62):
            raise ValueError("angles are too large to express as int64 counts")
        return k.astype(np.int64)

    def with_roll(self, cpr: int = 4096, home_count: int = 0) -> ArmModel:
        """This model with link 5 (the stylus roll) made an actuated joint.

        Parameters
        ----------
        cpr : int, default 4096
            Counts per revolution of the roll encoder.
        home_count : int, default 0
            Count the roll encoder reports at the home pose.

        Returns
        -------
        ArmModel
            A 6-joint model with the same links; ``self`` when this model already has a roll
            joint with this ``cpr``.
        """
        if self.n_joints == 6:
            if self.cpr[5] != cpr:
                raise ValueError(
                    f"cpr: {self.name!r} already has a roll joint, with cpr {self.cpr[5]}"
                )
            return self
        return ArmModel(
            name=f"{self.name} + roll",
            alpha_deg=self.alpha_deg,
            a_in=self.a_in,
            d_in=self.d_in,
            cpr=(*self.cpr, cpr),
            home_counts=(*self.home_counts, home_count),
            beta_deg=self.beta_deg,
        )

    # -------------------------------------------------------------------------- kinematics

    def _chain(self, q: np.ndarray, joints: bool) -> tuple[np.ndarray, ...]:
        """Forward kinematics of component-major (J, n) angles.

        Returns the stylus frame's axes ``X, Y, Z`` and origin ``P``, each (3, n), and, when
        ``joints`` is true, the joint axes ``Zj`` and origins ``Oj``, each (3, J, n).
        """
        n = q.shape[1]
        nj = self.n_joints
        X = np.array([[1.0], [0.0], [0.0]])
        Y = np.array([[0.0], [1.0], [0.0]])
        Z = np.array([[0.0], [0.0], [1.0]])
        P = np.zeros((3, 1))
        cq = np.cos(q)
        sq = np.sin(q)
        Zj = np.empty((3, nj, n)) if joints else np.empty(0)
        Oj = np.empty((3, nj, n)) if joints else np.empty(0)
        for i, (ca, sa, a, d, cb, sb) in enumerate(self._links):
            if sa != 0.0:  # R_x(alpha)
                Y, Z = ca * Y + sa * Z, ca * Z - sa * Y
            if a != 0.0:  # D_x(a)
                P = P + a * X
            if sb != 0.0:  # R_y(beta)
                X, Z = cb * X - sb * Z, sb * X + cb * Z
            if i < nj:  # R_z(theta)
                c, s = cq[i], sq[i]
                X, Y = c * X + s * Y, c * Y - s * X
            if d != 0.0:  # D_z(d)
                P = P + d * Z
            if joints and i < nj:
                Zj[:, i] = Z
                Oj[:, i] = P
        shape = (3, n)
        X, Y, Z, P = (np.broadcast_to(v, shape) for v in (X, Y, Z, P))
        return X, Y, Z, P, Zj, Oj

    @_underflow_ok
    def forward(self, angles: Any) -> np.ndarray:
        """The stylus frame in base coordinates (forward kinematics).

        Parameters
        ----------
        angles : array_like, shape (J,) or (N, J)
            Joint angles in radians.

        Returns
        -------
        ndarray of float64, shape (4, 4) or (N, 4, 4)
            Homogeneous transforms from the stylus frame to the base frame; the translation (the
            stylus tip) is in metres.
        """
        q, single = _rows("angles", angles, self.n_joints)
        X, Y, Z, P, _, _ = self._chain(q.T, joints=False)
        T = np.zeros((q.shape[0], 4, 4))
        T[:, :3, 0] = X.T
        T[:, :3, 1] = Y.T
        T[:, :3, 2] = Z.T
        T[:, :3, 3] = P.T
        T[:, 3, 3] = 1.0
        return T[0] if single else T


# Home pose (chosen here, not a published value): base turned to 0, upper arm raised 80°,
# forearm hanging nearly straight down, stylus pointing down into its holder at the front of
# the base, the tip about 0.12 m in front of the base axis and 0.10 m above the base plate.
_HOME_DEG_3DX = (0.0, 80.0, -70.0, 0.0, -10.0)
_CPR_3DX = (16384, 16384, 8192, 4096, 4096)

MICROSCRIBE_3DX = ArmModel(
    name="MicroScribe 3DX",
    alpha_deg=(0.0, 89.94, -0.04, 89.85, -89.99, -89.93),
    a_in=(0.0, 0.960, 10.256, 0.533, -0.401, 0.399),
    d_in=(8.300, -0.878, -0.003, 9.244, 0.320, -5.274),
    cpr=_CPR_3DX,
    home_counts=tuple(round(a / 360.0 * c) for a, c in zip(_HOME_DEG_3DX, _CPR_3DX, strict=True)),
)
"""The MicroScribe 3DX with its published calibration: five joints, the stylus on link 5.

``MICROSCRIBE_3DX.with_roll()`` adds the stylus roll encoder (4096 counts per revolution).
``home_counts`` (0, 3641, -1593, 0, -114) put the stylus in its holder on the base.
"""

NOMINAL_ANGLES_DEG: tuple[float, ...] = (0.0, 40.0, -40.0, 90.0, 0.0)
"""Nominal joint configuration of the default rig in degrees (a roll joint, if any, at 0).

Upper arm raised 40° towards the viewer, elbow folded to 50° so that the forearm hangs
vertically above the head, forearm rolled 90° so that the wrist bends sideways, stylus in line
with the forearm pointing down onto the head. Away from every singularity of the 5-DOF eye
task (elbow neither straight nor closed, head off the base axis, wrist axis at right angles to
the interocular axis; condition number about 10 with the axis weighed at 0.1 m). The head's
sway is taken up by the base and the forearm roll, its distance and height by shoulder and
elbow, its tilt by the wrist. Chosen by searching joint configurations for the best worst-case
conditioning over the workspace the tests use (sway ±0.25 m, height and depth ±0.1 m, yaw
±30°).
"""

DEFAULT_MOUNT_OFFSET_M: tuple[float, float, float] = (0.0, 0.0, -0.09)
"""Head centre in the stylus frame: 9 cm beyond the tip along the stylus axis.

The tip is clamped to a headband on the forehead, 9 cm above the midpoint between the eyes;
the stylus rises straight up from it.
"""

DEFAULT_RIGHT_AXIS: tuple[float, float, float] = (1.0, 0.0, 0.0)
"""Left-to-right eye direction in the stylus frame: the frame's x axis (its y axis then
points forward, towards the screen, at the nominal pose)."""


# ------------------------------------------------------------------------------ the head


@dataclass(frozen=True)
class HeadMount:
    """Where the eyes sit in the stylus frame.

    Parameters
    ----------
    offset_m : tuple of 3 float
        Head centre (the midpoint between the eyes) in the stylus frame, metres.
    right_axis : tuple of 3 float
        Direction from the left eye to the right eye in the stylus frame; stored normalised.
    ipd_m : float, default 0.063
        Interpupillary distance in metres, ``0 < ipd_m < 0.1``.

    Raises
    ------
    ValueError
        Naming the field, for a wrong length, a non-finite value, a zero ``right_axis`` or an
        ``ipd_m`` out of range.
    """

    offset_m: tuple[float, float, float]
    right_axis: tuple[float, float, float]
    ipd_m: float = 0.063

    def __post_init__(self) -> None:
        offset = _float_tuple("HeadMount.offset_m", self.offset_m, 3)
        object.__setattr__(self, "offset_m", offset)
        r = _float_tuple("HeadMount.right_axis", self.right_axis, 3)
        norm = math.sqrt(sum(v * v for v in r))
        if not norm > 1e-12:
            raise ValueError(f"HeadMount.right_axis must be a non-zero vector, got {r}")
        object.__setattr__(self, "right_axis", tuple(v / norm for v in r))
        ipd = _float_scalar("HeadMount.ipd_m", self.ipd_m)
        if not 0.0 < ipd < 0.1:
            raise ValueError(f"HeadMount.ipd_m must be in (0, 0.1) metres, got {ipd}")
        object.__setattr__(self, "ipd_m", ipd)


def _rigid(value: Any) -> tuple[tuple[float, ...], ...]:
    where = "Rig.base_to_world"
    try:
        m = np.array(value, dtype=np.float64)
    except (TypeError, ValueError):
        raise ValueError(f"{where} must be a 4x4 array of numbers") from None
    if m.shape != (4, 4):
        raise ValueError(f"{where} must have shape (4, 4), got {m.shape}")
    if not np.all(np.isfinite(m)):
        raise ValueError(f"{where} must be finite")
    if np.max(np.abs(m[3] - (0.0, 0.0, 0.0, 1.0))) > 1e-9:
        raise ValueError(f"{where} must have the last row (0, 0, 0, 1), got {m[3].tolist()}")
    r = m[:3, :3]
    if np.max(np.abs(r.T @ r - np.eye(3))) > 1e-9 or np.linalg.det(r) <= 0.0:
        raise ValueError(f"{where} is not rigid: its 3x3 block is not a proper rotation")
    m[3] = (0.0, 0.0, 0.0, 1.0)
    return tuple(tuple(float(v) for v in row) for row in m)


def _nominal_rad(n_joints: int) -> tuple[float, ...]:
    deg = NOMINAL_ANGLES_DEG + (0.0,) * (n_joints - len(NOMINAL_ANGLES_DEG))
    return tuple(math.radians(v) for v in deg)


# Levenberg–Marquardt settings of Rig.angles_from_eyes
_IK_AXIS_WEIGHT_M = 0.1  # length that weighs the axis residual against the centre's
_LAM_START = 1e-3  # initial damping, relative to the largest diagonal entry of J^T J
_LAM_MIN = 1e-12  # floor; keeps the rank-5 normal equations of a 6-joint arm solvable
_LAM_MAX = 1e10  # a sample whose damping climbs past this has stalled
_LAM_UP = 8.0  # damping factor after a rejected step
_LAM_DOWN = 10.0  # damping divisor after an accepted step
_ROLL_COST = 10.0  # joint-space metric weight of the redundant stylus roll
_IK_BLOCK = 8192  # samples solved together (bounded temporaries, cache-sized)


@dataclass(frozen=True)
class Rig:
    r"""An arm, a head mount, and the arm's placement in display coordinates.

    World (display) coordinates: the screen is the plane :math:`z = 0`, :math:`x` to the right,
    :math:`y` up, :math:`z` towards the viewer, metres. :meth:`default` builds the usual rig.

    Parameters
    ----------
    arm : ArmModel
    mount : HeadMount
    base_to_world : (4, 4) array_like
        Rigid transform from the arm's base frame to world coordinates; stored as a tuple of
        four tuples.
    nominal_angles : tuple of J float, optional
        A well-conditioned joint configuration in radians, where the inverse kinematics starts
        by default. Empty (the default) means :data:`NOMINAL_ANGLES_DEG`.

    Raises
    ------
    ValueError
        Naming the field, when ``base_to_world`` is not a rigid 4x4 transform or
        ``nominal_angles`` has the wrong length.
    """

    arm: ArmModel
    mount: HeadMount
    base_to_world: tuple[tuple[float, ...], ...]
    nominal_angles: tuple[float, ...] = ()

    def __post_init__(self) -> None:
        if not isinstance(self.arm, ArmModel):
            raise TypeError(f"Rig.arm must be an ArmModel, got {type(self.arm).__name__}")
        if not isinstance(self.mount, HeadMount):
            raise TypeError(f"Rig.mount must be a HeadMount, got {type(self.mount).__name__}")
        object.__setattr__(self, "base_to_world", _rigid(self.base_to_world))
        nom = self.nominal_angles
        if nom is None or (isinstance(nom, tuple | list) and len(nom) == 0):
            nom = _nominal_rad(self.arm.n_joints)
        nom = _float_tuple("Rig.nominal_angles", nom, self.arm.n_joints)
        object.__setattr__(self, "nominal_angles", nom)

    # -------------------------------------------------------------------------- construction

    @classmethod
    @_underflow_ok
    def default(
        cls,
        arm: ArmModel = MICROSCRIBE_3DX,
        ipd_m: float = 0.063,
        viewer_z_m: float = 0.6,
        *,
        nominal_angles: Sequence[float] | None = None,
        offset_m: Sequence[float] = DEFAULT_MOUNT_OFFSET_M,
        right_axis: Sequence[float] = DEFAULT_RIGHT_AXIS,
    ) -> Rig:
        r"""The usual rig: the head at ``(0, 0, viewer_z_m)``, level, at the nominal pose.

        Parameters
        ----------
        arm : ArmModel, default MICROSCRIBE_3DX
        ipd_m : float, default 0.063
            Interpupillary distance, metres.
        viewer_z_m : float, default 0.6
            Distance of the head centre from the screen at the nominal pose, metres.
        nominal_angles : sequence of J float, optional
            Nominal configuration in radians; defaults to :data:`NOMINAL_ANGLES_DEG`.
        offset_m, right_axis : sequence of 3 float
            The head mount (see :class:`HeadMount`); default :data:`DEFAULT_MOUNT_OFFSET_M`
            and :data:`DEFAULT_RIGHT_AXIS`.

        Returns
        -------
        Rig
            Whose ``base_to_world`` maps, at ``nominal_angles``, the head centre to
            ``(0, 0, viewer_z_m)`` and the right axis to world :math:`+x` (eyes level, facing
            :math:`-z`), with the base's :math:`z` axis as close to world :math:`+y` (up) as
            that allows. With the defaults the base plate ends up 0.23 m behind and 0.08 m
            above the head centre, within 0.25° of upright.
        """
        if not isinstance(arm, ArmModel):
            raise TypeError(f"arm must be an ArmModel, got {type(arm).__name__}")
        vz = _float_scalar("viewer_z_m", viewer_z_m)
        mount = HeadMount(offset_m=tuple(offset_m), right_axis=tuple(right_axis), ipd_m=ipd_m)
        if nominal_angles is None:
            nom = _nominal_rad(arm.n_joints)
        else:
            nom = _float_tuple("nominal_angles", nominal_angles, arm.n_joints)
        T = arm.forward(np.array(nom))
        c = T[:3, 3] + T[:3, :3] @ np.array(mount.offset_m)
        r = T[:3, :3] @ np.array(mount.right_axis)
        up = np.array([0.0, 0.0, 1.0]) - r[2] * r
        norm = float(np.linalg.norm(up))
        if norm < 1e-6:
            raise ValueError("nominal_angles: the right axis is vertical in the base frame")
        up /= norm
        rot = np.stack((r, up, np.cross(r, up)))  # rows: world x, y, z in base coordinates
        b2w = np.eye(4)
        b2w[:3, :3] = rot
        b2w[:3, 3] = np.array([0.0, 0.0, vz]) - rot @ c
        return cls(arm=arm, mount=mount, base_to_world=b2w, nominal_angles=nom)

    # -------------------------------------------------------------------------- helpers

    @cached_property
    def _b2w(self) -> tuple[np.ndarray, np.ndarray]:
        m = np.array(self.base_to_world)
        return m[:3, :3].copy(), m[:3, 3].copy()

    @cached_property
    def _mount_vecs(self) -> tuple[np.ndarray, np.ndarray]:
        return np.array(self.mount.offset_m), np.array(self.mount.right_axis)

    def _head_base(self, q: np.ndarray, joints: bool) -> tuple[np.ndarray, ...]:
        """Head centre and right axis in base coordinates, (3, n) each, then joint axes."""
        X, Y, Z, P, Zj, Oj = self.arm._chain(q, joints)
        off, rax = self._mount_vecs
        c = P + X * off[0] + Y * off[1] + Z * off[2]
        u = X * rax[0] + Y * rax[1] + Z * rax[2]
        return c, u, Zj, Oj

    # -------------------------------------------------------------------------- forward

    @_underflow_ok
    def eyes(self, angles: Any) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Eye positions in world coordinates.

        Parameters
        ----------
        angles : array_like, shape (J,) or (N, J)
            Joint angles in radians.

        Returns
        -------
        left, right, centre : ndarray of float64, shape (N, 3), or (3,) for a (J,) input
            World positions, metres: ``left = centre - ipd/2 * axis`` and
            ``right = centre + ipd/2 * axis``, with ``axis`` the mount's right axis.
        """
        q, single = _rows("angles", angles, self.arm.n_joints)
        c, u, _, _ = self._head_base(q.T, joints=False)
        rot, t = self._b2w
        cw = (rot @ c).T + t
        uw = (rot @ u).T
        h = 0.5 * self.mount.ipd_m
        left, right = cw - h * uw, cw + h * uw
        if single:
            return left[0], right[0], cw[0]
        return left, right, cw

    def eyes_from_counts(self, counts: Any) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """:meth:`eyes` at :meth:`ArmModel.counts_to_angles` of ``counts``, (J,) or (N, J)."""
        return self.eyes(self.arm.counts_to_angles(counts))

    @_underflow_ok
    def jacobian(self, angles: Any) -> np.ndarray:
        r"""Derivatives of the head centre and right axis with respect to the joint angles.

        Parameters
        ----------
        angles : array_like, shape (J,) or (N, J)
            Joint angles in radians.

        Returns
        -------
        ndarray of float64, shape (6, J) or (N, 6, J)
            Rows 0–2: :math:`\partial c/\partial\theta_i = z_i \times (c - o_i)` (metres per
            radian); rows 3–5: :math:`\partial u/\partial\theta_i = z_i \times u` (per radian);
            world coordinates. The eyes' Jacobians are rows 0–2 minus or plus ``ipd/2`` times
            rows 3–5.
        """
        q, single = _rows("angles", angles, self.arm.n_joints)
        c, u, Zj, Oj = self._head_base(q.T, joints=True)
        rot, _ = self._b2w
        Jc = np.einsum("ak,kin->nai", rot, _cross(Zj, c[:, None, :] - Oj))
        Ju = np.einsum("ak,kin->nai", rot, _cross(Zj, u[:, None, :]))
        J = np.concatenate((Jc, Ju), axis=1)
        return J[0] if single else J

    # -------------------------------------------------------------------------- inverse

    @_underflow_ok
    def angles_from_eyes(
        self,
        left: Any,
        right: Any,
        q0: Any = None,
        *,
        tol_m: float = 1e-9,
        max_iter: int = 50,
    ) -> np.ndarray:
        r"""Joint angles that put the eyes at ``left`` and ``right`` (inverse kinematics).

        Parameters
        ----------
        left, right : array_like, shape (3,) or (N, 3)
            Target eye positions in world coordinates, metres.
        q0 : array_like, shape (J,) or (N, J), optional
            Starting configuration in radians; defaults to :attr:`nominal_angles`.
        tol_m : float, default 1e-9
            Convergence threshold on the larger of a sample's two eye errors, metres.
        max_iter : int, default 50
            Most Levenberg–Marquardt iterations a sample may take.

        Returns
        -------
        ndarray of float64, shape (N, J), or (J,) for (3,) inputs
            Joint angles in radians, on the branch reached from ``q0``.

        Raises
        ------
        IKError
            Naming the first sample that did not converge (out of reach, near a singularity, or
            too far from ``q0`` for a local method) and its remaining eye error in millimetres,
            after every sample has been tried.
        ValueError
            Naming the argument, for a wrong shape or a non-finite value, or where ``left`` and
            ``right`` coincide.

        Notes
        -----
        The targets are the head centre :math:`c^* = (l + r)/2` and the interocular axis
        :math:`u^* = (r - l)/\lVert r - l\rVert`: five degrees of freedom, which fix both eyes
        at the rig's IPD, so a 5-joint arm is exactly determined. (When
        :math:`\lVert r - l\rVert` differs from the rig's IPD, the result puts eyes the rig's IPD
        apart about :math:`c^*` along :math:`u^*`, and the error measured is that of those
        eyes.) Working in base coordinates, the residual is
        :math:`e = (c^* - c,\; w\,(u^* - u))` with :math:`w = 0.1` m, and its Jacobian is
        analytic: for joint :math:`i` with axis :math:`z_i` through :math:`o_i`,
        :math:`\partial c/\partial\theta_i = z_i \times (c - o_i)` and
        :math:`\partial u/\partial\theta_i = z_i \times u`. Each Levenberg–Marquardt step
        solves :math:`(J^T J + \lambda I)\,\delta = J^T e` for a block of up to 8192 samples
        at once (numpy operations over the block, a Cholesky written out over the joints), with
        :math:`\lambda` per sample (divided by 10 after a step that lowers
        :math:`\lVert e\rVert`, multiplied by 8 and the step undone otherwise); a sample stops
        when both eye errors, :math:`\lVert (c^* - c) \pm \tfrac{ipd}{2} (u^* - u)\rVert`, are
        within ``tol_m``. Before the first step each start is turned about joint 0 so that the
        head centre's azimuth matches its target's, where that lowers the residual.

        With six joints the problem is redundant (:math:`J^T J` has rank 5); the roll column is
        scaled by 1/10, i.e. the steps are least-norm in a metric where roll costs 10 times more
        than the other joints, so the roll stays near ``q0`` and the other joints do the work.
        """
        nj = self.arm.n_joints
        lw, single_l = _rows("left", left, 3)
        rw, _ = _rows("right", right, 3)
        if lw.shape != rw.shape:
            raise ValueError(
                f"left and right must have the same shape, got {lw.shape} and {rw.shape}"
            )
        n = lw.shape[0]
        if q0 is None:
            q = np.broadcast_to(np.array(self.nominal_angles), (n, nj))
        else:
            q0a, _ = _rows("q0", q0, nj)
            if q0a.shape[0] not in (1, n):
                raise ValueError(f"q0 must have shape ({nj},) or ({n}, {nj}), got {q0a.shape}")
            q = np.broadcast_to(q0a, (n, nj))
        tol = _float_scalar("tol_m", tol_m)
        if not tol > 0.0:
            raise ValueError(f"tol_m must be positive, got {tol_m!r}")
        if not _is_int(max_iter) or max_iter < 1:
            raise ValueError(f"max_iter must be a positive integer, got {max_iter!r}")
        axis = rw - lw
        span = np.linalg.norm(axis, axis=1)
        bad = np.flatnonzero(~(span > 1e-9))
        if bad.size:
            raise ValueError(f"left and right coincide at sample {int(bad[0])}")
        rot, t = self._b2w
        ct = rot.T @ (0.5 * (lw + rw) - t).T  # targets in base coordinates, (3, n)
        ut = rot.T @ (axis / span[:, None]).T
        out = self._solve(np.array(q.T), ct, ut, tol, int(max_iter)).T
        return out[0] if single_l else out

    def counts_from_eyes(
        self,
        left: Any,
        right: Any,
        q0: Any = None,
        *,
        tol_m: float = 1e-9,
        max_iter: int = 50,
    ) -> np.ndarray:
        """:meth:`ArmModel.angles_to_counts` of :meth:`angles_from_eyes`, int64 (N, J)."""
        q = self.angles_from_eyes(left, right, q0, tol_m=tol_m, max_iter=max_iter)
        return self.arm.angles_to_counts(q)

    # -------------------------------------------------------------------------- the solver

    def _evaluate(self, q: np.ndarray, ct: np.ndarray, ut: np.ndarray) -> list[np.ndarray]:
        """State at (J, n) angles: ``[q, c, u, Zj, Oj, ec, eu, cost, eye error]``."""
        c, u, Zj, Oj = self._head_base(q, joints=True)
        ec = ct - c
        eu = ut - u
        h = 0.5 * self.mount.ipd_m
        cc, uu, cu = _dot(ec, ec), _dot(eu, eu), np.abs(_dot(ec, eu))
        cost = cc + (_IK_AXIS_WEIGHT_M**2) * uu
        err = np.sqrt(cc + (h * h) * uu + (2.0 * h) * cu)  # max(|ec - h eu|, |ec + h eu|)
        return [q, c, u, Zj, Oj, ec, eu, cost, err]

    def _normal_equations(self, st: list[np.ndarray]) -> tuple[np.ndarray, np.ndarray]:
        """``J^T J`` (J, J, n) and ``J^T e`` (J, n) of the weighted residual, roll scaled."""
        _, c, u, Zj, Oj, ec, eu = st[:7]
        w = _IK_AXIS_WEIGHT_M
        Jc = _cross(Zj, c[:, None, :] - Oj)  # (3, J, n)
        Ju = _cross(Zj, u[:, None, :])
        Jf = np.concatenate((Jc, w * Ju))  # (6, J, n)
        nj = Jf.shape[1]
        if nj > 5:
            Jf[:, 5:] *= 1.0 / _ROLL_COST
        ef = np.concatenate((ec, w * eu))
        H = np.empty((nj, nj, Jf.shape[2]))
        for i in range(nj):
            for j in range(i, nj):
                H[i, j] = np.einsum("kn,kn->n", Jf[:, i], Jf[:, j])
                H[j, i] = H[i, j]
        g = np.einsum("kin,kn->in", Jf, ef)
        return H, g

    @staticmethod
    def _keep_better(trial: list[np.ndarray], st: list[np.ndarray]) -> np.ndarray:
        """Undo, in ``trial``, the samples whose cost did not drop; return their mask."""
        rej = ~(trial[7] < st[7])
        if np.any(rej):
            for new, old in zip(trial, st, strict=True):
                new[..., rej] = old[..., rej]
        return rej

    def _turn_base(
        self, st: list[np.ndarray], ct: np.ndarray, ut: np.ndarray, tol: float
    ) -> list[np.ndarray]:
        """Turn each start about joint 0 so that the head centre's azimuth matches the target's.

        A turn about the first joint moves the whole chain rigidly: the one large correction
        that needs no Jacobian. Kept only where it lowers the cost; starts that already meet
        ``tol`` are left alone.
        """
        al = math.radians(self.arm.alpha_deg[0])
        z = np.array([[0.0], [-math.sin(al)], [math.cos(al)]])
        o = np.array([[self.arm.a_in[0] * INCH_M], [0.0], [0.0]])
        a = st[1] - o
        b = ct - o
        a = a - z * _dot(np.broadcast_to(z, a.shape), a)
        b = b - z * _dot(np.broadcast_to(z, b.shape), b)
        zz = np.broadcast_to(z, a.shape)
        turn = np.arctan2(_dot(zz, _cross(a, b)), _dot(a, b))
        turn = np.where((_dot(a, a) > 1e-4) & (_dot(b, b) > 1e-4) & (st[8] > tol), turn, 0.0)
        q = st[0].copy()
        q[0] += turn
        trial = self._evaluate(q, ct, ut)
        self._keep_better(trial, st)
        return trial

    def _solve(
        self, q: np.ndarray, ct: np.ndarray, ut: np.ndarray, tol: float, max_iter: int
    ) -> np.ndarray:
        """Solve (J, n) start angles towards base-frame targets (3, n) block by block."""
        n = q.shape[1]
        out = q.copy()
        failed: list[np.ndarray] = []
        errors: list[np.ndarray] = []
        for lo in range(0, n, _IK_BLOCK):
            sl = slice(lo, min(lo + _IK_BLOCK, n))
            ids, err = self._solve_block(out[:, sl], ct[:, sl], ut[:, sl], tol, max_iter)
            failed.append(ids + lo)
            errors.append(err)
        fids = np.concatenate(failed) if failed else np.zeros(0, dtype=np.intp)
        if fids.size:
            ferr = np.concatenate(errors)
            k = int(np.argmin(fids))
            raise IKError(
                f"inverse kinematics did not converge for sample {int(fids[k])}: eye error "
                f"{ferr[k] * 1e3:.6g} mm ({fids.size} of {n} samples failed: out of reach, "
                f"near a singularity, or too far from the start q0)"
            )
        return out

    def _solve_block(
        self, q: np.ndarray, ct: np.ndarray, ut: np.ndarray, tol: float, max_iter: int
    ) -> tuple[np.ndarray, np.ndarray]:
        """Levenberg–Marquardt, in place on (J, n) angles ``q``.

        Returns the indices of the samples that failed and their final eye errors.
        """
        nj, n = q.shape
        ids = np.arange(n)
        st = self._turn_base(self._evaluate(q.copy(), ct, ut), ct, ut, tol)
        H, g = self._normal_equations(st)
        scale = np.max(np.einsum("iin->in", H), axis=0)
        lam, lam_lo, lam_hi = _LAM_START * scale, _LAM_MIN * scale, _LAM_MAX * scale
        eye = np.eye(nj)[:, :, None]
        failed_ids: list[np.ndarray] = [np.zeros(0, dtype=np.intp)]
        failed_err: list[np.ndarray] = [np.zeros(0)]
        for it in range(max_iter + 1):
            done = st[8] <= tol
            stalled = lam > lam_hi
            if it == max_iter:
                stalled = stalled | ~done
            drop = done | stalled
            if np.any(drop):
                q[:, ids[drop]] = st[0][:, drop]
                bad = stalled & ~done
                if np.any(bad):
                    failed_ids.append(ids[bad])
                    failed_err.append(st[8][bad])
                keep = ~drop
                ids, ct, ut = ids[keep], ct[:, keep], ut[:, keep]
                lam, lam_lo, lam_hi = lam[keep], lam_lo[keep], lam_hi[keep]
                st = [a[..., keep] for a in st]
                H, g = H[..., keep], g[..., keep]
            if ids.size == 0:
                break
            if it > 0:
                H, g = self._normal_equations(st)
            dq = _solve_spd(H + lam * eye, g)
            if nj > 5:
                dq[5:] *= 1.0 / _ROLL_COST
            trial = self._evaluate(st[0] + dq, ct, ut)
            rej = self._keep_better(trial, st)
            st = trial
            lam = np.where(rej, lam * _LAM_UP, np.maximum(lam * (1.0 / _LAM_DOWN), lam_lo))
        return np.concatenate(failed_ids), np.concatenate(failed_err)


def _solve_spd(A: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Solve ``A x = b`` for a batch of symmetric positive definite matrices.

    ``A`` is (m, m, n) and ``b`` (m, n): a Cholesky factorisation written out over the m ≤ 6
    rows, each operation vectorised over the n samples.
    """
    m = A.shape[0]
    L: list[list[np.ndarray]] = [[] for _ in range(m)]
    for i in range(m):
        for j in range(i + 1):
            s = A[i, j].copy()
            for k in range(j):
                s -= L[i][k] * L[j][k]
            if j == i:
                L[i].append(np.sqrt(np.maximum(s, 1e-300)))
            else:
                L[i].append(s / L[j][j])
    y: list[np.ndarray] = []
    for i in range(m):
        s = b[i].copy()
        for k in range(i):
            s -= L[i][k] * y[k]
        y.append(s / L[i][i])
    x: list[np.ndarray] = [np.empty(0)] * m
    for i in reversed(range(m)):
        s = y[i].copy()
        for k in range(i + 1, m):
            s -= L[k][i] * x[k]
        x[i] = s / L[i][i]
    return np.stack(x)
