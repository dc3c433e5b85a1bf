"""The raster clock: where the display's scan-out is now, estimated from vblank timestamps.

A display scans its frames out at a fixed refresh period. Given timestamps of vertical blanks
(OML_sync_control or swap timestamps where the driver has them; otherwise the times presents
returned), :class:`RasterClock` fits the refresh period and phase, and answers where the
raster is at a time (frame number, line, fraction of the line), when it reaches a line next,
and when the next vertical blank starts. The line layout is a
:class:`~renderer_sim.timing.VideoMode`'s: each frame scans its ``v_active`` visible lines
first, then ``v_total - v_active`` blanking lines, all lines of equal length.

Pure: it takes timestamps (integer ns) and an injected clock (:data:`renderer_sim.sinks.Clock`,
used only where a query gives no time), and returns integer ns. No GL.

The fit is robust and local:

- Each timestamp is given a frame number by rounding its distance from the last accepted one
  in periods, so a gap of about two or more periods counts missed vblanks
  (:attr:`RasterClock.frames_missed`), not a longer period.
- A timestamp whose residual against the prediction exceeds the tolerance (six robust
  standard deviations of the window's residuals, at least ``min_tolerance_ns``, at most a
  quarter period) is held back. A lone one is an outlier (:attr:`RasterClock.outliers`);
  ``refit_after`` consecutive held-back timestamps that agree with one another are a change
  of refresh rate: the window restarts from them (:attr:`RasterClock.refits`).
- The period is the median of the slopes between timestamps half a window apart; the phase
  is the median of the residuals. Times are computed relative to a recent timestamp, so
  predictions do not drift over hours of frames and stay exact integers.
"""

from __future__ import annotations

import math
import time
from collections import deque
from dataclasses import dataclass

import numpy as np

from renderer_sim._errors import RendererError, RendererInputError
from renderer_sim.timing import VideoMode

__all__ = ["RasterClock", "ScanPosition"]


@dataclass(frozen=True)
class ScanPosition:
    """Where the raster is.

    Attributes
    ----------
    frame : int
        The raster clock's frame number (0 = the frame of its first timestamp; missed vblanks
        are counted).
    line : int
        ``0 <= line < v_total``; lines ``>= v_active`` are the vertical blank.
    fraction : float
        How far into the line, in ``[0, 1)``.
    """

    frame: int
    line: int
    fraction: float


def _median(x: np.ndarray) -> float:
    """The median of a short 1-D array (np.median costs more than the sort itself here)."""
    s = np.sort(x)
    m = s.size // 2
    return float(s[m]) if s.size % 2 else float(s[m - 1] + s[m]) / 2


def _check_int(name: str, v: object, lo: int) -> int:
    if isinstance(v, bool) or not isinstance(v, int | np.integer) or v < lo:
        raise RendererInputError(f"RasterClock {name} must be an integer >= {lo}, got {v!r}")
    return int(v)


