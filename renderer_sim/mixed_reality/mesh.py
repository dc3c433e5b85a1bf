r"""Triangle meshes: primitives, transforms, tangents, mesh files and tessellation.

A :class:`Mesh` holds indexed triangles (counter-clockwise seen from outside) with per-vertex
positions, unit normals and texture coordinates. Vertices are split at creases and texture
seams, as a GPU wants them.

Tessellation
------------
The per-vertex HPO projection is exact only at the vertices (see
:mod:`~renderer_sim.mixed_reality.projection`), so :func:`tessellate` splits every edge longer
than a maximum length. It refines conformingly (red-green refinement): each long edge is split
at its midpoint once, shared by both triangles on it, and a triangle with one, two or three
split edges is cut into two, three or four, so no T-junctions and no cracks appear; this repeats
until no edge is too long. Triangles that are already small are left alone, and the surface is
unchanged (the new vertices lie on the old triangles).
"""

from __future__ import annotations

import math
import os
from collections.abc import Callable
from dataclasses import dataclass
from typing import TYPE_CHECKING, cast

import numpy as np

from renderer_sim._errors import (
    MissingDependencyError,
    RendererFileNotFoundError,
    RendererInputError,
)
from renderer_sim.mixed_reality.limits import (
    ResourceLimitError,
    check_triangles,
    triangle_limit,
)

if TYPE_CHECKING:
    import trimesh

__all__ = ["PRIMITIVES", "Mesh", "box", "cylinder", "load_mesh_file", "make_primitive", "plane",
           "sphere", "tessellate", "torus"]

# The triangle limit (MAX_TRIANGLES by default, max_triangles() to raise it) is in .limits.


