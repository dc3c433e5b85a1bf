r"""The GLSL of the rasterising HPO renderer, and how a program is put together from it.

The way pygfx keeps its shaders apart from its renderer: this module holds the sources and
the code that assembles them; :mod:`~renderer_sim.mixed_reality.raster` compiles, caches and
drives them.

* The vertex shader puts each vertex where HPO needs it (the horizontal centre of
  projection is the module, the vertical one the observer line) or, with ``PINHOLE``, where
  a camera sees it (:mod:`~renderer_sim.mixed_reality.projection`), and emits ``w`` for a
  depth of ``a + b / w``.
* The fragment shader shades in world space with the eye at the pixel's ray origin (read
  from the ray lookup table): Blinn-Phong per light, tangent-space normal maps, 3 x 3 PCF on
  the shadow maps, and Schlick-Fresnel reflections of the environment (the HDR probe and
  the camera image), then exposure, an optional Reinhard tone map and sRGB encoding.
* The skybox is drawn as geometry (``SKY``: the vertex shader's projection, depth at the far
  end; the probe projected onto the box, unlit) or as a full-screen lookup along each ray.
* A :class:`Variant` says which optional parts a program has; each is a ``#define``, and
  the lights are unrolled by type (:func:`light_code`), so that a program holds no code a
  material does not use. :class:`ProgramSources` assembles the vertex and fragment sources of
  a variant for one scene, and :func:`light_uniforms` the lights' uniform arrays.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass
from typing import NamedTuple

import numpy as np

from renderer_sim.mixed_reality.camera import CAMERA_GLSL
from renderer_sim.mixed_reality.colour import SRGB_GLSL
from renderer_sim.mixed_reality.gl import QUAD_VS
from renderer_sim.mixed_reality.scene import MAX_LIGHTS, Light

__all__ = ["CT_GLSL", "SHADOW_FS", "SHADOW_VS", "ProgramSources", "Variant", "light_code",
           "light_uniforms"]

_VS = """
#version 330
in vec3 in_pos;
#ifndef SKY
in vec3 in_normal;
in vec2 in_uv;
out vec3 v_normal;
out vec2 v_uv;
#endif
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
#ifdef SKY
    gl_Position.z = 0.999 * w;  // the far end (drawn first, without a depth test)
#else
    v_normal = in_normal;
    v_uv = in_uv;
#endif
#ifdef NORMAL_MAP
    v_tangent = in_tangent;
#endif
}
"""

SHADOW_VS = """
#version 330
in vec3 in_pos;
uniform mat4 mvp;
void main() { gl_Position = mvp * vec4(in_pos, 1.0); }
"""

SHADOW_FS = """
#version 330
void main() {}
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
#ifdef CAMERA_RIG
uniform samplerCube camera_tex;  // several cameras' blend (linear) and, in a, its weight
#else
uniform sampler2D camera_tex;
uniform float cam_tan;
uniform float cam_aspect;
#endif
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
#ifdef CAMERA_RIG
    vec4 ce = texture(camera_tex, r);
    e = mix(e, ce.rgb * cam_gain, ce.a * cam_mix * cam_on);
#else
    vec3 uvw = camera_uvw(r, cam_tan, cam_aspect);
    // an sRGB texture: GL decodes the texels to linear before it filters them
    vec3 cam = texture(camera_tex, uvw.xy).rgb * cam_gain;
    e = mix(e, cam, uvw.z * cam_mix * cam_on);
#endif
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

