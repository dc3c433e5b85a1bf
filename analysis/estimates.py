"""Per-session thresholds: reversal averages and maximum-likelihood fits with bootstrap CIs.

For each session, :func:`session_thresholds` gives rows of ``thresholds.csv``:

``reversals``
    Per staircase, the mean of its last K counted reversals (K from ``--reversals`` or the
    study's ``reversals_used``), after skipping the first k; and, as staircase ``all``, the
    mean of the staircases' estimates (the design's estimate). These rows have an SD but no
    confidence interval: successive reversals of one staircase are correlated, so an interval
    from their SD would be too narrow. The ML rows carry the interval. A staircase without a
    counted reversal has no reversal threshold (``n/a``, flagged ``few_reversals``): the rule
    of :func:`protocols.staircase_threshold`, which ``latency-lab session`` prints too; the
    row ``all`` is then the mean of the other staircases, flagged.
``ml_<function>``
    A maximum-likelihood fit (:func:`protocols.fit.fit_psychometric`) of all main-phase trials
    (staircase ``all``) and, optionally, of each staircase's trials, with the guess rate 0.5,
    the lapse rate free in [0, 0.06] (or fixed), the threshold bounded by the staircases'
    floor and ceiling, and a bootstrap confidence interval (by default the expanded
    parametric interval, 1000 samples per set).

The threshold's proportion correct defaults to the staircases' own target: for an
n-down-1-up rule, :math:`p = 2^{-1/n}` (70.7 % for 2-down-1-up).

Every row's ``flags`` say why its estimate may mislead, one code each (:mod:`analysis.flags`).

Conditions
----------
A study with ``[[conditions]]`` gets its rows ``all`` per condition: the reversal row
``all`` is the mean of the condition's staircases, and the ML row ``all`` fits the trials of
the condition's staircases together; every row names its ``condition`` (the staircase's).
Without conditions ``condition`` is "" (empty in ``thresholds.csv``, ``n/a`` in the BIDS
export) and the rows are as before.
"""

from __future__ import annotations

import math
import zlib
from dataclasses import dataclass, fields
from typing import Any

import numpy as np

from analysis._errors import AnalysisInputError
from analysis.flags import fit_flags, join_flags, staircase_flags
from analysis.load import SessionData
from protocols import PsychometricFit, StudyConfig, fit_psychometric, staircase_threshold
from protocols.bayes import fit_bayes
from protocols.fit import DEFAULT_LAPSE
from protocols.psi import PsiConfig
from protocols.psychometric import FUNCTIONS

__all__ = ["THRESHOLD_COLUMNS", "TOTAL_COLUMNS", "AnalysisOptions", "condition_of", "fit_key",
           "session_thresholds", "target_p"]

#: The columns of ``thresholds.csv``, in order (the first eight are the stable interface).
THRESHOLD_COLUMNS = (
    "participant", "session", "staircase", "method", "threshold_ms", "ci_low_ms",
    "ci_high_ms", "flags", "sd_ms", "n_trials", "n_reversals", "p_threshold", "slope",
    "lapse", "deviance", "deviance_p", "true_threshold_ms", "baseline_ms", "flagged_trials",
    "excluded", "condition", "posterior_median_ms",
)
#: The columns ``--total-latency`` adds to ``thresholds.csv``: the threshold and its interval
#: as total latency (the session's baseline plus the injected latency); empty where the
#: session has no baseline.
TOTAL_COLUMNS = ("total_threshold_ms", "total_ci_low_ms", "total_ci_high_ms")


