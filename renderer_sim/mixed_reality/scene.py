r"""Mixed-reality scenes: objects, materials, lights, the environment and the camera feed.

A scene is read from a TOML or JSON file, or is one of the built-in scenes
(:data:`BUILTIN_SCENES`, which are written in the same format). Every key is checked: an
unknown key, a wrong type or a missing mesh file raises :class:`ValueError` (or
:class:`FileNotFoundError`) naming the file and the key.

File format (TOML shown; JSON has the same structure)::

    name = "my-scene"
    screen_w_m = 0.2        # the screen width the scene was laid out for; it is scaled
                            # uniformly to the display it is rendered on
    tessellation_m = 0.01   # default maximum edge length (at screen_w_m)
    ambient = [0.03, 0.03, 0.03]       # linear RGB
    background = [0.02, 0.02, 0.03]    # linear RGB, where no skybox is drawn
    exposure = 1.0
    tone_map = "none"       # or "reinhard"

    [environment]           # optional: an HDR light probe (linear), also the skybox
    probe = "studio"        # "studio", "sky" or a file (.npy cube faces, .hdr/.exr)
    intensity = 1.0
    skybox = true
    skybox_mode = "geometry"  # the probe on a box at the display's far end (skybox.py),
                              # or "lookup": the probe at infinity along each ray

    [camera]                # optional: the live camera, reflected by reflective materials
    source = "synthetic"    # "synthetic", "synthetic:WxH", "video:PATH", "webcam[:N]"
    fov_deg = 70.0
    mix = 0.8               # how much of the environment the camera replaces
    gain = 1.0
    lights = 16             # optional: K directional lights estimated from the camera image
    # or several cameras, blended into one map (camera_rig), [camera] keeping mix and gain:
    # [[cameras]]  source = "video:left.mp4"  direction = [-1, 0, 1]  up = [0, 1, 0]  fov_deg = 90

    [materials.steel]       # albedo linear RGB; reflectivity is Schlick's F0 (0: matte)
    albedo = [0.6, 0.6, 0.65]
    specular = 0.5
    shininess = 64.0
    reflectivity = 0.6
    normal_map = "bumps"    # "bumps", "ripples" or a .png/.jpg/.exr file (tangent space,
                            # linear, x along +u, y along +v: green up; see textures.py)
    albedo_map = "wood.png" # optional colour texture: a .png/.jpg/.jpeg file (8-bit sRGB,
                            # decoded to linear by the GL before filtering, mipmapped) or
                            # an .exr file (linear); it multiplies albedo; uv as normal_map
    uv_scale = 1.0          # texture coordinates times this, for normal_map and albedo_map
    brdf = "blinn-phong"    # or "cook-torrance" with roughness and metallic instead of
                            # specular and shininess (brdf.py: GGX, Smith, Schlick)

    [[objects]]
    name = "vase"
    mesh = "torus"          # a primitive (plane, box, sphere, cylinder, torus) or a file
    params = { major = 0.03, minor = 0.012 }   # the primitive's parameters
    material = "steel"
    position = [0.0, -0.03, -0.05]
    rotation_deg = [90.0, 0.0, 0.0]   # about x, then y, then z
    scale = 1.0
    cast_shadows = true

    [[lights]]
    type = "spot"           # "directional", "spot" or "point"
    position = [0.0, 0.1, 0.05]        # spot and point
    direction = [0.0, -1.0, -0.5]      # directional and spot: where the light travels
    colour = [1.0, 0.95, 0.9]
    intensity = 0.02        # directional: irradiance; spot, point: intensity (1/d^2)
    inner_deg = 20.0        # spot cone half-angles
    outer_deg = 30.0
    shadows = true

    [[animation.objects]]   # optional: motion, for render --frames N --fps F (animation.py)
    name = "vase"           # an object above
    move_m_s = [0.01, 0.0, 0.0]        # metres per second, scaled with the scene
    spin_deg_s = [0.0, 90.0, 0.0]      # degrees per second about x, then y, then z, about
                                       # the centre of the object's bounds

    [[animation.lights]]
    light = 0               # the index of a light above
    turn_deg_s = 30.0       # its direction turns this fast about `axis` (right-handed)
    axis = [0.0, 1.0, 0.0]
    pivot = [0.0, 0.0, -0.06]          # optional: its position orbits this point too (a
                                       # point light turns only about a pivot)

Coordinates are the display's: the screen is the plane z = 0, y up, the viewers at z > 0;
objects behind the screen (z < 0) sit "inside" the display, as in a museum case.
"""

