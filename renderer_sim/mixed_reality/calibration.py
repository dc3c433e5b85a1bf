r"""Per-module calibration warp: pre-distorting each module image so that it lands where it should.

A real projector-array display is calibrated with a camera that measures, for each optical
module, where its pixels actually land on the screen. The renderer then *pre-warps* each
module image with the measured displacement maps before it is sent to the module.

Convention
----------
A :class:`Calibration` holds two float32 maps ``dx, dy`` of shape ``(N, H, W)`` (modules,
module rows, module columns; row 0 at the top, as everywhere for module images). Output
pixel ``(r, c)`` of module ``k`` shows the rendered image sampled at

.. math::

    x = c + dx[k, r, c], \qquad y = r + dy[k, r, c]

in image coordinates: column ``x`` to the right, row ``y`` downwards, integer positions at
texel centres (the GL convention, where texel ``(i, j)`` covers ``[i - 1/2, i + 1/2]``).

Sampling and the border
-----------------------
The image occupies exactly its pixel area, the rectangle
:math:`[-\tfrac12, W - \tfrac12] \times [-\tfrac12, H - \tfrac12]` (bounds included).

* A sampling position outside that rectangle gives 0 (black) in every channel.
* Inside, the value is the bilinear interpolation of the four nearest texel centres, with
  texel indices clamped to the image (clamp-to-edge): within half a texel of the border the
  edge texels are repeated outwards, so the image ends with a hard edge at its pixel area.

This is what the GL path does: the shader returns 0 outside the rectangle and otherwise
samples the source with ``texture()`` (``LINEAR`` filtering, ``CLAMP_TO_EDGE``) at
``((x + 1/2) / W, (y' + 1/2) / H)``, ``y' = H - 1 - y`` being the sample's row in GL row
order. Both paths decide *inside* on the same float32 sum ``c + dx`` (and ``r + dy``), so
they agree on which pixels are black.

Linear light
------------
Module images are sRGB-encoded; interpolating the codes would darken every edge (a
black/white edge warped by half a pixel would give code 128, 0.22 in linear light). With
``srgb=True`` (:func:`warp_numpy` and :class:`GLWarp`; the renderer warps so) the four
texels are decoded to linear light (IEC 61966-2-1), interpolated, and the result encoded
again: the half-pixel edge gives 0.5 linear, code 188. Alpha stays linear.

An integer translation (``dx = a``, ``dy = b`` everywhere, integers) therefore shifts the image
exactly, with black entering at the border; the identity calibration (all zeros) reproduces it
exactly.

Files
-----
:meth:`Calibration.save` writes an uncompressed ``.npz`` with arrays ``dx`` and ``dy``
(float32, ``(N, H, W)``), ``format`` (the string ``"latency-lab.calibration"``) and ``version``
(1). :meth:`Calibration.load` reads it back; a file without the ``format``/``version`` arrays
(for example written by a camera pipeline) is accepted as long as ``dx`` and ``dy`` are
there, real floating point, finite and of one 3-D shape.
"""

from __future__ import annotations

import math
import os
import zipfile
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from labio import write_atomic
from renderer_sim._errors import RendererFileNotFoundError, RendererInputError
from renderer_sim.mixed_reality.colour import SRGB_GLSL, srgb_decode, srgb_encode
from renderer_sim.mixed_reality.gl import QUAD_VS, quad_buffer
from renderer_sim.mixed_reality.hpo import HPODisplay

if TYPE_CHECKING:
    import moderngl

__all__ = ["CALIBRATION_FORMAT", "CALIBRATION_VERSION", "Calibration", "GLWarp", "warp_numpy"]

#: The ``format`` marker of calibration ``.npz`` files.
CALIBRATION_FORMAT = "latency-lab.calibration"
#: The newest calibration file version that :meth:`Calibration.load` reads.
CALIBRATION_VERSION = 1


def _first_bad(a: np.ndarray) -> tuple[int, ...]:
    """Index of the first non-finite element of ``a`` (which has one)."""
    return tuple(int(i) for i in np.argwhere(~np.isfinite(a))[0])


