"""The LSL source: head or eye poses from a Lab Streaming Layer stream (``lsl://NAME?...``).

The source resolves the stream by name (and ``type`` where given), opens an inlet, reads the
channel layout from the stream's metadata (``desc/channels/channel/label`` and ``unit``) or
from ``layout=`` (:func:`tracker.poses.resolve_layout`), and yields
:class:`~tracker.poses.PoseSamples`: the eye positions, each sample's time on the host's
monotonic clock.

Clock: an LSL timestamp ``ts`` (seconds on the sender's ``local_clock``) becomes
``t_ns = round(ts * 1e9) + round(tc * 1e9) + offset_ns``, where ``tc`` is the inlet's
``time_correction()`` (sender to this host's LSL clock; refreshed once a second while samples
come) and ``offset_ns`` is ``time.monotonic_ns() - local_clock()`` measured at open
(:func:`tracker.lsl_support.local_clock_offset`). :attr:`LslSource.clock_info` holds both
with their jitter, for the trace header. Samples at or before the newest one yielded, and
rows that are not a pose (NaN, a zero quaternion: the tracker lost the target), are dropped
and counted in :attr:`stats`.

Faults: a stream that never appears is a :class:`StreamNotFoundError` naming the stream and
the timeout. A stream that stops yields nothing (a session pauses as on a serial dropout);
the inlet reconnects by itself when the outlet comes back. Silence longer than
``timeout_s + reconnect_s`` is a :class:`~tracker.DisconnectedError`.
"""

from __future__ import annotations

import contextlib
import time
from typing import Any

import numpy as np

from tracker._errors import DisconnectedError, PortError, SourceURLError
from tracker.lsl_support import import_pylsl, local_clock_offset
from tracker.poses import LAYOUTS, PoseSamples, eyes_from_layout, pose_rig, resolve_layout
from tracker.sources.base import Clock, Source

__all__ = ["DEFAULT_IPD_MM", "LslSource", "StreamNotFoundError"]

DEFAULT_IPD_MM = 63.0
#: How often the time correction is refreshed while samples arrive.
_TC_EVERY_NS = 1_000_000_000
#: Longest a read sleeps between polls of the inlet.
_POLL_S = 0.0005


class StreamNotFoundError(PortError):
    """An LSL stream did not appear within the timeout (LSL's missing port)."""


def _labels(info: Any) -> tuple[list[str] | None, list[str] | None]:
    """The channel labels and units a stream declares in ``desc/channels``, or None."""
    ch = info.desc().child("channels").child("channel")
    labels: list[str] = []
    units: list[str] = []
    while not ch.empty():
        labels.append(ch.child_value("label"))
        units.append(ch.child_value("unit"))
        ch = ch.next_sibling()
    if not labels or not all(labels):
        return None, (units if any(units) else None)
    return labels, (units if any(units) else None)


