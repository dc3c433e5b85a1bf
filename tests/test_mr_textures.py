"""Texture units from the GL's budget, and albedo (colour) textures: sRGB decoded by the GL
before filtering, mipmapped and anisotropically filtered (real GL, Mesa llvmpipe)."""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest
from helpers import QUAD_OBJ, one_line_error

from renderer_sim.images import encode_png
from renderer_sim.mixed_reality import material_textures, units
from renderer_sim.mixed_reality.colour import psnr
from renderer_sim.mixed_reality.hpo import HPODisplay
from renderer_sim.mixed_reality.raster import Renderer
from renderer_sim.mixed_reality.reference import ReferenceTracer
from renderer_sim.mixed_reality.scene import parse_scene
from renderer_sim.mixed_reality.units import TextureUnitError

D = HPODisplay("textures", 4, 160, 120, screen_w_m=0.2, screen_h_m=0.15, module_z_m=0.3,
               module_span_m=0.48, observer_d_m=1.0, diffusion_deg=7.0)



def _points(n, shadows):
    return [{"type": "point", "position": [0.05 * (k - 1.5), 0.08, 0.05], "intensity": 0.002,
             "shadows": shadows} for k in range(n)]


def _lights_scene(lights, normal_map="bumps"):
    return parse_scene({
        "name": "many-points", "ambient": [0.05, 0.05, 0.05],
        "materials": {"m": {"albedo": [0.7, 0.6, 0.5], "normal_map": normal_map}},
        "objects": [{"mesh": "plane", "params": {"width": 0.3, "depth": 0.2}, "material": "m",
                     "position": [0, -0.05, -0.05]},
                    {"mesh": "sphere", "params": {"radius": 0.03}, "position": [0, -0.02,
                                                                                -0.05]}],
        "lights": lights}, source="many.toml")


# -- the texture-unit budget -------------------------------------------------------------------

def test_four_point_lights_without_skips_render_as_with_them(gl):
    # 24 shadow maps without the skips: at fixed units (4 + j) they ran over the normal
    # map's unit 15; from the budget they get units of their own
    scene = _lights_scene(_points(4, shadows=False))
    with Renderer(scene, D, ctx=gl, skip=False) as slow:
        assert slow.shadows.n_maps == 24
        assert slow.units["shadow_maps"] + 24 <= units.max_texture_units(gl.info)
        assert len(set(slow.units.values())) == len(slow.units)
        a = slow.render(modules=[1, 2])
    with Renderer(scene, D, ctx=gl) as fast:
        assert fast.shadows.n_maps == 0
        b = fast.render(modules=[1, 2])
    assert psnr(a, b) > 45
    # and with shadows: four point lights (24 maps) fit llvmpipe's 32 units
    with Renderer(_lights_scene(_points(4, shadows=True)), D, ctx=gl) as r:
        assert r.shadows.n_maps == 24
        r.render_module(1)


def test_a_scene_over_the_gl_limit_is_refused_before_rendering(gl, monkeypatch):
    monkeypatch.setattr("renderer_sim.mixed_reality.raster.max_texture_units",
                        lambda info: 16)
    # with skips: 3 shadow-casting point lights need 18 maps + the ray table + the normal map
    with pytest.raises(TextureUnitError, match=r"scene 'many-points': its 3 lights \(3 point\) "
                                               r"need 18 shadow maps, 20 texture units in all; "
                                               r"this OpenGL's fragment shader has 16"):
        Renderer(_lights_scene(_points(3, shadows=True)), D, ctx=gl)
    # without skips every light gets maps: 3 point lights without shadows need 18 + the
    # ray table, camera, normal map and albedo map
    scene = _lights_scene(_points(3, shadows=False))
    with Renderer(scene, D, ctx=gl) as r:  # fine with the skips
        r.render_module(0)
    with pytest.raises(TextureUnitError, match=r"3 lights \(3 point\) need 18 shadow maps, "
                                               r"22 texture units in all with --no-skip"):
        Renderer(scene, D, ctx=gl, skip=False)
    # two fit: 12 maps and 4 others, units 0 to 15
    with Renderer(_lights_scene(_points(2, shadows=False)), D, ctx=gl, skip=False) as r:
        assert r.units["shadow_maps"] + 12 == 16
        r.render_module(0)


def test_the_cli_refuses_it_in_one_line_with_exit_2(tmp_path, capsys, monkeypatch):
    import json
    (tmp_path / "s.json").write_text(json.dumps({
        "materials": {"m": {"albedo": [0.5, 0.5, 0.5]}},
        "objects": [{"mesh": "sphere", "material": "m", "position": [0, 0, -0.03]}],
        "lights": _points(4, shadows=False)}))
    monkeypatch.setattr("renderer_sim.mixed_reality.raster.max_texture_units",
                        lambda info: 16)
    out = tmp_path / "r"
    one_line_error(capsys, 2, ["render", str(tmp_path / "s.json"), "--out", str(out),
                               "--modules", "0", "--no-skip"],
                   "4 lights (4 point)", "has 16 (GL_MAX_TEXTURE_IMAGE_UNITS)", "--no-skip")
    assert not out.exists()


def test_the_limit_is_the_gls():
    assert units.max_texture_units({"GL_MAX_TEXTURE_IMAGE_UNITS": 32}) == 32
    assert units.max_texture_units({}) == 16  # what GL 3.3 guarantees


# -- albedo textures ---------------------------------------------------------------------------

DARK, LIGHT = 40, 220


