"""The 2-axis light-field store: a two-plane (u, v, s, t) field of R × C views × H × W.

Geometry
--------
As :mod:`renderer_sim.lightfield`, with the cameras on a *capture plane* at ``z = capture_z_m``
instead of a line: camera ``(t, s)`` (row ``t``, column ``s``) sits at

    x = capture_x0_m + s · camera_spacing_m,     y = capture_y0_m - t · row_spacing_m,

so row 0 is the top row, as in an image grid (file ``r_c.png`` is camera row r, column c).
Pixel ``(x, y)`` of view ``(t, s)`` holds the radiance of the ray from that camera through the
screen point of the pixel (the focal plane is the screen). An eye sees, through each screen
pixel, the ray whose continuation meets the capture plane at a continuous ``(s, t)``; along a
raster line ``s`` is linear in the view column and ``t`` is constant (the screen row is), see
:mod:`renderer_sim.geometry2`.

Memory: 32 × 32 views of 256 × 256 grey are 64 MiB; the paper's 128 × 512 × 512 (32 MiB) is
the same as 16 × 8 views of 512 × 512, or 32 × 16 of 256 × 256 ... (``nbytes``).

A 1-axis :class:`~renderer_sim.lightfield.LightField` is a 2-axis field of one row
(:meth:`LightField2.from_lightfield`): with one row the vertical coordinate is ignored and the
renderer draws exactly the 1-axis frames.
"""

from __future__ import annotations

import glob
import math
import os
import re
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

import numpy as np
import numpy.typing as npt

from renderer_sim._errors import RendererFileNotFoundError, RendererInputError
from renderer_sim.lightfield import LightField, LightFieldGeometry, PlanesScene, _read_image

__all__ = [
    "LightField2",
    "LightFieldGeometry2",
    "PlanesScene2",
    "SpotScene2",
    "synthetic_lightfield2",
]


