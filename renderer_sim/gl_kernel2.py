"""The 2-axis pixel kernel as an OpenGL fragment shader, bit-exact with the numpy reference.

:class:`GLKernel2` is :class:`~renderer_sim.gl_kernel.GLKernel` for a light field
``lf[t, s, y, x]`` (:mod:`renderer_sim.kernels2`): one ``RG8UI`` 2D-array texture whose layer
``j * C + i`` holds, at texel ``(x, y)``, views ``(j, i)`` and ``(j, min(i + 1, C - 1))``
(``2 * R * C * H * W`` bytes). The ``s`` part of each latch-table entry is today's
(:func:`~renderer_sim.gl_kernel.latch_table`: exact 32-bit ``s`` on the unclamped span); the
``t`` part is constant along a line (``dt = 0``, which the screen-parallel geometry always
gives; other ``dt`` are refused) and is resolved on the CPU in int64: the two camera rows, the
weight ``wt`` and, for ``nearest``, the nearest row. The shader blends two texel pairs::

    h0 = a0 * (2**B - ws) + b0 * ws,  h1 = a1 * (2**B - ws) + b1 * ws
    p = (h0 * (2**B - wt) + h1 * wt + 2**(2B - 1)) >> 2B

in 32-bit ``int``: exact for ``B <= 11`` (``255 * 2**(2B) < 2**31``), refused above. Clamped
pixels are counted as the reference counts them (``s`` outside the columns, or ``t`` outside
the rows of a field of more than one row: the whole line). Only the offline path
(:meth:`GLKernel2.draw_lines`, ``RenderConfig(kernel="gl")`` of :class:`JITRenderer2`) is
provided; a window draws 1-axis fields.
"""

from __future__ import annotations

from typing import TYPE_CHECKING, Any

import numpy as np

from renderer_sim._errors import RendererInputError
from renderer_sim._optional import require
from renderer_sim.gl_kernel import _VS, GL_HINT, check_ranges, latch_table, shared_context

if TYPE_CHECKING:
    import moderngl

__all__ = ["MAX_WEIGHT_BITS", "GLKernel2", "row_table"]

#: The widest blend weight the 32-bit bilinear blend holds exactly.
MAX_WEIGHT_BITS = 11

_FS2 = """
uniform usampler2DArray lf;
uniform int xa;
uniform int base;
const int n = N_COLS;
const int frac_bits = FRAC_BITS;
const int weight_bits = WEIGHT_BITS;
layout(std140) uniform Table { ivec4 entry[2 * CHUNK]; };
out uint color;
void main() {
    int x = xa + int(gl_FragCoord.x);
    int k = int(gl_FragCoord.y) - base;
    ivec4 t = entry[2 * k];
    ivec4 u = entry[2 * k + 1];  // first layer of the upper row, of the lower row, wt
    int row = t.x & 0xffff;
    int lo = t.y & 0xffff;
    int hi = t.y >> 16;
    int top = (n - 1) << frac_bits;
    int s_pre = ((t.x >> 16) & 1) == 0 ? 0 : top;
    int s = t.z + (x - lo) * t.w;
    s = x < lo ? s_pre : (x >= hi ? top - s_pre : s);
    int v;
#if NEAREST
    v = int(texelFetch(lf, ivec3(x, row, u.x + min((s + ((1 << frac_bits) >> 1)) >> frac_bits,
                                                   n - 1)), 0).r);
#else
    {
        int wmax = 1 << weight_bits;
        int idx = s >> frac_bits;
        int i0 = clamp(idx, 0, max(n - 2, 0));
        int w = idx >= n - 1 ? wmax : (s >> (frac_bits - weight_bits)) & (wmax - 1);
        ivec2 ab = ivec2(texelFetch(lf, ivec3(x, row, u.x + i0), 0).rg);
        ivec2 cd = ivec2(texelFetch(lf, ivec3(x, row, u.y + i0), 0).rg);
        int h0 = ab.x * (wmax - w) + ab.y * w;
        int h1 = cd.x * (wmax - w) + cd.y * w;
        v = (h0 * (wmax - u.z) + h1 * u.z + (1 << (2 * weight_bits - 1))) >> (2 * weight_bits);
    }
#endif
    color = uint(v);
}
"""


