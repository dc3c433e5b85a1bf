"""The reference ray tracer's intersection kernel (numba, float64)."""

from __future__ import annotations

import numpy as np
from hypothesis import given, settings
from hypothesis import strategies as st

from renderer_sim.mixed_reality.reference import intersect

coords = st.lists(st.integers(-1000, 1000), min_size=9, max_size=9)


@settings(max_examples=60)
@given(coords, st.integers(0, 2**32 - 1))
def test_rays_hit_where_they_were_aimed(tri, seed):
    t = np.array(tri, dtype=float).reshape(1, 3, 3) / 100
    n = np.cross(t[0, 1] - t[0, 0], t[0, 2] - t[0, 0])
    if np.linalg.norm(n) < 1e-2:
        return  # (near-)degenerate triangles
    rng = np.random.default_rng(seed)
    w = rng.dirichlet([1, 1, 1], size=64) * 0.98 + 0.02 / 3  # strictly inside
    target = w @ t[0]
    origin = target + n / np.linalg.norm(n) * rng.uniform(0.5, 20.0, size=(64, 1))
    d = target - origin
    dist = np.linalg.norm(d, axis=1)
    d /= dist[:, None]
    hit_t, tri_id, u, v = intersect(origin, d, t)
    assert np.all(tri_id == 0)
    np.testing.assert_allclose(hit_t, dist, rtol=1e-9)
    np.testing.assert_allclose(u, w[:, 1], atol=1e-9)
    np.testing.assert_allclose(v, w[:, 2], atol=1e-9)
    # The same rays reversed, and rays aimed past the triangle, miss it.
    back, ids, _, _ = intersect(origin, -d, t)
    assert np.all(ids == -1) and np.all(np.isinf(back))
    outside = 2 * t[0].mean(axis=0) - t[0, 0]  # barycentric (-1/3, 2/3, 2/3)
    ray = outside + n / np.linalg.norm(n)
    miss = intersect(ray[None], -n[None] / np.linalg.norm(n), t)[1]
    assert miss[0] == -1


def test_the_nearest_of_several_triangles_wins_and_tmax_limits():
    quad = np.array([[-1, -1, 0], [1, -1, 0], [0, 1, 0]], dtype=float)
    tris = np.stack([quad + [0, 0, z] for z in (-3.0, -1.0, -2.0)])
    o = np.array([[0.0, 0.0, 5.0]])
    d = np.array([[0.0, 0.0, -1.0]])
    t, ids, _, _ = intersect(o, d, tris)
    assert ids[0] == 1 and t[0] == 6.0
    t, ids, _, _ = intersect(o, d, tris, tmax=5.5)
    assert ids[0] == -1
    parallel = intersect(o, np.array([[1.0, 0.0, 0.0]]), tris)[1]
    assert parallel[0] == -1