def _as_map(name: str, a: Any, *, copy: bool = True) -> np.ndarray:
    """A validated, read-only, C-contiguous float32 copy of a displacement map.

    ``copy=False`` (for arrays this module made and owns) reuses a float32 C-contiguous array.
    """
    try:
        arr = np.asarray(a)
    except (TypeError, ValueError) as e:
        raise RendererInputError(f"Calibration.{name} is not an array ({e})") from None
    if arr.dtype.kind not in "fiu" or arr.dtype == np.bool_:
        raise RendererInputError(
            f"Calibration.{name} must hold real numbers, got dtype {arr.dtype}")
    if arr.ndim != 3:
        raise RendererInputError(
            f"Calibration.{name} must be 3-D (modules, rows, columns), got shape "
            f"{arr.shape}")
    if min(arr.shape) < 1:
        raise RendererInputError(f"Calibration.{name} must not be empty, got shape {arr.shape}")
    if arr.dtype.kind == "f" and not np.isfinite(arr).all():
        idx = _first_bad(arr)
        raise RendererInputError(f"Calibration.{name} is not finite at index {idx}: "
                                 f"{arr[idx].item()!r}")
    big = (np.abs(arr) > np.finfo(np.float32).max
           if arr.dtype.kind == "f" and arr.dtype.itemsize > 4 else None)
    if big is not None and big.any():
        idx = tuple(int(i) for i in np.argwhere(big)[0])
        raise RendererInputError(f"Calibration.{name} does not fit float32 at index {idx}: "
                                 f"{arr[idx].item()!r}")
    out = np.array(arr, dtype=np.float32, order="C", copy=True if copy else None)
    out.setflags(write=False)
    return out