from __future__ import annotations

import json
import math
import os
import tomllib
from dataclasses import dataclass, field, replace
from typing import Any

import numpy as np

from renderer_sim._errors import RendererFileNotFoundError, RendererInputError
from renderer_sim.mixed_reality.animation import Animation, parse_animation
from renderer_sim.mixed_reality.brdf import parse_brdf
from renderer_sim.mixed_reality.environment import PROBES
from renderer_sim.mixed_reality.hpo import HPODisplay
from renderer_sim.mixed_reality.limits import ResourceLimitError
from renderer_sim.mixed_reality.mesh import PRIMITIVES, Mesh, load_mesh_file, make_primitive
from renderer_sim.mixed_reality.scene_camera import parse_camera
from renderer_sim.mixed_reality.skybox import SKYBOX_MODES
from renderer_sim.mixed_reality.textures import check_texture_path, read_texture

__all__ = ["BUILTIN_SCENES", "NORMAL_MAPS", "CameraSpec", "Environment", "Light", "MRScene",
           "Material", "SceneObject", "load_scene", "normal_map_image", "parse_scene",
           "scene_names"]

MAX_LIGHTS = 4
#: Formerly the most shadow maps a scene could have; the renderer now allocates texture
#: units from the GL's GL_MAX_TEXTURE_IMAGE_UNITS (:mod:`.units`) and refuses what it cannot.
MAX_SHADOW_MAPS = 8
NORMAL_MAPS = ("bumps", "ripples")


@dataclass(frozen=True)
class Material:
    name: str = "default"
    albedo: tuple[float, float, float] = (0.8, 0.8, 0.8)
    specular: float = 0.2
    shininess: float = 32.0
    reflectivity: float = 0.0
    normal_map: str | None = None
    uv_scale: float = 1.0
    albedo_map: str | None = None
    #: Texture maps mipmapped (trilinear, anisotropic where the GL has it); False: level 0
    #: with LINEAR filtering only, as the reference samples (the geometry probe's checker).
    mipmaps: bool = True
    #: "blinn-phong" or "cook-torrance" (:mod:`.brdf`; roughness and metallic are its keys).
    brdf: str = "blinn-phong"
    roughness: float = 0.5
    metallic: float = 0.0


@dataclass(frozen=True)
class Light:
    type: str = "directional"
    position: tuple[float, float, float] = (0.0, 1.0, 1.0)
    direction: tuple[float, float, float] = (0.0, -1.0, -1.0)
    colour: tuple[float, float, float] = (1.0, 1.0, 1.0)
    intensity: float = 1.0
    inner_deg: float = 20.0
    outer_deg: float = 30.0
    shadows: bool = True

    @property
    def unit_direction(self) -> np.ndarray:
        d = np.asarray(self.direction, dtype=np.float64)
        return d / np.linalg.norm(d)

    @property
    def n_shadow_maps(self) -> int:
        if not self.shadows:
            return 0
        return 6 if self.type == "point" else 1


@dataclass(frozen=True, eq=False)
class SceneObject:
    name: str
    mesh: Mesh
    material: Material
    source: str = ""
    cast_shadows: bool = True


@dataclass(frozen=True)
class Environment:
    probe: str | None = None
    intensity: float = 1.0
    skybox: bool = True
    skybox_mode: str = "geometry"


@dataclass(frozen=True)
class CameraSpec:
    source: str | None = None
    fov_deg: float = 70.0
    mix: float = 0.8
    gain: float = 1.0
    #: ``[[cameras]]``: several cameras blended into one map (camera_rig); source is None.
    rig: tuple[Any, ...] = ()
    #: K lights estimated from the camera image (camera_lighting); 0: none.
    lights: int = 0
    light_smoothing: float = 0.5
    light_shadows: int | None = None