@dataclass(frozen=True)
class AnalysisOptions:
    """How thresholds are estimated. Every field is checked; errors name the field.

    Attributes
    ----------
    reversals : int or None
        Reversals averaged (the last K); None: the study config's ``reversals_used``.
    skip : int
        Reversals skipped at the start of each staircase.
    function : {"weibull", "logistic", "normal"}
    lapse : float or (float, float)
        Fixed lapse rate, or its bounds (default free in [0, 0.06]).
    p_threshold : float or None
        Proportion correct of the threshold; None: the staircases' target.
    n_boot : int
        Bootstrap samples per set.
    ci_level : float
    ci_kind : {"parametric", "nonparametric"}
    expanded : bool
        Expand the parametric interval over the slope (see
        :meth:`protocols.PsychometricFit.expanded_bootstrap`).
    per_staircase_fits : bool
        Fit each staircase alone as well as all trials together.
    seed : int
        Seed of the bootstrap samples (each session's are derived from it).
    total_latency : bool
        Report thresholds as total latency (the session's baseline plus the injected
        latency) as well as injected: :data:`TOTAL_COLUMNS` in ``thresholds.csv`` and
        ``total:<method>`` rows in ``summary.csv``.
    reference : (mean_ms, sd_ms) or (mean_ms, sd_ms, n), optional
        A published group result to show beside the group's (``--reference-ms 15.0,3.1``;
        the paper's is :data:`analysis.PAPER`). None: no reference is shown, unless the
        study config of the sessions names one (``analysis.reference_ms``).
    bayes : bool
        Beside each pooled ML fit, a Bayesian fit with psignifit 4's priors
        (:func:`protocols.bayes.fit_bayes`): rows of method ``bayes_<function>`` with the
        MAP threshold (psignifit's), its credible interval and ``posterior_median_ms``.
    overdispersion : bool
        The Bayesian fit models overdispersion as psignifit does (a beta-binomial with its
        eta fitted; default), or not (binomial, ``--bayes-binomial``).
    compare_boot : int
        Bootstrap data sets of each likelihood-ratio test between conditions
        (:mod:`analysis.compare`; ``--compare-bootstrap``, default 200).
    """

    reversals: int | None = None
    skip: int = 0
    function: str = "weibull"
    lapse: float | tuple[float, float] = DEFAULT_LAPSE
    p_threshold: float | None = None
    n_boot: int = 1000
    ci_level: float = 0.95
    ci_kind: str = "parametric"
    expanded: bool = True
    per_staircase_fits: bool = True
    seed: int = 0
    total_latency: bool = False
    reference: tuple[float, ...] | None = None
    compare_boot: int = 200
    #: Add a Bayesian fit of each pooled fit's trials (``--bayes``; rows ``bayes_<function>``).
    bayes: bool = False
    #: The Bayesian fit's overdispersion: psignifit's beta-binomial (True, its default) or
    #: binomial (False, ``--bayes-binomial``: eta fixed at 0).
    overdispersion: bool = True

    def __post_init__(self) -> None:
        def bad(name: str, why: str) -> AnalysisInputError:
            return AnalysisInputError(f"analysis option {name}: {why}, got "
                                      f"{getattr(self, name)!r}")

        if self.reversals is not None and (not isinstance(self.reversals, int)
                                           or self.reversals < 1):
            raise bad("reversals", "must be an integer >= 1")
        if not isinstance(self.skip, int) or self.skip < 0:
            raise bad("skip", "must be an integer >= 0")
        if self.function not in FUNCTIONS:
            raise bad("function", f"must be one of {', '.join(FUNCTIONS)}")
        lam = self.lapse if isinstance(self.lapse, tuple) else (self.lapse, self.lapse)
        if not (len(lam) == 2 and 0 <= lam[0] <= lam[1] < 0.5):
            raise bad("lapse", "must be a number or (low, high) in [0, 0.5)")
        if self.p_threshold is not None and not 0.5 < self.p_threshold < 1 - lam[1]:
            raise bad("p_threshold", "must lie between 0.5 and 1 - lapse")
        if not isinstance(self.n_boot, int) or self.n_boot < 10:
            raise bad("n_boot", "must be an integer >= 10")
        if not isinstance(self.compare_boot, int) or self.compare_boot < 1:
            raise bad("compare_boot", "must be an integer >= 1")
        if not 0 < self.ci_level < 1:
            raise bad("ci_level", "must be in (0, 1)")
        if self.ci_kind not in ("parametric", "nonparametric"):
            raise bad("ci_kind", "must be parametric or nonparametric")
        if self.expanded and self.ci_kind != "parametric":
            object.__setattr__(self, "expanded", False)
        if self.reference is not None:
            ref = tuple(self.reference)
            ok = len(ref) in (2, 3) and all(isinstance(v, int | float) and math.isfinite(v)
                                            for v in ref) and ref[1] >= 0
            if ok and len(ref) == 3:
                ok = float(ref[2]).is_integer() and ref[2] >= 1
            if not ok:
                raise bad("reference", "must be (mean_ms, sd_ms) or (mean_ms, sd_ms, n), "
                          "finite, with sd_ms >= 0 and n a whole number >= 1")
            object.__setattr__(self, "reference", ref)

    @property
    def reference_dict(self) -> dict[str, Any] | None:
        """The reference as ``{"mean_ms", "sd_ms", "n"}`` (n None if not given), or None."""
        if self.reference is None:
            return None
        r = self.reference
        return {"mean_ms": float(r[0]), "sd_ms": float(r[1]),
                "n": int(r[2]) if len(r) > 2 else None}

    def to_dict(self) -> dict[str, Any]:
        return {f.name: getattr(self, f.name) for f in fields(self)}

    @property
    def method(self) -> str:
        return f"ml_{self.function}"


