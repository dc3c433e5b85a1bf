"""Culling: what a module's frustum may see of a scene, tested on bounding boxes.

Each optical module sees the scene through its HPO frustum: horizontally the planes through
the module and the screen's left and right edges, vertically those through the observer line
and the screen's top and bottom edges. :func:`frustum_visible` tests boxes against it,
conservatively.

:class:`Clusters` cuts an object's triangles, sorted along x, into clusters of
:data:`CHUNK` with their own boxes, so that a module draws only the clusters its (mostly
horizontal) frustum reaches, as a few runs of consecutive triangles; the runs of each module
are computed once and cached while the geometry is still.
"""

from __future__ import annotations

import numpy as np

from renderer_sim.mixed_reality.hpo import HPODisplay
from renderer_sim.mixed_reality.mesh import Mesh

__all__ = ["CHUNK", "Clusters", "frustum_visible"]

CHUNK = 256  # triangles per culling cluster


def frustum_visible(display: HPODisplay, centre: np.ndarray, lo: np.ndarray,
                    hi: np.ndarray) -> np.ndarray:
    """Whether each box ``lo``-``hi`` ((B, 3) each) may be seen by the module at ``centre``.

    Conservative: False only where all eight corners lie beyond one side of the module's
    HPO frustum (horizontally the planes through the module and the screen's left and right
    edges, vertically those through the observer line and its top and bottom edges), so a
    box that is culled is certainly invisible. Boxes must lie between the module line and
    the observer line.
    """
    d = display
    lo, hi = np.atleast_2d(lo), np.atleast_2d(hi)
    sel = np.array([[(i >> k) & 1 for k in range(3)] for i in range(8)], dtype=bool)
    c = np.where(sel[None], hi[:, None, :], lo[:, None, :])  # (B, 8, 3)
    p = centre
    w2, h2 = d.screen_w_m / 2, d.screen_h_m / 2
    # Horizontal: S_x = P_x + (X_x - P_x) (-P_z) / (X_z - P_z) in [-w2, w2].
    num = (c[..., 0] - p[0]) * (-p[2])
    den = c[..., 2] - p[2]
    out = np.all(num + (p[0] - w2) * den > 0, axis=1) | np.all(num + (p[0] + w2) * den < 0,
                                                               axis=1)
    # Vertical (the observer line): S_y = h + (X_y - h) D / (D - X_z) in [-h2, h2].
    hh, dd = d.observer_h_m, d.observer_d_m
    num = (c[..., 1] - hh) * dd
    den = dd - c[..., 2]
    out |= np.all(num + (hh - h2) * den > 0, axis=1) | np.all(num + (hh + h2) * den < 0,
                                                              axis=1)
    return ~out


def _runs(seen: np.ndarray, first: np.ndarray, count: np.ndarray) -> list[tuple[int, int]]:
    """Contiguous ``(first face, faces)`` runs of the visible clusters."""
    out: list[tuple[int, int]] = []
    for f, n in zip(first[seen], count[seen], strict=True):
        if out and out[-1][0] + out[-1][1] == f:
            out[-1] = (out[-1][0], out[-1][1] + int(n))
        else:
            out.append((int(f), int(n)))
    return out


class Clusters:
    """An object's triangles in clusters for culling (see the module notes).

    Parameters
    ----------
    mesh : Mesh
        The triangles as they are drawn (tessellated).
    lo, hi : (3,) ndarray
        The object's bounds, tested before its clusters.

    Attributes
    ----------
    mesh : Mesh
        ``mesh`` with its faces sorted along x (the mean x of their corners): draw this one,
        since the runs index its faces.
    """

    def __init__(self, mesh: Mesh, lo: np.ndarray, hi: np.ndarray):
        corners = mesh.positions[mesh.faces]
        order = np.argsort(corners[:, :, 0].mean(axis=1), kind="stable")
        self.mesh = Mesh(mesh.positions, mesh.normals, mesh.uvs, mesh.faces[order])
        corners = corners[order]
        starts = np.arange(0, self.mesh.n_faces, CHUNK)
        self.first = starts
        self.count = np.minimum(CHUNK, self.mesh.n_faces - starts)
        self.chunk_lo = np.minimum.reduceat(corners.min(axis=1), starts, axis=0)
        self.chunk_hi = np.maximum.reduceat(corners.max(axis=1), starts, axis=0)
        self.lo, self.hi = lo, hi
        self._runs: dict[tuple[float, float, float], list[tuple[int, int]]] = {}

    def visible_runs(self, display: HPODisplay, centre: np.ndarray) -> list[tuple[int, int]]:
        """The ``(first face, faces)`` runs that the module at ``centre`` may see (empty
        where it sees none of the object); cached per module."""
        key = (float(centre[0]), float(centre[1]), float(centre[2]))
        runs = self._runs.get(key)
        if runs is None:  # the geometry is still: once per module, then cached
            runs = []
            if frustum_visible(display, centre, self.lo, self.hi)[0]:
                runs = _runs(frustum_visible(display, centre, self.chunk_lo, self.chunk_hi),
                             self.first, self.count)
            self._runs[key] = runs
        return runs