@dataclass(frozen=True, eq=False)
class Mesh:
    """Indexed triangles with per-vertex attributes.

    Attributes
    ----------
    positions : (V, 3) float64
    normals : (V, 3) float64
        Non-zero; interpolated linearly across each triangle and normalised where used, so
        they need not be unit length (:func:`tessellate` puts the mean of two unit normals
        at an edge's midpoint, which keeps the interpolated normal field unchanged).
    uvs : (V, 2) float64
    faces : (F, 3) int64
        Vertex indices, counter-clockwise seen from the side the normals face.
    """

    positions: np.ndarray
    normals: np.ndarray
    uvs: np.ndarray
    faces: np.ndarray

    def __post_init__(self) -> None:
        p = np.asarray(self.positions, dtype=np.float64)
        n = np.asarray(self.normals, dtype=np.float64)
        uv = np.asarray(self.uvs, dtype=np.float64)
        f = np.asarray(self.faces)
        if p.ndim != 2 or p.shape[1] != 3 or p.shape[0] < 3:
            raise RendererInputError(f"mesh positions must be (V >= 3, 3), got {p.shape}")
        if n.shape != p.shape:
            raise RendererInputError(f"mesh normals must match positions {p.shape}, got {n.shape}")
        if uv.shape != (p.shape[0], 2):
            raise RendererInputError(f"mesh uvs must be ({p.shape[0]}, 2), got {uv.shape}")
        if f.ndim != 2 or f.shape[1] != 3 or f.shape[0] < 1:
            raise RendererInputError(f"mesh faces must be (F >= 1, 3), got {f.shape}")
        if not np.issubdtype(f.dtype, np.integer):
            raise RendererInputError("mesh faces must be integer vertex indices")
        if f.min() < 0 or f.max() >= p.shape[0]:
            raise RendererInputError(f"mesh faces index vertices outside [0, {p.shape[0]})")
        for name, a in (("positions", p), ("normals", n), ("uvs", uv)):
            if not np.all(np.isfinite(a)):
                raise RendererInputError(f"mesh {name} must be finite")
        if np.any(np.linalg.norm(n, axis=1) == 0):
            raise RendererInputError("mesh normals must be non-zero")
        object.__setattr__(self, "positions", p)
        object.__setattr__(self, "normals", n)
        object.__setattr__(self, "uvs", uv)
        object.__setattr__(self, "faces", f.astype(np.int64))

    @property
    def n_vertices(self) -> int:
        return int(self.positions.shape[0])

    @property
    def n_faces(self) -> int:
        return int(self.faces.shape[0])

    def bounds(self) -> tuple[np.ndarray, np.ndarray]:
        """Axis-aligned bounds ``(lo (3,), hi (3,))`` of the vertices in use."""
        p = self.positions[np.unique(self.faces)]
        return p.min(axis=0), p.max(axis=0)

    def edge_lengths(self) -> np.ndarray:
        """(F, 3) lengths of each face's edges (v0-v1, v1-v2, v2-v0)."""
        p = self.positions[self.faces]
        return np.linalg.norm(p - np.roll(p, -1, axis=1), axis=2)

    def triangles(self) -> np.ndarray:
        """(F, 3, 3) corner positions."""
        return self.positions[self.faces]

    def tangents(self) -> np.ndarray:
        """(V, 4) unit tangents along +u, orthogonal to the normal; ``w`` = ±1 is the
        handedness of the bitangent (``B = w · N × T``), from the uv layout (Lengyel's
        method). Vertices whose uvs are degenerate get any tangent orthogonal to the normal.
        """
        p = self.positions[self.faces]
        uv = self.uvs[self.faces]
        e1, e2 = p[:, 1] - p[:, 0], p[:, 2] - p[:, 0]
        d1, d2 = uv[:, 1] - uv[:, 0], uv[:, 2] - uv[:, 0]
        det = d1[:, 0] * d2[:, 1] - d2[:, 0] * d1[:, 1]
        ok = np.abs(det) > 1e-300
        r = np.where(ok, 1.0 / np.where(ok, det, 1.0), 0.0)
        t = (e1 * d2[:, 1:2] - e2 * d1[:, 1:2]) * r[:, None]
        b = (e2 * d1[:, 0:1] - e1 * d2[:, 0:1]) * r[:, None]
        tan = np.zeros_like(self.positions)
        bit = np.zeros_like(self.positions)
        for k in range(3):
            np.add.at(tan, self.faces[:, k], t)
            np.add.at(bit, self.faces[:, k], b)
        n = self.normals / np.linalg.norm(self.normals, axis=1, keepdims=True)
        tan -= n * np.einsum("ij,ij->i", n, tan)[:, None]
        ln = np.linalg.norm(tan, axis=1)
        bad = ln < 1e-12
        if np.any(bad):  # any vector orthogonal to n
            alt = np.where(np.abs(n[:, 0:1]) < 0.9, [[1.0, 0.0, 0.0]], [[0.0, 1.0, 0.0]])
            alt = alt - n * np.einsum("ij,ij->i", n, alt)[:, None]
            tan = np.where(bad[:, None], alt, tan)
            ln = np.linalg.norm(tan, axis=1)
        tan /= ln[:, None]
        w = np.where(np.einsum("ij,ij->i", np.cross(n, tan), bit) < 0.0, -1.0, 1.0)
        return np.column_stack([tan, w])

    def transformed(self, position=(0.0, 0.0, 0.0), rotation_deg=(0.0, 0.0, 0.0),
                    scale=1.0) -> Mesh:
        """This mesh scaled, then rotated about x, then y, then z (degrees), then moved."""
        m = _rotation(rotation_deg) @ np.diag(np.broadcast_to(
            np.asarray(scale, dtype=np.float64), (3,)))
        if not abs(np.linalg.det(m)) > 1e-300:
            raise RendererInputError("a mesh's scale must be non-zero")
        p = self.positions @ m.T + np.asarray(position, dtype=np.float64)
        n = self.normals @ np.linalg.inv(m)  # the inverse transpose, applied to rows
        n /= np.linalg.norm(n, axis=1, keepdims=True)
        faces = self.faces if np.linalg.det(m) > 0 else self.faces[:, ::-1]
        return Mesh(p, n, self.uvs, faces)

    @staticmethod
    def concatenate(meshes: list[Mesh]) -> Mesh:
        if not meshes:
            raise RendererInputError("nothing to concatenate")
        offs = np.cumsum([0] + [m.n_vertices for m in meshes[:-1]])
        return Mesh(np.concatenate([m.positions for m in meshes]),
                    np.concatenate([m.normals for m in meshes]),
                    np.concatenate([m.uvs for m in meshes]),
                    np.concatenate([m.faces + o for m, o in zip(meshes, offs, strict=True)]))


def _rotation(deg) -> np.ndarray:
    ax, ay, az = (math.radians(float(a)) for a in deg)
    cx, sx, cy, sy, cz, sz = (math.cos(ax), math.sin(ax), math.cos(ay), math.sin(ay),
                              math.cos(az), math.sin(az))
    rx = np.array([[1, 0, 0], [0, cx, -sx], [0, sx, cx]])
    ry = np.array([[cy, 0, sy], [0, 1, 0], [-sy, 0, cy]])
    rz = np.array([[cz, -sz, 0], [sz, cz, 0], [0, 0, 1]])
    return rz @ ry @ rx


