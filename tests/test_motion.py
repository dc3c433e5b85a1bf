"""Synthetic motion models: realistic speeds, exact repeatability, long sessions."""

from __future__ import annotations

import numpy as np
import pytest

from tracker import MinJerk, RandomSway, Still, Sway


def _speed(model, seconds=20.0, rate=1000):
    t = np.arange(0, int(seconds * rate), dtype=np.int64) * (10**9 // rate)
    c, r = model.head(t)
    v = np.gradient(c[:, 0], 1 / rate)
    yaw = np.unwrap(np.arctan2(-r[:, 2], r[:, 0]))
    w = np.degrees(np.gradient(yaw, 1 / rate))
    return np.abs(v).max(), np.abs(w).max(), c


@pytest.mark.parametrize("model", [Sway(), MinJerk(), RandomSway(seed=3)])
def test_speeds_are_those_of_real_head_sway(model):
    vmax, wmax, c = _speed(model)
    assert 0.1 <= vmax <= 0.6  # m/s lateral
    assert 10 <= wmax <= 90  # deg/s: "tens of degrees per second"
    assert np.abs(c[:, 0]).max() <= 0.3


def test_sway_peak_speed_matches_formula():
    m = Sway(amplitude_m=0.15, freq_hz=0.5)
    vmax, _, _ = _speed(m, seconds=4, rate=5000)
    assert vmax == pytest.approx(m.peak_speed_mps, rel=1e-3)


def test_minjerk_reaches_endpoints_and_rests():
    m = MinJerk(amplitude_m=0.1, move_s=1.0, dwell_s=0.5)
    t = np.array([0, 10**9, 1_200_000_000, 1_500_000_000, 2_500_000_000], dtype=np.int64)
    x = m.lateral(t)
    np.testing.assert_allclose(x, [-0.1, 0.1, 0.1, 0.1, -0.1], atol=1e-12)
    assert m.peak_speed_mps == pytest.approx(0.375)


def test_random_sway_is_seeded_and_chunk_independent():
    t = np.arange(0, 10_000, dtype=np.int64) * 200_000
    a = RandomSway(seed=5).lateral(t)
    b = np.concatenate([RandomSway(seed=5).lateral(t[:3333]), RandomSway(seed=5).lateral(t[3333:])])
    np.testing.assert_array_equal(a, b)
    assert not np.allclose(a, RandomSway(seed=6).lateral(t))
    rms = np.sqrt(np.mean(RandomSway(seed=5, amplitude_m=0.2).lateral(
        np.arange(0, 600_000, dtype=np.int64) * 1_000_000) ** 2))
    assert rms == pytest.approx(0.2 / np.sqrt(2), rel=0.15)


def test_phase_stays_accurate_hours_into_a_session():
    m = Sway(freq_hz=0.5)
    hours = np.int64(7 * 3600) * 10**9
    # Period 2 s: seven hours later the sway is where it was at t = 0.5 s.
    np.testing.assert_allclose(m.lateral(np.array([hours + 500_000_000])), [0.15], atol=1e-12)


def test_still_and_fixation_geometry():
    c, r = Still().head(np.arange(3, dtype=np.int64))
    np.testing.assert_array_equal(c, [[0, 0, 0.6]] * 3)
    np.testing.assert_array_equal(r, [[1, 0, 0]] * 3)
    c, r = Sway(phase_deg=90).head(np.array([0], dtype=np.int64))
    # Head at x = 0.15 turns to face the origin: right axis ⟂ (x, 0, z).
    assert abs(np.dot(r[0], c[0] * [1, 0, 1])) < 1e-12
    assert r[0, 2] < 0


@pytest.mark.parametrize(("cls", "kw", "field"), [
    (Sway, {"freq_hz": 0}, "freq_hz"), (Sway, {"amplitude_m": -1}, "amplitude_m"),
    (MinJerk, {"move_s": 0}, "move_s"), (RandomSway, {"band_lo_hz": 2.0}, "band_lo_hz"),
    (Still, {"centre_z_m": 0.0}, "centre_z_m"), (Sway, {"centre_x_m": float("nan")}, "centre_x_m"),
])
def test_bad_parameters_name_the_field(cls, kw, field):
    with pytest.raises(ValueError, match=field):
        cls(**kw)
