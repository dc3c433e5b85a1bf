r"""The reference renderer's own inputs: texture decoding, orientation and sampling, cube
maps, the camera and sRGB, written from the specifications, sharing no code with the shader.

:class:`~renderer_sim.mixed_reality.reference.ReferenceTracer` reads every image and probe
through this module and nothing of the rasteriser's (``textures``, ``environment``'s lookups,
``camera``'s mapping, ``colour``), so that a convention bug on one side shows as a difference
instead of scoring "inf". What it shares is the scene description (:class:`MRScene`: meshes,
materials, lights, the analytic radiance of the built-in probes, the camera feed's frames)
and the display's ray table.

* **PNG** (ISO/IEC 15948, W3C PNG 2nd ed.): chunks with their CRC-32, IHDR, PLTE, the IDAT
  zlib stream and the five scanline filters (None, Sub, Up, Average, Paeth, §9), bit depths 8
  and 16, colour types 0, 2, 3, 4, 6, no interlace. **JPEG** through Pillow and **EXR**
  through imageio (third-party decoders, not the project's). Pictures come out as arrays
  with row 0 at the top, as the formats store them.
* **Texture coordinates** (OpenGL 4.6 §8.14, and OBJ's ``vt``): (u, v) = (0, 0) at the
  picture's bottom-left corner, so texel row :math:`j` from :math:`t = 0` is picture row
  :math:`H - 1 - j`. ``LINEAR`` filtering: :math:`u' = sW - \tfrac12`, the four texels around
  it with weights from the fractions, ``REPEAT`` (:math:`i \bmod W`) or ``CLAMP_TO_EDGE``.
* **Normal maps**: tangent space x along +u (:math:`\partial P/\partial u`), y along +v
  (:math:`\partial P/\partial v`), z the surface normal; :math:`n = 2c - 1` of the filtered,
  normalised texel. The built-in ``bumps`` and ``ripples`` are evaluated from their height
  fields at the exact (u, v) (:func:`builtin_normal`), not from a picture.
* **Cube maps** (OpenGL 4.6 §8.13, table 8.19): the face by the major axis of the direction
  (ties to x, then y), :math:`s = (s_c/|m_a| + 1)/2`, :math:`t = (t_c/|m_a| + 1)/2`, then
  ``LINEAR`` with ``CLAMP_TO_EDGE`` within the face (no seamless filtering); a face array
  ``[j, i]`` is GL's texel at row :math:`j` from :math:`t = 0`. Built-in probes are baked here
  from their radiance at this module's own texel directions; a panorama (``.pfm``, ``.hdr``,
  ``.exr``) is sampled directly at :math:`u = \tfrac12 + \operatorname{atan2}(d_x, -d_z)/2\pi`,
  :math:`v_{\downarrow} = \arccos(d_y)/\pi` from its top row.
* **The camera**: a pinhole at the display looking along +z (at the viewers), its right the
  world's −x and its up +y; a direction lands at picture column
  :math:`(1 - (r_x/r_z)/\tan(\phi_x/2))\,W/2` and row (from the top)
  :math:`(1 - (r_y/r_z)/\tan(\phi_y/2))\,H/2`, sampled bilinearly in picture coordinates; its
  weight fades over the outer 5 % of the frame and for :math:`r_z < 0.1`.
* **sRGB** (IEC 61966-2-1): :func:`srgb_to_linear`, :func:`linear_to_srgb8`.
"""

from __future__ import annotations

import math
import os
import re
import struct
import zlib
from collections.abc import Callable

import numpy as np
from numba import njit

from renderer_sim._errors import RendererInputError

__all__ = ["CubeMap", "EquirectProbe", "builtin_normal", "camera_lookup", "decode_png",
           "linear_to_srgb8", "read_picture", "sample_linear", "srgb_to_linear"]

# -- sRGB, IEC 61966-2-1 ---------------------------------------------------------------------


