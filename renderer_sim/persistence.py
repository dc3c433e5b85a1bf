"""The display's temporal response: what a line's light does after the raster writes it.

The paper's display is a CRT, whose phosphor flashes and decays within a millisecond or two,
and it leaves that decay out. A modern panel holds each picture for the whole refresh
(sample and hold: LCD, OLED), with transitions of a few milliseconds on an LCD, or flashes
it for part of the refresh (strobing, black-frame insertion). While the light of a line
lasts, the head -- and the eye that pursues the scene -- moves on, so what is *perceived* is
the drawn position averaged over the light's duration, smeared by the motion.

:class:`DisplayResponse` is the light that a line emits after it is written, as a weight
``h(tau)`` over ``tau >= 0`` (normalised to unit area):

``impulse``
    All of it at once (``h = delta``): the simulator's own model; the results are the
    frame's swim.
``crt:TAU_MS``
    Phosphor decay, ``h(tau) = exp(-tau / TAU)`` (cut at ``12 TAU``, where less than 1e-5 of
    the light is left; the weights are normalised over the cut).
``hold`` or ``hold:RISE_MS[,FALL_MS]``
    Sample and hold for one refresh period ``T``: ``h = 1`` on ``[0, T)``; with an LCD's
    transitions, the new picture rises as ``1 - exp(-tau / RISE)`` and, once the next
    picture replaces it at ``T``, falls as ``exp(-(tau - T) / FALL)`` (FALL defaults to RISE).
``strobe:DUTY``
    A backlight flash (black-frame insertion) for ``DUTY * T`` after the line is written,
    ``0 < DUTY <= 1``.
``measured:FILE``
    A measured response: a CSV of ``t_ms,weight`` rows (a photodiode trace of one flash),
    resampled linearly.

:func:`perceived` integrates, for every line of a frame's log, the swim (the screen-space
error of the reference point at ``swim_depth_m``) over the response: the true eye moves on
during ``tau``, the drawn picture does not. It gives per line the light-weighted mean error
(``error_px``, what the eye sees on average), its weighted standard deviation
(``blur_px``: the smear of sample-and-hold motion blur), and the response's centroid
(``delay_ms``: the latency the persistence adds on top of motion to photon, for a steady
motion). With ``impulse`` the error is the frame's ``swim_px`` to rounding; for a head
moving at a steady speed ``v`` on screen, ``hold`` gives ``swim(0) - v T / 2`` and
``blur = v T / sqrt(12)``, ``crt:TAU`` gives ``swim(0) - v TAU`` (tested).

The geometry is the simulator's own (the paper's): a point at ``(swim_x_m, swim_depth_m)``
seen from an eye ``E`` is drawn at ``x = e_x + (p_x - e_x) e_z / (e_z - p_z)``; it is written
here again from that formula, with its own interpolation of the true head path, so that a
convention error in either would show as a disagreement.
"""

from __future__ import annotations

import csv
import math
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from renderer_sim._errors import RendererInputError
from renderer_sim.simulator import LineLog, RenderConfig
from renderer_sim.timeline import PoseTimeline

__all__ = ["RESPONSE_FORMS", "DisplayResponse", "Perceived", "parse_response", "perceived"]

#: The valid ``--display-response`` forms, for messages.
RESPONSE_FORMS = ("impulse, crt:TAU_MS, hold, hold:RISE_MS[,FALL_MS], strobe:DUTY (0 < DUTY "
                  "<= 1) or measured:FILE.csv (t_ms,weight rows)")
#: The exponential responses are cut where less than exp(-12) of their light is left.
_CUT_TAUS = 12.0


