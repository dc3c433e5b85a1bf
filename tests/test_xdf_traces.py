"""XDF recordings as traces (issue 18): a pose stream replays to the same metrics as the CSV
trace of the same motion; convert and inspect through the CLI; the reader's one-line errors
(stream and sample index); and lsl:// recorded by `tracker record` from a real outlet in a
child process."""

from __future__ import annotations

import json
import os
import subprocess
import sys
import textwrap
import uuid
from pathlib import Path

import numpy as np
import pytest

from latency_lab.commands.replay import replay
from tracker import TraceFormatError, TraceWriter, eye_positions, open_source, read_trace
from tracker.xdf_write import XdfStreamSpec, write_xdf

ROOT = Path(__file__).resolve().parents[1]
SWAY = "synthetic://sway?duration_s=0.6&rate_hz=1000"
EYES = ["LeftX", "LeftY", "LeftZ", "RightX", "RightY", "RightZ"]


def _cli(*argv: str, cwd: Path, env: dict[str, str] | None = None, timeout: float = 60,
         pre: str = "") -> subprocess.CompletedProcess[str]:
    code = f"{pre}import sys; from latency_lab.cli import main; sys.exit(main(sys.argv[1:]))"
    return subprocess.run([sys.executable, "-c", code, *argv], cwd=cwd, capture_output=True,
                          text=True, timeout=timeout,
                          env={**os.environ, "PYTHONPATH": str(ROOT), **(env or {})})


@pytest.fixture(scope="module")
def motion(tmp_path_factory):
    """One motion as a CSV trace (the arm's) and as an XDF recording (its eye poses, plus a
    marker stream)."""
    d = tmp_path_factory.mktemp("xdf")
    src = open_source(SWAY)
    s = src.read_all()
    left, right = eye_positions(s, src.rig)
    csv = d / "sway.trace.csv"
    with TraceWriter(csv, rig=src.rig, rate_hz=1000, source=SWAY) as w:
        w.write(s, left, right)
    tr = read_trace(csv)  # the poses as the CSV holds them (9 decimals)
    ts = (tr.samples.t_ns + 5_000_000_000) / 1e9
    xdf = d / "sway.xdf"
    write_xdf(xdf, [XdfStreamSpec("Head", "Mocap", "double64", ts,
                                  np.hstack([tr.left, tr.right]), 1000.0, labels=EYES,
                                  units=["m"] * 6),
                    XdfStreamSpec("Trials", "Markers", "string", [ts[10], ts[300]],
                                  [["trial 1 start"], ["trial 1 end"]])], chunk=100)
    return {"dir": d, "csv": csv, "xdf": xdf, "trace": tr, "ts": ts}


def test_xdf_reads_as_the_trace_with_its_markers_as_events(motion):
    x = read_trace(motion["xdf"], stream="Head")
    tr = motion["trace"]
    assert x.is_pose_trace and x.meta["xdf"]["layout"] == "eyes"
    np.testing.assert_array_equal(x.samples.t_ns - x.samples.t_ns[0],
                                  tr.samples.t_ns - tr.samples.t_ns[0])
    np.testing.assert_array_equal(x.left, tr.left)
    assert [e["marker"] for e in x.meta["events"]] == ["trial 1 start", "trial 1 end"]
    assert x.meta["events"][0]["t_ns"] == x.samples.t_ns[10]
    # replay://FILE.xdf?stream= as a source: the same samples
    s = open_source(f"replay://{motion['xdf']}?stream=Head").read_all()
    np.testing.assert_array_equal(s.eyes, np.hstack([tr.left, tr.right]))


def test_xdf_replays_to_the_same_metrics_as_the_csv_trace(motion, tmp_path):
    a = replay(motion["csv"], 7.5, out_dir=tmp_path / "a", plots=False)
    b = replay(motion["xdf"], 7.5, out_dir=tmp_path / "b", plots=False, stream="Head")
    for k in ("frames", "latency_mean_ms", "latency_max_ms", "swim_rms_px", "s_err_rms"):
        assert a[k] == pytest.approx(b[k], rel=1e-9, abs=1e-9), k
    assert ((tmp_path / "a" / "metrics.csv").read_text()
            == (tmp_path / "b" / "metrics.csv").read_text())


