r"""Maximum-likelihood psychometric fits, bootstrap confidence intervals and goodness of fit.

The model
---------
The functions of :mod:`protocols.psychometric`, written in one form,

.. math::

    \psi(x) = \gamma + (1 - \gamma - \lambda)\,G(z), \qquad
    z = \beta\,(u(x) - u(t)) + G^{-1}(q_\lambda), \qquad
    q_\lambda = \frac{p_t - \gamma}{1 - \gamma - \lambda},

so that :math:`\psi(t) = p_t` exactly. For the logistic and the cumulative normal
:math:`u(x) = x` and :math:`G` is the logistic or :math:`\Phi`; for the Weibull
:math:`u(x) = \ln x` and :math:`G(z) = 1 - e^{-e^z}` (the Gumbel distribution of
:math:`\ln x`), which is :math:`1 - \exp(-(x/\alpha)^\beta)`. The fitted parameters are the
threshold :math:`t`, the slope :math:`\beta` and the lapse rate :math:`\lambda`, with the guess
rate :math:`\gamma` fixed (0.5 for 2IFC).

The fit
-------
Trials are pooled by level into :math:`n_j` trials with :math:`k_j` correct, and the
negative log-likelihood

.. math::

    -\ell(\theta) = -\sum_j k_j \ln \psi_j + (n_j - k_j) \ln (1 - \psi_j)

is minimised over :math:`\theta = (u(t), \ln\beta, \lambda)` inside a box: the threshold within
the stimulus range, the slope within bounds set by that range, and the lapse rate in
``lapse`` (by default free in [0, 0.06]; a number fixes it). The optimiser is Fisher scoring
with Levenberg-Marquardt damping and an active set for the bounds, compiled with numba, started
from the best point of a coarse grid. The bounds make every estimate finite: data that never
constrain the threshold (all correct, all wrong, one level) give the bound it ran into, and a
flag that says so.

Bootstrap
---------
``"parametric"``: :math:`k^*_j \sim \mathrm{Binomial}(n_j, \hat\psi_j)` at the tested levels.
``"nonparametric"``: trials resampled with replacement. Each sample is refitted (warm-started
from the estimate), all of them in one compiled loop. Confidence intervals are percentile
intervals of the refitted thresholds. By default the parametric interval is *expanded* over
the slope's uncertainty (Wichmann & Hill 2001b; see
:meth:`PsychometricFit.expanded_bootstrap`): staircases place few trials where the slope shows,
and an interval simulated from one estimated slope alone is too narrow when that slope is too
steep. The goodness of fit is the deviance

.. math::

    D = 2 \sum_j k_j \ln\frac{k_j}{n_j \hat\psi_j}
          + (n_j - k_j)\ln\frac{n_j - k_j}{n_j(1-\hat\psi_j)},

with the p-value of Wichmann & Hill (2001): the share of parametric bootstrap deviances
(each of a refitted sample) at least as large as the observed one.

References: Wichmann, F. A. & Hill, N. J. (2001). The psychometric function: I. Fitting,
sampling, and goodness of fit; II. Bootstrap-based confidence intervals and sampling.
*Perception & Psychophysics* 63, 1293-1313 and 1314-1329.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import Literal

import numpy as np
from numba import njit
from scipy import special

from protocols.psychometric import FUNCTIONS, P_TWO_DOWN_ONE_UP, psychometric

__all__ = [
    "DEFAULT_LAPSE",
    "EXPANSION_QUANTILE",
    "Bootstrap",
    "PsychometricFit",
    "fit_psychometric",
]

#: The default lapse rate: free in [0, 0.06] (Wichmann & Hill 2001).
DEFAULT_LAPSE = (0.0, 0.06)
#: Fewer trials than this are flagged as too few for a reliable fit.
MIN_TRIALS = 20
_CODES = {"logistic": 0, "normal": 1, "weibull": 2}
#: Slope bounds. Weibull: the dimensionless shape. Logistic and normal: the 10 %-90 % width
#: of G as a fraction of the stimulus range.
_WEIBULL_SLOPE = (0.3, 30.0)
_WIDTH_FRACTION = (1.0 / 200.0, 3.0)
_TINY = 1e-300
#: The slope quantile of the expanded bootstrap: the edge, in one parameter, of the one-sigma
#: (68.27 %) region of two, Φ(-sqrt(χ²₂(0.6827))) = Φ(-1.515).
EXPANSION_QUANTILE = 0.0649


# --------------------------------------------------------------------------- compiled core
@njit(cache=True, inline="always")
def _g(code, z):
    """G(z), 1 - G(z) and G'(z), each accurate in its tails."""
    if code == 0:
        if z >= 0.0:
            e = math.exp(-z)
            g = 1.0 / (1.0 + e)
            h = e / (1.0 + e)
        else:
            e = math.exp(z)
            g = e / (1.0 + e)
            h = 1.0 / (1.0 + e)
        return g, h, g * h
    if code == 1:
        r = 0.7071067811865476
        g = 0.5 * math.erfc(-z * r)
        h = 0.5 * math.erfc(z * r)
        d = 0.3989422804014327 * math.exp(-0.5 * z * z) if abs(z) < 40.0 else 0.0
        return g, h, d
    if z > 6.0:  # e^z > 403: 1 - G = exp(-e^z) < 1e-175
        ez = math.exp(z) if z < 700.0 else 1e304
        h = math.exp(-ez)
        return 1.0, h, ez * h
    ez = math.exp(z)
    h = math.exp(-ez)
    return -math.expm1(-ez), h, ez * h


