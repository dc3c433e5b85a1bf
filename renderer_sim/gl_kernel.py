"""The JIT pixel kernel as an OpenGL fragment shader, bit-exact with the numpy reference.

:class:`GLKernel` keeps one light field on the GPU (an ``RG8UI`` 2D-array texture, one layer
per view ``i`` whose texel ``(x, row)`` holds views ``i`` and ``min(i + 1, N - 1)``, so that
the blend's two views come in one ``texelFetch``; no filtering or normalisation touches the
bytes; it takes ``2 * N * H * W`` bytes, 64 MiB for the paper's 128x512x512)
and draws raster lines from the same per-line fixed-point coefficients as
:func:`renderer_sim.kernels.render_lines_fixed`: entry ``k`` shows view row ``rows[k]`` on
raster line ``lines_y[k]``, channel ``chan[k]``, view columns ``xa <= x < xb`` at raster
columns ``x + x_off``, with ``s(x) = s0[k] + x * ds[k]`` and the blend, clamping, ``nearest``
rule and rounding of :mod:`renderer_sim.kernels`.

Per draw only the latch table is uploaded: one ``ivec4`` per entry (:func:`pack_table`) into
a uniform buffer that the fragment shader indexes by its row, bound in chunks of up to 4096
entries (the uniform-block size limit), one quad per chunk. The view count, ``frac_bits``,
``weight_bits`` and ``nearest`` are compile-time constants of the shader (one program per
combination, compiled on first use). On llvmpipe this halves the time a 640x480 frame takes
against two table and two light-field fetches a pixel with those values as uniforms.

Why no 64-bit integers are needed
---------------------------------
``s`` is int64 on the CPU, and GLSL 3.30 has no 64-bit integers. ``s`` is linear in ``x``, so
the pixels of a line with ``s < 0`` and with ``s > top = (n - 1) << frac_bits`` (the clamped
ones) form a prefix and a suffix of ``[xa, xb)``. The latch table gives, per entry, computed
exactly in int64 on the CPU:

* ``lo <= hi``: the unclamped pixels are ``lo <= x < hi``;
* ``pre``: the view the prefix ``x < lo`` shows (0 or ``n - 1``); the suffix shows the other;
* ``s_ref = s(lo)`` and ``ds`` (0 where fewer than two pixels are unclamped).

For ``lo <= x < hi`` the shader computes ``s = s_ref + (x - lo) * ds`` in 32-bit ``int``.
Every value involved is exact: ``0 <= s(x) <= top`` and ``|(x - lo) * ds| = |s(x) - s_ref|
<= top``, and ``top + 2**(frac_bits - 1) < 2**31`` is required (:func:`check_ranges`). A line
with two unclamped pixels has ``|ds| <= top``, so ``ds`` fits too. The clamped counts are
``(xb - xa) - (hi - lo)`` per entry, the numpy reference's counts exactly.

The ranges assumed, refused otherwise with a :class:`~renderer_sim.RendererInputError` that
names the field: ``(n - 1) * 2**frac_bits + 2**(frac_bits - 1) < 2**31``; ``0 <= weight_bits
<= min(frac_bits, 23)`` (``255 * 2**weight_bits`` plus the rounding fits ``int``); ``|s0| <
2**61`` and ``|ds| * max(|xa|, |xb|) < 2**61`` (so that ``s`` and the boundaries are exact
int64, as they are in the reference); the light field, the drawn width and the entry count
within the GL texture limits.

Where the result goes
---------------------
:meth:`GLKernel.draw_lines` takes the CPU kernels' arguments (less the light field, which is
on the GPU), writes into the caller's ``out`` array and returns the clamped counts: the
offline paths (replay ``--save-frames``/``--video``, ``RenderConfig(kernel="gl")``).
:meth:`GLKernel.render` draws into the kernel's own ``R8UI`` target only (entry ``k`` on row
``k``), and :meth:`GLKernel.read` reads that back; :meth:`GLKernel.draw_to` draws at raster
positions into a given normalised framebuffer (a window's), writing only each entry's channel.
"""

