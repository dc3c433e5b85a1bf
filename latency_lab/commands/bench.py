"""``latency-lab bench``: benchmarks that print figures and never fail on speed.

Each benchmark yields rows: flat dicts with a ``name``. Speeds are medians of several
repeats, and each comes with its baseline from the same run (frames per second against the
5 kHz tracker rate; the numba kernels against the numpy reference), because these machines
are noisy. ``--json`` prints one JSON object per row on stdout instead of the table.

Benchmarks
----------
``renderer``
    The JIT renderer simulator (see :mod:`latency_lab.bench.renderer`): rows with ``name``
    (mono or stereo), ``policy``, ``kernel`` (numba, numpy or metrics-only), ``seconds``,
    ``realtime_factor``, ``mpix_per_s`` and ``error``, for the kernels, the update policies
    and the blend modes.
``protocols.staircase_bias``
    The default staircase design against simulated observers of known threshold (15 ms,
    Weibull slope 3.5): bias and SD of the threshold estimate against the number of
    reversals (goal: |bias| <= 1 ms at the default design), and the run time.
``analysis.*``
    ``analysis.fit``, ``.psignifit``, ``.coverage``, ``.bootstrap_cost`` and ``.report``:
    the speed of a fit with its interval (goal <= 0.2 s, against psignifit 4), agreement
    with psignifit (goal within 1 ms), interval coverage over simulated datasets (goal
    92-98 %), run time against CI error per bootstrap count, and a whole report (see
    :mod:`latency_lab.bench.analysis`).
``tracker.stream_parse``
    The stream-frame parser on a buffer of 10^6 frames (10^5 with ``--quick``) with 1 % of the
    frames damaged (a flipped bit, a dropped byte or an inserted byte): frames/s fed as one
    buffer and in 64 KiB chunks, and whether every intact frame came back exactly.
``tracker.hci_parse``
    The same for HCI packets (damage: an inserted marker byte or a lost data byte).
``tracker.pty_stream``
    The emulator in a child process sends the stream protocol at 5 kHz over a real
    pseudo-terminal for 10 s (2 s with ``--quick``); the serial source receives it. Frames sent
    against frames received in the steady state (from 1 s on; before the host reads, the
    device's frames overrun the pty as a UART's would, and that loss is reported apart), and
    the jitter of their arrival: the delay of each frame beyond the fastest one
    (``recv_t_ns - t_ns``) and the interval between reads.
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import statistics
import subprocess
import sys
import time
from collections.abc import Callable
from typing import Any

import numpy as np

__all__ = ["BENCHMARKS", "PLOTS", "register", "run_benchmarks", "write_results"]

TRACKER_RATE_HZ = 5000


def register(sub: Any) -> None:
    p = sub.add_parser("bench", help="run the benchmarks and print their figures",
                       description="Run benchmarks; figures are medians of repeats, with "
                                   "their baselines from the same run.")
    p.add_argument("--only", action="append", metavar="NAME",
                   help=f"run only this benchmark (repeatable): {', '.join(BENCHMARKS)}")
    p.add_argument("--quick", action="store_true", help="smaller sizes, for a fast look")
    p.add_argument("--repeat", type=int, default=5, help="repeats per timing (default 5)")
    p.add_argument("--json", action="store_true",
                   help="print one JSON object per result row on stdout (no table)")
    p.add_argument("--out", metavar="DIR",
                   help="also write DIR/bench.csv (every row) and run-time-against-error "
                        "plots (DIR/<benchmark>.png)")
    p.set_defaults(func=_cmd)


def _cmd(args: argparse.Namespace) -> int:
    from latency_lab.errors import CLIError

    names = args.only or list(BENCHMARKS)
    unknown = [n for n in names if n not in BENCHMARKS]
    if unknown:
        raise CLIError(f"bench: unknown benchmark {unknown[0]!r}; choose from "
                       f"{', '.join(BENCHMARKS)}")
    if args.repeat < 1:
        raise CLIError("bench: --repeat must be >= 1")
    if args.json:
        def emit(row: dict[str, Any]) -> None:
            print(json.dumps(row), flush=True)

        rows = run_benchmarks(names, quick=args.quick, repeat=args.repeat, emit=emit,
                              echo=lambda m: print(m, file=sys.stderr, flush=True))
    else:
        rows = run_benchmarks(names, quick=args.quick, repeat=args.repeat, emit=_print_row,
                              echo=lambda m: print(m, flush=True))
    if args.out:
        files = write_results(rows, args.out)
        print(f"bench: wrote {', '.join(str(f) for f in files)}",
              file=sys.stderr if args.json else sys.stdout)
    return 0


#: (time column, error column, label columns) of each benchmark's run-time-against-error plot.
PLOTS: dict[str, tuple[str, str, tuple[str, ...]]] = {
    "renderer": ("realtime_factor", "error", ("name", "policy", "kernel")),
    "analysis.bootstrap_cost": ("seconds_median", "ci_error_ms", ("n_boot",)),
    "simulate.scaling": ("seconds", "speedup_vs_1_worker", ("workers",)),
    "protocols.staircase_bias": ("trials_per_session", "bias_ms", ("n_reversals",)),
    "mixed_reality.tessellation": ("seconds", "psnr_db", ("scene", "tessellation")),
}


def write_results(rows: list[dict[str, Any]], out_dir: str) -> list[Any]:
    """``bench.csv`` with every row (the union of the columns), and one plot per benchmark
    listed in :data:`PLOTS` that ran."""
    import csv
    from pathlib import Path

    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    cols: list[str] = []
    for r in rows:
        cols += [k for k in r if k not in cols]
    path = out / "bench.csv"
    with open(path, "w", newline="", encoding="utf-8") as fh:
        w = csv.DictWriter(fh, fieldnames=cols)
        w.writeheader()
        for r in rows:
            w.writerow({k: json.dumps(v) if isinstance(v, list | dict) else v
                        for k, v in r.items()})
    files: list[Any] = [path]
    for name, (tcol, ecol, labels) in PLOTS.items():
        sel = [r for r in rows if r.get("name") == name and tcol in r and ecol in r
               and isinstance(r[tcol], int | float) and isinstance(r[ecol], int | float)]
        if not sel:
            continue
        import matplotlib

        matplotlib.use("Agg", force=False)
        import matplotlib.pyplot as plt

        fig, ax = plt.subplots(figsize=(6.5, 4))
        fig.subplots_adjust(left=0.12, right=0.97, top=0.9, bottom=0.13)
        ax.plot([r[tcol] for r in sel], [r[ecol] for r in sel], "o")
        for r in sel:
            ax.annotate(" ".join(str(r.get(k, "")) for k in labels), (r[tcol], r[ecol]),
                        fontsize=6, xytext=(3, 3), textcoords="offset points")
        if name == "renderer":
            ax.set_xscale("log")
        ax.set_xlabel(tcol)
        ax.set_ylabel(ecol + (f" ({sel[0]['error_unit']})" if "error_unit" in sel[0] else ""))
        ax.set_title(f"{name}: run time against error", fontsize=9)
        p = out / f"{name}.png"
        fig.savefig(p, dpi=90)
        plt.close(fig)
        files.append(p)
    return files


def _print_row(row: dict[str, Any]) -> None:
    head = "  ".join(f"{k}={_fmt(row[k])}" for k in ("name", "policy", "kernel") if k in row)
    print(head, flush=True)
    for k, v in row.items():
        if k not in ("name", "policy", "kernel", "software_version"):
            print(f"    {k:32s} {_fmt(v)}", flush=True)


def run_benchmarks(names: list[str], *, quick: bool = False, repeat: int = 5,
                   emit: Callable[[dict[str, Any]], Any] | None = None,
                   echo: Callable[[str], Any] = print) -> list[dict[str, Any]]:
    """Run benchmarks by name; every result row goes to ``emit`` and into the list returned."""
    from latency_lab._version import __version__

    echo(f"latency-lab {__version__} bench on {platform.platform()}, {os.cpu_count()} CPUs, "
         f"Python {platform.python_version()}{' (quick)' if quick else ''}")
    rows: list[dict[str, Any]] = []
    for name in names:
        echo(f"{name} ...")
        t0 = time.perf_counter()
        for row in BENCHMARKS[name](quick=quick, repeat=repeat):
            row = {"name": name, **row} if "name" not in row else row
            row["software_version"] = __version__
            rows.append(row)
            if emit is not None:
                emit(row)
        echo(f"{name}: {time.perf_counter() - t0:.1f} s")
    return rows


def _fmt(v: Any) -> str:
    if isinstance(v, float):
        return f"{v:.4g}" if abs(v) < 1e5 else f"{v:.4e}"
    return str(v)


def _median_time(fn: Callable[[], Any], repeat: int) -> tuple[float, Any]:
    times, result = [], None
    for _ in range(repeat):
        t0 = time.perf_counter()
        result = fn()
        times.append(time.perf_counter() - t0)
    return statistics.median(times), result


# --------------------------------------------------------------------------- parsers
def _stream_buffer(n: int, rng: np.random.Generator) -> tuple[bytes, np.ndarray, int, np.ndarray]:
    """n frames of 5 counts, 1 % damaged (never the last).

    Returns the bytes, the indices of intact frames, the number damaged and the counts sent.
    """
    from tracker import stream

    n_j = 5
    seq = np.arange(n, dtype=np.int64) % 65536
    t_us = (np.arange(n, dtype=np.int64) * 200) % (1 << 32)
    counts = rng.integers(0, 65536, (n, n_j), dtype=np.int64)
    flen = stream.frame_length(n_j)
    raw = np.frombuffer(stream.encode_frames(seq, t_us, counts), dtype=np.uint8)
    bad = np.sort(rng.choice(n - 1, size=n // 100, replace=False))
    kind = rng.integers(0, 3, bad.size)  # 0 flip, 1 drop, 2 insert
    frames = raw.reshape(n, flen).copy()
    # Damage lies inside the frame: an insertion at position 0 would only put garbage
    # before an intact frame.
    pos = rng.integers(1, flen, bad.size)
    flip = kind == 0
    frames[bad[flip], pos[flip]] ^= (np.uint8(1) << rng.integers(0, 8, int(flip.sum()))
                                     .astype(np.uint8))
    pieces: list[np.ndarray] = []
    last = 0
    for b, k, p in zip(bad[~flip].tolist(), kind[~flip].tolist(), pos[~flip].tolist(),
                       strict=True):
        pieces.append(frames[last:b].ravel())
        f = frames[b]
        if k == 1:
            pieces.append(np.delete(f, p))
        else:
            pieces.append(np.insert(f, p, np.uint8(rng.integers(0, 256))))
        last = b + 1
    pieces.append(frames[last:].ravel())
    intact = np.setdiff1d(np.arange(n), bad)
    return np.concatenate(pieces).tobytes(), intact, int(bad.size), counts


def _hci_buffer(n: int, rng: np.random.Generator) -> tuple[bytes, np.ndarray, int, np.ndarray]:
    from tracker import hci

    cmd = hci.command_byte(5, 0, timestamp=True)
    ts = np.arange(n, dtype=np.int64) % 16384
    angles = rng.integers(0, 16384, (n, 5), dtype=np.int64)
    plen = hci.packet_length(cmd)
    pk = np.frombuffer(hci.encode_packets(cmd, ts, angles), dtype=np.uint8).reshape(n, plen)
    bad = np.sort(rng.choice(n - 1, size=n // 100, replace=False))
    kind = rng.integers(0, 2, bad.size)  # 0: inserted marker byte, 1: lost data byte
    pieces: list[np.ndarray] = []
    last = 0
    for b, k in zip(bad.tolist(), kind.tolist(), strict=True):
        pieces.append(pk[last:b].ravel())
        p = int(rng.integers(1, plen))
        if k == 0:
            garbage = np.uint8(0xF0)  # MSB set, config-flagged: never an expected header
            pieces.append(np.insert(pk[b], p, garbage))
        else:
            pieces.append(np.delete(pk[b], p))
        last = b + 1
    pieces.append(pk[last:].ravel())
    intact = np.setdiff1d(np.arange(n), bad)
    return np.concatenate(pieces).tobytes(), intact, int(bad.size), angles


def _parse_bench(kind: str, *, quick: bool, repeat: int) -> dict[str, Any]:
    from tracker import hci, stream
    from tracker.framing import Frames

    n = 100_000 if quick else 1_000_000
    rng = np.random.default_rng(7)
    if kind == "stream":
        data, intact, n_bad, counts_sent = _stream_buffer(n, rng)

        def make() -> Any:
            return stream.StreamParser(n_counts=5)
    else:
        data, intact, n_bad, counts_sent = _hci_buffer(n, rng)
        cmd = hci.command_byte(5, 0, timestamp=True)

        def make() -> Any:
            return hci.HciParser(expect=cmd)

    def one_buffer() -> Any:
        p = make()
        return p, Frames.concat([p.feed(data), p.flush()], 5)

    chunk = 65536

    def chunked() -> Any:
        p = make()
        return p, Frames.concat([*(p.feed(data[i:i + chunk]) for i in range(0, len(data), chunk)),
                                 p.flush()], 5)

    t1, (p1, f1) = _median_time(one_buffer, repeat)
    t2, (_p2, f2) = _median_time(chunked, repeat)
    if kind == "stream":
        # Frames are identified by their timestamp (k * 200 us, unique here). A damaged byte
        # can, rarely, move damage into the next frame (a lost last CRC byte equal to the
        # next sync byte), so check that every recovered frame is exactly a sent one and
        # that recovered + counted add up, rather than comparing against a fixed index set.
        k = f1.device_ticks // 200
        exact = bool(np.array_equal(f1.seq, k % 65536)
                     and np.array_equal(f1.counts, counts_sent[k])
                     and np.array_equal(f2.seq, f1.seq))
        counted = p1.stats.frames_lost
    else:
        exact = bool(np.array_equal(f1.device_ticks, intact % 16384)
                     and np.array_equal(f1.counts, counts_sent[intact])
                     and np.array_equal(f2.counts, f1.counts))
        counted = p1.stats.extra.get("cut_short", p1.stats.frames_bad)
    fps1, fps2 = n / t1, n / t2
    return {
        "frames": n,
        "bytes": len(data),
        "damaged_frames": n_bad,
        "damaged_counted": int(counted),
        "recovered_frames": len(f1),
        "recovered_frames_exact": exact,
        "frames_per_s_one_buffer": round(fps1),
        "frames_per_s_64KiB_chunks": round(fps2),
        "x_tracker_rate_5kHz": round(min(fps1, fps2) / TRACKER_RATE_HZ, 1),
        "goal_1e6_frames_per_s_met": min(fps1, fps2) >= 1e6,
        "repeats": repeat,
    }


def bench_stream_parse(*, quick: bool = False, repeat: int = 5) -> list[dict[str, Any]]:
    return [_parse_bench("stream", quick=quick, repeat=repeat)]


def bench_hci_parse(*, quick: bool = False, repeat: int = 5) -> list[dict[str, Any]]:
    return [_parse_bench("hci", quick=quick, repeat=repeat)]


# --------------------------------------------------------------------------- pty run
def bench_pty_stream(*, quick: bool = False, repeat: int = 1) -> list[dict[str, Any]]:
    """Emulator (child process) -> pty -> SerialSource, stream protocol at 5 kHz."""
    from tracker import DisconnectedError, SerialSource

    duration = 2.0 if quick else 10.0
    cmd = [sys.executable, "-m", "latency_lab", "tracker", "emulate", "--protocol", "stream",
           "--pty", "--rate", str(TRACKER_RATE_HZ), "--duration", str(duration)]
    proc = subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    try:
        assert proc.stdout is not None
        path = proc.stdout.readline().strip()
        if not path:
            raise RuntimeError(f"emulator printed no device path: {proc.stderr.read()}")
        src = SerialSource(path, protocol="stream", baud=2_000_000, timeout_s=3.0)
        parts = []
        try:
            while True:
                s = src.read(timeout_s=0.5)
                if len(s):
                    parts.append(s)
        except DisconnectedError:
            pass
        stats = src.stats
        src.close()
        out_s, _err_s = proc.communicate(timeout=30)
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait()
    summary = json.loads(out_s.strip().splitlines()[-1])["emulator"]
    from tracker import Samples

    s = Samples.concat(parts, 5)
    # The device streams from power-up, so frames sent before the host opened the port and
    # began reading overrun the pty's buffer (a real UART loses them too). Steady state is
    # everything from 1 s of device time on: there, every frame sent should arrive.
    dev0 = int(s.device_t_ns[0] - s.seq[0] * 200_000)
    steady = (s.device_t_ns - dev0) >= 1_000_000_000
    ss = s[np.flatnonzero(steady)]
    expected = int(ss.seq[-1] - ss.seq[0] + 1) if len(ss) else 0
    late_us = (ss.recv_t_ns - ss.t_ns) / 1e3
    reads = np.unique(ss.recv_t_ns)
    gaps_us = np.diff(reads) / 1e3 if reads.size > 1 else np.zeros(1)
    dev_dt = np.diff(ss.device_t_ns)
    return [{
        "duration_s": duration,
        "frames_sent": summary["frames_sent"],
        "frames_received": len(s),
        "startup_frames_overrun": summary["frames_sent"] - len(s) - (expected - len(ss)),
        "steady_frames_expected": expected,
        "steady_frames_received": len(ss),
        "steady_frames_lost": expected - len(ss),
        "frames_skipped_by_emulator": summary["frames_skipped_baud"],
        "parser_frames_bad": stats.get("frames_bad", 0),
        "steady_rate_hz": round(len(ss) / max(1e-9, (duration - 1.0)), 1),
        "device_interval_us_median": float(np.median(dev_dt) / 1e3) if dev_dt.size else None,
        "arrival_delay_us_p50": round(float(np.percentile(late_us, 50)), 1),
        "arrival_delay_us_p99": round(float(np.percentile(late_us, 99)), 1),
        "arrival_delay_us_max": round(float(late_us.max()), 1),
        "read_interval_us_p50": round(float(np.percentile(gaps_us, 50)), 1),
        "read_interval_us_p99": round(float(np.percentile(gaps_us, 99)), 1),
        "frames_per_read_mean": round(len(ss) / max(1, reads.size), 2),
    }]


def bench_staircase_bias(*, quick: bool = False, repeat: int = 1) -> list[dict[str, Any]]:
    """Bias and SD of the default design's estimate against the number of reversals."""
    from protocols.validate import staircase_bias

    runs = 200 if quick else 2000
    rows = []
    for n_rev, used in ((8, 4), (12, 8), (16, 10), (20, 14), (24, 18)):
        r = staircase_bias(runs=runs, seed=3, n_reversals=n_rev, reversals_used=used)
        rows.append({"n_reversals": n_rev, "reversals_used": used,
                     "default_design": n_rev == 16,
                     "bias_ms": round(r["bias_ms"], 3), "sd_ms": round(r["sd_ms"], 3),
                     "bias_high_start_ms": round(r["staircase_bias_ms"][0], 3),
                     "bias_low_start_ms": round(r["staircase_bias_ms"][1], 3),
                     "trials_per_session": round(r["trials_mean"], 1), "runs": runs,
                     "seconds": round(r["seconds"], 3),
                     "goal_abs_bias_le_1ms_met": abs(r["bias_ms"]) <= 1.0})
    return rows


