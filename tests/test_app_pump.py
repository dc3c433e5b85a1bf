"""The session's pose pump and tracker reader, without threads: samples fed by hand, a fake clock.

The pump is fed the batches a live source would deliver; every time it sees comes from the
test (:class:`FakeClock`), so each expected pose is exact: the delay line gives, at time t,
the newest sample at or before t - L (the tracker's DelayLine contract).
"""

from __future__ import annotations

import numpy as np
import pytest

from latency_lab.live import TrackerReader, source_url
from latency_lab.pump import PosePump
from tracker import DisconnectedError, Samples, open_source

RATE_HZ = 1000
PERIOD_NS = 1_000_000_000 // RATE_HZ


class FakeClock:
    """Host nanoseconds that move only when the test says."""

    def __init__(self, t_ns: int = 0):
        self.t_ns = t_ns
        self.slept: list[float] = []

    def __call__(self) -> int:
        return self.t_ns

    def sleep(self, seconds: float) -> None:
        self.slept.append(seconds)
        self.t_ns += round(seconds * 1e9)


@pytest.fixture(scope="module")
def recorded():
    """Two seconds of synthetic sway at 1 kHz, and the rig whose counts they hold."""
    src = open_source(f"synthetic://sway?amplitude_m=0.15&freq_hz=0.5&rate_hz={RATE_HZ}"
                      "&duration_s=2")
    return src.read_all(), src.rig


def _on_host_clock(s: Samples, t0_ns: int) -> Samples:
    """``s`` as a serial source delivers it: stamped on the host clock from ``t0_ns``."""
    t = np.asarray(s.t_ns, np.int64) - int(s.t_ns[0]) + t0_ns
    return Samples(t, t, t, np.asarray(s.seq), np.asarray(s.counts))


def _started(recorded, t0_ns: int = 1_000_000_000):
    """A pump feeding its delay line, a fake clock, and the samples on the host clock."""
    samples, rig = recorded
    pump = PosePump(rig)
    pump.begin()
    return pump, FakeClock(), _on_host_clock(samples, t0_ns), rig


def _feed(pump: PosePump, clock: FakeClock, s: Samples, batch: int = 20) -> None:
    """Deliver ``s`` in batches, each read when its last sample is due."""
    for i in range(0, len(s), batch):
        part = s[np.arange(i, min(i + batch, len(s)))]
        clock.t_ns = int(part.t_ns[-1])
        pump.feed(part, clock(), clock())


def test_delayed_poses_are_the_samples_latency_earlier(recorded):
    pump, clock, s, rig = _started(recorded, 5_000_000_000)
    lat = 15_000_000
    pump.set_latency(lat, now_ns=int(s.t_ns[0]) - 1)
    _feed(pump, clock, s)
    tl = pump.buffer.timeline()
    left, right, _ = rig.eyes_from_counts(s.counts)
    # Every pose from one latency after the first sample on: the sample exactly L before.
    assert tl.t_ns[0] == s.t_ns[0] + lat
    np.testing.assert_array_equal(tl.sample_t_ns, tl.t_ns - lat)
    src = np.searchsorted(s.t_ns, tl.sample_t_ns)
    np.testing.assert_array_equal(tl.left_m, left[src])
    np.testing.assert_array_equal(tl.right_m, right[src])
    assert pump.last_t_ns == s.t_ns[-1] and pump.last_rx_ns == clock()


def test_a_source_on_its_own_time_base_is_shifted_once_by_its_first_arrival(recorded):
    samples, rig = recorded
    pump = PosePump(rig)
    pump.begin()
    arrival = 7_000_000_000  # the first batch arrives at host time 7 s; its stamps start at 0
    first = samples[np.arange(10)]
    pump.feed(first, arrival, arrival)
    offset = arrival - int(first.t_ns[-1])
    later = samples[np.arange(10, 30)]
    pump.feed(later, arrival + 50_000_000, arrival + 50_000_000)  # a late read: same shift
    np.testing.assert_array_equal(pump.buffer.timeline().t_ns,
                                  np.asarray(samples.t_ns[:30]) + offset)


def test_before_begin_only_the_arrival_is_kept(recorded):
    samples, rig = recorded
    pump = PosePump(rig)
    s = _on_host_clock(samples[np.arange(50)], 1_000_000_000)
    assert pump.last_rx_ns == 0
    pump.feed(s, int(s.t_ns[-1]), int(s.t_ns[-1]) + 5)
    assert len(pump.buffer) == 0 and pump.last_rx_ns == s.t_ns[-1] + 5
    assert pump.last_t_ns == s.t_ns[-1]