@dataclass(frozen=True, eq=False)
class Calibration:
    """Per-module displacement maps (see the module notes for the convention).

    Parameters
    ----------
    dx, dy : (N, H, W) array_like of real numbers
        Horizontal and vertical displacement, pixels: output pixel ``(r, c)`` of module ``k``
        samples the rendered image at ``(c + dx[k, r, c], r + dy[k, r, c])``. Stored as
        read-only float32 copies.

    Raises
    ------
    ValueError
        If a map is not 3-D, is empty, holds non-finite values (naming the map and the first
        bad index), or the two shapes differ.
    """

    dx: np.ndarray
    dy: np.ndarray

    def __post_init__(self) -> None:
        self._set_maps(copy=True)

    @classmethod
    def _owned(cls, dx: np.ndarray, dy: np.ndarray) -> Calibration:
        """Validate and wrap arrays made here, without copying them (saves N*H*W*8 bytes)."""
        obj = cls.__new__(cls)
        object.__setattr__(obj, "dx", dx)
        object.__setattr__(obj, "dy", dy)
        obj._set_maps(copy=False)
        return obj

    def _set_maps(self, *, copy: bool) -> None:
        dx = _as_map("dx", self.dx, copy=copy)
        dy = _as_map("dy", self.dy, copy=copy)
        if dx.shape != dy.shape:
            raise RendererInputError(
                f"Calibration.dx and .dy must have the same shape, got {dx.shape} "
                f"and {dy.shape}")
        object.__setattr__(self, "dx", dx)
        object.__setattr__(self, "dy", dy)

    # -- shape ------------------------------------------------------------------------------
    @property
    def n_modules(self) -> int:
        """Number of modules N."""
        return int(self.dx.shape[0])

    @property
    def height(self) -> int:
        """Module image height H (rows)."""
        return int(self.dx.shape[1])

    @property
    def width(self) -> int:
        """Module image width W (columns)."""
        return int(self.dx.shape[2])

    @property
    def shape(self) -> tuple[int, int, int]:
        """``(N, H, W)``."""
        return (self.n_modules, self.height, self.width)

    @staticmethod
    def _display_shape(display: HPODisplay) -> tuple[int, int, int]:
        return (display.n_modules, display.module_h, display.module_w)

    def check(self, display: HPODisplay) -> None:
        """Raise ValueError unless the maps are (n_modules, module_h, module_w) of ``display``."""
        want = self._display_shape(display)
        if self.shape != want:
            raise RendererInputError(
                f"calibration shape {self.shape} (modules, rows, columns) does not "
                f"match display {display.name!r} {want}")

    def max_displacement_px(self) -> float:
        """The largest displacement length ``hypot(dx, dy)`` over all modules, pixels."""
        return float(np.hypot(self.dx, self.dy, dtype=np.float64).max())

    # -- construction -----------------------------------------------------------------------
    @classmethod
    def identity(cls, display: HPODisplay) -> Calibration:
        """All-zero maps for ``display``: the warp leaves every module image unchanged."""
        z = np.zeros(cls._display_shape(display), dtype=np.float32)
        return cls._owned(z, z)

    @classmethod
    def synthetic(cls, display: HPODisplay, seed: int = 0,
                  amplitude_px: float = 2.0) -> Calibration:
        r"""Smooth maps such as a camera would measure on a slightly misaligned display.

        Each module's displacement is a sum of, with coefficients drawn from
        ``numpy.random.default_rng(seed)``:

        * a translation ``(t_x, t_y)``;
        * a small rotation ``θ`` about the image centre (first order:
          :math:`(-θ v, θ u)`);
        * keystone, the first-order perspective terms of a tilted projector:
          :math:`-(p_x u + p_y v)\,(u, v)`;
        * a radial (barrel or pincushion) term :math:`κ\,(u^2 + v^2)\,(u, v)`,

        where ``(u, v)`` is the pixel's offset from the image centre in pixels. The field is
        then scaled so that the largest displacement length of the module is
        ``amplitude_px`` times a factor drawn from U(0.75, 1): every displacement is within
        ``amplitude_px``, and the gradients are of order ``amplitude_px / (W/2)`` pixels per
        pixel. Deterministic for a seed.

        Parameters
        ----------
        display : HPODisplay
        seed : int, optional
        amplitude_px : float, optional
            Largest displacement, pixels (finite, >= 0); default 2.
        """
        if not (isinstance(amplitude_px, int | float) and math.isfinite(amplitude_px)
                and amplitude_px >= 0):
            raise RendererInputError(f"amplitude_px must be finite and >= 0, got {amplitude_px!r}")
        rng = np.random.default_rng(seed)
        n, h, w = cls._display_shape(display)
        u = (np.arange(w, dtype=np.float64) - (w - 1) / 2)[None, :]
        v = (np.arange(h, dtype=np.float64) - (h - 1) / 2)[:, None]
        # Basis fields, each scaled to a largest component of about 1 px over the image.
        half = max((w - 1) / 2, (h - 1) / 2, 1.0)
        un, vn = u / half, v / half
        r2 = un * un + vn * vn
        dx = np.empty((n, h, w), dtype=np.float32)
        dy = np.empty((n, h, w), dtype=np.float32)
        for k in range(n):
            tx, ty, rot, px, py, kappa = rng.normal(size=6) * (0.6, 0.6, 0.5, 0.25, 0.25, 0.3)
            scale_draw = rng.uniform(0.75, 1.0)
            fx = tx - rot * vn - (px * un + py * vn) * un + kappa * r2 * un
            fy = ty + rot * un - (px * un + py * vn) * vn + kappa * r2 * vn
            fx, fy = np.broadcast_arrays(fx, fy)
            m = float(np.hypot(fx, fy).max())
            s = amplitude_px * scale_draw / m if m > 0 else 0.0
            dx[k] = fx * s
            dy[k] = fy * s
        return cls._owned(dx, dy)

    # -- files ------------------------------------------------------------------------------
    def save(self, path: str | os.PathLike[str]) -> Path:
        """Write the maps to ``path`` (an ``.npz``, see the module notes), atomically.

        The file is written exactly at ``path`` (no suffix is added). Returns the path.
        """
        p = Path(path)
        write_atomic(p, lambda f: np.savez(
            f, dx=self.dx, dy=self.dy, format=np.array(CALIBRATION_FORMAT),
            version=np.array(CALIBRATION_VERSION, dtype=np.int64)))
        return p

    @classmethod
    def load(cls, path: str | os.PathLike[str]) -> Calibration:
        """Read a file written by :meth:`save`.

        Raises
        ------
        FileNotFoundError
            If there is no such file (naming it).
        ValueError
            Naming the file and the problem: not an ``.npz`` archive, a corrupt archive, a
            wrong ``format`` marker or an unsupported ``version``, a missing ``dx`` or ``dy``,
            a map that is not real floating point, not finite, not 3-D, or of mismatched shape.
        """
        p = Path(path)
        try:
            with open(p, "rb") as f:
                magic = f.read(4)
        except FileNotFoundError:
            raise RendererFileNotFoundError(f"{p}: no such calibration file") from None
        except IsADirectoryError:
            raise RendererInputError(f"{p}: is a directory, not a calibration file") from None
        if magic != b"PK\x03\x04":
            raise RendererInputError(f"{p}: not a calibration file (not an .npz archive)")
        try:
            with open(p, "rb") as f, np.load(f, allow_pickle=False) as z:
                names = set(z.files)
                for key in ("dx", "dy"):
                    if key not in names:
                        raise RendererInputError(
                            f"{p}: no {key!r} array in the calibration file "
                            f"(it has: {', '.join(sorted(names)) or 'nothing'})")
                if "format" in names:
                    fmt = z["format"]
                    if fmt.shape != () or fmt.dtype.kind != "U" or str(fmt) != CALIBRATION_FORMAT:
                        raise RendererInputError(f"{p}: format marker is {fmt!r}, expected "
                                                 f"{CALIBRATION_FORMAT!r}")
                if "version" in names:
                    ver = z["version"]
                    if (ver.shape != () or ver.dtype.kind not in "iu"
                            or not 1 <= int(ver) <= CALIBRATION_VERSION):
                        raise RendererInputError(
                            f"{p}: unsupported calibration file version {ver!r} "
                            f"(this reader reads 1..{CALIBRATION_VERSION})")
                dx, dy = z["dx"], z["dy"]
        except ValueError as e:
            msg = str(e)
            raise RendererInputError(msg if msg.startswith(f"{p}:") else
                                     f"{p}: not a valid calibration file ({msg})") from None
        except (OSError, EOFError, zipfile.BadZipFile, KeyError) as e:
            raise RendererInputError(f"{p}: corrupt calibration file ({e})") from None
        for key, a in (("dx", dx), ("dy", dy)):
            if a.dtype.kind != "f":
                raise RendererInputError(
                    f"{p}: calibration array {key!r} must be floating point, got "
                    f"dtype {a.dtype}")
        try:
            return cls._owned(dx, dy)  # freshly read: no need to copy them again
        except ValueError as e:
            raise RendererInputError(f"{p}: {e}") from None


