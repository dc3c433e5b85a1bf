"""A live session on an lsl:// pose source (issue 18): the head poses of an LSL outlet in
another process drive a whole headless session, through the same pump, delay line and
simulator as the arm, and its interval traces are pose traces that replay."""

from __future__ import annotations

import os
import subprocess
import sys
import textwrap
import uuid
from pathlib import Path

import pytest
from helpers import short_study

from protocols import read_header, read_trial_log
from tracker import read_trace

ROOT = Path(__file__).resolve().parents[1]

SHORT = short_study()


@pytest.mark.subprocess
@pytest.mark.slow
def test_a_headless_session_runs_on_an_lsl_head_pose_stream(tmp_path):
    name = f"head-{uuid.uuid4().hex[:12]}"
    child = textwrap.dedent(f"""
        import time, numpy as np
        from tracker.lsl_support import import_pylsl
        pylsl = import_pylsl()
        info = pylsl.StreamInfo({name!r}, "Mocap", 7, 1000, "double64", {name!r})
        ch = info.desc().append_child("channels")
        for lb in ["x", "y", "z", "qw", "qx", "qy", "qz"]:
            ch.append_child("channel").append_child_value("label", lb)
        out = pylsl.StreamOutlet(info)
        t0 = pylsl.local_clock()
        k = 0
        while k < 120_000:  # up to 2 minutes at 1 kHz, paced; the test kills it sooner
            t = t0 + k / 1000
            while pylsl.local_clock() < t:
                time.sleep(0.0002)
            out.push_sample([0.1 * np.sin(np.pi * k / 1000), 0.0, 0.6, 1, 0, 0, 0], t)
            k += 1
    """)
    proc = subprocess.Popen([sys.executable, "-c", child], cwd=ROOT,
                            env={**os.environ, "PYTHONPATH": str(ROOT)})
    try:
        cfg = tmp_path / "short.toml"
        cfg.write_text(SHORT)
        r = subprocess.run([sys.executable, "-m", "latency_lab", "session", "--participant",
                            "LSL1", "--observer", "simulated:threshold=12,seed=1", "--config",
                            str(cfg), "--data", str(tmp_path / "data"), "--display",
                            "headless", "--tracker", f"lsl://{name}?type=Mocap&timeout_s=10"],
                           capture_output=True, text=True, timeout=240, cwd=tmp_path)
    finally:
        proc.kill()
        proc.wait()
    assert r.returncode == 0, r.stderr
    folder = tmp_path / "data" / "sub-LSL1" / "ses-1"
    disp = read_header(folder)["display"]
    assert disp["tracker"].startswith(f"lsl://{name}") and disp["tracker_rate_hz"] == 1000
    assert disp["baseline_frames"] > 10
    rows = read_trial_log(folder).rows
    assert len(rows) >= 3
    for row in rows:
        # The latency interval shows the injected latency on top of the session's own.
        assert row["measured_latency_ms"] - row["latency_ms"] > 0
        tr = read_trace(folder / row["trace_interval1"])
        assert tr.meta.get("poses") == "eyes" and len(tr.samples) > 200  # 0.3 s at 1 kHz


@pytest.mark.subprocess
@pytest.mark.parametrize("args", [("--lsl-name", "lab1"), ("--lsl-wait", "2")])
def test_an_outlet_option_without_an_outlet_is_refused(tmp_path, args):
    r = subprocess.run([sys.executable, "-m", "latency_lab", "session", "--participant", "X1",
                        "--display", "headless", "--data", str(tmp_path / "data"), *args],
                       capture_output=True, text=True, timeout=60, cwd=tmp_path)
    assert r.returncode == 2
    assert r.stderr.strip().splitlines() == [
        f"latency-lab: error: session {args[0]} names an LSL outlet, but none is open: add "
        "--lsl-markers and/or --lsl-poses"]
    assert not (tmp_path / "data").exists()