def _checker(n=64, cells=4):
    i = (np.arange(n) * cells) // n
    c = np.where((i[:, None] + i[None, :]) % 2 == 0, LIGHT, DARK).astype(np.uint8)
    img = np.repeat(c[..., None], 3, axis=2)
    img[..., 2] = c // 2  # a colour texture: blue at half the code
    return img


def _checker_quad(tmp_path, albedo_map="checker.png"):
    (tmp_path / "quad.obj").write_text(QUAD_OBJ)
    (tmp_path / "checker.png").write_bytes(encode_png(_checker()))
    return parse_scene({
        "name": "checker", "ambient": [0, 0, 0], "background": [0, 0, 0],
        "materials": {"m": {"albedo": [1, 1, 1], "specular": 0.0, "albedo_map": albedo_map}},
        "objects": [{"mesh": "quad.obj", "material": "m", "position": [0, 0, -0.02]}],
        # straight into the screen: n.l = 1 everywhere on the quad
        "lights": [{"type": "directional", "direction": [0, 0, -1], "intensity": 1.0,
                    "shadows": False}]}, source=str(tmp_path / "c.toml"),
        base_dir=str(tmp_path))


def test_an_albedo_map_is_decoded_from_srgb_and_matches_the_reference(gl, tmp_path,
                                                                     monkeypatch):
    scene = _checker_quad(tmp_path)
    with Renderer(scene, D, ctx=gl) as r:
        imgs = r.render()
    # lit at n.l = 1 with albedo 1: the output's sRGB code is the texel's own code in the
    # middle of a cell (an undecoded texture would come out brighter: 40 -> 109)
    img = imgs[1].astype(int)
    h, w = img.shape[:2]
    cell = img[h // 2 - 15:h // 2 - 9, w // 2 + 9:w // 2 + 15]  # in the cell right of centre
    codes = sorted({int(v) for v in np.unique(cell[..., 0])})
    assert codes and all(abs(v - DARK) <= 1 or abs(v - LIGHT) <= 1 for v in codes), codes
    ref = ReferenceTracer(scene, D)
    refs = np.stack([ref.module_image(D, k) for k in range(D.n_modules)])
    # (anisotropic filtering integrates over each pixel's footprint where the reference
    # samples a point: the cells' edges differ by a few levels, 35 dB)
    good = psnr(imgs, refs)
    monkeypatch.setattr(material_textures, "GL_SRGB8", 0x8051)  # GL_RGB8: filtered undecoded
    with Renderer(scene, D, ctx=gl) as r:
        bad = psnr(r.render(), refs)
    assert good > 32 and bad < 20, (good, bad)
    # the top-left cell of the picture is at the quad's top left (v up)
    assert abs(img[h // 2 - 36, w // 2 - 36, 0] - LIGHT) <= 2
    assert abs(img[h // 2 - 36, w // 2 - 12, 0] - DARK) <= 2
    assert abs(img[h // 2 - 36, w // 2 - 36, 2] - LIGHT // 2) <= 2  # blue at half the code


def test_albedo_maps_are_checked_at_parse_time(tmp_path):
    (tmp_path / "quad.obj").write_text(QUAD_OBJ)
    (tmp_path / "a.tga").write_bytes(b"x")
    with pytest.raises(FileNotFoundError, match=r"materials.m.albedo_map: .*nope.png: no "
                                                r"such file"):
        _checker_quad(tmp_path, "nope.png")
    with pytest.raises(ValueError, match=r"materials.m.albedo_map: .*a\.tga: unknown texture "
                                         r"format"):
        _checker_quad(tmp_path, "a.tga")


def _far_rows_energy(img, floor_rows):
    """High-frequency energy of the floor's far rows: the mean absolute second difference
    along each row (moiré and aliasing), in the top quarter of the floor's rows."""
    g = img.astype(float).mean(axis=2)
    top = floor_rows[: max(2, len(floor_rows) // 4)]
    return float(np.abs(np.diff(g[top], n=2, axis=1)).mean())


def test_mipmaps_take_the_moire_off_a_grazing_floor(gl, tmp_path):
    n = 64
    i = (np.arange(n) * 16) // n  # 16 x 16 cells of 4 texels
    c = np.where((i[:, None] + i[None, :]) % 2 == 0, 230, 20).astype(np.uint8)
    (tmp_path / "fine.png").write_bytes(encode_png(np.repeat(c[..., None], 3, axis=2)))
    scene = parse_scene({
        "name": "floor", "ambient": [0.4, 0.4, 0.4], "background": [0, 0, 0],
        "materials": {"m": {"albedo": [1, 1, 1], "specular": 0.0, "albedo_map": "fine.png",
                            "uv_scale": 3.0}},
        "objects": [{"mesh": "plane", "params": {"width": 0.4, "depth": 0.4},
                     "material": "m", "position": [0, -0.07, -0.1]}],
        "lights": [{"type": "directional", "direction": [0, -1, -0.3], "intensity": 0.5,
                    "shadows": False}]}, source=str(tmp_path / "f.toml"),
        base_dir=str(tmp_path))
    plain = replace(scene, objects=tuple(replace(o, material=replace(o.material, mipmaps=False))
                                         for o in scene.objects))
    with Renderer(scene, D, ctx=gl) as r:
        assert r.anisotropy > 1  # llvmpipe has GL_EXT_texture_filter_anisotropic
        mip = r.render_module(1)
    with Renderer(plain, D, ctx=gl) as r:
        flat = r.render_module(1)
    rows = np.nonzero((flat.max(axis=2) > 0).mean(axis=1) > 0.9)[0]
    assert len(rows) > 10
    e_mip, e_flat = _far_rows_energy(mip, rows), _far_rows_energy(flat, rows)
    assert e_mip < 0.5 * e_flat, (e_mip, e_flat)
