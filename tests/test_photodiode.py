"""The photodiode board: its frame and parser, the source over pyserial, the clock fit, the
pairing of flashes with crossings, the result file and the emulated board's timing.

The pairing is tested on synthetic boards whose lag, jitter, clock drift, missing and
spurious crossings are known (hypothesis); the real screen is watched in
tests/test_calibrate_cli.py, under Xvfb.
"""

from __future__ import annotations

import itertools
import json
import math

import numpy as np
import pytest
import serial
from hyp import examples
from hypothesis import given, settings
from hypothesis import strategies as st

from tracker import DisconnectedError, PortError, TrackerInputError
from tracker.photodiode import (
    BEAT,
    FALLING,
    FRAME_LEN,
    RISING,
    SYNC,
    PhotodiodeParser,
    encode_sensor_frame,
)
from tracker.photodiode_emulator import SensorEmulator
from tracker.photodiode_pairing import (
    RESULT_FORMAT,
    fit_board_clock,
    lag_stats,
    load_photodiode_result,
    pair_flashes,
    photodiode_result,
)
from tracker.photodiode_source import PhotodiodeSource
from tracker.stream import crc16_ccitt

MS = 1_000_000


def frames(n, start_seq=0):
    rng = np.random.default_rng(n)
    out = []
    for i in range(n):
        out.append((int(rng.integers(0, 3)), (start_seq + i) % 65536,
                    int(rng.integers(0, 2**32)), int(rng.integers(0, 65536))))
    return out


def encode(rows):
    return b"".join(encode_sensor_frame(*r) for r in rows)


# --------------------------------------------------------------------------- the frame
def test_frame_layout_is_as_documented():
    b = encode_sensor_frame(RISING, 0x1234, 0xA1B2C3D4, 0xBEEF)
    assert len(b) == FRAME_LEN == 13
    assert b[:2] == SYNC == b"\xc3\x3c"
    assert b[2] == 0x11  # version 1, kind 1
    assert b[3:5] == b"\x34\x12" and b[5:9] == b"\xd4\xc3\xb2\xa1" and b[9:11] == b"\xef\xbe"
    assert int.from_bytes(b[11:], "little") == crc16_ccitt(b[2:11])


@pytest.mark.parametrize(("args", "field"), [((3, 0, 0, 0), "kind"), ((0, 65536, 0, 0), "seq"),
                                             ((0, 0, -1, 0), "t_us"),
                                             ((0, 0, 0, 70000), "level")])
def test_encode_names_the_bad_field(args, field):
    with pytest.raises(TrackerInputError, match=field):
        encode_sensor_frame(*args)


def test_round_trip_and_offsets():
    rows = frames(50)
    p = PhotodiodeParser()
    f = p.feed(encode(rows))
    assert len(f) == 50 and p.buffered == 0
    assert [tuple(r) for r in np.stack([f.kind, f.seq, f.device_ticks, f.level], 1).tolist()] \
        == rows
    assert f.offset.tolist() == list(range(0, 50 * FRAME_LEN, FRAME_LEN))
    assert p.stats.frames_bad == p.stats.bytes_discarded == p.stats.frames_lost == 0


@settings(max_examples=examples(60))
@given(st.binary(max_size=200))
def test_parser_never_raises_on_arbitrary_bytes(data):
    p = PhotodiodeParser()
    p.feed(data)
    p.flush()
    s = p.stats
    assert s.bytes_in == len(data)
    assert s.bytes_discarded + FRAME_LEN * s.frames_ok + p.buffered == len(data)


@settings(max_examples=examples(40))
@given(st.lists(st.integers(0, 13 * 20), max_size=8), st.integers(0, 2**32 - 1),
       st.lists(st.tuples(st.integers(0, 13 * 20 - 1), st.integers(0, 255)), max_size=6))
