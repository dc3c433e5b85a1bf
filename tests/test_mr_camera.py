"""The camera feed: synthetic frames, video files, the webcam's errors, the reflection map."""

from __future__ import annotations

import importlib.util
import sys

import numpy as np
import pytest

from renderer_sim._errors import MissingDependencyError
from renderer_sim.mixed_reality.camera import (
    CAMERA_GLSL,
    CameraFeed,
    SyntheticCamera,
    VideoCamera,
    WebcamCamera,
    camera_uv,
    open_camera,
    sample_image_bilinear,
)
from renderer_sim.mixed_reality.gl import GLUnavailable, create_context
from renderer_sim.mixed_reality.textures import gl_rows
from renderer_sim.video import VideoWriter

HAVE_FFMPEG = importlib.util.find_spec("imageio_ffmpeg") is not None
needs_ffmpeg = pytest.mark.skipif(not HAVE_FFMPEG, reason="imageio-ffmpeg is not installed")


def _disc_x(frame):
    """Mean column of the person's bright pixels in the band of rows the disc spans."""
    h = frame.shape[0]
    band = frame[int(0.47 * h):int(0.63 * h)].astype(int)
    bright = (band[..., 0] >= 245) & (band[..., 1] >= 225) & (band[..., 2] >= 200) \
        & (band[..., 1] <= 245)
    cols = np.nonzero(bright)[1]
    return cols.mean()


def test_synthetic_frames_are_deterministic_and_the_person_moves():
    cam = SyntheticCamera()
    a = cam.frame(0.3)
    assert isinstance(cam, CameraFeed)
    assert a.shape == (240, 320, 3) and a.dtype == np.uint8 and a.flags.c_contiguous
    assert (cam.width, cam.height, cam.name) == (320, 240, "synthetic:320x240")
    assert np.array_equal(a, SyntheticCamera().frame(0.3))
    assert np.array_equal(a, cam.frame(0.3 + SyntheticCamera.PERIOD_S))  # periodic, 4 s
    xs = [_disc_x(cam.frame(t)) for t in (0.0, 1.0, 2.0, 3.0)]
    assert xs[0] == pytest.approx(160, abs=2)
    assert xs[1] == pytest.approx(160 + 0.3 * 320, abs=2)  # a quarter period: far right
    assert xs[2] == pytest.approx(160, abs=2)
    assert xs[3] == pytest.approx(160 - 0.3 * 320, abs=2)
    assert not np.array_equal(cam.frame(0.0), cam.frame(0.1))
    # the fixed parts: colour bars at the top left, a checkerboard of >= 8 px squares
    assert tuple(a[50, 20]) == (220, 40, 40) and tuple(a[50, 40]) == (40, 200, 60)
    row = a[int(0.42 * 240) + 2, 200:270, 0]
    edges = np.nonzero(np.diff(row.astype(int)) != 0)[0]
    assert len(edges) >= 4 and np.diff(edges).min() >= 8


def test_synthetic_size_and_errors():
    cam = SyntheticCamera(64, 48)
    assert cam.frame(1.0).shape == (48, 64, 3)
    with pytest.raises(ValueError, match="width"):
        SyntheticCamera(4, 48)
    with pytest.raises(ValueError, match="finite"):
        cam.frame(float("nan"))


def test_open_camera_parses_specs(tmp_path):
    with open_camera("synthetic") as cam:
        assert isinstance(cam, SyntheticCamera) and (cam.width, cam.height) == (320, 240)
    cam = open_camera("synthetic:640x480")
    assert (cam.width, cam.height) == (640, 480) and cam.frame(0).shape == (480, 640, 3)
    for bad in ("", "synth", "synthetic:640", "synthetic:0x0", "video:", "webcam:x",
                "webcam:-1", "file:a.mp4", "synthetic:"):
        with pytest.raises(ValueError, match=r"synthetic:WxH.*video:PATH.*webcam:N") as e:
            open_camera(bad)
        assert repr(bad) in str(e.value)
    missing = tmp_path / "gone.mp4"
    with pytest.raises(FileNotFoundError, match=r"gone\.mp4"):
        open_camera(f"video:{missing}")


COLOURS = [(255, 0, 0), (0, 255, 0), (0, 0, 255), (255, 255, 0), (255, 255, 255), (0, 0, 0)]


