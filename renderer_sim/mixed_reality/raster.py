r"""The rasterising HPO renderer on moderngl: one image per optical module.

Per module :math:`k` (at :math:`P_k`) every object is drawn with a vertex shader that puts
each vertex where it belongs for HPO (:mod:`~renderer_sim.mixed_reality.projection`: the
horizontal centre of projection is the module, the vertical one the observer line) and emits
``w = X_z - P_z``. Between vertices the rasteriser interpolates linearly, which is an
approximation; meshes are tessellated to ``tessellation_m`` (a maximum edge length) to keep
it small. Depth is ``a + b / w``, so that it interpolates exactly and the surface nearest the
viewers wins.

The fragment shader shades in world space with the eye at the pixel's ray origin, read from
the ray lookup table (``o_x`` of every module column, a float32 texture): Blinn-Phong for
directional, spot and point lights, tangent-space normal maps, 512 x 512 shadow maps with 3 x 3
PCF (one per directional or spot light, six 2D maps per point light, since moderngl cannot
attach a cube-map face to a framebuffer), and Schlick-Fresnel reflections of an environment
that mixes an HDR light probe (a cube map, linear) with the live camera image (sRGB, decoded
in the shader) warped into a reflection map (:func:`~renderer_sim.mixed_reality.camera.camera_uv`).
The output is linear colour times the exposure, optionally Reinhard tone-mapped, encoded to
8-bit sRGB.

Skipping what a scene does not need
-----------------------------------
* The fragment shader is generated per material from the scene's features: lights are
  unrolled by type; there is no shadow code and no shadow pass without shadow-casting lights,
  no environment or camera code for matte materials (and the camera is never uploaded when no
  material reflects), no tangent frame without a normal map.
* Shadow maps depend only on the lights and the geometry: they are rendered once and cached
  across modules and frames, until an object moves (:meth:`Renderer.transform_object`) or
  :meth:`Renderer.invalidate_shadows` is called.
* Objects whose bounds lie outside a module's frustum (:func:`frustum_visible`) are not
  drawn, nor are clusters of 256 triangles (sorted along x) outside it, and modules that see
  no object get the background without a draw.
* Triangles at constant depth are not tessellated: the linear rasterisation is exact there
  (:func:`~renderer_sim.mixed_reality.mesh.tessellate` with ``flat_tol``).

``Renderer(..., skip=False)`` turns all of that off while drawing the same image (shadow
lookups, Fresnel, normal maps and the camera are computed and multiplied by zero where the
scene does not use them, shadows are re-rendered for every module): the baseline that the
skips are measured against.
"""

from __future__ import annotations

import math
import time
from collections.abc import Iterable
from dataclasses import dataclass, field, replace

import numpy as np

from renderer_sim.mixed_reality.colour import SRGB_GLSL, reinhard, to_srgb8
from renderer_sim.mixed_reality.hpo import HPODisplay
from renderer_sim.mixed_reality.mesh import Mesh, tessellate
from renderer_sim.mixed_reality.scene import Light, MRScene, normal_map_image

__all__ = ["SHADOW_SIZE", "SKIPS", "RenderStats", "Renderer", "frustum_visible",
           "light_matrices"]

SHADOW_SIZE = 512
#: The renderer's skips: shader variants per the scene's features (no shadow, reflection,
#: camera or tangent-frame work where nothing needs it), shadow maps cached across modules,
#: objects and clusters of triangles culled per module frustum, and no tessellation of edges
#: at constant depth (where the linear HPO rasterisation is exact).
SKIPS = ("variants", "shadow_cache", "culling", "flat_edges")


@dataclass
class RenderStats:
    """What a renderer did, summed over its calls."""

    modules_rendered: int = 0
    modules_skipped: int = 0
    draws: int = 0
    draws_skipped: int = 0
    triangles_culled: int = 0
    shadow_passes: int = 0
    shadow_cache_hits: int = 0
    camera_uploads: int = 0
    pixels_shaded: int = 0
    triangles: int = 0
    programs: dict[str, str] = field(default_factory=dict)
    seconds: float = 0.0

    def as_dict(self) -> dict:
        return dict(self.__dict__)


# -- shadow-map matrices ----------------------------------------------------------------------

def _look(eye: np.ndarray, fwd: np.ndarray) -> np.ndarray:
    f = fwd / np.linalg.norm(fwd)
    up = np.array([0.0, 1.0, 0.0]) if abs(f[1]) < 0.99 else np.array([1.0, 0.0, 0.0])
    r = np.cross(f, up)
    r /= np.linalg.norm(r)
    u = np.cross(r, f)
    v = np.eye(4)
    v[0, :3], v[1, :3], v[2, :3] = r, u, -f
    v[:3, 3] = -v[:3, :3] @ eye
    return v


def _perspective(fov_deg: float, near: float, far: float) -> np.ndarray:
    t = 1.0 / math.tan(math.radians(fov_deg) / 2)
    m = np.zeros((4, 4))
    m[0, 0] = m[1, 1] = t
    m[2, 2] = (far + near) / (near - far)
    m[2, 3] = 2 * far * near / (near - far)
    m[3, 2] = -1.0
    return m


def _corners(lo: np.ndarray, hi: np.ndarray) -> np.ndarray:
    return np.array([[x, y, z] for x in (lo[0], hi[0]) for y in (lo[1], hi[1])
                     for z in (lo[2], hi[2])])


_CUBE_DIRS = np.array([[1, 0, 0], [-1, 0, 0], [0, 1, 0], [0, -1, 0], [0, 0, 1], [0, 0, -1]],
                      dtype=np.float64)


