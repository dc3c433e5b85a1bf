"""Image conventions, proved through the real GL path without the reference.

Every answer here is known from the geometry alone: a quad whose uv (0, 0) is at the
bottom, a normal map whose top half tilts its normals up, a light from above (the top of
the quad is lit); a mirror sphere under a probe with one bright face or quadrant (it shows
in the mirror direction); a mirror in front of a camera frame with a marked corner (the mark
is where the reflected rays land in the frame). See renderer_sim/mixed_reality/textures.py.
"""

from __future__ import annotations

import importlib.util
import sys

import numpy as np
import pytest
from helpers import QUAD_OBJ
from PIL import Image

from renderer_sim.images import encode_png
from renderer_sim.mixed_reality.camera import CameraFeed, VideoCamera
from renderer_sim.mixed_reality.hpo import HPODisplay
from renderer_sim.mixed_reality.raster import Renderer
from renderer_sim.mixed_reality.raytrace import module_rays
from renderer_sim.mixed_reality.scene import normal_map_image, parse_scene

D = HPODisplay("conventions", 4, 160, 120, screen_w_m=0.2, screen_h_m=0.15, module_z_m=0.3,
               module_span_m=0.48, observer_d_m=1.0, diffusion_deg=7.0)
MODULE = 1


S = float(np.sqrt(0.5))
UP = (0.0, S, S)  # tangent space: tilted towards +v
DOWN = (0.0, -S, S)


