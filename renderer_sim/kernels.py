"""Pixel kernels: a short numpy reference and a fast numba kernel, bit-exact in fixed point.

Every kernel fills raster lines of an output frame from the light field. Entry ``i`` draws
view row ``rows[i]`` into raster line ``lines_y[i]``, channel ``chan[i]``, for view columns
``xa <= x < xb`` at raster columns ``x + x_off``.

Fixed-point blend (what the hardware does, per pixel)::

    i = s >> F                    # the view below s (arithmetic shift: floor)
    w = (s >> (F - B)) & (2**B - 1)   # top B bits of the fraction
    p = (v[i] * (2**B - w) + v[i + 1] * w + 2**(B - 1)) >> B

with ``s`` clamped to the light field: below view 0 the pixel is view 0, above view N-1 it is
view N-1 (each clamped pixel is counted). ``nearest`` fetches view ``(s + 2**(F-1)) >> F``.

Why numba: the inner loop is an integer add, two byte fetches that walk memory in order along
x, and a multiply-add; numba compiles it to a tight loop and spreads lines over cores with
``prange``. The same loop in numpy needs (L, W) temporaries for ``s``, the indices and the
gathered views, and is memory-bound (see ``latency-lab bench``).
"""

from __future__ import annotations

import numpy as np

from renderer_sim._errors import MissingDependencyError, RendererInputError

__all__ = [
    "HAVE_NUMBA",
    "render_lines_fixed",
    "render_lines_float",
    "render_pixels_fixed",
]

try:  # numba is a dependency, but the simulator must still work where it cannot be installed
    from numba import njit, prange, uint64

    HAVE_NUMBA = True
except ImportError:  # pragma: no cover - exercised only on platforms without numba
    HAVE_NUMBA = False


# --------------------------------------------------------------------------- numpy reference
def _blend_fixed_numpy(lf: np.ndarray, rows: np.ndarray, x: np.ndarray, s: np.ndarray,
                       frac_bits: int, weight_bits: int, nearest: bool
                       ) -> tuple[np.ndarray, np.ndarray]:
    n = lf.shape[0]
    one = np.int64(1) << np.int64(frac_bits)
    clamped = (s < 0) | (s > (n - 1) * one)
    r = rows[:, None]
    if nearest:
        i = np.clip((s + (one >> 1)) >> frac_bits, 0, n - 1)
        return lf[i, r, x].astype(np.uint8), clamped.sum(axis=1)
    wmax = np.int64(1) << np.int64(weight_bits)
    idx = s >> frac_bits
    w = (s >> (frac_bits - weight_bits)) & (wmax - 1)
    w = np.where(idx < 0, 0, np.where(idx >= n - 1, wmax, w))
    i0 = np.clip(idx, 0, n - 2)
    v0 = lf[i0, r, x].astype(np.int64)
    v1 = lf[i0 + 1, r, x].astype(np.int64)
    p = (v0 * (wmax - w) + v1 * w + (wmax >> 1)) >> weight_bits
    return p.astype(np.uint8), clamped.sum(axis=1)


def render_lines_fixed_numpy(lf, out, lines_y, rows, s0, ds, chan, x_off, xa, xb,
                             frac_bits, weight_bits, nearest):
    """Reference: per-line coefficients ``s(x) = s0 + x·ds`` in fixed point. Returns the
    number of clamped pixels per entry."""
    x = np.arange(xa, xb, dtype=np.int64)
    s = s0[:, None] + x[None, :] * ds[:, None]
    p, clamped = _blend_fixed_numpy(lf, rows, x, s, frac_bits, weight_bits, nearest)
    out[lines_y[:, None], (x + x_off)[None, :], chan[:, None]] = p
    return clamped.astype(np.int64)


def render_pixels_fixed_numpy(lf, out, lines_y, rows, s, chan, x_off, xa, xb,
                              frac_bits, weight_bits, nearest):
    """Reference: per-pixel ``s`` (L, xb - xa) in fixed point (the ideal JIT policy)."""
    x = np.arange(xa, xb, dtype=np.int64)
    p, clamped = _blend_fixed_numpy(lf, rows, x, s, frac_bits, weight_bits, nearest)
    out[lines_y[:, None], (x + x_off)[None, :], chan[:, None]] = p
    return clamped.astype(np.int64)


