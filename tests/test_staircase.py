"""The staircase state machine: the rule, the exact grid, bounds, stopping, serialisation."""

from __future__ import annotations

import dataclasses
import json

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st

from protocols import Staircase, StaircaseConfig

BASE = StaircaseConfig(start_ms=40, n_down=2, n_up=1, step_sizes_ms=(8, 4, 2), n_reversals=6,
                       n_trials=None, max_trials=100)


def run(cfg, responses):
    s = Staircase(cfg)
    levels = []
    for r in responses:
        if s.finished:
            break
        levels.append(s.level)
        s.update(r)
    return s, levels


def test_two_down_one_up_sequence_by_hand():
    # Worked by hand from the rules: 40 (c) 40 (c) -> down 8 -> 32 (w) -> up; reversal at 32,
    # and the reversal's own move already takes the next step, 4 -> 36 (c) 36 (c) -> down;
    # reversal at 36, step 2 -> 34 (w) -> up; reversal at 34 -> 36 (c) 36 (w) -> up (a wrong
    # breaks the run; no reversal, the direction was already up) -> 38.
    s, levels = run(BASE, [1, 1, 0, 1, 1, 0, 1, 0])
    assert levels == [40, 40, 32, 36, 36, 34, 36, 36]
    assert s.level == 38
    assert [r.level_ms for r in s.reversals] == [32, 36, 34]
    assert [r.trial for r in s.reversals] == [2, 4, 5]
    h = s.history
    assert [t.step_ms for t in h] == [0, -8, 4, 0, -2, 2, 0, 2]
    assert h[2].reversal and not h[1].reversal


@given(responses=st.lists(st.booleans(), max_size=400),
       base=st.sampled_from([0.1, 0.5, 0.25, 1.0]))
def test_levels_stay_on_the_exact_grid_and_within_bounds(responses, base):
    cfg = StaircaseConfig(start_ms=round(40 * base, 10), base_step_ms=base,
                          step_sizes_ms=(round(8 * base, 10), round(3 * base, 10), base),
                          floor_ms=0.0, ceiling_ms=round(60 * base, 10), n_reversals=None,
                          n_trials=10_000, max_trials=10_000)
    s = Staircase(cfg)
    for r in responses:
        lvl = s.level
        k = s.level_index
        assert 0 <= k <= 60
        # The level is the double nearest k * base exactly (no accumulated float error).
        assert lvl == float(np.round(k * base, 12))
        s.update(r)


def test_floor_and_ceiling_clip_but_the_move_still_counts():
    s, levels = run(dataclasses.replace(BASE, start_ms=4, floor_ms=0.0), [1, 1, 1, 1, 0])
    assert levels == [4, 4, 0, 0, 0]  # 4 - 8 clips to the floor
    assert s.reversals[0].level_ms == 0
    s, _ = run(dataclasses.replace(BASE, start_ms=96, ceiling_ms=100.0), [0, 0])
    assert s.level == 100


@pytest.mark.parametrize(("rule", "n_rev", "n_trials", "expect_trials", "reason"), [
    ("or", 3, 50, None, "n_reversals"),
    ("or", 50, 7, 7, "n_trials"),
    ("and", 3, 30, 30, "n_reversals and n_trials"),
])
def test_stopping_rules_are_explicit(rule, n_rev, n_trials, expect_trials, reason):
    cfg = dataclasses.replace(BASE, stop_rule=rule, n_reversals=n_rev, n_trials=n_trials)
    s, _ = run(cfg, [1, 1, 0] * 40)
    assert s.finished and s.finish_reason == reason
    if expect_trials:
        assert s.n_trials == expect_trials
    else:
        assert s.n_counted_reversals == 3
    capped, _ = run(dataclasses.replace(BASE, n_reversals=100, max_trials=9), [1] * 20)
    assert capped.finish_reason == "max_trials" and capped.n_trials == 9
    with pytest.raises(RuntimeError, match="finished"):
        capped.update(True)


def test_initial_rule_and_whether_its_reversal_counts():
    cfg = dataclasses.replace(BASE, initial_rule=True)
    s, levels = run(cfg, [1, 1, 0, 1, 1])
    # 1-up/1-down until the first reversal (trial 2), then 2-down-1-up with step 4.
    assert levels == [40, 32, 24, 28, 28]
    assert s.reversals[0].counted
    s2, levels2 = run(dataclasses.replace(cfg, count_initial_reversals=False), [1, 1, 0, 1, 1])
    # The uncounted reversal leaves the step at 8; the next reversal is the first counted.
    assert levels2 == [40, 32, 24, 32, 32]
    assert not s2.reversals[0].counted and s2.reversals[1].counted
    assert s2.n_counted_reversals == 1


def test_kaernbach_weighted_up_down_and_asymmetric_steps():
    k = StaircaseConfig(start_ms=40, n_down=1, n_up=1, step_sizes_ms=(2,), weighted_target=0.75,
                        n_reversals=4)
    assert k.up_steps() == (12,) and k.down_steps() == (4,)  # 6 ms up for every 2 ms down
    s, levels = run(k, [1, 0])
    assert levels == [40, 38] and s.level == 44
    a = dataclasses.replace(BASE, up_step_sizes_ms=(4, 2, 1))
    s, _ = run(a, [0])
    assert s.level == 44


def test_json_round_trip_mid_run_continues_identically():
    rng = np.random.default_rng(3)
    resp = list(rng.random(60) < 0.7)
    a = Staircase(dataclasses.replace(BASE, n_reversals=40))
    for r in resp[:20]:
        a.update(bool(r))
    b = Staircase.from_json(a.to_json())
    for r in resp[20:]:
        if a.finished:
            break
        assert a.level == b.level
        a.update(bool(r))
        b.update(bool(r))
    assert a.to_json() == b.to_json()


def test_tampered_json_is_refused():
    a = Staircase(BASE)
    for r in (1, 1, 0):
        a.update(bool(r))
    d = json.loads(a.to_json())
    d["state"]["level_index"] += 1
    with pytest.raises(ValueError, match="level_index"):
        Staircase.from_json(json.dumps(d))
    with pytest.raises(ValueError, match="malformed"):
        Staircase.from_json("{nope")


@pytest.mark.parametrize(("kw", "field"), [
    ({"start_ms": 40.3}, "start_ms=40.3 is not a multiple of base_step_ms=0.5"),
    ({"n_down": 0}, "n_down"), ({"step_sizes_ms": ()}, "step_sizes_ms"),
    ({"floor_ms": 50.0, "ceiling_ms": 40.0}, "floor_ms"), ({"start_ms": 120.0}, "outside"),
    ({"weighted_target": 0.75}, "n_down=1"), ({"stop_rule": "xor"}, "'or' or 'and'"),
    ({"n_reversals": None, "n_trials": None}, "set n_reversals, n_trials or both"),
    ({"max_trials": 0}, "max_trials"),
])
def test_config_errors_name_the_field(kw, field):
    with pytest.raises(ValueError, match=field):
        dataclasses.replace(BASE, **kw)
