"""Meshes: primitives, transforms, tangents, mesh files and crack-free tessellation."""

from __future__ import annotations

import math
from collections import Counter

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st

from renderer_sim.mixed_reality.mesh import (
    Mesh,
    box,
    cylinder,
    load_mesh_file,
    make_primitive,
    plane,
    sphere,
    tessellate,
    torus,
)


def _area(m: Mesh) -> float:
    c = m.triangles()
    return 0.5 * float(np.linalg.norm(np.cross(c[:, 1] - c[:, 0], c[:, 2] - c[:, 0]),
                                      axis=1).sum())


def _facing_out(m: Mesh) -> float:
    """Fraction of faces whose winding agrees with their vertex normals."""
    c = m.triangles()
    fn = np.cross(c[:, 1] - c[:, 0], c[:, 2] - c[:, 0])
    return float(np.mean(np.einsum("ij,ij->i", fn, m.normals[m.faces].sum(axis=1)) > 0))


def _directed_edges_by_position(m: Mesh) -> Counter:
    key = np.round(m.positions, 9)
    out: Counter = Counter()
    for f in m.faces:
        for a, b in ((f[0], f[1]), (f[1], f[2]), (f[2], f[0])):
            out[(tuple(key[a]), tuple(key[b]))] += 1
    return out


@pytest.mark.parametrize("mesh", [plane(1, 1), box((1, 2, 3)), sphere(0.5), cylinder(),
                                  torus()], ids=["plane", "box", "sphere", "cylinder", "torus"])
def test_primitives_face_outwards_and_tessellation_keeps_the_surface(mesh):
    assert _facing_out(mesh) == 1.0
    t = tessellate(mesh, 0.1)
    assert t.edge_lengths().max() <= 0.1
    assert _facing_out(t) == 1.0
    assert _area(t) == pytest.approx(_area(mesh), rel=1e-12)
    lo, hi = mesh.bounds()
    tlo, thi = t.bounds()
    np.testing.assert_allclose(tlo, lo, atol=1e-12)
    np.testing.assert_allclose(thi, hi, atol=1e-12)


def test_tessellating_a_closed_box_leaves_no_cracks():
    # Every directed edge of a closed surface has its reverse on the neighbouring face; a
    # T-junction (one side split, the other not) would leave an edge without a twin.
    t = tessellate(box((1.0, 0.3, 0.7)), 0.13)
    edges = _directed_edges_by_position(t)
    assert all(edges[(b, a)] == 1 for (a, b), n in edges.items() if n == 1)
    assert set(edges.values()) == {1}


@given(st.lists(st.integers(-1000, 1000), min_size=9, max_size=9),
       st.floats(0.02, 2.0))
def test_tessellation_of_any_triangle(coords, max_edge):
    p = np.array(coords, dtype=float).reshape(3, 3) / 1000
    n = np.cross(p[1] - p[0], p[2] - p[0])
    if not np.linalg.norm(n) > 1e-3:
        return  # degenerate triangles have no normal to give the mesh
    m = Mesh(p, np.tile(n, (3, 1)), np.array([[0, 0], [1, 0], [0, 1]], float),
             np.array([[0, 1, 2]]))
    t = tessellate(m, max_edge)
    assert t.edge_lengths().max() <= max_edge
    assert _area(t) == pytest.approx(_area(m), rel=1e-9)
    assert _facing_out(t) == 1.0
    # New vertices lie on the triangle's plane, inside it (barycentric weights in [0, 1]).
    a = np.column_stack([p[1] - p[0], p[2] - p[0]])
    w, *_ = np.linalg.lstsq(a, (t.positions - p[0]).T, rcond=None)
    assert np.all(w > -1e-9)
    assert np.all(w.sum(axis=0) < 1 + 1e-9)
    # Attributes are interpolated linearly: uv is the barycentric weights themselves.
    np.testing.assert_allclose(t.uvs, w.T, atol=1e-9)


@given(st.sampled_from(["sphere", "box", "torus", "plane"]), st.floats(0.05, 0.6),
       st.sampled_from([None, 1e-9, 1e-3, 0.05]), st.integers(-100, 100))
