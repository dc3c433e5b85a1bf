r"""The reference the rasteriser is measured against: ray tracing along the exact LUT rays,
shaded by an independent implementation.

Every module pixel's ray (:meth:`HPODisplay.ray_lut`) is intersected with the scene's
triangles as authored, before any tessellation (Möller–Trumbore in float64, compiled with
numba, objects culled by their bounding boxes). Shading follows the paper's equations, written
here and not taken from the shader: barycentric normals and texture coordinates; Blinn-Phong
(or Cook-Torrance, :mod:`.reference_brdf`) for each light with the eye at the ray's
origin (spot cones with a smoothstep between the
cone angles, :math:`1/d^2` for spot and point lights); tangent-space normal maps in the frame
:math:`(\partial P/\partial u, \partial P/\partial v, n)` of each triangle; Schlick
reflections of the environment (the probe and the camera). Every texture, probe and camera
frame is decoded, oriented and sampled by
:mod:`~renderer_sim.mixed_reality.reference_inputs`, from the file formats' and GL's
specifications; the output encoding is IEC 61966-2-1 sRGB from there too. What the
reference shares with the rasteriser is the scene description (:class:`MRScene`, fitted to
the display as the rasteriser fits it, the built-in probes' radiance, the camera feed's
frames) and the display's ray table. Shadows are exact: a shadow ray to each
shadow-casting light, where the rasteriser uses 3 x 3 PCF on 512 x 512 maps, so shadow edges
are where the two differ most apart from the linear HPO approximation itself.

The skybox (a ray that meets no object) is drawn as the scene's ``skybox_mode`` says: with
``"lookup"`` the probe along the ray's direction; with ``"geometry"`` the ray is intersected
here with the five faces of the open box that
:func:`~renderer_sim.mixed_reality.skybox.skybox_for` describes (its position is part of
the scene description; the intersection is this module's, :func:`box_faces_hit`), and the
probe is looked up from the box's projection point towards the hit.
"""

from __future__ import annotations

import math
import os

import numpy as np
from numba import njit, prange

from renderer_sim.mixed_reality.camera import CameraFeed, open_camera
from renderer_sim.mixed_reality.environment import PROBES, probe_radiance
from renderer_sim.mixed_reality.hpo import HPODisplay
from renderer_sim.mixed_reality.raytrace import module_rays
from renderer_sim.mixed_reality.reference_brdf import cook_torrance_fs
from renderer_sim.mixed_reality.reference_inputs import (
    CubeMap,
    EquirectProbe,
    builtin_normal,
    camera_lookup,
    linear_to_srgb8,
    read_picture,
    rig_lookup,
    sample_picture,
    srgb_to_linear,
)
from renderer_sim.mixed_reality.scene import NORMAL_MAPS, MRScene
from renderer_sim.mixed_reality.skybox import skybox_for

__all__ = ["ReferenceTracer", "box_faces_hit", "intersect"]


@njit(cache=True)
def _box_hit(ox, oy, oz, ix, iy, iz, lo, hi, tmax):
    t0, t1 = 0.0, tmax
    for a in range(3):
        o = ox if a == 0 else (oy if a == 1 else oz)
        inv = ix if a == 0 else (iy if a == 1 else iz)
        ta = (lo[a] - o) * inv
        tb = (hi[a] - o) * inv
        if ta > tb:
            ta, tb = tb, ta
        t0 = max(t0, ta)
        t1 = min(t1, tb)
        if t0 > t1:
            return False
    return True