# ------------------------------------------------------------------------------ numpy warp
def warp_numpy(image: np.ndarray, dx: np.ndarray, dy: np.ndarray, *,
               srgb: bool = False) -> np.ndarray:
    """Warp one module image with its displacement maps (the reference of :class:`GLWarp`).

    Parameters
    ----------
    image : (H, W) or (H, W, C) ndarray, uint8 or floating point
        The rendered module image, row 0 at the top.
    dx, dy : (H, W) array_like of finite real numbers
        Output pixel ``(r, c)`` samples ``image`` at ``x = c + dx[r, c]``,
        ``y = r + dy[r, c]`` (texel centres at integers), bilinearly with clamp-to-edge
        inside the image's pixel area and 0 outside it (see the module notes).
    srgb : bool, optional
        The image's first three channels are sRGB codes (uint8, or floats in [0, 1]):
        interpolate in linear light and encode the result again (see the module notes).

    Returns
    -------
    ndarray
        Same shape and dtype as ``image``. Interpolation is in float64; uint8 output is
        rounded to nearest (ties to even).
    """
    img = np.asarray(image)
    if img.ndim not in (2, 3) or min(img.shape) < 1:
        raise RendererInputError(f"image must be (H, W) or (H, W, C) and not empty, got shape "
                                 f"{img.shape}")
    if img.dtype != np.uint8 and img.dtype.kind != "f":
        raise RendererInputError(f"image must be uint8 or floating point, got {img.dtype}")
    h, w = img.shape[:2]
    maps = []
    for name, a in (("dx", dx), ("dy", dy)):
        m = np.asarray(a)
        if m.shape != (h, w):
            raise RendererInputError(f"{name} must have the image's shape {(h, w)}, got {m.shape}")
        if m.dtype.kind not in "fiu" or m.dtype == np.bool_:
            raise RendererInputError(f"{name} must hold real numbers, got dtype {m.dtype}")
        m = m.astype(np.float32, copy=False)
        if not np.isfinite(m).all():
            raise RendererInputError(f"{name} is not finite at index {_first_bad(m)}")
        maps.append(m)
    # Sampling positions: the float32 sums the shader makes, so both decide "inside" alike.
    x32 = np.arange(w, dtype=np.float32)[None, :] + maps[0]
    y32 = np.arange(h, dtype=np.float32)[:, None] + maps[1]
    inside = ((x32 >= np.float32(-0.5)) & (x32 <= np.float32(w - 0.5))
              & (y32 >= np.float32(-0.5)) & (y32 <= np.float32(h - 0.5)))
    x = np.clip(x32.astype(np.float64), 0.0, w - 1.0)
    y = np.clip(y32.astype(np.float64), 0.0, h - 1.0)
    x0 = np.minimum(np.floor(x).astype(np.intp), max(w - 2, 0))
    y0 = np.minimum(np.floor(y).astype(np.intp), max(h - 2, 0))
    fx = x - x0
    fy = y - y0
    x1 = np.minimum(x0 + 1, w - 1)
    y1 = np.minimum(y0 + 1, h - 1)
    src = img.astype(np.float64, copy=False)
    scale = 255.0 if img.dtype == np.uint8 else 1.0
    if srgb:
        src = src.copy()
        if src.ndim == 2:
            src = srgb_decode(src / scale)
        else:
            src[..., :3] = srgb_decode(src[..., :3] / scale)
            src[..., 3:] /= scale
    if img.ndim == 3:
        fx = fx[..., None]
        fy = fy[..., None]
        inside_b = inside[..., None]
    else:
        inside_b = inside
    with np.errstate(under="ignore"):  # tiny weights times tiny values: 0 is right
        top = src[y0, x0] * (1.0 - fx) + src[y0, x1] * fx
        bottom = src[y1, x0] * (1.0 - fx) + src[y1, x1] * fx
        out = np.where(inside_b, top * (1.0 - fy) + bottom * fy, 0.0)
    if srgb:
        if out.ndim == 2:
            out = srgb_encode(out) * scale
        else:
            out[..., :3] = srgb_encode(out[..., :3])
            out *= scale
    if img.dtype == np.uint8:
        return np.clip(np.rint(out), 0, 255).astype(np.uint8)
    return out.astype(img.dtype)


