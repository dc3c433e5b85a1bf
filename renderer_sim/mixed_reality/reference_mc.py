r"""The reference for lighting from the camera: the environment integrated by Monte Carlo.

What :mod:`~renderer_sim.mixed_reality.camera_lighting` approximates with K directional
lights, this module computes by integrating the same environment over each surface point's
hemisphere, in its own code: the reference ray tracer's hits and normals, the reference's
environment (its own probe and camera lookups, :meth:`ReferenceTracer._environment`, the
reflections' environment), a shadow ray along every sample direction, and the Blinn-Phong
terms of :mod:`~renderer_sim.mixed_reality.reference` read as a BRDF,

.. math:: L_o = \frac{1}{\pi} \int_{n\cdot\omega > 0} L(\omega)\, V(\omega)
          \left(k_d\, n\cdot\omega + k_s (n\cdot h)^s\right) d\omega,

which is what a directional light of ``colour * intensity`` :math:`= L\,\Delta\omega/\pi`
from each solid angle adds. The samples are ``n_samples`` stratified directions over the
sphere (a Fibonacci lattice under a seeded random rotation), the same for every pixel, each
of weight :math:`4\pi / N`. The scene's own lights and its ambient term come from
:meth:`ReferenceTracer.shade`. Materials must be Blinn-Phong, matte (no reflectivity) and
without normal or albedo maps: what the estimate is measured on.
"""

from __future__ import annotations

import math

import numpy as np

from renderer_sim._errors import RendererInputError
from renderer_sim.mixed_reality.camera import CameraFeed, open_camera
from renderer_sim.mixed_reality.hpo import HPODisplay
from renderer_sim.mixed_reality.raytrace import module_rays
from renderer_sim.mixed_reality.reference import ReferenceTracer, _probe
from renderer_sim.mixed_reality.scene import MRScene

__all__ = ["MonteCarloEnvironment", "sphere_samples"]


def sphere_samples(n: int, seed: int = 0) -> np.ndarray:
    """``n`` unit directions (n, 3) evenly spread over the sphere: a Fibonacci lattice,
    turned by a random rotation drawn from ``seed``."""
    i = np.arange(n) + 0.5
    z = 1.0 - 2.0 * i / n
    phi = i * math.pi * (3.0 - math.sqrt(5.0))
    r = np.sqrt(np.maximum(0.0, 1.0 - z * z))
    pts = np.stack([r * np.cos(phi), r * np.sin(phi), z], axis=1)
    q, rr = np.linalg.qr(np.random.default_rng(seed).normal(size=(3, 3)))
    q = q * np.sign(np.diag(rr))
    return pts @ q.T


class MonteCarloEnvironment:
    """The scene lit by its own lights, its ambient term and the environment (probe or
    background, and the camera), the last integrated by Monte Carlo (see the module notes).

    Parameters
    ----------
    scene : MRScene
    display : HPODisplay
    n_samples : int
    seed : int
    camera : CameraFeed, optional
        Default: the scene's camera source (``synthetic`` where it names none).
    """

    def __init__(self, scene: MRScene, display: HPODisplay, *, n_samples: int = 1024,
                 seed: int = 0, camera: CameraFeed | None = None):
        for o in scene.objects:
            m = o.material
            if m.brdf != "blinn-phong" or m.reflectivity > 0 or m.normal_map or m.albedo_map:
                raise RendererInputError(
                    f"scene {scene.name!r}: material {m.name!r}: the Monte Carlo reference "
                    f"takes matte Blinn-Phong materials without maps")
        self.tracer = ReferenceTracer(scene, display)
        sc = self.tracer.scene
        self.env = _probe(sc.environment.probe) if sc.environment.probe is not None else None
        self.samples = sphere_samples(n_samples, seed)
        self.feed = camera if camera is not None else open_camera(sc.camera.source or
                                                                  "synthetic")
        self._own_feed = camera is None

    def close(self) -> None:
        if self._own_feed:
            self.feed.close()
        self.tracer.close()

    def radiance(self, frame: np.ndarray | None) -> np.ndarray:
        """The environment's radiance along every sample direction (N, 3)."""
        tr = self.tracer
        saved = tr.env
        tr.env = self.env
        try:
            return tr._environment(self.samples, frame)
        finally:
            tr.env = saved

    def environment_term(self, origins: np.ndarray, dirs: np.ndarray,
                         frame: np.ndarray | None) -> np.ndarray:
        """The environment's light reflected along rays (R, 3): linear RGB (R, 3), 0 where
        a ray meets nothing."""
        tr = self.tracer
        o = np.asarray(origins, dtype=np.float64).reshape(-1, 3)
        d = np.asarray(dirs, dtype=np.float64).reshape(-1, 3)
        t, tri, bu, bv = tr._hits(o, d, np.full(o.shape[0], np.inf), tr.all_on, False)
        out = np.zeros((o.shape[0], 3))
        hit = tri >= 0
        if not hit.any():
            return out
        j = tri[hit]
        w = np.column_stack([1 - bu[hit] - bv[hit], bu[hit], bv[hit]])[..., None]
        p = o[hit] + t[hit, None] * d[hit]
        n = (tr.tri_n[j] * w).sum(axis=1)
        n /= np.linalg.norm(n, axis=1, keepdims=True)
        n[np.einsum("ij,ij->i", tr.fn[j], d[hit]) > 0] *= -1
        v = o[hit] - p
        v /= np.linalg.norm(v, axis=1, keepdims=True)
        mats = [ob.material for ob in tr.scene.objects]
        objs = tr.obj_of[j]
        kd = np.array([m.albedo for m in mats])[objs]
        ks = np.array([m.specular for m in mats])[objs]
        shin = np.array([m.shininess for m in mats])[objs]
        rad = self.radiance(frame)
        acc = np.zeros((p.shape[0], 3))
        eps = 1e-6 * tr.scene.screen_w_m
        weight = 4.0 / self.samples.shape[0]  # (4 pi / N) / pi
        for s, ls in zip(self.samples, rad, strict=True):
            ndl = n @ s
            up = ndl > 0
            if not up.any():
                continue
            so = p[up] + n[up] * eps
            _, st, _, _ = tr._hits(so, np.broadcast_to(s, so.shape), np.full(so.shape[0],
                                                                              np.inf),
                                   tr.casters, True)
            lit = np.flatnonzero(up)[st < 0]
            if lit.size == 0:
                continue
            h = v[lit] + s
            h /= np.maximum(np.linalg.norm(h, axis=1, keepdims=True), 1e-300)
            with np.errstate(under="ignore"):
                spec = ks[lit] * np.maximum(np.einsum("ij,ij->i", n[lit], h), 0.0) ** shin[lit]
            acc[lit] += (kd[lit] * ndl[lit, None] + spec[:, None]) * ls
        out[hit] = acc * weight
        return out

    def module_image(self, display: HPODisplay, module: int, t_s: float = 0.0) -> np.ndarray:
        """One module's reference image (H, W, 3) uint8 sRGB, row 0 at the top."""
        o, d = module_rays(display, module)
        o, d = o.reshape(-1, 3), d.reshape(-1, 3)
        frame = self.feed.frame(t_s)
        lin = self.tracer.shade(o, d, t_s) + self.environment_term(o, d, frame)
        return self.tracer.encode(lin).reshape(display.module_h, display.module_w, 3)
