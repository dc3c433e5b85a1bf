"""The GL module of mixed_reality (context, set-up errors) and the shader variants."""

from __future__ import annotations

import sys

import numpy as np
import pytest

from renderer_sim import SetupError
from renderer_sim.mixed_reality import gl, raytrace
from renderer_sim.mixed_reality.scene import Light, load_scene
from renderer_sim.mixed_reality.shaders import ProgramSources, Variant, light_uniforms
from renderer_sim.mixed_reality.shadows import SHADOW_SIZE, ShadowMaps


def test_gl_unavailable_is_a_setup_error():
    assert issubclass(gl.GLUnavailable, SetupError)
    assert issubclass(gl.GLUnavailable, RuntimeError)  # as it was


def test_raytrace_still_exports_the_context():
    # The app, the bench and tests/conftest.py import them from raytrace.
    assert raytrace.GLUnavailable is gl.GLUnavailable
    assert raytrace.create_context is gl.create_context


def test_without_moderngl_the_hint_names_the_render_extra(monkeypatch):
    monkeypatch.setitem(sys.modules, "moderngl", None)
    with pytest.raises(gl.GLUnavailable, match=r"pip install 'latency-lab\[render\]'"):
        gl.create_context()


def test_variant_names():
    assert Variant(False, False, False, False, False, False).name == "plain"
    assert Variant(True, True, False, False, False, True).name == "pinhole+shadows+normal_map"


def test_program_sources_define_only_the_variant_and_the_tone_map():
    lights = load_scene("still-life").lights
    src = ProgramSources(lights, (0, -1), 1, SHADOW_SIZE, reinhard=True)
    v = Variant(False, True, False, False, False, False)
    assert src.defines(v).split() == ["#define", "SHADOWS", "#define", "REINHARD"]
    vs, fs = src.surface(v)
    assert vs.startswith("#version 330\n#define SHADOWS\n#define REINHARD\n")
    assert "pcf(shadow_maps[0]" in fs and "pcf(shadow_maps[1]" not in fs  # one map: light 0
    assert "l_dir[1]" not in fs and "L = l_pos[1].xyz - p" in fs  # light 1 is a point light
    sky_vs, sky_fs = src.sky(pinhole=True)
    assert sky_vs == gl.QUAD_VS and "#define PINHOLE\n#define ENVIRONMENT" in sky_fs


def test_light_uniforms():
    u = light_uniforms((Light(type="spot", position=(1.0, 2.0, 3.0), direction=(0.0, 0.0, -2.0),
                              intensity=2.0, inner_deg=60.0, outer_deg=60.0, shadows=False),))
    assert {k: a.shape for k, a in u.items()} == {"l_pos": (4, 4), "l_dir": (4, 3),
                                                   "l_col": (4, 3), "l_cone": (4, 2),
                                                   "l_cast": (4,)}
    assert all(a.dtype == np.float32 for a in u.values())
    assert u["l_pos"][0].tolist() == [1.0, 2.0, 3.0, 0.0]
    assert u["l_dir"][0].tolist() == [0.0, 0.0, -1.0]
    np.testing.assert_allclose(u["l_col"][0], [2.0, 2.0, 2.0])
    np.testing.assert_allclose(u["l_cone"][0], [0.5, 0.5], rtol=1e-6)
    assert u["l_cast"][0] == 0.0 and not u["l_pos"][1:].any()


def test_shadow_maps_per_light(gl):
    lights = (Light(type="point", position=(0.0, 0.1, 0.0)), Light(), Light(type="spot"))
    lo, hi = np.array([-0.1, -0.1, -0.1]), np.array([0.1, 0.1, 0.0])
    sm = ShadowMaps(gl, lights, [True, False, True], lo, hi)
    try:
        assert sm.first == (0, -1, 6) and sm.n_maps == 7  # six for the point light
        assert len(sm.textures) == len(sm.framebuffers) == 7 and sm.program is not None
        assert not sm.valid
        assert sm.render([]) == 7 and sm.valid
        sm.fit(lo, hi + 0.01)
        assert not sm.valid  # moved: draw them again
    finally:
        gl.detect_framebuffer(0).use()
        sm.release()
    none = ShadowMaps(gl, lights, [False, False, False], lo, hi)
    assert none.n_maps == 0 and none.program is None
    assert none.vertex_array(gl.buffer(reserve=12), gl.buffer(reserve=12)) is None