@dataclass(frozen=True)
class DisplayResponse:
    """The light a line emits after it is written (module notes). Times in ms."""

    kind: str
    tau_ms: float = 0.0
    rise_ms: float = 0.0
    fall_ms: float = 0.0
    duty: float = 1.0
    curve: tuple[tuple[float, float], ...] = ()
    text: str = "impulse"

    def __str__(self) -> str:
        return self.text

    def weights(self, period_ns: float, samples: int = 96) -> tuple[np.ndarray, np.ndarray]:
        """``(tau_ns, w)``: the response on ``samples`` midpoints of its support, as float
        ns offsets and weights that sum to 1 (midpoint rule). ``period_ns`` is the refresh
        period ``T`` (hold and strobe)."""
        if not period_ns > 0:
            raise RendererInputError(f"the refresh period must be > 0 ns, got {period_ns!r}")
        if self.kind == "impulse":
            return np.zeros(1), np.ones(1)
        ms = 1e6
        if self.kind == "crt":
            end = _CUT_TAUS * self.tau_ms * ms
        elif self.kind == "hold":
            end = period_ns + (_CUT_TAUS * self.fall_ms * ms if self.fall_ms > 0 else 0.0)
        elif self.kind == "strobe":
            end = self.duty * period_ns
        else:  # measured
            end = self.curve[-1][0] * ms
        edges = np.linspace(0.0, end, samples + 1)
        tau = 0.5 * (edges[:-1] + edges[1:])
        if self.kind == "crt":
            h = _decay(tau, self.tau_ms * ms)
        elif self.kind == "hold":
            rise = (1.0 - _decay(np.minimum(tau, period_ns), self.rise_ms * ms)
                    if self.rise_ms > 0 else np.ones_like(tau))
            h = rise
            if self.fall_ms > 0:  # after T the level reached falls
                top = (1.0 - float(_decay(np.array([period_ns]), self.rise_ms * ms)[0])
                       if self.rise_ms > 0 else 1.0)
                fall = top * _decay(np.maximum(tau - period_ns, 0.0), self.fall_ms * ms)
                h = np.where(tau >= period_ns, fall, rise)
        elif self.kind == "strobe":
            h = np.ones_like(tau)
        else:
            t = np.array([c[0] for c in self.curve]) * ms
            h = np.interp(tau, t, np.array([c[1] for c in self.curve]))
        total = float(h.sum())
        if not total > 0:
            raise RendererInputError(f"display response {self}: it emits no light")
        return tau, h / total


def _decay(t: np.ndarray, tau: float) -> np.ndarray:
    """``exp(-t / tau)`` for ``t >= 0``, without underflow (0 beyond 600 time constants)."""
    x = t / tau
    return np.where(x < 600.0, np.exp(-np.minimum(x, 600.0)), 0.0)


def _float(text: str, what: str) -> float:
    try:
        v = float(text)
    except ValueError:
        raise RendererInputError(f"--display-response {what}: {text!r} is not a number; "
                                 f"use {RESPONSE_FORMS}") from None
    if not math.isfinite(v):
        raise RendererInputError(f"--display-response {what}: {text!r} is not finite")
    return v


def _read_curve(path: str) -> tuple[tuple[float, float], ...]:
    p = Path(path)
    try:
        text = p.read_text(encoding="utf-8")
    except OSError as e:
        raise RendererInputError(f"--display-response measured:{path}: {e.strerror or e}"
                                 ) from None
    rows: list[tuple[float, float]] = []
    for i, row in enumerate(csv.reader(text.splitlines()), start=1):
        if not row or row[0].strip().startswith("#"):
            continue
        if len(row) != 2:
            raise RendererInputError(f"{p}: line {i}: need two columns t_ms,weight, got "
                                     f"{len(row)}")
        try:
            t, w = float(row[0]), float(row[1])
        except ValueError:
            if not rows and i == 1:
                continue  # a header line
            raise RendererInputError(f"{p}: line {i}: {row!r} are not numbers") from None
        if not (math.isfinite(t) and math.isfinite(w)) or t < 0 or w < 0:
            raise RendererInputError(f"{p}: line {i}: t_ms and weight must be finite and "
                                     f">= 0, got {row!r}")
        if rows and t <= rows[-1][0]:
            raise RendererInputError(f"{p}: line {i}: t_ms must increase ({t:g} after "
                                     f"{rows[-1][0]:g})")
        rows.append((t, w))
    if len(rows) < 2 or rows[-1][0] <= 0 or not any(w > 0 for _, w in rows):
        raise RendererInputError(f"{p}: a measured response needs at least two rows over a "
                                 "time > 0 and some light")
    return tuple(rows)


