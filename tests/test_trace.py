"""Trace files: round trips, and a clear error naming file, line and field for bad input."""

from __future__ import annotations

import importlib.metadata

import numpy as np
import pytest

from tracker import Samples, TraceFormatError, TraceWriter, open_source, read_trace, summarize_trace


@pytest.fixture(scope="module")
def recorded(tmp_path_factory):
    path = tmp_path_factory.mktemp("trace") / "sway.trace.csv"
    url = "synthetic://sway?amplitude_m=0.15&freq_hz=0.5&rate_hz=1000&duration_s=2"
    src = open_source(url)
    s = src.read_all()
    left, right, _ = src.rig.eyes_from_counts(s.counts)
    with TraceWriter(path, rig=src.rig, rate_hz=src.rate_hz, source=url) as w:
        half = len(s) // 2
        w.write(s[:half], left[:half], right[:half])
        w.write(s[half:], left[half:], right[half:])
    return path, s, left, right


def _lines(path):
    return path.read_text().split("\n")


def test_round_trip_is_exact(recorded):
    path, s, left, right = recorded
    tr = read_trace(path)
    assert tr.complete and tr.end["samples"] == len(s)
    for f in ("t_ns", "recv_t_ns", "device_t_ns", "seq", "counts"):
        np.testing.assert_array_equal(getattr(tr.samples, f), getattr(s, f))
    np.testing.assert_allclose(tr.left, left, atol=1e-9)
    np.testing.assert_allclose(tr.right, right, atol=1e-9)
    assert tr.meta["rate_hz"] == 1000 and tr.meta["source"].startswith("synthetic://sway")
    # The rig in the header reproduces the eye positions from the counts.
    l2, _r2, _ = tr.rig().eyes_from_counts(tr.samples.counts)
    np.testing.assert_allclose(l2, left, atol=1e-12)


def test_summary_reports_rate_motion_and_speed(recorded):
    path, *_ = recorded
    summ = summarize_trace(read_trace(path))
    assert summ["samples"] == 2000
    assert summ["rate_hz"] == pytest.approx(1000.0)
    assert summ["gaps"]["count"] == 0 and summ["dropped_frames"] == 0
    lo, hi = summ["head_range_m"]["x"]
    assert lo == pytest.approx(-0.15, abs=2e-3) and hi == pytest.approx(0.15, abs=2e-3)
    # 2π·0.5 Hz·0.15 m = 0.471 m/s peak lateral speed.
    assert summ["peak_lateral_speed_mps"] == pytest.approx(0.471, rel=0.03)
    assert 30 < summ["peak_yaw_rate_dps"] < 60


def test_summary_finds_gaps_and_dropped_frames(recorded, tmp_path):
    path, s, left, right = recorded
    keep = np.ones(len(s), dtype=bool)
    keep[500:510] = False
    idx = np.flatnonzero(keep)
    out = tmp_path / "gappy.trace.csv"
    tr = read_trace(path)
    with TraceWriter(out, rig=tr.rig(), rate_hz=1000, source="test") as w:
        w.write(s[idx], left[idx], right[idx])
    summ = summarize_trace(read_trace(out))
    assert summ["gaps"]["count"] == 1 and summ["gaps"]["max_ms"] == pytest.approx(11.0)
    assert summ["dropped_frames"] == 10


def _rewrite(src, dst, edit):
    lines = _lines(src)
    edit(lines)
    dst.write_text("\n".join(lines))
    return dst


