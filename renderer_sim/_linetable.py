"""The per-line table of latched policies: latch, host update, pose, coefficients, metrics.

For every drawn line of every frame in a batch this computes what the hardware latched and
what it should have shown: the latch and host-update times, the pose used and when it was
true, the coefficients (float and fixed point), the photon times of the line's first and last
pixels, and the registration error and swim against the true eye. It is the whole of
metrics-only mode and the bookkeeping of full rendering.

Two implementations give the same numbers: :func:`line_table_numpy`, vectorised and short,
and :func:`line_table_numba`, a fused loop for simulated-observer studies that run thousands
of sessions (no (F, L) temporaries, coefficients shared by lines of the same host update).

Exact time in the numba loop
----------------------------
``ns(tick) = floor(tick · 10**9 / clock)``. Per frame, with frame-start tick ``T``, the host
splits ``T = q·clock + r`` and ``r·10**9 = c1·clock + c2`` once (integers); a line's offset
``o`` ticks into the frame then gives ``ns = q·10**9 + c1 + floor((c2 + o·10**9) / clock)``.
The numerator is below 2**53, so it and ``clock`` are exact doubles, and the quotient's distance
from the nearest integer is either 0 or at least ``1/clock``, far above its rounding error:
the float floor is the exact integer floor. Host updates use the same argument.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from renderer_sim.geometry import (
    FLAG_EYE_BEHIND_SCREEN,
    FLAG_EYE_TOO_NEAR,
    FLAG_REGISTER_CLAMP,
)
from renderer_sim.kernels import HAVE_NUMBA

__all__ = [
    "SUMMARY_COLUMNS",
    "LineTable",
    "TableSpec",
    "clamped_lines",
    "line_table_numba",
    "line_table_numpy",
    "summarize_table",
]

FLAG_NO_POSE_YET = 8
_POLICY = {"scanline": 1, "lines": 2, "frame": 3}
_STEREO = {None: 0, "line": 1, "field": 2}


@dataclass(frozen=True)
class TableSpec:
    """Everything constant across frames (built by the renderer)."""

    lines: np.ndarray  # (L,) raster lines drawn
    stereo: int  # 0 mono, 1 line, 2 field
    policy: int  # 1 scanline, 2 lines:N, 3 frame:K
    policy_n: int
    h_total: int
    v_total: int
    h_active: int
    h_front: int
    clock: int
    t0_ns: int
    period: int
    delay: int
    phase: int
    pitch: float
    spacing: float
    capture_z: float
    left_m: float
    x0: float
    width: int
    min_z: float
    fixed: bool
    frac_bits: int
    s_limit: int
    ds_limit: int
    xa: int
    xb: int
    x_off: int
    swim_z: float
    swim_x: float
    n_views: int = 0  # views of the light field: a line drawn outside [0, n-1] is clamped


@dataclass
class LineTable:
    """Per-line arrays, each (F, L)."""

    eye: np.ndarray
    latch_ns: np.ndarray
    update_ns: np.ndarray
    sample_ns: np.ndarray
    injected_ns: np.ndarray
    photon_first_ns: np.ndarray
    photon_last_ns: np.ndarray
    s0: np.ndarray
    ds: np.ndarray
    s0_fx: np.ndarray
    ds_fx: np.ndarray
    flags: np.ndarray
    s_err_rms: np.ndarray
    s_err_max: np.ndarray
    swim_px: np.ndarray

    @classmethod
    def empty(cls, f: int, n: int) -> LineTable:
        i = lambda: np.zeros((f, n), dtype=np.int64)  # noqa: E731
        d = lambda: np.zeros((f, n), dtype=np.float64)  # noqa: E731
        return cls(i(), i(), i(), i(), i(), i(), i(), d(), d(), i(), i(), i(), d(), d(), d())


def _moments(xa: int, xb: int) -> tuple[float, float]:
    """Mean of x and of x² over integers in [xa, xb), in closed form."""
    n = xb - xa
    m1 = (xa + xb - 1) / 2.0

    def sq(k: int) -> int:  # sum of x² for x in [0, k)
        return (k - 1) * k * (2 * k - 1) // 6

    m2 = (sq(xb) - sq(xa)) / n
    return m1, m2


# --------------------------------------------------------------------------- numpy reference
def _ticks_to_ns(ticks: np.ndarray, clock: int) -> np.ndarray:
    q, r = np.divmod(ticks, clock)
    return q * 1_000_000_000 + (r * 1_000_000_000) // clock


def _coeffs(ex, ez, sp: TableSpec):
    flags = np.where(ez <= 0, FLAG_EYE_BEHIND_SCREEN | FLAG_EYE_TOO_NEAR,
                     np.where(ez < sp.min_z, FLAG_EYE_TOO_NEAR, 0)).astype(np.int64)
    ez = np.maximum(ez, sp.min_z)
    k = 1.0 - sp.capture_z / ez
    ds = (sp.pitch / sp.spacing) * k
    s0 = ((sp.left_m + 0.5 * sp.pitch) * k + ex * (sp.capture_z / ez) - sp.x0) / sp.spacing
    return s0, ds, flags


def _quantize(s0, ds, sp: TableSpec):
    one = float(1 << sp.frac_bits)
    lim = sp.s_limit / one
    w1 = max(sp.width - 1, 1)
    end = s0 + ds * (sp.width - 1)
    s0c = np.minimum(np.maximum(s0, -lim), lim)
    endc = np.minimum(np.maximum(end, -lim), lim)
    moved = (s0c != s0) | (endc != end)
    dsc = np.where(moved, (endc - s0c) / w1, ds)
    dlim = sp.ds_limit / one
    dmoved = np.abs(dsc) > dlim
    dsc = np.minimum(np.maximum(dsc, -dlim), dlim)
    s0_fx = np.rint(s0c * one).astype(np.int64)
    ds_fx = np.rint(dsc * one).astype(np.int64)
    return s0_fx, ds_fx, np.where(moved | dmoved, FLAG_REGISTER_CLAMP, 0).astype(np.int64)


def _screen_x(ex, ez, sp: TableSpec):
    ez = np.maximum(ez, sp.min_z)
    return ex + (sp.swim_x - ex) * ez / (ez - sp.swim_z)


def _pick(eye, left, right):
    c = 0.5 * (left + right)
    return np.where(eye == 0, left, np.where(eye == 1, right, c))


def _interp(key, left, right, q):
    i = np.clip(np.searchsorted(key, q, side="right") - 1, 0, key.size - 1)
    j = np.minimum(i + 1, key.size - 1)
    span = key[j] - key[i]
    w = np.where(span > 0, (q - key[i]) / np.where(span > 0, span, 1), 0.0)
    w = np.clip(w, 0.0, 1.0)
    with np.errstate(under="ignore"):  # subnormal poses are harmless
        lo = left[i] * (1 - w[..., None]) + left[j] * w[..., None]
        ro = right[i] * (1 - w[..., None]) + right[j] * w[..., None]
    return lo, ro


def line_table_numpy(sp: TableSpec, frames: np.ndarray, tl_t, tl_samp, tl_left, tl_right,
                     tr_key, tr_left, tr_right) -> LineTable:
    """Vectorised reference over frames (F,) and lines (L,)."""
    f = np.asarray(frames, dtype=np.int64)[:, None]
    y = sp.lines[None, :]
    ht, vt = sp.h_total, sp.v_total
    if sp.stereo == 0:
        eye = np.full((f.shape[0], y.shape[1]), 2, dtype=np.int64)
    elif sp.stereo == 1:
        eye = np.broadcast_to(y % 2, (f.shape[0], y.shape[1])).astype(np.int64)
    else:
        eye = np.broadcast_to(f % 2, (f.shape[0], y.shape[1])).astype(np.int64)
    if sp.policy == 2:
        ly, lf_ = y - y % sp.policy_n, f
    elif sp.policy == 3:
        ly, lf_ = np.zeros_like(y), f - sp.policy_n
    else:
        ly, lf_ = y, f
    latch_tick = (lf_ * vt + ly) * ht - ht + sp.h_active + sp.h_front
    latch = sp.t0_ns + _ticks_to_ns(np.broadcast_to(latch_tick, eye.shape), sp.clock)
    update = sp.phase + ((latch - sp.delay - sp.phase) // sp.period) * sp.period
    idx = np.maximum(np.searchsorted(tl_t, update, side="right") - 1, 0)
    flags = np.where(update < tl_t[0], FLAG_NO_POSE_YET, 0).astype(np.int64)
    used = _pick(eye[..., None], tl_left[idx], tl_right[idx])
    s0, ds, fl = _coeffs(used[..., 0], used[..., 2], sp)
    flags |= fl
    if sp.fixed:
        s0_fx, ds_fx, fq = _quantize(s0, ds, sp)
        flags |= fq
        one = float(1 << sp.frac_bits)
        s0, ds = s0_fx / one, ds_fx / one
    else:
        s0_fx = np.zeros_like(idx)
        ds_fx = np.zeros_like(idx)
    pix0 = (f * vt + y) * ht + sp.xa + sp.x_off
    ph_first = sp.t0_ns + _ticks_to_ns(pix0, sp.clock)
    ph_last = sp.t0_ns + _ticks_to_ns(pix0 + (sp.xb - 1 - sp.xa), sp.clock)
    ph_mid = ph_first + (ph_last - ph_first) // 2
    lt, rt = _interp(tr_key, tr_left, tr_right, ph_mid)
    true = _pick(eye[..., None], lt, rt)
    s0t, dst, _ = _coeffs(true[..., 0], true[..., 2], sp)
    c, d = s0 - s0t, ds - dst
    m1, m2 = _moments(sp.xa, sp.xb)
    rms = np.sqrt(np.maximum(c * c + 2.0 * c * d * m1 + d * d * m2, 0.0))
    mx = np.maximum(np.abs(c + d * sp.xa), np.abs(c + d * (sp.xb - 1)))
    swim = (_screen_x(used[..., 0], used[..., 2], sp)
            - _screen_x(true[..., 0], true[..., 2], sp)) / sp.pitch
    return LineTable(eye, latch, update, tl_samp[idx], tl_t[idx] - tl_samp[idx], ph_first,
                     ph_last, s0, ds, s0_fx, ds_fx, flags, rms, mx, swim)


# --------------------------------------------------------------------------- numba
if HAVE_NUMBA:
    from numba import njit, prange

    @njit(cache=True, inline="always")
    def _floor_div(num, den, inv):
        """floor(num / den) for int64 num (|num| < 2**53) and den > 0: a reciprocal multiply,
        then one integer correction step, so the result is exact."""
        q = np.int64(np.floor(np.float64(num) * inv))
        r = num - q * den
        if r < 0:
            q -= 1
        elif r >= den:
            q += 1
        return q

    @njit(cache=True, inline="always")
    def _count_le(arr, value):
        """Number of entries of the sorted ``arr`` that are <= ``value`` (a bisection)."""
        lo, hi = 0, arr.shape[0]
        while lo < hi:
            mid = (lo + hi) // 2
            if arr[mid] <= value:
                lo = mid + 1
            else:
                hi = mid
        return lo

    @njit(cache=True, inline="always")
    def _ns_in_frame(base, c2, off, clock, inv_clock):
        # base + floor((c2 + off·1e9) / clock), exact (see the module notes)
        return base + _floor_div(c2 + off * 1_000_000_000, clock, inv_clock)

    @njit(cache=True, inline="always")
    def _frame_base(frame, frame_ticks, clock):
        t = frame * frame_ticks
        q = t // clock
        r = t - q * clock
        rr = r * 1_000_000_000
        c1 = rr // clock
        c2 = rr - c1 * clock
        return q * 1_000_000_000 + c1, c2

    @njit(cache=True)
    def _coeffs_nb(ex, ez, pitch, spacing, cap, left_m, x0, min_z):
        fl = 0
        if ez <= 0.0:
            fl = FLAG_EYE_BEHIND_SCREEN | FLAG_EYE_TOO_NEAR
        elif ez < min_z:
            fl = FLAG_EYE_TOO_NEAR
        if ez < min_z:
            ez = min_z
        k = 1.0 - cap / ez
        ds = (pitch / spacing) * k
        s0 = ((left_m + 0.5 * pitch) * k + ex * (cap / ez) - x0) / spacing
        return s0, ds, fl

    @njit(cache=True)
    def _screen_x_nb(ex, ez, min_z, sx, sz):
        if ez < min_z:
            ez = min_z
        return ex + (sx - ex) * ez / (ez - sz)

    @njit(parallel=True, cache=True)
    def _table_nb(frames, lines, stereo, pol, pol_n, ht, vt, ha, hf, clock, t0, period, delay,
                  phase, tl_t, tl_samp, tl_left, tl_right, tr_key, tr_left, tr_right, pitch,
                  spacing, cap, left_m, x0, width, min_z, fixed, frac_bits, s_limit, ds_limit,
                  xa, xb, x_off, swim_z, swim_x, n_views, m1, m2, want_lines, summ,
                  o_eye, o_latch, o_update, o_sample, o_inj, o_ph0, o_ph1, o_s0, o_ds, o_s0fx,
                  o_dsfx, o_flags, o_rms, o_max, o_swim):
        nf = frames.shape[0]
        nl = lines.shape[0]
        ftk = ht * vt
        inv_clock = 1.0 / np.float64(clock)
        inv_period = 1.0 / np.float64(period)
        one = np.float64(1 << frac_bits)
        lim = s_limit / one
        dlim = ds_limit / one
        w1 = max(width - 1, 1)
        m = tl_t.shape[0]
        mk = tr_key.shape[0]
        for fi in prange(nf):
            f = frames[fi]
            base, c2 = _frame_base(f, ftk, clock)
            lf = f - pol_n if pol == 3 else f
            lbase, lc2 = _frame_base(lf, ftk, clock)
            prev_u = np.int64(-(2**62))
            ti = -1
            idx = 0
            s0 = ds = 0.0
            s0fx = dsfx = np.int64(0)
            fl_u = 0
            ux = uz = 0.0
            last_eye = -1
            # Truth pointer: bisect once for the frame's first photon time, then walk.
            t_first = t0 + _ns_in_frame(base, c2, lines[0] * ht + xa + x_off, clock, inv_clock)
            ki = max(_count_le(tr_key, t_first) - 1, 0)
            a_lat = 0.0
            m_lat = np.int64(-(2**62))
            a_rms2 = 0.0
            m_err = 0.0
            a_swim2 = 0.0
            m_swim = 0.0
            n_flag = 0
            n_nopose = 0
            n_clamp = 0
            cl_u = False
            for li in range(nl):
                y = lines[li]
                if stereo == 0:
                    eye = 2
                elif stereo == 1:
                    eye = y % 2
                else:
                    eye = f % 2
                if pol == 2:
                    ly = y - y % pol_n
                elif pol == 3:
                    ly = 0
                else:
                    ly = y
                # latch tick offset within frame lf (may be negative for line 0)
                latch = t0 + _ns_in_frame(lbase, lc2, ly * ht - ht + ha + hf, clock, inv_clock)
                k = _floor_div(latch - delay - phase, period, inv_period)
                upd = phase + k * period
                if upd != prev_u or eye != last_eye:
                    if upd != prev_u:
                        # newest timeline entry at or before upd (walk, or bisect if behind)
                        if ti < 0 or tl_t[min(ti, m - 1)] > upd:
                            ti = _count_le(tl_t, upd) - 1
                        while ti + 1 < m and tl_t[ti + 1] <= upd:
                            ti += 1
                    idx = ti if ti >= 0 else 0
                    fl_u = FLAG_NO_POSE_YET if upd < tl_t[0] else 0
                    if eye == 0:
                        ux = tl_left[idx, 0]
                        uz = tl_left[idx, 2]
                    elif eye == 1:
                        ux = tl_right[idx, 0]
                        uz = tl_right[idx, 2]
                    else:
                        ux = 0.5 * (tl_left[idx, 0] + tl_right[idx, 0])
                        uz = 0.5 * (tl_left[idx, 2] + tl_right[idx, 2])
                    s0, ds, fc = _coeffs_nb(ux, uz, pitch, spacing, cap, left_m, x0, min_z)
                    fl_u |= fc
                    if fixed:
                        end = s0 + ds * (width - 1)
                        s0c = min(max(s0, -lim), lim)
                        endc = min(max(end, -lim), lim)
                        moved = (s0c != s0) or (endc != end)
                        dsc = (endc - s0c) / w1 if moved else ds
                        dmoved = abs(dsc) > dlim
                        dsc = min(max(dsc, -dlim), dlim)
                        s0fx = np.int64(np.rint(s0c * one))
                        dsfx = np.int64(np.rint(dsc * one))
                        if moved or dmoved:
                            fl_u |= FLAG_REGISTER_CLAMP
                        s0 = s0fx / one
                        ds = dsfx / one
                    if n_views <= 0:
                        cl_u = False
                    elif fixed:
                        e0 = s0fx + dsfx * xa
                        e1 = s0fx + dsfx * (xb - 1)
                        top = np.int64(n_views - 1) << np.int64(frac_bits)
                        cl_u = bool(min(e0, e1) < 0 or max(e0, e1) > top)
                    else:
                        f0 = s0 + ds * np.float64(xa)
                        f1 = s0 + ds * np.float64(xb - 1)
                        cl_u = bool(min(f0, f1) < 0.0 or max(f0, f1) > n_views - 1.0)
                    prev_u = upd
                    last_eye = eye
                off0 = y * ht + xa + x_off
                ph0 = t0 + _ns_in_frame(base, c2, off0, clock, inv_clock)
                ph1 = t0 + _ns_in_frame(base, c2, off0 + (xb - 1 - xa), clock, inv_clock)
                phm = ph0 + (ph1 - ph0) // 2
                # truth at the middle photon time (walk forward; lines are in time order)
                while ki + 1 < mk and tr_key[ki + 1] <= phm:
                    ki += 1
                i = ki if tr_key[ki] <= phm else 0
                j = min(i + 1, mk - 1)
                span = tr_key[j] - tr_key[i]
                w = (phm - tr_key[i]) / span if span > 0 else 0.0
                w = min(max(w, 0.0), 1.0)
                if eye == 0:
                    tx = tr_left[i, 0] * (1 - w) + tr_left[j, 0] * w
                    tz = tr_left[i, 2] * (1 - w) + tr_left[j, 2] * w
                elif eye == 1:
                    tx = tr_right[i, 0] * (1 - w) + tr_right[j, 0] * w
                    tz = tr_right[i, 2] * (1 - w) + tr_right[j, 2] * w
                else:
                    lx = tr_left[i, 0] * (1 - w) + tr_left[j, 0] * w
                    lz = tr_left[i, 2] * (1 - w) + tr_left[j, 2] * w
                    rx = tr_right[i, 0] * (1 - w) + tr_right[j, 0] * w
                    rz = tr_right[i, 2] * (1 - w) + tr_right[j, 2] * w
                    tx = 0.5 * (lx + rx)
                    tz = 0.5 * (lz + rz)
                s0t, dst, _ = _coeffs_nb(tx, tz, pitch, spacing, cap, left_m, x0, min_z)
                c = s0 - s0t
                d = ds - dst
                rms = np.sqrt(max(c * c + 2.0 * c * d * m1 + d * d * m2, 0.0))
                emax = max(abs(c + d * xa), abs(c + d * (xb - 1)))
                swim = (_screen_x_nb(ux, uz, min_z, swim_x, swim_z)
                        - _screen_x_nb(tx, tz, min_z, swim_x, swim_z)) / pitch
                samp = tl_samp[idx]
                if fl_u & FLAG_NO_POSE_YET:
                    n_nopose += 1  # no latency: the pose held is not one of its time
                else:
                    a_lat += np.float64((ph0 - samp) + (ph1 - samp))
                    m_lat = max(m_lat, ph1 - samp, ph0 - samp)
                if cl_u:
                    n_clamp += 1
                a_rms2 += rms * rms
                m_err = max(m_err, emax)
                a_swim2 += swim * swim
                m_swim = max(m_swim, abs(swim))
                if fl_u != 0:
                    n_flag += 1
                if want_lines:
                    o_eye[fi, li] = eye
                    o_latch[fi, li] = latch
                    o_update[fi, li] = upd
                    o_sample[fi, li] = samp
                    o_inj[fi, li] = tl_t[idx] - samp
                    o_ph0[fi, li] = ph0
                    o_ph1[fi, li] = ph1
                    o_s0[fi, li] = s0
                    o_ds[fi, li] = ds
                    o_s0fx[fi, li] = s0fx
                    o_dsfx[fi, li] = dsfx
                    o_flags[fi, li] = fl_u
                    o_rms[fi, li] = rms
                    o_max[fi, li] = emax
                    o_swim[fi, li] = swim
            n_pose = nl - n_nopose
            summ[fi, 0] = 0.5e-6 * a_lat / n_pose if n_pose > 0 else np.nan
            summ[fi, 1] = 1e-6 * np.float64(m_lat) if n_pose > 0 else np.nan
            summ[fi, 2] = np.sqrt(a_rms2 / nl)
            summ[fi, 3] = m_err
            summ[fi, 4] = np.sqrt(a_swim2 / nl)
            summ[fi, 5] = m_swim
            summ[fi, 6] = n_flag
            summ[fi, 7] = n_nopose
            summ[fi, 8] = n_clamp


#: Columns of the per-frame summary that metrics-only mode returns. The latency columns
#: leave out lines flagged ``FLAG_NO_POSE_YET`` (NaN where a frame has no other line);
#: ``no_pose_lines`` counts those, ``clamped_lines`` the lines drawn partly or wholly outside
#: the light field's views (shown at view 0 or N-1; their ``s_err`` and swim are of the
#: unclamped coefficients).
SUMMARY_COLUMNS = ("latency_mean_ms", "latency_max_ms", "s_err_rms", "s_err_max",
                   "swim_rms_px", "swim_max_px", "flagged_lines", "no_pose_lines",
                   "clamped_lines")


def clamped_lines(sp: TableSpec, s0: np.ndarray, ds: np.ndarray, s0_fx: np.ndarray,
                  ds_fx: np.ndarray) -> np.ndarray:
    """Which lines some pixel of is outside views ``[0, n_views - 1]`` (as the kernels clamp:
    fixed point when ``sp.fixed``, else float); ``s`` is linear in x, so the line's ends
    decide. All False when ``sp.n_views`` is unknown (0)."""
    if sp.n_views <= 0:
        return np.zeros(np.shape(s0), dtype=bool)
    if sp.fixed:
        e0, e1 = s0_fx + ds_fx * sp.xa, s0_fx + ds_fx * (sp.xb - 1)
        top = (sp.n_views - 1) << sp.frac_bits
        return (np.minimum(e0, e1) < 0) | (np.maximum(e0, e1) > top)
    f0, f1 = s0 + ds * np.float64(sp.xa), s0 + ds * np.float64(sp.xb - 1)
    return (np.minimum(f0, f1) < 0.0) | (np.maximum(f0, f1) > sp.n_views - 1.0)


def summarize_table(t: LineTable, sp: TableSpec | None = None) -> np.ndarray:
    """Per-frame summaries (F, 9) of a line table, in :data:`SUMMARY_COLUMNS` order
    (``clamped_lines`` needs ``sp``; 0 without it)."""
    lat0 = t.photon_first_ns - t.sample_ns
    lat1 = t.photon_last_ns - t.sample_ns
    n = t.s0.shape[1]
    posed = (t.flags & FLAG_NO_POSE_YET) == 0
    n_pose = posed.sum(axis=1)
    some = n_pose > 0
    lat_sum = np.where(posed, lat0 + lat1, 0).astype(np.float64).sum(axis=1)
    lat_max = np.where(posed, np.maximum(lat0, lat1), np.iinfo(np.int64).min).max(axis=1)
    clamp = (clamped_lines(sp, t.s0, t.ds, t.s0_fx, t.ds_fx) if sp is not None
             else np.zeros(t.s0.shape, dtype=bool))
    return np.column_stack([
        np.where(some, 0.5e-6 * lat_sum / np.maximum(n_pose, 1), np.nan),
        np.where(some, 1e-6 * lat_max.astype(np.float64), np.nan),
        np.sqrt((t.s_err_rms**2).sum(axis=1) / n),
        t.s_err_max.max(axis=1),
        np.sqrt((t.swim_px**2).sum(axis=1) / n),
        np.abs(t.swim_px).max(axis=1),
        np.count_nonzero(t.flags, axis=1).astype(np.float64),
        (n - n_pose).astype(np.float64),
        clamp.sum(axis=1).astype(np.float64),
    ])


def line_table_numba(sp: TableSpec, frames: np.ndarray, tl_t, tl_samp, tl_left, tl_right,
                     tr_key, tr_left, tr_right, *, lines: bool = True
                     ) -> tuple[LineTable | None, np.ndarray]:
    """The fused loop: the same numbers as :func:`line_table_numpy`, plus the per-frame
    summaries of :func:`summarize_table`. With ``lines=False`` only the summaries are made
    (metrics-only studies), which saves writing 15 arrays per line."""
    frames = np.ascontiguousarray(frames, dtype=np.int64)
    nf = frames.size
    t = LineTable.empty(nf if lines else 1, sp.lines.size if lines else 1)
    summ = np.zeros((nf, len(SUMMARY_COLUMNS)), dtype=np.float64)
    m1, m2 = _moments(sp.xa, sp.xb)
    _table_nb(frames, sp.lines, sp.stereo, sp.policy, sp.policy_n, sp.h_total, sp.v_total,
              sp.h_active, sp.h_front, sp.clock, sp.t0_ns, sp.period, sp.delay, sp.phase,
              tl_t, tl_samp, tl_left, tl_right, tr_key, tr_left, tr_right, sp.pitch,
              sp.spacing, sp.capture_z, sp.left_m, sp.x0, sp.width, sp.min_z, sp.fixed,
              sp.frac_bits, sp.s_limit, sp.ds_limit, sp.xa, sp.xb, sp.x_off, sp.swim_z,
              sp.swim_x, sp.n_views, m1, m2, lines, summ, t.eye, t.latch_ns, t.update_ns,
              t.sample_ns, t.injected_ns, t.photon_first_ns, t.photon_last_ns, t.s0, t.ds, t.s0_fx,
              t.ds_fx, t.flags, t.s_err_rms, t.s_err_max, t.swim_px)
    return (t if lines else None), summ