def srgb_to_linear(v: np.ndarray) -> np.ndarray:
    """Encoded values in [0, 1] to linear light."""
    v = np.clip(np.asarray(v, dtype=np.float64), 0.0, 1.0)
    out = np.empty_like(v)
    low = v <= 0.04045
    out[low] = v[low] / 12.92
    out[~low] = ((v[~low] + 0.055) / 1.055) ** 2.4
    return out


def linear_to_srgb8(lin: np.ndarray) -> np.ndarray:
    """Linear light to 8-bit sRGB code values (clamped, rounded to nearest)."""
    x = np.clip(np.asarray(lin, dtype=np.float64), 0.0, 1.0)
    out = np.empty_like(x)
    low = x <= 0.0031308
    out[low] = 12.92 * x[low]
    out[~low] = 1.055 * x[~low] ** (1.0 / 2.4) - 0.055
    return np.floor(out * 255.0 + 0.5).astype(np.uint8)


# -- PNG, from the specification -------------------------------------------------------------

_SIG = b"\x89PNG\r\n\x1a\n"
_CHANNELS = {0: 1, 2: 3, 3: 1, 4: 2, 6: 4}


@njit(cache=True)
def _unfilter(raw, h, stride, bpp):  # pragma: no cover - compiled
    out = np.zeros((h, stride), np.uint8)
    pos = 0
    for y in range(h):
        f = raw[pos]
        pos += 1
        for x in range(stride):
            a = int(out[y, x - bpp]) if x >= bpp else 0
            b = int(out[y - 1, x]) if y > 0 else 0
            c = int(out[y - 1, x - bpp]) if (y > 0 and x >= bpp) else 0
            r = int(raw[pos + x])
            if f == 0:
                v = r
            elif f == 1:
                v = r + a
            elif f == 2:
                v = r + b
            elif f == 3:
                v = r + (a + b) // 2
            elif f == 4:
                p = a + b - c
                pa, pb, pc = abs(p - a), abs(p - b), abs(p - c)
                if pa <= pb and pa <= pc:
                    pr = a
                elif pb <= pc:
                    pr = b
                else:
                    pr = c
                v = r + pr
            else:
                return out, y
            out[y, x] = v & 0xFF
        pos += stride
    return out, -1


def decode_png(data: bytes, where: str = "<png>") -> np.ndarray:
    """A PNG file's picture: (H, W, C) uint8 or uint16, row 0 at the top, C = 1, 2 (grey +
    alpha), 3 or 4 (a palette expands to RGB or RGBA)."""
    if not data.startswith(_SIG):
        raise RendererInputError(f"{where}: not a PNG file (bad signature)")
    pos, ihdr, plte, trns, idat = len(_SIG), None, None, None, bytearray()
    while True:
        if pos + 8 > len(data):
            raise RendererInputError(f"{where}: truncated PNG (no IEND chunk)")
        length, kind = struct.unpack(">I4s", data[pos:pos + 8])
        body = data[pos + 8:pos + 8 + length]
        crc = data[pos + 8 + length:pos + 12 + length]
        if len(body) != length or len(crc) != 4:
            raise RendererInputError(f"{where}: truncated PNG (in a {kind!r} chunk)")
        if zlib.crc32(kind + body) != struct.unpack(">I", crc)[0]:
            raise RendererInputError(f"{where}: corrupt PNG (bad CRC in a {kind!r} chunk)")
        pos += 12 + length
        if kind == b"IHDR":
            ihdr = struct.unpack(">IIBBBBB", body)
        elif kind == b"PLTE":
            plte = np.frombuffer(body, np.uint8).reshape(-1, 3)
        elif kind == b"tRNS":
            trns = np.frombuffer(body, np.uint8)
        elif kind == b"IDAT":
            idat += body
        elif kind == b"IEND":
            break
    if ihdr is None:
        raise RendererInputError(f"{where}: corrupt PNG (no IHDR)")
    w, h, depth, colour, _, _, interlace = ihdr
    if colour not in _CHANNELS or depth not in (8, 16) or (colour == 3 and depth != 8) \
            or interlace:
        raise RendererInputError(f"{where}: PNG colour type {colour}, bit depth {depth}, "
                                 f"interlace {interlace} is not read by the reference")
    ch = _CHANNELS[colour]
    bpp = ch * depth // 8
    try:
        raw = np.frombuffer(zlib.decompress(bytes(idat)), np.uint8)
    except zlib.error as e:
        raise RendererInputError(f"{where}: corrupt PNG ({e})") from None
    stride = w * bpp
    if raw.size != h * (stride + 1):
        raise RendererInputError(f"{where}: corrupt PNG (image data of {raw.size} bytes)")
    rows, bad = _unfilter(raw, h, stride, bpp)
    if bad >= 0:
        raise RendererInputError(f"{where}: corrupt PNG (unknown filter in row {bad})")
    if depth == 16:
        img = rows.reshape(h, w * ch, 2).astype(np.uint16)
        pic = ((img[..., 0] << 8) | img[..., 1]).reshape(h, w, ch)
    else:
        pic = rows.reshape(h, w, ch)
    if colour == 3:
        if plte is None:
            raise RendererInputError(f"{where}: corrupt PNG (a palette image without PLTE)")
        idx = pic[..., 0]
        if idx.max() >= len(plte):
            raise RendererInputError(f"{where}: corrupt PNG (palette index out of range)")
        pic = plte[idx]
        if trns is not None:
            alpha = np.full(len(plte), 255, np.uint8)
            alpha[:len(trns)] = trns[:len(plte)]
            pic = np.concatenate([pic, alpha[idx][..., None]], axis=2)
    return pic


