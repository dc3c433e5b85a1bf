"""Pairing flashes with photodiode crossings: the board clock fit, per-flash lags, the result.

All pure: arrays of integer nanoseconds in, numbers out. ``latency-lab calibrate photodiode``
composes it with the sensor source (:mod:`tracker.photodiode_source`) and a window.

1. :func:`fit_board_clock` maps the board's counter onto the host clock from frames whose
   send time is their timestamp (beats, crossings) and their host arrival times: a line
   (offset and drift) through the lower envelope of ``arrival - timestamp``.
2. :func:`pair_flashes` pairs the host times at which flashes were presented with the
   crossings (mapped to host time), giving one lag per flash, and counts unmatched flashes
   and spurious crossings.
3. :func:`photodiode_result` makes the ``photodiode.json`` document;
   :func:`load_photodiode_result` reads one back, checked field by field.
"""

from __future__ import annotations

import json
import math
import os
from dataclasses import dataclass
from typing import Any

import numpy as np

from tracker._errors import TrackerFileNotFoundError, TrackerInputError

__all__ = [
    "RESULT_FORMAT",
    "RESULT_VERSION",
    "BoardClock",
    "Pairing",
    "fit_board_clock",
    "lag_stats",
    "load_photodiode_result",
    "pair_flashes",
    "photodiode_result",
]

RESULT_FORMAT = "latency-lab photodiode"
"""The ``format`` field of every ``photodiode.json``."""
RESULT_VERSION = 1
"""The ``version`` field this code writes and the newest it reads."""

_MS = 1e6


def _int_times(a: object, name: str) -> np.ndarray:
    arr = np.asarray(a)
    if arr.ndim != 1:
        raise TrackerInputError(f"{name} must be a 1-D array of integer ns, got shape "
                                f"{arr.shape}")
    if arr.size and not np.issubdtype(arr.dtype, np.integer):
        raise TrackerInputError(f"{name} must hold integer nanoseconds, got dtype {arr.dtype}")
    return arr.astype(np.int64)


# --------------------------------------------------------------------------- the clock fit
@dataclass(frozen=True)
class BoardClock:
    """The board's counter mapped onto the host clock: ``host = device + offset(device)``.

    Attributes
    ----------
    device0_ns : int
        The board time the fit is anchored at (its first point).
    offset0_ns : int
        Integer part of ``host - device`` at ``device0_ns``.
    offset_frac_ns : float
        The rest of the offset there, ns.
    slope : float
        d(host - device)/d(device): ``-slope / (1 + slope)`` is the board's rate error.
    n_points : int
        Frames the fit saw.
    residual_p50_ns, residual_p95_ns : float
        ``arrival - mapped time`` of those frames: the link's delay above its minimum.
    """

    device0_ns: int
    offset0_ns: int
    offset_frac_ns: float
    slope: float
    n_points: int
    residual_p50_ns: float
    residual_p95_ns: float

    @property
    def drift_ppm(self) -> float:
        """The board counter's rate relative to the host's, minus one, in ppm (> 0: fast)."""
        return -self.slope / (1.0 + self.slope) * 1e6

    def to_host(self, device_ns: object) -> np.ndarray:
        """Board times (int ns, unwrapped) to host times (int64 ns)."""
        d = _int_times(device_ns, "device_ns")
        corr = np.round(self.offset_frac_ns + self.slope * (d - self.device0_ns).astype(float))
        return d + self.offset0_ns + corr.astype(np.int64)


