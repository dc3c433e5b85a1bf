r"""The per-vertex HPO projection, and the error of rasterising it linearly.

Which pixel of module :math:`k` (at :math:`P`, :math:`P_z < 0`) shows a world point
:math:`X` to the observers? Horizontally the centre of projection is the module: the ray from
:math:`P` through :math:`X` meets the screen at

.. math:: S_x = P_x + (X_x - P_x)\,\frac{-P_z}{X_z - P_z}.

Vertically it is the observer line (height :math:`h`, distance :math:`D`): an eye there sees
:math:`X` at screen height

.. math:: S_y = h + (X_y - h)\,\frac{D}{D - X_z}.

The two divisors differ, so no single 4x4 matrix does both. The vertex shader computes the
exact screen point of each vertex and emits clip coordinates with :math:`w = X_z - P_z` (the
horizontal perspective, which the rasteriser then interpolates exactly); the vertical
coordinate between vertices is interpolated as if it had the same perspective, which it has
not. :func:`edge_error_px` measures that error along edges, in module pixels; it vanishes at
the vertices, for edges at constant depth, and falls as the square of the edge length, which
is why meshes are tessellated to a maximum edge length.
"""

from __future__ import annotations

import numpy as np

from renderer_sim._errors import RendererInputError
from renderer_sim.mixed_reality.hpo import HPODisplay

__all__ = ["clip_coords", "edge_error_px", "project_exact"]


def _module(display: HPODisplay, module: int) -> np.ndarray:
    if not 0 <= int(module) < display.n_modules:
        raise RendererInputError(f"module must be in [0, {display.n_modules}), got {module!r}")
    return display.module_positions()[int(module)]


def _to_pixels(display: HPODisplay, sx: np.ndarray, sy: np.ndarray) -> np.ndarray:
    col = (sx + display.screen_w_m / 2) / display.screen_w_m * display.module_w - 0.5
    row = (display.screen_h_m / 2 - sy) / display.screen_h_m * display.module_h - 0.5
    return np.stack([col, row], axis=-1)


def project_exact(display: HPODisplay, module: int, points: np.ndarray) -> np.ndarray:
    """Exact module pixel coordinates ``(col, row)`` (..., 2) of world points (..., 3).

    Points must lie in front of the module line and behind the observer line
    (``P_z < z < D``).
    """
    p = _module(display, module)
    x = np.asarray(points, dtype=np.float64)
    z = x[..., 2]
    if np.any(z <= p[2]) or np.any(z >= display.observer_d_m):
        raise RendererInputError("points must lie between the module line and the observer line")
    sx = p[0] + (x[..., 0] - p[0]) * (-p[2]) / (z - p[2])
    h, d = display.observer_h_m, display.observer_d_m
    sy = h + (x[..., 1] - h) * d / (d - z)
    return _to_pixels(display, sx, sy)


def clip_coords(display: HPODisplay, module: int, points: np.ndarray) -> np.ndarray:
    """What the vertex shader emits: ``(x_c, y_c, w)`` (..., 3) with ``(x_c, y_c) / w`` the
    exact pixel coordinates and ``w = X_z - P_z``."""
    p = _module(display, module)
    px = project_exact(display, module, points)
    w = np.asarray(points, dtype=np.float64)[..., 2] - p[2]
    return np.concatenate([px * w[..., None], w[..., None]], axis=-1)


def edge_error_px(display: HPODisplay, module: int, a: np.ndarray, b: np.ndarray, *,
                  samples: int = 65) -> np.ndarray:
    """The largest distance, in module pixels, between where the rasteriser puts points of
    the edges ``a``-``b`` ((E, 3) each) and where they belong, over ``samples`` points along
    each edge. Returns (E,)."""
    a = np.atleast_2d(np.asarray(a, dtype=np.float64))
    b = np.atleast_2d(np.asarray(b, dtype=np.float64))
    if a.shape != b.shape or a.shape[-1] != 3:
        raise RendererInputError("a and b must both be (E, 3)")
    t = np.linspace(0.0, 1.0, samples)[:, None, None]
    pts = (1 - t) * a[None] + t * b[None]  # (S, E, 3)
    exact = project_exact(display, module, pts)
    ca = clip_coords(display, module, a)
    cb = clip_coords(display, module, b)
    num = (1 - t) * ca[None, :, :2] + t * cb[None, :, :2]
    den = (1 - t[..., 0]) * ca[None, :, 2] + t[..., 0] * cb[None, :, 2]
    gl = num / den[..., None]
    return np.linalg.norm(gl - exact, axis=-1).max(axis=0)
