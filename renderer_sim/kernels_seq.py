"""Pixel kernels of a light-field sequence: each line draws from its own content frame(s).

Entry ``i`` is :mod:`renderer_sim.kernels`' entry (raster line ``lines_y[i]``, view row
``rows[i]``, fixed-point ``s0[i] + x·ds[i]``, channel ``chan[i]``) drawn from content frame
``f0[i]`` of ``lfs`` (F, N, H, W); where ``wt[i]`` is not 0 the line is also drawn from frame
``f1[i]`` and the two view-blended pixels are blended in time, in the view blend's fixed
point::

    p = (p0 · (2**B - wt) + p1 · wt + 2**(B - 1)) >> B

(``p = p0`` where ``wt = 0``). The numpy function is the reference; the numba kernel runs the
1-axis line loop of :mod:`renderer_sim.kernels` on the frame's slice of the flat store, and is
bit-exact with it (tests/test_sequence_kernels.py).
"""

from __future__ import annotations

import numpy as np

from renderer_sim import kernels
from renderer_sim._errors import RendererInputError

__all__ = ["render_seq_lines_fixed", "render_seq_lines_fixed_numpy"]


def _blend_frames_numpy(lfs: np.ndarray, fr: np.ndarray, rows: np.ndarray, x: np.ndarray,
                        s: np.ndarray, frac_bits: int, weight_bits: int, nearest: bool
                        ) -> tuple[np.ndarray, np.ndarray]:
    """:func:`kernels._blend_fixed_numpy` with a content frame per line."""
    n = lfs.shape[1]
    one = np.int64(1) << np.int64(frac_bits)
    clamped = (s < 0) | (s > (n - 1) * one)
    r, f = rows[:, None], fr[:, None]
    if nearest:
        i = np.clip((s + (one >> 1)) >> frac_bits, 0, n - 1)
        return lfs[f, i, r, x].astype(np.int64), clamped.sum(axis=1)
    wmax = np.int64(1) << np.int64(weight_bits)
    idx = s >> frac_bits
    w = (s >> (frac_bits - weight_bits)) & (wmax - 1)
    w = np.where(idx < 0, 0, np.where(idx >= n - 1, wmax, w))
    i0 = np.clip(idx, 0, n - 2)
    v0 = lfs[f, i0, r, x].astype(np.int64)
    v1 = lfs[f, i0 + 1, r, x].astype(np.int64)
    return (v0 * (wmax - w) + v1 * w + (wmax >> 1)) >> weight_bits, clamped.sum(axis=1)


def render_seq_lines_fixed_numpy(lfs, out, lines_y, rows, s0, ds, chan, f0, f1, wt, x_off, xa,
                                 xb, frac_bits, weight_bits, nearest):
    """The reference. Returns the clamped pixels per entry (of ``s``, as the 1-axis kernel)."""
    x = np.arange(xa, xb, dtype=np.int64)
    s = s0[:, None] + x[None, :] * ds[:, None]
    p0, clamped = _blend_frames_numpy(lfs, f0, rows, x, s, frac_bits, weight_bits, nearest)
    p1, _ = _blend_frames_numpy(lfs, f1, rows, x, s, frac_bits, weight_bits, nearest)
    wmax = np.int64(1) << np.int64(weight_bits)
    w = wt[:, None]
    p = (p0 * (wmax - w) + p1 * w + (wmax >> 1)) >> weight_bits
    out[lines_y[:, None], (x + x_off)[None, :], chan[:, None]] = p.astype(np.uint8)
    return clamped.astype(np.int64)