# -- primitives --------------------------------------------------------------------------------

def plane(width: float = 1.0, depth: float = 1.0, uv_repeat: float = 1.0) -> Mesh:
    """A ``width`` (x) by ``depth`` (z) rectangle at y = 0 facing +y: two triangles."""
    w, d = width / 2, depth / 2
    p = np.array([[-w, 0, d], [w, 0, d], [w, 0, -d], [-w, 0, -d]], dtype=np.float64)
    uv = np.array([[0, 0], [1, 0], [1, 1], [0, 1]], dtype=np.float64) * uv_repeat
    n = np.tile([0.0, 1.0, 0.0], (4, 1))
    return Mesh(p, n, uv, np.array([[0, 1, 2], [0, 2, 3]]))


def box(size=(1.0, 1.0, 1.0)) -> Mesh:
    """An axis-aligned box centred on the origin: 6 faces of 2 triangles, split vertices."""
    sx, sy, sz = (float(s) / 2 for s in np.broadcast_to(np.asarray(size, dtype=float), (3,)))
    faces_p, faces_n = [], []
    for axis in range(3):
        for sign in (1.0, -1.0):
            n = np.zeros(3)
            n[axis] = sign
            u = np.zeros(3)
            u[(axis + 1) % 3] = 1.0
            v = np.cross(n, u)
            corners = [n + a * u + b * v for a, b in ((-1, -1), (1, -1), (1, 1), (-1, 1))]
            faces_p.append(np.array(corners) * [sx, sy, sz])
            faces_n.append(np.tile(n, (4, 1)))
    p = np.concatenate(faces_p)
    n = np.concatenate(faces_n)
    uv = np.tile([[0.0, 0.0], [1.0, 0.0], [1.0, 1.0], [0.0, 1.0]], (6, 1))
    quads = np.arange(6)[:, None] * 4
    f = np.concatenate([quads + [0, 1, 2], quads + [0, 2, 3]])
    return Mesh(p, n, uv, f)


def _grid_faces(nu: int, nv: int) -> np.ndarray:
    """Faces of an (nv+1) x (nu+1) vertex grid, row-major, two triangles per cell."""
    i, j = np.meshgrid(np.arange(nu), np.arange(nv))
    a = (j * (nu + 1) + i).ravel()
    b, c, d = a + 1, a + nu + 2, a + nu + 1
    return np.concatenate([np.column_stack([a, d, c]), np.column_stack([a, c, b])])


def sphere(radius: float = 0.5, segments: int = 48, rings: int = 24) -> Mesh:
    """A UV sphere centred on the origin (poles on y)."""
    if segments < 3 or rings < 2:
        raise RendererInputError("a sphere needs segments >= 3 and rings >= 2")
    check_triangles(f"a sphere of {segments} segments x {rings} rings", 2 * segments * rings,
                    "use fewer segments or rings")
    u = np.linspace(0.0, 1.0, segments + 1)
    v = np.linspace(0.0, 1.0, rings + 1)
    uu, vv = np.meshgrid(u, v)
    phi, theta = uu * 2 * np.pi, vv * np.pi
    n = np.stack([np.sin(theta) * np.sin(phi), np.cos(theta), np.sin(theta) * np.cos(phi)],
                 axis=-1).reshape(-1, 3)
    n[np.abs(n) < 1e-15] = 0.0
    uv = np.column_stack([uu.ravel(), 1.0 - vv.ravel()])
    f = _grid_faces(segments, rings)
    p0, p1, p2 = (n[f[:, k]] for k in range(3))
    keep = np.linalg.norm(np.cross(p1 - p0, p2 - p0), axis=1) > 1e-12  # pole slivers
    return Mesh(n * radius, n, uv, f[keep])