@njit(cache=True)
def _ndtri(p):
    """Φ⁻¹(p) for 0 < p < 1: Acklam's rational approximation plus one Halley step."""
    a = (-3.969683028665376e01, 2.209460984245205e02, -2.759285104469687e02,
         1.383577518672690e02, -3.066479806614716e01, 2.506628277459239e00)
    b = (-5.447609879822406e01, 1.615858368580409e02, -1.556989798598866e02,
         6.680131188771972e01, -1.328068155288572e01)
    c = (-7.784894002430293e-03, -3.223964580411365e-01, -2.400758277161838e00,
         -2.549732539343734e00, 4.374664141464968e00, 2.938163982698783e00)
    d = (7.784695709041462e-03, 3.224671290700398e-01, 2.445134137142996e00,
         3.754408661907416e00)
    if p > 0.5:  # 1 - p is exact here; refine in the lower tail, where erfc is accurate
        return -_ndtri(1.0 - p)
    lo = 0.02425
    if p < lo:
        q = math.sqrt(-2.0 * math.log(p))
        x = ((((((c[0] * q + c[1]) * q + c[2]) * q + c[3]) * q + c[4]) * q + c[5])
             / ((((d[0] * q + d[1]) * q + d[2]) * q + d[3]) * q + 1.0))
    else:
        q = p - 0.5
        r = q * q
        x = ((((((a[0] * r + a[1]) * r + a[2]) * r + a[3]) * r + a[4]) * r + a[5]) * q
             / (((((b[0] * r + b[1]) * r + b[2]) * r + b[3]) * r + b[4]) * r + 1.0))
    e = 0.5 * math.erfc(-x * 0.7071067811865476) - p
    u = e * 2.5066282746310002 * math.exp(0.5 * x * x)
    return x - u / (1.0 + 0.5 * x * u)


@njit(cache=True, inline="always")
def _ginv(code, q):
    if code == 0:
        return math.log(q / (1.0 - q))
    if code == 1:
        return _ndtri(q)
    return math.log(-math.log1p(-q))


@njit(cache=True)
def _nll(code, u, n, k, m, s, lam, guess, pt):
    """Negative log-likelihood at θ = (m, s, λ) = (u(t), ln β, λ)."""
    b = math.exp(s)
    scale = 1.0 - guess - lam
    c = _ginv(code, (pt - guess) / scale)
    tot = 0.0
    for j in range(u.shape[0]):
        nj = n[j]
        if nj == 0:
            continue
        kj = k[j]
        if u[j] == -np.inf:
            p = guess
            q = 1.0 - guess
        else:
            g, h, _ = _g(code, b * (u[j] - m) + c)
            p = guess + scale * g
            q = scale * h + lam
        if kj > 0:
            tot -= kj * math.log(max(p, _TINY))
        if nj > kj:
            tot -= (nj - kj) * math.log(max(q, _TINY))
    return tot


@njit(cache=True)
def _score(code, u, n, k, m, s, lam, guess, pt, grad, info):
    """Gradient of the NLL and the Fisher information, in place."""
    b = math.exp(s)
    scale = 1.0 - guess - lam
    qt = (pt - guess) / scale
    c = _ginv(code, qt)
    _, _, dc = _g(code, c)
    dc_dlam = qt / scale / max(dc, _TINY)  # d G^{-1}(q_λ)/dλ
    for i in range(3):
        grad[i] = 0.0
        for j in range(3):
            info[i, j] = 0.0
    dp = np.empty(3)
    for j in range(u.shape[0]):
        nj = n[j]
        if nj == 0 or u[j] == -np.inf:
            continue
        z0 = b * (u[j] - m)
        g, h, d = _g(code, z0 + c)
        p = max(guess + scale * g, _TINY)
        q = max(scale * h + lam, _TINY)
        w = scale * d
        dp[0] = -w * b
        dp[1] = w * z0
        dp[2] = -g + w * dc_dlam
        pq = p * q
        r = (k[j] - nj * p) / pq
        f = nj / pq
        for a in range(3):
            grad[a] -= r * dp[a]
            for e in range(3):
                info[a, e] += f * dp[a] * dp[e]