def target_p(study: StudyConfig) -> float:
    """The proportion correct that the study's staircases converge on.

    An n-down-1-up staircase steps down after n correct responses in a row and up after any
    wrong one, so it is in equilibrium where :math:`p^n = 1 - p^n`: :math:`p = 2^{-1/n}`
    (Levitt 1971). For rules with more than one wrong response to step up, the equilibrium
    is taken where runs of :math:`n_d` correct and of :math:`n_u` wrong responses are equally
    likely, :math:`p^{n_d} = (1-p)^{n_u}` (solved by bisection). Staircases with different
    rules give the mean of their targets.
    """
    ps = []
    for c in study.staircases:
        if isinstance(c, PsiConfig):  # a psi procedure's threshold is its own p_threshold
            ps.append(c.p_threshold)
            continue
        nd, nu = c.n_down, c.n_up
        if nu == 1:
            ps.append(0.5 ** (1.0 / nd))
            continue
        lo, hi = 0.0, 1.0
        for _ in range(100):  # p^nd - (1-p)^nu increases with p
            mid = 0.5 * (lo + hi)
            if mid**nd < (1 - mid) ** nu:
                lo = mid
            else:
                hi = mid
        ps.append(0.5 * (lo + hi))
    return float(np.mean(ps))


def _seed(opts: AnalysisOptions, participant: str, session: int, staircase: str) -> int:
    return (opts.seed * 1_000_003
            + zlib.crc32(f"{participant}/{session}/{staircase}".encode())) % 2**32


def _fit_row(base: dict[str, Any], fit: PsychometricFit, opts: AnalysisOptions,
             staircase: str, extra_flags: list[str]) -> dict[str, Any]:
    row = dict(base, staircase=staircase, method=opts.method, n_reversals=None, sd_ms=None)
    row["threshold_ms"] = fit.threshold()
    row["p_threshold"] = fit.p_threshold
    row["slope"] = fit.params["slope"]
    row["lapse"] = fit.params["lapse"]
    row["deviance"] = fit.deviance
    row["n_trials"] = fit.n
    ci: tuple[float, float] | None = None
    if fit.n:
        ci = fit.ci(level=opts.ci_level, kind=opts.ci_kind,  # type: ignore[arg-type]
                    expanded=opts.expanded)
        row["ci_low_ms"], row["ci_high_ms"] = ci
        row["deviance_p"] = fit.deviance_p()
    else:
        row["ci_low_ms"], row["ci_high_ms"] = fit.stimulus_range
        row["deviance_p"] = None
    row["flags"] = join_flags(fit_flags(fit, ci, row["deviance_p"]) + extra_flags)
    return row


def _posterior_row(base: dict[str, Any], tr: Any, cfg: PsiConfig, p_t: float
                   ) -> dict[str, Any]:
    """A psi procedure's row: its posterior mean threshold and 95 % credible interval."""
    est = tr.posterior
    flags = staircase_flags(tr, cfg)  # type: ignore[arg-type]
    if est is not None and (est.ci_low_ms <= cfg.floor_ms + 1e-9
                            or est.ci_high_ms >= cfg.ceiling_ms - 1e-9):
        flags.append(f"ci_at_stimulus_bound (the credible interval {est.ci_low_ms:.1f} to "
                     f"{est.ci_high_ms:.1f} ms reaches the grid's bounds)")
    return dict(base, staircase=str(tr.index), method="posterior",
                threshold_ms=None if est is None else est.threshold_ms,
                ci_low_ms=None if est is None else est.ci_low_ms,
                ci_high_ms=None if est is None else est.ci_high_ms,
                flags=join_flags(flags if est is not None else ["no_trials (no trials)"]),
                sd_ms=None if est is None else est.sd_ms,
                n_trials=int(tr.levels_ms.size), n_reversals=None, p_threshold=p_t,
                slope=None if est is None else est.slope,
                lapse=None if est is None else est.lapse, deviance=None, deviance_p=None)