@dataclass(frozen=True, eq=False)
class MRScene:
    """A parsed scene (see the module notes). Coordinates are in metres for a screen
    ``screen_w_m`` wide; :meth:`scaled` fits them to a display."""

    name: str
    objects: tuple[SceneObject, ...]
    lights: tuple[Light, ...] = ()
    ambient: tuple[float, float, float] = (0.03, 0.03, 0.03)
    background: tuple[float, float, float] = (0.02, 0.02, 0.03)
    environment: Environment = field(default_factory=Environment)
    camera: CameraSpec = field(default_factory=CameraSpec)
    tessellation_m: float = 0.01
    screen_w_m: float = 0.2
    exposure: float = 1.0
    tone_map: str = "none"
    base_dir: str = "."
    #: Motion over time (:mod:`~renderer_sim.mixed_reality.animation`); empty: still.
    animation: Animation = field(default_factory=Animation)

    # -- what the scene needs --------------------------------------------------------------
    @property
    def shadow_lights(self) -> tuple[Light, ...]:
        return tuple(lt for lt in self.lights if lt.shadows)

    @property
    def reflective(self) -> bool:
        return any(o.material.reflectivity > 0 for o in self.objects)

    @property
    def uses_camera(self) -> bool:
        return self.reflective and (self.camera.source is not None or bool(self.camera.rig))

    @property
    def has_probe(self) -> bool:
        return self.environment.probe is not None

    @property
    def has_skybox(self) -> bool:
        return self.has_probe and self.environment.skybox

    @property
    def uses_normal_maps(self) -> bool:
        return any(o.material.normal_map for o in self.objects)

    @property
    def uses_albedo_maps(self) -> bool:
        return any(o.material.albedo_map for o in self.objects)

    def features(self) -> dict[str, bool]:
        """Which optional parts of the renderer the scene needs."""
        return {"shadows": bool(self.shadow_lights), "reflections": self.reflective,
                "camera": self.uses_camera, "normal_maps": self.uses_normal_maps,
                "skybox": self.has_skybox}

    def bounds(self) -> tuple[np.ndarray, np.ndarray]:
        lo = np.min([o.mesh.bounds()[0] for o in self.objects], axis=0)
        hi = np.max([o.mesh.bounds()[1] for o in self.objects], axis=0)
        return lo, hi

    def fit_scale(self, display: HPODisplay) -> float:
        """The uniform scale that fits the scene to an :class:`HPODisplay`: the ratio of the
        screen widths, reduced where the scaled scene would reach beyond 85 % of the depth
        between the screen and the modules (or the observer line)."""
        s = display.screen_w_m / self.screen_w_m
        lo, hi = self.bounds()
        if lo[2] < 0:
            s = min(s, 0.85 * display.module_z_m / -lo[2])
        if hi[2] > 0:
            s = min(s, 0.85 * display.observer_d_m / hi[2])
        return s

    def fitted(self, display: HPODisplay) -> MRScene:
        """The scene scaled by :meth:`fit_scale` for ``display``."""
        return self.scaled(self.screen_w_m * self.fit_scale(display))

    def scaled(self, screen_w_m: float) -> MRScene:
        """The scene scaled uniformly by ``screen_w_m / self.screen_w_m``."""
        s = float(screen_w_m) / self.screen_w_m
        if s == 1.0:
            return self
        objs = tuple(replace(o, mesh=o.mesh.transformed(scale=s)) for o in self.objects)
        lights = tuple(replace(lt, position=_scaled3(lt.position, s),
                               intensity=lt.intensity * (s * s if lt.type != "directional"
                                                         else 1.0))
                       for lt in self.lights)
        return replace(self, objects=objs, lights=lights, screen_w_m=float(screen_w_m),
                       tessellation_m=self.tessellation_m * s,
                       animation=self.animation.scaled(s))


def _scaled3(v: tuple[float, float, float], s: float) -> tuple[float, float, float]:
    return float(v[0]) * s, float(v[1]) * s, float(v[2]) * s


# -- normal maps ------------------------------------------------------------------------------