from __future__ import annotations

import contextlib
from typing import TYPE_CHECKING, Any

import numpy as np

from renderer_sim._errors import RendererInputError
from renderer_sim._optional import require

if TYPE_CHECKING:
    import moderngl

__all__ = ["GL_HINT", "GLKernel", "check_ranges", "latch_table", "pack_table", "release_kernels",
           "shared_context"]

GL_HINT = "pip install 'latency-lab[render]'"
_S_BOUND = 1 << 61

_VS = """
#version 330
uniform vec4 rect;  // x0, y0, x1, y1 in pixels
uniform ivec2 vp;
void main() {
    vec2 p = vec2((gl_VertexID & 1) == 1 ? rect.z : rect.x,
                  (gl_VertexID & 2) == 2 ? rect.w : rect.y);
    gl_Position = vec4(2.0 * p / vec2(vp) - 1.0, 0.0, 1.0);
}
"""

# The fragment shader (after its #version line, the #defines N_VIEWS, FRAC_BITS,
# WEIGHT_BITS, NEAREST and CHUNK, and for the R8UI target COMPACT: compile-time constants fold
# the fixed-point arithmetic, which llvmpipe would otherwise do per pixel from uniforms).
# One latch-table entry is one ivec4 of a uniform block (row | pre << 16 | drawn << 17 |
# chan << 18, lo | hi << 16, s_ref, ds: :func:`pack_table`), and one texel of
# the RG8UI light field holds views i and i + 1 at the same (x, row), so a pixel costs one
# texture fetch. Clamped pixels take s = 0 (view 0) or s = top (view n - 1): with
# i0 = clamp(idx, 0, n - 2) and w = wmax at idx = n - 1 the blend then yields exactly those
# views, without branches.
_FS = """
uniform usampler2DArray lf;
uniform int xa;
uniform int x_off;
const int n = N_VIEWS;
const int frac_bits = FRAC_BITS;
const int weight_bits = WEIGHT_BITS;
uniform int only_chan;
uniform int vp_h;
uniform int base;  // the first table entry in the bound chunk
layout(std140) uniform Table { ivec4 entry[CHUNK]; };
#ifdef COMPACT
out uint color;
#else
out vec4 color;
#endif
void main() {
    int px = int(gl_FragCoord.x);
#ifdef COMPACT
    // The compact target has entry k on row k.
    int x = xa + px;
    ivec4 t = entry[int(gl_FragCoord.y) - base];
#else
    // A raster target's table is one entry per line.
    int x = px - x_off;
    ivec4 t = entry[vp_h - 1 - int(gl_FragCoord.y) - base];
    if (((t.x >> 17) & 1) == 0 || (t.x >> 18) != only_chan) discard;
#endif
    int row = t.x & 0xffff;
    int lo = t.y & 0xffff;
    int hi = t.y >> 16;
    int top = (n - 1) << frac_bits;
    int s_pre = ((t.x >> 16) & 1) == 0 ? 0 : top;
    // Exact for lo <= x < hi (0 <= s <= top); replaced outside, where it may wrap.
    int s = t.z + (x - lo) * t.w;
    s = x < lo ? s_pre : (x >= hi ? top - s_pre : s);
    int v;
#if NEAREST
    v = int(texelFetch(lf, ivec3(x, row, min((s + ((1 << frac_bits) >> 1)) >> frac_bits,
                                             n - 1)), 0).r);
#else
    {
        int wmax = 1 << weight_bits;
        int idx = s >> frac_bits;
        int i0 = clamp(idx, 0, max(n - 2, 0));
        int w = idx >= n - 1 ? wmax : (s >> (frac_bits - weight_bits)) & (wmax - 1);
        ivec2 ab = ivec2(texelFetch(lf, ivec3(x, row, i0), 0).rg);  // views i0, min(i0 + 1, n - 1)
        v = (ab.x * (wmax - w) + ab.y * w + (wmax >> 1)) >> weight_bits;
    }
#endif
#ifdef COMPACT
    color = uint(v);
#else
    color = vec4(float(v) / 255.0);
#endif
}
"""

