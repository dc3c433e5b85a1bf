"""A session's events and poses out to the Lab Streaming Layer (``session --lsl-markers``,
``--lsl-poses``), so that LabRecorder records them beside the lab's EEG or eye tracking.

Streams (the README's "LSL outlets" section is the spec):

* **markers** -- name ``PREFIX-markers``, type ``Markers``, one ``string`` channel,
  irregular rate. Each marker is one JSON object, ``{"event": NAME, "t_ns": HOST_NS, ...}``
  (:func:`marker_text`, :func:`parse_marker`), stamped with the event's host time.
* **poses** -- name ``PREFIX-poses``, type ``Mocap``, 12 ``double64`` channels at the
  tracker's rate: the left and right eye positions (x, y, z, metres), true, then delayed (the
  pose the display shows at that time: the true pose at ``t`` minus the injected latency; NaN
  where the delay line has no pose yet). Channel labels and units are in the stream's XML
  metadata (``desc/channels``).

``source_id`` is ``PREFIX:sub-ID:ses-N:markers`` (``:poses``): the same for every run of a
session, so that LabRecorder reconnects to a resumed session's streams.

**Time.** An LSL timestamp is the event's (or the sample's) host monotonic time mapped to
:func:`pylsl.local_clock` by :class:`ClockMap`: ``t_lsl = t_ns / 1e9 + offset_s``, with the
offset measured once when the outlets open (the narrowest of a few monotonic / local_clock /
monotonic brackets). Where the bracket holds 0 the two are one clock (on Linux both are
``CLOCK_MONOTONIC``) and the offset is exactly 0. A marker's ``t_ns`` holds the exact host
time as well (the trial log's ``t_trial_start_ns`` and ``t_response_ns`` are these).

**Cost.** The pose pump hands each batch to :meth:`PoseOutlet.push`, which only queues it
(the render thread's cost: a deque append); a thread of the outlet joins the batches and
pushes one chunk every :data:`POSE_CHUNK_S`.

pylsl is imported only here, and only when an outlet is asked for (:func:`require_pylsl`).
"""

from __future__ import annotations

import collections
import json
import math
import threading
import time
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

import numpy as np

from latency_lab._version import __version__
from latency_lab.errors import CLIError
from tracker.lsl_support import INSTALL_HINT, LslNotInstalledError, bracket_offset, import_pylsl

__all__ = ["INSTALL", "MARKER_FORMAT", "POSE_CHANNELS", "ClockMap", "MarkerOutlet",
           "PoseOutlet", "SessionOutlets", "close_outlets", "marker_text", "parse_marker",
           "require_pylsl", "stream_ids"]

#: What installs pylsl.
INSTALL = INSTALL_HINT
#: The marker format's name and version, in the stream's metadata (``desc/format``).
MARKER_FORMAT = "latency-lab-marker-json/1"
#: The pose stream's channels, in order: (label, eye, axis, kind).
POSE_CHANNELS: tuple[tuple[str, str, str, str], ...] = tuple(
    (f"{eye}_eye_{axis}_{kind}", eye, axis, kind)
    for kind in ("true", "delayed") for eye in ("left", "right") for axis in "xyz")
#: The pose outlet's thread pushes the queued samples this often.
POSE_CHUNK_S = 0.02
#: After the last marker, a connected consumer gets this long to receive what is queued
#: (liblsl drops what it has not sent when an outlet is destroyed).
LINGER_S = 0.5


def require_pylsl(flag: str) -> Any:
    """pylsl, imported and made quiet by :func:`tracker.lsl_support.import_pylsl` (liblsl
    logs only fatal errors, unless ``LSLAPICFG`` names a configuration file,
    ``./lsl_api.cfg`` exists or ``LATENCY_LAB_DEBUG`` is set); a :class:`CLIError` (exit 2)
    naming ``flag`` and :data:`INSTALL` where it is not installed or has no liblsl."""
    try:
        return import_pylsl()
    except LslNotInstalledError as e:
        raise CLIError(f"session {flag}: {e}") from None