def _tilt_picture(h=16, w=16):
    """A picture (row 0 at the top) whose top half holds normals tilted up, encoded
    ``c = (n + 1) / 2``, float."""
    img = np.empty((h, w, 3))
    img[: h // 2] = UP
    img[h // 2:] = DOWN
    return img * 0.5 + 0.5


def _quad_scene(tmp_path, normal_map):
    (tmp_path / "quad.obj").write_text(QUAD_OBJ)
    data = {"name": "tilt", "ambient": [0, 0, 0], "background": [0, 0, 0],
            "materials": {"m": {"albedo": [0.9, 0.9, 0.9], "specular": 0.0,
                                "normal_map": normal_map}},
            "objects": [{"mesh": "quad.obj", "material": "m", "position": [0, 0, -0.02]}],
            # travels down and into the display: from above (and in front)
            "lights": [{"type": "directional", "direction": [0.0, -1.0, -1.0],
                        "intensity": 1.0, "shadows": False}]}
    return parse_scene(data, source=str(tmp_path / "tilt.toml"), base_dir=str(tmp_path))


def _halves(img):
    """Mean brightness of the quad's upper and lower parts (rows 20-40 % and 60-80 %,
    columns 35-65 %: inside the quad on every module)."""
    h, w = img.shape[:2]
    g = img.astype(float).mean(axis=2)
    cols = slice(int(0.35 * w), int(0.65 * w))
    return g[int(0.2 * h):int(0.4 * h), cols].mean(), g[int(0.6 * h):int(0.8 * h), cols].mean()


def _check_top_lit(gl, scene):
    with Renderer(scene, D, ctx=gl) as r:
        for k in (0, MODULE, 3):
            top, bottom = _halves(r.render_module(k))
            assert top > 150 and bottom < 30, (k, top, bottom)


def test_png_normal_map_tilted_up_lights_the_top_of_the_quad(gl, tmp_path):
    (tmp_path / "tilt.png").write_bytes(encode_png(
        np.rint(_tilt_picture() * 255).astype(np.uint8)))
    _check_top_lit(gl, _quad_scene(tmp_path, "tilt.png"))
    # and upside down, the bottom: the test can fail
    (tmp_path / "flip.png").write_bytes(encode_png(
        np.rint(_tilt_picture()[::-1] * 255).astype(np.uint8)))
    with Renderer(_quad_scene(tmp_path, "flip.png"), D, ctx=gl) as r:
        top, bottom = _halves(r.render_module(MODULE))
    assert bottom > 150 and top < 30


def test_jpeg_normal_map_has_the_same_orientation(gl, tmp_path):
    Image.fromarray(np.rint(_tilt_picture() * 255).astype(np.uint8)).save(
        tmp_path / "tilt.jpg", quality=95)
    _check_top_lit(gl, _quad_scene(tmp_path, "tilt.jpg"))


def test_exr_normal_map_has_the_same_orientation(gl, tmp_path, monkeypatch):
    p = tmp_path / "tilt.exr"
    p.write_bytes(b"v/1\x01")  # read by the stand-in imageio below (no EXR plugin here)
    picture = _tilt_picture().astype(np.float32)

    class FakeV3:
        @staticmethod
        def imread(path, **kw):  # imageio returns rows top first, as the file stores them
            assert str(path) == str(p)
            return picture

    class Fake:
        v3 = FakeV3

    monkeypatch.setitem(sys.modules, "imageio", Fake)
    monkeypatch.setitem(sys.modules, "imageio.v3", FakeV3)
    img = normal_map_image(str(p))
    assert img.dtype == np.float32 and np.allclose(img[0, 0], np.array(UP) * 0.5 + 0.5)
    _check_top_lit(gl, _quad_scene(tmp_path, "tilt.exr"))


def test_built_in_normal_maps_are_pictures_with_v_up():
    # bumps: n = (-dh/du, -dh/dv, 1), h = 0.6/(8 pi) sin(8 pi u) sin(8 pi v) / ...: at
    # u = 1/16 (sin 8 pi u = 1) the normal's y is -0.6 cos(8 pi v): -0.6 at v ~ 0 (the
    # bottom row) and +0.6 at v = 1/8 (below the top row by 7/8).
    img = normal_map_image("bumps").astype(float) / 255 * 2 - 1
    col = 256 // 16
    bottom, near_bottom = img[-1, col], img[256 - 32, col]  # v ~ 0, v ~ 1/8
    assert bottom[1] < -0.4 and near_bottom[1] > 0.4


def test_unknown_texture_formats_are_refused_naming_the_file(tmp_path):
    (tmp_path / "quad.obj").write_text(QUAD_OBJ)
    (tmp_path / "map.tga").write_bytes(b"x")
    with pytest.raises(ValueError, match=r"normal_map: .*map\.tga: unknown texture format "
                                         r"'\.tga'; use a \.png, \.jpg, \.jpeg, \.exr file"):
        _quad_scene(tmp_path, "map.tga")


# -- probes -----------------------------------------------------------------------------------

N = 8


def _mirror_sphere_scene(probe_path):
    data = {"name": "mirror", "ambient": [0, 0, 0], "background": [0, 0, 0],
            "environment": {"probe": str(probe_path), "intensity": 1.0, "skybox": False},
            "materials": {"mirror": {"albedo": [0, 0, 0], "specular": 0.0,
                                     "reflectivity": 1.0}},
            "objects": [{"mesh": "sphere", "params": {"radius": 0.045},
                         "material": "mirror", "position": [0.0, 0.0, -0.05]}]}
    return parse_scene(data, source="mirror sphere")


def _reflected(module, centre=(0.0, 0.0, -0.05), radius=0.045):
    """Per module pixel, the direction the geometry says the mirror sphere reflects the
    pixel's LUT ray into (NaN where the ray misses the sphere, or grazes it)."""
    o, d = module_rays(D, module)
    oc = o - np.asarray(centre)
    b = np.einsum("...i,...i", oc, d)
    disc = b * b - (np.einsum("...i,...i", oc, oc) - radius ** 2)
    t = -b - np.sqrt(np.where(disc > 0, disc, np.nan))
    n = (oc + t[..., None] * d) / radius
    r = d - 2 * np.einsum("...i,...i", d, n)[..., None] * n
    r[~(disc > 0)] = np.nan
    graze = np.abs(np.einsum("...i,...i", d, n)) < 0.3  # the rim: tessellated, leave it out
    r[graze] = np.nan
    return r


def _check_bright(img, bright, clear):
    g = img.astype(float).mean(axis=2)
    assert bright.sum() > 30 and clear.sum() > 300, (bright.sum(), clear.sum())
    assert np.median(g[bright]) > 200 and np.median(g[clear]) < 90, (
        np.median(g[bright]), np.median(g[clear]))
    assert (g[bright] > 150).mean() > 0.95 and (g[clear] > 150).mean() < 0.02


def _major(r, axis, sign, margin=1.2):
    """Directions whose major axis is ``axis`` on the side ``sign``, by a margin, and
    directions whose major axis is clearly another one (or the other side)."""
    a = np.abs(r)
    other = np.delete(a, axis, axis=-1).max(axis=-1)
    on = (a[..., axis] > margin * other) & (sign * r[..., axis] > 0)
    off = (a[..., axis] * margin < other) | ((sign * r[..., axis] < 0) & (a[..., axis] >
                                                                           margin * other))
    return on, off


@pytest.mark.parametrize("face", range(6))
def test_a_probe_face_shows_in_its_mirror_direction(gl, tmp_path, face):
    # GL's face order +X, -X, +Y, -Y, +Z, -Z: face f is the direction whose major axis is
    # f // 2, positive for even f
    faces = np.full((6, N, N, 3), 0.05, np.float32)
    faces[face] = 4.0
    np.save(tmp_path / "probe.npy", faces)
    with Renderer(_mirror_sphere_scene(tmp_path / "probe.npy"), D, ctx=gl) as r:
        seen = [(r.render_module(k), _reflected(k)) for k in range(D.n_modules)]
    img = np.concatenate([s[0] for s in seen], axis=1)
    refl = np.concatenate([s[1] for s in seen], axis=1)
    with np.errstate(invalid="ignore"):
        on, off = _major(refl, face // 2, 1 if face % 2 == 0 else -1)
    _check_bright(img, on, off)


def test_a_quadrant_of_the_front_face_lands_where_the_gl_table_says(gl, tmp_path):
    # +Z face: GL's table 8.19 gives s = (r_x / |r_z| + 1) / 2, t = (-r_y / |r_z| + 1) / 2,
    # texel [j, i] at t = (j + 1/2) / N, s = (i + 1/2) / N. Up and to the right (r_x > 0,
    # r_y > 0): j < N/2, i >= N/2.
    n = 32
    faces = np.full((6, n, n, 3), 0.05, np.float32)
    faces[4, : n // 2, n // 2:] = 4.0
    np.save(tmp_path / "probe.npy", faces)
    with Renderer(_mirror_sphere_scene(tmp_path / "probe.npy"), D, ctx=gl) as r:
        seen = [(r.render_module(k), _reflected(k)) for k in range(D.n_modules)]
    img = np.concatenate([s[0] for s in seen], axis=1)
    r = np.concatenate([s[1] for s in seen], axis=1)
    with np.errstate(invalid="ignore"):
        front, _ = _major(r, 2, 1)
        x, y = r[..., 0] / r[..., 2], r[..., 1] / r[..., 2]
        m = 4.0 / n  # two texels of the face
        bright = front & (x > m) & (y > m)
        clear = front & ((x < -m) | (y < -m))
    _check_bright(img, bright, clear)


def _write_pfm(path, img):
    h, w = img.shape[:2]  # PFM stores the bottom row first
    data = np.ascontiguousarray(img[::-1], dtype="<f4").tobytes()
    path.write_bytes(f"PF\n{w} {h}\n-1.0\n".encode() + data)


def test_a_panorama_probe_is_up_at_its_top_row(gl, tmp_path):
    # an equirectangular picture whose top third (the sky, towards +y) is bright
    pano = np.full((24, 48, 3), 0.05, np.float32)
    pano[:8] = 4.0
    _write_pfm(tmp_path / "sky.pfm", pano)
    with Renderer(_mirror_sphere_scene(tmp_path / "sky.pfm"), D, ctx=gl) as r:
        img = r.render_module(MODULE)
    r = _reflected(MODULE)
    # row 8 of 24 is 60 degrees from straight up: r_y = cos(60) = 0.5
    with np.errstate(invalid="ignore"):
        _check_bright(img, r[..., 1] > 0.6, r[..., 1] < 0.4)


# -- the camera ---------------------------------------------------------------------------

# HPO rays leave the modules over a wide horizontal fan (r_x / r_z from -1.1 to 1.1 on this
# display) and a narrow vertical one (+-0.074): a wide, flat camera frame sees them all.
FOV = 120.0
CW, CH = 256, 16
RED = np.array([230, 20, 20], np.uint8)


def _marked_frame():
    """A grey frame (row 0 at the top) with its top-left corner red, as the camera sees
    it: the camera looks out of the display at the viewers, so its left is world +x."""
    f = np.full((CH, CW, 3), 90, np.uint8)
    f[: int(0.4 * CH), : int(0.4 * CW)] = RED
    return f


class _Still(CameraFeed):
    def __init__(self, frame):
        self._f = frame
        self.height, self.width = frame.shape[:2]
        self.name = "still"

    def frame(self, t_s):
        return self._f.copy()


def _mirror_scene(tmp_path):
    (tmp_path / "quad.obj").write_text(QUAD_OBJ)
    data = {"name": "camera-mirror", "ambient": [0, 0, 0], "background": [0, 0, 0],
            "camera": {"source": "synthetic", "fov_deg": FOV, "mix": 1.0},
            "materials": {"mirror": {"albedo": [0, 0, 0], "specular": 0.0,
                                     "reflectivity": 1.0}},
            "objects": [{"mesh": "quad.obj", "material": "mirror", "scale": 1.2,
                         "position": [0, 0, -0.02]}]}
    return parse_scene(data, source=str(tmp_path / "m.toml"), base_dir=str(tmp_path))


def _expected_mark(module):
    """Per module pixel, where the geometry puts the mark: the pixel's LUT ray reflected
    by the mirror (normal +z) is r = (d_x, d_y, -d_z); the camera (pinhole at the display,
    looking along +z, its right world -x) sees r at frame column (1/2 - r_x / (2 r_z tan
    (fov/2))) W and frame row (1/2 - r_y / (2 r_z tan(fov_y/2))) H from the top. Returns
    (mark, clear): pixels well inside the marked corner, and well outside it (and on the
    mirror, 10 % inside its edges)."""
    o, d = module_rays(D, module)
    p = o + ((-0.02 - o[..., 2]) / d[..., 2])[..., None] * d  # where the ray meets z = -0.02
    on = (np.abs(p[..., 0]) < 0.9 * 0.072) & (np.abs(p[..., 1]) < 0.9 * 0.072)
    r = d * np.array([1.0, 1.0, -1.0])
    tx = np.tan(np.radians(FOV) / 2)
    ty = tx / (CW / CH)
    col = (0.5 - r[..., 0] / r[..., 2] / (2 * tx)) * CW
    row = (0.5 - r[..., 1] / r[..., 2] / (2 * ty)) * CH
    mx, my = 0.4 * CW, 0.4 * CH
    mark = on & (col < mx - 0.03 * CW) & (row < my - 1)
    clear = on & ((col > mx + 0.03 * CW) | (row > my + 1))
    return mark, clear


def _check_mark(img, module):
    mark, clear = _expected_mark(module)
    red = (img[..., 0].astype(int) > 2 * img[..., 1].astype(int) + 40)
    assert clear.sum() > 1000
    assert red[clear].mean() < 0.01, module
    if mark.sum():
        assert red[mark].mean() > 0.97, module
        assert np.nonzero(red)[0].mean() < img.shape[0] / 2  # the top of the frame: up
    return int(mark.sum())


def test_a_marked_camera_corner_reflects_where_the_geometry_says(gl, tmp_path):
    with Renderer(_mirror_scene(tmp_path), D, ctx=gl, camera=_Still(_marked_frame())) as r:
        marked = [_check_mark(r.render_module(k), k) for k in range(D.n_modules)]
    # the camera's left is world +x: only the modules whose rays go to +x (2, 3) see it
    assert marked[0] == marked[1] == 0 and min(marked[2:]) > 200, marked


@pytest.mark.skipif(importlib.util.find_spec("imageio_ffmpeg") is None,
                    reason="imageio-ffmpeg is not installed")
def test_a_marked_corner_of_a_video_file_reflects_the_same_way(gl, tmp_path):
    from renderer_sim.video import VideoWriter

    path = tmp_path / "marked.mp4"
    with VideoWriter(path, fps=10) as w:
        w.write(_marked_frame())
    with VideoCamera(path) as cam, Renderer(_mirror_scene(tmp_path), D, ctx=gl,
                                            camera=cam) as r:
        assert _check_mark(r.render_module(3), 3) > 200


# -- the reference, on the same analytic cases --------------------------------------------


def test_the_reference_follows_the_same_conventions(tmp_path):
    from renderer_sim.mixed_reality.reference import ReferenceTracer

    (tmp_path / "tilt.png").write_bytes(encode_png(
        np.rint(_tilt_picture() * 255).astype(np.uint8)))
    ref = ReferenceTracer(_quad_scene(tmp_path, "tilt.png"), D)
    top, bottom = _halves(ref.module_image(D, MODULE))
    assert top > 150 and bottom < 30
    faces = np.full((6, N, N, 3), 0.05, np.float32)
    faces[2] = 4.0  # +Y
    np.save(tmp_path / "probe.npy", faces)
    ref = ReferenceTracer(_mirror_sphere_scene(tmp_path / "probe.npy"), D)
    with np.errstate(invalid="ignore"):
        on, off = _major(_reflected(MODULE), 1, 1)
    _check_bright(ref.module_image(D, MODULE), on, off)
    ref = ReferenceTracer(_mirror_scene(tmp_path), D, camera=_Still(_marked_frame()))
    assert _check_mark(ref.module_image(D, 3), 3) > 200
