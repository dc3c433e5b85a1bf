"""Regenerate ``tests/data/psychopy_multistairs.json``: PsychoPy's MultiStairHandler runs.

A development-side script, like ``scripts/psychopy_reference.py`` (install PsychoPy into a
scratch virtual environment as its docstring says), run from the repository root::

    /tmp/psy/bin/python scripts/psychopy_multistair_reference.py \
        --out tests/data/psychopy_multistairs.json

Each case drives ``psychopy.data.MultiStairHandler(stairType='simple', ...)`` as PsychoPy users
do (``for level, condition in handler: handler.addResponse(r)``). Every condition has its own
simulated 2AFC observer (a Weibull with its own threshold and a seeded generator of its own),
so a condition's responses depend only on its own levels, never on how the conditions were
interleaved. Every condition names ``stepType='lin'`` (StairHandler's default is 'db', which
``protocols`` does not support). Recorded per case: the handler's arguments, the trial
sequence (label, level, response) and, per label, the levels presented, the responses, the
reversal intensities and trials, the trials run and whether it finished.
``method='sequential'`` cases pin the whole sequence; ``'random'`` cases (PsychoPy's own RNG
shuffles) pin each label's sequence.
"""

from __future__ import annotations

import argparse
import json
import math
from pathlib import Path
from typing import Any

import numpy as np

STUDY = {"nUp": 1, "nDown": 2, "stepSizes": [8, 4, 2], "minVal": 0, "maxVal": 100,
         "stepType": "lin"}

CONDITION_SETS: dict[str, tuple[list[dict[str, Any]], int]] = {
    "study_two_starts": ([
        {"label": "high", "startVal": 40, "nReversals": 10, "nTrials": 30, **STUDY},
        {"label": "low", "startVal": 0, "nReversals": 10, "nTrials": 30, **STUDY},
    ], 50),
    "four_rules": ([
        {"label": "a_1up3down", "startVal": 40, "nUp": 1, "nDown": 3, "stepSizes": [8, 4],
         "nReversals": 6, "nTrials": 20, "minVal": 0, "stepType": "lin"},
        {"label": "b_1up1down", "startVal": 20, "nUp": 1, "nDown": 1, "stepSizes": 2,
         "nReversals": 8, "applyInitialRule": False, "stepType": "lin"},
        {"label": "c_2up1down", "startVal": 10, "nUp": 2, "nDown": 1, "stepSizes": [4, 2, 1],
         "nReversals": 5, "nTrials": 15, "maxVal": 60, "stepType": "lin"},
        {"label": "d_defaults", "startVal": 30, "stepType": "lin"},
    ], 20),
    "extra_keys_and_bounds": ([
        {"label": "near", "startVal": 50, "ori": 45, "scene": "museum", "nReversals": 4,
         "nTrials": 12, "stepSizes": [8, 4, 2], "nUp": 1, "nDown": 2, "minVal": 0,
         "maxVal": 50, "stepType": "lin"},
        {"label": "far", "startVal": 0, "ori": 90, "scene": "museum", "nReversals": 4,
         "nTrials": 25, "stepSizes": [8, 4, 2], "nUp": 1, "nDown": 2, "minVal": 0,
         "maxVal": 100, "applyInitialRule": False, "stepType": "lin"},
        {"label": "mid", "startVal": 24, "ori": 0, "scene": "still", "nReversals": 3,
         "nTrials": 5, "stepSizes": 2.5, "nUp": 1, "nDown": 2, "minVal": 5, "maxVal": 45,
         "stepType": "lin"},
    ], 50),
}
THRESHOLDS = [15.0, 25.0, 8.0, 30.0]


def observers(conditions: list[dict[str, Any]], seed: int) -> dict[str, Any]:
    """One seeded Weibull 2AFC observer per label (threshold by position, slope 3.5)."""
    out = {}
    for i, c in enumerate(conditions):
        rng = np.random.default_rng(seed * 100 + i)
        t = THRESHOLDS[i % len(THRESHOLDS)]

        def respond(level: float, rng: np.random.Generator = rng, t: float = t) -> int:
            p = 0.5 + 0.5 * (1.0 - math.exp(-((max(level, 0.0) / t) ** 3.5)))
            return int(rng.random() < p)

        out[c["label"]] = respond
    return out


def run_case(name: str, conditions: list[dict[str, Any]], n_trials: int, method: str,
             random_seed: int | None, observer_seed: int) -> dict[str, Any]:
    from psychopy.data import MultiStairHandler

    handler = MultiStairHandler(stairType="simple", method=method,
                                conditions=[dict(c) for c in conditions], nTrials=n_trials,
                                randomSeed=random_seed, originPath=-1, autoLog=False)
    obs = observers(conditions, observer_seed)
    trials = []
    for level, cond in handler:
        r = obs[cond["label"]](level)
        trials.append([cond["label"], level, r])
        handler.addResponse(r)
        if len(trials) > 5000:
            raise AssertionError(f"{name}: did not finish")
    per_label = {}
    for stair in handler.staircases:
        label = stair.condition["label"]
        per_label[label] = {
            "intensities": list(stair.intensities),
            "responses": list(stair.data),
            "reversal_intensities": list(stair.reversalIntensities),
            "reversal_trials": list(stair.reversalPoints),
            "n_trials_run": len(stair.intensities),
            "finished": bool(stair.finished),
            "next_intensity": stair.intensity,
        }
    return {"name": name, "conditions": conditions, "nTrials": n_trials, "method": method,
            "randomSeed": random_seed, "observer_seed": observer_seed, "trials": trials,
            "per_label": per_label, "finished": bool(handler.finished)}


def all_cases() -> list[dict[str, Any]]:
    cases = []
    for set_name, (conditions, n_trials) in CONDITION_SETS.items():
        for obs_seed in (1, 2):
            cases.append(run_case(f"{set_name}_sequential_obs{obs_seed}", conditions,
                                  n_trials, "sequential", None, obs_seed))
            for rs in (1, 2):
                cases.append(run_case(f"{set_name}_random_seed{rs}_obs{obs_seed}", conditions,
                                      n_trials, "random", rs, obs_seed))
    return cases


def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--out", type=Path, default=Path("tests/data/psychopy_multistairs.json"))
    args = parser.parse_args(argv)

    import psychopy
    from psychopy import logging

    logging.console.setLevel(logging.ERROR)
    cases = all_cases()
    lines = ["{", f'  "psychopy_version": {json.dumps(psychopy.__version__)},',
             '  "generated_by": "scripts/psychopy_multistair_reference.py",', '  "cases": [']
    lines.append(",\n".join(f"    {json.dumps(c)}" for c in cases))
    lines += ["  ]", "}", ""]
    text = "\n".join(lines)
    if json.loads(text)["cases"] != cases:
        raise AssertionError("the JSON does not round-trip")
    args.out.write_text(text)
    print(f"wrote {len(cases)} cases to {args.out} ({len(text)} bytes)")


if __name__ == "__main__":
    main()
