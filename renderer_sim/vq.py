"""Vector-quantised light fields, decoded in the kernel per fetched sample (issue 17).

Seed 001 stored a 1-axis, 128-view grey light field because its 32 MiB allowed no more, and
notes that VQ decompression "would not free up enough memory for a 2-axis light field". This
module is that compression done in the manner of Levoy and Hanrahan's light-field rendering
(1996): the field ``lf[t, s, y, x]`` is cut into blocks of ``bt × bs × by × bx`` samples
(``2x2x2x2`` over both camera axes and both image axes, or ``4x4`` tiles within each view,
``1x1x4x4``), every block becomes the index of its nearest codeword, and the codebook is
trained by k-means (scipy's ``kmeans2`` from k-means++ seeds on a sample of the blocks,
then Lloyd iterations over all of them).

The kernel never decodes the field: each sample it fetches is looked up as

    code = index[t >> lt, s >> ls, y >> ly, x >> lx]
    value = codebook[code, (((t & mt) << ls | (s & ms)) << ly | (y & my)) << lx | (x & mx)]

(block sides are powers of two: ``l* = log2(b*)``, ``m* = b* - 1``), inside the same
fixed-point bilinear blend as :mod:`renderer_sim.kernels2`. So its frames are bit for bit
those of the uncompressed kernel on :meth:`VQPlane.decode` (tested), and all the error is the
codebook's. ``kernel="numpy"`` is that reference: it decodes the plane once and runs
:mod:`renderer_sim.kernels2`'s numpy kernel.

A plane whose sides are not multiples of the block is padded by repeating its last
row/column/view (never fetched: the kernel clamps to the plane's own views and pixels).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from renderer_sim._errors import RendererInputError
from renderer_sim.kernels import HAVE_NUMBA, _check_kernel, _run_numba
from renderer_sim.simulator2 import JITRenderer2

__all__ = ["BLOCKS", "VQPlane", "VQRenderer2", "compress_lightfield", "parse_block",
           "render_lines_fixed2_vq", "render_pixels_fixed2_vq", "train_vq"]

#: Named block shapes ``(bt, bs, by, bx)``.
BLOCKS = {"2x2x2x2": (2, 2, 2, 2), "4x4": (1, 1, 4, 4), "1x2x2x2": (1, 2, 2, 2)}


def parse_block(block: str | tuple[int, ...]) -> tuple[int, int, int, int]:
    """``"2x2x2x2"``, ``"4x4"`` (a tile within a view) or four powers of two."""
    if isinstance(block, str):
        if block in BLOCKS:
            return BLOCKS[block]
        try:
            parts = tuple(int(p) for p in block.lower().split("x"))
        except ValueError:
            raise RendererInputError(f"VQ block must be like '2x2x2x2' or '4x4', got "
                                     f"{block!r}") from None
        if len(parts) == 2:
            parts = (1, 1, *parts)
        block = parts
    b = tuple(int(v) for v in block)
    if len(b) != 4 or any(v < 1 or v & (v - 1) for v in b):
        raise RendererInputError(f"VQ block must be four powers of two (t, s, y, x), got "
                                 f"{block!r}")
    if math.prod(b) > 256:
        raise RendererInputError(f"VQ block {block!r} has {math.prod(b)} samples; at most 256")
    return b[0], b[1], b[2], b[3]


@dataclass(frozen=True)
class VQPlane:
    """One grey plane ``(R, C, H, W)`` as a codebook and an index array.

    ``codebook`` (K, bt·bs·by·bx) uint8, C-contiguous; ``index`` (⌈R/bt⌉, ⌈C/bs⌉, ⌈H/by⌉,
    ⌈W/bx⌉) uint8 (K ≤ 256) or uint16; ``shape`` the decoded plane's.
    """

    codebook: np.ndarray
    index: np.ndarray
    shape: tuple[int, int, int, int]
    block: tuple[int, int, int, int]
    mse: float = field(default=float("nan"), compare=False)

    def __post_init__(self) -> None:
        b = parse_block(self.block)
        cb, ix = self.codebook, self.index
        if cb.dtype != np.uint8 or cb.ndim != 2 or cb.shape[1] != math.prod(b) \
                or not 1 <= cb.shape[0] <= 65536:
            raise RendererInputError(f"VQ codebook must be (K <= 65536, {math.prod(b)}) uint8, "
                                     f"got {cb.dtype} {cb.shape}")
        want = tuple(-(-n // k) for n, k in zip(self.shape, b, strict=True))
        if ix.shape != want or ix.dtype not in (np.uint8, np.uint16):
            raise RendererInputError(f"VQ index must be {want} uint8/uint16 for plane "
                                     f"{self.shape} in blocks {b}, got {ix.dtype} {ix.shape}")
        if ix.size and int(ix.max()) >= cb.shape[0]:
            raise RendererInputError(f"VQ index refers to codeword {int(ix.max())} of "
                                     f"{cb.shape[0]}")
        if not (cb.flags.c_contiguous and ix.flags.c_contiguous):
            raise RendererInputError("VQ codebook and index must be C-contiguous")

    @property
    def n_codes(self) -> int:
        return int(self.codebook.shape[0])

    @property
    def nbytes(self) -> int:
        """What the kernel keeps in memory: the index and the codebook."""
        return int(self.index.nbytes + self.codebook.nbytes)

    @property
    def ratio(self) -> float:
        """Uncompressed bytes over :attr:`nbytes`."""
        return math.prod(self.shape) / self.nbytes

    def decode(self) -> np.ndarray:
        """The (R, C, H, W) uint8 plane the kernel samples."""
        bt, bs, by, bx = self.block
        r2, c2, h2, w2 = self.index.shape
        blocks = self.codebook[self.index].reshape(r2, c2, h2, w2, bt, bs, by, bx)
        full = blocks.transpose(0, 4, 1, 5, 2, 6, 3, 7).reshape(r2 * bt, c2 * bs, h2 * by,
                                                                  w2 * bx)
        r, c, h, w = self.shape
        return np.ascontiguousarray(full[:r, :c, :h, :w])


# ------------------------------------------------------------------------------- training
def _blocks(plane: np.ndarray, b: tuple[int, int, int, int]) -> tuple[np.ndarray, tuple]:
    """(n_blocks, dim) uint8 vectors of the edge-padded plane, and the index shape."""
    pad = [(0, -n % k) for n, k in zip(plane.shape, b, strict=True)]
    p = np.pad(plane, pad, mode="edge") if any(a for _, a in pad) else plane
    r2, c2, h2, w2 = (n // k for n, k in zip(p.shape, b, strict=True))
    bt, bs, by, bx = b
    v = p.reshape(r2, bt, c2, bs, h2, by, w2, bx).transpose(0, 2, 4, 6, 1, 3, 5, 7)
    return np.ascontiguousarray(v).reshape(-1, bt * bs * by * bx), (r2, c2, h2, w2)


def _assign(vecs: np.ndarray, code: np.ndarray, chunk: int = 1 << 15
            ) -> tuple[np.ndarray, float]:
    """Nearest codeword of every vector and the total squared error, through one matrix
    product per chunk: ``|x - c|² = |x|² - 2 x·c + |c|²``."""
    c = code.astype(np.float32)
    m2 = -2.0 * c.T
    cc = (c * c).sum(axis=1)
    out = np.empty(len(vecs), dtype=np.int64)
    sse = 0.0
    for a in range(0, len(vecs), chunk):
        x = vecs[a:a + chunk].astype(np.float32)
        d = x @ m2
        d += cc
        k = np.argmin(d, axis=1)
        out[a:a + chunk] = k
        best = np.take_along_axis(d, k[:, None], axis=1)
        sse += float(np.einsum("ij,ij->", x, x, dtype=np.float64)) + float(best.sum(
            dtype=np.float64))
    return out, max(sse, 0.0)


def _seed_plus_plus(x: np.ndarray, k: int, rng: np.random.Generator) -> np.ndarray:
    """k-means++ seeding (Arthur and Vassilvitskii 2007) of ``k`` rows of ``x``, O(n k):
    each new centre drawn with probability proportional to the squared distance to the
    nearest one so far."""
    centres = np.empty((k, x.shape[1]))
    centres[0] = x[rng.integers(len(x))]
    dist = ((x - centres[0]) ** 2).sum(axis=1)
    for i in range(1, k):
        total = dist.sum()
        j = int(rng.choice(len(x), p=dist / total)) if total > 0 else int(rng.integers(len(x)))
        centres[i] = x[j]
        np.minimum(dist, ((x - x[j]) ** 2).sum(axis=1), out=dist)
    return centres


def train_vq(plane: np.ndarray, n_codes: int = 256, *, block: str | tuple[int, ...] = "2x2x2x2",
             sample: int = 65536, iterations: int = 2, seed: int = 0) -> VQPlane:
    """Compress one (R, C, H, W) uint8 plane (module notes).

    ``n_codes`` codewords (2..65536; fewer where the plane has fewer distinct blocks),
    trained by ``kmeans2`` on ``sample`` random blocks and refined by ``iterations`` Lloyd
    passes over every block. Deterministic for a given ``seed``.
    """
    from scipy.cluster.vq import kmeans2

    plane = np.asarray(plane)
    if plane.dtype != np.uint8 or plane.ndim != 4 or min(plane.shape) < 1:
        raise RendererInputError(f"VQ needs an (R, C, H, W) uint8 plane, got {plane.dtype} "
                                 f"{plane.shape}")
    if not 2 <= int(n_codes) <= 65536:
        raise RendererInputError(f"VQ n_codes must be in [2, 65536], got {n_codes!r}")
    b = parse_block(block)
    vecs, ishape = _blocks(plane, b)
    rng = np.random.default_rng(seed)
    k = min(int(n_codes), len(vecs))
    train = vecs if len(vecs) <= sample else vecs[rng.choice(len(vecs), sample,
                                                                 replace=False)]
    train = train.astype(np.float64)
    k = min(k, len(np.unique(train, axis=0)))
    if k < 2:
        code = train[:1].copy()
    else:
        code, _ = kmeans2(train, _seed_plus_plus(train, k, rng), iter=20, minit="matrix")
    code = np.clip(np.rint(code), 0, 255).astype(np.uint8)
    assign, sse = _assign(vecs, code)
    for _ in range(max(0, int(iterations))):
        counts = np.bincount(assign, minlength=len(code)).astype(np.float64)
        sums = np.stack([np.bincount(assign, weights=vecs[:, d], minlength=len(code))
                         for d in range(vecs.shape[1])], axis=1)  # np.add.at is far slower
        used = counts > 0
        new = code.astype(np.float64)
        new[used] = sums[used] / counts[used, None]
        code = np.clip(np.rint(new), 0, 255).astype(np.uint8)
        assign, sse = _assign(vecs, code)
    index = assign.astype(np.uint8 if len(code) <= 256 else np.uint16).reshape(ishape)
    return VQPlane(np.ascontiguousarray(code), np.ascontiguousarray(index),
                   tuple(int(n) for n in plane.shape), b,  # type: ignore[arg-type]
                   mse=sse / vecs.size)


# --------------------------------------------------------------------------- numba kernels
if HAVE_NUMBA:
    from numba import njit, prange, uint64

    @njit(cache=True, inline="always")
    def _fetch(cb, dim, ix, c2, h2, w2, sh, j, i, y, x):
        """The sample at view (j, i), pixel (y, x): its block's codeword, its offset."""
        lt, ls, ly, lx = sh[0], sh[1], sh[2], sh[3]
        code = ix[(((j >> lt) * c2 + (i >> ls)) * h2 + (y >> ly)) * w2 + (x >> lx)]
        off = ((((j & ((1 << lt) - 1)) << ls | (i & ((1 << ls) - 1))) << ly
                | (y & ((1 << ly) - 1))) << lx) | (x & ((1 << lx) - 1))
        return np.int64(cb[uint64(code) * uint64(dim) + uint64(off)])

    @njit(cache=True, inline="always")
    def _axis(c, n, frac_bits, weight_bits, wmax):
        idx = c >> frac_bits
        if idx < 0:
            return np.int64(0), np.int64(min(1, n - 1)), np.int64(0)
        if idx >= n - 1:
            return np.int64(max(n - 2, 0)), np.int64(n - 1), wmax
        return idx, idx + 1, (c >> (frac_bits - weight_bits)) & (wmax - 1)

    @njit(cache=True, inline="always")
    def _pixel_vq(cb, dim, ix, c2, h2, w2, sh, y, x, s, t, nc, nr, frac_bits, weight_bits,
                  nearest):
        one = np.int64(1) << frac_bits
        if nearest:
            i = min(max((s + (one >> 1)) >> frac_bits, 0), nc - 1)
            j = min(max((t + (one >> 1)) >> frac_bits, 0), nr - 1)
            return np.uint8(_fetch(cb, dim, ix, c2, h2, w2, sh, j, i, y, x))
        wmax = np.int64(1) << weight_bits
        i0, i1, ws = _axis(s, nc, frac_bits, weight_bits, wmax)
        j0, j1, wt = _axis(t, nr, frac_bits, weight_bits, wmax)
        h0 = (_fetch(cb, dim, ix, c2, h2, w2, sh, j0, i0, y, x) * (wmax - ws)
              + _fetch(cb, dim, ix, c2, h2, w2, sh, j0, i1, y, x) * ws)
        h1 = (_fetch(cb, dim, ix, c2, h2, w2, sh, j1, i0, y, x) * (wmax - ws)
              + _fetch(cb, dim, ix, c2, h2, w2, sh, j1, i1, y, x) * ws)
        return np.uint8((h0 * (wmax - wt) + h1 * wt + (np.int64(1) << (2 * weight_bits - 1)))
                        >> (2 * weight_bits))

    @njit(cache=True, inline="always")
    def _out_of(c, n, top):
        return n > 1 and (c < 0 or c > top)

    @njit(parallel=True, cache=True)
    def _lines_vq(cb, dim, ix, c2, h2, w2, sh, nr, nc, out, row_stride, nch, lines_y, rows,
                  s0, ds, t0, dt, chan, x_off, xa, xb, frac_bits, weight_bits, nearest):
        m = lines_y.shape[0]
        clamped = np.zeros(m, dtype=np.int64)
        one = np.int64(1) << frac_bits
        stop = (nc - 1) * one
        ttop = (nr - 1) * one
        for k in prange(m):
            ob = uint64(lines_y[k] * row_stride + x_off * nch + chan[k])
            y = rows[k]
            s = s0[k] + xa * ds[k]
            t = t0[k] + xa * dt[k]
            s_last = s0[k] + (xb - 1) * ds[k]
            cnt = 0
            if (not nearest) and dt[k] == 0 and min(s, s_last) >= 0 and max(s, s_last) < stop:
                clamped[k] = _line_fast_vq(cb, dim, ix, c2, h2, w2, sh, nr, out, ob, nch, y,
                                           s, ds[k], t, xa, xb, frac_bits, weight_bits, ttop)
                continue
            for x in range(xa, xb):
                if s < 0 or s > stop or _out_of(t, nr, ttop):
                    cnt += 1
                out[ob + uint64(x) * uint64(nch)] = _pixel_vq(
                    cb, dim, ix, c2, h2, w2, sh, y, x, s, t, nc, nr, frac_bits, weight_bits,
                    nearest)
                s += ds[k]
                t += dt[k]
            clamped[k] = cnt
        return clamped

    @njit(cache=True, inline="always")
    def _line_fast_vq(cb, dim, ix, c2, h2, w2, sh, nr, out, ob, nch, y, s, d, t, xa, xb,
                      frac_bits, weight_bits, ttop):
        """A line with t constant and s inside the views throughout (the screen-parallel
        case): the view rows, their weight and the row parts of every address are fixed, as
        in kernels2's fast path; the same arithmetic, so the same pixels."""
        lt, ls, ly, lx = sh[0], sh[1], sh[2], sh[3]
        ms, mx = (1 << ls) - 1, (1 << lx) - 1
        wmax = np.int64(1) << weight_bits
        wm1 = wmax - 1
        shift = frac_bits - weight_bits
        half2 = np.int64(1) << (2 * weight_bits - 1)
        j0, j1, wt = _axis(t, nr, frac_bits, weight_bits, wmax)
        yb = (y >> ly) * w2
        yo = (y & ((1 << ly) - 1)) << lx
        r0 = (j0 >> lt) * c2
        r1 = (j1 >> lt) * c2
        o0 = (j0 & ((1 << lt) - 1)) << ls
        o1 = (j1 & ((1 << lt) - 1)) << ls
        udim = uint64(dim)
        unch = uint64(nch)
        cnt = (xb - xa) if _out_of(t, nr, ttop) else 0
        for x in range(xa, xb):
            i0 = s >> frac_bits
            i1 = i0 + 1
            ws = (s >> shift) & wm1
            xb_ = x >> lx
            xo = x & mx
            a00 = ix[((r0 + (i0 >> ls)) * h2) * w2 + yb + xb_]
            a01 = ix[((r0 + (i1 >> ls)) * h2) * w2 + yb + xb_]
            a10 = ix[((r1 + (i0 >> ls)) * h2) * w2 + yb + xb_]
            a11 = ix[((r1 + (i1 >> ls)) * h2) * w2 + yb + xb_]
            f00 = ((((o0 | (i0 & ms)) << ly) << lx) | yo | xo)
            f01 = ((((o0 | (i1 & ms)) << ly) << lx) | yo | xo)
            f10 = ((((o1 | (i0 & ms)) << ly) << lx) | yo | xo)
            f11 = ((((o1 | (i1 & ms)) << ly) << lx) | yo | xo)
            a = np.int64(cb[uint64(a00) * udim + uint64(f00)])
            h0 = (a << weight_bits) + (np.int64(cb[uint64(a01) * udim + uint64(f01)]) - a) * ws
            b = np.int64(cb[uint64(a10) * udim + uint64(f10)])
            h1 = (b << weight_bits) + (np.int64(cb[uint64(a11) * udim + uint64(f11)]) - b) * ws
            out[ob + uint64(x) * unch] = np.uint8(((h0 << weight_bits) + (h1 - h0) * wt + half2)
                                                  >> (2 * weight_bits))
            s += d
        return cnt

    @njit(parallel=True, cache=True)
    def _pixels_vq(cb, dim, ix, c2, h2, w2, sh, nr, nc, out, row_stride, nch, lines_y, rows,
                   s_all, t_all, chan, x_off, xa, xb, frac_bits, weight_bits, nearest):
        m = lines_y.shape[0]
        clamped = np.zeros(m, dtype=np.int64)
        one = np.int64(1) << frac_bits
        stop = (nc - 1) * one
        ttop = (nr - 1) * one
        for k in prange(m):
            ob = uint64(lines_y[k] * row_stride + x_off * nch + chan[k])
            y = rows[k]
            cnt = 0
            for jx in range(xb - xa):
                s = s_all[k, jx]
                t = t_all[k, jx]
                if s < 0 or s > stop or _out_of(t, nr, ttop):
                    cnt += 1
                x = xa + jx
                out[ob + uint64(x) * uint64(nch)] = _pixel_vq(
                    cb, dim, ix, c2, h2, w2, sh, y, x, s, t, nc, nr, frac_bits, weight_bits,
                    nearest)
            clamped[k] = cnt
        return clamped