@njit(parallel=True, cache=True)
def _intersect(o, d, tmax, v0, e1, e2, obj_start, obj_end, obj_lo, obj_hi, obj_on, any_hit):
    n = o.shape[0]
    t_out = np.full(n, np.inf)
    tri_out = np.full(n, -1, np.int64)
    u_out = np.zeros(n)
    v_out = np.zeros(n)
    for r in prange(n):
        ox, oy, oz = o[r, 0], o[r, 1], o[r, 2]
        dx, dy, dz = d[r, 0], d[r, 1], d[r, 2]
        ix = 1.0 / dx if dx != 0.0 else 1e300
        iy = 1.0 / dy if dy != 0.0 else 1e300
        iz = 1.0 / dz if dz != 0.0 else 1e300
        best = tmax[r]
        hit = -1
        bu = 0.0
        bv = 0.0
        for k in range(obj_start.shape[0]):
            if not obj_on[k]:
                continue
            if not _box_hit(ox, oy, oz, ix, iy, iz, obj_lo[k], obj_hi[k], best):
                continue
            for j in range(obj_start[k], obj_end[k]):
                px = dy * e2[j, 2] - dz * e2[j, 1]
                py = dz * e2[j, 0] - dx * e2[j, 2]
                pz = dx * e2[j, 1] - dy * e2[j, 0]
                det = e1[j, 0] * px + e1[j, 1] * py + e1[j, 2] * pz
                if abs(det) < 1e-300:
                    continue
                inv = 1.0 / det
                sx, sy, sz = ox - v0[j, 0], oy - v0[j, 1], oz - v0[j, 2]
                u = (sx * px + sy * py + sz * pz) * inv
                if u < 0.0 or u > 1.0:
                    continue
                qx = sy * e1[j, 2] - sz * e1[j, 1]
                qy = sz * e1[j, 0] - sx * e1[j, 2]
                qz = sx * e1[j, 1] - sy * e1[j, 0]
                v = (dx * qx + dy * qy + dz * qz) * inv
                if v < 0.0 or u + v > 1.0:
                    continue
                t = (e2[j, 0] * qx + e2[j, 1] * qy + e2[j, 2] * qz) * inv
                if t > 1e-9 and t < best:
                    best = t
                    hit = j
                    bu = u
                    bv = v
                    if any_hit:
                        break
            if any_hit and hit >= 0:
                break
        if hit >= 0:
            t_out[r] = best
            tri_out[r] = hit
            u_out[r] = bu
            v_out[r] = bv
    return t_out, tri_out, u_out, v_out


def intersect(origins: np.ndarray, dirs: np.ndarray, triangles: np.ndarray,
              tmax: np.ndarray | float = np.inf) -> tuple[np.ndarray, ...]:
    """Nearest hits of rays (R, 3) with triangles (T, 3, 3): ``(t, triangle, u, v)``, with
    ``t = inf`` and triangle -1 where a ray misses; ``u``, ``v`` are the barycentric
    weights of corners 1 and 2."""
    tri = np.ascontiguousarray(triangles, dtype=np.float64)
    o = np.ascontiguousarray(origins, dtype=np.float64).reshape(-1, 3)
    d = np.ascontiguousarray(dirs, dtype=np.float64).reshape(-1, 3)
    tm = np.broadcast_to(np.asarray(tmax, dtype=np.float64), (o.shape[0],)).copy()
    lo, hi = tri.reshape(-1, 3).min(axis=0), tri.reshape(-1, 3).max(axis=0)
    return _intersect(o, d, tm, tri[:, 0].copy(), tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0],
                      np.array([0]), np.array([tri.shape[0]]), lo[None], hi[None],
                      np.array([True]), False)


def box_faces_hit(o: np.ndarray, d: np.ndarray, lo, hi) -> tuple[np.ndarray, np.ndarray]:
    """Where rays (R, 3) first meet one of the five faces of the box ``lo``-``hi`` that is
    open at ``z = hi[2]`` (its back at ``z = lo[2]``, its four sides): ``(points (R, 3),
    hit (R,) bool)``; each face a rectangle in its plane, edges included."""
    lo = np.asarray(lo, dtype=np.float64)
    hi = np.asarray(hi, dtype=np.float64)
    best = np.full(o.shape[0], np.inf)
    faces = [(2, lo[2]), (0, lo[0]), (0, hi[0]), (1, lo[1]), (1, hi[1])]
    with np.errstate(divide="ignore", invalid="ignore"):
        for axis, plane in faces:
            t = (plane - o[:, axis]) / d[:, axis]
            p = o + t[:, None] * d
            inside = np.ones(o.shape[0], dtype=bool)
            for b in range(3):
                if b != axis:
                    inside &= (p[:, b] >= lo[b]) & (p[:, b] <= hi[b])
            ok = np.isfinite(t) & (t > 1e-12) & inside & (t < best)
            best = np.where(ok, t, best)
    hit = np.isfinite(best)
    pts = o + np.where(hit, best, 0.0)[:, None] * d
    return pts, hit


