"""mixed_reality raises the renderer's own errors, which are also the built-in types callers
caught before (ValueError, FileNotFoundError, RuntimeError)."""

from __future__ import annotations

import sys

import numpy as np
import pytest

from renderer_sim import RendererError
from renderer_sim._errors import RendererFileNotFoundError, RendererInputError, SetupError
from renderer_sim.mixed_reality import get_display, load_scene
from renderer_sim.mixed_reality.calibration import Calibration
from renderer_sim.mixed_reality.camera import WebcamCamera, open_camera
from renderer_sim.mixed_reality.colour import psnr
from renderer_sim.mixed_reality.environment import get_probe
from renderer_sim.mixed_reality.mesh import load_mesh_file, make_primitive
from renderer_sim.mixed_reality.outputs import load_lightfield, quilt
from renderer_sim.mixed_reality.raster import Renderer
from renderer_sim.mixed_reality.raytrace import Scene, Sphere
from renderer_sim.mixed_reality.scene import parse_scene

BAD_INPUT = {
    "scene": lambda tmp: parse_scene({"objects": []}),
    "display preset": lambda tmp: get_display("huge"),
    "primitive": lambda tmp: make_primitive("blob"),
    "camera spec": lambda tmp: open_camera("film:1"),
    "calibration maps": lambda tmp: Calibration(np.zeros((2, 3)), np.zeros((2, 3))),
    "quilt": lambda tmp: quilt([], 1, 1),
    "sphere": lambda tmp: Scene((Sphere((0.0, 0.0, 0.0), 0.0),)),
    "psnr": lambda tmp: psnr(np.zeros(3), np.zeros(4)),
    "skip": lambda tmp: Renderer(load_scene("plain"), get_display("small"), skip={"colour"}),
}

MISSING_FILE = {
    "scene": lambda tmp: load_scene(tmp / "scene.toml"),
    "mesh": lambda tmp: load_mesh_file(tmp / "vase.obj"),
    "calibration": lambda tmp: Calibration.load(tmp / "cal.npz"),
    "probe": lambda tmp: get_probe(tmp / "room.hdr"),
    "light field": lambda tmp: load_lightfield(tmp / "lf.npy"),
}


@pytest.mark.parametrize("what", sorted(BAD_INPUT))
def test_bad_input_is_a_renderer_input_error(what, tmp_path):
    with pytest.raises(RendererInputError) as info:
        BAD_INPUT[what](tmp_path)
    assert isinstance(info.value, ValueError) and isinstance(info.value, RendererError)


@pytest.mark.parametrize("what", sorted(MISSING_FILE))
def test_a_missing_file_is_a_renderer_file_not_found_error(what, tmp_path):
    with pytest.raises(RendererFileNotFoundError) as info:
        MISSING_FILE[what](tmp_path)
    assert isinstance(info.value, FileNotFoundError) and isinstance(info.value, RendererError)


def test_a_webcam_that_will_not_open_is_a_setup_error(monkeypatch):
    class Closed:
        def __init__(self, device):
            pass

        def isOpened(self):  # OpenCV's name
            return False

        def release(self):
            pass

    fake = type(sys)("cv2")
    fake.VideoCapture = Closed
    monkeypatch.setitem(sys.modules, "cv2", fake)
    with pytest.raises(SetupError, match="cannot open webcam device 2") as info:
        WebcamCamera(2)
    assert isinstance(info.value, RuntimeError)
