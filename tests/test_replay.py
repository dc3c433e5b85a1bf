"""``latency-lab replay``: a trace through the delay line and the simulator, into metrics."""

from __future__ import annotations

import json
import re
import subprocess
import sys

import numpy as np
import pandas as pd
import pytest

from latency_lab.cli import main
from latency_lab.commands.replay import METRIC_COLUMNS, replay

SYNTH = "synthetic://sway?amplitude_m=0.15&freq_hz=0.5&rate_hz=5000&duration_s=3"


@pytest.fixture(scope="module")
def trace(tmp_path_factory):
    p = tmp_path_factory.mktemp("tr") / "sway.trace.csv"
    assert main(["tracker", "record", "--source", SYNTH, "--duration", "3", "--out",
                 str(p)]) == 0
    return p


def test_replay_prints_the_real_time_factor_and_writes_metrics(trace, tmp_path, capsys):
    out = tmp_path / "r"
    assert main(["replay", str(trace), "--latency-ms", "15", "--out", str(out)]) == 0
    text = capsys.readouterr().out
    m = re.search(r"^real-time factor: ([0-9.]+)$", text, re.M)
    assert m and float(m.group(1)) > 1.0
    assert re.search(r"^simulated seconds: 2\.9\d\d$", text, re.M)
    assert re.search(r"^wall seconds: ", text, re.M)
    met = pd.read_csv(out / "metrics.csv")
    assert tuple(met.columns) == METRIC_COLUMNS
    assert 175 <= len(met) <= 179  # whole frames of poses after the 15 ms pre-roll
    assert np.allclose(met["latency_mean_ms"], 15.32, atol=0.1)
    assert (met["t_s"].diff().dropna() > 0).all()
    for f in ("latency_across_frame.png", "registration_error.png"):
        assert (out / f).read_bytes()[:4] == b"\x89PNG"


def test_policies_change_latency_as_the_paper_says(trace, tmp_path):
    scan = replay(trace, 10.0, update="scanline", out_dir=tmp_path / "a", plots=False)
    frame = replay(trace, 10.0, update="frame:1", out_dir=tmp_path / "b", plots=False)
    zero = replay(trace, 0.0, update="scanline", out_dir=tmp_path / "c", plots=False)
    # per-scanline updates add only the host loop; a frame pipeline adds a frame or more
    assert scan["latency_mean_ms"] == pytest.approx(10.0 + zero["latency_mean_ms"], abs=0.02)
    assert frame["latency_mean_ms"] > scan["latency_mean_ms"] + 16.0
    assert zero["swim_rms_px"] < scan["swim_rms_px"] < frame["swim_rms_px"]


def test_frames_video_and_lines(trace, tmp_path):
    from renderer_sim.display import read_png, read_video_frames

    out = tmp_path / "f"
    res = replay(trace, 20.0, duration_s=0.6, out_dir=out, save_frames=True,
                 video=str(tmp_path / "v.mp4"), per_line=True)
    n = res["frames"]
    pngs = sorted((out / "frames").glob("*.png"))
    assert len(pngs) == n and n >= 30
    assert read_png(pngs[0]).shape == (480, 640)
    assert sum(1 for _ in read_video_frames(tmp_path / "v.mp4")) == n
    lines = pd.read_csv(out / "lines.csv")
    assert len(lines) == n * lines["line"].nunique()
    assert lines["latency_first_ms"].between(20.0, 21.0).all()