_shared: dict[str, Any] = {}


def shared_context() -> moderngl.Context:
    """The process's headless GL context for kernels made without one (made on first use,
    through :func:`renderer_sim.mixed_reality.gl.create_context`).

    Raises
    ------
    MissingDependencyError
        moderngl is not installed (with the line that installs it).
    GLUnavailable
        EGL offers no OpenGL 3.3 context.
    """
    if "ctx" not in _shared:
        require("moderngl", "moderngl", GL_HINT, "the gl kernel")
        from renderer_sim.mixed_reality.gl import create_context

        _shared["ctx"] = create_context()
    return _shared["ctx"]


def check_ranges(n: int, frac_bits: int, weight_bits: int, s0: np.ndarray, ds: np.ndarray,
                 xa: int, xb: int) -> None:
    """Refuse what the 32-bit shader cannot draw exactly (see the module notes)."""
    if not 0 <= frac_bits <= 30 or ((n - 1) << frac_bits) + ((1 << frac_bits) >> 1) >= 1 << 31:
        raise RendererInputError(
            f"frac_bits={frac_bits} with {n} views: the gl kernel needs (views - 1) * "
            f"2**frac_bits + 2**(frac_bits - 1) < 2**31; use fewer fraction bits or the numba "
            f"kernel")
    if not 0 <= weight_bits <= min(frac_bits, 23):
        raise RendererInputError(f"weight_bits={weight_bits}: the gl kernel needs 0 <= "
                                 f"weight_bits <= min(frac_bits, 23)")
    if s0.size and int(np.abs(s0).max()) >= _S_BOUND:
        raise RendererInputError("s0: the gl kernel needs |s0| < 2**61 (fixed point)")
    span = max(abs(xa), abs(xb), 1)
    if ds.size and int(np.abs(ds).max()) >= _S_BOUND // span:
        raise RendererInputError(f"ds: the gl kernel needs |ds| * {span} < 2**61 (fixed point)")


