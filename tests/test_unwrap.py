"""Unwrapping of wrapping counters, sequence numbers and device timestamps."""

from __future__ import annotations

import numpy as np
from hypothesis import given, settings
from hypothesis import strategies as st

from tracker.unwrap import CounterUnwrapper, SequenceUnwrapper, TimestampUnwrapper, unwrap_nearest


@given(
    bits=st.sampled_from([14, 16, 32]),
    start=st.integers(-(2**40), 2**40),
    steps=st.lists(st.integers(-(2**13) + 1, 2**13 - 1), min_size=1, max_size=300),
    split=st.integers(0, 300),
)
def test_counter_unwrap_recovers_true_counts_across_batches(bits, start, steps, split):
    true = start + np.cumsum([0, *steps])
    raw = true % (1 << bits)
    u = CounterUnwrapper(bits, reference=[start])
    k = min(split, len(raw))
    out = np.concatenate([u(raw[:k, None]), u(raw[k:, None])])[:, 0]
    np.testing.assert_array_equal(out, true)


def test_counter_unwrap_through_many_wraps_of_14_bit_field():
    # A joint spinning forwards 3.5 revolutions of a 16384-count encoder, then back.
    true = np.concatenate([np.arange(0, 57344, 1000), np.arange(57344, -20000, -900)])
    raw = true % 16384
    np.testing.assert_array_equal(unwrap_nearest(raw[:, None], 14, start=[0])[:, 0], true)


def test_unwrap_without_reference_starts_at_first_raw_value():
    out = unwrap_nearest(np.array([16380, 2, 10]), 14)
    np.testing.assert_array_equal(out, [16380, 16386, 16394])


@given(gaps=st.lists(st.integers(1, 70000), min_size=1, max_size=200), first=st.integers(0, 65535))
def test_sequence_unwrap_counts_lost_frames(gaps, first):
    true = first + np.cumsum([0, *gaps])
    u = SequenceUnwrapper(16)
    half = len(true) // 2
    out = np.concatenate([u(true[:half] % 65536), u(true[half:] % 65536)])
    # Gaps of 65536 or more alias; below that the sequence is exact.
    if max(gaps) < 65536:
        np.testing.assert_array_equal(out, true)
        assert u.lost == sum(g - 1 for g in gaps)


def test_hci_timestamp_unwrap_over_an_hours_long_session_with_dropouts():
    # 900 Hz ticks, 14 bits: wraps every 18.2 s. Three hours, sampled at 100 Hz, with two
    # dropouts longer than a wrap (40 s and 95 s). The host clock resolves the lost wraps.
    rng = np.random.default_rng(3)
    t_ticks = np.arange(0, 3 * 3600 * 900, 9, dtype=np.int64)
    keep = ~(((t_ticks > 900 * 1000) & (t_ticks < 900 * 1040))
             | ((t_ticks > 900 * 5000) & (t_ticks < 900 * 5095)))
    t_ticks = t_ticks[keep]
    host = t_ticks * 1_000_000_000 // 900 + 5_000_000_000 + rng.integers(0, 3_000_000, t_ticks.size)
    u = TimestampUnwrapper(14, 900)
    parts = np.array_split(np.arange(t_ticks.size), 37)
    ticks = np.concatenate([u(t_ticks[p] % 16384, host[p])[0] for p in parts])
    np.testing.assert_array_equal(ticks - ticks[0], t_ticks - t_ticks[0])


def test_timestamp_without_host_clock_cannot_see_whole_wraps():
    u = TimestampUnwrapper(14, 900)
    ticks, _ = u(np.array([100, 200, 250 + 16384 * 2]) % 16384)
    assert ticks[-1] - ticks[0] == 150  # two whole wraps are invisible without the host clock


@settings(max_examples=50)
@given(ticks=st.integers(0, 2**41))  # 2**41 ticks at 900 Hz is 77 years
def test_ticks_to_ns_exact_for_900_hz(ticks):
    u = TimestampUnwrapper(14, 900)
    assert int(u.ticks_to_ns(np.array([ticks]))[0]) == ticks * 10**9 // 900


def test_stream_microsecond_timestamp_wraps_after_71_minutes():
    t_us = np.arange(0, 5 * 3600 * 10**6, 10**6 // 5, dtype=np.int64)  # 5 h at 5 Hz
    host = t_us * 1000
    u = TimestampUnwrapper(32, 1_000_000)
    _, ns = u(t_us % (1 << 32), host)
    np.testing.assert_array_equal(ns, t_us * 1000)
