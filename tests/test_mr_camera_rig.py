"""Several cameras blended into one cube map (mixed_reality.camera_rig): where each camera's
frame lands on the cube is known from its direction, up and field of view alone."""

from __future__ import annotations

import numpy as np
import pytest

from renderer_sim.mixed_reality.camera import CameraFeed
from renderer_sim.mixed_reality.camera_rig import CameraRig, RigCamera, camera_axes
from renderer_sim.mixed_reality.colour import srgb_decode
from renderer_sim.mixed_reality.environment import face_directions


class Still(CameraFeed):
    def __init__(self, img):
        self.img = np.asarray(img, np.uint8)
        self.height, self.width = self.img.shape[:2]
        self.name = "still"
        self.calls = 0

    def frame(self, t_s):
        self.calls += 1
        return self.img


def _dirs(n):
    d = face_directions(n)
    return d / np.linalg.norm(d, axis=-1, keepdims=True)


def test_the_display_camera_fills_the_front_half_only():
    feed = Still(np.full((30, 40, 3), 128))
    rig = CameraRig([(feed, RigCamera("still", fov_deg=90.0))], size=16)
    cube = rig.frame(0.0)
    d = _dirs(16)
    assert cube.shape == (6, 16, 16, 4) and cube.dtype == np.float32
    assert (cube[..., 3][d[..., 2] <= 0] == 0).all()  # behind the camera: nothing
    ahead = np.abs(np.arctan2(d[..., 0], d[..., 2])) < np.radians(30)
    ahead &= np.abs(np.arctan2(d[..., 1], d[..., 2])) < np.radians(20)
    assert ahead.any() and (cube[..., 3][ahead] > 0.99).all()
    assert np.allclose(cube[..., :3][ahead], srgb_decode(np.uint8(128)), atol=1e-6)


def test_a_camera_looking_right_puts_its_top_left_corner_up_behind():
    """A camera looking along world +x with up +y: its image's left is -z (away from the
    viewers, as the display's camera has world +x on its left) and its top +y."""
    img = np.zeros((40, 40, 3), np.uint8)
    img[:4, :4] = 255  # the top-left corner
    rig = CameraRig([(Still(img), RigCamera("still", direction=(1, 0, 0), fov_deg=80.0))],
                    size=32)
    cube = rig.frame(0.0)
    lum = cube[..., :3].sum(axis=-1) * cube[..., 3]
    d = _dirs(32)[np.unravel_index(np.argmax(lum), lum.shape)]
    assert d[0] > 0 and d[1] > 0.3 and d[2] < -0.3
    # the expected corner direction: f + tan(fov/2) (L + U) with L = -z, U = +y
    want = np.array([1.0, np.tan(np.radians(40)), -np.tan(np.radians(40))])
    want /= np.linalg.norm(want)
    assert np.degrees(np.arccos(np.clip(d @ want, -1, 1))) < 6.0


def test_two_cameras_blend_where_they_overlap():
    red = Still(np.tile(np.array([200, 0, 0], np.uint8), (20, 20, 1)))
    blue = Still(np.tile(np.array([0, 0, 200], np.uint8), (20, 20, 1)))
    c_front = RigCamera("red", direction=(0, 0, 1), fov_deg=100.0)
    c_side = RigCamera("blue", direction=(1, 0, 1), fov_deg=100.0)
    rig = CameraRig([(red, c_front), (blue, c_side)], size=24)
    cube = rig.frame(0.5)
    d = _dirs(24)
    near = lambda v: d @ (np.asarray(v, float) / np.linalg.norm(v)) > 0.995  # noqa: E731
    only_front = cube[near((-0.3, 0, 1))]
    assert only_front.size and (only_front[:, 2] == 0).all() and (only_front[:, 0] > 0).all()
    both = cube[near((1, 0, 2))]  # between the two axes: both see it
    assert both.size and (both[:, 0] > 0.05).all() and (both[:, 2] > 0.05).all()
    assert np.allclose(both[:, 3], 1.0)
    assert red.calls == blue.calls == 1
    rig.frame(0.5)
    assert red.calls == 1  # the same time: the cube is not made again
    rig.frame(0.6)
    assert red.calls == 2


def test_axes_are_orthonormal_and_match_the_display_camera():
    left, up, f = camera_axes((0, 0, 1), (0, 1, 0))
    assert np.allclose(f, [0, 0, 1])
    assert np.allclose(left, [1, 0, 0]) and np.allclose(up, [0, 1, 0])
    a = np.stack(camera_axes((1, 2, 3), (0, 1, 0)))
    assert np.allclose(a @ a.T, np.eye(3))


@pytest.mark.parametrize(("make", "match"), [
    (lambda: RigCamera("s", direction=(0, 0, 0)), "direction must be 3 finite"),
    (lambda: RigCamera("s", direction=(0, 1, 0)), "must not be along"),
    (lambda: RigCamera("s", up=(0, float("nan"), 0)), "up must be 3 finite"),
    (lambda: RigCamera("s", fov_deg=180.0), r"fov_deg must be in \(0, 180\)"),
    (lambda: CameraRig([]), "at least one camera"),
    (lambda: CameraRig([(Still(np.zeros((2, 2, 3))), RigCamera("s"))], size=3), "cube size"),
])
def test_bad_rigs_are_refused_in_one_line(make, match):
    with pytest.raises(ValueError, match=match) as e:
        make()
    assert "\n" not in str(e.value)
