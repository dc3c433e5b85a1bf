"""The light-field store: a 1-axis light field of N views × H × W, and its capture geometry.

Geometry
--------
Display coordinates as everywhere in latency-lab: the screen plane is z = 0, x to the right,
y up, z towards the viewer, metres. The views were captured by N cameras on a horizontal
*capture line* at ``z = capture_z_m``, camera ``k`` at ``x = capture_x0_m + k · camera_spacing_m``,
each looking at the screen. The focal plane is the screen: pixel ``(x, y)`` of view ``k`` holds
the radiance of the ray from camera ``k`` through the screen point of that pixel. A light field
indexed this way (the special case of the Levoy–Hanrahan slab whose focal plane coincides with
the screen) is re-sampled in orientation only: an eye sees, through each screen pixel, the ray
whose continuation meets the capture line at a continuous camera coordinate ``s``.

View pixel ``(x, y)`` (column, row; row 0 at the top) lies at the screen point
``x_m = left_m + (x + 1/2) · pitch``, ``y_m = top_m - (y + 1/2) · pitch``, with the view centred on
``(screen_x_m, screen_y_m)``.

Raster mapping
--------------
A W × H view is shown centred on the video raster: on a 640 × 480 raster a 512 × 512 view
occupies columns 64..575, and its rows 16..495 fill the 480 lines (the view is centred both
ways; raster pixels outside it are black, view pixels outside the raster are not shown).
"""

from __future__ import annotations

import contextlib
import glob
import math
import os
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

import numpy as np
import numpy.typing as npt

from renderer_sim._errors import (
    MissingDependencyError,
    RendererFileNotFoundError,
    RendererInputError,
)
from renderer_sim.images import read_png

__all__ = [
    "LightField",
    "LightFieldGeometry",
    "PlanesScene",
    "raster_offsets",
    "synthetic_lightfield",
]


@dataclass(frozen=True)
class LightFieldGeometry:
    """Where the light field's views sit in display coordinates.

    Attributes
    ----------
    n_views, width_px, height_px : int
    pixel_pitch_m : float
        Size of a view pixel on the screen, metres (square pixels).
    capture_z_m : float
        Distance of the capture line from the screen, > 0.
    camera_spacing_m : float
        Distance between neighbouring cameras, > 0.
    capture_x0_m : float or None
        x of camera 0; default centres the cameras on ``screen_x_m``.
    screen_x_m, screen_y_m : float
        Screen position of the view's centre.
    """

    n_views: int = 128
    width_px: int = 512
    height_px: int = 512
    pixel_pitch_m: float = 0.3 / 512
    capture_z_m: float = 0.6
    camera_spacing_m: float = 0.005
    capture_x0_m: float | None = None
    screen_x_m: float = 0.0
    screen_y_m: float = 0.0

    def __post_init__(self) -> None:
        for name in ("n_views", "width_px", "height_px"):
            v = getattr(self, name)
            if not isinstance(v, int | np.integer) or v < 1:
                raise RendererInputError(f"LightFieldGeometry.{name} must be a positive integer, "
                                         f"got {v!r}")
        if self.n_views < 2:
            raise RendererInputError(f"LightFieldGeometry.n_views must be >= 2, got {self.n_views}")
        for name in ("pixel_pitch_m", "capture_z_m", "camera_spacing_m"):
            v = getattr(self, name)
            if not (isinstance(v, int | float) and math.isfinite(v) and v > 0):
                raise RendererInputError(f"LightFieldGeometry.{name} must be finite and > 0, got "
                                         f"{v!r}")
        for name in ("screen_x_m", "screen_y_m"):
            if not math.isfinite(getattr(self, name)):
                raise RendererInputError(f"LightFieldGeometry.{name} must be finite")
        if self.capture_x0_m is not None and not math.isfinite(self.capture_x0_m):
            raise RendererInputError("LightFieldGeometry.capture_x0_m must be finite")

    @property
    def x0_m(self) -> float:
        """x of camera 0."""
        if self.capture_x0_m is not None:
            return float(self.capture_x0_m)
        return self.screen_x_m - 0.5 * (self.n_views - 1) * self.camera_spacing_m

    @property
    def left_m(self) -> float:
        return self.screen_x_m - 0.5 * self.width_px * self.pixel_pitch_m

    @property
    def top_m(self) -> float:
        return self.screen_y_m + 0.5 * self.height_px * self.pixel_pitch_m

    def pixel_x_m(self, x: npt.ArrayLike) -> np.ndarray:
        """Screen x of view columns ``x`` (pixel centres)."""
        return self.left_m + (np.asarray(x, dtype=np.float64) + 0.5) * self.pixel_pitch_m

    def pixel_y_m(self, y: npt.ArrayLike) -> np.ndarray:
        """Screen y of view rows ``y`` (pixel centres, row 0 at the top)."""
        return self.top_m - (np.asarray(y, dtype=np.float64) + 0.5) * self.pixel_pitch_m

    def camera_x_m(self, s: npt.ArrayLike) -> np.ndarray:
        """Capture-line x of the continuous camera coordinate ``s``."""
        return self.x0_m + np.asarray(s, dtype=np.float64) * self.camera_spacing_m


