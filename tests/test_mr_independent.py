"""The reference's independence from the shader, its own decoders and lookups, and the
edge-based geometry metric."""

from __future__ import annotations

import ast
import math
import struct
import zlib
from pathlib import Path

import numpy as np
import pytest
from PIL import Image

import renderer_sim.mixed_reality.material_textures as material_textures
import renderer_sim.mixed_reality.raster as raster
from renderer_sim.images import encode_png
from renderer_sim.mixed_reality import reference_inputs as ri
from renderer_sim.mixed_reality.camera import camera_uv, sample_image_bilinear
from renderer_sim.mixed_reality.colour import psnr, srgb_decode, to_srgb8
from renderer_sim.mixed_reality.environment import face_directions, sample_cube
from renderer_sim.mixed_reality.hpo import HPODisplay, get_display
from renderer_sim.mixed_reality.imagemetrics import edge_error_px, edge_map, geometry_probe
from renderer_sim.mixed_reality.raster import Renderer
from renderer_sim.mixed_reality.reference import ReferenceTracer
from renderer_sim.mixed_reality.scene import load_scene, parse_scene

MR = Path(raster.__file__).parent

#: What the reference may import from the package: the scene description, the display and
#: its ray table, the camera feed, the built-in probes' radiance, errors, its own inputs.
ALLOWED = {
    "renderer_sim._errors": None,
    "renderer_sim.mixed_reality.camera": {"CameraFeed", "open_camera"},
    "renderer_sim.mixed_reality.environment": {"PROBES", "probe_radiance"},
    "renderer_sim.mixed_reality.hpo": {"HPODisplay"},
    "renderer_sim.mixed_reality.raytrace": {"module_rays"},
    "renderer_sim.mixed_reality.scene": {"MRScene", "NORMAL_MAPS"},
    # the skybox's place (the scene description); the reference intersects it itself
    "renderer_sim.mixed_reality.skybox": {"skybox_for"},
    "renderer_sim.mixed_reality.reference_inputs": None,
    "renderer_sim.mixed_reality.reference_brdf": None,
    # the Monte Carlo reference of camera lighting builds on the reference tracer
    "renderer_sim.mixed_reality.reference": {"ReferenceTracer", "_probe"},
}


@pytest.mark.parametrize("module", ["reference.py", "reference_inputs.py",
                                    "reference_brdf.py", "reference_mc.py"])
def test_the_reference_imports_nothing_of_the_shader(module):
    tree = ast.parse((MR / module).read_text())
    for node in ast.walk(tree):
        if isinstance(node, ast.ImportFrom) and node.module and \
                node.module.startswith("renderer_sim"):
            assert node.module in ALLOWED, f"{module} imports {node.module}"
            allowed = ALLOWED[node.module]
            if allowed is not None:
                names = {a.name for a in node.names}
                assert names <= allowed, f"{module} imports {names - allowed} of {node.module}"
        elif isinstance(node, ast.Import):
            for a in node.names:
                assert not a.name.startswith("renderer_sim"), a.name


# -- the PNG decoder -------------------------------------------------------------------------

