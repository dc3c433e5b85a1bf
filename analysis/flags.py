"""Flags: why an estimate may mislead, one code each, in the ``flags`` column.

Every row of ``thresholds.csv`` (and so the reports) carries its flags as
``code (detail); code (detail)``, e.g. ``slope_at_bound (slope 30 at its upper bound 30)``.
The code is the first word, so ``--exclude-flags slope_at_bound,poor_fit`` can name them.
:data:`FLAGS` lists every code with what it means.

The checks on a maximum-likelihood fit (:func:`fit_flags`):

``slope_at_bound``
    The slope sits at a bound of the fit (Weibull: 0.3 or 30; logistic and normal: widths of
    1/200 or 3 times the stimulus range). At the upper bound the fit is a step.
``lapse_at_bound``
    A free lapse rate sits at its upper bound (0.06 by default). A lapse rate of 0, its lower
    bound, is the common fit of an observer who did not lapse and is not flagged.
``threshold_at_bound``
    The threshold sits at the floor or ceiling of the staircases.
``ci_at_bound``
    The confidence interval reaches the floor or the ceiling (within 0.1 % of the range):
    the data do not bound the threshold on that side.
``poor_fit``
    The goodness of fit's deviance p-value is below 0.05. The p-value is the parametric
    bootstrap's of Wichmann & Hill (2001): the share of refitted bootstrap samples whose
    deviance is at least the observed one (not the chi-square approximation, which is poor
    for the few trials per level of a staircase).
``step_like``
    At most one tested level lies on the rise of the fitted function (between 10 % and 90 %
    of the way from the guess rate to 1 - lapse): the data do not see the rise, so the slope
    is not identified and the function may as well be a step.
``non_monotone``
    The proportion correct does not rise with latency: the covariance of level and response
    over the trials is not positive. The fitted function rises by construction, so the fit
    then describes data it does not follow.
``few_trials``, ``single_level``, ``all_correct``, ``all_wrong``, ``no_trials``,
``not_converged``
    The fit's own flags (:func:`protocols.fit_psychometric`).

The checks on a staircase (reversal rows, and the fits of its trials):

``few_reversals``
    Fewer counted reversals than averaged (``--reversals`` or the study's reversals_used);
    with none there is no reversal threshold at all (``n/a``).
``staircase_at_limit``
    The staircase ran into its floor or ceiling :data:`LIMIT_HITS` times or more (moved onto
    it from another level; a start at the floor, as the default design's second staircase
    has, is not counted): the threshold may lie at or beyond the range it can test.
``unfinished``
    The staircase did not reach its stopping rule.

Rows of staircase ``all`` carry their own fit's flags and, for the staircases pooled into
them, ``few_reversals`` (reversal rows), ``staircase_at_limit`` and ``unfinished``, naming the
staircase.
"""

from __future__ import annotations

import math

import numpy as np

from analysis.load import StaircaseTrack
from protocols import PsychometricFit
from protocols.psychometric import link_inverse, to_u
from protocols.staircase import StaircaseConfig

__all__ = ["DEVIANCE_P", "FLAGS", "LIMIT_HITS", "fit_flags", "flag_codes", "join_flags",
           "staircase_flags"]

#: A fit whose deviance p-value is below this is flagged ``poor_fit``.
DEVIANCE_P = 0.05
#: A staircase that ran into its floor or ceiling this many times is flagged.
LIMIT_HITS = 3

#: Every flag code and what it means (see the module notes).
FLAGS = {
    "slope_at_bound": "the slope sits at a bound of the fit (at the upper one: a step)",
    "lapse_at_bound": "the free lapse rate sits at its upper bound",
    "threshold_at_bound": "the threshold sits at the staircases' floor or ceiling",
    "ci_at_bound": "the confidence interval reaches the floor or the ceiling",
    "poor_fit": f"goodness of fit: deviance p < {DEVIANCE_P} (parametric bootstrap)",
    "step_like": "at most one tested level lies on the rise of the fitted function",
    "non_monotone": "the proportion correct does not rise with latency",
    "few_trials": "too few trials for a reliable fit",
    "single_level": "all trials at one level",
    "all_correct": "every response correct",
    "all_wrong": "every response wrong",
    "no_trials": "no trials",
    "not_converged": "the fit did not converge",
    "few_reversals": "fewer counted reversals than averaged",
    "staircase_at_limit": f"a staircase ran into its floor or ceiling {LIMIT_HITS} or more "
                          f"times",
    "unfinished": "the staircase did not reach its stopping rule",
}

#: The fit's own flags (their text's start) and their codes.
_FIT_FLAGS = (("no trials", "no_trials"), ("too few trials", "few_trials"),
              ("single level", "single_level"), ("all correct", "all_correct"),
              ("all wrong", "all_wrong"), ("threshold at the", "threshold_at_bound"),
              ("the fit did not converge", "not_converged"))


def _g(v: float) -> str:
    return f"{v:.3g}"


def join_flags(flags: list[str]) -> str:
    """Flags as the column holds them: ``"; "``-joined, each once, in order."""
    return "; ".join(dict.fromkeys(f for f in flags if f))


