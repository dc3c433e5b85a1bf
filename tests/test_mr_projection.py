"""The per-vertex HPO projection and the error of its linear rasterisation."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from renderer_sim.mixed_reality import get_display
from renderer_sim.mixed_reality.culling import frustum_visible
from renderer_sim.mixed_reality.projection import clip_coords, edge_error_px, project_exact
from renderer_sim.mixed_reality.raytrace import module_rays

D = get_display("small")


@settings(max_examples=40, deadline=None)
@given(k=st.integers(0, 15), r=st.integers(0, 239), c=st.integers(0, 319),
       t=st.floats(0.05, 0.95))
def test_points_on_a_lut_ray_project_to_that_pixel(k, r, c, t):
    """The projection and the ray table agree: every point of pixel (r, c)'s ray shows there."""
    o, d = module_rays(D, k)
    # from the observer line towards the screen and on behind it, short of the module line
    z_end = -0.9 * D.module_z_m
    s = (z_end - o[r, c, 2]) / d[r, c, 2]
    x = o[r, c] + t * s * d[r, c]
    col, row = project_exact(D, k, x)
    assert col == pytest.approx(c, abs=2e-3) and row == pytest.approx(r, abs=2e-3)


def test_vertices_are_exact_and_constant_depth_edges_have_no_error():
    a = np.array([[-0.05, -0.04, 0.0], [0.03, 0.02, -0.1]])
    b = np.array([[0.06, 0.05, 0.0], [-0.02, 0.04, -0.1]])
    c = clip_coords(D, 3, a)
    assert np.allclose(c[:, :2] / c[:, 2:], project_exact(D, 3, a))
    assert np.all(edge_error_px(D, 3, a, b) < 1e-9)


def test_the_error_falls_as_the_square_of_the_edge_length():
    mid = np.array([0.0, 0.03, 0.0])
    dirn = np.array([0.3, 0.5, 1.0]) / np.linalg.norm([0.3, 0.5, 1.0])
    errs = []
    for half in (0.08, 0.04, 0.02, 0.01):
        errs.append(float(edge_error_px(D, 7, mid - half * dirn, mid + half * dirn)[0]))
    assert errs[0] > 0.05  # a long edge through depth is visibly bent
    ratios = [errs[i] / errs[i + 1] for i in range(3)]
    assert all(3.5 < q < 4.5 for q in ratios), ratios


def test_only_the_vertical_is_approximated():
    a = np.array([[-0.05, 0.05, -0.1]])
    b = np.array([[0.05, -0.05, 0.1]])
    t = np.linspace(0, 1, 11)[:, None]
    pts = (1 - t) * a + t * b
    exact = project_exact(D, 2, pts)
    ca, cb = clip_coords(D, 2, a), clip_coords(D, 2, b)
    gl = ((1 - t) * ca[:, :2] + t * cb[:, :2]) / ((1 - t) * ca[:, 2:] + t * cb[:, 2:])
    assert np.allclose(gl[:, 0], exact[:, 0], atol=1e-9)  # columns: a true perspective
    assert np.abs(gl[:, 1] - exact[:, 1]).max() > 1e-3  # rows: the approximation


def test_points_outside_the_volume_are_refused():
    with pytest.raises(ValueError, match="between the module line and the observer line"):
        project_exact(D, 0, np.array([0.0, 0.0, D.observer_d_m + 1]))
    with pytest.raises(ValueError, match="module must be in"):
        project_exact(D, 99, np.zeros(3))


@given(st.integers(0, 15), st.lists(st.integers(-300, 300), min_size=3, max_size=3),
       st.lists(st.integers(1, 200), min_size=3, max_size=3))
def test_frustum_culling_never_drops_a_visible_box(module, corner, size):
    # Any box that a point inside projects onto the screen from must be kept.
    d = get_display("small")
    lo = np.array(corner, dtype=float) / 1000 * [1, 1, 0.5] + [0, 0, -0.1]
    hi = lo + np.array(size, dtype=float) / 1000 * [1, 1, 0.5]
    lo[2], hi[2] = max(lo[2], -0.29), min(hi[2], 0.9)
    if not lo[2] < hi[2]:
        return
    t = np.linspace(0.0, 1.0, 7)
    g = np.stack(np.meshgrid(t, t, t, indexing="ij"), axis=-1).reshape(-1, 3)
    pts = lo + g * (hi - lo)
    px = project_exact(d, module, pts)
    inside = np.any((px[:, 0] >= -0.5) & (px[:, 0] <= d.module_w - 0.5)
                    & (px[:, 1] >= -0.5) & (px[:, 1] <= d.module_h - 0.5))
    seen = bool(frustum_visible(d, d.module_positions()[module], lo, hi)[0])
    if inside:
        assert seen
    # A box entirely to one side is culled (the test is not vacuous).
    far = frustum_visible(d, d.module_positions()[module], lo + [5.0, 0, 0], hi + [5.0, 0, 0])
    assert not far[0]
