"""The pixel kernels: numba and the numpy reference agree bit for bit; hand-checked blends."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from renderer_sim import kernels


@st.composite
def cases(draw):
    n = draw(st.integers(2, 12))
    h = draw(st.integers(1, 6))
    w = draw(st.integers(1, 40))
    seed = draw(st.integers(0, 2**32 - 1))
    rng = np.random.default_rng(seed)
    lf = rng.integers(0, 256, (n, h, w), dtype=np.uint8)
    nch = draw(st.sampled_from([1, 3]))
    hr = draw(st.integers(h, h + 3))
    wr = draw(st.integers(max(1, w - 5), w + 6))
    x_off = (wr - w) // 2
    xa, xb = max(0, -x_off), min(w, wr - x_off)
    m = draw(st.integers(1, hr))
    lines = rng.choice(hr, size=m, replace=False).astype(np.int64)
    rows = rng.integers(0, h, m).astype(np.int64)
    frac = draw(st.sampled_from([8, 12, 16]))
    wb = draw(st.integers(1, min(frac, 10)))
    one = 1 << frac
    # s spans below 0 to above n - 1 so that clamping is exercised.
    s0 = rng.integers(-2 * one, (n + 1) * one, m).astype(np.int64)
    ds = rng.integers(-one // 2, one // 2, m).astype(np.int64)
    chan = rng.integers(0, nch, m).astype(np.int64)
    nearest = draw(st.booleans())
    return lf, (hr, wr, nch), lines, rows, s0, ds, chan, x_off, xa, xb, frac, wb, nearest


@settings(max_examples=150)
@given(c=cases())
def test_numba_equals_numpy_bit_for_bit(c):
    lf, shape, lines, rows, s0, ds, chan, x_off, xa, xb, frac, wb, nearest = c
    outs, counts = [], []
    for k in ("numpy", "numba"):
        out = np.full(shape, 7, dtype=np.uint8)
        counts.append(kernels.render_lines_fixed(lf, out, lines, rows, s0, ds, chan, x_off, xa,
                                                 xb, frac, wb, nearest, kernel=k))
        outs.append(out)
    np.testing.assert_array_equal(outs[0], outs[1])
    np.testing.assert_array_equal(counts[0], counts[1])
    # Per-pixel s (the ideal JIT policy) agrees too.
    x = np.arange(xa, xb)
    s = s0[:, None] + ds[:, None] * x[None, :] + (x[None, :] % 3) * 17
    outs = []
    for k in ("numpy", "numba"):
        out = np.zeros(shape, dtype=np.uint8)
        kernels.render_pixels_fixed(lf, out, lines, rows, s, chan, x_off, xa, xb, frac, wb,
                                    nearest, kernel=k)
        outs.append(out)
    np.testing.assert_array_equal(outs[0], outs[1])


@pytest.mark.parametrize("kernel", ["numpy", "numba"])
def test_blend_rounding_and_clamping_by_hand(kernel):
    # Views with constant values 0, 10, 20, ..., 70 (8 views, 1 row of 4 pixels).
    lf = (np.arange(8, dtype=np.uint8)[:, None, None] * 10).repeat(4, axis=2).copy()
    frac, wb = 16, 8
    one = 1 << frac
    s = np.array([[2 * one + one // 2,    # s = 2.5: (20*128 + 30*128 + 128) >> 8 = 25
                   3 * one + one // 4,    # 3.25: (30*192 + 40*64 + 128) >> 8 = 33 (32.5 up)
                   -5 * one,              # below view 0: view 0, clamped
                   9 * one]])             # above view 7: view 7, clamped
    out = np.zeros((1, 4, 1), dtype=np.uint8)
    c = kernels.render_pixels_fixed(lf, out, np.array([0]), np.array([0]), s, np.array([0]),
                                    0, 0, 4, frac, wb, False, kernel=kernel)
    np.testing.assert_array_equal(out[0, :, 0], [25, 33, 0, 70])
    assert c[0] == 2
    near = np.zeros((1, 4, 1), dtype=np.uint8)
    kernels.render_pixels_fixed(lf, near, np.array([0]), np.array([0]), s, np.array([0]),
                                0, 0, 4, frac, wb, True, kernel=kernel)
    np.testing.assert_array_equal(near[0, :, 0], [30, 30, 0, 70])  # 2.5 rounds up to 3


def test_float_reference_within_one_lsb_of_fixed_on_the_default_configuration(default_lf):
    """The issue's bound: on the default light field (the paper's 128x512x512, a smooth
    analytic scene) and the default fixed point, over realistic eyes, |float - fixed| <= 1.
    (On white-noise views, where neighbours differ by up to 255 levels, the truncated 8-bit
    weight alone can cost 2 levels; that is a property of the data, not of the arithmetic.)"""
    from renderer_sim.geometry import FixedPoint, eye_coefficients, quantize_line

    lf = default_lf.data
    rng = np.random.default_rng(2)
    eyes = np.column_stack([rng.uniform(-0.25, 0.25, 200), np.zeros(200),
                            rng.uniform(0.3, 1.2, 200)])
    s0, ds, _ = eye_coefficients(eyes, default_lf.geometry)
    s0_fx, ds_fx, fl = quantize_line(s0, ds, 512, FixedPoint())
    assert not fl.any()
    rows = rng.integers(0, 512, 200).astype(np.int64)
    lines = np.arange(200, dtype=np.int64)
    x = np.arange(512)
    a = np.zeros((200, 512, 1), np.uint8)
    kernels.render_lines_float(lf, a, lines, rows, s0[:, None] + ds[:, None] * x, lines * 0,
                               0, 0, 512)
    b = np.zeros((200, 512, 1), np.uint8)
    kernels.render_lines_fixed(lf, b, lines, rows, s0_fx, ds_fx, lines * 0, 0, 0, 512, 16, 8)
    assert np.abs(a.astype(int) - b.astype(int)).max() <= 1
