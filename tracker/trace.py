"""Trace files: recorded tracker streams, in a documented, versioned CSV format.

Format, version 1
-----------------
A UTF-8 text file with ``\\n`` line ends::

    #latency-lab-trace 1
    #meta {"rate_hz": 5000, "source": "synthetic://sway?...", "software_version": "0.1.0", ...}
    t_ns,recv_t_ns,device_t_ns,seq,count_0,...,count_{J-1},left_x_m,left_y_m,left_z_m,right_x_m,right_y_m,right_z_m
    0,0,0,0,8192,...
    ...
    #end {"samples": 50000, "stats": {...}}

* Line 1 is the magic string and the format version.
* Line 2 is ``#meta`` and a JSON object. Required keys: ``rate_hz`` (nominal sample rate),
  ``source`` (the source URL), ``software_version``, ``created_utc`` (ISO 8601), and ``rig``:
  the arm model (``arm``: DH parameters in degrees and inches, counts per revolution, home
  counts), the head mount (``mount``), ``base_to_world`` (4×4, metres) and the IK start
  ``nominal_angles``. Optional keys: ``timestamp_resolution_ns`` (the resolution of the sample
  times: 1111111 for HCI's 900 Hz tick, 1000 for the stream frame, 0 or absent when exact) and
  ``device`` (what a serial device reported about itself), ``clock`` (how a source's own
  clock was mapped onto the host's, e.g. an LSL stream's: ``lsl_offset_ns``, the offset
  added to its timestamps, and ``lsl_offset_jitter_ns``), ``poses`` and ``events`` (below).
  Other keys may follow.
* A pose source's trace (an LSL stream, an XDF recording: :mod:`tracker.poses`) has no
  ``count_*`` columns and ``"poses": "eyes"`` in ``#meta``: its eye positions are measured,
  not computed from counts (its ``rig`` is the default one, with the IPD it used). Its
  optional ``events`` is a list of ``{"t_ns", "stream", "marker"}``: an XDF recording's
  markers on the trace's clock.
* Line 3 is the column header. Columns ending ``_ns`` and ``seq``/``count_*`` are int64;
  ``*_m`` columns are float metres in display coordinates (screen plane z = 0, x right, y up,
  z towards the viewer). Counts are unwrapped. ``t_ns`` strictly increases.
* A final ``#end`` line with a JSON object marks a recording that finished cleanly. A file
  without it was cut short (a crash or a kill): every complete row in it is still good.

Reading checks every line and raises :class:`~tracker.TraceFormatError` naming the file, the line
and the field for a malformed header, a wrong number of fields, an unparsable number, a NaN or
infinity, or a timestamp that does not increase.
"""

from __future__ import annotations

import dataclasses
import datetime as _dt
import importlib.metadata
import json
import os
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from tracker._errors import (
    TraceFormatError,
    TrackerFileExistsError,
    TrackerFileNotFoundError,
    TrackerInputError,
)
from tracker.arm import ArmModel, HeadMount, Rig
from tracker.poses import PoseSamples, is_pose_rig, pose_rig
from tracker.samples import Samples

__all__ = [
    "TRACE_MAGIC",
    "TRACE_VERSION",
    "Trace",
    "TraceWriter",
    "read_trace",
    "rig_from_dict",
    "rig_to_dict",
    "summarize_trace",
    "trace_columns",
]

TRACE_MAGIC = "#latency-lab-trace"
TRACE_VERSION = 1
_INT_COLS = ("t_ns", "recv_t_ns", "device_t_ns", "seq")
_POSE_COLS = ("left_x_m", "left_y_m", "left_z_m", "right_x_m", "right_y_m", "right_z_m")
_REQUIRED_META = ("rate_hz", "source", "software_version", "created_utc", "rig")


def trace_columns(n_joints: int) -> list[str]:
    """The column names of a version-1 trace with ``n_joints`` encoder columns."""
    return [*_INT_COLS, *(f"count_{j}" for j in range(n_joints)), *_POSE_COLS]


def rig_to_dict(rig: Rig) -> dict[str, Any]:
    """A JSON-ready description of a :class:`tracker.arm.Rig`."""
    arm = {f.name: _jsonable(getattr(rig.arm, f.name)) for f in dataclasses.fields(rig.arm)}
    mount = {f.name: _jsonable(getattr(rig.mount, f.name)) for f in dataclasses.fields(rig.mount)}
    return {
        "arm": arm,
        "mount": mount,
        "base_to_world": np.asarray(rig.base_to_world, dtype=float).tolist(),
        "nominal_angles": [float(a) for a in rig.nominal_angles],
    }