def test_split_anywhere_gives_the_same_frames_and_counts(cuts, seed, damage):
    buf = bytearray(encode(frames(20)))
    for pos, val in damage:
        buf[pos] = val
    whole = PhotodiodeParser()
    a = whole.feed(bytes(buf))
    a2 = whole.flush()
    split = PhotodiodeParser()
    got = []
    edges = [0, *sorted(cuts), len(buf)]
    for lo, hi in itertools.pairwise(edges):
        got.append(split.feed(bytes(buf[lo:hi])))
    got.append(split.flush())
    off = np.concatenate([g.offset for g in got])
    assert off.tolist() == np.concatenate([a.offset, a2.offset]).tolist()
    assert split.stats.as_dict() == whole.stats.as_dict()


def test_resync_after_garbage_and_damage_is_counted():
    rows = frames(10)
    good = [encode_sensor_frame(*r) for r in rows]
    bad_crc = bytearray(good[3])
    bad_crc[7] ^= 0x40
    bad_hdr = bytearray(good[6])
    bad_hdr[2] = 0x15  # kind 5 does not exist
    stream = (b"\x00\xc3junk" + b"".join(good[:3]) + bytes(bad_crc) + b"".join(good[4:6])
              + bytes(bad_hdr) + b"".join(good[7:9]))  # frame 9 lost entirely
    p = PhotodiodeParser()
    f = p.feed(stream + good[9][:5])  # the last frame cut short
    assert f.seq.tolist() == [r[1] for r in rows[:3] + rows[4:6] + rows[7:9]]
    assert p.stats.extra["bad_crc"] == 1 and p.stats.extra["bad_header"] == 1
    assert p.stats.frames_lost == 2  # frames 3 and 6, from the sequence gaps
    assert p.buffered == 5
    assert len(p.flush()) == 0 and p.stats.extra["truncated"] == 1
    assert p.stats.resyncs == 4 and p.stats.frames_bad == 3


# --------------------------------------------------------------------------- the source
def test_source_over_loop_url_unwraps_time_and_sequence():
    port = serial.serial_for_url("loop://", timeout=0.02)
    t = [2**32 - 3000, 2**32 - 1000, 500, 2500]  # the µs counter wraps
    port.write(b"".join(encode_sensor_frame(BEAT, (65534 + i) % 65536, v, 7)
                        for i, v in enumerate(t)))
    src = PhotodiodeSource("loop://", port=port, timeout_s=0.3)
    ev = src.read(timeout_s=0.5)
    assert ev.seq.tolist() == [65534, 65535, 65536, 65537]
    assert np.diff(ev.device_ns).tolist() == [2_000_000, 1_500_000, 2_000_000]
    assert (ev.recv_ns > 0).all() and ev.level.tolist() == [7] * 4
    with pytest.raises(DisconnectedError, match="no data from the photodiode sensor"):
        while True:
            src.read(timeout_s=0.05)


def test_a_missing_port_names_it():
    with pytest.raises(PortError, match="/dev/ttyNOPE3: no such serial port"):
        PhotodiodeSource("/dev/ttyNOPE3")
    with pytest.raises(PortError, match="cannot open the photodiode sensor"):
        PhotodiodeSource("socket://127.0.0.1:1")


# --------------------------------------------------------------------------- the clock fit
@settings(max_examples=examples(30))
@given(st.floats(-300, 300), st.integers(-10**12, 10**12), st.integers(0, 2**31))
def test_clock_fit_recovers_offset_and_drift(drift_ppm, offset_ns, seed):
    rng = np.random.default_rng(seed)
    host_true = np.sort(rng.integers(0, 5 * 10**9, 500)) + 10**12
    dev = ((host_true - 10**12) * (1 + drift_ppm * 1e-6)).astype(np.int64) + offset_ns
    arrival = host_true + 50_000 + rng.exponential(2e6, 500).astype(np.int64)
    clock = fit_board_clock(dev, arrival)
    assert clock.drift_ppm == pytest.approx(drift_ppm, abs=30)  # 150 µs over 5 s
    err = clock.to_host(dev) - host_true
    assert np.abs(err - 50_000).max() < 150_000  # late by the link's minimum delay only