def parse_response(text: str) -> DisplayResponse:
    """``impulse``, ``crt:TAU_MS``, ``hold[:RISE_MS[,FALL_MS]]``, ``strobe:DUTY`` or
    ``measured:FILE`` as a :class:`DisplayResponse`; anything else is a one-line
    :class:`RendererInputError` naming ``--display-response`` and the valid forms."""
    if not isinstance(text, str):
        raise RendererInputError(f"--display-response must be text, got {text!r}")
    kind, _, arg = text.strip().partition(":")
    if kind == "impulse" and not arg:
        return DisplayResponse("impulse", text=text)
    if kind == "crt" and arg:
        tau = _float(arg, text)
        if not tau > 0:
            raise RendererInputError(f"--display-response {text}: the decay must be > 0 ms")
        return DisplayResponse("crt", tau_ms=tau, text=text)
    if kind == "hold":
        parts = [p for p in arg.split(",")] if arg else []
        if len(parts) > 2:
            raise RendererInputError(f"--display-response {text}: use hold:RISE_MS[,FALL_MS]")
        rise = _float(parts[0], text) if parts else 0.0
        fall = _float(parts[1], text) if len(parts) > 1 else rise
        if rise < 0 or fall < 0:
            raise RendererInputError(f"--display-response {text}: transition times must be "
                                     ">= 0 ms")
        return DisplayResponse("hold", rise_ms=rise, fall_ms=fall, text=text)
    if kind == "strobe" and arg:
        duty = _float(arg, text)
        if not 0 < duty <= 1:
            raise RendererInputError(f"--display-response {text}: the duty must be in (0, 1]")
        return DisplayResponse("strobe", duty=duty, text=text)
    if kind == "measured" and arg:
        return DisplayResponse("measured", curve=_read_curve(arg), text=text)
    raise RendererInputError(f"--display-response {text!r}: use {RESPONSE_FORMS}")


@dataclass(frozen=True)
class Perceived:
    """Per drawn line of a frame (module notes): ``error_px`` the light-weighted mean swim,
    ``blur_px`` its weighted standard deviation, both in screen pixels; ``delay_ms`` the
    response's centroid (the same for every line)."""

    error_px: np.ndarray
    blur_px: np.ndarray
    delay_ms: float

    @property
    def error_rms_px(self) -> float:
        return float(np.sqrt(np.mean(self.error_px ** 2)))

    @property
    def blur_rms_px(self) -> float:
        return float(np.sqrt(np.mean(self.blur_px ** 2)))


def _eye(timeline: PoseTimeline, t: np.ndarray, eye: np.ndarray) -> tuple[np.ndarray, ...]:
    """x and z of each line's eye (0 left, 1 right, 2 their midpoint) at times ``t`` (lines
    x samples), linear between the path's samples and held beyond its ends."""
    key = timeline.t_ns.astype(np.float64)
    out = []
    for axis in (0, 2):
        lv = np.interp(t, key, timeline.left_m[:, axis])
        rv = np.interp(t, key, timeline.right_m[:, axis])
        e = eye.reshape(eye.shape + (1,) * (t.ndim - eye.ndim))
        out.append(np.where(e == 0, lv, np.where(e == 1, rv, 0.5 * (lv + rv))))
    return out[0], out[1]


def _drawn_at(ex: np.ndarray, ez: np.ndarray, cfg: RenderConfig) -> np.ndarray:
    """Where the reference point is drawn for an eye at (ex, ez): the paper's geometry."""
    ez = np.maximum(ez, cfg.min_eye_z_m)
    return ex + (cfg.swim_x_m - ex) * ez / (ez - cfg.swim_depth_m)


def perceived(log: LineLog, truth: PoseTimeline, cfg: RenderConfig, pitch_m: float,
              response: DisplayResponse, *, samples: int = 96) -> Perceived:
    """The perceived error of every drawn line of ``log`` under ``response`` (module notes).

    ``truth`` is the true head path (by sample time, as the simulator's metrics take it),
    ``pitch_m`` the display's pixel pitch. The drawn eye is the true one at the line's
    sample time; the seen one the true eye at ``t_mid + tau``, ``t_mid`` the scan-out of the
    line's middle pixel.
    """
    if not pitch_m > 0:
        raise RendererInputError(f"the pixel pitch must be > 0 m, got {pitch_m!r}")
    tau, w = response.weights(cfg.mode.frame_ns, samples)
    first = log.photon_t_ns
    last = log.sample_t_ns + log.latency_last_ns  # the last pixel's photon time
    mid = (first + (last - first) // 2).astype(np.float64)
    ux, uz = _eye(truth, log.sample_t_ns.astype(np.float64), log.eye)
    drawn = _drawn_at(ux, uz, cfg)
    tx, tz = _eye(truth, mid[:, None] + tau[None, :], log.eye)
    err = (drawn[:, None] - _drawn_at(tx, tz, cfg)) / pitch_m
    mean = err @ w
    var = np.maximum((err - mean[:, None]) ** 2 @ w, 0.0)
    return Perceived(mean, np.sqrt(var), float(tau @ w) / 1e6)
