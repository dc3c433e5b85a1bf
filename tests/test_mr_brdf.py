"""Cook-Torrance beside Blinn-Phong: the scene keys, the shader variant, the white furnace
(energy conservation, the shader's BRDF on the GL and the reference's), and the GL renders
against the reference."""

from __future__ import annotations

import copy
import math

import numpy as np
import pytest
from helpers import one_line_error
from hyp import examples
from hypothesis import given, settings
from hypothesis import strategies as st

from renderer_sim._errors import RendererInputError
from renderer_sim.mixed_reality.colour import psnr
from renderer_sim.mixed_reality.furnace import GLFurnace, half_vector_grid, reference_albedo
from renderer_sim.mixed_reality.hpo import get_display
from renderer_sim.mixed_reality.raster import Renderer
from renderer_sim.mixed_reality.reference import ReferenceTracer
from renderer_sim.mixed_reality.reference_brdf import cook_torrance_fs
from renderer_sim.mixed_reality.scene import BUILTIN_SCENES, load_scene, parse_scene, scene_names
from renderer_sim.mixed_reality.shaders import ProgramSources, Variant


def ct_scene(**red) -> dict:
    """still-life with three Cook-Torrance materials (dielectric, metal, half-metal)."""
    d = copy.deepcopy(BUILTIN_SCENES["still-life"])
    d["name"] = "ct"
    d["materials"]["red"] = {"brdf": "cook-torrance", "albedo": [0.7, 0.12, 0.1],
                             "roughness": 0.3, "metallic": 0.0, **red}
    d["materials"]["blue"] = {"brdf": "cook-torrance", "albedo": [0.9, 0.7, 0.3],
                              "roughness": 0.5, "metallic": 1.0}
    d["materials"]["white"] = {"brdf": "cook-torrance", "albedo": [0.8, 0.8, 0.78],
                               "roughness": 0.15, "metallic": 0.5}
    return d


# -- the keys ---------------------------------------------------------------------------------

def test_brdf_keys_parse_with_blinn_phong_the_default():
    sc = parse_scene(ct_scene(), source="ct")
    mats = {o.name: o.material for o in sc.objects}
    assert mats["table"].brdf == "blinn-phong"
    assert (mats["ball"].brdf, mats["ball"].roughness, mats["ball"].metallic) == \
        ("cook-torrance", 0.3, 0.0)
    assert (mats["block"].roughness, mats["block"].metallic) == (0.5, 1.0)


@pytest.mark.parametrize(("extra", "message"), [
    ({"brdf": "phong"}, r"materials\.m\.brdf: must be 'blinn-phong' or 'cook-torrance'"),
    ({"brdf": "cook-torrance", "roughness": 0.0}, r"materials\.m\.roughness: must be >= 0\.05"),
    ({"brdf": "cook-torrance", "roughness": 1.5}, r"materials\.m\.roughness: must be <= 1"),
    ({"brdf": "cook-torrance", "metallic": -0.1}, r"materials\.m\.metallic: must be >= 0"),
    ({"brdf": "cook-torrance", "shininess": 8.0},
     r"materials\.m\.shininess: a cook-torrance material has no shininess .*use roughness"),
    ({"roughness": 0.3}, r"materials\.m\.roughness: a blinn-phong material has no roughness"),
    ({"metallic": 1.0}, r"materials\.m\.metallic: a blinn-phong material has no metallic"),
])
def test_bad_brdf_keys_are_refused_naming_the_key(extra, message):
    d = {"materials": {"m": {"albedo": [0.5, 0.5, 0.5], **extra}},
         "objects": [{"mesh": "sphere", "material": "m"}]}
    with pytest.raises(RendererInputError, match=message) as e:
        parse_scene(d, source="s.toml")
    assert "\n" not in str(e.value)


def test_the_cli_refuses_a_bad_brdf_key_in_a_scene_file(tmp_path, capsys):
    path = tmp_path / "bad.toml"
    path.write_text('[materials.m]\nbrdf = "cook-torrance"\nroughness = 2.0\n\n'
                    '[[objects]]\nmesh = "sphere"\nmaterial = "m"\n')
    one_line_error(capsys, 2, ["render", str(path), "--out", str(tmp_path / "o")],
                   "materials.m.roughness: must be <= 1.0")


# -- the variant ------------------------------------------------------------------------------

@pytest.mark.parametrize("name", scene_names())
def test_a_scene_without_cook_torrance_compiles_no_cook_torrance_code(name, gl):
    with Renderer(load_scene(name), get_display("small"), ctx=gl) as r:
        assert not any("cook_torrance" in k for k in r.stats.programs)
        assert not any(v.cook_torrance for v in r.programs)
        for v in r.programs:
            assert "ggx_dv" not in r.sources.surface(v)[1]


