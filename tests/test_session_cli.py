"""``latency-lab session``: headless and windowed sessions in real time, faults, crash, resume.

Every session here is a real child process running the CLI: a live tracker source (synthetic
motion paced by the clock, or the device emulator on a real pty), the delay line, the JIT
simulator and, for the window tests, a real window on Xvfb driven by real key events
(xdotool). The study is made short with a config file.
"""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest
from helpers import error_lines, find_window, xdotool

from protocols import (
    NullPresenter,
    ScriptedObserver,
    SessionRunner,
    StudyConfig,
    load_study,
    read_header,
    read_trial_log,
)

pytestmark = [pytest.mark.subprocess, pytest.mark.slow]

SHORT = """
[staircase]
step_sizes_ms = [8, 4]
n_reversals = 3
n_trials = 6

[[staircases]]
start_ms = 40
[[staircases]]
start_ms = 0

[trial]
interval_s = 0.3
isi_s = 0.1
cue = false

[session]
practice_trials = 1
"""


@pytest.fixture
def short(tmp_path):
    p = tmp_path / "short.toml"
    p.write_text(SHORT)
    return p


def _session(*args: str, env: dict | None = None, **kw) -> subprocess.Popen:
    return subprocess.Popen([sys.executable, "-m", "latency_lab", "session", *args],
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                            env=env, **kw)


def _run(*args: str, timeout: float = 180, env: dict | None = None, **kw):
    p = _session(*args, env=env, **kw)
    out, err = p.communicate(timeout=timeout)
    return p.returncode, out, err


def _rows(folder: Path) -> list[dict]:
    try:
        return read_trial_log(folder).rows
    except Exception:
        return []


def _uninterrupted_levels(folder: Path) -> tuple[list, list]:
    """The log's trials, and those of an uninterrupted run given the same responses."""
    hdr = read_header(folder)
    rows = read_trial_log(folder).rows
    study = StudyConfig.from_dict(hdr["config"])
    ref_dir = folder.parent.parent.parent / "reference"
    runner = SessionRunner(study, participant=hdr["participant"], session=hdr["session"],
                           data_dir=ref_dir, observer=ScriptedObserver(
                               [bool(r["correct"]) for r in rows]),
                           presenter=NullPresenter(), seed=int(hdr["seeds"]["trials"]))
    runner.run()
    ref = read_trial_log(ref_dir / f"sub-{hdr['participant']}" / f"ses-{hdr['session']}").rows
    keys = ("trial", "phase", "staircase", "staircase_trial", "level_index", "latency_ms",
            "latency_interval", "correct", "reversal", "next_latency_ms")
    return ([tuple(r[k] for k in keys) for r in rows], [tuple(r[k] for k in keys) for r in ref])