def cylinder(radius: float = 0.5, height: float = 1.0, segments: int = 48) -> Mesh:
    """A capped cylinder along y, centred on the origin."""
    if segments < 3:
        raise RendererInputError("a cylinder needs segments >= 3")
    check_triangles(f"a cylinder of {segments} segments", 4 * segments, "use fewer segments")
    a = np.linspace(0.0, 2 * np.pi, segments + 1)
    ring = np.column_stack([np.sin(a), np.zeros_like(a), np.cos(a)])
    side_p = np.concatenate([ring * radius + [0, -height / 2, 0], ring * radius +
                             [0, height / 2, 0]])
    side_n = np.concatenate([ring, ring])
    u = a / (2 * np.pi)
    side_uv = np.concatenate([np.column_stack([u, np.zeros_like(u)]),
                              np.column_stack([u, np.ones_like(u)])])
    side_f = _grid_faces(segments, 1)[:, ::-1]  # v runs upwards
    parts = [Mesh(side_p, side_n, side_uv, side_f)]
    for sign in (1.0, -1.0):
        cp = np.concatenate([[[0, sign * height / 2, 0]], ring[:-1] * radius +
                             [0, sign * height / 2, 0]])
        cn = np.tile([0.0, sign, 0.0], (segments + 1, 1))
        cuv = np.concatenate([[[0.5, 0.5]], 0.5 + 0.5 * ring[:-1][:, [0, 2]]])
        k = np.arange(segments)
        nxt = (k + 1) % segments
        cf = np.column_stack([np.zeros(segments, int), k + 1, nxt + 1])
        if sign < 0:
            cf = cf[:, ::-1]
        parts.append(Mesh(cp, cn, cuv, cf))
    return Mesh.concatenate(parts)


def torus(major: float = 0.35, minor: float = 0.15, segments: int = 48,
          tubes: int = 24) -> Mesh:
    """A torus around the y axis."""
    if segments < 3 or tubes < 3:
        raise RendererInputError("a torus needs segments >= 3 and tubes >= 3")
    check_triangles(f"a torus of {segments} segments x {tubes} tubes", 2 * segments * tubes,
                    "use fewer segments or tubes")
    u = np.linspace(0.0, 1.0, segments + 1)
    v = np.linspace(0.0, 1.0, tubes + 1)
    uu, vv = np.meshgrid(u, v)
    a, b = uu * 2 * np.pi, vv * 2 * np.pi
    centre = np.stack([np.sin(a), np.zeros_like(a), np.cos(a)], axis=-1)
    n = centre * np.cos(b)[..., None] + np.array([0.0, 1.0, 0.0]) * np.sin(b)[..., None]
    p = centre * major + n * minor
    return Mesh(p.reshape(-1, 3), n.reshape(-1, 3),
                np.column_stack([uu.ravel(), vv.ravel()]), _grid_faces(segments, tubes)[:, ::-1])


#: Built-in primitive meshes by name, with their parameters' names.
PRIMITIVES: dict[str, tuple[Callable[..., Mesh], tuple[str, ...]]] = {
    "plane": (plane, ("width", "depth", "uv_repeat")),
    "box": (box, ("size",)),
    "sphere": (sphere, ("radius", "segments", "rings")),
    "cylinder": (cylinder, ("radius", "height", "segments")),
    "torus": (torus, ("major", "minor", "segments", "tubes")),
}


def make_primitive(name: str, **params) -> Mesh:
    """A built-in primitive by name; unknown names or parameters raise ValueError."""
    try:
        fn, allowed = PRIMITIVES[name]
    except KeyError:
        raise RendererInputError(f"unknown primitive {name!r}; primitives: "
                                 f"{', '.join(PRIMITIVES)}") from None
    bad = sorted(set(params) - set(allowed))
    if bad:
        raise RendererInputError(f"unknown parameter {bad[0]!r} for a {name}; it takes "
                                 f"{', '.join(allowed)}")
    for k, v in params.items():
        vals = v if isinstance(v, list | tuple) else [v]
        if k in ("segments", "rings", "tubes"):
            if not all(isinstance(x, int) and not isinstance(x, bool) for x in vals):
                raise RendererInputError(f"a {name}'s {k} must be an integer, got {v!r}")
        elif not all(isinstance(x, int | float) and not isinstance(x, bool) and
                     math.isfinite(x) and x > 0 for x in vals):
            raise RendererInputError(f"a {name}'s {k} must be finite and > 0, got {v!r}")
    return fn(**params)