def light_matrices(light: Light, lo: np.ndarray, hi: np.ndarray) -> list[tuple[np.ndarray,
                                                                               float, bool]]:
    """The view-projection matrices of a light's shadow maps over the bounds ``lo``-``hi``:
    ``[(matrix (4, 4), texel size, perspective)]``: one for a directional (orthographic,
    fitted to the bounds) or spot light (the cone), six for a point light (+x, -x, +y, -y,
    +z, -z, 90° each). The texel size is in metres (per metre of distance when perspective).
    """
    c = _corners(lo, hi)
    if light.type == "directional":
        f = light.unit_direction
        centre = 0.5 * (lo + hi)
        radius = float(np.linalg.norm(hi - lo)) / 2 + 1e-6
        v = _look(centre - f * 2 * radius, f)
        q = (v[:3, :3] @ c.T).T + v[:3, 3]
        x0, y0 = q[:, 0].min(), q[:, 1].min()
        x1, y1 = q[:, 0].max(), q[:, 1].max()
        n, fr = -q[:, 2].max(), -q[:, 2].min()
        pad = 0.02 * max(x1 - x0, y1 - y0)
        x0, x1, y0, y1 = x0 - pad, x1 + pad, y0 - pad, y1 + pad
        n, fr = n - pad, fr + pad
        p = np.eye(4)
        p[0, 0], p[0, 3] = 2 / (x1 - x0), -(x1 + x0) / (x1 - x0)
        p[1, 1], p[1, 3] = 2 / (y1 - y0), -(y1 + y0) / (y1 - y0)
        p[2, 2], p[2, 3] = -2 / (fr - n), -(fr + n) / (fr - n)
        return [(p @ v, max(x1 - x0, y1 - y0) / SHADOW_SIZE, False)]
    pos = np.asarray(light.position, dtype=np.float64)
    dist = np.linalg.norm(c - pos, axis=1)
    far = float(dist.max()) * 1.05 + 1e-6
    near = max(far * 1e-3, 1e-4)
    if light.type == "spot":
        fov = min(2 * light.outer_deg + 4.0, 170.0)
        texel = 2 * math.tan(math.radians(fov) / 2) / SHADOW_SIZE
        return [(_perspective(fov, near, far) @ _look(pos, light.unit_direction), texel, True)]
    texel = 2 * math.tan(math.radians(92.0) / 2) / SHADOW_SIZE
    return [(_perspective(92.0, near, far) @ _look(pos, d), texel, True) for d in _CUBE_DIRS]


# -- shaders ------------------------------------------------------------------------------------

_VS = """
#version 330
in vec3 in_pos;
in vec3 in_normal;
in vec2 in_uv;
#ifdef NORMAL_MAP
in vec4 in_tangent;
out vec4 v_tangent;
#endif
uniform vec3 centre;        // the module P (HPO) or the camera C (pinhole)
uniform float obs_h;
uniform float obs_d;
uniform vec2 screen_lo;     // the screen rectangle the viewport covers
uniform vec2 screen_size;
uniform vec2 depth_ab;
out vec3 v_world;
out vec3 v_normal;
out vec2 v_uv;
void main() {
    vec3 X = in_pos;
#ifdef PINHOLE
    float w = centre.z - X.z;
    vec2 S = centre.xy + (X.xy - centre.xy) * (centre.z / w);
#else
    float w = X.z - centre.z;
    vec2 S = vec2(centre.x + (X.x - centre.x) * (-centre.z / w),
                  obs_h + (X.y - obs_h) * (obs_d / (obs_d - X.z)));
#endif
    vec2 ndc = (S - screen_lo) / screen_size * 2.0 - 1.0;
    gl_Position = vec4(ndc * w, depth_ab.x * w + depth_ab.y, w);
    v_world = X;
    v_normal = in_normal;
    v_uv = in_uv;
#ifdef NORMAL_MAP
    v_tangent = in_tangent;
#endif
}
"""

_SHADOW_VS = """
#version 330
in vec3 in_pos;
uniform mat4 mvp;
void main() { gl_Position = mvp * vec4(in_pos, 1.0); }
"""

_SHADOW_FS = """
#version 330
void main() {}
"""

_QUAD_VS = """
#version 330
in vec2 pos;
void main() { gl_Position = vec4(pos, 0.0, 1.0); }
"""

_COMMON = """
uniform vec3 centre;
uniform float obs_h;
uniform float obs_d;
uniform vec2 screen_lo;
uniform vec2 screen_size;
uniform vec2 viewport;
uniform sampler2D ox_tex;
uniform int module_row;
uniform float exposure;
uniform vec3 background;
out vec4 colour;
vec3 eye_position() {
#ifdef PINHOLE
    return centre;
#else
    return vec3(texelFetch(ox_tex, ivec2(int(gl_FragCoord.x), module_row), 0).r, obs_h, obs_d);
#endif
}
vec3 screen_point() {
    return vec3(screen_lo + gl_FragCoord.xy / viewport * screen_size, 0.0);
}
vec4 finish(vec3 c) {
    c *= exposure;
#ifdef REINHARD
    c = c / (1.0 + c);
#endif
    return vec4(srgb_encode(c), 1.0);
}
"""

_ENV = """
#ifdef ENVIRONMENT
uniform samplerCube env_tex;
uniform float env_intensity;
#endif
#ifdef CAMERA
uniform sampler2D camera_tex;
uniform float cam_tan;
uniform float cam_aspect;
uniform float cam_mix;
uniform float cam_gain;
uniform float cam_on;
#endif
vec3 environment(vec3 r) {
#ifdef ENVIRONMENT
    vec3 e = texture(env_tex, r).rgb * env_intensity;
#else
    vec3 e = background;
#endif
#ifdef CAMERA
    vec3 uvw = camera_uvw(r, cam_tan, cam_aspect);
    vec3 cam = srgb_decode(texture(camera_tex, uvw.xy).rgb) * cam_gain;
    e = mix(e, cam, uvw.z * cam_mix * cam_on);
#endif
    return e;
}
"""

_SKY_FS = """
#version 330
%(defines)s
%(srgb)s
%(camera)s
%(common)s
%(env)s
void main() {
    vec3 d = normalize(screen_point() - eye_position());
    colour = finish(texture(env_tex, d).rgb * env_intensity);
}
"""

