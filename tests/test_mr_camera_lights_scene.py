"""Lights from the camera named in the scene file ([camera] lights = K): `latency-lab render`
draws them (camera_lighting.renderer_for), and bad values are one line naming the key."""

from __future__ import annotations

import copy
import json

import pytest

from latency_lab.cli import main
from renderer_sim.display import read_png
from renderer_sim.mixed_reality.camera_lighting import CameraLitRenderer, renderer_for
from renderer_sim.mixed_reality.hpo import get_display
from renderer_sim.mixed_reality.raster import Renderer
from renderer_sim.mixed_reality.scene import BUILTIN_SCENES, parse_scene


def _plain(camera):
    d = copy.deepcopy(BUILTIN_SCENES["plain"])
    d["lights"] = []  # lit by the camera alone
    if camera is not None:
        d["camera"] = camera
    return d


def test_renderer_for_follows_the_scene(gl):
    d = get_display("small")
    lit = parse_scene(_plain({"source": "synthetic", "lights": 4, "light_shadows": 0}))
    assert lit.camera.lights == 4 and lit.camera.light_shadows == 0
    with renderer_for(lit, d, ctx=gl) as r:
        assert isinstance(r, CameraLitRenderer) and len(r.scene.lights) == 4
    with renderer_for(parse_scene(_plain(None)), d, ctx=gl) as r:
        assert type(r) is Renderer


def test_render_draws_the_camera_lights_of_the_scene_file(tmp_path, capsys):
    imgs = {}
    for k in (0, 4):
        scene = tmp_path / f"lit{k}.json"
        scene.write_text(json.dumps(_plain({"source": "synthetic", "lights": k})))
        out = tmp_path / f"out{k}"
        assert main(["render", str(scene), "--display", "small", "--modules", "7",
                     "--out", str(out)]) == 0
        imgs[k] = read_png(out / "module_007.png").astype(int)
    capsys.readouterr()
    # without lights only the ambient term; the camera's lights brighten the objects
    diff = (imgs[4] - imgs[0]).sum(axis=-1)
    assert (diff != 0).mean() > 0.05 and diff[diff != 0].mean() > 20


@pytest.mark.parametrize(("camera", "match"), [
    ({"lights": 3}, r"camera\.lights: must be 0 or a power of two"),
    ({"lights": True}, r"camera\.lights"),
    ({"lights": 4, "light_smoothing": 1.0}, r"camera\.light_smoothing: must be in \[0, 1\)"),
    ({"lights": 4, "light_shadows": -1}, r"camera\.light_shadows"),
    ({"light_shadows": 2}, "need camera.lights"),
])
def test_bad_camera_light_keys_are_one_line(camera, match):
    with pytest.raises(ValueError, match=match) as e:
        parse_scene(_plain(camera), source="lit.toml")
    assert "\n" not in str(e.value) and "lit.toml" in str(e.value)
