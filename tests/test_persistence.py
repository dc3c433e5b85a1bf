"""renderer_sim.persistence: the display's temporal response after the kernel (issue 17).

The answers are known without the code: an impulse response gives the frame's own swim; a
steady motion seen on a sample-and-hold display lags by half a refresh on average and smears
by T/sqrt(12); a phosphor lags by its decay time; a strobe by half its flash."""

from __future__ import annotations

import csv
import json
import math
import subprocess
import sys

import numpy as np
import pytest
from hyp import examples
from hypothesis import example, given, settings
from hypothesis import strategies as st

from renderer_sim import JITRenderer, PoseTimeline, RenderConfig, synthetic_lightfield
from renderer_sim._errors import RendererInputError
from renderer_sim.persistence import DisplayResponse, parse_response, perceived
from tracker import TraceWriter, eye_positions, open_source

LF = synthetic_lightfield(n_views=32, height=256, width=256)
PITCH = LF.geometry.pixel_pitch_m


def _path(v_m_s: float, z: float = 0.45, t_end_s: float = 1.0) -> PoseTimeline:
    t = np.arange(0, int(t_end_s * 1e9), 200_000, dtype=np.int64)
    x = -0.05 + v_m_s * t / 1e9
    c = np.column_stack([x, np.zeros_like(x), np.full_like(x, z)])
    return PoseTimeline(t, c - [0.03, 0, 0], c + [0.03, 0, 0])


def _log(tl: PoseTimeline, stereo=None, frame: int = 20):
    cfg = RenderConfig(stereo=stereo)
    r = JITRenderer(LF, cfg)
    return r.render_frame(tl, frame, metrics_only=True).log, cfg


@pytest.mark.parametrize("stereo", [None, "line", "field"])
def test_an_impulse_response_is_the_frames_own_swim(stereo):
    t = np.arange(0, 10**9, 200_000, dtype=np.int64)
    x = 0.1 * np.sin(2 * np.pi * 0.8 * t / 1e9)
    c = np.column_stack([x, np.zeros_like(x), 0.45 + 0.02 * np.cos(t / 1e8)])
    tl = PoseTimeline(t, c - [0.03, 0, 0], c + [0.03, 0, 0])
    log, cfg = _log(tl, stereo)
    p = perceived(log, tl, cfg, PITCH, parse_response("impulse"))
    np.testing.assert_allclose(p.error_px, log.swim_px, rtol=1e-9, atol=1e-9)
    assert p.delay_ms == 0 and np.all(p.blur_px == 0)


def _screen_speed(v: float, z: float, cfg: RenderConfig) -> float:
    """d(drawn x)/dt of the reference point for an eye moving at v (z fixed), px/s: the
    drawn x is e_x (1 - z / (z - p_z)) + const."""
    pz = cfg.swim_depth_m
    return v * (1 - z / (z - pz)) / PITCH


@pytest.mark.parametrize("spec", ["hold", "strobe:0.25", "crt:1.5", "hold:0"])
def test_a_steady_motion_lags_by_the_responses_centroid(spec):
    v, z = 0.2, 0.45  # 20 cm/s, a steady sway segment
    tl = _path(v, z)
    log, cfg = _log(tl)
    base = perceived(log, tl, cfg, PITCH, parse_response("impulse")).error_px
    p = perceived(log, tl, cfg, PITCH, parse_response(spec))
    period_s = cfg.mode.frame_ns / 1e9
    speed = _screen_speed(v, z, cfg)
    lag_s, spread_s = {"hold": (period_s / 2, period_s / math.sqrt(12)),
                       "hold:0": (period_s / 2, period_s / math.sqrt(12)),
                       "strobe:0.25": (period_s / 8, period_s / 4 / math.sqrt(12)),
                       "crt:1.5": (1.5e-3, 1.5e-3)}[spec]
    # The eye moves on while the picture stays: the error falls behind by speed x lag.
    np.testing.assert_allclose(p.error_px, base - speed * lag_s, rtol=0, atol=2e-3 * abs(
        speed * lag_s) + 1e-9)
    assert p.delay_ms == pytest.approx(lag_s * 1e3, rel=2e-3)
    np.testing.assert_allclose(p.blur_px, abs(speed) * spread_s, rtol=5e-3)