_FS = """
#version 330
%(defines)s
%(srgb)s
%(camera)s
%(common)s
%(env)s
in vec3 v_world;
in vec3 v_normal;
in vec2 v_uv;
uniform vec3 albedo;
uniform float ks;
uniform float shininess;
uniform float reflectivity;
uniform vec3 ambient;
uniform vec4 l_pos[4];      // xyz: position (spot, point)
uniform vec3 l_dir[4];      // unit direction the light travels (directional, spot)
uniform vec3 l_col[4];      // colour * intensity
uniform vec2 l_cone[4];     // cos(outer), cos(inner)
uniform float l_cast[4];    // 1: the light casts shadows (0 only with skips off)
#ifdef NORMAL_MAP
uniform sampler2D normal_tex;
uniform float uv_scale;
uniform float nm_on;
in vec4 v_tangent;
#endif
#ifdef SHADOWS
uniform sampler2DShadow shadow_maps[%(n_maps)d];
uniform mat4 shadow_mats[%(n_maps)d];
uniform float shadow_texel[%(n_maps)d];
float pcf(sampler2DShadow sm, mat4 m, vec3 p, vec3 ng, float texel) {
    vec4 c = m * vec4(p + ng * (1.5 * texel), 1.0);
    vec3 q = c.xyz / c.w * 0.5 + 0.5;
    if (any(lessThan(q, vec3(0.0))) || any(greaterThan(q, vec3(1.0)))) return 1.0;
    float s = 0.0;
    for (int i = -1; i <= 1; ++i)
        for (int j = -1; j <= 1; ++j)
            s += texture(sm, vec3(q.xy + vec2(i, j) / %(size)d.0, q.z - 2e-4));
    return s / 9.0;
}
#endif
void main() {
    vec3 p = v_world;
    vec3 eye = eye_position();
    vec3 v = normalize(eye - p);
    vec3 n = normalize(v_normal);
    if (!gl_FrontFacing) n = -n;
    vec3 ng = n;
#ifdef NORMAL_MAP
    vec3 t = v_tangent.xyz - n * dot(n, v_tangent.xyz);
    t = t / max(length(t), 1e-12);
    vec3 b = cross(n, t) * (v_tangent.w < 0.0 ? -1.0 : 1.0);
    vec3 tn = texture(normal_tex, v_uv * uv_scale).xyz * 2.0 - 1.0;
    vec3 nm = normalize(t * tn.x + b * tn.y + n * tn.z);
    n = normalize(mix(n, nm, nm_on));
#endif
    vec3 c = albedo * ambient;
    vec3 l; vec3 L; float atten; float ndl; float vis; vec3 h; float dist;
%(lights)s
#ifdef REFLECT
    vec3 r = reflect(-v, n);
    float f = reflectivity + (1.0 - reflectivity) * pow(1.0 - max(dot(n, v), 0.0), 5.0);
    f *= step(1e-6, reflectivity);
    c = mix(c, environment(r), f);
#endif
    colour = finish(c);
}
"""

_LIGHT_DIR = """
    l = -l_dir[%(i)d]; atten = 1.0; dist = 1.0;
"""
_LIGHT_POS = """
    L = l_pos[%(i)d].xyz - p; dist = length(L); l = L / dist; atten = 1.0 / (dist * dist);
"""
_LIGHT_SPOT = """
    atten *= smoothstep(l_cone[%(i)d].x, l_cone[%(i)d].y, dot(-l, l_dir[%(i)d]));
"""
_LIGHT_SHADE = """
    ndl = dot(n, l);
    vis = 1.0;
%(shadow)s
    if (ndl > 0.0) {
        h = normalize(l + v);
        c += vis * atten * l_col[%(i)d] * (albedo * ndl + ks * pow(max(dot(n, h), 0.0), shininess));
    }
"""


def _light_code(lights: tuple[Light, ...], shadow_first: list[int], with_shadows: bool) -> str:
    out = []
    for i, lt in enumerate(lights):
        code = (_LIGHT_DIR if lt.type == "directional" else _LIGHT_POS) % {"i": i}
        if lt.type == "spot":
            code += _LIGHT_SPOT % {"i": i}
        shadow = ""
        j = shadow_first[i]
        if with_shadows and j >= 0:
            scale = "dist" if lt.type != "directional" else "1.0"
            if lt.type == "point":
                q = "L"
                shadow = (f"    {{ vec3 a = abs(-{q}); int fc = (a.x >= a.y && a.x >= a.z) ? "
                          f"(-{q}.x >= 0.0 ? 0 : 1) : (a.y >= a.z ? (-{q}.y >= 0.0 ? 2 : 3) : "
                          f"(-{q}.z >= 0.0 ? 4 : 5));\n")
                for f in range(6):
                    shadow += (f"      {'if' if f == 0 else 'else if'} (fc == {f}) vis = "
                               f"pcf(shadow_maps[{j + f}], shadow_mats[{j + f}], p, ng, "
                               f"shadow_texel[{j + f}] * {scale});\n")
                shadow += "    }\n"
            else:
                shadow = (f"    vis = pcf(shadow_maps[{j}], shadow_mats[{j}], p, ng, "
                          f"shadow_texel[{j}] * {scale});\n")
            shadow += f"    vis = mix(1.0, vis, l_cast[{i}]);\n"
        out.append(code + _LIGHT_SHADE % {"i": i, "shadow": shadow})
    return "".join(out)


# -- the renderer -------------------------------------------------------------------------------

CHUNK = 256  # triangles per culling cluster


class _Object:
    def __init__(self, ctx, obj, mesh: Mesh, base: Mesh, with_tangents: bool):
        self.obj = obj
        self.mat = obj.material
        # Faces sorted along x and cut into clusters with their own bounds, so that a module
        # draws only the clusters its (mostly horizontal) frustum reaches.
        corners = mesh.positions[mesh.faces]
        order = np.argsort(corners[:, :, 0].mean(axis=1), kind="stable")
        mesh = Mesh(mesh.positions, mesh.normals, mesh.uvs, mesh.faces[order])
        self.mesh = mesh
        corners = corners[order]
        starts = np.arange(0, mesh.n_faces, CHUNK)
        self.chunk_first = starts
        self.chunk_count = np.minimum(CHUNK, mesh.n_faces - starts)
        self.chunk_lo = np.minimum.reduceat(corners.min(axis=1), starts, axis=0)
        self.chunk_hi = np.maximum.reduceat(corners.max(axis=1), starts, axis=0)
        cols = [mesh.positions, mesh.normals, mesh.uvs]
        if with_tangents:
            cols.append(mesh.tangents())
        data = np.concatenate(cols, axis=1).astype("f4")
        self.vbo = ctx.buffer(data.tobytes())
        self.ibo = ctx.buffer(mesh.faces.astype("i4").tobytes())
        self.with_tangents = with_tangents
        self.n_faces = mesh.n_faces
        self.lo, self.hi = base.bounds()
        self.shadow_vbo = ctx.buffer(base.positions.astype("f4").tobytes())
        self.shadow_ibo = ctx.buffer(base.faces.astype("i4").tobytes())
        self.vaos: dict[tuple, object] = {}
        self.runs: dict[tuple, list[tuple[int, int]]] = {}  # visible clusters per module
        self.shadow_vao = None

    def release(self) -> None:
        for o in (*self.vaos.values(), self.shadow_vao, self.vbo, self.ibo, self.shadow_vbo,
                  self.shadow_ibo):
            if o is not None:
                o.release()


