"""Helpers shared by the tests (imported as ``helpers``; pytest puts tests/ on the path)."""

from __future__ import annotations

import json
import os
import shutil
import subprocess
import sys
import time

import pytest

from tracker import TraceWriter, open_source


def write_synthetic_trace(path, url):
    """Record a finite synthetic source into a trace file; returns the samples written."""
    src = open_source(url)
    s = src.read_all()
    left, right, _ = src.rig.eyes_from_counts(s.counts)
    with TraceWriter(path, rig=src.rig, rate_hz=src.rate_hz, source=url) as w:
        w.write(s, left, right)
    return s


class Emulator:
    """``latency-lab tracker emulate --pty ...`` in a child process; ``path`` is its device."""

    def __init__(self, *args: str):
        cmd = [sys.executable, "-m", "latency_lab", "tracker", "emulate", "--pty", *args]
        self.proc = subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                                     text=True)
        self.path = self.proc.stdout.readline().strip()
        assert self.path.startswith("/dev/"), self.proc.stderr.read()

    def summary(self, timeout=30):
        """Wait for the emulator to end; its JSON summary (the last line of stdout)."""
        out, err = self.proc.communicate(timeout=timeout)
        assert self.proc.returncode == 0, err
        return json.loads(out.strip().splitlines()[-1])["emulator"]

    def kill(self):
        if self.proc.poll() is None:
            self.proc.kill()
        self.proc.communicate()



# --------------------------------------------------------------------------- X11
def display_in_use(n: int) -> bool:
    return os.path.exists(f"/tmp/.X11-unix/X{n}") or os.path.exists(f"/tmp/.X{n}-lock")


def start_xvfb(log):
    """Start Xvfb on the first free display number from :90; returns (process, name).

    Xvfb must be installed (``apt-get install xvfb``): without it the window tests fail, they
    do not skip.
    """
    exe = shutil.which("Xvfb")
    if exe is None:
        pytest.fail("Xvfb is not installed; the window tests need it: apt-get install xvfb",
                    pytrace=False)
    for n in range(90, 190):
        if display_in_use(n):
            continue
        proc = subprocess.Popen([exe, f":{n}", "-screen", "0", "1024x768x24", "-nolisten",
                                 "tcp"], stdin=subprocess.DEVNULL, stdout=log, stderr=log)
        deadline = time.monotonic() + 15
        while proc.poll() is None and time.monotonic() < deadline:
            if os.path.exists(f"/tmp/.X11-unix/X{n}"):
                return proc, f":{n}"
            time.sleep(0.02)
        if proc.poll() is None:  # never came up
            proc.kill()
        proc.wait()  # lost a race for this number, or failed: try the next
    log.seek(0)
    pytest.fail(f"could not start Xvfb: {log.read().decode(errors='replace')[-2000:]}",
                pytrace=False)


def xdotool(*args: str, timeout: float = 10) -> str:
    """Run xdotool (``apt-get install xdotool``); its stdout, or AssertionError on failure."""
    exe = shutil.which("xdotool")
    if exe is None:
        pytest.fail("xdotool is not installed; the key tests need it: apt-get install xdotool",
                    pytrace=False)
    r = subprocess.run([exe, *args], capture_output=True, text=True, timeout=timeout,
                       stdin=subprocess.DEVNULL)
    if r.returncode != 0:
        raise AssertionError(f"xdotool {' '.join(args)} failed: {r.stderr.strip()}")
    return r.stdout


def find_window(title: str, timeout: float = 20) -> str:
    """The X id of the window titled ``title``, once it is mapped and takes the focus."""
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        try:
            wids = xdotool("search", "--name", title).split()
        except AssertionError:  # not mapped yet: search finds nothing and exits 1
            wids = []
        if wids:
            # A window can be found before it is viewable; focusing it then fails with
            # BadMatch. Return it once it takes the focus.
            try:
                xdotool("windowfocus", "--sync", wids[0])
                return wids[0]
            except AssertionError:
                pass
        time.sleep(0.05)
    raise AssertionError(f"xdotool found no window named {title!r}")


def one_line_error(capsys, code, args, *needles):
    """Run the CLI's ``main(args)``: it must exit with ``code`` and print exactly one line on
    stderr, no traceback, holding every one of ``needles``. Returns that line."""
    from latency_lab.cli import main  # the whole app: only the CLI tests pay for it

    assert main(args) == code
    err = capsys.readouterr().err
    lines = [ln for ln in err.splitlines() if ln.strip()]
    assert len(lines) == 1, err
    assert "Traceback" not in err
    for n in needles:
        assert n in lines[0], lines[0]
    return lines[0]


#: A session's warning that the machine's load made it miss frames (protocols.session): a
#: true message, but about the machine, not the input, so the one-line checks of a session's
#: errors leave it out.
LOAD_WARNING = "render budget exceeded"


def error_lines(err: str) -> list[str]:
    """The lines of ``err``, less the render-budget warnings of a loaded machine."""
    return [ln for ln in err.strip().splitlines() if LOAD_WARNING not in ln]


def short_study(*, start_ms: float = 20, practice_trials: int = 0, session: str = "") -> str:
    """A study TOML for a live session that ends in seconds: one staircase of 3 trials
    (steps 8 and 4 ms, 2 reversals) from ``start_ms``, 0.3 s intervals, 0.1 s apart, no cue,
    ``practice_trials`` practice trials and any more ``[session]`` lines in ``session``."""
    return (f"[staircase]\nstep_sizes_ms = [8, 4]\nn_reversals = 2\nn_trials = 3\n\n"
            f"[[staircases]]\nstart_ms = {start_ms:g}\n\n"
            f"[trial]\ninterval_s = 0.3\nisi_s = 0.1\ncue = false\n\n"
            f"[session]\npractice_trials = {practice_trials}\n{session}")


#: A 12 cm quad facing the viewers (+z), uv (0, 0) at its bottom-left corner, as OBJ writes
#: it: the mixed-reality convention tests' surface.
QUAD_OBJ = """\
v -0.06 -0.06 0
v 0.06 -0.06 0
v 0.06 0.06 0
v -0.06 0.06 0
vt 0 0
vt 1 0
vt 1 1
vt 0 1
vn 0 0 1
f 1/1/1 2/2/1 3/3/1
f 1/1/1 3/3/1 4/4/1
"""
