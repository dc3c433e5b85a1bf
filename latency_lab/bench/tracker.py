"""Benchmarks of the tracker's parsers and of a live serial link (``bench --only tracker.*``).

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
    (``recv_t_ns - t_ns``) and the interval between reads, and the reader's CPU time while
    it streams (``reader_cpu_pct``, percent of one core).
``tracker.pty_idle``
    The serial source waiting on a real pseudo-terminal that sends nothing, for 5 s (1 s with
    ``--quick``), in reads of 0.5 s: the CPU it burns while the link is silent
    (``reader_cpu_pct``; a source that polls spins here, one that blocks in the port sleeps).
"""

from __future__ import annotations

import json
import statistics
import subprocess
import sys
import time
from collections.abc import Callable
from typing import Any

import numpy as np

from tracker import DisconnectedError, Frames, Samples, SerialSource, hci, stream
from tracker.emulator import open_pty

__all__ = [
    "TRACKER_RATE_HZ",
    "bench_hci_parse",
    "bench_pty_idle",
    "bench_pty_stream",
    "bench_stream_parse",
]

TRACKER_RATE_HZ = 5000


def _median_time(fn: Callable[[], Any], repeat: int) -> tuple[float, Any]:
    times, result = [], None
    for _ in range(repeat):
        t0 = time.perf_counter()
        result = fn()
        times.append(time.perf_counter() - t0)
    return statistics.median(times), result


def _stream_buffer(n: int, rng: np.random.Generator) -> tuple[bytes, np.ndarray, int, np.ndarray]:
    """n frames of 5 counts, 1 % damaged (never the last).

    Returns the bytes, the indices of intact frames, the number damaged and the counts sent.
    """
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
    duration = 2.0 if quick else 10.0
    cmd = [sys.executable, "-m", "latency_lab", "tracker", "emulate", "--protocol", "stream",
           "--pty", "--rate", str(TRACKER_RATE_HZ), "--duration", str(duration)]
    proc = subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    try:
        assert proc.stdout is not None  # both piped
        assert proc.stderr is not None
        path = proc.stdout.readline().strip()
        if not path:
            raise RuntimeError(f"emulator printed no device path: {proc.stderr.read()}")
        src = SerialSource(path, protocol="stream", baud=2_000_000, timeout_s=3.0)
        parts = []
        cpu0, wall0 = time.process_time(), time.monotonic()
        try:
            while True:
                s = src.read(timeout_s=0.5)
                if len(s):
                    parts.append(s)
        except DisconnectedError:
            pass
        cpu_s, wall_s = time.process_time() - cpu0, time.monotonic() - wall0
        stats = src.stats
        src.close()
        out_s, _err_s = proc.communicate(timeout=30)
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait()
    summary = json.loads(out_s.strip().splitlines()[-1])["emulator"]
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
        "reader_cpu_pct": round(100 * cpu_s / max(wall_s, 1e-9), 1),
    }]


def bench_pty_idle(*, quick: bool = False, repeat: int = 1) -> list[dict[str, Any]]:
    """The serial source's CPU while a real pty stays silent (see the module notes)."""
    window_s = 1.0 if quick else 5.0
    pty = open_pty()
    try:
        src = SerialSource(pty.path, protocol="stream", baud=2_000_000, timeout_s=60.0)
        try:
            samples = 0
            cpu0, wall0 = time.process_time(), time.monotonic()
            while time.monotonic() - wall0 < window_s:
                samples += len(src.read(timeout_s=0.5))
            cpu_s, wall_s = time.process_time() - cpu0, time.monotonic() - wall0
        finally:
            src.close()
    finally:
        pty.close(drain_s=0)
    return [{
        "window_s": round(wall_s, 3),
        "samples": samples,
        "reader_cpu_s": round(cpu_s, 4),
        "reader_cpu_pct": round(100 * cpu_s / wall_s, 2),
    }]
