"""Lighting from the camera image: the median cut, the temporal smoothing, the shadows within
the texture-unit budget, and the K-light renders against the Monte Carlo reference."""

from __future__ import annotations

import copy
import math

import numpy as np
import pytest

from renderer_sim._errors import RendererInputError
from renderer_sim.mixed_reality.camera import SyntheticCamera
from renderer_sim.mixed_reality.camera_lighting import (
    CameraLights,
    CameraLitRenderer,
    latlong_directions,
    median_cut,
    reflection_map,
    shadow_budget,
)
from renderer_sim.mixed_reality.colour import psnr
from renderer_sim.mixed_reality.hpo import HPODisplay
from renderer_sim.mixed_reality.reference_mc import MonteCarloEnvironment, sphere_samples
from renderer_sim.mixed_reality.scene import BUILTIN_SCENES, parse_scene

TINY = HPODisplay("tiny-cl", 3, 64, 48, screen_w_m=0.2, screen_h_m=0.15, module_z_m=0.3,
                  module_span_m=0.48, observer_d_m=1.0, diffusion_deg=7.0)


def lit_scene(**over):
    """``plain`` lit only by the camera (and a little ambient light)."""
    d = copy.deepcopy(BUILTIN_SCENES["plain"])
    d.update({"name": "camera-lit", "lights": [], "ambient": [0.01, 0.01, 0.01],
              "exposure": 3.0, "camera": {"source": "synthetic", "mix": 1.0}}, **over)
    return parse_scene(d, source="camera-lit")


def test_median_cut_keeps_the_energy_and_finds_a_bright_spot():
    rng = np.random.default_rng(1)
    env = rng.uniform(0, 1, (32, 64, 3))
    _, dom = latlong_directions(64)
    total = (env * dom[..., None]).sum(axis=(0, 1)) / math.pi
    for k in (1, 4, 16, 64):
        d, c = median_cut(env, k)
        assert d.shape == (k, 3) and c.shape == (k, 3)
        np.testing.assert_allclose(np.linalg.norm(d, axis=1), 1.0)
        np.testing.assert_allclose(c.sum(axis=0), total, rtol=1e-12)
    spot = np.zeros((32, 64, 3))
    spot[5, 40] = 100.0
    d, _ = median_cut(spot, 1)
    want = latlong_directions(64)[0][5, 40, 0]
    np.testing.assert_allclose(d[0], want, atol=1e-12)
    # the cut puts the regions where the energy is: all 16 lights near the spot's texel
    d16, c16 = median_cut(spot + 1e-3, 16)
    brightest = d16[np.argmax(c16.sum(axis=1))]
    assert brightest @ want > 0.999
    with pytest.raises(RendererInputError, match="K must be a power of two from 1 to 1024, "
                                                 "got 12"):
        median_cut(env, 12)


def test_the_reflection_map_shows_the_camera_in_front_and_the_background_behind():
    sc = lit_scene()
    cam = SyntheticCamera(64, 48)
    m = reflection_map(sc, cam.frame(0.0), w=32)
    d = latlong_directions(32)[0][:, :, 0]
    back = d[..., 2] < -0.2
    np.testing.assert_allclose(m[back], np.broadcast_to(sc.background, m[back].shape))
    assert np.abs(m[d[..., 2] > 0.5] - np.asarray(sc.background)).max() > 0.05


def test_a_still_camera_gives_the_same_lights_every_frame():
    sc = lit_scene()
    frame = SyntheticCamera(64, 48).frame(0.3)
    cl = CameraLights(sc, 16, smoothing=0.6, n_shadows=4)
    first = cl.update(frame)
    for _ in range(5):
        assert cl.update(frame) == first  # bit for bit: no flicker
    assert sum(lt.shadows for lt in first) == 4
    # the shadow casters are the brightest of the first frame's lights
    bright = sorted(range(16), key=lambda i: -first[i].intensity)[:4]
    assert {i for i, lt in enumerate(first) if lt.shadows} == set(bright)


def test_a_change_of_camera_picture_converges_smoothly():
    sc = lit_scene()
    cam = SyntheticCamera(64, 48)
    a, b = cam.frame(0.0), cam.frame(1.0)
    assert not np.array_equal(a, b)
    target = CameraLights(sc, 4, smoothing=0.0)
    want = target.update(b)
    cl = CameraLights(sc, 4, smoothing=0.5)
    cl.update(a)
    start = cl.update(a)

    def dist(ls):
        return max(max(abs(x - y) for x, y in zip(p.direction + (p.intensity,),
                                                   q.direction + (q.intensity,), strict=True))
                   for p, q in zip(ls, want, strict=True))

    d0 = dist(start)
    assert d0 > 1e-3
    steps = [dist(cl.update(b)) for _ in range(40)]
    assert 0 < steps[0] < d0  # one frame moves part of the way, not all of it
    assert steps[-1] < 1e-6 * max(1.0, d0)
    with pytest.raises(RendererInputError, match="smoothing must be in"):
        CameraLights(sc, 4, smoothing=1.0)


def test_shadows_stay_within_the_texture_unit_budget(gl):
    sc = lit_scene()
    budget = shadow_budget(gl.info, sc)
    assert 0 < budget < 64
    with CameraLitRenderer(sc, TINY, k=64, ctx=gl) as r:
        assert sum(lt.shadows for lt in r.scene.lights) == budget
        assert r.shadows.n_maps == budget
        with_shadows = r.render_module(1)
    with CameraLitRenderer(sc, TINY, k=64, ctx=gl, shadows=0) as r:
        assert r.shadows.n_maps == 0
        without = r.render_module(1)
    assert np.abs(with_shadows.astype(int) - without).max() > 10  # the shadows are drawn
    with pytest.raises(RendererInputError, match=rf"shadows=65 .* leaves {budget} "):
        CameraLitRenderer(sc, TINY, k=64, ctx=gl, shadows=65)


def test_the_lights_follow_the_camera_frame_by_frame(gl):
    sc = lit_scene()
    with CameraLitRenderer(sc, TINY, k=4, ctx=gl, smoothing=0.0) as r:
        r.render_module(0, 0.0)
        at0 = r.scene.lights
        r.render_module(1, 0.0)
        assert r.scene.lights == at0  # once per frame time
        r.render_module(0, 1.0)
        assert r.scene.lights != at0
        assert r.update_s > 0


def test_sphere_samples_are_even():
    s = sphere_samples(4096, seed=3)
    np.testing.assert_allclose(np.linalg.norm(s, axis=1), 1.0)
    np.testing.assert_allclose(s.mean(axis=0), 0.0, atol=1e-3)
    # the integral of max(n.w, 0) over the sphere is pi, for any n
    for n in (np.array([0.0, 0.0, 1.0]), np.array([0.6, -0.8, 0.0])):
        assert 4 * math.pi * np.maximum(s @ n, 0).mean() == pytest.approx(math.pi, rel=1e-3)


def test_k_lights_approach_the_monte_carlo_reference(gl):
    sc = lit_scene()
    mc = MonteCarloEnvironment(sc, TINY, n_samples=256)
    try:
        ref = mc.module_image(TINY, 1)
    finally:
        mc.close()
    got = {}
    for k in (1, 16):
        with CameraLitRenderer(sc, TINY, k=k, ctx=gl) as r:
            got[k] = psnr(r.render_module(1), ref)
    assert got[16] >= 35.0
    assert got[16] > got[1] + 5.0
    with pytest.raises(RendererInputError, match="matte Blinn-Phong"):
        MonteCarloEnvironment(parse_scene(BUILTIN_SCENES["museum-case"], source="m"), TINY)
