"""``session --lsl-markers`` / ``--lsl-poses``: the session's events and poses out to LSL.

Real parts: real pylsl outlets, received by real ``pylsl.StreamInlet`` s in this process;
the session tests run the CLI in a child process (headless, synthetic sway). Every stream
has a unique name (``--lsl-name`` with a uuid), so that parallel tests never resolve each
other's; the child's liblsl resolves on this machine only (``ResolveScope = machine``).
"""

from __future__ import annotations

import json
import os
import subprocess
import sys
import time
import uuid
from pathlib import Path
from types import SimpleNamespace

import numpy as np
import pytest
from helpers import error_lines, short_study

from latency_lab.live import LivePresenter
from latency_lab.lsl_out import (
    INSTALL,
    MARKER_FORMAT,
    POSE_CHANNELS,
    ClockMap,
    MarkerOutlet,
    PoseOutlet,
    close_outlets,
    marker_text,
    parse_marker,
    require_pylsl,
    stream_ids,
)
from latency_lab.pump import PosePump
from protocols import (
    AbortSession,
    NullPresenter,
    QueueKeySource,
    ScriptedObserver,
    SessionRunner,
    StudyConfig,
    load_study,
    read_header,
    read_trial_log,
)
from tracker import Rig, Samples, read_trace

URL = "synthetic://sway?amplitude_m=0.15&freq_hz=0.5&rate_hz=5000"
#: The child's liblsl: errors only, and streams resolved on this machine only.
LSL_CONFIG = "[log]\nlevel = -3\n[multicast]\nResolveScope = machine\n"

SHORT = short_study(practice_trials=1)


@pytest.fixture(scope="module")
def pylsl():
    return require_pylsl("--lsl-markers")


def _name() -> str:
    return f"test-{uuid.uuid4().hex[:16]}"


def _inlet(pylsl, name: str, *, proc: subprocess.Popen | None = None, timeout_s: float = 60):
    """An open inlet on the stream ``name`` (resolved in short steps, giving up if ``proc``
    ended)."""
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        found = pylsl.resolve_byprop("name", name, 1, 0.5)
        if found:
            inlet = pylsl.StreamInlet(found[0], max_buflen=360)
            inlet.open_stream(timeout=10)
            return inlet
        if proc is not None and proc.poll() is not None:
            raise AssertionError(f"the session ended before {name} appeared: "
                                 f"{proc.stderr.read() if proc.stderr else ''}")
    raise AssertionError(f"no LSL stream {name} within {timeout_s} s")


# --------------------------------------------------------------------------- the format
def test_a_marker_is_one_json_object_event_and_host_time_first():
    text = marker_text("interval_onset", 123_456_789_012, {"trial": 3, "interval": 2,
                                                           "latency_ms": np.float64(7.5),
                                                           "rt_ms": float("nan")})
    assert text == ('{"event":"interval_onset","t_ns":123456789012,"trial":3,"interval":2,'
                    '"latency_ms":7.5,"rt_ms":null}')
    assert parse_marker(text)["latency_ms"] == 7.5
    with pytest.raises(ValueError, match="not a latency-lab-marker-json/1 marker"):
        parse_marker('{"trial": 1}')


def test_stream_ids_are_stable_per_session_and_named_by_the_prefix():
    a = stream_ids("lab1", "P01", 2)
    assert a == stream_ids("lab1", "P01", 2)  # a resumed run: the same source_ids
    assert a["markers"] == {"name": "lab1-markers", "type": "Markers",
                            "source_id": "lab1:sub-P01:ses-2:markers"}
    assert a["poses"]["name"] == "lab1-poses" and a["poses"]["type"] == "Mocap"
    assert stream_ids("lab1", "P01", 3)["poses"]["source_id"] != a["poses"]["source_id"]