@dataclass(frozen=True)
class LightFieldGeometry2:
    """Where a 2-axis light field's views sit in display coordinates.

    Attributes
    ----------
    n_rows, n_cols : int
        Camera rows (vertical, ``t``; >= 1) and columns (horizontal, ``s``; >= 2).
    width_px, height_px : int
    pixel_pitch_m, capture_z_m, camera_spacing_m : float
        As :class:`~renderer_sim.lightfield.LightFieldGeometry` (spacing of the columns).
    row_spacing_m : float or None
        Distance between camera rows; default ``camera_spacing_m``.
    capture_x0_m, capture_y0_m : float or None
        x of column 0 and y of row 0; default: the grid centred on the screen position.
    screen_x_m, screen_y_m : float
    """

    n_rows: int = 32
    n_cols: int = 32
    width_px: int = 256
    height_px: int = 256
    pixel_pitch_m: float = 0.3 / 256
    capture_z_m: float = 0.6
    camera_spacing_m: float = 0.02
    row_spacing_m: float | None = None
    capture_x0_m: float | None = None
    capture_y0_m: float | None = None
    screen_x_m: float = 0.0
    screen_y_m: float = 0.0

    def __post_init__(self) -> None:
        for name in ("n_rows", "n_cols", "width_px", "height_px"):
            v = getattr(self, name)
            if isinstance(v, bool) or not isinstance(v, int | np.integer) or v < 1:
                raise RendererInputError(f"LightFieldGeometry2.{name} must be a positive "
                                         f"integer, got {v!r}")
        if self.n_cols < 2:
            raise RendererInputError(f"LightFieldGeometry2.n_cols must be >= 2, got "
                                     f"{self.n_cols}")
        for name in ("pixel_pitch_m", "capture_z_m", "camera_spacing_m", "row_spacing_m"):
            v = getattr(self, name)
            if name == "row_spacing_m" and v is None:
                continue
            if not (isinstance(v, int | float) and math.isfinite(v) and v > 0):
                raise RendererInputError(f"LightFieldGeometry2.{name} must be finite and > 0, "
                                         f"got {v!r}")
        for name in ("screen_x_m", "screen_y_m", "capture_x0_m", "capture_y0_m"):
            v = getattr(self, name)
            if v is not None and not math.isfinite(v):
                raise RendererInputError(f"LightFieldGeometry2.{name} must be finite, got {v!r}")

    @classmethod
    def from_1axis(cls, g: LightFieldGeometry, *, row_spacing_m: float | None = None
                   ) -> LightFieldGeometry2:
        """The one-row grid of a 1-axis geometry (the row at the view centre's height)."""
        return cls(n_rows=1, n_cols=g.n_views, width_px=g.width_px, height_px=g.height_px,
                   pixel_pitch_m=g.pixel_pitch_m, capture_z_m=g.capture_z_m,
                   camera_spacing_m=g.camera_spacing_m, row_spacing_m=row_spacing_m,
                   capture_x0_m=g.x0_m, capture_y0_m=g.screen_y_m, screen_x_m=g.screen_x_m,
                   screen_y_m=g.screen_y_m)

    @property
    def t_spacing_m(self) -> float:
        return float(self.row_spacing_m if self.row_spacing_m is not None
                     else self.camera_spacing_m)

    @property
    def y0_m(self) -> float:
        """y of camera row 0 (the top row)."""
        if self.capture_y0_m is not None:
            return float(self.capture_y0_m)
        return self.screen_y_m + 0.5 * (self.n_rows - 1) * self.t_spacing_m

    @property
    def s_geometry(self) -> LightFieldGeometry:
        """The horizontal (1-axis) geometry of one row of cameras."""
        return LightFieldGeometry(
            n_views=self.n_cols, width_px=self.width_px, height_px=self.height_px,
            pixel_pitch_m=self.pixel_pitch_m, capture_z_m=self.capture_z_m,
            camera_spacing_m=self.camera_spacing_m,
            capture_x0_m=self.screen_x_m - 0.5 * (self.n_cols - 1) * self.camera_spacing_m
            if self.capture_x0_m is None else self.capture_x0_m,
            screen_x_m=self.screen_x_m, screen_y_m=self.screen_y_m)

    @property
    def x0_m(self) -> float:
        return self.s_geometry.x0_m

    @property
    def left_m(self) -> float:
        return self.screen_x_m - 0.5 * self.width_px * self.pixel_pitch_m

    @property
    def top_m(self) -> float:
        return self.screen_y_m + 0.5 * self.height_px * self.pixel_pitch_m

    def pixel_x_m(self, x: npt.ArrayLike) -> np.ndarray:
        return self.left_m + (np.asarray(x, dtype=np.float64) + 0.5) * self.pixel_pitch_m

    def pixel_y_m(self, y: npt.ArrayLike) -> np.ndarray:
        return self.top_m - (np.asarray(y, dtype=np.float64) + 0.5) * self.pixel_pitch_m

    def camera_x_m(self, s: npt.ArrayLike) -> np.ndarray:
        return self.x0_m + np.asarray(s, dtype=np.float64) * self.camera_spacing_m

    def camera_y_m(self, t: npt.ArrayLike) -> np.ndarray:
        """Capture-plane y of the continuous camera row coordinate ``t``."""
        return self.y0_m - np.asarray(t, dtype=np.float64) * self.t_spacing_m