def normal_map_image(spec: str, base_dir: str = ".", size: int = 256) -> np.ndarray:
    """A tangent-space normal map as a picture, row 0 at the top (the convention of
    :mod:`~renderer_sim.mixed_reality.textures`: x along +u, y along +v, up in the picture):
    a built-in name (:data:`NORMAL_MAPS`; (H, W, 3) uint8, ``n = 2 c / 255 - 1``) or a
    ``.png``, ``.jpg``/``.jpeg`` (uint8, the same encoding) or ``.exr`` file (float32,
    ``n = 2 c - 1``)."""
    if spec in NORMAL_MAPS:
        u = (np.arange(size) + 0.5) / size
        uu, vv = np.meshgrid(u, u)
        if spec == "bumps":  # a 4 x 4 grid of smooth bumps
            fx, fy = np.sin(8 * np.pi * uu), np.sin(8 * np.pi * vv)
            dhdu = 0.6 * np.cos(8 * np.pi * uu) * fy
            dhdv = 0.6 * fx * np.cos(8 * np.pi * vv)
        else:  # concentric ripples around the centre
            r = np.hypot(uu - 0.5, vv - 0.5)
            g = 0.5 * np.cos(24 * np.pi * r)
            rs = np.maximum(r, 1e-9)
            dhdu, dhdv = g * (uu - 0.5) / rs, g * (vv - 0.5) / rs
        n = np.stack([-dhdu, -dhdv, np.ones_like(uu)], axis=-1)
        n /= np.linalg.norm(n, axis=-1, keepdims=True)
        # computed at [v, u] (v up); a picture has v = 1 in row 0
        return np.ascontiguousarray(np.rint((n * 0.5 + 0.5) * 255).astype(np.uint8)[::-1])
    path = spec if os.path.isabs(spec) else os.path.join(base_dir, spec)
    if not os.path.isfile(path):
        raise RendererFileNotFoundError(f"{path}: no such normal map (built-in maps: "
                                        f"{', '.join(NORMAL_MAPS)})")
    return read_texture(path, "normal map")


# -- parsing ----------------------------------------------------------------------------------

_TOP = {"name", "screen_w_m", "tessellation_m", "ambient", "background", "exposure",
        "tone_map", "environment", "camera", "cameras", "materials", "objects", "lights",
        "animation"}
_ENV = {"probe", "intensity", "skybox", "skybox_mode"}
_MAT = {"albedo", "specular", "shininess", "reflectivity", "normal_map", "uv_scale",
        "albedo_map", "brdf", "roughness", "metallic"}
_OBJ = {"name", "mesh", "params", "material", "position", "rotation_deg", "scale",
        "cast_shadows"}
_LIGHT = {"type", "position", "direction", "colour", "intensity", "inner_deg", "outer_deg",
          "shadows"}


class _Ctx:
    def __init__(self, source: str):
        self.source = source

    def err(self, where: str, msg: str) -> RendererInputError:
        return RendererInputError(f"{self.source}: {where}: {msg}" if where
                                  else f"{self.source}: {msg}")

    def table(self, v: Any, where: str, allowed: set[str]) -> dict:
        if not isinstance(v, dict):
            raise self.err(where, f"must be a table, got {type(v).__name__}")
        unknown = sorted(set(v) - allowed)
        if unknown:
            raise self.err(where, f"unknown key {unknown[0]!r} (allowed: "
                                  f"{', '.join(sorted(allowed))})")
        return v

    def number(self, v: Any, where: str, *, lo: float | None = None, hi: float | None = None,
               lo_open: bool = False) -> float:
        if isinstance(v, bool) or not isinstance(v, int | float) or not math.isfinite(v):
            raise self.err(where, f"must be a finite number, got {v!r}")
        if lo is not None and (v < lo or (lo_open and v == lo)):
            raise self.err(where, f"must be {'>' if lo_open else '>='} {lo}, got {v!r}")
        if hi is not None and v > hi:
            raise self.err(where, f"must be <= {hi}, got {v!r}")
        return float(v)

    def vec3(self, v: Any, where: str, *, nonneg: bool = False,
             nonzero: bool = False) -> tuple[float, float, float]:
        if not isinstance(v, list | tuple) or len(v) != 3:
            raise self.err(where, f"must be a list of 3 numbers, got {v!r}")
        x, y, z = (self.number(c, where, lo=0.0 if nonneg else None) for c in v)
        if nonzero and not (x or y or z):
            raise self.err(where, "must be a non-zero vector")
        return x, y, z

    def boolean(self, v: Any, where: str) -> bool:
        if not isinstance(v, bool):
            raise self.err(where, f"must be true or false, got {v!r}")
        return v

    def string(self, v: Any, where: str) -> str:
        if not isinstance(v, str) or not v:
            raise self.err(where, f"must be a non-empty string, got {v!r}")
        return v


