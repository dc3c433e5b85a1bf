"""XDF recordings (LabRecorder's) as traces: a pose stream becomes a trace, marker streams its
trial events.

:func:`read_trace` (``tracker.read_trace(PATH.xdf, stream=NAME)``) loads the file through
pyxdf (clock offsets applied, timestamps not dejittered) and turns the pose stream's channels
into eye positions (:func:`tracker.poses.resolve_layout`: the layout its metadata declares,
else by channel count; ``ipd_m`` for a head pose). The result is a
:class:`~tracker.Trace` like a recorded one with no counts (``"poses": "eyes"``), its
``meta["events"]`` the markers of every string stream, its ``meta["xdf"]`` the file, stream
and layout.

Reading is checked as a CSV trace's is; each error is one line naming the file, the stream
and the sample index: no such stream (the message lists the streams), a stream that is not
poses, a wrong channel count, a NaN or infinity, a timestamp that does not increase, and a
file cut off inside a chunk (``allow_truncated`` keeps the complete samples before the cut). A
structural pass over the chunks (:func:`scan_xdf`) finds the cut: pyxdf itself reads on
through one, and may keep a half-read sample.
"""

from __future__ import annotations

import datetime as _dt
import logging
import os
import struct
from dataclasses import dataclass, field
from typing import Any
from xml.etree.ElementTree import ParseError, fromstring

import numpy as np

from tracker._errors import TraceFormatError, TrackerInputError
from tracker.lsl_support import import_pyxdf
from tracker.poses import LAYOUTS, PoseSamples, eyes_from_layout, pose_rig, resolve_layout

__all__ = ["XdfScan", "read_xdf_trace", "scan_xdf", "summarize_xdf"]

_SIZES = {"float32": 4, "double64": 8, "int8": 1, "int16": 2, "int32": 4, "int64": 8}


@dataclass
class XdfScan:
    """What a structural pass over an XDF file found.

    Attributes
    ----------
    streams : dict
        Stream id -> ``{"name", "type", "channel_count", "channel_format"}``.
    samples : dict
        Stream id -> samples held in whole (complete) samples.
    truncated : tuple or None
        ``(stream id or None, sample index or None, byte offset)`` of a cut-off chunk.
    """

    streams: dict[int, dict[str, Any]] = field(default_factory=dict)
    samples: dict[int, int] = field(default_factory=dict)
    truncated: tuple[int | None, int | None, int] | None = None


def _varlen(buf: bytes, pos: int) -> tuple[int, int] | None:
    if pos >= len(buf):
        return None
    nb = buf[pos]
    if nb not in (1, 4, 8) or pos + 1 + nb > len(buf):
        return None
    return int.from_bytes(buf[pos + 1: pos + 1 + nb], "little"), pos + 1 + nb


def _complete_samples(buf: bytes, pos: int, end: int, info: dict[str, Any] | None) -> int:
    """Whole samples of a samples chunk whose content starts at ``pos`` and is cut at
    ``end``."""
    v = _varlen(buf, pos)
    if v is None or info is None:
        return 0
    n, pos = v
    fmt, nch = info["channel_format"], info["channel_count"]
    done = 0
    for _ in range(n):
        if pos >= end:
            break
        pos += 1 + (8 if buf[pos] else 0)
        if fmt == "string":
            for _ in range(nch):
                v = _varlen(buf, pos)
                if v is None:
                    return done
                pos = v[1] + v[0]
        else:
            pos += nch * _SIZES.get(fmt, 4)
        if pos > end:
            break
        done += 1
    return done


def scan_xdf(path: str | os.PathLike[str]) -> XdfScan:
    """Walk the chunks of an XDF file (see :class:`XdfScan`); raises for a file that is not
    XDF."""
    p = str(path)
    try:
        with open(p, "rb") as fh:
            buf = fh.read()
    except FileNotFoundError as e:
        raise TraceFormatError(p, "no such XDF file") from e
    except IsADirectoryError as e:
        raise TraceFormatError(p, "is a directory, not an XDF file") from e
    except OSError as e:
        raise TraceFormatError(p, f"cannot read: {e.strerror}") from e
    if not buf.startswith(b"XDF:"):
        raise TraceFormatError(p, "not an XDF file (it must start with 'XDF:')")
    scan = XdfScan()
    pos = 4
    while pos < len(buf):
        start = pos
        v = _varlen(buf, pos)
        if v is None:
            scan.truncated = (None, None, start)
            break
        length, pos = v
        end = pos + length
        if length < 2 or pos + 2 > len(buf):
            scan.truncated = (None, None, start)
            break
        tag = struct.unpack_from("<H", buf, pos)[0]
        body = pos + 2
        sid = (struct.unpack_from("<I", buf, body)[0]
               if tag in (2, 3, 4, 6) and body + 4 <= len(buf) else None)
        if end > len(buf):
            idx = None
            if tag == 3 and sid is not None:
                have = scan.samples.get(sid, 0)
                idx = have + _complete_samples(buf, body + 4, len(buf), scan.streams.get(sid))
            scan.truncated = (sid, idx, start)
            break
        if tag == 2 and sid is not None:
            try:
                root = fromstring(buf[body + 4: end].decode("utf-8", "replace"))
            except ParseError as e:
                raise TraceFormatError(p, f"stream {sid}: its header is not valid XML ({e})",
                                       field="stream header") from None
            scan.streams[sid] = {
                "name": root.findtext("name") or "",
                "type": root.findtext("type") or "",
                "channel_count": int(root.findtext("channel_count") or 0),
                "channel_format": root.findtext("channel_format") or "float32"}
        elif tag == 3 and sid is not None:
            n = _varlen(buf, body + 4)
            scan.samples[sid] = scan.samples.get(sid, 0) + (n[0] if n else 0)
        pos = end
    return scan