# --------------------------------------------------------------------------------- GL warp
_FS = """
#version 330
uniform sampler2D src;     // the rendered module image, GL row order (row 0 = image bottom)
uniform sampler2D disp;    // RG32F (dx, dy) in image coordinates, stored in GL row order
uniform vec2 size;         // (W, H)
uniform int exact;         // 1: bilinear from four texelFetch in fp32; 0: texture() LINEAR
uniform int srgb;          // 1: the texels are sRGB: interpolate in linear light
out vec4 colour;
@SRGB_GLSL@
vec4 fetch(int c, int r) {  // image texel (column c, row r; row 0 = image top)
    vec4 t = texelFetch(src, ivec2(c, int(size.y) - 1 - r), 0);
    return srgb == 1 ? vec4(srgb_decode(t.rgb), t.a) : t;
}

void main() {
    ivec2 p = ivec2(gl_FragCoord.xy);            // column c, GL row y' = H - 1 - r
    vec2 d = texelFetch(disp, p, 0).rg;
    float x = float(p.x) + d.x;                  // image coordinates, texel centres at integers
    float y = (size.y - 1.0 - float(p.y)) + d.y; // row downwards from the image top
    if (x < -0.5 || x > size.x - 0.5 || y < -0.5 || y > size.y - 0.5) {
        colour = vec4(0.0);
        return;
    }
    if (exact == 0 && srgb == 0) {
        // GL row of the sample is H - 1 - y; texture coordinates put texel centres at +1/2.
        colour = texture(src, vec2((x + 0.5) / size.x, (size.y - 0.5 - y) / size.y));
        return;
    }
    float xc = clamp(x, 0.0, size.x - 1.0);
    float yc = clamp(y, 0.0, size.y - 1.0);
    float x0 = min(floor(xc), max(size.x - 2.0, 0.0));
    float y0 = min(floor(yc), max(size.y - 2.0, 0.0));
    float fx = xc - x0;
    float fy = yc - y0;
    int c0 = int(x0);
    int r0 = int(y0);
    int c1 = min(c0 + 1, int(size.x) - 1);
    int r1 = min(r0 + 1, int(size.y) - 1);
    vec4 top = fetch(c0, r0) * (1.0 - fx) + fetch(c1, r0) * fx;
    vec4 bottom = fetch(c0, r1) * (1.0 - fx) + fetch(c1, r1) * fx;
    colour = top * (1.0 - fy) + bottom * fy;
    if (srgb == 1) colour.rgb = srgb_encode(colour.rgb);
}
""".replace("@SRGB_GLSL@", SRGB_GLSL)


