"""The session runner: files, durability, abort, crash and resume, bad input."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import textwrap
import time

import numpy as np
import pytest

from protocols import (
    ConfigError,
    IntervalResult,
    NullPresenter,
    ScriptedObserver,
    SimulatedObserver,
    StudyConfig,
    TrialLogError,
    load_study,
    read_header,
    read_trial_log,
    resume_session,
    run_session,
    simulate_study,
)
from protocols.schema import COLUMN_NAMES
from protocols.validate import staircase_bias

RESP = list(np.random.default_rng(8).random(2000) < 0.72)
STUDY = StudyConfig(seed=42)


def _levels(folder):
    rows = read_trial_log(folder).rows
    return [(r["phase"], r["staircase"], r["latency_ms"], r["latency_interval"]) for r in rows]


def test_a_complete_session_writes_header_log_and_summary(tmp_path):
    pres = NullPresenter(baseline_ms=1.5)
    res = run_session(STUDY, participant="P01", session=1, data_dir=tmp_path,
                      observer=SimulatedObserver(15.0, seed=1), presenter=pres)
    assert res.status == "completed"
    h = read_header(res.folder)
    assert h["status"] == "completed" and h["seeds"]["trials"] == 42
    assert h["config_sha256"] == STUDY.sha256() and h["display"]["baseline_latency_ms"] == 1.5
    assert h["software_version"] and h["host"]["node"]
    log = read_trial_log(res.folder)
    assert log.torn is None
    rows = log.rows
    assert [r["trial"] for r in rows] == list(range(1, len(rows) + 1))
    assert sum(r["phase"] == "practice" for r in rows) == STUDY.session.practice_trials
    main = [r for r in rows if r["phase"] == "main"]
    assert {r["staircase"] for r in main} == {0, 1}
    assert all(r["correct"] == (r["response"] == r["latency_interval"]) for r in rows)
    assert all(r["measured_latency_ms"] == r["latency_ms"] + 1.5 for r in main)
    assert len(h["summary"]["staircases"]) == 2
    kinds = [k for k, _ in pres.shown]
    assert kinds[0] == "instructions" and kinds[-1] == "end" and "break" in kinds
    header_line = (res.folder / "trials.csv").read_text().split("\n")[0]
    assert header_line.split(",") == list(COLUMN_NAMES)


def test_abort_keeps_every_trial_and_resume_continues_exactly(tmp_path):
    full = run_session(STUDY, participant="A", data_dir=tmp_path / "full",
                       observer=ScriptedObserver(RESP), presenter=NullPresenter())
    cut = run_session(STUDY, participant="A", data_dir=tmp_path / "cut",
                      observer=ScriptedObserver(RESP, abort_after=37), presenter=NullPresenter())
    assert cut.status == "aborted" and cut.n_trials == 37
    assert read_header(cut.folder)["status"] == "aborted"
    assert len(read_trial_log(cut.folder).rows) == 37
    res = resume_session(STUDY, participant="A", data_dir=tmp_path / "cut",
                         observer=ScriptedObserver(RESP[37:]), presenter=NullPresenter())
    assert res.status == "completed"
    assert _levels(res.folder) == _levels(full.folder)
    assert read_header(res.folder)["resumes"][0]["after_trial"] == 37


def test_sigkill_mid_session_then_resume_loses_and_duplicates_nothing(tmp_path):
    """A real crash: a child process runs a session and is SIGKILLed after some trials."""
    script = textwrap.dedent(f"""
        import sys, time, numpy as np
        from protocols import StudyConfig, ScriptedObserver, run_session
        from protocols.session import NullPresenter
        class Slow(NullPresenter):
            def present_interval(self, info):
                time.sleep(0.002)
                return super().present_interval(info)
        resp = list(np.random.default_rng(8).random(2000) < 0.72)
        run_session(StudyConfig(seed=42), participant="K", data_dir={str(tmp_path)!r},
                    observer=ScriptedObserver(resp), presenter=Slow())
    """)
    proc = subprocess.Popen([sys.executable, "-c", script])
    log = tmp_path / "sub-K" / "ses-1" / "trials.csv"
    deadline = time.monotonic() + 60
    while time.monotonic() < deadline:
        if log.exists() and log.read_text().count("\n") > 30:
            break
        time.sleep(0.005)
    os.kill(proc.pid, signal.SIGKILL)
    proc.wait()
    folder = log.parent
    assert read_header(folder)["status"] == "running"  # the crash left it running
    done = read_trial_log(folder)
    n = len(done.rows)
    assert n >= 30  # the header line plus at least 30 rows were on disk
    res = resume_session(STUDY, participant="K", data_dir=tmp_path,
                         observer=ScriptedObserver(RESP[n:]), presenter=NullPresenter())
    assert res.status == "completed"
    ref = run_session(STUDY, participant="K", data_dir=tmp_path / "ref",
                      observer=ScriptedObserver(RESP), presenter=NullPresenter())
    got = _levels(folder)
    assert got == _levels(ref.folder)
    trials = [r["trial"] for r in read_trial_log(folder).rows]
    assert trials == list(range(1, len(trials) + 1))  # none lost, none duplicated


def test_torn_last_line_is_reported_set_aside_and_rerun(tmp_path):
    cut = run_session(STUDY, participant="T", data_dir=tmp_path,
                      observer=ScriptedObserver(RESP, abort_after=20), presenter=NullPresenter())
    p = cut.folder / "trials.csv"
    text = p.read_text()
    p.write_text(text + text.split("\n")[-2][:25])  # a crash mid-write of row 21
    log = read_trial_log(cut.folder)
    assert log.torn is not None and log.torn_line == 22 and len(log.rows) == 20
    res = resume_session(STUDY, participant="T", data_dir=tmp_path,
                         observer=ScriptedObserver(RESP[20:]), presenter=NullPresenter())
    assert any("torn" in n for n in res.notices)
    assert (cut.folder / "trials.csv.torn").read_text().count("line 22") == 1
    assert read_trial_log(cut.folder).torn is None


def test_corrupt_earlier_line_stops_resume_naming_it(tmp_path):
    cut = run_session(STUDY, participant="C", data_dir=tmp_path,
                      observer=ScriptedObserver(RESP, abort_after=20), presenter=NullPresenter())
    p = cut.folder / "trials.csv"
    lines = p.read_text().split("\n")
    lines[9] = lines[9].replace(",main,", ",mian,") if ",main," in lines[9] else lines[9][:-3]
    p.write_text("\n".join(lines))
    with pytest.raises(TrialLogError, match=r"trials\.csv:10: .*corrupt"):
        resume_session(STUDY, participant="C", data_dir=tmp_path,
                       observer=ScriptedObserver(RESP), presenter=NullPresenter())


def test_resume_with_a_different_config_is_refused_naming_the_difference(tmp_path):
    run_session(STUDY, participant="D", data_dir=tmp_path,
                observer=ScriptedObserver(RESP, abort_after=5), presenter=NullPresenter())
    other = StudyConfig(seed=42, order="random")
    with pytest.raises(ConfigError, match="order: the log has 'shuffled', the config has "
                                          "'random'"):
        resume_session(other, participant="D", data_dir=tmp_path,
                       observer=ScriptedObserver(RESP), presenter=NullPresenter())
    with pytest.raises(FileExistsError, match="already recorded"):
        run_session(STUDY, participant="D", data_dir=tmp_path,
                    observer=ScriptedObserver(RESP), presenter=NullPresenter())


def test_study_toml_round_trip_and_errors(tmp_path):
    good = tmp_path / "study.toml"
    good.write_text(textwrap.dedent("""
        [staircase]
        n_reversals = 10
        step_sizes_ms = [8, 4, 2]
        [[staircases]]
        start_ms = 40
        [[staircases]]
        start_ms = 0
        [[staircases]]
        start_ms = 20
        n_down = 3
        [interleave]
        order = "random"
        seed = 9
        [trial]
        interval_s = 1.5
        [session]
        practice_trials = 2
    """))
    s = load_study(good)
    assert [c.start_ms for c in s.staircases] == [40, 0, 20]
    assert s.staircases[2].n_down == 3 and s.staircases[0].n_reversals == 10
    assert s.order == "random" and s.seed == 9 and s.trial.interval_s == 1.5
    assert StudyConfig.from_dict(json.loads(json.dumps(s.to_dict()))) == s
    cases = [
        ("[trial]\nintervl_s = 1\n", "unknown key 'intervl_s' in \\[trial\\]; allowed: cue, "),
        ("[interleave]\norder = 'zigzag'\n", "order must be one of shuffled, random"),
        ("[[staircases]]\nstart_ms = 40.3\n", r"#1: .*start_ms=40.3 is not a multiple"),
        ("[staircase]\nstop_rule = 'xor'\n", "stop_rule must be 'or' or 'and'"),
        ("[sesion]\n", "unknown key 'sesion' in \\[top level\\]"),
        ("[trial\n", "not valid TOML"),
    ]
    for text, msg in cases:
        bad = tmp_path / "bad.toml"
        bad.write_text(text)
        with pytest.raises(ConfigError, match=msg) as ei:
            load_study(bad)
        assert str(bad) in str(ei.value)


def test_simulated_study_writes_the_real_format(tmp_path):
    res = simulate_study(tmp_path, seed=3)
    assert len(res) == 12 and all(r.status == "completed" for r in res)
    truth = json.loads((tmp_path / "simulation.json").read_text())["truth"]
    th = np.array([t["threshold_ms"] for t in truth])
    assert abs(th.mean() - 15.0) < 3 * 3.1 / np.sqrt(12)
    est = np.array([np.mean(r.thresholds_ms) for r in res])
    assert np.corrcoef(th, est)[0, 1] > 0.3  # estimates track the true thresholds
    for r in res:
        read_header(r.folder)
        assert read_trial_log(r.folder).rows
    again = simulate_study(tmp_path / "again", seed=3)
    assert [x.thresholds_ms for x in again] == [x.thresholds_ms for x in res]


@pytest.mark.slow
def test_default_design_recovers_the_707_point_within_1_ms():
    r = staircase_bias(runs=800, seed=3)
    assert abs(r["bias_ms"]) <= 1.0
    assert all(abs(b) <= 1.2 for b in r["staircase_bias_ms"])


def test_a_bare_present_interval_callable_is_enough(tmp_path):
    seen = []

    def present(info):
        seen.append((info.trial, info.interval, info.latency_ms))
        return IntervalResult(info.latency_ms, info.latency_ms + 2.0, swim_rms_px=0.1)

    res = run_session(STUDY, participant="F", data_dir=tmp_path,
                      observer=ScriptedObserver(RESP, abort_after=10), presenter=present)
    rows = read_trial_log(res.folder).rows
    # Two intervals per trial; the 11th trial was presented, then aborted at its response
    # and not logged.
    assert len(rows) == 10 and len(seen) == 22
    for r in rows:
        lat_iv = [v for t, iv, v in seen if t == r["trial"] and iv == r["latency_interval"]]
        ref_iv = [v for t, iv, v in seen if t == r["trial"] and iv != r["latency_interval"]]
        assert lat_iv == [r["latency_ms"]] and ref_iv == [0.0]
        assert r["measured_latency_ms"] == r["latency_ms"] + 2.0 and r["swim_latency_px"] == 0.1