def latch_table(n: int, lines_y: np.ndarray, rows: np.ndarray, s0: np.ndarray,
                ds: np.ndarray, chan: np.ndarray, xa: int, xb: int, frac_bits: int
                ) -> tuple[np.ndarray, np.ndarray]:
    """The per-entry latch table the shader reads, (L, 2, 4) int32 (row, s_ref, ds, 1;
    lo, hi, pre, chan), and the clamped pixels per entry, (L,) int64 (module notes)."""
    s0 = s0.astype(np.int64)
    ds = ds.astype(np.int64)
    top = np.int64((n - 1) << frac_bits)
    pos, neg = ds > 0, ds < 0
    d = np.where(neg, -ds, np.where(pos, ds, 1))
    # ds > 0: first x with s >= 0, first x with s > top; ds < 0: first x with s <= top, first
    # x with s < 0 (floor division is exact in int64 within the checked ranges).
    lo = np.where(pos, -(s0 // d), -((top - s0) // d))
    hi = np.where(pos, (top - s0) // d + 1, s0 // d + 1)
    inside = (s0 >= 0) & (s0 <= top)
    zero = ~(pos | neg)
    lo = np.where(zero, np.where(inside, xa, xb), lo)
    hi = np.where(zero, xb, hi)
    lo = np.clip(lo, xa, xb)
    hi = np.clip(np.maximum(hi, lo), xa, xb)
    cnt = hi - lo
    pre = np.where(pos | (zero & (s0 < 0)), 0, n - 1)
    s_ref = np.where(cnt > 0, s0 + lo * ds, 0)
    d_used = np.where(cnt > 1, ds, 0)
    table = np.empty((lines_y.size, 2, 4), dtype=np.int32)
    table[:, 0, 0] = rows
    table[:, 0, 1] = s_ref
    table[:, 0, 2] = d_used
    table[:, 0, 3] = 1  # drawn (a raster-indexed table has 0 on lines not drawn)
    table[:, 1, 0] = lo
    table[:, 1, 1] = hi
    table[:, 1, 2] = pre
    table[:, 1, 3] = chan
    return table, ((xb - xa) - cnt).astype(np.int64)


def pack_table(table: np.ndarray) -> np.ndarray:
    """A :func:`latch_table` (L, 2, 4) as the shader's uniform block reads it, (L, 4) int32:
    ``row | (pre != 0) << 16 | drawn << 17 | (chan & 3) << 18``, ``lo | hi << 16``, ``s_ref``,
    ``ds`` (rows, ``lo`` and ``hi`` are below 2**16: the GL texture limits)."""
    t = table.astype(np.int64)
    packed = np.empty((table.shape[0], 4), dtype=np.int32)
    packed[:, 0] = (t[:, 0, 0] | (t[:, 1, 2] != 0).astype(np.int64) << 16 | t[:, 0, 3] << 17
                    | (t[:, 1, 3] & 3) << 18)
    packed[:, 1] = t[:, 1, 0] | t[:, 1, 1] << 16
    packed[:, 2] = table[:, 0, 1]
    packed[:, 3] = table[:, 0, 2]
    return packed


class GLKernel:
    """One light field on the GPU and the fragment shader that draws lines from it.

    Parameters
    ----------
    lightfield : (N, H, W) uint8
        The views (a :class:`~renderer_sim.LightField`'s ``data``, one plane of a colour one).
    ctx : moderngl.Context, optional
        The context to draw in (a window's); default :func:`shared_context`.

    Raises
    ------
    MissingDependencyError
        moderngl is not installed.
    RendererInputError
        The light field is not (N, H, W) uint8 or exceeds the GL texture limits.
    """

    def __init__(self, lightfield: np.ndarray, ctx: moderngl.Context | None = None):
        mgl = require("moderngl", "moderngl", GL_HINT, "the gl kernel")
        lf = np.asarray(lightfield)
        if lf.ndim != 3 or lf.dtype != np.uint8 or 0 in lf.shape:
            raise RendererInputError(f"lightfield must be a non-empty (N, H, W) uint8 array, got "
                                     f"{lf.dtype} {lf.shape}")
        self.ctx = ctx if ctx is not None else shared_context()
        self.n, self.h, self.w = (int(v) for v in lf.shape)
        self._mgl = mgl
        max_size = min(int(self.ctx.info["GL_MAX_TEXTURE_SIZE"]), 0xFFFF)  # 16-bit packing
        max_layers = int(self.ctx.info["GL_MAX_ARRAY_TEXTURE_LAYERS"])
        if self.h > max_size or self.w > max_size or self.n > max_layers:
            raise RendererInputError(
                f"lightfield of shape {lf.shape} exceeds this GL's limits ({max_layers} views, "
                f"{max_size} pixels a side); use the numba kernel")
        self._max_entries = max_size
        # Entries per uniform-block binding (the table is drawn in chunks of this many rows).
        block = int(self.ctx.info.get("GL_MAX_UNIFORM_BLOCK_SIZE", 16384))
        self._chunk = max(64, min(4096, block // 16))
        self._objs: list[Any] = []
        self._use()
        # Layer i, texel (x, row) holds views i and min(i + 1, n - 1): 2 * N * H * W bytes.
        pairs = np.empty((self.n, self.h, self.w, 2), dtype=np.uint8)
        pairs[..., 0] = lf
        pairs[:-1, ..., 1] = lf[1:]
        pairs[-1, ..., 1] = lf[-1]
        self.tex = self._own(self.ctx.texture_array((self.w, self.h, self.n), 2,
                                                    pairs.tobytes(), dtype="u1"))
        del pairs
        self.tex.filter = (mgl.NEAREST, mgl.NEAREST)
        # (compact, frac_bits, weight_bits, nearest) -> (program, vertex array), compiled on
        # first use; the draw's (frac_bits, weight_bits, nearest, xa, x_off), set by _prepare.
        self._programs: dict[tuple[bool, int, int, bool], tuple[Any, Any]] = {}
        self._params: tuple[int, int, bool, int, int] = (0, 0, False, 0, 0)
        self._table_buf: Any = None
        self._target: Any = None
        self._fbo: Any = None
        self._last: tuple[int, int] = (0, 0)

    def _use(self) -> None:
        """Make the kernel's context current (a context manager's exit would leave none
        current, which breaks its owner's next call)."""
        self.ctx.__enter__()

    def _own(self, obj: Any) -> Any:
        self._objs.append(obj)
        return obj

    def _program(self, compact: bool) -> tuple[Any, Any]:
        """The program (and its vertex array) for the last :meth:`_prepare`'s constants, with
        its per-draw uniforms set."""
        frac_bits, weight_bits, nearest, xa, x_off = self._params
        key = (compact, frac_bits, weight_bits, nearest)
        if key not in self._programs:
            head = (f"#version 330\n#define N_VIEWS {self.n}\n#define FRAC_BITS {frac_bits}\n"
                    f"#define WEIGHT_BITS {weight_bits}\n#define NEAREST {int(nearest)}\n"
                    f"#define CHUNK {self._chunk}\n" + ("#define COMPACT\n" if compact else ""))
            prog = self._own(self.ctx.program(vertex_shader=_VS, fragment_shader=head + _FS))
            prog["lf"] = 0
            prog["Table"].binding = 1
            self._programs[key] = (prog, self._own(self.ctx.vertex_array(prog, [])))
        prog, vao = self._programs[key]
        for name, v in (("xa", xa), ("x_off", x_off)):
            if name in prog:
                prog[name] = v
        return prog, vao

    def _upload(self, table: np.ndarray) -> None:
        """Write the packed table (L, 4) int32 into the uniform buffer, whose size is a whole
        number of chunks so that every chunk binds in full."""
        c = self._chunk
        size = -(-max(table.shape[0], 1) // c) * c * 16
        if self._table_buf is None or self._table_buf.size < size:
            if self._table_buf is not None:
                self._table_buf.release()
            self._table_buf = self.ctx.buffer(reserve=size)
        self._table_buf.write(np.ascontiguousarray(table).tobytes())
        self.tex.use(0)

    def _draw_chunks(self, p: Any, vao: Any, k0: int, k1: int, rect_of: Any) -> None:
        """Draw table entries ``k0 <= k < k1``, one uniform-block chunk at a time; ``rect_of``
        maps an entry range to its pixel rectangle."""
        c = self._chunk
        for b in range(k0 - k0 % c, k1, c):
            self._table_buf.bind_to_uniform_block(1, offset=b * 16, size=c * 16)
            p["base"] = b
            p["rect"] = rect_of(max(b, k0), min(b + c, k1))
            vao.render(self._mgl.TRIANGLE_STRIP, vertices=4)

    def _prepare(self, lines_y, rows, s0, ds, chan, x_off, xa, xb, frac_bits, weight_bits,
                 nearest) -> tuple[np.ndarray, np.ndarray]:
        lines_y, rows, s0, ds, chan = (np.asarray(a, dtype=np.int64).reshape(-1)
                                       for a in (lines_y, rows, s0, ds, chan))
        m = lines_y.size
        for name, a in (("rows", rows), ("s0", s0), ("ds", ds), ("chan", chan)):
            if a.size != m:
                raise RendererInputError(f"{name} has {a.size} entries, lines_y has {m}")
        if m > self._max_entries:
            raise RendererInputError(f"lines_y: the gl kernel draws at most {self._max_entries} "
                                     f"entries a call, got {m}")
        if not 0 <= xa <= xb <= self.w:
            raise RendererInputError(f"xa={xa}, xb={xb}: need 0 <= xa <= xb <= {self.w} (the "
                                     f"light field's width)")
        if m and (rows.min() < 0 or rows.max() >= self.h):
            raise RendererInputError(f"rows must be in [0, {self.h}) (the light field's "
                                     f"height)")
        check_ranges(self.n, int(frac_bits), int(weight_bits), s0, ds, int(xa), int(xb))
        table, clamped = latch_table(self.n, lines_y, rows, s0, ds, chan, int(xa), int(xb),
                                     int(frac_bits))
        self._params = (int(frac_bits), int(weight_bits), bool(nearest), int(xa), int(x_off))
        return table, clamped

    def render(self, lines_y, rows, s0, ds, chan, x_off, xa, xb, frac_bits, weight_bits,
               nearest=False) -> np.ndarray:
        """Upload the latch table and draw entry ``k`` on row ``k`` of the kernel's own target
        (columns ``0 .. xb - xa``); :meth:`read` fetches it. Returns the clamped pixels per
        entry, (L,) int64. Arguments as :func:`renderer_sim.kernels.render_lines_fixed`'s."""
        xa, xb = int(xa), int(xb)
        self._use()
        table, clamped = self._prepare(lines_y, rows, s0, ds, chan, x_off, xa, xb,
                                       frac_bits, weight_bits, nearest)
        m, width = table.shape[0], xb - xa
        self._last = (width, m)
        if m == 0 or width == 0:
            return clamped
        if self._target is None or self._target.size[0] < width \
                or self._target.size[1] < m:
            if self._fbo is not None:
                self._fbo.release()
                self._target.release()
            size = (max(width, self.w), max(m, 1024 if m <= 1024 else m))
            self._target = self.ctx.texture(size, 1, dtype="u1")
            self._fbo = self.ctx.framebuffer([self._target])
        self._upload(pack_table(table))
        self._fbo.use()
        prog, vao = self._program(True)
        prog["vp"] = self._target.size
        self.ctx.disable(self._mgl.BLEND | self._mgl.DEPTH_TEST | self._mgl.CULL_FACE)
        self._draw_chunks(prog, vao, 0, m,
                          lambda a, b: (0.0, float(a), float(width), float(b)))
        return clamped

    def read(self) -> np.ndarray:
        """The last :meth:`render`'s pixels, (L, xb - xa) uint8, entry ``k`` in row ``k``."""
        width, m = self._last
        if m == 0 or width == 0:
            return np.zeros((m, width), dtype=np.uint8)
        self._use()
        data = self._fbo.read(viewport=(0, 0, width, m), components=1, dtype="u1")
        return np.frombuffer(data, dtype=np.uint8).reshape(m, width)

    def draw_lines(self, out, lines_y, rows, s0, ds, chan, x_off, xa, xb, frac_bits,
                   weight_bits, nearest=False) -> np.ndarray:
        """The CPU kernels' ``render_lines_fixed`` on the GPU: fill ``out`` (H_r, W_r, C)
        uint8 and return the clamped pixels per entry, bit-exact with the numpy reference."""
        if not (isinstance(out, np.ndarray) and out.ndim == 3 and out.dtype == np.uint8):
            raise RendererInputError("out must be an (H, W, C) uint8 array")
        xa, xb, x_off = int(xa), int(xb), int(x_off)
        ly = np.asarray(lines_y, dtype=np.int64).reshape(-1)
        ch = np.asarray(chan, dtype=np.int64).reshape(-1)
        if ly.size and (ly.min() < 0 or ly.max() >= out.shape[0]):
            raise RendererInputError(f"lines_y must be in [0, {out.shape[0]}) (out's height)")
        if ch.size and (ch.min() < 0 or ch.max() >= out.shape[2]):
            raise RendererInputError(f"chan must be in [0, {out.shape[2]}) (out's channels)")
        if xb > xa and (xa + x_off < 0 or xb + x_off > out.shape[1]):
            raise RendererInputError(f"x_off={x_off}: columns {xa + x_off}..{xb + x_off} fall "
                                     f"outside out's width {out.shape[1]}")
        clamped = self.render(ly, rows, s0, ds, ch, x_off, xa, xb, frac_bits, weight_bits,
                              nearest)
        if ly.size == 0 or xb <= xa:
            return clamped
        p = self.read()
        x = np.arange(xa, xb, dtype=np.int64) + x_off
        out[ly[:, None], x[None, :], ch[:, None]] = p
        return clamped

    def draw_to(self, fbo: moderngl.Framebuffer, lines_y, rows, s0, ds, chan, x_off, xa, xb,
                frac_bits, weight_bits, nearest=False) -> np.ndarray:
        """Draw at raster positions into ``fbo`` (a normalised 8-bit colour framebuffer such as
        a window's; raster line 0 at the top), writing only channel ``chan[k]`` of each entry's
        pixels. Returns the clamped pixels per entry."""
        xa, xb, x_off = int(xa), int(xb), int(x_off)
        ly = np.asarray(lines_y, dtype=np.int64).reshape(-1)
        fw, fh = (int(v) for v in fbo.size)
        if ly.size and (ly.min() < 0 or ly.max() >= fh or np.unique(ly).size != ly.size):
            raise RendererInputError(f"lines_y must be distinct raster lines in [0, {fh}) (the "
                                     f"framebuffer's height)")
        if xb > xa and (xa + x_off < 0 or xb + x_off > fw):
            raise RendererInputError(f"x_off={x_off}: columns {xa + x_off}..{xb + x_off} fall "
                                     f"outside the framebuffer's width {fw}")
        self._use()
        table, clamped = self._prepare(ly, rows, s0, ds, chan, x_off, xa, xb,
                                       frac_bits, weight_bits, nearest)
        if ly.size == 0 or xb <= xa:
            return clamped
        chans = np.unique(table[:, 1, 3])
        if chans.min() < 0 or chans.max() > 3:
            raise RendererInputError("chan must be in [0, 4) (RGBA) for a framebuffer")
        by_line = np.zeros((fh, 4), dtype=np.int32)  # drawn = 0 on the lines not drawn
        by_line[ly] = pack_table(table)
        self._upload(by_line)
        fbo.use()
        p, vao = self._program(False)
        p["vp"] = (fw, fh)
        p["vp_h"] = fh
        x0, x1 = float(xa + x_off), float(xb + x_off)
        self.ctx.disable(self._mgl.BLEND | self._mgl.DEPTH_TEST | self._mgl.CULL_FACE)
        mask = fbo.color_mask
        try:
            for c in chans:
                fbo.color_mask = tuple(i == c for i in range(4))
                fbo.use()  # moderngl applies a framebuffer's mask when it is bound
                p["only_chan"] = int(c)
                # Raster line k is framebuffer row fh - 1 - k.
                self._draw_chunks(p, vao, int(ly.min()), int(ly.max()) + 1,
                                  lambda a, b: (x0, float(fh - b), x1, float(fh - a)))
        finally:
            fbo.color_mask = mask
            fbo.use()
        return clamped

    def finish(self) -> None:
        """Wait until the GPU has done every draw (for timing)."""
        self._use()
        self.ctx.finish()

    def release(self) -> None:
        """Release the kernel's GL objects (the context stays its owner's)."""
        from renderer_sim.mixed_reality.gl import bind_default_framebuffer

        self._use()
        bind_default_framebuffer(self.ctx)
        for obj in (self._fbo, self._target, self._table_buf, *reversed(self._objs)):
            if obj is not None:
                obj.release()
        self._objs, self._fbo, self._target, self._table_buf = [], None, None, None
        self._programs = {}


def release_kernels(made: list[Any]) -> None:
    """Release the kernels in ``made`` and empty it (a renderer's finalizer: the context may
    be gone at interpreter exit, so a failure to release is ignored)."""
    for k in made:
        with contextlib.suppress(Exception):
            k.release()
    made.clear()
