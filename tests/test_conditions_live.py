"""Conditions on the live display: each interval with its condition's update policy, tracker
(head-motion profile) and light field, checked before anything opens."""

from __future__ import annotations

import subprocess
import sys

import numpy as np
import pytest

from latency_lab.conditions import condition_setups, with_params
from latency_lab.errors import CLIError
from latency_lab.stimulus import resolve_stage
from protocols import load_study, read_header, read_trial_log
from tracker import read_trace

STUDY = """\
[staircase]
step_sizes_ms = [8, 4]
n_reversals = 2
n_trials = 3
[[staircases]]
start_ms = 20
[trial]
interval_s = 0.3
isi_s = 0.1
cue = false
[session]
practice_trials = 0
[interleave]
seed = 3
[[conditions]]
name = "scanline"
update = "scanline"
[[conditions]]
name = "frame1"
update = "frame:1"
motion = {freq_hz = 1.0}
"""

URL = "synthetic://sway?amplitude_m=0.15&freq_hz=0.5&rate_hz=5000"


def test_with_params_sets_replaces_and_keeps_order():
    assert with_params(URL, ()) == URL
    assert with_params(URL, (("freq_hz", "1.0"), ("seed", "4"))) == (
        "synthetic://sway?amplitude_m=0.15&freq_hz=1.0&rate_hz=5000&seed=4")


def _setups(tmp_path, extra="", **kw):
    p = tmp_path / "s.toml"
    p.write_text(STUDY + extra)
    study = load_study(p)
    stage = resolve_stage(study, source=str(p))
    return p, stage, condition_setups(study, source=str(p), policy="scanline", url=URL,
                                      stage=stage, **kw)


def test_each_condition_gets_its_policy_tracker_and_the_shared_stage(tmp_path):
    _, stage, s = _setups(tmp_path)
    assert list(s) == ["scanline", "frame1"]
    assert s["scanline"].policy == "scanline" and s["frame1"].policy == "frame:1"
    assert "freq_hz=0.5" in s["scanline"].url and "freq_hz=1.0" in s["frame1"].url
    assert all("centre_z_m=0.6" in c.url for c in s.values())  # at the viewing distance
    assert s["scanline"].stage is stage and s["frame1"].stage is stage


@pytest.mark.parametrize(("extra", "key"), [
    ('[[conditions]]\nname = "bad"\nupdate = "sometimes"\n', "update"),
    ('[[conditions]]\nname = "bad"\nmotion = {freq_hz = "fast"}\n', "motion"),
    ('[[conditions]]\nname = "bad"\nmotion = {speed = 2}\n', "motion"),
    ('[[conditions]]\nname = "bad"\ntracker = "carrier-pigeon://x"\n', "tracker"),
    ('[[conditions]]\nname = "bad"\nstimulus = {lightfield = "missing.npy"}\n', "stimulus"),
])
def test_a_bad_condition_setting_names_the_file_the_condition_and_the_key(tmp_path, extra,
                                                                          key):
    with pytest.raises(CLIError) as e:
        _setups(tmp_path, extra)
    msg = str(e.value)
    assert str(tmp_path / "s.toml") in msg and "'bad'" in msg and key in msg
    assert "\n" not in msg


def test_a_bad_condition_fails_the_session_before_anything_is_written(tmp_path):
    p = tmp_path / "s.toml"
    p.write_text(STUDY + '[[conditions]]\nname = "bad"\nupdate = "sometimes"\n')
    data = tmp_path / "data"
    r = subprocess.run([sys.executable, "-m", "latency_lab", "session", "--participant", "B",
                        "--observer", "simulated", "--config", str(p), "--display",
                        "headless", "--data", str(data)], capture_output=True, text=True,
                       timeout=120)
    assert r.returncode == 2
    assert len(r.stderr.strip().splitlines()) == 1 and "'bad': update" in r.stderr
    assert not data.exists()


@pytest.mark.subprocess
@pytest.mark.slow
def test_a_live_session_presents_each_condition_with_its_own_policy_and_motion(tmp_path):
    p = tmp_path / "s.toml"
    p.write_text(STUDY)
    data = tmp_path / "data"
    r = subprocess.run([sys.executable, "-m", "latency_lab", "session", "--participant", "L",
                        "--observer", "simulated:threshold=12,seed=1", "--config", str(p),
                        "--display", "headless", "--data", str(data)],
                       capture_output=True, text=True, timeout=240)
    assert r.returncode == 0, r.stderr
    folder = data / "sub-L" / "ses-1"
    disp = read_header(folder)["display"]
    conds = disp["conditions"]
    assert conds["scanline"]["policy"] == "scanline" and conds["frame1"]["policy"] == "frame:1"
    assert "freq_hz=1.0" in conds["frame1"]["tracker"]
    rows = read_trial_log(folder).rows
    assert {r["condition"] for r in rows} == {"scanline", "frame1"}
    for row in rows:  # each interval's trace: its condition, from its condition's tracker
        for k in (1, 2):
            meta = read_trace(folder / row[f"trace_interval{k}"]).meta
            assert meta["condition"] == row["condition"]
            want = "freq_hz=1.0" if row["condition"] == "frame1" else "freq_hz=0.5"
            assert want in meta["source"]
    # Per-frame updates show every line the pose of the frame's start: the reference
    # interval's motion to photon is about half a refresh (8 ms at 60 Hz) longer than with
    # per-scanline updates, which is the comparison the conditions exist for.
    ref = {c: np.median([r["measured_reference_ms"] for r in rows if r["condition"] == c])
           for c in ("scanline", "frame1")}
    assert ref["frame1"] > ref["scanline"] + 4, ref
