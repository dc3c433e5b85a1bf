"""``latency-lab calibrate photodiode`` against the emulated sensor board on a real Xvfb screen.

The emulator (``tracker emulate --protocol photodiode --pty --lag-ms X``) watches the patch's
pixels through XGetImage and answers as the board would; ``calibrate`` flashes the patch in a
real window, reads the board over the pty, and must recover X. Nothing is mocked. Xvfb must
be installed (``apt-get install xvfb``).
"""

from __future__ import annotations

import json
import os
import subprocess
import sys

import pytest
from helpers import Emulator, one_line_error

from tracker import load_photodiode_result


def calibrate(out, sensor, *extra, env=None, timeout=60):
    cmd = [sys.executable, "-m", "latency_lab", "calibrate", "photodiode", "--sensor", sensor,
           "--seconds", "2.4", "--period-ms", "200", "--max-lag-ms", "80", "--size", "160x120",
           "--out", str(out), *extra]
    return subprocess.run(cmd, capture_output=True, text=True, timeout=timeout, env=env)


def test_calibrate_recovers_the_emulated_lag_within_1_ms(xvfb, tmp_path):
    emu = Emulator("--protocol", "photodiode", "--lag-ms", "20", "--duration", "60")
    try:
        out = tmp_path / "photodiode.json"
        r = calibrate(out, emu.path, env=dict(os.environ, DISPLAY=xvfb))
        assert r.returncode == 0, r.stderr
        assert "/12 flashes paired" in r.stdout
        doc = load_photodiode_result(out)
        assert abs(doc["median_ms"] - 20.0) < 1.0, doc
        assert abs(doc["falling"]["median_ms"] - 20.0) < 1.0, doc["falling"]
        # A loaded machine may hold the emulator's poll back: at most one flash lost to it.
        assert doc["n_flashes"] == 12 and doc["n"] >= 11 and doc["pairing_rate"] >= 11 / 12
        assert doc["spurious_crossings"] <= 1 and doc["iqr_ms"] < 1.0
        assert doc["parser"]["frames_bad"] == 0 and doc["window"]["size"] == [160, 120]
        # Refused the second time without --force, the file unchanged.
        before = out.read_bytes()
        r2 = calibrate(out, emu.path, env=dict(os.environ, DISPLAY=xvfb))
        assert r2.returncode == 2 and "--force" in r2.stderr and out.read_bytes() == before
        assert len(r2.stderr.strip().splitlines()) == 1
    finally:
        emu.kill()


def test_a_sensor_that_never_sees_a_flash_aborts_with_nothing_written(xvfb, tmp_path):
    # The sensor watches pixels far from the window's patch.
    # long enough for a loaded machine's calibration (the emulator is killed after)
    emu = Emulator("--protocol", "photodiode", "--region", "600,600,16,16", "--duration", "60")
    try:
        out = tmp_path / "photodiode.json"
        r = calibrate(out, emu.path, env=dict(os.environ, DISPLAY=xvfb))
        lines = r.stderr.strip().splitlines()
        assert r.returncode == 1 and len(lines) == 1, r.stderr
        assert "saw none of the 12 flashes" in lines[0] and "nothing written" in lines[0]
        assert not out.exists() and os.listdir(tmp_path) == []
    finally:
        emu.kill()


def test_emulator_region_outside_the_screen_is_exit_2(xvfb):
    r = subprocess.run([sys.executable, "-m", "latency_lab", "tracker", "emulate",
                        "--protocol", "photodiode", "--pty", "--region", "1020,0,16,16"],
                       capture_output=True, text=True, timeout=30,
                       env=dict(os.environ, DISPLAY=xvfb))
    assert r.returncode == 2 and "--region 1020,0,16,16" in r.stderr and "1024x768" in r.stderr


def test_a_sensor_url_that_does_not_open_is_one_line_exit_2(capsys, tmp_path):
    out = tmp_path / "pd.json"
    one_line_error(capsys, 2, ["calibrate", "photodiode", "--sensor", "/dev/ttyNOPE8",
                               "--out", str(out)], "/dev/ttyNOPE8", "no such serial port")
    assert not out.exists()


@pytest.mark.parametrize(("args", "needle"), [
    (["--seconds", "0"], "--seconds"), (["--max-lag-ms", "300"], "--max-lag-ms"),
    (["--size", "10"], "--size"), (["--patch", "900"], "--patch"),
])
def test_bad_flags_are_one_line_exit_2(capsys, tmp_path, args, needle):
    one_line_error(capsys, 2, ["calibrate", "photodiode", "--sensor", "loop://",
                               "--out", str(tmp_path / "x.json"), *args], needle)


def test_help(capsys):
    from latency_lab.cli import main

    for args in (["calibrate", "--help"], ["calibrate", "photodiode", "--help"]):
        assert main(args) == 0
        assert "usage:" in capsys.readouterr().out


def test_existing_out_without_force_is_refused_before_the_sensor_opens(capsys, tmp_path):
    out = tmp_path / "pd.json"
    out.write_text(json.dumps({"keep": 1}))
    one_line_error(capsys, 2, ["calibrate", "photodiode", "--sensor", "/dev/ttyNOPE8",
                               "--out", str(out)], str(out), "--force")
    assert json.loads(out.read_text()) == {"keep": 1}
