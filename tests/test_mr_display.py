"""The HPO display model: ray lookup table, presets, which module an eye sees."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from renderer_sim.mixed_reality import PRESETS, HPODisplay, get_display

fin = dict(allow_nan=False, allow_infinity=False)


@st.composite
def displays(draw):
    return HPODisplay(
        "h", draw(st.integers(1, 40)), draw(st.integers(1, 64)), draw(st.integers(1, 48)),
        screen_w_m=draw(st.floats(0.01, 10, **fin)), screen_h_m=draw(st.floats(0.01, 10, **fin)),
        module_z_m=draw(st.floats(0.01, 20, **fin)), module_span_m=draw(st.floats(0.01, 10, **fin)),
        observer_d_m=draw(st.floats(0.05, 50, **fin)), observer_h_m=draw(st.floats(-2, 2, **fin)),
        diffusion_deg=draw(st.floats(0.1, 30, **fin)))


@settings(max_examples=60, deadline=None)
@given(d=displays(), k=st.integers(0, 10**6))
def test_every_lut_ray_passes_through_its_screen_point_from_the_module_line(d, k):
    k %= d.n_modules
    ox, dirs = d.ray_lut(k)
    assert ox.dtype == np.float32 and dirs.dtype == np.float32
    assert ox.shape == (d.module_h, d.module_w) and dirs.shape == (d.module_h, d.module_w, 3)
    assert np.allclose(np.linalg.norm(dirs.astype(np.float64), axis=-1), 1.0, atol=1e-6)
    # follow each ray from its origin to the screen plane: it reaches the pixel's screen point
    o = np.stack([ox.astype(np.float64), np.full(ox.shape, d.observer_h_m),
                  np.full(ox.shape, d.observer_d_m)], axis=-1)
    t = -o[..., 2] / dirs[..., 2].astype(np.float64)
    hit = o + t[..., None] * dirs.astype(np.float64)
    scale = max(d.screen_w_m, d.screen_h_m, abs(float(ox.max())), abs(float(ox.min())), 1.0)
    assert np.allclose(hit[..., 0], d.screen_x()[None, :], atol=2e-5 * scale)
    assert np.allclose(hit[..., 1], d.screen_y()[:, None], atol=2e-5 * scale)
    # and the origin is on the line from the module through the screen point (the formula)
    p = d.module_positions()[k]
    sx = d.screen_x()
    on_line = p[0] + (sx - p[0]) * (d.observer_d_m - p[2]) / (0.0 - p[2])
    assert np.allclose(ox[0].astype(np.float64), on_line, rtol=1e-6, atol=1e-6 * scale)


def test_presets():
    small, large = get_display("small"), get_display("large")
    assert (small.n_modules, small.module_w, small.module_h) == (16, 320, 240)
    assert 20e6 < large.pixels < 100e6  # tens of Mpixel, sized after HoloVizio
    with pytest.raises(ValueError, match="presets: small, large"):
        get_display("huge")
    assert set(PRESETS) == {"small", "large"}


@pytest.mark.parametrize("name", ["small", "large"])
def test_the_viewing_zone_has_no_gaps_for_either_preset(name):
    d = get_display(name)
    # neighbouring modules' rays through one column land this far apart on the observer line
    ox = d.origin_x()
    spacing = float(np.abs(np.diff(ox[:, d.module_w // 2])).max())
    assert 2 * d.footprint_m() >= spacing
    zone = d.full_view_zone_m()
    assert zone is not None and zone[0] < 0 < zone[1] and zone[1] - zone[0] > 0.2
    for x in np.linspace(zone[0] + 1e-9, zone[1] - 1e-9, 15):
        _k, seen = d.eye_view(float(x))
        assert seen.all()  # the whole screen, every column from some module
    _k, seen = d.eye_view(d.viewing_zone_m()[1] + 1.0)
    assert not seen.any()  # outside every ray's reach nothing is seen


def test_an_eye_at_a_rays_origin_sees_that_module():
    d = get_display("small")
    ox = d.origin_x()
    k, seen = d.eye_view(float(ox[5, 100]))
    assert k[100] == 5 and seen[100]
    # moving the eye right, the module seen in a column moves left (rays cross at the screen)
    k2, _ = d.eye_view(float(ox[5, 100]) + 0.1)
    assert k2[100] < 5


def test_single_module_and_bad_geometry():
    d = HPODisplay("one", 1, 4, 3, screen_w_m=1, screen_h_m=1, module_z_m=1, module_span_m=0,
                   observer_d_m=1)
    assert d.module_positions().tolist() == [[0.0, 0.0, -1.0]]
    for kw, msg in (({"n_modules": 0}, "n_modules"), ({"screen_w_m": -1}, "screen_w_m"),
                    ({"observer_d_m": math.inf}, "observer_d_m"),
                    ({"diffusion_deg": 95}, "diffusion_deg"),
                    ({"n_modules": 3, "module_span_m": 0.0}, "module_span_m")):
        args = dict(name="x", n_modules=2, module_w=4, module_h=3, screen_w_m=1, screen_h_m=1,
                    module_z_m=1, module_span_m=1, observer_d_m=1)
        args.update(kw)
        with pytest.raises(ValueError, match=msg):
            HPODisplay(**args)
    with pytest.raises(ValueError, match="module must be in"):
        d.ray_lut(1)
    with pytest.raises(ValueError, match="finite"):
        d.eye_view(math.nan)
