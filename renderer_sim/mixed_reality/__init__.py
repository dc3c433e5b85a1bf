"""renderer_sim.mixed_reality: light-field rendering of mixed-reality scenes for HPO displays.

- :mod:`.hpo`: the projector-array display model and its observer-to-screen ray lookup table;
- :mod:`.projection`: the per-vertex HPO projection and the error of rasterising it linearly;
- :mod:`.mesh`: triangle meshes, primitives, mesh files (trimesh) and tessellation;
- :mod:`.scene`: scene files (TOML/JSON) and the built-in scenes;
- :mod:`.raster`: the moderngl renderer (headless EGL): per-vertex HPO transforms, per-pixel
  Blinn-Phong, normal maps, shadow maps, Schlick reflections of the light probe and the
  camera, shader variants and the other skips; its GLSL and shader variants are in
  :mod:`.shaders`, its shadow maps in :mod:`.shadows`, its frustum culling in
  :mod:`.culling`, and the GL context (:func:`.gl.create_context`) in :mod:`.gl`;
- :mod:`.skybox`: the skybox as geometry (paper §3.1), drawn by :mod:`.sky_pass` and
  compared with the lookup at infinity in :mod:`.skybox_check`;
- :mod:`.reference`: the ray-traced reference along the exact LUT rays, with the same shading;
  :mod:`.raytrace`: ray casting of analytic spheres, numpy and GL;
- :mod:`.environment` (HDR light probes), :mod:`.camera` (camera feeds), :mod:`.colour`
  (sRGB), :mod:`.calibration` (the per-module warp) and :mod:`.outputs` (module images,
  observer views, the 1-axis light field, Looking Glass quilts).
"""

from renderer_sim.mixed_reality.hpo import PRESETS, HPODisplay, get_display
from renderer_sim.mixed_reality.raster import Renderer
from renderer_sim.mixed_reality.reference import ReferenceTracer
from renderer_sim.mixed_reality.scene import MRScene, load_scene, scene_names

__all__ = ["PRESETS", "HPODisplay", "MRScene", "ReferenceTracer", "Renderer", "get_display",
           "load_scene", "scene_names"]