@pytest.mark.parametrize(
    ("edit", "line", "field", "msg"),
    [
        (lambda ls: ls.__setitem__(0, "t_ns,seq"), 1, None, "not a latency-lab trace"),
        (lambda ls: ls.__setitem__(0, "#latency-lab-trace 9"), 1, None, "version"),
        (lambda ls: ls.__setitem__(1, "#meta {not json"), 2, "meta", "JSON"),
        (lambda ls: ls.__setitem__(1, '#meta {"rate_hz": 5}'), 2, "source", "required key"),
            (lambda ls: ls.__setitem__(2, ls[2].replace("count_1", "count_x")), 3, "count_x",
         "column 6 is .count_x., expected .count_1."),
        (lambda ls: ls.__setitem__(10, ls[10].rsplit(",", 2)[0]), 11, None, "fields"),
        (lambda ls: ls.__setitem__(10, "12x" + ls[10]), 11, "t_ns", "not an integer"),
        (lambda ls: ls.__setitem__(20, ls[20].rsplit(",", 1)[0] + ",nan"), 21, "right_z_m",
         "non-finite"),
        (lambda ls: ls.__setitem__(30, ls[31]), 32, "t_ns", "does not increase"),
        (lambda ls: ls.insert(40, "# a comment"), 41, None, "comment lines"),
    ],
)
def test_malformed_trace_names_file_line_and_field(recorded, tmp_path, edit, line, field, msg):
    path, *_ = recorded
    bad = _rewrite(path, tmp_path / "bad.trace.csv", edit)
    with pytest.raises(TraceFormatError, match=msg) as ei:
        read_trace(bad)
    assert ei.value.line == line
    assert ei.value.field == field
    assert str(bad) in str(ei.value)
    if line is not None:
        assert f"{bad}:{line}:" in str(ei.value)


def test_truncated_recording_keeps_every_complete_row(recorded, tmp_path):
    path, s, *_ = recorded
    text = path.read_text()
    body_end = text.rindex("#end")
    cut = text[: body_end - 7]  # inside the last data row, no end marker
    p = tmp_path / "cut.trace.csv"
    p.write_text(cut)
    with pytest.raises(TraceFormatError, match="truncated") as ei:
        read_trace(p)
    assert ei.value.line == 3 + len(s)
    tr = read_trace(p, allow_truncated=True)
    assert not tr.complete and tr.dropped_lines == 1
    np.testing.assert_array_equal(tr.samples.counts, s.counts[:-1])


def test_file_killed_before_close_is_valid_but_incomplete(tmp_path, rig):
    p = tmp_path / "killed.trace.csv"
    w = TraceWriter(p, rig=rig, rate_hz=5000, source="test")
    t = np.arange(3, dtype=np.int64)
    s = Samples(t, t, t, t, np.zeros((3, rig.arm.n_joints), dtype=np.int64))
    w.write(s, np.zeros((3, 3)), np.ones((3, 3)))
    # No close(): as after a SIGKILL. Flushed lines are on disk.
    tr = read_trace(p)
    assert len(tr.samples) == 3 and not tr.complete
    w.abort()


def test_missing_and_binary_files(tmp_path):
    with pytest.raises(TraceFormatError, match="no such trace file"):
        read_trace(tmp_path / "nope.csv")
    b = tmp_path / "bin.csv"
    b.write_bytes(b"\xff\xfe\x00garbage")
    with pytest.raises(TraceFormatError, match="not a text trace"):
        read_trace(b)


def test_writer_refuses_to_overwrite_and_checks_input(tmp_path, rig):
    p = tmp_path / "a.trace.csv"
    p.write_text("precious")
    with pytest.raises(FileExistsError):
        TraceWriter(p, rig=rig, rate_hz=1, source="x")
    assert p.read_text() == "precious"
    w = TraceWriter(tmp_path / "b.trace.csv", rig=rig, rate_hz=1, source="x")
    t = np.array([5, 4], dtype=np.int64)
    s = Samples(t, t, t, t, np.zeros((2, rig.arm.n_joints), dtype=np.int64))
    with pytest.raises(ValueError, match="increase"):
        w.write(s, np.zeros((2, 3)), np.zeros((2, 3)))
    w.close()


def test_header_software_version_is_given_or_the_installed_one(tmp_path, rig):
    given_path = tmp_path / "given.trace.csv"
    with TraceWriter(given_path, rig=rig, rate_hz=1, source="x", software_version="9.8.7"):
        pass
    assert read_trace(given_path).meta["software_version"] == "9.8.7"
    default_path = tmp_path / "default.trace.csv"
    with TraceWriter(default_path, rig=rig, rate_hz=1, source="x"):
        pass
    assert (read_trace(default_path).meta["software_version"]
            == importlib.metadata.version("latency-lab"))
