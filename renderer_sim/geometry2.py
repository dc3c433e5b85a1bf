r"""The vertical coordinate ``t`` of a 2-axis light field, per line, in float64 and fixed point.

With the cameras on the plane :math:`z = D`, row :math:`t` at :math:`y_0 - t\,\Delta_t`, the
ray from the eye :math:`E` through the screen point :math:`(X, Y, 0)` meets the capture plane at

.. math::

    Y_c = Y\Big(1 - \frac{D}{e_z}\Big) + e_y \frac{D}{e_z}, \qquad t = \frac{y_0 - Y_c}{\Delta_t}

(as :math:`X_c` in :mod:`renderer_sim.geometry`). On a raster line the screen row, and so
:math:`Y = T - (y + \tfrac12)p` (``top_m``), is constant: the hardware latches :math:`t_0` and
a per-pixel increment :math:`\delta t`, which is 0 for this geometry (the registers and the
kernels take any :math:`\delta t`). ``s`` is exactly the 1-axis ``s`` of
:func:`renderer_sim.geometry.eye_coefficients`: it does not depend on :math:`e_y`.

Fixed point: ``t0`` and ``dt`` use the same :class:`~renderer_sim.geometry.FixedPoint` as ``s``
and are clamped by the same rule (:func:`renderer_sim.geometry.quantize_line`).
"""

from __future__ import annotations

import numpy as np

from renderer_sim._errors import RendererInputError
from renderer_sim.lightfield2 import LightFieldGeometry2

__all__ = ["eye_t_coefficients", "screen_y"]


def eye_t_coefficients(eye: np.ndarray, geometry: LightFieldGeometry2, rows: np.ndarray, *,
                       min_eye_z_m: float = 0.05) -> tuple[np.ndarray, np.ndarray]:
    """``t`` at the first pixel of view rows ``rows`` and its step per column, float64.

    ``eye`` (..., 3) broadcasts against ``rows`` (the eye depth is clamped to
    ``min_eye_z_m`` as for ``s``). Returns ``(t0, dt)``; ``dt`` is 0.
    """
    e = np.asarray(eye, dtype=np.float64)
    if e.shape[-1:] != (3,):
        raise RendererInputError(f"eye must have shape (..., 3), got {e.shape}")
    if not np.isfinite(e).all():
        raise RendererInputError("eye positions must be finite")
    return _t_coeffs(e[..., 1], e[..., 2], geometry, np.asarray(rows), min_eye_z_m)


def _t_coeffs(ey: np.ndarray, ez: np.ndarray, g: LightFieldGeometry2, rows: np.ndarray,
              min_z: float) -> tuple[np.ndarray, np.ndarray]:
    with np.errstate(under="ignore"):
        ez = np.maximum(ez, min_z)
        d = g.capture_z_m
        k = 1.0 - d / ez
        y_scr = g.top_m - (rows.astype(np.float64) + 0.5) * g.pixel_pitch_m
        t0 = (g.y0_m - (y_scr * k + ey * (d / ez))) / g.t_spacing_m
        return t0, np.zeros(np.shape(t0))


def screen_y(eye: np.ndarray, depth_m: float, y_m: float, min_z: float) -> np.ndarray:
    """Screen y at which the point ``(., y_m, depth_m)`` is drawn for eyes (..., 3)."""
    ey, ez = eye[..., 1], np.maximum(eye[..., 2], min_z)
    with np.errstate(under="ignore"):  # subnormal eye heights are harmless
        return ey + (y_m - ey) * ez / (ez - depth_m)
