"""Scene files: the built-in scenes, TOML and JSON, and errors that name the key or file."""

from __future__ import annotations

import json

import numpy as np
import pytest

from renderer_sim.images import encode_png
from renderer_sim.mixed_reality.hpo import get_display
from renderer_sim.mixed_reality.scene import (
    BUILTIN_SCENES,
    load_scene,
    normal_map_image,
    parse_scene,
    scene_names,
)

TOML = """
name = "cube-room"
tessellation_m = 0.02
ambient = [0.1, 0.1, 0.1]

[environment]
probe = "sky"

[camera]
source = "synthetic:64x48"
fov_deg = 60

[materials.chrome]
albedo = [0.5, 0.5, 0.5]
reflectivity = 0.9

[[objects]]
mesh = "cube.obj"
material = "chrome"
position = [0.0, 0.0, -0.05]
scale = 0.02

[[lights]]
type = "point"
position = [0.0, 0.1, 0.1]
intensity = 0.01
"""

OBJ = ("v -1 -1 0\nv 1 -1 0\nv 1 1 0\nv -1 1 0\nvn 0 0 1\n"
       "f 1//1 2//1 3//1\nf 1//1 3//1 4//1\n")


def test_builtin_scenes_parse_with_the_features_they_need():
    assert scene_names() == ["museum-case", "still-life", "plain"]
    f = {n: load_scene(n).features() for n in scene_names()}
    assert f["museum-case"] == {"shadows": True, "reflections": True, "camera": True,
                                "normal_maps": True, "skybox": False}
    assert f["still-life"]["shadows"] and f["still-life"]["normal_maps"]
    assert not f["still-life"]["reflections"]
    assert not any(f["plain"].values())


def test_scenes_fit_both_presets():
    for name in scene_names():
        sc = load_scene(name)
        for preset in ("small", "large"):
            d = get_display(preset)
            lo, hi = sc.fitted(d).bounds()
            assert -d.module_z_m < lo[2] and hi[2] < d.observer_d_m
        assert sc.fit_scale(get_display("small")) == 1.0


def test_toml_and_json_scene_files(tmp_path):
    (tmp_path / "cube.obj").write_text(OBJ)
    p = tmp_path / "room.toml"
    p.write_text(TOML)
    sc = load_scene(p)
    assert sc.name == "cube-room"
    assert sc.tessellation_m == 0.02
    assert sc.environment.probe == "sky"
    assert sc.camera.source == "synthetic:64x48"
    assert sc.objects[0].material.reflectivity == 0.9
    lo, hi = sc.bounds()
    np.testing.assert_allclose(lo, [-0.02, -0.02, -0.05])
    np.testing.assert_allclose(hi, [0.02, 0.02, -0.05])
    assert sc.lights[0].type == "point" and sc.lights[0].n_shadow_maps == 6
    import tomllib

    j = tmp_path / "room.json"
    j.write_text(json.dumps(tomllib.loads(TOML)))
    sj = load_scene(j)
    assert sj.features() == sc.features()
    np.testing.assert_array_equal(sj.objects[0].mesh.positions, sc.objects[0].mesh.positions)


def _with(**changes):
    d = json.loads(json.dumps(BUILTIN_SCENES["plain"]))
    d.update(changes)
    return d


