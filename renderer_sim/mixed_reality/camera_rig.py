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
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np

from renderer_sim._errors import RendererInputError
from renderer_sim.mixed_reality.camera import CameraFeed, camera_uv
from renderer_sim.mixed_reality.colour import srgb_decode
from renderer_sim.mixed_reality.environment import face_directions

__all__ = ["RIG_KEYS", "CameraRig", "RigCamera", "camera_axes", "open_rig", "parse_rig"]

#: The keys of one ``[[cameras]]`` table of a scene file.
RIG_KEYS = {"source", "direction", "up", "fov_deg"}
#: The rig's default cube-map face size, texels.
RIG_SIZE = 256


@dataclass(frozen=True)
class RigCamera:
    """One camera of a rig: its feed spec (``open_camera``'s), where it looks, its up
    vector and horizontal field of view."""

    source: str
    direction: tuple[float, float, float] = (0.0, 0.0, 1.0)
    up: tuple[float, float, float] = (0.0, 1.0, 0.0)
    fov_deg: float = 70.0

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
                                     f"all 0; got {[float(x) for x in np.ravel(v)]}")
    f = f / np.linalg.norm(f)
    left = np.cross(u, f)
    n = float(np.linalg.norm(left))
    if n < 1e-6 * float(np.linalg.norm(u)):
        raise RendererInputError(f"a rig camera's up {[float(x) for x in u]} must not be along "
                                 f"its direction {[float(x) for x in f]}")
    left /= n
    return left, np.cross(f, left), f


def _taps(u: np.ndarray, v: np.ndarray, h: int, w: int) -> tuple[np.ndarray, np.ndarray]:
    """GL LINEAR with clamp-to-edge on an (H, W) picture, row 0 at the top (v = 1): the four
    texels' flat indices (4, n) and weights (4, n) at each (u, v)."""
    x = np.clip(u * w - 0.5, 0.0, w - 1.0)
    y = np.clip(v * h - 0.5, 0.0, h - 1.0)  # from the bottom row
    x0 = np.minimum(np.floor(x).astype(np.int64), max(w - 2, 0))
    y0 = np.minimum(np.floor(y).astype(np.int64), max(h - 2, 0))
    x1, y1 = np.minimum(x0 + 1, w - 1), np.minimum(y0 + 1, h - 1)
    fx, fy = x - x0, y - y0
    r0, r1 = h - 1 - y0, h - 1 - y1  # bottom-up texel rows to top-down picture rows
    idx = np.stack([r0 * w + x0, r0 * w + x1, r1 * w + x0, r1 * w + x1])
    wts = np.stack([(1 - fx) * (1 - fy), fx * (1 - fy), (1 - fx) * fy, fx * fy])
    return idx, wts


