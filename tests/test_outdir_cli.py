"""The output-folder policy through the CLI, on real folders and in real subprocesses: the
issue-14 rows (analyze into a foreign folder or over an old report, simulate into real data,
render into a data folder), --force, an interrupted run, and simulated participants marked
and named when pooled with real ones."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time

import pandas as pd
import pytest
from helpers import one_line_error

from latency_lab.cli import main
from latency_lab.outdir import MANIFEST
from protocols import draw_participants, simulate_study


def _tree(root):
    return {p.relative_to(root).as_posix(): p.read_bytes()
            for p in sorted(root.rglob("*")) if p.is_file()}


def _cli(*args, cwd=None, timeout=180):
    return subprocess.run([sys.executable, "-m", "latency_lab", *args], cwd=cwd,
                          stdin=subprocess.DEVNULL, capture_output=True, text=True,
                          timeout=timeout)


def _one_line(r, code, *needles):
    lines = [ln for ln in r.stderr.splitlines() if ln.strip()]
    assert r.returncode == code, r.stderr
    assert len(lines) == 1 and "Traceback" not in r.stderr, r.stderr
    for n in needles:
        assert n in lines[0], lines[0]
    return lines[0]


@pytest.fixture(scope="module")
def real(tmp_path_factory):
    """A data folder of real participants' sessions (simulated, unmarked as such)."""
    d = tmp_path_factory.mktemp("real") / "data"
    simulate_study(d, participants=draw_participants(2, seed=3), seed=3)
    for h in d.glob("sub-*/ses-*/session.json"):
        header = json.loads(h.read_text())
        del header["simulated"]
        h.write_text(json.dumps(header))
    (d / "simulation.json").unlink()
    return d


def test_analyze_refuses_a_foreign_folder_and_replaces_its_own_report_whole(tmp_path, real):
    rep = tmp_path / "rep"
    rep.mkdir()
    (rep / "thesis.tex").write_text("precious")
    r = _cli("analyze", str(real), "--out", str(rep), "--bootstrap", "20", "--no-figures")
    _one_line(r, 2, str(rep), "not empty", "latency-lab analyze", "--out", "--force")
    assert _tree(rep) == {"thesis.tex": b"precious"}
    # a report of 3 participants, then one of 2: no stale participant survives
    many = tmp_path / "many"
    simulate_study(many, participants=draw_participants(3, seed=1), seed=1)
    rep2 = tmp_path / "rep2"
    assert _cli("analyze", str(many), "--out", str(rep2), "--bootstrap", "20",
                "--no-figures").returncode == 0
    assert {p.name for p in (rep2 / "bids").glob("sub-*")} == {"sub-S01", "sub-S02", "sub-S03"}
    r = _cli("analyze", str(real), "--out", str(rep2), "--bootstrap", "20", "--no-figures")
    assert r.returncode == 0, r.stderr
    parts = pd.read_csv(rep2 / "bids" / "participants.tsv", sep="\t")
    assert {p.name for p in (rep2 / "bids").glob("sub-*")} == set(parts["participant_id"]) == {
        "sub-S01", "sub-S02"}  # sub-S03 of the earlier report is gone
    m = json.loads((rep2 / MANIFEST).read_text())
    assert m["command"] == "analyze" and m["arguments"]["data_dir"] == str(real)
    assert {f["path"] for f in m["files"]} == set(_tree(rep2)) - {MANIFEST}
    assert sorted(p.name for p in tmp_path.iterdir()) == ["many", "rep", "rep2"]


def test_simulate_never_writes_into_real_data(tmp_path, real):
    before = _tree(real)
    for extra in ([], ["--force"]):
        r = _cli("simulate", "--out", str(real), "--participants", "1", *extra)
        line = _one_line(r, 2, str(real), "participant data", "a folder of their own",
                         "--out")
        assert "--resume" not in line
    r = _cli("simulate", "--out", str(real / "more"), "--participants", "1")
    _one_line(r, 2, "inside the participant data tree", "a folder of their own")
    assert _tree(real) == before


def test_render_never_writes_into_a_participant_data_folder(tmp_path, real, capsys):
    before = _tree(real)
    for out in (real, real / "render", real / "sub-S01" / "ses-1" / "png"):
        one_line_error(capsys, 2, ["render", "plain", "--out", str(out), "--force"],
                       "participant data", "latency-lab render")
    assert _tree(real) == before


def test_render_force_moves_a_foreign_folder_aside(tmp_path, capsys):
    out = tmp_path / "pics"
    out.mkdir()
    (out / "holiday.png").write_bytes(b"png")
    one_line_error(capsys, 2, ["render", "plain", "--out", str(out)], "--force")
    assert main(["render", "plain", "--out", str(out), "--force"]) == 0
    err = capsys.readouterr().err
    aside = [p for p in tmp_path.iterdir() if p.name.startswith("pics.replaced-")]
    assert len(aside) == 1 and _tree(aside[0]) == {"holiday.png": b"png"}
    assert aside[0].name in err and "nothing deleted" in err
    assert {"manifest.json", MANIFEST, "module_000.png"} <= set(_tree(out))
    # a rerun into its own output needs no --force, and moves nothing aside
    assert main(["render", "plain", "--out", str(out), "--modules", "0"]) == 0
    assert set(_tree(out)) == {"manifest.json", MANIFEST, "module_000.png"}
    assert len([p for p in tmp_path.iterdir() if "replaced" in p.name]) == 1


