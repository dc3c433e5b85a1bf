"""The delay line: exact integer-nanosecond latency injection."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st

from tracker import DelayLine


def _brute_hold(t, q, lat):
    """Index of the newest sample at or before q - lat, or -1 (by a plain loop)."""
    out = []
    for qi, li in zip(q.tolist(), np.broadcast_to(lat, q.shape).tolist(), strict=True):
        idx = -1
        for k, tk in enumerate(t.tolist()):
            if tk <= qi - li:
                idx = k
        out.append(idx)
    return np.array(out)


@given(
    base=st.integers(0, 2**62 - 2**40),
    dts=st.lists(st.integers(1, 10**7), min_size=1, max_size=60),
    lat=st.integers(0, 5 * 10**7),
    qoffs=st.lists(st.integers(0, 10**8), min_size=1, max_size=40),
)
def test_hold_is_exact_newest_sample_at_or_before_t_minus_L(base, dts, lat, qoffs):
    t = base + np.cumsum([0, *dts]).astype(np.int64)
    pose = np.arange(t.size, dtype=np.float64)[:, None] * np.array([[1.0, -2.0]])
    dl = DelayLine(2, lat, max_latency_ns=10**8)
    dl.push(t, pose)
    q = base + np.sort(np.array(qoffs, dtype=np.int64))
    d = dl.query(q)
    ref = _brute_hold(t, q, lat)
    np.testing.assert_array_equal(d.valid, ref >= 0)
    np.testing.assert_array_equal(d.sample_t_ns, np.where(ref >= 0, t[np.maximum(ref, 0)], -1))
    np.testing.assert_array_equal(d.pose[ref >= 0], pose[ref[ref >= 0]])
    np.testing.assert_array_equal(d.latency_ns, np.full(q.size, lat))
    # The true pose is the newest sample at the query time itself.
    ref0 = _brute_hold(t, q, 0)
    np.testing.assert_array_equal(d.true_t_ns, np.where(ref0 >= 0, t[np.maximum(ref0, 0)], -1))


def test_linear_interpolates_between_brackets_and_never_extrapolates():
    t = np.array([0, 1000, 3000], dtype=np.int64)
    pose = np.array([[0.0], [10.0], [30.0]])
    dl = DelayLine(1, 500, mode="linear")
    dl.push(t, pose)
    d = dl.query(np.array([1500, 2500, 3000, 9000], dtype=np.int64))
    np.testing.assert_allclose(d.pose[:, 0], [10.0, 20.0, 25.0, 30.0])


def test_latency_steps_per_interval_apply_from_their_time():
    t = np.arange(0, 100_000_000, 200_000, dtype=np.int64)  # 5 kHz for 0.1 s
    dl = DelayLine(1, 0, max_latency_ns=50_000_000)
    dl.push(t, t[:, None].astype(np.float64))
    dl.set_latency(15_000_000, from_t_ns=40_000_000)
    dl.set_latency(7_500_000, from_t_ns=70_000_000)
    q = np.array([30_000_000, 40_000_000, 69_999_999, 70_000_000], dtype=np.int64)
    d = dl.query(q)
    np.testing.assert_array_equal(d.latency_ns, [0, 15_000_000, 15_000_000, 7_500_000])
    np.testing.assert_array_equal(d.sample_t_ns, [30_000_000, 25_000_000, 54_800_000, 62_400_000])


def test_set_latency_without_time_applies_to_the_next_query():
    dl = DelayLine(1, 0)
    dl.push(np.array([0, 10, 20], dtype=np.int64), np.zeros((3, 1)))
    assert dl.query(15).latency_ns[0] == 0
    dl.set_latency(10)
    # A repeat query at the same instant still sees the old latency; the next one the new.
    assert dl.query(15).latency_ns[0] == 0
    d = dl.query(16)
    assert d.latency_ns[0] == 10 and d.sample_t_ns[0] == 0


def test_jitter_is_seeded_and_bounded():
    t = np.arange(0, 10**9, 200_000, dtype=np.int64)

    def run(seed):
        dl = DelayLine(1, 15_000_000, jitter_ns=1_000_000, jitter="uniform",
                       rng=np.random.default_rng(seed))
        dl.push(t, np.zeros((t.size, 1)))
        return dl.query(np.arange(5 * 10**8, 6 * 10**8, 10**6, dtype=np.int64)).latency_ns

    a, b = run(4), run(4)
    np.testing.assert_array_equal(a, b)
    assert a.min() >= 14_000_000 and a.max() <= 16_000_000 and np.unique(a).size > 10


def test_log_records_true_and_delayed_pose():
    dl = DelayLine(1, 100, log=True)
    dl.push(np.array([0, 100, 200], dtype=np.int64), np.array([[0.0], [1.0], [2.0]]))
    dl.query(np.array([200], dtype=np.int64))
    dl.query(np.array([250], dtype=np.int64))
    log = dl.drain_log()
    assert log is not None and len(log) == 2
    np.testing.assert_array_equal(log.pose[:, 0], [1.0, 1.0])
    np.testing.assert_array_equal(log.true_pose[:, 0], [2.0, 2.0])
    assert dl.drain_log() is None


def test_memory_stays_bounded_over_hours_of_5khz_samples():
    dl = DelayLine(6, 15_000_000, max_latency_ns=100_000_000)
    chunk = 5000
    for k in range(0, 2 * 3600 * 5000, chunk * 97):  # sparse walk over two hours
        t = (np.arange(k, k + chunk, dtype=np.int64) * 200_000)
        dl.push(t, np.zeros((chunk, 6)))
        d = dl.query(t[-1:])
        assert d.sample_t_ns[0] == t[-1] - 15_000_000
    assert dl.n_held <= 2 * 5000 + 4096


@pytest.mark.parametrize(
    ("kwargs", "msg"),
    [({"latency_ns": -1}, "latency_ns"), ({"mode": "cubic"}, "mode"),
     ({"jitter_ns": 5}, "rng"), ({"latency_ns": 2 * 10**9}, "max_latency_ns")],
)
def test_bad_configuration_names_the_field(kwargs, msg):
    with pytest.raises(ValueError, match=msg):
        DelayLine(1, **kwargs)


def test_bad_input_is_rejected():
    dl = DelayLine(1)
    with pytest.raises(ValueError, match="no samples"):
        dl.query(0)
    dl.push(np.array([0, 5], dtype=np.int64), np.zeros((2, 1)))
    with pytest.raises(ValueError, match="increase"):
        dl.push(np.array([5], dtype=np.int64), np.zeros((1, 1)))
    with pytest.raises(ValueError, match="integer"):
        dl.query(np.array([1.5]))
    dl.query(3)
    with pytest.raises(ValueError, match="decrease"):
        dl.query(2)
    with pytest.raises(ValueError, match="finite"):
        dl.push(np.array([9], dtype=np.int64), np.array([[np.nan]]))
