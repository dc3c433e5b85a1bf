r"""Several cameras, blended into one environment map (seed 000's direction-selective ambient
capture; issue 17).

One camera at the display sees the room in front of it (:mod:`~renderer_sim.mixed_reality.camera`).
A rig of N cameras, each with its own viewing direction, up vector and field of view,
captures more of the room: :class:`CameraRig` resamples every camera's frame into one cube
map (GL's face layout, :mod:`~renderer_sim.mixed_reality.environment`) in linear light, and
the renderer looks reflections up in it by direction instead of projecting into one image.

Each camera ``k`` looks along ``f_k`` with ``up_k``; its image's horizontal axis is
``L_k = normalize(up_k × f_k)`` (for the display's own camera, ``f = +z``, ``up = +y``, this
is world +x, which :func:`~renderer_sim.mixed_reality.camera.camera_uv` puts on the image's
left) and its vertical axis ``U_k = f_k × L_k``. A world direction ``r`` is, to camera k,
``(r·L_k, r·U_k, r·f_k)``, and :func:`~renderer_sim.mixed_reality.camera.camera_uv` gives
where it lands in that camera's frame and its weight ``w_k`` (fading out at the image border
and behind the camera). Every cube texel then holds

.. math::

    c(r) = \frac{\sum_k w_k(r)\, \mathrm{lin}(I_k(u_k, v_k))}{\sum_k w_k(r)}, \qquad
    \alpha(r) = \min\Big(1, \sum_k w_k(r)\Big),

the frames decoded from sRGB (IEC 61966-2-1) before they are filtered (bilinear, clamp to
edge). ``alpha`` is the camera's weight in the reflection, as ``w`` is for one camera. With
one camera a scene keeps today's exact pinhole lookup; the rig is for two or more.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from renderer_sim._errors import RendererInputError
from renderer_sim.mixed_reality.camera import CameraFeed, camera_uv
from renderer_sim.mixed_reality.colour import srgb_decode
from renderer_sim.mixed_reality.environment import face_directions

__all__ = ["CameraRig", "RigCamera", "camera_axes"]


@dataclass(frozen=True)
class RigCamera:
    """One camera of a rig: its feed spec (``open_camera``'s), where it looks, its up
    vector and horizontal field of view."""

    source: str
    direction: tuple[float, float, float] = (0.0, 0.0, 1.0)
    up: tuple[float, float, float] = (0.0, 1.0, 0.0)
    fov_deg: float = 60.0

    def __post_init__(self) -> None:
        camera_axes(self.direction, self.up)  # raises for a bad pair
        if not 0.0 < float(self.fov_deg) < 180.0:
            raise RendererInputError(f"a rig camera's fov_deg must be in (0, 180), got "
                                     f"{self.fov_deg!r}")


def camera_axes(direction: Sequence[float], up: Sequence[float]
                ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """``(L, U, f)``: the camera's image-horizontal, image-vertical and viewing axes (module
    notes), orthonormal. Raises for a zero or non-finite vector or ``up`` along ``direction``."""
    f = np.asarray(direction, dtype=np.float64)
    u = np.asarray(up, dtype=np.float64)
    for name, v in (("direction", f), ("up", u)):
        if v.shape != (3,) or not np.isfinite(v).all() or not np.linalg.norm(v) > 0:
            raise RendererInputError(f"a rig camera's {name} must be 3 finite numbers, not "
                                     f"all 0; got {list(np.ravel(v))}")
    f = f / np.linalg.norm(f)
    left = np.cross(u, f)
    n = float(np.linalg.norm(left))
    if n < 1e-6 * float(np.linalg.norm(u)):
        raise RendererInputError(f"a rig camera's up {list(u)} must not be along its direction "
                                 f"{list(f)}")
    left /= n
    return left, np.cross(f, left), f


def _bilinear(img: np.ndarray, u: np.ndarray, v: np.ndarray) -> np.ndarray:
    """GL LINEAR with clamp-to-edge on a float (H, W, 3) image, row 0 at the top (v = 1)."""
    h, w = img.shape[:2]
    x = np.clip(u * w - 0.5, 0.0, w - 1.0)
    y = np.clip(v * h - 0.5, 0.0, h - 1.0)  # from the bottom row
    x0 = np.minimum(np.floor(x).astype(np.int64), max(w - 2, 0))
    y0 = np.minimum(np.floor(y).astype(np.int64), max(h - 2, 0))
    x1, y1 = np.minimum(x0 + 1, w - 1), np.minimum(y0 + 1, h - 1)
    fx, fy = (x - x0)[..., None], (y - y0)[..., None]
    rows = h - 1 - np.stack([y0, y1])  # bottom-up texel rows to top-down image rows
    a = img[rows[0], x0] * (1 - fx) + img[rows[0], x1] * fx
    b = img[rows[1], x0] * (1 - fx) + img[rows[1], x1] * fx
    return a * (1 - fy) + b * fy


class CameraRig:
    """N cameras blended into one cube map per frame (module notes).

    Parameters
    ----------
    cameras : sequence of (CameraFeed, RigCamera)
        The feeds (opened by the caller, who closes them) and their placement.
    size : int
        The cube map's face size, texels (default 128).
    """

    def __init__(self, cameras: Sequence[tuple[CameraFeed, RigCamera]], size: int = 128):
        if len(cameras) < 1:
            raise RendererInputError("a camera rig needs at least one camera")
        if not (isinstance(size, int) and 4 <= size <= 2048):
            raise RendererInputError(f"a camera rig's cube size must be an integer in "
                                     f"[4, 2048], got {size!r}")
        self.cameras = list(cameras)
        self.size = size
        dirs = face_directions(size)  # (6, N, N, 3) texel-centre directions
        self._dirs = dirs / np.linalg.norm(dirs, axis=-1, keepdims=True)
        self._axes = [camera_axes(c.direction, c.up) for _, c in self.cameras]
        self._cache: tuple[float, np.ndarray] | None = None

    @property
    def n_cameras(self) -> int:
        return len(self.cameras)

    def frame(self, t_s: float) -> np.ndarray:
        """``(6, N, N, 4)`` float32: linear RGB blended over the cameras and their weight
        ``alpha`` (module notes), for the feeds' frames at ``t_s``."""
        if not math.isfinite(t_s):
            raise RendererInputError(f"t_s must be finite, got {t_s!r}")
        if self._cache is not None and self._cache[0] == t_s:
            return self._cache[1]
        acc = np.zeros(self._dirs.shape[:-1] + (3,))
        wsum = np.zeros(self._dirs.shape[:-1])
        for (feed, cam), (left, up, f) in zip(self.cameras, self._axes, strict=True):
            img = np.asarray(feed.frame(t_s))
            h, w = img.shape[:2]
            local = np.stack([self._dirs @ left, self._dirs @ up, self._dirs @ f], axis=-1)
            u, v, wk = camera_uv(local, cam.fov_deg, w / h)
            seen = wk > 0
            if not seen.any():
                continue
            lin = srgb_decode(img)
            acc[seen] += wk[seen, None] * _bilinear(lin, u[seen], v[seen])
            wsum += wk
        out = np.zeros(self._dirs.shape[:-1] + (4,), dtype=np.float32)
        some = wsum > 0
        out[some, :3] = acc[some] / wsum[some, None]
        out[..., 3] = np.minimum(wsum, 1.0)
        self._cache = (t_s, out)
        return out
