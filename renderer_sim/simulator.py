"""The just-in-time light-field renderer, simulated at the pixel clock.

:class:`JITRenderer` renders frames of a :class:`~renderer_sim.lightfield.LightField` for a
:class:`~renderer_sim.timeline.PoseTimeline`, line by line, as the hardware of the paper does:
at each horizontal sync it latches the newest coefficients ``(s0, ds)`` the host has
downloaded, and scans the line out at the pixel clock. Every frame comes with a per-line log
and metrics; ``metrics_only`` skips the pixels altogether.

Metrics
-------
For each line, with ``s_used(x)`` the camera coordinate the line was drawn with and
``s_true(x)`` the one for the *true* eye position at the line's photon time (the zero-latency
ideal; the true head path is the timeline indexed by sample time unless given):

* **latency** ``photon - sample`` per pixel (motion to photon): the first and last pixel of a
  line bound it, and its mean over the line is their mean;
* **registration error** in view units: RMS and max over the line of ``s_used(x) - s_true(x)``.
  For latched policies both are linear in x (the true eye is taken at the line's middle photon
  time; the head moves by micrometres within one 25 µs line), so the RMS has a closed form;
* **swim**: how far, in screen pixels, a point at depth ``swim_depth_m`` (negative: behind the
  screen) at ``x = swim_x_m`` is drawn from where it should be: for an eye ``E`` the point is
  drawn at ``x_s(E) = e_x + (p_x - e_x) e_z / (e_z - p_z)``, and swim is
  ``(x_s(E_used) - x_s(E_true)) / pitch``;
* **intensity RMSE** against the ideal image (:meth:`JITRenderer.ideal_image`), on request.

Mono displays the cyclopean eye (the eyes' midpoint). Red/green stereo is interlaced: even
raster lines (``stereo="line"``) or even frames (``"field"``) show the left eye in red, odd
ones the right eye in green.
"""

from __future__ import annotations

import importlib.util
import weakref
from dataclasses import dataclass, field, replace
from typing import Any, Literal

import numpy as np

from renderer_sim import _linedraw, kernels
from renderer_sim import _linetable as _lt
from renderer_sim._errors import MissingDependencyError, RendererInputError
from renderer_sim.geometry import FixedPoint, eye_coefficients
from renderer_sim.gl_kernel import release_kernels
from renderer_sim.lightfield import LightField, raster_offsets
from renderer_sim.timeline import HostLoop, Policy, PoseTimeline, parse_policy
from renderer_sim.timing import VGA_60, VideoMode

__all__ = [
    "FLAG_NO_POSE_YET",
    "FrameResult",
    "JITRenderer",
    "LineLog",
    "RenderConfig",
    "intensity_rmse",
]

#: The latch came before the timeline's first pose; the first pose was held.
FLAG_NO_POSE_YET = 8
EYE_LEFT, EYE_RIGHT, EYE_CENTRE = 0, 1, 2