# --------------------------------------------------------------------------- the clock
def test_the_clock_map_recovers_a_known_offset_and_is_exact_both_ways():
    host = iter(range(1_000_000_000_000, 2_000_000_000_000, 1000))  # 1 us per read
    m = ClockMap.measure(lambda: next(host) / 1e9 + 12.25, lambda: next(host))
    # The local clock is read at the middle of each bracket: the offset comes out exact.
    assert m.offset_s == pytest.approx(12.25, abs=1e-9) and m.uncertainty_s == 2e-6
    for t_ns in (1_000_000_000, 86_400 * 10**9 + 7, 12_345_678_901_234):
        assert m.host_ns(m.lsl_time(t_ns)) == t_ns
    np.testing.assert_array_equal(m.lsl_times(np.array([5, 10**12])),
                                  [5e-9 + 12.25, 1e3 + 12.25])


def test_one_clock_maps_with_offset_zero_and_the_real_local_clock_agrees(pylsl):
    host = iter(range(10**12, 2 * 10**12, 400))
    same = ClockMap.measure(lambda: next(host) / 1e9 + 1e-10, lambda: next(host))
    assert same.offset_s == 0.0 and same.measured_s == pytest.approx(1e-10, abs=1e-12)
    real = ClockMap.measure(pylsl.local_clock)
    a = time.monotonic_ns()
    lc = pylsl.local_clock()
    b = time.monotonic_ns()
    assert real.lsl_time(a) - 1e-6 <= lc <= real.lsl_time(b) + 1e-6
    assert real.uncertainty_s < 1e-3


# --------------------------------------------------------------------------- the hooks
def test_the_runner_reports_every_event_at_the_logged_times(tmp_path):
    (tmp_path / "short.toml").write_text(SHORT)
    study = load_study(tmp_path / "short.toml")
    events: list[tuple[str, int, dict]] = []
    runner = SessionRunner(study, participant="E1", data_dir=tmp_path,
                           observer=ScriptedObserver([True] * 100), presenter=NullPresenter(),
                           seed=3, on_event=lambda n, t, f: events.append((n, t, f)))
    res = runner.run()
    rows = read_trial_log(res.folder).rows
    names = [e[0] for e in events]
    assert names == ["session_start", *["trial_start", "response"] * len(rows), "session_end"]
    assert events[0][2] == {"resumed": False, "after_trial": 0}
    starts = [e for e in events if e[0] == "trial_start"]
    resps = [e for e in events if e[0] == "response"]
    for row, (_, t0, f0), (_, t1, f1) in zip(rows, starts, resps, strict=True):
        assert t0 == row["t_trial_start_ns"] and t1 == row["t_response_ns"]
        assert f0["trial"] == row["trial"] and f0["latency_ms"] == row["latency_ms"]
        assert f0["latency_interval"] == row["latency_interval"] and f0["repeat"] == 0
        assert (f1["response"], f1["correct"]) == (row["response"], row["correct"])
    assert events[-1][2] == {"status": "completed", "trials": len(rows)}


def test_an_abort_is_reported_with_its_reason_then_the_end(tmp_path):
    events: list[tuple[str, int, dict]] = []
    runner = SessionRunner(StudyConfig(), participant="E2", data_dir=tmp_path,
                           observer=ScriptedObserver([True] * 10, abort_after=2),
                           presenter=NullPresenter(), seed=1,
                           on_event=lambda n, t, f: events.append((n, t, f)))
    assert runner.run().status == "aborted"
    assert [e[0] for e in events][-3:] == ["trial_start", "abort", "session_end"]
    assert events[-2][2] == {"trial": 2, "reason": "the script ran out after 2 responses"}
    assert events[-1][2] == {"status": "aborted", "trials": 2}
    assert events[-2][1] <= events[-1][1]


def test_the_presenter_reports_a_pause_and_the_resume_or_the_abort():
    class Keys(QueueKeySource):  # the key that answers the pause is already pressed
        def __init__(self, *names: str):
            super().__init__()
            self.names = list(names)

        def clear(self) -> None:
            pass

        def get(self, timeout_s: float | None = None):
            return (self.names.pop(0), 0) if self.names else None

    keys = Keys("1", "escape")
    pres = LivePresenter(URL, keys=keys, echo=lambda s: None, save_traces=False)
    got: list[tuple[str, dict]] = []
    pres.on_event = lambda n, t, f: got.append((n, f))
    pres._pause()
    assert got == [("pause", {}), ("resume", {})]
    with pytest.raises(AbortSession):
        pres._pause()
    assert got[2:] == [("pause", {})]  # the abort itself comes from the runner


