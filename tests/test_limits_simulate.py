"""Resources, ranges and third-party noise of ``simulate`` (issue 14): thresholds above the
staircases' ceiling, run-time estimates before the run, and dask's and the workers' warnings
kept off the terminal."""

from __future__ import annotations

import logging
import socket
import subprocess
import sys
import time
import warnings

import pytest
from helpers import one_line_error

import latency_lab.sweep as sweep
from latency_lab.cli import main
from latency_lab.sweep import (
    Design,
    captured_messages,
    estimate_sweep_seconds,
    format_duration,
    run_participant,
)
from protocols import StudyConfig, draw_participants
from protocols.simulate import check_threshold, thresholds_above_ceiling


# ------------------------------------------------------------------------------ ranges
def test_check_threshold_names_the_ceiling():
    check_threshold(99.0)
    with pytest.raises(ValueError, match=r"a simulated threshold of 500 ms is above the "
                                         r"staircases' ceiling of 100 ms"):
        check_threshold(500.0)
    import dataclasses

    base = StudyConfig()
    high = dataclasses.replace(base, staircases=tuple(
        dataclasses.replace(c, ceiling_ms=600.0) for c in base.staircases))
    check_threshold(500.0, high)
    people = draw_participants(20, mean_ms=99.0, sd_ms=3.0, seed=1)
    above, ceiling = thresholds_above_ceiling(people)
    assert ceiling == 100.0 and 0 < above < 20
    assert above == sum(p.threshold_ms > 100 for p in people)


def test_a_mean_above_the_ceiling_is_refused_before_any_session(tmp_path, capsys):
    one_line_error(capsys, 2, ["simulate", "--out", str(tmp_path / "s"), "--mean-ms", "500"],
                   "simulate: --mean-ms: a simulated threshold of 500 ms is above the "
                   "staircases' ceiling of 100 ms")
    assert not (tmp_path / "s").exists()


def test_drawn_thresholds_above_the_ceiling_get_a_warning(tmp_path, capsys):
    assert main(["simulate", "--out", str(tmp_path / "s"), "--participants", "3",
                 "--mean-ms", "95"]) == 0
    err = [ln for ln in capsys.readouterr().err.splitlines() if ln.strip()]
    assert err == ["latency-lab simulate: warning: 1 of 3 drawn thresholds are above the "
                   "staircases' ceiling of 100 ms (--mean-ms 95, --sd-ms 3.1): their "
                   "estimates cannot be right"]
    assert main(["simulate", "--out", str(tmp_path / "t"), "--participants", "2"]) == 0
    assert capsys.readouterr().err == ""  # the paper's thresholds: no warning


# --------------------------------------------------------------------------- estimates
def test_estimates_and_durations():
    assert format_duration(75) == "75 s" and format_duration(600) == "10 min"
    assert format_duration(1e5) == "27.8 h"
    one = estimate_sweep_seconds(12, 1000, 1)
    assert one == pytest.approx(sweep.START_S + 12 * (sweep.TASK_S + sweep.BOOT_S * 1000))
    assert estimate_sweep_seconds(12, 1000, 4) < one
    assert estimate_sweep_seconds(12, 10**8, 4) > 3600


def test_a_long_plain_simulation_is_refused_naming_the_estimate(tmp_path, capsys):
    t0 = time.perf_counter()
    one_line_error(capsys, 2, ["simulate", "--out", str(tmp_path / "s"), "--participants",
                               "1000000"],
                   "simulate: 1000000 sessions would take about 27.8 h, over the limit of 60 "
                   "min", "--max-minutes")
    assert time.perf_counter() - t0 < 5
    one_line_error(capsys, 2, ["simulate", "--out", str(tmp_path / "s"), "--participants",
                               "40", "--max-minutes", "0.01"], "over the limit of 0.01 min")
    one_line_error(capsys, 2, ["simulate", "--out", str(tmp_path / "s"), "--max-minutes",
                               "-1"], "--max-minutes must be > 0")
    assert not (tmp_path / "s").exists()


def test_a_long_sweep_is_refused_before_the_cluster_starts(tmp_path, capsys):
    t0 = time.perf_counter()
    one_line_error(capsys, 2, ["simulate", "--out", str(tmp_path / "s"), "--grid",
                               "steps=8/4,4/2", "--grid", "used=4", "--participants", "10",
                               "--workers", "2", "--bootstrap", "100000000"],
                   "simulate --grid: 20 sessions with 100000000 bootstrap samples each would "
                   "take about 11.1 h on 2 workers", "raise the limit with --max-minutes")
    assert time.perf_counter() - t0 < 5  # no LocalCluster was started
    one_line_error(capsys, 2, ["simulate", "--out", str(tmp_path / "s"), "--grid",
                               "steps=8/4", "--bootstrap", "5"], "--bootstrap must be >= 10")
    assert not (tmp_path / "s").exists()