def render_lines_float(lf, out, lines_y, rows, s, chan, x_off, xa, xb, nearest=False):
    """The float64 reference: per-pixel ``s`` (L, xb - xa) as floats, linear blend rounded to
    nearest (or nearest view). Returns clamped counts per entry."""
    n = lf.shape[0]
    x = np.arange(xa, xb, dtype=np.int64)
    r = rows[:, None]
    clamped = ((s < 0) | (s > n - 1)).sum(axis=1)
    sc = np.clip(s, 0.0, n - 1.0)
    if nearest:
        i = np.clip(np.floor(sc + 0.5).astype(np.int64), 0, n - 1)
        p = lf[i, r, x]
    else:
        i0 = np.minimum(np.floor(sc).astype(np.int64), n - 2)
        f = sc - i0
        v = lf[i0, r, x] * (1.0 - f) + lf[i0 + 1, r, x] * f
        p = np.floor(v + 0.5).astype(np.uint8)
    out[lines_y[:, None], (x + x_off)[None, :], chan[:, None]] = p
    return clamped.astype(np.int64)


# --------------------------------------------------------------------------- numba kernels
if HAVE_NUMBA:
    # Flat buffers and unsigned indices: numba adds a negative-index fix-up to every signed
    # index, which costs more than the blend itself (2.3x measured on 2 cores).

    @njit(cache=True, inline="always")
    def _pixel(lf, hw, base, x, s, n, frac_bits, weight_bits, wmax, half, nearest):
        """One clamped pixel; ``lf`` flat, view ``i`` row pixel at i*hw + base + x."""
        one = np.int64(1) << frac_bits
        if nearest:
            i = (s + (one >> 1)) >> frac_bits
            if i < 0:
                i = 0
            elif i > n - 1:
                i = n - 1
            return lf[uint64(i) * hw + base + uint64(x)]
        idx = s >> frac_bits
        if idx < 0:
            return lf[base + uint64(x)]
        if idx >= n - 1:
            return lf[uint64(n - 1) * hw + base + uint64(x)]
        w = (s >> (frac_bits - weight_bits)) & (wmax - 1)
        p = uint64(idx) * hw + base + uint64(x)
        a = np.int64(lf[p])
        b = np.int64(lf[p + hw])
        return np.uint8((a * (wmax - w) + b * w + half) >> weight_bits)

    @njit(cache=True, inline="always")
    def _line_offsets(row, line, chan, wv, row_stride, x_off, nch):
        """Flat offsets of a raster line's first drawn pixel: in a view of ``lf`` (the row
        ``row`` of view ``i`` starts at i*hw + base) and in ``out`` (channel ``chan``)."""
        return uint64(row * wv), uint64(line * row_stride + x_off * nch + chan)

    @njit(parallel=True, cache=True)
    def _render_lines_numba(lf, n, hw, wv, out, row_stride, nch, lines_y, rows, s0, ds, chan,
                            x_off, xa, xb, frac_bits, weight_bits, nearest):
        m = lines_y.shape[0]
        clamped = np.zeros(m, dtype=np.int64)
        one = np.int64(1) << frac_bits
        wmax = np.int64(1) << weight_bits
        wm1 = np.int32(wmax - 1)
        half = np.int32(wmax >> 1)
        shift = frac_bits - weight_bits
        top = (n - 1) * one
        uhw = uint64(hw)
        unch = uint64(nch)
        for k in prange(m):
            base, ob = _line_offsets(rows[k], lines_y[k], chan[k], wv, row_stride, x_off, nch)
            d = ds[k]
            s_first = s0[k] + xa * d
            s_last = s0[k] + (xb - 1) * d
            s = s_first
            if (not nearest) and min(s_first, s_last) >= 0 and max(s_first, s_last) < top:
                # The whole line lies inside the light field: no clamping, no branches.
                for x in range(xa, xb):
                    ux = uint64(x)
                    p = uint64(s >> frac_bits) * uhw + base + ux
                    w = np.int32((s >> shift) & wm1)
                    a = np.int32(lf[p])
                    b = np.int32(lf[p + uhw])
                    out[ob + ux * unch] = np.uint8(((a << weight_bits) + (b - a) * w + half)
                                                   >> weight_bits)
                    s += d
            else:
                cnt = 0
                for x in range(xa, xb):
                    if s < 0 or s > top:
                        cnt += 1
                    out[ob + uint64(x) * unch] = _pixel(lf, uhw, base, x, s, n, frac_bits,
                                                        weight_bits, wmax, half, nearest)
                    s += d
                clamped[k] = cnt
        return clamped

    @njit(parallel=True, cache=True)
    def _render_pixels_numba(lf, n, hw, wv, out, row_stride, nch, lines_y, rows, s_all, chan,
                             x_off, xa, xb, frac_bits, weight_bits, nearest):
        m = lines_y.shape[0]
        clamped = np.zeros(m, dtype=np.int64)
        one = np.int64(1) << frac_bits
        wmax = np.int64(1) << weight_bits
        half = wmax >> 1
        top = (n - 1) * one
        uhw = uint64(hw)
        unch = uint64(nch)
        for k in prange(m):
            base, ob = _line_offsets(rows[k], lines_y[k], chan[k], wv, row_stride, x_off, nch)
            cnt = 0
            for j in range(xb - xa):
                s = s_all[k, j]
                if s < 0 or s > top:
                    cnt += 1
                x = xa + j
                out[ob + uint64(x) * unch] = _pixel(lf, uhw, base, x, s, n, frac_bits,
                                                    weight_bits, wmax, half, nearest)
            clamped[k] = cnt
        return clamped