class LightField2:
    """A 2-axis light field: ``data[t, s, y, x]`` uint8 grey, or ``data[t, s, y, x, c]`` RGB.

    Parameters
    ----------
    data : (R, C, H, W) or (R, C, H, W, 3) ndarray of uint8
    geometry : LightFieldGeometry2, optional
        Default: :class:`LightFieldGeometry2` for this shape, a 0.3 m wide view.
    scene : callable, optional
        ``scene(s, t, x, y) -> value``: the exact continuous field ``data`` samples.
    name : str
    """

    def __init__(self, data: np.ndarray, geometry: LightFieldGeometry2 | None = None, *,
                 scene: Callable[..., np.ndarray] | None = None, name: str = ""):
        if not isinstance(data, np.ndarray):
            raise RendererInputError("2-axis light field data must be a numpy array, got "
                                     f"{type(data).__name__}")
        if data.dtype != np.uint8:
            raise RendererInputError(f"2-axis light field data must be uint8, got {data.dtype}")
        if data.ndim not in (4, 5) or (data.ndim == 5 and data.shape[4] != 3):
            raise RendererInputError(
                "2-axis light field data must be (rows, cols, H, W) grey or (rows, cols, H, W, "
                f"3) colour, got shape {data.shape}")
        if data.shape[0] < 1 or data.shape[1] < 2 or min(data.shape[2:4]) < 1:
            raise RendererInputError("2-axis light field needs >= 1 row of >= 2 views of >= "
                                     f"1x1 pixels, got shape {data.shape}")
        if not data.flags.c_contiguous:
            data = np.ascontiguousarray(data)
        r, c, h, w = data.shape[:4]
        if geometry is None:
            geometry = LightFieldGeometry2(n_rows=r, n_cols=c, width_px=w, height_px=h,
                                           pixel_pitch_m=0.3 / w)
        elif not isinstance(geometry, LightFieldGeometry2):
            raise RendererInputError("2-axis light field geometry must be a "
                                     f"LightFieldGeometry2, got {type(geometry).__name__}")
        elif (geometry.n_rows, geometry.n_cols, geometry.height_px,
              geometry.width_px) != (r, c, h, w):
            raise RendererInputError(
                f"2-axis light field shape {data.shape[:4]} does not match its geometry "
                f"(n_rows={geometry.n_rows}, n_cols={geometry.n_cols}, height_px="
                f"{geometry.height_px}, width_px={geometry.width_px})")
        self.data = data
        self.geometry = geometry
        self.scene = scene
        self.name = name

    @property
    def n_rows(self) -> int:
        return self.data.shape[0]

    @property
    def n_cols(self) -> int:
        return self.data.shape[1]

    @property
    def height(self) -> int:
        return self.data.shape[2]

    @property
    def width(self) -> int:
        return self.data.shape[3]

    @property
    def is_color(self) -> bool:
        return self.data.ndim == 5

    @property
    def nbytes(self) -> int:
        return int(self.data.nbytes)

    def grey(self) -> LightField2:
        """A grey version (BT.601 luma, as :meth:`LightField.grey`); self if grey."""
        if not self.is_color:
            return self
        d = self.data.astype(np.float32)
        y = np.rint(0.299 * d[..., 0] + 0.587 * d[..., 1] + 0.114 * d[..., 2])
        return LightField2(y.astype(np.uint8), self.geometry, name=self.name)

    def row(self, t: int) -> LightField:
        """Camera row ``t`` as a 1-axis light field (no copy)."""
        if not 0 <= t < self.n_rows:
            raise RendererInputError(f"row {t} is outside the light field's rows "
                                     f"0..{self.n_rows - 1}")
        return LightField(self.data[t], self.geometry.s_geometry, name=f"{self.name}[{t}]")

    @classmethod
    def from_lightfield(cls, lf: LightField) -> LightField2:
        """A 1-axis light field as a 2-axis one of one row (the data is shared)."""
        if not isinstance(lf, LightField):
            raise RendererInputError(f"expected a LightField, got {type(lf).__name__}")
        scene = None
        if lf.scene is not None:
            one = lf.scene

            def scene(s: Any, t: Any, x: Any, y: Any) -> np.ndarray:
                return np.asarray(one(s, x, y)) + 0.0 * np.asarray(t)

        return cls(lf.data[None], LightFieldGeometry2.from_1axis(lf.geometry), scene=scene,
                   name=lf.name)

    # -- files ----------------------------------------------------------------------------
    @classmethod
    def from_npy(cls, path: str | os.PathLike[str], geometry: LightFieldGeometry2 | None = None,
                 *, mmap: bool = True) -> LightField2:
        """A ``.npy`` file of shape (rows, cols, H, W[, 3]), memory-mapped by default."""
        p = str(path)
        try:
            data = np.load(p, mmap_mode="r" if mmap else None, allow_pickle=False)
        except FileNotFoundError as e:
            raise RendererFileNotFoundError(f"{p}: no such light-field file") from e
        except ValueError as e:
            raise RendererInputError(f"{p}: not a valid .npy light field ({e})") from None
        try:
            return cls(data, geometry, name=os.path.basename(p))
        except ValueError as e:
            raise RendererInputError(f"{p}: {e}") from None

    def save_npy(self, path: str | os.PathLike[str]) -> None:
        np.save(str(path), np.asarray(self.data), allow_pickle=False)

    @classmethod
    def from_folder(cls, folder: str | os.PathLike[str], ext: str = "png",
                    geometry: LightFieldGeometry2 | None = None) -> LightField2:
        """Views from a folder of ``<row>_<col>.<ext>`` images (e.g. ``0_0.png``, ``3_12.png``,
        any zero padding): camera row ``row`` (0 at the top), column ``col``; the grid must be
        complete. Images are read as :meth:`LightField.from_folder` reads them."""
        d = str(folder)
        if not os.path.isdir(d):
            raise RendererFileNotFoundError(f"{d}: no such light-field folder")
        pat = re.compile(r"^(\d+)_(\d+)\." + re.escape(ext) + r"$", re.IGNORECASE)
        found: dict[tuple[int, int], str] = {}
        for f in sorted(glob.glob(os.path.join(d, "*"))):
            m = pat.match(os.path.basename(f))
            if m:
                key = (int(m.group(1)), int(m.group(2)))
                if key in found:
                    raise RendererInputError(f"{f}: view {key[0]}_{key[1]} is also "
                                             f"{found[key]}; keep one file per view")
                found[key] = f
        if not found:
            raise RendererFileNotFoundError(f"{d}: no files named <row>_<col>.{ext} (e.g. "
                                            f"0_0.{ext})")
        n_r = max(k[0] for k in found) + 1
        n_c = max(k[1] for k in found) + 1
        missing = [(r, c) for r in range(n_r) for c in range(n_c) if (r, c) not in found]
        if missing:
            r, c = missing[0]
            raise RendererInputError(f"{d}: the {n_r}x{n_c} view grid lacks {r}_{c}.{ext} "
                                     f"({len(missing)} missing); every row_col must exist")
        first = _read_image(found[(0, 0)])
        data = np.empty((n_r, n_c, *first.shape), dtype=np.uint8)
        for (r, c), f in found.items():
            img = first if (r, c) == (0, 0) else _read_image(f)
            if img.shape != first.shape:
                raise RendererInputError(f"{f}: view shape {img.shape} differs from "
                                         f"{found[(0, 0)]}'s {first.shape}")
            data[r, c] = img
        try:
            return cls(data, geometry, name=os.path.basename(os.path.abspath(d)))
        except ValueError as e:
            raise RendererInputError(f"{d}: {e}") from None


