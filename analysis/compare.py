r"""Within-participant comparisons of two conditions: likelihood-ratio tests and effect sizes.

The test
--------
Each condition's trials, pooled by level into binomial counts, are fitted with the study's
model (:func:`protocols.fit_psychometric`: the same function, the guess rate 0.5, the lapse
rate free in [0, 0.06], the threshold bounded by the stimulus range). The *fuller* model
fits the two conditions apart: a threshold, slope and lapse rate each. Two *lesser* models
constrain it (as ``PAL_PFLR_ModelComparison`` of Palamedes does):

``threshold``
    one threshold shared by both conditions, their slopes and lapse rates apart (df 1);
``threshold+slope``
    one psychometric function, threshold and slope shared; each condition keeps its own
    lapse rate, as each of the study's fits does, so that the test is about the threshold
    and the slope and not about lapses (df 2).

The statistic is the likelihood ratio :math:`\mathrm{LR} = 2(\ell_1 - \ell_0) \ge 0` of the
fuller (:math:`\ell_1`) and lesser (:math:`\ell_0`) maximum log-likelihoods. Its p-value is
found by a parametric bootstrap from the fitted lesser model: ``B`` data sets are simulated
from it (below: "Resampling"), both models are refitted to each, and

.. math:: p = \frac{1 + \#\{\mathrm{LR}^* \ge \mathrm{LR}\}}{1 + B}.

Resampling
----------
The levels of staircase data are not fixed: the staircase chose them from the responses, so
they cluster near each condition's threshold, and refits at the same logged levels give an
LR distribution too narrow for such data (a simulated 2-down-1-up study at no difference
gave 8.8 % ± 1.2 % false positives at alpha 0.05). Given the conditions' procedures
(``procedures=``, as ``latency-lab analyze`` gives them), each bootstrap data set therefore
runs the procedures again, answered by the fitted lesser model, and is refitted at the
levels that run presented (``resampling`` ``procedure``; 4.3 % ± 1.2 % in the same
simulation, ``latency-lab bench --only analysis.conditions``). Without them, and for psi
procedures (whose rerun would cost seconds per data set), the data sets are drawn at the
logged levels and trial counts (``resampling`` ``levels``: right for constant stimuli).

The bounded lapse rate and slope make the chi-square distribution of LR (given for
reference, ``p_chi2``) only approximate; the bootstrap p-value does not rely on it. Every fit
works on counts per level, so its cost grows with the number of levels, not of trials (the
refits run in one compiled loop, :func:`_refit_many`).

Effect size
-----------
Per participant: the threshold difference B - A in ms with a bootstrap interval, the
percentile interval of B* - A* over each condition's own parametric bootstrap (the expanded
one by default, as the study's threshold intervals: the union of the three sets' intervals).
Over participants (:func:`paired_difference`): the mean paired difference, its Student-t
interval, a paired t test, and Cohen's :math:`d_z = \bar d / s_d` with the interval from the
noncentral t distribution. Undefined statistics are None (``n/a``), never 0.

References: Prins, N. & Kingdom, F. A. A. (2018). Applying the model-comparison approach to
test specific research hypotheses in psychophysical research using the Palamedes toolbox.
*Frontiers in Psychology* 9, 1250. Lakens, D. (2013). Calculating and reporting effect
sizes. *Frontiers in Psychology* 4, 863.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np
from numba import njit
from scipy import optimize, stats

from analysis._errors import AnalysisInputError
from protocols import PsychometricFit, fit_psychometric
from protocols._fitcore import CODES, fit_one, nll, score, solve
from protocols.fit import DEFAULT_LAPSE
from protocols.psi import PsiConfig, procedure_from_config
from protocols.psychometric import P_TWO_DOWN_ONE_UP, from_u, psychometric, to_u

__all__ = ["COMPARISON_COLUMNS", "TESTS", "Comparison", "Counts", "LRTest",
           "compare_conditions", "comparisons_table", "counts", "paired_difference"]

#: The lesser models, by name: whether the slope is shared too.
TESTS = {"threshold": False, "threshold+slope": True}
#: Their degrees of freedom against the fuller model.
_DF = {"threshold": 1, "threshold+slope": 2}


@dataclass(frozen=True)
class Counts:
    """Binomial counts per level of one condition: levels (ms), trials and correct."""

    levels: np.ndarray
    n_trials: np.ndarray
    n_correct: np.ndarray

    def __post_init__(self) -> None:
        lv = np.asarray(self.levels, np.float64).ravel()
        nn = np.asarray(self.n_trials, np.float64).ravel()
        kk = np.asarray(self.n_correct, np.float64).ravel()
        if not lv.size == nn.size == kk.size:
            raise AnalysisInputError(f"counts: levels, n_trials and n_correct differ in length "
                                     f"({lv.size}, {nn.size}, {kk.size})")
        if not np.isfinite(lv).all() or (nn < 0).any() or (kk < 0).any() or (kk > nn).any() \
                or (nn != np.rint(nn)).any() or (kk != np.rint(kk)).any():
            raise AnalysisInputError("counts: levels must be finite and counts whole numbers "
                                     "with 0 <= n_correct <= n_trials")
        object.__setattr__(self, "levels", lv)
        object.__setattr__(self, "n_trials", nn.astype(np.int64))
        object.__setattr__(self, "n_correct", kk.astype(np.int64))

    @property
    def n(self) -> int:
        return int(self.n_trials.sum())


def counts(levels_ms: Sequence[float] | np.ndarray,
           correct: Sequence[float] | np.ndarray) -> Counts:
    """Trials (a level and a 0/1 response each) pooled into :class:`Counts` per level."""
    x = np.asarray(levels_ms, np.float64).ravel()
    y = np.asarray(correct, np.float64).ravel()
    if x.shape != y.shape:
        raise AnalysisInputError(f"counts: {x.size} levels but {y.size} responses")
    lv, inv = np.unique(x, return_inverse=True)
    return Counts(lv, np.bincount(inv, minlength=lv.size),
                  np.rint(np.bincount(inv, weights=y, minlength=lv.size)))


@dataclass(frozen=True)
class LRTest:
    """One likelihood-ratio test of a lesser model against the fuller one.

    Attributes
    ----------
    test : {"threshold", "threshold+slope"}
    lr : float
        :math:`2(\\ell_1 - \\ell_0)`, >= 0.
    df : int
    p_bootstrap : float
        :math:`(1 + \\#\\{LR^* \\ge LR\\}) / (1 + B)`.
    p_chi2 : float
        The chi-square approximation (for reference).
    n_boot : int
    lr_boot : ndarray (B,)
    null_params : dict
        The fitted lesser model: ``threshold`` (shared), ``slope_a``, ``slope_b``,
        ``lapse_a``, ``lapse_b``.
    """

    test: str
    lr: float
    df: int
    p_bootstrap: float
    p_chi2: float
    n_boot: int
    lr_boot: np.ndarray = field(repr=False)
    null_params: dict[str, float]


@dataclass
class Comparison:
    """Condition B against condition A for one participant (:func:`compare_conditions`)."""

    fit_a: PsychometricFit
    fit_b: PsychometricFit
    tests: dict[str, LRTest]
    difference_ms: float
    ci_ms: tuple[float, float]
    ci_level: float
    flags: tuple[str, ...] = ()
    #: How the bootstrap data sets were made: ``procedure`` (the procedures run again) or
    #: ``levels`` (at the logged levels and trial counts).
    resampling: str = "levels"

    @property
    def threshold_a_ms(self) -> float:
        return self.fit_a.threshold()

    @property
    def threshold_b_ms(self) -> float:
        return self.fit_b.threshold()

    def row(self) -> dict[str, Any]:
        """The comparison as a row of ``comparisons.csv`` (no participant or names)."""
        out: dict[str, Any] = {
            "n_a": self.fit_a.n, "n_b": self.fit_b.n, "threshold_a_ms": self.threshold_a_ms,
            "threshold_b_ms": self.threshold_b_ms, "difference_ms": self.difference_ms,
            "ci_low_ms": self.ci_ms[0], "ci_high_ms": self.ci_ms[1]}
        for name, t in self.tests.items():
            key = name.replace("+", "_")
            out[f"lr_{key}"] = t.lr
            out[f"df_{key}"] = t.df
            out[f"p_boot_{key}"] = t.p_bootstrap
            out[f"p_chi2_{key}"] = t.p_chi2
        out["n_boot"] = next(iter(self.tests.values())).n_boot if self.tests else None
        out["resampling"] = self.resampling
        out["flags"] = "; ".join(self.flags)
        return out


# --------------------------------------------------------------------------- compiled core
@njit(cache=True)
def _joint_nll(code, ua, na, ka, ub, nb, kb, guess, pt, mp, th):
    return (nll(code, ua, na, ka, th[mp[0]], th[mp[1]], th[mp[2]], guess, pt)
            + nll(code, ub, nb, kb, th[mp[3]], th[mp[4]], th[mp[5]], guess, pt))


@njit(cache=True)
def _joint_fit(code, ua, na, ka, ub, nb, kb, guess, pt, lo3, hi3, mp, th, max_iter):
    """Minimise the joint NLL of two conditions over the reduced parameters ``th``.

    ``mp`` maps the six parameters (m, ln β, λ of A, then of B) to indices of ``th``:
    ``[0, 1, 2, 0, 3, 4]`` shares the threshold, ``[0, 1, 2, 0, 1, 3]`` the threshold and
    slope. The optimiser is that of :func:`protocols._fitcore.fit_one` (Fisher scoring,
    Levenberg-Marquardt damping, an active set for the box) on the reduced parameters.
    Returns the NLL (``th`` is updated in place).
    """
    d = th.shape[0]
    lo = np.empty(d)
    hi = np.empty(d)
    for i in range(6):
        lo[mp[i]] = lo3[i % 3]
        hi[mp[i]] = hi3[i % 3]
    for i in range(d):
        th[i] = min(max(th[i], lo[i]), hi[i])
    f = _joint_nll(code, ua, na, ka, ub, nb, kb, guess, pt, mp, th)
    g3 = np.empty(3)
    i3 = np.empty((3, 3))
    grad = np.empty(d)
    info = np.empty((d, d))
    mat = np.empty((d, d))
    step = np.empty(d)
    neg = np.empty(d)
    trial = np.empty(d)
    free = np.empty(d, np.bool_)
    mu = 1e-3
    for _it in range(max_iter):
        for i in range(d):
            grad[i] = 0.0
            for j in range(d):
                info[i, j] = 0.0
        for c in range(2):
            o = 3 * c
            if c == 0:
                score(code, ua, na, ka, th[mp[0]], th[mp[1]], th[mp[2]], guess, pt, g3, i3)
            else:
                score(code, ub, nb, kb, th[mp[3]], th[mp[4]], th[mp[5]], guess, pt, g3, i3)
            for a in range(3):
                grad[mp[o + a]] += g3[a]
                for e in range(3):
                    info[mp[o + a], mp[o + e]] += i3[a, e]
        any_free = False
        for i in range(d):
            at_lo = th[i] <= lo[i] and grad[i] > 0.0
            at_hi = th[i] >= hi[i] and grad[i] < 0.0
            free[i] = hi[i] > lo[i] and not (at_lo or at_hi)
            any_free = any_free or free[i]
            neg[i] = -grad[i]
        if not any_free:
            return f
        accepted = False
        f_new = f
        for _ in range(40):
            for i in range(d):
                for j in range(d):
                    mat[i, j] = info[i, j]
                mat[i, i] += mu * info[i, i] + 1e-12
            if not solve(mat, neg, free, step):
                mu *= 10.0
                continue
            for i in range(d):
                trial[i] = min(max(th[i] + step[i], lo[i]), hi[i])
            f_new = _joint_nll(code, ua, na, ka, ub, nb, kb, guess, pt, mp, trial)
            if f_new <= f:
                accepted = True
                break
            mu *= 8.0
        if not accepted:
            return f
        moved = 0.0
        for i in range(d):
            moved = max(moved, abs(trial[i] - th[i]))
            th[i] = trial[i]
        done = f - f_new < 1e-9 * (1.0 + abs(f)) and (mu <= 1e-2 or moved < 1e-7)
        f = f_new
        mu = max(mu * 0.2, 1e-10)
        if done:
            return f
    return f


@njit(cache=True)
def _null_start(th6, tie, which, out):
    """A start of the lesser model from six parameters: the threshold of A (``which`` 0),
    of B (1) or their mean (2); a shared slope is the mean of the two."""
    out[0] = th6[0] if which == 0 else (th6[3] if which == 1 else 0.5 * (th6[0] + th6[3]))
    if tie:
        out[1] = 0.5 * (th6[1] + th6[4])
        out[2] = th6[2]
        out[3] = th6[5]
    else:
        out[1] = th6[1]
        out[2] = th6[2]
        out[3] = th6[4]
        out[4] = th6[5]


@njit(cache=True)
def _fit_pair(code, ua, na, ka, ub, nb, kb, guess, pt, lo3, hi3, full0, null0, mp, tie,
              max_iter, full, null):
    """Both models on one data set: the fuller from ``full0`` (and from the lesser fit's
    end), the lesser from ``null0`` and from the fuller fit's thresholds. Returns
    (NLL fuller, NLL lesser); ``full`` (6) and ``null`` hold the ends."""
    d = null.shape[0]
    for i in range(6):
        full[i] = full0[i]
    fa = fit_one(code, ua, na, ka, guess, pt, lo3, hi3, full[0:3], max_iter)[0]
    fb = fit_one(code, ub, nb, kb, guess, pt, lo3, hi3, full[3:6], max_iter)[0]
    f1 = fa + fb
    best = np.inf
    cand = np.empty(d)
    for s in range(4):
        if s == 0:
            for i in range(d):
                cand[i] = null0[i]
        else:
            _null_start(full, tie, s - 1, cand)
        f = _joint_fit(code, ua, na, ka, ub, nb, kb, guess, pt, lo3, hi3, mp, cand, max_iter)
        if f < best:
            best = f
            for i in range(d):
                null[i] = cand[i]
    # The fuller model nests the lesser: from the lesser end it can only do better.
    alt = np.empty(6)
    for i in range(6):
        alt[i] = null[mp[i]]
    ga = fit_one(code, ua, na, ka, guess, pt, lo3, hi3, alt[0:3], max_iter)[0]
    gb = fit_one(code, ub, nb, kb, guess, pt, lo3, hi3, alt[3:6], max_iter)[0]
    if ga + gb < f1:
        f1 = ga + gb
        for i in range(6):
            full[i] = alt[i]
    return f1, best


@njit(cache=True)
def _refit_many(code, ua, na_rows, ka_rows, ub, nb_rows, kb_rows, guess, pt, lo3, hi3, full0,
                null0, mp, tie, max_iter, lr_out):
    """LR of each bootstrap row (``n*_rows``/``k*_rows``: B x levels; a level a row did not
    present has n = 0), both models refitted."""
    full = np.empty(6)
    null = np.empty(null0.shape[0])
    for r in range(ka_rows.shape[0]):
        f1, f0 = _fit_pair(code, ua, na_rows[r], ka_rows[r], ub, nb_rows[r], kb_rows[r], guess,
                           pt, lo3, hi3, full0, null0, mp, tie, max_iter, full, null)
        lr_out[r] = max(0.0, 2.0 * (f0 - f1))


# --------------------------------------------------------------------------- Python API
def _rerun(cfgs: Sequence[Any], threshold_ms: float, slope: float, lapse: float,
           function: str, guess: float, pt: float, n_boot: int, rng: np.random.Generator
           ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """``n_boot`` runs of the procedures ``cfgs`` answered by the model: the u values of
    every level any run presented, and per run its trials and correct responses there."""
    cache: dict[float, float] = {}

    def p_correct(level: float) -> float:
        p = cache.get(level)
        if p is None:
            p = cache[level] = float(psychometric(max(level, 0.0), threshold_ms, slope,
                                                  function=function,  # type: ignore[arg-type]
                                                  guess=guess, lapse=lapse, p_threshold=pt))
        return p

    runs: list[tuple[np.ndarray, np.ndarray]] = []
    for _ in range(n_boot):
        lv: list[float] = []
        ok: list[bool] = []
        for cfg in cfgs:
            proc = procedure_from_config(cfg)
            while not proc.finished:
                level = proc.level
                correct = bool(rng.random() < p_correct(level))
                lv.append(level)
                ok.append(correct)
                proc.update(correct)
        runs.append((np.asarray(lv), np.asarray(ok)))
    levels = np.unique(np.concatenate([r[0] for r in runs]))
    n_rows = np.zeros((n_boot, levels.size), np.int64)
    k_rows = np.zeros((n_boot, levels.size), np.int64)
    for i, (lv_i, ok_i) in enumerate(runs):
        j = np.searchsorted(levels, lv_i)
        n_rows[i] = np.bincount(j, minlength=levels.size)
        k_rows[i] = np.bincount(j, weights=ok_i, minlength=levels.size).astype(np.int64)
    return to_u(function, levels), n_rows.astype(np.float64), k_rows.astype(np.float64)


def _theta(fit: PsychometricFit) -> np.ndarray:
    p = fit.params
    return np.array([float(to_u(fit.function, p["threshold"])), math.log(p["slope"]),
                     p["lapse"]])


def _mapping(tie: bool) -> np.ndarray:
    return np.array([0, 1, 2, 0, 1, 3] if tie else [0, 1, 2, 0, 3, 4], np.int64)


def _pct(values: np.ndarray, level: float) -> tuple[float, float]:
    lo, hi = np.quantile(values, [(1 - level) / 2, (1 + level) / 2])
    return float(lo), float(hi)


def compare_conditions(a: Counts, b: Counts, *, function: str = "weibull",
                       lapse: float | tuple[float, float] = DEFAULT_LAPSE,
                       p_threshold: float = P_TWO_DOWN_ONE_UP,
                       stimulus_range: tuple[float, float] | None = None,
                       n_boot: int = 200, seed: int = 0,
                       tests: Sequence[str] = tuple(TESTS), ci_level: float = 0.95,
                       ci_boot: int | None = None, expanded: bool = True,
                       fits: tuple[PsychometricFit, PsychometricFit] | None = None,
                       procedures: tuple[Sequence[Any], Sequence[Any]] | None = None
                       ) -> Comparison:
    """Compare condition B with condition A of one participant (see the module notes).

    Parameters
    ----------
    a, b : Counts
        Each condition's trials pooled by level.
    function, lapse, p_threshold, stimulus_range
        The model, as :func:`protocols.fit_psychometric` takes them (both conditions share
        the stimulus range: by default that of all their levels).
    n_boot : int
        Bootstrap data sets of the likelihood-ratio p-value (default 200).
    seed : int
    tests : sequence of {"threshold", "threshold+slope"}
    ci_level : float
        Coverage of the difference's interval.
    ci_boot : int, optional
        Bootstrap samples of each condition's fit for that interval (default ``n_boot``).
    expanded : bool
        Expand those bootstraps over the slope (as the study's threshold intervals).
    fits : (PsychometricFit, PsychometricFit), optional
        The two conditions' fits, where they exist already (same model and range).
    procedures : (configs A, configs B), optional
        Each condition's adaptive procedures (``StaircaseConfig``/``PsiConfig``): each
        bootstrap data set runs them again, answered by the fitted lesser model, so that the
        levels are chosen as the experiment chose them (see "Resampling" in the module
        notes). None: the logged levels with their logged trial counts (data of constant
        stimuli).

    Raises
    ------
    AnalysisInputError
        Bad options; a condition without trials.
    """
    for name in tests:
        if name not in TESTS:
            raise AnalysisInputError(f"compare: test {name!r} is not one of "
                                     f"{', '.join(TESTS)}")
    if not isinstance(n_boot, int) or n_boot < 1:
        raise AnalysisInputError(f"compare: n_boot must be an integer >= 1, got {n_boot!r}")
    if not 0 < ci_level < 1:
        raise AnalysisInputError(f"compare: ci_level must be in (0, 1), got {ci_level!r}")
    for nm, c in (("A", a), ("B", b)):
        if c.n == 0:
            raise AnalysisInputError(f"compare: condition {nm} has no trials")
    if stimulus_range is None:
        stimulus_range = (float(min(a.levels.min(), b.levels.min())),
                          float(max(a.levels.max(), b.levels.max())))
    if fits is None:
        fa, fb = (fit_psychometric(c.levels, c.n_correct, n_trials=c.n_trials,
                                   function=function,  # type: ignore[arg-type]
                                   lapse=lapse, p_threshold=p_threshold,
                                   stimulus_range=stimulus_range,
                                   n_boot=ci_boot or n_boot, seed=seed + i)
                  for i, c in enumerate((a, b)))
    else:
        fa, fb = fits
    code = CODES[fa.function]
    lo3 = np.asarray(fa._lo, np.float64)  # the study's bounds, as fit_psychometric set them
    hi3 = np.asarray(fa._hi, np.float64)
    ua, ub = to_u(fa.function, fa.levels), to_u(fa.function, fb.levels)
    na, nb, ka, kb = fa.n_trials, fb.n_trials, fa.n_correct, fb.n_correct
    full0 = np.concatenate([_theta(fa), _theta(fb)])
    guess, pt = fa.guess, fa.p_threshold
    flags = [f"A: {f}" for f in fa.flags] + [f"B: {f}" for f in fb.flags]
    out: dict[str, LRTest] = {}
    for ti, name in enumerate(tests):
        tie = TESTS[name]
        mp = _mapping(tie)
        # The observed data: the lesser model from many thresholds across the range.
        best_f, best = np.inf, np.empty(0)
        d = 4 if tie else 5
        starts = []
        for which in (0, 1, 2):
            s = np.empty(d)
            _null_start(full0, tie, which, s)
            starts.append(s)
        for m in np.linspace(lo3[0], hi3[0], 13):
            s = starts[2].copy()
            s[0] = m
            starts.append(s)
        for s in starts:
            f = _joint_fit(code, ua, na, ka, ub, nb, kb, guess, pt, lo3, hi3, mp, s, 500)
            if f < best_f - 1e-12:
                best_f, best = f, s
        full = np.empty(6)
        null = np.empty(d)
        f1, f0 = _fit_pair(code, ua, na, ka, ub, nb, kb, guess, pt, lo3, hi3, full0, best,
                           mp, tie, 500, full, null)
        f1 = min(f1, -fa.loglik - fb.loglik)
        lr = max(0.0, 2.0 * (f0 - f1))
        th = float(from_u(fa.function, np.array([null[0]]))[0])
        sl_a, sl_b = math.exp(null[1]), math.exp(null[1] if tie else null[3])
        la, lb = (null[2], null[3]) if tie else (null[2], null[4])
        rng = np.random.default_rng([seed, 7, ti, n_boot])
        if procedures is None:  # the logged levels, each with its logged number of trials
            pa = psychometric(fa.levels, th, sl_a, function=fa.function, guess=guess,
                              lapse=la, p_threshold=pt)
            pb = psychometric(fb.levels, th, sl_b, function=fa.function, guess=guess,
                              lapse=lb, p_threshold=pt)
            ka_rows = rng.binomial(na, pa, size=(n_boot, na.size)).astype(np.int64)
            kb_rows = rng.binomial(nb, pb, size=(n_boot, nb.size)).astype(np.int64)
            uab, na_rows, nb_rows = (ua, ub), np.tile(na, (n_boot, 1)), np.tile(nb, (n_boot, 1))
        else:  # the procedures run again, answered by the fitted lesser model
            la_, lb_ = (_rerun(procedures[i], th, sl, lam, fa.function, guess, pt, n_boot, rng)
                        for i, (sl, lam) in enumerate(((sl_a, la), (sl_b, lb))))
            (ua_b, na_rows, ka_rows), (ub_b, nb_rows, kb_rows) = la_, lb_
            uab = (ua_b, ub_b)
        lr_boot = np.empty(n_boot)
        _refit_many(code, uab[0], na_rows, ka_rows, uab[1], nb_rows, kb_rows, guess, pt, lo3,
                    hi3, full0, null, mp, tie, 200, lr_boot)
        df = _DF[name]
        # LR* >= LR, with a tolerance for the optimiser's (identical data: LR ~ 1e-9)
        p_boot = (1 + int(np.count_nonzero(lr_boot >= lr - 1e-6))) / (1 + n_boot)
        out[name] = LRTest(name, lr, df, p_boot, float(stats.chi2.sf(lr, df)), n_boot,
                           lr_boot, {"threshold": th, "slope_a": sl_a, "slope_b": sl_b,
                                     "lapse_a": float(la), "lapse_b": float(lb)})
    diff = fb.threshold() - fa.threshold()
    nb_ci = ci_boot or n_boot
    if expanded:
        sets_a, sets_b = fa.expanded_bootstrap(nb_ci), fb.expanded_bootstrap(nb_ci)
    else:
        sets_a, sets_b = [fa.bootstrap(nb_ci)], [fb.bootstrap(nb_ci)]
    ends = [_pct(sb.thresholds - sa.thresholds, ci_level)
            for sa, sb in zip(sets_a, sets_b, strict=True)]
    ci = (min(e[0] for e in ends), max(e[1] for e in ends))
    return Comparison(fa, fb, out, float(diff), ci, float(ci_level), tuple(flags),
                      "levels" if procedures is None else "procedure")


def _dz_ci(d: float, n: int, level: float) -> tuple[float | None, float | None]:
    """The interval of Cohen's d_z from the noncentral t distribution of d_z·√n."""
    t = d * math.sqrt(n)
    df = n - 1

    def at(q: float) -> float | None:
        def f(ncp: float) -> float:
            return float(stats.nct.cdf(t, df, ncp)) - q
        lo, hi = t - 10.0 - abs(t), t + 10.0 + abs(t)
        try:
            return float(optimize.brentq(f, lo, hi)) / math.sqrt(n)
        except ValueError:
            return None

    return at((1 + level) / 2), at((1 - level) / 2)


def paired_difference(diffs: Sequence[float] | np.ndarray, level: float = 0.95
                      ) -> dict[str, Any]:
    """Group statistics of paired differences (B - A per participant).

    Returns ``n``, ``mean_ms``, ``sd_ms``, ``ci_low_ms``, ``ci_high_ms`` (Student t),
    ``t``, ``df``, ``p_t`` (two-sided paired t test), ``d_z``, ``d_z_ci_low``,
    ``d_z_ci_high`` and ``flags``; None where undefined (fewer than two differences, or no
    spread).
    """
    x = np.asarray(diffs, np.float64).ravel()
    x = x[np.isfinite(x)]
    n = int(x.size)
    out: dict[str, Any] = {"n": n, "mean_ms": float(x.mean()) if n else None, "sd_ms": None,
                           "ci_low_ms": None, "ci_high_ms": None, "t": None, "df": None,
                           "p_t": None, "d_z": None, "d_z_ci_low": None,
                           "d_z_ci_high": None, "flags": ""}
    if n < 2:
        out["flags"] = ("no participant with both conditions" if n == 0 else
                        "one participant: no SD, interval or effect size")
        return out
    sd = float(x.std(ddof=1))
    mean = float(x.mean())
    out.update(sd_ms=sd, df=n - 1)
    h = float(stats.t.ppf((1 + level) / 2, n - 1)) * sd / math.sqrt(n)
    out.update(ci_low_ms=mean - h, ci_high_ms=mean + h)
    if sd == 0:
        out["flags"] = "no spread of the differences: no t test or effect size"
        return out
    t = mean / (sd / math.sqrt(n))
    dz = mean / sd
    lo, hi = _dz_ci(dz, n, level)
    out.update(t=t, p_t=float(2 * stats.t.sf(abs(t), n - 1)), d_z=dz, d_z_ci_low=lo,
               d_z_ci_high=hi)
    return out


# --------------------------------------------------------------------------- comparisons.csv
#: The columns of ``comparisons.csv``, in order.
COMPARISON_COLUMNS = (
    "participant", "session", "method", "condition_a", "condition_b", "n_a", "n_b",
    "threshold_a_ms", "threshold_b_ms", "difference_ms", "ci_low_ms", "ci_high_ms",
    "lr_threshold", "df_threshold", "p_boot_threshold", "p_chi2_threshold",
    "lr_threshold_slope", "df_threshold_slope", "p_boot_threshold_slope",
    "p_chi2_threshold_slope", "n_boot", "n", "sd_ms", "t", "df", "p_t", "d_z", "d_z_ci_low",
    "d_z_ci_high", "flags", "excluded", "resampling",
)


def comparisons_table(study: Any, thresholds: Any, fits: dict[tuple[str, int, str], Any],
                      opts: Any, *, n_boot: int = 200) -> Any:
    """``comparisons.csv``: per participant, session and pair of conditions (A before B in
    the study's order) the ML fits compared (:func:`compare_conditions`), and per pair a
    ``group`` row: the paired differences over participants (:func:`paired_difference`; each
    participant's mean over sessions) of the estimates the group statistics use (both
    conditions' rows ``all`` not excluded). Empty (the columns only) without conditions.
    """
    import pandas as pd

    from analysis.estimates import _seed, fit_key

    rows: list[dict[str, Any]] = []
    method = opts.method
    comb = thresholds[(thresholds["staircase"].astype(str) == "all")
                      & (thresholds["method"] == method)]
    names: list[str] = []
    for sd in study.sessions:
        for c in getattr(sd.study, "condition_names", ()) or ():
            if c not in names:
                names.append(c)
    pairs = [(a, b) for i, a in enumerate(names) for b in names[i + 1:]]
    for a, b in pairs:
        diffs: dict[str, list[float]] = {}
        left: list[str] = []
        for sd in study.sessions:
            fa = fits.get((sd.participant, sd.session, fit_key(a)))
            fb = fits.get((sd.participant, sd.session, fit_key(b)))
            if fa is None or fb is None:
                continue
            who = f"sub-{sd.participant}/ses-{sd.session}"
            base = {"participant": sd.participant, "session": str(sd.session),
                    "method": method, "condition_a": a, "condition_b": b}
            if fa.n == 0 or fb.n == 0:
                rows.append({**base, "n_a": fa.n, "n_b": fb.n,
                             "flags": "no trials in a condition: no comparison",
                             "excluded": "no trials"})
                left.append(f"{who} (no trials)")
                continue
            pa, pb = ([sd.study.staircases[i] for i in sd.study.condition(c).staircases]
                      for c in (a, b))
            procs = (pa, pb)
            cmp_ = compare_conditions(
                Counts(fa.levels, fa.n_trials, fa.n_correct),
                Counts(fb.levels, fb.n_trials, fb.n_correct), n_boot=n_boot,
                seed=_seed(opts, sd.participant, sd.session, f"{a}|{b}"),
                ci_level=opts.ci_level, ci_boot=fa.n_boot, expanded=opts.expanded,
                fits=(fa, fb), procedures=None if any(
                    isinstance(c, PsiConfig) for p in procs for c in p) else procs)
            why = []
            for cond in (a, b):
                sel = comb[(comb["participant"].astype(str) == sd.participant)
                           & (comb["session"].astype(int) == sd.session)
                           & (comb["condition"].astype(str) == cond)]
                ex = str(sel["excluded"].iloc[0]) if len(sel) and "excluded" in sel \
                    and pd.notna(sel["excluded"].iloc[0]) else ""
                if ex:
                    why.append(f"{cond}: {ex}")
            rows.append({**base, **cmp_.row(), "excluded": "; ".join(why)})
            if why:
                left.append(f"{who} ({'; '.join(why)})")
            else:
                diffs.setdefault(sd.participant, []).append(cmp_.difference_ms)
        per = [float(np.mean(v)) for v in diffs.values()]
        g = paired_difference(per, opts.ci_level)
        flags = [g.pop("flags")] + ([f"{len(left)} left out: " + "; ".join(left)]
                                    if left else [])
        rows.append({"participant": "group", "session": "all", "method": method,
                     "condition_a": a, "condition_b": b, "difference_ms": g.pop("mean_ms"),
                     **g, "flags": "; ".join(f for f in flags if f), "excluded": ""})
    return pd.DataFrame(rows, columns=list(COMPARISON_COLUMNS))