def stream_ids(prefix: str, participant: str, session: int) -> dict[str, dict[str, str]]:
    """The streams' names, types and source_ids (module notes)."""
    base = f"{prefix}:sub-{participant}:ses-{session}"
    return {"markers": {"name": f"{prefix}-markers", "type": "Markers",
                        "source_id": f"{base}:markers"},
            "poses": {"name": f"{prefix}-poses", "type": "Mocap",
                      "source_id": f"{base}:poses"}}


@dataclass(frozen=True)
class ClockMap:
    """Host monotonic nanoseconds to LSL time: ``t_ns / 1e9 + offset_s``.

    ``uncertainty_s`` is the width of the bracket the offset was measured in.
    """

    offset_s: float
    uncertainty_s: float = 0.0
    measured_s: float | None = None

    @classmethod
    def measure(cls, local_clock: Callable[[], float],
                monotonic_ns: Callable[[], int] = time.monotonic_ns,
                tries: int = 9) -> ClockMap:
        """The offset from ``tries`` brackets ``monotonic, local_clock, monotonic``
        (:func:`tracker.lsl_support.bracket_offset`: the local clock read at the bracket's
        middle, the median of the narrowest). Where the narrowest bracket holds an offset of
        0 (``|offset| <= width / 2``: the two are one clock, as on Linux, where both are
        ``CLOCK_MONOTONIC``), the offset is 0 and the mapping exact; ``measured_s`` keeps
        the figure measured."""
        off, width_ns, _ = bracket_offset(local_clock, monotonic_ns, tries)
        width = width_ns / 1e9
        return cls(0.0 if abs(off) <= width / 2 else off, width, off)

    def lsl_time(self, t_ns: int) -> float:
        return t_ns / 1e9 + self.offset_s

    def lsl_times(self, t_ns: np.ndarray) -> np.ndarray:
        return np.asarray(t_ns, dtype=np.int64) / 1e9 + self.offset_s

    def host_ns(self, t_lsl: float) -> int:
        """The inverse: the host time of an LSL timestamp, to the nanosecond."""
        return round((t_lsl - self.offset_s) * 1e9)

    def record(self) -> dict[str, Any]:
        return {"clock_offset_s": self.offset_s, "clock_offset_uncertainty_s":
                self.uncertainty_s, "clock_offset_measured_s": self.measured_s,
                "clock": "LSL timestamp = host monotonic ns / 1e9 + clock_offset_s "
                         "(pylsl.local_clock); 0 where the two are one clock"}


def _json_value(v: Any) -> Any:
    if isinstance(v, np.generic):
        v = v.item()
    if isinstance(v, float) and not math.isfinite(v):
        return None
    return v


def marker_text(event: str, t_ns: int, fields: dict[str, Any] | None = None) -> str:
    """One marker: ``{"event": ..., "t_ns": ..., **fields}`` as compact JSON, keys in that
    order (a NaN or infinite number becomes null)."""
    doc = {"event": event, "t_ns": int(t_ns)}
    doc.update({k: _json_value(v) for k, v in (fields or {}).items()})
    return json.dumps(doc, separators=(",", ":"), allow_nan=False)


def parse_marker(text: str) -> dict[str, Any]:
    """A marker's fields (the inverse of :func:`marker_text`); ValueError if ``text`` is not
    a marker of this format."""
    doc = json.loads(text)
    if not isinstance(doc, dict) or not isinstance(doc.get("event"), str):
        raise ValueError(f"not a {MARKER_FORMAT} marker: {text[:80]!r}")
    return doc


def _info(pylsl: Any, ids: dict[str, str], channels: int, rate: float, fmt: Any,
          meta: dict[str, Any]) -> Any:
    info = pylsl.StreamInfo(ids["name"], ids["type"], channels, rate, fmt, ids["source_id"])
    desc = info.desc()
    acq = desc.append_child("acquisition")
    acq.append_child_value("software", "latency-lab")
    acq.append_child_value("version", __version__)
    sess = desc.append_child("session")
    for k, v in meta.items():
        sess.append_child_value(k, str(v))
    return info


