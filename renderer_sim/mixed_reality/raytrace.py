r"""Ray casting along the display's exact LUT rays: a numpy reference and the same on the GPU.

For every module pixel the ray of :meth:`HPODisplay.ray_lut` is intersected with an analytic
scene (spheres and one horizontal floor plane) and shaded with Blinn-Phong in world space,
the eye at the ray's origin on the observer line:

.. math::

    c = k_d\,(a + \max(0, n\cdot l)) + k_s \max(0, n\cdot h)^{s}\,[n\cdot l > 0],
    \qquad h = \frac{l + v}{\lVert l + v\rVert},

with albedo :math:`k_d`, ambient :math:`a`, one directional light :math:`l` (unit, towards the
light), the view vector :math:`v = -\hat d`, specular :math:`k_s` and shininess :math:`s`.
Colours are linear; rays that hit nothing get the background colour.

:func:`trace_reference` is float64 numpy: the reference the rasterising renderer is measured
against. :func:`trace_gl` runs the same arithmetic in a fragment shader on moderngl (headless
EGL), with the ray LUT uploaded as float32 textures: it checks the textures and the GL path
against the reference.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import TYPE_CHECKING

import numpy as np

from renderer_sim._errors import RendererInputError
from renderer_sim.mixed_reality.gl import (
    GLUnavailable,
    bind_default_framebuffer,
    create_context,
    quad_buffer,
    write_uniform_arrays,
)
from renderer_sim.mixed_reality.hpo import HPODisplay

if TYPE_CHECKING:
    import moderngl

# GLUnavailable and create_context live in .gl; they are importable from here as before.
__all__ = ["GLUnavailable", "Scene", "Sphere", "create_context", "module_rays",
           "trace_gl", "trace_reference"]

MAX_SPHERES = 8


@dataclass(frozen=True)
class Sphere:
    centre: tuple[float, float, float]
    radius: float
    albedo: tuple[float, float, float] = (0.8, 0.8, 0.8)
    specular: float = 0.3
    shininess: float = 32.0


@dataclass(frozen=True)
class Scene:
    """Spheres, an optional floor at ``y = floor_y`` and one directional light."""

    spheres: tuple[Sphere, ...] = ()
    floor_y: float | None = None
    floor_albedo: tuple[float, float, float] = (0.5, 0.5, 0.5)
    light_dir: tuple[float, float, float] = (0.3, 1.0, 0.6)
    ambient: float = 0.1
    background: tuple[float, float, float] = (0.05, 0.05, 0.08)
    _l: np.ndarray = field(init=False, repr=False, compare=False)  # the unit light vector

    def __post_init__(self) -> None:
        if len(self.spheres) > MAX_SPHERES:
            raise RendererInputError(f"at most {MAX_SPHERES} spheres, got {len(self.spheres)}")
        for s in self.spheres:
            if not s.radius > 0:
                raise RendererInputError(f"a sphere's radius must be > 0, got {s.radius!r}")
        light = np.asarray(self.light_dir, dtype=np.float64)
        n = float(np.linalg.norm(light))
        if not n > 0:
            raise RendererInputError("light_dir must be a non-zero vector")
        object.__setattr__(self, "_l", light / n)


def module_rays(display: HPODisplay, module: int) -> tuple[np.ndarray, np.ndarray]:
    """World-space ray origins and unit directions (H, W, 3) float64 of one module."""
    ox, d = display.ray_lut(module)
    o = np.empty(ox.shape + (3,))
    o[..., 0] = ox
    o[..., 1] = display.observer_h_m
    o[..., 2] = display.observer_d_m
    return o, d.astype(np.float64)


def trace_reference(origins: np.ndarray, dirs: np.ndarray, scene: Scene) -> np.ndarray:
    """Linear RGB (..., 3) float64 of each ray (see the module notes)."""
    o = np.asarray(origins, dtype=np.float64)
    d = np.asarray(dirs, dtype=np.float64)
    shape = o.shape[:-1]
    o = o.reshape(-1, 3)
    d = d.reshape(-1, 3)
    t_best = np.full(o.shape[0], np.inf)
    normal = np.zeros_like(o)
    albedo = np.tile(np.asarray(scene.background, dtype=np.float64), (o.shape[0], 1))
    spec = np.zeros(o.shape[0])
    shin = np.ones(o.shape[0])
    hit_any = np.zeros(o.shape[0], dtype=bool)
    for s in scene.spheres:
        c = np.asarray(s.centre, dtype=np.float64)
        oc = o - c
        b = np.einsum("ij,ij->i", oc, d)
        cc = np.einsum("ij,ij->i", oc, oc) - s.radius**2
        disc = b * b - cc
        ok = disc >= 0
        t = np.where(ok, -b - np.sqrt(np.where(ok, disc, 0.0)), np.inf)
        t = np.where(t > 1e-9, t, np.inf)
        better = t < t_best
        t_best = np.where(better, t, t_best)
        p = o + np.where(better, t_best, 0.0)[:, None] * d  # misses: inf * 0 avoided
        normal = np.where(better[:, None], (p - c) / s.radius, normal)
        albedo = np.where(better[:, None], np.asarray(s.albedo), albedo)
        spec = np.where(better, s.specular, spec)
        shin = np.where(better, s.shininess, shin)
        hit_any |= better
    if scene.floor_y is not None:
        with np.errstate(divide="ignore", invalid="ignore"):
            t = (scene.floor_y - o[:, 1]) / d[:, 1]
        t = np.where(np.isfinite(t) & (t > 1e-9), t, np.inf)
        better = t < t_best
        t_best = np.where(better, t, t_best)
        normal = np.where(better[:, None], np.array([0.0, 1.0, 0.0]), normal)
        albedo = np.where(better[:, None], np.asarray(scene.floor_albedo), albedo)
        spec = np.where(better, 0.0, spec)
        shin = np.where(better, 1.0, shin)
        hit_any |= better
    light = scene._l
    ndl = normal @ light
    v = -d
    h = light[None, :] + v
    h /= np.maximum(np.linalg.norm(h, axis=1, keepdims=True), 1e-300)
    ndh = np.maximum(np.einsum("ij,ij->i", normal, h), 0.0)
    with np.errstate(under="ignore"):
        specular = np.where(ndl > 0, spec * ndh**shin, 0.0)
    col = albedo * (scene.ambient + np.maximum(ndl, 0.0))[:, None] + specular[:, None]
    col = np.where(hit_any[:, None], col, np.asarray(scene.background, dtype=np.float64))
    return col.reshape(shape + (3,))


_VS = """
#version 330
in vec2 pos;
out vec2 uv;
void main() { uv = pos * 0.5 + 0.5; gl_Position = vec4(pos, 0.0, 1.0); }
"""

_FS = """
#version 330
uniform sampler2D ox_tex;
uniform sampler2D dir_tex;
uniform float obs_h;
uniform float obs_d;
uniform int n_spheres;
uniform vec4 spheres[%(n)d];        // centre xyz, radius
uniform vec3 sph_albedo[%(n)d];
uniform vec2 sph_spec[%(n)d];       // specular, shininess
uniform int has_floor;
uniform float floor_y;
uniform vec3 floor_albedo;
uniform vec3 light;
uniform float ambient;
uniform vec3 background;
in vec2 uv;
out vec4 colour;
void main() {
    ivec2 px = ivec2(gl_FragCoord.xy);
    float ox = texelFetch(ox_tex, px, 0).r;
    vec3 d = texelFetch(dir_tex, px, 0).rgb;
    vec3 o = vec3(ox, obs_h, obs_d);
    float t_best = 1e30;
    vec3 n = vec3(0.0);
    vec3 alb = background;
    float ks = 0.0;
    float sh = 1.0;
    bool hit = false;
    for (int i = 0; i < n_spheres; ++i) {
        vec3 oc = o - spheres[i].xyz;
        float b = dot(oc, d);
        float c = dot(oc, oc) - spheres[i].w * spheres[i].w;
        float disc = b * b - c;
        if (disc >= 0.0) {
            float t = -b - sqrt(disc);
            if (t > 1e-9 && t < t_best) {
                t_best = t;
                n = (o + t * d - spheres[i].xyz) / spheres[i].w;
                alb = sph_albedo[i]; ks = sph_spec[i].x; sh = sph_spec[i].y; hit = true;
            }
        }
    }
    if (has_floor == 1 && d.y != 0.0) {
        float t = (floor_y - o.y) / d.y;
        if (t > 1e-9 && t < t_best) {
            t_best = t; n = vec3(0.0, 1.0, 0.0); alb = floor_albedo; ks = 0.0; sh = 1.0;
            hit = true;
        }
    }
    if (!hit) { colour = vec4(background, 1.0); return; }
    float ndl = dot(n, light);
    vec3 h = normalize(light - d);
    float spec = ndl > 0.0 ? ks * pow(max(dot(n, h), 0.0), sh) : 0.0;
    colour = vec4(alb * (ambient + max(ndl, 0.0)) + vec3(spec), 1.0);
}
"""


def trace_gl(display: HPODisplay, module: int, scene: Scene, *,
             ctx: moderngl.Context | None = None) -> np.ndarray:
    """:func:`trace_reference` for one module on the GPU: (H, W, 3) float32 linear RGB.

    Row 0 is the module image's top row, as in :meth:`HPODisplay.ray_lut`.
    """
    own = ctx is None
    ctx = ctx or create_context()
    try:
        ox, d = display.ray_lut(module)
        h, w = ox.shape
        # GL's texture rows run bottom-up: flip so that texel (x, y) is LUT row H-1-y.
        t_ox = ctx.texture((w, h), 1, np.ascontiguousarray(ox[::-1]).tobytes(), dtype="f4")
        t_d = ctx.texture((w, h), 3, np.ascontiguousarray(d[::-1]).tobytes(), dtype="f4")
        prog = ctx.program(vertex_shader=_VS, fragment_shader=_FS % {"n": MAX_SPHERES})
        quad = quad_buffer(ctx)
        vao = ctx.vertex_array(prog, [(quad, "2f", "pos")])
        out = ctx.texture((w, h), 4, dtype="f4")
        fbo = ctx.framebuffer(color_attachments=[out])
        sp = np.zeros((MAX_SPHERES, 4), dtype="f4")
        al = np.zeros((MAX_SPHERES, 3), dtype="f4")
        ss = np.ones((MAX_SPHERES, 2), dtype="f4")
        for i, s in enumerate(scene.spheres):
            sp[i] = (*s.centre, s.radius)
            al[i] = s.albedo
            ss[i] = (s.specular, s.shininess)
        prog["ox_tex"] = 0
        prog["dir_tex"] = 1
        prog["obs_h"] = float(display.observer_h_m)
        prog["obs_d"] = float(display.observer_d_m)
        prog["n_spheres"] = len(scene.spheres)
        if scene.spheres:
            write_uniform_arrays(prog, {"spheres": sp, "sph_albedo": al, "sph_spec": ss},
                                 frozenset(prog))
        prog["has_floor"] = int(scene.floor_y is not None)
        prog["floor_y"] = float(scene.floor_y or 0.0)
        prog["floor_albedo"] = tuple(float(v) for v in scene.floor_albedo)
        prog["light"] = tuple(float(v) for v in scene._l)
        prog["ambient"] = float(scene.ambient)
        prog["background"] = tuple(float(v) for v in scene.background)
        fbo.use()
        fbo.viewport = (0, 0, w, h)
        t_ox.use(0)
        t_d.use(1)
        vao.render(ctx.TRIANGLE_STRIP)
        img = np.frombuffer(fbo.read(components=4, dtype="f4"), dtype="f4").reshape(h, w, 4)
        bind_default_framebuffer(ctx)  # moderngl would re-bind the released one later
        for obj in (vao, quad, prog, fbo, out, t_ox, t_d):
            obj.release()
        return img[::-1, :, :3].copy()
    finally:
        if own:
            ctx.release()