@njit(cache=True)
def _solve(mat, rhs, free, out):
    """out = mat⁻¹ rhs on the free coordinates (Gaussian elimination, partial pivoting)."""
    idx = np.empty(3, np.int64)
    nf = 0
    for i in range(3):
        out[i] = 0.0
        if free[i]:
            idx[nf] = i
            nf += 1
    if nf == 0:
        return False
    a = np.empty((nf, nf + 1))
    for r in range(nf):
        for cc in range(nf):
            a[r, cc] = mat[idx[r], idx[cc]]
        a[r, nf] = rhs[idx[r]]
    for col in range(nf):
        piv = col
        for r in range(col + 1, nf):
            if abs(a[r, col]) > abs(a[piv, col]):
                piv = r
        if abs(a[piv, col]) < 1e-300:
            return False
        if piv != col:
            for cc in range(nf + 1):
                tmp = a[col, cc]
                a[col, cc] = a[piv, cc]
                a[piv, cc] = tmp
        for r in range(col + 1, nf):
            f = a[r, col] / a[col, col]
            for cc in range(col, nf + 1):
                a[r, cc] -= f * a[col, cc]
    for r in range(nf - 1, -1, -1):
        acc = a[r, nf]
        for cc in range(r + 1, nf):
            acc -= a[r, cc] * out[idx[cc]]
        out[idx[r]] = acc / a[r, r]
    return True


@njit(cache=True)
def _fit_one(code, u, n, k, guess, pt, lo, hi, theta, max_iter):
    """Minimise the NLL from ``theta`` (updated in place). Returns (nll, iterations, status).

    status 0: converged; 1: no step improves (a minimum on the bounds or a flat ridge);
    2: out of iterations.
    """
    for i in range(3):
        theta[i] = min(max(theta[i], lo[i]), hi[i])
    f = _nll(code, u, n, k, theta[0], theta[1], theta[2], guess, pt)
    grad = np.empty(3)
    info = np.empty((3, 3))
    mat = np.empty((3, 3))
    step = np.empty(3)
    neg = np.empty(3)
    trial = np.empty(3)
    free = np.empty(3, np.bool_)
    mu = 1e-3
    for it in range(max_iter):
        _score(code, u, n, k, theta[0], theta[1], theta[2], guess, pt, grad, info)
        any_free = False
        for i in range(3):
            at_lo = theta[i] <= lo[i] and grad[i] > 0.0
            at_hi = theta[i] >= hi[i] and grad[i] < 0.0
            free[i] = hi[i] > lo[i] and not (at_lo or at_hi)
            any_free = any_free or free[i]
            neg[i] = -grad[i]
        if not any_free:
            return f, it, 1
        accepted = False
        f_new = f
        for _ in range(40):
            for i in range(3):
                for j in range(3):
                    mat[i, j] = info[i, j]
                mat[i, i] += mu * info[i, i] + 1e-12
            if not _solve(mat, neg, free, step):
                mu *= 10.0
                continue
            for i in range(3):
                trial[i] = min(max(theta[i] + step[i], lo[i]), hi[i])
            f_new = _nll(code, u, n, k, trial[0], trial[1], trial[2], guess, pt)
            if f_new <= f:
                accepted = True
                break
            mu *= 8.0
        if not accepted:
            return f, it, 1
        moved = 0.0
        for i in range(3):
            moved = max(moved, abs(trial[i] - theta[i]))
            theta[i] = trial[i]
        # Converged when a nearly undamped (Gauss-Newton) step gains nothing, or nothing
        # moves: on a flat ridge (a slope the data do not pin down) the parameters may
        # still drift while the likelihood no longer changes.
        done = f - f_new < 1e-9 * (1.0 + abs(f)) and (mu <= 1e-2 or moved < 1e-7)
        f = f_new
        mu = max(mu * 0.2, 1e-10)
        if done:
            return f, it + 1, 0
    return f, max_iter, 2


@njit(cache=True)
def _fit_many(code, u, n, k, guess, pt, lo, hi, theta0, max_iter, theta, nll, status):
    """Fit every row of ``n``/``k`` (B x L), each started from ``theta0``.

    One thread on purpose: a parallel kernel's OpenMP pool does not survive a fork (session
    children, sweep workers), and one fit with its bootstrap is already ~30 ms; sweeps
    parallelise over datasets instead.
    """
    for r in range(n.shape[0]):
        for i in range(3):
            theta[r, i] = theta0[i]
        f, _, st = _fit_one(code, u, n[r], k[r], guess, pt, lo, hi, theta[r], max_iter)
        nll[r] = f
        status[r] = st


