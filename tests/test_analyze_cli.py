"""``latency-lab analyze``: output, one-line errors, and a progress bar on a real terminal."""

from __future__ import annotations

import fcntl
import json
import os
import pty
import select
import struct
import subprocess
import sys
import termios
import time

import pandas as pd
import pytest

from latency_lab.cli import main
from latency_lab.commands.analyze import parse_lapse
from protocols import draw_participants, simulate_study


@pytest.fixture(scope="module")
def data(tmp_path_factory):
    d = tmp_path_factory.mktemp("cli") / "data"
    simulate_study(d, participants=draw_participants(3, seed=8), seed=8)
    return d


def _one_line(capsys, code, args, *needles):
    assert main(args) == code
    err = capsys.readouterr().err
    lines = [ln for ln in err.splitlines() if ln.strip()]
    assert len(lines) == 1 and "Traceback" not in err, err
    for n in needles:
        assert n in lines[0], lines[0]


def test_analyze_prints_the_group_and_a_reference_only_when_asked(data, tmp_path, capsys):
    out = tmp_path / "rep"
    assert main(["analyze", str(data), "--out", str(out), "--bootstrap", "100",
                 "--no-figures"]) == 0
    text = capsys.readouterr().out
    assert "ml_weibull" in text and "reversals" in text
    assert "reference" not in text and "paper" not in text
    for f in ("report.md", "report.html"):
        assert "Reference:" not in (out / f).read_text()
    assert json.loads((out / "summary.json").read_text())["reference"] is None
    assert f"report: {out / 'report.html'}" in text
    assert main(["analyze", str(data), "--out", str(out), "--bootstrap", "100",
                 "--no-figures", "--reference-ms", "15.0,3.1,12"]) == 0
    text = capsys.readouterr().out
    ref = next(ln for ln in text.splitlines() if ln.startswith("reference"))
    assert ref.split() == ["reference", "12", "15.0", "3.1"]
    for f in ("report.md", "report.html"):
        assert "Reference: 15.0 ms, SD 3.1 ms across 12 participants." in (out / f).read_text()
    assert json.loads((out / "summary.json").read_text())["reference"] == {
        "mean_ms": 15.0, "sd_ms": 3.1, "n": 12}
    _one_line(capsys, 2, ["analyze", str(data), "--out", str(tmp_path / "r2"),
                          "--reference-ms", "15"], "--reference-ms '15'", "MEAN,SD")
    thr = pd.read_csv(out / "thresholds.csv", dtype={"staircase": str})
    assert set(thr["participant"]) == {"S01", "S02", "S03"}
    assert not (out / "figures").exists()


def test_analyze_options_reach_the_fit(data, tmp_path, capsys):
    out = tmp_path / "rep"
    assert main(["analyze", str(data), "--out", str(out), "--bootstrap", "50", "--function",
                 "logistic", "--lapse", "0.01", "--ci", "nonparametric", "--reversals", "6",
                 "--no-per-staircase", "--no-figures", "--no-bids", "--json"]) == 0
    js = json.loads(capsys.readouterr().out)
    assert js["options"]["function"] == "logistic" and js["options"]["lapse"] == 0.01
    assert js["options"]["ci_kind"] == "nonparametric" and js["options"]["reversals"] == 6
    thr = pd.read_csv(out / "thresholds.csv", dtype={"staircase": str})
    ml = thr[thr["method"] == "ml_logistic"]
    assert list(ml["staircase"]) == ["all"] * 3
    assert (ml["lapse"] == 0.01).all()
    assert not list(out.glob("sub-*"))


def test_bad_input_is_one_line(data, tmp_path, capsys):
    _one_line(capsys, 2, ["analyze", str(tmp_path / "none"), "--out", str(tmp_path / "r")],
              "no such data directory")
    (tmp_path / "empty").mkdir()
    _one_line(capsys, 2, ["analyze", str(tmp_path / "empty"), "--out", str(tmp_path / "r")],
              "no sessions found")
    _one_line(capsys, 2, ["analyze", str(data), "--out", str(tmp_path / "r"), "--lapse",
                          "often"], "--lapse 'often'")
    _one_line(capsys, 2, ["analyze", str(data), "--out", str(tmp_path / "r"), "--bootstrap",
                          "2"], "analysis option n_boot")
    _one_line(capsys, 2, ["analyze", str(data), "--out", str(data)], "holds participant data")
    _one_line(capsys, 2, ["analyze", str(data), "--out", str(data / "report")],
              "inside the participant data tree")


def test_parse_lapse():
    assert parse_lapse("free") == (0.0, 0.06)
    assert parse_lapse("0:0.1") == (0.0, 0.1)
    assert parse_lapse("0.02") == 0.02