def load_mesh_file(path: str | os.PathLike[str]) -> Mesh:
    """A mesh from an OBJ, glTF/GLB, PLY or STL file through trimesh (all its parts
    joined). Missing normals are computed; missing uvs are zero."""
    p = os.fspath(path)
    if not os.path.isfile(p):
        raise RendererFileNotFoundError(f"{p}: no such mesh file")
    try:
        # trimesh (the optional render extra) is imported only to read a mesh file.
        import trimesh
    except ImportError:  # pragma: no cover - trimesh comes with the render extra
        raise MissingDependencyError(f"{p}: reading mesh files needs trimesh: "
                                 f"pip install 'latency-lab[render]'") from None
    try:
        # force="mesh" joins a scene's parts into one Trimesh
        tm = cast("trimesh.Trimesh", trimesh.load(p, force="mesh", process=False))
    except Exception as e:
        raise RendererInputError(f"{p}: not a readable mesh ({type(e).__name__}: {e})") from None
    faces = np.asarray(getattr(tm, "faces", np.zeros((0, 3))))
    if faces.ndim != 2 or faces.shape[0] == 0:
        raise RendererInputError(f"{p}: the mesh has no triangles")
    verts = np.asarray(tm.vertices, dtype=np.float64)
    try:
        normals = np.array(tm.vertex_normals, dtype=np.float64)
    except Exception:  # pragma: no cover - degenerate meshes
        normals = np.zeros_like(verts)
    ln = np.linalg.norm(normals, axis=1)
    bad = ~(ln > 0)
    normals[bad] = [0.0, 1.0, 0.0]
    ln[bad] = 1.0
    normals = normals / ln[:, None]
    uv = getattr(getattr(tm, "visual", None), "uv", None)
    uv = np.zeros((verts.shape[0], 2)) if uv is None or len(uv) != len(verts) \
        else np.asarray(uv, dtype=np.float64)
    try:
        return Mesh(verts, normals, uv, faces)
    except ValueError as e:
        raise RendererInputError(f"{p}: {e}") from None


# -- tessellation ---------------------------------------------------------------------------

def tessellate(mesh: Mesh, max_edge: float | None, *, flat_tol: float | None = None) -> Mesh:
    """Split edges until none is longer than ``max_edge`` (see the module notes).

    ``None`` or ``inf`` returns the mesh unchanged. With ``flat_tol``, an edge is left
    whole, however long, where every triangle on it is *flat*: its corners differ in z by no
    more than ``flat_tol``, so that the HPO projection is exactly linear over it
    (:mod:`~renderer_sim.mixed_reality.projection`). Triangles on either side of a texture
    seam or crease count as sharing the edge (edges are matched by position), so skipping
    never opens a crack.
    """
    if max_edge is None or math.isinf(max_edge):
        return mesh
    if not (math.isfinite(max_edge) and max_edge > 0):
        raise RendererInputError(f"the maximum edge length must be > 0, got {max_edge!r}")
    p, n, uv, f = mesh.positions, mesh.normals, mesh.uvs, mesh.faces
    limit = triangle_limit()
    at_least = _min_triangles(p[f], max_edge, flat_tol or 0.0)
    if at_least > limit:  # at once, rather than after minutes of splitting
        raise ResourceLimitError(
            f"tessellating to {max_edge} m would make more than {limit} triangles "
            f"(at least {at_least:.3g}); use a longer maximum edge",
            estimate=at_least, limit=limit, unit="triangles")
    for _ in range(200):
        corners = p[f]
        length = np.linalg.norm(corners - np.roll(corners, -1, axis=1), axis=2)  # (F, 3)
        marked = length > max_edge
        if flat_tol is not None and marked.any():
            marked &= _touches_depth(p, f, corners, flat_tol)
        if not marked.any():
            break
        e = np.stack([f, np.roll(f, -1, axis=1)], axis=2).reshape(-1, 2)  # (3F, 2)
        key = np.sort(e, axis=1)
        uniq, inv = np.unique(key, axis=0, return_inverse=True)
        inv = inv.reshape(-1)
        split = np.zeros(len(uniq), dtype=bool)
        split[inv[marked.reshape(-1)]] = True
        new_id = np.full(len(uniq), -1, dtype=np.int64)
        ns = int(split.sum())
        new_id[split] = p.shape[0] + np.arange(ns)
        a, b = uniq[split, 0], uniq[split, 1]
        nm = 0.5 * (n[a] + n[b])  # linear, like the rasteriser's interpolation
        nm = np.where(np.linalg.norm(nm, axis=1, keepdims=True) > 1e-12, nm, n[a])
        p = np.concatenate([p, 0.5 * (p[a] + p[b])])
        n = np.concatenate([n, nm])
        uv = np.concatenate([uv, 0.5 * (uv[a] + uv[b])])
        mid = new_id[inv].reshape(-1, 3)  # (F, 3): midpoint of edge k, or -1
        f = _split_faces(f, mid)
        if f.shape[0] > limit:
            raise ResourceLimitError(f"tessellating to {max_edge} m would make more than "
                                     f"{limit} triangles; use a longer maximum edge",
                                     estimate=f.shape[0], limit=limit, unit="triangles")
    return Mesh(p, n, uv, f)


