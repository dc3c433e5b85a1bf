r"""Lighting from the camera image: the reflection map split into K directional lights.

The camera-derived reflection map is the environment the scene's reflections show (the
light probe, or the background, with the camera's picture mixed in where it sees, as the
shader's ``environment()`` does), baked here into a latitude-longitude map
(:func:`reflection_map`). :func:`median_cut` splits it by radiance in Debevec's way
("A Median Cut Algorithm for Light Probe Sampling", 2005): every region is cut across its
longer side (the azimuthal side measured at its mid latitude) where the energy
(luminance times solid angle) on both sides is most nearly equal, until there are K (a power
of two) regions; each becomes a directional light from its energy centroid whose colour is
the region's :math:`\sum L\,\Delta\omega / \pi` (a light's ``colour * intensity`` is what a
white Lambertian surface facing it reflects, :mod:`.brdf`).

:class:`CameraLights` does this per camera frame with temporal smoothing: the map is an
exponential moving average of the frames' maps, and each light (by its place in the cut)
of the lights' directions and colours, with weight ``1 - smoothing`` for the new one. A
still camera therefore gives the same lights frame after frame, bit for bit, and a change
converges geometrically. The brightest lights of the first frame cast shadows, as many as
the texture units left over allow (:func:`shadow_budget`).

:class:`CameraLitRenderer` is the rasteriser with these lights added to the scene's and
updated whenever the camera frame changes; the reference integrates the same environment by
Monte Carlo in its own code (:mod:`~renderer_sim.mixed_reality.reference_mc`).
"""

from __future__ import annotations

import math
from dataclasses import replace
from typing import TYPE_CHECKING, Any

import numpy as np

from renderer_sim._errors import RendererInputError
from renderer_sim.mixed_reality.camera import CameraFeed, camera_uv, open_camera
from renderer_sim.mixed_reality.camera_rig import CameraRig, open_rig
from renderer_sim.mixed_reality.colour import srgb_decode
from renderer_sim.mixed_reality.environment import get_probe, sample_cube
from renderer_sim.mixed_reality.raster import Renderer
from renderer_sim.mixed_reality.scene import Light, MRScene
from renderer_sim.mixed_reality.units import max_texture_units

if TYPE_CHECKING:
    import moderngl

    from renderer_sim.mixed_reality.hpo import HPODisplay

__all__ = ["CameraLights", "CameraLitRenderer", "latlong_directions", "median_cut",
           "reflection_map", "shadow_budget"]

#: The map's width (azimuth); its height is half of it.
MAP_W = 64
_LUMA = np.array([0.2126, 0.7152, 0.0722])


def latlong_directions(w: int, ss: int = 1) -> tuple[np.ndarray, np.ndarray]:
    """``(directions (h, w, ss*ss, 3), solid angles (h, w))`` of a ``w`` x ``w/2``
    latitude-longitude map, ``ss`` x ``ss`` sub-samples per texel: row 0 at +y (up), the
    polar angle from +y, azimuth 0 along +z (towards the viewers) turning to +x."""
    h = w // 2
    sub = (np.arange(ss) + 0.5) / ss
    th = (np.arange(h)[:, None] + sub[None, :]).reshape(-1) * (math.pi / h)
    ph = (np.arange(w)[:, None] + sub[None, :]).reshape(-1) * (2 * math.pi / w)
    t, p = np.meshgrid(th, ph, indexing="ij")
    d = np.stack([np.sin(t) * np.sin(p), np.cos(t), np.sin(t) * np.cos(p)], axis=-1)
    d = d.reshape(h, ss, w, ss, 3).transpose(0, 2, 1, 3, 4).reshape(h, w, ss * ss, 3)
    edges = np.arange(h + 1) * (math.pi / h)
    dom = (np.cos(edges[:-1]) - np.cos(edges[1:]))[:, None] * np.full(w, 2 * math.pi / w)
    return d, dom


