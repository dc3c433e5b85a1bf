"""``latency-lab tracker ...``: emulate a device, record a trace, inspect a trace, convert an
XDF recording's pose stream into a trace."""

from __future__ import annotations

import argparse
import json
import signal
import sys
import tempfile
from pathlib import Path
from typing import Any
from urllib.parse import parse_qsl, urlencode, urlsplit, urlunsplit

import numpy as np

from labio import write_atomic
from latency_lab._version import __version__
from latency_lab.commands._emulate_port import open_port, sigterm_stops
from latency_lab.errors import CLIError, user_path
from latency_lab.outdir import refuse_data_tree
from tracker import (
    DisconnectedError,
    TraceWriter,
    eye_positions,
    open_source,
    read_trace,
    summarize_trace,
)
from tracker.emulator import Emulator, Faults
from tracker.poses import is_pose_rig

__all__ = ["add_arguments"]


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.description = "Tracker devices and traces."
    tsub = p.add_subparsers(dest="tracker_command", metavar="SUBCOMMAND")
    tsub.required = True

    e = tsub.add_parser(
        "emulate", help="play a tracker device speaking HCI or the stream frame",
        description="Play a MicroScribe-like arm on a serial link, paced at the baud rate. "
                    "With --pty the device path is the first line of stdout; a JSON summary "
                    "is the last.")
    e.add_argument("--protocol", required=True, choices=("hci", "stream", "photodiode"),
                   help="photodiode: a light sensor board watching --region of the X screen")
    e.add_argument("--rate", type=float, default=5000.0, metavar="HZ",
                   help="sample rate of synthetic motion (default 5000; a trace keeps its own)")
    e.add_argument("--duration", type=float, default=None, metavar="S",
                   help="stop after S seconds (default: when the motion ends; endless for "
                        "synthetic motion without a duration)")
    e.add_argument("--motion", default="synthetic://sway", metavar="URL-or-trace",
                   help="a synthetic:// URL, replay://PATH or a trace file "
                        "(default synthetic://sway)")
    g = e.add_mutually_exclusive_group(required=True)
    g.add_argument("--pty", action="store_true", help="open a pseudo-terminal and print its path")
    g.add_argument("--url", metavar="URL", help="a serial device or any pyserial URL")
    e.add_argument("--link", metavar="PATH",
                   help="with --pty: also make PATH a symlink to the device (stable across "
                        "restarts)")
    e.add_argument("--baud", type=int, default=None,
                   help="link speed (default 2000000 for stream, 115200 for hci)")
    f = e.add_argument_group("faults")
    f.add_argument("--flip-rate", type=float, default=0.0, metavar="P",
                   help="per-byte probability of a flipped bit")
    f.add_argument("--drop-rate", type=float, default=0.0, metavar="P",
                   help="per-byte probability of a dropped byte")
    f.add_argument("--insert-rate", type=float, default=0.0, metavar="P",
                   help="per-byte probability of an inserted byte")
    f.add_argument("--burst-every", type=float, default=0.0, metavar="S",
                   help="a burst of garbage every S seconds")
    f.add_argument("--burst-bytes", type=int, default=32, metavar="N")
    f.add_argument("--dropout-at", type=float, default=0.0, metavar="S",
                   help="go silent at S seconds ...")
    f.add_argument("--dropout-for", type=float, default=0.0, metavar="S", help="... for S seconds")
    f.add_argument("--disconnect-after", type=float, default=0.0, metavar="S",
                   help="close the link after S seconds")
    f.add_argument("--seed", type=int, default=0, help="seed of the fault generator")
    ph = e.add_argument_group("photodiode (--protocol photodiode)")
    ph.add_argument("--lag-ms", type=float, default=0.0, metavar="MS",
                    help="delay from the screen changing to the sensor's crossing (default 0)")
    ph.add_argument("--region", default="0,0,16,16", metavar="X,Y,W,H",
                    help="the screen pixels the sensor covers (default 0,0,16,16: the "
                         "top-left corner, where calibrate flashes its patch)")
    ph.add_argument("--threshold", type=float, default=128.0, metavar="LEVEL",
                    help="mean brightness 0..255 whose crossing is reported (default 128)")
    ph.add_argument("--beat-ms", type=float, default=10.0, metavar="MS",
                    help="interval of the board's clock beats (default 10)")
    ph.add_argument("--drift-ppm", type=float, default=0.0, metavar="PPM",
                    help="the board counter's rate error (default 0)")
    e.set_defaults(func=_emulate)

    r = tsub.add_parser("record", help="record a tracker source into a trace file",
                        description="Record a tracker source (synthetic://, replay://, "
                                    "serial://, a pyserial URL or lsl://) into a trace file.")
    r.add_argument("--source", required=True, metavar="URL")
    r.add_argument("--duration", required=True, type=float, metavar="S",
                   help="seconds of stream time to record")
    r.add_argument("--out", required=True, metavar="FILE")
    r.add_argument("--overwrite", action="store_true", help="replace FILE if it exists")
    r.set_defaults(func=_record)

    i = tsub.add_parser("inspect", help="summarise a trace file or an XDF recording",
                        description="Summarise a trace: rate, gaps, dropped frames, range of "
                                    "motion. For an XDF recording (*.xdf): its streams, its "
                                    "markers and, where it has one (or --stream names it), "
                                    "its pose stream as a trace.")
    i.add_argument("file", metavar="FILE")
    i.add_argument("--stream", metavar="NAME",
                   help="XDF: the pose stream to summarise (default: the only one)")
    i.add_argument("--json", action="store_true", help="print the summary as JSON")
    i.add_argument("--allow-truncated", action="store_true",
                   help="drop a cut-off last line instead of failing")
    i.set_defaults(func=_inspect)

    c = tsub.add_parser("convert", help="an XDF recording's pose stream as a trace file",
                        description="Write the pose stream of an XDF recording (LabRecorder's) "
                                    "as a trace file (the platform's CSV format, no counts); "
                                    "its marker streams go into the header's events.")
    c.add_argument("file", metavar="FILE.xdf")
    c.add_argument("--stream", metavar="NAME",
                   help="the pose stream (default: the recording's only one)")
    c.add_argument("--out", required=True, metavar="FILE")
    c.add_argument("--overwrite", action="store_true", help="replace FILE if it exists")
    c.add_argument("--ipd-mm", type=float, default=63.0, metavar="MM",
                   help="interpupillary distance for a head-pose stream (default 63)")
    c.add_argument("--allow-truncated", action="store_true",
                   help="keep the samples before a cut-off chunk instead of failing")
    c.set_defaults(func=_convert)