def rig_from_dict(d: dict[str, Any], *, path: str = "<meta>") -> Rig:
    """Rebuild a :class:`tracker.arm.Rig` from :func:`rig_to_dict` output."""
    try:
        arm = ArmModel(**{k: _tupled(v) for k, v in d["arm"].items()})
        mount = HeadMount(**{k: _tupled(v) for k, v in d["mount"].items()})
        b2w = np.asarray(d["base_to_world"], dtype=float).tolist()
        return Rig(arm=arm, mount=mount, base_to_world=b2w,
                   nominal_angles=tuple(d.get("nominal_angles", ())))
    except KeyError as e:
        raise TraceFormatError(path, f"rig description lacks {e.args[0]!r}", line=2,
                               field="rig") from e
    except (TypeError, ValueError) as e:
        raise TraceFormatError(path, f"bad rig description: {e}", line=2, field="rig") from e


def _installed_version() -> str:
    """The installed latency-lab distribution's version, or ``"unknown"`` where it has none."""
    try:
        return importlib.metadata.version("latency-lab")
    except importlib.metadata.PackageNotFoundError:
        return "unknown"


def _jsonable(v: Any) -> Any:
    if isinstance(v, np.ndarray):
        return v.tolist()
    if isinstance(v, tuple):
        return [_jsonable(x) for x in v]
    if isinstance(v, np.generic):
        return v.item()
    return v


def _tupled(v: Any) -> Any:
    if isinstance(v, list):
        return tuple(_tupled(x) for x in v)
    return v


@dataclass(frozen=True)
class Trace:
    """A trace file read into memory.

    Attributes
    ----------
    path : str
    meta : dict
        The ``#meta`` object.
    samples : Samples
    left, right : (N, 3) ndarray, metres
        The derived eye positions stored with each sample.
    complete : bool
        Whether the file ends with an ``#end`` line (the recording finished cleanly).
    end : dict or None
        The ``#end`` object.
    dropped_lines : int
        Truncated trailing lines that were dropped (only with ``allow_truncated=True``).
    """

    path: str
    meta: dict[str, Any]
    samples: Samples
    left: np.ndarray
    right: np.ndarray
    complete: bool
    end: dict[str, Any] | None
    dropped_lines: int = 0

    @property
    def n_joints(self) -> int:
        return self.samples.n_joints

    @property
    def rate_hz(self) -> float:
        return float(self.meta["rate_hz"])

    @property
    def is_pose_trace(self) -> bool:
        """Whether the trace is a pose source's (no counts: the eyes were measured)."""
        return self.samples.n_joints == 0

    def rig(self) -> Rig:
        """The arm rig that the trace was recorded with (a :class:`~tracker.poses.PoseRig`
        for a pose source's trace)."""
        rig = rig_from_dict(self.meta["rig"], path=self.path)
        return pose_rig(rig.mount.ipd_m) if self.is_pose_trace else rig


def _parse_json_line(path: str, line: str, lineno: int, prefix: str, field: str) -> dict:
    body = line[len(prefix):].strip()
    try:
        obj = json.loads(body)
    except json.JSONDecodeError as e:
        raise TraceFormatError(path, f"{prefix} line is not valid JSON: {e.msg}", line=lineno,
                               field=field) from e
    except RecursionError:
        raise TraceFormatError(path, f"{prefix} line nests too deeply to be a header",
                               line=lineno, field=field) from None
    if not isinstance(obj, dict):
        raise TraceFormatError(path, f"{prefix} line must hold a JSON object", line=lineno,
                               field=field)
    return obj