def reflection_map(scene: MRScene, frame: np.ndarray | None, w: int = MAP_W,
                   probe: np.ndarray | None = None, ss: int = 4) -> np.ndarray:
    """The environment the scene's reflections show, (w/2, w, 3) linear RGB: the probe
    (``probe``: its cube faces, default the scene's) times its intensity, or the
    background, with the camera ``frame`` (H, W, 3 uint8 sRGB, row 0 at the top; or a camera
    rig's (6, N, N, 4) cube map, :mod:`~.camera_rig`; None: no camera) mixed in by
    ``camera.mix`` where it sees (:func:`~.camera.camera_uv`), the average of ``ss`` x ``ss``
    sub-samples per texel."""
    d, _ = latlong_directions(w, ss)
    flat = d.reshape(-1, 3)
    if scene.environment.probe is not None:
        faces = get_probe(scene.environment.probe) if probe is None else probe
        e = sample_cube(faces, flat) * scene.environment.intensity
    else:
        e = np.broadcast_to(np.asarray(scene.background, dtype=np.float64), flat.shape)
    if frame is not None and np.ndim(frame) == 4:  # several cameras: their cube map
        ce = sample_cube(frame, flat)  # linear RGB and the rig's weight (camera_rig)
        a = (ce[:, 3] * scene.camera.mix)[:, None]
        e = e * (1 - a) + ce[:, :3] * scene.camera.gain * a
    elif frame is not None:
        img = srgb_decode(np.asarray(frame, dtype=np.float64) / 255.0)
        fh, fw = img.shape[:2]
        u, v, wt = camera_uv(flat, scene.camera.fov_deg, fw / fh)
        col = np.clip((u * fw).astype(np.int64), 0, fw - 1)
        row = np.clip(((1.0 - v) * fh).astype(np.int64), 0, fh - 1)  # row 0 at the top
        a = (wt * scene.camera.mix)[:, None]
        e = e * (1 - a) + img[row, col] * scene.camera.gain * a
    return np.asarray(e, dtype=np.float64).reshape(d.shape[:3] + (3,)).mean(axis=2)


def median_cut(env: np.ndarray, k: int) -> tuple[np.ndarray, np.ndarray]:
    """Debevec's median cut of a latitude-longitude map (h, w, 3) into ``k`` regions (a
    power of two): ``(directions (k, 3) unit, colours (k, 3) = sum L d omega / pi)``, in
    the order of the cut (the same place in the cut, the same index)."""
    if k < 1 or k & (k - 1) or k > 1024:
        raise RendererInputError(f"camera lights: K must be a power of two from 1 to 1024, "
                                 f"got {k}")
    h, w = env.shape[:2]
    dirs, dom = latlong_directions(w)
    dirs = dirs[:, :, 0]
    rad = env * dom[..., None]  # radiance times solid angle
    energy = rad @ _LUMA
    regions = [(0, h, 0, w)]
    while len(regions) < k:
        nxt = []
        for r0, r1, c0, c1 in regions:
            nxt.extend(_split(energy, r0, r1, c0, c1, h))
        regions = nxt
    out_d = np.zeros((k, 3))
    out_c = np.zeros((k, 3))
    for i, (r0, r1, c0, c1) in enumerate(regions):
        e = energy[r0:r1, c0:c1]
        dd = dirs[r0:r1, c0:c1]
        tot = float(e.sum())
        cen = (dd * e[..., None]).sum(axis=(0, 1)) if tot > 0 else dd.mean(axis=(0, 1))
        norm = np.linalg.norm(cen)
        out_d[i] = cen / norm if norm > 1e-300 else dd.reshape(-1, 3)[0]
        out_c[i] = rad[r0:r1, c0:c1].sum(axis=(0, 1)) / math.pi
    return out_d, out_c