_SKY_GEOMETRY_FS = """
#version 330
%(defines)s
%(srgb)s
%(camera)s
%(common)s
%(env)s
in vec3 v_world;
uniform vec3 sky_eye;       // the probe is projected onto the box from here
void main() {
    colour = finish(texture(env_tex, normalize(v_world - sky_eye)).rgb * env_intensity);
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
uniform vec4 l_pos[%(n_lights)d];      // xyz: position (spot, point)
uniform vec3 l_dir[%(n_lights)d];      // unit direction the light travels (directional, spot)
uniform vec3 l_col[%(n_lights)d];      // colour * intensity
uniform vec2 l_cone[%(n_lights)d];     // cos(outer), cos(inner)
uniform float l_cast[%(n_lights)d];    // 1: the light casts shadows (0 only with skips off)
#if defined(NORMAL_MAP) || defined(ALBEDO_MAP)
uniform float uv_scale;
#endif
#ifdef NORMAL_MAP
uniform sampler2D normal_tex;
uniform float nm_on;
in vec4 v_tangent;
#endif
#ifdef ALBEDO_MAP
uniform sampler2D albedo_tex;   // sRGB (decoded before filtering) or linear float
uniform float am_on;
#endif
%(ct)s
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
    vec3 kd = albedo;
#ifdef ALBEDO_MAP
    kd *= mix(vec3(1.0), texture(albedo_tex, v_uv * uv_scale).rgb, am_on);
#endif
#ifdef COOK_TORRANCE
    vec3 f0 = mix(vec3(0.04), kd, metallic);
    kd *= 1.0 - metallic;
#endif
    vec3 c = kd * ambient;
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
        c += vis * atten * l_col[%(i)d] * (%(terms)s);
    }
"""

#: Cook-Torrance (:mod:`~renderer_sim.mixed_reality.brdf`): GGX D times the height-correlated
#: Smith-GGX visibility V = G2 / (4 n.l n.v) in Lagarde's form, Schlick's F. ``ggx_dv`` is
#: also what :mod:`~renderer_sim.mixed_reality.furnace` integrates on the GL.
CT_GLSL = """
const float CT_PI = 3.14159265358979;
float ggx_dv(float ndl, float ndv, float ndh, float a) {
    float a2 = a * a;
    float q = ndh * ndh * (a2 - 1.0) + 1.0;
    float vl = ndv * sqrt(ndl * ndl * (1.0 - a2) + a2);
    float vv = ndl * sqrt(ndv * ndv * (1.0 - a2) + a2);
    return a2 / (CT_PI * q * q) * 0.5 / max(vl + vv, 1e-12);
}
"""

_CT_FS = """
#ifdef COOK_TORRANCE
uniform float roughness;
uniform float metallic;
""" + CT_GLSL + """
// pi f_s n.l per unit of light (a light's colour is pi times its irradiance, brdf.py)
vec3 ct_spec(vec3 n, vec3 v, vec3 l, vec3 h, vec3 f0) {
    float ndl = max(dot(n, l), 0.0);
    float ndv = max(dot(n, v), 1e-4);
    vec3 f = f0 + (1.0 - f0) * pow(1.0 - max(dot(v, h), 0.0), 5.0);
    return CT_PI * ggx_dv(ndl, ndv, max(dot(n, h), 0.0), roughness * roughness) * ndl * f;
}
#endif
"""

_CT_TERMS = "kd * ndl + ct_spec(n, v, l, h, f0)"
_BP_TERMS = "kd * ndl + ks * pow(max(dot(n, h), 0.0), shininess)"


def light_code(lights: Sequence[Light], shadow_first: Sequence[int], with_shadows: bool,
               cook_torrance: bool = False) -> str:
    """The fragment shader's lighting, unrolled: for each light its vector and attenuation
    by type, its shadow lookup (``with_shadows`` and ``shadow_first[i] >= 0``: the light's
    first map; a point light has six, one per cube face) and its Blinn-Phong terms (or,
    with ``cook_torrance``, the diffuse and Cook-Torrance terms)."""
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
        out.append(code + _LIGHT_SHADE % {"i": i, "shadow": shadow, "terms": (
            _CT_TERMS if cook_torrance else _BP_TERMS)})
    return "".join(out)



def light_uniforms(lights: Sequence[Light]) -> dict[str, np.ndarray]:
    """The lights' uniform arrays (``l_pos``, ``l_dir``, ``l_col``, ``l_cone``, ``l_cast``),
    float32, :data:`~renderer_sim.mixed_reality.scene.MAX_LIGHTS` long (or as long as
    ``lights``, where more are given: the lights estimated from the camera,
    :mod:`~renderer_sim.mixed_reality.camera_lighting`)."""
    n = max(MAX_LIGHTS, len(lights))
    pos = np.zeros((n, 4), "f4")
    dirs = np.zeros((n, 3), "f4")
    col = np.zeros((n, 3), "f4")
    cone = np.zeros((n, 2), "f4")
    cast = np.zeros(n, "f4")
    for i, lt in enumerate(lights):
        pos[i, :3] = lt.position
        dirs[i] = lt.unit_direction
        col[i] = np.asarray(lt.colour) * lt.intensity
        cone[i] = (math.cos(math.radians(lt.outer_deg)), math.cos(math.radians(lt.inner_deg)))
        cast[i] = 1.0 if lt.shadows else 0.0
    return {"l_pos": pos, "l_dir": dirs, "l_col": col, "l_cone": cone, "l_cast": cast}