def frustum_visible(display: HPODisplay, centre: np.ndarray, lo: np.ndarray,
                    hi: np.ndarray) -> np.ndarray:
    """Whether each box ``lo``-``hi`` ((B, 3) each) may be seen by the module at ``centre``.

    Conservative: False only where all eight corners lie beyond one side of the module's
    HPO frustum (horizontally the planes through the module and the screen's left and right
    edges, vertically those through the observer line and its top and bottom edges), so a
    box that is culled is certainly invisible. Boxes must lie between the module line and
    the observer line.
    """
    d = display
    lo, hi = np.atleast_2d(lo), np.atleast_2d(hi)
    sel = np.array([[(i >> k) & 1 for k in range(3)] for i in range(8)], dtype=bool)
    c = np.where(sel[None], hi[:, None, :], lo[:, None, :])  # (B, 8, 3)
    p = centre
    w2, h2 = d.screen_w_m / 2, d.screen_h_m / 2
    # Horizontal: S_x = P_x + (X_x - P_x) (-P_z) / (X_z - P_z) in [-w2, w2].
    num = (c[..., 0] - p[0]) * (-p[2])
    den = c[..., 2] - p[2]
    out = np.all(num + (p[0] - w2) * den > 0, axis=1) | np.all(num + (p[0] + w2) * den < 0,
                                                               axis=1)
    # Vertical (the observer line): S_y = h + (X_y - h) D / (D - X_z) in [-h2, h2].
    hh, dd = d.observer_h_m, d.observer_d_m
    num = (c[..., 1] - hh) * dd
    den = dd - c[..., 2]
    out |= np.all(num + (hh - h2) * den > 0, axis=1) | np.all(num + (hh + h2) * den < 0,
                                                              axis=1)
    return ~out


def _runs(seen: np.ndarray, first: np.ndarray, count: np.ndarray) -> list[tuple[int, int]]:
    """Contiguous ``(first face, faces)`` runs of the visible clusters."""
    out: list[tuple[int, int]] = []
    for f, n in zip(first[seen], count[seen], strict=True):
        if out and out[-1][0] + out[-1][1] == f:
            out[-1] = (out[-1][0], out[-1][1] + int(n))
        else:
            out.append((int(f), int(n)))
    return out


def _vao(ctx, prog, o: _Object):
    """A vertex array of the object's interleaved buffer, padding over the attributes that
    the program does not use (the compiler drops them)."""
    attrs = [("in_pos", 3), ("in_normal", 3), ("in_uv", 2)]
    if o.with_tangents:
        attrs.append(("in_tangent", 4))
    fmt = " ".join(f"{k}f" if name in prog else f"{4 * k}x" for name, k in attrs)
    names = [name for name, _ in attrs if name in prog]
    return ctx.vertex_array(prog, [(o.vbo, fmt, *names)], index_buffer=o.ibo,
                            index_element_size=4)