def parse_scene(data: dict, *, source: str = "<scene>", base_dir: str = ".") -> MRScene:
    """A scene from its parsed file contents (see the module notes)."""
    c = _Ctx(source)
    d = c.table(data, "", _TOP)
    kw: dict[str, Any] = {"name": c.string(d.get("name", os.path.splitext(
        os.path.basename(source))[0] or "scene"), "name"), "base_dir": base_dir}
    if "screen_w_m" in d:
        kw["screen_w_m"] = c.number(d["screen_w_m"], "screen_w_m", lo=0.0, lo_open=True)
    if "tessellation_m" in d:
        kw["tessellation_m"] = c.number(d["tessellation_m"], "tessellation_m", lo=0.0,
                                        lo_open=True)
    for k in ("ambient", "background"):
        if k in d:
            kw[k] = c.vec3(d[k], k, nonneg=True)
    if "exposure" in d:
        kw["exposure"] = c.number(d["exposure"], "exposure", lo=0.0, lo_open=True)
    if "tone_map" in d:
        tm = c.string(d["tone_map"], "tone_map")
        if tm not in ("none", "reinhard"):
            raise c.err("tone_map", f"must be 'none' or 'reinhard', got {tm!r}")
        kw["tone_map"] = tm
    if "environment" in d:
        e = c.table(d["environment"], "environment", _ENV)
        env = Environment()
        if "probe" in e:
            probe = c.string(e["probe"], "environment.probe")
            if probe not in PROBES:
                path = probe if os.path.isabs(probe) else os.path.join(base_dir, probe)
                if not os.path.isfile(path):
                    raise RendererFileNotFoundError(
                        f"{source}: environment.probe: {path}: no such light-probe file "
                        f"(built-in probes: {', '.join(PROBES)})")
                probe = path
            env = replace(env, probe=probe)
        if "intensity" in e:
            env = replace(env, intensity=c.number(e["intensity"], "environment.intensity",
                                                  lo=0.0))
        if "skybox" in e:
            env = replace(env, skybox=c.boolean(e["skybox"], "environment.skybox"))
        if "skybox_mode" in e:
            mode = c.string(e["skybox_mode"], "environment.skybox_mode")
            if mode not in SKYBOX_MODES:
                raise c.err("environment.skybox_mode",
                            f"must be 'geometry' or 'lookup', got {mode!r}")
            env = replace(env, skybox_mode=mode)
        kw["environment"] = env
    if "camera" in d or "cameras" in d:
        kw["camera"] = parse_camera(c, d, CameraSpec)
    materials: dict[str, Material] = {"default": Material()}
    mats = d.get("materials", {})
    if not isinstance(mats, dict):
        raise c.err("materials", "must be a table of named materials")
    for mname, m in mats.items():
        where = f"materials.{mname}"
        m = c.table(m, where, _MAT)
        mat = parse_brdf(c, m, where, Material(name=mname))
        if "albedo" in m:
            mat = replace(mat, albedo=c.vec3(m["albedo"], f"{where}.albedo", nonneg=True))
        if "specular" in m:
            mat = replace(mat, specular=c.number(m["specular"], f"{where}.specular", lo=0.0))
        if "shininess" in m:
            mat = replace(mat, shininess=c.number(m["shininess"], f"{where}.shininess",
                                                  lo=1.0, hi=10000.0))
        if "reflectivity" in m:
            mat = replace(mat, reflectivity=c.number(m["reflectivity"],
                                                     f"{where}.reflectivity", lo=0.0, hi=1.0))
        if "uv_scale" in m:
            mat = replace(mat, uv_scale=c.number(m["uv_scale"], f"{where}.uv_scale", lo=0.0,
                                                 lo_open=True))
        if "normal_map" in m:
            nm = c.string(m["normal_map"], f"{where}.normal_map")
            if nm not in NORMAL_MAPS:
                path = nm if os.path.isabs(nm) else os.path.join(base_dir, nm)
                if not os.path.isfile(path):
                    raise RendererFileNotFoundError(
                        f"{source}: {where}.normal_map: {path}: no such "
                        f"file (built-in maps: {', '.join(NORMAL_MAPS)})")
                try:
                    check_texture_path(path)
                except RendererInputError as e:
                    raise c.err(f"{where}.normal_map", str(e)) from None
                nm = path
            mat = replace(mat, normal_map=nm)
        if "albedo_map" in m:
            am = c.string(m["albedo_map"], f"{where}.albedo_map")
            path = am if os.path.isabs(am) else os.path.join(base_dir, am)
            if not os.path.isfile(path):
                raise RendererFileNotFoundError(f"{source}: {where}.albedo_map: {path}: no "
                                                f"such file")
            try:
                check_texture_path(path)
            except RendererInputError as e:
                raise c.err(f"{where}.albedo_map", str(e)) from None
            mat = replace(mat, albedo_map=path)
        materials[mname] = mat
    objs = d.get("objects")
    if not isinstance(objs, list) or not objs:
        raise c.err("objects", "a scene needs a non-empty list of objects")
    objects = []
    for i, o in enumerate(objs):
        where = f"objects[{i}]"
        o = c.table(o, where, _OBJ)
        if "mesh" not in o:
            raise c.err(where, "missing key 'mesh'")
        mesh_spec = c.string(o["mesh"], f"{where}.mesh")
        params = o.get("params", {})
        if not isinstance(params, dict):
            raise c.err(f"{where}.params", "must be a table")
        if mesh_spec in PRIMITIVES:
            try:
                mesh = make_primitive(mesh_spec, **params)
            except ResourceLimitError as e:  # keeps its type: an application names its option
                raise ResourceLimitError(f"{source}: {where}.params: {e}", estimate=e.estimate,
                                         limit=e.limit, unit=e.unit) from None
            except (TypeError, ValueError) as e:
                raise c.err(f"{where}.params", str(e)) from None
        else:
            if params:
                raise c.err(f"{where}.params", "only primitives take params")
            path = mesh_spec if os.path.isabs(mesh_spec) else os.path.join(base_dir, mesh_spec)
            if not os.path.isfile(path):
                raise RendererFileNotFoundError(
                    f"{source}: {where}.mesh: {path}: no such mesh file "
                    f"(primitives: {', '.join(PRIMITIVES)})")
            mesh = load_mesh_file(path)
        pos = c.vec3(o.get("position", [0, 0, 0]), f"{where}.position")
        rot = c.vec3(o.get("rotation_deg", [0, 0, 0]), f"{where}.rotation_deg")
        sc = o.get("scale", 1.0)
        if isinstance(sc, list):
            scale: float | tuple[float, float, float] = c.vec3(sc, f"{where}.scale")
        else:
            scale = c.number(sc, f"{where}.scale")
        if not np.all(np.asarray(scale, dtype=float) != 0):
            raise c.err(f"{where}.scale", "must be non-zero")
        mesh = mesh.transformed(pos, rot, scale)
        mname = o.get("material", "default")
        if mname not in materials:
            raise c.err(f"{where}.material", f"unknown material {mname!r} (defined: "
                                              f"{', '.join(sorted(materials))})")
        objects.append(SceneObject(
            name=c.string(o.get("name", f"{mesh_spec}-{i}"), f"{where}.name"), mesh=mesh,
            material=materials[mname], source=mesh_spec,
            cast_shadows=c.boolean(o.get("cast_shadows", True), f"{where}.cast_shadows")))
    lights = []
    ls = d.get("lights", [])
    if not isinstance(ls, list):
        raise c.err("lights", "must be a list of lights")
    if len(ls) > MAX_LIGHTS:
        raise c.err("lights", f"at most {MAX_LIGHTS} lights, got {len(ls)}")
    for i, lt in enumerate(ls):
        where = f"lights[{i}]"
        lt = c.table(lt, where, _LIGHT)
        kind = c.string(lt.get("type", "directional"), f"{where}.type")
        if kind not in ("directional", "spot", "point"):
            raise c.err(f"{where}.type", f"must be directional, spot or point, got {kind!r}")
        light = Light(type=kind)
        if kind != "directional":
            if "position" not in lt:
                raise c.err(where, f"a {kind} light needs a 'position'")
            light = replace(light, position=c.vec3(lt["position"], f"{where}.position"))
        elif "position" in lt:
            raise c.err(f"{where}.position", "a directional light has no position")
        if kind != "point":
            if "direction" in lt:
                light = replace(light, direction=c.vec3(lt["direction"], f"{where}.direction",
                                                        nonzero=True))
        elif "direction" in lt:
            raise c.err(f"{where}.direction", "a point light has no direction")
        if "colour" in lt:
            light = replace(light, colour=c.vec3(lt["colour"], f"{where}.colour", nonneg=True))
        if "intensity" in lt:
            light = replace(light, intensity=c.number(lt["intensity"], f"{where}.intensity",
                                                      lo=0.0))
        for k in ("inner_deg", "outer_deg"):
            if k in lt:
                if kind != "spot":
                    raise c.err(f"{where}.{k}", "only spot lights have a cone")
                deg = c.number(lt[k], f"{where}.{k}", lo=0.0, hi=89.0)
                light = (replace(light, inner_deg=deg) if k == "inner_deg"
                         else replace(light, outer_deg=deg))
        if light.type == "spot" and not light.inner_deg < light.outer_deg:
            raise c.err(where, "inner_deg must be less than outer_deg")
        if "shadows" in lt:
            light = replace(light, shadows=c.boolean(lt["shadows"], f"{where}.shadows"))
        lights.append(light)
    # The shadow maps are limited by the GL's texture units, checked by the renderer
    # (renderer_sim.mixed_reality.units), not by a fixed number here.
    if "animation" in d:
        kw["animation"] = parse_animation(d["animation"], c, [o.name for o in objects],
                                          lights)
    return MRScene(objects=tuple(objects), lights=tuple(lights), **kw)


