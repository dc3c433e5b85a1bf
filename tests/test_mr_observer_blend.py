"""Observer views blended over the screen's diffusion profile (outputs.observer_view with
blend=True): neighbouring modules' columns mix in linear light where their rays pass near
the eye, instead of the nearest module's alone."""

from __future__ import annotations

import numpy as np

from renderer_sim.mixed_reality.colour import srgb_decode
from renderer_sim.mixed_reality.hpo import get_display
from renderer_sim.mixed_reality.outputs import diffusion_weights, observer_view


def test_weights_follow_the_diffusion_profile():
    d = get_display("small")
    w = diffusion_weights(d, 0.03)
    assert np.allclose(w.sum(axis=0), 1.0)
    assert (w > 0.05).sum(axis=0).max() >= 2  # neighbours share the columns
    k, _ = d.eye_view(0.03)
    assert np.array_equal(np.argmax(w, axis=0), k)  # the nearest weighs most


def test_two_modules_blend_in_linear_light():
    d = get_display("small")
    x = 0.03
    w = diffusion_weights(d, x)
    imgs = np.zeros((d.n_modules, d.module_h, d.module_w, 3), np.uint8)
    k, _ = d.eye_view(x)
    imgs[np.unique(k)] = 255  # the nearest modules white, their neighbours black
    view = observer_view(d, imgs, x, blend=True)
    nearest = observer_view(d, imgs, x)
    assert (nearest == 255).all()
    share = sum(w[m] for m in np.unique(k))  # the white modules' weight per column
    got = srgb_decode(view[0, :, 0])
    assert np.allclose(got, share, atol=0.01)
    assert view.min() < 255  # the black neighbours show through
    same = np.full_like(imgs, 77)
    assert (observer_view(d, same, x, blend=True) == 77).all()
