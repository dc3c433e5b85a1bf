"""The rig: an arm, the head mount that carries the eyes, and the arm's place in the world.

:class:`Rig` maps joint angles to eye positions in display coordinates (and their Jacobian),
and eye positions back to joint angles through :mod:`tracker.arm.ik`.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass
from functools import cached_property
from typing import Any

import numpy as np

from tracker._checks import float_rows, float_scalar, float_tuple, is_int
from tracker._errors import TrackerInputError
from tracker.arm._linalg import cross, underflow_ok
from tracker.arm.ik import EyeSolver
from tracker.arm.model import MICROSCRIBE_3DX, ArmModel

__all__ = ["DEFAULT_MOUNT_OFFSET_M", "DEFAULT_RIGHT_AXIS", "NOMINAL_ANGLES_DEG", "HeadMount", "Rig"]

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

    offset_m: tuple[float, ...]
    right_axis: tuple[float, ...]
    ipd_m: float = 0.063

    def __post_init__(self) -> None:
        offset = float_tuple("HeadMount.offset_m", self.offset_m, 3)
        object.__setattr__(self, "offset_m", offset)
        r = float_tuple("HeadMount.right_axis", self.right_axis, 3)
        norm = math.sqrt(sum(v * v for v in r))
        if not norm > 1e-12:
            raise TrackerInputError(f"HeadMount.right_axis must be a non-zero vector, got {r}")
        object.__setattr__(self, "right_axis", tuple(v / norm for v in r))
        ipd = float_scalar("HeadMount.ipd_m", self.ipd_m)
        if not 0.0 < ipd < 0.1:
            raise TrackerInputError(f"HeadMount.ipd_m must be in (0, 0.1) metres, got {ipd}")
        object.__setattr__(self, "ipd_m", ipd)


def _rigid(value: Any) -> tuple[tuple[float, ...], ...]:
    where = "Rig.base_to_world"
    try:
        m = np.array(value, dtype=np.float64)
    except (TypeError, ValueError):
        raise TrackerInputError(f"{where} must be a 4x4 array of numbers") from None
    if m.shape != (4, 4):
        raise TrackerInputError(f"{where} must have shape (4, 4), got {m.shape}")
    if not np.all(np.isfinite(m)):
        raise TrackerInputError(f"{where} must be finite")
    if np.max(np.abs(m[3] - (0.0, 0.0, 0.0, 1.0))) > 1e-9:
        raise TrackerInputError(f"{where} must have the last row (0, 0, 0, 1), got {m[3].tolist()}")
    r = m[:3, :3]
    if np.max(np.abs(r.T @ r - np.eye(3))) > 1e-9 or np.linalg.det(r) <= 0.0:
        raise TrackerInputError(f"{where} is not rigid: its 3x3 block is not a proper rotation")
    m[3] = (0.0, 0.0, 0.0, 1.0)
    return tuple(tuple(float(v) for v in row) for row in m)


def _nominal_rad(n_joints: int) -> tuple[float, ...]:
    deg = NOMINAL_ANGLES_DEG + (0.0,) * (n_joints - len(NOMINAL_ANGLES_DEG))
    return tuple(math.radians(v) for v in deg)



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
        nom = float_tuple("Rig.nominal_angles", nom, self.arm.n_joints)
        object.__setattr__(self, "nominal_angles", nom)

    # -------------------------------------------------------------------------- construction

    @classmethod
    @underflow_ok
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
        vz = float_scalar("viewer_z_m", viewer_z_m)
        mount = HeadMount(offset_m=tuple(offset_m), right_axis=tuple(right_axis), ipd_m=ipd_m)
        if nominal_angles is None:
            nom = _nominal_rad(arm.n_joints)
        else:
            nom = float_tuple("nominal_angles", nominal_angles, arm.n_joints)
        T = arm.forward(np.array(nom))
        c = T[:3, 3] + T[:3, :3] @ np.array(mount.offset_m)
        r = T[:3, :3] @ np.array(mount.right_axis)
        up = np.array([0.0, 0.0, 1.0]) - r[2] * r
        norm = float(np.linalg.norm(up))
        if norm < 1e-6:
            raise TrackerInputError("nominal_angles: the right axis is vertical in the base frame")
        up /= norm
        rot = np.stack((r, up, np.cross(r, up)))  # rows: world x, y, z in base coordinates
        b2w = np.eye(4)
        b2w[:3, :3] = rot
        b2w[:3, 3] = np.array([0.0, 0.0, vz]) - rot @ c
        rows = tuple(tuple(row) for row in b2w.tolist())
        return cls(arm=arm, mount=mount, base_to_world=rows, nominal_angles=nom)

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

    @underflow_ok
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
        q, single = float_rows("angles", angles, self.arm.n_joints)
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

    @underflow_ok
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
        q, single = float_rows("angles", angles, self.arm.n_joints)
        c, u, Zj, Oj = self._head_base(q.T, joints=True)
        rot, _ = self._b2w
        Jc = np.einsum("ak,kin->nai", rot, cross(Zj, c[:, None, :] - Oj))
        Ju = np.einsum("ak,kin->nai", rot, cross(Zj, u[:, None, :]))
        J = np.concatenate((Jc, Ju), axis=1)
        return J[0] if single else J

    # -------------------------------------------------------------------------- inverse

    @underflow_ok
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
        lw, single_l = float_rows("left", left, 3)
        rw, _ = float_rows("right", right, 3)
        if lw.shape != rw.shape:
            raise TrackerInputError(
                f"left and right must have the same shape, got {lw.shape} and {rw.shape}"
            )
        n = lw.shape[0]
        if q0 is None:
            q = np.broadcast_to(np.array(self.nominal_angles), (n, nj))
        else:
            q0a, _ = float_rows("q0", q0, nj)
            if q0a.shape[0] not in (1, n):
                raise TrackerInputError(
                    f"q0 must have shape ({nj},) or ({n}, "
                    f"{nj}), got {q0a.shape}"
                )
            q = np.broadcast_to(q0a, (n, nj))
        tol = float_scalar("tol_m", tol_m)
        if not tol > 0.0:
            raise TrackerInputError(f"tol_m must be positive, got {tol_m!r}")
        if not is_int(max_iter) or max_iter < 1:
            raise TrackerInputError(f"max_iter must be a positive integer, got {max_iter!r}")
        axis = rw - lw
        span = np.linalg.norm(axis, axis=1)
        bad = np.flatnonzero(~(span > 1e-9))
        if bad.size:
            raise TrackerInputError(f"left and right coincide at sample {int(bad[0])}")
        rot, t = self._b2w
        ct = rot.T @ (0.5 * (lw + rw) - t).T  # targets in base coordinates, (3, n)
        ut = rot.T @ (axis / span[:, None]).T
        solver = EyeSolver(self._head_base, self.arm, self.mount.ipd_m)
        out = solver.solve(np.array(q.T), ct, ut, tol, int(max_iter)).T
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
