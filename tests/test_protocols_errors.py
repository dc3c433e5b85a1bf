"""protocols' errors share one base, keep the builtin their callers catch, and say what is wrong;
the session header records the software version it is given."""

from __future__ import annotations

import importlib.metadata
import json

import numpy as np
import pytest

import protocols
from protocols import (
    AbortSession,
    ConfigError,
    Interleaved,
    NullPresenter,
    ProtocolError,
    ProtocolInputError,
    Response,
    ScriptedObserver,
    SessionExistsError,
    SessionNotFoundError,
    SessionRunner,
    Staircase,
    StaircaseConfig,
    StudyConfig,
    TrialLogError,
    draw_participants,
    fit_psychometric,
    load_study,
    psychometric,
    read_trial_log,
    reversal_threshold,
    simulate_study,
)
from protocols.psychometric import psychometric as psychometric_fn
from protocols.validate import grid_observer, run_staircase

SHORT = StudyConfig(staircases=(StaircaseConfig(start_ms=20.0, n_reversals=2, n_trials=6),),
                    session=protocols.SessionConfig(practice_trials=0))


@pytest.mark.parametrize(("cls", "builtin"), [
    (ConfigError, ValueError), (TrialLogError, ValueError), (ProtocolInputError, ValueError),
    (SessionExistsError, FileExistsError), (SessionNotFoundError, FileNotFoundError),
])
def test_each_error_is_a_protocol_error_and_the_builtin_callers_expect(cls, builtin):
    assert issubclass(cls, ProtocolError)
    assert issubclass(cls, builtin)


def test_abort_session_shares_the_base_but_is_not_a_value_error():
    assert issubclass(AbortSession, ProtocolError)
    assert not issubclass(AbortSession, ValueError)


def test_the_errors_are_still_importable_where_they_were():
    from protocols.config import ConfigError as config_error
    from protocols.observers import AbortSession as abort
    from protocols.schema import TrialLogError as log_error

    assert (config_error, abort, log_error) == (ConfigError, AbortSession, TrialLogError)


@pytest.mark.parametrize(("call", "match"), [
    (lambda: psychometric(1.0, 15.0, -1.0), "slope"),
    (lambda: fit_psychometric([1.0, 2.0], [1]), "differ in length"),
    (lambda: fit_psychometric([1.0, 2.0], [1, 0]).ci(level=2.0), "level"),
    (lambda: StaircaseConfig(start_ms=1.0, base_step_ms=0.0), "base_step_ms"),
    (lambda: Staircase.from_json("{"), "malformed"),
    (lambda: Staircase(StaircaseConfig(start_ms=10.0, n_reversals=2)).update(2), "True or False"),
    (lambda: Interleaved([], seed=1), "at least one"),
    (lambda: reversal_threshold([1.0, np.nan]), "finite"),
    (lambda: draw_participants(0), "n must be"),
    (lambda: ScriptedObserver(), "exactly one"),
    (lambda: Response(3, 0), "choice"),
    (lambda: load_study("/nonexistent/study.toml"), "no such study file"),
])
def test_bad_input_raises_a_protocol_error_that_is_a_value_error(call, match):
    with pytest.raises(ProtocolError, match=match) as info:
        call()
    assert isinstance(info.value, ValueError)


def test_session_folders_in_the_way_or_missing_are_protocol_errors(tmp_path):
    kw = {"participant": "E", "data_dir": tmp_path, "presenter": NullPresenter(),
          "seed": 1}
    SessionRunner(SHORT, observer=ScriptedObserver([True] * 20), **kw).run()
    with pytest.raises(SessionExistsError, match="already recorded"):
        SessionRunner(SHORT, observer=ScriptedObserver([True] * 20), **kw).run()
    with pytest.raises(SessionNotFoundError, match="no session to resume"):
        SessionRunner(SHORT, observer=ScriptedObserver([True]), participant="X",
                      data_dir=tmp_path, presenter=NullPresenter()).resume()
    with pytest.raises(TrialLogError, match="no trial log"):
        read_trial_log(tmp_path)


def test_the_header_records_the_version_it_is_given_or_the_installed_one(tmp_path):
    def header(**kw):
        res = SessionRunner(SHORT, participant="V", observer=ScriptedObserver([True] * 20),
                            presenter=NullPresenter(), seed=1, **kw).run()
        return json.loads((res.folder / "session.json").read_text())

    assert header(data_dir=tmp_path / "a", software_version="9.9.9")["software_version"] == \
        "9.9.9"
    assert header(data_dir=tmp_path / "b")["software_version"] == \
        importlib.metadata.version("latency-lab")
    res = simulate_study(tmp_path / "c", SHORT, participants=draw_participants(1),
                         software_version="1.2.3")
    assert json.loads((res[0].folder / "session.json").read_text())["software_version"] == \
        "1.2.3"


def test_the_stimulus_range_is_the_lowest_floor_and_highest_ceiling():
    study = StudyConfig(staircases=(StaircaseConfig(start_ms=10.0, n_reversals=2, floor_ms=5.0,
                                                    ceiling_ms=50.0),
                                    StaircaseConfig(start_ms=10.0, n_reversals=2, floor_ms=2.0,
                                                    ceiling_ms=40.0)))
    assert study.stimulus_range_ms == (2.0, 50.0)
    open_top = StudyConfig(staircases=(StaircaseConfig(start_ms=10.0, n_reversals=2,
                                                       ceiling_ms=None),))
    with pytest.raises(ConfigError, match="ceiling_ms"):
        _ = open_top.stimulus_range_ms


def test_a_simulated_staircase_draws_once_per_trial_and_evaluates_once_per_level():
    cfg = StudyConfig().staircases[0]
    calls = []
    p_correct = grid_observer(15.0, 3.5, lapse=0.02)
    rng = np.random.default_rng(4)
    s = run_staircase(cfg, lambda level: calls.append(level) or p_correct(level), rng)
    # by hand: the same generator, one draw per trial against psi at the level presented
    ref = np.random.default_rng(4)
    hand = Staircase(cfg)
    while not hand.finished:
        p = float(psychometric_fn(hand.level, 15.0, 3.5, lapse=0.02))
        hand.update(bool(ref.random() < p))
    assert [r.level_ms for r in s.history] == [r.level_ms for r in hand.history]
    assert [r.correct for r in s.history] == [r.correct for r in hand.history]
    assert len(calls) == s.n_trials
    assert p_correct.cache_info().currsize == len(set(calls))
