r"""Per-scanline light-field coefficients from an eye position, in float64 and fixed point.

Derivation
----------
Let the eye be at :math:`E = (e_x, e_y, e_z)` with :math:`e_z > 0` (in front of the screen), the
capture line at depth :math:`D` (``capture_z_m``) with camera :math:`k` at
:math:`x_0 + k\Delta`, and view column :math:`x` at the screen point
:math:`X(x) = L + (x + \tfrac12)p` (``left_m``, ``pixel_pitch_m``). The ray from the eye through
:math:`(X, \cdot, 0)` is :math:`E + t\,((X, \cdot, 0) - E)`; it reaches :math:`z = D` at
:math:`t = (e_z - D)/e_z`, where its x is

.. math::

    X_c = e_x + (X - e_x)\,\frac{e_z - D}{e_z}
        = X\Big(1 - \frac{D}{e_z}\Big) + e_x \frac{D}{e_z}

(similar triangles). The camera coordinate is :math:`s = (X_c - x_0)/\Delta`, which is linear
in the view column, :math:`s(x) = a\,x + b`, with

.. math::

    a = \frac{p}{\Delta}\Big(1 - \frac{D}{e_z}\Big), \qquad
    b = \frac{1}{\Delta}\Big[\big(L + \tfrac{p}{2}\big)\Big(1 - \frac{D}{e_z}\Big)
        + e_x \frac{D}{e_z} - x_0\Big].

The hardware loads :math:`s_0 = b` (``s`` at the first view pixel of the line) and
:math:`\delta s = a` at horizontal sync and adds :math:`\delta s` at every pixel clock. The vertical
eye position does not enter: the light field has horizontal parallax only.

* An eye on the capture line (:math:`e_z = D`) gives :math:`\delta s = 0`: it sees one view.
* An eye nearer the screen than the capture line (:math:`e_z < D`) gives :math:`\delta s < 0`;
  farther away, :math:`\delta s > 0`. Both are valid.
* As :math:`e_z \to 0`, :math:`|\delta s| \to \infty`: the eye depth is clamped to
  ``min_eye_z_m`` and the line flagged.

Fixed point
-----------
:class:`FixedPoint` describes the registers. ``s`` and ``ds`` are two's-complement integers
with ``frac_bits`` fraction bits (the same for both, so that ``s += ds`` is one integer add);
``s`` has ``s_int_bits`` integer bits and ``ds`` has ``ds_int_bits``. At each pixel the
interpolator fetches views ``floor(s)`` and ``floor(s) + 1`` and blends them with the top
``weight_bits`` bits of the fraction. The host clamps each line's coefficients so that ``s``
stays inside the register over the whole line: no overflow can occur (tested).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from renderer_sim._errors import RendererInputError
from renderer_sim.lightfield import LightFieldGeometry

__all__ = [
    "FLAG_EYE_BEHIND_SCREEN",
    "FLAG_EYE_TOO_NEAR",
    "FLAG_REGISTER_CLAMP",
    "FixedPoint",
    "eye_coefficients",
    "quantize_line",
    "s_of_x",
]

#: The eye was nearer the screen than ``min_eye_z_m`` and was clamped to it.
FLAG_EYE_TOO_NEAR = 1
#: The eye was at or behind the screen plane (z <= 0) and was clamped.
FLAG_EYE_BEHIND_SCREEN = 2
#: The line's ``s`` would have left the fixed-point register and was clamped.
FLAG_REGISTER_CLAMP = 4


def eye_coefficients(
    eye: np.ndarray, geometry: LightFieldGeometry, *, min_eye_z_m: float = 0.05
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Scanline coefficients ``s(x) = s0 + ds·x`` for eye positions (float64 reference).

    Parameters
    ----------
    eye : (..., 3) array_like, metres
        Eye positions in display coordinates.
    geometry : LightFieldGeometry
    min_eye_z_m : float
        Eyes nearer the screen are clamped to this depth (and flagged).

    Returns
    -------
    s0, ds : (...) ndarray of float64
        ``s`` at view column 0 and its step per column (see the module notes for the formula).
    flags : (...) ndarray of int64
        :data:`FLAG_EYE_TOO_NEAR`, :data:`FLAG_EYE_BEHIND_SCREEN`.
    """
    e = np.asarray(eye, dtype=np.float64)
    if e.shape[-1:] != (3,):
        raise RendererInputError(f"eye must have shape (..., 3), got {e.shape}")
    if not np.isfinite(e).all():
        raise RendererInputError("eye positions must be finite")
    if not min_eye_z_m > 0:
        raise RendererInputError(f"min_eye_z_m must be > 0, got {min_eye_z_m}")
    with np.errstate(under="ignore"):  # subnormal inputs are harmless
        return _eye_coefficients(e, geometry, min_eye_z_m)