def load_scene(spec: str | os.PathLike[str]) -> MRScene:
    """A built-in scene by name, or a ``.toml`` / ``.json`` scene file."""
    s = os.fspath(spec)
    if s in BUILTIN_SCENES:
        return parse_scene(BUILTIN_SCENES[s], source=f"built-in scene {s!r}")
    if not os.path.isfile(s):
        raise RendererFileNotFoundError(
            f"{s}: no such scene file, and no built-in scene of that name "
            f"(built-in: {', '.join(BUILTIN_SCENES)})")
    ext = os.path.splitext(s)[1].lower()
    try:
        if ext == ".toml":
            with open(s, "rb") as f:
                data = tomllib.load(f)
        elif ext == ".json":
            with open(s, encoding="utf-8") as f:
                data = json.load(f)
        else:
            raise RendererInputError(f"{s}: a scene file must end in .toml or .json")
    except tomllib.TOMLDecodeError as e:
        raise RendererInputError(f"{s}: not valid TOML ({e})") from None
    except json.JSONDecodeError as e:
        raise RendererInputError(f"{s}: not valid JSON (line {e.lineno}: {e.msg})") from None
    except UnicodeDecodeError as e:
        raise RendererInputError(f"{s}: not a text file ({e.reason})") from None
    except RecursionError:
        raise RendererInputError(f"{s}: not a scene file: its arrays or tables nest too "
                                 "deeply") from None
    return parse_scene(data, source=s, base_dir=os.path.dirname(os.path.abspath(s)))


