r"""Psychometric functions for 2AFC / 2IFC tasks, parameterised by threshold and slope.

One definition of each function serves the simulated observers and the threshold fits.

.. math::

    \psi(x) = \gamma + (1 - \gamma - \lambda)\,F(x; \alpha, \beta)

with guess rate :math:`\gamma` (0.5 for two intervals) and lapse rate :math:`\lambda`. The
functions are parameterised not by the location :math:`\alpha` but by the **threshold**
:math:`t`, the stimulus at which :math:`\psi(t) = p_t` (default :math:`p_t = 2^{-1/2}
\approx 0.7071`, the point a 2-down-1-up staircase converges on), and a slope :math:`\beta`.
With :math:`q = (p_t - \gamma)/(1 - \gamma - \lambda)` the core must reach :math:`F(t) = q`:

Weibull
    :math:`F = 1 - \exp(-(x/\alpha)^\beta)` for :math:`x \ge 0` (0 below), with
    :math:`\alpha = t / (-\ln(1 - q))^{1/\beta}`; :math:`\beta` is the shape (dimensionless).
Logistic
    :math:`F = 1 / (1 + e^{-\beta (x - \alpha)})`, :math:`\alpha = t - \ln(q/(1-q))/\beta`;
    :math:`\beta` in 1/ms.
Cumulative normal
    :math:`F = \Phi(\beta (x - \alpha))`, :math:`\alpha = t - \Phi^{-1}(q)/\beta`; :math:`\beta`
    is 1/σ in 1/ms.

All three are non-decreasing in :math:`x` and equal :math:`p_t` at :math:`x = t` exactly (to
rounding).

The links
---------
Each family is a location-scale family on an axis :math:`u(x)` (:func:`to_u`: :math:`\ln x`
for the Weibull, :math:`x` for the others), with a sigmoid :math:`G` (:func:`link`) and its
inverse (:func:`link_inverse`):

.. math::

    \psi(x) = \gamma + (1 - \gamma - \lambda)\,G\big(\beta\,(u(x) - u(t)) + G^{-1}(q)\big),

with :math:`G(z) = 1 - e^{-e^z}` (Weibull, the Gumbel distribution of :math:`\ln x`),
:math:`1/(1 + e^{-z})` (logistic) and :math:`\Phi(z)` (normal). This is the one definition
that :func:`psychometric`, :func:`inverse` and the fits (:mod:`protocols.fit`) use; the fits'
compiled core holds a numba copy of :math:`G` and :math:`G^{-1}`, tested against these.
"""

from __future__ import annotations

import math
from typing import Any, Literal

import numpy as np
from scipy import special

from protocols._errors import ProtocolInputError

__all__ = [
    "FUNCTIONS",
    "P_TWO_DOWN_ONE_UP",
    "PsychometricFunction",
    "check_function",
    "from_u",
    "inverse",
    "link",
    "link_inverse",
    "psychometric",
    "to_u",
]

#: The convergence point of a 2-down-1-up staircase: p² = 1/2.
P_TWO_DOWN_ONE_UP = 2.0 ** -0.5
FUNCTIONS = ("weibull", "logistic", "normal")
Function = Literal["weibull", "logistic", "normal"]


# --------------------------------------------------------------------------- the links
def to_u(function: str, x: np.ndarray | float) -> np.ndarray:
    """The axis the family shifts and scales on: ln x for the Weibull (-inf for x <= 0), x
    for the logistic and the normal."""
    xa = np.asarray(x, dtype=np.float64)
    if function != "weibull":
        return xa
    with np.errstate(divide="ignore"):
        return np.log(np.maximum(xa, 0.0))


def from_u(function: str, u: np.ndarray | float) -> np.ndarray:
    """The inverse of :func:`to_u`."""
    ua = np.asarray(u, dtype=np.float64)
    return np.exp(ua) if function == "weibull" else ua.copy()


def link(function: str, z: np.ndarray | float) -> np.ndarray:
    """G(z): 1 - exp(-e^z) (Weibull), the logistic, or Φ (normal)."""
    za = np.asarray(z, dtype=np.float64)
    with np.errstate(under="ignore", over="ignore"):
        if function == "weibull":
            return -np.expm1(-np.exp(za))
        if function == "logistic":
            return special.expit(za)
        return special.ndtr(za)


def link_inverse(function: str, q: np.ndarray | float) -> np.ndarray:
    """G⁻¹(q) for 0 < q < 1: ln(-ln(1 - q)) (Weibull), ln(q / (1 - q)), or Φ⁻¹(q)."""
    qa = np.asarray(q, dtype=np.float64)
    if function == "weibull":
        return np.log(-np.log1p(-qa))
    if function == "logistic":
        return np.log(qa / (1 - qa))
    return special.ndtri(qa)