class Renderer:
    """Renders a scene's module images for an HPO display (see the module notes).

    Parameters
    ----------
    scene : MRScene
        Scaled to fit the display (:meth:`MRScene.fitted`).
    display : HPODisplay
    ctx : moderngl.Context, optional
        Default: a new headless context (:func:`~.raytrace.create_context`), released by
        :meth:`release`.
    tessellation_m : float, optional
        Maximum edge length after scaling; default the scene's. ``inf``: no tessellation.
    camera : CameraFeed, optional
        Overrides the scene's camera source.
    calibration : Calibration, optional
        Per-module displacement maps applied as a post-process warp.
    skip : bool or iterable of str
        Which skips to use (:data:`SKIPS`): True (default) for all, False for none (the
        all-features baseline), or a set of names to measure them one at a time.
    """

    def __init__(self, scene: MRScene, display: HPODisplay, *, ctx=None,
                 tessellation_m: float | None = None, camera=None, calibration=None,
                 skip: bool | Iterable[str] = True):
        from renderer_sim.mixed_reality.raytrace import create_context

        self.display = display
        #: The uniform scale that fitted the scene to the display (MRScene.fit_scale).
        self.scale = scene.fit_scale(display)
        self.scene = scene.fitted(display)
        if skip is True or skip is False:
            self.skips = frozenset(SKIPS) if skip else frozenset()
        else:
            self.skips = frozenset(skip)
            bad = sorted(self.skips - set(SKIPS))
            if bad:
                raise ValueError(f"unknown skip {bad[0]!r}; skips: {', '.join(SKIPS)}")
        self.skip = self.skips == frozenset(SKIPS)
        self.tessellation_m = (self.scene.tessellation_m if tessellation_m is None
                               else float(tessellation_m))
        self.stats = RenderStats()
        self._set_bounds(*self.scene.bounds())
        self._own_ctx = ctx is None
        self.ctx = ctx or create_context()
        self._feed = camera
        self._own_feed = False
        self._released = False
        self._member_names: dict[int, frozenset] = {}
        try:
            self._setup(calibration)
        except BaseException:
            self.release()
            raise

    # -- set-up ---------------------------------------------------------------------------
    def _setup(self, calibration) -> None:
        ctx, sc, d = self.ctx, self.scene, self.display
        # moderngl re-binds its current framebuffer after creating one; on a shared context
        # that may be one its owner has released since, so start from the default.
        ctx.detect_framebuffer(0).use()
        f = sc.features()
        self.features = f
        all_on = "variants" not in self.skips
        self.use_shadows = f["shadows"] or (all_on and bool(sc.lights))
        self.use_reflect = f["reflections"] or all_on
        self.use_env = sc.has_probe and (self.use_reflect or f["skybox"])
        # Without the skips the camera is uploaded every frame whatever the scene (a
        # synthetic feed where the scene names none), as a renderer that does not look at
        # its materials must.
        self.use_camera = f["camera"] or all_on
        if self.use_camera and self._feed is None:
            from renderer_sim.mixed_reality.camera import open_camera

            self._feed = open_camera(sc.camera.source or "synthetic")
            self._own_feed = True
        elif not self.use_camera:
            self._feed = None
        # Shadow maps: where each light's maps start (-1: none); without the variants every
        # light gets them.
        self.shadow_first: list[int] = []
        n_maps = 0
        for lt in sc.lights:
            if self.use_shadows and (lt.shadows or all_on):
                self.shadow_first.append(n_maps)
                n_maps += 6 if lt.type == "point" else 1
            else:
                self.shadow_first.append(-1)
        self._fit_shadows()
        self.shadow_tex = []
        self.shadow_fbos = []
        for _ in self.shadow_mats:
            t = ctx.depth_texture((SHADOW_SIZE, SHADOW_SIZE))
            t.compare_func = "<="
            t.filter = (ctx.LINEAR, ctx.LINEAR)
            t.repeat_x = t.repeat_y = False
            self.shadow_tex.append(t)
            self.shadow_fbos.append(ctx.framebuffer(depth_attachment=t))
        self._light_arrays = self._light_uniforms()
        self._module_pos = d.module_positions()
        # The LUT: o_x of every module column, one row per module.
        ox = d.origin_x().astype("f4")
        self.ox_tex = ctx.texture((d.module_w, d.n_modules), 1, ox.tobytes(), dtype="f4")
        self.ox_tex.filter = (ctx.NEAREST, ctx.NEAREST)
        # Environment probe.
        self.env_tex = None
        if self.use_env:
            from renderer_sim.mixed_reality.environment import get_probe

            faces = np.ascontiguousarray(get_probe(sc.environment.probe), dtype="f4")
            self.env_tex = ctx.texture_cube(faces.shape[1:3][::-1], 3, faces.tobytes(),
                                            dtype="f4")
            self.env_tex.filter = (ctx.LINEAR, ctx.LINEAR)
        self.camera_tex = None
        self._camera_t: float | None = None
        # Normal maps, per material.
        self.normal_tex: dict[str, object] = {}
        self._flat_normal = None
        # Programs and objects.
        self.programs: dict[tuple, object] = {}
        self.shadow_prog = None
        if self.shadow_mats:
            self.shadow_prog = ctx.program(vertex_shader=_SHADOW_VS, fragment_shader=_SHADOW_FS)
        self.objects: list[_Object] = [self._make_object(obj) for obj in sc.objects]
        self.quad = ctx.buffer(np.array([-1, -1, 1, -1, -1, 1, 1, 1], dtype="f4").tobytes())
        self.sky_vao = None
        if sc.has_skybox:
            self.sky_prog = {pin: ctx.program(vertex_shader=_QUAD_VS,
                                              fragment_shader=self._sky_source(pin))
                             for pin in (False, True)}
            self.sky_vao = {pin: ctx.vertex_array(p, [(self.quad, "2f", "pos")])
                            for pin, p in self.sky_prog.items()}
        self.colour_tex = ctx.texture((d.module_w, d.module_h), 4)
        self.depth_rb = ctx.depth_renderbuffer((d.module_w, d.module_h))
        self.fbo = ctx.framebuffer(color_attachments=[self.colour_tex],
                                   depth_attachment=self.depth_rb)
        self.warp = None
        if calibration is not None:
            from renderer_sim.mixed_reality.calibration import GLWarp

            calibration.check(d)
            self.warp = GLWarp(ctx, calibration)
            self.warp_tex = ctx.texture((d.module_w, d.module_h), 4)
            self.warp_fbo = ctx.framebuffer(color_attachments=[self.warp_tex])
        bg = np.asarray(sc.background, dtype=np.float64) * sc.exposure
        if sc.tone_map == "reinhard":
            bg = reinhard(bg)
        self.background8 = to_srgb8(bg)
        self._check("set-up")

    def _make_object(self, obj) -> _Object:
        ctx = self.ctx
        nm = bool(obj.material.normal_map) or "variants" not in self.skips
        mesh = tessellate(obj.mesh, self.tessellation_m, flat_tol=(
            1e-9 * self.scene.screen_w_m if "flat_edges" in self.skips else None))
        o = _Object(ctx, obj, mesh, obj.mesh, nm)
        key = self._key(obj.material, pinhole=False)
        o.vaos[key] = _vao(ctx, self._program(obj.material, pinhole=False), o)
        if self.shadow_prog is not None:
            o.shadow_vao = ctx.vertex_array(self.shadow_prog, [(o.shadow_vbo, "3f", "in_pos")],
                                            index_buffer=o.shadow_ibo, index_element_size=4)
        self.stats.triangles += mesh.n_faces
        if nm:
            self._normal_texture(obj.material)
        return o

    def _set_bounds(self, lo: np.ndarray, hi: np.ndarray) -> None:
        """Take ``lo``-``hi`` as the scene's bounds, which fix its depth range; they must lie
        between the module line and the observer line."""
        pz, d = -self.display.module_z_m, self.display.observer_d_m
        if not (lo[2] > pz and hi[2] < d):
            raise ValueError(
                f"scene {self.scene.name!r} spans z = {lo[2]:.4g} .. {hi[2]:.4g} m; on the "
                f"{self.display.name} display it must lie between the modules (z = {pz:.4g}) "
                f"and the observer line (z = {d:.4g})")
        self.lo, self.hi = lo, hi

    def _fit_shadows(self) -> None:
        """The shadow maps' matrices, fitted to the scene's bounds; re-render them."""
        self.shadow_mats = [m for i, lt in enumerate(self.scene.lights)
                            if self.shadow_first[i] >= 0
                            for m in light_matrices(lt, self.lo, self.hi)]
        self._shadow_arrays = {} if not self.shadow_mats else {
            "shadow_mats": np.stack([m.T for m, _, _ in self.shadow_mats]).astype("f4"),
            "shadow_texel": np.array([t for _, t, _ in self.shadow_mats], "f4")}
        self._shadows_valid = False

    def _fit_depth(self) -> None:
        """Bounds and shadow maps for the objects as they are now."""
        self._set_bounds(np.min([o.obj.mesh.bounds()[0] for o in self.objects], axis=0),
                         np.max([o.obj.mesh.bounds()[1] for o in self.objects], axis=0))
        self._fit_shadows()

    def transform_object(self, name: str, position=(0.0, 0.0, 0.0),
                         rotation_deg=(0.0, 0.0, 0.0)) -> None:
        """Move an object from where the scene put it: rotated about the centre of its
        bounds (degrees about x, then y, then z), then moved by ``position`` (metres, on
        this display). The shadow maps are re-rendered before the next module."""
        names = [o.obj.name for o in self.objects]
        if name not in names:
            raise ValueError(f"no object {name!r} in scene {self.scene.name!r}; objects: "
                             f"{', '.join(names)}")
        i = names.index(name)
        old = self.objects[i]
        authored = self.scene.objects[i]
        lo, hi = authored.mesh.bounds()
        c = 0.5 * (lo + hi)
        moved = authored.mesh.transformed(position=-c).transformed(
            position=c + np.asarray(position, dtype=np.float64), rotation_deg=rotation_deg)
        new = self._make_object(replace(authored, mesh=moved))
        self.objects[i] = new
        try:
            self._fit_depth()
        except ValueError:  # leave the scene as it was
            self.objects[i] = old
            self.stats.triangles -= new.n_faces
            new.release()
            self._fit_depth()
            raise
        self.stats.triangles -= old.n_faces
        old.release()

    def _key(self, mat, pinhole: bool) -> tuple:
        all_on = "variants" not in self.skips
        reflect = self.use_reflect and (mat.reflectivity > 0 or all_on)
        return (pinhole, self.use_shadows, reflect, self.use_env and reflect,
                self.use_camera and reflect, bool(mat.normal_map) or all_on)

    def _defines(self, key: tuple) -> str:
        pinhole, shadows, reflect, env, camera, nmap = key
        names = [("PINHOLE", pinhole), ("SHADOWS", shadows), ("REFLECT", reflect),
                 ("ENVIRONMENT", env), ("CAMERA", camera), ("NORMAL_MAP", nmap),
                 ("REINHARD", self.scene.tone_map == "reinhard")]
        return "\n".join(f"#define {n}" for n, on in names if on)

    def _sources(self, key: tuple) -> dict:
        from renderer_sim.mixed_reality.camera import CAMERA_GLSL

        return {"defines": self._defines(key), "srgb": SRGB_GLSL, "camera": CAMERA_GLSL,
                "common": _COMMON, "env": _ENV, "n_maps": max(len(self.shadow_mats), 1),
                "size": SHADOW_SIZE}

    def _sky_source(self, pinhole: bool) -> str:
        key = (pinhole, False, False, True, False, False)
        return _SKY_FS % self._sources(key)

    def _program(self, mat, pinhole: bool):
        key = self._key(mat, pinhole)
        if key not in self.programs:
            src = self._sources(key)
            src["lights"] = _light_code(self.scene.lights, self.shadow_first, key[1])
            fs = _FS % src
            vs = self._defines(key) + "\n" + _VS.replace("#version 330", "")
            self.programs[key] = self.ctx.program(vertex_shader="#version 330\n" + vs,
                                                  fragment_shader=fs)
            self.stats.programs[self._key_name(key)] = self._defines(key).replace(
                "#define ", "").replace("\n", " ") or "(none)"
        return self.programs[key]

    @staticmethod
    def _key_name(key: tuple) -> str:
        names = ("pinhole", "shadows", "reflect", "environment", "camera", "normal_map")
        on = [n for n, v in zip(names, key, strict=True) if v]
        return "+".join(on) or "plain"

    def _normal_texture(self, mat):
        ctx = self.ctx
        if mat.normal_map:
            if mat.normal_map not in self.normal_tex:
                img = normal_map_image(mat.normal_map, self.scene.base_dir)
                t = ctx.texture((img.shape[1], img.shape[0]), 3,
                                np.ascontiguousarray(img).tobytes())
                t.filter = (ctx.LINEAR, ctx.LINEAR)
                self.normal_tex[mat.normal_map] = t
            return self.normal_tex[mat.normal_map]
        if self._flat_normal is None:
            self._flat_normal = ctx.texture((1, 1), 3, bytes([128, 128, 255]))
        return self._flat_normal

    def _names(self, prog) -> frozenset:
        """The program's uniform and attribute names (moderngl's ``in`` is a linear scan)."""
        names = self._member_names.get(prog.glo)
        if names is None:
            names = self._member_names[prog.glo] = frozenset(prog)
        return names

    def _check(self, what: str) -> None:
        err = self.ctx.error
        if err != "GL_NO_ERROR":
            raise RuntimeError(f"OpenGL error after {what}: {err}")

    # -- per frame ------------------------------------------------------------------------
    def invalidate_shadows(self) -> None:
        """Re-render the shadow maps before the next module (lights or geometry moved)."""
        self._shadows_valid = False

    def _render_shadows(self) -> None:
        if not self.shadow_mats:
            return
        if self._shadows_valid and "shadow_cache" in self.skips:
            self.stats.shadow_cache_hits += 1
            return
        ctx = self.ctx
        for i, lt in enumerate(self.scene.lights):
            first = self.shadow_first[i]
            if first < 0:
                continue
            for m in range(6 if lt.type == "point" else 1):
                fbo = self.shadow_fbos[first + m]
                fbo.use()
                fbo.viewport = (0, 0, SHADOW_SIZE, SHADOW_SIZE)
                fbo.clear(depth=1.0)
                ctx.enable(ctx.DEPTH_TEST)
                self.shadow_prog["mvp"].write(self.shadow_mats[first + m][0].T.astype(
                    "f4").tobytes())
                for o in self.objects:
                    if o.obj.cast_shadows:
                        o.shadow_vao.render()
                self.stats.shadow_passes += 1
        self._shadows_valid = True

    def _upload_camera(self, t_s: float) -> None:
        if self._feed is None or self._camera_t == t_s:
            return
        img = np.ascontiguousarray(self._feed.frame(t_s), dtype=np.uint8)
        h, w = img.shape[:2]
        if self.camera_tex is None or self.camera_tex.size != (w, h):
            if self.camera_tex is not None:
                self.camera_tex.release()
            self.camera_tex = self.ctx.texture((w, h), 3)
            self.camera_tex.filter = (self.ctx.LINEAR, self.ctx.LINEAR)
            self.camera_tex.repeat_x = self.camera_tex.repeat_y = False
        self.camera_tex.write(img.tobytes())
        self._camera_t = t_s
        self.stats.camera_uploads += 1

    def _set_common(self, prog, centre, pinhole: bool, screen_lo, screen_size, viewport,
                    depth_ab, row: int) -> None:
        vals = {"centre": tuple(float(v) for v in centre),
                "obs_h": float(self.display.observer_h_m),
                "obs_d": float(self.display.observer_d_m),
                "screen_lo": tuple(float(v) for v in screen_lo),
                "screen_size": tuple(float(v) for v in screen_size),
                "viewport": tuple(float(v) for v in viewport),
                "depth_ab": tuple(float(v) for v in depth_ab),
                "module_row": int(row), "exposure": float(self.scene.exposure),
                "background": tuple(float(v) for v in self.scene.background)}
        for k, v in vals.items():
            if k in self._names(prog):
                prog[k].value = v

    def _bind_shared(self, prog) -> None:
        unit = 0
        self.ox_tex.use(unit)
        if "ox_tex" in self._names(prog):
            prog["ox_tex"].value = unit
        unit += 1
        if self.env_tex is not None and "env_tex" in self._names(prog):
            self.env_tex.use(unit)
            prog["env_tex"].value = unit
            prog["env_intensity"].value = float(self.scene.environment.intensity)
        unit += 1
        if "camera_tex" in self._names(prog):
            cam = self.scene.camera
            if self.camera_tex is not None:
                self.camera_tex.use(unit)
            prog["camera_tex"].value = unit
            prog["cam_tan"].value = math.tan(math.radians(cam.fov_deg) / 2)
            w, h = self.camera_tex.size if self.camera_tex is not None else (4, 3)
            prog["cam_aspect"].value = w / h
            prog["cam_mix"].value = float(cam.mix)
            prog["cam_gain"].value = float(cam.gain)
            prog["cam_on"].value = 1.0 if self.features["camera"] else 0.0
        unit += 1
        if "shadow_maps" in self._names(prog):
            n = len(self.shadow_mats)
            for j, t in enumerate(self.shadow_tex):
                t.use(unit + 1 + j)
            arrays = {"shadow_maps": np.arange(unit + 1, unit + 1 + n, dtype="i4"),
                      **self._shadow_arrays}
            for name, arr in arrays.items():
                if name in self._names(prog):
                    prog[name].write(arr[:prog[name].array_length].tobytes())

    def _set_lights(self, prog) -> None:
        for name, arr in self._light_arrays.items():
            if name in self._names(prog):  # the compiler may shorten an array to the part in use
                prog[name].write(arr[:prog[name].array_length].tobytes())

    def _light_uniforms(self) -> dict[str, np.ndarray]:
        """The lights' uniform arrays (they change only with the scene)."""
        pos = np.zeros((4, 4), "f4")
        dirs = np.zeros((4, 3), "f4")
        col = np.zeros((4, 3), "f4")
        cone = np.zeros((4, 2), "f4")
        cast = np.zeros(4, "f4")
        for i, lt in enumerate(self.scene.lights):
            pos[i, :3] = lt.position
            dirs[i] = lt.unit_direction
            col[i] = np.asarray(lt.colour) * lt.intensity
            cone[i] = (math.cos(math.radians(lt.outer_deg)), math.cos(math.radians(lt.inner_deg)))
            cast[i] = 1.0 if lt.shadows else 0.0
        return {"l_pos": pos, "l_dir": dirs, "l_col": col, "l_cone": cone, "l_cast": cast}

    def _set_material(self, prog, mat, unit: int) -> None:
        vals = {"albedo": tuple(float(v) for v in mat.albedo), "ks": float(mat.specular),
                "shininess": float(mat.shininess), "reflectivity": float(mat.reflectivity),
                "ambient": tuple(float(v) for v in self.scene.ambient),
                "uv_scale": float(mat.uv_scale),
                "nm_on": 1.0 if mat.normal_map else 0.0}
        for k, v in vals.items():
            if k in self._names(prog):
                prog[k].value = v
        if "normal_tex" in self._names(prog):
            self._normal_texture(mat).use(unit)
            prog["normal_tex"].value = unit

    def _depth_ab(self, w_lo: float, w_hi: float, front_is_far: bool) -> tuple[float, float]:
        w_lo, w_hi = w_lo * 0.98, w_hi * 1.02
        b = 2.0 / (1.0 / w_lo - 1.0 / w_hi)
        if front_is_far:  # HPO: the viewers' side has the larger w
            return -1.0 - b / w_hi, b
        return 1.0 + b / w_hi, -b  # pinhole: the camera's side has the smaller w

    def _draw(self, centre, pinhole: bool, row: int, fbo, size, screen_lo, screen_size,
              depth_ab) -> bool:
        ctx = self.ctx
        fbo.use()
        fbo.viewport = (0, 0, *size)
        cull = "culling" in self.skips and not pinhole
        visible = []
        for o in self.objects:
            if not cull:
                visible.append((o, [(0, o.n_faces)]))
                continue
            key = (float(centre[0]), float(centre[1]), float(centre[2]))
            runs = o.runs.get(key)
            if runs is None:  # the geometry is still: once per module, then cached
                runs = []
                if frustum_visible(self.display, centre, o.lo, o.hi)[0]:
                    runs = _runs(frustum_visible(self.display, centre, o.chunk_lo, o.chunk_hi),
                                 o.chunk_first, o.chunk_count)
                o.runs[key] = runs
            self.stats.triangles_culled += o.n_faces - sum(n for _, n in runs)
            if runs:
                visible.append((o, runs))
        self.stats.draws_skipped += len(self.objects) - len(visible)
        bg = self.background8 / 255.0
        fbo.clear(float(bg[0]), float(bg[1]), float(bg[2]), 1.0, depth=1.0)
        if self.sky_vao is not None:
            ctx.disable(ctx.DEPTH_TEST)
            prog = self.sky_prog[pinhole]
            self._set_common(prog, centre, pinhole, screen_lo, screen_size, size, depth_ab, row)
            self._bind_shared(prog)
            self.sky_vao[pinhole].render(ctx.TRIANGLE_STRIP)
        if not visible:
            return False
        ctx.enable(ctx.DEPTH_TEST)
        ctx.disable(ctx.CULL_FACE)
        for o, runs in visible:
            key = self._key(o.mat, pinhole)
            prog = self._program(o.mat, pinhole)
            if key not in o.vaos:
                o.vaos[key] = _vao(ctx, prog, o)
            self._set_common(prog, centre, pinhole, screen_lo, screen_size, size, depth_ab, row)
            self._bind_shared(prog)
            self._set_lights(prog)
            self._set_material(prog, o.mat, unit=15)
            for first, count in runs:
                o.vaos[key].render(vertices=3 * count, first=3 * first)
            self.stats.draws += 1
        return True

    def render_module(self, module: int, t_s: float = 0.0) -> np.ndarray:
        """The image of one module, (H, W, 3) uint8 sRGB, row 0 at the top."""
        if self._released:
            raise RuntimeError("the renderer has been released")
        d = self.display
        if not 0 <= int(module) < d.n_modules:
            raise ValueError(f"module must be in [0, {d.n_modules}), got {module!r}")
        t0 = time.perf_counter()
        if "shadow_cache" not in self.skips:
            self._shadows_valid = False
        self._render_shadows()
        self._upload_camera(t_s)
        centre = self._module_pos[int(module)]
        pz = centre[2]
        depth_ab = self._depth_ab(self.lo[2] - pz, self.hi[2] - pz, front_is_far=True)
        size = (d.module_w, d.module_h)
        drawn = self._draw(centre, False, int(module), self.fbo, size,
                           (-d.screen_w_m / 2, -d.screen_h_m / 2), (d.screen_w_m, d.screen_h_m),
                           depth_ab)
        if drawn:
            self.stats.modules_rendered += 1
            self.stats.pixels_shaded += d.module_w * d.module_h
        else:
            self.stats.modules_skipped += 1
        fbo = self.fbo
        if self.warp is not None:
            self.warp.apply(self.colour_tex, int(module), self.warp_fbo)
            fbo = self.warp_fbo
        img = np.frombuffer(fbo.read(components=3), dtype=np.uint8).reshape(
            d.module_h, d.module_w, 3)[::-1]
        self._check(f"module {module}")
        self.stats.seconds += time.perf_counter() - t0
        return np.ascontiguousarray(img)

    def render(self, t_s: float = 0.0, modules=None) -> np.ndarray:
        """All (or the listed) modules' images: (M, H, W, 3) uint8."""
        ks = range(self.display.n_modules) if modules is None else list(modules)
        return np.stack([self.render_module(k, t_s) for k in ks])

    def render_views(self, xs, *, capture_z_m: float, width: int, height: int,
                     pixel_pitch_m: float, capture_y_m: float = 0.0,
                     t_s: float = 0.0) -> np.ndarray:
        """Pinhole views for a 1-axis light field: a camera at each ``(x, capture_y_m,
        capture_z_m)`` with a sheared frustum through a ``width`` x ``height`` window of
        ``pixel_pitch_m`` pixels centred on the screen (the focal plane). (N, H, W, 3) uint8.
        """
        if not capture_z_m > self.hi[2]:
            raise ValueError(f"the capture line (z = {capture_z_m}) must be in front of the "
                             f"scene (which reaches z = {self.hi[2]:.4g})")
        ctx = self.ctx
        tex = ctx.texture((width, height), 4)
        rb = ctx.depth_renderbuffer((width, height))
        fbo = ctx.framebuffer(color_attachments=[tex], depth_attachment=rb)
        try:
            self._render_shadows()
            self._upload_camera(t_s)
            sw, sh = width * pixel_pitch_m, height * pixel_pitch_m
            out = []
            for x in xs:
                c = np.array([float(x), float(capture_y_m), float(capture_z_m)])
                ab = self._depth_ab(c[2] - self.hi[2], c[2] - self.lo[2], front_is_far=False)
                self._draw(c, True, 0, fbo, (width, height), (-sw / 2, -sh / 2), (sw, sh), ab)
                img = np.frombuffer(fbo.read(components=3), dtype=np.uint8).reshape(
                    height, width, 3)[::-1]
                out.append(np.ascontiguousarray(img))
            self._check("light-field views")
            return np.stack(out)
        finally:
            self.fbo.use()  # not the framebuffer about to go (moderngl re-binds it later)
            for o in (fbo, rb, tex):
                o.release()

    # -- clean-up -------------------------------------------------------------------------
    def release(self) -> None:
        if self._released:
            return
        self._released = True
        if not self._own_ctx:
            # moderngl re-binds its current framebuffer after making a new one: leave a
            # shared context on the default framebuffer, not on one of ours about to go.
            self.ctx.detect_framebuffer(0).use()
        for o in getattr(self, "objects", []):
            o.release()
        for name in ("ox_tex", "env_tex", "camera_tex", "quad", "colour_tex", "depth_rb", "fbo",
                     "shadow_prog", "warp_tex", "warp_fbo", "_flat_normal"):
            obj = getattr(self, name, None)
            if obj is not None:
                obj.release()
        for lst in (getattr(self, "shadow_fbos", []), getattr(self, "shadow_tex", []),
                    list(getattr(self, "programs", {}).values()),
                    list(getattr(self, "normal_tex", {}).values())):
            for obj in lst:
                obj.release()
        if getattr(self, "sky_vao", None):
            for v in self.sky_vao.values():
                v.release()
            for p in self.sky_prog.values():
                p.release()
        if getattr(self, "warp", None) is not None:
            self.warp.release()
        if self._own_feed and self._feed is not None:
            self._feed.close()
        if self._own_ctx:
            self.ctx.release()

    def __enter__(self) -> Renderer:
        return self

    def __exit__(self, *exc) -> None:
        self.release()