def test_headless_session_with_a_simulated_observer(short, tmp_path):
    data = tmp_path / "data"
    args = ("--participant", "P01", "--display", "headless", "--observer",
            "simulated:threshold=12,seed=4", "--config", str(short), "--data", str(data))
    rc, out, err = _run(*args)
    assert rc == 0, err
    assert "session completed" in out and "baseline latency of this display" in out
    folder = data / "sub-P01" / "ses-1"
    hdr = read_header(folder)
    assert hdr["status"] == "completed"
    disp = hdr["display"]
    assert disp["mode"] == "headless" and disp["policy"] == "scanline"
    assert disp["baseline_latency_ms"] > 0 and disp["baseline_frames"] > 10
    assert "photon time" in disp["baseline_method"]
    rows = read_trial_log(folder).rows
    assert [r["trial"] for r in rows] == list(range(1, len(rows) + 1))
    assert rows[0]["phase"] == "practice" and len(rows) >= 8
    # Each interval is measured: the injected latency plus the session's own motion to
    # photon (each frame drawn just before the virtual 60 Hz refresh: the blank and half a
    # scan-out, the draw and the tracker's batching; more on a loaded machine). The injected
    # latency adds exactly: the latency interval's extra is the reference interval's figure.
    extra = [r["measured_latency_ms"] - r["latency_ms"] for r in rows]
    ref = [r["measured_reference_ms"] for r in rows]

    def med(v):
        return sorted(v)[len(v) // 2]

    assert 3 < med(ref) < 40, ref
    assert abs(med(extra) - med(ref)) < 3, (extra, ref)
    assert all(1 < e < 150 for e in extra + ref), (extra, ref)
    for r in rows:
        for k in (1, 2):
            assert (folder / r[f"trace_interval{k}"]).exists()
    from tracker import read_trace

    tr = read_trace(folder / rows[-1]["trace_interval1"])
    assert tr.complete and 1000 < len(tr.samples) <= 1600  # 0.3 s at 5 kHz
    # the replay job takes a session's trace
    rp = subprocess.run([sys.executable, "-m", "latency_lab", "replay",
                         str(folder / rows[-1]["trace_interval1"]), "--latency-ms", "10",
                         "--out", str(tmp_path / "rp")], capture_output=True, text=True,
                        timeout=120)
    assert rp.returncode == 0 and "real-time factor:" in rp.stdout, rp.stderr

    # the same session again is refused; --force keeps the old one, moved aside
    rc, out, err = _run(*args)
    assert rc == 2 and "already recorded" in err and "--resume" in err and "--force" in err
    assert len(err.strip().splitlines()) == 1
    rc, out, err = _run(*args, "--force")
    assert rc == 0, err
    aside = [p for p in (data / "sub-P01").iterdir() if p.name.startswith("ses-1.replaced-")]
    assert len(aside) == 1 and (aside[0] / "trials.csv").exists()


@pytest.mark.parametrize(("extra", "needle"), [
    (["--observer", "psychic"], "choose keyboard or simulated"),
    (["--observer", "simulated:iq=200"], "unknown parameter 'iq=200'"),
    (["--tracker", "ftp://x"], "unknown source scheme"),
    (["--tracker", "serial:///dev/no-such-tty?protocol=stream"], "no-such-tty"),
])
def test_bad_arguments_say_why(tmp_path, extra, needle):
    rc, _out, err = _run("--participant", "P", "--display", "headless", "--data",
                        str(tmp_path), *extra, timeout=60)
    assert rc == 2, err
    lines = error_lines(err)
    assert len(lines) == 1 and needle in lines[0] and "Traceback" not in err


def test_a_config_with_unknown_fields_names_them(tmp_path):
    bad = tmp_path / "bad.toml"
    bad.write_text("[trial]\ninterval_s = 1\nwobble = 3\n")
    rc, _out, err = _run("--participant", "P", "--display", "headless", "--config", str(bad),
                        "--data", str(tmp_path), timeout=60)
    assert rc == 2 and "wobble" in err and "bad.toml" in err


def test_sigkill_mid_session_then_resume_loses_and_duplicates_nothing(short, tmp_path):
    data = tmp_path / "data"
    args = ("--participant", "K1", "--display", "headless", "--observer",
            "simulated:threshold=15,seed=9", "--config", str(short), "--data", str(data))
    folder = data / "sub-K1" / "ses-1"
    p = _session(*args)
    deadline = time.monotonic() + 120
    while len(_rows(folder)) < 5 and time.monotonic() < deadline and p.poll() is None:
        time.sleep(0.05)
    assert p.poll() is None, p.communicate()[1]
    p.send_signal(signal.SIGKILL)
    p.communicate()
    before = _rows(folder)
    assert len(before) >= 5
    assert read_header(folder)["status"] == "running"  # crashed, not closed
    rc, _out, err = _run(*args)
    assert rc == 2 and "--resume" in err  # a crashed session is not silently restarted
    rc, _out, err = _run(*args, "--resume")
    assert rc == 0, err
    after = read_trial_log(folder).rows
    assert [r["trial"] for r in after] == list(range(1, len(after) + 1))  # none lost or twice
    assert after[:len(before)] == before  # what was recorded is untouched
    assert read_header(folder)["status"] == "completed"
    got, want = _uninterrupted_levels(folder)
    assert got == want


def test_tracker_dropout_pauses_and_the_interval_is_repeated(short, tmp_path, emulator):
    emu = emulator("--protocol", "stream", "--duration", "60", "--dropout-at", "4",
                   "--dropout-for", "1.5")
    data = tmp_path / "data"
    rc, out, err = _run("--participant", "D1", "--display", "headless", "--observer",
                        "simulated:threshold=15,seed=1", "--config", str(short), "--tracker",
                        f"serial://{emu.path}?protocol=stream&timeout_s=5", "--data",
                        str(data))
    assert rc == 0, err
    assert "tracker dropout" in out and "interval repeated" in out
    rows = read_trial_log(data / "sub-D1" / "ses-1").rows
    assert [r["trial"] for r in rows] == list(range(1, len(rows) + 1))
    hdr = read_header(data / "sub-D1" / "ses-1")
    assert hdr["status"] == "completed" and hdr["display"]["tracker"].startswith("serial://")


def test_tracker_that_never_comes_back_aborts_cleanly(short, tmp_path, emulator):
    emu = emulator("--protocol", "stream", "--duration", "60", "--dropout-at", "3",
                   "--dropout-for", "50")
    data = tmp_path / "data"
    rc, out, err = _run("--participant", "D2", "--display", "headless", "--observer",
                        "simulated:threshold=15,seed=1", "--config", str(short), "--tracker",
                        f"serial://{emu.path}?protocol=stream&timeout_s=30", "--data",
                        str(data), "--recover-s", "2")
    assert rc == 1
    assert "did not come back" in out or "did not come back" in err
    assert "--resume" in err
    folder = data / "sub-D2" / "ses-1"
    hdr = read_header(folder)
    assert hdr["status"] == "aborted" and "did not come back" in hdr["abort_reason"]
    rows = read_trial_log(folder).rows
    assert [r["trial"] for r in rows] == list(range(1, len(rows) + 1))


def _drive_keys(title: str, proc: subprocess.Popen, folder: Path, *, until_rows: int | None,
                key: str = "1", timeout: float = 120) -> None:
    wid = find_window(title, timeout=60)
    deadline = time.monotonic() + timeout
    while proc.poll() is None and time.monotonic() < deadline:
        if until_rows is not None and len(_rows(folder)) >= until_rows:
            return
        try:
            xdotool("windowfocus", "--sync", wid, "key", key)
        except AssertionError:
            if proc.poll() is not None:  # the window went away: the session ended
                return
        time.sleep(0.25)


def test_window_session_answered_with_real_key_events(short, tmp_path, xvfb, emulator):
    """Keyboard participant, real window on Xvfb, tracker emulator on a pty."""
    emu = emulator("--protocol", "stream", "--duration", "120")
    data = tmp_path / "data"
    env = dict(os.environ, DISPLAY=xvfb)
    p = _session("--participant", "W1", "--display", "window", "--observer", "keyboard",
                 "--config", str(short), "--tracker",
                 f"serial://{emu.path}?protocol=stream", "--data", str(data), env=env)
    folder = data / "sub-W1" / "ses-1"
    _drive_keys("latency-lab session W1", p, folder, until_rows=None, key="1")
    _out, err = p.communicate(timeout=60)
    assert p.returncode == 0, err
    rows = read_trial_log(folder).rows
    assert len(rows) >= 8 and all(r["response"] == 1 for r in rows)
    assert all(r["rt_ms"] is not None and r["rt_ms"] >= 0 for r in rows)
    disp = read_header(folder)["display"]
    assert disp["mode"] == "window" and "llvmpipe" in disp["gl_renderer"].lower()
    assert disp["baseline_latency_ms"] > 0 and disp["present_ms"] is not None


def test_window_escape_twice_aborts_with_everything_saved_then_resume(short, tmp_path, xvfb):
    data = tmp_path / "data"
    env = dict(os.environ, DISPLAY=xvfb)
    args = ("--participant", "E1", "--observer", "keyboard", "--config", str(short),
            "--data", str(data))
    p = _session(*args, "--display", "window", env=env)
    folder = data / "sub-E1" / "ses-1"
    _drive_keys("latency-lab session E1", p, folder, until_rows=3, key="2")
    wid = find_window("latency-lab session E1")
    xdotool("windowfocus", "--sync", wid, "key", "Escape")
    time.sleep(0.3)
    xdotool("windowfocus", "--sync", wid, "key", "Escape")
    out, err = p.communicate(timeout=60)
    assert p.returncode == 1 and "aborted" in out and "--resume" in err
    hdr = read_header(folder)
    assert hdr["status"] == "aborted" and "Escape" in hdr["abort_reason"]
    kept = read_trial_log(folder).rows
    assert len(kept) >= 3
    # resumed (headless, a simulated participant finishing the staircases): exact levels
    rc, out, err = _run(*args[:2], "--observer", "simulated:seed=3", *args[4:], "--display",
                        "headless", "--resume")
    assert rc == 0, err
    rows = read_trial_log(folder).rows
    assert rows[:len(kept)] == kept
    assert [r["trial"] for r in rows] == list(range(1, len(rows) + 1))
    got, want = _uninterrupted_levels(folder)
    assert got == want
    assert json.loads(json.dumps(read_header(folder)["resumes"]))  # the resume is recorded
    assert load_study(str(tmp_path / "short.toml")).trial.interval_s == 0.3


@pytest.mark.parametrize(("sig", "rc"), [(signal.SIGINT, 130), (signal.SIGTERM, 143)])
def test_a_signal_mid_session_is_recorded_as_interrupted(short, tmp_path, sig, rc):
    data = tmp_path / "data"
    args = ("--participant", "I1", "--display", "headless", "--observer",
            "simulated:threshold=15,seed=2", "--config", str(short), "--data", str(data))
    folder = data / "sub-I1" / "ses-1"
    p = _session(*args)
    deadline = time.monotonic() + 120
    while len(_rows(folder)) < 3 and time.monotonic() < deadline and p.poll() is None:
        time.sleep(0.05)
    assert p.poll() is None, p.communicate()[1]
    p.send_signal(sig)
    _out, err = p.communicate(timeout=60)
    assert p.returncode == rc, err
    lines = error_lines(err)
    assert len(lines) == 1 and "Traceback" not in err, err
    name = signal.Signals(sig).name
    assert f"interrupted ({name})" in lines[0] and "--resume" in lines[0]
    hdr = read_header(folder)
    rows = read_trial_log(folder).rows
    assert hdr["status"] == "interrupted" and hdr["interrupted_by"] == name
    assert hdr["last_trial"] == rows[-1]["trial"] == len(rows) >= 3
    assert f"after trial {len(rows)}" in lines[0]
    assert hdr["ended_utc"] >= hdr["started_utc"]
    # the interrupted session resumes and completes
    rc2, _out, err = _run(*args, "--resume")
    assert rc2 == 0, err
    hdr = read_header(folder)
    assert hdr["status"] == "completed"
    assert hdr["resumes"][-1]["previous_status"] == "interrupted"
    got, want = _uninterrupted_levels(folder)
    assert got == want


@pytest.mark.parametrize(("extra", "needle"), [
    (["--participant", "../../escape"], "--participant"),
    (["--participant", "a/b"], "--participant"),
    (["--session", "0"], "--session"),
    (["--update", "sometimes"], "--update"),
    (["--dropout-ms", "0"], "--dropout-ms"),
    (["--recover-s", "-1"], "--recover-s"),
    (["--observer", "psychic"], "choose keyboard or simulated"),
])
def test_arguments_are_checked_before_anything_opens(tmp_path, extra, needle):
    # A tracker that cannot open: were the argument checked late, its error would come first
    # (or, with a working tracker, the 1 s baseline run would).
    work = tmp_path / "work"
    (work / "data").mkdir(parents=True)
    t0 = time.monotonic()
    rc, out, err = _run("--participant", "P", "--display", "headless", "--data",
                        str(work / "data"), "--tracker",
                        "serial:///dev/no-such-tty?protocol=stream", *extra, "--force",
                        timeout=60)
    assert rc == 2, err
    lines = error_lines(err)
    assert len(lines) == 1 and needle in lines[0] and "Traceback" not in err, err
    assert "no-such-tty" not in err and "baseline" not in out
    assert time.monotonic() - t0 < 30
    assert [p.relative_to(tmp_path) for p in tmp_path.rglob("*")] == [
        Path("work"), Path("work/data")]  # nothing made or moved, inside or outside


def test_a_data_folder_in_a_git_work_tree_is_warned_of(tmp_path):
    repo = tmp_path / "repo"
    repo.mkdir()
    subprocess.run(["git", "init", "-q"], cwd=repo, check=True)
    bad_tracker = ("--tracker", "serial:///dev/no-such-tty?protocol=stream")
    rc, _out, err = _run("--participant", "P", "--display", "headless", *bad_tracker,
                         timeout=60, cwd=repo)
    lines = error_lines(err)
    assert rc == 2 and len(lines) == 2, err
    assert "warning" in lines[0] and "git work tree" in lines[0] and str(repo) in lines[0]
    assert "--data" in lines[0] and "no-such-tty" in lines[1]
    (repo / ".gitignore").write_text("/data/\n")
    rc, _out, err = _run("--participant", "P", "--display", "headless", *bad_tracker,
                         timeout=60, cwd=repo)
    assert rc == 2 and "warning" not in err and len(err.strip().splitlines()) == 1