@njit(cache=True)
def _grid(code, u, n, k, guess, pt, ms, ss, lams):
    """For each (slope, lapse) of the grid, the threshold of the grid with the lowest NLL."""
    out = np.empty((ss.size * lams.size, 4))
    r = 0
    for lam in lams:
        for s in ss:
            best = np.inf
            for m in ms:
                f = _nll(code, u, n, k, m, s, lam, guess, pt)
                if f < best:
                    best = f
                    out[r, 0] = m
            out[r, 1] = s
            out[r, 2] = lam
            out[r, 3] = best
            r += 1
    return out


# --------------------------------------------------------------------------- results
@dataclass(frozen=True)
class Bootstrap:
    """Refitted bootstrap samples of a fit.

    Attributes
    ----------
    kind : {"parametric", "nonparametric"}
    thresholds : ndarray (B,)
        The refitted thresholds at the fit's ``p_threshold``.
    slopes, lapses : ndarray (B,)
    deviances : ndarray (B,)
        Each sample's deviance against its own refit.
    failed : int
        Refits that ran out of iterations (kept: each is still inside the bounds).
    seed : int
    """

    kind: str
    thresholds: np.ndarray
    slopes: np.ndarray
    lapses: np.ndarray
    deviances: np.ndarray
    failed: int
    seed: int

    @property
    def n(self) -> int:
        return int(self.thresholds.size)