def _describe(streams: dict[int, dict[str, Any]]) -> str:
    return ", ".join(f"{s['name']!r} ({s['type'] or 'no type'}, {s['channel_count']} "
                     f"{s['channel_format']})" for s in streams.values()) or "none"


def _load(path: str, allow_truncated: bool) -> tuple[XdfScan, list[dict[str, Any]]]:
    scan = scan_xdf(path)
    if scan.truncated is not None and not allow_truncated:
        sid, idx, at = scan.truncated
        where = (f"in stream {scan.streams[sid]['name']!r} at sample {idx}"
                 if sid in scan.streams and idx is not None else f"at byte {at}")
        raise TraceFormatError(path, f"truncated XDF file: cut off {where} (the recording was "
                               "cut short); pass allow_truncated=True (on the command line "
                               "--allow-truncated) to keep the complete samples before it")
    pyxdf = import_pyxdf()
    log = logging.getLogger("pyxdf")
    level = log.level
    log.setLevel(logging.CRITICAL + 1)  # its warnings about a cut file are ours to report
    try:
        streams, _header = pyxdf.load_xdf(path, synchronize_clocks=True,
                                          dejitter_timestamps=False, verbose=None)
    except Exception as e:  # pyxdf's own errors: struct, XML, IO
        raise TraceFormatError(path, f"pyxdf cannot read the file: {e}") from None
    finally:
        log.setLevel(level)
    return scan, list(streams)


def _first(d: dict[str, Any], key: str, default: str = "") -> str:
    v = d.get(key)
    if isinstance(v, list) and v:
        v = v[0]
    return v if isinstance(v, str) else default


def _channel_info(info: dict[str, Any]) -> tuple[list[str] | None, list[str] | None]:
    try:
        chans = info["desc"][0]["channels"][0]["channel"]
    except (KeyError, IndexError, TypeError):
        return None, None
    labels = [_first(c, "label") for c in chans]
    units = [_first(c, "unit") for c in chans]
    return (labels if all(labels) else None), (units if any(units) else None)


def _events(streams: list[dict[str, Any]]) -> list[dict[str, Any]]:
    out = []
    for s in streams:
        info = s["info"]
        if _first(info, "channel_format") != "string":
            continue
        name = _first(info, "name")
        for t, row in zip(np.asarray(s["time_stamps"], dtype=np.float64).tolist(),
                          s["time_series"], strict=False):
            out.append({"t_ns": round(t * 1e9), "stream": name,
                        "marker": row[0] if len(row) == 1 else list(row)})
    out.sort(key=lambda e: e["t_ns"])
    return out