def test_the_tessellation_estimate_is_a_lower_bound(kind, max_edge, flat_tol, tilt_cdeg):
    # The estimate that refuses a tessellation at once must never refuse one that fits:
    # it is a lower bound on the triangles made, with and without flat edges kept whole.
    from renderer_sim.mixed_reality.mesh import _min_triangles

    m = {"sphere": lambda: sphere(0.4, 12, 6), "box": lambda: box((0.7, 0.3, 0.5)),
         "torus": lambda: make_primitive("torus", major=0.4, minor=0.1, segments=12,
                                         tubes=6),
         "plane": lambda: plane(1.0, 0.8)}[kind]()
    tilt = tilt_cdeg / 100  # radians
    c, s_ = math.cos(tilt), math.sin(tilt)  # tilt about x, so that faces span depth
    rot = np.array([[1, 0, 0], [0, c, -s_], [0, s_, c]])
    m = Mesh(m.positions @ rot.T, m.normals @ rot.T, m.uvs, m.faces)
    bound = _min_triangles(m.positions[m.faces], max_edge, flat_tol or 0.0)
    made = tessellate(m, max_edge, flat_tol=flat_tol).n_faces
    assert bound <= made
    if flat_tol is None:
        assert bound >= made / 8  # and not a useless one


def test_a_tessellation_far_over_the_limit_is_refused_at_once_with_flat_edges_too():
    import time

    from renderer_sim.mixed_reality.limits import ResourceLimitError

    m = box((1.0, 1.0, 1.0))  # its sides span depth: flat_tol does not save them
    t0 = time.perf_counter()
    with pytest.raises(ResourceLimitError, match=r"more than 8000000 triangles \(at least"):
        tessellate(m, 1e-4, flat_tol=1e-9)
    assert time.perf_counter() - t0 < 2.0  # it split for 39 s before it was refused


def test_tessellation_leaves_small_triangles_alone_and_checks_its_argument():
    s = sphere(0.5, 24, 12)
    assert tessellate(s, 10.0).n_faces == s.n_faces
    assert tessellate(s, None) is s
    assert tessellate(s, math.inf) is s
    for bad in (0.0, -1.0, math.nan):
        with pytest.raises(ValueError, match="maximum edge length"):
            tessellate(s, bad)
    with pytest.raises(ValueError, match=r"more than 8000000 triangles \(at least 2.31e\+10\)"):
        tessellate(plane(100.0, 100.0), 1e-3)  # refused from the estimate, at once


def test_tessellation_stops_at_the_limit_where_the_estimate_was_not_enough():
    from renderer_sim.mixed_reality.limits import ResourceLimitError, max_triangles

    s = sphere(0.5, 24, 12)  # area ~3.1 m^2: at least ~725 triangles of edge 0.1 m
    with max_triangles(1000), pytest.raises(ResourceLimitError,
                                            match=r"more than 1000 triangles; use a longer"):
        tessellate(s, 0.1)
    assert tessellate(s, 0.1).faces.shape[0] > 1000  # the default limit is back after the block


def test_the_triangle_limit_can_be_raised_and_nests():
    from renderer_sim.mixed_reality.limits import (
        MAX_TRIANGLES,
        ResourceLimitError,
        max_triangles,
        triangle_limit,
    )

    assert triangle_limit() == MAX_TRIANGLES
    with pytest.raises(ResourceLimitError, match="over the limit of 8000000"):
        sphere(1.0, 4000, 1001)  # 8.008e6 triangles, refused before any array is made
    with max_triangles(9_000_000):
        assert triangle_limit() == 9_000_000
        with max_triangles(10), pytest.raises(ResourceLimitError, match="over the limit of 10"):
            sphere(1.0, 3, 2)  # 12 triangles
        assert triangle_limit() == 9_000_000
    assert triangle_limit() == MAX_TRIANGLES
    for bad in (0, -1, 1.5, True):
        with pytest.raises(ValueError, match="triangle limit must be an integer"), \
                max_triangles(bad):  # type: ignore[arg-type]
            pass


def test_tangents_are_unit_orthogonal_and_follow_u():
    m = plane(2.0, 1.0)
    t = m.tangents()
    np.testing.assert_allclose(t[:, :3], np.tile([1.0, 0.0, 0.0], (4, 1)), atol=1e-12)
    # v runs towards -z on the plane; B = w N x T must be that way.
    b = t[:, 3:4] * np.cross(m.normals, t[:, :3])
    np.testing.assert_allclose(b, np.tile([0.0, 0.0, -1.0], (4, 1)), atol=1e-12)
    for mesh in (sphere(), torus(), cylinder(), box()):
        t = mesh.tangents()
        np.testing.assert_allclose(np.linalg.norm(t[:, :3], axis=1), 1.0, atol=1e-9)
        n = mesh.normals / np.linalg.norm(mesh.normals, axis=1, keepdims=True)
        assert np.abs(np.einsum("ij,ij->i", n, t[:, :3])).max() < 1e-9
        assert set(np.unique(t[:, 3])) <= {-1.0, 1.0}


