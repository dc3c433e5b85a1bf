"""The CLI's one error table: bad input exits 2, runtime faults 1, and a bug is not hidden.

A bug (an unexpected exception deep in a library) must not read as a usage error: it is exit
1 and ``internal error: TYPE: MESSAGE``. A machine without a display is a set-up error:
exit 1, ``error:`` and what to install or set.
"""

from __future__ import annotations

import errno
import importlib
import os
import subprocess
import sys

import pytest
from helpers import one_line_error

from analysis import DataError
from latency_lab.cli import COMMANDS, EXIT_CODES, build_parser, exit_code, main
from latency_lab.errors import CLIError, user_path
from protocols import ConfigError, TrialLogError
from renderer_sim._errors import RendererInputError
from renderer_sim.display import DisplayUnavailable
from renderer_sim.mixed_reality.gl import GLUnavailable
from tracker import DisconnectedError, PortError, Rig, SourceURLError, TraceWriter

SYNTH = "synthetic://sway?amplitude_m=0.15&freq_hz=0.5&rate_hz=1000&duration_s=1"


@pytest.mark.parametrize(("spec", "code"), EXIT_CODES)
def test_every_entry_of_the_table_names_an_exception_class(spec, code):
    module, _, name = spec.partition(":")
    cls = getattr(importlib.import_module(module), name)
    assert isinstance(cls, type) and issubclass(cls, BaseException)
    assert code in (1, 2)


@pytest.mark.parametrize(("exc", "code"), [
    (CLIError("x"), 2),
    (CLIError("x", 3), 3),
    (PortError("/dev/x: port is busy"), 2),
    (SourceURLError("bad URL"), 2),
    (DisconnectedError("gone"), 1),
    (RendererInputError("x"), 2),
    (DisplayUnavailable("x"), 1),
    (GLUnavailable("x"), 1),
    (ConfigError("x"), 2),
    (TrialLogError("trials.csv", "x"), 2),
    (DataError("x"), 2),
    (OSError(errno.ENOSPC, "No space left on device", "/data/x"), 1),
    (FileNotFoundError(errno.ENOENT, "No such file or directory", "/x"), 1),
    (ValueError("operands could not be broadcast together"), None),
    (KeyError("k"), None),
])
def test_the_table_classifies_each_kind_of_error(exc, code):
    assert exit_code(exc) == code


def test_an_unexpected_value_error_deep_in_a_library_is_an_internal_error(capsys, tmp_path,
                                                                          monkeypatch):
    def broadcast_bug(self, counts):
        raise ValueError("operands could not be broadcast together with shapes (3,) (4,)")

    monkeypatch.setattr(Rig, "eyes_from_counts", broadcast_bug)
    line = one_line_error(capsys, 1, ["tracker", "record", "--source", SYNTH, "--duration",
                                      "0.5", "--out", str(tmp_path / "t.csv")],
                          "internal error", "ValueError", "operands could not be broadcast",
                          "LATENCY_LAB_DEBUG=1")
    assert line.startswith("latency-lab: internal error: ValueError: ")


def test_the_debug_variable_shows_the_traceback(capsys, tmp_path, monkeypatch):
    def bug(self, counts):
        raise ValueError("a bug")

    monkeypatch.setattr(Rig, "eyes_from_counts", bug)
    monkeypatch.setenv("LATENCY_LAB_DEBUG", "1")
    assert main(["tracker", "record", "--source", SYNTH, "--duration", "0.5", "--out",
                 str(tmp_path / "t.csv")]) == 1
    err = capsys.readouterr().err
    assert "Traceback" in err and "internal error: ValueError: a bug" in err


def test_a_failed_write_is_a_runtime_fault_naming_the_file(capsys, tmp_path, monkeypatch):
    out = tmp_path / "t.csv"

    def full_disk(self, *args, **kw):
        raise OSError(errno.ENOSPC, "No space left on device", str(out))

    monkeypatch.setattr(TraceWriter, "write", full_disk)
    line = one_line_error(capsys, 1, ["tracker", "record", "--source", SYNTH, "--duration",
                                      "0.5", "--out", str(out)])
    assert line == f"latency-lab: error: {out}: No space left on device"


