"""Ray casting along the LUT rays: the numpy reference, and the same in GL (headless EGL)."""

from __future__ import annotations

import numpy as np
import pytest

from renderer_sim.mixed_reality import get_display
from renderer_sim.mixed_reality.raytrace import (
    GLUnavailable,
    Scene,
    Sphere,
    create_context,
    module_rays,
    trace_gl,
    trace_reference,
)

SCENE = Scene((Sphere((0, 0, 0.02), 0.04, (0.9, 0.2, 0.2), 0.5, 40),
               Sphere((0.05, 0.02, -0.05), 0.03, (0.2, 0.8, 0.3))), floor_y=-0.05)


def test_reference_hits_shades_and_misses():
    sc = Scene((Sphere((0.0, 0.0, 0.0), 0.1, (1.0, 1.0, 1.0), specular=0.0),),
               light_dir=(0, 0, 1), ambient=0.0)
    o = np.array([[0.0, 0.0, 1.0], [0.0, 0.5, 1.0], [0.05, 0.0, 1.0]])
    d = np.array([[0.0, 0.0, -1.0], [0.0, 0.0, -1.0], [0.0, 0.0, -1.0]])
    c = trace_reference(o, d, sc)
    assert np.allclose(c[0], 1.0)  # head-on, lit from the viewer: n.l = 1
    assert np.allclose(c[1], sc.background)  # passes above the sphere
    # off-centre: n.l = cos of the angle between the normal and z
    assert np.allclose(c[2], np.sqrt(1 - 0.5**2))
    fl = Scene(floor_y=-1.0, light_dir=(0, 1, 0), ambient=0.0, floor_albedo=(0.5, 0.5, 0.5))
    c = trace_reference(np.array([[0.0, 0.0, 0.0]]), np.array([[0.0, -1.0, 0.0]]), fl)
    assert np.allclose(c, 0.5)
    up = trace_reference(np.array([[0.0, 0.0, 0.0]]), np.array([[0.0, 1.0, 0.0]]), fl)
    assert np.allclose(up, fl.background)  # the floor is only below


def test_the_middle_module_sees_a_sphere_at_the_screen_centre():
    d = get_display("small")
    o, dirs = module_rays(d, d.n_modules // 2)
    img = trace_reference(o, dirs, Scene((Sphere((0, 0, 0), 0.02),)))
    h, w = img.shape[:2]
    assert not np.allclose(img[h // 2, w // 2], Scene().background)
    assert np.allclose(img[0, 0], Scene().background)


@pytest.mark.parametrize("module", [0, 7, 15])
def test_gl_matches_the_reference(module, gl):
    # One context for all three modules (the gl fixture checks GL errors after each).
    d = get_display("small")
    img = trace_gl(d, module, SCENE, ctx=gl)
    o, dirs = module_rays(d, module)
    ref = trace_reference(o, dirs, SCENE)
    assert img.shape == ref.shape == (240, 320, 3)
    err = np.abs(img - ref)
    psnr = 10 * np.log10(1.0 / np.mean(err**2))
    assert psnr > 45, psnr
    # float32 against float64 flips only a few pixels on the silhouettes
    assert np.mean(err.max(axis=-1) > 1e-3) < 0.005
    assert np.mean(np.any(ref != np.asarray(SCENE.background), axis=-1)) > 0.3


def test_no_egl_names_the_debian_packages(monkeypatch):
    import moderngl

    def fail(**_):
        raise RuntimeError("eglGetDisplay failed")

    monkeypatch.setattr(moderngl, "create_standalone_context", fail)
    with pytest.raises(GLUnavailable, match="libegl1, libegl-mesa0 and libgl1-mesa-dri"):
        create_context()


def test_bad_scenes():
    with pytest.raises(ValueError, match="radius"):
        Scene((Sphere((0, 0, 0), 0.0),))
    with pytest.raises(ValueError, match="at most 8"):
        Scene(tuple(Sphere((0, 0, i), 0.1) for i in range(9)))
    with pytest.raises(ValueError, match="light_dir"):
        Scene(light_dir=(0, 0, 0))
