"""The wiring of one trial interval: tracker -> eye poses -> delay line -> JIT renderer.

The libraries do not import each other; this module composes them (the application owns the
wiring, as the architecture says):

* :class:`EyeTrack` holds eye poses at the tracker rate, got from any tracker source through
  the arm's forward kinematics (synthetic sway is inverse-kinematics'd to quantised encoder
  counts and back, so the poses carry the encoders' quantisation);
* :class:`SimulatedDisplay` is a session presenter (``protocols.Presenter``) that runs each
  interval through the whole pipeline in simulated time: a window of the track, the delay
  line at the interval's latency, the JIT simulator per scanline (metrics only by default),
  and reports the measured motion-to-photon latency and swim back to the session, which logs
  them in ``measured_latency_ms`` and ``swim_*_px``.

Time inside an interval is integer nanoseconds from the interval's onset; the simulated
raster starts there. The renderer needs poses up to each line's latch, so an interval of
``D`` seconds shows the ``floor(D / frame)`` frames that it holds whole.
"""

from __future__ import annotations

import dataclasses
import math
import os
from collections.abc import Callable
from dataclasses import dataclass, field
from functools import cache
from pathlib import Path
from typing import Any

import numpy as np

from latency_lab._version import __version__
from protocols import IntervalInfo, IntervalResult
from protocols.config import DEFAULT_CAPTURE_Z_M
from renderer_sim import (
    FrameResult,
    HostLoop,
    JITRenderer,
    LightField,
    LightFieldGeometry,
    PoseTimeline,
    RenderConfig,
    intensity_rmse,
    synthetic_lightfield,
)
from renderer_sim.timing import VideoMode
from tracker import DelayLine, Rig, Samples, TraceWriter, eye_positions, open_source

__all__ = ["BUILTIN_GEOMETRY", "EyeTrack", "SimulatedDisplay", "builtin_lightfield",
           "default_lightfield", "default_renderer", "drawn", "frame_strip", "geometry_info",
           "interval_timelines", "stage_info", "write_interval_trace"]

#: Called after each simulated interval with ``(info, delayed, truth, metrics)``.
IntervalHook = Callable[[IntervalInfo, PoseTimeline, PoseTimeline, dict[str, np.ndarray]], Any]


@dataclass
class EyeTrack:
    """Eye poses at the tracker rate, with the samples they came from.

    Attributes
    ----------
    t_ns : (N,) int64
        Sample times (strictly increasing).
    left_m, right_m : (N, 3) float64
        Eye positions in display coordinates.
    samples : tracker.Samples
        The raw samples (counts), for traces.
    rig : tracker.Rig
    rate_hz : float
    url : str
    """

    t_ns: np.ndarray
    left_m: np.ndarray
    right_m: np.ndarray
    samples: Samples
    rig: Rig
    rate_hz: float
    url: str

    @classmethod
    def from_source(cls, url: str, *, duration_s: float | None = None) -> EyeTrack:
        """Read a finite tracker source (``synthetic://...&duration_s=``, ``replay://``)."""
        with open_source(url) as src:
            samples = src.read_all()
            rig = src.rig
            rate = float(src.rate_hz)
        if duration_s is not None:
            samples = samples[samples.t_ns - samples.t_ns[0] <= round(duration_s * 1e9)]
        if len(samples) < 2:
            raise ValueError(f"{url}: the tracker source gave fewer than 2 samples")
        left, right = eye_positions(samples, rig)  # a pose source carries its eyes
        return cls(np.asarray(samples.t_ns, np.int64), left, right, samples, rig, rate, url)

    def __len__(self) -> int:
        return int(self.t_ns.size)

    @property
    def duration_ns(self) -> int:
        return int(self.t_ns[-1] - self.t_ns[0])


