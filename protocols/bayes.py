r"""Bayesian psychometric fits on a grid, with psignifit 4's priors, and overdispersion.

The model
---------
psignifit 4's (Schütt, Harmeling, Macke & Wichmann 2016), in its parameters: on the axis
:math:`u(x)` of :mod:`protocols.psychometric` (:math:`\ln x` for the Weibull, :math:`x`
otherwise),

.. math::

    \psi(x) = \gamma + (1 - \gamma - \lambda)\,G\!\left(\frac{u(x) - m}{w / C}
              + G^{-1}(0.5)\right), \qquad C = G^{-1}(0.95) - G^{-1}(0.05),

with the threshold :math:`m` (where the unscaled sigmoid is at 0.5), the width :math:`w`
(from 5 % to 95 % of it), the lapse rate :math:`\lambda` and the guess rate :math:`\gamma`
fixed (0.5 for 2AFC). The sigmoids :math:`G` are those of the ML fits: the cumulative normal
(psignifit's ``"norm"``), the logistic, and for the Weibull the Gumbel distribution of
:math:`\ln x` (psignifit's ``"weibull"`` given log stimuli, as its documentation says). The
threshold at a proportion correct :math:`p` is
:math:`u_p = m + (w/C)\,(G^{-1}(q_p) - G^{-1}(0.5))`, :math:`q_p = (p - \gamma)/(1 - \gamma
- \lambda)`.

Overdispersion
--------------
With ``overdispersion=True`` (psignifit's default) the number correct at each level is
beta-binomial: the probability of each block is drawn from a beta distribution of mean
:math:`\psi` and variance :math:`\eta^2 \psi (1 - \psi)`, so

.. math::

    \ln L = \sum_j \ln B(k_j + \psi_j \nu, n_j - k_j + (1 - \psi_j)\nu) - \ln B(\psi_j \nu,
            (1 - \psi_j)\nu), \qquad \nu = 1/\eta^2 - 1,

which is the binomial likelihood at :math:`\eta = 0` and widens the posterior when the data
vary more than a binomial would (blocks, learning, attention). ``overdispersion=False``
fixes :math:`\eta = 0`.

Priors (psignifit 4's defaults, on the stimulus range :math:`[r_0, r_1]` in :math:`u`, its
spread :math:`s = r_1 - r_0`)
----------------------------------------------------------------------------------------------
- :math:`m`: uniform on the range, with cosine flanks falling to 0 half a spread outside it;
- :math:`w`: uniform from :math:`2 w_{min}` to :math:`s`, with a cosine rise from
  :math:`w_{min} = s/100` and a cosine fall to :math:`3s`;
- :math:`\lambda`: Beta(1, 10) on [0, 0.5];
- :math:`\eta`: Beta(1, 10) on [0, 1).

The posterior
-------------
As psignifit computes it: on a coarse grid over the prior's support (:math:`\eta`,
:math:`\lambda`, :math:`m`, :math:`w`: 20, 10, 30, 40 steps), whose cells of posterior mass
at least :math:`10^{-5}` set the bounds of a fine grid (20, 20, 40, 40 steps), on which the
mass is the posterior times the trapezoid weights. The MAP estimate is found from the fine
grid's best point with the Nelder-Mead simplex (the same objective). The log-likelihood of a
whole grid is one compiled loop (numba); the beta-binomial terms are products of the rising
factorials :math:`\prod_{i<k}(a + i)`, one logarithm per level, so a participant's fit takes
a few tens of milliseconds.

Estimates and intervals
-----------------------
:meth:`BayesFit.threshold` gives the MAP threshold at ``p`` (psignifit's
``threshold(p)``), or the posterior median (``estimate="median"``) or mean.
:meth:`BayesFit.ci` gives psignifit's credible interval (``method="psignifit"``: the
threshold at the lower and the upper ends of the marginal 95 % percentile intervals of
:math:`m`, :math:`w` and :math:`\lambda`) or the equal-tailed interval of the posterior of the
threshold at ``p`` itself (``method="quantile"``), both read off the fine grid.

``tests/data/psignifit_fits.json`` (``scripts/psignifit_reference.py``) holds psignifit 4.3's
thresholds and intervals of 40 staircase datasets; ``tests/test_bayes.py`` and
``latency-lab bench --only analysis.psignifit`` check that both agree within 1 ms.

Reference: Schütt, H. H., Harmeling, S., Macke, J. H. & Wichmann, F. A. (2016). Painfree and
accurate Bayesian estimation of psychometric functions for (potentially) overdispersed data.
*Vision Research* 122, 105-123.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import Literal

import numpy as np
from numba import njit
from scipy import optimize

from protocols._errors import ProtocolInputError
from protocols._fitcore import CODES, link_values
from protocols._fitcore import link_inverse as _nb_link_inverse
from protocols.fit import MIN_TRIALS, _pool, fit_data
from protocols.psychometric import (
    P_TWO_DOWN_ONE_UP,
    Function,
    check_function,
    from_u,
    link_inverse,
    to_u,
)

__all__ = ["COARSE_STEPS", "FINE_STEPS", "BayesFit", "fit_bayes"]

#: Grid steps (eta, lambda, threshold, width): psignifit 4's for nAFC experiments.
COARSE_STEPS = (20, 10, 30, 40)
FINE_STEPS = (20, 20, 40, 40)
#: Cells of the coarse grid with at least this posterior mass bound the fine grid.
MAX_BOUND_VALUE = 1e-5
#: Width alpha: the width runs from G = alpha to G = 1 - alpha.
WIDTH_ALPHA = 0.05
#: The prior of the lapse rate and of eta: Beta(1, BETA_PRIOR).
BETA_PRIOR = 10.0
#: The bounds of the lapse rate and of eta (psignifit's).
LAPSE_BOUNDS = (0.0, 0.5)
ETA_BOUNDS = (0.0, 1.0 - 1e-10)
#: Rising factorials of blocks larger than this use lgamma instead of a product.
_PRODUCT_MAX = 48
_NAMES = ("eta", "lambda", "threshold", "width")


# --------------------------------------------------------------------------- compiled core
@njit(cache=True)
def _nu(eta):
    """The beta-binomial concentration 1/eta^2 - 1 (inf: binomial, at eta^2 <= 1e-9)."""
    e2 = eta * eta
    return np.inf if e2 <= 1e-9 else 1.0 / e2 - 1.0


@njit(cache=True, fastmath=True)
def _rising(prod, a, step, count, ne):
    """prod[e] *= a[e] (a[e] + step[e]) ... (a[e] + (count - 1) step[e]), for every e (the
    inner loop over e is what the compiler vectorises)."""
    for i in range(count):
        fi = float(i)
        for e in range(ne):
            prod[e] *= a[e] + fi * step[e]


@njit(cache=True)
def _loglik_grid(code, u, n, k, guess, etas, lams, ms, ws, cw, g05, out):
    """The log-likelihood on the grid (eta, lambda, m, w), into ``out`` (psignifit's: the
    binomial coefficients left out)."""
    nl = u.shape[0]
    ne = etas.shape[0]
    nus = np.empty(ne)
    # The rising factorials are products of factors (a + i) / s, s = max(nu, 1): each at
    # most n + 1, and the s^n of the numerator and of the denominator cancel.
    inv = np.empty(ne)
    denom = np.zeros(ne)
    for e in range(ne):
        nus[e] = _nu(etas[e])
        inv[e] = 1.0 / max(nus[e], 1.0) if nus[e] < np.inf else 0.0
        if nus[e] < np.inf:
            for j in range(nl):
                if n[j] > _PRODUCT_MAX:
                    denom[e] += math.lgamma(n[j] + nus[e]) - math.lgamma(nus[e])
                else:
                    pr = 1.0
                    for i in range(n[j]):
                        pr *= (nus[e] + i) * inv[e]
                    denom[e] += math.log(pr)
    psi = np.empty(nl)
    qsi = np.empty(nl)
    prod = np.empty(ne)
    acc = np.empty(ne)
    av = np.empty(ne)
    bv = np.empty(ne)
    for il in range(lams.shape[0]):
        lam = lams[il]
        sp = 1.0 - guess - lam
        for im in range(ms.shape[0]):
            for iw in range(ws.shape[0]):
                sc = ws[iw] / cw
                loc = ms[im] - sc * g05
                lb = 0.0
                for j in range(nl):
                    if u[j] == -np.inf:
                        p = guess
                        q = 1.0 - guess
                    else:
                        g, h, _ = link_values(code, (u[j] - loc) / sc)
                        p = guess + sp * g
                        q = sp * h + lam
                    p = max(p, 1e-300)
                    q = max(q, 1e-300)
                    psi[j] = p
                    qsi[j] = q
                    if k[j] > 0:
                        lb += k[j] * math.log(p)
                    if n[j] > k[j]:
                        lb += (n[j] - k[j]) * math.log(q)
                for e in range(ne):
                    prod[e] = 1.0
                    acc[e] = 0.0
                for j in range(nl):
                    kj = k[j]
                    fj = n[j] - kj
                    if n[j] > _PRODUCT_MAX:
                        for e in range(ne):
                            if nus[e] < np.inf:
                                a = psi[j] * nus[e]
                                b = qsi[j] * nus[e]
                                acc[e] += (math.lgamma(kj + a) - math.lgamma(a)
                                           + math.lgamma(fj + b) - math.lgamma(b))
                        continue
                    for e in range(ne):
                        av[e] = psi[j] * nus[e] * inv[e]
                        bv[e] = qsi[j] * nus[e] * inv[e]
                    _rising(prod, av, inv, kj, ne)
                    _rising(prod, bv, inv, fj, ne)
                    for e in range(ne):
                        if prod[e] > 1e200 or prod[e] < 1e-200:
                            acc[e] += math.log(prod[e])
                            prod[e] = 1.0
                for e in range(ne):
                    if nus[e] == np.inf:
                        out[e, il, im, iw] = lb
                    else:
                        out[e, il, im, iw] = acc[e] + math.log(prod[e]) - denom[e]


@njit(cache=True)
def _log_prior_point(eta, lam, m, w, r0, r1):
    """The log prior at one point (the priors of the module notes, unnormalised)."""
    sp = r1 - r0
    if r0 < m < r1:
        pm = 1.0
    elif r0 - sp / 2 <= m <= r0:
        pm = (1 + math.cos(2 * math.pi * (r0 - m) / sp)) / 2
    elif r1 <= m <= r1 + sp / 2:
        pm = (1 + math.cos(2 * math.pi * (m - r1) / sp)) / 2
    else:
        return -np.inf
    wmin = sp / 100.0
    if 2 * wmin < w < sp:
        pw = 1.0
    elif wmin <= w <= 2 * wmin:
        pw = (1 - math.cos(math.pi * (w - wmin) / wmin)) / 2
    elif sp <= w <= 3 * sp:
        pw = (1 + math.cos(math.pi / 2 * (w - sp) / sp)) / 2
    else:
        return -np.inf
    if not (0.0 <= lam <= 1.0 and 0.0 <= eta <= 1.0) or pm <= 0.0 or pw <= 0.0:
        return -np.inf
    b = BETA_PRIOR
    return (math.log(pm) + math.log(pw) + math.log(b) + (b - 1) * math.log1p(-lam)
            + math.log(b) + (b - 1) * math.log1p(-eta)
            if lam < 1.0 and eta < 1.0 else -np.inf)


@njit(cache=True)
def _log_post_point(code, u, n, k, guess, eta, lam, m, w, cw, g05, r0, r1):
    lp = _log_prior_point(eta, lam, m, w, r0, r1)
    if lp == -np.inf or 1.0 - guess - lam <= 0.0:
        return -np.inf
    out = np.empty((1, 1, 1, 1))
    _loglik_grid(code, u, n, k, guess, np.array([eta]), np.array([lam]), np.array([m]),
                 np.array([w]), cw, g05, out)
    return out[0, 0, 0, 0] + lp


@njit(cache=True)
def _thresholds(code, p, guess, lams, ms, ws, cw, g05, lo, hi, out):
    """The threshold (in u) at proportion correct ``p`` on the grid (lambda, m, w), clipped
    to [lo, hi] (hi where the function never reaches p)."""
    for il in range(lams.shape[0]):
        top = 1.0 - guess - lams[il]
        q = (p - guess) / top if top > 0.0 else np.inf
        for im in range(ms.shape[0]):
            for iw in range(ws.shape[0]):
                if not 0.0 < q < 1.0:
                    out[il, im, iw] = hi if q >= 1.0 else lo
                    continue
                t = ms[im] + ws[iw] / cw * (_nb_link_inverse(code, q) - g05)
                out[il, im, iw] = min(max(t, lo), hi)


# --------------------------------------------------------------------------- priors
def _threshold_prior(x: np.ndarray, r0: float, r1: float) -> np.ndarray:
    sp = r1 - r0
    p = np.zeros_like(x)
    p[(r0 < x) & (x < r1)] = 1.0
    left = ((r0 - sp / 2) <= x) & (x <= r0)
    p[left] = (1 + np.cos(2 * np.pi * (r0 - x[left]) / sp)) / 2
    right = (r1 <= x) & (x <= (r1 + sp / 2))
    p[right] = (1 + np.cos(2 * np.pi * (x[right] - r1) / sp)) / 2
    return p


def _width_prior(y: np.ndarray, wmin: float, wmax: float) -> np.ndarray:
    p = np.zeros_like(y)
    p[((2 * wmin) < y) & (y < wmax)] = 1.0
    left = (wmin <= y) & (y <= (2 * wmin))
    p[left] = (1 - np.cos(np.pi * (y[left] - wmin) / wmin)) / 2
    right = (wmax <= y) & (y <= (3 * wmax))
    p[right] = (1 + np.cos(np.pi / 2 * (y[right] - wmax) / wmax)) / 2
    return p


def _beta_prior(x: np.ndarray) -> np.ndarray:
    x = np.asarray(x, dtype=np.float64)
    inside = (x >= 0) & (x <= 1)
    return np.where(inside, BETA_PRIOR * np.clip(1 - x, 0, 1) ** (BETA_PRIOR - 1), 0.0)


@dataclass(frozen=True)
class _Model:
    code: int
    u: np.ndarray
    n: np.ndarray
    k: np.ndarray
    guess: float
    r0: float
    r1: float
    cw: float
    g05: float

    def log_prior(self, etas: np.ndarray, lams: np.ndarray, ms: np.ndarray,
                  ws: np.ndarray) -> tuple[np.ndarray, ...]:
        sp = self.r1 - self.r0
        with np.errstate(divide="ignore"):
            return (np.log(_beta_prior(etas)), np.log(_beta_prior(lams)),
                    np.log(_threshold_prior(ms, self.r0, self.r1)),
                    np.log(_width_prior(ws, sp / 100.0, sp)))

    def log_posterior(self, grid: tuple[np.ndarray, ...]) -> np.ndarray:
        etas, lams, ms, ws = grid
        out = np.empty((etas.size, lams.size, ms.size, ws.size))
        _loglik_grid(self.code, self.u, self.n, self.k, self.guess, etas, lams, ms, ws,
                     self.cw, self.g05, out)
        pe, pl, pm, pw = self.log_prior(etas, lams, ms, ws)
        out += (pe[:, None, None, None] + pl[None, :, None, None] + pm[None, None, :, None]
                + pw[None, None, None, :])
        return out

    def point(self, theta: Sequence[float] | np.ndarray) -> float:
        """The log posterior at one point (eta, lambda, m, w)."""
        eta, lam, m, w = (float(v) for v in theta)
        return float(_log_post_point(self.code, self.u, self.n, self.k, self.guess, eta, lam,
                                     m, w, self.cw, self.g05, self.r0, self.r1))


def _weights(grid: tuple[np.ndarray, ...]) -> np.ndarray:
    """psignifit's trapezoid weights of the grid cells (1 on a fixed axis)."""
    w = np.ones(1)
    for steps in grid:
        if steps.size <= 1:
            d = np.ones(1)
        else:
            d = np.empty(steps.size)
            d[1:] = np.diff(steps)
            d[0] = d[1] / 2
            d[-1] = d[-1] / 2
        w = np.multiply.outer(w, d)
    return w.reshape([g.size for g in grid])


