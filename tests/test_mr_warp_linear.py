"""The calibration warp interpolates in linear light: a black/white edge moved by half a
pixel gives 0.5 linear (sRGB code 188) at the edge, not the codes' mean (128)."""

from __future__ import annotations

import numpy as np

from renderer_sim.mixed_reality.calibration import Calibration, GLWarp, warp_numpy
from renderer_sim.mixed_reality.hpo import HPODisplay
from renderer_sim.mixed_reality.raster import Renderer
from renderer_sim.mixed_reality.scene import parse_scene

HALF = 188  # encode(0.5) = 0.7354 -> 187.5... rounds to 188


def _edge(h=4, w=8):
    img = np.zeros((h, w, 3), np.uint8)
    img[:, w // 2:] = 255
    return img


def test_numpy_warp_of_a_half_pixel_edge_is_half_linear():
    img = _edge()
    dx = np.full(img.shape[:2], 0.5)
    dy = np.zeros(img.shape[:2])
    lin = warp_numpy(img, dx, dy, srgb=True)
    gamma = warp_numpy(img, dx, dy)
    c = img.shape[1] // 2 - 1  # samples halfway between the last black and first white
    assert np.all(lin[:, c] == HALF) and np.all(gamma[:, c] == 128)
    assert np.all(lin[:, :c] == 0) and np.all(lin[:, c + 1:-1] == 255)
    # grey levels away from an edge stay as they are (decode and encode round-trip)
    grey = np.full((2, 3, 3), 77, np.uint8)
    assert np.all(warp_numpy(grey, np.full((2, 3), 0.3), np.zeros((2, 3)), srgb=True) == 77)


def test_gl_warp_in_linear_light_matches_numpy(gl):
    img = _edge(6, 10)
    rgba = np.concatenate([img, np.full((6, 10, 1), 255, np.uint8)], axis=2)
    cal = Calibration(np.full((1, 6, 10), 0.5, np.float32), np.zeros((1, 6, 10), np.float32))
    src = gl.texture((10, 6), 4, np.ascontiguousarray(rgba[::-1]).tobytes())
    dst = gl.texture((10, 6), 4)
    fbo = gl.framebuffer(color_attachments=[dst])
    try:
        with GLWarp(gl, cal, srgb=True) as warp:
            warp.apply(src, 0, fbo)
            out = np.frombuffer(fbo.read(components=3), np.uint8).reshape(6, 10, 3)[::-1]
        ref = warp_numpy(img, cal.dx[0], cal.dy[0], srgb=True)
        assert np.abs(out.astype(int) - ref).max() <= 1
        assert np.all(out[:, 4] == HALF)
    finally:
        for o in (fbo, dst, src):
            o.release()


def test_the_renderer_warps_in_linear_light(gl):
    d = HPODisplay("warp", 2, 80, 60, screen_w_m=0.2, screen_h_m=0.15, module_z_m=0.3,
                   module_span_m=0.48, observer_d_m=1.0, diffusion_deg=7.0)
    # a white, unlit-looking quad on black: ambient 1 x albedo 1 = linear 1
    scene = parse_scene({
        "name": "edge", "ambient": [1, 1, 1], "background": [0, 0, 0],
        "materials": {"w": {"albedo": [1, 1, 1], "specular": 0.0}},
        "objects": [{"mesh": "box", "params": {"size": [0.08, 0.08, 0.001]},
                     "material": "w", "position": [0, 0, -0.01]}]}, source="edge.toml")
    with Renderer(scene, d, ctx=gl) as r:
        sharp = r.render_module(0)
    assert set(np.unique(sharp)) <= {0, 255}
    cal = Calibration(np.full((2, 60, 80), 0.5, np.float32), np.zeros((2, 60, 80), np.float32))
    with Renderer(scene, d, ctx=gl, calibration=cal) as r:
        warped = r.render_module(0)
    row = warped[30, :, 0]
    mids = sorted(set(int(v) for v in row) - {0, 255})
    assert mids == [HALF], mids  # both edges of the quad, half a pixel on
