"""The just-in-time renderer of a light-field sequence: viewpoint and content time per line.

:class:`SequenceRenderer` is :class:`~renderer_sim.simulator.JITRenderer` for a
:class:`~renderer_sim.sequence.LightFieldSequence`. The viewpoint is latched per line exactly as
for one light field (every latched policy, mono and anaglyph stereo, metrics-only mode, the
same ``s`` columns); beside it each line chooses its content frame(s) by a *content policy*:

``"frame"``
    the content frame current at the display frame's start (its first active pixel);
``"line"``
    the content frame current at the line's latch (its horizontal sync);
``"blend"``
    the two content frames around the content time at the line's latch, blended in the view
    blend's fixed point (:mod:`renderer_sim.kernels_seq`).

Latency
-------
The injected latency delays the poses upstream (the delay line), as everywhere; what it
applies to is the study's choice (``latency_applies``, :func:`split_latency`):
``"viewpoint"`` delays the poses only and content time runs with the display
(``content_latency_ns = 0``); ``"content"`` leaves the poses undelayed and shows content
``latency`` late (content time = display time - latency); ``"both"`` does both. Content time
is host time minus ``content_origin_ns`` (the host time of content time 0) minus
``content_latency_ns``.

Metrics
-------
Per line, the **content-time error**: the content time shown (the chosen frame's start, plus
the blend weight's fraction of a frame for ``"blend"``; ends held for ``end="hold"``) minus
the true content time at the line's middle photon time, in ns (float). Frames and runs
summarise it as ``content_err_rms_ms`` and ``content_err_max_ms`` (largest magnitude), beside
the viewpoint's ``s_err_*`` and ``swim_*``.

The pixel policy and the float reference (``fixed=None``) are refused in one line; with
``kernel="gl"`` the sequence is drawn by the CPU kernel (numba where installed).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np

from renderer_sim import _linedraw, kernels
from renderer_sim._errors import RendererInputError
from renderer_sim.geometry import eye_coefficients
from renderer_sim.kernels_seq import render_seq_lines_fixed
from renderer_sim.sequence import CONTENT_POLICIES, LightFieldSequence
from renderer_sim.simulator import (
    EYE_LEFT,
    EYE_RIGHT,
    FrameResult,
    JITRenderer,
    LineLog,
    RenderConfig,
    _summary,
)
from renderer_sim.timeline import PoseTimeline

__all__ = ["CONTENT_SUMMARY_COLUMNS", "LATENCY_APPLIES", "SeqLineLog", "SequenceRenderer",
           "split_latency"]

#: What an injected latency applies to.
LATENCY_APPLIES = ("viewpoint", "content", "both")
#: Per-frame columns that :meth:`SequenceRenderer.metrics` adds.
CONTENT_SUMMARY_COLUMNS = ("content_err_rms_ms", "content_err_max_ms")


def split_latency(latency_ns: int, applies: str) -> tuple[int, int]:
    """``(viewpoint_ns, content_ns)`` of an injected latency: what to delay the poses by
    (upstream, the delay line) and the renderer's ``content_latency_ns``."""
    if applies not in LATENCY_APPLIES:
        raise RendererInputError(f"latency_applies must be 'viewpoint', 'content' or 'both', "
                                 f"got {applies!r}")
    if isinstance(latency_ns, bool) or not isinstance(latency_ns, int | np.integer) \
            or latency_ns < 0:
        raise RendererInputError(f"latency_ns must be an integer number of ns >= 0, got "
                                 f"{latency_ns!r}")
    lat = int(latency_ns)
    return (0 if applies == "content" else lat), (0 if applies == "viewpoint" else lat)


@dataclass
class SeqLineLog(LineLog):
    """:class:`LineLog` with the content: ``content_t_ns`` the content time each line asked
    for, ``content_frame``/``content_frame1`` the stored frames drawn and ``content_w`` the
    weight of the second (0: one frame), ``content_err_ns`` the content-time error."""

    content_t_ns: np.ndarray
    content_frame: np.ndarray
    content_frame1: np.ndarray
    content_w: np.ndarray
    content_err_ns: np.ndarray


def _content_summary(err_ns: np.ndarray, axis: int | None = None) -> tuple[Any, Any]:
    e = np.asarray(err_ns, dtype=np.float64)
    return (np.sqrt(np.mean(e**2, axis=axis)) / 1e6, np.abs(e).max(axis=axis) / 1e6)