@pytest.fixture(scope="module")
def colour_video(tmp_path_factory):
    """Six frames of flat colours at 10 fps, H.264 (lossy: compare with a tolerance)."""
    path = tmp_path_factory.mktemp("video") / "colours.mp4"
    with VideoWriter(path, fps=10) as w:
        for c in COLOURS:
            w.write(np.full((48, 64, 3), c, np.uint8))
    return path


def _colour_of(frame):
    return np.abs(frame.reshape(-1, 3).astype(int).mean(0)[None] - np.array(COLOURS)) \
        .max(1).argmin()


@needs_ffmpeg
def test_video_camera_plays_at_the_file_rate_and_loops(colour_video):
    with VideoCamera(colour_video) as cam:
        assert (cam.width, cam.height, cam.fps) == (64, 48, 10.0)
        assert cam.name == f"video:{colour_video}"
        for t, k in [(0.0, 0), (0.09, 0), (0.1, 1), (0.35, 3), (0.21, 2), (0.59, 5),
                     (0.6, 0), (0.75, 1), (-1.0, 0), (1.25, 0), (1.45, 2)]:
            f = cam.frame(t)
            assert f.shape == (48, 64, 3) and f.dtype == np.uint8
            assert _colour_of(f) == k, (t, k)
            assert np.abs(f.astype(int) - COLOURS[k]).max() <= 12
        assert cam.n_frames == 6
        # Eight hours in, the loop still lands on the right frame.
        assert _colour_of(cam.frame(8 * 3600 + 0.05)) == 0
        assert _colour_of(cam.frame(8 * 3600 + 0.45)) == 4
    with pytest.raises(RuntimeError, match="closed"):
        cam.frame(0.0)


@needs_ffmpeg
def test_video_camera_clamps_without_loop(colour_video):
    cam = open_camera(f"video:{colour_video}")
    cam.close()
    cam = VideoCamera(colour_video, loop=False)
    try:
        assert _colour_of(cam.frame(5.0)) == 5
        assert _colour_of(cam.frame(0.45)) == 4  # back in time: ffmpeg starts again
        assert _colour_of(cam.frame(100.0)) == 5
    finally:
        cam.close()
        cam.close()


@needs_ffmpeg
def test_grey_video_comes_out_as_rgb(tmp_path):
    path = tmp_path / "grey.mkv"
    with VideoWriter(path, fps=5, codec="libx264rgb", pix_fmt_out="rgb24",
                     output_params=("-qp", "0")) as w:
        for g in (30, 200):
            w.write(np.full((16, 24), g, np.uint8))
    with VideoCamera(path) as cam:
        f = cam.frame(0.25)
        assert f.shape == (16, 24, 3) and (f == 200).all()


@needs_ffmpeg
def test_missing_and_corrupt_videos_are_named(tmp_path):
    with pytest.raises(FileNotFoundError, match=r"nothing\.mp4"):
        VideoCamera(tmp_path / "nothing.mp4")
    bad = tmp_path / "corrupt.mp4"
    bad.write_bytes(b"\x00\x00\x00\x18ftypmp42" + bytes(range(256)) * 8)
    with pytest.raises(ValueError, match=r"corrupt\.mp4"):
        VideoCamera(bad)
    text = tmp_path / "notes.mp4"
    text.write_text("hello\n")
    with pytest.raises(ValueError, match=r"notes\.mp4"):
        VideoCamera(text)


def test_video_camera_without_imageio_ffmpeg(monkeypatch, tmp_path):
    monkeypatch.setitem(sys.modules, "imageio_ffmpeg", None)
    with pytest.raises(MissingDependencyError, match=r"pip install 'latency-lab\[video\]'"):
        VideoCamera(tmp_path / "x.mp4")


def test_webcam_without_cv2(monkeypatch):
    monkeypatch.setitem(sys.modules, "cv2", None)
    with pytest.raises(MissingDependencyError, match=r"pip install .latency-lab\[webcam\]."):
        WebcamCamera(0)
    with pytest.raises(MissingDependencyError, match="opencv-python-headless"):
        open_camera("webcam")


