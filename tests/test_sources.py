"""Tracker sources by URL: parsing, synthetic streams, replay."""

from __future__ import annotations

import numpy as np
import pytest
from helpers import write_synthetic_trace

from tracker import (
    SourceURLError,
    SyntheticSource,
    TraceFormatError,
    open_source,
    parse_source_url,
)
from tracker.motion import eyes_from_head
from tracker.sources import PYSERIAL_SCHEMES, SCHEMES


def test_parse_url_forms():
    assert parse_source_url("synthetic://sway?amplitude_m=0.15&freq_hz=0.5") == (
        "synthetic", "sway", {"amplitude_m": "0.15", "freq_hz": "0.5"})
    assert parse_source_url("replay:///data/a.csv")[1] == "/data/a.csv"
    assert parse_source_url("replay://rel/a.csv")[1] == "rel/a.csv"
    assert parse_source_url("serial:///dev/ttyUSB0?baud=115200&protocol=hci") == (
        "serial", "/dev/ttyUSB0", {"baud": "115200", "protocol": "hci"})
    assert parse_source_url("loop://?protocol=stream")[0] == "loop"


def test_unknown_scheme_lists_the_valid_ones():
    with pytest.raises(SourceURLError) as ei:
        open_source("bogus://thing")
    msg = str(ei.value)
    for s in (*SCHEMES, *PYSERIAL_SCHEMES):
        assert f"{s}://" in msg


@pytest.mark.parametrize(("url", "msg"), [
    ("synthetic://wobble", "unknown motion model 'wobble'"),
    ("synthetic://sway?amplitude=0.1", "unknown parameter 'amplitude'"),
    ("synthetic://sway?freq_hz=fast", "freq_hz='fast'.*not a number"),
    ("synthetic://sway?freq_hz=-1", "freq_hz"),
    ("synthetic://sway?rate_hz=0", "rate_hz"),
    ("synthetic://sway?seed=1&seed=2", "given twice"),
    ("synthetic://sway?ipd_m=0.5", "ipd"),
    ("serial:///dev/null?baud=9600", "protocol=hci or protocol=stream"),
    ("serial:///dev/x?protocol=rs485", "protocol='rs485'"),
    ("serial:///dev/x?protocol=hci&baud=-5", "baud"),
    ("/tmp/trace.csv", "not a source URL"),
    ("", "empty"),
])
def test_bad_urls_name_the_parameter(url, msg):
    with pytest.raises(SourceURLError, match=msg):
        open_source(url)


def test_synthetic_stream_is_exact_seedable_and_chunk_independent():
    url = "synthetic://random?amplitude_m=0.1&seed=9&rate_hz=5000&duration_s=0.5"
    a = open_source(url).read_all()
    src = open_source(url)
    parts = [src.read(777) for _ in range(4)]
    parts.append(src.read_all())
    b = type(a).concat(parts, a.n_joints)
    assert len(a) == 2500 and src.exhausted
    np.testing.assert_array_equal(a.counts, b.counts)
    np.testing.assert_array_equal(a.t_ns, np.arange(2500, dtype=np.int64) * 200_000)
    c = open_source(url.replace("seed=9", "seed=10")).read_all()
    assert not np.array_equal(a.counts, c.counts)


def test_synthetic_counts_reproduce_the_motion_within_quantisation(rig):
    src = open_source("synthetic://sway?amplitude_m=0.15&freq_hz=0.5&rate_hz=500&duration_s=4")
    s = src.read_all()
    left, _right, _ = src.rig.eyes_from_counts(s.counts)
    c, r = src.motion.head(s.t_ns)
    l0, r0 = eyes_from_head(c, r, src.rig.mount.ipd_m)
    err = np.linalg.norm(left - l0, axis=1).max()
    assert err < 0.5e-3  # half a count per joint through the arm: a few tenths of a mm
    assert np.abs(left[:, 0] - r0[:, 0] + src.rig.mount.ipd_m).max() < 0.01


def test_synthetic_rate_with_non_integer_period_has_exact_times(rig):
    src = SyntheticSource(open_source("synthetic://still").motion, rig, rate_hz=3000,
                          duration_s=1.0)
    t = src.read_all().t_ns
    assert t[-1] == 2999 * 10**9 // 3000 and t.size == 3000
    assert set(np.diff(t).tolist()) <= {333_333, 333_334}


def test_realtime_synthetic_is_paced_by_the_injected_clock(rig):
    now = [1_000_000_000]
    src = open_source("synthetic://sway?rate_hz=1000", clock=lambda: now[0], realtime=True)
    assert len(src.read()) == 1  # sample 0 is due at once
    now[0] += 10_000_000
    assert len(src.read()) == 10
    assert len(src.read()) == 0
    now[0] += 2_500_000
    assert len(src.read()) == 2


def test_replay_as_fast_as_possible_and_at_original_timing(tmp_path):
    p = tmp_path / "mj.trace.csv"
    s = write_synthetic_trace(p, "synthetic://minjerk?rate_hz=1000&duration_s=1")
    rep = open_source(f"replay://{p}").read_all()
    np.testing.assert_array_equal(rep.counts, s.counts)

    now = [0]
    rt = open_source(f"replay://{p}?realtime=1", clock=lambda: now[0])
    assert len(rt.read()) == 1
    now[0] = 100_000_000
    assert len(rt.read()) == 100
    fast = open_source(f"replay://{p}?realtime=1&speed=2", clock=lambda: now[0])
    assert len(fast.read()) == 1  # its clock starts now, at 100 ms
    now[0] = 200_000_000  # 100 ms later at double speed: 200 more samples
    assert len(fast.read()) == 200


def test_replay_of_a_bad_trace_names_the_file(tmp_path):
    p = tmp_path / "junk.csv"
    p.write_text("hello\n")
    with pytest.raises(TraceFormatError, match=r"junk\.csv:1"):
        open_source(f"replay://{p}")
