"""Pixel kernels of the 2-axis light field: a numpy reference and numba, bit-exact.

As :mod:`renderer_sim.kernels`, with a light field ``lf[t, s, y, x]`` of R rows × C columns of
views. Entry ``i`` draws view row ``rows[i]`` into raster line ``lines_y[i]``, channel
``chan[i]``; at view column ``x`` the camera coordinates are ``s = s0 + x·ds`` and
``t = t0 + x·dt`` (fixed point, ``F`` fraction bits, latched per line), and the pixel is the
bilinear blend of four views with the top ``B`` bits of each fraction::

    i, ws = s >> F, (s >> (F - B)) & (2**B - 1)        # and j, wt from t
    h0 = v[j, i] * (2**B - ws) + v[j, i + 1] * ws      # unrounded, scaled by 2**B
    h1 = v[j + 1, i] * (2**B - ws) + v[j + 1, i + 1] * ws
    p = (h0 * (2**B - wt) + h1 * wt + 2**(2B - 1)) >> 2B

Each axis is clamped as the 1-axis ``s`` is: below view 0 the weight is 0 at view 0, above the
last view it is the last view. With ``wt = 0`` (or one row, where ``h0 = h1``)
``p = (h0 + 2**(B - 1)) >> B``, exactly the 1-axis blend: a field of one row draws the 1-axis
frames bit for bit. A pixel is *clamped* where ``s`` leaves ``[0, C - 1]`` or, with more than
one row, ``t`` leaves ``[0, R - 1]``. ``nearest`` fetches view
``((t + 2**(F-1)) >> F, (s + 2**(F-1)) >> F)``, clamped.
"""

from __future__ import annotations

import numpy as np

from renderer_sim._errors import RendererInputError
from renderer_sim.kernels import HAVE_NUMBA, _check_kernel, _run_numba

__all__ = ["render_lines_fixed2", "render_lines_float2", "render_pixels_fixed2"]