def test_cook_torrance_materials_get_their_own_variant_and_only_they(gl):
    with Renderer(parse_scene(ct_scene(), source="ct"), get_display("small"), ctx=gl) as r:
        assert sorted(r.stats.programs) == ["shadows+cook_torrance", "shadows+normal_map"]
        fs = {v.name: r.sources.surface(v)[1] for v in r.programs}
    assert "ggx_dv(" in fs["shadows+cook_torrance"] and "shininess)" not in \
        fs["shadows+cook_torrance"]
    assert "ggx_dv" not in fs["shadows+normal_map"]
    src = ProgramSources((), (), 1, 512, False)
    assert "#define COOK_TORRANCE" in src.defines(Variant(*[False] * 7, cook_torrance=True))
    assert Variant(*[False] * 7, cook_torrance=True).name == "cook_torrance"


# -- the white furnace ------------------------------------------------------------------------

@pytest.fixture(scope="module")
def furnace(gl_ctx):
    f = GLFurnace(gl_ctx)
    yield f
    f.release()


@pytest.mark.parametrize("roughness", [0.05, 0.1, 0.2, 0.35, 0.5, 0.75, 1.0])
def test_white_furnace_the_specular_lobe_conserves_energy(roughness, furnace, gl):
    for deg in (0.0, 30.0, 60.0, 80.0, 89.0):
        gl_a = furnace.albedo(roughness, math.radians(deg))
        ref_a = reference_albedo(roughness, math.radians(deg))
        assert gl_a <= 1.0 + 1e-3, (roughness, deg, gl_a)
        assert ref_a <= 1.0 + 1e-3, (roughness, deg, ref_a)
        assert gl_a == pytest.approx(ref_a, abs=1e-3)  # float32 GL against float64 numpy
        assert gl_a > 0.25  # the integral is real: single scattering loses at most 1 - ln 2


def test_white_furnace_matches_the_closed_forms(furnace, gl):
    # alpha = 1 at normal incidence: D = 1/pi, G2 = 2 cos/(1 + cos): A = 1 - ln 2
    assert furnace.albedo(1.0, 0.0) == pytest.approx(1 - math.log(2), abs=2e-4)
    assert reference_albedo(1.0, 0.0) == pytest.approx(1 - math.log(2), abs=2e-4)
    # a mirror-like lobe at normal incidence reflects everything
    assert reference_albedo(0.05, 0.0) == pytest.approx(1.0, abs=1e-3)
    assert furnace.albedo(0.05, 0.0) == pytest.approx(1.0, abs=1e-3)


@settings(max_examples=examples(15), deadline=None)
@given(st.floats(0.05, 1.0), st.floats(0.0, 1.55))
def test_the_shader_brdf_equals_the_reference_pointwise(furnace, roughness, theta_v):
    f_gl, w = furnace.integrand(roughness, theta_v)
    v, h, _ = half_vector_grid(roughness, theta_v)
    with np.errstate(under="ignore"):
        ldir = 2 * (h @ v)[:, None] * h - v
    n = np.broadcast_to([0.0, 0.0, 1.0], h.shape)
    f_ref = cook_torrance_fs(n, np.broadcast_to(v, h.shape), ldir, roughness ** 2,
                             np.ones((h.shape[0], 3)))[:, 0] * np.maximum(ldir[:, 2], 0.0)
    on = w > 0
    # float32: n.h is good to 6e-8, and 1 - n.h near a smooth lobe's peak is ~alpha^2/2 (1-2 %)
    np.testing.assert_allclose(f_gl[on], f_ref[on], rtol=3e-2, atol=1e-6 * f_ref.max())
    assert float(np.sum(f_gl * w)) <= 1.0 + 1e-3


# -- renders against the reference ------------------------------------------------------------

def test_cook_torrance_renders_match_the_reference(gl):
    d = get_display("small")
    sc = parse_scene(ct_scene(), source="ct")
    modules = [0, 9]
    refs = np.stack([ReferenceTracer(sc, d).module_image(d, k) for k in modules])
    with Renderer(sc, d, ctx=gl) as r:
        imgs = r.render(modules=modules)
    assert psnr(imgs, refs) >= 35.0
    # the BRDF matters: the same scene drawn with Blinn-Phong materials is far off
    bp = copy.deepcopy(BUILTIN_SCENES["still-life"])
    bp_refs = np.stack([ReferenceTracer(parse_scene(bp, source="bp"), d).module_image(d, k)
                        for k in modules])
    assert psnr(imgs, bp_refs) < psnr(imgs, refs) - 6.0
    # and so do roughness and metallic
    with Renderer(parse_scene(ct_scene(roughness=0.8, metallic=1.0), source="ct2"), d,
                  ctx=gl) as r:
        rough = r.render(modules=modules)
    assert psnr(rough, imgs) < 40.0
