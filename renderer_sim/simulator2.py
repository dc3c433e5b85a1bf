"""The just-in-time renderer of a 2-axis light field (vertical parallax).

:class:`JITRenderer2` is :class:`~renderer_sim.simulator.JITRenderer` for a
:class:`~renderer_sim.lightfield2.LightField2`: at each horizontal sync the hardware latches
``(s0, ds)`` as before and ``(t0, dt)`` beside them (:mod:`renderer_sim.geometry2`), in the same
fixed point, and the kernel blends four views (:mod:`renderer_sim.kernels2`). Every update
policy (``pixel``, ``scanline``, ``lines:N``, ``frame:K``), mono and anaglyph stereo, metrics-
only mode and frameslices (``lines=``) work as for the 1-axis renderer; ``kernel="gl"`` draws
latched policies with :mod:`renderer_sim.gl_kernel2` (bit-exact; blend weights of at most 11
bits), the pixel policy on the CPU. :class:`~renderer_sim.live.LiveRenderer`'s in-place window
drawing is 1-axis only.

Metrics in two axes: beside the 1-axis columns (``s_err_*``, ``swim_*``, unchanged) each line
has the vertical registration error ``t_err_rms``/``t_err_max`` (camera rows) and the vertical
swim ``swim_v_px`` of the point ``(swim_x_m, swim_y_m, swim_depth_m)``: how far, in screen
pixels, it is drawn above or below where it should be. ``clamped_lines`` counts lines outside
the view grid in either axis.

A field of one row (:meth:`LightField2.from_lightfield`) renders exactly the 1-axis frames: the
same pixels, s columns and summaries (tested).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np

from renderer_sim import _linedraw, kernels, kernels2
from renderer_sim import _linetable as _lt
from renderer_sim._errors import RendererInputError
from renderer_sim._linetable2 import TSpec, t_table_numba
from renderer_sim.geometry import eye_coefficients
from renderer_sim.geometry2 import _t_coeffs, screen_y
from renderer_sim.gl_kernel2 import MAX_WEIGHT_BITS
from renderer_sim.lightfield2 import LightField2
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

__all__ = ["T_SUMMARY_COLUMNS", "JITRenderer2", "LineLog2"]

#: Per-frame columns that :meth:`JITRenderer2.metrics` adds to the 1-axis ones.
T_SUMMARY_COLUMNS = ("t_err_rms", "t_err_max", "swim_v_rms_px", "swim_v_max_px")


@dataclass
class LineLog2(LineLog):
    """:class:`LineLog` with the vertical coordinate: ``t0``/``dt`` as used (views),
    ``t0_fx``/``dt_fx`` the registers, the vertical error and swim, and ``t_clamped`` (lines
    whose ``t`` leaves the rows; also in ``view_clamped``)."""

    t0: np.ndarray
    dt: np.ndarray
    t0_fx: np.ndarray
    dt_fx: np.ndarray
    t_err_rms: np.ndarray
    t_err_max: np.ndarray
    swim_v_px: np.ndarray
    t_clamped: np.ndarray


def _summary2(log: LineLog2) -> dict[str, float]:
    out = _summary(log)
    out.update({
        "t_err_rms": float(np.sqrt(np.mean(log.t_err_rms**2))),
        "t_err_max": float(log.t_err_max.max()),
        "swim_v_rms_px": float(np.sqrt(np.mean(log.swim_v_px**2))),
        "swim_v_max_px": float(np.abs(log.swim_v_px).max()),
    })
    return out


def _pick(eye: np.ndarray, left: np.ndarray, right: np.ndarray) -> np.ndarray:
    e = eye[..., None]
    return np.where(e == EYE_LEFT, left, np.where(e == EYE_RIGHT, right, 0.5 * (left + right)))


class JITRenderer2(JITRenderer):
    """The simulated just-in-time renderer of a 2-axis light field.

    Parameters as :class:`JITRenderer`, and ``swim_y_m``: the height of the point whose
    vertical swim is measured (default 0, the screen centre's height).
    """

    def __init__(self, lightfield: LightField2, config: RenderConfig | None = None, *,
                 t0_ns: int = 0, gl_ctx: Any = None, swim_y_m: float = 0.0):
        if not isinstance(lightfield, LightField2):
            raise RendererInputError("lightfield must be a LightField2 (a 2-axis light field), "
                                     f"got {type(lightfield).__name__}")
        cfg = config or RenderConfig()
        if cfg.kernel == "gl" and cfg.fixed is not None \
                and cfg.fixed.weight_bits > MAX_WEIGHT_BITS:
            raise RendererInputError(f"kernel='gl' blends 2-axis light fields with weight_bits "
                                     f"<= {MAX_WEIGHT_BITS}, got FixedPoint.weight_bits="
                                     f"{cfg.fixed.weight_bits}; use kernel='numba'")
        if not np.isfinite(swim_y_m):
            raise RendererInputError(f"swim_y_m must be finite, got {swim_y_m!r}")
        super().__init__(lightfield.row(0), cfg, t0_ns=t0_ns, gl_ctx=gl_ctx)
        self.lf2 = lightfield
        self.swim_y_m = float(swim_y_m)
        src = lightfield.grey() if (cfg.stereo is not None and lightfield.is_color) \
            else lightfield
        self._planes = ([np.ascontiguousarray(src.data[..., c]) for c in range(3)]
                        if src.is_color else [src.data])
        g, fx = lightfield.geometry, cfg.fixed
        m1, m2 = _lt._moments(self.xa, self.xb)
        self._tspec = TSpec(
            rows=self.rows, top_m=g.top_m, pitch=g.pixel_pitch_m, y0=g.y0_m,
            t_spacing=g.t_spacing_m, capture_z=g.capture_z_m, min_z=cfg.min_eye_z_m,
            fixed=fx is not None, one=fx.one if fx else 1, s_limit=fx.s_limit if fx else 1,
            ds_limit=fx.ds_limit if fx else 1, width=g.width_px, xa=self.xa, xb=self.xb,
            n_rows=g.n_rows, m1=m1, m2=m2, swim_z=cfg.swim_depth_m, swim_y=self.swim_y_m)

    # -- the vertical coordinate per line -------------------------------------------------
    def _t_fixed(self, t0: np.ndarray, dt: np.ndarray
                 ) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """(t0 used, dt used, t0_fx, dt_fx, t_clamped) of float coefficients."""
        fx = self.config.fixed
        nr = self.lf2.n_rows
        xa, xb = self.xa, self.xb
        if fx is None:
            z = np.zeros(np.shape(t0), dtype=np.int64)
            e0, e1 = t0 + dt * xa, t0 + dt * (xb - 1)
            out = (np.minimum(e0, e1) < 0) | (np.maximum(e0, e1) > nr - 1.0)
            return t0, dt, z, z.copy(), out & (nr > 1)
        one = float(fx.one)
        lim, dlim = fx.s_limit / one, fx.ds_limit / one
        w1 = max(self.lf2.width - 1, 1)
        end = t0 + dt * (self.lf2.width - 1)
        t0c, endc = np.clip(t0, -lim, lim), np.clip(end, -lim, lim)
        moved = (t0c != t0) | (endc != end)
        dtc = np.clip(np.where(moved, (endc - t0c) / w1, dt), -dlim, dlim)
        t0_fx = np.rint(t0c * one).astype(np.int64)
        dt_fx = np.rint(dtc * one).astype(np.int64)
        e0, e1 = t0_fx + dt_fx * xa, t0_fx + dt_fx * (xb - 1)
        out = (np.minimum(e0, e1) < 0) | (np.maximum(e0, e1) > (nr - 1) * fx.one)
        return t0_fx / one, dt_fx / one, t0_fx, dt_fx, out & (nr > 1)

    def _t_columns(self, used: np.ndarray, true: np.ndarray, rows: np.ndarray
                   ) -> dict[str, np.ndarray]:
        """The t columns of lines drawn for eyes ``used`` whose true eyes were ``true``."""
        g, mz = self.lf2.geometry, self.config.min_eye_z_m
        t0, dt = _t_coeffs(used[..., 1], used[..., 2], g, rows, mz)
        t0u, dtu, t0_fx, dt_fx, tcl = self._t_fixed(t0, dt)
        tt0, dtt = _t_coeffs(true[..., 1], true[..., 2], g, rows, mz)
        m1, m2 = _lt._moments(self.xa, self.xb)
        c, d = t0u - tt0, dtu - dtt
        pitch = g.pixel_pitch_m
        sz = self.config.swim_depth_m
        return {
            "t0": t0u, "dt": dtu, "t0_fx": t0_fx, "dt_fx": dt_fx, "t_clamped": tcl,
            "t_err_rms": np.sqrt(np.maximum(c * c + 2.0 * c * d * m1 + d * d * m2, 0.0)),
            "t_err_max": np.maximum(np.abs(c + d * self.xa), np.abs(c + d * (self.xb - 1))),
            "swim_v_px": (screen_y(used, sz, self.swim_y_m, mz)
                          - screen_y(true, sz, self.swim_y_m, mz)) / pitch,
        }

    def t_table(self, timeline: PoseTimeline, table: _lt.LineTable,
                truth: PoseTimeline | None = None, *, reference: bool = False
                ) -> dict[str, np.ndarray]:
        """The vertical columns (each (F, L)) of a latched line table: the pose each line
        latched (the newest at its host update, as for ``s``) and the true eye at the line's
        middle photon time. The fused numba loop (:mod:`renderer_sim._linetable2`) where the
        kernel is numba's, else (or with ``reference``) the numpy reference."""
        if kernels.cpu_kernel(self.config.kernel) == "numba" and not reference:
            key, tl, tr = self._truth_arrays(timeline, truth)
            return t_table_numba(self._tspec, table.update_ns, table.eye,
                                 table.photon_first_ns, table.photon_last_ns, timeline.t_ns,
                                 timeline.left_m, timeline.right_m, key, tl, tr)
        tl_t = timeline.t_ns
        idx = np.clip(np.searchsorted(tl_t, table.update_ns, side="right") - 1, 0,
                      tl_t.size - 1)
        used = _pick(table.eye, timeline.left_m[idx], timeline.right_m[idx])
        key, tl, tr = self._truth_arrays(timeline, truth)
        phm = table.photon_first_ns + (table.photon_last_ns - table.photon_first_ns) // 2
        lt, rt = _lt._interp(key, tl, tr, phm)
        return self._t_columns(used, _pick(table.eye, lt, rt), self.rows[None, :])

    def metrics(self, timeline: PoseTimeline, frames: range | np.ndarray, *,
                truth: PoseTimeline | None = None, batch: int = 512) -> dict[str, np.ndarray]:
        """:meth:`JITRenderer.metrics` (the same columns, the same numbers for ``s``) and
        :data:`T_SUMMARY_COLUMNS`; ``clamped_lines`` counts lines clamped in ``s`` or ``t``."""
        res = super().metrics(timeline, frames, truth=truth, batch=batch)
        fr = res["frame"]
        cols: dict[str, list[np.ndarray]] = {k: [] for k in (*T_SUMMARY_COLUMNS, "t_only")}
        for i in range(0, fr.size, batch):
            table = self.line_table(timeline, fr[i:i + batch], truth)
            t = self.t_table(timeline, table, truth)
            assert self._spec is not None
            s_cl = _lt.clamped_lines(self._spec, table.s0, table.ds, table.s0_fx, table.ds_fx)
            cols["t_err_rms"].append(np.sqrt(np.mean(t["t_err_rms"]**2, axis=1)))
            cols["t_err_max"].append(t["t_err_max"].max(axis=1))
            cols["swim_v_rms_px"].append(np.sqrt(np.mean(t["swim_v_px"]**2, axis=1)))
            cols["swim_v_max_px"].append(np.abs(t["swim_v_px"]).max(axis=1))
            cols["t_only"].append((t["t_clamped"] & ~s_cl).sum(axis=1).astype(np.float64))
        for k, v in cols.items():
            col = np.concatenate(v) if v else np.zeros(0)
            if k == "t_only":
                res["clamped_lines"] = res["clamped_lines"] + col
            else:
                res[k] = col
        return res

    # -- rendering ------------------------------------------------------------------------
    def render_frame(self, timeline: PoseTimeline, frame: int, *,
                     truth: PoseTimeline | None = None, metrics_only: bool = False,
                     out: np.ndarray | None = None,
                     lines: tuple[int, int] | None = None) -> FrameResult:
        """Render one frame (as :meth:`JITRenderer.render_frame`); its log is a
        :class:`LineLog2` and its summary has :data:`T_SUMMARY_COLUMNS` too."""
        if not isinstance(timeline, PoseTimeline):
            raise RendererInputError("timeline must be a PoseTimeline, got "
                                     f"{type(timeline).__name__}")
        eye = self.line_eyes(frame)
        px: tuple[np.ndarray, np.ndarray] | None = None
        if self._policy.kind == "pixel":
            d = self._pixel_policy(timeline, frame, eye, truth)
            d.update(self._pixel_t(timeline, frame, eye, truth))
            px = (d.pop("s_px_draw"), d.pop("t_px_draw"))
        else:
            tab = self.line_table(timeline, np.array([frame]), truth)
            d = {"latch": tab.latch_ns[0], "update": tab.update_ns[0], "s0": tab.s0[0],
                 "ds": tab.ds[0], "s0_fx": tab.s0_fx[0], "ds_fx": tab.ds_fx[0],
                 "flags": tab.flags[0], "sample_first": tab.sample_ns[0],
                 "sample_last": tab.sample_ns[0], "inj": tab.injected_ns[0],
                 "s_err_rms": tab.s_err_rms[0], "s_err_max": tab.s_err_max[0],
                 "swim": tab.swim_px[0], "ph_first": tab.photon_first_ns[0],
                 "ph_last": tab.photon_last_ns[0]}
            d.update({k: v[0] for k, v in self.t_table(timeline, tab, truth).items()})
        reused = np.zeros(self.lines.size, dtype=bool)
        clamped = np.zeros(self.lines.size, dtype=np.int64)
        image = None
        if not metrics_only:
            image, clamped, reused = self._draw2(eye, d, px, out, self._only(lines))
        s_clamped = self._view_clamped(d, None if px is None else px[0])
        log = LineLog2(
            frame=frame, line=self.lines.copy(), row=self.rows.copy(), eye=eye,
            s0=d["s0"], ds=d["ds"], s0_fx=d["s0_fx"], ds_fx=d["ds_fx"],
            sample_t_ns=d["sample_first"], latch_t_ns=d["latch"], update_t_ns=d["update"],
            photon_t_ns=d["ph_first"], latency_first_ns=d["ph_first"] - d["sample_first"],
            latency_last_ns=d["ph_last"] - d["sample_last"], injected_latency_ns=d["inj"],
            flags=d["flags"], clamped=clamped, reused=reused, s_err_rms=d["s_err_rms"],
            s_err_max=d["s_err_max"], swim_px=d["swim"],
            view_clamped=s_clamped | d["t_clamped"], t0=d["t0"], dt=d["dt"],
            t0_fx=d["t0_fx"], dt_fx=d["dt_fx"], t_err_rms=d["t_err_rms"],
            t_err_max=d["t_err_max"], swim_v_px=d["swim_v_px"], t_clamped=d["t_clamped"])
        return FrameResult(frame, image, log, _summary2(log))

    def _pixel_t(self, timeline: PoseTimeline, frame: int, eye: np.ndarray,
                 truth: PoseTimeline | None) -> dict[str, np.ndarray]:
        """The pixel policy's vertical coordinate: every pixel's own pose and photon time."""
        cfg, g = self.config, self.lf2.geometry
        x = np.arange(self.xa, self.xb, dtype=np.int64)
        ph = self.photon_ns(frame, x)
        lp, rp, _ = timeline.interpolate(ph)
        e = np.broadcast_to(eye[:, None], ph.shape)
        used = _pick(e, lp, rp)
        key, tl, tr = self._truth_arrays(timeline, truth)
        lt, rt = _lt._interp(key, tl, tr, ph)
        true = _pick(e, lt, rt)
        rows = self.rows[:, None]
        t_px, _ = _t_coeffs(used[..., 1], used[..., 2], g, rows, cfg.min_eye_z_m)
        tt, _ = _t_coeffs(true[..., 1], true[..., 2], g, rows, cfg.min_eye_z_m)
        nr = self.lf2.n_rows
        if cfg.fixed is not None:
            one = float(cfg.fixed.one)
            lim = cfg.fixed.s_limit / one
            t_draw = np.rint(np.clip(t_px, -lim, lim) * one).astype(np.int64)
            t_used = t_draw / one
            tcl = ((t_draw < 0) | (t_draw > (nr - 1) * cfg.fixed.one)).any(axis=1)
        else:
            t_draw = t_used = t_px
            tcl = ((t_px < 0) | (t_px > nr - 1.0)).any(axis=1)
        err = t_used - tt
        mid = x.size // 2
        zeros = np.zeros(self.lines.size, dtype=np.int64)
        sz, mz = cfg.swim_depth_m, cfg.min_eye_z_m
        return {
            "t0": t_used[:, 0], "dt": np.zeros(self.lines.size), "t0_fx": zeros,
            "dt_fx": zeros.copy(), "t_clamped": tcl & (nr > 1),
            "t_err_rms": np.sqrt(np.mean(err**2, axis=1)), "t_err_max": np.abs(err).max(axis=1),
            "swim_v_px": (screen_y(used[:, mid], sz, self.swim_y_m, mz)
                          - screen_y(true[:, mid], sz, self.swim_y_m, mz)) / g.pixel_pitch_m,
            "t_px_draw": t_draw,
        }

    def _draw2(self, eye: np.ndarray, d: dict[str, np.ndarray],
               px: tuple[np.ndarray, np.ndarray] | None, out: np.ndarray | None,
               only: np.ndarray | None) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """:meth:`JITRenderer._draw` with ``t``: the same buffer, line reuse and stereo
        rules, the key of a line being its (s0, ds, t0, dt) registers and channel."""
        cfg = self.config
        names = ("s0_fx", "ds_fx", "t0_fx", "dt_fx") if cfg.fixed is not None else \
            ("s0", "ds", "t0", "dt")
        dr = _linedraw.begin(self, eye, tuple(d[k] for k in names), out, only,
                             reuse=px is None)
        buf3, chan, idx = dr.buf3, dr.chan, dr.idx
        clamped = np.zeros(self.lines.size, dtype=np.int64)
        nearest = cfg.blend == "nearest"
        fx = cfg.fixed
        ker = kernels.cpu_kernel(cfg.kernel)
        planes = self._kernel_planes if self._kernel_planes is not None else self._planes
        for plane_i, lf in enumerate(planes):
            ch = chan[idx] if len(planes) == 1 else np.full(idx.size, plane_i, np.int64)
            args = (buf3, self.lines[idx], self.rows[idx])
            if px is not None and fx is not None:
                c = self._pixels_kernel(
                    lf, *args, px[0][idx], px[1][idx], ch, self.x_off, self.xa, self.xb,
                    fx.frac_bits, fx.weight_bits, nearest, ker)
            elif fx is not None and cfg.kernel == "gl":
                c = self._gl_kernel2(plane_i).draw_lines(
                    *args, d["s0_fx"][idx], d["ds_fx"][idx], d["t0_fx"][idx], d["dt_fx"][idx],
                    ch, self.x_off, self.xa, self.xb, fx.frac_bits, fx.weight_bits, nearest)
            elif fx is not None:
                c = self._lines_kernel(
                    lf, *args, d["s0_fx"][idx], d["ds_fx"][idx], d["t0_fx"][idx],
                    d["dt_fx"][idx], ch, self.x_off, self.xa, self.xb, fx.frac_bits,
                    fx.weight_bits, nearest, ker)
            else:
                if px is not None:
                    s, t = px[0][idx], px[1][idx]
                else:
                    s = d["s0"][idx, None] + d["ds"][idx, None] * self._x[None, :]
                    t = d["t0"][idx, None] + d["dt"][idx, None] * self._x[None, :]
                c = kernels2.render_lines_float2(lf, *args, s, t, ch, self.x_off, self.xa,
                                                 self.xb, nearest)
            clamped[idx] += c
        _linedraw.end(self, dr, only)
        return dr.out, clamped, dr.reused

    #: What the fixed-point CPU kernels draw from, where not :attr:`_planes` (a subclass's
    #: compressed planes, :class:`renderer_sim.vq.VQRenderer2`), and the kernels themselves.
    _kernel_planes: list[Any] | None = None
    _lines_kernel = staticmethod(kernels2.render_lines_fixed2)
    _pixels_kernel = staticmethod(kernels2.render_pixels_fixed2)

    def _gl_kernel(self, plane: int) -> Any:
        """The 1-axis GL kernel that :class:`~renderer_sim.live.LiveRenderer` draws into a
        window with: a 2-axis field has none (refused in one line)."""
        raise RendererInputError("drawing in place into a window's frame target is 1-axis "
                                 "only: give LiveRenderer a sink that takes frames, or a "
                                 "1-axis light field")

    def _gl_kernel2(self, plane: int) -> Any:
        """The 2-axis GL kernel of plane ``plane`` (made, the field uploaded, on first use;
        released with the renderer as the 1-axis ones are)."""
        if not self._gl:
            from renderer_sim.gl_kernel2 import GLKernel2

            self._gl.extend(GLKernel2(p, self._gl_ctx) for p in self._planes)
        return self._gl[plane]

    # -- the ideal image ------------------------------------------------------------------
    def ideal_image(self, frame: int, truth: PoseTimeline, *,
                    by_sample_time: bool = False) -> np.ndarray:
        """The zero-latency ideal frame (float64): every pixel shows the field at the true
        eye's ``(s, t)`` at its own photon time; exact for an analytic field (``scene``),
        else the stored views blended bilinearly in float64."""
        cfg, g = self.config, self.lf2.geometry
        eye = self.line_eyes(frame)
        x = np.arange(self.xa, self.xb, dtype=np.int64)
        ph = self.photon_ns(frame, x)
        lp, rp, _ = truth.interpolate(ph, by_sample_time=by_sample_time)
        ep = _pick(np.broadcast_to(eye[:, None], ph.shape), lp, rp)
        s0, ds, _ = eye_coefficients(ep, g.s_geometry, min_eye_z_m=cfg.min_eye_z_m)
        s = np.clip(s0 + ds * x[None, :], 0.0, g.n_cols - 1.0)
        t, _ = _t_coeffs(ep[..., 1], ep[..., 2], g, self.rows[:, None], cfg.min_eye_z_m)
        t = np.clip(t, 0.0, g.n_rows - 1.0)
        img = np.zeros(self.shape, dtype=np.float64)
        img3 = img.reshape(img.shape[0], img.shape[1], -1)
        chan = np.where(eye == EYE_RIGHT, 1, 0) if cfg.stereo else np.zeros(eye.size, int)
        scene = self.lf2.scene if not self.lf2.is_color else None
        r = self.rows[:, None]
        for pi, lf in enumerate(self._planes):
            if scene is not None:
                v = scene(s, t, x[None, :], r)
            else:
                i0 = np.minimum(np.floor(s).astype(np.int64), g.n_cols - 2)
                j0 = np.minimum(np.floor(t).astype(np.int64), max(g.n_rows - 2, 0))
                j1 = np.minimum(j0 + 1, g.n_rows - 1)
                fs, ft = s - i0, t - j0
                top = lf[j0, i0, r, x] * (1 - fs) + lf[j0, i0 + 1, r, x] * fs
                bot = lf[j1, i0, r, x] * (1 - fs) + lf[j1, i0 + 1, r, x] * fs
                v = top * (1 - ft) + bot * ft
            ch = chan if len(self._planes) == 1 else np.full(eye.size, pi)
            img3[self.lines[:, None], (x + self.x_off)[None, :], ch[:, None]] = v
        return img