def _reversal_flag(flag: str, who: str = "") -> list[str]:
    """The shared rule's flag (:func:`protocols.staircase_threshold`) as a coded flag."""
    if not flag:
        return []
    return [f"{'no_trials' if flag == 'no trials' else 'few_reversals'} ({who}{flag})"]


def condition_of(study: StudyConfig, index: int) -> str:
    """The condition of staircase ``index`` ("" where the study has none)."""
    of = getattr(study, "condition_of", None)
    return str(of(index)) if callable(of) else ""


def fit_key(condition: str, staircase: str = "all") -> str:
    """The key of a fit in :func:`session_thresholds`' dict: the staircase (``"all"``,
    ``"0"``, ...), and for the pooled fit of a condition ``"<condition>:all"``."""
    return f"{condition}:{staircase}" if condition and staircase == "all" else staircase


def session_thresholds(sd: SessionData, opts: AnalysisOptions | None = None, *,
                       true_threshold_ms: float | None = None
                       ) -> tuple[list[dict[str, Any]], dict[str, PsychometricFit]]:
    """Rows of ``thresholds.csv`` for one session, and the fits by staircase (``"all"``, ...;
    a condition's pooled fit under ``"<condition>:all"``, :func:`fit_key`).

    Every threshold is finite or None (a staircase without reversals has no reversal
    threshold: :func:`protocols.staircase_threshold`, the rule ``latency-lab session`` uses
    too); a row whose estimate may mislead has ``flags`` saying why (:mod:`analysis.flags`).
    """
    opts = opts or AnalysisOptions()
    k = opts.reversals or sd.study.reversals_used
    p_t = opts.p_threshold or target_p(sd.study)
    base = {"participant": sd.participant, "session": sd.session,
            "true_threshold_ms": true_threshold_ms, "baseline_ms": sd.baseline_ms,
            "flagged_trials": sd.flagged_trials}
    rows: list[dict[str, Any]] = []
    fits: dict[str, PsychometricFit] = {}
    by_cond: dict[str, list[Any]] = {}
    for tr in sd.tracks:
        by_cond.setdefault(condition_of(sd.study, tr.index), []).append(tr)
    for cond, tracks in (by_cond or {"": []}).items():
        got, f = _condition_rows(sd, opts, dict(base, condition=cond), tracks, k, p_t,
                                 several=len(tracks) > 1)
        rows += got
        fits.update(f)
    for r in rows:
        for key in ("threshold_ms", "ci_low_ms", "ci_high_ms"):
            v = r.get(key)
            if v is not None and not math.isfinite(v):  # pragma: no cover - a bug guard
                raise AssertionError(f"non-finite {key} for {r}")
    return rows, fits