def _eye_coefficients(e: np.ndarray, g: LightFieldGeometry, min_eye_z_m: float
                      ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    ex, ez = e[..., 0], e[..., 2]
    flags = np.where(ez <= 0, FLAG_EYE_BEHIND_SCREEN | FLAG_EYE_TOO_NEAR,
                     np.where(ez < min_eye_z_m, FLAG_EYE_TOO_NEAR, 0)).astype(np.int64)
    ez = np.maximum(ez, min_eye_z_m)
    k = 1.0 - g.capture_z_m / ez  # (1 - D / e_z)
    p, d = g.pixel_pitch_m, g.camera_spacing_m
    ds = (p / d) * k
    s0 = ((g.left_m + 0.5 * p) * k + ex * (g.capture_z_m / ez) - g.x0_m) / d
    return s0, ds, flags


def s_of_x(s0: np.ndarray, ds: np.ndarray, x: np.ndarray) -> np.ndarray:
    """``s0 + ds·x``, broadcasting (float reference)."""
    return np.asarray(s0) + np.asarray(ds) * np.asarray(x)


@dataclass(frozen=True)
class FixedPoint:
    """The interpolation unit's fixed-point format.

    Attributes
    ----------
    s_int_bits : int
        Integer bits of the ``s`` register (plus a sign bit): ``|s| < 2**s_int_bits``.
    frac_bits : int
        Fraction bits of ``s`` and ``ds``.
    ds_int_bits : int
        Integer bits of the ``ds`` register (plus a sign bit).
    weight_bits : int
        Bits of the blend weight taken from the top of the fraction.

    Notes
    -----
    The default, 10.16 for ``s`` (27 bits with sign), 4.16 for ``ds`` and an 8-bit blend
    weight, holds every line of the default 128-view, 512-pixel light field (a 0.3 m view,
    cameras 5 mm apart at 0.6 m) unclamped for eyes from 10 cm to any distance from the screen
    within ±0.3 m of its centre, and differs from the float64 reference by at most 1 grey
    level. Lines beyond that are clamped inside the register and flagged; they would show
    the outermost views anyway.
    """

    s_int_bits: int = 10
    frac_bits: int = 16
    ds_int_bits: int = 4
    weight_bits: int = 8

    def __post_init__(self) -> None:
        for name in ("s_int_bits", "frac_bits", "ds_int_bits", "weight_bits"):
            v = getattr(self, name)
            if not isinstance(v, int) or isinstance(v, bool) or v < 0:
                raise RendererInputError(f"FixedPoint.{name} must be a non-negative integer, got "
                                         f"{v!r}")
        if not 1 <= self.weight_bits <= self.frac_bits:
            raise RendererInputError(f"FixedPoint.weight_bits must be in [1, frac_bits="
                                     f"{self.frac_bits}], got {self.weight_bits}")
        if self.weight_bits > 15:
            raise RendererInputError("FixedPoint.weight_bits must be <= 15 (the blend uses 32-bit "
                                     "sums)")
        if self.s_int_bits + self.frac_bits > 40:
            raise RendererInputError("FixedPoint: s_int_bits + frac_bits must be <= 40")
        if self.ds_int_bits > self.s_int_bits:
            raise RendererInputError("FixedPoint.ds_int_bits must not exceed s_int_bits")

    @property
    def one(self) -> int:
        """The fixed-point value of 1.0."""
        return 1 << self.frac_bits

    @property
    def s_limit(self) -> int:
        """Largest magnitude the host lets ``s`` reach on a line: one unit inside the register."""
        return (1 << (self.s_int_bits + self.frac_bits)) - self.one

    @property
    def ds_limit(self) -> int:
        return (1 << (self.ds_int_bits + self.frac_bits)) - 1

    def to_float(self, v: np.ndarray) -> np.ndarray:
        return np.asarray(v, dtype=np.float64) / self.one


def quantize_line(
    s0: np.ndarray, ds: np.ndarray, width: int, fx: FixedPoint
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The host's conversion of line coefficients to the hardware's registers.

    ``s`` at the first and last view pixel are clamped to ``±fx.s_limit`` (so the running sum
    cannot overflow anywhere on the line, since it moves monotonically between them), ``ds`` is
    recomputed from the clamped ends if either moved and clamped to its own register, and
    both are rounded to the nearest fixed-point value.

    Returns
    -------
    s0_fx, ds_fx : ndarray of int64
    flags : ndarray of int64
        :data:`FLAG_REGISTER_CLAMP` where clamping changed the line.
    """
    with np.errstate(under="ignore"):
        return _quantize_line(np.asarray(s0, dtype=np.float64),
                              np.asarray(ds, dtype=np.float64), width, fx)


def _quantize_line(s0: np.ndarray, ds: np.ndarray, width: int, fx: FixedPoint
                   ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    one = float(fx.one)
    lim = fx.s_limit / one
    end = s0 + ds * (width - 1)
    s0c = np.clip(s0, -lim, lim)
    endc = np.clip(end, -lim, lim)
    moved = (s0c != s0) | (endc != end)
    dsc = np.where(moved, (endc - s0c) / max(width - 1, 1), ds)
    dlim = fx.ds_limit / one
    dmoved = np.abs(dsc) > dlim
    dsc = np.clip(dsc, -dlim, dlim)
    s0_fx = np.rint(s0c * one).astype(np.int64)
    ds_fx = np.rint(dsc * one).astype(np.int64)
    # Rounding ds can push the far end by up to (width - 1) / 2 LSB: the one-unit margin in
    # s_limit (2**frac_bits LSB) absorbs it for any width below 2**(frac_bits + 1).
    flags = np.where(moved | dmoved, FLAG_REGISTER_CLAMP, 0).astype(np.int64)
    return s0_fx, ds_fx, flags