_DECODED: dict[int, tuple[VQPlane, np.ndarray]] = {}


def _decoded(plane: VQPlane) -> np.ndarray:
    """The numpy reference's decoded plane, kept for the plane's lifetime (one entry)."""
    hit = _DECODED.get(id(plane))
    if hit is None or hit[0] is not plane:
        _DECODED.clear()
        hit = (plane, plane.decode())
        _DECODED[id(plane)] = hit
    return hit[1]


def _vq_args(plane: VQPlane, out: np.ndarray) -> tuple[Any, ...]:
    if not isinstance(plane, VQPlane):
        raise RendererInputError(f"the VQ kernel needs a VQPlane, got {type(plane).__name__}")
    if not out.flags.c_contiguous:
        raise RendererInputError("the numba kernel needs a C-contiguous output array")
    nr, nc = plane.shape[:2]
    _, c2, h2, w2 = plane.index.shape
    sh = np.array([int(v).bit_length() - 1 for v in plane.block], dtype=np.int64)
    _, wr, nch = out.shape
    return (plane.codebook.reshape(-1), np.int64(plane.codebook.shape[1]),
            plane.index.reshape(-1), np.int64(c2), np.int64(h2), np.int64(w2), sh,
            np.int64(nr), np.int64(nc), out.reshape(-1), np.int64(wr * nch), np.int64(nch))