def _split(energy: np.ndarray, r0: int, r1: int, c0: int, c1: int,
           h: int) -> list[tuple[int, int, int, int]]:
    """A region cut in two across its longer side at the energy median (a single texel is
    kept whole and an empty region stands beside it)."""
    mid_lat = math.sin((r0 + r1) / 2 * math.pi / h)
    along_rows = (r1 - r0) >= (c1 - c0) * mid_lat * 2  # width in radians: 2 pi / w per col
    if (r1 - r0 < 2) and (c1 - c0 < 2):
        return [(r0, r1, c0, c1), (r0, r0, c0, c1)]
    if r1 - r0 < 2:
        along_rows = False
    elif c1 - c0 < 2:
        along_rows = True
    sub = energy[r0:r1, c0:c1]
    prof = sub.sum(axis=1) if along_rows else sub.sum(axis=0)
    cum = np.cumsum(prof)
    n = len(prof)
    cut = int(np.searchsorted(cum, cum[-1] / 2)) + 1 if cum[-1] > 0 else n // 2
    cut = min(max(cut, 1), n - 1)
    if along_rows:
        return [(r0, r0 + cut, c0, c1), (r0 + cut, r1, c0, c1)]
    return [(r0, r1, c0, c0 + cut), (r0, r1, c0 + cut, c1)]


def shadow_budget(ctx_info: Any, scene: MRScene) -> int:
    """How many shadow maps the estimated lights may have: the GL's fragment texture units
    less every other unit a surface program may sample (ray table, probe, camera, normal
    and albedo maps) and the scene's own shadow maps."""
    own = sum(lt.n_shadow_maps for lt in scene.lights)
    return max(0, max_texture_units(ctx_info) - 5 - own)


class CameraLights:
    """K directional lights from the camera frames, smoothed in time (see the module notes).

    Parameters
    ----------
    scene : MRScene
    k : int
        A power of two.
    smoothing : float
        In [0, 1): the weight of the past in each update (0: no smoothing).
    n_shadows : int
        How many of the lights cast shadows: the brightest of the first update's.
    """

    def __init__(self, scene: MRScene, k: int, *, smoothing: float = 0.5, n_shadows: int = 0,
                 map_w: int = MAP_W):
        if not 0.0 <= smoothing < 1.0:
            raise RendererInputError(f"camera lights: smoothing must be in [0, 1), got "
                                     f"{smoothing!r}")
        if k < 1 or k & (k - 1) or k > 1024:
            raise RendererInputError(f"camera lights: K must be a power of two from 1 to "
                                     f"1024, got {k}")
        self.scene, self.k, self.smoothing, self.map_w = scene, k, smoothing, map_w
        self.n_shadows = min(max(0, n_shadows), k)
        self._probe = get_probe(scene.environment.probe) \
            if scene.environment.probe is not None else None
        self.map: np.ndarray | None = None
        self.dirs: np.ndarray | None = None
        self.colours: np.ndarray | None = None
        self.shadowed: np.ndarray | None = None

    def update(self, frame: np.ndarray | None) -> tuple[Light, ...]:
        """The lights after a new camera frame (H, W, 3 uint8; None: no camera)."""
        m = reflection_map(self.scene, frame, self.map_w, self._probe)
        a = 1.0 - self.smoothing
        self.map = m if self.map is None else self.map + a * (m - self.map)
        d, c = median_cut(self.map, self.k)
        if self.dirs is None or self.colours is None:
            self.dirs, self.colours = d, c
            order = np.argsort(-(c @ _LUMA), kind="stable")
            self.shadowed = np.zeros(self.k, dtype=bool)
            self.shadowed[order[:self.n_shadows]] = True
        else:
            # the average of unit vectors, normalised only on the way out (lights()): a
            # still camera leaves the state, and so the lights, exactly as they were
            self.dirs = self.dirs + a * (d - self.dirs)
            self.colours = self.colours + a * (c - self.colours)
        return self.lights()

    def lights(self) -> tuple[Light, ...]:
        """The current lights: directional, travelling away from their directions."""
        assert self.dirs is not None
        assert self.colours is not None
        assert self.shadowed is not None
        out = []
        norm = np.linalg.norm(self.dirs, axis=1, keepdims=True)
        # opposite unit vectors averaged to nothing: such a light shines straight down
        dirs = np.where(norm > 1e-9, self.dirs / np.maximum(norm, 1e-300), [0.0, 1.0, 0.0])
        for dv, cv, sh in zip(dirs, self.colours, self.shadowed, strict=True):
            peak = float(cv.max())
            col = (float(cv[0]) / peak, float(cv[1]) / peak, float(cv[2]) / peak) \
                if peak > 0 else (0.0, 0.0, 0.0)
            out.append(Light(type="directional",
                             direction=(-float(dv[0]), -float(dv[1]), -float(dv[2])),
                             colour=col, intensity=peak, shadows=bool(sh)))
        return tuple(out)