def interval_timelines(track: EyeTrack, start: int, n: int, latency_ns: int, *,
                       pre: int) -> tuple[PoseTimeline, PoseTimeline, np.ndarray]:
    """The delayed and the true pose timelines of track samples ``start .. start + n - 1``.

    Times are shifted so that sample ``start`` is at 0; the delay line is fed from ``pre``
    samples earlier, so that the delayed pose exists from the interval's onset.
    Returns ``(delayed, truth, sample_index)``.
    """
    lo = start - pre
    t = track.t_ns[lo:start + n] - track.t_ns[start]
    poses = np.hstack([track.left_m[lo:start + n], track.right_m[lo:start + n]])
    # Linear: the pose of t - L exactly (hold biases odd multiples of 0.1 ms by 0.1 ms).
    dl = DelayLine(6, int(latency_ns), mode="linear",
                   max_latency_ns=max(int(latency_ns), 1) + 1)
    dl.push(t, poses)
    q = t[pre:]
    d = dl.query(q)
    if not d.valid.all():
        raise ValueError("the delay line had no sample for part of the interval "
                         "(pre-roll shorter than the latency)")
    delayed = PoseTimeline(q, d.pose[:, :3], d.pose[:, 3:], sample_t_ns=d.sample_t_ns)
    truth = PoseTimeline(q, poses[pre:, :3], poses[pre:, 3:])
    return delayed, truth, np.arange(start, start + n)


#: The built-in light field's geometry: the paper's 128 views of 512 x 512 over a 0.3 m
#: view, cameras 5 mm apart, on a capture line at 0.45 m, nearer than the default viewer at
#: 0.6 m (a real lab's rail and chair do not coincide, and where they do the per-pixel step
#: δ is 0: see "The default geometry" in :mod:`protocols.config`).
BUILTIN_GEOMETRY = LightFieldGeometry(capture_z_m=DEFAULT_CAPTURE_Z_M)


@cache
def builtin_lightfield(geometry: LightFieldGeometry = BUILTIN_GEOMETRY) -> LightField:
    """The built-in analytic scene's light field for ``geometry`` (made once, then shared)."""
    return synthetic_lightfield(geometry=geometry)


def default_lightfield() -> LightField:
    """The built-in analytic scene's light field at the paper's size (made once, then shared),
    on the default geometry (:data:`BUILTIN_GEOMETRY`)."""
    return builtin_lightfield(BUILTIN_GEOMETRY)


def geometry_info(lf: LightField, mode: VideoMode, host: HostLoop,
                  viewing_distance_m: float | None) -> dict[str, Any]:
    """The geometry that a session header and replay's summary record (``geometry``)."""
    g = lf.geometry
    return {
        "video_mode": mode.name, "pixel_clock_hz": mode.pixel_clock_hz,
        "refresh_hz": mode.refresh_hz, "h_active": mode.h_active, "v_active": mode.v_active,
        "viewing_distance_m": viewing_distance_m, "capture_z_m": g.capture_z_m,
        "pixel_pitch_m": g.pixel_pitch_m, "camera_spacing_m": g.camera_spacing_m,
        "display_width_m": g.pixel_pitch_m * mode.h_active,
        "display_height_m": g.pixel_pitch_m * mode.v_active,
        "host_phase_ns": int(host.phase_ns), "host_period_ns": int(host.period_ns),
        "host_delay_ns": int(host.delay_ns),
    }


def stage_info(renderer: JITRenderer, viewing_distance_m: float | None = None
               ) -> dict[str, Any]:
    """``stimulus`` (the light field's name, shape and geometry) and ``geometry`` of a
    renderer, for a header's ``display`` (a session's stage adds the file and its sha256)."""
    lf = renderer.lf
    return {"stimulus": {"name": lf.name, "shape": list(lf.data.shape),
                         "lightfield_geometry": dataclasses.asdict(lf.geometry)},
            "geometry": geometry_info(lf, renderer.config.mode, renderer.config.host,
                                      viewing_distance_m)}