def _flat_args(lf: np.ndarray, out: np.ndarray
               ) -> tuple[np.ndarray, np.int64, np.int64, np.int64, np.ndarray, np.int64, np.int64]:
    """The numba kernels' first arguments: ``lf`` flat, its view count, view size and width,
    ``out`` flat, its row stride and channel count."""
    if not (lf.flags.c_contiguous and out.flags.c_contiguous):
        raise RendererInputError("the numba kernel needs C-contiguous light-field and output "
                                 "arrays")
    n, h, w = lf.shape
    _, wr, nch = out.shape
    return (lf.reshape(-1), np.int64(n), np.int64(h * w), np.int64(w), out.reshape(-1),
            np.int64(wr * nch), np.int64(nch))


def _check_kernel(kernel: str) -> None:
    if kernel not in ("numpy", "numba"):
        raise RendererInputError(f"kernel must be 'numpy' or 'numba', got {kernel!r}")
    if kernel == "numba" and not HAVE_NUMBA:
        raise MissingDependencyError("the numba kernel needs numba (pip install numba)")


def render_lines_fixed(lf, out, lines_y, rows, s0, ds, chan, x_off, xa, xb, frac_bits,
                       weight_bits, nearest=False, kernel="numba"):
    """Fill raster lines from per-line fixed-point coefficients (see the module notes).

    Parameters
    ----------
    lf : (N, H, W) uint8, C-contiguous
    out : (H_r, W_r, C) uint8
        The frame; a grey frame is passed as (H_r, W_r, 1).
    lines_y, rows, s0, ds, chan : (L,) int64
    x_off, xa, xb : int
    frac_bits, weight_bits : int
    nearest : bool
    kernel : {"numba", "numpy"}

    Returns
    -------
    (L,) int64
        Clamped pixels per entry.
    """
    _check_kernel(kernel)
    if lines_y.size == 0 or xb <= xa:
        return np.zeros(lines_y.size, dtype=np.int64)
    if kernel == "numba":
        return _render_lines_numba(*_flat_args(lf, out), lines_y, rows, s0, ds, chan,
                                   np.int64(x_off), np.int64(xa), np.int64(xb),
                                   np.int64(frac_bits), np.int64(weight_bits), bool(nearest))
    return render_lines_fixed_numpy(lf, out, lines_y, rows, s0, ds, chan, x_off, xa, xb,
                                    frac_bits, weight_bits, nearest)


def render_pixels_fixed(lf, out, lines_y, rows, s, chan, x_off, xa, xb, frac_bits,
                        weight_bits, nearest=False, kernel="numba"):
    """Fill raster lines from per-pixel fixed-point ``s`` of shape (L, xb - xa)."""
    _check_kernel(kernel)
    if lines_y.size == 0 or xb <= xa:
        return np.zeros(lines_y.size, dtype=np.int64)
    if kernel == "numba":
        return _render_pixels_numba(*_flat_args(lf, out), lines_y, rows,
                                    np.ascontiguousarray(s), chan, np.int64(x_off),
                                    np.int64(xa), np.int64(xb), np.int64(frac_bits),
                                    np.int64(weight_bits), bool(nearest))
    return render_pixels_fixed_numpy(lf, out, lines_y, rows, s, chan, x_off, xa, xb,
                                     frac_bits, weight_bits, nearest)
