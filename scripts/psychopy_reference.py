"""Regenerate the golden PsychoPy staircase data in ``tests/data/psychopy_stairs.json``.

This is a development-side script: neither CI nor the test suite runs it, because it needs the
real PsychoPy. It drives ``psychopy.data.StairHandler`` (``stepType='lin'`` only) through a fixed,
deterministic set of cases, exactly as PsychoPy users do::

    for level in handler:
        ...present ``level``...
        handler.addResponse(r)

and records, for every case, the scripted responses, the levels the loop yielded, the reversal
intensities and trial indices, how many trials ran and whether the handler stopped by itself.
``tests/data/psychopy_stairs.json`` is committed; the tests compare ``protocols`` against it, and
``tests/data/PSYCHOPY_STAIRHANDLER.md`` describes the algorithm it pins down.

Install PsychoPy into a scratch virtual environment (not the project's ``.venv``); StairHandler
alone needs only a handful of PsychoPy's dependencies::

    python3 -m venv /tmp/psy
    /tmp/psy/bin/pip install numpy pandas
    /tmp/psy/bin/pip install --no-deps psychopy six i18next json-tricks packaging

then, from the repository root::

    /tmp/psy/bin/python scripts/psychopy_reference.py --out tests/data/psychopy_stairs.json

Every random response sequence comes from a seeded ``numpy.random.default_rng``, so a rerun with
the same PsychoPy version writes the same file byte for byte.
"""

from __future__ import annotations

import argparse
import json
import math
from collections.abc import Callable, Iterator
from pathlib import Path
from typing import Any

import numpy as np

# An observer maps (trial index, level presented) to a response: 1 correct, 0 incorrect.
Observer = Callable[[int, float], int]

UP_DOWN_RULES = [(1, 1), (1, 2), (1, 3), (2, 1), (2, 3)]
STEP_SIZES = [4, [4], [8, 4], [8, 4, 2], [8, 4, 2, 1]]
N_REVERSALS = [None, 0, 1, 2, 3, 5, 8]
N_TRIALS = [0, 5, 20, 60]

# The study's two staircases: latency in ms, 2-down-1-up, shrinking steps, clipped to [0, 100].
STUDY = {"nUp": 1, "nDown": 2, "stepSizes": [8, 4, 2], "minVal": 0, "maxVal": 100}


def scripted(responses: list[int]) -> Observer:
    """An observer that gives ``responses`` in order, whatever the level."""
    return lambda trial, _level: responses[trial]


def bernoulli(p_correct: float, n: int, seed: int) -> list[int]:
    """``n`` independent responses, each correct with probability ``p_correct``."""
    rng = np.random.default_rng(seed)
    return [int(u < p_correct) for u in rng.random(n)]


def weibull_observer(seed: int, threshold: float = 15.0, slope: float = 3.5) -> Observer:
    """A simulated 2AFC observer: p(correct) = 0.5 + 0.5 (1 - exp(-(level / threshold)^slope)).

    Larger levels (latencies) are easier to detect; levels at or below 0 give chance (0.5).
    """
    rng = np.random.default_rng(seed)

    def respond(_trial: int, level: float) -> int:
        x = max(level, 0.0) / threshold
        p_correct = 0.5 + 0.5 * (1.0 - math.exp(-(x**slope)))
        return int(rng.random() < p_correct)

    return respond


def run_case(
    name: str, kwargs: dict[str, Any], observer: Observer, max_trials: int
) -> dict[str, Any]:
    """Run one StairHandler to its end or to ``max_trials`` responses; return the record."""
    from psychopy.data import StairHandler

    # originPath=-1 and autoLog=False keep PsychoPy from reading this script and from logging;
    # neither changes the staircase.
    handler = StairHandler(**kwargs, originPath=-1, autoLog=False)
    yielded: list[float] = []
    responses: list[int] = []
    for level in handler:
        yielded.append(level)
        response = observer(len(responses), level)
        responses.append(response)
        handler.addResponse(response)
        if len(responses) == max_trials:
            break

    finished = bool(handler.finished)
    if finished:
        try:
            next(handler)
        except StopIteration:
            pass
        else:
            raise AssertionError(f"{name}: finished handler kept iterating")
    if list(handler.intensities) != yielded:
        raise AssertionError(f"{name}: handler.intensities differ from the yielded levels")
    if list(handler.data) != responses:
        raise AssertionError(f"{name}: handler.data differ from the responses given")
    levels = [*yielded, handler.intensity, *handler.reversalIntensities]
    if not all(type(v) in (int, float) for v in levels):
        raise AssertionError(f"{name}: a level is not a plain int or float")

    return {
        "name": name,
        "kwargs": kwargs,
        "responses": responses,
        "intensities": yielded,
        "reversal_intensities": list(handler.reversalIntensities),
        "reversal_trials": list(handler.reversalPoints),
        "n_trials_run": len(yielded),
        "finished": finished,
        "stopped_by": "handler" if finished else "responses_exhausted",
        "n_reversals_required": handler.nReversals,
        "next_intensity": handler.intensity,
    }