def read_picture(path: str) -> np.ndarray:
    """An image file as (H, W, 3) float64 normalised values in [0, 1] (8- or 16-bit integers
    divided by their maximum; EXR floats as they are), row 0 at the top; grey repeated,
    alpha dropped."""
    ext = os.path.splitext(path)[1].lower()
    if ext == ".png":
        with open(path, "rb") as fh:
            pic = decode_png(fh.read(), path)
    elif ext in (".jpg", ".jpeg"):
        from PIL import Image  # a third-party decoder: no code of the renderer's
        with Image.open(path) as im:
            pic = np.asarray(im.convert("RGB") if im.mode not in ("L", "RGB") else im)
    elif ext == ".exr":
        pic = _read_float_image(path)
    else:
        raise RendererInputError(f"{path}: the reference reads no {ext!r} pictures")
    if pic.ndim == 2:
        pic = pic[..., None]
    if np.issubdtype(pic.dtype, np.integer):
        val = pic.astype(np.float64) / float(np.iinfo(pic.dtype).max)
    else:
        val = pic.astype(np.float64)
    if val.shape[2] in (1, 2):  # grey (+ alpha)
        return np.repeat(val[..., :1], 3, axis=2)
    return val[..., :3]


# -- GL texture sampling, OpenGL 4.6 §8.14 ---------------------------------------------------

def _wrap(i: np.ndarray, n: int, repeat: bool) -> np.ndarray:
    return np.mod(i, n) if repeat else np.clip(i, 0, n - 1)


def sample_linear(texel: Callable[[np.ndarray, np.ndarray], np.ndarray], width: int,
                  height: int, s: np.ndarray, t: np.ndarray, *, repeat: bool) -> np.ndarray:
    """GL's ``LINEAR`` minification/magnification of a ``width`` x ``height`` level at
    texture coordinates (s, t): ``texel(i, j)`` gives texel column i of row j (row 0 at
    t = 0). ``REPEAT`` or ``CLAMP_TO_EDGE`` for both axes."""
    u = np.asarray(s, dtype=np.float64) * width - 0.5
    v = np.asarray(t, dtype=np.float64) * height - 0.5
    i0, j0 = np.floor(u), np.floor(v)
    a, b = (u - i0)[..., None], (v - j0)[..., None]
    i0, j0 = i0.astype(np.int64), j0.astype(np.int64)
    i1, j1 = _wrap(i0 + 1, width, repeat), _wrap(j0 + 1, height, repeat)
    i0, j0 = _wrap(i0, width, repeat), _wrap(j0, height, repeat)
    return ((1 - a) * (1 - b) * texel(i0, j0) + a * (1 - b) * texel(i1, j0)
            + (1 - a) * b * texel(i0, j1) + a * b * texel(i1, j1))