def test_a_path_the_user_gave_that_cannot_be_written_is_bad_input(capsys, tmp_path):
    one_line_error(capsys, 2, ["tracker", "record", "--source", SYNTH, "--duration", "0.5",
                               "--out", str(tmp_path / "no" / "such" / "t.csv")],
                   "latency-lab: error:", str(tmp_path / "no" / "such"))
    one_line_error(capsys, 2, ["bench", "--only", "nope", "--out", str(tmp_path)],
                   "unknown benchmark")


def test_user_path_names_the_path_and_lets_system_faults_through(tmp_path):
    with pytest.raises(CLIError, match="exists") as e, user_path(tmp_path / "a"):
        raise FileExistsError(f"{tmp_path / 'a'}: exists")
    assert e.value.code == 2
    with pytest.raises(CLIError, match=r"^.*/b: not allowed$"), user_path(tmp_path / "b"):
        raise PermissionError("not allowed")  # a message that names no path gets it
    with pytest.raises(OSError, match="No space"), user_path(tmp_path / "c"):
        raise OSError(errno.ENOSPC, "No space left on device")


@pytest.mark.subprocess
def test_no_display_is_a_set_up_error_with_a_hint(tmp_path):
    env = {k: v for k, v in os.environ.items() if k not in ("DISPLAY", "WAYLAND_DISPLAY")}
    r = subprocess.run([sys.executable, "-m", "latency_lab", "session", "--participant", "P",
                        "--display", "window", "--observer", "simulated", "--data",
                        str(tmp_path)], capture_output=True, text=True, timeout=120, env=env)
    assert r.returncode == 1, r.stderr
    lines = [ln for ln in r.stderr.splitlines() if ln.strip()]
    assert len(lines) == 1 and "Traceback" not in r.stderr, r.stderr
    assert lines[0].startswith("latency-lab: error: ") and "internal error" not in lines[0]
    assert "DISPLAY" in lines[0] and "xvfb" in lines[0]  # what to set, or what to install


@pytest.mark.subprocess
def test_a_subcommand_loads_only_the_libraries_it_needs():
    code = ("import sys; from latency_lab.cli import build_parser, exit_code; "
            "build_parser(['tracker']); exit_code(ValueError()); "
            "print(sorted(m for m in ('analysis', 'protocols', 'renderer_sim') "
            "if m in sys.modules))")
    r = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                       timeout=120)
    assert r.returncode == 0, r.stderr
    assert r.stdout.strip() == "[]"


def test_the_full_parser_has_every_subcommand(capsys):
    parser = build_parser()
    for name in COMMANDS:
        with pytest.raises(SystemExit):
            parser.parse_args([name, "--help"])
        assert "usage: latency-lab " + name in capsys.readouterr().out


@pytest.mark.parametrize(("name", "hint"), [
    ("pandas", "pip install 'latency-lab[analysis]'"),
    ("numba", "pip install latency-lab"),
    ("moderngl", "pip install 'latency-lab[render]'"),
    ("distributed.client", "pip install 'latency-lab[sweep]'"),
])
def test_a_dependency_that_is_not_installed_is_a_set_up_error_with_its_install_line(
        capsys, monkeypatch, name, hint):
    def missing(*args, **kw):
        raise ModuleNotFoundError(f"No module named {name!r}", name=name)

    monkeypatch.setattr("latency_lab.commands.tracker.read_trace", missing)
    line = one_line_error(capsys, 1, ["tracker", "inspect", "x.csv"], "error:", hint)
    assert "internal error" not in line and name.partition(".")[0] in line


def test_a_missing_module_that_is_not_a_dependency_is_still_a_bug(capsys, monkeypatch):
    def typo(*args, **kw):
        raise ModuleNotFoundError("No module named 'trackr'", name="trackr")

    monkeypatch.setattr("latency_lab.commands.tracker.read_trace", typo)
    one_line_error(capsys, 1, ["tracker", "inspect", "x.csv"], "internal error",
                   "ModuleNotFoundError")