def row_table(n_rows: int, n_cols: int, t0: np.ndarray, frac_bits: int, weight_bits: int,
              nearest: bool) -> tuple[np.ndarray, np.ndarray]:
    """Per entry, the first texture layer of the upper and the lower camera row and the row
    weight, (L, 4) int32 (the reference's clamping; for ``nearest`` both are the nearest
    row's), and which entries' ``t`` lies outside the rows, (L,) bool."""
    t0 = np.asarray(t0, dtype=np.int64)
    one = np.int64(1) << np.int64(frac_bits)
    wmax = np.int64(1) << np.int64(weight_bits)
    out = np.zeros((t0.size, 4), dtype=np.int32)
    if nearest:
        j = np.clip((t0 + (one >> 1)) >> frac_bits, 0, n_rows - 1)
        out[:, 0] = out[:, 1] = j * n_cols
    else:
        idx = t0 >> frac_bits
        w = (t0 >> (frac_bits - weight_bits)) & (wmax - 1)
        w = np.where(idx < 0, 0, np.where(idx >= n_rows - 1, wmax, w))
        j0 = np.clip(idx, 0, max(n_rows - 2, 0))
        out[:, 0] = j0 * n_cols
        out[:, 1] = np.minimum(j0 + 1, n_rows - 1) * n_cols
        out[:, 2] = w
    t_out = (n_rows > 1) & ((t0 < 0) | (t0 > (n_rows - 1) * one))
    return out, t_out