def test_the_pose_pump_hands_each_batch_true_and_delayed_after_begin():
    pump = PosePump(Rig.default())
    seen: list[tuple] = []
    pump.on_poses = lambda *a: seen.append(a)
    counts = np.tile(np.array([[1208, 1783, -783, 1445, 33]], np.int64), (5, 1))
    counts[:, 0] += np.arange(5, dtype=np.int64) * 40

    def batch(t0: int) -> Samples:
        t = t0 + 200_000 * np.arange(5, dtype=np.int64)
        return Samples(t, t, t, np.arange(5, dtype=np.int64), counts)

    now = 10**12
    pump.feed(batch(now), now, now)
    assert seen == []  # before begin(): no delay line, nothing to hand on
    pump.begin()
    pump.feed(batch(now + 10**6), now + 2 * 10**6, now + 2 * 10**6)
    (t, left, right, delayed, valid), = seen
    eyes = Rig.default().eyes_from_counts(counts)
    np.testing.assert_array_equal(t, now + 10**6 + 200_000 * np.arange(5))
    np.testing.assert_allclose(left, eyes[0]) and np.testing.assert_allclose(right, eyes[1])
    assert delayed.shape == (5, 6) and valid.all()  # latency 0: the pose itself
    np.testing.assert_allclose(delayed, np.hstack([left, right]))


# --------------------------------------------------------------------------- the outlets
def test_the_outlets_metadata_and_a_chunk_of_poses_as_pushed(pylsl):
    name = _name()
    ids = {"name": name, "type": "Mocap", "source_id": f"{name}:poses"}
    cm = ClockMap(0.5)
    out = PoseOutlet(pylsl, ids, cm, 5000.0, {"participant": "X", "session": 1},
                     chunk_s=0.005)
    mark = MarkerOutlet(pylsl, {"name": name + "-m", "type": "Markers", "source_id": name},
                        cm, {"participant": "X", "session": 1})
    try:
        inlet = _inlet(pylsl, name, timeout_s=10)
        minlet = _inlet(pylsl, name + "-m", timeout_s=10)
        info = inlet.info(timeout=5)
        assert (info.channel_count(), info.nominal_srate(), info.type(), info.source_id()) \
            == (12, 5000.0, "Mocap", f"{name}:poses")
        assert info.channel_format() == pylsl.cf_double64
        ch = info.desc().child("channels").child("channel")
        labels = []
        while not ch.empty():
            assert ch.child_value("unit") == "metres"
            labels.append(ch.child_value("label"))
            ch = ch.next_sibling()
        assert labels == [c[0] for c in POSE_CHANNELS] == [
            "left_eye_x_true", "left_eye_y_true", "left_eye_z_true", "right_eye_x_true",
            "right_eye_y_true", "right_eye_z_true", "left_eye_x_delayed", "left_eye_y_delayed",
            "left_eye_z_delayed", "right_eye_x_delayed", "right_eye_y_delayed",
            "right_eye_z_delayed"]
        assert minlet.info(timeout=5).desc().child_value("format") == MARKER_FORMAT
        t = 10**12 + 200_000 * np.arange(40, dtype=np.int64)
        rng = np.random.default_rng(0)
        left, right, dl = rng.normal(size=(40, 3)), rng.normal(size=(40, 3)), rng.normal(
            size=(40, 6))
        valid = np.arange(40) >= 3
        for k in range(0, 40, 8):  # batches as the pump gives them
            out.push(t[k:k + 8], left[k:k + 8], right[k:k + 8], dl[k:k + 8], valid[k:k + 8])
        mark.emit("trial_start", 10**12, {"trial": 1})
        rows: list = []
        stamps: list = []
        deadline = time.monotonic() + 10
        while len(rows) < 40 and time.monotonic() < deadline:
            x, ts = inlet.pull_chunk(timeout=0.2)
            rows += x
            stamps += ts
        x = np.array(rows)
        np.testing.assert_array_equal(x[:, :6], np.hstack([left, right]))
        assert np.isnan(x[:3, 6:]).all()  # the delay line had no pose yet
        np.testing.assert_array_equal(x[3:, 6:], dl[3:])
        assert [cm.host_ns(s) for s in stamps] == t.tolist()
        sample, ts = minlet.pull_sample(timeout=5)
        assert parse_marker(sample[0]) == {"event": "trial_start", "t_ns": 10**12, "trial": 1}
        assert ts == cm.lsl_time(10**12)
    finally:
        close_outlets([out, mark], linger_s=0.0)
    assert out.outlet is None and mark.outlet is None
    mark.emit("after", 1)  # a closed outlet sends nothing, and does not fail


