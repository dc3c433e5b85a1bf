r"""The white-furnace check of Cook-Torrance: the directional albedo of the specular lobe.

Lit by a uniform white environment of radiance 1, a surface with :math:`F = 1` reflects
:math:`A(v) = \int_{\Omega} f_s(l, v) \cos\theta_l \, d\omega_l` towards ``v``: energy is
conserved where :math:`A \le 1` for every roughness and view angle. The integral is taken
numerically over the half vector, :math:`d\omega_l = 4 (v\cdot h)\, d\omega_h`, on a grid
that follows the lobe (the midpoint rule in ``u`` of the map
:math:`\tan^2\theta_h = \alpha^2 u / (1 - u)`, uniform in :math:`\phi_h`, each cell
weighted by the map's Jacobian :math:`\sin\theta_h\, d\theta_h/du`: geometry, no
:math:`D`) and evaluated twice: with the shader's own GLSL
(:data:`~renderer_sim.mixed_reality.shaders.CT_GLSL`'s ``ggx_dv``, run on the GL by
:class:`GLFurnace`) and with the reference's numpy (:func:`reference_albedo`).
"""

from __future__ import annotations

import math
from typing import TYPE_CHECKING

import numpy as np

from renderer_sim.mixed_reality.gl import QUAD_VS, bind_default_framebuffer, quad_buffer
from renderer_sim.mixed_reality.reference_brdf import cook_torrance_fs
from renderer_sim.mixed_reality.shaders import CT_GLSL

if TYPE_CHECKING:
    import moderngl

__all__ = ["GLFurnace", "half_vector_grid", "reference_albedo"]

#: The grid's cells in theta_h and phi_h.
N_THETA, N_PHI = 256, 128


def half_vector_grid(roughness: float, theta_v: float, n_theta: int = N_THETA,
                     n_phi: int = N_PHI) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """``(v (3,), h (n_theta * n_phi, 3), d omega_l (n_theta * n_phi,))`` about the normal
    +z: cell midpoints in ``u`` with :math:`\\tan^2\\theta_h = \\alpha^2 u / (1 - u)` and
    the solid angle of each cell's l image, :math:`4 (v\\cdot h) \\Delta\\omega_h` (0 where
    ``l`` is below the surface)."""
    a = roughness * roughness
    u = (np.arange(n_theta) + 0.5) / n_theta
    s = np.sqrt(u / (1.0 - u))
    th = np.arctan(a * s)
    # d omega_h = sin(theta) d theta/du du d phi, d theta/du of the map above
    dth_du = a / (1.0 + a * a * s * s) / (2.0 * s * (1.0 - u) ** 2)
    ph = (np.arange(n_phi) + 0.5) * (2 * math.pi / n_phi)
    dom = (np.sin(th) * dth_du / n_theta)[:, None] * np.full(n_phi, 2 * math.pi / n_phi)
    t, p = np.meshgrid(th, ph, indexing="ij")
    h = np.stack([np.sin(t) * np.cos(p), np.sin(t) * np.sin(p), np.cos(t)], -1).reshape(-1, 3)
    v = np.array([math.sin(theta_v), 0.0, math.cos(theta_v)])
    with np.errstate(under="ignore"):  # a view next to the normal: sin(theta_v) tiny
        vh = h @ v
        ldir = 2 * vh[:, None] * h - v
    w = np.where((vh > 0) & (ldir[:, 2] > 0), 4 * vh * dom.reshape(-1), 0.0)
    return v, h, w


def reference_albedo(roughness: float, theta_v: float) -> float:
    """:math:`A(v)` with :math:`F = 1` from the reference's Cook-Torrance
    (:mod:`~renderer_sim.mixed_reality.reference_brdf`)."""
    v, h, w = half_vector_grid(roughness, theta_v)
    with np.errstate(under="ignore"):
        ldir = 2 * (h @ v)[:, None] * h - v
    n = np.broadcast_to([0.0, 0.0, 1.0], h.shape)
    fs = cook_torrance_fs(n, np.broadcast_to(v, h.shape), ldir, roughness ** 2,
                          np.ones((h.shape[0], 3)))[:, 0]
    return float(np.sum(fs * np.maximum(ldir[:, 2], 0.0) * w))


_FURNACE_FS = "\n#version 330\n" + CT_GLSL + """
uniform sampler2D h_tex;
uniform vec3 v;
uniform float alpha;
out vec4 colour;
void main() {
    vec3 h = texelFetch(h_tex, ivec2(gl_FragCoord.xy), 0).xyz;
    vec3 l = reflect(-v, h);
    vec3 n = vec3(0.0, 0.0, 1.0);
    float ndl = max(dot(n, l), 0.0);
    colour = vec4(ggx_dv(ndl, max(dot(n, v), 1e-4), max(dot(n, h), 0.0), alpha) * ndl,
                  0.0, 0.0, 1.0);
}
"""


class GLFurnace:
    """Evaluates the shader's ``ggx_dv`` (D times the visibility: :math:`f_s` with
    :math:`F = 1`) on the GL at every cell of :func:`half_vector_grid`."""

    def __init__(self, ctx: moderngl.Context):
        self.ctx = ctx
        bind_default_framebuffer(ctx)
        self.prog = ctx.program(vertex_shader=QUAD_VS, fragment_shader=_FURNACE_FS)
        self.quad = quad_buffer(ctx)
        self.vao = ctx.vertex_array(self.prog, [(self.quad, "2f", "pos")])
        self.out = ctx.texture((N_PHI, N_THETA), 4, dtype="f4")
        self.fbo = ctx.framebuffer(color_attachments=[self.out])

    def integrand(self, roughness: float, theta_v: float) -> tuple[np.ndarray, np.ndarray]:
        """``(f_s cos theta_l per cell from the GL, the cells' weights)``."""
        v, h, w = half_vector_grid(roughness, theta_v)
        h_tex = self.ctx.texture((N_PHI, N_THETA), 3, h.astype("f4").tobytes(), dtype="f4")
        h_tex.filter = (self.ctx.NEAREST, self.ctx.NEAREST)
        try:
            h_tex.use(0)
            self.prog["h_tex"] = 0
            self.prog["v"] = tuple(float(x) for x in v)
            self.prog["alpha"] = float(roughness * roughness)
            self.fbo.use()
            self.ctx.viewport = (0, 0, N_PHI, N_THETA)
            self.vao.render(self.ctx.TRIANGLE_STRIP)
            f = np.frombuffer(self.fbo.read(components=4, dtype="f4"), dtype=np.float32)
        finally:
            h_tex.release()
            bind_default_framebuffer(self.ctx)
        return f.reshape(-1, 4)[:, 0].astype(np.float64), w

    def albedo(self, roughness: float, theta_v: float) -> float:
        """:math:`A(v)` with :math:`F = 1` from the shader's BRDF."""
        f, w = self.integrand(roughness, theta_v)
        return float(np.sum(f * w))

    def release(self) -> None:
        for r in (self.fbo, self.out, self.vao, self.quad, self.prog):
            r.release()
