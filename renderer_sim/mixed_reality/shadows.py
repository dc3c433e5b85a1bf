"""Shadow maps: the light-space matrices of each light's maps, and the maps on a GL context.

A directional light gets one orthographic map fitted to the scene's bounds, a spot light one
perspective map over its cone, and a point light six perspective maps of 90° (a little more,
so that PCF near a face's edge stays on the face), one per cube face: moderngl cannot attach
a cube-map face to a framebuffer, so they are six 2D maps, and the fragment shader picks one
by the major axis (:func:`~renderer_sim.mixed_reality.shaders.light_code`). Every map is
:data:`SHADOW_SIZE` texels square and is sampled with 3 x 3 PCF through a comparison sampler.

:class:`ShadowMaps` holds the maps of one scene on one context. They depend only on the
lights and the geometry, so the renderer draws them once and reuses them across modules and
frames until the geometry moves (:attr:`ShadowMaps.valid`).
"""

from __future__ import annotations

import math
from collections.abc import Container, Sequence
from typing import TYPE_CHECKING, cast

import numpy as np

from renderer_sim.mixed_reality.gl import write_uniform_arrays
from renderer_sim.mixed_reality.scene import Light
from renderer_sim.mixed_reality.shaders import SHADOW_FS, SHADOW_VS

if TYPE_CHECKING:
    import moderngl

__all__ = ["SHADOW_SIZE", "ShadowMaps", "light_matrices"]

SHADOW_SIZE = 512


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



class ShadowMaps:
    """The shadow maps of a scene's lights on one context (see the module notes).

    Parameters
    ----------
    ctx : moderngl.Context
    lights : sequence of Light
    casting : sequence of bool
        Per light, whether it gets maps (the renderer gives every light maps when it runs
        without its skips).
    lo, hi : (3,) ndarray
        The scene's bounds, which the directional maps are fitted to and the perspective
        maps reach.
    """

    def __init__(self, ctx: moderngl.Context, lights: Sequence[Light],
                 casting: Sequence[bool], lo: np.ndarray, hi: np.ndarray):
        self.ctx = ctx
        self.lights = tuple(lights)
        first: list[int] = []
        n_maps = 0
        for lt, on in zip(self.lights, casting, strict=True):
            first.append(n_maps if on else -1)
            if on:
                n_maps += 6 if lt.type == "point" else 1
        #: Per light, the index of its first map, -1 for none.
        self.first = tuple(first)
        self.fit(lo, hi)
        self.textures: list[moderngl.Texture] = []
        self.framebuffers: list[moderngl.Framebuffer] = []
        for _ in self.matrices:
            t = ctx.depth_texture((SHADOW_SIZE, SHADOW_SIZE))
            t.compare_func = "<="
            t.filter = (ctx.LINEAR, ctx.LINEAR)
            t.repeat_x = t.repeat_y = False
            self.textures.append(t)
            self.framebuffers.append(ctx.framebuffer(depth_attachment=t))
        self.program: moderngl.Program | None = None
        if self.matrices:
            self.program = ctx.program(vertex_shader=SHADOW_VS, fragment_shader=SHADOW_FS)

    @property
    def n_maps(self) -> int:
        return len(self.matrices)

    def fit(self, lo: np.ndarray, hi: np.ndarray) -> None:
        """Fit the maps' matrices to the bounds ``lo``-``hi``; they must be drawn again."""
        #: ``[(matrix, texel size, perspective)]`` of every map (:func:`light_matrices`).
        self.matrices = [m for i, lt in enumerate(self.lights) if self.first[i] >= 0
                         for m in light_matrices(lt, lo, hi)]
        self._arrays = {} if not self.matrices else {
            "shadow_mats": np.stack([m.T for m, _, _ in self.matrices]).astype("f4"),
            "shadow_texel": np.array([t for _, t, _ in self.matrices], "f4")}
        #: Whether the maps show the geometry as it is now.
        self.valid = False

    def vertex_array(self, vbo: moderngl.Buffer,
                     ibo: moderngl.Buffer) -> moderngl.VertexArray | None:
        """A caster's vertex array for the depth pass (positions ``3f``, int32 indices);
        None where there are no maps."""
        if self.program is None:
            return None
        return self.ctx.vertex_array(self.program, [(vbo, "3f", "in_pos")], index_buffer=ibo,
                                     index_element_size=4)

    def render(self, casters: Sequence[moderngl.VertexArray]) -> int:
        """Draw every map with the casters' vertex arrays; returns the number of passes."""
        ctx = self.ctx
        passes = 0
        for i, lt in enumerate(self.lights):
            first = self.first[i]
            if first < 0:
                continue
            for m in range(6 if lt.type == "point" else 1):
                fbo = self.framebuffers[first + m]
                fbo.use()
                fbo.viewport = (0, 0, SHADOW_SIZE, SHADOW_SIZE)
                fbo.clear(depth=1.0)
                ctx.enable(ctx.DEPTH_TEST)
                assert self.program is not None  # made with the maps
                mvp = cast("moderngl.Uniform", self.program["mvp"])
                mvp.write(self.matrices[first + m][0].T.astype("f4").tobytes())
                for vao in casters:
                    vao.render()
                passes += 1
        self.valid = True
        return passes

    def bind(self, prog: moderngl.Program, names: Container[str], unit: int) -> None:
        """Bind the maps to texture units ``unit``, ``unit + 1``, ... and set the program's
        shadow uniforms (those among ``names``, its members)."""
        for j, t in enumerate(self.textures):
            t.use(unit + j)
        arrays = {"shadow_maps": np.arange(unit, unit + self.n_maps, dtype="i4"),
                  **self._arrays}
        write_uniform_arrays(prog, arrays, names)

    def release(self) -> None:
        for fbo in self.framebuffers:
            fbo.release()
        for t in self.textures:
            t.release()
        if self.program is not None:
            self.program.release()