def _condition_rows(sd: SessionData, opts: AnalysisOptions, base: dict[str, Any],
                    tracks: list[Any], k: int, p_t: float, *, several: bool
                    ) -> tuple[list[dict[str, Any]], dict[str, PsychometricFit]]:
    """The rows and fits of one condition's staircases (all of them, without conditions)."""
    cond = str(base["condition"])
    rows: list[dict[str, Any]] = []
    estimates = []
    used_levels = []
    all_flags: list[str] = []  # the staircases' flags, named, for the rows of "all"
    track_flags: dict[str, list[str]] = {}
    rev_named: list[str] = []
    psi_rows: list[dict[str, Any]] = []
    for tr in tracks:
        cfg = sd.study.staircases[tr.index]
        if isinstance(cfg, PsiConfig):  # no reversals: its posterior threshold
            psi_rows.append(_posterior_row(base, tr, cfg, p_t))
            continue
        est = staircase_threshold(tr.reversal_levels_ms, n_trials=int(tr.levels_ms.size),
                                  last=k, skip=opts.skip)
        own = staircase_flags(tr, cfg)
        track_flags[str(tr.index)] = own
        named = staircase_flags(tr, cfg, name=str(tr.index))
        all_flags += named
        if est.defined:
            estimates.append(est.threshold_ms)
        pool = tr.reversal_levels_ms[opts.skip:]
        used_levels.append(pool[-k:] if pool.size else pool)
        rows.append(dict(base, staircase=str(tr.index), method="reversals",
                         threshold_ms=est.threshold_ms if est.defined else None,
                         ci_low_ms=None, ci_high_ms=None,
                         flags=join_flags(_reversal_flag(est.flag) + own),
                         sd_ms=est.sd_ms if math.isfinite(est.sd_ms) else None,
                         n_trials=int(tr.levels_ms.size), n_reversals=est.n_used,
                         p_threshold=p_t, slope=None, lapse=None, deviance=None,
                         deviance_p=None))
        rev_named += _reversal_flag(est.flag, f"staircase {tr.index}: ")
    if psi_rows:
        rows += psi_rows
        ths = [r["threshold_ms"] for r in psi_rows if r["threshold_ms"] is not None]
        one = psi_rows[0] if len(psi_rows) == 1 else None
        rows.append(dict(base, staircase="all", method="posterior",
                         threshold_ms=float(np.mean(ths)) if ths else None,
                         ci_low_ms=one["ci_low_ms"] if one else None,
                         ci_high_ms=one["ci_high_ms"] if one else None,
                         flags=join_flags([f for r in psi_rows for f in
                                           ([r["flags"]] if r["flags"] else [])]),
                         sd_ms=float(np.std(ths, ddof=1)) if len(ths) > 1 else None,
                         n_trials=int(sum(r["n_trials"] for r in psi_rows)),
                         n_reversals=None, p_threshold=p_t, slope=None, lapse=None,
                         deviance=None, deviance_p=None))
    if len(rows) > len(psi_rows) + (1 if psi_rows else 0):
        allused = np.concatenate(used_levels) if used_levels else np.array([])
        rows.append(dict(base, staircase="all", method="reversals",
                         threshold_ms=float(np.mean(estimates)) if estimates else None,
                         ci_low_ms=None, ci_high_ms=None,
                         flags=join_flags(rev_named + all_flags),
                         sd_ms=float(allused.std(ddof=1)) if allused.size > 1 else None,
                         n_trials=int(sum(r["n_trials"] for r in rows)),
                         n_reversals=int(allused.size), p_threshold=p_t, slope=None,
                         lapse=None, deviance=None, deviance_p=None))
    fits: dict[str, PsychometricFit] = {}
    groups = [("all", np.concatenate([t.levels_ms for t in tracks]) if tracks else
               np.array([]), np.concatenate([t.correct for t in tracks]) if tracks else
               np.array([]))]
    if opts.per_staircase_fits and several:
        groups += [(str(t.index), t.levels_ms, t.correct) for t in tracks]
    for name, x, y in groups:
        key = fit_key(cond, name)
        fit = fit_psychometric(x, y.astype(np.float64), function=opts.function,  # type: ignore
                               lapse=opts.lapse, p_threshold=p_t,
                               stimulus_range=sd.stimulus_range_ms, n_boot=opts.n_boot,
                               seed=_seed(opts, sd.participant, sd.session, key))
        fits[key] = fit
        rows.append(_fit_row(base, fit, opts, name,
                             all_flags if name == "all" else track_flags.get(name, [])))
        if opts.bayes and name == "all" and x.size:
            rows.append(_bayes_row(base, x, y, opts, p_t, sd.stimulus_range_ms, all_flags))
    return rows, fits


def _bayes_row(base: dict[str, Any], x: np.ndarray, y: np.ndarray, opts: AnalysisOptions,
               p_t: float, stimulus_range: tuple[float, float], extra: list[str]
               ) -> dict[str, Any]:
    """The Bayesian fit's row (``bayes_<function>``; :func:`protocols.bayes.fit_bayes`,
    psignifit 4's priors and beta-binomial overdispersion): the MAP threshold, as
    psignifit's ``threshold``, the posterior median and the credible interval."""
    f = fit_bayes(x, y.astype(np.float64), function=opts.function,  # type: ignore[arg-type]
                  p_threshold=p_t, stimulus_range=stimulus_range,
                  overdispersion=opts.overdispersion)
    lo, hi = f.ci(p_t, opts.ci_level)
    codes = (("too few trials", "few_trials"), ("single level", "single_level"),
             ("all correct", "all_correct"), ("all wrong", "all_wrong"),
             ("credible interval", "ci_at_bound"))
    flags = [f"{next((c for k, c in codes if k in why), 'not_converged')} ({why})"
             for why in f.flags]
    return dict(base, staircase="all", method=f"bayes_{opts.function}",
                threshold_ms=f.threshold(p_t), ci_low_ms=lo, ci_high_ms=hi,
                flags=join_flags(flags + extra), sd_ms=None, n_trials=int(x.size),
                n_reversals=None, p_threshold=p_t, slope=f.params["slope"],
                lapse=f.params["lapse"], deviance=None, deviance_p=None,
                posterior_median_ms=f.threshold(p_t, estimate="median"))
