""".hdr and .exr light probes (and EXR textures) through the ``probes`` extra: imageio's
OpenCV plugin reads them as floats; without it, one line naming the extra."""

from __future__ import annotations

import json
import os
import sys

import numpy as np
import pytest
from helpers import one_line_error

from renderer_sim import MissingDependencyError
from renderer_sim.mixed_reality.environment import load_probe
from renderer_sim.mixed_reality.hpo import HPODisplay
from renderer_sim.mixed_reality.raster import Renderer
from renderer_sim.mixed_reality.reference import ReferenceTracer
from renderer_sim.mixed_reality.scene import parse_scene
from renderer_sim.mixed_reality.textures import read_texture

os.environ.setdefault("OPENCV_IO_ENABLE_OPENEXR", "1")
cv2 = pytest.importorskip("cv2", reason="the probes extra (opencv-python-headless) is not "
                                        "installed")

D = HPODisplay("probes", 2, 80, 60, screen_w_m=0.2, screen_h_m=0.15, module_z_m=0.3,
               module_span_m=0.48, observer_d_m=1.0, diffusion_deg=7.0)


def _panorama():
    """An equirectangular HDR picture: the upper half bright (3, 2, 1), the lower dim."""
    img = np.full((16, 32, 3), 0.05, np.float32)
    img[:8] = (3.0, 2.0, 1.0)
    return img


def _write(path, img):
    assert cv2.imwrite(str(path), np.ascontiguousarray(img[..., ::-1]))  # OpenCV is BGR


@pytest.mark.parametrize("ext", [".hdr", ".exr"])
def test_hdr_and_exr_probes_read_as_linear_floats(tmp_path, ext):
    p = tmp_path / f"env{ext}"
    _write(p, _panorama())
    cube = load_probe(p, size=8)
    assert cube.dtype == np.float32
    up, down = cube[2].mean(axis=(0, 1)), cube[3].mean(axis=(0, 1))  # +Y and -Y faces
    assert np.allclose(up, (3.0, 2.0, 1.0), rtol=0.02), up  # RGB, not BGR, not 8-bit
    assert np.allclose(down, 0.05, rtol=0.05), down


def test_an_hdr_probe_renders_and_matches_the_reference(gl, tmp_path):
    _write(tmp_path / "env.hdr", _panorama())
    scene = parse_scene({
        "name": "hdr", "environment": {"probe": "env.hdr", "intensity": 0.2},
        "materials": {"mirror": {"albedo": [0, 0, 0], "specular": 0.0, "reflectivity": 1.0}},
        "objects": [{"mesh": "sphere", "params": {"radius": 0.04}, "material": "mirror",
                     "position": [0, 0, -0.05]}]}, source=str(tmp_path / "s.toml"),
        base_dir=str(tmp_path))
    with Renderer(scene, D, ctx=gl) as r:
        img = r.render_module(0)
    ref = ReferenceTracer(scene, D).module_image(D, 0)
    g = img.astype(float)
    assert g[:30].mean() > g[30:].mean()  # the sky reflects in the top of the sphere
    assert np.abs(g - ref).mean() < 4


def test_an_exr_texture_reads_as_floats(tmp_path):
    p = tmp_path / "n.exr"
    pic = np.zeros((4, 4, 3), np.float32)
    pic[0] = (0.5, 0.75, 1.0)  # the top row
    _write(p, pic)
    img = read_texture(p, "normal map")
    assert img.dtype == np.float32 and np.allclose(img[0, 0], (0.5, 0.75, 1.0))


def test_without_the_plugin_one_line_names_the_extra(tmp_path, monkeypatch, capsys):
    p = tmp_path / "env.exr"
    _write(p, _panorama())
    monkeypatch.setitem(sys.modules, "cv2", None)
    with pytest.raises(MissingDependencyError, match=r"env\.exr: reading \.exr images needs "
                                                     r"imageio's opencv plugin .*latency-lab"
                                                     r"\[probes\]"):
        load_probe(p)
    (tmp_path / "s.json").write_text(json.dumps({
        "environment": {"probe": "env.exr"},
        "objects": [{"mesh": "sphere", "position": [0, 0, -0.03]}]}))
    one_line_error(capsys, 1, ["render", str(tmp_path / "s.json"), "--out",
                               str(tmp_path / "r"), "--modules", "0"],
                   "env.exr", "pip install 'latency-lab[probes]'")
    assert not (tmp_path / "r").exists()
