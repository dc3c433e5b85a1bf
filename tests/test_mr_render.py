"""The rasterising HPO renderer on real OpenGL (Mesa llvmpipe through EGL here).

Golden images: ``tests/data/mr_golden`` holds reference renders of the built-in scenes on a
4-module, 160 x 120 display. A missing reference fails; ``./run-tests --regen-golden -k
golden`` rewrites them; a mismatch writes the render and a diff image next to the test's
temporary directory and names them.
"""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest

from renderer_sim.images import encode_png, read_png
from renderer_sim.mixed_reality.colour import SRGB_GLSL, psnr, srgb_decode, srgb_encode, to_srgb8
from renderer_sim.mixed_reality.hpo import HPODisplay, get_display
from renderer_sim.mixed_reality.raster import Renderer
from renderer_sim.mixed_reality.reference import ReferenceTracer
from renderer_sim.mixed_reality.scene import BUILTIN_SCENES, load_scene, parse_scene, scene_names

GOLDEN = Path(__file__).parent / "data" / "mr_golden"
TINY = HPODisplay("golden", 4, 160, 120, screen_w_m=0.2, screen_h_m=0.15, module_z_m=0.3,
                  module_span_m=0.48, observer_d_m=1.0, diffusion_deg=7.0)


@pytest.mark.parametrize("name", scene_names())
def test_golden_images(name, gl, request, tmp_path):
    with Renderer(load_scene(name), TINY, ctx=gl) as r:
        imgs = r.render()
    strip = np.concatenate(list(imgs), axis=1)
    ref_path = GOLDEN / f"{name}.png"
    if request.config.getoption("--regen-golden"):
        GOLDEN.mkdir(parents=True, exist_ok=True)
        ref_path.write_bytes(encode_png(strip))
        pytest.skip(f"rewrote {ref_path}")
    assert ref_path.exists(), (f"{ref_path} is missing: run ./run-tests --regen-golden -k "
                               f"golden to make it")
    ref = read_png(ref_path)
    assert ref.shape == strip.shape
    diff = np.abs(strip.astype(np.int16) - ref).max(axis=2)
    bad = float(np.mean(diff > 16))
    if bad > 0.002 or psnr(strip, ref) < 45:
        out = tmp_path / f"{name}_render.png"
        out.write_bytes(encode_png(strip))
        dimg = np.repeat(np.minimum(diff * 8, 255).astype(np.uint8)[..., None], 3, axis=2)
        (tmp_path / f"{name}_diff.png").write_bytes(encode_png(dimg))
        pytest.fail(f"{name}: {bad:.2%} of pixels differ by more than 16 levels, PSNR "
                    f"{psnr(strip, ref):.1f} dB; render and diff image in {tmp_path}")


@pytest.mark.parametrize("name", scene_names())
def test_default_tessellation_reaches_35_db_against_the_ray_traced_reference(name, gl):
    d = get_display("small")
    scene = load_scene(name)
    ref = ReferenceTracer(scene, d)
    modules = [0, 9]
    refs = np.stack([ref.module_image(d, k) for k in modules])
    with Renderer(scene, d, ctx=gl) as r:
        default = psnr(r.render(modules=modules), refs)
    with Renderer(scene, d, ctx=gl, tessellation_m=math.inf) as r:
        untessellated = psnr(r.render(modules=modules), refs)
    assert default >= 35.0
    assert default > untessellated + 3.0  # tessellation is what buys the accuracy


def test_skips_change_nothing_in_the_image_and_do_less_work(gl):
    d = TINY
    for name in scene_names():
        scene = load_scene(name)
        with Renderer(scene, d, ctx=gl, skip=False) as slow:
            a = slow.render(t_s=0.5)
            slow_stats = slow.stats
        with Renderer(scene, d, ctx=gl) as fast:
            b = fast.render(t_s=0.5)
            fast.render(t_s=0.5)
            st = fast.stats
        assert int(np.abs(a.astype(int) - b).max()) <= 2, name
        n_maps = sum(lt.n_shadow_maps for lt in scene.lights)
        assert st.shadow_passes == n_maps  # once, then cached across modules and frames
        assert slow_stats.shadow_passes == d.n_modules * sum(
            6 if lt.type == "point" else 1 for lt in scene.lights)
        assert st.camera_uploads == (1 if scene.uses_camera else 0)
        assert slow_stats.camera_uploads == 1
        defines = " ".join(fast.stats.programs.values())
        assert ("SHADOWS" in defines) == bool(scene.shadow_lights)
        assert ("CAMERA" in defines) == scene.uses_camera
        assert ("NORMAL_MAP" in defines) == scene.uses_normal_maps
        assert all({"SHADOWS", "REFLECT", "CAMERA", "NORMAL_MAP"} <= set(v.split())
                   for v in slow_stats.programs.values())


def _moved(dx: float):
    d = BUILTIN_SCENES["plain"]
    objs = [dict(o, position=[o["position"][0] + dx, *o["position"][1:]]) for o in d["objects"]]
    return parse_scene(dict(d, objects=objs), source="moved")


