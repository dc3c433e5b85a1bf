r"""HDR light probes as cube maps: GL's face layout, sampling, procedural probes and files.

Layout
------
A cube map is a float32 array ``faces`` of shape ``(6, N, N, 3)``, linear HDR RGB, the faces
in GL's order +X, −X, +Y, −Y, +Z, −Z. ``faces[f, j, i]`` is the texel whose centre is at the
face coordinates :math:`s = (i + \tfrac12)/N`, :math:`t = (j + \tfrac12)/N`: the rows are in
the order that ``ctx.texture_cube((N, N), 3, faces.tobytes(), dtype="f4")`` uploads them
(row ``j = 0`` first, which GL puts at :math:`t = 0`).

A direction :math:`r` selects a face by its major axis and lands on it at (OpenGL 4.5,
table 8.19)

.. math::

    s = \tfrac12\Big(\frac{s_c}{|m_a|} + 1\Big), \qquad t = \tfrac12\Big(\frac{t_c}{|m_a|} + 1\Big),

=======  ========  ========  =======
face     s_c       t_c       m_a
=======  ========  ========  =======
+X       −r_z      −r_y      r_x
−X       +r_z      −r_y      r_x
+Y       +r_x      +r_z      r_y
−Y       +r_x      −r_z      r_y
+Z       +r_x      −r_y      r_z
−Z       −r_x      −r_y      r_z
=======  ========  ========  =======

with ties broken towards x, then y: x if :math:`|r_x| \ge |r_y|` and :math:`|r_x| \ge |r_z|`,
else y if :math:`|r_y| \ge |r_z|`, else z (the sign of that component picks + or −).
:func:`direction_to_face` computes this, :func:`face_to_direction` and
:func:`face_directions` invert it, and :func:`sample_cube` filters like GL's ``LINEAR`` on a
cube map without ``GL_TEXTURE_CUBE_MAP_SEAMLESS``: bilinear within the selected face, clamped
to that face's edge texels, at the texel coordinate :math:`u = sN - \tfrac12`.

Probes
------
:func:`probe_radiance` evaluates two analytic, smooth HDR environments (:data:`PROBES`):
``"studio"``, a soft overhead area light of radiance about 8 in a room of dim warm walls
(about 0.3) over a darker floor (about 0.1, brighter towards the walls), and ``"sky"``, a
blue sky brightening towards the horizon with a sun of peak radiance about 30 (a Gaussian
lobe of 4° standard deviation, with a faint 15° glow) towards :math:`(0.4, 0.7, 0.6)`, over
a brownish ground of about 0.15. Both are low-frequency at the default 64² faces (the sun
spans a few texels), so a renderer's texture filtering changes little.
:func:`procedural_probe` bakes one into a cube map.

Files
-----
:func:`load_probe` reads a cube map saved by :func:`save_probe` (``.npy``), or an
equirectangular HDR image (``.hdr``, ``.exr``, ``.pfm``) resampled bilinearly into a cube
map: the direction :math:`d` is at :math:`u = \tfrac12 + \operatorname{atan2}(d_x, -d_z)/2\pi`,
:math:`v = \arccos(d_y)/\pi` (image row 0 is straight up, the image centre looks along −z).
``.pfm`` is read here (it is a trivial format); ``.hdr`` and ``.exr`` through imageio, which
needs a plugin that reads them (imageio's OpenCV or FreeImage plugins).
:func:`get_probe` takes a probe name or a file path.
"""

from __future__ import annotations

import os
from pathlib import Path

import numpy as np

from renderer_sim._errors import (
    MissingDependencyError,
    RendererFileNotFoundError,
    RendererInputError,
)
from renderer_sim.mixed_reality._sampling import bilinear

__all__ = ["PROBES", "direction_to_face", "equirect_to_cube", "face_directions",
           "face_to_direction", "get_probe", "load_probe",
           "probe_radiance", "procedural_probe", "sample_cube", "save_probe"]

PROBES = ("studio", "sky")

_SUN = np.array([0.4, 0.7, 0.6]) / np.linalg.norm([0.4, 0.7, 0.6])