@dataclass(frozen=True)
class RenderConfig:
    """How to render.

    Attributes
    ----------
    mode : VideoMode
        Video timing (default VGA 640x480 at 60 Hz, 25.175 MHz).
    policy : Policy or str
        ``pixel``, ``scanline`` (the hardware), ``lines:N`` or ``frame:K``.
    stereo : {None, "line", "field"}
        None for mono; red/green interlaced stereo with the eye chosen per line or per field.
    fixed : FixedPoint or None
        The hardware's fixed-point arithmetic, or None for the float64 reference.
    blend : {"linear", "nearest"}
    host : HostLoop
    kernel : {"numba", "numpy", "gl"}
        ``gl`` draws latched policies with the GLSL kernel of :mod:`renderer_sim.gl_kernel`
        (bit-exact with numpy; needs moderngl); the pixel policy and the line tables of
        :meth:`JITRenderer.line_table` are numba's where it is installed.
    min_eye_z_m : float
    reuse_lines : bool
        Skip lines whose latched coefficients equal those of the previous frame.
    swim_depth_m, swim_x_m : float
        The point whose swim is measured.
    """

    mode: VideoMode = VGA_60
    policy: Policy | str = "scanline"
    stereo: Literal["line", "field"] | None = None
    fixed: FixedPoint | None = field(default_factory=FixedPoint)
    blend: Literal["linear", "nearest"] = "linear"
    host: HostLoop = field(default_factory=HostLoop)
    kernel: Literal["numba", "numpy", "gl"] = "numba" if kernels.HAVE_NUMBA else "numpy"
    min_eye_z_m: float = 0.05
    reuse_lines: bool = True
    swim_depth_m: float = -0.1
    swim_x_m: float = 0.0

    def __post_init__(self) -> None:
        object.__setattr__(self, "policy", parse_policy(self.policy))
        if self.stereo not in (None, "line", "field"):
            raise RendererInputError(f"stereo must be None, 'line' or 'field', got {self.stereo!r}")
        if self.blend not in ("linear", "nearest"):
            raise RendererInputError(f"blend must be 'linear' or 'nearest', got {self.blend!r}")
        if self.kernel not in ("numba", "numpy", "gl"):
            raise RendererInputError(f"kernel must be 'numba', 'numpy' or 'gl', got "
                                     f"{self.kernel!r}")
        if self.kernel == "gl" and importlib.util.find_spec("moderngl") is None:
            raise MissingDependencyError("kernel='gl' needs moderngl, which is not installed: "
                                         "pip install 'latency-lab[render]'")
        if self.kernel == "numba" and not kernels.HAVE_NUMBA:
            raise RendererInputError("kernel='numba' needs numba, which is not installed")
        if self.fixed is None and self.kernel in ("numba", "gl"):
            object.__setattr__(self, "kernel", "numpy")  # the float reference is numpy only
        if not isinstance(self.mode, VideoMode):
            raise RendererInputError(f"mode must be a VideoMode, got {type(self.mode).__name__}")
        if not self.min_eye_z_m > 0:
            raise RendererInputError(f"min_eye_z_m must be > 0, got {self.min_eye_z_m}")
        if not np.isfinite(self.swim_depth_m) or self.swim_depth_m >= 0.9 * self.min_eye_z_m:
            raise RendererInputError("swim_depth_m must be finite and behind the nearest eye")


@dataclass
class LineLog:
    """Per-line record of one frame. Arrays have one entry per drawn (visible) raster line.

    ``s0``/``ds`` are the coefficients as used (fixed point converted to views). Times are
    absolute ns. ``latency_first_ns``/``latency_last_ns`` are photon minus sample time of the
    first and last pixel; ``injected_latency_ns`` is the latency applied upstream.
    """

    frame: int
    line: np.ndarray
    row: np.ndarray
    eye: np.ndarray
    s0: np.ndarray
    ds: np.ndarray
    s0_fx: np.ndarray
    ds_fx: np.ndarray
    sample_t_ns: np.ndarray
    latch_t_ns: np.ndarray
    update_t_ns: np.ndarray
    photon_t_ns: np.ndarray
    latency_first_ns: np.ndarray
    latency_last_ns: np.ndarray
    injected_latency_ns: np.ndarray
    flags: np.ndarray
    clamped: np.ndarray
    reused: np.ndarray
    s_err_rms: np.ndarray
    s_err_max: np.ndarray
    swim_px: np.ndarray
    #: Lines that show a view outside the light field (drawn at view 0 or N-1), known from
    #: the coefficients alone (metrics-only frames too); ``clamped`` counts drawn pixels.
    view_clamped: np.ndarray

    def as_columns(self) -> dict[str, np.ndarray]:
        return {k: v for k, v in self.__dict__.items() if isinstance(v, np.ndarray)}


@dataclass
class FrameResult:
    """One rendered frame: the image (None in metrics-only mode), its log and summary."""

    frame: int
    image: np.ndarray | None
    log: LineLog
    summary: dict[str, float]


def _summary(log: LineLog) -> dict[str, float]:
    """A frame's summary. The latency figures leave out the lines latched before the first
    pose (``FLAG_NO_POSE_YET``: they have none; NaN when no line has one)."""
    posed = (log.flags & FLAG_NO_POSE_YET) == 0
    first, last = log.latency_first_ns[posed], log.latency_last_ns[posed]
    some = bool(posed.any())
    nan = float("nan")
    return {
        "latency_mean_ms": float((first + last).astype(np.float64).sum()) / (2e6 * first.size)
        if some else nan,
        "latency_max_ms": float(np.maximum(first, last).max()) / 1e6 if some else nan,
        "latency_min_ms": float(np.minimum(first, last).min()) / 1e6 if some else nan,
        "s_err_rms": float(np.sqrt(np.mean(log.s_err_rms**2))),
        "s_err_max": float(log.s_err_max.max()),
        "swim_rms_px": float(np.sqrt(np.mean(log.swim_px**2))),
        "swim_max_px": float(np.abs(log.swim_px).max()),
        "clamped_pixels": int(log.clamped.sum()),
        "flagged_lines": int(np.count_nonzero(log.flags)),
        "reused_lines": int(log.reused.sum()),
        "lines": int(log.line.size),
        "no_pose_lines": int(np.count_nonzero(~posed)),
        "clamped_lines": int(np.count_nonzero(log.view_clamped)),
    }