# --------------------------------------------------------------------------- the functions
def check_function(function: str) -> None:
    """Refuse a name that is not one of :data:`FUNCTIONS` (with a ProtocolInputError)."""
    if function not in FUNCTIONS:
        raise ProtocolInputError(f"function must be one of {', '.join(FUNCTIONS)}, got "
                                 f"{function!r}")


def _check(function: str, threshold: float, slope: float, guess: float, lapse: float,
           p_threshold: float) -> float:
    check_function(function)
    if not (math.isfinite(threshold) and math.isfinite(slope)) or slope <= 0:
        raise ProtocolInputError(f"slope must be finite and > 0, got {slope!r}")
    if function == "weibull" and not threshold > 0:
        raise ProtocolInputError(f"a Weibull threshold must be > 0, got {threshold!r}")
    if not 0 <= guess < 1:
        raise ProtocolInputError(f"guess must be in [0, 1), got {guess!r}")
    if not 0 <= lapse < 1 - guess:
        raise ProtocolInputError(f"lapse must be in [0, 1 - guess), got {lapse!r}")
    q = (p_threshold - guess) / (1 - guess - lapse)
    if not 0 < q < 1:
        raise ProtocolInputError(f"p_threshold {p_threshold!r} must lie strictly between the "
                                 f"guess rate {guess} and 1 - lapse ({1 - lapse})")
    return q


def psychometric(
    x: np.ndarray | float,
    threshold: float,
    slope: float,
    *,
    function: Function = "weibull",
    guess: float = 0.5,
    lapse: float = 0.0,
    p_threshold: float = P_TWO_DOWN_ONE_UP,
) -> np.ndarray:
    """Probability correct at stimulus ``x`` (see the module notes for the formulas).

    Parameters
    ----------
    x : array_like
        Stimulus, e.g. latency in ms.
    threshold : float
        Stimulus at which the probability is ``p_threshold``.
    slope : float
        Slope parameter (Weibull shape; logistic and normal: per stimulus unit).
    function : {"weibull", "logistic", "normal"}
    guess, lapse : float
        Lower and upper asymptote offsets.
    p_threshold : float
        The performance level that defines the threshold (default 0.7071).

    Returns
    -------
    ndarray of float
    """
    t, b = float(threshold), float(slope)
    q = _check(function, t, b, guess, lapse, p_threshold)
    with np.errstate(under="ignore", over="ignore"):  # far tails: 0, 1 or subnormal, all right
        z = b * (to_u(function, x) - to_u(function, t)) + link_inverse(function, q)
        return guess + (1.0 - guess - lapse) * link(function, z)


def inverse(p: np.ndarray | float, threshold: float, slope: float, *,
            function: Function = "weibull", guess: float = 0.5, lapse: float = 0.0,
            p_threshold: float = P_TWO_DOWN_ONE_UP) -> np.ndarray:
    """The stimulus at which the probability correct is ``p`` (NaN outside (γ, 1 - λ))."""
    t, b = float(threshold), float(slope)
    q0 = _check(function, t, b, guess, lapse, p_threshold)
    q = (np.asarray(p, dtype=np.float64) - guess) / (1.0 - guess - lapse)
    inside = (q > 0) & (q < 1)
    shift = (link_inverse(function, np.where(inside, q, 0.5)) - link_inverse(function, q0)) / b
    return np.where(inside, from_u(function, to_u(function, t) + shift), np.nan)


class PsychometricFunction:
    """A psychometric function with fixed parameters, callable on stimuli.

    Parameters are those of :func:`psychometric`.
    """

    def __init__(self, threshold: float, slope: float, *, function: Function = "weibull",
                 guess: float = 0.5, lapse: float = 0.0,
                 p_threshold: float = P_TWO_DOWN_ONE_UP):
        _check(function, float(threshold), float(slope), guess, lapse, p_threshold)
        self.threshold = float(threshold)
        self.slope = float(slope)
        self.function = function
        self.guess = float(guess)
        self.lapse = float(lapse)
        self.p_threshold = float(p_threshold)

    def _kw(self) -> dict[str, Any]:
        return {"function": self.function, "guess": self.guess, "lapse": self.lapse,
                "p_threshold": self.p_threshold}

    def __call__(self, x: np.ndarray | float) -> np.ndarray:
        return psychometric(x, self.threshold, self.slope, **self._kw())

    def inverse(self, p: np.ndarray | float) -> np.ndarray:
        return inverse(p, self.threshold, self.slope, **self._kw())

    def __repr__(self) -> str:
        return (f"PsychometricFunction({self.function}, threshold={self.threshold:g}, "
                f"slope={self.slope:g}, guess={self.guess:g}, lapse={self.lapse:g})")
