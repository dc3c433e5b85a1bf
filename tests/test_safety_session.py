"""How a session ends is recorded in session.json: aborted, interrupted (with the signal), the
time and the last trial written; the participant and session are checked before anything."""

from __future__ import annotations

import datetime as dt
import os
import signal
import subprocess
import threading

import pytest

from latency_lab.commands.session import git_exposure
from protocols import (
    ConfigError,
    NullPresenter,
    ScriptedObserver,
    SessionRunner,
    StudyConfig,
    read_header,
    read_trial_log,
)
from protocols.session import Interrupted, check_session_ids


class _InterruptAfter(ScriptedObserver):
    """Answers, then raises ``exc`` at response ``n`` (as a signal handler would)."""

    def __init__(self, n, exc):
        super().__init__([True] * 400)
        self._at, self._exc = n, exc

    def respond(self, ctx):
        if self.n == self._at:
            raise self._exc
        return super().respond(ctx)


def _runner(tmp_path, observer, participant="P1"):
    return SessionRunner(StudyConfig(), participant=participant, session=1,
                         data_dir=tmp_path, observer=observer, presenter=NullPresenter(),
                         seed=1)


def _recent(stamp):
    t = dt.datetime.fromisoformat(stamp)
    return abs((dt.datetime.now(dt.UTC) - t).total_seconds()) < 60


@pytest.mark.parametrize(("exc", "name"), [(KeyboardInterrupt(), "SIGINT"),
                                           (Interrupted("SIGTERM"), "SIGTERM")])
def test_an_interrupt_is_recorded_then_goes_on(tmp_path, exc, name):
    r = _runner(tmp_path, _InterruptAfter(5, exc))
    with pytest.raises(KeyboardInterrupt):
        r.run()
    hdr = read_header(r.folder)
    rows = read_trial_log(r.folder).rows
    assert len(rows) == 5
    assert hdr["status"] == "interrupted" and hdr["interrupted_by"] == name
    assert hdr["last_trial"] == rows[-1]["trial"] == 5
    assert _recent(hdr["ended_utc"])
    assert hdr["summary"]["trials"] == 5
    # resumable, and the resume records how the last run ended
    res = SessionRunner(StudyConfig(), participant="P1", session=1, data_dir=tmp_path,
                        observer=ScriptedObserver([True] * 400),
                        presenter=NullPresenter()).resume()
    assert res.status == "completed"
    hdr = read_header(r.folder)
    assert hdr["status"] == "completed" and "interrupted_by" not in hdr
    assert hdr["last_trial"] == read_trial_log(r.folder).rows[-1]["trial"]
    prev = hdr["resumes"][-1]
    assert prev["previous_status"] == "interrupted" and prev["interrupted_by"] == name
    assert prev["last_trial"] == 5 and prev["after_trial"] == 5


def test_an_abort_records_the_time_and_the_last_trial(tmp_path):
    r = _runner(tmp_path, ScriptedObserver([True] * 3))
    assert r.run().status == "aborted"
    hdr = read_header(r.folder)
    assert hdr["status"] == "aborted" and hdr["last_trial"] == 3 and _recent(hdr["ended_utc"])
    assert "script ran out" in hdr["abort_reason"]


def test_an_interrupt_before_any_trial_records_last_trial_0(tmp_path):
    r = _runner(tmp_path, _InterruptAfter(0, KeyboardInterrupt()))
    with pytest.raises(KeyboardInterrupt):
        r.run()
    hdr = read_header(r.folder)
    assert hdr["status"] == "interrupted" and hdr["last_trial"] == 0


def test_a_second_sigint_while_the_status_is_written_does_not_lose_it(tmp_path):
    # The first interrupt is being recorded when a second Ctrl-C comes: the header is still
    # written whole, and the second interrupt goes on after it.
    class _Twice(ScriptedObserver):
        def respond(self, ctx):
            if self.n == 2:
                raise KeyboardInterrupt
            return super().respond(ctx)

    if threading.current_thread() is not threading.main_thread():
        pytest.skip("signals reach only the main thread")
    r = _runner(tmp_path, _Twice([True] * 10))
    real = r._set_status

    def slow_status(*a, **kw):
        os.kill(os.getpid(), signal.SIGINT)  # arrives in the middle of the write
        real(*a, **kw)

    r._set_status = slow_status
    with pytest.raises(KeyboardInterrupt):
        r.run()
    assert read_header(r.folder)["status"] == "interrupted"


@pytest.mark.parametrize("bad", ["../../escape", "a/b", "..", "", "sub P", "Zoë", "x\n"])
def test_bad_participant_ids_are_refused(tmp_path, bad):
    with pytest.raises(ConfigError, match="participant ID"):
        check_session_ids(bad, 1)
    with pytest.raises(ConfigError, match="participant ID"):
        _runner(tmp_path, ScriptedObserver([True]), participant=bad)
    assert list(tmp_path.iterdir()) == []


@pytest.mark.parametrize("bad", [0, -1, True, 1.5])
def test_bad_session_numbers_are_refused(bad):
    with pytest.raises(ConfigError, match="session must be"):
        check_session_ids("P1", bad)


def _git(*args, cwd):
    subprocess.run(["git", *args], cwd=cwd, check=True, capture_output=True)


def test_git_exposure_finds_an_unignored_data_folder(tmp_path):
    assert git_exposure(tmp_path / "data") is None  # no work tree at all
    repo = tmp_path / "repo"
    repo.mkdir()
    _git("init", "-q", cwd=repo)
    assert git_exposure(repo / "data") == repo  # not there yet, and not ignored
    assert git_exposure(repo / "sub" / "data") == repo
    (repo / ".gitignore").write_text("/data/\n")
    assert git_exposure(repo / "data") is None
    assert git_exposure(repo / "data" / "sub-P01") is None
    assert git_exposure(repo / "elsewhere") == repo


def test_the_projects_gitignore_covers_the_default_outputs():
    root = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
    if not os.path.exists(os.path.join(root, ".git")):
        pytest.skip("not a git checkout")
    for default in ("data", "replay-out", "latency-lab-demo", "data.replaced-20260101T000000Z",
                    ".report.partial-abc"):
        assert git_exposure(os.path.join(root, default)) is None, default