def test_lcd_transitions_add_to_the_hold_and_a_measured_box_is_a_hold(tmp_path):
    tl = _path(0.2)
    log, cfg = _log(tl)
    hold = perceived(log, tl, cfg, PITCH, parse_response("hold"))
    lcd = perceived(log, tl, cfg, PITCH, parse_response("hold:4,6"))
    # A slow rise and a fall after the refresh move the light later: more lag, more blur.
    assert lcd.delay_ms > hold.delay_ms + 3 and np.all(lcd.blur_px > hold.blur_px)
    period_ms = cfg.mode.frame_ns / 1e6
    f = tmp_path / "box.csv"
    f.write_text("t_ms,weight\n" + "".join(f"{t:.6f},1\n" for t in
                                           np.linspace(0, period_ms, 400)))
    box = perceived(log, tl, cfg, PITCH, parse_response(f"measured:{f}"))
    np.testing.assert_allclose(box.error_px, hold.error_px, rtol=1e-3)
    assert box.delay_ms == pytest.approx(hold.delay_ms, rel=1e-3)


@settings(max_examples=examples(30), deadline=None)
@given(kind=st.sampled_from(["crt", "hold", "strobe"]), a=st.floats(0.05, 30.0),
       b=st.floats(0.0, 20.0), period_ms=st.floats(2.0, 50.0))
@example(kind="hold", a=1.0, b=0.00390625, period_ms=3.0)  # exp underflowed (CI)
@example(kind="hold", a=1.0, b=0.0078125, period_ms=3.0)  # exp overflowed where unused
def test_weights_are_a_distribution_on_the_support(kind, a, b, period_ms):
    spec = {"crt": f"crt:{a}", "hold": f"hold:{b},{b / 2}", "strobe": f"strobe:{min(a, 30) / 30}"
            }[kind]
    tau, w = parse_response(spec).weights(period_ms * 1e6, 64)
    assert np.all(w >= 0) and w.sum() == pytest.approx(1.0, abs=1e-12)
    assert np.all(np.diff(tau) > 0) and tau[0] > 0


@settings(max_examples=examples(20), deadline=None)
@given(amp=st.one_of(st.just(0.0), st.floats(1e-4, 0.2)), freq=st.floats(0.1, 3.0),
       z=st.floats(0.3, 1.2), spec=st.sampled_from(["hold", "crt:2", "strobe:0.5", "hold:3,5"]))
def test_the_perceived_error_is_finite_and_a_still_head_sees_its_own_swim(amp, freq, z, spec):
    t = np.arange(0, 6 * 10**8, 200_000, dtype=np.int64)
    x = amp * np.sin(2 * np.pi * freq * t / 1e9)
    c = np.column_stack([x, np.zeros_like(x), np.full_like(x, z)])
    tl = PoseTimeline(t, c - [0.03, 0, 0], c + [0.03, 0, 0])
    log, cfg = _log(tl, frame=15)
    p = perceived(log, tl, cfg, PITCH, parse_response(spec), samples=32)
    lo = perceived(log, tl, cfg, PITCH, parse_response("impulse"))
    assert np.all(np.isfinite(p.error_px)) and np.all(p.blur_px >= 0)
    # A still head: nothing moves while the light lasts.
    if amp == 0:
        np.testing.assert_allclose(p.error_px, lo.error_px, atol=1e-9)
        assert np.all(p.blur_px < 1e-9)