class CameraRig:
    """N cameras blended into one cube map per frame (module notes).

    Parameters
    ----------
    cameras : sequence of (CameraFeed, RigCamera)
        The feeds (opened by the caller, who closes them) and their placement.
    size : int
        The cube map's face size, texels (default :data:`RIG_SIZE`).
    own : bool
        Close the feeds in :meth:`close` (they were opened for the rig: :func:`open_rig`).
    """

    def __init__(self, cameras: Sequence[tuple[CameraFeed, RigCamera]],
                 size: int = RIG_SIZE, *, own: bool = False):
        if len(cameras) < 1:
            raise RendererInputError("a camera rig needs at least one camera")
        if not (isinstance(size, int) and 4 <= size <= 2048):
            raise RendererInputError(f"a camera rig's cube size must be an integer in "
                                     f"[4, 2048], got {size!r}")
        self.cameras = list(cameras)
        self.size = size
        self._own = own
        #: What the rig is, for messages and manifests.
        self.name = "rig:" + "+".join(f.name for f, _ in self.cameras)
        dirs = face_directions(size)  # (6, N, N, 3) texel-centre directions
        self._dirs = dirs / np.linalg.norm(dirs, axis=-1, keepdims=True)
        self._axes = [camera_axes(c.direction, c.up) for _, c in self.cameras]
        self._cache: tuple[float, np.ndarray] | None = None
        self._plans: dict[tuple[int, int, int],
                          tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]] = {}

    @property
    def n_cameras(self) -> int:
        return len(self.cameras)

    @property
    def width(self) -> int:  # the texture the renderer makes of it (a cube face)
        return self.size

    @property
    def height(self) -> int:
        return self.size

    def upload(self, ctx: Any, tex: Any, t_s: float) -> Any:
        """The cube map of :meth:`frame` in GL (RGBA float, LINEAR): ``tex`` written again,
        or a new texture where ``tex`` is None. Returns the texture."""
        cube = np.ascontiguousarray(self.frame(t_s), dtype="f4")
        if tex is None:
            tex = ctx.texture_cube((self.size, self.size), 4, None, dtype="f4")
            tex.filter = (ctx.LINEAR, ctx.LINEAR)
        for face in range(6):
            tex.write(face, cube[face].tobytes())
        return tex

    def close(self) -> None:
        """Close the feeds where the rig opened them; safe to call twice."""
        if self._own:
            for feed, _ in self.cameras:
                feed.close()
            self._own = False

    def __enter__(self) -> CameraRig:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    def _plan(self, k: int, h: int, w: int) -> tuple[np.ndarray, np.ndarray, np.ndarray,
                                                      np.ndarray]:
        """Camera k's part of the cube for (h, w) frames, made once: the texels it sees, its
        weight there, and the picture's four taps (the geometry does not change)."""
        key = (k, h, w)
        plan = self._plans.get(key)
        if plan is None:
            left, up, f = self._axes[k]
            local = np.stack([self._dirs @ left, self._dirs @ up, self._dirs @ f], axis=-1)
            u, v, wk = camera_uv(local, self.cameras[k][1].fov_deg, w / h)
            seen = np.flatnonzero(wk.ravel() > 0)
            idx, wts = _taps(u.ravel()[seen], v.ravel()[seen], h, w)
            plan = (seen, wk.ravel()[seen], idx, wts)
            self._plans[key] = plan
        return plan

    def frame(self, t_s: float) -> np.ndarray:
        """``(6, N, N, 4)`` float32: linear RGB blended over the cameras and their weight
        ``alpha`` (module notes), for the feeds' frames at ``t_s``."""
        if not math.isfinite(t_s):
            raise RendererInputError(f"t_s must be finite, got {t_s!r}")
        if self._cache is not None and self._cache[0] == t_s:
            return self._cache[1]
        n = self._dirs[..., 0].size
        acc = np.zeros((n, 3))
        wsum = np.zeros(n)
        for k, (feed, _cam) in enumerate(self.cameras):
            img = np.asarray(feed.frame(t_s))
            h, w = img.shape[:2]
            seen, wk, idx, wts = self._plan(k, h, w)
            if not seen.size:
                continue
            lin = srgb_decode(img).reshape(-1, 3)
            col = (lin[idx] * wts[..., None]).sum(axis=0)
            acc[seen] += wk[:, None] * col
            wsum[seen] += wk
        out = np.zeros((n, 4), dtype=np.float32)
        some = wsum > 0
        out[some, :3] = acc[some] / wsum[some, None]
        out[:, 3] = np.minimum(wsum, 1.0)
        cube = out.reshape(self._dirs.shape[:-1] + (4,))
        self._cache = (t_s, cube)
        return cube


def parse_rig(items: Any, err: Callable[[str, str], Exception],
              vec3: Callable[..., tuple[float, float, float]],
              number: Callable[..., float], string: Callable[[Any, str], str],
              table: Callable[[Any, str, set[str]], dict]) -> tuple[RigCamera, ...]:
    """A scene file's ``[[cameras]]`` (a list of tables of :data:`RIG_KEYS`), checked with
    the scene parser's helpers so that every message names the file and the key
    (``cameras[2].up``)."""
    if not isinstance(items, list) or not items:
        raise err("cameras", "must be a non-empty array of tables ([[cameras]])")
    out = []
    for i, item in enumerate(items):
        w = f"cameras[{i}]"
        e = table(item, w, RIG_KEYS)
        if "source" not in e:
            raise err(w, "needs a source (synthetic, video:PATH, webcam[:N])")
        kw: dict[str, Any] = {"source": string(e["source"], f"{w}.source")}
        if "direction" in e:
            kw["direction"] = vec3(e["direction"], f"{w}.direction", nonzero=True)
        if "up" in e:
            kw["up"] = vec3(e["up"], f"{w}.up", nonzero=True)
        if "fov_deg" in e:
            kw["fov_deg"] = number(e["fov_deg"], f"{w}.fov_deg", lo=1.0, hi=170.0)
        try:
            out.append(RigCamera(**kw))
        except RendererInputError as ex:
            raise err(w, str(ex)) from None
    return tuple(out)


def open_rig(cameras: Sequence[RigCamera], size: int = RIG_SIZE) -> CameraRig:
    """The rig of a scene's cameras, each feed opened here (and closed by the rig)."""
    from renderer_sim.mixed_reality.camera import open_camera

    feeds: list[tuple[CameraFeed, RigCamera]] = []
    try:
        for cam in cameras:
            feeds.append((open_camera(cam.source), cam))
        return CameraRig(feeds, size, own=True)
    except BaseException:
        for f, _ in feeds:
            f.close()
        raise