# --------------------------------------------------------------------------- analytic scenes
def _ray_hit(g: LightFieldGeometry2, s: npt.ArrayLike, t: npt.ArrayLike, x: npt.ArrayLike,
             y: npt.ArrayLike, z: float) -> tuple[np.ndarray, np.ndarray]:
    """Where the ray from camera (s, t) through view pixel (x, y) reaches depth ``z``."""
    cx, cy = g.camera_x_m(s), g.camera_y_m(t)
    u = (g.capture_z_m - z) / g.capture_z_m
    return cx + u * (g.pixel_x_m(x) - cx), cy + u * (g.pixel_y_m(y) - cy)


@dataclass(frozen=True)
class PlanesScene2:
    """:class:`~renderer_sim.lightfield.PlanesScene` seen from a capture plane: the same far
    grating and near bar, exact at any continuous ``(s, t)``."""

    geometry: LightFieldGeometry2
    far_z_m: float = -0.15
    near_z_m: float = -0.03
    bar_half_width_m: float = 0.04

    def __post_init__(self) -> None:
        for name in ("far_z_m", "near_z_m"):
            if not getattr(self, name) < self.geometry.capture_z_m:
                raise RendererInputError(f"PlanesScene2.{name} must lie in front of the cameras")

    def __call__(self, s: npt.ArrayLike, t: npt.ArrayLike, x: npt.ArrayLike,
                 y: npt.ArrayLike) -> np.ndarray:
        g = self.geometry
        nx, ny = _ray_hit(g, s, t, x, y, self.near_z_m)
        fx, fy = _ray_hit(g, s, t, x, y, self.far_z_m)
        near = PlanesScene._near_texture(nx, ny)
        far = PlanesScene._far_texture(fx, fy)
        inside = 0.5 * (1 + np.tanh((self.bar_half_width_m - np.abs(nx)) / 0.0004))
        return 255.0 * np.clip(inside * near + (1 - inside) * far, 0.0, 1.0)