# --------------------------------------------------------------------------- pairing
def synthetic_board(rng, *, n, lag_ms, jitter_ms, drift_ppm, p_missing, n_spurious,
                    period_ms=200.0):
    """Flash times, and what a board would send for them: (kind, device ns, arrival ns)."""
    t0 = 7 * 10**12
    flashes = t0 + (np.arange(n) * period_ms * MS).astype(np.int64) \
        + rng.integers(0, 5 * MS, n)
    hit = rng.random(n) >= p_missing
    cross = flashes + round(lag_ms * MS) + np.round(rng.normal(0, jitter_ms * MS, n)).astype(
        np.int64)
    cross = cross[hit]
    span = int(flashes[-1] - flashes[0]) + 300 * MS
    spur = flashes[0] + rng.integers(0, span, n_spurious)
    beats = np.arange(flashes[0] - 500 * MS, flashes[-1] + 300 * MS, 10 * MS)
    host = np.concatenate([beats, cross, spur])
    kind = np.concatenate([np.zeros(beats.size, int), np.ones(cross.size + spur.size, int)])
    dev = ((host - t0) * (1 + drift_ppm * 1e-6)).astype(np.int64) + 123_456_789
    arrival = host + 40_000 + rng.exponential(1e6, host.size).astype(np.int64)
    return flashes, hit, kind, dev, arrival


@settings(max_examples=examples(40))
@given(lag_ms=st.floats(6, 150), jitter_ms=st.floats(0, 1.5), drift_ppm=st.floats(-200, 200),
       p_missing=st.floats(0, 0.3), n_spurious=st.integers(0, 8), seed=st.integers(0, 2**31))
def test_pairing_recovers_a_known_lag(lag_ms, jitter_ms, drift_ppm, p_missing, n_spurious,
                                      seed):
    rng = np.random.default_rng(seed)
    n = 40
    flashes, hit, kind, dev, arrival = synthetic_board(
        rng, n=n, lag_ms=lag_ms, jitter_ms=jitter_ms, drift_ppm=drift_ppm,
        p_missing=p_missing, n_spurious=n_spurious)
    if hit.sum() < 10:
        return
    clock = fit_board_clock(dev, arrival)
    host = clock.to_host(dev)
    p = pair_flashes(flashes, host[kind == RISING], max_lag_ns=190 * MS)
    s = lag_stats(p.lags_ns)
    assert s["median_ms"] == pytest.approx(lag_ms, abs=0.3 + jitter_ms * 0.5)
    # Every flash whose crossing was sent is paired; a spurious crossing can take the place
    # of a missing one only within the tolerance of the typical lag.
    assert p.n_matched >= hit.sum()
    assert p.n_matched <= hit.sum() + n_spurious
    assert p.spurious_crossings == p.n_crossings - p.n_matched
    assert p.unmatched_flashes == n - p.n_matched
    assert p.pairing_rate == p.n_matched / n


def test_pairing_counts_exactly_on_a_scripted_case():
    f = np.array([0, 100, 200, 300], dtype=np.int64) * MS
    c = np.array([-5, 20, 55, 120, 170, 321], dtype=np.int64) * MS  # flash 2 missed
    p = pair_flashes(f, c, max_lag_ns=90 * MS)
    assert p.crossing_index.tolist() == [1, 3, -1, 5]
    assert p.lags_ns.tolist() == [20 * MS, 20 * MS, 21 * MS]
    assert (p.unmatched_flashes, p.spurious_crossings, p.pairing_rate) == (1, 3, 0.75)
    # A crossing 20 ms off the typical lag: kept by default (a frame late is real latency),
    # dropped with a tolerance below that.
    c2 = np.sort(np.r_[c, 240 * MS])
    assert pair_flashes(f, c2, max_lag_ns=90 * MS).crossing_index.tolist() == [1, 3, 5, 6]
    strict = pair_flashes(f, c2, max_lag_ns=90 * MS, tolerance_ns=5 * MS)
    assert strict.crossing_index.tolist() == [1, 3, -1, 6] and strict.spurious_crossings == 4
    none = pair_flashes(f, np.array([], dtype=np.int64), max_lag_ns=90 * MS)
    assert none.n_matched == 0 and lag_stats(none.lags_ns)["median_ms"] is None