@pytest.mark.subprocess
def test_a_progress_bar_appears_on_a_terminal_only(data, tmp_path):
    """Run in a real pty: the bar shows after its delay; with a pipe, stderr stays clean."""
    cmd = [sys.executable, "-m", "latency_lab", "analyze", str(data), "--out",
           str(tmp_path / "a"), "--bootstrap", "3000"]
    master, slave = pty.openpty()
    fcntl.ioctl(slave, termios.TIOCSWINSZ, struct.pack("HHHH", 30, 100, 0, 0))
    env = dict(os.environ)
    p = subprocess.Popen(cmd, stdin=slave, stdout=slave, stderr=slave, env=env)
    os.close(slave)
    buf = b""
    deadline = time.monotonic() + 240
    while time.monotonic() < deadline:
        r, _, _ = select.select([master], [], [], 0.5)
        if r:
            try:
                chunk = os.read(master, 65536)
            except OSError:
                break
            if not chunk:
                break
            buf += chunk
        elif p.poll() is not None:
            break
    assert p.wait(timeout=60) == 0
    os.close(master)
    text = buf.decode(errors="replace")
    assert "analyze: fitting" in text and "%|" in text, text[-2000:]
    piped = subprocess.run([*cmd[:-1], "100", "--no-figures"], capture_output=True,
                           text=True, timeout=240)
    assert piped.returncode == 0
    assert piped.stderr == ""


@pytest.fixture(scope="module")
def torn(tmp_path_factory):
    """A study whose first session's trial log ends in a line torn by a crash mid-write."""
    d = tmp_path_factory.mktemp("torn") / "data"
    simulate_study(d, participants=draw_participants(2, seed=3), seed=3)
    log = d / "sub-S01" / "ses-1" / "trials.csv"
    with open(log, "a", encoding="utf-8") as fh:
        fh.write("S01,1,main,0,4")  # no line end: cut off inside a row
    return d, log


def _analyze(*args):
    return subprocess.run([sys.executable, "-m", "latency_lab", "analyze", *map(str, args),
                           "--bootstrap", "20", "--no-figures", "--no-bids"],
                          capture_output=True, text=True, timeout=240)


def test_a_torn_log_is_a_warning_on_stderr_and_in_every_report(torn, tmp_path):
    data, log = torn
    out = tmp_path / "rep"
    proc = _analyze(data, "--out", out)
    assert proc.returncode == 0, proc.stderr
    err = proc.stderr.strip().splitlines()
    assert len(err) == 1, proc.stderr
    assert err[0].startswith("latency-lab analyze: warning: ") and str(log) in err[0]
    assert "torn" in err[0]
    warning = err[0].split("warning: ", 1)[1]
    assert json.loads((out / "summary.json").read_text())["warnings"] == [warning]
    md = (out / "report.md").read_text()
    assert "## Warnings" in md and warning in md
    assert md.index("## Warnings") < md.index("## Methods")  # at the top, not in the notes
    html = (out / "report.html").read_text()
    assert "<h2>Warnings</h2>" in html and str(log) in html


def test_strict_makes_a_warning_an_error_before_anything_is_written(torn, tmp_path):
    data, log = torn
    out = tmp_path / "rep"
    proc = _analyze(data, "--out", out, "--strict")
    assert proc.returncode == 2, proc.stderr
    err = proc.stderr.strip().splitlines()
    assert len(err) == 1 and "Traceback" not in proc.stderr, proc.stderr
    assert str(log) in err[0] and "torn" in err[0] and "--strict" in err[0]
    assert not out.exists() or not any(out.iterdir())


def test_clean_data_gives_no_warning_and_strict_passes(data, tmp_path):
    out = tmp_path / "rep"
    proc = _analyze(data, "--out", out, "--strict")
    assert proc.returncode == 0, proc.stderr
    assert proc.stderr == ""
    assert json.loads((out / "summary.json").read_text())["warnings"] == []
    assert "## Warnings" not in (out / "report.md").read_text()


def test_an_unfinished_session_is_a_warning_too(tmp_path):
    d = tmp_path / "data"
    simulate_study(d, participants=draw_participants(2, seed=5), seed=5)
    header = d / "sub-S02" / "ses-1" / "session.json"
    h = json.loads(header.read_text())
    h["status"] = "interrupted"
    header.write_text(json.dumps(h))
    proc = _analyze(d, "--out", tmp_path / "rep")
    assert proc.returncode == 0, proc.stderr
    err = proc.stderr.strip().splitlines()
    assert len(err) == 1 and str(header) in err[0] and "interrupted" in err[0], err
    proc = _analyze(d, "--out", tmp_path / "rep2", "--strict")
    assert proc.returncode == 2 and "interrupted" in proc.stderr