def fit_board_clock(device_ns: object, host_ns: object) -> BoardClock:
    """Fit the board-to-host clock map from frames' timestamps and arrival times.

    Parameters
    ----------
    device_ns : (N,) array_like of int
        Board timestamps (unwrapped, ns) of frames sent the moment they were stamped.
    host_ns : (N,) array_like of int
        Host arrival times of the same frames.

    Returns
    -------
    BoardClock

    Raises
    ------
    TrackerInputError
        If the arrays differ in shape or hold no frame.

    Notes
    -----
    ``arrival = true_host_time + delay`` with ``delay >= d_min``, so ``y = arrival - device``
    is ``offset(device) + delay``: every point lies on or above the line ``offset + d_min``.
    The fit is the line below all points that minimises their summed height above it (the
    linear-programming estimate of Moon, Skelly and Towsley, 1999, for one-way delays): the
    edge of the points' lower convex hull that spans their mean ``x``. The map is late by the
    link's minimum delay ``d_min``: tens of µs over a pty, up to ~1 ms over USB full-speed.
    """
    d = _int_times(device_ns, "device_ns")
    h = _int_times(host_ns, "host_ns")
    if d.shape != h.shape:
        raise TrackerInputError(f"device_ns and host_ns differ in shape: {d.shape} and "
                                f"{h.shape}")
    if d.size == 0:
        raise TrackerInputError("device_ns holds no frame: the clock fit needs at least one")
    order = np.lexsort((h - d, d))
    d, h = d[order], h[order]
    d0 = int(d[0])
    y = h - d
    y_ref = int(y.min())
    yr = (y - y_ref).astype(float)
    x = (d - d0).astype(float)
    hull: list[int] = []  # the lower convex hull, left to right (Andrew's monotone chain)
    for i in range(x.size):
        if hull and x[hull[-1]] == x[i]:
            continue  # same x, higher y (sorted so): never on the lower hull
        while len(hull) >= 2:
            o, a_ = hull[-2], hull[-1]
            cross = (x[a_] - x[o]) * (yr[i] - yr[o]) - (yr[a_] - yr[o]) * (x[i] - x[o])
            if cross > 0:
                break
            hull.pop()
        hull.append(i)
    a, b = float(yr[hull[0]]), 0.0
    if len(hull) >= 2:
        hx = x[hull]
        k = int(np.clip(np.searchsorted(hx, x.mean(), side="right") - 1, 0, len(hull) - 2))
        i, j = hull[k], hull[k + 1]
        b = float((yr[j] - yr[i]) / (x[j] - x[i]))
        a = float(yr[i] - b * x[i])
    resid = yr - (a + b * x)
    return BoardClock(device0_ns=d0, offset0_ns=y_ref, offset_frac_ns=a, slope=b,
                      n_points=int(d.size), residual_p50_ns=float(np.percentile(resid, 50)),
                      residual_p95_ns=float(np.percentile(resid, 95)))


# --------------------------------------------------------------------------- pairing
@dataclass(frozen=True)
class Pairing:
    """Flashes paired with crossings.

    Attributes
    ----------
    lag_ns : (F,) ndarray of float64
        Crossing minus flash for each flash, ns; NaN where the flash is unmatched.
    crossing_index : (F,) ndarray of int64
        Index into the crossings of each flash's crossing, -1 where unmatched.
    n_crossings : int
    """

    lag_ns: np.ndarray
    crossing_index: np.ndarray
    n_crossings: int

    @property
    def n_flashes(self) -> int:
        return int(self.lag_ns.size)

    @property
    def n_matched(self) -> int:
        return int(np.count_nonzero(self.crossing_index >= 0))

    @property
    def unmatched_flashes(self) -> int:
        return self.n_flashes - self.n_matched

    @property
    def spurious_crossings(self) -> int:
        """Crossings paired with no flash."""
        return self.n_crossings - self.n_matched

    @property
    def pairing_rate(self) -> float:
        """Matched flashes over flashes (0 with no flash)."""
        return self.n_matched / self.n_flashes if self.n_flashes else 0.0

    @property
    def lags_ns(self) -> np.ndarray:
        """The matched lags, in flash order."""
        return self.lag_ns[self.crossing_index >= 0]