class _Outlet:
    def __init__(self, pylsl: Any, ids: dict[str, str]):
        self.pylsl = pylsl
        self.ids = dict(ids)
        self.outlet: Any = None

    def has_consumers(self) -> bool:
        return bool(self.outlet is not None and self.outlet.have_consumers())

    def stop(self) -> None:
        """Send nothing more (what is queued goes out first)."""

    def release(self) -> None:
        """Close the outlet (liblsl drops what it has not sent: :func:`close_outlets`)."""
        self.outlet = None

    def wait_for_consumers(self, timeout_s: float) -> bool:
        return bool(self.outlet is not None and self.outlet.wait_for_consumers(timeout_s))


class MarkerOutlet(_Outlet):
    """The marker stream (module notes). :meth:`emit` has the signature of
    ``SessionRunner(on_event=)`` and ``LivePresenter.on_event``."""

    def __init__(self, pylsl: Any, ids: dict[str, str], clock_map: ClockMap,
                 meta: dict[str, Any]):
        super().__init__(pylsl, ids)
        self.clock_map = clock_map
        self.sent = 0
        info = _info(pylsl, ids, 1, pylsl.IRREGULAR_RATE, pylsl.cf_string, meta)
        desc = info.desc()
        desc.append_child_value("format", MARKER_FORMAT)
        desc.append_child_value("format_doc", "one JSON object per marker: event (its name), "
                                "t_ns (host monotonic ns), then the event's fields; see the "
                                "latency-lab README, LSL outlets")
        ch = desc.append_child("channels").append_child("channel")
        ch.append_child_value("label", "event")
        ch.append_child_value("type", "Marker")
        self.outlet = pylsl.StreamOutlet(info)
        self._lock = threading.Lock()

    def emit(self, event: str, t_ns: int, fields: dict[str, Any] | None = None) -> None:
        text = marker_text(event, t_ns, fields)
        with self._lock:
            if self.outlet is not None:
                self.outlet.push_sample([text], self.clock_map.lsl_time(t_ns))
                self.sent += 1

    def release(self) -> None:
        with self._lock:
            self.outlet = None


class PoseOutlet(_Outlet):
    """The pose stream (module notes). :meth:`push` has the signature of
    ``PosePump.on_poses``."""

    def __init__(self, pylsl: Any, ids: dict[str, str], clock_map: ClockMap, rate_hz: float,
                 meta: dict[str, Any], *, chunk_s: float = POSE_CHUNK_S):
        super().__init__(pylsl, ids)
        self.clock_map = clock_map
        self.rate_hz = float(rate_hz)
        self.chunk_s = float(chunk_s)
        self.sent = 0
        info = _info(pylsl, ids, len(POSE_CHANNELS), self.rate_hz, pylsl.cf_double64, meta)
        desc = info.desc()
        chans = desc.append_child("channels")
        for label, eye, axis, kind in POSE_CHANNELS:
            c = chans.append_child("channel")
            c.append_child_value("label", label)
            c.append_child_value("eye", eye)
            c.append_child_value("type", f"Position{axis.upper()}")
            c.append_child_value("unit", "metres")
            c.append_child_value("pose", kind)
        desc.append_child_value("frame", "display coordinates")
        desc.append_child_value("delayed", "the pose the display shows at the sample's time: "
                                "the true pose at t minus the injected latency; NaN where "
                                "the delay line has none yet")
        self.outlet = pylsl.StreamOutlet(info, 0, 60)  # chunks as pushed, 60 s buffered
        self._q: collections.deque[tuple[np.ndarray, ...]] = collections.deque()
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, name="lsl-poses", daemon=True)
        self._thread.start()

    def push(self, t_ns: np.ndarray, left: np.ndarray, right: np.ndarray,
             delayed: np.ndarray, valid: np.ndarray) -> None:
        """Queue one batch: times (host ns), true eyes (N, 3) each, delayed (N, 6) and where
        it is valid. Only a deque append here (the pump runs on the render thread)."""
        self._q.append((t_ns, left, right, delayed, valid))

    def _run(self) -> None:
        while not self._stop.wait(self.chunk_s):
            self.flush()
        self.flush()

    def flush(self) -> int:
        """Push what is queued as one chunk; returns the number of samples."""
        parts = []
        while True:
            try:
                parts.append(self._q.popleft())
            except IndexError:
                break
        if not parts or self.outlet is None:
            return 0
        t = np.concatenate([p[0] for p in parts])
        delayed = np.concatenate([p[3] for p in parts]).astype(np.float64, copy=True)
        delayed[~np.concatenate([p[4] for p in parts])] = np.nan
        x = np.hstack([np.concatenate([p[1] for p in parts]),
                       np.concatenate([p[2] for p in parts]), delayed])
        self.outlet.push_chunk(np.ascontiguousarray(x, dtype=np.float64),
                               self.clock_map.lsl_times(t).tolist())
        self.sent += int(t.size)
        return int(t.size)

    def stop(self) -> None:
        """Push what is left and stop the thread."""
        self._stop.set()
        self._thread.join(timeout=5)