def read_trace(path: str | os.PathLike[str], *, allow_truncated: bool = False,
               stream: str | None = None) -> Trace:
    """Read and validate a trace file, or an XDF recording's pose stream (``*.xdf``).

    Parameters
    ----------
    path : path-like
    allow_truncated : bool
        Drop an incomplete last line (as left by a crash mid-write) instead of raising. The
        number dropped is reported in ``Trace.dropped_lines``. For XDF: keep the samples
        before a cut-off chunk.
    stream : str, optional
        The pose stream of an XDF recording (:mod:`tracker.xdf`; default its only one).

    Raises
    ------
    TraceFormatError
        The file is missing, malformed, truncated, non-monotonic or holds non-finite values;
        the message names the file, line and field.
    """
    p = str(path)
    if p.lower().endswith(".xdf"):
        from tracker.xdf import read_xdf_trace  # pyxdf only where XDF is read

        return read_xdf_trace(p, stream=stream, allow_truncated=allow_truncated)
    if stream is not None:
        raise TrackerInputError(f"{p}: stream={stream!r} is for an XDF recording (*.xdf), "
                                "not a trace file")
    try:
        with open(p, encoding="utf-8", newline="") as fh:
            text = fh.read()
    except FileNotFoundError as e:
        raise TraceFormatError(p, "no such trace file") from e
    except IsADirectoryError as e:
        raise TraceFormatError(p, "is a directory, not a trace file") from e
    except UnicodeDecodeError as e:
        raise TraceFormatError(p, f"not a text trace file (byte {e.start} is not UTF-8)") from e
    except OSError as e:
        raise TraceFormatError(p, f"cannot read: {e.strerror}") from e

    ends_with_newline = text.endswith("\n")
    lines = text.split("\n")
    if ends_with_newline:
        lines.pop()
    if not lines or not lines[0].startswith(TRACE_MAGIC):
        raise TraceFormatError(
            p, f"not a latency-lab trace (line 1 must start with {TRACE_MAGIC!r})", line=1)
    version_str = lines[0][len(TRACE_MAGIC):].strip()
    if version_str != str(TRACE_VERSION):
        raise TraceFormatError(p, f"unsupported trace format version {version_str!r} "
                               f"(this software reads version {TRACE_VERSION})", line=1)
    if len(lines) < 2 or not lines[1].startswith("#meta"):
        raise TraceFormatError(p, "line 2 must be the #meta header", line=2)
    meta = _parse_json_line(p, lines[1], 2, "#meta", "meta")
    for key in _REQUIRED_META:
        if key not in meta:
            raise TraceFormatError(p, "#meta lacks a required key", line=2, field=key)
    rig_from_dict(meta["rig"], path=p)  # a rig that is not one is a format error, here
    rate = meta["rate_hz"]
    if not isinstance(rate, int | float) or isinstance(rate, bool) or not rate > 0:
        raise TraceFormatError(p, f"rate_hz must be a positive number, got {rate!r}", line=2,
                               field="rate_hz")
    if len(lines) < 3:
        raise TraceFormatError(p, "missing the column header", line=3)
    header = lines[2].split(",")
    n_count = sum(1 for h in header if h.startswith("count_"))
    if (n_count == 0) != (meta.get("poses") == "eyes"):
        raise TraceFormatError(p, "a trace without count_* columns is a pose source's and "
                               'needs "poses": "eyes" in #meta (and one with them must not '
                               "have it)", line=2, field="poses")
    expected = trace_columns(n_count)
    if header != expected:
        bad = next((i for i, (a, b) in enumerate(zip(header, expected, strict=False)) if a != b),
                   min(len(header), len(expected)))
        got = header[bad] if bad < len(header) else "<missing>"
        want = expected[bad] if bad < len(expected) else "<nothing>"
        raise TraceFormatError(p, f"unexpected column header: column {bad + 1} is {got!r}, "
                               f"expected {want!r}", line=3, field=got)

    body = lines[3:]
    end: dict[str, Any] | None = None
    if body and body[-1].startswith("#end"):
        if not ends_with_newline:
            # A cut-off #end line: the rows are complete, the end marker is not.
            body = body[:-1]
        else:
            end = _parse_json_line(p, body[-1], 3 + len(body), "#end", "end")
            body = body[:-1]
    dropped = 0
    ncol = len(expected)
    if body and not ends_with_newline and end is None:
        # Every line of the format ends with a newline, so a last line without one was cut
        # off mid-write, possibly inside its last number: never trust it.
        last = body[-1]
        if allow_truncated:
            body = body[:-1]
            dropped = 1
        else:
            raise TraceFormatError(p, f"truncated last line ({last.count(',') + 1} of {ncol} "
                                   "fields, no line end): the recording was cut short; pass "
                                   "allow_truncated=True (on the command line "
                                   "--allow-truncated) to drop it", line=3 + len(body))

    for i, line in enumerate(body):
        if line.startswith("#"):
            raise TraceFormatError(p, "comment lines are allowed only as lines 1-2 and as the "
                                   "final #end line", line=4 + i)
    counts_per_line = np.fromiter((ln.count(",") for ln in body), dtype=np.int64, count=len(body))
    bad_rows = np.flatnonzero(counts_per_line != ncol - 1)
    if bad_rows.size:
        i = int(bad_rows[0])
        raise TraceFormatError(p, f"expected {ncol} fields, found {counts_per_line[i] + 1}",
                               line=4 + i)

    n = len(body)
    n_int = len(_INT_COLS) + n_count
    if n:
        cells = np.array([ln.split(",") for ln in body], dtype=str)
        ints = _parse_block(p, cells[:, :n_int], np.int64, expected[:n_int])
        floats = _parse_block(p, cells[:, n_int:], np.float64, expected[n_int:])
    else:
        ints = np.zeros((0, n_int), dtype=np.int64)
        floats = np.zeros((0, len(_POSE_COLS)), dtype=np.float64)

    finite = np.isfinite(floats)
    if not finite.all():
        r, c = np.argwhere(~finite)[0]
        raise TraceFormatError(p, f"non-finite value {body[r].split(',')[n_int + c]!r}",
                               line=4 + int(r), field=expected[n_int + c])
    t = ints[:, 0]
    nonmono = np.flatnonzero(np.diff(t) <= 0)
    if nonmono.size:
        r = int(nonmono[0]) + 1
        raise TraceFormatError(p, f"t_ns does not increase ({t[r - 1]} then {t[r]})",
                               line=4 + r, field="t_ns")

    samples = Samples(
        t_ns=np.ascontiguousarray(ints[:, 0]),
        recv_t_ns=np.ascontiguousarray(ints[:, 1]),
        device_t_ns=np.ascontiguousarray(ints[:, 2]),
        seq=np.ascontiguousarray(ints[:, 3]),
        counts=np.ascontiguousarray(ints[:, 4:n_int]),
    )
    if n_count == 0:
        samples = PoseSamples.from_eyes(samples.t_ns, samples.recv_t_ns, samples.device_t_ns,
                                        samples.seq, floats)
    return Trace(
        path=p, meta=meta, samples=samples,
        left=np.ascontiguousarray(floats[:, :3]), right=np.ascontiguousarray(floats[:, 3:]),
        complete=end is not None, end=end, dropped_lines=dropped,
    )