class LslSource(Source):
    """Poses from an LSL stream (see the module notes).

    Parameters
    ----------
    name : str
        The stream's name.
    stream_type : str, optional
        Its type (e.g. ``Mocap``): resolve only a stream of this type.
    layout : {"head", "matrix", "eyes"}, optional
        Where the stream declares no channel labels.
    ipd_mm : float
        Interpupillary distance for a head pose (default 63 mm).
    units : str
        Unit of undeclared position channels (m, cm or mm; default m).
    timeout_s : float
        How long to wait for the stream to appear, and the silence that counts as lost.
    reconnect_s : float
        More silence the inlet is given to reconnect before the source gives up.
    clock : callable, optional
        Host monotonic clock in ns (default ``time.monotonic_ns``; the clock mapping is
        onto ``time.monotonic_ns``, which this should be).
    """

    def __init__(self, name: str, *, stream_type: str | None = None, layout: str | None = None,
                 ipd_mm: float = DEFAULT_IPD_MM, units: str = "m", timeout_s: float = 2.0,
                 reconnect_s: float = 0.0, clock: Clock | None = None, url: str | None = None):
        if not timeout_s > 0:
            raise SourceURLError(f"timeout_s must be > 0, got {timeout_s}")
        if not reconnect_s >= 0:
            raise SourceURLError(f"reconnect_s must be >= 0, got {reconnect_s}")
        if not 0 < ipd_mm < 100:
            raise SourceURLError(f"ipd_mm must be in (0, 100), got {ipd_mm}")
        pylsl = import_pylsl()
        self.name = name
        self.url = url or f"lsl://{name}"
        self.clock = clock or time.monotonic_ns
        self.timeout_s = float(timeout_s)
        self.reconnect_s = float(reconnect_s)
        self.rig = pose_rig(ipd_mm / 1000.0)
        what = f"{self.url}: LSL stream {name!r}"
        pred = f"name='{_quote(name)}'" + (f" and type='{_quote(stream_type)}'"
                                           if stream_type else "")
        found = pylsl.resolve_bypred(pred, 1, self.timeout_s)
        if not found:
            kind = f" of type {stream_type!r}" if stream_type else ""
            raise StreamNotFoundError(
                f"{self.url}: no LSL stream named {name!r}{kind} appeared within "
                f"{self.timeout_s:g} s; start its outlet (on this network), check the name, "
                "or give a longer timeout_s=")
        self._inlet = inlet = pylsl.StreamInlet(found[0], max_buflen=30, recover=True)
        # The stream is there: its handshake (full info, the connection, a first clock
        # estimate: milliseconds, more on a loaded machine) gets at least 5 s.
        wait = max(self.timeout_s, 5.0)
        try:
            info = inlet.info(timeout=wait)
            n_ch = int(info.channel_count())
            if info.channel_format() == pylsl.cf_string:
                raise SourceURLError(f"{what} holds strings (a marker stream), not poses")
            labels, unit_list = _labels(info)
            self.layout, self._order, self._scale = resolve_layout(
                f"{what}", n_ch, labels, unit_list, layout, units)
            self.rate_hz = float(info.nominal_srate()) or 1000.0
            self.source_id = info.source_id()
            inlet.open_stream(timeout=wait)
            tc = float(inlet.time_correction(timeout=wait))
        except (pylsl.util.TimeoutError, pylsl.util.LostError) as e:
            inlet.close_stream()
            raise DisconnectedError(f"{what} was found but did not answer within {wait:g} s "
                                    f"({e})") from None
        except BaseException:
            inlet.close_stream()
            raise
        self._tc_ns = round(tc * 1e9)
        self._tc_at = self.clock()
        self._tc_seen = [self._tc_ns]
        self._off_ns, jitter = local_clock_offset()
        self.clock_info: dict[str, Any] = {
            "kind": "lsl", "stream": name, "source_id": self.source_id,
            "lsl_offset_ns": self._tc_ns + self._off_ns,
            "lsl_offset_jitter_ns": jitter,
            "local_clock_offset_ns": self._off_ns,
            "time_correction_ns": self._tc_ns,
            "layout": self.layout, "channels": n_ch,
            "ipd_m": self.rig.mount.ipd_m}
        self._last_t: int | None = None
        self._k = 0
        self._last_data_ns = self.clock()
        self._dropped_old = 0
        self._dropped_invalid = 0
        self._closed = False

    # -- reading -------------------------------------------------------------------------
    def read(self, max_samples: int | None = None, timeout_s: float | None = None) -> PoseSamples:
        if self._closed:
            raise DisconnectedError(f"{self.url}: source is closed")
        deadline = self.clock() + int((timeout_s or 0) * 1e9)
        limit = 1 << 16 if max_samples is None else max(1, int(max_samples))
        while True:
            # samples_available() never blocks; pull_chunk may, on an inlet whose outlet
            # went away before it sent anything (liblsl 1.18), so it is called only with
            # samples waiting.
            if self._inlet.samples_available() > 0:
                data, ts = self._inlet.pull_chunk(timeout=0.0, max_samples=limit)
                now = self.clock()
                if len(ts):
                    self._last_data_ns = now
                    out = self._to_samples(np.asarray(data, dtype=np.float64),
                                           np.asarray(ts, dtype=np.float64), now)
                    if len(out):
                        return out
            now = self.clock()
            if now - self._last_data_ns > (self.timeout_s + self.reconnect_s) * 1e9:
                raise DisconnectedError(
                    f"{self.url}: no samples from LSL stream {self.name!r} for "
                    f"{self.timeout_s + self.reconnect_s:g} s")
            if now >= deadline:
                return PoseSamples.empty()
            time.sleep(min(_POLL_S, (deadline - now) / 1e9))

    def _refresh_tc(self, now: int) -> None:
        if now - self._tc_at < _TC_EVERY_NS:
            return
        self._tc_at = now
        with contextlib.suppress(Exception):  # keep the last estimate
            self._tc_ns = round(float(self._inlet.time_correction(timeout=0.1)) * 1e9)
            self._tc_seen.append(self._tc_ns)

    def _to_samples(self, data: np.ndarray, ts: np.ndarray, recv_ns: int) -> PoseSamples:
        self._refresh_tc(recv_ns)
        n = ts.size
        dev = np.round(ts * 1e9).astype(np.int64)
        t = dev + (self._tc_ns + self._off_ns)
        vals = data.reshape(n, -1)[:, self._order] * self._scale
        eyes = eyes_from_layout(vals, self.layout, self.rig.mount.ipd_m)
        ok = np.isfinite(eyes).all(axis=1)
        self._dropped_invalid += int(n - ok.sum())
        # Strictly increasing: a sample at or before the newest yielded is dropped.
        prev = self._last_t if self._last_t is not None else -(2**62)
        run = np.maximum.accumulate(np.where(ok, t, -(2**62)))
        newer = ok & (t > np.concatenate([[prev], np.maximum(run[:-1], prev)]))
        self._dropped_old += int(ok.sum() - newer.sum())
        idx = np.flatnonzero(newer)
        if not idx.size:
            return PoseSamples.empty()
        self._last_t = int(t[idx[-1]])
        seq = np.arange(self._k, self._k + idx.size, dtype=np.int64)
        self._k += idx.size
        return PoseSamples.from_eyes(t[idx], np.full(idx.size, recv_ns, dtype=np.int64),
                                     dev[idx], seq, eyes[idx])

    @property
    def stats(self) -> dict[str, Any]:
        return {"samples": self._k, "dropped_not_newer": self._dropped_old,
                "dropped_not_a_pose": self._dropped_invalid,
                "time_correction_ns_min": min(self._tc_seen),
                "time_correction_ns_max": max(self._tc_seen)}

    @property
    def n_joints(self) -> int:
        return 0

    def close(self) -> None:
        if not self._closed:
            self._closed = True
            with contextlib.suppress(Exception):
                self._inlet.close_stream()
        self.exhausted = True


def _quote(s: str) -> str:
    return s.replace("'", "\\'")


def open_lsl(url: str, target: str, q: Any, clock: Clock | None) -> LslSource:
    """``lsl://NAME?type=&layout=&ipd_mm=&units=&timeout_s=&reconnect_s=`` (factory)."""
    stream_type = q.choice("type", None)
    layout = q.choice("layout", None, tuple(LAYOUTS))
    ipd_mm = q.number("ipd_mm", DEFAULT_IPD_MM)
    units = q.choice("units", "m", ("m", "cm", "mm"))
    timeout_s = q.number("timeout_s", 2.0)
    reconnect_s = q.number("reconnect_s", 0.0)
    q.check_unused()
    return LslSource(target, stream_type=stream_type, layout=layout, ipd_mm=ipd_mm,
                     units=units, timeout_s=timeout_s, reconnect_s=reconnect_s, clock=clock,
                     url=url)