def close_outlets(outlets: list[Any], linger_s: float = LINGER_S) -> None:
    """Stop the outlets, give connected consumers ``linger_s`` to receive what is queued (not
    waited for where none is connected), and close them."""
    for o in outlets:
        o.stop()
    if any(o.has_consumers() for o in outlets):
        time.sleep(linger_s)
    for o in outlets:
        o.release()


class SessionOutlets:
    """The outlets of one session: markers from the start (so that a recorder can connect
    while the tracker and the display are set up), poses once the tracker's rate is known
    (:meth:`open_poses`).

    :meth:`emit` takes events from ``SessionRunner(on_event=)``, ``LivePresenter.on_event``
    and the keyboard observer's pauses (:meth:`wrap`); without a marker outlet it does
    nothing.
    """

    def __init__(self, pylsl: Any, *, prefix: str, participant: str, session: int,
                 markers: bool, poses: bool, clock: Callable[[], int] = time.monotonic_ns):
        self.pylsl = pylsl
        self.clock = clock
        self.ids = stream_ids(prefix, participant, session)
        self.want_poses = poses
        self.clock_map = ClockMap.measure(pylsl.local_clock, clock)
        self.meta = {"participant": participant, "session": session}
        self.markers = (MarkerOutlet(pylsl, self.ids["markers"], self.clock_map, self.meta)
                        if markers else None)
        self.poses: PoseOutlet | None = None

    @property
    def outlets(self) -> list[_Outlet]:
        return [o for o in (self.markers, self.poses) if o is not None]

    def open_poses(self, rate_hz: float) -> PoseOutlet | None:
        if self.want_poses and self.poses is None:
            self.poses = PoseOutlet(self.pylsl, self.ids["poses"], self.clock_map, rate_hz,
                                    self.meta)
        return self.poses

    def emit(self, event: str, t_ns: int, fields: dict[str, Any] | None = None) -> None:
        if self.markers is not None:
            self.markers.emit(event, t_ns, fields)

    def wrap(self, event: str, fn: Callable[[], Any], **fields: Any) -> Callable[[], Any]:
        """``fn`` that first sends ``event`` (at the call's host time)."""
        def call() -> Any:
            self.emit(event, self.clock(), fields)
            return fn()
        return call

    def wait(self, timeout_s: float) -> bool:
        """Wait up to ``timeout_s`` for every outlet to have a consumer; whether they do."""
        deadline = time.monotonic() + timeout_s
        return all(o.wait_for_consumers(max(deadline - time.monotonic(), 0.0))
                   for o in self.outlets)

    def record(self) -> dict[str, Any]:
        """What ``session.json`` records of the outlets: each open one's name, type,
        source_id (and the poses' rate and channels), and the clock mapping."""
        out: dict[str, Any] = {}
        if self.markers is not None:
            out["markers"] = {**self.ids["markers"], "format": MARKER_FORMAT}
        if self.poses is not None:
            out["poses"] = {**self.ids["poses"], "rate_hz": self.poses.rate_hz,
                            "channels": [c[0] for c in POSE_CHANNELS], "unit": "metres"}
        out.update(self.clock_map.record())
        return out

    def describe(self) -> str:
        """One line for the operator: the streams open."""
        return ", ".join(f"{k} {self.ids[k]['name']!r} ({self.ids[k]['type']})"
                         for k, o in (("markers", self.markers), ("poses", self.poses))
                         if o is not None)

    def close(self) -> None:
        close_outlets(self.outlets)