# --------------------------------------------------------------------------- the CLI
def _cmd(tmp_path: Path, *args: str) -> list[str]:
    cfg = tmp_path / "short.toml"
    cfg.write_text(SHORT)
    return [sys.executable, "-m", "latency_lab", "session", "--participant", "L1",
            "--observer", "simulated:threshold=12,seed=1", "--config", str(cfg),
            "--data", str(tmp_path / "data"), "--display", "headless", *args]


def _lsl_env(tmp_path: Path) -> dict[str, str]:
    p = tmp_path / "lsl_api.cfg"
    p.write_text(LSL_CONFIG)
    return dict(os.environ, LSLAPICFG=str(p))


@pytest.mark.subprocess
@pytest.mark.slow
def test_a_headless_session_streams_every_marker_and_its_poses(tmp_path, pylsl):
    prefix = _name()
    proc = subprocess.Popen(_cmd(tmp_path, "--lsl-markers", "--lsl-poses", "--lsl-name",
                                 prefix, "--lsl-wait", "120"),
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                            env=_lsl_env(tmp_path))
    try:
        markers = _inlet(pylsl, f"{prefix}-markers", proc=proc, timeout_s=120)
        poses = _inlet(pylsl, f"{prefix}-poses", proc=proc, timeout_s=120)
        pinfo = poses.info(timeout=5)
        got: list[tuple[dict, float]] = []
        rows: list = []
        stamps: list = []
        quiet = 0
        deadline = time.monotonic() + 180
        while time.monotonic() < deadline:
            x, ts = markers.pull_chunk(timeout=0.05)
            got += [(parse_marker(s[0]), t) for s, t in zip(x, ts, strict=True)]
            y, yts = poses.pull_chunk(timeout=0.05, max_samples=100_000)
            rows += y
            stamps += yts
            ended = got and got[-1][0]["event"] == "session_end"
            quiet = quiet + 1 if ended and not y else 0
            if quiet >= 10:  # the end came and the poses have stopped
                break
        _, err = proc.communicate(timeout=60)
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.communicate()
    assert proc.returncode == 0, err
    assert error_lines(err) == [f"latency-lab session: LSL outlets: markers '{prefix}-markers' "
                                f"(Markers), poses '{prefix}-poses' (Mocap)"]  # no liblsl
    folder = tmp_path / "data" / "sub-L1" / "ses-1"
    hdr = read_header(folder)
    rec = hdr["display"]["lsl"]
    assert rec["markers"]["name"] == f"{prefix}-markers"
    assert rec["markers"]["source_id"] == f"{prefix}:sub-L1:ses-1:markers"
    assert rec["poses"]["name"] == f"{prefix}-poses" and rec["poses"]["rate_hz"] == 5000.0
    cm = ClockMap(rec["clock_offset_s"])
    log = read_trial_log(folder).rows

    # Every marker, in order, nothing missing: what the trial log says happened.
    expect = ["session_start"]
    for r in log:
        expect += ["trial_start", "interval_onset", "interval_offset", "interval_onset",
                   "interval_offset"] * (1 + r["repeats"]) + ["response"]
    expect.append("session_end")
    docs = [d for d, _ in got]
    assert [d["event"] for d in docs] == expect
    assert docs[-1]["status"] == "completed" and docs[-1]["trials"] == len(log)
    # Each stamped with its host time, exactly: LSL time = t_ns / 1e9 + the offset.
    for d, ts in got:
        assert abs(ts - cm.lsl_time(d["t_ns"])) < 1e-9
    t_ns = [d["t_ns"] for d in docs]
    assert t_ns == sorted(t_ns)
    by_trial: dict[int, list[dict]] = {}
    for d in docs:
        if "trial" in d and d["event"] != "session_end":
            by_trial.setdefault(d["trial"], []).append(d)
    for r in log:
        evs = by_trial[r["trial"]]
        start = [d for d in evs if d["event"] == "trial_start"][-1]
        resp = [d for d in evs if d["event"] == "response"][-1]
        # The trial log's times are the markers' own (tolerance 0: the same clock read).
        assert start["t_ns"] == r["t_trial_start_ns"] and resp["t_ns"] == r["t_response_ns"]
        assert (start["phase"], start["staircase"], start["latency_ms"]) == (
            r["phase"], r["staircase"], r["latency_ms"])
        assert (resp["response"], resp["correct"]) == (r["response"], r["correct"])
        for k in (1, 2):
            onset = [d for d in evs if d["event"] == "interval_onset" and d["interval"] == k][-1]
            offset = [d for d in evs if d["event"] == "interval_offset"
                      and d["interval"] == k][-1]
            want = r["latency_ms"] if k == r["latency_interval"] else 0.0
            assert onset["latency_ms"] == offset["latency_ms"] == want
            # The interval lasts its 0.3 s (from the onset to the last frame's return).
            assert 0.3e9 <= offset["t_ns"] - onset["t_ns"] < 0.3e9 + 0.2e9
            trace = read_trace(folder / r[f"trace_interval{k}"])
            first = int(trace.samples.t_ns[0])
            assert 0 <= first - onset["t_ns"] < 50e6  # the trace starts at the onset

    # The poses: 12 channels at the tracker's rate, every sample of every interval's trace,
    # the true positions as saved and the delayed ones the true at t - latency.
    assert (pinfo.channel_count(), pinfo.nominal_srate()) == (12, hdr["display"][
        "tracker_rate_hz"])
    x = np.array(rows)
    t = np.array([cm.host_ns(s) for s in stamps], dtype=np.int64)
    assert x.shape[1] == 12 and np.all(np.diff(t) > 0)
    assert np.median(np.diff(t)) == pytest.approx(200_000, abs=1)
    for r in log:
        for k in (1, 2):
            trace = read_trace(folder / r[f"trace_interval{k}"])
            idx = np.searchsorted(t, trace.samples.t_ns)
            assert np.array_equal(t[idx], trace.samples.t_ns), "samples missing"
            np.testing.assert_allclose(x[idx, 0:3], trace.left, atol=1e-9)
            np.testing.assert_allclose(x[idx, 3:6], trace.right, atol=1e-9)
            lat = round((r["latency_ms"] if k == r["latency_interval"] else 0.0) * 1e6)
            back = t[idx] - lat
            ok = back >= t[0]
            for c in range(6):
                want = np.interp(back[ok], t, x[:, c])
                np.testing.assert_allclose(x[idx[ok], 6 + c], want, atol=1e-9)