def test_modules_that_see_nothing_are_skipped(gl):
    d = get_display("small")
    with Renderer(_moved(0.12), d, ctx=gl) as r:
        culled = r.render()
        st = r.stats
    with Renderer(_moved(0.12), d, ctx=gl, skip={"variants", "shadow_cache"}) as r:
        full = r.render()
    assert st.draws_skipped > 0
    np.testing.assert_array_equal(culled, full)
    # A scene far off to the side: no module sees it, every image is the background.
    far = parse_scene(dict(BUILTIN_SCENES["plain"], objects=[
        {"mesh": "sphere", "params": {"radius": 0.01}, "position": [0.9, 0.0, -0.2]}]),
        source="far")
    with Renderer(far, d, ctx=gl) as r:
        imgs = r.render()
        assert r.stats.modules_skipped == d.n_modules
        assert np.all(imgs == r.background8)


def test_deep_scenes_are_scaled_to_fit_and_bad_skips_refused(gl):
    deep = parse_scene(dict(BUILTIN_SCENES["plain"], objects=[
        {"mesh": "sphere", "params": {"radius": 0.05}, "position": [0.0, 0.0, -0.29]}]),
        source="deep")
    d = get_display("small")
    with Renderer(deep, d, ctx=gl, tessellation_m=1.0) as r:
        assert r.scale == pytest.approx(0.85 * 0.3 / 0.34)
        assert r.lo[2] == pytest.approx(-0.85 * 0.3)
        r.render_module(0)
    with pytest.raises(ValueError, match="unknown skip 'magic'"):
        Renderer(load_scene("plain"), TINY, ctx=gl, skip={"magic"})


def test_pinhole_views_match_the_reference(gl):
    scene = load_scene("still-life")
    d = get_display("small")
    w, h, pitch, cz = 96, 72, 0.2 / 96, 1.0
    xs = [-0.1, 0.0, 0.12]
    with Renderer(scene, d, ctx=gl) as r:
        views = r.render_views(xs, capture_z_m=cz, width=w, height=h, pixel_pitch_m=pitch)
    ref = ReferenceTracer(scene, d)
    px = (-w / 2 + np.arange(w) + 0.5) * pitch
    py = (h / 2 - np.arange(h) - 0.5) * pitch
    sx, sy = np.meshgrid(px, py)
    s = np.stack([sx, sy, np.zeros_like(sx)], axis=-1).reshape(-1, 3)
    for x, view in zip(xs, views, strict=True):
        c = np.array([x, 0.0, cz])
        dirs = s - c
        dirs /= np.linalg.norm(dirs, axis=1, keepdims=True)
        expect = ref.encode(ref.shade(np.broadcast_to(c, s.shape), dirs)).reshape(h, w, 3)
        assert psnr(view, expect) > 35.0
    with Renderer(scene, d, ctx=gl) as r, pytest.raises(ValueError, match="capture line"):
        r.render_views([0.0], capture_z_m=-0.5, width=8, height=8, pixel_pitch_m=0.01)


def test_calibration_warp_is_applied_per_module(gl):
    from renderer_sim.mixed_reality.calibration import Calibration

    d = TINY
    dx = np.zeros((d.n_modules, d.module_h, d.module_w), np.float32)
    dy = np.zeros_like(dx)
    dx[1] = 3.0  # module 1 shows the image 3 px to the left of where it rendered it
    cal = Calibration(dx, dy)
    with Renderer(load_scene("plain"), d, ctx=gl) as r:
        plain = r.render()
    with Renderer(load_scene("plain"), d, ctx=gl, calibration=cal) as r:
        warped = r.render()
    np.testing.assert_array_equal(warped[0], plain[0])
    np.testing.assert_array_equal(warped[1][:, :-3], plain[1][:, 3:])
    assert np.all(warped[1][:, -3:] == 0)
    wrong = Calibration(dx[:2], dy[:2])
    with pytest.raises(ValueError, match="shape"):
        Renderer(load_scene("plain"), d, ctx=gl, calibration=wrong)


def test_srgb_round_trips(gl):
    u8 = np.arange(256, dtype=np.uint8)
    np.testing.assert_array_equal(to_srgb8(srgb_decode(u8)), u8)
    x = np.linspace(0.0, 1.0, 1001)
    np.testing.assert_allclose(srgb_decode(srgb_encode(x)), x, atol=1e-12)
    assert srgb_decode(np.array([0.5]))[0] == pytest.approx(0.21404, abs=1e-5)
    # The shader's pair agrees with numpy's.
    prog = gl.program(vertex_shader="#version 330\nin vec2 pos; out vec2 uv; void main() "
                                    "{ uv = pos * 0.5 + 0.5; gl_Position = vec4(pos, 0, 1); }",
                      fragment_shader="#version 330\n" + SRGB_GLSL + """
in vec2 uv; out vec4 c;
void main() { float x = (floor(gl_FragCoord.x) + 0.5) / 256.0;
              c = vec4(srgb_encode(vec3(x)).x, srgb_decode(vec3(x)).x, 0.0, 1.0); }""")
    quad = gl.buffer(np.array([-1, -1, 1, -1, -1, 1, 1, 1], "f4").tobytes())
    vao = gl.vertex_array(prog, [(quad, "2f", "pos")])
    tex = gl.texture((256, 1), 4, dtype="f4")
    fbo = gl.framebuffer(color_attachments=[tex])
    fbo.use()
    vao.render(gl.TRIANGLE_STRIP)
    out = np.frombuffer(fbo.read(components=4, dtype="f4"), "f4").reshape(256, 4)
    x = (np.arange(256) + 0.5) / 256
    np.testing.assert_allclose(out[:, 0], srgb_encode(x), atol=2e-6)
    np.testing.assert_allclose(out[:, 1], srgb_decode(x), atol=2e-6)
    gl.detect_framebuffer(0).use()
    for o in (fbo, tex, vao, quad, prog):
        o.release()


