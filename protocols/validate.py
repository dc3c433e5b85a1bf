"""Validation of a staircase design with simulated observers of known threshold.

:func:`run_staircase` runs one staircase to its end against a simulated observer, in memory
(:func:`grid_observer`).
:func:`staircase_bias` runs a design many times against an observer whose 70.7 % point is
known, and reports how far the reversal-average estimate lands from it (bias) and how much it
scatters (SD), per staircase and for their mean, with the trials it took.
"""

from __future__ import annotations

import dataclasses
import functools
import time
from collections.abc import Callable
from typing import Any

import numpy as np

from protocols._errors import ProtocolInputError
from protocols.config import StudyConfig
from protocols.estimate import reversal_threshold
from protocols.psychometric import Function, psychometric
from protocols.staircase import Staircase, StaircaseConfig

__all__ = ["grid_observer", "run_staircase", "staircase_bias"]


def grid_observer(threshold_ms: float, slope: float, *, lapse: float = 0.0,
                  function: Function = "weibull") -> Callable[[float], float]:
    """The probability correct of a simulated observer at each level, for
    :func:`run_staircase`; evaluated once per level (levels lie on the staircases' grid)."""

    @functools.cache
    def p_correct(level: float) -> float:
        return float(psychometric(level, threshold_ms, slope, function=function, lapse=lapse))

    return p_correct


def run_staircase(config: StaircaseConfig, p_correct: Callable[[float], float],
                  rng: np.random.Generator) -> Staircase:
    """Run a staircase to its end; each response is correct when ``rng.random()`` falls below
    ``p_correct(level)`` (one draw per trial)."""
    s = Staircase(config)
    while not s.finished:
        s.update(bool(rng.random() < p_correct(s.level)))
    return s


def staircase_bias(study: StudyConfig | None = None, *, threshold_ms: float = 15.0,
                   slope: float = 3.5, lapse: float = 0.0, function: Function = "weibull",
                   runs: int = 1000, seed: int = 0, n_reversals: int | None = None,
                   reversals_used: int | None = None) -> dict[str, Any]:
    """Bias and SD of the design's threshold estimate, by simulation.

    Parameters
    ----------
    study : StudyConfig
        The design (default: the default design).
    threshold_ms, slope, lapse, function
        The simulated observer (its ``threshold_ms`` is the true 70.7 % point).
    runs : int
        Simulated sessions.
    n_reversals, reversals_used : int, optional
        Override the design's stopping reversals and the reversals averaged.

    Returns
    -------
    dict
        ``bias_ms``/``sd_ms`` of the combined estimate (the mean over staircases),
        ``staircase_bias_ms``/``staircase_sd_ms`` per staircase, ``trials_mean`` per session,
        ``runs``, ``seconds`` (wall time).
    """
    study = study or StudyConfig()
    used = reversals_used or study.reversals_used
    cfgs = []
    for c in study.staircases:
        if not isinstance(c, StaircaseConfig):
            raise ProtocolInputError("staircase_bias measures staircases; this study has a "
                                     "psi procedure (bench protocols.efficiency compares them)")
        cfgs.append(dataclasses.replace(c, n_reversals=n_reversals) if n_reversals else c)
    rng = np.random.default_rng(seed)
    p_correct = grid_observer(threshold_ms, slope, lapse=lapse, function=function)
    t0 = time.perf_counter()
    est = np.zeros((runs, len(cfgs)))
    trials = np.zeros(runs)
    for r in range(runs):
        for k, cfg in enumerate(cfgs):
            s = run_staircase(cfg, p_correct, rng)
            est[r, k] = reversal_threshold(s.reversal_levels_ms, last=used).threshold_ms
            trials[r] += s.n_trials
    comb = est.mean(axis=1)
    return {
        "bias_ms": float(comb.mean() - threshold_ms),
        "sd_ms": float(comb.std(ddof=1)),
        "staircase_bias_ms": [float(b) for b in est.mean(axis=0) - threshold_ms],
        "staircase_sd_ms": [float(s) for s in est.std(axis=0, ddof=1)],
        "trials_mean": float(trials.mean()),
        "runs": runs,
        "n_reversals": [c.n_reversals for c in cfgs],
        "reversals_used": used,
        "seconds": time.perf_counter() - t0,
    }