def _png(w, h, colour, depth, rows, filters, extra=b""):
    """A PNG file built here from the specification, each row filtered as ``filters``
    says (0 None, 1 Sub, 2 Up, 3 Average, 4 Paeth)."""
    bpp = max(1, {0: 1, 2: 3, 3: 1, 4: 2, 6: 4}[colour] * depth // 8)
    raw = bytearray()
    prev = bytes(len(rows[0]))
    for row, f in zip(rows, filters, strict=True):
        out = bytearray([f])
        for x, v in enumerate(row):
            a = row[x - bpp] if x >= bpp else 0
            b = prev[x]
            c = prev[x - bpp] if x >= bpp else 0
            if f == 0:
                pr = 0
            elif f == 1:
                pr = a
            elif f == 2:
                pr = b
            elif f == 3:
                pr = (a + b) // 2
            else:
                p = a + b - c
                pa, pb, pc = abs(p - a), abs(p - b), abs(p - c)
                pr = a if pa <= pb and pa <= pc else (b if pb <= pc else c)
            out.append((v - pr) & 0xFF)
        raw += out
        prev = row

    def chunk(kind, body):
        return struct.pack(">I", len(body)) + kind + body + struct.pack(
            ">I", zlib.crc32(kind + body))

    return (b"\x89PNG\r\n\x1a\n" + chunk(b"IHDR", struct.pack(">IIBBBBB", w, h, depth,
                                                              colour, 0, 0, 0))
            + extra + chunk(b"IDAT", zlib.compress(bytes(raw))) + chunk(b"IEND", b""))


def test_png_decoder_undoes_every_filter():
    rng = np.random.default_rng(3)
    pic = rng.integers(0, 256, (10, 7, 3), dtype=np.uint8)
    rows = [bytes(r.reshape(-1)) for r in pic]
    data = _png(7, 10, 2, 8, rows, [0, 1, 2, 3, 4, 4, 3, 2, 1, 0])
    np.testing.assert_array_equal(ri.decode_png(data), pic)
    grey16 = rng.integers(0, 65536, (5, 4), dtype=np.uint16)
    rows = [bytes(grey16[j].astype(">u2").tobytes()) for j in range(5)]
    np.testing.assert_array_equal(ri.decode_png(_png(4, 5, 0, 16, rows, [4, 3, 1, 2, 0]))[..., 0],
                                  grey16)
    bad = bytearray(data)
    bad[-20] ^= 0xFF  # inside IDAT: its CRC no longer matches
    with pytest.raises(ValueError, match="bad CRC"):
        ri.decode_png(bytes(bad), "x.png")
    with pytest.raises(ValueError, match=r"x\.png: not a PNG"):
        ri.decode_png(b"GIF89a", "x.png")


def test_png_decoder_matches_pillow(tmp_path):
    rng = np.random.default_rng(4)
    rgb = rng.integers(0, 256, (9, 11, 3), dtype=np.uint8)
    rgb[:, :5] = 40  # smooth parts, so that Pillow picks several filters
    for mode, arr in (("RGB", rgb), ("L", rgb[..., 0]), ("RGBA", np.dstack([rgb, rgb[..., 1]]))):
        p = tmp_path / f"{mode}.png"
        Image.fromarray(arr, mode=mode).save(p)
        got = ri.decode_png(p.read_bytes())
        np.testing.assert_array_equal(got.reshape(arr.shape), arr)
    pal = Image.fromarray(rgb[..., 0] // 32).convert("P")
    pal.save(tmp_path / "p.png")
    expect = np.asarray(Image.open(tmp_path / "p.png").convert("RGB"))
    np.testing.assert_array_equal(ri.decode_png((tmp_path / "p.png").read_bytes()), expect)
    # and the renderer's reader gives the same picture: both row 0 at the top
    (tmp_path / "e.png").write_bytes(encode_png(rgb))
    np.testing.assert_array_equal(ri.read_picture(str(tmp_path / "e.png")), rgb / 255.0)


# -- the lookups: two implementations of the documented conventions agree ---------------------

def test_cube_lookup_agrees_with_the_renderers_own():
    rng = np.random.default_rng(6)
    faces = rng.uniform(0, 4, (6, 8, 8, 3)).astype(np.float32)
    dirs = rng.normal(size=(4000, 3))
    np.testing.assert_allclose(ri.CubeMap(faces)(dirs), sample_cube(faces, dirs), atol=1e-9)
    np.testing.assert_allclose(ri.CubeMap.texel_directions(8), face_directions(8), atol=1e-12)


def test_camera_lookup_agrees_with_the_renderers_mapping():
    rng = np.random.default_rng(7)
    frame = rng.integers(0, 256, (30, 40, 3), dtype=np.uint8)
    dirs = rng.normal(size=(3000, 3)) * [0.4, 0.4, 1.0]
    dirs /= np.linalg.norm(dirs, axis=1, keepdims=True)
    lin, w = ri.camera_lookup(frame, dirs, 70.0)
    u, v, w2 = camera_uv(dirs, 70.0, 40 / 30)
    np.testing.assert_allclose(w, w2, atol=1e-12)
    seen = w2 > 0
    np.testing.assert_allclose(lin[seen], srgb_decode(sample_image_bilinear(frame, u, v))[seen],
                               atol=1e-12)


def test_srgb_from_the_standard_agrees():
    x = np.linspace(0, 1, 4001)
    np.testing.assert_allclose(ri.srgb_to_linear(x), srgb_decode(x), atol=1e-15)
    np.testing.assert_array_equal(ri.linear_to_srgb8(x), to_srgb8(x))


def test_builtin_normal_maps_agree_with_their_pictures():
    from renderer_sim.mixed_reality.scene import normal_map_image

    for name in ("bumps", "ripples"):
        pic = normal_map_image(name).astype(float) / 255 * 2 - 1
        n = pic.shape[0]
        c = (np.arange(n) + 0.5) / n
        uu, vv = np.meshgrid(c, c)
        exact = ri.builtin_normal(name, uu, vv)[::-1]  # a picture: v = 1 in row 0
        assert np.abs(pic - exact).max() < 0.01


# -- a convention bug no longer scores "inf" --------------------------------------------------

D = HPODisplay("independent", 4, 160, 120, screen_w_m=0.2, screen_h_m=0.15, module_z_m=0.3,
               module_span_m=0.48, observer_d_m=1.0, diffusion_deg=7.0)

QUAD_OBJ = ("v -0.06 -0.06 0\nv 0.06 -0.06 0\nv 0.06 0.06 0\nv -0.06 0.06 0\n"
            "vt 0 0\nvt 1 0\nvt 1 1\nvt 0 1\nvn 0 0 1\nf 1/1/1 2/2/1 3/3/1\nf 1/1/1 3/3/1 4/4/1\n")


def _tilted_quad(tmp_path):
    s = math.sqrt(0.5)
    pic = np.empty((16, 16, 3))
    pic[:8] = (0.0, s, s)  # the top half of the picture: tilted up
    pic[8:] = (0.0, -s, s)
    (tmp_path / "tilt.png").write_bytes(encode_png(np.rint((pic * 0.5 + 0.5) * 255)
                                                   .astype(np.uint8)))
    (tmp_path / "quad.obj").write_text(QUAD_OBJ)
    return parse_scene({
        "name": "tilt", "ambient": [0.02, 0.02, 0.02], "background": [0, 0, 0],
        "materials": {"m": {"albedo": [0.9, 0.9, 0.9], "specular": 0.0,
                            "normal_map": "tilt.png"}},
        "objects": [{"mesh": "quad.obj", "material": "m", "position": [0, 0, -0.02]}],
        "lights": [{"type": "directional", "direction": [0.0, -1.0, -1.0], "intensity": 1.0,
                    "shadows": False}]}, source="tilt.toml", base_dir=str(tmp_path))


def test_the_reference_lights_the_top_and_catches_an_upside_down_upload(gl, tmp_path,
                                                                        monkeypatch):
    scene = _tilted_quad(tmp_path)
    ref = ReferenceTracer(scene, D)
    refs = np.stack([ref.module_image(D, k) for k in range(D.n_modules)])
    g = refs[1].astype(float).mean(axis=2)
    assert g[25:45, 60:100].mean() > 150 and g[75:95, 60:100].mean() < 60  # top lit
    with Renderer(scene, D, ctx=gl) as r:
        good = psnr(r.render(), refs)
    for mod in (raster, material_textures):  # the old bug: rows uploaded as read
        monkeypatch.setattr(mod, "gl_rows", np.ascontiguousarray)
    with Renderer(scene, D, ctx=gl) as r:
        bad = psnr(r.render(), refs)
    assert good > 35 and bad < 20, (good, bad)


# -- the edge metric ---------------------------------------------------------------------------

def test_edge_error_measures_how_far_edges_moved():
    img = np.zeros((40, 60, 3), np.uint8)
    img[:, 20:] = 200
    moved = np.zeros_like(img)
    moved[:, 26:] = 200
    assert edge_map(img).any()
    assert edge_error_px(img, img) == 0.0
    assert edge_error_px(img, moved) == pytest.approx(6.0, abs=1.01)
    assert edge_error_px(np.stack([img, img]), np.stack([img, moved])) > 4
    assert edge_error_px(np.zeros_like(img), np.zeros_like(img)) == 0.0
    with pytest.raises(ValueError, match="differ in shape"):
        edge_error_px(img, img[:10])


def test_the_geometry_probe_flags_plain_untessellated_that_psnr_passes(gl, tmp_path):
    d = get_display("small")
    modules = [0, 15]
    scene = load_scene("plain")
    probe = geometry_probe(scene, tmp_path)
    refs, probe_refs = (np.stack([t.module_image(d, k) for k in modules])
                        for t in (ReferenceTracer(scene, d), ReferenceTracer(probe, d)))
    got = {}
    for level in (None, math.inf):
        with Renderer(scene, d, ctx=gl, tessellation_m=level) as r:
            real = r.render(modules=modules)
        with Renderer(probe, d, ctx=gl, tessellation_m=level) as r:
            probed = r.render(modules=modules)
        got[level] = (psnr(real, refs), edge_error_px(probed, probe_refs))
    (psnr_t, edge_t), (psnr_u, edge_u) = got[None], got[math.inf]
    assert psnr_u > 40 and psnr_t > 40  # PSNR passes both
    assert edge_u >= 5.0 and edge_t <= 1.5, got  # the edge metric flags the untessellated one