def _run(fn: Any, args: tuple[Any, ...]) -> np.ndarray:
    return _run_numba(lambda *a: fn(*a[:-2]), args)


def render_lines_fixed2_vq(lf: VQPlane, out: np.ndarray, lines_y: np.ndarray,
                           rows: np.ndarray, s0: np.ndarray, ds: np.ndarray, t0: np.ndarray,
                           dt: np.ndarray, chan: np.ndarray, x_off: int, xa: int, xb: int,
                           frac_bits: int, weight_bits: int, nearest: bool = False,
                           kernel: str = "numba") -> np.ndarray:
    """:func:`renderer_sim.kernels2.render_lines_fixed2` from a :class:`VQPlane`, decoding
    each fetched sample (module notes). Returns the clamped pixels per entry."""
    from renderer_sim import kernels2

    _check_kernel(kernel)
    if lines_y.size == 0 or xb <= xa:
        return np.zeros(lines_y.size, dtype=np.int64)
    if kernel == "numpy":
        return kernels2.render_lines_fixed2(_decoded(lf), out, lines_y, rows, s0, ds, t0,
                                            dt, chan, x_off, xa, xb, frac_bits, weight_bits,
                                            nearest, "numpy")
    return _run(_lines_vq, (*_vq_args(lf, out), lines_y, rows, s0, ds, t0, dt, chan,
                            np.int64(x_off), np.int64(xa), np.int64(xb), np.int64(frac_bits),
                            np.int64(weight_bits), bool(nearest)))