def scene_names() -> list[str]:
    return list(BUILTIN_SCENES)


#: The built-in scenes, laid out for the small preset's 0.2 m screen (scaled to others).
#: ``museum-case``: the paper's case, a reflective object on a plinth in a display cabinet
#: behind the screen, lit by a spot light, the camera's view of the room reflected in it.
#: ``still-life``: matte and glossy primitives on a table under a directional light with
#: shadows and a normal-mapped floor, no reflections. ``plain``: no shadows, no reflections
#: and no normal maps: what the renderer's skips are measured on.
BUILTIN_SCENES: dict[str, dict] = {
    "museum-case": {
        "name": "museum-case",
        "tessellation_m": 0.02,
        "ambient": [0.04, 0.04, 0.045],
        "background": [0.02, 0.02, 0.025],
        "environment": {"probe": "studio", "intensity": 0.6, "skybox": False},
        "camera": {"source": "synthetic", "fov_deg": 70.0, "mix": 0.85},
        "materials": {
            "cabinet": {"albedo": [0.35, 0.30, 0.26], "specular": 0.05, "shininess": 8.0},
            "velvet": {"albedo": [0.30, 0.05, 0.06], "specular": 0.02, "shininess": 4.0,
                       "normal_map": "bumps", "uv_scale": 3.0},
            "plinth": {"albedo": [0.75, 0.75, 0.72], "specular": 0.2, "shininess": 24.0},
            "silver": {"albedo": [0.55, 0.56, 0.58], "specular": 0.8, "shininess": 96.0,
                       "reflectivity": 0.55},
        },
        "objects": [
            {"name": "floor", "mesh": "plane", "params": {"width": 0.34, "depth": 0.22},
             "material": "velvet", "position": [0.0, -0.075, -0.06]},
            {"name": "back-wall", "mesh": "plane", "params": {"width": 0.34, "depth": 0.2},
             "material": "cabinet", "position": [0.0, 0.025, -0.17],
             "rotation_deg": [90.0, 0.0, 0.0]},
            {"name": "plinth", "mesh": "box", "params": {"size": [0.05, 0.04, 0.05]},
             "material": "plinth", "position": [0.0, -0.055, -0.06]},
            {"name": "vase", "mesh": "torus", "params": {"major": 0.028, "minor": 0.012},
             "material": "silver", "position": [0.0, -0.005, -0.06],
             "rotation_deg": [70.0, 20.0, 0.0]},
            {"name": "orb", "mesh": "sphere", "params": {"radius": 0.016},
             "material": "silver", "position": [0.065, -0.059, -0.03]},
        ],
        "lights": [
            {"type": "spot", "position": [0.03, 0.09, 0.02], "direction": [-0.3, -1.0, -0.8],
             "colour": [1.0, 0.95, 0.85], "intensity": 0.022, "inner_deg": 25.0,
             "outer_deg": 38.0, "shadows": True},
            {"type": "directional", "direction": [0.3, -0.2, -1.0],
             "colour": [0.6, 0.65, 0.75], "intensity": 0.35, "shadows": False},
        ],
    },
    "still-life": {
        "name": "still-life",
        "tessellation_m": 0.02,
        "ambient": [0.05, 0.05, 0.05],
        "background": [0.03, 0.03, 0.04],
        "materials": {
            "table": {"albedo": [0.45, 0.4, 0.32], "specular": 0.1, "shininess": 16.0,
                      "normal_map": "ripples", "uv_scale": 2.0},
            "red": {"albedo": [0.7, 0.12, 0.1], "specular": 0.5, "shininess": 48.0},
            "blue": {"albedo": [0.1, 0.2, 0.7], "specular": 0.2, "shininess": 16.0},
            "white": {"albedo": [0.8, 0.8, 0.78], "specular": 0.3, "shininess": 32.0},
        },
        "objects": [
            {"name": "table", "mesh": "plane", "params": {"width": 0.36, "depth": 0.26},
             "material": "table", "position": [0.0, -0.06, -0.05]},
            {"name": "ball", "mesh": "sphere", "params": {"radius": 0.025},
             "material": "red", "position": [-0.04, -0.035, -0.04]},
            {"name": "block", "mesh": "box", "params": {"size": [0.04, 0.05, 0.03]},
             "material": "blue", "position": [0.04, -0.035, -0.08],
             "rotation_deg": [0.0, 30.0, 0.0]},
            {"name": "pillar", "mesh": "cylinder", "params": {"radius": 0.012, "height": 0.06},
             "material": "white", "position": [0.01, -0.03, 0.0]},
        ],
        "lights": [
            {"type": "directional", "direction": [-0.5, -1.0, -0.4], "intensity": 0.9,
             "shadows": True},
            {"type": "point", "position": [0.08, 0.06, 0.08], "colour": [0.9, 0.9, 1.0],
             "intensity": 0.006, "shadows": False},
        ],
    },
    "plain": {
        "name": "plain",
        "tessellation_m": 0.02,
        "ambient": [0.06, 0.06, 0.06],
        "background": [0.03, 0.03, 0.04],
        "materials": {
            "grey": {"albedo": [0.6, 0.6, 0.6], "specular": 0.1, "shininess": 16.0},
            "green": {"albedo": [0.15, 0.6, 0.2], "specular": 0.4, "shininess": 40.0},
            "orange": {"albedo": [0.8, 0.4, 0.1], "specular": 0.3, "shininess": 24.0},
        },
        "objects": [
            {"name": "ground", "mesh": "plane", "params": {"width": 0.36, "depth": 0.26},
             "material": "grey", "position": [0.0, -0.06, -0.05]},
            {"name": "ball", "mesh": "sphere", "params": {"radius": 0.03},
             "material": "green", "position": [-0.03, -0.03, -0.05]},
            {"name": "crate", "mesh": "box", "params": {"size": [0.04, 0.04, 0.04]},
             "material": "orange", "position": [0.045, -0.04, -0.03],
             "rotation_deg": [0.0, 40.0, 0.0]},
        ],
        "lights": [
            {"type": "directional", "direction": [-0.4, -1.0, -0.6], "intensity": 0.9,
             "shadows": False},
        ],
    },
}
