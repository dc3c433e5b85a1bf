"""``latency-lab replay``: a trace through the delay line and the simulator, into metrics."""

from __future__ import annotations

import re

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
