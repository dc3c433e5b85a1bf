"""lsl:// pose sources (issue 18): layouts, the clock mapping, a stream that stops or never
appears, and the pose path through the pump, a trace and a replay, with real LSL outlets."""

from __future__ import annotations

import time
import uuid

import numpy as np
import pytest

from latency_lab.live import TrackerReader
from latency_lab.pump import PosePump
from tracker import (
    DisconnectedError,
    PoseRig,
    PoseSamples,
    TraceWriter,
    TrackerInputError,
    open_source,
    read_trace,
)
from tracker.lsl_support import import_pylsl
from tracker.sources.lsl import StreamNotFoundError

pylsl = import_pylsl()
HEAD = ["x", "y", "z", "qw", "qx", "qy", "qz"]


def _outlet(n_ch: int, labels: list[str] | None = None, units: list[str] | None = None,
            rate: float = 1000.0) -> tuple[str, object]:
    name = f"test-{uuid.uuid4().hex[:12]}"  # unique: parallel tests never meet
    info = pylsl.StreamInfo(name, "Mocap", n_ch, rate, "double64", name)
    if labels:
        ch = info.desc().append_child("channels")
        for i, lb in enumerate(labels):
            c = ch.append_child("channel")
            c.append_child_value("label", lb)
            if units:
                c.append_child_value("unit", units[i])
    return name, pylsl.StreamOutlet(info)


def _read_n(src, n: int, timeout_s: float = 3.0) -> PoseSamples:
    parts, got, end = [], 0, time.monotonic() + timeout_s
    while got < n and time.monotonic() < end:
        s = src.read(timeout_s=0.05)
        parts.append(s)
        got += len(s)
    return PoseSamples.concat(parts)


def test_head_pose_clock_mapping_onto_the_host_monotonic_clock():
    name, out = _outlet(7, ["QuatW", "QuatX", "QuatY", "QuatZ", "PosX", "PosY", "PosZ"],
                        ["", "", "", "", "mm", "mm", "mm"])
    src = open_source(f"lsl://{name}?type=Mocap&timeout_s=2&ipd_mm=60")
    assert src.layout == "head" and isinstance(src.rig, PoseRig) and src.n_joints == 0
    ci = src.clock_info
    assert ci["lsl_offset_ns"] == ci["time_correction_ns"] + ci["local_clock_offset_ns"]
    sent_host = []
    for i in range(50):  # the timestamp is the host time of the push, known exactly
        host = time.monotonic_ns()
        out.push_sample([1, 0, 0, 0, 10.0 * i, 0, 600], pylsl.local_clock())
        sent_host.append(host)
        time.sleep(0.001)
    s = _read_n(src, 50)
    assert len(s) == 50
    # Within 1 ms: the brackets of monotonic_ns/local_clock and LSL's time correction on
    # one host are tens of microseconds.
    err = s.t_ns - np.asarray(sent_host)
    assert np.abs(err).max() < 1_000_000, err
    assert np.all(np.diff(s.t_ns) > 0)
    np.testing.assert_allclose(s.eyes[:, 0], 0.01 * np.arange(50) - 0.03, atol=1e-9)
    np.testing.assert_allclose(s.eyes[:, 3], 0.01 * np.arange(50) + 0.03, atol=1e-9)
    np.testing.assert_allclose(s.eyes[:, 2], 0.6)
    src.close()


def test_matrix_and_eyes_layouts_and_url_layout():
    name, out = _outlet(16)  # undeclared: layout= decides, or the channel count
    src = open_source(f"lsl://{name}?layout=matrix&timeout_s=2")
    yaw = np.radians(30)
    m = np.eye(4)
    m[:3, :3] = [[np.cos(yaw), 0, np.sin(yaw)], [0, 1, 0], [-np.sin(yaw), 0, np.cos(yaw)]]
    m[:3, 3] = [0.1, 0.2, 0.5]
    out.push_sample(m.ravel().tolist(), pylsl.local_clock())
    s = _read_n(src, 1)
    right = m[:3, 0]
    np.testing.assert_allclose(s.eyes[0, :3], m[:3, 3] - 0.0315 * right, atol=1e-12)
    np.testing.assert_allclose(s.eyes[0, 3:], m[:3, 3] + 0.0315 * right, atol=1e-12)
    src.close()
    name, out = _outlet(6, ["RightEyeX", "RightEyeY", "RightEyeZ", "LeftEyeX", "LeftEyeY",
                            "LeftEyeZ"])
    src = open_source(f"lsl://{name}?timeout_s=2")
    out.push_sample([1, 2, 3, 4, 5, 6], pylsl.local_clock())
    np.testing.assert_array_equal(_read_n(src, 1).eyes[0], [4, 5, 6, 1, 2, 3])
    src.close()


