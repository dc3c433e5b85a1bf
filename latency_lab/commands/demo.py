"""``latency-lab demo``: the main job, a complete simulated study on embedded defaults.

1. **Tracker.** Synthetic head sway (0.15 m at 0.5 Hz, 5 kHz) through inverse kinematics to
   quantised encoder counts, the high-rate stream framing with 1 % of frames corrupted,
   the parser, unwrapping and forward kinematics back to eye positions, and the delay line,
   each checked as it goes (:func:`run_tracker_demo`).
2. **Study.** Twelve simulated participants with thresholds drawn like the paper's
   (15.0 ms, SD 3.1 ms), each running one session of two interleaved 2-down-1-up staircases
   through the real session runner. Every interval goes through the delay line at its
   latency and the JIT simulator per scanline in metrics-only mode
   (:class:`latency_lab.pipeline.SimulatedDisplay`); the observer answers from the latency
   the renderer measured.
3. **Frames.** A strip of rendered frames for the first participant: the same head motion at
   0 ms, at that participant's threshold and at 40 ms, each with its error image.
4. **Analysis.** ``analyze`` of the data into the report, with the group beside the paper.

``--out DIR`` (default ``./latency-lab-demo``) receives ``DIR/data`` (in the format of real
sessions, each marked simulated) and ``DIR/report``, under the output-folder policy
(:mod:`latency_lab.outdir`): a directory that a previous demo wrote is replaced whole; any
other non-empty directory is refused unless ``--force``, which moves it aside to
``DIR.replaced-<time>``.
"""

from __future__ import annotations

import argparse
import os
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any, cast

import numpy as np

from analysis import PAPER, AnalysisOptions, analyze
from latency_lab._version import __version__
from latency_lab.commands.analyze import print_group
from latency_lab.errors import CLIError
from latency_lab.outdir import OutputFolder, add_force_argument
from latency_lab.pipeline import EyeTrack, SimulatedDisplay, default_renderer, frame_strip
from latency_lab.progress import progress
from protocols import draw_participants, simulate_study
from protocols.simulate import SimulatedParticipant
from tracker import DelayLine, Frames, Sway, SyntheticSource, TraceWriter, open_source, stream
from tracker.motion import eyes_from_head
from tracker.unwrap import CounterUnwrapper

__all__ = ["add_arguments", "run_demo", "run_tracker_demo"]

MARKER = ".latency-lab-demo"

Echo = Callable[[str], Any]


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.description = ("A complete simulated study on embedded defaults: tracker pipeline "
                     "checks, 12 simulated participants (thresholds drawn like the paper's) "
                     "with the delay line and the JIT simulator in the loop, a frame strip, "
                     "and the analysis report. Nothing to configure.")
    p.add_argument("--out", metavar="DIR", default="latency-lab-demo",
                   help="where to write data/ and report/ (default ./latency-lab-demo)")
    p.add_argument("--participants", type=int, default=12, metavar="N")
    p.add_argument("--seed", type=int, default=1)
    add_force_argument(p, "demo")
    p.set_defaults(func=_cmd)


def _cmd(args: argparse.Namespace) -> int:
    if not 1 <= args.participants <= 500:
        raise CLIError("demo: --participants must be in [1, 500]")
    res = run_demo(args.out, participants=args.participants, seed=args.seed,
                   force=args.force, echo=print)
    return 0 if res["ok"] else 1


def _older_demo(folder: Path) -> bool:
    """A demo's output from before the manifest: its marker, data/ and report/ only."""
    return (folder / MARKER).is_file() and set(os.listdir(folder)) <= {MARKER, "data",
                                                                         "report"}


def run_demo(out_dir: str | Path = "latency-lab-demo", *, participants: int = 12,
             seed: int = 1, force: bool = False, echo: Echo = print) -> dict[str, Any]:
    """Run the whole demo (see the module notes); returns its figures and paths."""
    folder = OutputFolder(out_dir, "demo", force=force, legacy=_older_demo, arguments={
        "out": str(out_dir), "participants": participants, "seed": seed, "force": force})
    with folder.writing() as staging:
        res = _run_demo(staging, folder.final, participants=participants, seed=seed,
                        echo=echo)
        rep = res["report"]
        rep.out_dir = folder.final(rep.out_dir)
        rep.files = {k: folder.final(v) for k, v in rep.files.items()}
        res["strip"]["path"] = str(folder.final(res["strip"]["path"]))
    return res