@pytest.mark.subprocess
def test_without_pylsl_the_flags_fail_in_one_line_before_the_tracker_opens(tmp_path):
    stub = tmp_path / "stub"
    (stub / "pylsl").mkdir(parents=True)
    (stub / "pylsl" / "__init__.py").write_text("raise ImportError('no pylsl here')\n")
    env = dict(os.environ, PYTHONPATH=os.pathsep.join(
        [str(stub), *filter(None, [os.environ.get("PYTHONPATH")])]))
    for flag in ("--lsl-markers", "--lsl-poses"):
        # A tracker that cannot open: the pylsl line comes first.
        p = subprocess.run(_cmd(tmp_path, flag, "--tracker", "serial:///dev/no-such-port"),
                           capture_output=True, text=True, timeout=60, env=env)
        assert p.returncode == 2, p.stderr
        assert error_lines(p.stderr) == [
            f"latency-lab: error: session {flag}: the Lab Streaming Layer (pylsl) is not "
            f"installed or has no liblsl (no pylsl here): {INSTALL}"]
        assert not (tmp_path / "data").exists()  # nothing written


@pytest.mark.subprocess
def test_bad_lsl_options_fail_in_one_line(tmp_path):
    for args, want in ((("--lsl-name", "a b"), "session --lsl-name 'a b': use ASCII"),
                       (("--lsl-wait", "-1"), "session --lsl-wait must be a number of "
                                              "seconds >= 0, got -1.0")):
        p = subprocess.run(_cmd(tmp_path, "--lsl-markers", *args), capture_output=True,
                           text=True, timeout=60)
        assert p.returncode == 2 and want in p.stderr and len(error_lines(p.stderr)) == 1
        assert not (tmp_path / "data").exists()