def bench_renderer(*, quick: bool = False, repeat: int = 3) -> list[dict[str, Any]]:
    from latency_lab.bench.renderer import renderer_rows

    return renderer_rows(quick=quick, repeat=min(repeat, 3))


def _mr(name: str) -> Callable[..., list[dict[str, Any]]]:
    def run(*, quick: bool = False, repeat: int = 3) -> list[dict[str, Any]]:
        from latency_lab.bench import mixed_reality

        return getattr(mixed_reality, name)(quick=quick, repeat=min(repeat, 3))

    run.__name__ = name
    return run


def _analysis(name: str) -> Callable[..., list[dict[str, Any]]]:
    def run(*, quick: bool = False, repeat: int = 5) -> list[dict[str, Any]]:
        from latency_lab.bench import analysis

        return getattr(analysis, name)(quick=quick, repeat=repeat)

    run.__name__ = name
    return run


BENCHMARKS: dict[str, Callable[..., list[dict[str, Any]]]] = {
    "renderer": bench_renderer,
    "analysis.fit": _analysis("bench_fit"),
    "analysis.psignifit": _analysis("bench_psignifit"),
    "analysis.coverage": _analysis("bench_coverage"),
    "analysis.bootstrap_cost": _analysis("bench_bootstrap_cost"),
    "analysis.report": _analysis("bench_report"),
    "simulate.scaling": _analysis("bench_sweep_scaling"),
    "protocols.staircase_bias": bench_staircase_bias,
    "tracker.stream_parse": bench_stream_parse,
    "tracker.hci_parse": bench_hci_parse,
    "tracker.pty_stream": bench_pty_stream,
    "mixed_reality.tessellation": _mr("bench_tessellation"),
    "mixed_reality.features": _mr("bench_features"),
    "mixed_reality.large": _mr("bench_large"),
    "mixed_reality.skips": _mr("bench_skips"),
}