if kernels.HAVE_NUMBA:
    from numba import njit, prange, uint64

    from renderer_sim.kernels import _draw_line, _fetch_add

    @njit(cache=True, inline="always")
    def _seq_line(k, lf, fsz, n, hw, wv, out, scratch, row_stride, nch, lines_y, rows, s0, ds,
                  chan, f0, f1, wt, x_off, xa, xb, frac_bits, weight_bits, nearest):
        a0 = uint64(f0[k]) * uint64(fsz)
        cnt = _draw_line(k, lf[a0:a0 + uint64(fsz)], n, hw, wv, out, row_stride, nch, lines_y,
                         rows, s0, ds, chan, x_off, xa, xb, frac_bits, weight_bits, nearest)
        w = np.int32(wt[k])
        if w != 0:
            a1 = uint64(f1[k]) * uint64(fsz)
            _draw_line(k, lf[a1:a1 + uint64(fsz)], n, hw, wv, scratch, row_stride, nch,
                       lines_y, rows, s0, ds, chan, x_off, xa, xb, frac_bits, weight_bits,
                       nearest)
            half = np.int32(1 << (weight_bits - 1))
            ob = uint64(lines_y[k] * row_stride + x_off * nch + chan[k])
            unch = uint64(nch)
            for x in range(xa, xb):
                o = ob + uint64(x) * unch
                a = np.int32(out[o])
                b = np.int32(scratch[o])
                out[o] = np.uint8(((a << weight_bits) + (b - a) * w + half) >> weight_bits)
        return cnt

    @njit(parallel=True, cache=True)
    def _render_seq_numba(lf, fsz, n, hw, wv, out, scratch, row_stride, nch, lines_y, rows, s0,
                          ds, chan, f0, f1, wt, x_off, xa, xb, frac_bits, weight_bits, nearest,
                          chunk, workers):
        m = lines_y.shape[0]
        clamped = np.zeros(m, dtype=np.int64)
        if chunk <= 0:
            for k in prange(m):
                clamped[k] = _seq_line(k, lf, fsz, n, hw, wv, out, scratch, row_stride, nch,
                                       lines_y, rows, s0, ds, chan, f0, f1, wt, x_off, xa, xb,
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
                        clamped[k] = _seq_line(k, lf, fsz, n, hw, wv, out, scratch,
                                               row_stride, nch, lines_y, rows, s0, ds, chan,
                                               f0, f1, wt, x_off, xa, xb, frac_bits,
                                               weight_bits, nearest)
        return clamped


def render_seq_lines_fixed(lfs, out, lines_y, rows, s0, ds, chan, f0, f1, wt, x_off, xa, xb,
                           frac_bits, weight_bits, nearest=False, kernel="numba",
                           scratch=None):
    """Fill raster lines from per-line coefficients and content frames (module notes).

    Parameters as :func:`renderer_sim.kernels.render_lines_fixed`, with ``lfs`` (F, N, H, W)
    uint8 C-contiguous and ``f0``, ``f1``, ``wt`` (L,) int64 (``0 <= wt < 2**weight_bits``).
    ``scratch``: a buffer like ``out`` for the numba kernel's second frame (made if None).
    """
    kernels._check_kernel(kernel)
    if lines_y.size == 0 or xb <= xa:
        return np.zeros(lines_y.size, dtype=np.int64)
    nf = lfs.shape[0]
    for name, a in (("f0", f0), ("f1", f1)):
        if a.size and (a.min() < 0 or a.max() >= nf):
            raise RendererInputError(f"{name} holds a content frame outside 0..{nf - 1}")
    if wt.size and (wt.min() < 0 or wt.max() >= (1 << weight_bits)):
        raise RendererInputError(f"wt must lie in 0..{(1 << weight_bits) - 1}")
    if kernel == "numpy":
        return render_seq_lines_fixed_numpy(lfs, out, lines_y, rows, s0, ds, chan, f0, f1, wt,
                                            x_off, xa, xb, frac_bits, weight_bits, nearest)
    if not lfs.flags.c_contiguous:
        raise RendererInputError("the numba kernel needs a C-contiguous sequence store")
    _, n, h, w = lfs.shape
    if scratch is None or scratch.shape != out.shape:
        scratch = np.zeros_like(out)
    flat, _, hw, wv, oflat, stride, nch = kernels._flat_args(lfs[0], out)
    del flat
    return kernels._run_numba(_render_seq_numba, (
        lfs.reshape(-1), np.int64(n * h * w), np.int64(n), hw, wv, oflat, scratch.reshape(-1),
        stride, nch, lines_y, rows, s0, ds, chan, f0, f1, wt, np.int64(x_off), np.int64(xa),
        np.int64(xb), np.int64(frac_bits), np.int64(weight_bits), bool(nearest)))
