"""Batched inverse kinematics of the eye task: Levenberg–Marquardt over blocks of samples.

The method is in the Notes of :meth:`tracker.arm.Rig.angles_from_eyes`.
"""

from __future__ import annotations

import math
from collections.abc import Callable

import numpy as np

from tracker._errors import IKError
from tracker.arm._linalg import cross, dot, solve_spd
from tracker.arm.model import INCH_M, ArmModel

__all__ = ["EyeSolver"]

# Levenberg–Marquardt settings
_IK_AXIS_WEIGHT_M = 0.1  # length that weighs the axis residual against the centre's
_LAM_START = 1e-3  # initial damping, relative to the largest diagonal entry of J^T J
_LAM_MIN = 1e-12  # floor; keeps the rank-5 normal equations of a 6-joint arm solvable
_LAM_MAX = 1e10  # a sample whose damping climbs past this has stalled
_LAM_UP = 8.0  # damping factor after a rejected step
_LAM_DOWN = 10.0  # damping divisor after an accepted step
_ROLL_COST = 10.0  # joint-space metric weight of the redundant stylus roll
_IK_BLOCK = 8192  # samples solved together (bounded temporaries, cache-sized)

HeadBase = Callable[[np.ndarray, bool], tuple[np.ndarray, ...]]
"""``head_base(q, joints)``: for (J, n) joint angles, the head centre and right axis in base
coordinates, (3, n) each, then (when ``joints``) the joint axes and origins, (3, J, n) each."""


class EyeSolver:
    """The Levenberg–Marquardt solver of a rig's eye task, in the arm's base coordinates.

    Parameters
    ----------
    head_base : callable
        The rig's forward map (:data:`HeadBase`).
    arm : ArmModel
        The arm; its first link places the base joint, about which each start is turned first.
    ipd_m : float
        The rig's interpupillary distance, metres.
    """

    def __init__(self, head_base: HeadBase, arm: ArmModel, ipd_m: float) -> None:
        self._head_base = head_base
        self.arm = arm
        self.ipd_m = ipd_m

    def _evaluate(self, q: np.ndarray, ct: np.ndarray, ut: np.ndarray) -> list[np.ndarray]:
        """State at (J, n) angles: ``[q, c, u, Zj, Oj, ec, eu, cost, eye error]``."""
        c, u, Zj, Oj = self._head_base(q, True)
        ec = ct - c
        eu = ut - u
        h = 0.5 * self.ipd_m
        cc, uu, cu = dot(ec, ec), dot(eu, eu), np.abs(dot(ec, eu))
        cost = cc + (_IK_AXIS_WEIGHT_M**2) * uu
        err = np.sqrt(cc + (h * h) * uu + (2.0 * h) * cu)  # max(|ec - h eu|, |ec + h eu|)
        return [q, c, u, Zj, Oj, ec, eu, cost, err]

    def _normal_equations(self, st: list[np.ndarray]) -> tuple[np.ndarray, np.ndarray]:
        """``J^T J`` (J, J, n) and ``J^T e`` (J, n) of the weighted residual, roll scaled."""
        _, c, u, Zj, Oj, ec, eu = st[:7]
        w = _IK_AXIS_WEIGHT_M
        Jc = cross(Zj, c[:, None, :] - Oj)  # (3, J, n)
        Ju = cross(Zj, u[:, None, :])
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
        a = a - z * dot(np.broadcast_to(z, a.shape), a)
        b = b - z * dot(np.broadcast_to(z, b.shape), b)
        zz = np.broadcast_to(z, a.shape)
        turn = np.arctan2(dot(zz, cross(a, b)), dot(a, b))
        turn = np.where((dot(a, a) > 1e-4) & (dot(b, b) > 1e-4) & (st[8] > tol), turn, 0.0)
        q = st[0].copy()
        q[0] += turn
        trial = self._evaluate(q, ct, ut)
        self._keep_better(trial, st)
        return trial

    def solve(
        self, q: np.ndarray, ct: np.ndarray, ut: np.ndarray, tol: float, max_iter: int
    ) -> np.ndarray:
        """Solve (J, n) start angles towards base-frame targets (3, n) block by block.

        ``ct`` are the head centres and ``ut`` the unit interocular axes; a sample is done when
        both its eye errors are within ``tol`` metres. Returns the (J, n) angles.

        Raises
        ------
        IKError
            Naming the first sample that did not converge, after every sample was tried.
        """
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
            dq = solve_spd(H + lam * eye, g)
            if nj > 5:
                dq[5:] *= 1.0 / _ROLL_COST
            trial = self._evaluate(st[0] + dq, ct, ut)
            rej = self._keep_better(trial, st)
            st = trial
            lam = np.where(rej, lam * _LAM_UP, np.maximum(lam * (1.0 / _LAM_DOWN), lam_lo))
        return np.concatenate(failed_ids), np.concatenate(failed_err)