def test_transforms_keep_normals_outward():
    m = box((1.0, 1.0, 1.0)).transformed((1.0, 2.0, 3.0), (30.0, 45.0, 10.0), (2.0, 1.0, 0.5))
    assert _facing_out(m) == 1.0
    np.testing.assert_allclose(np.linalg.norm(m.normals, axis=1), 1.0)
    mirrored = sphere().transformed(scale=(-1.0, 1.0, 1.0))
    assert _facing_out(mirrored) == 1.0
    with pytest.raises(ValueError, match="non-zero"):
        box().transformed(scale=0.0)


def test_bad_meshes_are_refused():
    p = np.eye(3)
    n = np.tile([0.0, 0.0, 1.0], (3, 1))
    uv = np.zeros((3, 2))
    with pytest.raises(ValueError, match="outside"):
        Mesh(p, n, uv, np.array([[0, 1, 3]]))
    with pytest.raises(ValueError, match="finite"):
        Mesh(p * np.nan, n, uv, np.array([[0, 1, 2]]))
    with pytest.raises(ValueError, match="non-zero"):
        Mesh(p, n * 0, uv, np.array([[0, 1, 2]]))
    with pytest.raises(ValueError, match="unknown primitive 'teapot'"):
        make_primitive("teapot")
    with pytest.raises(ValueError, match="unknown parameter 'size' for a sphere"):
        make_primitive("sphere", size=1.0)


def test_obj_files_load_through_trimesh(tmp_path):
    obj = tmp_path / "quad.obj"
    obj.write_text("v 0 0 0\nv 1 0 0\nv 1 1 0\nv 0 1 0\nvt 0 0\nvt 1 0\nvt 1 1\nvt 0 1\n"
                   "vn 0 0 1\nf 1/1/1 2/2/1 3/3/1\nf 1/1/1 3/3/1 4/4/1\n")
    m = load_mesh_file(obj)
    assert m.n_faces == 2
    assert _area(m) == pytest.approx(1.0)
    np.testing.assert_allclose(m.normals[:, 2], 1.0)
    assert _facing_out(m) == 1.0
    with pytest.raises(FileNotFoundError, match=r"nope.obj: no such mesh file"):
        load_mesh_file(tmp_path / "nope.obj")
    bad = tmp_path / "bad.obj"
    bad.write_text("this is not a mesh\n")
    with pytest.raises(ValueError, match=r"bad.obj"):
        load_mesh_file(bad)


def test_flat_triangles_keep_their_long_edges_without_cracks():
    # A box facing the screen: its front and back faces are flat in z, the sides are not.
    b = box((1.0, 0.6, 0.4))
    full = tessellate(b, 0.1)
    lean = tessellate(b, 0.1, flat_tol=1e-12)
    assert lean.n_faces < full.n_faces
    assert _area(lean) == pytest.approx(_area(b), rel=1e-12)
    edges = _directed_edges_by_position(lean)
    assert set(edges.values()) == {1}
    assert all(edges[(b_, a)] == 1 for (a, b_) in edges)  # closed: no T-junctions
    # Every edge that stayed long lies in a flat face.
    c = lean.triangles()
    long = lean.edge_lengths() > 0.1
    z_span = c[..., 2].max(axis=1) - c[..., 2].min(axis=1)
    assert np.all(z_span[long.any(axis=1)] <= 1e-12)
    # Rotated off the screen's plane nothing is flat, and nothing is skipped.
    turned = b.transformed(rotation_deg=(0.0, 30.0, 0.0))
    assert tessellate(turned, 0.1, flat_tol=1e-12).n_faces == tessellate(turned, 0.1).n_faces


def test_gltf_files_load_through_trimesh(tmp_path):
    import trimesh

    path = tmp_path / "box.glb"
    trimesh.creation.box(extents=(1.0, 2.0, 3.0)).export(path)
    m = load_mesh_file(path)
    assert m.n_faces == 12
    lo, hi = m.bounds()
    np.testing.assert_allclose(hi - lo, [1.0, 2.0, 3.0])
    assert _area(m) == pytest.approx(22.0)
