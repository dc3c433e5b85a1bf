"""Experimental conditions in the study file, the trial order, the log and the simulation."""

from __future__ import annotations

import collections
import json
import subprocess
import sys
import textwrap

import numpy as np
import pytest

from protocols import (
    ConditionConfig,
    ConditionObserver,
    ConfigError,
    NullPresenter,
    ProtocolInputError,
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
from protocols.schema import ADDED_COLUMNS, COLUMN_NAMES, format_row

TWO = """
[staircase]
n_reversals = 4
n_trials = 16
max_trials = 20
[interleave]
seed = 5
[session]
practice_trials = 2
[[conditions]]
name = "scanline"
update = "scanline"
[[conditions]]
name = "frame1"
update = "frame:1"
motion = {freq_hz = 1.0, amplitude_m = 0.1, smooth = true, shape = "sine"}
start_ms = [30, 10]
staircase = { n_trials = 12 }
"""


def _study(tmp_path, text=TWO, name="study.toml"):
    p = tmp_path / name
    p.write_text(textwrap.dedent(text))
    return p


def test_conditions_parse_into_a_flat_staircase_list(tmp_path):
    s = load_study(_study(tmp_path))
    assert s.condition_names == ("scanline", "frame1")
    a, b = s.conditions
    # scanline: the default design's two starts; frame1: its own starts and trial count
    assert a.staircases == (0, 1) and b.staircases == (2, 3)
    assert [c.start_ms for c in s.staircases] == [40.0, 0.0, 30.0, 10.0]
    assert [c.n_trials for c in s.staircases] == [16, 16, 12, 12]
    assert all(c.n_reversals == 4 for c in s.staircases)
    assert a.update == "scanline" and b.update == "frame:1" and a.tracker is None
    assert b.motion == (("amplitude_m", "0.1"), ("freq_hz", "1.0"), ("shape", "sine"),
                        ("smooth", "true"))
    assert [s.condition_of(i) for i in (-1, 0, 1, 2, 3)] == ["", "scanline", "scanline",
                                                               "frame1", "frame1"]
    assert s.condition("frame1") is b
    with pytest.raises(ConfigError, match=r"no condition 'nope'.*scanline, frame1"):
        s.condition("nope")
    # the design round-trips through session.json's dict, and the conditions change its hash
    assert StudyConfig.from_dict(json.loads(json.dumps(s.to_dict()))) == s
    plain = load_study(_study(tmp_path, TWO.split("[[conditions]]")[0], "plain.toml"))
    assert "conditions" not in plain.to_dict() and plain.conditions == ()
    assert plain.condition_of(0) == "" and plain.condition_names == ()


def test_a_conditions_stimulus_is_relative_to_the_study_file(tmp_path):
    p = _study(tmp_path, TWO + '[conditions.stimulus]\nlightfield = "b/views.npy"\n')
    s = load_study(p)
    stim = s.conditions[1].stimulus
    assert stim is not None and stim.path() == str(tmp_path / "b" / "views.npy")
    assert s.conditions[0].stimulus is None


@pytest.mark.parametrize(("extra", "match"), [
    ('[[conditions]]\nname = "frame1"\n', r"#2 and #3 are both named 'frame1'"),
    ('[[conditions]]\nname = "x"\nspeed = 2\n', r"unknown key 'speed' in \[conditions #3\]"),
    ('[[conditions]]\nupdate = "scanline"\n', r"\[\[conditions\]\] #3 has no name"),
    ('[[conditions]]\nname = "a b"\n', r"#3: name 'a b' must be"),
    ('[[conditions]]\nname = "x"\nstart_ms = "forty"\n', r"#3 \(x\): start_ms must be"),
    ('[[conditions]]\nname = "x"\nmotion = {freq_hz = [1, 2]}\n', r"#3 \(x\): motion.freq_hz"),
    ('[[conditions]]\nname = "x"\nstaircase = {n_ups = 1}\n', r"#3 \(x\): unknown key 'n_ups'"),
    ('[[conditions]]\nname = "x"\nmethod = "quest"\n', r"#3 \(x\).*method must be one of"),
    ('[[conditions]]\nname = "x"\nstart_ms = 200\n', r"#3 \(x\): staircase 1: .*start"),
    ('[[conditions]]\nname = "x"\nstimulus = {lightfeld = "a"}\n',
     r"unknown key 'lightfeld' in \[conditions #3 stimulus\]"),
])
def test_bad_conditions_name_the_file_the_condition_and_the_key(tmp_path, extra, match):
    p = _study(tmp_path, TWO + extra)
    with pytest.raises(ConfigError, match=match) as e:
        load_study(p)
    assert str(p) in str(e.value) and "\n" not in str(e.value)


def test_a_bad_condition_stops_the_cli_with_one_line_and_exit_2(tmp_path):
    p = _study(tmp_path, TWO + '[[conditions]]\nname = "frame1"\n')
    r = subprocess.run([sys.executable, "-m", "latency_lab", "session", "--participant", "P1",
                        "--config", str(p), "--display", "headless", "--data",
                        str(tmp_path / "data"), "--observer", "simulated"],
                       capture_output=True, text=True, timeout=120)
    assert r.returncode == 2, r.stderr
    lines = r.stderr.strip().splitlines()
    assert len(lines) == 1 and str(p) in lines[0] and "'frame1'" in lines[0]
    assert not (tmp_path / "data").exists()  # nothing was written


def test_every_staircase_belongs_to_one_condition():
    sc = StudyConfig().staircases
    with pytest.raises(ConfigError, match="exactly one condition"):
        StudyConfig(staircases=sc, conditions=(ConditionConfig("a", (0,)),))
    with pytest.raises(ConfigError, match="exactly one condition"):
        StudyConfig(staircases=sc, conditions=(ConditionConfig("a", (0, 1)),
                                               ConditionConfig("b", (1,))))
    with pytest.raises(ConfigError, match=r"two conditions are named 'a'"):
        StudyConfig(staircases=sc, conditions=(ConditionConfig("a", (0,)),
                                               ConditionConfig("a", (1,))))


class _Recorder(NullPresenter):
    def __init__(self):
        super().__init__()
        self.intervals = []

    def present_interval(self, info):
        self.intervals.append((info.trial, info.phase, info.condition))
        return super().present_interval(info)


RESP = list(np.random.default_rng(3).random(4000) < 0.75)


def test_trials_interleave_across_conditions_and_each_row_names_its_condition(tmp_path):
    study = load_study(_study(tmp_path))
    pres = _Recorder()
    res = run_session(study, participant="C1", data_dir=tmp_path / "d",
                      observer=ScriptedObserver(RESP), presenter=pres)
    assert res.status == "completed"
    rows = read_trial_log(res.folder).rows
    main = [r for r in rows if r["phase"] == "main"]
    assert all(r["condition"] == study.condition_of(r["staircase"]) for r in main)
    assert all(r["condition"] == "" for r in rows if r["phase"] == "practice")
    per = collections.Counter(r["condition"] for r in main)
    assert set(per) == {"scanline", "frame1"} and per["frame1"] <= 24
    # interleaved: the conditions alternate within the first passes, not in blocks
    first = [r["condition"] for r in main[:8]]
    assert len(set(first)) == 2
    # the presenter was told each interval's condition (it switches policy and stimulus)
    by_trial = {r["trial"]: r["condition"] for r in rows}
    assert all(by_trial[t] == c for t, _, c in pres.intervals)
    summ = read_header(res.folder)["summary"]["staircases"]
    assert [s["condition"] for s in summ] == ["scanline", "scanline", "frame1", "frame1"]
    assert (res.folder / "trials.csv").read_text().split("\n")[0].split(",") == list(
        COLUMN_NAMES)
    assert "condition" in ADDED_COLUMNS  # older logs read it as empty


def _levels(folder):
    return [(r["phase"], r["staircase"], r["condition"], r["latency_ms"], r["latency_interval"])
            for r in read_trial_log(folder).rows]


def test_a_session_with_conditions_resumes_exactly(tmp_path):
    study = load_study(_study(tmp_path))
    full = run_session(study, participant="R", data_dir=tmp_path / "full",
                       observer=ScriptedObserver(RESP), presenter=NullPresenter())
    cut = run_session(study, participant="R", data_dir=tmp_path / "cut",
                      observer=ScriptedObserver(RESP, abort_after=23), presenter=NullPresenter())
    assert cut.status == "aborted"
    res = resume_session(study, participant="R", data_dir=tmp_path / "cut",
                         observer=ScriptedObserver(RESP[23:]), presenter=NullPresenter())
    assert res.status == "completed" and _levels(res.folder) == _levels(full.folder)


def test_a_log_whose_condition_disagrees_with_its_design_is_refused_on_resume(tmp_path):
    study = load_study(_study(tmp_path))
    cut = run_session(study, participant="X", data_dir=tmp_path,
                      observer=ScriptedObserver(RESP, abort_after=12), presenter=NullPresenter())
    p = cut.folder / "trials.csv"
    log = read_trial_log(cut.folder)
    lines = p.read_text().split("\n")
    k = next(i for i, r in enumerate(log.rows) if r["phase"] == "main")
    row = dict(log.rows[k])
    row["condition"] = "frame1" if row["condition"] == "scanline" else "scanline"
    # a valid CRC: the row is well formed, only its condition is wrong
    lines[k + 1] = format_row(row).rstrip("\n")
    before = "\n".join(lines)
    p.write_text(before)
    with pytest.raises(TrialLogError, match=rf"trials\.csv:{k + 2}: .*condition"):
        resume_session(study, participant="X", data_dir=tmp_path,
                       observer=ScriptedObserver(RESP), presenter=NullPresenter())
    assert p.read_text() == before  # nothing changed


def test_the_condition_observer_routes_each_trial(tmp_path):
    study = load_study(_study(tmp_path))
    always = ScriptedObserver([True] * 4000)
    never = ScriptedObserver([False] * 4000)
    res = run_session(study, participant="O", data_dir=tmp_path,
                      observer=ConditionObserver({"scanline": always, "frame1": never},
                                                 default=always),
                      presenter=NullPresenter())
    rows = [r for r in read_trial_log(res.folder).rows if r["phase"] == "main"]
    assert all(r["correct"] == (r["condition"] == "scanline") for r in rows)
    with pytest.raises(ProtocolInputError, match="no observer for condition ''"):
        run_session(study, participant="O2", data_dir=tmp_path,
                    observer=ConditionObserver({"scanline": always}), presenter=NullPresenter())


def test_simulated_conditions_have_their_known_difference(tmp_path):
    study = load_study(_study(tmp_path))
    simulate_study(tmp_path / "d", study, n=3, seed=2, condition_effects_ms={"frame1": 5.0})
    truth = json.loads((tmp_path / "d" / "simulation.json").read_text())["truth"]
    assert len(truth) == 6
    by = {(t["participant"], t["condition"]): t["threshold_ms"] for t in truth}
    for pid in ("S01", "S02", "S03"):
        assert by[pid, "frame1"] == pytest.approx(by[pid, "scanline"] + 5.0)
    with pytest.raises(ProtocolInputError, match="'fast', which is not a condition"):
        simulate_study(tmp_path / "e", study, n=1, condition_effects_ms={"fast": 1.0})
    assert not (tmp_path / "e").exists()


def test_more_conditions_of_a_high_threshold_are_answered_less_often(tmp_path):
    """A large effect is visible in the responses: the simulated observer of the condition
    with the higher threshold is right less often at the same latencies."""
    study = load_study(_study(tmp_path))
    obs = ConditionObserver({"scanline": SimulatedObserver(5.0, seed=1),
                             "frame1": SimulatedObserver(60.0, seed=2)},
                            default=SimulatedObserver(5.0, seed=3))
    res = run_session(study, participant="H", data_dir=tmp_path, observer=obs,
                      presenter=NullPresenter())
    rows = [r for r in read_trial_log(res.folder).rows if r["phase"] == "main"]
    mean = {c: np.mean([r["latency_ms"] for r in rows if r["condition"] == c])
            for c in ("scanline", "frame1")}
    assert mean["frame1"] > mean["scanline"] + 10


def test_simulate_cli_writes_a_two_condition_study_with_its_known_difference(tmp_path):
    p = _study(tmp_path)
    out = tmp_path / "sim"
    base = [sys.executable, "-m", "latency_lab", "simulate", "--config", str(p),
            "--participants", "2", "--seed", "4"]
    r = subprocess.run([*base, "--out", str(out), "--condition-effect", "frame1=5", "--json"],
                       capture_output=True, text=True, timeout=120)
    assert r.returncode == 0, r.stderr
    rows = json.loads(r.stdout)["sessions"]
    assert [(x["participant"], x["condition"]) for x in rows] == [
        ("S01", "scanline"), ("S01", "frame1"), ("S02", "scanline"), ("S02", "frame1")]
    assert rows[1]["true_threshold_ms"] == pytest.approx(rows[0]["true_threshold_ms"] + 5,
                                                         abs=2e-3)
    log = read_trial_log(out / "sub-S01" / "ses-1")
    assert {x["condition"] for x in log.rows if x["phase"] == "main"} == {"scanline",
                                                                          "frame1"}
    for bad, match in (("fast=5", "'fast' is not a condition"), ("frame1", "use NAME=MS"),
                       ("frame1=x", "use NAME=MS")):
        r = subprocess.run([*base, "--out", str(tmp_path / "no"), "--condition-effect", bad],
                           capture_output=True, text=True, timeout=120)
        assert r.returncode == 2 and match in r.stderr
        assert len(r.stderr.strip().splitlines()) == 1
        assert not (tmp_path / "no").exists()


PSI = TWO.replace('update = "frame:1"\n', 'update = "frame:1"\nmethod = "psi"\n'
                  'psi = { n_trials = 15, lapses = [0.0, 0.02] }\n')


def test_a_condition_may_use_the_psi_method_beside_the_staircases(tmp_path):
    study = load_study(_study(tmp_path, PSI))
    from protocols.psi import PsiConfig
    a, b = study.conditions
    assert b.method == "psi" and a.method == "staircase"
    psis = [study.staircases[i] for i in b.staircases]
    assert all(isinstance(c, PsiConfig) for c in psis)
    assert [c.start_ms for c in psis] == [30.0, 10.0]  # one per start, on the grid
    assert all(c.n_trials == 15 and c.lapses == (0.0, 0.02) and c.ceiling_ms == 100.0
               for c in psis)
    assert StudyConfig.from_dict(json.loads(json.dumps(study.to_dict()))) == study
    full = run_session(study, participant="Q", data_dir=tmp_path / "full",
                       observer=SimulatedObserver(15.0, seed=2), presenter=NullPresenter())
    rows = [r for r in read_trial_log(full.folder).rows if r["phase"] == "main"]
    assert sum(r["condition"] == "frame1" for r in rows) == 30
    summ = read_header(full.folder)["summary"]["staircases"]
    assert [s.get("estimate", "reversals") for s in summ] == ["reversals", "reversals",
                                                              "posterior", "posterior"]
    assert all(0 < s["threshold_ms"] < 100 for s in summ[2:])
    # resumable: the psi procedures replay from the log to the same next levels
    cut = run_session(study, participant="Q", data_dir=tmp_path / "cut",
                      observer=ScriptedObserver([r["correct"] for r in read_trial_log(
                          full.folder).rows], abort_after=25), presenter=NullPresenter())
    assert cut.status == "aborted"
    res = resume_session(study, participant="Q", data_dir=tmp_path / "cut",
                         observer=ScriptedObserver([r["correct"] for r in read_trial_log(
                             full.folder).rows][25:]), presenter=NullPresenter())
    assert res.status == "completed" and _levels(res.folder) == _levels(full.folder)


@pytest.mark.parametrize(("extra", "match"), [
    ("psi = { n_trials = 10 }\n", r"a psi table needs method = \"psi\""),
    ('method = "psi"\npsi = { n_trails = 10 }\n', r"psi procedure 1: unknown psi setting "
                                                 r"'n_trails'"),
    ('method = "psi"\npsi = { floor_ms = 5 }\n', r"psi.floor_ms is not a psi setting here"),
])
def test_bad_psi_settings_name_the_condition_and_the_key(tmp_path, extra, match):
    p = _study(tmp_path, TWO + '[[conditions]]\nname = "x"\n' + extra)
    with pytest.raises(ConfigError, match=match):
        load_study(p)


def test_the_example_conditions_study_loads():
    from pathlib import Path
    s = load_study(Path(__file__).resolve().parents[1] / "examples" / "conditions-study.toml")
    assert s.condition_names == ("scanline", "frame1")
    assert [c.update for c in s.conditions] == ["scanline", "frame:1"]
    assert len(s.staircases) == 4 and all(c.n_trials == 16 for c in s.staircases)
