"""The arm model: DH links and encoder resolutions, counts to angles, forward kinematics.

The link transforms are in the :mod:`tracker.arm` docstring. :data:`MICROSCRIBE_3DX` is the
MicroScribe 3DX with its published calibration.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from functools import cached_property
from typing import Any

import numpy as np

from tracker._checks import as_float_array, float_rows, float_scalar, float_tuple, int_tuple
from tracker._errors import TrackerInputError
from tracker.arm._linalg import underflow_ok

__all__ = ["INCH_M", "MICROSCRIBE_3DX", "N_LINKS", "ArmModel"]

INCH_M = 0.0254
"""One inch in metres (exact)."""

N_LINKS = 6
"""Link rows in every :class:`ArmModel` (the sixth carries the stylus)."""

_ELBOW = 2  # the link that carries the calibration angle beta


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
            raise TrackerInputError(f"ArmModel.name must be a str, got {self.name!r}")
        for fname in ("alpha_deg", "a_in", "d_in"):
            value = float_tuple(f"ArmModel.{fname}", getattr(self, fname), N_LINKS)
            object.__setattr__(self, fname, value)
        cpr = int_tuple("ArmModel.cpr", self.cpr)
        if len(cpr) not in (5, 6):
            raise TrackerInputError(
                "ArmModel.cpr must have 5 or 6 items (one "
                f"a joint), got {len(cpr)}"
            )
        for k, c in enumerate(cpr):
            if c <= 0:
                raise TrackerInputError(f"ArmModel.cpr[{k}] must be a positive integer, got {c}")
        object.__setattr__(self, "cpr", cpr)
        home = int_tuple("ArmModel.home_counts", self.home_counts)
        if len(home) != len(cpr):
            raise TrackerInputError(
                f"ArmModel.home_counts must have {len(cpr)} items (one a joint, as cpr), "
                f"got {len(home)}"
            )
        object.__setattr__(self, "home_counts", home)
        object.__setattr__(self, "beta_deg", float_scalar("ArmModel.beta_deg", self.beta_deg))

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

    @underflow_ok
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
            raise TrackerInputError(
                f"counts must be numbers of shape (..., {self.n_joints}), "
                f"got dtype {arr.dtype} and shape {arr.shape}"
            )
        if arr.dtype.kind == "f" and not np.all(np.isfinite(arr)):
            raise TrackerInputError("counts must be finite")
        # Exactness of the round trip: int64 -> float64 is exact below 2**53; the multiply
        # here and the divide in angles_to_counts are each correctly rounded, so
        # (k * s) / s = k (1 + e) with |e| <= 2**-52 (1 + 2**-53); for |k| <= 2**50 the error
        # is below 1/4 and rint() recovers k.
        return arr.astype(np.float64) * self.radians_per_count

    @underflow_ok
    def angles_to_counts(self, angles: Any) -> np.ndarray:
        """Encoder counts, rounded to nearest, from joint angles in radians.

        Parameters
        ----------
        angles : array_like, shape (..., J)

        Returns
        -------
        ndarray of int64, shape (..., J)
        """
        arr = as_float_array("angles", angles)
        if arr.ndim == 0 or arr.shape[-1] != self.n_joints:
            raise TrackerInputError(
                "angles must have shape (..., "
                f"{self.n_joints}), got {arr.shape}"
            )
        k = np.rint(arr / self.radians_per_count)
        if np.any(np.abs(k) >= 2.0**62):
            raise TrackerInputError("angles are too large to express as int64 counts")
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
                raise TrackerInputError(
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

    @underflow_ok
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
        q, single = float_rows("angles", angles, self.n_joints)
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