def render_pixels_fixed2_vq(lf: VQPlane, out: np.ndarray, lines_y: np.ndarray,
                            rows: np.ndarray, s: np.ndarray, t: np.ndarray, chan: np.ndarray,
                            x_off: int, xa: int, xb: int, frac_bits: int, weight_bits: int,
                            nearest: bool = False, kernel: str = "numba") -> np.ndarray:
    """:func:`renderer_sim.kernels2.render_pixels_fixed2` from a :class:`VQPlane`."""
    from renderer_sim import kernels2

    _check_kernel(kernel)
    if lines_y.size == 0 or xb <= xa:
        return np.zeros(lines_y.size, dtype=np.int64)
    if kernel == "numpy":
        return kernels2.render_pixels_fixed2(_decoded(lf), out, lines_y, rows, s, t, chan,
                                             x_off, xa, xb, frac_bits, weight_bits, nearest,
                                             "numpy")
    return _run(_pixels_vq, (*_vq_args(lf, out), lines_y, rows, s, t, chan,
                             np.int64(x_off), np.int64(xa), np.int64(xb),
                             np.int64(frac_bits), np.int64(weight_bits), bool(nearest)))


# ------------------------------------------------------------------------------- renderer
def compress_lightfield(lightfield: Any, n_codes: int = 256, *,
                        block: str | tuple[int, ...] = "2x2x2x2", seed: int = 0,
                        **kw: Any) -> list[VQPlane]:
    """One :class:`VQPlane` per plane of a :class:`~renderer_sim.lightfield2.LightField2`
    (grey: one; colour: R, G and B, each its own codebook)."""
    from renderer_sim.lightfield2 import LightField2

    if not isinstance(lightfield, LightField2):
        raise RendererInputError(f"VQ compresses a LightField2, got {type(lightfield).__name__}")
    d = lightfield.data
    planes = [np.ascontiguousarray(d[..., c]) for c in range(3)] if d.ndim == 5 else [d]
    return [train_vq(p, n_codes, block=block, seed=seed + i, **kw)
            for i, p in enumerate(planes)]


