"""``latency-lab demo``: the main job on embedded defaults.

Until the renderer, protocols and analysis packages land, the demo runs the tracker pipeline
end to end and checks it as it goes: synthetic head sway, inverse kinematics to quantised
encoder counts, the high-rate stream framing with injected corruption, parsing and unwrapping,
forward kinematics back to eye positions, and the delay line that injects latency.
"""

from __future__ import annotations

import argparse
import time
from pathlib import Path
from typing import Any

import numpy as np

__all__ = ["register", "run_tracker_demo"]


def register(sub: Any) -> None:
    p = sub.add_parser(
        "demo", help="run the main job on embedded defaults",
        description="Run the tracker pipeline end to end on embedded defaults: synthetic sway "
                    "-> IK -> encoder counts -> stream frames (1%% corrupted) -> parser -> FK "
                    "-> delay line. Nothing to configure.")
    p.add_argument("--duration", type=float, default=10.0, metavar="S",
                   help="seconds of synthetic sway (default 10)")
    p.add_argument("--latency-ms", type=float, default=15.0, metavar="L",
                   help="latency to inject (default 15 ms, the paper's mean threshold)")
    p.add_argument("--seed", type=int, default=1)
    p.add_argument("--out", metavar="DIR", help="also write the recorded trace into DIR")
    p.set_defaults(func=_cmd)


def _cmd(args: argparse.Namespace) -> int:
    from latency_lab.cli import CLIError

    if not 0 < args.duration <= 600:
        raise CLIError("demo: --duration must be in (0, 600] seconds")
    if not 0 <= args.latency_ms <= 1000:
        raise CLIError("demo: --latency-ms must be in [0, 1000]")
    report = run_tracker_demo(duration_s=args.duration, latency_ms=args.latency_ms,
                              seed=args.seed, out_dir=args.out, echo=print)
    return 0 if report["ok"] else 1