def _mass(model: _Model, grid: tuple[np.ndarray, ...]) -> tuple[np.ndarray, tuple[int, ...]]:
    lp = model.log_posterior(grid)
    i_max = np.unravel_index(int(np.argmax(lp)), lp.shape)
    if not np.isfinite(lp[i_max]):
        raise ProtocolInputError("the posterior is zero on the whole grid (bad stimulus range?)")
    with np.errstate(under="ignore"):  # cells of negligible mass: 0
        m = np.exp(lp - lp[i_max]) * _weights(grid)
        m /= m.sum()
    return m, tuple(int(i) for i in i_max)


def _linspace(lo: float, hi: float, steps: int) -> np.ndarray:
    return np.array([lo]) if np.isclose(lo, hi) else np.linspace(lo, hi, steps)


# --------------------------------------------------------------------------- the result
@dataclass
class BayesFit:
    """A Bayesian fit on a grid (see :mod:`protocols.bayes`).

    Attributes
    ----------
    function, guess, p_threshold
        The model; the threshold is reported at ``p_threshold`` by default.
    params : dict
        The MAP estimate: ``threshold`` (at ``p_threshold``, in ms), ``slope`` (the slope of
        :func:`protocols.psychometric.psychometric`), ``lapse``, ``guess``, ``eta`` and
        psignifit's ``m`` and ``width`` (on the u axis).
    grid : dict of ndarray
        The fine grid's values of ``eta``, ``lambda``, ``threshold`` (m) and ``width``.
    mass : ndarray
        The posterior mass on the fine grid, shape (eta, lambda, m, width), summing to 1.
    overdispersion : bool
    levels, n_trials, n_correct : ndarray
    flags : tuple of str
    stimulus_range : (float, float)
        In ms (for the Weibull, of positive stimuli).
    """

    function: Function
    guess: float
    p_threshold: float
    params: dict[str, float]
    grid: dict[str, np.ndarray]
    mass: np.ndarray
    overdispersion: bool
    levels: np.ndarray
    n_trials: np.ndarray
    n_correct: np.ndarray
    flags: tuple[str, ...]
    stimulus_range: tuple[float, float]
    _model: _Model = field(repr=False)
    _cache: dict[float, tuple[np.ndarray, np.ndarray]] = field(default_factory=dict,
                                                              repr=False)

    @property
    def flag(self) -> str:
        return "; ".join(self.flags)

    @property
    def n(self) -> int:
        return int(self.n_trials.sum())

    @property
    def method(self) -> str:
        return "bayes"

    def _u_bounds(self) -> tuple[float, float]:
        m = self.grid["threshold"]
        sp = self._model.r1 - self._model.r0
        return float(min(m[0], self._model.r0 - sp / 2)), float(max(m[-1],
                                                                   self._model.r1 + sp / 2))

    def _clip_ms(self, u: np.ndarray | float) -> np.ndarray:
        lo, hi = self.stimulus_range
        with np.errstate(over="ignore"):
            return np.clip(from_u(self.function, u), lo, hi)

    def _check_p(self, p: float | None) -> float:
        p = self.p_threshold if p is None else float(p)
        if not self.guess < p < 1.0:
            raise ProtocolInputError(f"p must lie strictly between the guess rate {self.guess} "
                                     f"and 1, got {p!r}")
        return p

    def _u_at(self, p: float, m: float, w: float, lam: float) -> float:
        top = 1.0 - self.guess - lam
        q = (p - self.guess) / top if top > 0.0 else math.inf
        lo, hi = self._u_bounds()
        if not 0.0 < q < 1.0:
            return hi if q >= 1.0 else lo
        t = m + w / self._model.cw * (float(link_inverse(self.function, q)) - self._model.g05)
        return min(max(t, lo), hi)

    def _posterior_of_threshold(self, p: float) -> tuple[np.ndarray, np.ndarray]:
        """The threshold at ``p`` (u) on the (lambda, m, w) grid, sorted, and its mass."""
        if p not in self._cache:
            g = self.grid
            t = np.empty((g["lambda"].size, g["threshold"].size, g["width"].size))
            lo, hi = self._u_bounds()
            _thresholds(self._model.code, p, self.guess, g["lambda"], g["threshold"],
                        g["width"], self._model.cw, self._model.g05, lo, hi, t)
            w = self.mass.sum(axis=0).ravel()
            order = np.argsort(t.ravel(), kind="stable")
            self._cache[p] = (t.ravel()[order], w[order])
        return self._cache[p]

    def threshold(self, p: float | None = None, *,
                  estimate: Literal["map", "median", "mean"] = "map") -> float:
        """The threshold in ms at proportion correct ``p`` (default ``p_threshold``).

        ``"map"``: of the MAP parameters (psignifit's ``threshold(p)``); ``"median"`` and
        ``"mean"``: of the posterior of the threshold at ``p`` (on the fine grid). Clipped
        to the stimulus range.
        """
        p = self._check_p(p)
        if estimate == "map":
            pr = self.params
            return float(self._clip_ms(self._u_at(p, pr["m"], pr["width"], pr["lapse"])))
        t, w = self._posterior_of_threshold(p)
        if estimate == "median":
            return float(self._clip_ms(_quantiles(t, w, [0.5])[0]))
        if estimate == "mean":
            with np.errstate(under="ignore"):
                return float(np.sum(self._clip_ms(t) * w))
        raise ProtocolInputError(f"estimate must be 'map', 'median' or 'mean', got {estimate!r}")

    def marginal(self, name: str) -> tuple[np.ndarray, np.ndarray]:
        """The fine grid's values of a parameter (``eta``, ``lambda``, ``threshold`` (m),
        ``width``) and its marginal posterior mass."""
        if name not in _NAMES:
            raise ProtocolInputError(f"name must be one of {', '.join(_NAMES)}, got {name!r}")
        ax = _NAMES.index(name)
        return self.grid[name], self.mass.sum(axis=tuple(i for i in range(4) if i != ax))

    def parameter_ci(self, name: str, level: float = 0.95) -> tuple[float, float]:
        """psignifit's percentile interval of one parameter: the marginal's cumulative mass
        at the grid points, interpolated."""
        values, mass = self.marginal(name)
        if values.size == 1:
            return float(values[0]), float(values[0])
        a = 1.0 - level
        lo, hi = np.interp([a / 2, 1 - a / 2], np.cumsum(mass), values)
        return float(lo), float(hi)

    def ci(self, p: float | None = None, level: float = 0.95, *,
           method: Literal["psignifit", "quantile"] = "psignifit") -> tuple[float, float]:
        """The credible interval of the threshold at ``p``, in ms.

        ``"psignifit"``: psignifit 4's (``Result.threshold(p, return_ci=True)``): the
        threshold at the lower ends of the percentile intervals of m, width and lambda, and
        at their upper ends. ``"quantile"``: the equal-tailed interval of the posterior of
        the threshold at ``p`` itself. Both are inside the stimulus range.
        """
        if not 0 < level < 1:
            raise ProtocolInputError(f"level must be in (0, 1), got {level!r}")
        p = self._check_p(p)
        if method == "psignifit":
            m = self.parameter_ci("threshold", level)
            w = self.parameter_ci("width", level)
            lam = self.parameter_ci("lambda", level)
            ends = [self._u_at(p, m[i], w[i], lam[i]) for i in (0, 1)]
        elif method == "quantile":
            t, wt = self._posterior_of_threshold(p)
            ends = list(_quantiles(t, wt, [(1 - level) / 2, (1 + level) / 2]))
        else:
            raise ProtocolInputError(f"method must be 'psignifit' or 'quantile', got "
                                     f"{method!r}")
        lo, hi = (float(v) for v in self._clip_ms(np.array(ends)))
        return min(lo, hi), max(lo, hi)

    def __repr__(self) -> str:
        p = self.params
        return (f"BayesFit({self.function}, threshold={p['threshold']:.4g}, "
                f"slope={p['slope']:.4g}, lapse={p['lapse']:.3g}, eta={p['eta']:.3g}, "
                f"n={self.n}" + (f", flags={self.flag!r})" if self.flags else ")"))


