"""Validation of a staircase design with simulated observers of known threshold.

:func:`staircase_bias` runs a design many times against a simulated observer whose 70.7 %
point is known, and reports how far the reversal-average estimate lands from it (bias) and
how much it scatters (SD), per staircase and for their mean, with the trials it took.
"""

from __future__ import annotations

import dataclasses
import time
from typing import Any

import numpy as np

from protocols.config import StudyConfig
from protocols.estimate import reversal_threshold
from protocols.psychometric import Function, psychometric
from protocols.staircase import Staircase

__all__ = ["staircase_bias"]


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
    cfgs = [dataclasses.replace(c, n_reversals=n_reversals) if n_reversals else c
            for c in study.staircases]
    rng = np.random.default_rng(seed)
    t0 = time.perf_counter()
    est = np.zeros((runs, len(cfgs)))
    trials = np.zeros(runs)
    for r in range(runs):
        for k, cfg in enumerate(cfgs):
            s = Staircase(cfg)
            while not s.finished:
                p = float(psychometric(s.level, threshold_ms, slope, function=function,
                                       lapse=lapse))
                s.update(bool(rng.random() < p))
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