def _parse_block(path: str, cells: np.ndarray, dtype: type, names: list[str]) -> np.ndarray:
    """Convert a block of string cells, naming the first bad cell on failure."""
    try:
        if dtype is np.int64:
            # astype(int64) on strings accepts only integer literals, which is what we want.
            return cells.astype(np.int64)
        return cells.astype(np.float64)
    except (ValueError, OverflowError):
        pass
    for c in range(cells.shape[1]):
        for r in range(cells.shape[0]):
            s = cells[r, c]
            try:
                if dtype is np.int64:
                    v = int(s)
                    if not -(2**63) <= v < 2**63:
                        raise OverflowError
                else:
                    float(s)
            except (ValueError, OverflowError):
                kind = "an integer" if dtype is np.int64 else "a number"
                raise TraceFormatError(path, f"{s!r} is not {kind}", line=4 + r,
                                       field=names[c]) from None
    raise TraceFormatError(path, "unparsable numbers in the data block")  # pragma: no cover


class TraceWriter:
    """Writes a trace file incrementally, so that a crash loses nothing already written.

    Every :meth:`write` appends whole lines and flushes them to the operating system;
    :meth:`close` writes the ``#end`` line and syncs the file to disk. A recording killed
    before ``close`` leaves a valid file without the end marker.

    Parameters
    ----------
    path : path-like
    rig : tracker.arm.Rig
        The rig whose counts the samples hold; a :class:`~tracker.poses.PoseRig` (a pose
        source's) makes a trace without counts (``"poses": "eyes"``).
    rate_hz : float
        Nominal sample rate.
    source : str
        The source URL.
    extra_meta : dict, optional
        More keys for the ``#meta`` line.
    overwrite : bool
        Replace an existing file; otherwise an existing file raises ``FileExistsError``.
    software_version : str, optional
        The ``software_version`` header field; None means the installed latency-lab's version,
        ``importlib.metadata.version("latency-lab")``.

    Raises
    ------
    FileNotFoundError
        The folder of ``path`` does not exist (a :class:`~tracker.TrackerError` too).
    FileExistsError
        ``path`` exists and ``overwrite`` is false (a :class:`~tracker.TrackerError` too).
    """

    def __init__(
        self,
        path: str | os.PathLike[str],
        *,
        rig: Rig,
        rate_hz: float,
        source: str,
        extra_meta: dict[str, Any] | None = None,
        overwrite: bool = False,
        software_version: str | None = None,
    ):
        if software_version is None:
            software_version = _installed_version()
        self.path = str(path)
        self.n_joints = 0 if is_pose_rig(rig) else int(rig.arm.n_joints)
        meta: dict[str, Any] = {
            "rate_hz": rate_hz,
            "source": source,
            "software_version": software_version,
            "created_utc": _dt.datetime.now(_dt.UTC).isoformat(timespec="seconds"),
            "rig": rig_to_dict(rig),
        }
        if self.n_joints == 0:
            meta["poses"] = "eyes"
        if extra_meta:
            meta.update(extra_meta)
        parent = Path(self.path).parent
        if not parent.is_dir():
            raise TrackerFileNotFoundError(
                f"{self.path}: the folder {str(parent)!r} does not exist")
        try:
            self._fh = open(self.path, "w" if overwrite else "x", encoding="utf-8", newline="\n")  # noqa: SIM115
        except FileExistsError as e:
            raise TrackerFileExistsError(e.errno, e.strerror, e.filename) from e
        self._last_t: int | None = None
        self.samples_written = 0
        self._closed = False
        self._fh.write(f"{TRACE_MAGIC} {TRACE_VERSION}\n")
        self._fh.write("#meta " + json.dumps(meta, sort_keys=True) + "\n")
        self._fh.write(",".join(trace_columns(self.n_joints)) + "\n")
        self._fh.flush()
        n_int = len(_INT_COLS) + self.n_joints
        self._fmt = ",".join(["%d"] * n_int + ["%.9f"] * len(_POSE_COLS))

    def write(self, samples: Samples, left: np.ndarray, right: np.ndarray) -> None:
        """Append samples with their eye positions, (N, 3) each, and flush."""
        if self._closed:
            raise ValueError(f"{self.path}: the trace writer is closed")
        n = len(samples)
        if n == 0:
            return
        if samples.n_joints != self.n_joints:
            raise TrackerInputError(
                f"samples have {samples.n_joints} joints, the trace has {self.n_joints}")
        left = np.asarray(left, dtype=np.float64)
        right = np.asarray(right, dtype=np.float64)
        if left.shape != (n, 3) or right.shape != (n, 3):
            raise TrackerInputError(
                f"left and right must be ({n}, 3), got "
                f"{left.shape} and {right.shape}"
            )
        if not (np.isfinite(left).all() and np.isfinite(right).all()):
            raise TrackerInputError("eye positions must be finite")
        t = samples.t_ns
        if np.any(np.diff(t) <= 0) or (self._last_t is not None and t[0] <= self._last_t):
            raise TrackerInputError("t_ns must strictly increase across everything written")
        ints = np.column_stack([samples.t_ns, samples.recv_t_ns, samples.device_t_ns,
                                samples.seq, samples.counts]).tolist()
        flts = np.column_stack([left, right]).tolist()
        fmt = self._fmt
        self._fh.write("".join(fmt % (*a, *b) + "\n" for a, b in zip(ints, flts, strict=True)))
        self._fh.flush()
        self._last_t = int(t[-1])
        self.samples_written += n

    def close(self, stats: dict[str, Any] | None = None) -> None:
        """Write the ``#end`` line, sync to disk and close. Idempotent."""
        if self._closed:
            return
        end: dict[str, Any] = {"samples": self.samples_written}
        if stats:
            end["stats"] = stats
        self._fh.write("#end " + json.dumps(end, sort_keys=True) + "\n")
        self._fh.flush()
        os.fsync(self._fh.fileno())
        self._fh.close()
        self._closed = True

    def abort(self) -> None:
        """Close without the end marker (the data so far stays)."""
        if not self._closed:
            self._fh.flush()
            self._fh.close()
            self._closed = True

    def __enter__(self) -> TraceWriter:
        return self

    def __exit__(self, exc_type: Any, exc: Any, tb: Any) -> None:
        if exc_type is None:
            self.close()
        else:
            self.abort()