def run_tracker_demo(
    *,
    duration_s: float = 10.0,
    latency_ms: float = 15.0,
    seed: int = 1,
    out_dir: str | None = None,
    echo: Any = print,
) -> dict[str, Any]:
    """Run the demo pipeline; return its figures (``ok`` is False if a check failed)."""
    from tracker import DelayLine, Sway, TraceWriter, open_source, stream
    from tracker.framing import Frames
    from tracker.motion import eyes_from_head
    from tracker.unwrap import CounterUnwrapper

    checks: list[tuple[str, bool]] = []
    url = f"synthetic://sway?amplitude_m=0.15&freq_hz=0.5&rate_hz=5000&duration_s={duration_s:g}"
    echo("latency-lab demo: the tracker pipeline (the simulated study joins it as the renderer,"
         " protocols and analysis land)")

    # 1. Synthetic sway through inverse kinematics to quantised counts.
    t0 = time.perf_counter()
    src = open_source(url)
    samples = src.read_all()
    t_ik = time.perf_counter() - t0
    n = len(samples)
    echo(f"  1 motion     {url}\n"
         f"               {n} samples at {src.rate_hz} Hz, IK and quantisation in {t_ik:.2f} s")

    # 2. Stream framing with 1 % of frames corrupted, then parsing.
    rng = np.random.default_rng(seed)
    n_j = samples.n_joints
    wire = stream.encode_frames(samples.seq % 65536, (samples.device_t_ns // 1000) % (1 << 32),
                                samples.counts % 65536)
    flen = stream.frame_length(n_j)
    buf = np.frombuffer(wire, dtype=np.uint8).copy()
    damaged = np.sort(rng.choice(n - 1, size=max(1, n // 100), replace=False))  # keep last
    pos = damaged * flen + rng.integers(0, flen, damaged.size)
    buf[pos] ^= (np.uint8(1) << rng.integers(0, 8, damaged.size).astype(np.uint8))
    parser = stream.StreamParser(n_counts=n_j)
    t0 = time.perf_counter()
    frames = Frames.concat([parser.feed(buf[i:i + 65536].tobytes())
                            for i in range(0, buf.size, 65536)], n_j)
    t_parse = time.perf_counter() - t0
    intact = np.setdiff1d(np.arange(n), damaged)
    got_seq = frames.seq
    exact = (got_seq.size == intact.size and np.array_equal(got_seq, intact % 65536)
             and np.array_equal(frames.counts, samples.counts[intact] % 65536))
    checks.append(("every intact frame recovered exactly", bool(exact)))
    checks.append(("every damaged frame counted", parser.stats.frames_lost == damaged.size))
    echo(f"  2 framing    {n} frames x {flen} B, {damaged.size} corrupted: recovered "
         f"{len(frames)} intact frames {'exactly' if exact else 'WITH ERRORS'}, counted "
         f"{parser.stats.frames_lost} lost; parsed at {n / t_parse / 1e6:.1f} M frames/s")

    # 3. Unwrap and forward kinematics back to the eyes; compare with the ideal head path.
    rig = src.rig
    counts = CounterUnwrapper(16, reference=rig.arm.home_counts)(frames.counts)
    left, right, _centre = rig.eyes_from_counts(counts)
    t_ns = samples.t_ns[intact]
    c_ideal, r_ideal = src.motion.head(t_ns)
    l_ideal, rr_ideal = eyes_from_head(c_ideal, r_ideal, rig.mount.ipd_m)
    err_mm = 1e3 * np.maximum(np.linalg.norm(left - l_ideal, axis=1),
                              np.linalg.norm(right - rr_ideal, axis=1))
    checks.append(("unwrapped counts equal the sent counts",
                   bool(np.array_equal(counts, samples.counts[intact]))))
    checks.append(("encoder quantisation error below 0.5 mm", float(err_mm.max()) < 0.5))
    echo(f"  3 kinematics eye position error vs. the ideal path (encoder quantisation): "
         f"median {np.median(err_mm):.3f} mm, max {err_mm.max():.3f} mm")
    motion: Sway = src.motion
    echo(f"               peak lateral speed {motion.peak_speed_mps:.2f} m/s")

    # 4. The delay line: per-scanline queries of a 640x480 @ 60 Hz raster (31.778 us lines).
    lat_ns = round(latency_ms * 1e6)
    dl = DelayLine(6, lat_ns, max_latency_ns=max(lat_ns, 1_000_000))
    dl.push(t_ns, np.hstack([left, right]))
    line_ns = 800 * 1_000_000_000 // 25_175_000  # one VGA line, integer ns
    q = np.arange(t_ns[0] + lat_ns, t_ns[-1], line_ns, dtype=np.int64)
    d = dl.query(q)
    # Exactness: the sample used is the newest at or before t - L, by brute force.
    ref = t_ns[np.searchsorted(t_ns, q - lat_ns, side="right") - 1]
    exact_delay = bool(np.array_equal(d.sample_t_ns, ref) and np.all(d.valid))
    checks.append(("delay line exact to the nanosecond", exact_delay))
    swim_mm = 1e3 * np.abs(d.pose[:, 0] - d.true_pose[:, 0])
    echo(f"  4 delay      {latency_ms:g} ms injected over {q.size} scanline queries: delayed "
         f"sample = newest at t - L for {'all' if exact_delay else 'NOT all'} queries")
    echo(f"               swim (lateral eye offset, delayed vs. true): peak {swim_mm.max():.1f} "
         f"mm, RMS {np.sqrt(np.mean(swim_mm**2)):.1f} mm")

    if out_dir:
        out = Path(out_dir)
        out.mkdir(parents=True, exist_ok=True)
        path = out / "sway.trace.csv"
        with TraceWriter(path, rig=rig, rate_hz=src.rate_hz, source=url, overwrite=True) as w:
            w.write(samples[intact], left, right)
        echo(f"  5 trace      {path} ({len(intact)} samples)")

    ok = all(c for _, c in checks)
    for name, c in checks:
        if not c:
            echo(f"  CHECK FAILED: {name}")
    echo("demo: all checks passed" if ok else "demo: some checks FAILED")
    return {"ok": ok, "samples": n, "frames_recovered": len(frames),
            "frames_damaged": int(damaged.size), "eye_error_max_mm": float(err_mm.max()),
            "swim_peak_mm": float(swim_mm.max()), "checks": dict(checks)}

