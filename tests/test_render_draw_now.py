"""``LiveRenderer.draw_now`` and its raster helpers: a frame drawn just before its scan-out,
from the newest pose, with the deadlines of whole frames and frameslices (issue 13)."""

from __future__ import annotations

import itertools

import numpy as np
import pytest

from renderer_sim import JITRenderer, RenderConfig, RendererInputError, synthetic_lightfield
from renderer_sim.live import LiveRenderer, PoseBuffer, slice_result
from renderer_sim.sinks import HeadlessSink


@pytest.fixture(scope="module")
def lf():
    return synthetic_lightfield(n_views=32, height=512, width=512)


def _buffer(until_ns: int) -> PoseBuffer:
    buf = PoseBuffer()
    t = np.arange(0, until_ns + 1, 200_000, dtype=np.int64)
    x = 0.1 * np.sin(2 * np.pi * 0.5 * t / 1e9)
    c = np.column_stack([x, np.zeros_like(x), np.full_like(x, 0.6)])
    buf.push(t, c - [0.03, 0, 0], c + [0.03, 0, 0], sample_t_ns=t - 5_000_000)
    return buf


def test_raster_helpers_match_the_mode(lf):
    r = JITRenderer(lf, RenderConfig(), t0_ns=1_000)
    live = LiveRenderer(r)
    m = r.config.mode
    # The blank before frame 3 begins where frame 2's last active line ends.
    assert live.vblank_ns(3) == 1_000 + int(m.ticks_to_ns((2 * m.v_total + m.v_active)
                                                          * m.h_total))
    ph = r.photon_ns(3, np.array([r.xa]))[:, 0]
    assert np.array_equal(live.line_photon_ns(3, np.arange(r.lines.size)), ph)
    b = live.slice_bounds(7)
    assert b[0][0] == 0 and b[-1][1] == r.lines.size and len(b) == 7
    assert all(p[1] == q[0] for p, q in itertools.pairwise(b))
    assert max(s - a for a, s in b) - min(s - a for a, s in b) <= 1
    for bad in (0, -1, r.lines.size + 1, 2.5, True):
        with pytest.raises(RendererInputError, match="frameslices"):
            live.slice_bounds(bad)


def test_draw_now_takes_the_newest_pose_for_every_line_and_presents(lf):
    r = JITRenderer(lf, RenderConfig(), t0_ns=0)
    sink = HeadlessSink(keep=1, clock=lambda: 7)
    live = LiveRenderer(r, sink)
    now = 40_000_000  # in frame 2; frame 3 is scanned out from 50.05 ms
    buf = _buffer(now)
    res, info = live.draw_now(buf, 3)
    assert info is not None and live.last_frame == 3 and sink.count == 1
    pose_t = res.log.sample_t_ns + res.log.injected_latency_ns
    assert np.all(pose_t == now) and np.all(res.log.injected_latency_ns == 5_000_000)
    assert res.log.photon_t_ns.min() > now
    # A frameslice: the same picture, the log and summary of its lines only.
    part, _ = live.draw_now(buf, 3, lines=(100, 200))
    assert np.array_equal(part.image, res.image)
    assert np.array_equal(part.log.line, res.log.line[100:200])
    want = dict(slice_result(res, 100, 200).summary, reused_lines=100)  # drawn just before
    assert part.summary == want and part.summary["latency_mean_ms"] < res.summary[
        "latency_mean_ms"]
    with pytest.raises(RendererInputError, match="lines"):
        live.draw_now(buf, 3, lines=(5, 5))
    with pytest.raises(RendererInputError, match="empty"):
        live.draw_now(PoseBuffer(), 3)


def test_a_frameslice_draws_only_its_lines_and_the_rest_keep_the_earlier_slices(lf):
    r = JITRenderer(lf, RenderConfig(), t0_ns=0)
    live = LiveRenderer(r, HeadlessSink(keep=1))
    early, late = _buffer(20_000_000), _buffer(40_000_000)  # the head has moved between
    whole_early = r.render_frame(early.timeline(), 3, out=np.zeros(r.shape, np.uint8)).image
    whole_late = r.render_frame(late.timeline(), 3, out=np.zeros(r.shape, np.uint8)).image
    a, b = 100, 200
    y = r.lines  # raster rows of the drawn lines
    assert not np.array_equal(whole_early[y[a:b]], whole_late[y[a:b]])
    live.draw_now(early, 3)  # every line, from the early pose
    res, _ = live.draw_now(late, 3, lines=(a, b))  # one slice, from the late pose
    assert np.array_equal(res.image[y[a:b]], whole_late[y[a:b]])
    others = np.r_[y[:a], y[b:]]
    assert np.array_equal(res.image[others], whole_early[others])
    assert res.log.line.size == b - a and not res.log.reused.any()
    # The next slice draws its own lines, and a slice into lines never drawn draws them.
    res2, _ = live.draw_now(late, 3, lines=(b, b + 50))
    assert np.array_equal(res2.image[y[a:b + 50]], whole_late[y[a:b + 50]])
    fresh = LiveRenderer(JITRenderer(lf, RenderConfig(), t0_ns=0), HeadlessSink(keep=1))
    res3, _ = fresh.draw_now(late, 3, lines=(a, b))
    assert np.array_equal(res3.image[y[a:b]], whole_late[y[a:b]])
    assert not res3.image[others].any()  # nothing drawn there yet
    res4, _ = fresh.draw_now(late, 3, lines=(0, a))  # same pose: never drawn, so drawn
    assert np.array_equal(res4.image[y[:a]], whole_late[y[:a]]) and not res4.log.reused.any()
    with pytest.raises(RendererInputError, match="lines"):
        r.render_frame(late.timeline(), 3, lines=(0, r.lines.size + 1))


_VSYNC_SCRIPT = """
import numpy as np
from renderer_sim import JITRenderer, RenderConfig, synthetic_lightfield
from renderer_sim.live import LiveRenderer, PoseBuffer
from renderer_sim.window import Window

buf = PoseBuffer()
t = np.arange(0, 40_000_001, 200_000, dtype=np.int64)
c = np.column_stack([0.1 * np.sin(np.pi * t / 1e9), np.zeros(t.size), np.full(t.size, 0.6)])
buf.push(t, c - [0.03, 0, 0], c + [0.03, 0, 0], sample_t_ns=t - 5_000_000)
lf = synthetic_lightfield(n_views=32, height=512, width=512)
win = Window(640, 480, title="latency-lab-vsync-toggle", vsync=True)
try:
    assert win.vsync
    win.set_vsync(False)  # frameslices: a swap shows at once, wherever the raster is
    assert not win.vsync
    live = LiveRenderer(JITRenderer(lf, RenderConfig(), t0_ns=0), win)
    _res, info = live.draw_now(buf, 3)
    assert info is not None and info.t_flip_done_ns >= info.t_submit_ns
    win.set_vsync(True)
    assert win.vsync
finally:
    win.close()
try:
    win.set_vsync(False)
except RuntimeError as e:
    assert "closed" in str(e)
    print("ok")
"""


def test_window_vsync_can_be_turned_off_and_on_and_frames_still_show(xvfb):
    # In a process of its own: pyglet keeps its first X connection for the process, and an
    # earlier module's Xvfb (a fixture of its own) is gone by now.
    import subprocess
    import sys

    r = subprocess.run([sys.executable, "-c", _VSYNC_SCRIPT], capture_output=True, text=True,
                       timeout=120)
    assert r.returncode == 0 and r.stdout.strip() == "ok", r.stderr[-3000:]