@pytest.mark.parametrize(("args", "needle"), [
    (["--latency-ms", "15", "--update", "sometimes"], "policy"),
    (["--latency-ms", "-1"], "--latency-ms"),
    (["--latency-ms", "5000"], "--latency-ms"),
])
def test_bad_arguments_are_one_line(trace, tmp_path, capsys, args, needle):
    assert main(["replay", str(trace), "--out", str(tmp_path / "o"), *args]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and needle in err[0]


def test_bad_traces_name_the_file(tmp_path, capsys):
    assert main(["replay", str(tmp_path / "none.csv"), "--latency-ms", "1"]) == 2
    assert "none.csv" in capsys.readouterr().err
    bad = tmp_path / "bad.trace.csv"
    bad.write_text("not a trace\n")
    assert main(["replay", str(bad), "--latency-ms", "1", "--out", str(tmp_path / "o")]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "bad.trace.csv" in err[0]


def _cut(trace, tmp_path):
    text = trace.read_text()
    cut = tmp_path / "cut.trace.csv"
    cut.write_text(text[: text.rindex("#end") - 5])  # inside the last row's last number
    return cut


def test_a_truncated_trace_is_refused_naming_the_flag(trace, tmp_path):
    cut = _cut(trace, tmp_path)
    out = tmp_path / "o"
    proc = subprocess.run([sys.executable, "-m", "latency_lab", "replay", str(cut),
                           "--latency-ms", "15", "--duration", "0.3", "--out", str(out)],
                          capture_output=True, text=True, timeout=120)
    assert proc.returncode == 2, proc.stderr
    err = proc.stderr.strip().splitlines()
    assert len(err) == 1 and "Traceback" not in proc.stderr
    assert str(cut) in err[0] and "truncated last line" in err[0]
    assert "--allow-truncated" in err[0]
    assert not out.exists()  # refused before anything was written
    # With the flag it replays, and says on stderr what was dropped.
    proc = subprocess.run([sys.executable, "-m", "latency_lab", "replay", str(cut),
                           "--latency-ms", "15", "--duration", "0.3", "--out", str(out),
                           "--allow-truncated", "--json"],
                          capture_output=True, text=True, timeout=120)
    assert proc.returncode == 0, proc.stderr
    err = proc.stderr.strip().splitlines()
    assert len(err) == 1 and "warning" in err[0] and str(cut) in err[0]
    assert "dropped 1 truncated last line" in err[0]
    assert json.loads(proc.stdout)["warnings"] == [err[0].split("warning: ", 1)[1]]
    assert (out / "metrics.csv").is_file()


def test_a_trace_without_its_end_line_is_replayed_with_a_warning(trace, tmp_path, capsys):
    text = trace.read_text()
    cut = tmp_path / "noend.trace.csv"
    cut.write_text(text[: text.rindex("#end")])  # whole rows, no #end
    assert main(["replay", str(cut), "--latency-ms", "15", "--duration", "0.3", "--out",
                 str(tmp_path / "o")]) == 0
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "no #end line" in err[0] and str(cut) in err[0]


def test_a_complete_trace_gives_no_warning(trace, tmp_path, capsys):
    res = replay(trace, 5.0, duration_s=0.3, out_dir=tmp_path / "o", plots=False)
    assert res["warnings"] == []
    assert capsys.readouterr().err == ""


def test_lines_before_the_first_pose_are_left_out_and_counted(trace, tmp_path):
    res = replay(trace, 10.0, update="frame:2", duration_s=1.0, out_dir=tmp_path / "k",
                 plots=False)
    met = pd.read_csv(tmp_path / "k" / "metrics.csv")
    assert {"no_pose_lines", "clamped_lines"} <= set(met.columns)
    lines = int(met["no_pose_lines"].max())
    none = met["no_pose_lines"] == lines
    # frame f shows frame f-2's latch: frames 0 and 1 latch before the raster's first pose,
    # have no latency (empty cells) and are left out of the mean
    assert none.sum() == 2 and none[:2].all() and met["latency_mean_ms"][none].isna().all()
    assert lines == 480 and res["no_pose_lines"] == 2 * lines and res["clamped_lines"] == 0
    assert res["latency_mean_ms"] == pytest.approx(met["latency_mean_ms"][~none].mean(),
                                                   abs=1e-4)  # the CSV's 6 digits
    # 10 ms, two frames and the mean line's scan-out (VGA: 800 x 525 ticks at 25.175 MHz),
    # plus the host loop's 200 us delay and up to one 200 us period
    extra = res["latency_mean_ms"] - (10.0 + (2 * 525 + 239.5) * 800 / 25_175.0)
    assert 0.2 <= extra <= 0.45, extra


def test_a_run_without_a_pose_is_refused_naming_update(trace, tmp_path):
    out = tmp_path / "deep"
    p = subprocess.run([sys.executable, "-m", "latency_lab", "replay", str(trace),
                        "--latency-ms", "0", "--update", "frame:100000", "--out", str(out)],
                       capture_output=True, text=True, timeout=120)
    assert p.returncode == 2, p.stdout + p.stderr
    err = p.stderr.strip().splitlines()
    assert len(err) == 1 and "--update frame:100000" in err[0] and "pose" in err[0], err
    assert not out.exists()
