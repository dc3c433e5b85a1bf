"""Benchmark of the lsl:// pose source (``bench --only tracker.lsl``).

``tracker.lsl``
    An LSL outlet in a child process pushes a head pose at 1 kHz and at 5 kHz for 1.5 s each
    (0.7 s with ``--quick``), every sample stamped with ``local_clock()`` at its push and the
    host's ``time.monotonic_ns()`` of the push kept. The session's path reads it: the source
    (``lsl://``) through :class:`~latency_lab.live.TrackerReader` (its batching) into the
    :class:`~latency_lab.pump.PosePump`, whose pose buffer the renderer draws from. Per rate:
    ``delay_ms_p50``/``_p99``/``_max``, from the push to the sample being in the pose buffer;
    ``clock_error_us_p50``/``_p99``/``_max_abs``, the mapped sample time minus the push time
    (the clock mapping's error against the known send times); samples sent and received.
"""

from __future__ import annotations

import os
import subprocess
import sys
import tempfile
import textwrap
import time
import uuid
from pathlib import Path
from typing import Any

import numpy as np

__all__ = ["bench_lsl"]

_CHILD = textwrap.dedent("""
    import sys, time, numpy as np
    from tracker.lsl_support import import_pylsl
    pylsl = import_pylsl()
    import os
    name, rate, seconds, out = sys.argv[1], float(sys.argv[2]), float(sys.argv[3]), sys.argv[4]
    info = pylsl.StreamInfo(name, "Mocap", 7, rate, "double64", name)
    outlet = pylsl.StreamOutlet(info)
    end = time.monotonic() + 30
    while not os.path.exists(out + ".go") and time.monotonic() < end:
        time.sleep(0.005)  # until the reader runs
    n = int(rate * seconds)
    host = np.zeros(n, dtype=np.int64)
    t0 = time.monotonic_ns()
    for k in range(n):
        due = t0 + int(k * 1e9 / rate)
        while time.monotonic_ns() < due:
            pass
        lc = pylsl.local_clock()
        host[k] = time.monotonic_ns()
        outlet.push_sample([0.001 * (k % 100), 0.0, 0.6, 1.0, 0.0, 0.0, 0.0], lc)
    np.save(out, host)
    time.sleep(0.5)
""")


def _one(rate: float, seconds: float) -> dict[str, Any]:
    from latency_lab.live import TrackerReader
    from latency_lab.pump import PosePump
    from tracker import open_source

    name = f"bench-{uuid.uuid4().hex[:12]}"
    with tempfile.TemporaryDirectory() as d:
        out = Path(d) / "host.npy"
        root = str(Path(__file__).resolve().parents[2])
        proc = subprocess.Popen([sys.executable, "-c", _CHILD, name, str(rate), str(seconds),
                                 str(out)], env={**os.environ, "PYTHONPATH": root})
        try:
            src = open_source(f"lsl://{name}?timeout_s=10")
            pump = PosePump(src.rig)
            pump.begin()
            reader = TrackerReader(src, clock=time.monotonic_ns, sleep=time.sleep)
            seq: list[np.ndarray] = []
            t_map: list[np.ndarray] = []
            t_buf: list[np.ndarray] = []
            end = time.monotonic() + seconds + 10
            reader.read_once()
            Path(str(out) + ".go").touch()  # the child starts pushing
            while proc.poll() is None and time.monotonic() < end:
                reader.read_once()
                for s, t_rx in reader.batches():
                    pump.feed(s, t_rx, time.monotonic_ns())
                    now = time.monotonic_ns()  # the batch is in the pose buffer
                    seq.append(s.device_t_ns)
                    t_map.append(s.t_ns)
                    t_buf.append(np.full(len(s), now, dtype=np.int64))
            reader.close()
            proc.wait(timeout=30)
            host = np.load(out)
        finally:
            if proc.poll() is None:
                proc.kill()
                proc.wait()
    clock: dict[str, Any] = getattr(src, "clock_info", {})
    t_mapped = np.concatenate(t_map) if t_map else np.zeros(0, np.int64)
    in_buf = np.concatenate(t_buf) if t_buf else np.zeros(0, np.int64)
    # The k-th received sample is the k-th pushed (in order, none lost on one host).
    n = min(len(host), len(t_mapped))
    delay_ms = (in_buf[:n] - host[:n]) / 1e6
    err_us = (t_mapped[:n] - host[:n]) / 1e3
    return {
        "rate_hz": rate, "seconds": seconds, "samples_sent": len(host),
        "samples_received": len(t_mapped),
        "delay_ms_p50": round(float(np.percentile(delay_ms, 50)), 3) if n else None,
        "delay_ms_p99": round(float(np.percentile(delay_ms, 99)), 3) if n else None,
        "delay_ms_max": round(float(delay_ms.max()), 3) if n else None,
        "clock_error_us_p50": round(float(np.percentile(err_us, 50)), 1) if n else None,
        "clock_error_us_p99": round(float(np.percentile(np.abs(err_us), 99)), 1) if n else None,
        "clock_error_us_max_abs": round(float(np.abs(err_us).max()), 1) if n else None,
        "lsl_offset_ns": clock["lsl_offset_ns"],
        "lsl_offset_jitter_ns": clock["lsl_offset_jitter_ns"],
        "read_batch_ms": reader.batch_s * 1e3,
    }


def bench_lsl(*, quick: bool = False, repeat: int = 1) -> list[dict[str, Any]]:
    """The ``tracker.lsl`` rows (see the module notes), at 1 kHz and at 5 kHz."""
    seconds = 0.7 if quick else 1.5
    return [_one(rate, seconds) for rate in (1000.0, 5000.0)]