def sample_picture(pic: np.ndarray, u: np.ndarray, v: np.ndarray, *,
                   repeat: bool) -> np.ndarray:
    """A picture (row 0 at the top) sampled as a GL texture at (u, v), v = 0 at the bottom:
    texel row j is picture row H - 1 - j."""
    h, w = pic.shape[:2]
    return sample_linear(lambda i, j: pic[h - 1 - j, i], w, h, u, v, repeat=repeat)


# -- normal maps -----------------------------------------------------------------------------

def builtin_normal(name: str, u: np.ndarray, v: np.ndarray) -> np.ndarray:
    """The built-in normal map ``name`` at texture coordinates (u, v) (they repeat with
    period 1), tangent space, unit: the normal ``(-dh/du, -dh/dv, 1)`` of its height field
    ``h`` (:func:`~renderer_sim.mixed_reality.scene.normal_map_image` describes them):
    ``bumps``: dh/du = 0.6 cos(8 pi u) sin(8 pi v), dh/dv = 0.6 sin(8 pi u) cos(8 pi v);
    ``ripples``: the gradient 0.5 cos(24 pi r) along the radius r from (1/2, 1/2)."""
    u = np.mod(u, 1.0)
    v = np.mod(v, 1.0)
    if name == "bumps":
        du = 0.6 * np.cos(8 * np.pi * u) * np.sin(8 * np.pi * v)
        dv = 0.6 * np.sin(8 * np.pi * u) * np.cos(8 * np.pi * v)
    elif name == "ripples":
        x, y = u - 0.5, v - 0.5
        r = np.maximum(np.hypot(x, y), 1e-9)
        g = 0.5 * np.cos(24 * np.pi * np.hypot(x, y))
        du, dv = g * x / r, g * y / r
    else:
        raise RendererInputError(f"no built-in normal map {name!r}")
    n = np.stack([-du, -dv, np.ones_like(du)], axis=-1)
    return n / np.linalg.norm(n, axis=-1, keepdims=True)


# -- cube maps, OpenGL 4.6 table 8.19 --------------------------------------------------------

#: Per face (+X, -X, +Y, -Y, +Z, -Z): the major axis and its sign, and s_c and t_c as
#: (axis, sign) of the direction's components.
FACE_TABLE = (
    (0, +1, (2, -1), (1, -1)),
    (0, -1, (2, +1), (1, -1)),
    (1, +1, (0, +1), (2, +1)),
    (1, -1, (0, +1), (2, -1)),
    (2, +1, (0, +1), (1, -1)),
    (2, -1, (0, -1), (1, -1)),
)


def _texels(face: np.ndarray) -> Callable[[np.ndarray, np.ndarray], np.ndarray]:
    def texel(i: np.ndarray, j: np.ndarray) -> np.ndarray:
        return face[j, i]
    return texel