def raster_offsets(width_px: int, height_px: int, h_active: int, v_active: int) -> tuple[int, int]:
    """Raster column and line of view pixel (0, 0) when the view is centred (may be < 0)."""
    return (h_active - width_px) // 2, (v_active - height_px) // 2


class LightField:
    """A 1-axis light field: ``data[s, y, x]``, uint8 grey, or ``data[s, y, x, c]`` RGB.

    Parameters
    ----------
    data : (N, H, W) or (N, H, W, 3) ndarray of uint8
        May be a read-only memory map.
    geometry : LightFieldGeometry, optional
        Default: the paper's 128-view geometry scaled to this shape.
    scene : callable, optional
        ``scene(s, x, y) -> value`` for an analytic light field: the exact, continuous light
        field that ``data`` samples at integer ``s`` (used for exact error measurement).
    name : str
    """

    def __init__(self, data: np.ndarray, geometry: LightFieldGeometry | None = None, *,
                 scene: Callable[..., np.ndarray] | None = None, name: str = ""):
        if not isinstance(data, np.ndarray):
            raise RendererInputError("light field data must be a numpy array, got "
                                     f"{type(data).__name__}")
        if data.dtype != np.uint8:
            raise RendererInputError(f"light field data must be uint8, got {data.dtype}")
        if data.ndim not in (3, 4) or (data.ndim == 4 and data.shape[3] != 3):
            raise RendererInputError(
                f"light field data must be (N, H, W) grey or (N, H, W, 3) colour, got shape "
                f"{data.shape}")
        if data.shape[0] < 2 or min(data.shape[1:3]) < 1:
            raise RendererInputError("light field needs at least 2 views of >= 1x1 pixels, got "
                                     f"shape {data.shape}")
        if not data.flags.c_contiguous:
            data = np.ascontiguousarray(data)
        n, h, w = data.shape[:3]
        if geometry is None:
            geometry = LightFieldGeometry(n_views=n, width_px=w, height_px=h,
                                          pixel_pitch_m=0.3 / max(w, 1))
        elif (geometry.n_views, geometry.height_px, geometry.width_px) != (n, h, w):
            raise RendererInputError(
                f"light field shape {data.shape[:3]} does not match its geometry "
                f"(n_views={geometry.n_views}, height_px={geometry.height_px}, "
                f"width_px={geometry.width_px})")
        self.data = data
        self.geometry = geometry
        self.scene = scene
        self.name = name

    @property
    def n_views(self) -> int:
        return self.data.shape[0]

    @property
    def height(self) -> int:
        return self.data.shape[1]

    @property
    def width(self) -> int:
        return self.data.shape[2]

    @property
    def is_color(self) -> bool:
        return self.data.ndim == 4

    @property
    def nbytes(self) -> int:
        return int(self.data.nbytes)

    def grey(self) -> LightField:
        """A grey version (ITU-R BT.601 luma) of a colour light field; self if grey."""
        if not self.is_color:
            return self
        d = self.data.astype(np.float32)
        y = np.rint(0.299 * d[..., 0] + 0.587 * d[..., 1] + 0.114 * d[..., 2])
        return LightField(y.astype(np.uint8), self.geometry, name=self.name)

    # -- files ----------------------------------------------------------------------------
    @classmethod
    def from_npy(cls, path: str | os.PathLike[str], geometry: LightFieldGeometry | None = None,
                 *, mmap: bool = True) -> LightField:
        """Load a ``.npy`` file, memory-mapped (read-only) by default."""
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
    def from_folder(cls, folder: str | os.PathLike[str], pattern: str = "*.png",
                    geometry: LightFieldGeometry | None = None) -> LightField:
        """Views from image files in ``folder`` (sorted by name), one per view.

        PNG files written by :mod:`renderer_sim.images` are read without extra packages;
        other formats need imageio (``pip install 'latency-lab[video]'``).
        """
        files = sorted(glob.glob(os.path.join(str(folder), pattern)))
        if not files:
            raise RendererFileNotFoundError(f"{folder}: no files match {pattern!r}")
        views = [_read_image(f) for f in files]
        shapes = {v.shape for v in views}
        if len(shapes) != 1:
            first = views[0].shape
            bad = next(f for f, v in zip(files, views, strict=True) if v.shape != first)
            raise RendererInputError(f"{bad}: view shape differs from the first view's {first}")
        data = np.stack(views)
        return cls(data, geometry, name=os.path.basename(os.path.abspath(str(folder))))


