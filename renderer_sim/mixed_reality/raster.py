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
Pictures (normal maps, albedo maps, camera frames) are uploaded bottom row first, so that
texture coordinates are GL's and the meshes' (v = 0 at the bottom;
:mod:`~renderer_sim.mixed_reality.textures`). Albedo maps and camera frames are sRGB textures
(GL decodes each texel to linear before it filters); albedo and normal maps (linear data) are
mipmapped with trilinear and, where the GL has the extension, 16x anisotropic filtering.
Texture units are allocated from the GL's ``GL_MAX_TEXTURE_IMAGE_UNITS``
(:mod:`~renderer_sim.mixed_reality.units`): a scene that needs more is refused before
anything is drawn.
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
* Objects whose bounds lie outside a module's frustum
  (:func:`~renderer_sim.mixed_reality.culling.frustum_visible`) are not drawn, nor are
  clusters of 256 triangles (sorted along x) outside it, and modules that see no object get
  the background without a draw.
* Triangles at constant depth are not tessellated: the linear rasterisation is exact there
  (:func:`~renderer_sim.mixed_reality.mesh.tessellate` with ``flat_tol``).
* A scene without a skybox has no skybox pass; with one, the pass (:mod:`.sky_pass`) draws
  the box of :mod:`.skybox` through the same projection (or, ``skybox_mode = "lookup"``,
  looks the probe up along each pixel's ray), first, behind every object.

``Renderer(..., skip=False)`` turns all of that off while drawing the same image (shadow
lookups, Fresnel, normal maps and the camera are computed and multiplied by zero where the
scene does not use them, shadows are re-rendered for every module): the baseline that the
skips are measured against.

Where the parts live
--------------------
This module drives the GL state per module and per frame. The GLSL and the assembly of each
shader variant are in :mod:`~renderer_sim.mixed_reality.shaders`, the shadow maps in
:mod:`~renderer_sim.mixed_reality.shadows`, the frustum tests and triangle clusters in
:mod:`~renderer_sim.mixed_reality.culling`, and the context in
:mod:`~renderer_sim.mixed_reality.gl`.
"""

from __future__ import annotations

import math
import time
from collections.abc import Iterable
from dataclasses import dataclass, field, replace
from typing import TYPE_CHECKING, Any

import numpy as np

from renderer_sim._errors import RendererInputError
from renderer_sim.mixed_reality.calibration import Calibration, GLWarp
from renderer_sim.mixed_reality.camera import CameraFeed, open_camera
from renderer_sim.mixed_reality.camera_rig import CameraRig, open_rig
from renderer_sim.mixed_reality.colour import reinhard, to_srgb8
from renderer_sim.mixed_reality.culling import Clusters, frustum_visible
from renderer_sim.mixed_reality.environment import get_probe
from renderer_sim.mixed_reality.gl import (
    bind_default_framebuffer,
    create_context,
    quad_buffer,
    read_rgb8,
    write_uniform_arrays,
)
from renderer_sim.mixed_reality.hpo import HPODisplay
from renderer_sim.mixed_reality.limits import (
    DEFAULT_MAX_BYTES,
    check_bytes,
    check_gl_size,
    lightfield_bytes,
    view_framebuffer_bytes,
)
from renderer_sim.mixed_reality.material_textures import GL_SRGB8, MaterialTextures
from renderer_sim.mixed_reality.mesh import Mesh, tessellate
from renderer_sim.mixed_reality.scene import (
    Light,
    Material,
    MRScene,
    SceneObject,
)
from renderer_sim.mixed_reality.shaders import ProgramSources, Variant, light_uniforms
from renderer_sim.mixed_reality.shadows import SHADOW_SIZE, ShadowMaps, light_matrices
from renderer_sim.mixed_reality.sky_pass import SkyPass
from renderer_sim.mixed_reality.textures import gl_rows
from renderer_sim.mixed_reality.units import allocate_units, max_texture_units

if TYPE_CHECKING:
    import moderngl

# SHADOW_SIZE and light_matrices live in .shadows, frustum_visible in .culling; they are
# importable from here as before.
__all__ = ["SHADOW_SIZE", "SKIPS", "RenderStats", "Renderer", "frustum_visible",
           "light_matrices"]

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

    def as_dict(self) -> dict[str, Any]:
        return dict(self.__dict__)


def _check_time(t_s: float) -> None:
    """A frame time must be a finite number of seconds >= 0 (into the camera feed)."""
    if not (isinstance(t_s, int | float | np.floating) and math.isfinite(t_s) and t_s >= 0):
        raise RendererInputError(f"the frame time must be finite and >= 0 seconds, got {t_s!r}")


class _Object:
    """A scene object's GL buffers: the drawn mesh (tessellated, its faces in culling
    clusters, interleaved attributes) and the authored one for the shadow pass."""

    def __init__(self, ctx: moderngl.Context, obj: SceneObject, mesh: Mesh,
                 with_tangents: bool, shadows: ShadowMaps):
        self.obj = obj
        self.mat = obj.material
        self.clusters = Clusters(mesh, *obj.mesh.bounds())
        #: The mesh as drawn: tessellated, its faces in cluster order (the bench reads it).
        self.mesh = mesh = self.clusters.mesh
        cols = [mesh.positions, mesh.normals, mesh.uvs]
        if with_tangents:
            cols.append(mesh.tangents())
        data = np.concatenate(cols, axis=1).astype("f4")
        self.vbo = ctx.buffer(data.tobytes())
        self.ibo = ctx.buffer(mesh.faces.astype("i4").tobytes())
        self.with_tangents = with_tangents
        self.n_faces = mesh.n_faces
        self.shadow_vbo = ctx.buffer(obj.mesh.positions.astype("f4").tobytes())
        self.shadow_ibo = ctx.buffer(obj.mesh.faces.astype("i4").tobytes())
        self.vaos: dict[Variant, moderngl.VertexArray] = {}
        self.shadow_vao = shadows.vertex_array(self.shadow_vbo, self.shadow_ibo)

    def release(self) -> None:
        for o in (*self.vaos.values(), self.shadow_vao, self.vbo, self.ibo, self.shadow_vbo,
                  self.shadow_ibo):
            if o is not None:
                o.release()


def _vao(ctx: moderngl.Context, prog: moderngl.Program, o: _Object) -> moderngl.VertexArray:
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
        Default: a new headless context (:func:`~renderer_sim.mixed_reality.gl.create_context`),
        released by :meth:`release`.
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

    def __init__(self, scene: MRScene, display: HPODisplay, *,
                 ctx: moderngl.Context | None = None, tessellation_m: float | None = None,
                 camera: CameraFeed | CameraRig | None = None,
                 calibration: Calibration | None = None,
                 skip: bool | Iterable[str] = True):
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
                raise RendererInputError(f"unknown skip {bad[0]!r}; skips: {', '.join(SKIPS)}")
        self.skip = self.skips == frozenset(SKIPS)
        self.tessellation_m = (self.scene.tessellation_m if tessellation_m is None
                               else float(tessellation_m))
        self.stats = RenderStats()
        self._set_bounds(*self.scene.bounds())
        self._own_ctx = ctx is None
        self.ctx = ctx or create_context()
        self._feed: CameraFeed | CameraRig | None = camera
        self._own_feed = False
        self._released = False
        self._member_names: dict[int, frozenset[str]] = {}
        try:
            self._setup(calibration)
        except BaseException:
            self.release()
            raise

    # -- set-up ---------------------------------------------------------------------------
    def _setup(self, calibration: Calibration | None) -> None:
        ctx, sc, d = self.ctx, self.scene, self.display
        bind_default_framebuffer(ctx)  # a shared context may have a released one bound
        # Before any texture: sizes past the GL's limits give an incomplete framebuffer.
        check_gl_size(f"display {d.name!r}: a module image", d.module_w, d.module_h, ctx.info)
        check_gl_size(f"display {d.name!r}: the ray table", d.module_w, d.n_modules, ctx.info)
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
        if self.use_camera and self._feed is None:  # several cameras: one cube map (rig)
            self._feed = (open_rig(sc.camera.rig) if sc.camera.rig
                          else open_camera(sc.camera.source or "synthetic"))
            self._own_feed = True
        elif not self.use_camera:
            self._feed = None
        if self._feed is not None:  # before the long steps; a video's frames are checked again
            check_gl_size(f"the camera feed {self._feed.name!r}: a frame", self._feed.width,
                          self._feed.height, ctx.info)
        self.use_normal = f["normal_maps"] or all_on
        self.use_albedo = sc.uses_albedo_maps or all_on
        # Shadow maps; without the variants every light gets them.
        casting = [self.use_shadows and (lt.shadows or all_on) for lt in sc.lights]
        # Texture units from the GL's budget, checked before any map is made.
        n_maps = sum((6 if lt.type == "point" else 1) for lt, on in zip(sc.lights, casting,
                                                                          strict=True) if on)
        #: The texture unit of each sampler (``shadow_maps``: the first of the maps).
        self.units = allocate_units(
            [("ox_tex", 1), ("env_tex", int(self.use_env)), ("camera_tex", int(self.use_camera)),
             ("normal_tex", int(self.use_normal)), ("albedo_tex", int(self.use_albedo)),
             ("shadow_maps", n_maps)], max_texture_units(ctx.info), scene=sc.name,
            lights=sc.lights, skip=not all_on)
        self.shadows = ShadowMaps(ctx, sc.lights, casting, self.lo, self.hi)
        self.sources = ProgramSources(sc.lights, self.shadows.first,
                                      max(self.shadows.n_maps, 1), SHADOW_SIZE,
                                      sc.tone_map == "reinhard")
        self._light_arrays = light_uniforms(sc.lights)
        self._module_pos = d.module_positions()
        # The LUT: o_x of every module column, one row per module.
        ox = d.origin_x().astype("f4")
        self.ox_tex = ctx.texture((d.module_w, d.n_modules), 1, ox.tobytes(), dtype="f4")
        self.ox_tex.filter = (ctx.NEAREST, ctx.NEAREST)
        # Environment probe.
        self.env_tex: moderngl.TextureCube | None = None
        probe = sc.environment.probe
        if self.use_env and probe is not None:
            faces = np.ascontiguousarray(get_probe(probe), dtype="f4")
            self.env_tex = ctx.texture_cube(faces.shape[1:3][::-1], 3, faces.tobytes(),
                                            dtype="f4")
            self.env_tex.filter = (ctx.LINEAR, ctx.LINEAR)
        self.camera_tex: moderngl.Texture | None = None
        self._camera_t: float | None = None
        # Normal maps and albedo maps, per material.
        self.textures = MaterialTextures(ctx, self.scene.base_dir)
        self.anisotropy = self.textures.anisotropy
        # Programs and objects.
        self.programs: dict[Variant, moderngl.Program] = {}
        self.objects: list[_Object] = [self._make_object(obj) for obj in sc.objects]
        self.quad = quad_buffer(ctx)
        #: The skybox pass, geometry or lookup (:mod:`.sky_pass`); None: the scene has none.
        self.sky = (SkyPass(ctx, self.sources, d, sc.environment.skybox_mode)
                    if sc.has_skybox else None)
        self.colour_tex = ctx.texture((d.module_w, d.module_h), 4)
        self.depth_rb = ctx.depth_renderbuffer((d.module_w, d.module_h))
        self.fbo = ctx.framebuffer(color_attachments=[self.colour_tex],
                                   depth_attachment=self.depth_rb)
        self.warp: GLWarp | None = None
        self.warp_tex: moderngl.Texture | None = None
        self.warp_fbo: moderngl.Framebuffer | None = None
        if calibration is not None:
            calibration.check(d)
            self.warp = GLWarp(ctx, calibration, srgb=True)  # in linear light
            self.warp_tex = ctx.texture((d.module_w, d.module_h), 4)
            self.warp_fbo = ctx.framebuffer(color_attachments=[self.warp_tex])
        bg = np.asarray(sc.background, dtype=np.float64) * sc.exposure
        if sc.tone_map == "reinhard":
            bg = reinhard(bg)
        self.background8 = to_srgb8(bg)
        self._check("set-up")

    def _make_object(self, obj: SceneObject) -> _Object:
        ctx = self.ctx
        nm = bool(obj.material.normal_map) or "variants" not in self.skips
        mesh = tessellate(obj.mesh, self.tessellation_m, flat_tol=(
            1e-9 * self.scene.screen_w_m if "flat_edges" in self.skips else None))
        o = _Object(ctx, obj, mesh, nm, self.shadows)
        key = self._key(obj.material, pinhole=False)
        o.vaos[key] = _vao(ctx, self._program(obj.material, pinhole=False), o)
        self.stats.triangles += mesh.n_faces
        if nm:
            self.textures.normal(obj.material)
        if obj.material.albedo_map or "variants" not in self.skips:
            self.textures.albedo(obj.material)
        return o

    def _set_bounds(self, lo: np.ndarray, hi: np.ndarray) -> None:
        """Take ``lo``-``hi`` as the scene's bounds, which fix its depth range; they must lie
        between the module line and the observer line."""
        pz, d = -self.display.module_z_m, self.display.observer_d_m
        if not (lo[2] > pz and hi[2] < d):
            raise RendererInputError(
                f"scene {self.scene.name!r} spans z = {lo[2]:.4g} .. {hi[2]:.4g} m; on the "
                f"{self.display.name} display it must lie between the modules (z = {pz:.4g}) "
                f"and the observer line (z = {d:.4g})")
        self.lo, self.hi = lo, hi

    def _fit_depth(self) -> None:
        """Bounds and shadow maps for the objects as they are now."""
        self._set_bounds(np.min([o.obj.mesh.bounds()[0] for o in self.objects], axis=0),
                         np.max([o.obj.mesh.bounds()[1] for o in self.objects], axis=0))
        self.shadows.fit(self.lo, self.hi)

    def transform_object(self, name: str, position: Iterable[float] = (0.0, 0.0, 0.0),
                         rotation_deg: Iterable[float] = (0.0, 0.0, 0.0)) -> None:
        """Move an object from where the scene put it: rotated about the centre of its
        bounds (degrees about x, then y, then z), then moved by ``position`` (metres, on
        this display). The shadow maps are re-rendered before the next module."""
        names = [o.obj.name for o in self.objects]
        if name not in names:
            raise RendererInputError(f"no object {name!r} in scene {self.scene.name!r}; "
                                     f"objects: {', '.join(names)}")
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

    def _key(self, mat: Material, pinhole: bool) -> Variant:
        all_on = "variants" not in self.skips
        reflect = self.use_reflect and (mat.reflectivity > 0 or all_on)
        return Variant(pinhole, self.use_shadows, reflect, self.use_env and reflect,
                       self.use_camera and reflect, bool(mat.normal_map) or all_on,
                       bool(mat.albedo_map) or all_on, mat.brdf == "cook-torrance",
                       isinstance(self._feed, CameraRig))

    def _program(self, mat: Material, pinhole: bool) -> moderngl.Program:
        key = self._key(mat, pinhole)
        prog = self.programs.get(key)
        if prog is None:
            vs, fs = self.sources.surface(key)
            prog = self.programs[key] = self.ctx.program(vertex_shader=vs, fragment_shader=fs)
            self.stats.programs[key.name] = self.sources.defines(key).replace(
                "#define ", "").replace("\n", " ") or "(none)"
        return prog

    def _names(self, prog: moderngl.Program) -> frozenset[str]:
        """The program's uniform and attribute names (moderngl's ``in`` is a linear scan)."""
        names = self._member_names.get(prog.glo)
        if names is None:
            names = self._member_names[prog.glo] = frozenset(prog)
        return names

    def check_views(self, n_views: int, width: int, height: int, *,
                    max_bytes: float | None = DEFAULT_MAX_BYTES) -> int:
        """Check a :meth:`render_views` call before making it: the views' size against the
        GL's largest framebuffer, and their memory (the views and the framebuffer) against
        ``max_bytes`` (None: no limit). Returns the estimate in bytes; raises
        :class:`~renderer_sim.mixed_reality.limits.ResourceLimitError`."""
        check_gl_size("a light-field view", width, height, self.ctx.info)
        return check_bytes(f"{n_views} views of {width}x{height}",
                           {"views": lightfield_bytes(n_views, width, height),
                            "framebuffer": view_framebuffer_bytes(width, height)}, max_bytes)

    def _check(self, what: str) -> None:
        err = self.ctx.error
        if err != "GL_NO_ERROR":
            raise RuntimeError(f"OpenGL error after {what}: {err}")

    # -- per frame ------------------------------------------------------------------------
    def invalidate_shadows(self) -> None:
        """Re-render the shadow maps before the next module (lights or geometry moved)."""
        self.shadows.valid = False

    def set_lights(self, lights: Iterable[Light]) -> None:
        """Move or turn the scene's lights (on this display): ``lights`` are the scene's, one
        for one, of the same types and shadow flags (the shader variants do not change). The
        shadow maps are refitted and re-rendered before the next module."""
        new = tuple(lights)
        old = self.scene.lights
        if len(new) != len(old) or any((a.type, a.shadows) != (b.type, b.shadows)
                                       for a, b in zip(new, old, strict=True)):
            raise RendererInputError("set_lights: give the scene's lights, one for one, of "
                                     "the same types and shadow flags")
        self.scene = replace(self.scene, lights=new)
        self._light_arrays = light_uniforms(new)
        self.shadows.lights = new
        self.shadows.fit(self.lo, self.hi)

    def _render_shadows(self) -> None:
        if not self.shadows.n_maps:
            return
        if self.shadows.valid and "shadow_cache" in self.skips:
            self.stats.shadow_cache_hits += 1
            return
        self.stats.shadow_passes += self.shadows.render(
            [o.shadow_vao for o in self.objects
             if o.obj.cast_shadows and o.shadow_vao is not None])

    def _upload_camera(self, t_s: float) -> None:
        if self._feed is None or self._camera_t == t_s:
            return
        if isinstance(self._feed, CameraRig):
            self.camera_tex = self._feed.upload(self.ctx, self.camera_tex, t_s)
            self._camera_t = t_s
            self.stats.camera_uploads += 1
            return
        img = np.ascontiguousarray(self._feed.frame(t_s), dtype=np.uint8)
        h, w = img.shape[:2]
        if self.camera_tex is None or self.camera_tex.size != (w, h):
            check_gl_size(f"the camera feed {self._feed.name!r}: a frame", w, h, self.ctx.info)
            if self.camera_tex is not None:
                self.camera_tex.release()
            # sRGB: GL decodes the frame to linear before it filters it
            self.camera_tex = self.ctx.texture((w, h), 3, internal_format=GL_SRGB8)
            self.camera_tex.filter = (self.ctx.LINEAR, self.ctx.LINEAR)
            self.camera_tex.repeat_x = self.camera_tex.repeat_y = False
        self.camera_tex.write(gl_rows(img).tobytes())  # bottom row first: v = 0
        self._camera_t = t_s
        self.stats.camera_uploads += 1

    def _set_common(self, prog: moderngl.Program, centre: np.ndarray, screen_lo: Iterable[float],
                    screen_size: Iterable[float], viewport: Iterable[float],
                    depth_ab: Iterable[float], row: int) -> None:
        vals = {"centre": tuple(float(v) for v in centre),
                "obs_h": float(self.display.observer_h_m),
                "obs_d": float(self.display.observer_d_m),
                "screen_lo": tuple(float(v) for v in screen_lo),
                "screen_size": tuple(float(v) for v in screen_size),
                "viewport": tuple(float(v) for v in viewport),
                "depth_ab": tuple(float(v) for v in depth_ab),
                "module_row": int(row), "exposure": float(self.scene.exposure),
                "background": tuple(float(v) for v in self.scene.background)}
        names = self._names(prog)
        for k, v in vals.items():
            if k in names:
                prog[k] = v

    def _bind_shared(self, prog: moderngl.Program) -> None:
        names = self._names(prog)
        units = self.units
        self.ox_tex.use(units["ox_tex"])
        if "ox_tex" in names:
            prog["ox_tex"] = units["ox_tex"]
        if self.env_tex is not None and "env_tex" in names:
            self.env_tex.use(units["env_tex"])
            prog["env_tex"] = units["env_tex"]
            prog["env_intensity"] = float(self.scene.environment.intensity)
        if "camera_tex" in names:
            cam = self.scene.camera
            unit = units["camera_tex"]
            if self.camera_tex is not None:
                self.camera_tex.use(unit)
            prog["camera_tex"] = unit
            if "cam_tan" in names:  # one camera's picture (not a rig's cube map)
                prog["cam_tan"] = math.tan(math.radians(cam.fov_deg) / 2)
                w, h = self.camera_tex.size if self.camera_tex is not None else (4, 3)
                prog["cam_aspect"] = w / h
            prog["cam_mix"] = float(cam.mix)
            prog["cam_gain"] = float(cam.gain)
            prog["cam_on"] = 1.0 if self.features["camera"] else 0.0
        if "shadow_maps" in names:
            self.shadows.bind(prog, names, units["shadow_maps"])

    def _set_material(self, prog: moderngl.Program, mat: Material) -> None:
        vals = {"albedo": tuple(float(v) for v in mat.albedo), "ks": float(mat.specular),
                "shininess": float(mat.shininess), "reflectivity": float(mat.reflectivity),
                "roughness": float(mat.roughness), "metallic": float(mat.metallic),
                "ambient": tuple(float(v) for v in self.scene.ambient),
                "uv_scale": float(mat.uv_scale),
                "nm_on": 1.0 if mat.normal_map else 0.0,
                "am_on": 1.0 if mat.albedo_map else 0.0}
        names = self._names(prog)
        for k, v in vals.items():
            if k in names:
                prog[k] = v
        if "normal_tex" in names:
            self.textures.normal(mat).use(self.units["normal_tex"])
            prog["normal_tex"] = self.units["normal_tex"]
        if "albedo_tex" in names:
            self.textures.albedo(mat).use(self.units["albedo_tex"])
            prog["albedo_tex"] = self.units["albedo_tex"]

    def _depth_ab(self, w_lo: float, w_hi: float, front_is_far: bool) -> tuple[float, float]:
        w_lo, w_hi = w_lo * 0.98, w_hi * 1.02
        b = 2.0 / (1.0 / w_lo - 1.0 / w_hi)
        if front_is_far:  # HPO: the viewers' side has the larger w
            return -1.0 - b / w_hi, b
        return 1.0 + b / w_hi, -b  # pinhole: the camera's side has the smaller w

    def _draw(self, centre: np.ndarray, pinhole: bool, row: int, fbo: moderngl.Framebuffer,
              size: tuple[int, int], screen_lo: tuple[float, float],
              screen_size: tuple[float, float], depth_ab: tuple[float, float]) -> bool:
        ctx = self.ctx
        fbo.use()
        fbo.viewport = (0, 0, *size)
        cull = "culling" in self.skips and not pinhole
        visible = []
        for o in self.objects:
            if not cull:
                visible.append((o, [(0, o.n_faces)]))
                continue
            runs = o.clusters.visible_runs(self.display, centre)
            self.stats.triangles_culled += o.n_faces - sum(n for _, n in runs)
            if runs:
                visible.append((o, runs))
        self.stats.draws_skipped += len(self.objects) - len(visible)
        bg = self.background8 / 255.0
        fbo.clear(float(bg[0]), float(bg[1]), float(bg[2]), 1.0, depth=1.0)
        if self.sky is not None:
            prog = self.sky.program(pinhole)
            self._set_common(prog, centre, screen_lo, screen_size, size, depth_ab, row)
            self._bind_shared(prog)
            self.sky.draw(pinhole)
        if not visible:
            return False
        ctx.enable(ctx.DEPTH_TEST)
        ctx.disable(ctx.CULL_FACE)
        for o, runs in visible:
            key = self._key(o.mat, pinhole)
            prog = self._program(o.mat, pinhole)
            if key not in o.vaos:
                o.vaos[key] = _vao(ctx, prog, o)
            self._set_common(prog, centre, screen_lo, screen_size, size, depth_ab, row)
            self._bind_shared(prog)
            write_uniform_arrays(prog, self._light_arrays, self._names(prog))
            self._set_material(prog, o.mat)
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
            raise RendererInputError(f"module must be in [0, {d.n_modules}), got {module!r}")
        _check_time(t_s)
        t0 = time.perf_counter()
        if "shadow_cache" not in self.skips:
            self.shadows.valid = False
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
        if self.warp is not None and self.warp_fbo is not None:
            self.warp.apply(self.colour_tex, int(module), self.warp_fbo)
            fbo = self.warp_fbo
        img = read_rgb8(fbo, d.module_w, d.module_h)
        self._check(f"module {module}")
        self.stats.seconds += time.perf_counter() - t0
        return img

    def render(self, t_s: float = 0.0, modules: Iterable[int] | None = None) -> np.ndarray:
        """All (or the listed) modules' images: (M, H, W, 3) uint8."""
        ks = range(self.display.n_modules) if modules is None else list(modules)
        return np.stack([self.render_module(k, t_s) for k in ks])

    def render_views(self, xs: Iterable[float], *, capture_z_m: float, width: int, height: int,
                     pixel_pitch_m: float, capture_y_m: float = 0.0,
                     t_s: float = 0.0,
                     max_bytes: float | None = DEFAULT_MAX_BYTES) -> np.ndarray:
        """Pinhole views for a 1-axis light field: a camera at each ``(x, capture_y_m,
        capture_z_m)`` with a sheared frustum through a ``width`` x ``height`` window of
        ``pixel_pitch_m`` pixels centred on the screen (the focal plane). (N, H, W, 3) uint8.

        Checked first by :meth:`check_views` (the GL's largest framebuffer, and
        ``max_bytes`` of memory, default 4 GiB; None: no limit).
        """
        if not capture_z_m > self.hi[2]:
            raise RendererInputError(f"the capture line (z = {capture_z_m}) must be in front "
                                     f"of the scene (which reaches z = {self.hi[2]:.4g})")
        xs = [float(x) for x in xs]
        _check_time(t_s)
        self.check_views(len(xs), width, height, max_bytes=max_bytes)
        ctx = self.ctx
        tex = ctx.texture((width, height), 4)
        rb = ctx.depth_renderbuffer((width, height))
        fbo = ctx.framebuffer(color_attachments=[tex], depth_attachment=rb)
        try:
            self._render_shadows()
            self._upload_camera(t_s)
            sw, sh = width * pixel_pitch_m, height * pixel_pitch_m
            out = np.empty((len(xs), height, width, 3), dtype=np.uint8)  # one copy, no stack
            for i, x in enumerate(xs):
                c = np.array([x, float(capture_y_m), float(capture_z_m)])
                ab = self._depth_ab(c[2] - self.hi[2], c[2] - self.lo[2], front_is_far=False)
                self._draw(c, True, 0, fbo, (width, height), (-sw / 2, -sh / 2), (sw, sh), ab)
                out[i] = read_rgb8(fbo, width, height)
            self._check("light-field views")
            return out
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
            # Leave a shared context on the default framebuffer, not on one of ours about
            # to go (moderngl would re-bind it after its owner makes a new one).
            bind_default_framebuffer(self.ctx)
        for o in getattr(self, "objects", []):
            o.release()
        for name in ("ox_tex", "env_tex", "camera_tex", "quad", "colour_tex", "depth_rb", "fbo",
                     "warp_tex", "warp_fbo", "textures", "shadows", "sky"):
            obj = getattr(self, name, None)
            if obj is not None:
                obj.release()
        for obj in getattr(self, "programs", {}).values():
            obj.release()
        warp = getattr(self, "warp", None)
        if warp is not None:
            warp.release()
        if self._own_feed and self._feed is not None:
            self._feed.close()
        if self._own_ctx:
            self.ctx.release()

    def __enter__(self) -> Renderer:
        return self

    def __exit__(self, *exc: object) -> None:
        self.release()
