"""The interval pipeline: tracker eye track -> delay line -> JIT simulator, as a presenter."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from latency_lab.pipeline import EyeTrack, SimulatedDisplay, frame_strip, interval_timelines
from protocols import IntervalInfo

URL = "synthetic://sway?amplitude_m=0.15&freq_hz=0.5&rate_hz=5000&duration_s=8"


@pytest.fixture(scope="module")
def track():
    return EyeTrack.from_source(URL)


def test_eye_track_comes_through_the_arm(track):
    assert len(track) == 40000 and track.rate_hz == 5000
    assert np.all(np.diff(track.t_ns) == 200_000)
    # the sway is lateral, ±0.15 m, and the eyes an IPD apart
    assert 0.14 < track.left_m[:, 0].max() + 0.0315 < 0.16
    ipd = np.linalg.norm(track.right_m - track.left_m, axis=1)
    assert np.allclose(ipd, ipd[0], atol=1e-3)


def test_delayed_timeline_is_the_track_shifted_by_the_latency(track):
    lat = 15_000_000
    delayed, truth, _idx = interval_timelines(track, 1000, 5000, lat, pre=80)
    assert delayed.t_ns[0] == 0 and np.array_equal(delayed.t_ns, truth.t_ns)
    # each delayed pose is the newest sample at or before t - L, exactly
    want = delayed.t_ns - lat
    assert np.array_equal(delayed.sample_t_ns, want)
    src = np.searchsorted(track.t_ns - track.t_ns[1000], want)
    assert np.array_equal(delayed.left_m, track.left_m[src])
    with pytest.raises(ValueError, match="pre-roll"):
        interval_timelines(track, 1000, 100, lat, pre=10)


def _info(latency_ms, tmp_path, interval=1, duration=1.0):
    return IntervalInfo(1, "main", interval, latency_ms, duration, 0.5,
                        f"traces/trial-0001_int-{interval}.trace.csv", tmp_path)


def test_presenter_measures_latency_and_swim_that_grow_with_the_latency(track, tmp_path):
    d = SimulatedDisplay(track, seed=3, save_traces=True)
    res = {lat: d.present_interval(_info(lat, tmp_path)) for lat in (0.0, 10.0, 40.0)}
    base = res[0.0].measured_latency_ms
    assert 0.2 <= base <= 0.5  # the host loop's 200 us delay plus up to one 5 kHz period
    for lat in (10.0, 40.0):
        assert res[lat].measured_latency_ms == pytest.approx(lat + base, abs=0.05)
    assert res[0.0].swim_rms_px < res[10.0].swim_rms_px < res[40.0].swim_rms_px
    assert res[0.0].extra["frames"] == 59  # whole frames of 16.68 ms in 0.9998 s of poses
    from tracker import read_trace

    tr = read_trace(Path(tmp_path) / res[40.0].trace_path)
    assert tr.complete and len(tr.samples) == 5000


def test_presenter_refuses_intervals_longer_than_the_track(track, tmp_path):
    d = SimulatedDisplay(track)
    with pytest.raises(ValueError, match="too short"):
        d.present_interval(_info(0.0, tmp_path, duration=20.0))


def test_frame_strip_shows_error_growing_with_latency(track, tmp_path):
    r = frame_strip(track, [0.0, 20.0, 40.0], tmp_path / "strip.png")
    assert (tmp_path / "strip.png").read_bytes()[:4] == b"\x89PNG"
    assert (tmp_path / "strip.svg").read_text().lstrip().startswith("<?xml")  # and as SVG
    assert r["rmse"][0] < 1.0 < r["rmse"][1] < r["rmse"][2]
    assert r["swim_px"][0] < r["swim_px"][1] < r["swim_px"][2]


def test_text_frames_are_centred_and_wrapped():
    from latency_lab.live import text_frame

    f = text_frame("Interval 1", 640, 480)
    assert f.shape == (480, 640) and f.dtype == np.uint8
    bright = np.argwhere(f > 128)
    assert bright.size
    assert abs(bright[:, 1].mean() - 320) < 40 and abs(bright[:, 0].mean() - 240) < 40
    long = text_frame("word " * 80, 320, 240, size=14)
    rows = np.flatnonzero((long > 128).any(axis=1))
    assert rows.max() - rows.min() > 40  # wrapped onto several lines, inside the frame
    assert not (long[:, :8] > 128).any() and not (long[:, -8:] > 128).any()


def test_observer_specs():
    from latency_lab.commands.session import parse_observer
    from latency_lab.errors import CLIError
    from protocols import KeyboardObserver, QueueKeySource, SimulatedObserver

    obs, waits = parse_observer("simulated:threshold=12,slope=2,lapse=0,seed=5")
    assert isinstance(obs, SimulatedObserver) and not waits
    assert obs.threshold_ms == 12.0 and obs.slope == 2.0
    kb, waits = parse_observer("keyboard", keys=QueueKeySource())
    assert isinstance(kb, KeyboardObserver) and waits
    for bad, msg in (("simulated:threshold=x", "not a number"), ("keyboard:x", "no parameters"),
                     ("telepathy", "choose keyboard")):
        with pytest.raises(CLIError, match=msg):
            parse_observer(bad)


def test_the_example_study_config_loads():
    from pathlib import Path

    from protocols import load_study

    st = load_study(Path(__file__).parents[1] / "examples" / "quick-study.toml")
    assert st.reversals_used == 4 and [c.start_ms for c in st.staircases] == [40.0, 0.0]
    assert st.trial.interval_s == 0.5 and not st.trial.cue