class RasterClock:
    """Refresh period and phase fitted from vblank timestamps (see the module notes).

    Parameters
    ----------
    mode : VideoMode
        The line layout (``v_active``, ``v_total``) and the nominal period used until two
        timestamps have been seen.
    clock : callable () -> int
        Host clock in ns, for queries that give no time.
    stamp_line : int
        The raster line a timestamp marks: 0 (default) is the first visible line, as DRM and
        OML_sync_control report the end of the vertical blank; ``mode.v_active`` is the start
        of the vertical blank.
    window : int
        Timestamps kept for the fit (>= 4).
    min_tolerance_ns : int
        Smallest residual that makes a timestamp an outlier.
    refit_after : int
        Consecutive held-back timestamps that mean the refresh rate changed (>= 2).
    refit_every : int
        With a full window, refit after this many accepted timestamps (queries refit at once).
    """

    def __init__(self, mode: VideoMode, *, clock=time.monotonic_ns, stamp_line: int = 0,
                 window: int = 64, min_tolerance_ns: int = 500_000, refit_after: int = 4,
                 refit_every: int = 8) -> None:
        if not isinstance(mode, VideoMode):
            raise RendererInputError(f"RasterClock needs a VideoMode, got {mode!r}")
        self._mode = mode
        self._clock = clock
        self._stamp_line = _check_int("stamp_line", stamp_line, 0)
        if self._stamp_line >= mode.v_total:
            raise RendererInputError(f"RasterClock stamp_line must be < v_total "
                                     f"{mode.v_total}, got {stamp_line}")
        self._window = _check_int("window", window, 4)
        self._min_tol = _check_int("min_tolerance_ns", min_tolerance_ns, 0)
        self._refit_after = _check_int("refit_after", refit_after, 2)
        self._refit_every = _check_int("refit_every", refit_every, 1)
        self._pts: deque[tuple[int, int]] = deque(maxlen=self._window)  # (frame, start ns)
        self._pending: list[int] = []
        self._period = float(mode.frame_ns)
        self._anchor_k = 0
        self._anchor_t = 0
        self._a = 0.0
        self._tol = float(self._min_tol)
        self._dirty = 0
        self.frames_missed = 0
        self.outliers = 0
        self.refits = 0
        self.stamps = 0

    # -- feeding ---------------------------------------------------------------------
    @property
    def mode(self) -> VideoMode:
        return self._mode

    def add_vblank(self, t_ns: int) -> bool:
        """Feed one vblank (or present) timestamp, ns; True if it was accepted into the fit
        (False: held back as a possible outlier or rate change, or not after the last one)."""
        if isinstance(t_ns, bool) or not isinstance(t_ns, int | np.integer):
            raise RendererInputError(f"RasterClock.add_vblank takes integer ns, got {t_ns!r}")
        self.stamps += 1
        t = int(t_ns)  # kept as the time of the stamp line: the fitted period places line 0
        if self._pts:
            k_last, t_last = self._pts[-1]
            n = round((t - t_last) / self._period)
            k = k_last + n
            if n >= 1 and abs(t - self._predict_f(k)) <= self._tol:
                self._accept(k, t)
                self.outliers += len(self._pending)
                self._pending.clear()
                return True
        self._pending.append(t)
        if len(self._pending) >= self._refit_after:
            return self._reseed()
        return False

    def _accept(self, k: int, t: int) -> None:
        self.frames_missed += k - self._pts[-1][0] - 1
        self._pts.append((k, t))
        self._dirty += 1
        if len(self._pts) < self._window or self._dirty >= self._refit_every:
            self._fit()

    def _reseed(self) -> bool:
        """Restart the window from the held-back timestamps if they agree with one another
        (the first timestamps, or a change of refresh rate); True if it did."""
        p = np.asarray(self._pending, dtype=np.int64)
        d = np.diff(p)
        period = float(np.median(d)) if d.size else 0.0
        if period <= 0 or np.any(d <= 0):
            self._pending.pop(0)
            self.outliers += 1
            return False
        mult = np.maximum(1, np.rint(d / period))
        period = float(np.median(d / mult))
        if np.any(np.abs(d - mult * period) > max(self._min_tol, period / 8)):
            self._pending.pop(0)  # they do not agree with one another: wait for more
            self.outliers += 1
            return False
        if self._pts:
            k_last, t_last = self._pts[-1]
            k = k_last + max(1, round((int(p[0]) - t_last) / period))
            self.refits += 1
        else:
            k = 0
        self.frames_missed += int(np.sum(mult - 1))
        self._pts.clear()
        self._pts.append((k, int(p[0])))
        for step, t in zip(mult, p[1:], strict=True):
            k += int(step)
            self._pts.append((k, int(t)))
        self._period = period
        self._pending.clear()
        self._fit()
        return True

    def _fit(self) -> None:
        self._dirty = 0
        kt = np.array(self._pts, dtype=np.int64)
        k, t = kt[:, 0], kt[:, 1]
        ka, ta = int(k[-1]), int(t[-1])
        dk = (k - ka).astype(np.float64)
        dt = (t - ta).astype(np.float64)  # exact: a window spans far less than 2**53 ns
        n = k.size
        if n >= 3:
            lag = n // 2
            self._period = _median((dt[lag:] - dt[:-lag]) / (dk[lag:] - dk[:-lag]))
        elif n == 2:
            self._period = float((dt[1] - dt[0]) / (dk[1] - dk[0]))
        r = dt - self._period * dk
        a = _median(r)
        self._anchor_k, self._anchor_t, self._a = ka, ta, a
        if n >= 4:
            sigma = 1.4826 * _median(np.abs(r - a))
            self._tol = min(max(float(self._min_tol), 6.0 * sigma), self._period / 4)
        else:
            self._tol = min(float(self._min_tol), self._period / 4)

    def _predict_f(self, k: float) -> float:
        return self._anchor_t + self._a + self._period * (k - self._anchor_k)

    def _ready(self) -> None:
        if not self._pts:
            raise RendererError(f"RasterClock: no fit yet; feed at least {self._refit_after} "
                                "consecutive vblank timestamps (add_vblank) before asking "
                                "where the raster is")
        if self._dirty:
            self._fit()

    # -- answers ---------------------------------------------------------------------
    @property
    def period_ns(self) -> int:
        """The fitted refresh period, rounded to ns (the fit keeps fractions of a ns)."""
        self._ready()
        return round(self._period)

    @property
    def period_exact_ns(self) -> float:
        self._ready()
        return self._period

    @property
    def refresh_hz(self) -> float:
        self._ready()
        return 1e9 / self._period

    def line_ns(self, frame: int, line: int) -> int:
        """When the raster reaches the start of ``line`` (``0 <= line <= v_total``; lines past
        ``v_active`` are the blank) of ``frame``, ns."""
        self._ready()
        return self._anchor_t + round(self._a + self._period * (frame - self._anchor_k)
                                      + self._period * (line - self._stamp_line)
                                      / self._mode.v_total)

    def frame_start_ns(self, frame: int) -> int:
        """When ``frame``'s first visible line starts, ns."""
        return self.line_ns(frame, 0)

    def _now(self, t_ns: int | None) -> int:
        return int(self._clock()) if t_ns is None else int(t_ns)

    def position(self, t_ns: int | None = None) -> ScanPosition:
        """Where the raster is at ``t_ns`` (default: the clock now)."""
        t = self._now(t_ns)
        self._ready()
        k = self._anchor_k + math.floor((t - self._anchor_t - self._a) / self._period)
        while self.frame_start_ns(k + 1) <= t:
            k += 1
        while self.frame_start_ns(k) > t:
            k -= 1
        vt = self._mode.v_total
        x = (t - self.frame_start_ns(k)) * vt / self._period
        line = min(int(x), vt - 1)
        while line > 0 and self.line_ns(k, line) > t:
            line -= 1
        while line < vt - 1 and self.line_ns(k, line + 1) <= t:
            line += 1
        t0, t1 = self.line_ns(k, line), self.line_ns(k, line + 1)
        frac = (t - t0) / (t1 - t0) if t1 > t0 else 0.0
        return ScanPosition(k, line, min(max(frac, 0.0), math.nextafter(1.0, 0.0)))

    def next_line_ns(self, line: int, t_ns: int | None = None) -> int:
        """The first time at or after ``t_ns`` (default: now) that the raster reaches the
        start of ``line`` (``0 <= line < v_total``), ns: in the current frame if the raster
        has not passed it yet, else in the next."""
        if isinstance(line, bool) or not isinstance(line, int | np.integer) or not (
                0 <= line < self._mode.v_total):
            raise RendererInputError(f"line must be an integer in [0, {self._mode.v_total}), "
                                     f"got {line!r}")
        t = self._now(t_ns)
        p = self.position(t)
        c = self.line_ns(p.frame, int(line))
        return c if c >= t else self.line_ns(p.frame + 1, int(line))

    def next_vblank_ns(self, t_ns: int | None = None) -> int:
        """The start of the next vertical blank at or after ``t_ns`` (default: now), ns."""
        t = self._now(t_ns)
        p = self.position(t)
        c = self.line_ns(p.frame, self._mode.v_active)
        return c if c >= t else self.line_ns(p.frame + 1, self._mode.v_active)