def _quantiles(t: np.ndarray, w: np.ndarray, qs: Sequence[float]) -> np.ndarray:
    """Quantiles of a discrete distribution (values ``t`` sorted, masses ``w``): the value
    where the cumulative mass, at the middle of each point's mass, reaches q (interpolated)."""
    with np.errstate(under="ignore"):
        c = np.cumsum(w)
        c = (c - 0.5 * w) / c[-1]
    return np.interp(np.asarray(qs, dtype=np.float64), c, t)


# --------------------------------------------------------------------------- the fit
def fit_bayes(
    levels_ms: Sequence[float] | np.ndarray,
    correct: Sequence[float] | np.ndarray,
    *,
    function: Function = "weibull",
    guess: float = 0.5,
    p_threshold: float = P_TWO_DOWN_ONE_UP,
    stimulus_range: tuple[float, float] | None = None,
    n_trials: Sequence[int] | np.ndarray | None = None,
    overdispersion: bool = True,
    min_trials: int = MIN_TRIALS,
) -> BayesFit:
    r"""Bayesian fit of a psychometric function to 2AFC data, with psignifit 4's priors.

    Parameters
    ----------
    levels_ms, correct, n_trials
        Trials (1/0 per trial) or counts per row (with ``n_trials``), as for
        :func:`protocols.fit.fit_psychometric`.
    function : {"weibull", "logistic", "normal"}
        The Weibull is fitted as psignifit's ``"weibull"`` on log stimuli (levels <= 0 carry
        no information under it and are left out).
    guess : float
        The fixed guess rate (0.5 for 2AFC).
    p_threshold : float
        The default proportion correct of :meth:`BayesFit.threshold` and :meth:`BayesFit.ci`.
    stimulus_range : (float, float), optional
        The range that sets the priors (psignifit's ``stimulus_range``); default the range
        of the levels. For the Weibull its lower end is at least 1/200 of the upper.
    overdispersion : bool
        Fit psignifit's overdispersion eta (beta-binomial; the default, as psignifit does)
        or fix it at 0 (binomial).
    min_trials : int
        Fewer trials are flagged.

    Returns
    -------
    BayesFit
        ``threshold(p, estimate=...)``, ``ci(p, level, method=...)``, the posterior mass on
        the grid and the MAP ``params``.

    Raises
    ------
    ProtocolInputError
        For inputs that are not data (as :func:`~protocols.fit.fit_psychometric`).
    """
    check_function(function)
    x, y, nt = fit_data(levels_ms, correct, n_trials)
    if not 0 <= guess < 1:
        raise ProtocolInputError(f"guess must be in [0, 1), got {guess!r}")
    if not guess < p_threshold < 1:
        raise ProtocolInputError(f"p_threshold {p_threshold!r} must lie strictly between the "
                                 f"guess rate {guess} and 1")
    lv, nn, kk = _pool(x, y, nt)
    if function == "weibull":
        if (lv < 0).any():
            raise ProtocolInputError("a Weibull fit needs levels >= 0")
        keep = (nn > 0) & (lv > 0)
    else:
        keep = nn > 0
    lv, nn, kk = lv[keep], nn[keep], kk[keep]
    if stimulus_range is None:
        if lv.size == 0:
            raise ProtocolInputError("no trials to fit, and no stimulus_range to set the priors")
        lo, hi = float(lv.min()), float(lv.max())
    else:
        lo, hi = (float(v) for v in stimulus_range)
        if not (math.isfinite(lo) and math.isfinite(hi)) or lo >= hi:
            raise ProtocolInputError(f"stimulus_range must be two finite numbers, low < high, "
                                     f"got {stimulus_range!r}")
    if function == "weibull":
        if hi <= 0:
            raise ProtocolInputError("a Weibull fit needs positive stimuli (the range's top is "
                                     "<= 0)")
        lo = max(lo, hi / 200.0)
    if hi == lo:  # one level and no range: widen around it
        span = abs(lo) if lo != 0 else 1.0
        lo, hi = (lo / 2 if function == "weibull" else lo - span), hi + span
    r0, r1 = float(to_u(function, lo)), float(to_u(function, hi))
    code = CODES[function]
    cw = float(link_inverse(function, 1 - WIDTH_ALPHA) - link_inverse(function, WIDTH_ALPHA))
    model = _Model(code, np.ascontiguousarray(to_u(function, lv)), nn.astype(np.int64),
                   kk.astype(np.int64), float(guess), r0, r1, cw,
                   float(link_inverse(function, 0.5)))
    sp = r1 - r0
    bounds = [ETA_BOUNDS if overdispersion else (0.0, 0.0), LAPSE_BOUNDS,
              (r0 - sp / 2, r1 + sp / 2), (sp / 100.0, 3 * sp)]
    coarse = tuple(_linspace(b[0], b[1], s) for b, s in zip(bounds, COARSE_STEPS, strict=True))
    mass, _ = _mass(model, coarse)
    idx = np.nonzero(mass >= MAX_BOUND_VALUE)
    tight = []
    for ax, values in enumerate(coarse):
        left, right = 0, values.size - 1
        if idx[ax].size:
            left = max(left, int(idx[ax].min()) - 1)
            right = min(int(idx[ax].max()) + 1, right)
        tight.append((float(values[left]), float(values[right])))
    fine = tuple(_linspace(b[0], b[1], s) for b, s in zip(tight, FINE_STEPS, strict=True))
    mass, i_max = _mass(model, fine)
    start = np.array([fine[a][i_max[a]] for a in range(4)])
    free = [a for a in range(4) if fine[a].size > 1]
    theta = start.copy()

    def objective(v: np.ndarray) -> float:
        th = theta.copy()
        th[free] = v
        f = -model.point(th)
        return f if math.isfinite(f) else math.inf

    if free:
        best = optimize.fmin(objective, start[free], disp=False)
        theta[free] = best
    eta, lam, m, w = (float(v) for v in theta)
    lam = min(max(lam, 0.0), 1.0 - guess - 1e-9)

    grid = dict(zip(_NAMES, fine, strict=True))
    flags: list[str] = []
    ntot = int(nn.sum())
    if ntot < min_trials:
        flags.append(f"too few trials: {ntot} < {min_trials}")
    if lv.size == 1:
        flags.append("single level: the threshold and slope are not identified")
    if ntot and kk.sum() == ntot:
        flags.append("all correct: the threshold is below the levels tested")
    elif ntot and kk.sum() == 0:
        flags.append("all wrong: the threshold is above the levels tested")
    fit = BayesFit(function, float(guess), float(p_threshold), {}, grid, mass,
                   bool(overdispersion), lv, nn, kk, (), (float(lo), float(hi)), model)
    q = (p_threshold - guess) / (1.0 - guess - lam)
    slope = float(cw / w) if 0 < q < 1 else math.nan
    fit.params = {"threshold": math.nan, "slope": slope, "lapse": lam, "guess": float(guess),
                  "eta": abs(eta), "m": m, "width": w}
    fit.params["threshold"] = fit.threshold()
    lo_ci, hi_ci = fit.ci()
    if lo_ci <= lo * (1 + 1e-9) or hi_ci >= hi * (1 - 1e-9):
        flags.append("the credible interval reaches the stimulus range")
    fit.flags = tuple(flags)
    return fit