@dataclass
class PsychometricFit:
    """A maximum-likelihood fit: its parameters, thresholds, confidence intervals and deviance.

    Attributes
    ----------
    function, guess, p_threshold
        The model (see :mod:`protocols.fit`).
    params : dict
        ``threshold`` (at ``p_threshold``), ``slope``, ``lapse`` and ``guess``.
    levels, n_trials, n_correct : ndarray
        The data pooled by level.
    loglik, deviance : float
    flags : tuple of str
        Why the estimate may be unreliable (empty when it is not); see :attr:`flag`.
    stimulus_range : (float, float)
        The bounds of the threshold.
    """

    function: str
    guess: float
    p_threshold: float
    params: dict[str, float]
    levels: np.ndarray
    n_trials: np.ndarray
    n_correct: np.ndarray
    loglik: float
    deviance: float
    flags: tuple[str, ...]
    stimulus_range: tuple[float, float]
    status: int
    n_boot: int = 1000
    seed: int = 0
    _lo: np.ndarray = field(default_factory=lambda: np.zeros(3), repr=False)
    _hi: np.ndarray = field(default_factory=lambda: np.zeros(3), repr=False)
    _trials: tuple[np.ndarray, np.ndarray] | None = field(default=None, repr=False)
    _boot: dict[tuple[str, int], Bootstrap] = field(default_factory=dict, repr=False)

    # -- point estimates
    @property
    def flag(self) -> str:
        """The flags joined by "; " ("" when there are none)."""
        return "; ".join(self.flags)

    @property
    def n(self) -> int:
        return int(self.n_trials.sum())

    def predict(self, x: np.ndarray | float) -> np.ndarray:
        """The fitted probability correct at ``x``."""
        p = self.params
        return psychometric(x, p["threshold"], p["slope"], function=self.function,
                            guess=self.guess, lapse=p["lapse"], p_threshold=self.p_threshold)

    def threshold(self, p: float | None = None) -> float:
        """The stimulus at which the fitted function reaches ``p`` (default ``p_threshold``).

        Clipped to the stimulus range; ``p`` must lie between the guess rate and 1 - lapse.
        """
        pr = self.params
        return float(self._thresholds(p, np.array([pr["threshold"]]), np.array([pr["slope"]]),
                                      np.array([pr["lapse"]]))[0])

    def _tbounds(self) -> tuple[float, float]:
        lo, hi = self.stimulus_range
        return (_weibull_lo(lo, hi) if self.function == "weibull" else lo), hi

    def _thresholds(self, p: float | None, t: np.ndarray, b: np.ndarray,
                    lam: np.ndarray) -> np.ndarray:
        if p is None or p == self.p_threshold:
            return t
        p = float(p)
        top = 1.0 - float(lam.max())
        if not self.guess < p < top:
            raise ValueError(f"p must lie strictly between the guess rate {self.guess} and "
                             f"1 - lapse ({top:g}), got {p!r}")
        scale = 1.0 - self.guess - lam
        ginv = _GINV[self.function]
        shift = (ginv((p - self.guess) / scale) - ginv((self.p_threshold - self.guess) / scale)) / b
        if self.function == "weibull":
            with np.errstate(over="ignore", under="ignore"):
                x = np.exp(np.log(t) + shift)
        else:
            x = t + shift
        return np.clip(x, *self._tbounds())

    # -- bootstrap
    def _theta(self) -> np.ndarray:
        p = self.params
        return np.array([_u(self.function, p["threshold"]), math.log(p["slope"]), p["lapse"]])

    def _refit(self, kind: str, nn: np.ndarray, kk: np.ndarray, start: np.ndarray,
               seed: int) -> Bootstrap:
        n = nn.shape[0]
        theta = np.empty((n, 3))
        nll = np.empty(n)
        status = np.empty(n, np.int64)
        _fit_many(_CODES[self.function], _u_levels(self.function, self.levels),
                  np.ascontiguousarray(nn, dtype=np.int64),
                  np.ascontiguousarray(kk, dtype=np.int64), self.guess, self.p_threshold,
                  self._lo, self._hi, start, 200, theta, nll, status)
        dev = 2.0 * (nll - _saturated_nll(nn, kk))
        return Bootstrap(kind, np.clip(_from_u(self.function, theta[:, 0]), *self._tbounds()),
                         np.exp(theta[:, 1]),
                         theta[:, 2].copy(), np.maximum(dev, 0.0), int((status == 2).sum()),
                         seed)

    def _parametric(self, theta: np.ndarray, n: int, rng: np.random.Generator,
                    kind: str, seed: int) -> Bootstrap:
        p = psychometric(self.levels, float(_from_u(self.function, theta[:1])[0]),
                         math.exp(theta[1]), function=self.function, guess=self.guess,
                         lapse=float(theta[2]), p_threshold=self.p_threshold)
        nn = np.broadcast_to(self.n_trials, (n, self.levels.size))
        kk = rng.binomial(self.n_trials, p, size=nn.shape)
        return self._refit(kind, nn, kk, theta, seed)

    def bootstrap(self, n: int | None = None, kind: Literal["parametric", "nonparametric"]
                  = "parametric", *, seed: int | None = None) -> Bootstrap:
        """Refit ``n`` bootstrap samples (default :attr:`n_boot`); cached per (kind, n, seed).

        ``"parametric"`` samples binomial responses from the fitted function at the tested
        levels; ``"nonparametric"`` resamples the trials with replacement.
        """
        n = self.n_boot if n is None else int(n)
        if n < 1:
            raise ValueError(f"the bootstrap needs n >= 1 samples, got {n}")
        if kind not in ("parametric", "nonparametric"):
            raise ValueError(f"kind must be 'parametric' or 'nonparametric', got {kind!r}")
        seed = self.seed if seed is None else int(seed)
        key = (kind, n, seed)
        if key in self._boot:
            return self._boot[key]
        rng = np.random.default_rng([seed, 0 if kind == "parametric" else 1, n])
        if kind == "parametric":
            bs = self._parametric(self._theta(), n, rng, kind, seed)
        else:
            if self._trials is None:
                raise ValueError("the non-parametric bootstrap needs the trials, and this fit "
                                 "was made from counts")
            li, cor = self._trials
            ntr = li.size
            nl = self.levels.size
            pick = rng.integers(0, ntr, size=(n, ntr))
            flat = (li[pick] + nl * np.arange(n)[:, None]).ravel()
            nn = np.bincount(flat, minlength=n * nl).reshape(n, nl)
            kk = np.bincount(flat, weights=cor[pick].ravel().astype(np.float64),
                             minlength=n * nl).reshape(n, nl)
            bs = self._refit(kind, nn, np.rint(kk).astype(np.int64), self._theta(), seed)
        self._boot[key] = bs
        return bs

    def expanded_bootstrap(self, n: int | None = None, *, seed: int | None = None
                           ) -> list[Bootstrap]:
        """The parametric bootstrap at the estimate and at two slopes either side of it.

        Staircase data pin the threshold down far better than the slope, and a parametric
        bootstrap run from an estimated slope that is too steep gives intervals that are too
        narrow. Following Wichmann & Hill (2001b), the bootstrap is also run from generating
        functions at the edges of the estimate's one-sigma region: the slope at the
        :data:`EXPANSION_QUANTILE` and 1 - :data:`EXPANSION_QUANTILE` quantiles of the
        bootstrap slopes (the extent in slope of the 68 % region of two parameters,
        :math:`\\pm 1.52\\,\\sigma`), with the threshold and lapse refitted for each. The
        expanded interval is the union of the three percentile intervals.
        """
        n = self.n_boot if n is None else int(n)
        seed = self.seed if seed is None else int(seed)
        key = ("expanded", n, seed)
        if key in self._boot:
            return self._boot[key]  # type: ignore[return-value]
        base = self.bootstrap(n, "parametric", seed=seed)
        out = [base]
        code = _CODES[self.function]
        ul = _u_levels(self.function, self.levels)
        rng = np.random.default_rng([seed, 2, n])
        for q in (EXPANSION_QUANTILE, 1.0 - EXPANSION_QUANTILE):
            s = float(np.quantile(np.log(base.slopes), q))
            lo = self._lo.copy()
            hi = self._hi.copy()
            lo[1] = hi[1] = s
            th = self._theta()
            th[1] = s
            _fit_one(code, ul, self.n_trials, self.n_correct, self.guess, self.p_threshold,
                     lo, hi, th, 200)
            out.append(self._parametric(th, n, rng, "parametric", seed))
        self._boot[key] = out  # type: ignore[assignment]
        return out

    def ci(self, p: float | None = None, level: float = 0.95, *,
           kind: Literal["parametric", "nonparametric"] = "parametric",
           n: int | None = None, expanded: bool | None = None) -> tuple[float, float]:
        """Bootstrap confidence interval of the threshold at ``p``.

        Parameters
        ----------
        p : float, optional
            Proportion correct (default ``p_threshold``).
        level : float
            Coverage, e.g. 0.95.
        kind : {"parametric", "nonparametric"}
        n : int, optional
            Bootstrap samples (default :attr:`n_boot`; the expanded interval runs three sets).
        expanded : bool, optional
            Widen a parametric interval over the slope's uncertainty
            (:meth:`expanded_bootstrap`); the default for ``"parametric"``. The plain
            percentile interval (``expanded=False``) covers the true threshold of
            simulated staircase data less often than it should (about 87 % for a nominal
            95 %, ``latency-lab bench --only analysis.coverage``).

        Returns
        -------
        (low, high) : tuple of float
            The :math:`(1-\\text{level})/2` and :math:`(1+\\text{level})/2` quantiles of the
            refitted thresholds (for the expanded interval, the lowest and highest of the
            three), always inside the stimulus range.
        """
        if not 0 < level < 1:
            raise ValueError(f"level must be in (0, 1), got {level!r}")
        if expanded is None:
            expanded = kind == "parametric"
        if expanded and kind != "parametric":
            raise ValueError("only a parametric interval can be expanded")
        sets = self.expanded_bootstrap(n) if expanded else [self.bootstrap(n, kind)]
        qs = [(1 - level) / 2, (1 + level) / 2]
        ends = [np.quantile(self._thresholds(p, b.thresholds, b.slopes, b.lapses), qs)
                for b in sets]
        return float(min(e[0] for e in ends)), float(max(e[1] for e in ends))

    def deviance_p(self, n: int | None = None) -> float:
        """Goodness of fit: P(D* >= D) over the parametric bootstrap (Wichmann & Hill 2001)."""
        bs = self.bootstrap(n, "parametric")
        return float((1 + np.count_nonzero(bs.deviances >= self.deviance - 1e-9))
                     / (bs.n + 1))

    def __repr__(self) -> str:
        p = self.params
        return (f"PsychometricFit({self.function}, threshold={p['threshold']:.4g}, "
                f"slope={p['slope']:.4g}, lapse={p['lapse']:.3g}, n={self.n}"
                + (f", flags={self.flag!r})" if self.flags else ")"))


