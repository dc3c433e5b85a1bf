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
"""

from __future__ import annotations

import math
from typing import Literal

import numpy as np
from scipy import special

__all__ = [
    "FUNCTIONS",
    "P_TWO_DOWN_ONE_UP",
    "PsychometricFunction",
    "inverse",
    "psychometric",
]

#: The convergence point of a 2-down-1-up staircase: p² = 1/2.
P_TWO_DOWN_ONE_UP = 2.0 ** -0.5
FUNCTIONS = ("weibull", "logistic", "normal")
Function = Literal["weibull", "logistic", "normal"]


def _check(function: str, threshold: float, slope: float, guess: float, lapse: float,
           p_threshold: float) -> float:
    if function not in FUNCTIONS:
        raise ValueError(f"function must be one of {', '.join(FUNCTIONS)}, got {function!r}")
    if not (math.isfinite(threshold) and math.isfinite(slope)) or slope <= 0:
        raise ValueError(f"slope must be finite and > 0, got {slope!r}")
    if function == "weibull" and not threshold > 0:
        raise ValueError(f"a Weibull threshold must be > 0, got {threshold!r}")
    if not 0 <= guess < 1:
        raise ValueError(f"guess must be in [0, 1), got {guess!r}")
    if not 0 <= lapse < 1 - guess:
        raise ValueError(f"lapse must be in [0, 1 - guess), got {lapse!r}")
    q = (p_threshold - guess) / (1 - guess - lapse)
    if not 0 < q < 1:
        raise ValueError(f"p_threshold {p_threshold!r} must lie strictly between the guess "
                         f"rate {guess} and 1 - lapse ({1 - lapse})")
    return q


def _alpha(function: str, threshold: float, slope: float, q: float) -> float:
    if function == "weibull":
        return threshold / (-math.log1p(-q)) ** (1.0 / slope)
    if function == "logistic":
        return threshold - math.log(q / (1 - q)) / slope
    return threshold - float(special.ndtri(q)) / slope


def _core(function: str, x: np.ndarray, alpha: float, slope: float) -> np.ndarray:
    with np.errstate(under="ignore", over="ignore"):
        if function == "weibull":
            xp = np.maximum(x, 0.0) / alpha
            return -np.expm1(-(xp**slope))
        if function == "logistic":
            return special.expit(slope * (x - alpha))
        return special.ndtr(slope * (x - alpha))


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
    q = _check(function, float(threshold), float(slope), guess, lapse, p_threshold)
    a = _alpha(function, float(threshold), float(slope), q)
    xa = np.asarray(x, dtype=np.float64)
    with np.errstate(under="ignore"):  # far tails: a subnormal probability is still right
        return guess + (1.0 - guess - lapse) * _core(function, xa, a, float(slope))


def inverse(
    p: np.ndarray | float,
    threshold: float,
    slope: float,
    *,
    function: Function = "weibull",
    guess: float = 0.5,
    lapse: float = 0.0,
    p_threshold: float = P_TWO_DOWN_ONE_UP,
) -> np.ndarray:
    """The stimulus at which the probability correct is ``p`` (NaN outside (γ, 1 - λ))."""
    q0 = _check(function, float(threshold), float(slope), guess, lapse, p_threshold)
    a = _alpha(function, float(threshold), float(slope), q0)
    pa = np.asarray(p, dtype=np.float64)
    q = (pa - guess) / (1.0 - guess - lapse)
    inside = (q > 0) & (q < 1)
    qc = np.where(inside, q, 0.5)
    if function == "weibull":
        x = a * (-np.log1p(-qc)) ** (1.0 / slope)
    elif function == "logistic":
        x = a + np.log(qc / (1 - qc)) / slope
    else:
        x = a + special.ndtri(qc) / slope
    return np.where(inside, x, np.nan)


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

    def _kw(self) -> dict:
        return {"function": self.function, "guess": self.guess, "lapse": self.lapse,
                "p_threshold": self.p_threshold}

    def __call__(self, x: np.ndarray | float) -> np.ndarray:
        return psychometric(x, self.threshold, self.slope, **self._kw())

    def inverse(self, p: np.ndarray | float) -> np.ndarray:
        return inverse(p, self.threshold, self.slope, **self._kw())

    def __repr__(self) -> str:
        return (f"PsychometricFunction({self.function}, threshold={self.threshold:g}, "
                f"slope={self.slope:g}, guess={self.guess:g}, lapse={self.lapse:g})")