class SequenceRenderer(JITRenderer):
    """The simulated just-in-time renderer of a light-field sequence.

    Parameters
    ----------
    sequence : LightFieldSequence
    config : RenderConfig, optional
        A latched policy and fixed point (the default's).
    content_policy : {"frame", "line", "blend"}
    content_latency_ns : int
        How late the content is shown (>= 0; see :func:`split_latency`).
    content_origin_ns : int
        Host time of content time 0.
    t0_ns, gl_ctx : as :class:`JITRenderer`.
    """

    def __init__(self, sequence: LightFieldSequence, config: RenderConfig | None = None, *,
                 content_policy: str = "line", content_latency_ns: int = 0,
                 content_origin_ns: int = 0, t0_ns: int = 0, gl_ctx: Any = None):
        if not isinstance(sequence, LightFieldSequence):
            raise RendererInputError("sequence must be a LightFieldSequence, got "
                                     f"{type(sequence).__name__}")
        cfg = config or RenderConfig()
        if content_policy not in CONTENT_POLICIES:
            raise RendererInputError(f"content_policy must be 'frame', 'line' or 'blend', got "
                                     f"{content_policy!r}")
        for name, v in (("content_latency_ns", content_latency_ns),
                        ("content_origin_ns", content_origin_ns)):
            if isinstance(v, bool) or not isinstance(v, int | np.integer):
                raise RendererInputError(f"{name} must be an integer number of ns, got {v!r}")
        if content_latency_ns < 0:
            raise RendererInputError(f"content_latency_ns must be >= 0, got {content_latency_ns}")
        if cfg.fixed is None:
            raise RendererInputError("a light-field sequence is drawn in fixed point: give "
                                     "RenderConfig.fixed (the float reference is 1-axis only)")
        super().__init__(sequence.frame(0), cfg, t0_ns=t0_ns, gl_ctx=gl_ctx)
        if self._spec is None:
            raise RendererInputError("a light-field sequence needs a latched policy (scanline, "
                                     "lines:N or frame:K), not pixel")
        self.seq = sequence
        self.content_policy = content_policy
        self.content_latency_ns = int(content_latency_ns)
        self.content_origin_ns = int(content_origin_ns)
        src = sequence.grey() if (cfg.stereo is not None and sequence.is_color) else sequence
        self._seq_planes = ([np.ascontiguousarray(src.data[..., c]) for c in range(3)]
                            if src.is_color else [src.data])
        self._scratch: np.ndarray | None = None

    # -- content time ---------------------------------------------------------------------
    def content_columns(self, frames: np.ndarray, photon_first_ns: np.ndarray,
                        photon_last_ns: np.ndarray) -> dict[str, np.ndarray]:
        """The content columns of lines of ``frames`` (each (F, L)): ``t`` (content time
        asked for), ``f0``, ``f1``, ``w`` and ``err`` (ns, float)."""
        m = self.config.mode
        fr = np.asarray(frames, dtype=np.int64)[:, None]
        if self.content_policy == "frame":
            inst = self.t0_ns + m.ticks_to_ns(m.line_start_tick(fr, 0))
            inst = np.broadcast_to(inst, (fr.shape[0], self.lines.size))
        else:
            inst = self.t0_ns + m.ticks_to_ns(m.hsync_tick(fr, self.lines[None, :]))
        t = inst - self.content_origin_ns - self.content_latency_ns
        bits = self.config.fixed.weight_bits if self.config.fixed is not None else 0
        f0, f1, w, shown = self.seq.choose(t, bits, self.content_policy == "blend")
        phm = photon_first_ns + (photon_last_ns - photon_first_ns) // 2
        true = (phm - self.content_origin_ns).astype(np.float64)
        err = self.seq.shown_ns(shown, bits) - true
        return {"t": t, "f0": f0, "f1": f1, "w": w, "err": err}

    def metrics(self, timeline: PoseTimeline, frames: range | np.ndarray, *,
                truth: PoseTimeline | None = None, batch: int = 512) -> dict[str, np.ndarray]:
        """:meth:`JITRenderer.metrics` and :data:`CONTENT_SUMMARY_COLUMNS` per frame."""
        res = super().metrics(timeline, frames, truth=truth, batch=batch)
        fr = res["frame"]
        rms, mx = [], []
        m = self.config.mode
        for i in range(0, fr.size, batch):
            f = fr[i:i + batch, None]
            first = self.t0_ns + m.ticks_to_ns(m.pixel_tick(f, self.lines[None, :],
                                                            self.xa + self.x_off))
            last = self.t0_ns + m.ticks_to_ns(m.pixel_tick(f, self.lines[None, :],
                                                           self.xb - 1 + self.x_off))
            r, x = _content_summary(self.content_columns(f[:, 0], first, last)["err"], axis=1)
            rms.append(r)
            mx.append(x)
        res["content_err_rms_ms"] = np.concatenate(rms) if rms else np.zeros(0)
        res["content_err_max_ms"] = np.concatenate(mx) if mx else np.zeros(0)
        return res

    # -- rendering ------------------------------------------------------------------------
    def render_frame(self, timeline: PoseTimeline, frame: int, *,
                     truth: PoseTimeline | None = None, metrics_only: bool = False,
                     out: np.ndarray | None = None,
                     lines: tuple[int, int] | None = None) -> FrameResult:
        """Render one frame (as :meth:`JITRenderer.render_frame`); its log is a
        :class:`SeqLineLog` and its summary has :data:`CONTENT_SUMMARY_COLUMNS` too."""
        if not isinstance(timeline, PoseTimeline):
            raise RendererInputError("timeline must be a PoseTimeline, got "
                                     f"{type(timeline).__name__}")
        eye = self.line_eyes(frame)
        t = self.line_table(timeline, np.array([frame]), truth)
        d = {"latch": t.latch_ns[0], "update": t.update_ns[0], "s0": t.s0[0],
             "ds": t.ds[0], "s0_fx": t.s0_fx[0], "ds_fx": t.ds_fx[0], "flags": t.flags[0],
             "sample_first": t.sample_ns[0], "sample_last": t.sample_ns[0],
             "inj": t.injected_ns[0], "s_err_rms": t.s_err_rms[0],
             "s_err_max": t.s_err_max[0], "swim": t.swim_px[0],
             "ph_first": t.photon_first_ns[0], "ph_last": t.photon_last_ns[0]}
        c = {k: v[0] for k, v in self.content_columns(
            np.array([frame]), t.photon_first_ns, t.photon_last_ns).items()}
        reused = np.zeros(self.lines.size, dtype=bool)
        clamped = np.zeros(self.lines.size, dtype=np.int64)
        image = None
        if not metrics_only:
            image, clamped, reused = self._draw_seq(eye, d, c, out, self._only(lines))
        log = SeqLineLog(
            frame=frame, line=self.lines.copy(), row=self.rows.copy(), eye=eye,
            s0=d["s0"], ds=d["ds"], s0_fx=d["s0_fx"], ds_fx=d["ds_fx"],
            sample_t_ns=d["sample_first"], latch_t_ns=d["latch"], update_t_ns=d["update"],
            photon_t_ns=d["ph_first"], latency_first_ns=d["ph_first"] - d["sample_first"],
            latency_last_ns=d["ph_last"] - d["sample_last"], injected_latency_ns=d["inj"],
            flags=d["flags"], clamped=clamped, reused=reused, s_err_rms=d["s_err_rms"],
            s_err_max=d["s_err_max"], swim_px=d["swim"],
            view_clamped=self._view_clamped(d, None), content_t_ns=c["t"],
            content_frame=c["f0"], content_frame1=c["f1"], content_w=c["w"],
            content_err_ns=c["err"])
        summ = _summary(log)
        summ["content_err_rms_ms"], summ["content_err_max_ms"] = (
            float(v) for v in _content_summary(c["err"]))
        return FrameResult(frame, image, log, summ)

    def _draw_seq(self, eye: np.ndarray, d: dict[str, np.ndarray], c: dict[str, np.ndarray],
                  out: np.ndarray | None, only: np.ndarray | None
                  ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """:meth:`JITRenderer._draw`'s buffer, line reuse and stereo rules, a line's key
        being its (s0, ds) registers, channel and content (f0, f1, w)."""
        cfg = self.config
        fx = cfg.fixed
        assert fx is not None  # refused in __init__
        dr = _linedraw.begin(self, eye, (d["s0_fx"], d["ds_fx"], c["f0"], c["f1"], c["w"]),
                             out, only)
        buf3, chan, idx = dr.buf3, dr.chan, dr.idx
        clamped = np.zeros(self.lines.size, dtype=np.int64)
        ker = kernels.cpu_kernel(cfg.kernel)
        if ker == "numba" and (self._scratch is None or self._scratch.shape != buf3.shape):
            self._scratch = np.zeros(buf3.shape, dtype=np.uint8)
        for plane_i, lfs in enumerate(self._seq_planes):
            ch = chan[idx] if len(self._seq_planes) == 1 else np.full(idx.size, plane_i,
                                                                      np.int64)
            clamped[idx] += render_seq_lines_fixed(
                lfs, buf3, self.lines[idx], self.rows[idx], d["s0_fx"][idx], d["ds_fx"][idx],
                ch, c["f0"][idx], c["f1"][idx], c["w"][idx], self.x_off, self.xa, self.xb,
                fx.frac_bits, fx.weight_bits, cfg.blend == "nearest", ker, self._scratch)
        _linedraw.end(self, dr, only)
        return dr.out, clamped, dr.reused

    # -- the ideal image ------------------------------------------------------------------
    def ideal_image(self, frame: int, truth: PoseTimeline, *,
                    by_sample_time: bool = False) -> np.ndarray:
        """The zero-latency ideal frame (float64): each pixel shows the view of the true eye
        at its photon time, of the content at the true content time of its line's middle
        photon time: exact through the sequence's ``scene(s, x, y, t_s)`` where it has one,
        else the two stored frames around that time blended linearly in float64."""
        cfg, g, sq = self.config, self.seq.geometry, self.seq
        eye = self.line_eyes(frame)
        x = np.arange(self.xa, self.xb, dtype=np.int64)
        ph = self.photon_ns(frame, x)
        lp, rp, _ = truth.interpolate(ph, by_sample_time=by_sample_time)
        e = eye[:, None, None]
        ep = np.where(e == EYE_LEFT, lp, np.where(e == EYE_RIGHT, rp, 0.5 * (lp + rp)))
        s0, ds, _ = eye_coefficients(ep, g, min_eye_z_m=cfg.min_eye_z_m)
        s = np.clip(s0 + ds * x[None, :], 0.0, g.n_views - 1.0)
        true = ph[:, 0] + (ph[:, -1] - ph[:, 0]) // 2 - self.content_origin_ns
        img = np.zeros(self.shape, dtype=np.float64)
        img3 = img.reshape(img.shape[0], img.shape[1], -1)
        chan = np.where(eye == EYE_RIGHT, 1, 0) if cfg.stereo else np.zeros(eye.size, int)
        r = self.rows[:, None]
        f, w = sq.clock.index(true, 16)
        frac = (w / 65536.0)[:, None]
        if sq.end == "hold":
            frac = np.where(((f < 0) | (f >= sq.n_frames - 1))[:, None], 0.0, frac)
            f = np.clip(f, 0, sq.n_frames - 1)
        fa, fb = sq.wrap(f)[:, None], sq.wrap(f + 1)[:, None]
        i0 = np.minimum(np.floor(s).astype(np.int64), g.n_views - 2)
        fs = s - i0
        for pi, lfs in enumerate(self._seq_planes):
            if sq.scene is not None and not sq.is_color:
                v = sq.scene(s, x[None, :], r, (self._stored_time_ns(true) / 1e9)[:, None])
            else:
                va = lfs[fa, i0, r, x] * (1 - fs) + lfs[fa, i0 + 1, r, x] * fs
                vb = lfs[fb, i0, r, x] * (1 - fs) + lfs[fb, i0 + 1, r, x] * fs
                v = va * (1 - frac) + vb * frac
            ch = chan if len(self._seq_planes) == 1 else np.full(eye.size, pi)
            img3[self.lines[:, None], (x + self.x_off)[None, :], ch[:, None]] = v
        return img

    def _stored_time_ns(self, t_ns: np.ndarray) -> np.ndarray:
        """Content times (float ns) where the stored sequence has them: modulo its length
        (loop) or held at its ends (hold): the scene time the ideal image shows."""
        sq, clk = self.seq, self.seq.clock
        t = np.asarray(t_ns, dtype=np.int64)
        if sq.end == "hold":
            last = float(clk.period) * (sq.n_frames - 1)
            return np.clip(t.astype(np.float64), 0.0, last)
        f, _ = clk.index(t)
        k = (f - sq.wrap(f)).astype(np.float64)  # whole loops, a multiple of F frames
        return t.astype(np.float64) - k * clk.num / clk.den
