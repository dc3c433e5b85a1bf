"""Light-field sequences (issue 17): the store and its exact content clock, the content
policies' drawn values in closed form (frame f of the test sequence is filled with f), the
latency applied to viewpoint, content or both, the content-time error, numba against numpy,
and the frame_NNNN/ folder format."""

from __future__ import annotations

import json
from fractions import Fraction

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from renderer_sim import RendererInputError
from renderer_sim.lightfield import LightFieldGeometry, synthetic_lightfield
from renderer_sim.seq_render import SequenceRenderer, split_latency
from renderer_sim.sequence import ContentClock, LightFieldSequence, value_sequence
from renderer_sim.simulator import JITRenderer, RenderConfig
from renderer_sim.timeline import PoseTimeline
from renderer_sim.timing import VideoMode
from tests.hyp import examples

SMALL = VideoMode("small", 2_000_000, 48, 2, 4, 2, 32, 1, 2, 1)  # 56 x 36 ticks, 1.008 ms
GEOM = LightFieldGeometry(n_views=16, width_px=40, height_px=28, pixel_pitch_m=0.3 / 40,
                          camera_spacing_m=0.01)
IPD = 0.063


def sway(seconds=0.05, latency_ns=0, rate=20000):
    t = np.arange(0, int(seconds * 1e9), 10**9 // rate, dtype=np.int64)
    ts = t - latency_ns
    w = 2 * np.pi * 2.0 * ts / 1e9
    c = np.column_stack([0.08 * np.sin(w), np.zeros_like(w), 0.6 + 0.02 * np.cos(w)])
    half = np.array([IPD / 2, 0, 0])
    return PoseTimeline(t, c - half, c + half, sample_t_ns=ts)


def cfg(**kw):
    kw.setdefault("mode", SMALL)
    return RenderConfig(**kw)


# --------------------------------------------------------------------------- the store
def test_store_shapes_and_errors():
    seq = value_sequence(5, GEOM, period_ns=300_000)
    assert (seq.n_frames, seq.n_views, seq.height, seq.width) == (5, 16, 28, 40)
    assert seq.frame(7).data[0, 0, 0] == 2  # looped
    assert not seq.is_color
    d = np.zeros((2, 16, 28, 40), np.uint8)
    for kw, msg in [({}, "exactly one"), ({"period_ns": 1, "fps": 2}, "exactly one"),
                    ({"period_ns": 0}, "period_ns"), ({"period_ns": 1.5}, "period_ns"),
                    ({"fps": -3}, "fps"), ({"fps": "x"}, "fps"),
                    ({"period_ns": 10, "end": "wrap"}, "end")]:
        with pytest.raises(RendererInputError, match=msg) as e:
            LightFieldSequence(d, GEOM, **kw)
        assert "\n" not in str(e.value)
    for bad, msg in [(d.astype(np.int16), "uint8"), (d[0], r"\(F, N, H, W\)"),
                     (np.zeros((0, 16, 28, 40), np.uint8), "at least 1"),
                     (np.zeros((2, 16, 28, 41), np.uint8), "does not match its geometry")]:
        with pytest.raises(RendererInputError, match=msg):
            LightFieldSequence(bad, GEOM, period_ns=10)
    rgb = LightFieldSequence(np.zeros((2, 16, 28, 40, 3), np.uint8), GEOM, fps=30)
    assert rgb.is_color and not rgb.grey().is_color


def test_clock_rational_fps_is_exact():
    c = ContentClock.from_fps("30000/1001")
    assert c.period == Fraction(1001 * 10**9, 30000)
    assert ContentClock.from_fps(Fraction(30000, 1001)) == c
    assert ContentClock.from_fps(29.97002997002997) == c  # float through limit_denominator
    assert ContentClock.from_period_ns(16_666_667).fps == Fraction(10**9, 16_666_667)
    with pytest.raises(RendererInputError, match=r"ContentClock\.num"):
        ContentClock(0)


@settings(max_examples=examples(60), deadline=None)
@given(t=st.integers(2**40 - 2**34, 2**40 + 2**34) | st.integers(-2**45, 2**50),
       num=st.integers(1, 2**40), den=st.integers(1, 1_000_000), bits=st.integers(0, 15))
def test_clock_index_exact_near_2_40_ns(t, num, den, bits):
    """Hours-long runs do not drift: the frame index and blend weight are exactly floor()
    of the rational time, for times near 2**40 ns (18 minutes) and beyond (13 days)."""
    if num * den >= 2**62:
        return
    c = ContentClock(num, den)
    f, w = c.index(np.array([t]), bits)
    pos = Fraction(t) / c.period
    fi = pos.numerator // pos.denominator
    assert int(f[0]) == fi
    assert int(w[0]) == int((pos - fi) * 2**bits)
    assert int(c.start_ns(np.array([fi]))[0]) == -((-fi * c.num) // c.den)


# --------------------------------------------------------------------------- closed forms
def expected_values(rend, frame, policy, period_ns, latency_ns, n_frames, bits=8, end="loop"):
    """What each line of the value sequence shows, from Python integers alone."""
    m = rend.config.mode
    out = []
    for line in rend.lines:
        if policy == "frame":
            tick = frame * m.v_total * m.h_total
        else:
            tick = (frame * m.v_total + int(line)) * m.h_total - m.h_total + m.h_active \
                + m.h_front
        t = (tick * 10**9) // m.pixel_clock_hz - latency_ns
        f, r = divmod(t, period_ns)
        w = (r << bits) // period_ns if policy == "blend" else 0
        if end == "hold":
            if f < 0 or f >= n_frames - 1:
                w = 0
            f = min(max(f, 0), n_frames - 1)
        a, b = f % n_frames, (f + 1) % n_frames
        out.append((a * ((1 << bits) - w) + b * w + (1 << (bits - 1))) >> bits)
    return np.array(out)


@pytest.mark.parametrize("kernel", ["numpy", "numba"])
@pytest.mark.parametrize("policy", ["frame", "line", "blend"])
@pytest.mark.parametrize("latency", [0, 1_234_567])
def test_value_sequence_drawn_in_closed_form(kernel, policy, latency):
    seq = value_sequence(7, GEOM, period_ns=300_007)
    r = SequenceRenderer(seq, cfg(kernel=kernel), content_policy=policy,
                         content_latency_ns=latency)
    tl = sway()
    for frame in (0, 3, 11):
        img = r.render_frame(tl, frame).image
        got = img[r.lines, r.x_off + r.xa]
        assert np.array_equal(got, expected_values(r, frame, policy, 300_007, latency, 7))
        assert (img[r.lines, r.x_off + r.xa:r.x_off + r.xb] == got[:, None]).all()
    if policy != "frame":  # several content frames per display frame: lines differ
        assert np.unique(got).size > 1


@pytest.mark.parametrize("policy", ["line", "blend"])
def test_hold_end(policy):
    seq = value_sequence(3, GEOM, period_ns=200_000, end="hold")
    r = SequenceRenderer(seq, cfg(kernel="numpy"), content_policy=policy)
    got = r.render_frame(sway(), 5).image[r.lines, r.x_off + r.xa]
    exp = expected_values(r, 5, policy, 200_000, 0, 3, end="hold")
    assert np.array_equal(got, exp) and (got == 2).all()


@settings(max_examples=examples(8), deadline=None)
@given(frame=st.integers(2**40 // 1_008_000 - 50, 2**40 // 1_008_000 + 50),
       policy=st.sampled_from(["frame", "line", "blend"]))
def test_hours_long_no_drift(frame, policy):
    """Display frames whose times are near 2**40 ns show the closed-form content frames."""
    seq = value_sequence(251, GEOM, fps="30000/1001")
    r = SequenceRenderer(seq, cfg(kernel="numpy"), content_policy=policy)
    tl = PoseTimeline(np.array([0]), np.array([[-IPD / 2, 0, 0.6]]),
                      np.array([[IPD / 2, 0, 0.6]]))
    got = r.render_frame(tl, frame).image[r.lines, r.x_off + r.xa]
    m = SMALL
    num, den = 1001 * 10**9, 30000
    for i, line in enumerate(r.lines):
        tick = frame * m.v_total * m.h_total if policy == "frame" else \
            (frame * m.v_total + int(line)) * m.h_total - m.h_total + m.h_active + m.h_front
        t = (tick * 10**9) // m.pixel_clock_hz
        f, rem = divmod(t * den, num)
        w = (rem << 8) // num if policy == "blend" else 0
        assert got[i] == ((f % 251) * (256 - w) + ((f + 1) % 251) * w + 128) >> 8


# --------------------------------------------------------------------------- latency and metrics
def test_split_latency():
    assert split_latency(5, "viewpoint") == (5, 0)
    assert split_latency(5, "content") == (0, 5)
    assert split_latency(5, "both") == (5, 5)
    with pytest.raises(RendererInputError, match="latency_applies"):
        split_latency(5, "scene")
    with pytest.raises(RendererInputError, match="latency_ns"):
        split_latency(-1, "both")


@pytest.mark.parametrize("applies", ["viewpoint", "content", "both"])
def test_latency_applies(applies):
    """The viewpoint error comes only with a delayed viewpoint, the content error only with
    late content; the content error of late content is the latency plus what the policy
    adds (closed form per line)."""
    lat = 3_000_000
    view_ns, content_ns = split_latency(lat, applies)
    seq = value_sequence(50, GEOM, period_ns=250_000)
    r = SequenceRenderer(seq, cfg(kernel="numpy"), content_policy="line",
                         content_latency_ns=content_ns)
    res = r.render_frame(sway(latency_ns=view_ns), 20, truth=sway(latency_ns=0))
    log = res.log
    t = log.latch_t_ns - content_ns
    shown = (t // 250_000) * 250_000
    mid = log.photon_t_ns + (r.photon_ns(20, np.array([r.xb - 1]))[:, 0]
                             - log.photon_t_ns) // 2
    assert np.array_equal(log.content_err_ns, (shown - mid).astype(float))
    s = res.summary
    base = r.render_frame(sway(), 20, truth=sway(), metrics_only=True).summary["s_err_rms"]
    assert (s["s_err_rms"] > 3 * base) == (applies != "content")
    assert (s["s_err_rms"] == base) == (applies == "content")
    assert (s["content_err_max_ms"] > 3.0) == (applies != "viewpoint")
    assert s["content_err_max_ms"] == pytest.approx(np.abs(log.content_err_ns).max() / 1e6)


def test_blend_error_smaller_than_line():
    seq = value_sequence(50, GEOM, period_ns=400_000)
    errs = {}
    for pol in ("frame", "line", "blend"):
        r = SequenceRenderer(seq, cfg(kernel="numpy"), content_policy=pol)
        errs[pol] = r.metrics(sway(), range(5, 15))["content_err_rms_ms"].mean()
    assert errs["blend"] < errs["line"] < errs["frame"]


@pytest.mark.parametrize("policy", ["frame", "blend"])
def test_metrics_match_render_frame(policy):
    seq = value_sequence(9, GEOM, period_ns=333_333)
    r = SequenceRenderer(seq, cfg(), content_policy=policy, content_latency_ns=777_777)
    tl = sway(latency_ns=500_000)
    met = r.metrics(tl, np.arange(2, 8))
    for i, f in enumerate(range(2, 8)):
        s = r.render_frame(tl, f, metrics_only=True).summary
        for k in ("content_err_rms_ms", "content_err_max_ms", "s_err_rms"):
            assert met[k][i] == pytest.approx(s[k], rel=1e-12, abs=1e-12), k


# --------------------------------------------------------------------------- frames and kernels
def test_still_sequence_renders_the_light_field():
    """A sequence of one light field repeated draws exactly the 1-axis renderer's frames."""
    lf = synthetic_lightfield(n_views=16, height=28, width=40, geometry=GEOM)
    seq = LightFieldSequence(np.stack([lf.data] * 3), GEOM, period_ns=100_000)
    tl = sway()
    for pol in ("frame", "line", "blend"):
        for c in ({}, {"stereo": "line"}, {"policy": "frame:1"}, {"blend": "nearest"}):
            a = JITRenderer(lf, cfg(**c)).render_frame(tl, 4).image.copy()
            b = SequenceRenderer(seq, cfg(**c), content_policy=pol).render_frame(tl, 4).image
            assert np.array_equal(a, b), (pol, c)


@pytest.mark.parametrize("extra", [{}, {"stereo": "field"}, {"policy": "lines:4"}])
def test_numba_equals_numpy_on_real_content(extra):
    rng = np.random.default_rng(3)
    data = rng.integers(0, 256, (4, 16, 28, 40, 3), dtype=np.uint8)
    seq = LightFieldSequence(data, GEOM, period_ns=270_000)
    tl = sway()
    for pol in ("line", "blend"):
        ra = SequenceRenderer(seq, cfg(kernel="numpy", **extra), content_policy=pol)
        rb = SequenceRenderer(seq, cfg(kernel="numba", **extra), content_policy=pol)
        for f in range(3):  # line reuse across frames too
            a = ra.render_frame(tl, f)
            b = rb.render_frame(tl, f)
            assert np.array_equal(a.image, b.image)
            assert np.array_equal(a.log.clamped, b.log.clamped)


def test_line_reuse_keys_on_content():
    seq = value_sequence(4, GEOM, period_ns=10**12)  # one content frame for the test
    r = SequenceRenderer(seq, cfg(kernel="numpy"), content_policy="line")
    tl = PoseTimeline(np.array([0]), np.array([[-IPD / 2, 0, 0.6]]),
                      np.array([[IPD / 2, 0, 0.6]]))
    r.render_frame(tl, 0)
    assert r.render_frame(tl, 1).log.reused.all()
    seq2 = value_sequence(4, GEOM, period_ns=500_000)
    r2 = SequenceRenderer(seq2, cfg(kernel="numpy"), content_policy="line")
    r2.render_frame(tl, 0)
    res = r2.render_frame(tl, 1)
    assert not res.log.reused.all()
    assert np.array_equal(res.image[r2.lines, r2.x_off],
                          expected_values(r2, 1, "line", 500_000, 0, 4))


def test_ideal_image_follows_content_time():
    seq = value_sequence(20, GEOM, period_ns=250_000)
    r = SequenceRenderer(seq, cfg(kernel="numpy"), content_policy="blend")
    tl = sway()
    img = r.ideal_image(6, tl)
    mid = (r.photon_ns(6, np.array([r.xa]))[:, 0] + r.photon_ns(6, np.array([r.xb - 1]))[:, 0]) / 2
    u = mid / 250_000
    exp = np.floor(u) % 20 * (1 - u % 1) + (np.floor(u) + 1) % 20 * (u % 1)
    assert np.allclose(img[r.lines, r.x_off + r.xa], exp, atol=2e-4)
    drawn = r.render_frame(tl, 6).image[r.lines, r.x_off + r.xa].astype(float)
    assert np.abs(drawn - exp).max() < 1.0


def test_renderer_refusals():
    seq = value_sequence(2, GEOM, period_ns=1000)
    for kw, msg in [({"config": cfg(policy="pixel")}, "latched policy"),
                    ({"config": cfg(fixed=None)}, "fixed point"),
                    ({"content_policy": "nearest"}, "content_policy"),
                    ({"content_latency_ns": -1}, "content_latency_ns"),
                    ({"content_latency_ns": 1.5}, "content_latency_ns")]:
        with pytest.raises(RendererInputError, match=msg):
            SequenceRenderer(seq, **kw)
    with pytest.raises(RendererInputError, match="LightFieldSequence"):
        SequenceRenderer(synthetic_lightfield(n_views=4, height=4, width=4))


# --------------------------------------------------------------------------- files
def test_folder_round_trip(tmp_path):
    rng = np.random.default_rng(0)
    data = rng.integers(0, 256, (3, 16, 28, 40, 3), dtype=np.uint8)
    seq = LightFieldSequence(data, GEOM, fps="30000/1001")
    seq.save_folder(tmp_path / "seq")
    assert sorted(p.name for p in (tmp_path / "seq").iterdir()) == [
        "frame_0000", "frame_0001", "frame_0002", "manifest.json"]
    back = LightFieldSequence.from_folder(tmp_path / "seq")
    assert np.array_equal(back.data, data) and back.geometry == GEOM
    assert back.clock == seq.clock
    assert LightFieldSequence.from_folder(tmp_path / "seq", period_ns=5).clock.num == 5


def test_folder_errors(tmp_path):
    seq = value_sequence(3, GEOM, period_ns=1000)
    root = seq.save_folder(tmp_path / "s")
    (root / "frame_0001" / "lightfield.npy").rename(tmp_path / "x.npy")
    with pytest.raises(FileNotFoundError, match=r"frame_0001/lightfield\.npy: missing"):
        LightFieldSequence.from_folder(root)
    (tmp_path / "x.npy").rename(root / "frame_0001" / "lightfield.npy")
    (root / "manifest.json").write_text(json.dumps({"frames": 3}))
    with pytest.raises(RendererInputError, match="has no field fps"):
        LightFieldSequence.from_folder(root)
    (root / "frame_0001").rename(root / "frame_0007")
    with pytest.raises(RendererInputError, match="frame_0001/ is missing"):
        LightFieldSequence.from_folder(root, period_ns=10)
    (tmp_path / "empty").mkdir()
    with pytest.raises(FileNotFoundError, match="no frame_NNNN"):
        LightFieldSequence.from_folder(tmp_path / "empty", period_ns=10)
    with pytest.raises(FileNotFoundError, match="no such sequence folder"):
        LightFieldSequence.from_folder(tmp_path / "nowhere", period_ns=10)


@pytest.mark.parametrize("end", ["loop", "hold"])
def test_ideal_image_of_an_analytic_sequence_past_its_end(end):
    """The exact image is the scene at the content time the stored sequence shows: wrapped
    modulo its length (loop) or held at its ends (hold)."""
    def clock_scene(s, x, y, t_s):  # the value is the content time in ms
        return np.broadcast_to(1e3 * np.asarray(t_s, float),
                               np.broadcast_shapes(np.shape(s), np.shape(x), np.shape(y),
                                                   np.shape(t_s)))

    seq = LightFieldSequence(np.zeros((4, 16, 28, 40), np.uint8), GEOM, period_ns=500_000,
                             scene=clock_scene, end=end)
    r = SequenceRenderer(seq, cfg(), content_policy="blend", content_origin_ns=-300_000)
    tl = PoseTimeline(np.array([0]), np.array([[-IPD / 2, 0, 0.5]]),
                      np.array([[IPD / 2, 0, 0.5]]))
    for frame in (0, 9):
        ph = r.photon_ns(frame, np.array([r.xa, r.xb - 1]))
        t = (ph[:, 0] + (ph[:, 1] - ph[:, 0]) // 2 + 300_000) / 1e6  # ms
        exp = t % 2.0 if end == "loop" else np.clip(t, 0.0, 1.5)
        got = r.ideal_image(frame, tl)[r.lines, r.x_off + r.xa]
        assert np.allclose(got, exp, rtol=0, atol=1e-9)