class CubeMap:
    """A cube map ``faces[f, j, i]`` (f in GL's order, row j from t = 0), looked up as GL
    does without seamless filtering."""

    def __init__(self, faces: np.ndarray):
        self.faces = np.asarray(faces, dtype=np.float64)
        if self.faces.ndim != 4 or self.faces.shape[0] != 6 \
                or self.faces.shape[1] != self.faces.shape[2]:
            raise RendererInputError(f"cube faces must be (6, N, N, C), got {self.faces.shape}")

    @staticmethod
    def texel_directions(n: int) -> np.ndarray:
        """(6, N, N, 3) unit directions of the texel centres, from the table inverted."""
        c = 2.0 * (np.arange(n) + 0.5) / n - 1.0
        tc, sc = np.meshgrid(c, c, indexing="ij")  # [j, i]
        out = np.zeros((6, n, n, 3))
        for f, (axis, sign, (sa, ss), (ta, ts)) in enumerate(FACE_TABLE):
            out[f, ..., axis] = sign
            out[f, ..., sa] = sc * ss
            out[f, ..., ta] = tc * ts
        return out / np.linalg.norm(out, axis=-1, keepdims=True)

    def __call__(self, dirs: np.ndarray) -> np.ndarray:
        d = np.asarray(dirs, dtype=np.float64)
        a = np.abs(d)
        major = np.argmax(a, axis=-1)  # the first maximum: ties to x, then y
        n = self.faces.shape[1]
        out = np.zeros(d.shape[:-1] + (self.faces.shape[3],))
        for f, (axis, sign, (sa, ss), (ta, ts)) in enumerate(FACE_TABLE):
            sel = (major == axis) & ((d[..., axis] >= 0) if sign > 0 else (d[..., axis] < 0))
            if not sel.any():
                continue
            ds = d[sel]
            ma = np.abs(ds[:, axis])
            s = 0.5 * (ss * ds[:, sa] / ma + 1.0)
            t = 0.5 * (ts * ds[:, ta] / ma + 1.0)
            out[sel] = sample_linear(_texels(self.faces[f]), n, n, s, t, repeat=False)
        return out


def _read_float_image(path: str) -> np.ndarray:
    """An ``.hdr`` or ``.exr`` picture as floats, RGB, row 0 at the top: OpenCV through
    imageio, a third-party decoder (the renderer's too), with its EXR codec switched on."""
    os.environ.setdefault("OPENCV_IO_ENABLE_OPENEXR", "1")
    import cv2
    import imageio.v3 as iio
    return np.asarray(iio.imread(path, plugin="opencv", flags=cv2.IMREAD_UNCHANGED))


def _read_pfm(path: str) -> np.ndarray:
    """A Portable Float Map as (H, W, 3), row 0 at the top (the file stores the bottom
    row first; a negative scale is little-endian)."""
    with open(path, "rb") as fh:
        data = fh.read()
    m = re.match(rb"(P[Ff])\s+(\d+)\s+(\d+)\s+(\S+)\s", data)  # the raster follows
    if m is None:
        raise RendererInputError(f"{path}: not a PFM file")
    w, h, scale = int(m.group(2)), int(m.group(3)), float(m.group(4))
    c = 3 if m.group(1) == b"PF" else 1
    img = np.frombuffer(data, dtype="<f4" if scale < 0 else ">f4", count=w * h * c,
                        offset=m.end()).reshape(h, w, c)[::-1]
    return np.repeat(img, 3, axis=2) if c == 1 else img


class EquirectProbe:
    """An equirectangular HDR picture (row 0 straight up, its centre along −z) sampled at a
    direction: u wraps, v clamps."""

    def __init__(self, path: str):
        pic = _read_pfm(path) if path.lower().endswith(".pfm") else _read_float_image(path)
        self.pic = np.asarray(pic, dtype=np.float64)[..., :3]

    def __call__(self, dirs: np.ndarray) -> np.ndarray:
        d = np.asarray(dirs, dtype=np.float64)
        d = d / np.linalg.norm(d, axis=-1, keepdims=True)
        h, w = self.pic.shape[:2]
        u = 0.5 + np.arctan2(d[..., 0], -d[..., 2]) / (2 * math.pi)
        down = np.arccos(np.clip(d[..., 1], -1.0, 1.0)) / math.pi  # 0 at the top row
        x, y = u * w - 0.5, down * h - 0.5
        x0, y0 = np.floor(x), np.floor(y)
        a, b = (x - x0)[..., None], (y - y0)[..., None]
        x0, y0 = x0.astype(np.int64), y0.astype(np.int64)
        c0, c1 = np.mod(x0, w), np.mod(x0 + 1, w)
        r0, r1 = np.clip(y0, 0, h - 1), np.clip(y0 + 1, 0, h - 1)
        p = self.pic
        return ((1 - a) * (1 - b) * p[r0, c0] + a * (1 - b) * p[r0, c1]
                + (1 - a) * b * p[r1, c0] + a * b * p[r1, c1])


