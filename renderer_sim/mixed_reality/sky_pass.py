"""The rasteriser's skybox pass: the probe on the skybox's geometry, or looked up at infinity.

``skybox_mode = "geometry"`` (the default, paper §3.1) draws the box of
:mod:`~renderer_sim.mixed_reality.skybox` through the objects' vertex shader (the per-vertex
HPO projection, or a pinhole for light-field views) with a fragment shader that shows the
probe projected onto it from the centre of the viewing line, unlit. ``"lookup"`` draws a
full-screen quad whose fragments look the probe up along their pixel's ray. Either way the
pass comes first, without a depth test, so that every object covers it; a scene without a
skybox has no pass (:class:`~renderer_sim.mixed_reality.raster.Renderer` makes none).
"""

from __future__ import annotations

from typing import TYPE_CHECKING

from renderer_sim._errors import RendererInputError
from renderer_sim.mixed_reality.gl import quad_buffer
from renderer_sim.mixed_reality.hpo import HPODisplay
from renderer_sim.mixed_reality.shaders import ProgramSources
from renderer_sim.mixed_reality.skybox import SKYBOX_MODES, skybox_for, skybox_mesh

if TYPE_CHECKING:
    import moderngl

__all__ = ["SkyPass"]


class SkyPass:
    """The skybox's programs (module images and pinhole views) and buffers on one context.

    Parameters
    ----------
    ctx : moderngl.Context
    sources : ProgramSources
    display : HPODisplay
        Where the box stands (:func:`~renderer_sim.mixed_reality.skybox.skybox_for`).
    mode : str
        ``"geometry"`` or ``"lookup"``.
    """

    def __init__(self, ctx: moderngl.Context, sources: ProgramSources, display: HPODisplay,
                 mode: str):
        if mode not in SKYBOX_MODES:
            raise RendererInputError(f"skybox_mode must be one of {', '.join(SKYBOX_MODES)}, "
                                     f"got {mode!r}")
        self.ctx = ctx
        self.mode = mode
        self.box = skybox_for(display.module_z_m, display.screen_w_m, display.screen_h_m,
                              display.observer_d_m, display.observer_h_m)
        self.programs: dict[bool, moderngl.Program] = {}
        self.vaos: dict[bool, moderngl.VertexArray] = {}
        self._buffers: list[moderngl.Buffer] = []
        #: Triangles drawn per pass (2 for the lookup's quad).
        self.triangles = 2
        try:
            self._setup(sources)
        except BaseException:
            self.release()
            raise

    def _setup(self, sources: ProgramSources) -> None:
        ctx = self.ctx
        if self.mode == "geometry":
            pos, faces = skybox_mesh(self.box)
            vbo = ctx.buffer(pos.astype("f4").tobytes())
            ibo = ctx.buffer(faces.astype("i4").tobytes())
            self._buffers = [vbo, ibo]
            self.triangles = len(faces)
            for pin in (False, True):
                vs, fs = sources.sky_geometry(pin)
                prog = self.programs[pin] = ctx.program(vertex_shader=vs, fragment_shader=fs)
                prog["sky_eye"] = tuple(float(v) for v in self.box.eye)
                self.vaos[pin] = ctx.vertex_array(prog, [(vbo, "3f", "in_pos")],
                                                  index_buffer=ibo, index_element_size=4)
        else:
            quad = quad_buffer(ctx)
            self._buffers = [quad]
            for pin in (False, True):
                vs, fs = sources.sky(pin)
                prog = self.programs[pin] = ctx.program(vertex_shader=vs, fragment_shader=fs)
                self.vaos[pin] = ctx.vertex_array(prog, [(quad, "2f", "pos")])

    def program(self, pinhole: bool) -> moderngl.Program:
        """The program to set the common uniforms of before :meth:`draw`."""
        return self.programs[pinhole]

    def draw(self, pinhole: bool) -> None:
        """Draw the pass into the bound framebuffer, without a depth test (it comes first)."""
        ctx = self.ctx
        ctx.disable(ctx.DEPTH_TEST)
        ctx.disable(ctx.CULL_FACE)  # the box is seen from inside
        mode = ctx.TRIANGLES if self.mode == "geometry" else ctx.TRIANGLE_STRIP
        self.vaos[pinhole].render(mode)

    def release(self) -> None:
        for vao in self.vaos.values():
            vao.release()
        for prog in self.programs.values():
            prog.release()
        for buf in self._buffers:
            buf.release()
        self.vaos, self.programs, self._buffers = {}, {}, []