SKY_SCENE = {
    "name": "sky-test", "tone_map": "reinhard", "exposure": 1.5,
    "environment": {"probe": "sky", "intensity": 0.8, "skybox": True},
    "materials": {"chrome": {"albedo": [0.4, 0.4, 0.45], "specular": 0.6, "shininess": 80.0,
                             "reflectivity": 0.7},
                  "floor": {"albedo": [0.5, 0.45, 0.4]}},
    "objects": [
        {"mesh": "plane", "params": {"width": 0.3, "depth": 0.2}, "material": "floor",
         "position": [0.0, -0.05, -0.05]},
        {"mesh": "sphere", "params": {"radius": 0.03}, "material": "chrome",
         "position": [0.0, -0.02, -0.04]},
    ],
    "lights": [{"type": "point", "position": [0.05, 0.06, 0.04], "intensity": 0.004,
                "shadows": True}],
}


def test_skybox_point_light_shadows_and_tone_mapping_match_the_reference(gl):
    scene = parse_scene(SKY_SCENE, source="sky-test")
    assert scene.features() == {"shadows": True, "reflections": True, "camera": False,
                                "normal_maps": False, "skybox": True}
    d = get_display("small")
    ref = ReferenceTracer(scene, d)
    modules = [2, 12]
    refs = np.stack([ref.module_image(d, k) for k in modules])
    with Renderer(scene, d, ctx=gl) as r:
        imgs = r.render(modules=modules)
        assert r.stats.shadow_passes == 6  # six 2D maps for the point light, once
        assert r.stats.camera_uploads == 0
    assert psnr(imgs, refs) >= 35.0
    # The sky fills what no object covers: the top rows are the probe, not the background.
    top = imgs[:, :10].reshape(-1, 3).astype(float)
    assert top.std(axis=0).max() > 1.0 or top.mean() > 40
    assert np.abs(top.mean(axis=0) - r.background8).max() > 20


def test_moving_an_object_re_renders_the_shadows_once(gl):
    scene = load_scene("still-life")
    with Renderer(scene, TINY, ctx=gl) as r:
        before = r.render()
        passes = r.stats.shadow_passes
        r.render()
        assert r.stats.shadow_passes == passes  # still: cached
        r.transform_object("ball", position=(0.03, 0.0, 0.0))
        moved = r.render()
        assert r.stats.shadow_passes == 2 * passes  # once more, for the new geometry
        r.render()
        assert r.stats.shadow_passes == 2 * passes
        assert np.abs(moved.astype(int) - before).max() > 50
        # Moving it back restores the image; bad moves are refused and change nothing.
        r.transform_object("ball")
        np.testing.assert_array_equal(r.render(), before)
        with pytest.raises(ValueError, match=r"no object 'teapot'.*ball"):
            r.transform_object("teapot")
        with pytest.raises(ValueError, match="must lie between the modules"):
            r.transform_object("ball", position=(0.0, 0.0, 5.0))
        np.testing.assert_array_equal(r.render(), before)
    # The same move through the scene file gives the same image.
    d = json_copy(BUILTIN_SCENES["still-life"])
    ball = next(o for o in d["objects"] if o["name"] == "ball")
    ball["position"][0] += 0.03
    with Renderer(parse_scene(d), TINY, ctx=gl) as r:
        np.testing.assert_array_equal(r.render(), moved)


def json_copy(d):
    import json

    return json.loads(json.dumps(d))


def test_observer_views_agree_with_a_pinhole_eye(gl):
    # The whole HPO chain (LUT, projection, which module an eye sees) against an ordinary
    # pinhole camera at the eye: they differ only by the display's discrete modules.
    from renderer_sim.mixed_reality.outputs import observer_view

    d = get_display("small")
    with Renderer(load_scene("plain"), d, ctx=gl) as r:
        modules = r.render()

        def pinhole(x):
            return r.render_views([x], capture_z_m=d.observer_d_m, width=d.module_w,
                                  height=d.module_h, pixel_pitch_m=d.screen_w_m / d.module_w,
                                  capture_y_m=d.observer_h_m)[0]

        for x in (-0.06, 0.0, 0.06):
            assert psnr(observer_view(d, modules, x), pinhole(x)) > 28.0
        wrong = psnr(observer_view(d, modules, 0.06), pinhole(-0.06))
        assert wrong < psnr(observer_view(d, modules, 0.06), pinhole(0.06)) - 3.0