@pytest.mark.subprocess
def test_liblsl_logs_nothing_on_a_quiet_start_and_would_without_it():
    code = ("import sys, uuid\nfrom latency_lab.lsl_out import require_pylsl\n"
            "if sys.argv[1] == 'quiet':\n    p = require_pylsl('--lsl-markers')\n"
            "else:\n    import pylsl as p\n"
            "o = p.StreamOutlet(p.StreamInfo('q-' + uuid.uuid4().hex, 'Markers', 1, 0, "
            "'string', 'x'))\n")
    env = {k: v for k, v in os.environ.items() if k not in ("LSLAPICFG", "LATENCY_LAB_DEBUG")}
    quiet = subprocess.run([sys.executable, "-c", code, "quiet"], capture_output=True,
                           text=True, timeout=60, env=env)
    loud = subprocess.run([sys.executable, "-c", code, "loud"], capture_output=True,
                          text=True, timeout=60, env=env)
    assert quiet.returncode == 0 and quiet.stderr == "", quiet.stderr
    assert "INFO" in loud.stderr  # what the quiet configuration keeps off the terminal


def test_session_json_fields_are_plain_json():
    rec = ClockMap(0.0, 1e-7, 2e-8).record()
    assert json.loads(json.dumps(rec)) == rec and rec["clock_offset_s"] == 0.0


def test_the_bench_row_measures_the_hook_the_chunk_and_a_marker():
    from latency_lab.bench.lsl_out import bench_lsl_outlets

    (row,) = bench_lsl_outlets(quick=True, repeat=1)
    assert row["inlet_connected"] and row["feed_batch_samples"] == 20
    for k in ("feed_us", "feed_lsl_us", "push_us", "chunk_push_us", "marker_emit_us",
              "marker_delay_p50_ms", "marker_delay_p99_ms"):
        assert row[k] is not None and row[k] > 0, k


def test_a_resumed_run_records_its_outlets_in_its_resumes_entry_only(tmp_path):
    from latency_lab.commands.session import _record_resumed_lsl, _resumes

    runner = SessionRunner(StudyConfig(), participant="R1", data_dir=tmp_path,
                           observer=ScriptedObserver([True], abort_after=1),
                           presenter=NullPresenter(), seed=1)
    folder = runner.run().folder
    fake = SimpleNamespace(record=lambda: {"markers": {"name": "x-markers"}})
    before = _resumes(folder)
    assert before == 0
    _record_resumed_lsl(folder, fake, before)  # the runner added no entry (a refused resume)
    assert read_header(folder)["resumes"] == []
    SessionRunner(StudyConfig(), participant="R1", data_dir=tmp_path,
                  observer=ScriptedObserver([True], abort_after=0), presenter=NullPresenter(),
                  seed=1).resume()
    _record_resumed_lsl(folder, fake, before)
    hdr = read_header(folder)
    assert hdr["resumes"][-1]["lsl"] == {"markers": {"name": "x-markers"}}
    assert "lsl" not in hdr["display"]