def pair_flashes(flash_t_ns: object, crossing_t_ns: object, *, max_lag_ns: int,
                 tolerance_ns: int | None = None, bin_ns: int = 2_000_000) -> Pairing:
    """Pair each flash with the crossing it caused.

    Parameters
    ----------
    flash_t_ns : (F,) array_like of int
        Host times the flashes were presented, strictly increasing.
    crossing_t_ns : (C,) array_like of int
        Host times of the crossings of the same edge (mapped from the board clock).
    max_lag_ns : int
        A flash's crossing lies in ``[flash, min(flash + max_lag_ns, next flash))``.
    tolerance_ns : int, optional
        Accept a pair only if its lag is within this of the median lag. Default:
        ``max(25 ms, 6 * 1.4826 * MAD)`` of the lags picked: a flash shown a frame late (a
        missed vertical blank at 60 Hz) is real latency, and is kept.
    bin_ns : int
        Width of the histogram bin that finds the typical lag (default 2 ms).

    Returns
    -------
    Pairing

    Notes
    -----
    Every crossing in a flash's window is a candidate lag. The densest ``bin_ns`` cluster of
    all candidate lags gives a first estimate ``L0`` of the lag (spurious crossings spread
    out, true ones pile up); each flash takes its candidate nearest ``L0``; picks farther
    than the tolerance from their median are dropped (the flash is unmatched, the crossing
    spurious).
    """
    f = _int_times(flash_t_ns, "flash_t_ns")
    c = np.sort(_int_times(crossing_t_ns, "crossing_t_ns"))
    if max_lag_ns <= 0:
        raise TrackerInputError(f"max_lag_ns must be positive, got {max_lag_ns}")
    if f.size > 1 and not (np.diff(f) > 0).all():
        raise TrackerInputError("flash_t_ns must be strictly increasing")
    nf = f.size
    lag = np.full(nf, np.nan)
    cidx = np.full(nf, -1, dtype=np.int64)
    if nf == 0 or c.size == 0:
        return Pairing(lag, cidx, int(c.size))
    win_end = np.minimum(f + int(max_lag_ns), np.r_[f[1:], np.iinfo(np.int64).max])
    lo = np.searchsorted(c, f, side="left")
    hi = np.searchsorted(c, win_end, side="left")
    counts = hi - lo
    if counts.sum() == 0:
        return Pairing(lag, cidx, int(c.size))
    owner = np.repeat(np.arange(nf), counts)
    cand = np.concatenate([np.arange(a, b) for a, b in zip(lo, hi, strict=True) if b > a])
    cl = (c[cand] - f[owner]).astype(float)
    s = np.sort(cl)
    dens = np.searchsorted(s, s + bin_ns, side="right") - np.arange(s.size)
    k = int(np.argmax(dens))
    l0 = float(np.median(s[k:k + int(dens[k])]))
    dist = np.abs(cl - l0)
    # Per flash, the candidate nearest l0: sort by (owner, distance), take the first of each.
    order = np.lexsort((dist, owner))
    first = order[np.r_[True, owner[order][1:] != owner[order][:-1]]]
    picked_f, picked_c, picked_l = owner[first], cand[first], cl[first]
    med = float(np.median(picked_l))
    mad = float(np.median(np.abs(picked_l - med)))
    tol = float(tolerance_ns) if tolerance_ns is not None else max(25e6, 6 * 1.4826 * mad)
    ok = np.abs(picked_l - med) <= tol
    lag[picked_f[ok]] = picked_l[ok]
    cidx[picked_f[ok]] = picked_c[ok]
    return Pairing(lag, cidx, int(c.size))


def lag_stats(lags_ns: object) -> dict[str, float | int | None]:
    """Summary of lags in ms: ``n``, ``median_ms``, ``p95_ms``, ``mean_ms``, ``sd_ms`` (ddof
    1; 0 for one lag), ``iqr_ms``, ``min_ms``, ``max_ms``; None values where there are none."""
    a = np.asarray(lags_ns, dtype=float)
    a = a[np.isfinite(a)] / _MS
    keys = ("median_ms", "p95_ms", "mean_ms", "sd_ms", "iqr_ms", "min_ms", "max_ms")
    if a.size == 0:
        return {"n": 0, **dict.fromkeys(keys)}
    q25, q50, q75, q95 = (float(v) for v in np.percentile(a, [25, 50, 75, 95]))
    return {"n": int(a.size), "median_ms": q50, "p95_ms": q95, "mean_ms": float(a.mean()),
            "sd_ms": float(a.std(ddof=1)) if a.size > 1 else 0.0, "iqr_ms": q75 - q25,
            "min_ms": float(a.min()), "max_ms": float(a.max())}