class JITRenderer:
    """The simulated just-in-time light-field renderer.

    Parameters
    ----------
    lightfield : LightField
    config : RenderConfig, optional
    t0_ns : int
        Host time of tick 0 (frame 0's first pixel).
    truth : PoseTimeline, optional
        The true head path for the metrics; default: the rendered timeline by sample time.
    gl_ctx : moderngl.Context, optional
        The GL context of ``kernel="gl"`` (a window's); default: a shared headless one, made
        on the first frame drawn.
    """

    def __init__(self, lightfield: LightField, config: RenderConfig | None = None, *,
                 t0_ns: int = 0, gl_ctx: Any = None):
        if not isinstance(lightfield, LightField):
            raise RendererInputError("lightfield must be a LightField, got "
                                     f"{type(lightfield).__name__}")
        self.lf = lightfield
        self.config = config or RenderConfig()
        self.t0_ns = int(t0_ns)
        cfg = self.config
        m = cfg.mode
        g = lightfield.geometry
        if cfg.stereo is not None and lightfield.is_color:
            lightfield = lightfield.grey()  # anaglyph stereo uses the red and green channels
        self._planes = ([np.ascontiguousarray(lightfield.data[..., c]) for c in range(3)]
                        if lightfield.is_color else [lightfield.data])
        self.channels = 3 if (cfg.stereo is not None or lightfield.is_color) else 1
        x_off, y_off = raster_offsets(g.width_px, g.height_px, m.h_active, m.v_active)
        self.x_off, self.y_off = x_off, y_off
        self.xa = max(0, -x_off)
        self.xb = min(g.width_px, m.h_active - x_off)
        lines = np.arange(m.v_active, dtype=np.int64)
        rows = lines - y_off
        vis = (rows >= 0) & (rows < g.height_px)
        self.lines = lines[vis]
        self.rows = rows[vis]
        self._buf: np.ndarray | None = None
        self._prev: tuple[np.ndarray, ...] | None = None
        self._x = np.arange(self.xa, self.xb, dtype=np.float64)
        self._truth_cache: tuple | None = None
        self._gl_ctx = gl_ctx
        self._gl: list[Any] = []  # kernel="gl": one GLKernel per plane, made on first use
        weakref.finalize(self, release_kernels, self._gl)
        # The config's policy, as the Policy that RenderConfig made of it (str or Policy).
        self._policy = pol = parse_policy(cfg.policy)
        fx = cfg.fixed
        self._spec = None if pol.kind == "pixel" else _lt.TableSpec(
            lines=self.lines, stereo=_lt._STEREO[cfg.stereo], policy=_lt._POLICY[pol.kind],
            policy_n=pol.n, h_total=m.h_total, v_total=m.v_total, h_active=m.h_active,
            h_front=m.h_front, clock=m.pixel_clock_hz, t0_ns=self.t0_ns,
            period=cfg.host.period_ns, delay=cfg.host.delay_ns, phase=cfg.host.phase_ns,
            pitch=g.pixel_pitch_m, spacing=g.camera_spacing_m, capture_z=g.capture_z_m,
            left_m=g.left_m, x0=g.x0_m, width=g.width_px, min_z=cfg.min_eye_z_m,
            fixed=fx is not None, frac_bits=fx.frac_bits if fx else 16,
            s_limit=fx.s_limit if fx else 1, ds_limit=fx.ds_limit if fx else 1,
            xa=self.xa, xb=self.xb, x_off=self.x_off, swim_z=cfg.swim_depth_m,
            swim_x=cfg.swim_x_m, n_views=g.n_views)

    def _truth_arrays(self, timeline: PoseTimeline, truth: PoseTimeline | None
                      ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """(key, left, right) of the true head path, cached per timeline object."""
        tag = (id(timeline), id(truth))
        if self._truth_cache is not None and self._truth_cache[:2] == tag:
            return self._truth_cache[2]
        if truth is not None:
            key, left, right = truth.t_ns, truth.left_m, truth.right_m
        else:
            sample = timeline.sample_t_ns
            assert sample is not None  # PoseTimeline puts t_ns where no sample times were given
            key, left, right = sample, timeline.left_m, timeline.right_m
            if np.any(np.diff(key) <= 0):
                key, first = np.unique(key, return_index=True)
                left, right = left[first], right[first]
        arrs = (np.ascontiguousarray(key), np.ascontiguousarray(left),
                np.ascontiguousarray(right))
        # Keep the timelines alive with the cache so that their ids cannot be reused.
        self._truth_cache = (*tag, arrs, timeline, truth)
        return arrs

    def line_table(self, timeline: PoseTimeline, frames: np.ndarray,
                   truth: PoseTimeline | None = None) -> _lt.LineTable:
        """Per-line latch, pose, coefficients and metrics for a batch of frames (latched
        policies), each array (F, L); numba or numpy as ``config.kernel`` says."""
        if self._spec is None:
            raise RendererInputError("the pixel policy has no latched line table")
        key, tl, tr = self._truth_arrays(timeline, truth)
        fr = np.atleast_1d(np.asarray(frames, dtype=np.int64))
        args = (self._spec, fr, timeline.t_ns, timeline.sample_t_ns, timeline.left_m,
                timeline.right_m, key, tl, tr)
        if kernels.cpu_kernel(self.config.kernel) == "numba":
            table, _ = _lt.line_table_numba(*args)
            assert table is not None  # made with lines=True
            return table
        return _lt.line_table_numpy(*args)

    def metrics(self, timeline: PoseTimeline, frames: range | np.ndarray, *,
                truth: PoseTimeline | None = None, batch: int = 512) -> dict[str, np.ndarray]:
        """Metrics-only mode over many frames: per-frame summaries, no pixels fetched.

        Returns a dict of (F,) arrays: ``frame`` and the columns of
        :data:`renderer_sim._linetable.SUMMARY_COLUMNS` (``latency_mean_ms``,
        ``latency_max_ms``, ``s_err_rms``, ``s_err_max``, ``swim_rms_px``, ``swim_max_px``,
        ``flagged_lines``, ``no_pose_lines``, ``clamped_lines``). Latched policies only. The
        latency columns leave out the lines latched before the first pose (NaN for a frame
        that has no other); :meth:`run_summary` pools the frames.
        """
        if not isinstance(timeline, PoseTimeline):
            raise RendererInputError("timeline must be a PoseTimeline, got "
                                     f"{type(timeline).__name__}")
        if self._spec is None:
            raise RendererInputError("metrics-only mode needs a latched policy (not pixel)")
        fr = np.asarray(list(frames) if isinstance(frames, range) else frames, dtype=np.int64)
        key, tl, tr = self._truth_arrays(timeline, truth)
        parts = []
        for i in range(0, fr.size, batch):
            args = (self._spec, fr[i:i + batch], timeline.t_ns, timeline.sample_t_ns,
                    timeline.left_m, timeline.right_m, key, tl, tr)
            if self.config.kernel == "numba":
                parts.append(_lt.line_table_numba(*args, lines=False)[1])
            else:
                parts.append(_lt.summarize_table(_lt.line_table_numpy(*args), self._spec))
        summ = np.concatenate(parts) if parts else np.zeros((0, len(_lt.SUMMARY_COLUMNS)))
        res = {k: summ[:, j] for j, k in enumerate(_lt.SUMMARY_COLUMNS)}
        res["frame"] = fr
        return res

    # -- geometry per line ----------------------------------------------------------------
    @property
    def shape(self) -> tuple[int, ...]:
        m = self.config.mode
        return (m.v_active, m.h_active) if self.channels == 1 else (m.v_active, m.h_active, 3)

    def line_eyes(self, frame: int) -> np.ndarray:
        """Eye shown on each drawn line: 0 left, 1 right, 2 centre (mono)."""
        st = self.config.stereo
        if st is None:
            return np.full(self.lines.size, EYE_CENTRE, dtype=np.int64)
        if st == "line":
            return (self.lines % 2).astype(np.int64)
        return np.full(self.lines.size, frame % 2, dtype=np.int64)

    def reanchor(self, t0_ns: int) -> None:
        """Put tick 0 at host time ``t0_ns`` (a live raster kept on a display's vblanks)."""
        self.t0_ns = int(t0_ns)
        self._spec = None if self._spec is None else replace(self._spec, t0_ns=self.t0_ns)

    def latch_ns(self, frame: int) -> np.ndarray:
        """Host time at which each drawn line latches its coefficients (latched policies)."""
        m = self.config.mode
        pol = self._policy
        if pol.kind == "lines":
            lines = self.lines - self.lines % pol.n
            ticks = m.hsync_tick(frame, lines)
        elif pol.kind == "frame":
            ticks = np.full(self.lines.size, m.hsync_tick(frame - pol.n, 0), dtype=np.int64)
        else:
            ticks = m.hsync_tick(frame, self.lines)
        return self.t0_ns + m.ticks_to_ns(ticks)

    def photon_ns(self, frame: int, x: np.ndarray) -> np.ndarray:
        """Photon times of view columns ``x`` on every drawn line, (L, len(x))."""
        m = self.config.mode
        ticks = m.pixel_tick(frame, self.lines[:, None], np.asarray(x)[None, :] + self.x_off)
        return self.t0_ns + m.ticks_to_ns(ticks)

    # -- rendering --------------------------------------------------------------------------
    def render_frame(self, timeline: PoseTimeline, frame: int, *,
                     truth: PoseTimeline | None = None, metrics_only: bool = False,
                     out: np.ndarray | None = None,
                     lines: tuple[int, int] | None = None) -> FrameResult:
        """Render one frame.

        Parameters
        ----------
        timeline : PoseTimeline
            The (possibly delayed) poses the host sees.
        frame : int
            Frame index; frame 0 starts at ``t0_ns``.
        truth : PoseTimeline, optional
            The true head path for the metrics (default: ``timeline`` by sample time).
        metrics_only : bool
            Compute the log and metrics from the coefficients alone; fetch no pixels.
        out : ndarray, optional
            Frame buffer to draw into. By default an internal buffer is reused and returned:
            it is overwritten by the next call (copy it to keep it). Lines whose
            coefficients did not change since the previous frame are not redrawn.
        lines : (start, stop), optional
            Draw only the drawn lines ``start:stop`` (indices into :attr:`lines`: a
            frameslice); the other lines keep what the buffer held. The log and summary
            cover every line; undrawn lines are marked ``reused``.
        """
        if not isinstance(timeline, PoseTimeline):
            raise RendererInputError("timeline must be a PoseTimeline, got "
                                     f"{type(timeline).__name__}")
        eye = self.line_eyes(frame)
        s_px_draw = None  # per-pixel s for the pixel policy (fixed-point ints or floats)
        if self._policy.kind == "pixel":
            d = self._pixel_policy(timeline, frame, eye, truth)
            s_px_draw = d.pop("s_px_draw")
        else:
            t = self.line_table(timeline, np.array([frame]), truth)
            d = {"latch": t.latch_ns[0], "update": t.update_ns[0], "s0": t.s0[0],
                 "ds": t.ds[0], "s0_fx": t.s0_fx[0], "ds_fx": t.ds_fx[0], "flags": t.flags[0],
                 "sample_first": t.sample_ns[0], "sample_last": t.sample_ns[0],
                 "inj": t.injected_ns[0], "s_err_rms": t.s_err_rms[0],
                 "s_err_max": t.s_err_max[0], "swim": t.swim_px[0],
                 "ph_first": t.photon_first_ns[0], "ph_last": t.photon_last_ns[0]}
        reused = np.zeros(self.lines.size, dtype=bool)
        clamped = np.zeros(self.lines.size, dtype=np.int64)
        image = None
        if not metrics_only:
            image, clamped, reused = self._draw(eye, d["s0"], d["ds"], d["s0_fx"], d["ds_fx"],
                                                s_px_draw, out, self._only(lines))
        log = LineLog(
            frame=frame, line=self.lines.copy(), row=self.rows.copy(), eye=eye,
            s0=d["s0"], ds=d["ds"], s0_fx=d["s0_fx"], ds_fx=d["ds_fx"],
            sample_t_ns=d["sample_first"], latch_t_ns=d["latch"], update_t_ns=d["update"],
            photon_t_ns=d["ph_first"], latency_first_ns=d["ph_first"] - d["sample_first"],
            latency_last_ns=d["ph_last"] - d["sample_last"], injected_latency_ns=d["inj"],
            flags=d["flags"], clamped=clamped, reused=reused, s_err_rms=d["s_err_rms"],
            s_err_max=d["s_err_max"], swim_px=d["swim"],
            view_clamped=self._view_clamped(d, s_px_draw))
        return FrameResult(frame, image, log, _summary(log))

    def _view_clamped(self, d: dict[str, np.ndarray], s_px: np.ndarray | None) -> np.ndarray:
        """Which of a frame's lines show a view outside the light field (clamped)."""
        n = self.lf.geometry.n_views
        fx = self.config.fixed
        if s_px is not None:  # the pixel policy: per-pixel s, fixed-point ints or floats
            top = (n - 1) * fx.one if fx is not None else n - 1.0
            return np.asarray(((s_px < 0) | (s_px > top)).any(axis=1))
        assert self._spec is not None
        return np.asarray(_lt.clamped_lines(self._spec, d["s0"], d["ds"], d["s0_fx"],
                                            d["ds_fx"]))

    def run_summary(self, frames: dict[str, np.ndarray] | list[dict[str, float]]
                    ) -> dict[str, float]:
        """Pool per-frame summaries (:meth:`metrics`' columns, or :meth:`render_frame`
        summaries) into a run's: ``latency_mean_ms`` over every line that latched a pose,
        ``latency_max_ms``, and the counts ``frames``, ``no_pose_lines``, ``clamped_lines``.

        Raises RendererInputError when no line of the run latched a pose: it has no latency.
        """
        keys = ("latency_mean_ms", "latency_max_ms", "no_pose_lines", "clamped_lines")
        if isinstance(frames, list):  # render_frame summaries (of whole frames or slices)
            cols = {k: np.asarray([f[k] for f in frames], dtype=np.float64) for k in keys}
            lines = np.asarray([f.get("lines", self.lines.size) for f in frames], np.float64)
        else:  # metrics() columns: whole frames
            cols = {k: np.asarray(frames[k], dtype=np.float64) for k in keys}
            lines = np.full(cols["no_pose_lines"].size, float(self.lines.size))
        nf = cols["no_pose_lines"].size
        posed = lines - cols["no_pose_lines"]
        if nf == 0 or not (posed > 0).any():
            raise RendererInputError(
                f"no line of the {nf} frames latched a pose: every latch came before the "
                "timeline's first pose (FLAG_NO_POSE_YET), so there is no latency to measure;"
                " use a shallower policy or a longer timeline")
        some = posed > 0
        return {
            "latency_mean_ms": float(np.sum(cols["latency_mean_ms"][some] * posed[some])
                                     / np.sum(posed[some])),
            "latency_max_ms": float(np.max(cols["latency_max_ms"][some])),
            "frames": int(nf),
            "no_pose_lines": int(cols["no_pose_lines"].sum()),
            "clamped_lines": int(cols["clamped_lines"].sum()),
        }

    def _pixel_policy(self, timeline: PoseTimeline, frame: int, eye: np.ndarray,
                      truth: PoseTimeline | None) -> dict[str, np.ndarray]:
        """Ideal just-in-time pixels: every pixel's own pose, at its own photon time."""
        cfg = self.config
        g = self.lf.geometry
        x = np.arange(self.xa, self.xb, dtype=np.int64)
        ph = self.photon_ns(frame, x)
        lp, rp, samp = timeline.interpolate(ph)
        e = eye[:, None, None]
        eyes_px = np.where(e == EYE_LEFT, lp, np.where(e == EYE_RIGHT, rp, 0.5 * (lp + rp)))
        s0p, dsp, flp = eye_coefficients(eyes_px, g, min_eye_z_m=cfg.min_eye_z_m)
        s_px = s0p + dsp * x[None, :]
        mid = x.size // 2
        if cfg.fixed is not None:
            one = float(cfg.fixed.one)
            lim = cfg.fixed.s_limit / one
            s_draw = np.rint(np.clip(s_px, -lim, lim) * one).astype(np.int64)
            s_used = s_draw / one
        else:
            s_draw = s_used = s_px
        key, tlft, trgt = self._truth_arrays(timeline, truth)
        lt, rt = _lt._interp(key, tlft, trgt, ph)
        et = np.where(e == EYE_LEFT, lt, np.where(e == EYE_RIGHT, rt, 0.5 * (lt + rt)))
        s0t, dst, _ = eye_coefficients(et, g, min_eye_z_m=cfg.min_eye_z_m)
        err = s_used - (s0t + dst * x[None, :])
        zeros = np.zeros(self.lines.size, dtype=np.int64)
        return {
            "latch": ph[:, 0], "update": ph[:, 0], "s0": s_used[:, 0] - dsp[:, 0] * x[0],
            "ds": dsp[:, mid], "s0_fx": zeros, "ds_fx": zeros.copy(),
            "flags": np.bitwise_or.reduce(flp, axis=1), "sample_first": samp[:, 0],
            "sample_last": samp[:, -1], "inj": ph[:, 0] - samp[:, 0],
            "s_err_rms": np.sqrt(np.mean(err**2, axis=1)), "s_err_max": np.abs(err).max(axis=1),
            "swim": (_screen_x(eyes_px[:, mid], cfg) - _screen_x(et[:, mid], cfg))
            / g.pixel_pitch_m,
            "ph_first": ph[:, 0], "ph_last": ph[:, -1], "s_px_draw": s_draw,
        }

    def _only(self, lines: tuple[int, int] | None) -> np.ndarray | None:
        """A mask of the drawn lines ``start:stop``, or None for all of them."""
        if lines is None:
            return None
        try:
            a, b = (int(v) for v in lines)
        except (TypeError, ValueError):
            raise RendererInputError(f"lines must be (start, stop), got {lines!r}") from None
        if not 0 <= a < b <= self.lines.size:
            raise RendererInputError(f"lines must be (start, stop) within 0..{self.lines.size}"
                                     f", got {lines!r}")
        mask = np.zeros(self.lines.size, dtype=bool)
        mask[a:b] = True
        return mask

    def _draw(self, eye: np.ndarray, s0: np.ndarray, ds: np.ndarray,
              s0_fx: np.ndarray, ds_fx: np.ndarray, s_px: np.ndarray | None,
              out: np.ndarray | None, only: np.ndarray | None = None
              ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        cfg = self.config
        dr = _linedraw.begin(self, eye, (s0_fx, ds_fx) if cfg.fixed is not None else (s0, ds),
                             out, only, reuse=s_px is None)
        buf3, chan, idx = dr.buf3, dr.chan, dr.idx
        clamped = np.zeros(self.lines.size, dtype=np.int64)
        nearest = cfg.blend == "nearest"
        for plane_i, lf in enumerate(self._planes):
            ch = chan[idx] if len(self._planes) == 1 else np.full(idx.size, plane_i, np.int64)
            if self._policy.kind == "pixel":
                assert s_px is not None  # the pixel policy draws from per-pixel s
                if cfg.fixed is not None:
                    c = kernels.render_pixels_fixed(
                        lf, buf3, self.lines[idx], self.rows[idx], s_px[idx], ch, self.x_off,
                        self.xa, self.xb, cfg.fixed.frac_bits, cfg.fixed.weight_bits,
                        nearest, kernels.cpu_kernel(cfg.kernel))
                else:
                    c = kernels.render_lines_float(lf, buf3, self.lines[idx], self.rows[idx],
                                                   s_px[idx], ch, self.x_off, self.xa,
                                                   self.xb, nearest)
            elif cfg.fixed is not None and cfg.kernel == "gl":
                c = self._gl_kernel(plane_i).draw_lines(
                    buf3, self.lines[idx], self.rows[idx], s0_fx[idx], ds_fx[idx], ch,
                    self.x_off, self.xa, self.xb, cfg.fixed.frac_bits, cfg.fixed.weight_bits,
                    nearest)
            elif cfg.fixed is not None:
                c = kernels.render_lines_fixed(
                    lf, buf3, self.lines[idx], self.rows[idx], s0_fx[idx], ds_fx[idx], ch,
                    self.x_off, self.xa, self.xb, cfg.fixed.frac_bits, cfg.fixed.weight_bits,
                    nearest, cfg.kernel)
            else:
                s = s0[idx, None] + ds[idx, None] * self._x[None, :]
                c = kernels.render_lines_float(lf, buf3, self.lines[idx], self.rows[idx], s,
                                               ch, self.x_off, self.xa, self.xb, nearest)
            clamped[idx] += c
        _linedraw.end(self, dr, only)
        return dr.out, clamped, dr.reused

    def _gl_kernel(self, plane: int) -> Any:
        """The GL kernel of light-field plane ``plane`` (made, and the field uploaded, on
        first use)."""
        if not self._gl:
            from renderer_sim.gl_kernel import GLKernel

            self._gl.extend(GLKernel(p, self._gl_ctx) for p in self._planes)
        return self._gl[plane]

    def render(self, timeline: PoseTimeline, frames: range | int, *,
               truth: PoseTimeline | None = None, metrics_only: bool = False):
        """Iterate :meth:`render_frame` over ``frames`` (a count or a range)."""
        rng = range(frames) if isinstance(frames, int) else frames
        for f in rng:
            yield self.render_frame(timeline, f, truth=truth, metrics_only=metrics_only)

    def pixel_latency_ns(self, log: LineLog) -> np.ndarray:
        """Motion-to-photon latency of every drawn pixel of a logged frame, (L, W) int64.

        ``photon(x) - sample``, with each pixel's exact photon time. For the pixel policy the
        sample time varies along the line; it is interpolated between the first and last
        pixel's (the poses are linear in time there).
        """
        x = np.arange(self.xa, self.xb, dtype=np.int64)
        ph = self.photon_ns(log.frame, x)
        if self._policy.kind != "pixel":
            return ph - log.sample_t_ns[:, None]
        first = log.photon_t_ns - log.latency_first_ns  # sample time of the first pixel
        span = ph[:, -1] - ph[:, 0]
        last = ph[:, -1] - log.latency_last_ns
        w = (ph - ph[:, :1]) / np.where(span > 0, span, 1)[:, None]
        samp = np.rint(first[:, None] + w * (last - first)[:, None]).astype(np.int64)
        return ph - samp

    # -- the ideal image ------------------------------------------------------------------
    def ideal_image(self, frame: int, truth: PoseTimeline, *,
                    by_sample_time: bool = False) -> np.ndarray:
        """The zero-latency ideal frame, float64 grey levels, shaped like the output.

        Every pixel shows the light field at ``s_true`` for the true eye at its own photon
        time. For an analytic light field (``lightfield.scene``) the value is exact;
        otherwise the stored views are blended linearly in float64.
        """
        cfg = self.config
        g = self.lf.geometry
        eye = self.line_eyes(frame)
        x = np.arange(self.xa, self.xb, dtype=np.int64)
        ph = self.photon_ns(frame, x)
        lp, rp, _ = truth.interpolate(ph, by_sample_time=by_sample_time)
        e = eye[:, None, None]
        ep = np.where(e == EYE_LEFT, lp, np.where(e == EYE_RIGHT, rp, 0.5 * (lp + rp)))
        s0, ds, _ = eye_coefficients(ep, g, min_eye_z_m=cfg.min_eye_z_m)
        s = np.clip(s0 + ds * x[None, :], 0.0, g.n_views - 1.0)
        img = np.zeros(self.shape, dtype=np.float64)
        img3 = img.reshape(img.shape[0], img.shape[1], -1)
        chan = np.where(eye == EYE_RIGHT, 1, 0) if cfg.stereo else np.zeros(eye.size, int)
        planes = self._planes
        scene = self.lf.scene if not self.lf.is_color else None
        for pi, lf in enumerate(planes):
            if scene is not None:
                v = scene(s, x[None, :], self.rows[:, None])
            else:
                i0 = np.minimum(np.floor(s).astype(np.int64), g.n_views - 2)
                f = s - i0
                r = self.rows[:, None]
                v = lf[i0, r, x] * (1 - f) + lf[i0 + 1, r, x] * f
            ch = chan if len(planes) == 1 else np.full(eye.size, pi)
            img3[self.lines[:, None], (x + self.x_off)[None, :], ch[:, None]] = v
        return img

    def view_mask(self) -> np.ndarray:
        """Boolean mask of the raster pixels that show the light field (H, W)."""
        m = self.config.mode
        mask = np.zeros((m.v_active, m.h_active), dtype=bool)
        mask[self.lines[:, None], np.arange(self.xa, self.xb)[None, :] + self.x_off] = True
        return mask


def intensity_rmse(image: np.ndarray, ideal: np.ndarray, mask: np.ndarray) -> float:
    """RMS grey-level difference over the masked (H, W) pixels.

    For anaglyph stereo each line shows one channel, so channels are summed first."""
    a = image.astype(np.float64)
    if a.ndim == 3:
        a, ideal = a.sum(axis=2), ideal.sum(axis=2)  # a line shows one channel only
    d = (a - ideal)[mask]
    return float(np.sqrt(np.mean(d**2))) if d.size else 0.0


_never_equal = _linedraw.never_equal  # the subclasses' frame-slice keys use it


def _screen_x(eye: np.ndarray, cfg: RenderConfig) -> np.ndarray:
    ex, ez = eye[..., 0], np.maximum(eye[..., 2], cfg.min_eye_z_m)
    pz = cfg.swim_depth_m
    return ex + (cfg.swim_x_m - ex) * ez / (ez - pz)
