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
with Levenberg-Marquardt damping and an active set for the bounds, compiled with numba
(:mod:`protocols._fitcore`), started from the best point of a coarse grid. The bounds make
every estimate finite: data that never constrain the threshold (all correct, all wrong, one
level) give the bound it ran into, and a flag that says so.

Bootstrap
---------
``"parametric"``: :math:`k^*_j \sim \mathrm{Binomial}(n_j, \hat\psi_j)` at the tested levels.
``"nonparametric"``: trials resampled with replacement, drawn from the counts (how many land
on each level is :math:`\mathrm{Multinomial}(N, n_j / N)`, of which
:math:`\mathrm{Binomial}(n^*_j, k_j / n_j)` are correct: the same distribution, at a cost
that grows with the levels, not the trials). Each sample is refitted (warm-started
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
from typing import Any, Literal

import numpy as np
from scipy import special

from protocols._errors import ProtocolInputError
from protocols._fitcore import CODES, fit_many, fit_one, grid_starts
from protocols.psychometric import (
    P_TWO_DOWN_ONE_UP,
    Function,
    check_function,
    from_u,
    link_inverse,
    psychometric,
    to_u,
)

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
#: Slope bounds. Weibull: the dimensionless shape. Logistic and normal: the 10 %-90 % width
#: of G as a fraction of the stimulus range.
_WEIBULL_SLOPE = (0.3, 30.0)
_WIDTH_FRACTION = (1.0 / 200.0, 3.0)
#: The slope quantile of the expanded bootstrap: the edge, in one parameter, of the one-sigma
#: (68.27 %) region of two, Φ(-sqrt(χ²₂(0.6827))) = Φ(-1.515).
EXPANSION_QUANTILE = 0.0649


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

    function: Function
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
    _boot: dict[tuple[str, int, int], Bootstrap] = field(default_factory=dict, repr=False)
    _expanded: dict[tuple[int, int], list[Bootstrap]] = field(default_factory=dict, repr=False)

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
            raise ProtocolInputError(f"p must lie strictly between the guess rate {self.guess} and "
                             f"1 - lapse ({top:g}), got {p!r}")
        scale = 1.0 - self.guess - lam
        fn = self.function
        shift = (link_inverse(fn, (p - self.guess) / scale)
                 - link_inverse(fn, (self.p_threshold - self.guess) / scale)) / b
        with np.errstate(over="ignore", under="ignore"):
            x = from_u(fn, to_u(fn, t) + shift)
        return np.clip(x, *self._tbounds())

    # -- bootstrap
    def _theta(self) -> np.ndarray:
        p = self.params
        return np.array([float(to_u(self.function, p["threshold"])), math.log(p["slope"]),
                         p["lapse"]])

    def _refit(self, kind: str, nn: np.ndarray, kk: np.ndarray, start: np.ndarray,
               seed: int) -> Bootstrap:
        n = nn.shape[0]
        theta = np.empty((n, 3))
        nll = np.empty(n)
        status = np.empty(n, np.int64)
        fit_many(CODES[self.function], to_u(self.function, self.levels),
                  np.ascontiguousarray(nn, dtype=np.int64),
                  np.ascontiguousarray(kk, dtype=np.int64), self.guess, self.p_threshold,
                  self._lo, self._hi, start, 200, theta, nll, status)
        dev = 2.0 * (nll - _saturated_nll(nn, kk))
        return Bootstrap(kind, np.clip(from_u(self.function, theta[:, 0]), *self._tbounds()),
                         np.exp(theta[:, 1]),
                         theta[:, 2].copy(), np.maximum(dev, 0.0), int((status == 2).sum()),
                         seed)

    def _parametric(self, theta: np.ndarray, n: int, rng: np.random.Generator,
                    kind: str, seed: int) -> Bootstrap:
        p = psychometric(self.levels, float(from_u(self.function, theta[:1])[0]),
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
            raise ProtocolInputError(f"the bootstrap needs n >= 1 samples, got {n}")
        if kind not in ("parametric", "nonparametric"):
            raise ProtocolInputError(f"kind must be 'parametric' or 'nonparametric', got "
                                     f"{kind!r}")
        seed = self.seed if seed is None else int(seed)
        key = (kind, n, seed)
        if key in self._boot:
            return self._boot[key]
        rng = np.random.default_rng([seed, 0 if kind == "parametric" else 1, n])
        if kind == "parametric":
            bs = self._parametric(self._theta(), n, rng, kind, seed)
        else:
            # Resampling the trials with replacement, drawn from the counts: how many of the
            # resampled trials fall on each level is multinomial over the levels' shares, and
            # of those at a level each is correct with the level's observed proportion. The
            # same distribution as picking trials, at a cost that grows with the levels, not
            # the trials (10^5 trials took 12 s; tests/test_fit.py checks the moments
            # against an explicit resampling of trials).
            ntr = int(self.n_trials.sum())
            nn = rng.multinomial(ntr, self.n_trials / ntr, size=n)
            kk = rng.binomial(nn, self.n_correct / self.n_trials)
            bs = self._refit(kind, nn, kk.astype(np.int64), self._theta(), seed)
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
        if (n, seed) in self._expanded:
            return self._expanded[(n, seed)]
        base = self.bootstrap(n, "parametric", seed=seed)
        out = [base]
        code = CODES[self.function]
        ul = to_u(self.function, self.levels)
        rng = np.random.default_rng([seed, 2, n])
        for q in (EXPANSION_QUANTILE, 1.0 - EXPANSION_QUANTILE):
            s = float(np.quantile(np.log(base.slopes), q))
            lo = self._lo.copy()
            hi = self._hi.copy()
            lo[1] = hi[1] = s
            th = self._theta()
            th[1] = s
            fit_one(code, ul, self.n_trials, self.n_correct, self.guess, self.p_threshold,
                    lo, hi, th, 200)
            out.append(self._parametric(th, n, rng, "parametric", seed))
        self._expanded[(n, seed)] = out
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
            raise ProtocolInputError(f"level must be in (0, 1), got {level!r}")
        if expanded is None:
            expanded = kind == "parametric"
        if expanded and kind != "parametric":
            raise ProtocolInputError("only a parametric interval can be expanded")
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


def _weibull_lo(lo: float, hi: float) -> float:
    return max(lo, hi * 1e-3)


def _saturated_nll(n: np.ndarray, k: np.ndarray) -> np.ndarray:
    with np.errstate(divide="ignore", invalid="ignore"):
        pk = np.where(n > 0, k / np.maximum(n, 1), 0.0)
    return -(special.xlogy(k, pk) + special.xlogy(n - k, 1 - pk)).sum(axis=-1)


def _pool(levels: np.ndarray, correct: np.ndarray, n_trials: np.ndarray | None):
    """Binomial counts per distinct level: ``(levels, n_trials, n_correct)``, from trials
    (``n_trials`` None) or from counts."""
    lv, inv = np.unique(levels, return_inverse=True)
    nn = (np.bincount(inv, minlength=lv.size) if n_trials is None
          else np.bincount(inv, weights=n_trials.astype(np.float64), minlength=lv.size))
    kk = np.bincount(inv, weights=correct.astype(np.float64), minlength=lv.size)
    return lv, np.rint(nn).astype(np.int64), np.rint(kk).astype(np.int64)



def fit_data(levels_ms: Any, correct: Any, n_trials: Any = None
             ) -> tuple[np.ndarray, np.ndarray, np.ndarray | None]:
    """The levels, the responses (0/1 per trial, or counts correct with ``n_trials``) and the
    trial counts of a fit, as float arrays, checked (:class:`ProtocolInputError` naming what
    is wrong); the fits' one definition of their data."""
    x = np.asarray(levels_ms, dtype=np.float64).ravel()
    y = np.asarray(correct, dtype=np.float64).ravel()
    if x.shape != y.shape:
        raise ProtocolInputError(f"levels_ms and correct differ in length ({x.size} and "
                                 f"{y.size})")
    if not np.isfinite(x).all():
        raise ProtocolInputError("levels_ms must be finite")
    nt = None
    if n_trials is not None:
        nt = np.asarray(n_trials, dtype=np.float64).ravel()
        if nt.shape != x.shape:
            raise ProtocolInputError("n_trials must have one entry per level")
        if (nt < 0).any() or (nt != np.rint(nt)).any() or (y < 0).any() or (y > nt).any() \
                or (y != np.rint(y)).any():
            raise ProtocolInputError("counts must be whole numbers with 0 <= correct <= "
                                     "n_trials")
    elif not np.isin(y, (0.0, 1.0)).all():
        raise ProtocolInputError("correct must hold 0/1 (or True/False) per trial")
    return x, y, nt


def fit_psychometric(
    levels_ms: Sequence[float] | np.ndarray,
    correct: Sequence[float] | np.ndarray,
    *,
    function: Function = "weibull",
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
    ProtocolInputError
        A ``ValueError``, for inputs that are not data: mismatched lengths, non-finite
        levels, responses that are not 0/1, no trials at all without a ``stimulus_range``,
        bad options.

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
    check_function(function)
    x, y, nt = fit_data(levels_ms, correct, n_trials)
    if not 0 <= guess < 1:
        raise ProtocolInputError(f"guess must be in [0, 1), got {guess!r}")
    if isinstance(lapse, tuple | list):
        lam_lo, lam_hi = (float(v) for v in lapse)
    else:
        lam_lo = lam_hi = float(lapse)
    if not (0 <= lam_lo <= lam_hi < 1 - guess):
        raise ProtocolInputError(f"lapse must be a number or a (low, high) pair in "
                                 f"[0, 1 - guess), got {lapse!r}")
    if not guess < p_threshold < 1 - lam_hi:
        raise ProtocolInputError(f"p_threshold {p_threshold!r} must lie strictly between the "
                                 f"guess rate {guess} and 1 - the highest lapse "
                                 f"({1 - lam_hi:g})")
    if n_boot < 1:
        raise ProtocolInputError(f"n_boot must be >= 1, got {n_boot}")

    lv, nn, kk = _pool(x, y, nt)
    keep = nn > 0
    lv, nn, kk = lv[keep], nn[keep], kk[keep]
    if stimulus_range is None:
        if lv.size == 0:
            raise ProtocolInputError("no trials to fit, and no stimulus_range to bound an estimate")
        lo, hi = float(lv.min()), float(lv.max())
    else:
        lo, hi = (float(v) for v in stimulus_range)
        if not (math.isfinite(lo) and math.isfinite(hi)) or lo >= hi:
            raise ProtocolInputError(f"stimulus_range must be two finite numbers, low < high, got "
                             f"{stimulus_range!r}")
    if function == "weibull":
        if hi <= 0:
            raise ProtocolInputError("a Weibull fit needs positive stimuli (the range's top is "
                                     "<= 0)")
        if (lv < 0).any():
            raise ProtocolInputError("a Weibull fit needs levels >= 0")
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
    lob = np.array([float(to_u(function, t_lo)), s_lo, lam_lo])
    hib = np.array([float(to_u(function, hi)), s_hi, lam_hi])

    flags: list[str] = []
    ntot = int(nn.sum())
    code = CODES[function]
    ul = to_u(function, lv)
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
        best: tuple[float, np.ndarray, int] | None = None
        for cand in grid_starts(code, ul, nn, kk, guess, p_threshold, ms, ss, lams):
            th = cand[:3].copy()
            f, _, st = fit_one(code, ul, nn, kk, guess, p_threshold, lob, hib, th, 500)
            if best is None or f < best[0] - 1e-12:
                best = (f, th, st)
        assert best is not None  # the grid has 11 slopes times at least one lapse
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
    t_hat = min(max(float(from_u(function, np.array([theta[0]]))[0]), t_lo), hi)
    params = {"threshold": t_hat, "slope": float(math.exp(theta[1])),
              "lapse": float(theta[2]), "guess": float(guess)}
    sat = float(_saturated_nll(nn, kk)) if ntot else 0.0
    return PsychometricFit(function, float(guess), float(p_threshold), params, lv, nn, kk,
                           -float(nll), max(0.0, 2.0 * (float(nll) - sat)), tuple(flags),
                           (float(lo), float(hi)), int(status), int(n_boot), int(seed),
                           lob, hib)