def direction_to_face(dirs: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The cube face and face coordinates that GL samples for each direction.

    Parameters
    ----------
    dirs : (..., 3) array_like
        Directions, any non-zero length (a zero vector gives face +X at the centre).

    Returns
    -------
    face : (...) int64 ndarray
        0..5 for +X, −X, +Y, −Y, +Z, −Z (see the module notes for the tie rule).
    s, t : (...) float64 ndarray
        Face coordinates in [0, 1].
    """
    d = np.asarray(dirs, dtype=np.float64)
    if d.shape[-1:] != (3,):
        raise RendererInputError(f"dirs must have shape (..., 3), got {d.shape}")
    x, y, z = d[..., 0], d[..., 1], d[..., 2]
    ax, ay, az = np.abs(x), np.abs(y), np.abs(z)
    use_x = (ax >= ay) & (ax >= az)
    use_y = ~use_x & (ay >= az)
    face = np.where(use_x, np.where(x >= 0, 0, 1),
                    np.where(use_y, np.where(y >= 0, 2, 3), np.where(z >= 0, 4, 5)))
    # (sc, tc) for each face, table 8.19
    sc = np.select([face == 0, face == 1, face == 2, face == 3, face == 4], [-z, z, x, x, x], -x)
    tc = np.select([face == 2, face == 3], [z, -z], -y)
    ma = np.where(use_x, ax, np.where(use_y, ay, az))
    safe = np.where(ma > 0, ma, 1.0)
    with np.errstate(under="ignore"):  # tiny components: harmless underflow
        s = np.clip(0.5 * (sc / safe + 1.0), 0.0, 1.0)
        t = np.clip(0.5 * (tc / safe + 1.0), 0.0, 1.0)
    return face.astype(np.int64), s, t


def face_to_direction(face: np.ndarray | int, s: np.ndarray | float,
                      t: np.ndarray | float) -> np.ndarray:
    """The unit direction that lands on ``face`` at ``(s, t)``: :func:`direction_to_face`'s
    inverse.

    Parameters
    ----------
    face : int or array_like of int
        0..5 (+X, −X, +Y, −Y, +Z, −Z).
    s, t : float or array_like
        Face coordinates in [0, 1]; the arrays broadcast together.

    Returns
    -------
    (..., 3) float64 ndarray
        Unit directions.
    """
    f, s, t = np.broadcast_arrays(np.asarray(face), np.asarray(s, dtype=np.float64),
                                  np.asarray(t, dtype=np.float64))
    if f.size and (not np.issubdtype(f.dtype, np.integer) or f.min() < 0 or f.max() > 5):
        raise RendererInputError("face must be integers in 0..5")
    sc = 2.0 * s - 1.0
    tc = 2.0 * t - 1.0
    one = np.ones_like(sc)
    x = np.select([f == 0, f == 1, f == 5], [one, -one, -sc], sc)
    y = np.select([f == 2, f == 3], [one, -one], -tc)
    z = np.select([f == 0, f == 1, f == 2, f == 3, f == 4], [-sc, sc, tc, -tc, one], -one)
    d = np.stack([x, y, z], axis=-1)
    with np.errstate(under="ignore"):
        return d / np.linalg.norm(d, axis=-1, keepdims=True)


def face_directions(size: int) -> np.ndarray:
    """Unit directions (6, N, N, 3) float64 of every texel centre of an N² cube map."""
    n = _check_size(size)
    c = (np.arange(n) + 0.5) / n
    f = np.arange(6)[:, None, None]
    return face_to_direction(f, c[None, None, :], c[None, :, None])


def sample_cube(faces: np.ndarray, dirs: np.ndarray) -> np.ndarray:
    """Bilinear cube-map lookup as GL's ``LINEAR`` filter without seamless cube maps.

    Parameters
    ----------
    faces : (6, N, N, C) array_like
        The cube map (see the module notes for the layout).
    dirs : (..., 3) array_like
        Directions.

    Returns
    -------
    (..., C) float64 ndarray
        The filtered values: the face is chosen per direction and the four texels around
        :math:`(sN - \\tfrac12, tN - \\tfrac12)` are blended, the texel indices clamped to
        that face (no filtering across an edge).
    """
    cube = np.asarray(faces)
    if cube.ndim != 4 or cube.shape[0] != 6 or cube.shape[1] != cube.shape[2]:
        raise RendererInputError(f"faces must have shape (6, N, N, C), got {cube.shape}")
    n = cube.shape[1]
    f, s, t = direction_to_face(dirs)
    return bilinear(lambda j, i: cube[f, j, i].astype(np.float64), s * n - 0.5, t * n - 0.5,
                    n, n)


def _smoothstep(e0: float, e1: float, x: np.ndarray) -> np.ndarray:
    t = np.clip((x - e0) / (e1 - e0), 0.0, 1.0)
    with np.errstate(under="ignore"):
        return t * t * (3.0 - 2.0 * t)


def _lobe(cos_angle: np.ndarray, sigma_deg: float) -> np.ndarray:
    """A Gaussian in the angle (through 2(1 − cos θ) ≈ θ²), 1 at θ = 0."""
    sig = np.radians(sigma_deg)
    arg = np.maximum(-2.0 * (1.0 - cos_angle) / (2.0 * sig * sig), -700.0)
    with np.errstate(under="ignore"):
        return np.exp(arg)


def probe_radiance(name: str, dirs: np.ndarray) -> np.ndarray:
    """Radiance (..., 3) float64, linear RGB, of a procedural probe along each direction.

    Parameters
    ----------
    name : str
        One of :data:`PROBES` (see the module notes).
    dirs : (..., 3) array_like
        Directions, normalised here (non-zero).
    """
    d = np.asarray(dirs, dtype=np.float64)
    if d.shape[-1:] != (3,):
        raise RendererInputError(f"dirs must have shape (..., 3), got {d.shape}")
    norm = np.linalg.norm(d, axis=-1, keepdims=True)
    if np.any(~(norm > 0)) or not np.all(np.isfinite(d)):
        raise RendererInputError("dirs must be finite, non-zero vectors")
    d = d / norm
    x, y = d[..., 0], d[..., 1]
    if name == "studio":
        # walls: warm, a little brighter to the right (+x) and upwards
        wall = (np.array([0.36, 0.29, 0.22]) * (1.0 + 0.15 * x + 0.2 * y)[..., None])
        # floor: dark under the camera, brighter towards the walls
        floor = np.array([0.11, 0.1, 0.095]) * (0.75 + 0.35 * (1.0 + y))[..., None]
        base = floor + (wall - floor) * _smoothstep(-0.25, 0.1, y)[..., None]
        light = 8.0 * _smoothstep(np.cos(np.radians(40.0)), np.cos(np.radians(12.0)), y)
        return base + light[..., None] * np.array([1.0, 0.97, 0.92])
    if name == "sky":
        h = np.clip(y, 0.0, 1.0)[..., None]
        zenith = np.array([0.12, 0.28, 0.85])
        horizon = np.array([0.65, 0.78, 1.0])
        sky = horizon + (zenith - horizon) * np.sqrt(h)
        ground = np.array([0.19, 0.145, 0.1]) * (0.8 + 0.2 * np.clip(1.0 + y, 0.0, 1.0))[..., None]
        base = ground + (sky - ground) * _smoothstep(-0.06, 0.06, y)[..., None]
        cos_sun = d @ _SUN
        sun = 30.0 * _lobe(cos_sun, 4.0) + 1.5 * _lobe(cos_sun, 15.0)
        return base + sun[..., None] * np.array([1.0, 0.95, 0.85])
    raise RendererInputError(f"unknown probe {name!r}: expected one of {', '.join(PROBES)}")


def _check_size(size: int) -> int:
    if isinstance(size, bool) or not isinstance(size, int | np.integer) or size < 1:
        raise RendererInputError(f"size must be a positive integer, got {size!r}")
    return int(size)


def procedural_probe(name: str, size: int = 64) -> np.ndarray:
    """The probe ``name`` (one of :data:`PROBES`) baked into a (6, size, size, 3) float32 cube
    map, each texel the radiance along its centre's direction."""
    return probe_radiance(name, face_directions(size)).astype(np.float32)


def _validate(faces: np.ndarray, where: str) -> np.ndarray:
    if faces.ndim != 4 or faces.shape[0] != 6 or faces.shape[1] != faces.shape[2] \
            or faces.shape[3] != 3 or faces.shape[1] == 0:
        raise RendererInputError(
            f"{where}: cube faces must have shape (6, N, N, 3), got {faces.shape}")
    if faces.dtype not in (np.float32, np.float64):
        raise RendererInputError(
            f"{where}: cube faces must be float32 or float64, got {faces.dtype}")
    if not np.all(np.isfinite(faces)):
        raise RendererInputError(f"{where}: cube faces hold non-finite values (NaN or inf)")
    if np.any(faces < 0):
        raise RendererInputError(f"{where}: cube faces hold negative radiance (min "
                                 f"{float(faces.min()):g})")
    return faces.astype(np.float32)


def save_probe(path: str | os.PathLike[str], faces: np.ndarray) -> None:
    """Write a cube map to ``path`` as ``.npy`` (float32), exactly at that path."""
    arr = _validate(np.asarray(faces), "save_probe")
    with open(path, "wb") as fh:
        np.save(fh, arr, allow_pickle=False)


def _read_pfm(path: Path) -> np.ndarray:
    """A Portable Float Map (``PF`` colour or ``Pf`` grey) as (H, W, 3) float32, row 0 top."""
    with open(path, "rb") as fh:
        data = fh.read()
    fields: list[bytes] = []
    pos = 0
    while len(fields) < 4 and pos < len(data):
        while pos < len(data) and data[pos:pos + 1].isspace():
            pos += 1
        start = pos
        while pos < len(data) and not data[pos:pos + 1].isspace():
            pos += 1
        fields.append(data[start:pos])
    pos += 1  # the single whitespace byte after the scale
    try:
        kind, w, h, scale = fields[0], int(fields[1]), int(fields[2]), float(fields[3])
    except (IndexError, ValueError):
        raise RendererInputError(f"{path}: not a PFM file (bad header)") from None
    if kind not in (b"PF", b"Pf") or w < 1 or h < 1 or scale == 0:
        raise RendererInputError(f"{path}: not a PFM file (bad header {b' '.join(fields[:4])!r})")
    c = 3 if kind == b"PF" else 1
    dt = np.dtype("<f4" if scale < 0 else ">f4")
    count = w * h * c
    if len(data) - pos < count * 4:
        raise RendererInputError(f"{path}: PFM file is truncated ({w}x{h}x{c} floats expected)")
    img = np.frombuffer(data, dtype=dt, count=count, offset=pos).reshape(h, w, c)
    img = img[::-1].astype(np.float32)  # PFM rows run bottom to top
    return np.repeat(img, 3, axis=2) if c == 1 else img


#: The extra that reads ``.hdr`` and ``.exr`` images: imageio and its OpenCV plugin
#: (opencv-python-headless before 5.0: the 5.x wheels are built without OpenEXR).
PROBES_HINT = "pip install 'latency-lab[probes]'"


def _read_image_imageio(path: Path) -> np.ndarray:
    """An ``.hdr`` (Radiance RGBE) or ``.exr`` image as floats, RGB, row 0 at the top,
    through imageio's ``opencv`` plugin (the ``probes`` extra)."""
    ext = path.suffix.lower()
    try:
        # imageio and OpenCV (the optional probes extra) are imported only for these files.
        import imageio.v3 as iio
    except ImportError:
        raise MissingDependencyError(
            f"{path}: reading {ext} images needs imageio, which is not installed: "
            f"{PROBES_HINT}") from None
    # OpenCV's EXR codec is off unless this is set before its first use
    os.environ.setdefault("OPENCV_IO_ENABLE_OPENEXR", "1")
    try:
        import cv2
    except ImportError:
        raise MissingDependencyError(
            f"{path}: reading {ext} images needs imageio's opencv plugin "
            f"(opencv-python-headless), which is not installed: {PROBES_HINT}") from None
    try:
        # IMREAD_UNCHANGED keeps the floats (the default converts to 8 bits); the plugin
        # turns OpenCV's BGR into RGB
        return np.asarray(iio.imread(path, plugin="opencv", flags=cv2.IMREAD_UNCHANGED))
    except Exception as e:
        raise RendererInputError(f"{path}: not a readable {ext} image ({e}); OpenCV reads "
                                 f".hdr and, before version 5, .exr: {PROBES_HINT}") from None


def equirect_to_cube(img: np.ndarray, size: int = 64) -> np.ndarray:
    """Resample an equirectangular (H, W, 3) image into a (6, size, size, 3) float32 cube map.

    Bilinear, wrapping around in u and clamped at the poles in v (see the module notes for
    the mapping).
    """
    n = _check_size(size)
    e = np.asarray(img, dtype=np.float64)
    if e.ndim == 2:
        e = e[..., None]
    if e.ndim != 3 or e.shape[2] not in (1, 3, 4) or e.shape[0] < 1 or e.shape[1] < 1:
        raise RendererInputError(
            f"an equirectangular image must be (H, W), (H, W, 3) or (H, W, 4), "
            f"got {np.shape(img)}")
    e = np.repeat(e, 3, axis=2) if e.shape[2] == 1 else e[..., :3]
    h, w = e.shape[:2]
    d = face_directions(n)
    u = 0.5 + np.arctan2(d[..., 0], -d[..., 2]) / (2.0 * np.pi)
    v = np.arccos(np.clip(d[..., 1], -1.0, 1.0)) / np.pi
    # u wraps around the panorama; v clamps at the poles.
    return bilinear(lambda r, c: e[r, c], u * w - 0.5, v * h - 0.5, w, h,
                    repeat=(True, False)).astype(np.float32)


def load_probe(path: str | os.PathLike[str], size: int = 64) -> np.ndarray:
    """Read a light probe file as a (6, N, N, 3) float32 cube map.

    Parameters
    ----------
    path : str or path-like
        ``.npy``: cube faces (6, N, N, 3), float32 or float64, as written by
        :func:`save_probe`, returned at their own N. ``.hdr``, ``.exr`` or ``.pfm``: an
        equirectangular image, resampled to a cube map (see the module notes).
    size : int, optional
        Face size N for an equirectangular image; default 64.

    Raises
    ------
    FileNotFoundError
        If ``path`` is not a file.
    ValueError
        If the file cannot be read or holds no valid probe (wrong shape or dtype, NaN or
        infinite, negative); the message names the file. Also when imageio, needed for
        ``.hdr`` and ``.exr``, is missing.
    """
    p = Path(path)
    if not p.is_file():
        raise RendererFileNotFoundError(f"{p}: no such light-probe file")
    ext = p.suffix.lower()
    if ext == ".npy":
        try:
            arr = np.load(p, allow_pickle=False)
        except Exception as e:
            raise RendererInputError(f"{p}: not a readable .npy file ({e})") from None
        if not isinstance(arr, np.ndarray):  # pragma: no cover - np.load of .npy is an array
            raise RendererInputError(f"{p}: not a single array")
        return _validate(arr, str(p))
    if ext in (".hdr", ".exr", ".pfm"):
        size = _check_size(size)
        img = _read_pfm(p) if ext == ".pfm" else _read_image_imageio(p)
        img = np.asarray(img)
        if not np.issubdtype(img.dtype, np.floating):
            raise RendererInputError(f"{p}: an HDR probe image must hold floats, got {img.dtype}")
        if not np.all(np.isfinite(img)):
            raise RendererInputError(f"{p}: the image holds non-finite values (NaN or inf)")
        if np.any(img < 0):
            raise RendererInputError(f"{p}: the image holds negative radiance (min "
                                     f"{float(img.min()):g})")
        try:
            faces = equirect_to_cube(img, size)
        except ValueError as e:
            raise RendererInputError(f"{p}: {e}") from None
        return _validate(faces, str(p))
    raise RendererInputError(
        f"{p}: unknown light-probe format {ext or '(no extension)'!r}: expected "
        ".npy cube faces or an equirectangular .hdr, .exr or .pfm image")


def get_probe(spec: str | os.PathLike[str], size: int = 64) -> np.ndarray:
    """A probe by name (one of :data:`PROBES`, baked at ``size``) or from a file
    (:func:`load_probe`).

    Raises
    ------
    FileNotFoundError
        If ``spec`` is neither a probe name nor an existing file (the message lists
        :data:`PROBES`).
    """
    if isinstance(spec, str) and spec in PROBES:
        return procedural_probe(spec, size)
    p = Path(spec)
    if not p.is_file():
        raise RendererFileNotFoundError(f"light probe {str(spec)!r} is neither a procedural probe "
                                        f"({', '.join(PROBES)}) nor an existing file")
    return load_probe(p, size)