def default_renderer(lightfield: LightField | None = None, **config: Any) -> JITRenderer:
    """The paper's renderer: VGA at 60 Hz, per-scanline latch, fixed point, mono."""
    lf = lightfield if lightfield is not None else default_lightfield()
    return JITRenderer(lf, RenderConfig(**config))


def drawn(res: FrameResult) -> np.ndarray:
    """The image of a frame rendered with its pixels (a metrics-only frame has none)."""
    if res.image is None:
        raise ValueError(f"frame {res.frame} was rendered metrics-only and has no image")
    return res.image


def write_interval_trace(path: Path, samples: Samples, left_m: np.ndarray, right_m: np.ndarray,
                         *, rig: Rig, rate_hz: float, source: str, info: IntervalInfo) -> None:
    """One interval's tracker trace; its header names the trial, the interval and the latency."""
    path.parent.mkdir(parents=True, exist_ok=True)
    with TraceWriter(path, rig=rig, rate_hz=rate_hz, source=source, overwrite=True,
                     software_version=__version__,
                     extra_meta={"trial": info.trial, "interval": info.interval,
                                 "latency_ms": info.latency_ms,
                                 **({"condition": info.condition} if info.condition
                                    else {})}) as w:
        w.write(samples, left_m, right_m)


@dataclass
class SimulatedDisplay:
    """A session presenter that runs every interval through the delay line and the JIT simulator.

    Parameters
    ----------
    track : EyeTrack
        The head motion; each interval uses a window of it, chosen at random.
    renderer : renderer_sim.JITRenderer, optional
        Default: the VGA per-scanline renderer on the built-in light field's geometry.
    seed : int
        Chooses the windows.
    save_traces : bool
        Write each interval's tracker trace where the session asks (``info.trace_path``).
    on_interval : callable, optional
        Called with ``(info, delayed, truth, metrics)`` after each interval (frame strips).
    """

    track: EyeTrack
    renderer: JITRenderer = field(default_factory=default_renderer)
    seed: int = 0
    save_traces: bool = False
    on_interval: IntervalHook | None = None
    display_info: dict[str, Any] = field(default_factory=dict)

    def __post_init__(self) -> None:
        self._rng = np.random.default_rng([self.seed, 31])
        m = self.renderer.config.mode
        host = self.renderer.config.host
        self.display_info = {
            "mode": "simulated", "video_mode": m.name, "refresh_hz": m.refresh_hz,
            "policy": str(self.renderer.config.policy), "tracker": self.track.url,
            "tracker_rate_hz": self.track.rate_hz, "metrics_only": True,
            "baseline_latency_ms": host.delay_ns / 1e6,
            "baseline_method": "the simulator's host-loop delay (no physical display)",
            "baseline_iqr_ms": 0.0, "baseline_sd_ms": 0.0,
            "display_refresh_hz": m.refresh_hz, "display_refresh_source": "the video mode",
        }
        self.display_info.update(stage_info(self.renderer))

    # -- the presenter protocol -----------------------------------------------------------
    def show(self, kind: str, text: str) -> None:
        return None

    def wait_continue(self, kind: str) -> None:
        return None

    def present_interval(self, info: IntervalInfo) -> IntervalResult:
        rate = self.track.rate_hz
        n = round(info.duration_s * rate)
        lat_ns = round(info.latency_ms * 1e6)
        pre = math.ceil((lat_ns + self.renderer.config.host.delay_ns) * rate / 1e9) + 2
        if pre + n >= len(self.track):
            raise ValueError(f"the eye track ({len(self.track)} samples) is too short for an "
                             f"interval of {n} samples at {info.latency_ms:g} ms")
        start = int(self._rng.integers(pre, len(self.track) - n))
        delayed, truth, idx = interval_timelines(self.track, start, n, lat_ns, pre=pre)
        m = self.renderer.config.mode
        n_frames = int(m.ns_to_ticks(int(delayed.t_ns[-1]))) // m.frame_ticks
        if n_frames < 1:
            raise ValueError(f"an interval of {info.duration_s:g} s holds no complete frame")
        met = self.renderer.metrics(delayed, range(n_frames), truth=truth)
        run = self.renderer.run_summary(met)  # lines latched before the first pose left out
        measured = run["latency_mean_ms"]
        swim = float(np.sqrt(np.mean(met["swim_rms_px"] ** 2)))
        trace = None
        if self.save_traces:
            trace = info.trace_path
            write_interval_trace(Path(info.session_dir) / trace, self.track.samples[idx],
                                 self.track.left_m[idx], self.track.right_m[idx],
                                 rig=self.track.rig, rate_hz=self.track.rate_hz,
                                 source=self.track.url, info=info)
        if self.on_interval is not None:
            self.on_interval(info, delayed, truth, met)
        # Frame timing: every simulated frame is "presented" exactly at its simulated photon
        # times (there is no physical display), so none misses and the lag is 0.
        return IntervalResult(info.latency_ms, measured, swim, trace,
                              {"frames": n_frames, "latency_max_ms": run["latency_max_ms"],
                               "no_pose_lines": run["no_pose_lines"],
                               "clamped_lines": run["clamped_lines"]},
                              frames_presented=n_frames, frames_missed=0,
                              present_lag_median_ms=0.0, present_lag_p95_ms=0.0,
                              present_mode="simulated")