def test_convert_and_inspect_through_the_cli(motion, tmp_path):
    out = tmp_path / "head.trace.csv"
    r = _cli("tracker", "convert", str(motion["xdf"]), "--stream", "Head", "--out", str(out),
             cwd=tmp_path)
    assert r.returncode == 0, r.stderr
    tr = read_trace(out)
    assert tr.is_pose_trace and tr.meta["xdf"]["stream"] == "Head"
    assert len(tr.meta["events"]) == 2
    np.testing.assert_array_equal(tr.left, motion["trace"].left)
    again = _cli("tracker", "convert", str(motion["xdf"]), "--out", str(out), cwd=tmp_path)
    assert again.returncode == 2 and "--overwrite" in again.stderr
    assert len(again.stderr.strip().splitlines()) == 1
    r = _cli("tracker", "inspect", str(motion["xdf"]), cwd=tmp_path)
    assert r.returncode == 0, r.stderr
    assert "'Trials': Markers" in r.stdout and "trial 1 start" in r.stdout
    assert "samples   600" in r.stdout  # the pose stream, summarised as a trace
    r = _cli("tracker", "inspect", str(out), "--json", cwd=tmp_path)
    assert json.loads(r.stdout)["samples"] == 600


def _bad(tmp_path: Path, name: str, **kw) -> Path:
    ts = 10 + np.arange(300) / 1000
    vals = np.tile([0.0, 0.0, 0.6, 1.0, 0.0, 0.0, 0.0], (300, 1))
    spec = dict(name="Head", type="Mocap", channel_format="double64", time_stamps=ts,
                series=vals, nominal_srate=1000.0)
    spec.update(kw)
    p = tmp_path / f"{name}.xdf"
    write_xdf(p, [XdfStreamSpec(**spec)], chunk=100)  # type: ignore[arg-type]
    return p


