"""The vertical columns of a latched line table, fused in numba (the numpy reference is
:meth:`renderer_sim.simulator2.JITRenderer2._t_columns`).

For each line of a :class:`~renderer_sim._linetable.LineTable`: the pose it latched (the
newest timeline entry at its host update), the true eye at its middle photon time, the
coefficients ``t0``/``dt`` in float and fixed point, whether ``t`` leaves the rows, the
vertical registration error and the vertical swim: the same arithmetic, in the same order, as
the numpy reference, one line at a time without (F, L, 3) temporaries (tested equal).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from renderer_sim.kernels import HAVE_NUMBA

__all__ = ["TSpec", "t_table_numba"]


@dataclass(frozen=True)
class TSpec:
    """What the vertical columns need beside the line table (built by the renderer)."""

    rows: np.ndarray  # (L,) view rows of the drawn lines
    top_m: float
    pitch: float
    y0: float
    t_spacing: float
    capture_z: float
    min_z: float
    fixed: bool
    one: int
    s_limit: int
    ds_limit: int
    width: int
    xa: int
    xb: int
    n_rows: int
    m1: float
    m2: float
    swim_z: float
    swim_y: float


if HAVE_NUMBA:
    from numba import njit

    from renderer_sim._linetable import _count_le

    @njit(cache=True, inline="always")
    def _t_of(ey, ez, row, top_m, pitch, y0, tsp, cap, min_z):
        if ez < min_z:
            ez = min_z
        k = 1.0 - cap / ez
        y_scr = top_m - (np.float64(row) + 0.5) * pitch
        return (y0 - (y_scr * k + ey * (cap / ez))) / tsp

    @njit(cache=True, inline="always")
    def _screen_y(ey, ez, depth, y, min_z):
        if ez < min_z:
            ez = min_z
        return ey + (y - ey) * ez / (ez - depth)

    @njit(cache=True)
    def _t_table_nb(upd, eye, ph0, ph1, rows, tl_t, tl_left, tl_right, tr_key, tr_left,
                    tr_right, top_m, pitch, y0, tsp, cap, min_z, fixed, one_i, s_limit,
                    ds_limit, width, xa, xb, nr, m1, m2, swim_z, swim_y,
                    o_t0, o_dt, o_t0fx, o_dtfx, o_cl, o_rms, o_max, o_swim):
        nf, nl = upd.shape
        m = tl_t.shape[0]
        mk = tr_key.shape[0]
        one = float(one_i)
        lim = s_limit / one
        dlim = ds_limit / one
        w1 = max(width - 1, 1)
        for fi in range(nf):
            for li in range(nl):
                e = eye[fi, li]
                idx = _count_le(tl_t, upd[fi, li]) - 1
                idx = min(max(idx, 0), m - 1)
                if e == 0:
                    uy, uz = tl_left[idx, 1], tl_left[idx, 2]
                elif e == 1:
                    uy, uz = tl_right[idx, 1], tl_right[idx, 2]
                else:
                    uy = 0.5 * (tl_left[idx, 1] + tl_right[idx, 1])
                    uz = 0.5 * (tl_left[idx, 2] + tl_right[idx, 2])
                q = ph0[fi, li] + (ph1[fi, li] - ph0[fi, li]) // 2
                i = min(max(_count_le(tr_key, q) - 1, 0), mk - 1)
                j = min(i + 1, mk - 1)
                span = tr_key[j] - tr_key[i]
                w = (q - tr_key[i]) / span if span > 0 else 0.0
                w = min(max(w, 0.0), 1.0)
                ly = tr_left[i, 1] * (1 - w) + tr_left[j, 1] * w
                lz = tr_left[i, 2] * (1 - w) + tr_left[j, 2] * w
                ry = tr_right[i, 1] * (1 - w) + tr_right[j, 1] * w
                rz = tr_right[i, 2] * (1 - w) + tr_right[j, 2] * w
                if e == 0:
                    ty, tz = ly, lz
                elif e == 1:
                    ty, tz = ry, rz
                else:
                    ty, tz = 0.5 * (ly + ry), 0.5 * (lz + rz)
                row = rows[li]
                t0 = _t_of(uy, uz, row, top_m, pitch, y0, tsp, cap, min_z)
                dt = 0.0
                if fixed:
                    end = t0 + dt * (width - 1)
                    t0c = min(max(t0, -lim), lim)
                    endc = min(max(end, -lim), lim)
                    moved = (t0c != t0) or (endc != end)
                    dtc = (endc - t0c) / w1 if moved else dt
                    dtc = min(max(dtc, -dlim), dlim)
                    t0fx = np.int64(np.rint(t0c * one))
                    dtfx = np.int64(np.rint(dtc * one))
                    e0 = t0fx + dtfx * xa
                    e1 = t0fx + dtfx * (xb - 1)
                    cl = min(e0, e1) < 0 or max(e0, e1) > (nr - 1) * one_i
                    t0u = float(t0fx) / one
                    dtu = float(dtfx) / one
                else:
                    t0fx = dtfx = np.int64(0)
                    f0 = t0 + dt * xa
                    f1 = t0 + dt * (xb - 1)
                    cl = min(f0, f1) < 0 or max(f0, f1) > nr - 1.0
                    t0u, dtu = t0, dt
                tt0 = _t_of(ty, tz, row, top_m, pitch, y0, tsp, cap, min_z)
                c = t0u - tt0
                d = dtu - 0.0
                o_t0[fi, li] = t0u
                o_dt[fi, li] = dtu
                o_t0fx[fi, li] = t0fx
                o_dtfx[fi, li] = dtfx
                o_cl[fi, li] = cl and nr > 1
                o_rms[fi, li] = np.sqrt(max(c * c + 2.0 * c * d * m1 + d * d * m2, 0.0))
                o_max[fi, li] = max(abs(c + d * xa), abs(c + d * (xb - 1)))
                o_swim[fi, li] = (_screen_y(uy, uz, swim_z, swim_y, min_z)
                                  - _screen_y(ty, tz, swim_z, swim_y, min_z)) / pitch


def t_table_numba(sp: TSpec, update_ns: np.ndarray, eye: np.ndarray, photon_first_ns: np.ndarray,
                  photon_last_ns: np.ndarray, tl_t, tl_left, tl_right, tr_key, tr_left,
                  tr_right) -> dict[str, np.ndarray]:
    """The vertical columns, each (F, L), as the numpy reference computes them."""
    shape = update_ns.shape
    f64 = lambda: np.empty(shape, dtype=np.float64)  # noqa: E731
    i64 = lambda: np.empty(shape, dtype=np.int64)  # noqa: E731
    out = {"t0": f64(), "dt": f64(), "t0_fx": i64(), "dt_fx": i64(),
           "t_clamped": np.empty(shape, dtype=np.bool_), "t_err_rms": f64(),
           "t_err_max": f64(), "swim_v_px": f64()}
    c = np.ascontiguousarray
    _t_table_nb(c(update_ns), c(eye), c(photon_first_ns), c(photon_last_ns), c(sp.rows),
                c(tl_t), c(tl_left), c(tl_right), c(tr_key), c(tr_left), c(tr_right),
                sp.top_m, sp.pitch, sp.y0, sp.t_spacing, sp.capture_z, sp.min_z, sp.fixed,
                sp.one, sp.s_limit, sp.ds_limit, sp.width, sp.xa, sp.xb, sp.n_rows, sp.m1,
                sp.m2, sp.swim_z, sp.swim_y, out["t0"], out["dt"], out["t0_fx"], out["dt_fx"],
                out["t_clamped"], out["t_err_rms"], out["t_err_max"], out["swim_v_px"])
    return out