_GINV = {
    "logistic": lambda q: np.log(q / (1 - q)),
    "normal": special.ndtri,
    "weibull": lambda q: np.log(-np.log1p(-q)),
}


def _weibull_lo(lo: float, hi: float) -> float:
    return max(lo, hi * 1e-3)


def _u(function: str, x: float) -> float:
    return math.log(x) if function == "weibull" else float(x)


def _u_levels(function: str, x: np.ndarray) -> np.ndarray:
    if function != "weibull":
        return x.astype(np.float64)
    out = np.full(x.shape, -np.inf)
    pos = x > 0
    out[pos] = np.log(x[pos])
    return out


def _from_u(function: str, m: np.ndarray) -> np.ndarray:
    return np.exp(m) if function == "weibull" else m.copy()


def _saturated_nll(n: np.ndarray, k: np.ndarray) -> np.ndarray:
    with np.errstate(divide="ignore", invalid="ignore"):
        pk = np.where(n > 0, k / np.maximum(n, 1), 0.0)
    return -(special.xlogy(k, pk) + special.xlogy(n - k, 1 - pk)).sum(axis=-1)


def _pool(levels: np.ndarray, correct: np.ndarray, n_trials: np.ndarray | None):
    if n_trials is None:
        lv, inv = np.unique(levels, return_inverse=True)
        nn = np.bincount(inv, minlength=lv.size)
        kk = np.bincount(inv, weights=correct.astype(np.float64), minlength=lv.size)
        return lv, nn.astype(np.int64), np.rint(kk).astype(np.int64), (inv.astype(np.int64),
                                                                      correct.astype(np.int64))
    lv, inv = np.unique(levels, return_inverse=True)
    nn = np.bincount(inv, weights=n_trials.astype(np.float64), minlength=lv.size)
    kk = np.bincount(inv, weights=correct.astype(np.float64), minlength=lv.size)
    return lv, np.rint(nn).astype(np.int64), np.rint(kk).astype(np.int64), None