class _FakeCapture:
    """Stands in for cv2.VideoCapture: device 0 opens and gives BGR frames, others fail."""

    released = 0

    def __init__(self, device):
        self.device = device
        self.n = 0

    def isOpened(self):  # OpenCV's name
        return self.device in (0, 5)

    def read(self):
        if self.device == 5:
            return False, None
        self.n += 1
        img = np.zeros((6, 8, 3), np.uint8)
        img[..., 0] = 10 * self.n  # blue in OpenCV's order
        img[..., 2] = 200  # red
        return True, img

    def release(self):
        _FakeCapture.released += 1


def test_webcam_with_a_stand_in_cv2(monkeypatch):
    fake = type(sys)("cv2")
    fake.VideoCapture = _FakeCapture
    monkeypatch.setitem(sys.modules, "cv2", fake)
    monkeypatch.setattr(_FakeCapture, "released", 0)
    with open_camera("webcam") as cam:
        assert (cam.width, cam.height, cam.name) == (8, 6, "webcam:0")
        a, b = cam.frame(0.0), cam.frame(0.0)
        assert tuple(a[0, 0]) == (200, 0, 10) and tuple(b[0, 0]) == (200, 0, 20)  # RGB
    with pytest.raises(RuntimeError, match="webcam device 3"):
        open_camera("webcam:3")
    with pytest.raises(RuntimeError, match="read a frame from webcam device 5"):
        WebcamCamera(5)
    assert _FakeCapture.released == 3  # each capture released, opened or not


def test_webcam_device_that_cannot_be_opened():
    if importlib.util.find_spec("cv2") is None:
        pytest.skip("OpenCV is not installed (pip install opencv-python-headless)")
    with pytest.raises(RuntimeError, match="webcam device 99"):
        WebcamCamera(99)


def test_camera_uv_centre_sides_and_behind():
    dirs = np.array([[0, 0, 1], [0.2, 0, 0.98], [-0.2, 0, 0.98], [0, 0.2, 0.98], [1, 0, 0],
                     [0.6, 0.0, -0.8], [0, 0, -1], [0, 1e-320, 1e-320], [1, 0, 1e-310]])
    u, v, w = camera_uv(dirs, 60.0, 4 / 3)
    assert (u[0], v[0], w[0]) == (0.5, 0.5, 1.0)
    assert u[1] < 0.5 < u[2] and v[1] == 0.5  # world +x is the camera's left
    assert v[3] > 0.5 and u[3] == 0.5  # up is the top of the image: v runs up (GL's t)
    tx = np.tan(np.radians(30))
    assert u[1] == pytest.approx(0.5 - (0.2 / 0.98) / (2 * tx))
    assert v[3] == pytest.approx(0.5 + (0.2 / 0.98) / (2 * tx / (4 / 3)))
    assert (w[4:] == 0).all() and np.isfinite(u).all() and np.isfinite(v).all()
    # the weight fades to 0 at the image border and for grazing directions
    edge = np.array([tx * 0.99, 0.0, 1.0])
    edge /= np.linalg.norm(edge)
    _, _, we = camera_uv(edge, 60.0, 4 / 3)
    assert 0 < we < 0.5
    _, _, wg = camera_uv(np.array([0.0, 0.0, 0.05]), 60.0, 4 / 3)  # r.z < 0.1
    assert wg == pytest.approx(0.5)
    with pytest.raises(ValueError, match="fov"):
        camera_uv(dirs, 180.0, 1.0)


def test_sample_image_bilinear_exact_at_centres_and_clamped():
    rng = np.random.default_rng(5)
    img = rng.integers(0, 256, (5, 7, 3), dtype=np.uint8)
    jj, ii = np.mgrid[0:5, 0:7]
    out = sample_image_bilinear(img, (ii + 0.5) / 7, (jj + 0.5) / 5)
    assert np.allclose(out, img[::-1] / 255.0)  # v = 0 is the bottom row
    mid = sample_image_bilinear(img, 2.0 / 7, 0.5 / 5)  # halfway between columns 1 and 2
    assert np.allclose(mid, (img[4, 1] / 255.0 + img[4, 2] / 255.0) / 2)
    top = sample_image_bilinear(img, 0.5 / 7, 4.5 / 5)
    assert np.allclose(top, img[0, 0] / 255.0)  # v = 1 - 0.5/5: row 0, the top
    corner = sample_image_bilinear(img, np.array([-3.0, np.inf]), np.array([-np.inf, 9.0]))
    assert np.allclose(corner, [img[4, 0] / 255.0, img[0, 6] / 255.0])
    with pytest.raises(ValueError, match="NaN"):
        sample_image_bilinear(img, np.nan, 0.5)
    with pytest.raises(ValueError, match="uint8"):
        sample_image_bilinear(img.astype(float), 0.5, 0.5)