def grid_cases() -> Iterator[tuple[str, dict[str, Any], Observer, int]]:
    """Every up/down rule × step-size shape × initial rule, with random responses."""
    index = 0
    for n_up, n_down in UP_DOWN_RULES:
        for steps in STEP_SIZES:
            for initial in (True, False):
                n_rev = N_REVERSALS[index % len(N_REVERSALS)]
                n_trials = N_TRIALS[(index // 2) % len(N_TRIALS)]
                # p(correct) near the 1-up-nDown target, so that reversals happen often.
                p = 0.5 ** (1 / n_down)
                responses = bernoulli(p, 200, seed=1000 + index)
                kwargs = {
                    "startVal": 40,
                    "nReversals": n_rev,
                    "stepSizes": steps,
                    "nTrials": n_trials,
                    "nUp": n_up,
                    "nDown": n_down,
                    "applyInitialRule": initial,
                    "stepType": "lin",
                }
                name = f"grid_{n_up}up{n_down}down_steps{steps}_init{initial}_rev{n_rev}"
                name = name.replace(" ", "")
                yield name, kwargs, scripted(responses), len(responses)
                index += 1


def study_cases() -> Iterator[tuple[str, dict[str, Any], Observer, int]]:
    """The study's staircases (start 40 and 0) with a simulated observer."""
    for start in (40, 0):
        for seed in range(3):
            for initial in (True, False):
                kwargs = {
                    "startVal": start,
                    "nReversals": 10,
                    "stepSizes": STUDY["stepSizes"],
                    "nTrials": 30,
                    "nUp": STUDY["nUp"],
                    "nDown": STUDY["nDown"],
                    "applyInitialRule": initial,
                    "stepType": "lin",
                    "minVal": STUDY["minVal"],
                    "maxVal": STUDY["maxVal"],
                }
                observer = weibull_observer(seed=100 * start + 10 * seed + initial)
                yield f"study_start{start}_seed{seed}_init{initial}", kwargs, observer, 400
    for start in (40, 0):
        kwargs = {
            "startVal": start,
            "nReversals": 60,
            "stepSizes": STUDY["stepSizes"],
            "nTrials": 300,
            **{k: STUDY[k] for k in ("nUp", "nDown", "minVal", "maxVal")},
            "stepType": "lin",
        }
        yield f"study_long_start{start}", kwargs, weibull_observer(seed=7 + start), 1000


def bound_cases() -> Iterator[tuple[str, dict[str, Any], Observer, int]]:
    """Levels driven into minVal / maxVal, and starts outside the bounds."""
    base = {"nUp": 1, "nDown": 2, "stepType": "lin", "nTrials": 25, "nReversals": 3}
    n = 25
    yield (
        "bounds_start0_min0_all_correct",
        {**base, "startVal": 0, "stepSizes": [8, 4, 2], "minVal": 0},
        scripted([1] * n),
        n,
    )
    yield (
        "bounds_start0_min0_all_wrong_max100",
        {**base, "startVal": 0, "stepSizes": [8, 4, 2], "minVal": 0, "maxVal": 100},
        scripted([0] * n),
        n,
    )
    yield (
        "bounds_start90_max100_all_wrong",
        {**base, "startVal": 90, "stepSizes": 4, "maxVal": 100},
        scripted([0] * n),
        n,
    )
    yield (
        "bounds_start3_min0_correct_then_wrong",
        {**base, "startVal": 3, "stepSizes": [8, 4, 2], "minVal": 0, "nTrials": 0},
        scripted([1, 1, 1, 0, 0, 1, 1, 1, 1, 0, 1, 1, 0, 0, 0, 1, 1]),
        17,
    )
    yield (
        "bounds_start97_max100_wrong_then_correct",
        {**base, "startVal": 97, "stepSizes": [8, 4], "maxVal": 100, "nDown": 1, "nUp": 2},
        scripted([0, 0, 1, 0, 0, 0, 0, 1, 0, 1, 0, 0, 1, 1, 0, 0]),
        16,
    )
    yield (
        "bounds_tight_min10_max20_random",
        {**base, "startVal": 15, "stepSizes": [8, 4, 2], "minVal": 10, "maxVal": 20, "nTrials": 40},
        scripted(bernoulli(0.55, 60, seed=3)),
        60,
    )
    yield (
        "bounds_start_below_min",
        {**base, "startVal": 0, "stepSizes": 4, "minVal": 5, "maxVal": 50},
        scripted([0, 1, 1, 0, 1, 1, 1, 1, 1, 1, 0, 0]),
        12,
    )
    yield (
        "bounds_start_above_max",
        {**base, "startVal": 60, "stepSizes": 4, "minVal": 5, "maxVal": 50},
        scripted([1, 0, 0, 1, 1, 0, 0, 0, 0, 1, 1, 1]),
        12,
    )
    yield (
        "bounds_float_min0_step2.5",
        {**base, "startVal": 6, "stepSizes": 2.5, "minVal": 0, "maxVal": 12.0},
        scripted([1, 1, 1, 1, 1, 1, 0, 0, 0, 0, 0, 0, 0, 0, 0, 1, 1, 0, 1, 1]),
        20,
    )


def float_cases() -> Iterator[tuple[str, dict[str, Any], Observer, int]]:
    """Fractional step sizes, to pin down PsychoPy's float accumulation."""
    specs = [
        ("float_step0.1", 1.0, 0.1, 1, 1),
        ("float_step0.5", 3.0, 0.5, 1, 2),
        ("float_step2.5", 40, 2.5, 1, 3),
        ("float_steps_0.3_0.1", 0.7, [0.3, 0.1], 1, 2),
        ("float_steps_2.5_0.5_0.25", 10.0, [2.5, 0.5, 0.25], 2, 1),
        ("float_steps_0.2_0.1_0.05_0.01", 0.5, [0.2, 0.1, 0.05, 0.01], 1, 3),
        ("float_start_0.3_int_steps", 0.3, [8, 4, 2], 1, 2),
    ]
    for i, (name, start, steps, n_up, n_down) in enumerate(specs):
        kwargs = {
            "startVal": start,
            "nReversals": 12,
            "stepSizes": steps,
            "nTrials": 40,
            "nUp": n_up,
            "nDown": n_down,
            "stepType": "lin",
        }
        yield name, kwargs, scripted(bernoulli(0.7, 120, seed=500 + i)), 120


def edge_cases() -> Iterator[tuple[str, dict[str, Any], Observer, int]]:
    """Degenerate response patterns, defaults and extreme nReversals / nTrials."""
    n = 30
    patterns = {
        "all_correct": [1] * n,
        "all_wrong": [0] * n,
        "alternating_10": [1, 0] * (n // 2),
        "alternating_01": [0, 1] * (n // 2),
        "pairs_1100": [1, 1, 0, 0] * (n // 4),
        "triples_111000": [1, 1, 1, 0, 0, 0] * (n // 6),
    }
    # (nUp, nDown, applyInitialRule)
    rules = [(1, 1, True), (1, 3, True), (1, 3, False), (2, 1, True), (2, 1, False)]
    for pattern, responses in patterns.items():
        for n_up, n_down, initial in rules:
            kwargs = {
                "startVal": 40,
                "nReversals": 4,
                "stepSizes": [8, 4, 2],
                "nTrials": 10,
                "nUp": n_up,
                "nDown": n_down,
                "applyInitialRule": initial,
                "stepType": "lin",
            }
            name = f"edge_{pattern}_{n_up}up{n_down}down_init{initial}"
            yield name, kwargs, scripted(responses), len(responses)
    yield (
        "edge_defaults_only",
        {"startVal": 40, "stepType": "lin"},
        scripted(bernoulli(0.8, 100, seed=11)),
        100,
    )
    yield (
        "edge_alternating_noinit_1up1down",
        {
            "startVal": 0,
            "nReversals": 6,
            "stepSizes": [3, 2, 1],
            "nUp": 1,
            "nDown": 1,
            "applyInitialRule": False,
            "stepType": "lin",
        },
        scripted([0, 1] * 10),
        20,
    )
    yield (
        "edge_nTrials_large_runs_out",
        {
            "startVal": 40,
            "nReversals": 2,
            "stepSizes": 4,
            "nTrials": 500,
            "nUp": 1,
            "nDown": 2,
            "stepType": "lin",
        },
        scripted(bernoulli(0.7, 80, seed=12)),
        80,
    )
    yield (
        "edge_nReversals_large_runs_out",
        {
            "startVal": 40,
            "nReversals": 1000,
            "stepSizes": [8, 4, 2, 1],
            "nTrials": 0,
            "nUp": 1,
            "nDown": 3,
            "stepType": "lin",
        },
        scripted(bernoulli(0.8, 80, seed=13)),
        80,
    )
    yield (
        "edge_nReversals0_nTrials0",
        {
            "startVal": 40,
            "nReversals": 0,
            "stepSizes": 4,
            "nTrials": 0,
            "nUp": 1,
            "nDown": 1,
            "stepType": "lin",
        },
        scripted([1, 1, 1, 0, 1, 0]),
        6,
    )
    yield (
        "edge_nTrials1_reversal_first_trials",
        {
            "startVal": 40,
            "nReversals": 1,
            "stepSizes": 4,
            "nTrials": 1,
            "nUp": 1,
            "nDown": 3,
            "applyInitialRule": False,
            "stepType": "lin",
        },
        scripted([0, 1, 1, 1, 0, 0, 1]),
        7,
    )


def long_cases() -> Iterator[tuple[str, dict[str, Any], Observer, int]]:
    """A few runs of hundreds of trials."""
    for i, (n_up, n_down) in enumerate(((1, 3), (2, 1), (1, 1))):
        p = 0.5 ** (1 / n_down)
        kwargs = {
            "startVal": 20,
            "nReversals": 40,
            "stepSizes": [4, 2, 1],
            "nTrials": 250,
            "nUp": n_up,
            "nDown": n_down,
            "applyInitialRule": bool(i % 2),
            "stepType": "lin",
        }
        yield f"long_{n_up}up{n_down}down", kwargs, scripted(bernoulli(p, 600, seed=900 + i)), 600


def all_cases() -> list[dict[str, Any]]:
    """Run every case through PsychoPy."""
    generators = (grid_cases, study_cases, bound_cases, float_cases, edge_cases, long_cases)
    records = [run_case(*spec) for gen in generators for spec in gen()]
    names = [r["name"] for r in records]
    if len(set(names)) != len(names):
        raise AssertionError("case names are not unique")
    return records


def dump(psychopy_version: str, cases: list[dict[str, Any]]) -> str:
    """Readable, valid JSON: the header on its own lines, then one line per case."""
    header = {"psychopy_version": psychopy_version, "generated_by": "scripts/psychopy_reference.py"}
    lines = ["{"]
    lines += [f"  {json.dumps(k)}: {json.dumps(v)}," for k, v in header.items()]
    lines.append('  "cases": [')
    lines.append(",\n".join(f"    {json.dumps(case)}" for case in cases))
    lines += ["  ]", "}", ""]
    return "\n".join(lines)


def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--out", type=Path, default=Path("tests/data/psychopy_stairs.json"))
    args = parser.parse_args(argv)

    import psychopy
    from psychopy import logging

    # PsychoPy warns on the console when it raises nReversals; the record shows the result.
    logging.console.setLevel(logging.ERROR)
    cases = all_cases()
    text = dump(psychopy.__version__, cases)
    if json.loads(text)["cases"] != cases:
        raise AssertionError("the JSON does not round-trip")
    args.out.parent.mkdir(parents=True, exist_ok=True)
    args.out.write_text(text)
    finished = sum(c["finished"] for c in cases)
    print(f"wrote {len(cases)} cases ({finished} finished) to {args.out} ({len(text)} bytes)")


if __name__ == "__main__":
    main()
