"""Helpers shared by the tests (imported as ``helpers``; pytest puts tests/ on the path)."""

from __future__ import annotations


def write_synthetic_trace(path, url):
    """Record a finite synthetic source into a trace file; returns the samples written."""
    from tracker import TraceWriter, open_source

    src = open_source(url)
    s = src.read_all()
    left, right, _ = src.rig.eyes_from_counts(s.counts)
    with TraceWriter(path, rig=src.rig, rate_hz=src.rate_hz, source=url) as w:
        w.write(s, left, right)
    return s


class Emulator:
    """``latency-lab tracker emulate --pty ...`` in a child process; ``path`` is its device."""

    def __init__(self, *args: str):
        import subprocess
        import sys

        cmd = [sys.executable, "-m", "latency_lab", "tracker", "emulate", "--pty", *args]
        self.proc = subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                                     text=True)
        self.path = self.proc.stdout.readline().strip()
        assert self.path.startswith("/dev/"), self.proc.stderr.read()

    def summary(self, timeout=30):
        """Wait for the emulator to end; its JSON summary (the last line of stdout)."""
        import json

        out, err = self.proc.communicate(timeout=timeout)
        assert self.proc.returncode == 0, err
        return json.loads(out.strip().splitlines()[-1])["emulator"]

    def kill(self):
        if self.proc.poll() is None:
            self.proc.kill()
        self.proc.communicate()