def test_bad_xdf_is_one_line_with_the_stream_and_sample(tmp_path):
    ok = _bad(tmp_path, "ok")
    with pytest.raises(TraceFormatError, match=r"no stream named 'Nope' \(streams: 'Head'"):
        read_trace(ok, stream="Nope")
    vals = np.tile([0.0, 0.0, 0.6, 1.0, 0.0, 0.0, 0.0], (300, 1))
    vals[123, 2] = np.nan
    with pytest.raises(TraceFormatError, match="stream 'Head' sample 123: non-finite"):
        read_trace(_bad(tmp_path, "nan", series=vals))
    ts = 10 + np.arange(300) / 1000
    ts[77] = ts[76]
    with pytest.raises(TraceFormatError, match="stream 'Head' sample 77: time does not incr"):
        read_trace(_bad(tmp_path, "mono", time_stamps=ts))
    raw = ok.read_bytes()
    cut = tmp_path / "cut.xdf"
    cut.write_bytes(raw[: len(raw) * 2 // 3])
    with pytest.raises(TraceFormatError, match=r"truncated XDF file: cut off in stream "
                                               r"'Head' at sample \d+") as info_cut:
        read_trace(cut)
    at = int(str(info_cut.value).split("at sample ")[1].split()[0])
    kept = read_trace(cut, allow_truncated=True)  # what pyxdf read, up to the cut
    assert 100 <= len(kept.samples) <= at < 300 and not kept.complete
    with pytest.raises(TraceFormatError) as info:
        read_trace(cut)
    assert "\n" not in str(info.value)


def test_wrong_channel_count_names_stream_and_count(tmp_path):
    p = _bad(tmp_path, "count", series=np.zeros((300, 5)))
    with pytest.raises(TraceFormatError, match=r"stream 'Head'.*5 channels"):
        read_trace(p, stream="Head")


def test_record_lsl_from_an_outlet_in_a_child_process(tmp_path):
    """A real outlet in a child process streams a sway at 1 kHz; `tracker record --source
    lsl://` records it; the recorded poses are those sent, and the recorded times the send
    times after the clock mapping of the header."""
    name = f"sway-{uuid.uuid4().hex[:12]}"
    sent = tmp_path / "sent.npz"
    child = textwrap.dedent(f"""
        import time, numpy as np
        from tracker.lsl_support import import_pylsl
        pylsl = import_pylsl()
        info = pylsl.StreamInfo({name!r}, "Mocap", 7, 1000, "double64", {name!r})
        ch = info.desc().append_child("channels")
        for lb in ["x", "y", "z", "qw", "qx", "qy", "qz"]:
            ch.append_child("channel").append_child_value("label", lb)
        out = pylsl.StreamOutlet(info)
        while not out.have_consumers():
            time.sleep(0.005)
        ts, rows = [], []
        t0 = pylsl.local_clock()
        for k in range(2500):  # 2.5 s at 1 kHz, paced
            t = t0 + k / 1000
            while pylsl.local_clock() < t:
                time.sleep(0.0002)
            a = 0.3 * np.sin(2 * np.pi * 0.5 * k / 1000)
            row = [0.1 * np.sin(2 * np.pi * 0.5 * k / 1000), 0.0, 0.6,
                   np.cos(a / 2), 0.0, np.sin(a / 2), 0.0]
            out.push_sample(row, t)
            ts.append(t); rows.append(row)
        np.savez({str(sent)!r}, ts=np.array(ts), rows=np.array(rows))
        time.sleep(1.0)
    """)
    proc = subprocess.Popen([sys.executable, "-c", child], cwd=ROOT,
                            env={**os.environ, "PYTHONPATH": str(ROOT)})
    try:
        out = tmp_path / "lsl.trace.csv"
        r = _cli("tracker", "record", "--source", f"lsl://{name}?type=Mocap&timeout_s=10",
                 "--duration", "1.5", "--out", str(out), cwd=tmp_path)
        assert r.returncode == 0, r.stderr
        assert len(r.stderr.strip().splitlines()) == 1  # liblsl's log lines are kept quiet
        proc.wait(timeout=30)
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait()
    tr = read_trace(out)
    clock = tr.meta["clock"]
    assert {"lsl_offset_ns", "lsl_offset_jitter_ns"} <= set(clock)
    got = np.load(sent)
    sent_ns = np.round(got["ts"] * 1e9).astype(np.int64)
    idx = np.searchsorted(sent_ns, tr.samples.device_t_ns)
    assert np.array_equal(sent_ns[idx], tr.samples.device_t_ns)  # every sample one sent
    assert len(tr.samples) >= 1400  # 1.5 s at 1 kHz, nothing lost
    assert np.all(np.diff(idx) == 1)
    # The host time is the send time plus the header's offset (within its time-correction
    # updates: tens of microseconds on one host; 1 ms stated).
    err = tr.samples.t_ns - (sent_ns[idx] + clock["lsl_offset_ns"])
    assert np.abs(err).max() < 1_000_000
    rows = got["rows"][idx]
    a = 2 * np.arctan2(rows[:, 5], rows[:, 3])
    right = np.column_stack([np.cos(a), np.zeros_like(a), -np.sin(a)])
    np.testing.assert_allclose(tr.left, rows[:, :3] - 0.0315 * right, atol=2e-9)
    np.testing.assert_allclose(tr.right, rows[:, :3] + 0.0315 * right, atol=2e-9)


def test_unknown_stream_and_missing_pylsl_are_one_line(tmp_path):
    name = f"absent-{uuid.uuid4().hex[:12]}"
    r = _cli("tracker", "record", "--source", f"lsl://{name}?timeout_s=0.3", "--duration",
             "1", "--out", "x.csv", cwd=tmp_path)
    assert r.returncode == 2 and name in r.stderr and "0.3 s" in r.stderr
    assert len(r.stderr.strip().splitlines()) == 1 and not (tmp_path / "x.csv").exists()
    r = _cli("tracker", "record", "--source", f"lsl://{name}", "--duration", "1", "--out",
             "x.csv", cwd=tmp_path, pre="import sys; sys.modules['pylsl'] = None; ")
    assert r.returncode == 2 and "pip install 'latency-lab[lsl]'" in r.stderr
    assert len(r.stderr.strip().splitlines()) == 1