_VS = """
#version 330
in vec2 pos;
void main() { gl_Position = vec4(pos, 0.0, 1.0); }
"""

_FS = """
#version 330
uniform sampler2D camera_tex;
uniform sampler2D dirs;
uniform float tan_half_fov_x;
uniform float aspect;
layout(location = 0) out vec4 uvw_out;
layout(location = 1) out vec4 colour;
%s
void main() {
    vec3 r = texelFetch(dirs, ivec2(gl_FragCoord.xy), 0).rgb;
    vec3 uvw = camera_uvw(r, tan_half_fov_x, aspect);
    uvw_out = vec4(uvw, 1.0);
    colour = vec4(texture(camera_tex, uvw.xy).rgb, 1.0);
}
"""


def test_gl_camera_mapping_matches_numpy():
    try:
        ctx = create_context()
    except GLUnavailable as e:
        pytest.skip(str(e))
    import moderngl

    try:
        frame = SyntheticCamera(80, 60).frame(0.7)  # W*3 not a multiple of 4: alignment
        h, w = frame.shape[:2]
        rng = np.random.default_rng(2)
        size = 64
        dirs = rng.normal(size=(size, size, 3)) * [0.5, 0.5, 1.0]
        dirs[..., 2] = np.abs(dirs[..., 2])
        dirs[:4, :, 2] *= -1  # some behind the camera
        dirs[4, :4] = [[0, 0, 1], [1, 0, 0], [0, 1, 0], [0.3, -0.2, 0.0]]  # r.z = 0 exactly
        dirs /= np.linalg.norm(dirs, axis=-1, keepdims=True)
        dirs = dirs.astype(np.float32)
        fov, aspect = 70.0, w / h
        u, v, wt = camera_uv(dirs.astype(np.float64), fov, aspect)
        ref = sample_image_bilinear(frame, u, v)
        # uploaded bottom row first: texture v = 0 is the bottom row, as sample_image_bilinear
        cam = ctx.texture((w, h), 3, gl_rows(frame).tobytes(), alignment=1)
        cam.filter = (moderngl.LINEAR, moderngl.LINEAR)
        cam.repeat_x = cam.repeat_y = False  # clamp to edge
        dtex = ctx.texture((size, size), 3, dirs.tobytes(), dtype="f4")
        prog = ctx.program(vertex_shader=_VS, fragment_shader=_FS % CAMERA_GLSL)
        prog["camera_tex"] = 0
        prog["dirs"] = 1
        prog["tan_half_fov_x"] = float(np.tan(np.radians(fov) / 2))
        prog["aspect"] = float(aspect)
        quad = ctx.buffer(np.array([-1, -1, 1, -1, -1, 1, 1, 1], dtype="f4").tobytes())
        vao = ctx.vertex_array(prog, [(quad, "2f", "pos")])
        outs = [ctx.texture((size, size), 4, dtype="f4") for _ in range(2)]
        fbo = ctx.framebuffer(color_attachments=outs)
        fbo.use()
        fbo.viewport = (0, 0, size, size)
        cam.use(0)
        dtex.use(1)
        vao.render(moderngl.TRIANGLE_STRIP)
        got = [np.frombuffer(fbo.read(components=4, dtype="f4", attachment=k), dtype="f4")
               .reshape(size, size, 4).astype(np.float64) for k in range(2)]
        for obj in (vao, quad, prog, fbo, *outs, dtex, cam):
            obj.release()
    finally:
        err = ctx.error
        ctx.release()
    assert err == "GL_NO_ERROR"
    uvw, colour = got
    assert np.abs(uvw[..., 0] - u).max() < 1e-4 and np.abs(uvw[..., 1] - v).max() < 1e-4
    assert np.abs(uvw[..., 2] - wt).max() < 1e-3
    assert (uvw[:4, :, 2] == 0).all() and (wt[:4] == 0).all()
    seen = wt > 0
    assert seen.sum() > 1000
    # llvmpipe filters 8-bit textures with 8-bit weights: within 2/255 of the float64 result
    assert np.abs(colour[..., :3] - ref)[seen].max() < 2 / 255