class GLKernel2:
    """One 2-axis light field (R, C, H, W) uint8 on the GPU and the shader that draws lines
    from it (module notes); ``ctx`` as :class:`~renderer_sim.gl_kernel.GLKernel`'s."""

    def __init__(self, lightfield: np.ndarray, ctx: moderngl.Context | None = None):
        mgl = require("moderngl", "moderngl", GL_HINT, "the gl kernel")
        lf = np.asarray(lightfield)
        if lf.ndim != 4 or lf.dtype != np.uint8 or 0 in lf.shape or lf.shape[1] < 2:
            raise RendererInputError("lightfield must be a (rows, cols >= 2, H, W) uint8 array, "
                                     f"got {lf.dtype} {lf.shape}")
        self.ctx = ctx if ctx is not None else shared_context()
        self.nr, self.nc, self.h, self.w = (int(v) for v in lf.shape)
        self._mgl = mgl
        max_size = min(int(self.ctx.info["GL_MAX_TEXTURE_SIZE"]), 0xFFFF)
        max_layers = int(self.ctx.info["GL_MAX_ARRAY_TEXTURE_LAYERS"])
        if self.h > max_size or self.w > max_size or self.nr * self.nc > max_layers:
            raise RendererInputError(
                f"lightfield of shape {lf.shape} exceeds this GL's limits ({max_layers} views, "
                f"{max_size} pixels a side); use the numba kernel")
        self._max_entries = max_size
        block = int(self.ctx.info.get("GL_MAX_UNIFORM_BLOCK_SIZE", 16384))
        self._chunk = max(32, min(2048, block // 32))  # two ivec4 an entry
        self._objs: list[Any] = []
        self.ctx.__enter__()
        pairs = np.empty((self.nr, self.nc, self.h, self.w, 2), dtype=np.uint8)
        pairs[..., 0] = lf
        pairs[:, :-1, ..., 1] = lf[:, 1:]
        pairs[:, -1, ..., 1] = lf[:, -1]
        self.tex = self._own(self.ctx.texture_array((self.w, self.h, self.nr * self.nc), 2,
                                                    pairs.tobytes(), dtype="u1"))
        del pairs
        self.tex.filter = (mgl.NEAREST, mgl.NEAREST)
        self._programs: dict[tuple[int, int, bool], tuple[Any, Any]] = {}
        self._buf: Any = None
        self._target: Any = None
        self._fbo: Any = None

    def _own(self, obj: Any) -> Any:
        self._objs.append(obj)
        return obj

    def _program(self, frac_bits: int, weight_bits: int, nearest: bool) -> tuple[Any, Any]:
        key = (frac_bits, weight_bits, nearest)
        if key not in self._programs:
            head = (f"#version 330\n#define N_COLS {self.nc}\n#define FRAC_BITS {frac_bits}\n"
                    f"#define WEIGHT_BITS {weight_bits}\n#define NEAREST {int(nearest)}\n"
                    f"#define CHUNK {self._chunk}\n")
            prog = self._own(self.ctx.program(vertex_shader=_VS, fragment_shader=head + _FS2))
            prog["lf"] = 0
            prog["Table"].binding = 1
            self._programs[key] = (prog, self._own(self.ctx.vertex_array(prog, [])))
        return self._programs[key]

    def draw_lines(self, out, lines_y, rows, s0, ds, t0, dt, chan, x_off, xa, xb, frac_bits,
                   weight_bits, nearest=False) -> np.ndarray:
        """:func:`renderer_sim.kernels2.render_lines_fixed2` on the GPU: fill ``out``
        (H_r, W_r, C) uint8, return the clamped pixels per entry."""
        if not (isinstance(out, np.ndarray) and out.ndim == 3 and out.dtype == np.uint8):
            raise RendererInputError("out must be an (H, W, C) uint8 array")
        xa, xb, x_off = int(xa), int(xb), int(x_off)
        frac_bits, weight_bits = int(frac_bits), int(weight_bits)
        ly, rows, s0, ds, t0, dt, chan = (np.asarray(a, dtype=np.int64).reshape(-1)
                                          for a in (lines_y, rows, s0, ds, t0, dt, chan))
        m = ly.size
        for name, a in (("rows", rows), ("s0", s0), ("ds", ds), ("t0", t0), ("dt", dt),
                        ("chan", chan)):
            if a.size != m:
                raise RendererInputError(f"{name} has {a.size} entries, lines_y has {m}")
        if np.any(dt != 0):
            raise RendererInputError("dt: the gl 2-axis kernel draws lines of constant t (dt = "
                                     "0, the screen-parallel capture plane); use the numba "
                                     "kernel for others")
        if not 1 <= weight_bits <= MAX_WEIGHT_BITS:
            raise RendererInputError(f"weight_bits={weight_bits}: the gl 2-axis kernel needs "
                                     f"1 <= weight_bits <= {MAX_WEIGHT_BITS} (32-bit bilinear "
                                     "blend); use the numba kernel")
        if m > self._max_entries:
            raise RendererInputError(f"lines_y: the gl kernel draws at most "
                                     f"{self._max_entries} entries a call, got {m}")
        if not 0 <= xa <= xb <= self.w:
            raise RendererInputError(f"xa={xa}, xb={xb}: need 0 <= xa <= xb <= {self.w}")
        if m and (rows.min() < 0 or rows.max() >= self.h):
            raise RendererInputError(f"rows must be in [0, {self.h}) (the light field's height)")
        if m and (ly.min() < 0 or ly.max() >= out.shape[0]):
            raise RendererInputError(f"lines_y must be in [0, {out.shape[0]}) (out's height)")
        if m and (chan.min() < 0 or chan.max() >= out.shape[2]):
            raise RendererInputError(f"chan must be in [0, {out.shape[2]}) (out's channels)")
        if xb > xa and (xa + x_off < 0 or xb + x_off > out.shape[1]):
            raise RendererInputError(f"x_off={x_off}: columns {xa + x_off}..{xb + x_off} fall "
                                     f"outside out's width {out.shape[1]}")
        check_ranges(self.nc, frac_bits, weight_bits, s0, ds, xa, xb)
        table, clamped = latch_table(self.nc, ly, rows, s0, ds, chan, xa, xb, frac_bits)
        rt, t_out = row_table(self.nr, self.nc, t0, frac_bits, weight_bits, bool(nearest))
        clamped = np.where(t_out, xb - xa, clamped).astype(np.int64)
        width = xb - xa
        if m == 0 or width == 0:
            return clamped
        from renderer_sim.gl_kernel import pack_table

        packed = np.empty((m, 2, 4), dtype=np.int32)
        packed[:, 0] = pack_table(table)
        packed[:, 1] = rt
        self._draw(packed.reshape(-1, 4), width, m, frac_bits, weight_bits, bool(nearest), xa)
        data = self._fbo.read(viewport=(0, 0, width, m), components=1, dtype="u1")
        p = np.frombuffer(data, dtype=np.uint8).reshape(m, width)
        x = np.arange(xa, xb, dtype=np.int64) + x_off
        out[ly[:, None], x[None, :], chan[:, None]] = p
        return clamped

    def _draw(self, packed: np.ndarray, width: int, m: int, frac_bits: int, weight_bits: int,
              nearest: bool, xa: int) -> None:
        mgl = self._mgl
        self.ctx.__enter__()
        if self._target is None or self._target.size[0] < width or self._target.size[1] < m:
            if self._fbo is not None:
                self._fbo.release()
                self._target.release()
            self._target = self.ctx.texture((max(width, self.w), max(m, 1024)), 1, dtype="u1")
            self._fbo = self.ctx.framebuffer([self._target])
        c = self._chunk
        size = -(-m // c) * c * 32
        if self._buf is None or self._buf.size < size:
            if self._buf is not None:
                self._buf.release()
            self._buf = self.ctx.buffer(reserve=size)
        self._buf.write(np.ascontiguousarray(packed).tobytes())
        self.tex.use(0)
        self._fbo.use()
        prog, vao = self._program(frac_bits, weight_bits, nearest)
        prog["vp"] = self._target.size
        prog["xa"] = xa
        self.ctx.disable(mgl.BLEND | mgl.DEPTH_TEST | mgl.CULL_FACE)
        for b in range(0, m, c):
            self._buf.bind_to_uniform_block(1, offset=b * 32, size=c * 32)
            prog["base"] = b
            prog["rect"] = (0.0, float(b), float(width), float(min(b + c, m)))
            vao.render(mgl.TRIANGLE_STRIP, vertices=4)

    def release(self) -> None:
        """Release the kernel's GL objects (the context stays its owner's)."""
        from renderer_sim.mixed_reality.gl import bind_default_framebuffer

        self.ctx.__enter__()
        bind_default_framebuffer(self.ctx)
        for obj in (self._fbo, self._target, self._buf, *reversed(self._objs)):
            if obj is not None:
                obj.release()
        self._objs, self._fbo, self._target, self._buf = [], None, None, None
        self._programs = {}