@dataclass(frozen=True)
class SpotScene2:
    """A bright Gaussian spot centred on the point ``(x_m, y_m, z_m)`` of a dark plane at
    depth ``z_m``: an eye at E sees the spot where the line from E to the point meets the
    screen, ``E + (P - E)·e_z / (e_z - p_z)`` (its image position is known in closed form)."""

    geometry: LightFieldGeometry2
    x_m: float = 0.02
    y_m: float = -0.03
    z_m: float = -0.1
    sigma_m: float = 0.004
    background: float = 20.0
    peak: float = 220.0

    def __post_init__(self) -> None:
        if not self.z_m < self.geometry.capture_z_m:
            raise RendererInputError("SpotScene2.z_m must lie in front of the cameras")
        if not self.sigma_m > 0:
            raise RendererInputError(f"SpotScene2.sigma_m must be > 0, got {self.sigma_m}")

    def screen_position(self, eye: npt.ArrayLike) -> np.ndarray:
        """Screen (x, y) of the spot's centre for eye positions (..., 3)."""
        e = np.asarray(eye, dtype=np.float64)
        k = e[..., 2] / (e[..., 2] - self.z_m)
        return np.stack([e[..., 0] + (self.x_m - e[..., 0]) * k,
                         e[..., 1] + (self.y_m - e[..., 1]) * k], axis=-1)

    def __call__(self, s: npt.ArrayLike, t: npt.ArrayLike, x: npt.ArrayLike,
                 y: npt.ArrayLike) -> np.ndarray:
        hx, hy = _ray_hit(self.geometry, s, t, x, y, self.z_m)
        r2 = (hx - self.x_m) ** 2 + (hy - self.y_m) ** 2
        with np.errstate(under="ignore"):  # far from the spot: exp underflows to 0
            return self.background + self.peak * np.exp(-0.5 * r2 / self.sigma_m**2)


def synthetic_lightfield2(scene: str = "planes", *, n_rows: int = 32, n_cols: int = 32,
                          height: int = 256, width: int = 256,
                          geometry: LightFieldGeometry2 | None = None,
                          **scene_kwargs: Any) -> LightField2:
    """A built-in analytic 2-axis light field sampled at integer ``(s, t)``, rounded to uint8.

    ``scene``: ``planes`` (:class:`PlanesScene2`) or ``spot`` (:class:`SpotScene2`). The
    default shape, 32 × 32 views of 256 × 256, is 64 MiB.
    """
    if geometry is None:
        geometry = LightFieldGeometry2(n_rows=n_rows, n_cols=n_cols, width_px=width,
                                       height_px=height, pixel_pitch_m=0.3 / width)
    fn: PlanesScene2 | SpotScene2
    if scene == "planes":
        fn = PlanesScene2(geometry, **scene_kwargs)
    elif scene == "spot":
        fn = SpotScene2(geometry, **scene_kwargs)
    else:
        raise RendererInputError(f"unknown 2-axis synthetic scene {scene!r}; built in: planes, "
                                 "spot")
    g = geometry
    data = np.empty((g.n_rows, g.n_cols, g.height_px, g.width_px), dtype=np.uint8)
    x = np.arange(g.width_px)[None, :]
    y = np.arange(g.height_px)[:, None]
    for r in range(g.n_rows):
        for c in range(g.n_cols):
            data[r, c] = np.rint(np.clip(fn(np.float64(c), np.float64(r), x, y), 0, 255))
    return LightField2(data, geometry, scene=fn, name=f"synthetic2:{scene}")