def frame_strip(track: EyeTrack, latencies_ms: list[float], path: str | os.PathLike[str], *,
                renderer: JITRenderer | None = None, at_s: float = 1.0, seed: int = 0
                ) -> dict[str, Any]:
    """Render one frame per latency from the same head motion and save them side by side.

    Each column is a rendered frame (per-scanline viewpoints, the delayed head pose) above
    its difference from the zero-latency ideal frame, so that the image error that latency
    causes while the head moves is visible. Returns the per-latency RMSE and swim.
    """
    r = renderer if renderer is not None else default_renderer()
    rate = track.rate_hz
    m = r.config.mode
    f = max(1, round(at_s * m.refresh_hz))
    n = math.ceil((f + 2) * m.frame_ns * rate / 1e9) + 2
    lat_max = round(max(latencies_ms) * 1e6)
    pre = math.ceil((lat_max + r.config.host.delay_ns) * rate / 1e9) + 2
    # Start where the head moves fastest, so that the difference shows.
    v = np.abs(np.diff(track.left_m[:, 0]))
    lo, hi = pre, len(track) - n - 1
    if hi <= lo:
        raise ValueError("the eye track is too short for a frame strip")
    k = lo + int(np.argmax(v[lo:hi]))
    start = max(lo, k - int(at_s * rate))
    mask = r.view_mask()
    out: dict[str, Any] = {"frame": f, "latencies_ms": list(latencies_ms), "rmse": [],
                           "swim_px": []}
    columns = []
    for lat in latencies_ms:
        delayed, truth, _ = interval_timelines(track, start, n, round(lat * 1e6), pre=pre)
        res = r.render_frame(delayed, f, truth=truth)
        img = drawn(res).astype(np.float64)
        ideal = r.ideal_image(f, truth)
        rmse = intensity_rmse(drawn(res), ideal, mask)
        out["rmse"].append(rmse)
        out["swim_px"].append(float(res.summary["swim_rms_px"]))
        columns.append((img, np.where(mask, img - ideal, 0.0),
                        f"{lat:g} ms: swim {res.summary['swim_rms_px']:.2f} px",
                        f"minus ideal: RMSE {rmse:.1f}"))
    # matplotlib (the analysis extra) only for this figure: a live session, which imports this
    # module for its traces and light field, must run without it. A PNG at 300 dpi and an SVG
    # beside it; the differences on a diverging colour scale centred on 0, with a colour bar.
    from analysis.sim_figures import difference_strip_figure

    p = difference_strip_figure(
        columns, Path(path), limit=60.0,
        title=f"Frame {f} from the same head motion at each latency (per-scanline "
              f"viewpoints, {m.name})")
    out["path"] = str(p)
    return out