class GLWarp:
    """The calibration warp as a moderngl post-process (the same warp as :func:`warp_numpy`).

    Parameters
    ----------
    ctx : moderngl.Context
        An OpenGL 3.3 context, e.g. from :func:`renderer_sim.mixed_reality.gl.create_context`.
    calibration : Calibration
    exact : bool, optional
        False (default): sample the source with the texture unit's bilinear filter
        (``texture()``, ``LINEAR``, ``CLAMP_TO_EDGE``; one fetch per pixel). Hardware filters
        compute the weights in reduced precision (8 fractional bits on NVIDIA), so the result
        can differ from :func:`warp_numpy` by up to about 1/512 of the neighbouring texels'
        difference -- within one level for 8-bit images. True: bilinear from four
        ``texelFetch`` in fp32 in the shader, which matches :func:`warp_numpy` to float32
        rounding on any GPU.
    srgb : bool, optional
        The source holds sRGB codes: decode the four texels to linear light, interpolate and
        encode (as :func:`warp_numpy` with ``srgb=True``; always the four-fetch path).

    Notes
    -----
    Row order: the source texture and the destination framebuffer are both in **GL row
    order** -- texture/framebuffer row 0 is the *bottom* row of the module image, as a
    framebuffer renders it (image row ``r`` is GL row ``H - 1 - r``). The displacement maps
    stay in image coordinates (row 0 at the top, ``dy`` positive downwards); the flip is
    done here. So a module image rendered into an FBO can be warped straight into another,
    and ``np.frombuffer(dst.read(...))[::-1]`` gives the warped image top row first, equal
    to ``warp_numpy`` of the source image read the same way.

    Each module's maps are uploaded on first use as one ``RG32F`` texture (8 bytes a pixel)
    and cached until :meth:`release`. All four channels are warped; outside the image every
    channel is 0, alpha included.
    """

    def __init__(self, ctx: moderngl.Context, calibration: Calibration, *,
                 exact: bool = False, srgb: bool = False):
        if not isinstance(calibration, Calibration):
            raise TypeError(f"calibration must be a Calibration, got "
                            f"{type(calibration).__name__}")
        self.ctx = ctx
        self.calibration = calibration
        self.exact = bool(exact)
        self.srgb = bool(srgb)
        self._maps: dict[int, moderngl.Texture] = {}
        self._prog = ctx.program(vertex_shader=QUAD_VS, fragment_shader=_FS)
        self._quad = quad_buffer(ctx)
        self._vao = ctx.vertex_array(self._prog, [(self._quad, "2f", "pos")])
        self._sampler = ctx.sampler(filter=(ctx.LINEAR, ctx.LINEAR), repeat_x=False,
                                    repeat_y=False)
        self._prog["src"] = 0
        self._prog["disp"] = 1
        self._prog["size"] = (float(calibration.width), float(calibration.height))
        self._prog["exact"] = int(self.exact)
        self._prog["srgb"] = int(self.srgb)
        self._released = False

    @property
    def size(self) -> tuple[int, int]:
        """``(W, H)``: the size that sources and destinations must have."""
        return (self.calibration.width, self.calibration.height)

    def map_texture(self, module: int) -> moderngl.Texture:
        """The module's ``RG32F`` displacement texture (uploaded on first use, then cached).

        Texel ``(c, y')`` holds ``(dx, dy)[module, H - 1 - y', c]``: GL row order, values in
        image coordinates.
        """
        self._check_open()
        k = self._check_module(module)
        tex = self._maps.get(k)
        if tex is None:
            cal = self.calibration
            rg = np.empty((cal.height, cal.width, 2), dtype=np.float32)
            rg[..., 0] = cal.dx[k, ::-1]
            rg[..., 1] = cal.dy[k, ::-1]
            tex = self.ctx.texture(self.size, 2, rg.tobytes(), dtype="f4")
            tex.filter = (self.ctx.NEAREST, self.ctx.NEAREST)
            tex.repeat_x = tex.repeat_y = False
            self._maps[k] = tex
        return tex

    def apply(self, src: moderngl.Texture, module: int, dst_fbo: moderngl.Framebuffer) -> None:
        """Draw the warped image of ``module`` into ``dst_fbo``.

        Parameters
        ----------
        src : moderngl.Texture
            ``W x H`` (RGBA8 or RGBA32F) holding the rendered module image in GL row order
            (texture row 0 = image bottom row). Its own filter and wrap settings are left
            alone: a sampler object (LINEAR, CLAMP_TO_EDGE) is bound over it for the draw.
        module : int
            Which module's maps to use.
        dst_fbo : moderngl.Framebuffer
            ``W x H``, not attached to ``src``; receives the warped image in GL row order.
            Every pixel is written (blending, depth test and culling are off for the draw).

        Notes
        -----
        Uses texture units 0 and 1. The previously bound framebuffer and the context's
        enable flags are restored afterwards; ``dst_fbo``'s viewport is set to its full size.
        """
        self._check_open()
        k = self._check_module(module)
        if tuple(src.size) != self.size:
            raise RendererInputError(f"source texture is {tuple(src.size)} (W, H); the calibration "
                                     f"needs {self.size}")
        if tuple(dst_fbo.size) != self.size:
            raise RendererInputError(
                f"destination framebuffer is {tuple(dst_fbo.size)} (W, H); the "
                f"calibration needs {self.size}")
        maps = self.map_texture(k)
        dst_fbo.viewport = (0, 0, *self.size)
        with self.ctx.scope(dst_fbo, enable_only=self.ctx.NOTHING):
            src.use(0)
            self._sampler.use(0)
            maps.use(1)
            try:
                self._vao.render(self.ctx.TRIANGLE_STRIP)
            finally:
                self._sampler.clear(0)

    def release(self) -> None:
        """Free the GL objects (cached map textures, program, buffers). Idempotent."""
        if self._released:
            return
        for tex in self._maps.values():
            tex.release()
        self._maps.clear()
        for obj in (self._vao, self._quad, self._prog, self._sampler):
            obj.release()
        self._released = True

    def __enter__(self) -> GLWarp:
        return self

    def __exit__(self, *exc: object) -> None:
        self.release()

    def _check_open(self) -> None:
        if self._released:
            raise RuntimeError("GLWarp has been released")

    def _check_module(self, module: int) -> int:
        if isinstance(module, bool) or int(module) != module \
                or not 0 <= int(module) < self.calibration.n_modules:
            raise RendererInputError(
                f"module must be an integer in [0, {self.calibration.n_modules}), "
                             f"got {module!r}")
        return int(module)