class CameraLitRenderer(Renderer):
    """The rasteriser with K lights from the camera (:class:`CameraLights`) beside the
    scene's own, updated whenever the camera frame changes (once per ``t_s``).

    Parameters
    ----------
    scene, display, ctx, camera : as :class:`~.raster.Renderer`
    k : int
        The number of lights (a power of two).
    smoothing : float
    shadows : int, optional
        How many estimated lights cast shadows; default as many as the texture units allow
        (:func:`shadow_budget`); more than that is refused in one line.
    """

    def __init__(self, scene: MRScene, display: HPODisplay, *, k: int,
                 ctx: moderngl.Context | None = None, camera: CameraFeed | None = None,
                 smoothing: float = 0.5, shadows: int | None = None, **kw: Any):
        from renderer_sim.mixed_reality.gl import create_context

        own_ctx = ctx is None
        ctx = ctx or create_context()
        budget = shadow_budget(ctx.info, scene)
        if shadows is not None and shadows > budget:
            raise RendererInputError(f"camera lights: shadows={shadows} needs {shadows} "
                                     f"texture units, this OpenGL leaves {budget} "
                                     f"(GL_MAX_TEXTURE_IMAGE_UNITS); give fewer lights shadows")
        n_sh = min(k, budget) if shadows is None else shadows
        self.camera_lights = CameraLights(scene, k, smoothing=smoothing, n_shadows=n_sh)
        self._light_feed: CameraFeed | CameraRig = camera or (
            open_rig(scene.camera.rig) if scene.camera.rig
            else open_camera(scene.camera.source or "synthetic"))
        self._own_light_feed = camera is None
        self._light_t: float | None = 0.0
        #: Seconds of the last light update (the map, the cut and the smoothing).
        self.update_s = 0.0
        self.n_own_lights = len(scene.lights)
        est = self._estimate(0.0)
        try:
            super().__init__(replace(scene, lights=scene.lights + est), display, ctx=ctx,
                             camera=camera, **kw)
        except BaseException:
            if own_ctx:
                ctx.release()
            raise
        self._own_ctx = own_ctx

    def _estimate(self, t_s: float) -> tuple[Light, ...]:
        import time

        t0 = time.perf_counter()
        lights = self.camera_lights.update(self._light_feed.frame(t_s))
        self.update_s = time.perf_counter() - t0
        return lights

    def update_lights(self, t_s: float) -> None:
        """Estimate the lights from the camera frame at ``t_s`` (once per ``t_s``)."""
        if self._light_t == t_s:
            return
        self._light_t = t_s
        est = self._estimate(t_s)
        self.set_lights(self.scene.lights[:self.n_own_lights] + est)

    def render_module(self, module: int, t_s: float = 0.0) -> np.ndarray:
        self.update_lights(t_s)
        return super().render_module(module, t_s)

    def release(self) -> None:
        if getattr(self, "_own_light_feed", False):
            self._light_feed.close()
            self._own_light_feed = False
        super().release()


def renderer_for(scene: MRScene, display: HPODisplay, **kw: Any) -> Renderer:
    """The renderer a scene asks for: :class:`CameraLitRenderer` where its ``[camera]``
    has ``lights = K`` (with ``light_smoothing`` and ``light_shadows``), else the plain
    :class:`~.raster.Renderer`; ``kw`` as theirs."""
    cam = scene.camera
    if cam.lights:
        return CameraLitRenderer(scene, display, k=cam.lights, smoothing=cam.light_smoothing,
                                 shadows=cam.light_shadows, **kw)
    return Renderer(scene, display, **kw)
