"""protocols.MultiStair against PsychoPy's MultiStairHandler (stairType='simple').

``tests/data/psychopy_multistairs.json`` was recorded from PsychoPy itself by
``scripts/psychopy_multistair_reference.py`` (its version is in the file). With
``method='sequential'`` the whole trial sequence must match; with ``'random'`` PsychoPy's own
RNG orders the conditions, so each condition's own sequence must match (its responses depend
only on its own levels).
"""

from __future__ import annotations

import json
from pathlib import Path

import pytest

from protocols import ConfigError, ProtocolInputError
from protocols.multistair import MultiStair

DATA = json.loads((Path(__file__).parent / "data" / "psychopy_multistairs.json").read_text())
CASES = DATA["cases"]
SEQUENTIAL = [c for c in CASES if c["method"] == "sequential"]
RANDOM = [c for c in CASES if c["method"] == "random"]


def scripted(case):
    """Each label's recorded responses, in its own order."""
    queues = {lab: list(d["responses"]) for lab, d in case["per_label"].items()}
    return lambda label: queues[label].pop(0)


def drive(ms: MultiStair, respond):
    trials = []
    for level, cond in ms:
        r = respond(cond["label"])
        trials.append([cond["label"], level, r])
        ms.addResponse(r)
    return trials


def check_per_label(ms: MultiStair, case):
    for label, want in case["per_label"].items():
        s = ms.staircase(label)
        assert [h.level_ms for h in s.history] == pytest.approx(want["intensities"], abs=1e-9)
        assert [int(h.correct) for h in s.history] == want["responses"]
        assert [r.level_ms for r in s.reversals] == pytest.approx(
            want["reversal_intensities"], abs=1e-9)
        assert [r.trial for r in s.reversals] == want["reversal_trials"]
        assert s.n_trials == want["n_trials_run"]
        assert s.finished == want["finished"]
        assert s.level == pytest.approx(want["next_intensity"], abs=1e-9)


def test_the_golden_file_has_both_methods():
    assert DATA["psychopy_version"]
    assert len(SEQUENTIAL) >= 6 and len(RANDOM) >= 12


@pytest.mark.parametrize("case", SEQUENTIAL, ids=[c["name"] for c in SEQUENTIAL])
def test_sequential_matches_the_whole_sequence(case):
    ms = MultiStair(case["conditions"], method="sequential", seed=0, nTrials=case["nTrials"])
    trials = drive(ms, scripted(case))
    assert [t[0] for t in trials] == [t[0] for t in case["trials"]]
    assert [t[1] for t in trials] == pytest.approx([t[1] for t in case["trials"]], abs=1e-9)
    assert ms.finished and case["finished"]
    check_per_label(ms, case)


@pytest.mark.parametrize("case", RANDOM, ids=[c["name"] for c in RANDOM])
def test_random_matches_every_conditions_sequence(case):
    ms = MultiStair(case["conditions"], method="random", seed=case["randomSeed"],
                    nTrials=case["nTrials"])
    trials = drive(ms, scripted(case))
    assert len(trials) == len(case["trials"])
    check_per_label(ms, case)


def test_trials_name_their_condition_and_keep_its_extra_keys():
    case = next(c for c in SEQUENTIAL if c["name"].startswith("extra_keys"))
    ms = MultiStair(case["conditions"], method="sequential", seed=0)
    level, cond = next(ms)
    assert cond == case["conditions"][0] and cond["ori"] == 45
    assert ms.next_trial().label == "near" and level == 50.0
    assert ms.labels == ("near", "far", "mid")


def test_json_round_trip_resumes_the_same_trials():
    case = next(c for c in RANDOM if c["name"].startswith("study_two_starts"))
    respond = scripted(case)
    whole = MultiStair(case["conditions"], method="random", seed=5)
    seq = drive(whole, scripted(case))
    part = MultiStair(case["conditions"], method="random", seed=5)
    head = []
    for _ in range(17):
        level, cond = next(part)
        r = respond(cond["label"])
        head.append([cond["label"], level, r])
        part.addResponse(r)
    resumed = MultiStair.from_json(part.to_json())
    assert resumed.conditions == part.conditions and resumed.method == "random"
    assert head + drive(resumed, respond) == seq


@pytest.mark.parametrize(("conditions", "kw", "match"), [
    ([], {}, "conditions must be a non-empty list of dicts"),
    ([{"startVal": 1}], {}, r"conditions\[0\] needs a 'label'"),
    ([{"label": "a", "startVal": 1}], {}, r"\('a'\) has stepType 'db \(StairHandler default"),
    ([{"label": "a"}], {}, r"conditions\[0\] needs a 'startVal'"),
    ([{"label": "", "startVal": 1}], {}, "label'\\] must be a non-empty string"),
    ([{"label": "a", "startVal": 1, "stepType": "log"}], {}, r"\('a'\) has stepType 'log'"),
    ([{"label": "a", "startVal": 1, "stepType": "lin", "minVal": 10, "maxVal": 5}], {},
     r"\('a'\): StaircaseConfig.floor_ms \(10.0\) must be below"),
    ([{"label": "a", "startVal": 1, "stepType": "lin"}], {"method": "shuffle"},
     "method must be 'random'"),
])
def test_bad_conditions_are_refused(conditions, kw, match):
    with pytest.raises(ConfigError, match=match):
        MultiStair(conditions, seed=1, **kw)


def test_unknown_label_and_full_random():
    cond = {"nTrials": 3, "nReversals": 1, "nUp": 1, "nDown": 1, "stepType": "lin"}
    ms = MultiStair([{"label": "a", "startVal": 10, **cond},
                     {"label": "b", "startVal": 20, **cond}], method="fullRandom", seed=3)
    with pytest.raises(ProtocolInputError, match="no condition labelled 'c'"):
        ms.staircase("c")
    labels = []
    for _level, c in ms:
        labels.append(c["label"])
        ms.addResponse(len(labels) % 2)
        assert len(labels) < 50
    assert ms.finished and all(ms.staircase(x).n_trials >= 3 for x in "ab")
    assert len(labels) == ms.staircase("a").n_trials + ms.staircase("b").n_trials