@pytest.mark.parametrize(("data", "message"), [
    (_with(colour=[1, 1, 1]), r"scene.toml: unknown key 'colour'"),
    (_with(materials={"grey": {"albedo": [1, 1, 1], "glossiness": 3}}),
     r"materials.grey: unknown key 'glossiness'"),
    (_with(objects=[{"mesh": "sphere", "colour": 1}]), r"objects\[0\]: unknown key 'colour'"),
    (_with(objects=[{"mesh": "sphere", "material": "gold"}]),
     r"objects\[0\].material: unknown material 'gold'"),
    (_with(objects=[{"mesh": "sphere", "params": {"radius": -1}}]), r"objects\[0\].params"),
    (_with(objects=[{"material": "grey"}]), r"objects\[0\]: missing key 'mesh'"),
    (_with(objects=[]), r"objects: a scene needs a non-empty list"),
    (_with(lights=[{"type": "laser"}]), r"lights\[0\].type: must be directional"),
    (_with(lights=[{"type": "point", "position": [0, 1, 0], "direction": [0, -1, 0]}]),
     r"lights\[0\].direction: a point light has no direction"),
    (_with(lights=[{"type": "spot", "position": [0, 1, 0], "inner_deg": 40,
                    "outer_deg": 30}]), r"lights\[0\]: inner_deg must be less"),
    # (shadow maps are limited by the GL's texture units: tests/test_mr_textures.py)
    (_with(lights=[{"type": "point", "position": [0, 1, k]} for k in range(5)]),
     r"lights: at most 4 lights, got 5"),
    (_with(lights=[{"type": "directional", "direction": [0, 0, 0]}]),
     r"lights\[0\].direction: must be a non-zero vector"),
    (_with(ambient=[0.1, "x", 0.1]), r"ambient: must be a finite number"),
    (_with(tone_map="aces"), r"tone_map: must be 'none' or 'reinhard'"),
    (_with(environment={"probe": "sky", "blur": 2}), r"environment: unknown key 'blur'"),
    (_with(camera={"source": "synthetic", "fov_deg": 200}), r"camera.fov_deg: must be <= 170"),
])
def test_bad_scenes_name_the_key(data, message):
    with pytest.raises(ValueError, match=message):
        parse_scene(data, source="scene.toml")


def test_missing_files_are_named(tmp_path):
    with pytest.raises(FileNotFoundError, match=r"objects\[0\].mesh: .*vase.obj: no such mesh"):
        parse_scene(_with(objects=[{"mesh": "vase.obj"}]), source="s.toml",
                    base_dir=str(tmp_path))
    with pytest.raises(FileNotFoundError, match=r"normal_map: .*wood.png: no such file"):
        parse_scene(_with(materials={"m": {"normal_map": "wood.png"}}), source="s.toml",
                    base_dir=str(tmp_path))
    with pytest.raises(FileNotFoundError, match=r"environment.probe: .*hall.npy"):
        parse_scene(_with(environment={"probe": "hall.npy"}), source="s.toml",
                    base_dir=str(tmp_path))
    with pytest.raises(FileNotFoundError, match=r"no such scene file.*built-in: museum-case"):
        load_scene(tmp_path / "missing.toml")
    bad = tmp_path / "broken.toml"
    bad.write_text("name = \n")
    with pytest.raises(ValueError, match=r"broken.toml: not valid TOML"):
        load_scene(bad)
    bad = tmp_path / "broken.json"
    bad.write_text("{\n  \"name\": ,\n}")
    with pytest.raises(ValueError, match=r"broken.json: not valid JSON \(line 2"):
        load_scene(bad)
    odd = tmp_path / "scene.yaml"
    odd.write_text("name: x\n")
    with pytest.raises(ValueError, match=r"must end in .toml or .json"):
        load_scene(odd)


def test_normal_maps_are_unit_tangent_space_normals(tmp_path):
    for name in ("bumps", "ripples"):
        img = normal_map_image(name)
        assert img.dtype == np.uint8 and img.shape == (256, 256, 3)
        n = img.astype(float) / 255 * 2 - 1
        np.testing.assert_allclose(np.linalg.norm(n, axis=-1), 1.0, atol=0.02)
        assert n[..., 2].min() > 0.3  # tilted, never flipped
        assert n[..., 0].std() > 0.05  # not flat
    p = tmp_path / "flat.png"
    p.write_bytes(encode_png(np.full((4, 4, 3), [128, 128, 255], np.uint8)))
    np.testing.assert_array_equal(normal_map_image("flat.png", str(tmp_path))[0, 0],
                                  [128, 128, 255])