# --------------------------------------------------------------------------- emulate
def _motion_url(motion: str, rate: float) -> str:
    if "://" not in motion:
        return f"replay://{motion}"
    parts = urlsplit(motion)
    if parts.scheme == "synthetic":
        q = dict(parse_qsl(parts.query, keep_blank_values=True))
        q.setdefault("rate_hz", str(int(rate)))
        return urlunsplit(parts._replace(query=urlencode(q)))
    return motion


def _emulate(args: argparse.Namespace) -> int:
    if args.protocol == "photodiode":
        from latency_lab.commands._photodiode_emulate import emulate_photodiode

        return emulate_photodiode(args)
    if args.rate <= 0:
        raise CLIError("tracker emulate: --rate must be positive")
    if args.duration is not None and args.duration <= 0:
        raise CLIError("tracker emulate: --duration must be positive")
    if args.link and not args.pty:
        raise CLIError("tracker emulate: --link needs --pty")
    try:
        faults = Faults(flip_rate=args.flip_rate, drop_rate=args.drop_rate,
                        insert_rate=args.insert_rate, burst_every_s=args.burst_every,
                        burst_bytes=args.burst_bytes, dropout_at_s=args.dropout_at,
                        dropout_s=args.dropout_for, disconnect_after_s=args.disconnect_after,
                        seed=args.seed)
    except ValueError as exc:
        raise CLIError(f"tracker emulate: {exc}") from None
    baud = args.baud or (2_000_000 if args.protocol == "stream" else 115200)
    if baud <= 0:
        raise CLIError("tracker emulate: --baud must be positive")
    with user_path(args.motion):
        motion = open_source(_motion_url(args.motion, args.rate))
    if is_pose_rig(motion.rig):
        motion.close()
        raise CLIError(f"tracker emulate: --motion {args.motion} is a pose source (eye poses, "
                       "no arm counts); the emulator plays an arm: give synthetic:// motion "
                       "or an arm's trace")

    stop, old = sigterm_stops()
    try:
        port = open_port(args, baud)
    except BaseException:
        signal.signal(signal.SIGTERM, old)
        raise
    emu: Emulator | None = None
    code = 0
    try:
        if args.pty:
            print(port.path, flush=True)
        emu = Emulator(args.protocol, port, motion, baud=baud, duration_s=args.duration,
                       faults=faults)
        emu.run()
    except KeyboardInterrupt:
        code = 0 if stop["now"] else 130
    finally:
        signal.signal(signal.SIGTERM, signal.SIG_IGN)  # a second SIGTERM: let the close end
        # Up to 3 s for the host to read the last bytes: a loaded machine may not schedule
        # the reader for a second, and those frames were sent (a real UART keeps them too).
        port.close(drain_s=0.0 if emu is None or emu.stats.disconnected else 3.0)
        signal.signal(signal.SIGTERM, old)
        if emu is not None:
            summary = {"emulator": {"protocol": args.protocol, "baud": baud,
                                    "device": port.path, **emu.stats.as_dict()}}
            print(json.dumps(summary), flush=True)
    return code