# -- the camera ------------------------------------------------------------------------------

def _smooth(e0: float, e1: float, x: np.ndarray) -> np.ndarray:
    t = np.clip((x - e0) / (e1 - e0), 0.0, 1.0)
    return t * t * (3.0 - 2.0 * t)


def camera_lookup(frame: np.ndarray, dirs: np.ndarray,
                  fov_deg: float) -> tuple[np.ndarray, np.ndarray]:
    """The camera picture (H, W, 3 uint8 sRGB, row 0 at the top) seen along each direction:
    (linear RGB, weight), see the module notes."""
    d = np.asarray(dirs, dtype=np.float64)
    h, w = frame.shape[:2]
    tan_x = math.tan(math.radians(fov_deg) / 2.0)
    tan_y = tan_x / (w / h)
    front = d[..., 2] > 0
    rz = np.where(front, d[..., 2], 1.0)
    right = np.where(front, -(d[..., 0] / rz) / tan_x, 0.0)  # -1 left .. 1 right
    up = np.where(front, (d[..., 1] / rz) / tan_y, 0.0)  # -1 bottom .. 1 top
    fx = np.clip((right + 1.0) / 2.0, -1.0, 2.0)  # fraction from the left edge
    fy = np.clip((1.0 - up) / 2.0, -1.0, 2.0)  # fraction from the top edge
    x, y = fx * w - 0.5, fy * h - 0.5
    x0, y0 = np.floor(x), np.floor(y)
    a, b = (x - x0)[..., None], (y - y0)[..., None]
    x0, y0 = x0.astype(np.int64), y0.astype(np.int64)
    c0, c1 = np.clip(x0, 0, w - 1), np.clip(x0 + 1, 0, w - 1)
    r0, r1 = np.clip(y0, 0, h - 1), np.clip(y0 + 1, 0, h - 1)
    p = frame.astype(np.float64) / 255.0
    enc = ((1 - a) * (1 - b) * p[r0, c0] + a * (1 - b) * p[r0, c1]
           + (1 - a) * b * p[r1, c0] + a * b * p[r1, c1])
    edge = np.minimum(np.minimum(fx, 1.0 - fx), np.minimum(fy, 1.0 - fy))
    weight = _smooth(0.0, 0.05, edge) * _smooth(0.0, 0.1, d[..., 2])
    return srgb_to_linear(enc), weight


def rig_lookup(frames: list[np.ndarray], cameras: tuple,
               dirs: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Several cameras seen along each direction, straight from their pictures (no cube
    map): ``(linear RGB, weight)``. Camera k (``direction`` f, ``up``) sees a direction r as
    ``(r·a, r·b, r·f)`` with ``a = unit(up × f)`` (what its picture has on the left) and
    ``b = f × a`` (up in its picture); its colours are averaged by their weights, and the
    weight is their sum, at most 1."""
    d = np.asarray(dirs, dtype=np.float64)
    total = np.zeros(d.shape[:-1])
    acc = np.zeros(d.shape[:-1] + (3,))
    for frame, cam in zip(frames, cameras, strict=True):
        f = np.asarray(cam.direction, dtype=np.float64)
        f = f / math.sqrt(float(f @ f))
        a = np.cross(np.asarray(cam.up, dtype=np.float64), f)
        a = a / math.sqrt(float(a @ a))
        b = np.cross(f, a)
        local = np.stack([d @ a, d @ b, d @ f], axis=-1)
        col, wt = camera_lookup(frame, local, cam.fov_deg)
        acc += wt[..., None] * col
        total += wt
    out = np.where(total[..., None] > 0, acc / np.where(total > 0, total, 1.0)[..., None], 0.0)
    return out, np.minimum(total, 1.0)
