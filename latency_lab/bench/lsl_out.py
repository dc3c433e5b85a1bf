"""Benchmark of the session's LSL outlets (``bench --only session.lsl_outlets``).

``session.lsl_outlets``
    What ``--lsl-poses`` costs the render thread: the pose pump's :meth:`~PosePump.feed` of
    one reader batch (20 samples: 4 ms at 5 kHz) without a hook (the baseline, same run) and
    with the pose outlet's hook, the two in turn (``feed_us``, ``feed_lsl_us``, ``hook_us``:
    the median difference, within the noise of a loaded machine), and the hook's own call
    (``push_us``: a deque append); the outlet thread's push of one 20 ms chunk (100
    samples, ``chunk_push_us``); one marker (``marker_emit_us``); and the delay from a
    marker's push to its arrival in an inlet in this process (``marker_delay_p50_ms``,
    ``marker_delay_p99_ms``).
"""

from __future__ import annotations

import time
import uuid
from typing import Any

import numpy as np

from latency_lab.lsl_out import ClockMap, MarkerOutlet, PoseOutlet, require_pylsl
from latency_lab.pump import PosePump
from tracker import Rig, Samples

__all__ = ["bench_lsl_outlets"]


def _batches(n: int, size: int = 20, t0: int = 10**12) -> list[Samples]:
    rig = Rig.default()
    home = np.asarray(rig.arm.home_counts, dtype=np.int64)
    out = []
    for k in range(n):
        t = t0 + 200_000 * (np.arange(size, dtype=np.int64) + k * size)
        c = np.tile(home, (size, 1))
        c[:, 0] += (np.arange(size) + k * size) % 400
        out.append(Samples(t, t, t, np.arange(size, dtype=np.int64) + k * size, c))
    return out


def _feed_ns(pump: PosePump, b: Samples) -> int:
    t = int(b.t_ns[-1])
    a = time.perf_counter_ns()
    pump.feed(b, t, t)
    return time.perf_counter_ns() - a


def bench_lsl_outlets(*, quick: bool = False, repeat: int = 5) -> list[dict[str, Any]]:
    """The rows (module notes)."""
    pylsl = require_pylsl("--lsl-poses")
    n = 200 if quick else 1000
    name = f"bench-{uuid.uuid4().hex[:12]}"
    cm = ClockMap.measure(pylsl.local_clock)
    meta = {"participant": "bench", "session": 1}
    poses = PoseOutlet(pylsl, {"name": name + "-poses", "type": "Mocap",
                               "source_id": name + ":poses"}, cm, 5000.0, meta,
                       chunk_s=3600.0)  # flushed by hand below
    marks = MarkerOutlet(pylsl, {"name": name + "-markers", "type": "Markers",
                                 "source_id": name + ":markers"}, cm, meta)
    inlet = pinlet = None
    try:
        found = pylsl.resolve_byprop("name", name + "-markers", 1, 5.0)
        inlet = pylsl.StreamInlet(found[0]) if found else None
        if inlet is not None:
            inlet.open_stream(timeout=5)
        pinfo = pylsl.resolve_byprop("name", name + "-poses", 1, 5.0)
        pinlet = pylsl.StreamInlet(pinfo[0]) if pinfo else None
        if pinlet is not None:
            pinlet.open_stream(timeout=5)
        base: list[float] = []
        hooked: list[float] = []
        chunk: list[float] = []
        push: list[float] = []
        for _ in range(max(repeat, 1)):
            plain, pump = PosePump(Rig.default()), PosePump(Rig.default())

            def hook(*a: Any) -> None:
                t = time.perf_counter_ns()
                poses.push(*a)
                push.append((time.perf_counter_ns() - t) / 1e3)

            pump.on_poses = hook
            plain.begin()
            pump.begin()
            for k, b in enumerate(_batches(n)):  # the two pumps in turn: the same load
                t0, t1 = _feed_ns(plain, b), _feed_ns(pump, b)
                if k >= 10:
                    base.append(t0 / 1e3)
                    hooked.append(t1 / 1e3)
                if k % 5 == 4:  # 5 batches: one 20 ms chunk
                    a = time.perf_counter_ns()
                    poses.flush()
                    chunk.append((time.perf_counter_ns() - a) / 1e3)
            if pinlet is not None:
                pinlet.pull_chunk(timeout=0.2, max_samples=10**7)
        emit: list[float] = []
        delay: list[float] = []
        for k in range(200 if quick else 1000):
            t = time.monotonic_ns()
            a = time.perf_counter_ns()
            marks.emit("bench", t, {"k": k})
            emit.append((time.perf_counter_ns() - a) / 1e3)
            if inlet is not None:
                s, _ = inlet.pull_sample(timeout=1.0)
                if s is not None:
                    delay.append((time.monotonic_ns() - t) / 1e6)
    finally:
        for i in (inlet, pinlet):
            if i is not None:  # before the outlets: liblsl logs an outlet lost under an inlet
                i.close_stream()
        poses.stop()
        poses.release()
        marks.release()

    def med(v: list[float]) -> float | None:
        return round(float(np.median(v)), 2) if v else None

    return [{"feed_batch_samples": 20, "feed_us": med(base), "feed_lsl_us": med(hooked),
             "hook_us": (round(float(np.median(np.subtract(hooked, base))), 2)
                         if base else None), "push_us": med(push),
             "chunk_samples": 100, "chunk_push_us": med(chunk),
             "marker_emit_us": med(emit),
             "marker_delay_p50_ms": (round(float(np.percentile(delay, 50)), 3) if delay
                                     else None),
             "marker_delay_p99_ms": (round(float(np.percentile(delay, 99)), 3) if delay
                                     else None),
             "inlet_connected": inlet is not None, "clock_offset_s": cm.offset_s}]