# --------------------------------------------------------------------------- numpy reference
def _axis_numpy(c: np.ndarray, n: int, frac_bits: int, weight_bits: int
                ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    wmax = np.int64(1) << np.int64(weight_bits)
    idx = c >> frac_bits
    w = (c >> (frac_bits - weight_bits)) & (wmax - 1)
    w = np.where(idx < 0, 0, np.where(idx >= n - 1, wmax, w))
    i0 = np.clip(idx, 0, max(n - 2, 0))
    return i0, np.minimum(i0 + 1, n - 1), w


def _blend2_numpy(lf: np.ndarray, rows: np.ndarray, x: np.ndarray, s: np.ndarray,
                  t: np.ndarray, frac_bits: int, weight_bits: int, nearest: bool
                  ) -> tuple[np.ndarray, np.ndarray]:
    nr, nc = lf.shape[:2]
    one = np.int64(1) << np.int64(frac_bits)
    clamped = (s < 0) | (s > (nc - 1) * one)
    if nr > 1:
        clamped |= (t < 0) | (t > (nr - 1) * one)
    r = rows[:, None]
    if nearest:
        i = np.clip((s + (one >> 1)) >> frac_bits, 0, nc - 1)
        j = np.clip((t + (one >> 1)) >> frac_bits, 0, nr - 1)
        return lf[j, i, r, x].astype(np.uint8), clamped.sum(axis=1)
    wmax = np.int64(1) << np.int64(weight_bits)
    i0, i1, ws = _axis_numpy(s, nc, frac_bits, weight_bits)
    j0, j1, wt = _axis_numpy(t, nr, frac_bits, weight_bits)
    h0 = lf[j0, i0, r, x].astype(np.int64) * (wmax - ws) + lf[j0, i1, r, x] * ws
    h1 = lf[j1, i0, r, x].astype(np.int64) * (wmax - ws) + lf[j1, i1, r, x] * ws
    p = (h0 * (wmax - wt) + h1 * wt + (np.int64(1) << (2 * weight_bits - 1))) \
        >> (2 * weight_bits)
    return p.astype(np.uint8), clamped.sum(axis=1)


def render_lines_fixed2_numpy(lf, out, lines_y, rows, s0, ds, t0, dt, chan, x_off, xa, xb,
                              frac_bits, weight_bits, nearest):
    """Reference: per-line ``s = s0 + x·ds``, ``t = t0 + x·dt`` in fixed point."""
    x = np.arange(xa, xb, dtype=np.int64)
    s = s0[:, None] + x[None, :] * ds[:, None]
    t = t0[:, None] + x[None, :] * dt[:, None]
    p, clamped = _blend2_numpy(lf, rows, x, s, t, frac_bits, weight_bits, nearest)
    out[lines_y[:, None], (x + x_off)[None, :], chan[:, None]] = p
    return clamped.astype(np.int64)


def render_pixels_fixed2_numpy(lf, out, lines_y, rows, s, t, chan, x_off, xa, xb, frac_bits,
                               weight_bits, nearest):
    """Reference: per-pixel fixed-point ``s`` and ``t``, each (L, xb - xa)."""
    x = np.arange(xa, xb, dtype=np.int64)
    p, clamped = _blend2_numpy(lf, rows, x, s, t, frac_bits, weight_bits, nearest)
    out[lines_y[:, None], (x + x_off)[None, :], chan[:, None]] = p
    return clamped.astype(np.int64)


def render_lines_float2(lf, out, lines_y, rows, s, t, chan, x_off, xa, xb, nearest=False):
    """The float64 reference: per-pixel float ``s`` and ``t`` (L, xb - xa), bilinear blend
    rounded to nearest (or the nearest view). Returns clamped counts per entry."""
    nr, nc = lf.shape[:2]
    x = np.arange(xa, xb, dtype=np.int64)
    r = rows[:, None]
    clamped = (s < 0) | (s > nc - 1)
    if nr > 1:
        clamped |= (t < 0) | (t > nr - 1)
    sc = np.clip(s, 0.0, nc - 1.0)
    tc = np.clip(t, 0.0, nr - 1.0)
    if nearest:
        i = np.floor(sc + 0.5).astype(np.int64)
        j = np.floor(tc + 0.5).astype(np.int64)
        p = lf[j, i, r, x]
    else:
        i0 = np.minimum(np.floor(sc).astype(np.int64), nc - 2)
        j0 = np.minimum(np.floor(tc).astype(np.int64), max(nr - 2, 0))
        j1 = np.minimum(j0 + 1, nr - 1)
        fs, ft = sc - i0, tc - j0
        top = lf[j0, i0, r, x] * (1.0 - fs) + lf[j0, i0 + 1, r, x] * fs
        bot = lf[j1, i0, r, x] * (1.0 - fs) + lf[j1, i0 + 1, r, x] * fs
        p = np.floor(top * (1.0 - ft) + bot * ft + 0.5).astype(np.uint8)
    out[lines_y[:, None], (x + x_off)[None, :], chan[:, None]] = p
    return clamped.sum(axis=1).astype(np.int64)


# --------------------------------------------------------------------------- numba kernels
if HAVE_NUMBA:
    from numba import njit, prange, uint64

    from renderer_sim.kernels import _fetch_add

    @njit(cache=True, inline="always")
    def _axis(c, n, frac_bits, weight_bits, wmax):
        """Lower view, upper view and weight along one axis, clamped."""
        idx = c >> frac_bits
        if idx < 0:
            return np.int64(0), np.int64(min(1, n - 1)), np.int64(0)
        if idx >= n - 1:
            i0 = max(n - 2, 0)
            return np.int64(i0), np.int64(n - 1), wmax
        return idx, idx + 1, (c >> (frac_bits - weight_bits)) & (wmax - 1)

    @njit(cache=True, inline="always")
    def _pixel2(lf, hw, rstride, base, x, s, t, nc, nr, frac_bits, weight_bits, nearest):
        one = np.int64(1) << frac_bits
        ux = uint64(x)
        if nearest:
            i = (s + (one >> 1)) >> frac_bits
            i = min(max(i, 0), nc - 1)
            j = (t + (one >> 1)) >> frac_bits
            j = min(max(j, 0), nr - 1)
            return lf[uint64(j) * rstride + uint64(i) * hw + base + ux]
        wmax = np.int64(1) << weight_bits
        i0, _, ws = _axis(s, nc, frac_bits, weight_bits, wmax)
        j0, j1, wt = _axis(t, nr, frac_bits, weight_bits, wmax)
        p = uint64(j0) * rstride + uint64(i0) * hw + base + ux
        q = uint64(j1) * rstride + uint64(i0) * hw + base + ux
        h0 = np.int64(lf[p]) * (wmax - ws) + np.int64(lf[p + hw]) * ws
        h1 = np.int64(lf[q]) * (wmax - ws) + np.int64(lf[q + hw]) * ws
        return np.uint8((h0 * (wmax - wt) + h1 * wt + (np.int64(1) << (2 * weight_bits - 1)))
                        >> (2 * weight_bits))

    @njit(cache=True, inline="always")
    def _out_of(c, n, top):
        return n > 1 and (c < 0 or c > top)

    @njit(cache=True, inline="always")
    def _draw_line2(k, lf, nr, nc, hw, wv, out, row_stride, nch, lines_y, rows, s0, ds, t0,
                    dt, chan, x_off, xa, xb, frac_bits, weight_bits, nearest):
        one = np.int64(1) << frac_bits
        stop = (nc - 1) * one
        ttop = (nr - 1) * one
        uhw = uint64(hw)
        rstride = uint64(nc) * uhw
        unch = uint64(nch)
        base = uint64(rows[k] * wv)
        ob = uint64(lines_y[k] * row_stride + x_off * nch + chan[k])
        d = ds[k]
        e = dt[k]
        s = s0[k] + xa * d
        t = t0[k] + xa * e
        s_last = s0[k] + (xb - 1) * d
        cnt = 0
        if (not nearest) and e == 0 and min(s, s_last) >= 0 and max(s, s_last) < stop:
            # t is constant and s inside on the whole line: rows and weight fixed, no clamps.
            wmax = np.int64(1) << weight_bits
            wm1 = wmax - 1
            shift = frac_bits - weight_bits
            half2 = np.int64(1) << (2 * weight_bits - 1)
            j0, j1, wt = _axis(t, nr, frac_bits, weight_bits, wmax)
            p0 = uint64(j0) * rstride + base
            p1 = uint64(j1) * rstride + base
            if _out_of(t, nr, ttop):
                cnt = xb - xa
            for x in range(xa, xb):
                ux = uint64(x)
                o = uint64(s >> frac_bits) * uhw + ux
                ws = (s >> shift) & wm1
                a = np.int64(lf[p0 + o])
                h0 = (a << weight_bits) + (np.int64(lf[p0 + o + uhw]) - a) * ws
                b = np.int64(lf[p1 + o])
                h1 = (b << weight_bits) + (np.int64(lf[p1 + o + uhw]) - b) * ws
                out[ob + ux * unch] = np.uint8(((h0 << weight_bits) + (h1 - h0) * wt + half2)
                                               >> (2 * weight_bits))
                s += d
        else:
            for x in range(xa, xb):
                if s < 0 or s > stop or _out_of(t, nr, ttop):
                    cnt += 1
                out[ob + uint64(x) * unch] = _pixel2(lf, uhw, rstride, base, x, s, t, nc, nr,
                                                     frac_bits, weight_bits, nearest)
                s += d
                t += e
        return cnt

    @njit(cache=True, inline="always")
    def _draw_pixels2(k, lf, nr, nc, hw, wv, out, row_stride, nch, lines_y, rows, s_all,
                      t_all, chan, x_off, xa, xb, frac_bits, weight_bits, nearest):
        one = np.int64(1) << frac_bits
        stop = (nc - 1) * one
        ttop = (nr - 1) * one
        uhw = uint64(hw)
        rstride = uint64(nc) * uhw
        unch = uint64(nch)
        base = uint64(rows[k] * wv)
        ob = uint64(lines_y[k] * row_stride + x_off * nch + chan[k])
        cnt = 0
        for jx in range(xb - xa):
            s = s_all[k, jx]
            t = t_all[k, jx]
            if s < 0 or s > stop or _out_of(t, nr, ttop):
                cnt += 1
            x = xa + jx
            out[ob + uint64(x) * unch] = _pixel2(lf, uhw, rstride, base, x, s, t, nc, nr,
                                                 frac_bits, weight_bits, nearest)
        return cnt

    @njit(parallel=True, cache=True)
    def _render_lines2_numba(lf, nr, nc, hw, wv, out, row_stride, nch, lines_y, rows, s0, ds,
                             t0, dt, chan, x_off, xa, xb, frac_bits, weight_bits, nearest,
                             chunk, workers):
        m = lines_y.shape[0]
        clamped = np.zeros(m, dtype=np.int64)
        if chunk <= 0:
            for k in prange(m):
                clamped[k] = _draw_line2(k, lf, nr, nc, hw, wv, out, row_stride, nch, lines_y,
                                         rows, s0, ds, t0, dt, chan, x_off, xa, xb, frac_bits,
                                         weight_bits, nearest)
        else:
            n_chunks = (m + chunk - 1) // chunk
            head = np.zeros(1, dtype=np.int64)
            for _w in prange(workers):
                while True:
                    c = _fetch_add(head, 1)
                    if c >= n_chunks:
                        break
                    for k in range(c * chunk, min(m, (c + 1) * chunk)):
                        clamped[k] = _draw_line2(k, lf, nr, nc, hw, wv, out, row_stride, nch,
                                                 lines_y, rows, s0, ds, t0, dt, chan, x_off,
                                                 xa, xb, frac_bits, weight_bits, nearest)
        return clamped

    @njit(parallel=True, cache=True)
    def _render_pixels2_numba(lf, nr, nc, hw, wv, out, row_stride, nch, lines_y, rows, s_all,
                              t_all, chan, x_off, xa, xb, frac_bits, weight_bits, nearest,
                              chunk, workers):
        m = lines_y.shape[0]
        clamped = np.zeros(m, dtype=np.int64)
        if chunk <= 0:
            for k in prange(m):
                clamped[k] = _draw_pixels2(k, lf, nr, nc, hw, wv, out, row_stride, nch,
                                           lines_y, rows, s_all, t_all, chan, x_off, xa, xb,
                                           frac_bits, weight_bits, nearest)
        else:
            n_chunks = (m + chunk - 1) // chunk
            head = np.zeros(1, dtype=np.int64)
            for _w in prange(workers):
                while True:
                    c = _fetch_add(head, 1)
                    if c >= n_chunks:
                        break
                    for k in range(c * chunk, min(m, (c + 1) * chunk)):
                        clamped[k] = _draw_pixels2(k, lf, nr, nc, hw, wv, out, row_stride,
                                                   nch, lines_y, rows, s_all, t_all, chan,
                                                   x_off, xa, xb, frac_bits, weight_bits,
                                                   nearest)
        return clamped


def _flat_args2(lf: np.ndarray, out: np.ndarray) -> tuple:
    if lf.ndim != 4:
        raise RendererInputError(f"the 2-axis kernel needs a (rows, cols, H, W) light field, "
                                 f"got shape {lf.shape}")
    if not (lf.flags.c_contiguous and out.flags.c_contiguous):
        raise RendererInputError("the numba kernel needs C-contiguous light-field and output "
                                 "arrays")
    nr, nc, h, w = lf.shape
    _, wr, nch = out.shape
    return (lf.reshape(-1), np.int64(nr), np.int64(nc), np.int64(h * w), np.int64(w),
            out.reshape(-1), np.int64(wr * nch), np.int64(nch))


def render_lines_fixed2(lf, out, lines_y, rows, s0, ds, t0, dt, chan, x_off, xa, xb,
                        frac_bits, weight_bits, nearest=False, kernel="numba"):
    """Fill raster lines from per-line fixed-point ``(s0, ds, t0, dt)`` (module notes).

    ``lf`` (R, C, H, W) uint8, ``out`` (H_r, W_r, C_out) uint8; the other arrays (L,) int64.
    Returns the clamped pixels per entry.
    """
    _check_kernel(kernel)
    if lines_y.size == 0 or xb <= xa:
        return np.zeros(lines_y.size, dtype=np.int64)
    if kernel == "numba":
        return _run_numba(_render_lines2_numba, (
            *_flat_args2(lf, out), lines_y, rows, s0, ds, t0, dt, chan, np.int64(x_off),
            np.int64(xa), np.int64(xb), np.int64(frac_bits), np.int64(weight_bits),
            bool(nearest)))
    return render_lines_fixed2_numpy(lf, out, lines_y, rows, s0, ds, t0, dt, chan, x_off, xa,
                                     xb, frac_bits, weight_bits, nearest)


def render_pixels_fixed2(lf, out, lines_y, rows, s, t, chan, x_off, xa, xb, frac_bits,
                         weight_bits, nearest=False, kernel="numba"):
    """Fill raster lines from per-pixel fixed-point ``s`` and ``t``, each (L, xb - xa)."""
    _check_kernel(kernel)
    if lines_y.size == 0 or xb <= xa:
        return np.zeros(lines_y.size, dtype=np.int64)
    if kernel == "numba":
        return _run_numba(_render_pixels2_numba, (
            *_flat_args2(lf, out), lines_y, rows, np.ascontiguousarray(s),
            np.ascontiguousarray(t), chan, np.int64(x_off), np.int64(xa), np.int64(xb),
            np.int64(frac_bits), np.int64(weight_bits), bool(nearest)))
    return render_pixels_fixed2_numpy(lf, out, lines_y, rows, s, t, chan, x_off, xa, xb,
                                      frac_bits, weight_bits, nearest)