def _read_image(path: str) -> np.ndarray:
    """One view: 8-bit PNG through :func:`read_png`, anything else through imageio."""
    img = None
    if path.lower().endswith(".png"):
        with contextlib.suppress(RendererInputError):  # 16-bit, alpha, ...: imageio may read it
            img = read_png(path)
    if img is None:
        try:
            # Optional and heavy: only for the files that read_png does not read.
            import imageio.v3 as iio
        except ImportError:
            raise MissingDependencyError(f"{path}: reading this image needs imageio "
                                         "(pip install 'latency-lab[video]')") from None
        img = np.asarray(iio.imread(path))
    if img.dtype != np.uint8:
        raise RendererInputError(f"{path}: images must be 8-bit, got {img.dtype}")
    if img.ndim == 3 and img.shape[2] == 4:
        img = img[..., :3]
    if img.ndim == 3 and img.shape[2] == 1:
        img = img[..., 0]
    return img


# --------------------------------------------------------------------------- analytic scenes
@dataclass(frozen=True)
class PlanesScene:
    """Textured planes parallel to the screen, at known depths: an analytic light field.

    A far plane carries a smooth grating texture; a nearer plane carries a second texture
    inside a window (a vertical bar), occluding the far plane there. Because the textures are
    smooth analytic functions, the light field's value at any continuous camera coordinate
    ``s`` is known exactly.

    Attributes
    ----------
    geometry : LightFieldGeometry
    far_z_m, near_z_m : float
        Plane depths (negative: behind the screen).
    bar_half_width_m : float
        Half width of the near plane's window, centred at x = 0.
    """

    geometry: LightFieldGeometry
    far_z_m: float = -0.15
    near_z_m: float = -0.03
    bar_half_width_m: float = 0.04

    def __post_init__(self) -> None:
        for name in ("far_z_m", "near_z_m"):
            z = getattr(self, name)
            if not z < self.geometry.capture_z_m:
                raise RendererInputError(f"PlanesScene.{name} must lie in front of the cameras")

    @staticmethod
    def _far_texture(x: np.ndarray, y: np.ndarray) -> np.ndarray:
        # Gratings of a few cycles per 10 cm: band-limited so that blending is meaningful.
        return (0.5 + 0.22 * np.sin(2 * np.pi * 22.0 * x + 0.3)
                + 0.18 * np.sin(2 * np.pi * 9.0 * x + 2 * np.pi * 13.0 * y))

    @staticmethod
    def _near_texture(x: np.ndarray, y: np.ndarray) -> np.ndarray:
        return 0.55 + 0.35 * np.cos(2 * np.pi * 30.0 * y) * np.cos(2 * np.pi * 17.0 * x)

    def __call__(self, s: npt.ArrayLike, x: npt.ArrayLike, y: npt.ArrayLike) -> np.ndarray:
        """Exact light-field value (0..255 float) at camera coordinate ``s`` and view pixel
        ``(x, y)``, broadcasting."""
        g = self.geometry
        cx = g.camera_x_m(s)
        xs = g.pixel_x_m(x)
        ys = g.pixel_y_m(y)
        dc = g.capture_z_m
        cy = g.screen_y_m  # the capture line at the height of the view's centre

        def hit(z: float) -> tuple[np.ndarray, np.ndarray]:
            t = (dc - z) / dc  # ray C + t (S - C) reaches depth z
            return cx + t * (xs - cx), cy + t * (ys - cy)

        nx, ny = hit(self.near_z_m)
        fx, fy = hit(self.far_z_m)
        near = self._near_texture(nx, ny)
        far = self._far_texture(fx, fy)
        # A smooth-edged window (a few tenths of a millimetre) keeps the field band-limited.
        edge = 0.0004
        inside = 0.5 * (1 + np.tanh((self.bar_half_width_m - np.abs(nx)) / edge))
        v = inside * near + (1 - inside) * far
        return 255.0 * np.clip(v, 0.0, 1.0)


def synthetic_lightfield(
    scene: str = "planes",
    *,
    n_views: int = 128,
    height: int = 512,
    width: int = 512,
    geometry: LightFieldGeometry | None = None,
    **scene_kwargs: Any,
) -> LightField:
    """A built-in analytic light field, sampled at integer ``s`` and rounded to uint8.

    Parameters
    ----------
    scene : {"planes"}
        The analytic scene (see :class:`PlanesScene`).
    n_views, height, width : int
        Shape; the default is the paper's 128 × 512 × 512 (32 MiB).
    geometry : LightFieldGeometry, optional
        Default: :class:`LightFieldGeometry` for this shape with a 0.3 m wide view.
    """
    if scene != "planes":
        raise RendererInputError(f"unknown synthetic scene {scene!r}; built in: planes")
    if geometry is None:
        geometry = LightFieldGeometry(n_views=n_views, width_px=width, height_px=height,
                                      pixel_pitch_m=0.3 / width)
    fn = PlanesScene(geometry, **scene_kwargs)
    data = np.empty((geometry.n_views, geometry.height_px, geometry.width_px), dtype=np.uint8)
    x = np.arange(geometry.width_px)[None, :]
    y = np.arange(geometry.height_px)[:, None]
    for k in range(geometry.n_views):
        data[k] = np.rint(fn(np.float64(k), x, y)).astype(np.uint8)
    return LightField(data, geometry, scene=fn, name=f"synthetic:{scene}")