def photodiode_result(rising: Pairing, clock: BoardClock, *, falling: Pairing | None = None,
                      meta: dict[str, Any] | None = None) -> dict[str, Any]:
    """The ``photodiode.json`` document.

    The top level holds the onset (dark-to-light) lags: ``median_ms``, ``p95_ms``,
    ``iqr_ms``, ``sd_ms`` (the spread), ``mean_ms``, ``min_ms``, ``max_ms``, ``n`` (matched
    flashes), ``n_flashes``, ``pairing_rate``, ``unmatched_flashes``, ``spurious_crossings``
    and ``lags_ms`` (one per flash, null where unmatched). ``falling`` holds the same for the
    flashes' ends, ``clock`` the board clock fit, and ``meta`` what the caller adds
    (``format`` and ``version`` are always set).
    """
    def part(p: Pairing) -> dict[str, Any]:
        return {**lag_stats(p.lags_ns), "n_flashes": p.n_flashes,
                "pairing_rate": p.pairing_rate, "unmatched_flashes": p.unmatched_flashes,
                "spurious_crossings": p.spurious_crossings,
                "lags_ms": [None if math.isnan(v) else v / _MS for v in p.lag_ns.tolist()]}

    doc: dict[str, Any] = {"format": RESULT_FORMAT, "version": RESULT_VERSION}
    doc.update(meta or {})
    doc.update(part(rising))
    if falling is not None:
        doc["falling"] = part(falling)
    doc["clock"] = {"drift_ppm": clock.drift_ppm, "points": clock.n_points,
                    "link_delay_p50_us": clock.residual_p50_ns / 1e3,
                    "link_delay_p95_us": clock.residual_p95_ns / 1e3}
    return doc


# --------------------------------------------------------------------------- loading
def load_photodiode_result(path: str | os.PathLike[str]) -> dict[str, Any]:
    """Read a ``photodiode.json`` written by ``latency-lab calibrate photodiode``, checked.

    Returns
    -------
    dict
        The document; ``median_ms``, ``p95_ms``, ``iqr_ms``, ``sd_ms`` are finite and
        non-negative, ``p95_ms >= median_ms``, ``n`` and ``n_flashes`` integers with
        ``1 <= n <= n_flashes``, ``pairing_rate`` in (0, 1].

    Raises
    ------
    TrackerFileNotFoundError
        If the file does not exist.
    TrackerInputError
        If it is not such a document; the one-line message names the file and the field.
    """
    p = os.fspath(path)
    remedy = "; write one with 'latency-lab calibrate photodiode --out FILE'"
    try:
        with open(p, encoding="utf-8") as fh:
            text = fh.read()
    except FileNotFoundError:
        raise TrackerFileNotFoundError(f"{p}: no such photodiode result{remedy}") from None
    except IsADirectoryError:
        raise TrackerInputError(f"{p}: is a folder, not a photodiode result{remedy}") from None
    except UnicodeDecodeError:
        raise TrackerInputError(f"{p}: not a text file, not a photodiode result{remedy}") \
            from None
    try:
        doc = json.loads(text)
    except json.JSONDecodeError as e:
        raise TrackerInputError(f"{p}: not JSON ({e.msg} at line {e.lineno}){remedy}") from None
    if not isinstance(doc, dict):
        raise TrackerInputError(f"{p}: not a photodiode result (a JSON object){remedy}")

    def bad(field: str, why: str) -> TrackerInputError:
        return TrackerInputError(f"{p}: field {field!r} {why}{remedy}")

    if doc.get("format") != RESULT_FORMAT:
        raise bad("format", f"must be {RESULT_FORMAT!r}, got {doc.get('format')!r}")
    v = doc.get("version")
    if not isinstance(v, int) or isinstance(v, bool) or not 1 <= v <= RESULT_VERSION:
        raise bad("version", f"must be an integer 1..{RESULT_VERSION}, got {v!r} (a newer "
                  "latency-lab may read it)")
    for name in ("median_ms", "p95_ms", "iqr_ms", "sd_ms"):
        x = doc.get(name)
        if isinstance(x, bool) or not isinstance(x, int | float) or not math.isfinite(x) \
                or x < 0:
            raise bad(name, f"must be a finite number >= 0, got {x!r}")
    if doc["p95_ms"] < doc["median_ms"]:
        raise bad("p95_ms", f"is below median_ms ({doc['p95_ms']} < {doc['median_ms']})")
    for name in ("n", "n_flashes"):
        x = doc.get(name)
        if isinstance(x, bool) or not isinstance(x, int) or x < 1:
            raise bad(name, f"must be an integer >= 1, got {x!r}")
    if doc["n"] > doc["n_flashes"]:
        raise bad("n", f"exceeds n_flashes ({doc['n']} > {doc['n_flashes']})")
    r = doc.get("pairing_rate")
    if isinstance(r, bool) or not isinstance(r, int | float) or not 0 < r <= 1:
        raise bad("pairing_rate", f"must be a number in (0, 1], got {r!r}")
    return doc