#: The face size the rasteriser bakes the built-in probes at (``get_probe``'s default).
PROBE_SIZE = 64


def _probe(spec: str):
    """The environment as a function of direction: a built-in probe baked into a cube map
    at this module's own texel directions, a ``.npy`` cube map, or a panorama."""
    if spec in PROBES:
        dirs = CubeMap.texel_directions(PROBE_SIZE)
        # float32 texels, as GL holds them
        return CubeMap(probe_radiance(spec, dirs).astype(np.float32))
    if spec.lower().endswith(".npy"):
        return CubeMap(np.load(spec, allow_pickle=False).astype(np.float32))
    return EquirectProbe(spec)


def _triangle_frames(tri: np.ndarray, uv: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Per triangle, dP/du and dP/dv: the edges e1, e2 are d1.u dP/du + d1.v dP/dv, ...
    (zero where the uvs are degenerate)."""
    e1, e2 = tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0]
    d1, d2 = uv[:, 1] - uv[:, 0], uv[:, 2] - uv[:, 0]
    det = d1[:, 0] * d2[:, 1] - d2[:, 0] * d1[:, 1]
    ok = np.abs(det) > 1e-300
    inv = np.where(ok, 1.0 / np.where(ok, det, 1.0), 0.0)[:, None]
    return (e1 * d2[:, 1:2] - e2 * d1[:, 1:2]) * inv, (e2 * d1[:, 0:1] - e1 * d2[:, 0:1]) * inv


class ReferenceTracer:
    """Ray-traces a scene with its own, independent shading (see the module notes).

    Parameters
    ----------
    scene : MRScene
        Scaled to fit ``display`` as the rasteriser scales it (:meth:`MRScene.fitted`).
    display : HPODisplay
    camera : CameraFeed, optional
        Overrides the scene's camera source (used only when a material reflects).
    """

    def __init__(self, scene: MRScene, display: HPODisplay, *, camera: CameraFeed | None = None):
        self.scene = sc = scene.fitted(display)
        tris, normals, uvs, obj_of = [], [], [], []
        starts, ends, los, his = [], [], [], []
        n = 0
        for k, obj in enumerate(sc.objects):
            m = obj.mesh
            tris.append(m.triangles())
            normals.append(m.normals[m.faces])
            uvs.append(m.uvs[m.faces])
            obj_of.append(np.full(m.n_faces, k))
            starts.append(n)
            n += m.n_faces
            ends.append(n)
            lo, hi = m.bounds()
            pad = 1e-9 * (1.0 + np.abs(hi - lo).max())
            los.append(lo - pad)
            his.append(hi + pad)
        self.tri = np.concatenate(tris)
        self.v0 = self.tri[:, 0].copy()
        self.e1 = self.tri[:, 1] - self.tri[:, 0]
        self.e2 = self.tri[:, 2] - self.tri[:, 0]
        self.fn = np.cross(self.e1, self.e2)
        self.tri_n = np.concatenate(normals)
        self.tri_uv = np.concatenate(uvs)
        self.dpdu, self.dpdv = _triangle_frames(self.tri, self.tri_uv)
        self.obj_of = np.concatenate(obj_of)
        self.starts = np.asarray(starts, dtype=np.int64)
        self.ends = np.asarray(ends, dtype=np.int64)
        self.obj_lo = np.asarray(los)
        self.obj_hi = np.asarray(his)
        self.all_on = np.ones(len(sc.objects), dtype=bool)
        self.casters = np.array([o.cast_shadows for o in sc.objects])
        self.env = None
        #: The skybox's box and projection point, for ``skybox_mode = "geometry"``.
        self.skybox = skybox_for(display.module_z_m, display.screen_w_m, display.screen_h_m,
                                 display.observer_d_m, display.observer_h_m)
        probe = sc.environment.probe  # has_probe: not None
        if probe is not None and (sc.reflective or sc.has_skybox):
            self.env = _probe(probe)
        self.feed: CameraFeed | None = None
        self._own_feed = False
        source = sc.camera.source  # uses_camera: not None, or a rig
        #: Several cameras (``[[cameras]]``): their feeds, looked up straight (rig_lookup).
        self.rig_feeds: list[CameraFeed] = []
        if sc.uses_camera and sc.camera.rig and camera is None:
            self.rig_feeds = [open_camera(c.source) for c in sc.camera.rig]
        elif sc.uses_camera and sc.camera.rig:
            source = "given"  # a camera given overrides the rig, as the renderer's does
        if sc.uses_camera and source is not None:
            if camera is None:
                camera = open_camera(source)
                self._own_feed = True
            self.feed = camera
        # file normal maps as pictures (row 0 at the top), decoded here; built-ins analytic
        self.normal_maps: dict[str, np.ndarray] = {}
        for o in sc.objects:
            nm = o.material.normal_map
            if nm and nm not in NORMAL_MAPS and nm not in self.normal_maps:
                self.normal_maps[nm] = read_picture(
                    nm if os.path.isabs(nm) else os.path.join(sc.base_dir, nm))
        # albedo maps, decoded to linear texel by texel (IEC 61966-2-1) before filtering, as
        # GL does for sRGB textures; EXR holds linear values already
        self.albedo_maps: dict[str, np.ndarray] = {}
        for o in sc.objects:
            am = o.material.albedo_map
            if am and am not in self.albedo_maps:
                pic = read_picture(am)
                self.albedo_maps[am] = (pic if am.lower().endswith(".exr")
                                        else srgb_to_linear(pic))

    def close(self) -> None:
        if self._own_feed and self.feed is not None:
            self.feed.close()
        for f in self.rig_feeds:
            f.close()
        self.rig_feeds = []

    def _hits(self, o, d, tmax, on, any_hit):
        return _intersect(np.ascontiguousarray(o), np.ascontiguousarray(d), tmax, self.v0,
                          self.e1, self.e2, self.starts, self.ends, self.obj_lo, self.obj_hi,
                          on, any_hit)

    def _environment(self, r: np.ndarray, cam_img: np.ndarray | list | None) -> np.ndarray:
        sc = self.scene
        if self.env is not None:
            e = self.env(r) * sc.environment.intensity
        else:
            e = np.broadcast_to(np.asarray(sc.background, dtype=np.float64), r.shape).copy()
        if isinstance(cam_img, list):  # several cameras' pictures
            cam, wt = rig_lookup(cam_img, sc.camera.rig, r)
            a = (wt * sc.camera.mix)[:, None]
            e = e * (1 - a) + cam * sc.camera.gain * a
        elif cam_img is not None:
            cam, wt = camera_lookup(np.asarray(cam_img), r, sc.camera.fov_deg)
            a = (wt * sc.camera.mix)[:, None]
            e = e * (1 - a) + cam * sc.camera.gain * a
        return e

    def _sky(self, o: np.ndarray, d: np.ndarray) -> np.ndarray:
        """The skybox along rays that meet no object (linear RGB), as ``skybox_mode`` says."""
        sc = self.scene
        assert self.env is not None
        if sc.environment.skybox_mode == "lookup":
            return self.env(d) * sc.environment.intensity
        box = self.skybox
        pts, on_box = box_faces_hit(o, d, box.lo, box.hi)
        out = np.broadcast_to(np.asarray(sc.background, dtype=np.float64), d.shape).copy()
        if on_box.any():
            r = pts[on_box] - np.asarray(box.eye)
            r /= np.linalg.norm(r, axis=1, keepdims=True)
            out[on_box] = self.env(r) * sc.environment.intensity
        return out

    def shade(self, origins: np.ndarray, dirs: np.ndarray, t_s: float = 0.0) -> np.ndarray:
        """Linear RGB (R, 3) float64 of rays (R, 3), before exposure and encoding."""
        sc = self.scene
        o = np.asarray(origins, dtype=np.float64).reshape(-1, 3)
        d = np.asarray(dirs, dtype=np.float64).reshape(-1, 3)
        t, tri, bu, bv = self._hits(o, d, np.full(o.shape[0], np.inf), self.all_on, False)
        hit = tri >= 0
        out = np.empty((o.shape[0], 3))
        if sc.has_skybox and self.env is not None:  # a skybox: the probe is loaded
            out[~hit] = self._sky(o[~hit], d[~hit])
        else:
            out[~hit] = np.asarray(sc.background, dtype=np.float64)
        if not hit.any():
            return out
        j = tri[hit]
        w = np.column_stack([1 - bu[hit] - bv[hit], bu[hit], bv[hit]])[..., None]
        p = o[hit] + t[hit, None] * d[hit]
        n = (self.tri_n[j] * w).sum(axis=1)
        n /= np.linalg.norm(n, axis=1, keepdims=True)
        back = np.einsum("ij,ij->i", self.fn[j], d[hit]) > 0
        n[back] *= -1
        ng = n.copy()
        uv = (self.tri_uv[j] * w).sum(axis=1)
        eye = o[hit]
        v = eye - p
        v /= np.linalg.norm(v, axis=1, keepdims=True)
        objs = self.obj_of[j]
        mats = [ob.material for ob in sc.objects]
        albedo = np.array([m.albedo for m in mats])[objs]
        ks = np.array([m.specular for m in mats])[objs]
        shin = np.array([m.shininess for m in mats])[objs]
        refl = np.array([m.reflectivity for m in mats])[objs]
        for k, m in enumerate(mats):
            sel = objs == k
            if m.albedo_map and sel.any():
                albedo[sel] = albedo[sel] * sample_picture(
                    self.albedo_maps[m.albedo_map], uv[sel, 0] * m.uv_scale,
                    uv[sel, 1] * m.uv_scale, repeat=True)
        for k, m in enumerate(mats):
            if not m.normal_map:
                continue
            sel = objs == k
            nn = n[sel]
            # the tangent frame: x along dP/du, y along dP/dv, made orthonormal about n
            tt = self.dpdu[j[sel]] - nn * np.einsum("ij,ij->i", nn, self.dpdu[j[sel]])[:, None]
            tl = np.linalg.norm(tt, axis=1, keepdims=True)
            alt = np.where(np.abs(nn[:, 0:1]) < 0.9, [[1.0, 0.0, 0.0]], [[0.0, 1.0, 0.0]])
            alt = alt - nn * np.einsum("ij,ij->i", nn, alt)[:, None]
            tt = np.where(tl > 1e-12, tt, alt)
            tt /= np.linalg.norm(tt, axis=1, keepdims=True)
            bb = self.dpdv[j[sel]]
            bb = bb - nn * np.einsum("ij,ij->i", nn, bb)[:, None] \
                - tt * np.einsum("ij,ij->i", tt, bb)[:, None]
            bl = np.linalg.norm(bb, axis=1, keepdims=True)
            bb = np.where(bl > 1e-12, bb / np.maximum(bl, 1e-300), np.cross(nn, tt))
            mu, mv = uv[sel, 0] * m.uv_scale, uv[sel, 1] * m.uv_scale
            if m.normal_map in NORMAL_MAPS:
                tn = builtin_normal(m.normal_map, mu, mv)
            else:
                tn = sample_picture(self.normal_maps[m.normal_map], mu, mv,
                                    repeat=True) * 2.0 - 1.0
            nm = tt * tn[:, 0:1] + bb * tn[:, 1:2] + nn * tn[:, 2:3]
            n[sel] = nm / np.linalg.norm(nm, axis=1, keepdims=True)
        # Cook-Torrance materials (brdf.py): F0 between 0.04 and the albedo by metallic,
        # the diffuse albedo scaled by 1 - metallic (the ambient term included)
        ct = np.array([m.brdf == "cook-torrance" for m in mats])[objs]
        if ct.any():
            metal = np.array([m.metallic for m in mats])[objs][:, None]
            alpha = np.array([m.roughness for m in mats])[objs] ** 2
            f0 = 0.04 * (1.0 - metal) + albedo * metal
            albedo = np.where(ct[:, None], albedo * (1.0 - metal), albedo)
        c = albedo * np.asarray(sc.ambient)
        for lt in sc.lights:
            if lt.type == "directional":
                ld = np.broadcast_to(-lt.unit_direction, p.shape)
                atten = np.ones(p.shape[0])
                dist = np.full(p.shape[0], np.inf)
            else:
                big_l = np.asarray(lt.position) - p
                dist = np.linalg.norm(big_l, axis=1)
                ld = big_l / dist[:, None]
                atten = 1.0 / (dist * dist)
                if lt.type == "spot":
                    e0 = math.cos(math.radians(lt.outer_deg))
                    e1 = math.cos(math.radians(lt.inner_deg))
                    x = np.clip((np.einsum("ij,j->i", -ld, lt.unit_direction) - e0) / (e1 - e0),
                                0.0, 1.0)
                    atten = atten * x * x * (3 - 2 * x)
            ndl = np.einsum("ij,ij->i", n, ld)
            lit = ndl > 0
            vis = np.ones(p.shape[0])
            if lt.shadows and lit.any():
                so = p[lit] + ng[lit] * 1e-6 * sc.screen_w_m
                tm = dist[lit] * (1 - 1e-9) if lt.type != "directional" else \
                    np.full(lit.sum(), np.inf)
                _, st, _, _ = self._hits(so, ld[lit], tm, self.casters, True)
                vis[lit] = np.where(st >= 0, 0.0, 1.0)
            h = ld + v
            h /= np.maximum(np.linalg.norm(h, axis=1, keepdims=True), 1e-300)
            ndh = np.maximum(np.einsum("ij,ij->i", n, h), 0.0)
            with np.errstate(under="ignore"):
                spec = ks * ndh ** shin
            term = albedo * np.maximum(ndl, 0)[:, None] + spec[:, None]
            if ct.any():  # a light adds pi f_s n.l per unit of colour * intensity (brdf.py)
                fs = cook_torrance_fs(n[ct], v[ct], np.asarray(ld)[ct], alpha[ct], f0[ct])
                term[ct] = (albedo[ct] + np.pi * fs) * np.maximum(ndl[ct], 0)[:, None]
            col = np.asarray(lt.colour) * lt.intensity
            c += np.where(lit, vis * atten, 0.0)[:, None] * col * term
        if sc.reflective:
            cam_img = (self.feed.frame(t_s) if self.feed is not None else
                       [f.frame(t_s) for f in self.rig_feeds] if self.rig_feeds else None)
            r = -v - 2 * np.einsum("ij,ij->i", n, -v)[:, None] * n
            nv = np.maximum(np.einsum("ij,ij->i", n, v), 0.0)
            with np.errstate(under="ignore"):
                f = refl + (1 - refl) * (1 - nv) ** 5
            f = np.where(refl >= 1e-6, f, 0.0)
            sel = f > 0
            if sel.any():
                env = self._environment(r[sel], cam_img)
                c[sel] = c[sel] * (1 - f[sel, None]) + env * f[sel, None]
        out[hit] = c
        return out

    def encode(self, linear: np.ndarray) -> np.ndarray:
        """Exposure, optional tone map and 8-bit sRGB, as the shader does."""
        c = np.asarray(linear, dtype=np.float64) * self.scene.exposure
        if self.scene.tone_map == "reinhard":
            c = np.maximum(c, 0.0)
            c = c / (1.0 + c)
        return linear_to_srgb8(c)

    def module_image(self, display: HPODisplay, module: int, t_s: float = 0.0) -> np.ndarray:
        """The reference image of one module: (H, W, 3) uint8 sRGB, row 0 at the top."""
        o, d = module_rays(display, module)
        lin = self.shade(o.reshape(-1, 3), d.reshape(-1, 3), t_s)
        return self.encode(lin).reshape(display.module_h, display.module_w, 3)