def _run_demo(out: Path, final: Callable[[Path], Path], *, participants: int, seed: int,
              echo: Echo) -> dict[str, Any]:
    """The demo into ``out`` (the output folder's temporary sibling); ``final(path)`` is
    where ``path`` will be once the folder is in place."""
    t_all = time.perf_counter()
    (out / MARKER).write_text("written by latency-lab demo; rerunning the demo replaces "
                              "this folder whole (see latency-lab-output.json)\n")
    data, report = out / "data", out / "report"

    echo("latency-lab demo: a simulated latency-threshold study, end to end")
    echo("[1/4] tracker pipeline")
    trk = run_tracker_demo(duration_s=30.0, latency_ms=15.0, seed=seed, echo=echo)
    track = trk["track"]

    echo(f"[2/4] study: {participants} simulated participants, two interleaved 2-down-1-up "
         f"staircases each, delay line + JIT simulator (per scanline, metrics only) per "
         f"interval")
    t0 = time.perf_counter()
    renderer = default_renderer()
    people = draw_participants(participants, seed=seed)
    count = {"intervals": 0}

    def factory(p: SimulatedParticipant, s: int) -> SimulatedDisplay:
        def tally(*_: Any) -> None:
            count["intervals"] += 1

        return SimulatedDisplay(track, renderer, seed=p.seed + s, on_interval=tally)

    with progress("demo") as cb:
        results = simulate_study(data, participants=people, presenter_factory=factory,
                                 seed=seed, progress=lambda d, n: cb(d, n, "sessions"),
                                 software_version=__version__)
    t_study = time.perf_counter() - t0
    trials = sum(r.n_trials for r in results)
    echo(f"      {trials} trials, {count['intervals']} intervals rendered in {t_study:.1f} s; "
         f"data: {final(data)}")

    echo("[3/4] frame strip")
    first = people[0]
    lats = sorted({0.0, round(first.threshold_ms * 2) / 2, 40.0})
    strip = frame_strip(track, lats, report / "figures" / "frame_strip.png",
                        renderer=renderer, seed=seed)
    echo(f"      {first.participant} at " + ", ".join(
        f"{lat:g} ms: swim {sw:.2f} px, RMSE {e:.1f}" for lat, sw, e in
        zip(strip["latencies_ms"], strip["swim_px"], strip["rmse"], strict=True)))

    echo("[4/4] analysis")
    with progress("analyze") as cb:
        # the demo reproduces the paper's study: its report shows the paper's result beside
        res = analyze(data, report, AnalysisOptions(reference=(
            PAPER["mean_ms"], PAPER["sd_ms"], PAPER["n"])), progress=cb,
                      extra_figures={"frame strip": Path(strip["path"])},
                      data_name=final(data))
    print_group(res)
    echo(f"reference: the paper's result, {PAPER['mean_ms']} ms, SD {PAPER['sd_ms']} ms "
         f"across {PAPER['n']} participants")
    truth = np.array([p.threshold_ms for p in people])
    echo(f"simulated participants' true thresholds: {truth.mean():.1f} ms, SD "
         f"{truth.std(ddof=1) if truth.size > 1 else 0.0:.1f} ms")
    secs = time.perf_counter() - t_all
    echo(f"report: {final(res.files['report_html'])}")
    echo(f"data:   {final(data)}")
    echo(f"demo finished in {secs:.1f} s" + ("" if trk["ok"] else " (tracker checks FAILED)"))
    return {"ok": bool(trk["ok"]), "seconds": secs, "trials": trials,
            "intervals": count["intervals"], "report": res, "strip": strip,
            "data": final(data), "report_dir": final(report)}


def run_tracker_demo(
    *,
    duration_s: float = 10.0,
    latency_ms: float = 15.0,
    seed: int = 1,
    out_dir: str | None = None,
    echo: Echo = print,
) -> dict[str, Any]:
    """Run the demo pipeline; return its figures (``ok`` is False if a check failed)."""
    checks: list[tuple[str, bool]] = []
    url = f"synthetic://sway?amplitude_m=0.15&freq_hz=0.5&rate_hz=5000&duration_s={duration_s:g}"

    # 1. Synthetic sway through inverse kinematics to quantised counts.
    t0 = time.perf_counter()
    src = cast(SyntheticSource, open_source(url))  # a synthetic:// URL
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
    motion = cast(Sway, src.motion)  # synthetic://sway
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
        with TraceWriter(path, rig=rig, rate_hz=src.rate_hz, source=url, overwrite=True,
                         software_version=__version__) as w:
            w.write(samples[intact], left, right)
        echo(f"  5 trace      {path} ({len(intact)} samples)")

    ok = all(c for _, c in checks)
    for name, c in checks:
        if not c:
            echo(f"  CHECK FAILED: {name}")
    echo("      tracker: all checks passed" if ok else "      tracker: some checks FAILED")
    track = EyeTrack(t_ns, left, right, samples[intact], rig, float(src.rate_hz), url)
    return {"ok": ok, "samples": n, "frames_recovered": len(frames),
            "frames_damaged": int(damaged.size), "eye_error_max_mm": float(err_mm.max()),
            "swim_peak_mm": float(swim_mm.max()), "checks": dict(checks), "track": track}

