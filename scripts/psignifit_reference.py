"""Regenerate the psignifit 4 reference fits in ``tests/data/psignifit_fits.json``.

A development-side script: neither CI nor the test suite runs it, because it needs psignifit 4
(https://github.com/wichmann-lab/python-psignifit). It simulates staircase datasets with the
project's own staircase and observer code (the default design: two interleaved 2-down-1-up
staircases; observers drawn like the paper's, 15.0 +- 3.1 ms, Weibull slope 3.5, lapse 0.02),
fits each with psignifit exactly as a psignifit user would for 2IFC data::

    psignifit.psignifit(data, sigmoid=..., experiment_type="2AFC",
                        stimulus_range=(low, high))
    result.threshold(0.707, return_ci=False)

and records the pooled data, psignifit's threshold at 70.7 % correct and its wall time per
fit. The tests (``tests/test_fit.py``) check that :func:`analysis.fit_psychometric` lands
within 1 ms of psignifit on every dataset; ``latency-lab bench --only analysis.psignifit``
reports the agreement and the speed ratio.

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


def main() -> None:
    import psignifit

    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--out", type=Path, required=True)
    ap.add_argument("--datasets", type=int, default=40)
    args = ap.parse_args()
    study = StudyConfig()
    floor = study.staircases[0].floor_ms
    ceiling = study.staircases[0].ceiling_ms
    base = study.staircases[0].base_step_ms
    out = {"format": "latency-lab-psignifit-reference", "version": 1,
           "psignifit_version": getattr(psignifit, "__version__", "4"),
           "stimulus_range_ms": [floor, ceiling], "datasets": []}
    for i in range(args.datasets):
        d = simulate(i, study)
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
            with warnings.catch_warnings():
                warnings.simplefilter("ignore")
                res = psignifit.psignifit(use, sigmoid=sig, experiment_type="2AFC",
                                          stimulus_range=rng, verbose=False)
                th = float(np.asarray(res.threshold(0.707, return_ci=False)).ravel()[0])
            if sig == "weibull":
                th = float(np.exp(th))
            fits[SIGMOIDS[sig]] = {"threshold_0707_ms": th,
                                   "seconds": time.perf_counter() - t0,
                                   "psignifit_stimulus_range": list(rng),
                                   "log_stimuli": sig == "weibull"}
        d["psignifit"] = fits
        out["datasets"].append(d)
        print(f"{i + 1}/{args.datasets}: true {d['true_threshold_ms']:.2f} ms, psignifit "
              + ", ".join(f"{k} {v['threshold_0707_ms']:.2f} ms ({v['seconds']:.2f} s)"
                          for k, v in fits.items()), flush=True)
    args.out.write_text(json.dumps(out, indent=1) + "\n")


if __name__ == "__main__":
    main()