class VQRenderer2(JITRenderer2):
    """:class:`~renderer_sim.simulator2.JITRenderer2` drawing from VQ planes: every
    policy, mono and stereo, the same line tables and metrics; only the fetch differs.
    The ideal image and the metrics use the uncompressed field (the truth).

    ``planes``: from :func:`compress_lightfield` of the same field (for stereo on a
    colour field: of its grey version), or None to train them here with ``n_codes`` and
    ``block``. Fixed point only, CPU kernels (``numba`` or the ``numpy`` reference).
    """

    def __init__(self, lightfield: Any, config: Any = None, *,
                 planes: list[VQPlane] | None = None, n_codes: int = 256,
                 block: str | tuple[int, ...] = "2x2x2x2", **kw: Any):
        from renderer_sim.simulator import RenderConfig

        cfg = config or RenderConfig()
        if cfg.fixed is None:
            raise RendererInputError("VQ draws in fixed point: leave RenderConfig.fixed "
                                     "at its default")
        if cfg.kernel not in ("numba", "numpy"):
            raise RendererInputError(f"VQ draws with kernel='numba' or 'numpy', got "
                                     f"{cfg.kernel!r}")
        super().__init__(lightfield, cfg, **kw)
        if planes is None:
            planes = [train_vq(p, n_codes, block=block, seed=i)
                      for i, p in enumerate(self._planes)]
        if len(planes) != len(self._planes) or any(
                not isinstance(q, VQPlane) or q.shape != p.shape
                for q, p in zip(planes, self._planes, strict=False)):
            raise RendererInputError(
                f"VQ planes do not match the field: {len(self._planes)} plane(s) of "
                f"{self._planes[0].shape} needed, got "
                f"{[getattr(q, 'shape', type(q).__name__) for q in planes]}")
        self.vq_planes = list(planes)
        self._kernel_planes = self.vq_planes

    _lines_kernel = staticmethod(render_lines_fixed2_vq)
    _pixels_kernel = staticmethod(render_pixels_fixed2_vq)

    @property
    def vq_nbytes(self) -> int:
        """The bytes the kernel reads from: every plane's index and codebook."""
        return sum(p.nbytes for p in self.vq_planes)