def flag_codes(text: object) -> list[str]:
    """The codes of a ``flags`` cell (``"slope_at_bound (...); poor_fit (...)"``)."""
    if not isinstance(text, str) or not text.strip():
        return []
    return [part.strip().split(" ", 1)[0] for part in text.split(";") if part.strip()]


def fit_flags(fit: PsychometricFit, ci: tuple[float, float] | None = None,
              deviance_p: float | None = None) -> list[str]:
    """The flags of a fit (see the module notes), given its interval and deviance p."""
    out: list[str] = []
    for text in fit.flags:
        code = next((c for start, c in _FIT_FLAGS if text.startswith(start)), "fit")
        out.append(f"{code} ({text})")
    if fit.n == 0:
        return out
    # The fit's box (protocols.fit): rows (u(threshold), ln slope, lapse), low and high.
    lo, hi = fit._lo, fit._hi
    ls = math.log(fit.params["slope"])
    span_s = max(hi[1] - lo[1], 1e-12)
    if ls >= hi[1] - 1e-6 * span_s:
        out.append(f"slope_at_bound (slope {_g(fit.params['slope'])} at its upper bound "
                   f"{_g(math.exp(hi[1]))}: a step)")
    elif ls <= lo[1] + 1e-6 * span_s:
        out.append(f"slope_at_bound (slope {_g(fit.params['slope'])} at its lower bound "
                   f"{_g(math.exp(lo[1]))})")
    lam = fit.params["lapse"]
    if hi[2] > lo[2] and lam >= hi[2] - 1e-6:
        out.append(f"lapse_at_bound (lapse {_g(lam)} at its upper bound {_g(hi[2])})")
    s_lo, s_hi = fit.stimulus_range
    t_lo = max(s_lo, s_hi * 1e-3) if fit.function == "weibull" else s_lo
    if ci is not None:
        tol = 1e-3 * (s_hi - s_lo)
        ends = []
        if ci[0] <= t_lo + tol:
            ends.append(f"the floor {s_lo:g} ms")
        if ci[1] >= s_hi - tol:
            ends.append(f"the ceiling {s_hi:g} ms")
        if ends:
            out.append(f"ci_at_bound (the interval [{ci[0]:.1f}, {ci[1]:.1f}] ms reaches "
                       f"{' and '.join(ends)})")
    if deviance_p is not None and deviance_p < DEVIANCE_P:
        out.append(f"poor_fit (deviance {fit.deviance:.1f}, p = {deviance_p:.3f} < "
                   f"{DEVIANCE_P:g}, parametric bootstrap)")
    if fit.levels.size >= 2 and 0 < fit.n_correct.sum() < fit.n:
        on = _levels_on_rise(fit)
        if on <= 1:
            out.append(f"step_like ({on} tested level{'s' if on != 1 else ''} on the rise "
                       f"from 10 % to 90 % of the fitted function)")
        w = fit.n_trials.astype(np.float64)
        p = fit.n_correct / np.maximum(w, 1)
        xm = float((w * fit.levels).sum() / w.sum())
        pm = float((w * p).sum() / w.sum())
        cov = float((w * (fit.levels - xm) * (p - pm)).sum())
        if cov <= 0:
            out.append("non_monotone (the proportion correct does not rise with latency)")
    return out


def _levels_on_rise(fit: PsychometricFit) -> int:
    """Tested levels where the fitted function is between 10 % and 90 % of its rise."""
    fn, p = fit.function, fit.params
    g, lam = fit.guess, p["lapse"]
    q_t = (fit.p_threshold - g) / (1 - g - lam)
    z_t = float(link_inverse(fn, q_t))
    u_t = float(to_u(fn, p["threshold"]))
    z = p["slope"] * (to_u(fn, np.maximum(fit.levels, 1e-12) if fn == "weibull"
                           else fit.levels) - u_t) + z_t
    z_lo, z_hi = float(link_inverse(fn, 0.1)), float(link_inverse(fn, 0.9))
    return int(((z > z_lo) & (z < z_hi)).sum())


def staircase_flags(track: StaircaseTrack, cfg: StaircaseConfig, *,
                    name: str | None = None) -> list[str]:
    """``staircase_at_limit`` and ``unfinished`` of one staircase (``name``: say which, for
    the rows of staircase ``all``)."""
    who = "" if name is None else f"staircase {name}: "
    out = []
    for limit, what in ((cfg.floor_ms, "floor"), (cfg.ceiling_ms, "ceiling")):
        if limit is None or track.levels_ms.size == 0:
            continue
        at = np.abs(track.levels_ms - limit) < 1e-9
        hits = int(np.count_nonzero(at[1:] & ~at[:-1]))
        if hits >= LIMIT_HITS:
            out.append(f"staircase_at_limit ({who}ran into its {what} {limit:g} ms {hits} "
                       f"times)")
    if not track.finished and track.levels_ms.size:
        out.append(f"unfinished ({who}the staircase did not reach its stopping rule)")
    return out
