"""Coefficients by similar triangles, the fixed-point registers, and their edge cases."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st

from renderer_sim.geometry import (
    FLAG_EYE_BEHIND_SCREEN,
    FLAG_EYE_TOO_NEAR,
    FLAG_REGISTER_CLAMP,
    FixedPoint,
    eye_coefficients,
    quantize_line,
)
from renderer_sim.lightfield import LightFieldGeometry

G = LightFieldGeometry()
finite = dict(allow_nan=False, allow_infinity=False)


def _ray_s(eye, x):
    """Camera coordinate of the ray eye -> view column x, by solving the line directly."""
    sx = G.pixel_x_m(x)
    e = np.asarray(eye, dtype=float)
    s_pt = np.array([sx, 0.0, 0.0])
    d = s_pt - e
    t = (G.capture_z_m - e[2]) / d[2]  # where the ray's z equals the capture depth
    xc = e[0] + t * d[0]
    return (xc - G.x0_m) / G.camera_spacing_m


@given(ex=st.floats(-0.5, 0.5, **finite), ez=st.floats(0.06, 3.0, **finite),
       x=st.integers(0, 511))
def test_similar_triangles_match_a_direct_ray_intersection(ex, ez, x):
    s0, ds, fl = eye_coefficients(np.array([ex, 0.1, ez]), G)
    assert fl == 0
    assert s0 + ds * x == pytest.approx(_ray_s([ex, 0.1, ez], x), abs=1e-9)


def test_eye_on_capture_line_sees_one_view_and_behind_it_negative_ds():
    s0, ds, _ = eye_coefficients(np.array([0.01, 0.0, G.capture_z_m]), G)
    assert ds == 0.0
    assert s0 == pytest.approx((0.01 - G.x0_m) / G.camera_spacing_m)
    _, ds_near, fl = eye_coefficients(np.array([0.0, 0.0, 0.3]), G)
    assert ds_near < 0 and fl == 0  # nearer the screen than the cameras: valid
    _, ds_far, _ = eye_coefficients(np.array([0.0, 0.0, 1.2]), G)
    assert ds_far > 0


def test_eye_too_near_or_behind_the_screen_is_clamped_and_flagged():
    _, ds, fl = eye_coefficients(np.array([[0, 0, 0.01], [0, 0, -0.2], [0, 0, 0.05]]), G)
    assert fl[0] == FLAG_EYE_TOO_NEAR
    assert fl[1] == FLAG_EYE_BEHIND_SCREEN | FLAG_EYE_TOO_NEAR
    assert fl[2] == 0
    assert ds[0] == ds[1] == ds[2]  # all clamped to the minimum depth
    with pytest.raises(ValueError, match="finite"):
        eye_coefficients(np.array([np.nan, 0, 0.6]), G)


@given(ex=st.floats(-100, 100, **finite), ez=st.floats(-100, 100, **finite),
       width=st.sampled_from([1, 2, 512, 1920]),
       fx=st.sampled_from([FixedPoint(), FixedPoint(8, 12, 3, 6), FixedPoint(12, 20, 6, 10)]))
def test_fixed_point_never_overflows_over_a_line(ex, ez, width, fx):
    s0, ds, _ = eye_coefficients(np.array([ex, 0.0, ez]), G)
    s0_fx, ds_fx, _ = quantize_line(s0, ds, width, fx)
    reg = 1 << (fx.s_int_bits + fx.frac_bits)
    acc = int(s0_fx) + np.arange(width, dtype=object) * int(ds_fx)  # exact integers
    assert all(-reg <= v < reg for v in acc)
    assert abs(int(ds_fx)) < 1 << (fx.ds_int_bits + fx.frac_bits)


def test_default_registers_hold_every_eye_in_their_envelope():
    fx = FixedPoint()
    for ez in (0.1, 0.2, 0.6, 5.0, 1e6):
        for ex in (-0.3, 0.0, 0.3):
            s0, ds, _ = eye_coefficients(np.array([ex, 0, ez]), G)
            _, _, fl = quantize_line(s0, ds, G.width_px, fx)
            assert fl == 0, (ex, ez)
    s0, ds, _ = eye_coefficients(np.array([60.0, 0, 0.6]), G)  # absurdly far to the side
    assert quantize_line(s0, ds, 512, fx)[2] == FLAG_REGISTER_CLAMP


@pytest.mark.parametrize(("kw", "field"), [({"weight_bits": 0}, "weight_bits"),
                                           ({"weight_bits": 17}, "weight_bits"),
                                           ({"frac_bits": -1}, "frac_bits"),
                                           ({"ds_int_bits": 11}, "ds_int_bits")])
def test_bad_fixed_point_formats_name_the_field(kw, field):
    with pytest.raises(ValueError, match=field):
        FixedPoint(**kw)