def summarize_trace(trace: Trace, *, speed_window_s: float = 0.02) -> dict[str, Any]:
    """Summarise a trace: rate, gaps, dropped frames and range of motion.

    Parameters
    ----------
    trace : Trace
    speed_window_s : float
        Speeds are central differences over this window, which averages out the encoder
        quantisation (a count step over one 200 µs sample would read as a false speed).

    Returns
    -------
    dict
        ``samples``, ``duration_s``, ``rate_hz`` (samples per second over the whole trace),
        ``median_interval_ms``, ``nominal_rate_hz``, ``gaps`` (intervals longer than 1.5 times
        the mean interval plus the timestamp resolution, ``timestamp_resolution_ns`` in the
        header, e.g. 1.111 ms for HCI: ``count``, ``max_ms``), ``dropped_frames``
        (from sequence gaps), ``joints`` (per joint: count range and degrees of travel),
        ``head_range_m`` (x, y, z extent of the head centre), ``peak_lateral_speed_mps``,
        ``peak_yaw_rate_dps``, ``transport_latency_ms`` (receive minus sample time, median and
        99th percentile), ``complete`` and ``end``.
    """
    s = trace.samples
    n = len(s)
    out: dict[str, Any] = {
        "path": trace.path,
        "samples": n,
        "nominal_rate_hz": trace.rate_hz,
        "source": trace.meta.get("source"),
        "software_version": trace.meta.get("software_version"),
        "complete": trace.complete,
        "end": trace.end,
        "dropped_lines": trace.dropped_lines,
    }
    if n < 2:
        out.update(duration_s=0.0, rate_hz=None, median_interval_ms=None,
                   gaps={"count": 0, "max_ms": 0.0},
                   dropped_frames=0, joints=[], head_range_m=None,
                   peak_lateral_speed_mps=None, peak_yaw_rate_dps=None,
                   transport_latency_ms=None)
        return out
    dt = np.diff(s.t_ns)
    med = float(np.median(dt))
    mean = float(s.t_ns[-1] - s.t_ns[0]) / (n - 1)
    resolution = float(trace.meta.get("timestamp_resolution_ns") or 0)
    gaps = dt > 1.5 * mean + resolution
    seq_steps = np.diff(s.seq)
    cpr = trace.meta["rig"]["arm"].get("cpr")
    joints = []
    for j in range(s.n_joints):
        c = s.counts[:, j]
        lo, hi = int(c.min()), int(c.max())
        deg = (hi - lo) * 360.0 / cpr[j] if cpr and j < len(cpr) else None
        joints.append({"joint": j, "count_min": lo, "count_max": hi, "travel_deg": deg})
    centre = 0.5 * (trace.left + trace.right)
    axis = trace.right - trace.left
    yaw = np.unwrap(np.arctan2(-axis[:, 2], axis[:, 0]))
    t_s = (s.t_ns - s.t_ns[0]) / 1e9
    k = max(1, round(speed_window_s / (mean / 1e9) / 2))
    peak_v: float | None = None
    peak_w: float | None = None
    if n > 2 * k:
        span = t_s[2 * k:] - t_s[: -2 * k]
        vx = (centre[2 * k:, 0] - centre[: -2 * k, 0]) / span
        wy = (yaw[2 * k:] - yaw[: -2 * k]) / span
        peak_v = float(np.max(np.abs(vx)))
        peak_w = float(np.degrees(np.max(np.abs(wy))))
    lat = (s.recv_t_ns - s.t_ns) / 1e6
    out.update(
        duration_s=float((s.t_ns[-1] - s.t_ns[0]) / 1e9),
        rate_hz=1e9 / mean,
        median_interval_ms=med / 1e6,
        gaps={"count": int(gaps.sum()), "max_ms": float(dt.max() / 1e6) if gaps.any() else 0.0},
        dropped_frames=int(np.sum(np.maximum(seq_steps - 1, 0))),
        joints=joints,
        head_range_m={ax: [float(centre[:, i].min()), float(centre[:, i].max())]
                      for i, ax in enumerate("xyz")},
        peak_lateral_speed_mps=peak_v,
        peak_yaw_rate_dps=peak_w,
        transport_latency_ms={"median": float(np.median(lat)),
                              "p99": float(np.percentile(lat, 99))},
    )
    return out
