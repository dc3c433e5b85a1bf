"""The 2-axis pixel kernels: numba equals the numpy reference bit for bit; bilinear blends by
hand; one row of views draws exactly the 1-axis kernel's pixels."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from renderer_sim import kernels, kernels2
from tests.hyp import examples


@st.composite
def cases(draw, rows=None):
    nr = draw(st.integers(1, 5)) if rows is None else rows
    nc = draw(st.integers(2, 8))
    h = draw(st.integers(1, 5))
    w = draw(st.integers(1, 30))
    rng = np.random.default_rng(draw(st.integers(0, 2**32 - 1)))
    lf = rng.integers(0, 256, (nr, nc, h, w), dtype=np.uint8)
    nch = draw(st.sampled_from([1, 3]))
    hr = draw(st.integers(h, h + 3))
    wr = draw(st.integers(max(1, w - 5), w + 6))
    x_off = (wr - w) // 2
    xa, xb = max(0, -x_off), min(w, wr - x_off)
    m = draw(st.integers(1, hr))
    lines = rng.choice(hr, size=m, replace=False).astype(np.int64)
    vrows = rng.integers(0, h, m).astype(np.int64)
    frac = draw(st.sampled_from([8, 12, 16]))
    wb = draw(st.integers(1, min(frac, 15)))
    one = 1 << frac
    # s and t span below 0 to above the last view (the grid's edges, clamping).
    s0 = rng.integers(-2 * one, (nc + 1) * one, m).astype(np.int64)
    ds = rng.integers(-one // 2, one // 2, m).astype(np.int64)
    t0 = rng.integers(-2 * one, (nr + 1) * one, m).astype(np.int64)
    # dt is 0 in the screen-parallel geometry (the fast path); other values too.
    dt = np.where(rng.random(m) < 0.5, 0, rng.integers(-one // 3, one // 3, m)).astype(np.int64)
    # Some lines wholly inside in s (the fast path).
    inside = rng.random(m) < 0.5
    s0 = np.where(inside, one // 2, s0)
    ds = np.where(inside, 0, ds)
    chan = rng.integers(0, nch, m).astype(np.int64)
    nearest = draw(st.booleans())
    return (lf, (hr, wr, nch), lines, vrows, s0, ds, t0, dt, chan, x_off, xa, xb, frac, wb,
            nearest)


def _both(fn, *args):
    outs, counts = [], []
    for k in ("numpy", "numba"):
        out = np.full(args[1], 7, dtype=np.uint8)
        counts.append(fn(args[0], out, *args[2:], kernel=k))
        outs.append(out)
    return outs, counts


@settings(max_examples=examples(120), deadline=None)
@given(c=cases())
def test_numba_equals_numpy_bit_for_bit(c):
    lf, shape, lines, rows, s0, ds, t0, dt, chan, x_off, xa, xb, frac, wb, nearest = c
    outs, counts = _both(kernels2.render_lines_fixed2, lf, shape, lines, rows, s0, ds, t0, dt,
                         chan, x_off, xa, xb, frac, wb, nearest)
    np.testing.assert_array_equal(outs[0], outs[1])
    np.testing.assert_array_equal(counts[0], counts[1])
    x = np.arange(xa, xb)
    s = s0[:, None] + ds[:, None] * x[None, :] + (x[None, :] % 3) * 17
    t = t0[:, None] + dt[:, None] * x[None, :] - (x[None, :] % 5) * 29
    outs, counts = _both(kernels2.render_pixels_fixed2, lf, shape, lines, rows, s, t, chan,
                         x_off, xa, xb, frac, wb, nearest)
    np.testing.assert_array_equal(outs[0], outs[1])
    np.testing.assert_array_equal(counts[0], counts[1])


@settings(max_examples=examples(60), deadline=None)
@given(c=cases(rows=1))
def test_one_row_draws_the_1axis_pixels(c):
    lf, shape, lines, rows, s0, ds, t0, dt, chan, x_off, xa, xb, frac, wb, nearest = c
    for k in ("numpy", "numba"):
        a = np.full(shape, 7, dtype=np.uint8)
        b = np.full(shape, 7, dtype=np.uint8)
        ca = kernels.render_lines_fixed(lf[0], a, lines, rows, s0, ds, chan, x_off, xa, xb,
                                        frac, wb, nearest, kernel=k)
        cb = kernels2.render_lines_fixed2(lf, b, lines, rows, s0, ds, t0, dt, chan, x_off, xa,
                                          xb, frac, wb, nearest, kernel=k)
        np.testing.assert_array_equal(a, b)
        np.testing.assert_array_equal(ca, cb)


@pytest.mark.parametrize("kernel", ["numpy", "numba"])
def test_bilinear_blend_and_clamping_by_hand(kernel):
    # 3 rows x 4 columns of constant views: view (j, i) holds 10*i + 100*j.
    lf = np.zeros((3, 4, 1, 6), dtype=np.uint8)
    for j in range(3):
        for i in range(4):
            lf[j, i] = 10 * i + 100 * j
    frac, wb = 16, 8
    one = 1 << frac
    s = np.array([[one + one // 2, one + one // 4, 2 * one, -one, 5 * one, one // 2]])
    t = np.array([[one // 2, one // 4, -3 * one, one, one + one // 2, 7 * one]])
    out = np.zeros((1, 6, 1), dtype=np.uint8)
    c = kernels2.render_pixels_fixed2(lf, out, np.array([0]), np.array([0]), s, t,
                                      np.array([0]), 0, 0, 6, frac, wb, False, kernel=kernel)
    # (1.5, 0.5): 15 + 50 = 65; (1.25, 0.25): 12.5 + 25 = 37.5 -> 38 (half up);
    # (2, t < 0): row 0, 20, clamped; (s < 0, 1): 100, clamped; (s > 3, 1.5): 30 + 150;
    # (0.5, t > 2): row 2, 5 + 200, clamped.
    np.testing.assert_array_equal(out[0, :, 0], [65, 38, 20, 100, 180, 205])
    assert c[0] == 4
    near = np.zeros((1, 6, 1), dtype=np.uint8)
    kernels2.render_pixels_fixed2(lf, near, np.array([0]), np.array([0]), s, t, np.array([0]),
                                  0, 0, 6, frac, wb, True, kernel=kernel)
    # nearest: (2, 1) -> 120; (1, 0) -> 10; (2, 0); (0, 1); (3, 2); (1, 2)
    np.testing.assert_array_equal(near[0, :, 0], [120, 10, 20, 100, 230, 210])


def test_float_reference_blends_bilinearly():
    lf = np.zeros((2, 2, 1, 2), dtype=np.uint8)
    lf[0, 1] = 100
    lf[1, 0] = 50
    lf[1, 1] = 250
    out = np.zeros((1, 2, 1), dtype=np.uint8)
    c = kernels2.render_lines_float2(lf, out, np.array([0]), np.array([0]),
                                     np.array([[0.5, 2.0]]), np.array([[0.5, 0.0]]),
                                     np.array([0]), 0, 0, 2)
    # (0.5, 0.5): (0 + 100 + 50 + 250) / 4 = 100; s = 2 > 1: column 1, row 0: 100, clamped
    np.testing.assert_array_equal(out[0, :, 0], [100, 100])
    assert c[0] == 1


def test_a_1axis_array_is_refused_with_its_shape():
    out = np.zeros((1, 2, 1), dtype=np.uint8)
    with pytest.raises(ValueError, match=r"\(rows, cols, H, W\).*\(2, 1, 2\)"):
        kernels2.render_lines_fixed2(np.zeros((2, 1, 2), np.uint8), out, np.array([0]),
                                     np.array([0]), np.array([0]), np.array([0]),
                                     np.array([0]), np.array([0]), np.array([0]), 0, 0, 2, 16,
                                     8)