def _min_triangles(corners: np.ndarray, max_edge: float, flat_tol: float) -> float:
    """A lower bound on the triangles that :func:`tessellate` makes of ``corners`` (F, 3, 3).

    A triangle left whole has every edge at most ``max_edge`` (so its area is at most the
    equilateral one's, sqrt(3)/4 max_edge^2), or spans at most ``flat_tol`` in z. z changes
    across a face's plane at the rate g = sqrt(1 - n_z^2), so a flat piece lies in a strip
    ``flat_tol / g`` wide, and its area is at most ``flat_tol / g * D / 2`` for the face's
    longest edge D. Each face makes at least its area over the larger of the two, and 1.
    """
    e1, e2 = corners[:, 1] - corners[:, 0], corners[:, 2] - corners[:, 0]
    cross = np.cross(e1, e2)
    twice_area = np.linalg.norm(cross, axis=1)
    with np.errstate(invalid="ignore", divide="ignore"):
        nz = np.where(twice_area > 0, cross[:, 2] / twice_area, 1.0)
        g = np.sqrt(np.clip(1.0 - nz * nz, 0.0, 1.0))
        d = np.linalg.norm(corners - np.roll(corners, -1, axis=1), axis=2).max(axis=1)
        flat_area = np.where(g > 0, flat_tol * d / (2.0 * g), np.inf)
        piece = np.maximum(math.sqrt(3) / 4 * max_edge**2, flat_area)
        n = np.where(np.isfinite(piece), 0.5 * twice_area / piece, 1.0)
    return float(np.maximum(n, 1.0).sum())


def _touches_depth(p: np.ndarray, f: np.ndarray, corners: np.ndarray,
                   tol: float) -> np.ndarray:
    """(F, 3): whether any triangle on each face edge (matched by position) spans more
    than ``tol`` in z."""
    z = corners[..., 2]
    deep = (z.max(axis=1) - z.min(axis=1)) > tol  # (F,)
    _, pid = np.unique(p, axis=0, return_inverse=True)
    pid = pid.reshape(-1)[f]  # (F, 3) position ids
    e = np.sort(np.stack([pid, np.roll(pid, -1, axis=1)], axis=2).reshape(-1, 2), axis=1)
    _, inv = np.unique(e, axis=0, return_inverse=True)
    inv = inv.reshape(-1)
    any_deep = np.zeros(inv.max() + 1, dtype=bool)
    any_deep[inv[np.repeat(deep, 3)]] = True
    return any_deep[inv].reshape(-1, 3)


def _split_faces(f: np.ndarray, mid: np.ndarray) -> np.ndarray:
    has = mid >= 0
    count = has.sum(axis=1)
    out = [f[count == 0]]
    # One split edge: rotate it to edge 0 (v0-v1), cut into (v0, m, v2) and (m, v1, v2).
    one = count == 1
    if one.any():
        r = np.argmax(has[one], axis=1)
        v, m = _rotate(f[one], mid[one], r)
        out += [np.column_stack([v[:, 0], m[:, 0], v[:, 2]]),
                np.column_stack([m[:, 0], v[:, 1], v[:, 2]])]
    # Two: rotate the unsplit edge to edge 2 (v2-v0).
    two = count == 2
    if two.any():
        r = (np.argmin(has[two], axis=1) + 1) % 3
        v, m = _rotate(f[two], mid[two], r)
        out += [np.column_stack([m[:, 0], v[:, 1], m[:, 1]]),
                np.column_stack([v[:, 0], m[:, 0], m[:, 1]]),
                np.column_stack([v[:, 0], m[:, 1], v[:, 2]])]
    three = count == 3
    if three.any():
        v, m = f[three], mid[three]
        out += [np.column_stack([v[:, 0], m[:, 0], m[:, 2]]),
                np.column_stack([m[:, 0], v[:, 1], m[:, 1]]),
                np.column_stack([m[:, 2], m[:, 1], v[:, 2]]),
                np.column_stack([m[:, 0], m[:, 1], m[:, 2]])]
    return np.concatenate(out)


def _rotate(v: np.ndarray, m: np.ndarray, r: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    idx = (np.arange(3)[None, :] + r[:, None]) % 3
    rows = np.arange(v.shape[0])[:, None]
    return v[rows, idx], m[rows, idx]
