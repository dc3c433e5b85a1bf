"""Driving the simulator from a live pose feed into display sinks."""

from __future__ import annotations

import numpy as np
import pytest

from renderer_sim import JITRenderer, RenderConfig, synthetic_lightfield
from renderer_sim.display import HeadlessSink, PngSequenceWriter, read_png
from renderer_sim.live import LiveRenderer, PoseBuffer
from renderer_sim.timing import VGA_60


@pytest.fixture(scope="module")
def lf():
    return synthetic_lightfield(n_views=32, height=96, width=128)


def _feed(buf, t0, t1, latency_ns=0):
    t = np.arange(t0, t1, 200_000, dtype=np.int64)
    x = 0.1 * np.sin(2 * np.pi * 0.5 * (t - latency_ns) / 1e9)
    c = np.column_stack([x, np.zeros_like(x), np.full_like(x, 0.6)])
    buf.push(t, c - [0.03, 0, 0], c + [0.03, 0, 0], sample_t_ns=t - latency_ns)


def test_live_loop_presents_each_complete_frame_once_in_order(lf):
    now = [0]
    sink = HeadlessSink(keep=None, clock=lambda: now[0])
    live = LiveRenderer(JITRenderer(lf, RenderConfig(), t0_ns=0), sink, clock=lambda: now[0])
    buf = PoseBuffer()
    shown = []
    frame_ns = int(VGA_60.frame_ns)
    for step in range(1, 60):
        _feed(buf, (step - 1) * 5_000_000, step * 5_000_000, latency_ns=15_000_000)
        now[0] = step * 5_000_000  # the display loop wakes every 5 ms
        out = live.step(buf)
        if out is not None:
            res, info = out
            shown.append(res.frame)
            assert info is not None
            # Every line's latch lies inside the poses that had arrived.
            assert res.log.latch_t_ns.max() < now[0]
            assert 15.0 < res.summary["latency_mean_ms"] < 16.0
    assert shown == list(range(shown[0], shown[0] + len(shown)))  # no gaps, no repeats
    # Frames 0 .. (the last whose scan-out ended by the final step) were all shown.
    assert shown[0] == 0 and len(shown) == (59 * 5_000_000) // frame_ns
    assert len(sink.frames) == len(shown)


def test_buffer_is_bounded_and_validates(lf):
    buf = PoseBuffer(keep_ns=100_000_000)
    for k in range(50):
        _feed(buf, k * 10_000_000, (k + 1) * 10_000_000)
    assert buf.timeline().t_ns[-1] - buf.timeline().t_ns[0] <= 100_000_000
    with pytest.raises(ValueError, match="increase"):
        buf.push(np.array([0]), np.zeros((1, 3)), np.zeros((1, 3)))
    with pytest.raises(ValueError, match="non-finite"):
        buf.push(np.array([10**12]), np.full((1, 3), np.nan), np.zeros((1, 3)))
    with pytest.raises(ValueError, match="empty"):
        PoseBuffer().timeline()


def test_live_frames_to_a_png_sequence(lf, tmp_path):
    buf = PoseBuffer()
    _feed(buf, 0, 200_000_000)
    r = JITRenderer(lf, RenderConfig(), t0_ns=0)
    with PngSequenceWriter(tmp_path / "frames") as w:
        class Sink:
            def present(self, frame):
                w.write(frame)

            def close(self):
                pass

        live = LiveRenderer(r, Sink(), clock=lambda: 150_000_000)
        res, _ = live.step(buf)
    got = read_png(tmp_path / "frames" / "frame_000000.png")
    ref = JITRenderer(lf, RenderConfig(), t0_ns=0).render_frame(buf.timeline(), res.frame).image
    np.testing.assert_array_equal(got, ref)
