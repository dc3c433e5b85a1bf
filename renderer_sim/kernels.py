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

Threads: as many as the CPUs this process may run on (``os.sched_getaffinity``), or
``$LATENCY_LAB_KERNEL_THREADS``, or :func:`set_kernel_threads`. The lines go to the threads in
chunks of :data:`DEFAULT_CHUNK_LINES` from a shared queue (``$LATENCY_LAB_KERNEL_CHUNK_LINES``,
:func:`set_kernel_chunk_lines`; 0 is the old even split), and OpenMP's threads sleep rather
than spin while they wait, so one busy core does not stall a frame
(``latency-lab bench --only live.cpu_loaded``).
"""

from __future__ import annotations

import os
from typing import Any

import numpy as np

from renderer_sim._errors import MissingDependencyError, RendererInputError

__all__ = [
    "CHUNK_LINES_ENV",
    "DEFAULT_CHUNK_LINES",
    "HAVE_NUMBA",
    "THREADS_ENV",
    "available_cpus",
    "cpu_kernel",
    "kernel_chunk_lines",
    "kernel_threads",
    "render_lines_fixed",
    "render_lines_float",
    "render_pixels_fixed",
    "set_kernel_chunk_lines",
    "set_kernel_threads",
]

try:  # numba is a dependency, but the simulator must still work where it cannot be installed
    import numba
    from numba import njit, prange, types, uint64
    from numba.core import cgutils
    from numba.extending import intrinsic

    HAVE_NUMBA = True
    # GNU OpenMP (numba's threading layer here) spins ~300000 times at every join and between
    # regions by default. With another process on one of the cores the spinning threads take
    # its time slices from the one that holds the last lines, and a frame costs 5-10x more
    # (issue 13). Threads that sleep instead do not collapse. This must be set before numba
    # launches its threads (libgomp reads it when it loads, on the first parallel call); an
    # OMP_WAIT_POLICY or GOMP_SPINCOUNT of the caller's own is left as it is.
    if "OMP_WAIT_POLICY" not in os.environ and "GOMP_SPINCOUNT" not in os.environ:
        os.environ["OMP_WAIT_POLICY"] = "PASSIVE"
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

    def _fetch_add_typer(typingctx, counter, inc):
        """Atomic ``counter[0] += inc``, returning the old value (a work queue's head)."""
        if not (isinstance(counter, types.Array) and counter.ndim == 1
                and counter.dtype == types.int64):
            return None
        sig = types.int64(counter, types.int64)

        def codegen(context, builder, sig, args):
            ary = context.make_array(sig.args[0])(context, builder, args[0])
            ptr = cgutils.get_item_pointer(context, builder, sig.args[0], ary,
                                           [context.get_constant(types.intp, 0)])
            return builder.atomic_rmw("add", ptr, args[1], "monotonic")

        return sig, codegen

    #: ``_fetch_add(counter, inc)`` in jitted code (typed Any: mypy sees the typer's signature).
    _fetch_add: Any = intrinsic(_fetch_add_typer)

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

    @njit(cache=True, inline="always")
    def _draw_line(k, lf, n, hw, wv, out, row_stride, nch, lines_y, rows, s0, ds, chan,
                   x_off, xa, xb, frac_bits, weight_bits, nearest):
        """Entry ``k`` of the per-line kernel; returns its clamped pixels."""
        one = np.int64(1) << frac_bits
        wmax = np.int64(1) << weight_bits
        wm1 = np.int32(wmax - 1)
        half = np.int32(wmax >> 1)
        shift = frac_bits - weight_bits
        top = (n - 1) * one
        uhw = uint64(hw)
        unch = uint64(nch)
        base, ob = _line_offsets(rows[k], lines_y[k], chan[k], wv, row_stride, x_off, nch)
        d = ds[k]
        s_first = s0[k] + xa * d
        s_last = s0[k] + (xb - 1) * d
        s = s_first
        cnt = 0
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
            for x in range(xa, xb):
                if s < 0 or s > top:
                    cnt += 1
                out[ob + uint64(x) * unch] = _pixel(lf, uhw, base, x, s, n, frac_bits,
                                                    weight_bits, wmax, half, nearest)
                s += d
        return cnt

    @njit(cache=True, inline="always")
    def _draw_pixels(k, lf, n, hw, wv, out, row_stride, nch, lines_y, rows, s_all, chan,
                     x_off, xa, xb, frac_bits, weight_bits, nearest):
        """Entry ``k`` of the per-pixel kernel; returns its clamped pixels."""
        one = np.int64(1) << frac_bits
        wmax = np.int64(1) << weight_bits
        half = wmax >> 1
        top = (n - 1) * one
        uhw = uint64(hw)
        unch = uint64(nch)
        base, ob = _line_offsets(rows[k], lines_y[k], chan[k], wv, row_stride, x_off, nch)
        cnt = 0
        for j in range(xb - xa):
            s = s_all[k, j]
            if s < 0 or s > top:
                cnt += 1
            x = xa + j
            out[ob + uint64(x) * unch] = _pixel(lf, uhw, base, x, s, n, frac_bits,
                                                weight_bits, wmax, half, nearest)
        return cnt

    # Two schedules (see ``set_kernel_chunk_lines``): ``chunk <= 0`` is numba's even split of
    # the entries over the threads; otherwise ``workers`` loop bodies take ``chunk`` entries at
    # a time from a shared atomic counter until none are left, so a thread that shares its
    # core with another process simply takes fewer chunks, and the join waits for one chunk
    # at most. Every entry is drawn by exactly one thread either way: the pixels are the same.

    @njit(parallel=True, cache=True)
    def _render_lines_numba(lf, n, hw, wv, out, row_stride, nch, lines_y, rows, s0, ds, chan,
                            x_off, xa, xb, frac_bits, weight_bits, nearest, chunk, workers):
        m = lines_y.shape[0]
        clamped = np.zeros(m, dtype=np.int64)
        if chunk <= 0:
            for k in prange(m):
                clamped[k] = _draw_line(k, lf, n, hw, wv, out, row_stride, nch, lines_y,
                                        rows, s0, ds, chan, x_off, xa, xb, frac_bits,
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
                        clamped[k] = _draw_line(k, lf, n, hw, wv, out, row_stride, nch,
                                                lines_y, rows, s0, ds, chan, x_off, xa, xb,
                                                frac_bits, weight_bits, nearest)
        return clamped

    @njit(parallel=True, cache=True)
    def _render_pixels_numba(lf, n, hw, wv, out, row_stride, nch, lines_y, rows, s_all, chan,
                             x_off, xa, xb, frac_bits, weight_bits, nearest, chunk, workers):
        m = lines_y.shape[0]
        clamped = np.zeros(m, dtype=np.int64)
        if chunk <= 0:
            for k in prange(m):
                clamped[k] = _draw_pixels(k, lf, n, hw, wv, out, row_stride, nch, lines_y,
                                          rows, s_all, chan, x_off, xa, xb, frac_bits,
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
                        clamped[k] = _draw_pixels(k, lf, n, hw, wv, out, row_stride, nch,
                                                  lines_y, rows, s_all, chan, x_off, xa, xb,
                                                  frac_bits, weight_bits, nearest)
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


# --------------------------------------------------------------------------- threads and chunks
#: Environment variable: the numba kernels' thread count (an integer >= 1; default: the CPUs
#: this process may run on, ``os.sched_getaffinity``). ``set_kernel_threads`` overrides it.
THREADS_ENV = "LATENCY_LAB_KERNEL_THREADS"
#: Environment variable: entries (raster lines) a thread takes from the work queue at a time
#: (an integer >= 0; 0 is numba's even split over the threads, the schedule before issue 13).
CHUNK_LINES_ENV = "LATENCY_LAB_KERNEL_CHUNK_LINES"
#: The default chunk: 8 lines of 640 pixels are ~10 us of work, against ~1 us to take one.
DEFAULT_CHUNK_LINES = 8

_threads_set: int | None = None
_chunk_set: int | None = None


def available_cpus() -> int:
    """The CPUs this process may run on (its affinity mask, which ``taskset``, cgroups'
    cpusets and container limits narrow), not ``os.cpu_count()``."""
    try:
        return max(1, len(os.sched_getaffinity(0)))
    except (AttributeError, OSError):  # pragma: no cover - platforms without affinity masks
        return max(1, os.cpu_count() or 1)


def _pool_size() -> int:
    return int(vars(numba.config)["NUMBA_NUM_THREADS"]) if HAVE_NUMBA else 1


def _checked_count(value: object, what: str, minimum: int, remedy: str) -> int:
    if (isinstance(value, bool) or not isinstance(value, int | np.integer)
            or int(value) < minimum):
        raise RendererInputError(f"{what} must be an integer >= {minimum}, got {value!r}; "
                                 f"{remedy}")
    n = int(value)
    if what.endswith("threads") and n > _pool_size():
        raise RendererInputError(f"{what} is {n}, above numba's thread pool of "
                                 f"{_pool_size()} (NUMBA_NUM_THREADS); ask for at most that "
                                 f"many")
    return n


def _from_env(name: str, minimum: int) -> int | None:
    raw = os.environ.get(name, "").strip()
    if not raw:
        return None
    try:
        value: object = int(raw)
    except ValueError:
        value = raw
    what = f"{name} (environment) " + ("threads" if name == THREADS_ENV else "lines")
    return _checked_count(value, what, minimum, f"set {name} to such an integer or unset it")


def set_kernel_threads(n: int | None) -> None:
    """Draw with ``n`` threads (>= 1, at most numba's pool), or None: ``$LATENCY_LAB_KERNEL_
    THREADS`` if set, else the CPUs of this process's affinity mask. :class:`RendererInputError`
    for anything else."""
    global _threads_set
    _threads_set = None if n is None else _checked_count(
        n, "kernel threads", 1, "pass None for the CPUs this process may run on")


def set_kernel_chunk_lines(n: int | None) -> None:
    """Hand lines to the threads ``n`` at a time from a shared queue (>= 1), or 0 for numba's
    even split (one block per thread, joined at a barrier: one slow thread holds up the
    frame), or None: ``$LATENCY_LAB_KERNEL_CHUNK_LINES`` if set, else
    :data:`DEFAULT_CHUNK_LINES`. The pixels are the same either way."""
    global _chunk_set
    _chunk_set = None if n is None else _checked_count(
        n, "kernel chunk lines", 0, "pass 0 for the even split or None for the default")


def kernel_threads() -> int:
    """The thread count the numba kernels use now (see :func:`set_kernel_threads`)."""
    if _threads_set is not None:
        return _threads_set
    env = _from_env(THREADS_ENV, 1)
    return env if env is not None else min(available_cpus(), _pool_size())


def kernel_chunk_lines() -> int:
    """Lines per work-queue chunk the numba kernels use now, 0 for the even split (see
    :func:`set_kernel_chunk_lines`)."""
    if _chunk_set is not None:
        return _chunk_set
    env = _from_env(CHUNK_LINES_ENV, 0)
    return env if env is not None else DEFAULT_CHUNK_LINES


def _run_numba(fn, args):
    """``fn(*args, chunk, workers)`` on :func:`kernel_threads` threads; the caller's numba
    thread count is restored after."""
    threads = kernel_threads()
    chunk = kernel_chunk_lines()
    prev = numba.get_num_threads()
    numba.set_num_threads(threads)
    try:
        return fn(*args, np.int64(chunk), np.int64(threads))
    finally:
        numba.set_num_threads(prev)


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
        return _run_numba(_render_lines_numba, (
            *_flat_args(lf, out), lines_y, rows, s0, ds, chan, np.int64(x_off), np.int64(xa),
            np.int64(xb), np.int64(frac_bits), np.int64(weight_bits), bool(nearest)))
    return render_lines_fixed_numpy(lf, out, lines_y, rows, s0, ds, chan, x_off, xa, xb,
                                    frac_bits, weight_bits, nearest)


def render_pixels_fixed(lf, out, lines_y, rows, s, chan, x_off, xa, xb, frac_bits,
                        weight_bits, nearest=False, kernel="numba"):
    """Fill raster lines from per-pixel fixed-point ``s`` of shape (L, xb - xa)."""
    _check_kernel(kernel)
    if lines_y.size == 0 or xb <= xa:
        return np.zeros(lines_y.size, dtype=np.int64)
    if kernel == "numba":
        return _run_numba(_render_pixels_numba, (
            *_flat_args(lf, out), lines_y, rows, np.ascontiguousarray(s), chan,
            np.int64(x_off), np.int64(xa), np.int64(xb), np.int64(frac_bits),
            np.int64(weight_bits), bool(nearest)))
    return render_pixels_fixed_numpy(lf, out, lines_y, rows, s, chan, x_off, xa, xb,
                                     frac_bits, weight_bits, nearest)


def cpu_kernel(kernel: str) -> str:
    """The CPU kernel for what the GL kernel does not draw (the pixel policy's per-pixel s):
    ``kernel`` itself unless it is ``"gl"``."""
    if kernel != "gl":
        return kernel
    return "numba" if HAVE_NUMBA else "numpy"