def test_lag_stats_values():
    s = lag_stats(np.array([10, 20, 30, 40, np.nan]) * MS)
    assert s == {"n": 4, "median_ms": 25.0, "p95_ms": pytest.approx(38.5), "mean_ms": 25.0,
                 "sd_ms": pytest.approx(math.sqrt(500 / 3)), "iqr_ms": 15.0,
                 "min_ms": 10.0, "max_ms": 40.0}


# --------------------------------------------------------------------------- the result
def _doc():
    f = np.array([0, 100, 200], dtype=np.int64) * MS
    p = pair_flashes(f, f + 20 * MS, max_lag_ns=50 * MS)
    clock = fit_board_clock(np.array([0, 10**9]), np.array([5, 10**9 + 5]))
    return photodiode_result(p, clock, falling=p, meta={"sensor": "loop://"})


def test_result_round_trips_through_the_loader(tmp_path):
    doc = _doc()
    assert doc["format"] == RESULT_FORMAT and doc["n"] == 3 and doc["pairing_rate"] == 1.0
    assert doc["lags_ms"] == [20.0, 20.0, 20.0] and doc["falling"]["median_ms"] == 20.0
    path = tmp_path / "photodiode.json"
    path.write_text(json.dumps(doc))
    assert load_photodiode_result(path) == doc


@pytest.mark.parametrize(("edit", "field"), [
    ({"format": "x"}, "format"), ({"version": 9}, "version"), ({"median_ms": -1}, "median_ms"),
    ({"p95_ms": float("nan")}, "p95_ms"), ({"p95_ms": 1.0}, "p95_ms"),
    ({"iqr_ms": "a"}, "iqr_ms"), ({"n": 0}, "n"), ({"n": 4}, "n"),
    ({"n_flashes": True}, "n_flashes"), ({"pairing_rate": 0}, "pairing_rate"),
])
def test_loader_names_the_file_and_field(tmp_path, edit, field):
    path = tmp_path / "pd.json"
    path.write_text(json.dumps({**_doc(), **edit}))
    with pytest.raises(TrackerInputError) as e:
        load_photodiode_result(path)
    msg = str(e.value)
    assert str(path) in msg and f"'{field}'" in msg and "calibrate photodiode" in msg
    assert "\n" not in msg


def test_loader_on_missing_and_non_json_files(tmp_path):
    with pytest.raises(FileNotFoundError, match="no such photodiode result"):
        load_photodiode_result(tmp_path / "nope.json")
    (tmp_path / "bad.json").write_text("{")
    with pytest.raises(TrackerInputError, match="not JSON"):
        load_photodiode_result(tmp_path / "bad.json")


# --------------------------------------------------------------------------- the emulated board
class _Clock:
    def __init__(self):
        self.t = 1_000_000_000

    def __call__(self):
        self.t += 50_000  # each reading of the clock advances it 50 µs
        return self.t


class _Port:
    def __init__(self):
        self.data = b""

    def write(self, b):
        self.data += b
        return len(b)


class _Screen:
    """Lit from 100 ms to 200 ms of the clock's time."""

    def __init__(self, clock):
        self.clock = clock

    def mean(self):
        return 255.0 if 1_100_000_000 <= self.clock.t < 1_200_000_000 else 0.0


def test_emulated_board_stamps_crossings_with_the_lag_and_beats():
    clock, port = _Clock(), _Port()
    emu = SensorEmulator(port, _Screen(clock), lag_ms=20, duration_s=0.4, clock=clock,
                         sleep=lambda s: None)
    st_ = emu.run()
    f = PhotodiodeParser().feed(port.data)
    assert st_.crossings_sent == 2 and f.kind[f.kind != BEAT].tolist() == [RISING, FALLING]
    t_cross = f.device_ticks[f.kind != BEAT] * 1000
    # Seen within a poll (150 µs of clock) of 100 and 200 ms, plus the 20 ms lag.
    assert np.abs(t_cross - np.array([120, 220]) * MS).max() <= 200_000
    beats = f.device_ticks[f.kind == BEAT]
    assert 38 <= beats.size <= 42 and np.abs(np.diff(beats) - 10_000).max() <= 200
    assert f.seq.tolist() == list(range(len(f)))
    assert FALLING in f.kind.tolist()