class Variant(NamedTuple):
    """Which optional parts a program has (each a ``#define``): a pinhole camera instead of
    a module, shadow lookups, Schlick reflections, the light probe and the camera image in
    them, a tangent frame for a normal map, an albedo (colour) texture, Cook-Torrance in
    place of Blinn-Phong (a material's BRDF: never compiled for a Blinn-Phong material), and
    the camera as several cameras' cube map instead of one picture."""

    pinhole: bool
    shadows: bool
    reflect: bool
    environment: bool
    camera: bool
    normal_map: bool
    albedo_map: bool = False
    cook_torrance: bool = False
    camera_rig: bool = False

    @property
    def name(self) -> str:
        """The parts that are on, joined by ``+`` (``"plain"`` for none)."""
        return "+".join(f for f, on in zip(self._fields, self, strict=True) if on) or "plain"


@dataclass(frozen=True)
class ProgramSources:
    """The shader sources of one scene's programs.

    Parameters
    ----------
    lights : sequence of Light
    shadow_first : sequence of int
        Per light, the index of its first shadow map, -1 for none.
    n_maps : int
        How many shadow maps there are (the length of the shadow arrays; at least 1).
    shadow_size : int
        The shadow maps' size, texels (the PCF step).
    reinhard : bool
        Tone-map with Reinhard's operator before the sRGB encoding.
    """

    lights: tuple[Light, ...]
    shadow_first: tuple[int, ...]
    n_maps: int
    shadow_size: int
    reinhard: bool

    def defines(self, variant: Variant) -> str:
        """The ``#define`` lines of a variant (and of the tone map)."""
        names = [("PINHOLE", variant.pinhole), ("SHADOWS", variant.shadows),
                 ("REFLECT", variant.reflect), ("ENVIRONMENT", variant.environment),
                 ("CAMERA", variant.camera), ("NORMAL_MAP", variant.normal_map),
                 ("ALBEDO_MAP", variant.albedo_map), ("COOK_TORRANCE", variant.cook_torrance),
                 ("CAMERA_RIG", variant.camera and variant.camera_rig),
                 ("REINHARD", self.reinhard)]
        return "\n".join(f"#define {n}" for n, on in names if on)

    def _parts(self, variant: Variant) -> dict[str, str | int]:
        return {"defines": self.defines(variant), "srgb": SRGB_GLSL, "camera": CAMERA_GLSL,
                "common": _COMMON, "env": _ENV,
                "ct": _CT_FS if variant.cook_torrance else "",
                "n_lights": max(MAX_LIGHTS, len(self.lights)), "n_maps": self.n_maps,
                "size": self.shadow_size}

    def surface(self, variant: Variant) -> tuple[str, str]:
        """``(vertex shader, fragment shader)`` of an object's program."""
        parts = self._parts(variant)
        parts["lights"] = light_code(self.lights, self.shadow_first, variant.shadows,
                                     variant.cook_torrance)
        vs = self.defines(variant) + "\n" + _VS.replace("#version 330", "")
        return "#version 330\n" + vs, _FS % parts

    def sky(self, pinhole: bool) -> tuple[str, str]:
        """``(vertex shader, fragment shader)`` of the skybox pass as a lookup (a
        full-screen quad: the probe at infinity along each pixel's ray)."""
        variant = Variant(pinhole, False, False, True, False, False)
        return QUAD_VS, _SKY_FS % self._parts(variant)

    def sky_geometry(self, pinhole: bool) -> tuple[str, str]:
        """``(vertex shader, fragment shader)`` of the skybox as geometry
        (:mod:`~renderer_sim.mixed_reality.skybox`): the objects' projection, the probe
        projected onto the box, no lighting."""
        variant = Variant(pinhole, False, False, True, False, False)
        defines = "#define SKY\n" + self.defines(variant)
        vs = defines + "\n" + _VS.replace("#version 330", "")
        return "#version 330\n" + vs, _SKY_GEOMETRY_FS % self._parts(variant)
