"""Regenerate the psignifit 4 reference fits in ``tests/data/psignifit_fits.json``.

A development-side script: neither CI nor the test suite runs it, because it needs psignifit 4
(https://github.com/wichmann-lab/python-psignifit). It simulates staircase datasets with the
project's own staircase and observer code (the default design: two interleaved 2-down-1-up
staircases; observers drawn like the paper's, 15.0 +- 3.1 ms, Weibull slope 3.5, lapse 0.02),
fits each with psignifit exactly as a psignifit user would for 2IFC data::

    psignifit.psignifit(data, sigmoid=..., experiment_type="2AFC",
                        stimulus_range=(low, high))
    result.threshold(0.707, return_ci=True)

and records the pooled data, psignifit's threshold at 70.7 % correct (its MAP estimate), its
95 % credible interval (``ci95_0707_ms``, psignifit's own: the threshold at the ends of the
marginal percentile intervals), the MAP parameters, the same with the overdispersion fixed at
0 (``binomial``: psignifit's default fits a beta-binomial, its ``eta`` free) and its wall time
per fit (kept from the file when the data are those recorded before, unless ``--retime``).
``tests/test_bayes.py`` and the bench check :func:`protocols.bayes.fit_bayes` against the
threshold and the interval ends. The tests (``tests/test_fit.py``) check that
:func:`analysis.fit_psychometric` lands within 1 ms of psignifit on every dataset;
``latency-lab bench --only analysis.psignifit`` reports the agreement and the speed ratio.

psignifit fits every sigmoid in linear space; its ``"weibull"`` is the Gumbel distribution,
to be given log stimuli (psignifit's documentation, "Parameter recovery in log-space"). So for
the Weibull this script passes ln(level) and the range (ln 0.5 ms, ln 100 ms), and takes
exp() of the threshold. The staircase's 0 ms trials have no logarithm and are dropped for it
(only); under a Weibull they carry no information about the parameters (psi(0) is the guess
rate), so the maximum-likelihood fit is the same with or without them.

Set up a scratch virtual environment (not the project's ``.venv``)::

    python3 -m venv /tmp/psig
    /tmp/psig/bin/pip install psignifit==4.3 numba pyserial

then, from the repository root::

    /tmp/psig/bin/python scripts/psignifit_reference.py --out tests/data/psignifit_fits.json
"""

from __future__ import annotations

import argparse
import json
import sys
import time
import warnings
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from protocols import StudyConfig
from protocols.psychometric import psychometric
from protocols.staircase import Staircase

SIGMOIDS = {"norm": "normal", "weibull": "weibull"}


def simulate(seed: int, study: StudyConfig) -> dict:
    rng = np.random.default_rng([seed, 2024])
    threshold = max(1.0, float(rng.normal(15.0, 3.1)))
    xs: list[float] = []
    ys: list[int] = []
    for cfg in study.staircases:
        s = Staircase(cfg)
        while not s.finished:
            p = float(psychometric(s.level, threshold, 3.5, lapse=0.02))
            c = bool(rng.random() < p)
            xs.append(s.level)
            ys.append(int(c))
            s.update(c)
    x = np.array(xs)
    y = np.array(ys)
    levels = np.unique(x)
    return {"seed": seed, "true_threshold_ms": threshold,
            "levels_ms": levels.tolist(),
            "n_correct": [int(y[x == v].sum()) for v in levels],
            "n_trials": [int((x == v).sum()) for v in levels]}


def _fit(psignifit, data, sig: str, rng: tuple[float, float], **kw):
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        return psignifit.psignifit(data, sigmoid=sig, experiment_type="2AFC",
                                   stimulus_range=rng, verbose=False, **kw)


def _threshold(res, sig: str) -> tuple[float, list[float]]:
    """psignifit's threshold(0.707) and its 95 % credible interval, in ms."""
    th, cis = res.threshold(0.707, return_ci=True)
    th = float(np.asarray(th).ravel()[0])
    ci = [float(np.asarray(v).ravel()[0]) for v in cis["0.95"]]
    if sig == "weibull":
        th, ci = float(np.exp(th)), [float(np.exp(v)) for v in ci]
    return th, ci


def main() -> None:
    import psignifit

    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--out", type=Path, required=True)
    ap.add_argument("--datasets", type=int, default=40)
    ap.add_argument("--retime", action="store_true",
                    help="record new wall times even where the data are those of --out")
    args = ap.parse_args()
    study = StudyConfig()
    floor = study.staircases[0].floor_ms
    ceiling = study.staircases[0].ceiling_ms
    base = study.staircases[0].base_step_ms
    out = {"format": "latency-lab-psignifit-reference", "version": 1,
           "psignifit_version": getattr(psignifit, "__version__", "4"),
           "stimulus_range_ms": [floor, ceiling], "datasets": []}
    before = (json.loads(args.out.read_text())["datasets"] if args.out.exists() and
              not args.retime else [])
    for i in range(args.datasets):
        d = simulate(i, study)
        old = before[i] if i < len(before) else None
        data = np.column_stack([d["levels_ms"], d["n_correct"], d["n_trials"]]).astype(float)
        fits = {}
        for sig in SIGMOIDS:
            if sig == "weibull":
                use = data[data[:, 0] > 0].copy()
                use[:, 0] = np.log(use[:, 0])
                rng = (float(np.log(max(floor, base))), float(np.log(ceiling)))
            else:
                use = data
                rng = (floor, ceiling)
            t0 = time.perf_counter()
            res = _fit(psignifit, use, sig, rng)
            secs = time.perf_counter() - t0
            th, ci = _threshold(res, sig)
            # The same fit with the overdispersion fixed at 0 (a binomial likelihood).
            th_b, ci_b = _threshold(_fit(psignifit, use, sig, rng,
                                         fixed_parameters={"eta": 0.0}), sig)
            fits[SIGMOIDS[sig]] = {"threshold_0707_ms": th,
                                   "ci95_0707_ms": ci,
                                   "map": {k: float(v) for k, v in
                                           res.parameter_estimate_MAP.items()},
                                   "binomial": {"threshold_0707_ms": th_b,
                                                "ci95_0707_ms": ci_b},
                                   "seconds": secs,
                                   "psignifit_stimulus_range": list(rng),
                                   "log_stimuli": sig == "weibull"}
            if old is not None and old.get("levels_ms") == d["levels_ms"] \
                    and old.get("n_correct") == d["n_correct"] \
                    and old.get("n_trials") == d["n_trials"]:
                # The same data as recorded before: keep the recorded wall time.
                prev = old.get("psignifit", {}).get(SIGMOIDS[sig], {})
                fits[SIGMOIDS[sig]]["seconds"] = prev.get("seconds", secs)
        d["psignifit"] = fits
        out["datasets"].append(d)
        print(f"{i + 1}/{args.datasets}: true {d['true_threshold_ms']:.2f} ms, psignifit "
              + ", ".join(f"{k} {v['threshold_0707_ms']:.2f} ms ({v['seconds']:.2f} s)"
                          for k, v in fits.items()), flush=True)
    args.out.write_text(json.dumps(out, indent=1) + "\n")


if __name__ == "__main__":
    main()
