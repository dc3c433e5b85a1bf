"""A minimal writer of XDF files (the format LabRecorder records), after the XDF specification.

It writes what a recording needs and nothing more: the file header, one stream header per
stream, samples chunks (every sample with its timestamp), clock offsets and stream footers.
It is here for tests, the benchmarks and for users who want to hand a motion to a tool that
reads XDF (``tracker convert`` goes the other way). Numeric channels are float32, float64 or
int32; marker streams are strings.

Layout (specification 1.0): ``XDF:``, then chunks of ``[NumLengthBytes][Length][Tag]
[Content]``; tags 1 FileHeader, 2 StreamHeader, 3 Samples, 4 ClockOffset, 6 StreamFooter.
"""

from __future__ import annotations

import os
import struct
from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import Any
from xml.sax.saxutils import escape

import numpy as np

__all__ = ["XdfStreamSpec", "write_xdf"]

_FORMATS = {"float32": "<f4", "double64": "<f8", "int32": "<i4"}


@dataclass
class XdfStreamSpec:
    """One stream to write.

    Attributes
    ----------
    name, type : str
    channel_format : str
        ``float32``, ``double64``, ``int32`` or ``string``.
    time_stamps : sequence of float
        Seconds, one per sample.
    series : (N, C) array, or N lists of C strings
    nominal_srate : float
        0 for an irregular stream (markers).
    labels, units : sequence of str, optional
        Declared in the header's ``desc/channels``.
    clock_offsets : sequence of (collection_time_s, offset_s)
    channel_count : int, optional
        Declared channel count (default: the series').
    """

    name: str
    type: str
    channel_format: str
    time_stamps: Sequence[float]
    series: Any
    nominal_srate: float = 0.0
    labels: Sequence[str] | None = None
    units: Sequence[str] | None = None
    clock_offsets: Sequence[tuple[float, float]] = field(default_factory=list)
    channel_count: int | None = None


def _varlen(n: int) -> bytes:
    if n < 256:
        return b"\x01" + struct.pack("<B", n)
    if n < 2**32:
        return b"\x04" + struct.pack("<I", n)
    return b"\x08" + struct.pack("<Q", n)


def _chunk(tag: int, content: bytes) -> bytes:
    return _varlen(len(content) + 2) + struct.pack("<H", tag) + content


def _header_xml(sid: int, s: XdfStreamSpec, n_ch: int) -> bytes:
    chans = ""
    if s.labels is not None:
        units = list(s.units) if s.units is not None else [""] * len(s.labels)
        chans = "<channels>" + "".join(
            f"<channel><label>{escape(lb)}</label>" + (f"<unit>{escape(u)}</unit>" if u else "")
            + "</channel>" for lb, u in zip(s.labels, units, strict=True)) + "</channels>"
    return (f'<?xml version="1.0"?><info><name>{escape(s.name)}</name>'
            f"<type>{escape(s.type)}</type><channel_count>{n_ch}</channel_count>"
            f"<nominal_srate>{s.nominal_srate}</nominal_srate>"
            f"<channel_format>{s.channel_format}</channel_format>"
            f"<source_id>src-{sid}</source_id><created_at>0</created_at>"
            f"<desc>{chans}</desc></info>").encode()


def _samples(sid: int, s: XdfStreamSpec, start: int, stop: int) -> bytes:
    ts = np.asarray(s.time_stamps, dtype=np.float64)[start:stop]
    out = [struct.pack("<I", sid), _varlen(stop - start)]
    if s.channel_format == "string":
        rows = list(s.series)[start:stop]
        for t, row in zip(ts.tolist(), rows, strict=True):
            out.append(b"\x08" + struct.pack("<d", t))
            for v in row:
                b = str(v).encode()
                out.append(_varlen(len(b)) + b)
    else:
        vals = np.asarray(s.series, dtype=_FORMATS[s.channel_format])[start:stop]
        for t, row in zip(ts.tolist(), vals, strict=True):
            out.append(b"\x08" + struct.pack("<d", t) + row.tobytes())
    return b"".join(out)


def write_xdf(path: str | os.PathLike[str], streams: Sequence[XdfStreamSpec], *,
              chunk: int = 500) -> None:
    """Write ``streams`` to ``path`` as an XDF file (stream ids 1, 2, ...; samples in chunks
    of ``chunk``, interleaved between the streams)."""
    parts = [b"XDF:", _chunk(1, b'<?xml version="1.0"?><info><version>1.0</version></info>')]
    counts = []
    for sid, s in enumerate(streams, start=1):
        n = len(s.time_stamps)
        if s.channel_count is not None:
            n_ch = s.channel_count
        elif not n:
            n_ch = 1
        elif s.channel_format == "string":
            n_ch = len(next(iter(s.series)))
        else:
            n_ch = np.asarray(s.series).reshape(n, -1).shape[1]
        counts.append(n)
        parts.append(_chunk(2, struct.pack("<I", sid) + _header_xml(sid, s, n_ch)))
    longest = max(counts, default=0)
    for start in range(0, longest, chunk):
        for sid, s in enumerate(streams, start=1):
            if start < counts[sid - 1]:
                parts.append(_chunk(3, _samples(sid, s, start, min(start + chunk,
                                                                   counts[sid - 1]))))
    for sid, s in enumerate(streams, start=1):
        for ct, off in s.clock_offsets:
            parts.append(_chunk(4, struct.pack("<Idd", sid, ct, off)))
        ts = list(s.time_stamps)
        footer = (f'<?xml version="1.0"?><info><first_timestamp>{ts[0] if ts else 0}'
                  f"</first_timestamp><last_timestamp>{ts[-1] if ts else 0}</last_timestamp>"
                  f"<sample_count>{len(ts)}</sample_count></info>").encode()
        parts.append(_chunk(6, struct.pack("<I", sid) + footer))
    with open(path, "wb") as fh:
        fh.write(b"".join(parts))