# --------------------------------------------------------------------------- record
def _record(args: argparse.Namespace) -> int:
    if not args.duration > 0:
        raise CLIError("tracker record: --duration must be positive")
    src = open_source(args.source)
    limit_ns = int(args.duration * 1e9)
    clock = getattr(src, "clock_info", None)  # how an LSL stream's clock was mapped
    t_first: int | None = None
    ended = "duration"
    try:
        with user_path(args.out):
            writer = TraceWriter(args.out, rig=src.rig, rate_hz=src.rate_hz,
                                 source=args.source, overwrite=args.overwrite,
                                 software_version=__version__,
                                 extra_meta={"device": getattr(src, "device_info", None) or None,
                                             "timestamp_resolution_ns":
                                             src.timestamp_resolution_ns,
                                             **({"clock": clock} if clock else {})})
    except BaseException:
        src.close()  # a port left open would stay busy
        raise
    err: BaseException | None = None
    try:
        while True:
            s = src.read(timeout_s=0.05)
            if len(s):
                if t_first is None:
                    t_first = int(s.t_ns[0])
                keep = (s.t_ns - t_first) < limit_ns
                part = s[np.flatnonzero(keep)] if not keep.all() else s
                if len(part):
                    left, right = eye_positions(part, src.rig)
                    writer.write(part, left, right)
                if not keep.all():
                    break
            if src.exhausted:
                ended = "source exhausted"
                break
    except DisconnectedError as exc:
        ended = f"disconnected: {exc}"
        err = exc
    except KeyboardInterrupt:
        ended = "interrupted"
        err = KeyboardInterrupt()
    finally:
        stats = dict(src.stats)
        src.close()
        writer.close(stats={"ended": ended, **stats})
    print(f"recorded {writer.samples_written} samples to {args.out} ({ended})",
          file=sys.stderr)
    if err is not None:
        raise err
    return 0


# --------------------------------------------------------------------------- inspect
def _inspect(args: argparse.Namespace) -> int:
    if str(args.file).lower().endswith(".xdf"):
        return _inspect_xdf(args)
    if args.stream is not None:
        raise CLIError(f"tracker inspect: --stream is for an XDF recording (*.xdf), not "
                       f"{args.file}")
    with user_path(args.file):
        trace = read_trace(args.file, allow_truncated=args.allow_truncated)
    s = summarize_trace(trace)
    if args.json:
        print(json.dumps(s, indent=2))
        return 0
    print(_format_summary(s))
    return 0


def _inspect_xdf(args: argparse.Namespace) -> int:
    from tracker.xdf import summarize_xdf

    with user_path(args.file):
        rec = summarize_xdf(args.file, allow_truncated=args.allow_truncated)
        poses = [r for r in rec["streams"] if r["channel_format"] != "string"
                 and r["channel_count"] in (6, 7, 16)]
        trace = None
        if args.stream is not None or len(poses) == 1:
            trace = summarize_trace(read_trace(args.file, stream=args.stream,
                                               allow_truncated=args.allow_truncated))
    if args.json:
        print(json.dumps({**rec, "pose_trace": trace}, indent=2))
        return 0
    lines = [f"recording {rec['path']}" + ("  (TRUNCATED: cut off inside a chunk)"
                                            if rec["truncated"] else "")]
    for r in rec["streams"]:
        lines.append(f"stream    {r['name']!r}: {r['type'] or 'no type'}, {r['channel_count']} "
                     f"x {r['channel_format']}, {r['samples']} samples over "
                     f"{r['duration_s']:.3f} s (nominal {r['nominal_srate']:g} Hz)")
    ev = rec["events"]
    t0 = ev[0]["t_ns"] if ev else 0
    lines.append(f"events    {len(ev)} markers" + (":" if ev else ""))
    for e in ev[:20]:
        lines.append(f"  {(e['t_ns'] - t0) / 1e9:10.4f} s  {e['stream']}: {e['marker']}")
    if len(ev) > 20:
        lines.append(f"  ... and {len(ev) - 20} more (--json lists them all)")
    print("\n".join(lines))
    if trace is not None:
        print(_format_summary(trace))
    return 0