def test_the_trace_capture_keeps_the_interval_from_its_onset(recorded):
    pump, clock, s, rig = _started(recorded)
    onset = int(s.t_ns[300]) + 1  # the interval starts between two samples
    pump.start_capture(onset)
    _feed(pump, clock, s[np.arange(250, 800)])  # from before the onset (the ISI) on
    cap = pump.stop_capture()
    assert cap is not None and pump.stop_capture() is None
    np.testing.assert_array_equal(cap.samples.t_ns, s.t_ns[301:800])
    np.testing.assert_array_equal(cap.samples.counts, s.counts[301:800])
    np.testing.assert_array_equal(cap.samples.seq, s.seq[301:800])
    left, right, _ = rig.eyes_from_counts(s.counts[301:800])
    np.testing.assert_array_equal(cap.left_m, left)
    np.testing.assert_array_equal(cap.right_m, right)


def test_a_dropout_then_a_reconnect_that_repeats_samples(recorded):
    pump, clock, s, _ = _started(recorded)
    pump.start_capture(int(s.t_ns[0]))
    _feed(pump, clock, s[np.arange(0, 500)])
    # The device goes silent: the silence grows with the clock, nothing else changes.
    last_rx = pump.last_rx_ns
    clock.t_ns += 400_000_000
    assert pump.silent_ns(clock()) == 400_000_000 > 300_000_000  # the presenter's dropout
    assert pump.last_rx_ns == last_rx
    # The source reconnects and resends from before the gap (samples 480..): the repeats are
    # dropped, the new samples taken, and the silence ends.
    _feed(pump, clock, s[np.arange(480, 1000)])
    assert pump.silent_ns(clock()) == 0
    cap = pump.stop_capture()
    assert cap is not None
    np.testing.assert_array_equal(cap.samples.t_ns, s.t_ns[:1000])  # none lost, none twice
    tl = pump.buffer.timeline()
    assert np.all(np.diff(tl.t_ns) > 0)


def test_latency_changes_apply_after_the_newest_sample(recorded):
    pump, clock, s, _ = _started(recorded)
    _feed(pump, clock, s[np.arange(0, 200)])
    pump.set_latency(20 * PERIOD_NS, now_ns=clock() - 10 * PERIOD_NS)  # now is in the past
    _feed(pump, clock, s[np.arange(200, 400)])
    tl = pump.buffer.timeline()
    after = tl.t_ns > s.t_ns[199]
    np.testing.assert_array_equal(tl.sample_t_ns[after], tl.t_ns[after] - 20 * PERIOD_NS)
    np.testing.assert_array_equal(tl.sample_t_ns[~after], tl.t_ns[~after])


class FakeSource:
    """Delivers the given batches, then raises ``error`` (or ends)."""

    def __init__(self, batches, error=None):
        self.batches = list(batches)
        self.error = error
        self.exhausted = False
        self.closed = False

    def read(self, max_samples=None, timeout_s=None):
        if self.batches:
            return self.batches.pop(0)
        if self.error is not None:
            raise self.error
        self.exhausted = True
        return Samples.empty(5)

    def close(self):
        self.closed = True


def test_the_reader_stamps_batches_on_arrival_and_stops_when_the_source_gives_up(recorded):
    samples, _ = recorded
    clock = FakeClock(1_000)
    parts = [samples[np.arange(0, 10)], samples[np.arange(10, 20)]]
    gone = DisconnectedError("serial:///dev/x: reconnect failed within 10 s")
    reader = TrackerReader(FakeSource(parts, gone), clock=clock, sleep=clock.sleep,
                           batch_s=0.004)
    assert reader.read_once() and reader.read_once()
    assert not reader.read_once() and reader.error is gone
    got = list(reader.batches())
    assert [len(b) for b, _ in got] == [10, 10]
    assert [t for _, t in got] == [1_000 + 4_000_000, 1_000 + 8_000_000]  # after each wait
    assert clock.slept == [0.004] * 3 and list(reader.batches()) == []
    reader.close()
    assert reader.source.closed


def test_the_reader_ends_with_its_source(recorded):
    samples, _ = recorded
    clock = FakeClock()
    reader = TrackerReader(FakeSource([samples[np.arange(5)]]), clock=clock, sleep=clock.sleep)
    assert reader.read_once()
    assert not reader.read_once() and reader.error is None


def test_serial_sources_reconnect_for_as_long_as_the_session_waits():
    assert (source_url("serial:///dev/ttyUSB0?protocol=stream", 10)
            == "serial:///dev/ttyUSB0?protocol=stream&reconnect_s=10")
    assert source_url("loop://?protocol=hci", 2.5) == "loop://?protocol=hci&reconnect_s=2.5"
    given = "serial:///dev/ttyUSB0?protocol=stream&reconnect_s=1"
    assert source_url(given, 10) == given
    for url in ("synthetic://sway?rate_hz=5000", "replay:///tmp/a.trace.csv"):
        assert source_url(url, 10) == url
