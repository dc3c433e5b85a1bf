r"""The skybox as geometry (paper §3.1): where the box stands and how the probe lies on it.

Looking the probe up at infinity along each ray of the ray table (``skybox_mode =
"lookup"``) is what the paper rejects: a display of limited depth undersamples content at
infinity, so neighbouring modules' rays through one screen point, which differ in direction
by the angle between modules, show different parts of the environment, and an eye between
them sees it break into slivers. The paper renders the environment onto a skybox instead
(``skybox_mode = "geometry"``, the default); this module describes that box, for the
rasteriser (:mod:`~renderer_sim.mixed_reality.sky_pass`, which draws it through the same
per-vertex HPO projection as every object) and for the reference
(:mod:`~renderer_sim.mixed_reality.reference`, which intersects its rays with it).

The box
-------
On a display whose modules stand ``z_m`` behind the screen:

* its **back face** is at :math:`z_b = -0.9\,z_m` (:data:`SKYBOX_DEPTH`): the far end of the
  depth the display can show, behind every object of a fitted scene (which reaches at most
  :math:`0.85\,z_m`, :meth:`MRScene.fit_scale`);
* its **side faces** (left, right, floor, ceiling) run from there to the screen plane, at
  :math:`x = \pm(w/2 + |z_b|)`, :math:`y = \pm(h/2 + |z_b|)` for a ``w`` x ``h`` screen:
  centred on the screen's axis, around which the scene is laid out, and wide enough that
  every ray through the screen, of every module and of every pinhole view of the screen's
  window, runs into it through its open front;
* its front, the screen plane, is open: the viewers look in through it.

The probe on the box
--------------------
A point :math:`X` of the box shows the probe in the direction :math:`(X - E_0)/|X - E_0|`,
from the centre of the viewing line :math:`E_0 = (0, h_o, D)` (:func:`skybox_for`): an eye
there sees the environment exactly as a 2D renderer shows an environment map (and as the
lookup does), while every other eye sees it with the parallax of a surface at a finite depth,
which the display can show: a module's ray and an eye's ray through one screen point land
:math:`|o_x - x_e|\,|z_b|/D` apart on the back face, where at infinity they look
:math:`|o_x - x_e|/D` apart in angle. No lighting, no shadows; drawn before the objects,
behind all of them (depth test off, no depth written).

Tessellation
------------
The back face has one depth, so the HPO projection is exactly linear over it (two
triangles). The side faces run in depth; the projection's vertical divisor differs from the
horizontal one there (:mod:`~renderer_sim.mixed_reality.projection`), so they are cut into
:data:`SIDE_SEGMENTS` slices along z (graded, finer towards the module line where the
divisor is small) and :data:`CROSS_SEGMENTS` across. On the preset displays no module's ray
reaches a side face (a module's rays converge towards it behind the screen, so they meet the
back face between the screen point and the module), and the rasteriser is within 0.25 px of
the exact projection wherever the box is seen (tested); pinhole views, whose projection is
linear, see the side faces without error.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

__all__ = ["CROSS_SEGMENTS", "SIDE_SEGMENTS", "SKYBOX_DEPTH", "SKYBOX_MODES", "SkyBox",
           "skybox_for", "skybox_mesh"]

#: The scene key ``[environment] skybox_mode``: ``"geometry"`` (the default, the paper's)
#: or ``"lookup"`` (the probe at infinity along each ray).
SKYBOX_MODES = ("geometry", "lookup")

#: The back face's depth behind the screen, as a fraction of the module line's.
SKYBOX_DEPTH = 0.9

#: Slices of each side face along z, and across it.
SIDE_SEGMENTS = 16
CROSS_SEGMENTS = 4


@dataclass(frozen=True)
class SkyBox:
    """An axis-aligned box, open at its front (``hi[2]``, the screen plane), and the point
    the probe is projected from (see the module notes). Metres, display coordinates."""

    lo: tuple[float, float, float]
    hi: tuple[float, float, float]
    eye: tuple[float, float, float]


def skybox_for(module_z_m: float, screen_w_m: float, screen_h_m: float,
               observer_d_m: float, observer_h_m: float = 0.0) -> SkyBox:
    """The skybox of a display with these dimensions (an :class:`HPODisplay`'s fields of the
    same names)."""
    zb = -SKYBOX_DEPTH * float(module_z_m)
    hx = screen_w_m / 2 + abs(zb)
    hy = screen_h_m / 2 + abs(zb)
    return SkyBox((-hx, -hy, zb), (hx, hy, 0.0), (0.0, float(observer_h_m), float(observer_d_m)))


def _grid(a: np.ndarray, du: np.ndarray, dv: np.ndarray, us: np.ndarray,
          vs: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Corners ``a + u du + v dv`` for u in ``us``, v in ``vs``, and two triangles a cell."""
    uu, vv = np.meshgrid(us, vs, indexing="ij")
    p = a + uu[..., None] * du + vv[..., None] * dv
    nu, nv = len(us), len(vs)
    idx = np.arange(nu * nv).reshape(nu, nv)
    c00, c10 = idx[:-1, :-1].ravel(), idx[1:, :-1].ravel()
    c01, c11 = idx[:-1, 1:].ravel(), idx[1:, 1:].ravel()
    faces = np.concatenate([np.stack([c00, c10, c11], 1), np.stack([c00, c11, c01], 1)])
    return p.reshape(-1, 3), faces


def skybox_mesh(box: SkyBox, side_segments: int = SIDE_SEGMENTS,
                cross_segments: int = CROSS_SEGMENTS) -> tuple[np.ndarray, np.ndarray]:
    """The box's five faces as triangles: ``(positions (V, 3) float64, faces (F, 3)
    int64)``; the back face two triangles, each side face a graded grid (module notes)."""
    lo, hi = np.asarray(box.lo, dtype=np.float64), np.asarray(box.hi, dtype=np.float64)
    # Graded along z: finer towards the back, where w (the distance to the module line) is
    # least; t runs 0 (the back) .. 1 (the screen).
    t = np.linspace(0.0, 1.0, side_segments + 1) ** 1.5
    z = lo[2] + (hi[2] - lo[2]) * t
    s = np.linspace(0.0, 1.0, cross_segments + 1)
    dz = np.array([0.0, 0.0, 1.0])
    parts = [_grid(np.array([lo[0], lo[1], lo[2]]), np.array([hi[0] - lo[0], 0, 0]),
                   np.array([0, hi[1] - lo[1], 0]), np.array([0.0, 1.0]), np.array([0.0, 1.0]))]
    for x in (lo[0], hi[0]):  # left and right walls: across is y
        parts.append(_grid(np.array([x, lo[1], 0.0]), np.array([0, hi[1] - lo[1], 0]), dz, s, z))
    for y in (lo[1], hi[1]):  # floor and ceiling: across is x
        parts.append(_grid(np.array([lo[0], y, 0.0]), np.array([hi[0] - lo[0], 0, 0]), dz, s, z))
    pos, faces, n = [], [], 0
    for p, f in parts:
        pos.append(p)
        faces.append(f + n)
        n += len(p)
    return np.concatenate(pos), np.concatenate(faces).astype(np.int64)