# --------------------------------------------------------------------------- convert
def _convert(args: argparse.Namespace) -> int:
    if not str(args.file).lower().endswith(".xdf"):
        raise CLIError(f"tracker convert: {args.file} is not an XDF recording (*.xdf)")
    if not 0 < args.ipd_mm < 100:
        raise CLIError("tracker convert: --ipd-mm must be in (0, 100)")
    from tracker.xdf import read_xdf_trace

    # The output policy for one file: never inside participant data, never over a file
    # without --overwrite, written whole (labio.write_atomic: a failed run leaves nothing).
    refuse_data_tree(args.out, "tracker convert")
    with user_path(args.file):
        tr = read_xdf_trace(args.file, stream=args.stream, ipd_m=args.ipd_mm / 1000,
                            allow_truncated=args.allow_truncated)
    out = Path(args.out)
    if out.exists() and not args.overwrite:
        raise CLIError(f"{args.out}: exists; give --overwrite to replace it, or another --out")
    extra = {k: v for k, v in tr.meta.items()
             if k not in ("rate_hz", "source", "software_version", "created_utc", "rig")}
    if not out.parent.is_dir():
        raise CLIError(f"{args.out}: the folder {str(out.parent)!r} does not exist")
    with tempfile.TemporaryDirectory() as d, user_path(args.out):
        tmp = Path(d) / out.name
        with TraceWriter(tmp, rig=tr.rig(), rate_hz=tr.rate_hz, source=tr.meta["source"],
                         extra_meta=extra, software_version=__version__) as w:
            w.write(tr.samples, tr.left, tr.right)
        write_atomic(out, tmp.read_bytes())  # whole: a failed run leaves no half file
    print(f"converted {len(tr.samples)} samples of stream {tr.meta['xdf']['stream']!r} "
          f"({tr.meta['xdf']['layout']}) and {len(tr.meta['events'])} markers to {args.out}",
          file=sys.stderr)
    return 0


def _fmt(v: float | None, spec: str) -> str:
    return "n/a" if v is None else format(v, spec)


def _format_summary(s: dict[str, Any]) -> str:
    lines = [f"trace     {s['path']}",
             f"source    {s['source']}  (software {s['software_version']})",
             f"samples   {s['samples']} over {s['duration_s']:.3f} s",
             f"rate      {_fmt(s['rate_hz'], '.1f')} Hz measured, {s['nominal_rate_hz']:g} Hz "
             f"nominal (median interval {_fmt(s['median_interval_ms'], '.4f')} ms)",
             f"gaps      {s['gaps']['count']} intervals over 1.5x the mean"
             + (f" (longest {s['gaps']['max_ms']:.3f} ms)" if s["gaps"]["count"] else ""),
             f"dropped   {s['dropped_frames']} frames (sequence gaps)"]
    if s.get("head_range_m"):
        hr = s["head_range_m"]
        lines.append("head      " + "  ".join(
            f"{ax} {hr[ax][0]:+.3f}..{hr[ax][1]:+.3f} m" for ax in "xyz"))
        lines.append(f"speed     peak lateral {_fmt(s['peak_lateral_speed_mps'], '.3f')} m/s, "
                     f"peak yaw {_fmt(s['peak_yaw_rate_dps'], '.1f')} deg/s")
        lat = s["transport_latency_ms"]
        lines.append(f"latency   receive minus sample: median {lat['median']:.3f} ms, "
                     f"p99 {lat['p99']:.3f} ms")
    for j in s.get("joints", []):
        travel = "" if j["travel_deg"] is None else f" ({j['travel_deg']:.2f} deg travel)"
        lines.append(f"joint {j['joint']}   counts {j['count_min']}..{j['count_max']}{travel}")
    if s["complete"]:
        ended = (s["end"] or {}).get("stats", {}).get("ended")
        lines.append("complete  yes" + (f" (ended: {ended})" if ended else ""))
    else:
        lines.append("complete  NO: no #end line, the recording was cut short"
                     + (f"; dropped {s['dropped_lines']} truncated line"
                        if s["dropped_lines"] else ""))
    return "\n".join(lines)