def fit_psychometric(
    levels_ms: Sequence[float] | np.ndarray,
    correct: Sequence[float] | np.ndarray,
    *,
    function: Literal["weibull", "logistic", "normal"] = "weibull",
    guess: float = 0.5,
    lapse: float | tuple[float, float] = DEFAULT_LAPSE,
    p_threshold: float = P_TWO_DOWN_ONE_UP,
    stimulus_range: tuple[float, float] | None = None,
    n_trials: Sequence[int] | np.ndarray | None = None,
    n_boot: int = 1000,
    seed: int = 0,
    min_trials: int = MIN_TRIALS,
) -> PsychometricFit:
    r"""Maximum-likelihood fit of a psychometric function to 2IFC data.

    Parameters
    ----------
    levels_ms : array_like
        The stimulus of each trial (or of each row of counts, with ``n_trials``).
    correct : array_like
        1/0 (or True/False) per trial; with ``n_trials``, the number correct per row.
    function : {"weibull", "logistic", "normal"}
        The sigmoid (see :mod:`protocols.psychometric` for the formulas).
    guess : float
        The guess rate :math:`\gamma` (0.5 for two intervals), fixed.
    lapse : float or (float, float)
        A number fixes :math:`\lambda`; a pair bounds it (default free in [0, 0.06]).
    p_threshold : float
        The proportion correct that defines the threshold (default :math:`2^{-1/2}`, 70.7 %).
    stimulus_range : (float, float), optional
        Where the threshold may lie (e.g. the staircase's floor and ceiling); default the
        range of the levels tested. For the Weibull the lower end is at least 1/1000 of the
        upper. The slope's bounds scale with it.
    n_trials : array_like, optional
        Trials per row, when ``correct`` holds counts.
    n_boot : int
        Default number of bootstrap samples for :meth:`PsychometricFit.ci`.
    seed : int
        Seed of the bootstrap samples (results are reproducible).
    min_trials : int
        Fewer trials are flagged.

    Returns
    -------
    PsychometricFit
        With ``threshold(p)``, ``params``, ``ci(p, level)``, ``deviance`` and
        ``deviance_p()``; ``flags`` names degenerate data (all correct, all wrong, a single
        level, too few trials) and estimates on a bound. The estimate is always finite.

    Raises
    ------
    ValueError
        For inputs that are not data: mismatched lengths, non-finite levels, responses that
        are not 0/1, no trials at all without a ``stimulus_range``, bad options.

    Examples
    --------
    >>> import numpy as np
    >>> x = np.repeat([5.0, 10, 15, 20, 30], 40)
    >>> rng = np.random.default_rng(1)
    >>> y = rng.random(x.size) < psychometric(x, 15.0, 3.0)
    >>> fit = fit_psychometric(x, y)
    >>> 12 < fit.threshold() < 18
    True
    """
    if function not in FUNCTIONS:
        raise ValueError(f"function must be one of {', '.join(FUNCTIONS)}, got {function!r}")
    x = np.asarray(levels_ms, dtype=np.float64).ravel()
    y = np.asarray(correct, dtype=np.float64).ravel()
    if x.shape != y.shape:
        raise ValueError(f"levels_ms and correct differ in length ({x.size} and {y.size})")
    if not np.isfinite(x).all():
        raise ValueError("levels_ms must be finite")
    nt = None
    if n_trials is not None:
        nt = np.asarray(n_trials, dtype=np.float64).ravel()
        if nt.shape != x.shape:
            raise ValueError("n_trials must have one entry per level")
        if (nt < 0).any() or (nt != np.rint(nt)).any() or (y < 0).any() or (y > nt).any() \
                or (y != np.rint(y)).any():
            raise ValueError("counts must be whole numbers with 0 <= correct <= n_trials")
    elif not np.isin(y, (0.0, 1.0)).all():
        raise ValueError("correct must hold 0/1 (or True/False) per trial")
    if not 0 <= guess < 1:
        raise ValueError(f"guess must be in [0, 1), got {guess!r}")
    if isinstance(lapse, tuple | list):
        lam_lo, lam_hi = (float(v) for v in lapse)
    else:
        lam_lo = lam_hi = float(lapse)
    if not (0 <= lam_lo <= lam_hi < 1 - guess):
        raise ValueError(f"lapse must be a number or a (low, high) pair in [0, 1 - guess), got "
                         f"{lapse!r}")
    if not guess < p_threshold < 1 - lam_hi:
        raise ValueError(f"p_threshold {p_threshold!r} must lie strictly between the guess "
                         f"rate {guess} and 1 - the highest lapse ({1 - lam_hi:g})")
    if n_boot < 1:
        raise ValueError(f"n_boot must be >= 1, got {n_boot}")

    lv, nn, kk, trials = _pool(x, y, nt)
    keep = nn > 0
    lv, nn, kk = lv[keep], nn[keep], kk[keep]
    if stimulus_range is None:
        if lv.size == 0:
            raise ValueError("no trials to fit, and no stimulus_range to bound an estimate")
        lo, hi = float(lv.min()), float(lv.max())
    else:
        lo, hi = (float(v) for v in stimulus_range)
        if not (math.isfinite(lo) and math.isfinite(hi)) or lo >= hi:
            raise ValueError(f"stimulus_range must be two finite numbers, low < high, got "
                             f"{stimulus_range!r}")
    if function == "weibull":
        if hi <= 0:
            raise ValueError("a Weibull fit needs positive stimuli (the range's top is <= 0)")
        if (lv < 0).any():
            raise ValueError("a Weibull fit needs levels >= 0")
    if hi == lo:  # a single level and no range: widen around it
        span = abs(lo) if lo != 0 else 1.0
        lo, hi = (max(lo - span, 0.0) if function == "weibull" else lo - span), hi + span
    t_lo = _weibull_lo(lo, hi) if function == "weibull" else lo
    if function == "weibull":
        s_lo, s_hi = (math.log(v) for v in _WEIBULL_SLOPE)
    else:
        wc = 2 * math.log(9) if function == "logistic" else 2 * float(special.ndtri(0.9))
        rng_w = hi - lo
        s_lo = math.log(wc / (_WIDTH_FRACTION[1] * rng_w))
        s_hi = math.log(wc / (_WIDTH_FRACTION[0] * rng_w))
    lob = np.array([_u(function, t_lo), s_lo, lam_lo])
    hib = np.array([_u(function, hi), s_hi, lam_hi])

    flags: list[str] = []
    ntot = int(nn.sum())
    code = _CODES[function]
    ul = _u_levels(function, lv)
    if ntot == 0:
        theta = np.array([0.5 * (lob[0] + hib[0]), 0.5 * (s_lo + s_hi), lam_lo])
        nll, status = 0.0, 1
        flags.append("no trials: the estimate is the middle of the range")
    else:
        # Multi-start: the likelihood of sparse data can have several optima (a shallow
        # function, and a steep one that threads the levels), so the optimiser starts from
        # the best threshold of a grid for each slope and lapse, and keeps the best end.
        ms = np.linspace(lob[0], hib[0], 61)
        ss = np.linspace(s_lo, s_hi, 11)
        lams = np.unique(np.clip([0.0, 0.02, 0.05], lam_lo, lam_hi))
        best = None
        for cand in _grid(code, ul, nn, kk, guess, p_threshold, ms, ss, lams):
            th = cand[:3].copy()
            f, _, st = _fit_one(code, ul, nn, kk, guess, p_threshold, lob, hib, th, 500)
            if best is None or f < best[0] - 1e-12:
                best = (f, th, st)
        nll, theta, status = best
        if ntot < min_trials:
            flags.append(f"too few trials: {ntot} < {min_trials}")
        if lv.size == 1:
            flags.append("single level: the threshold and slope are not identified")
        if kk.sum() == ntot:
            flags.append("all correct: the threshold is below the levels tested")
        elif kk.sum() == 0:
            flags.append("all wrong: the threshold is above the levels tested")
        span = hib[0] - lob[0]
        if theta[0] <= lob[0] + 1e-6 * span:
            flags.append("threshold at the lower bound of the stimulus range")
        elif theta[0] >= hib[0] - 1e-6 * span:
            flags.append("threshold at the upper bound of the stimulus range")
        if status == 2:
            flags.append("the fit did not converge")
    t_hat = min(max(float(_from_u(function, np.array([theta[0]]))[0]), t_lo), hi)
    params = {"threshold": t_hat, "slope": float(math.exp(theta[1])),
              "lapse": float(theta[2]), "guess": float(guess)}
    sat = float(_saturated_nll(nn, kk)) if ntot else 0.0
    return PsychometricFit(function, float(guess), float(p_threshold), params, lv, nn, kk,
                           -float(nll), max(0.0, 2.0 * (float(nll) - sat)), tuple(flags),
                           (float(lo), float(hi)), int(status), int(n_boot), int(seed),
                           lob, hib, trials)