# ------------------------------------------------------------------------------- noise
def test_captured_messages_keep_warnings_and_dask_logs_off_stderr(capfd):
    logger = logging.getLogger("distributed.test")
    with captured_messages() as got:
        warnings.warn("Port 8787 is already in use.\nPerhaps ...", UserWarning, stacklevel=1)
        logger.warning("Event loop was unresponsive\nfor 3 s")
        logger.info("not a warning")
    assert capfd.readouterr().err == ""
    assert got[0] == "distributed.test WARNING: Event loop was unresponsive"
    assert got[1].startswith("UserWarning: Port 8787 is already in use. (")
    assert len(got) == 2
    # The handlers are back as they were: a warning now is an error again (pyproject).
    with pytest.raises(UserWarning):
        warnings.warn("after", UserWarning, stacklevel=1)


def test_a_workers_warnings_come_back_with_its_result(monkeypatch):
    real = sweep.session_thresholds

    def noisy(*a, **k):
        warnings.warn("NumbaPerformanceWarning: the kernel is slow", RuntimeWarning,
                      stacklevel=1)
        return real(*a, **k)

    monkeypatch.setattr(sweep, "session_thresholds", noisy)
    p = draw_participants(1, seed=4)[0]
    r = run_participant(Design(steps=(8.0, 4.0), reversals=6, used=4), p, n_boot=100)
    assert len(r["warnings"]) == 1
    assert r["warnings"][0].startswith("RuntimeWarning: NumbaPerformanceWarning: the kernel")


@pytest.mark.slow
def test_dask_messages_are_one_line_and_a_log_file(tmp_path, capsys, monkeypatch):
    real = sweep._run_tasks

    def noisy(*a, **k):
        warnings.warn("Port 8787 is already in use.\nHosting elsewhere", UserWarning,
                      stacklevel=1)
        logging.getLogger("distributed.core").warning("Event loop was unresponsive")
        return real(*a, **k)

    monkeypatch.setattr(sweep, "_run_tasks", noisy)
    out = tmp_path / "s"
    assert main(["simulate", "--out", str(out), "--participants", "1", "--grid", "steps=8/4",
                 "--grid", "reversals=4", "--grid", "used=4", "--workers", "1",
                 "--bootstrap", "100", "--json"]) == 0
    err = [ln for ln in capsys.readouterr().err.splitlines() if ln.strip()]
    assert len(err) == 1, err
    assert err[0].startswith("latency-lab simulate: warning: dask and the workers reported 2 "
                             "messages (first: ")
    assert err[0].endswith(f"all in {out / 'sweep.log'}")
    log = (out / "sweep.log").read_text().splitlines()
    assert "distributed.core WARNING: Event loop was unresponsive" in log
    assert any(ln.startswith("UserWarning: Port 8787 is already in use.") for ln in log)


@pytest.mark.slow
@pytest.mark.subprocess
def test_a_sweep_beside_another_cluster_prints_nothing_on_stderr(tmp_path):
    # Port 8787 held, as by another dask cluster: dask printed "UserWarning: Port 8787 is
    # already in use" with its source line.
    holder = socket.socket()
    try:
        holder.bind(("0.0.0.0", 8787))
        holder.listen()
    except OSError:
        pass  # someone holds it already: the same situation
    try:
        r = subprocess.run([sys.executable, "-m", "latency_lab", "simulate", "--out", "s",
                            "--participants", "2", "--grid", "steps=8/4", "--grid",
                            "reversals=4", "--grid", "used=4", "--workers", "2",
                            "--bootstrap", "100"], cwd=tmp_path, capture_output=True,
                           text=True, timeout=300)
    finally:
        holder.close()
    assert r.returncode == 0, r.stderr
    assert r.stderr == ""
    assert (tmp_path / "s" / "designs.csv").exists()
    assert not (tmp_path / "s" / "sweep.log").exists()


@pytest.mark.slow
def test_a_task_that_fails_in_a_worker_prints_nothing_raw(capfd):
    from analysis import AnalysisError

    # n_boot 5 is refused inside the task: dask's worker printed "Compute Failed", the task,
    # its exception and a traceback on stderr, before the CLI's own line.
    with pytest.raises(AnalysisError, match="n_boot"):
        sweep.run_sweep([Design(steps=(8.0, 4.0), reversals=4, used=4)], participants=1,
                        workers=1, n_boot=5)
    assert capfd.readouterr().err == ""
