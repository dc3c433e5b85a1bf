"""Staircase.from_psychopy reproduces PsychoPy's StairHandler, case by case.

The expected values in ``tests/data/psychopy_stairs.json`` were recorded from PsychoPy itself
(``scripts/psychopy_reference.py``; its version is in the file), driving each handler as
PsychoPy users do: ``for level in handler: handler.addResponse(r)``.
``tests/data/PSYCHOPY_STAIRHANDLER.md`` describes the algorithm, with source references.
"""

from __future__ import annotations

import json
from pathlib import Path

import pytest

from protocols import Staircase

DATA = json.loads((Path(__file__).parent / "data" / "psychopy_stairs.json").read_text())
CASES = DATA["cases"]


def _float_steps(case) -> bool:
    """Values that are not binary fractions accumulate rounding error in StairHandler."""
    kw = case["kwargs"]
    steps = kw.get("stepSizes", 4)
    vals = [*(steps if isinstance(steps, list) else [steps]), kw["startVal"],
            *(kw[k] for k in ("minVal", "maxVal") if kw.get(k) is not None)]
    return any(float(v) * 1024 != int(float(v) * 1024) for v in vals)


def test_the_golden_file_is_substantial():
    assert len(CASES) >= 100
    assert DATA["psychopy_version"]


@pytest.mark.parametrize("case", CASES, ids=[c["name"] for c in CASES])
def test_levels_and_reversals_match_stairhandler(case):
    s = Staircase.from_psychopy(**case["kwargs"])
    levels = []
    for r in case["responses"]:
        assert not s.finished
        levels.append(s.level)
        s.update(bool(r))
    assert s.finished == case["finished"]
    rev = [x.level_ms for x in s.reversals]
    trials = [x.trial for x in s.reversals]
    if _float_steps(case):
        # Deliberate difference (documented in from_psychopy): exact grid levels here,
        # float accumulation there.
        assert levels == pytest.approx(case["intensities"], abs=1e-9)
        assert rev == pytest.approx(case["reversal_intensities"], abs=1e-9)
    else:
        assert levels == case["intensities"]
        assert rev == case["reversal_intensities"]
    assert trials == case["reversal_trials"]
    assert s.level == pytest.approx(case["next_intensity"], abs=1e-9)


def test_unknown_keywords_and_other_step_types_are_refused():
    with pytest.raises(ValueError, match="unknown StairHandler keyword 'nDwn'"):
        Staircase.from_psychopy(startVal=10, nDwn=2)
    with pytest.raises(ValueError, match="stepType='lin'"):
        Staircase.from_psychopy(startVal=10, stepType="db")
    # Left out, StairHandler's stepType is 'db': not silently taken as 'lin'.
    with pytest.raises(ValueError, match=r"'db \(StairHandler default\)': add stepType='lin'"):
        Staircase.from_psychopy(startVal=10)