def read_xdf_trace(path: str | os.PathLike[str], *, stream: str | None = None,
                   layout: str | None = None, ipd_m: float = 0.063,
                   allow_truncated: bool = False) -> Any:
    """The pose stream ``stream`` of an XDF file as a :class:`~tracker.Trace` (module
    notes); ``stream`` may be left out where the file has one pose stream."""
    from tracker.trace import Trace  # trace.py imports this module lazily

    p = str(path)
    scan, streams = _load(p, allow_truncated)
    numeric = [s for s in streams if _first(s["info"], "channel_format") != "string"]
    if stream is None:
        fits = [s for s in numeric if int(_first(s["info"], "channel_count", "0") or 0)
                in LAYOUTS.values()]
        if len(fits) != 1:
            raise TraceFormatError(p, f"{'no' if not fits else 'more than one'} pose stream "
                                   f"to choose from (streams: {_describe(scan.streams)}); "
                                   "name one with stream=NAME (--stream NAME)", field="stream")
        chosen = fits[0]
    else:
        named = [s for s in streams if _first(s["info"], "name") == stream]
        if not named:
            raise TraceFormatError(p, f"no stream named {stream!r} (streams: "
                                   f"{_describe(scan.streams)})", field="stream")
        chosen = named[0]
    info = chosen["info"]
    name = _first(info, "name")
    what = f"stream {name!r}"
    if _first(info, "channel_format") == "string":
        raise TraceFormatError(p, f"stream {name!r} holds strings (markers), not poses; "
                               "name the pose stream with stream=NAME", field="stream")
    ts = np.asarray(chosen["time_stamps"], dtype=np.float64)
    data = np.asarray(chosen["time_series"], dtype=np.float64)
    sid_v = info.get("stream_id")
    sid = int(sid_v[0] if isinstance(sid_v, list) else sid_v or 0)
    if scan.truncated is not None and scan.truncated[0] == sid and scan.truncated[1] is not None:
        keep = scan.truncated[1]  # pyxdf may have kept a half-read sample past the cut
        ts, data = ts[:keep], data[:keep]
    n_ch = int(_first(info, "channel_count", "0") or 0)
    data = data.reshape(ts.size, -1) if ts.size else np.zeros((0, n_ch))
    labels, units = _channel_info(info)
    try:
        lay, order, scale = resolve_layout(what, n_ch, labels, units, layout)
    except TrackerInputError as e:
        raise TraceFormatError(p, str(e), field="stream") from None
    if data.shape[1] != n_ch:
        raise TraceFormatError(p, f"stream {name!r} sample 0 has {data.shape[1]} values, its "
                               f"header declares {n_ch} channels", field="channel_count")
    if ts.size < 1:
        raise TraceFormatError(p, f"stream {name!r} holds no samples", field="stream")
    bad = np.flatnonzero(~np.isfinite(data).all(axis=1) | ~np.isfinite(ts))
    if bad.size:
        i = int(bad[0])
        raise TraceFormatError(p, f"stream {name!r} sample {i}: non-finite value "
                               f"({data[i].tolist()})", field=name)
    t = np.round(ts * 1e9).astype(np.int64)
    nonmono = np.flatnonzero(np.diff(t) <= 0)
    if nonmono.size:
        i = int(nonmono[0]) + 1
        raise TraceFormatError(p, f"stream {name!r} sample {i}: time does not increase "
                               f"({ts[i - 1]!r} then {ts[i]!r} s)", field=name)
    eyes = eyes_from_layout(data[:, order] * scale, lay, ipd_m)
    badpose = np.flatnonzero(~np.isfinite(eyes).all(axis=1))
    if badpose.size:
        i = int(badpose[0])
        raise TraceFormatError(p, f"stream {name!r} sample {i}: not a pose (a zero "
                               "quaternion or rotation)", field=name)
    seq = np.arange(t.size, dtype=np.int64)
    samples = PoseSamples.from_eyes(t, t.copy(), t.copy(), seq, eyes)
    from tracker.trace import rig_to_dict

    srate = float(_first(info, "nominal_srate", "0") or 0)
    rate = srate if srate > 0 else (1e9 * (t.size - 1) / float(t[-1] - t[0]) if t.size > 1
                                    else 1.0)
    meta = {
        "rate_hz": rate, "source": f"replay://{p}?stream={name}",
        "software_version": "xdf", "created_utc":
            _dt.datetime.now(_dt.UTC).isoformat(timespec="seconds"),
        "rig": rig_to_dict(pose_rig(ipd_m)), "poses": "eyes",
        "xdf": {"file": p, "stream": name, "type": _first(info, "type"), "layout": lay,
                "channels": n_ch, "truncated": scan.truncated is not None},
        "events": _events(streams),
    }
    return Trace(path=p, meta=meta, samples=samples, left=np.ascontiguousarray(eyes[:, :3]),
                 right=np.ascontiguousarray(eyes[:, 3:]), complete=scan.truncated is None,
                 end=None, dropped_lines=0)


def summarize_xdf(path: str | os.PathLike[str], *, allow_truncated: bool = False
                  ) -> dict[str, Any]:
    """Every stream of an XDF file (name, type, channels, samples, rate) and its markers."""
    p = str(path)
    scan, streams = _load(p, allow_truncated)
    rows = []
    for s in streams:
        info = s["info"]
        ts = np.asarray(s["time_stamps"], dtype=np.float64)
        rows.append({"name": _first(info, "name"), "type": _first(info, "type"),
                     "channel_count": int(_first(info, "channel_count", "0") or 0),
                     "channel_format": _first(info, "channel_format"),
                     "samples": int(ts.size),
                     "duration_s": float(ts[-1] - ts[0]) if ts.size > 1 else 0.0,
                     "nominal_srate": float(_first(info, "nominal_srate", "0") or 0)})
    return {"path": p, "streams": rows, "events": _events(streams),
            "truncated": scan.truncated is not None}