def test_simulate_marks_every_session_and_analyze_names_the_pooling(tmp_path, real, capsys):
    sim = tmp_path / "sim"
    assert main(["simulate", "--out", str(sim), "--participants", "2", "--json"]) == 0
    rows = json.loads(capsys.readouterr().out)["sessions"]
    assert [r["folder"] for r in rows] == [str(sim / "sub-S01" / "ses-1"),
                                           str(sim / "sub-S02" / "ses-1")]
    headers = list(sim.glob("sub-*/ses-*/session.json"))
    assert len(headers) == 2
    assert all(json.loads(h.read_text())["simulated"] is True for h in headers)
    m = json.loads((sim / MANIFEST).read_text())
    assert m["command"] == "simulate" and m["arguments"]["participants"] == 2
    # simulated alone: no warning, and participants.tsv says so
    rep = tmp_path / "rep"
    assert main(["analyze", str(sim), "--out", str(rep), "--bootstrap", "20",
                 "--no-figures"]) == 0
    assert "pools" not in capsys.readouterr().err
    parts = pd.read_csv(rep / "bids" / "participants.tsv", sep="\t", dtype=str)
    assert list(parts["simulated"]) == ["true", "true"]
    # pooled with a real participant: said on stderr, in the reports and participants.tsv
    mixed = tmp_path / "mixed"
    mixed.mkdir()
    os.rename(sim / "sub-S02", mixed / "sub-S02")
    os.rename(real / "sub-S01", mixed / "sub-S01")
    try:
        assert main(["analyze", str(mixed), "--out", str(rep), "--bootstrap", "20",
                     "--no-figures"]) == 0
    finally:
        os.rename(mixed / "sub-S01", real / "sub-S01")
    err = capsys.readouterr().err
    assert "pools 1 simulated participant (S02) with 1 real participant (S01)" in err
    for f in ("report.md", "report.html", "summary.json"):
        assert "pools 1 simulated participant" in (rep / f).read_text(), f
    parts = pd.read_csv(rep / "bids" / "participants.tsv", sep="\t", dtype=str)
    assert dict(zip(parts["source_id"], parts["simulated"], strict=True)) == {
        "S01": "false", "S02": "true"}


def test_an_interrupted_run_leaves_the_old_output_intact(tmp_path):
    out = tmp_path / "sim"
    assert _cli("simulate", "--out", str(out), "--participants", "1").returncode == 0
    before = _tree(out)
    p = subprocess.Popen([sys.executable, "-m", "latency_lab", "simulate", "--out", str(out),
                          "--participants", "400"], stdin=subprocess.DEVNULL,
                         stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    try:
        deadline = time.monotonic() + 60
        while not list(tmp_path.glob(".sim.partial-*/sub-*")):  # writing has begun
            assert time.monotonic() < deadline and p.poll() is None, p.stderr
            time.sleep(0.05)
        p.send_signal(signal.SIGINT)
        _, err = p.communicate(timeout=60)
    finally:
        if p.poll() is None:
            p.kill()
    assert p.returncode == 130, err
    assert _tree(out) == before
    assert sorted(q.name for q in tmp_path.iterdir()) == ["sim"]


def test_bench_refuses_a_foreign_out_before_it_runs(tmp_path):
    out = tmp_path / "b"
    out.mkdir()
    (out / "old.csv").write_text("x")
    t0 = time.monotonic()
    r = _cli("bench", "--only", "tracker.stream_parse", "--quick", "--repeat", "1", "--out",
             str(out))
    _one_line(r, 2, str(out), "latency-lab bench", "--force")
    assert "tracker.stream_parse" not in r.stdout  # nothing ran
    assert time.monotonic() - t0 < 30
    assert _tree(out) == {"old.csv": b"x"}


def test_replay_into_its_own_output_and_a_video_inside_it(tmp_path, capsys):
    from helpers import write_synthetic_trace

    trace = tmp_path / "t.trace.csv"
    write_synthetic_trace(trace, "synthetic://sway?rate_hz=1000&duration_s=1")
    out = tmp_path / "o"
    args = ["replay", str(trace), "--latency-ms", "5", "--duration", "0.3", "--out", str(out)]
    assert main([*args, "--per-line", "--video", str(out / "clips" / "v.mp4")]) == 0
    capsys.readouterr()
    assert {"metrics.csv", "lines.csv", "clips/v.mp4", MANIFEST} <= set(_tree(out))
    assert main([*args, "--json"]) == 0
    res = json.loads(capsys.readouterr().out)
    assert res["files"]["metrics"] == str(out / "metrics.csv")
    assert set(_tree(out)) == {"metrics.csv", "latency_across_frame.png",
                               "latency_across_frame.svg", "registration_error.png",
                               "registration_error.svg", MANIFEST}  # nothing stale
    # a video elsewhere must not go into participant data either
    data = tmp_path / "data" / "sub-P01" / "ses-1"
    data.mkdir(parents=True)
    (data / "session.json").write_text("{}")
    one_line_error(capsys, 2, [*args, "--video", str(data / "v.mp4")], "--video",
                   "participant data")
    assert not (data / "v.mp4").exists()
    foreign = tmp_path / "f"
    foreign.mkdir()
    (foreign / "x").write_text("x")
    one_line_error(capsys, 2, [*args[:-1], str(foreign)], "latency-lab replay", "--force")