def test_wrong_channel_count_is_one_line_naming_the_stream_and_count():
    name, _out = _outlet(5)
    with pytest.raises(TrackerInputError) as e:
        open_source(f"lsl://{name}?layout=head&timeout_s=2")
    msg = str(e.value)
    assert "\n" not in msg and name in msg and "5 channels" in msg and "needs 7" in msg


def test_stream_that_never_appears_names_the_stream_and_timeout():
    name = f"absent-{uuid.uuid4().hex[:12]}"
    t0 = time.monotonic()
    with pytest.raises(StreamNotFoundError) as e:
        open_source(f"lsl://{name}?timeout_s=0.2")
    assert time.monotonic() - t0 < 3
    assert name in str(e.value) and "0.2 s" in str(e.value) and "\n" not in str(e.value)


def test_not_a_pose_rows_are_dropped_and_counted():
    name, out = _outlet(7, HEAD)
    src = open_source(f"lsl://{name}?timeout_s=2")
    t = pylsl.local_clock()
    out.push_chunk([[0, 0, 0.6, 1, 0, 0, 0], [np.nan] * 7, [0, 0, 0.6, 0, 0, 0, 0],
                    [0, 0, 0.6, 1, 0, 0, 0]], [t, t + 0.001, t + 0.002, t + 0.003])
    s = _read_n(src, 2)
    assert len(s) == 2 and src.stats["dropped_not_a_pose"] == 2
    src.close()


def test_stream_that_stops_reads_nothing_then_the_session_sees_a_dropout():
    """The outlet closes mid-stream: reads return nothing (no error) until timeout_s +
    reconnect_s, so the live loop's dropout check (pump.silent_ns) pauses the interval, as
    for a silent serial link; then the source gives up as a serial one does."""
    name, out = _outlet(7, HEAD)
    src = open_source(f"lsl://{name}?timeout_s=0.5&reconnect_s=0.5")
    pump = PosePump(src.rig)
    reader = TrackerReader(src, clock=time.monotonic_ns, sleep=time.sleep, batch_s=0.002)
    for i in range(20):
        out.push_sample([0.001 * i, 0, 0.6, 1, 0, 0, 0], pylsl.local_clock())
    end = time.monotonic() + 2
    while pump.last_rx_ns == 0 and time.monotonic() < end:
        reader.read_once()
        for s, t_rx in reader.batches():
            pump.feed(s, t_rx, time.monotonic_ns())
    assert pump.last_rx_ns
    del out  # the outlet goes away mid-stream
    t_stop = time.monotonic_ns()
    while time.monotonic_ns() - t_stop < 300_000_000:
        assert reader.read_once()  # nothing, and no error
        assert not list(reader.batches())
    assert pump.silent_ns(time.monotonic_ns()) > 300_000_000  # the default --dropout-ms
    end = time.monotonic() + 3
    while reader.error is None and time.monotonic() < end:
        reader.read_once()
    assert isinstance(reader.error, DisconnectedError) and name in str(reader.error)
    reader.close()


def test_pose_samples_through_pump_trace_and_replay(tmp_path):
    name, out = _outlet(7, HEAD)
    src = open_source(f"lsl://{name}?timeout_s=2")
    t = pylsl.local_clock()
    out.push_chunk([[0.001 * i, 0.0, 0.6, 1, 0, 0, 0] for i in range(200)],
                   [t + i / 1000 for i in range(200)])
    s = _read_n(src, 200)
    pump = PosePump(src.rig)
    pump.begin()
    pump.set_latency(5_000_000, now_ns=0)
    pump.start_capture(0)
    assert pump.feed(s, int(s.t_ns[-1]), int(s.t_ns[-1])) == 200
    cap = pump.stop_capture()
    assert cap is not None and isinstance(cap.samples, PoseSamples)
    np.testing.assert_array_equal(np.hstack([cap.left_m, cap.right_m]), s.eyes)
    assert len(pump.buffer)  # the delayed poses reached the renderer's buffer
    path = tmp_path / "lsl.trace.csv"
    with TraceWriter(path, rig=src.rig, rate_hz=src.rate_hz, source=src.url) as w:
        w.write(cap.samples, cap.left_m, cap.right_m)
    header = path.read_text().split("\n")[2]
    assert "count_" not in header
    tr = read_trace(path)
    assert tr.is_pose_trace and isinstance(tr.rig(), PoseRig) and tr.meta["poses"] == "eyes"
    rs = open_source(f"replay://{path}").read_all()
    assert isinstance(rs, PoseSamples)
    np.testing.assert_allclose(rs.eyes, s.eyes, atol=1e-9)
    src.close()
