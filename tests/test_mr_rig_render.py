"""Several cameras in the renderer ([[cameras]]: one cube map, the CAMERA_RIG variant): the GL
images match the independent reference, which looks each camera up straight from its
picture; one camera looking out of the display is today's camera exactly."""

from __future__ import annotations

import copy

import numpy as np
import pytest

from renderer_sim.mixed_reality import ReferenceTracer, Renderer, get_display
from renderer_sim.mixed_reality.colour import psnr
from renderer_sim.mixed_reality.scene import BUILTIN_SCENES, parse_scene

D = get_display("small")
MODULES = [3, 12]


def _museum(**change):
    d = copy.deepcopy(BUILTIN_SCENES["museum-case"])
    d.update(change)
    return d


def _rig_scene():
    d = _museum()
    mix = d.pop("camera")
    d["camera"] = {k: v for k, v in mix.items() if k != "source"}  # mix and gain stay
    d["cameras"] = [{"source": "synthetic", "fov_deg": 70.0},
                    {"source": "synthetic:160x120", "direction": [1.0, 0.0, 0.6],
                     "fov_deg": 90.0},
                    {"source": "synthetic:160x120", "direction": [-1.0, 0.3, 0.6],
                     "fov_deg": 90.0}]
    return parse_scene(d, source="rig.toml")


def test_the_rig_renders_as_the_reference_sees_it(gl):
    scene = _rig_scene()
    assert len(scene.camera.rig) == 3 and scene.camera.source is None and scene.uses_camera
    with Renderer(scene, D, ctx=gl) as r:
        imgs = r.render(modules=MODULES)
        assert any(k.camera_rig for k in r.programs)
        assert any("camera_rig" in k.name for k in r.programs)
    ref = ReferenceTracer(scene, D)
    try:
        want = np.stack([ref.module_image(D, k) for k in MODULES])
    finally:
        ref.close()
    assert psnr(imgs, want) > 35.0
    # the side cameras change the reflections (the single camera leaves those parts dark)
    one = parse_scene(_museum(), source="one.toml")
    with Renderer(one, D, ctx=gl) as r1:
        single = r1.render(modules=MODULES)
    assert np.abs(single.astype(int) - imgs).max() > 30
    assert psnr(single, want) < psnr(imgs, want) - 3


def test_one_camera_looking_out_is_todays_camera_exactly(gl):
    d = _museum()
    cam = d.pop("camera")
    d["camera"] = {k: v for k, v in cam.items() if k != "source"}
    d["cameras"] = [{"source": cam["source"], "direction": [0, 0, 1], "up": [0, 1, 0],
                     "fov_deg": cam["fov_deg"]}]
    as_rig = parse_scene(d)
    assert as_rig.camera.rig == () and as_rig.camera.source == cam["source"]
    with Renderer(as_rig, D, ctx=gl) as a, \
            Renderer(parse_scene(_museum()), D, ctx=gl) as b:
        np.testing.assert_array_equal(a.render(modules=[5]), b.render(modules=[5]))
        assert not any(k.camera_rig for k in a.programs)


def test_a_scene_without_a_rig_compiles_no_rig_code(gl):
    with Renderer(parse_scene(_museum()), D, ctx=gl) as r:
        r.render(modules=[0])
        assert r.programs and not any(k.camera_rig for k in r.programs)


@pytest.mark.parametrize(("change", "match"), [
    ({"cameras": [{"source": "synthetic", "direction": [1, 0, 0]}]}, "not both"),
    ({"camera": {"mix": 0.5}, "cameras": []}, "non-empty array"),
    ({"camera": {"mix": 0.5}, "cameras": [{"direction": [1, 0, 0]}]}, r"cameras\[0\]: needs a"),
    ({"camera": {"mix": 0.5}, "cameras": [{"source": "synthetic", "up": [0, 0, 2]}]},
     r"cameras\[0\]: .*must not be along"),
    ({"camera": {"mix": 0.5}, "cameras": [{"source": "synthetic", "lens": 3}]},
     r"cameras\[0\]: unknown key 'lens'"),
    ({"camera": {"mix": 0.5}, "cameras": [{"source": "synthetic", "fov_deg": 200}]},
     r"cameras\[0\]\.fov_deg"),
])
def test_bad_rigs_in_a_scene_are_one_line_naming_the_key(change, match):
    with pytest.raises(ValueError, match=match) as e:
        parse_scene(_museum(**change), source="rig.toml")
    assert "\n" not in str(e.value) and "rig.toml" in str(e.value)


def test_the_bench_row_reports_each_rig(gl):
    from latency_lab.bench.mr_cameras import bench_cameras
    from latency_lab.commands.bench import BENCHMARKS

    assert "mixed_reality.cameras" in BENCHMARKS
    rows = bench_cameras(quick=True, repeat=1)
    assert [(r["cameras"], r["cube_size"]) for r in rows] == [(1, None), (3, 256)]
    assert rows[0]["update_s"] is None and rows[1]["update_s"] > 0
    assert all(r["psnr_db"] > 35 and r["seconds_per_module"] > 0 for r in rows)