@pytest.mark.parametrize(("spec", "match"), [
    ("crt", "use impulse"), ("crt:0", "decay must be > 0"), ("crt:x", "not a number"),
    ("strobe:0", r"duty must be in \(0, 1\]"), ("strobe:1.5", "duty"), ("hold:-1", ">= 0"),
    ("hold:1,2,3", "hold:RISE_MS"), ("lcd", "use impulse"), ("crt:nan", "not finite"),
    ("measured:/no/such/file.csv", "no/such/file.csv")])
def test_bad_responses_are_one_line(spec, match):
    with pytest.raises(RendererInputError, match=match) as e:
        parse_response(spec)
    assert "\n" not in str(e.value)


@pytest.mark.parametrize(("text", "match"), [
    ("t_ms,weight\n0,1\n", "at least two rows"), ("0,1\n0,1\n", "must increase"),
    ("0,1\n1,-1\n", ">= 0"), ("0,1,2\n", "two columns"), ("0,1\nx,y\n", "line 2"),
    ("0,0\n1,0\n", "some light")])
def test_bad_measured_curves_name_the_file_and_line(tmp_path, text, match):
    f = tmp_path / "r.csv"
    f.write_text(text)
    with pytest.raises(RendererInputError, match=match) as e:
        parse_response(f"measured:{f}")
    assert str(f) in str(e.value)


def test_a_response_needs_a_period():
    with pytest.raises(RendererInputError, match="period"):
        DisplayResponse("hold", text="hold").weights(0.0)


@pytest.mark.subprocess
def test_replay_reports_the_perceived_error_and_refuses_a_bad_response(tmp_path):
    src = open_source("synthetic://sway?amplitude_m=0.15&freq_hz=0.5&rate_hz=2000"
                      "&duration_s=0.6")
    s = src.read_all()
    left, right = eye_positions(s, src.rig)
    trace = tmp_path / "s.trace.csv"
    with TraceWriter(trace, rig=src.rig, rate_hz=2000, source="synthetic") as w:
        w.write(s, left, right)

    def run(*args):
        return subprocess.run([sys.executable, "-m", "latency_lab", "replay", str(trace),
                               "--latency-ms", "0", *args], capture_output=True, text=True,
                              timeout=120, cwd=tmp_path)

    r = run("--display-response", "hold", "--out", "o", "--json")
    assert r.returncode == 0, r.stderr
    res = json.loads(r.stdout)
    assert res["display_response"] == "hold"
    assert res["persist_delay_ms"] == pytest.approx(16.683 / 2, rel=1e-3)
    # Sample and hold: the perceived swim is many times the JIT display's own.
    assert res["persist_error_rms_px"] > 5 * res["swim_rms_px"]
    with (tmp_path / "o" / "metrics.csv").open() as fh:
        rows = list(csv.DictReader(fh))
    assert rows and float(rows[0]["persist_blur_rms_px"]) > 0
    bad = run("--display-response", "strobe:2", "--out", "o2")
    assert bad.returncode == 2 and len(bad.stderr.strip().splitlines()) == 1
    assert "--display-response strobe:2" in bad.stderr and not (tmp_path / "o2").exists()


def test_bench_rows_fall_in_error_with_more_samples(monkeypatch):
    from latency_lab.bench import persistence as bp

    monkeypatch.setattr(bp, "RESPONSES", ("crt:1.5", "hold"))
    monkeypatch.setattr(bp, "SAMPLES", (8, 96))
    monkeypatch.setattr(bp, "REFERENCE_SAMPLES", 1024)
    rows = bp.bench_persistence(quick=True, repeat=1)
    assert [(r["response"], r["samples"]) for r in rows] == [
        ("crt:1.5", 8), ("crt:1.5", 96), ("hold", 8), ("hold", 96)]
    for a, b in (rows[:2], rows[2:]):
        assert b["max_error_px"] < a["max_error_px"] and a["ms_per_frame"] > 0
    assert rows[2]["persist_delay_ms"] == pytest.approx(16.683 / 2, rel=1e-3)
    assert rows[2]["persist_error_rms_px"] > rows[0]["persist_error_rms_px"] > \
        rows[0]["swim_rms_px"]
