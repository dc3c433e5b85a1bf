"""The fuzz harnesses of ``latency-lab bench --only fuzz.*`` (latency_lab/bench/fuzz.py): each
runs a few hundred inputs without a crash, a crash is told from the reader's own error, and
the inputs the fuzzers found crashes with are refused with the library's own error now."""

from __future__ import annotations

import contextlib
import json
import subprocess
import sys
from pathlib import Path

import pytest

from latency_lab.bench.fuzz import HARNESSES, Harness, _have_atheris, fuzz_target, run_one


@pytest.mark.parametrize("target", list(HARNESSES))
def test_harness_runs_without_a_crash(target):
    row = fuzz_target(target, runs=300, engine="mutate", seed=1)
    assert row["executions"] == 300
    assert row["crashes"] == 0, row["crash_list"]


@pytest.mark.skipif(not _have_atheris(), reason="atheris (the fuzz extra) is not installed")
@pytest.mark.parametrize("target", ["trace", "scene"])
def test_atheris_engine_runs_in_a_child(target):
    row = fuzz_target(target, runs=200, engine="atheris")
    assert row["engine"] == "atheris"
    assert row["executions"] >= 200
    assert row["crashes"] == 0, row["crash_list"]


def test_a_foreign_exception_is_a_crash(tmp_path):
    def reader(data: bytes, folder: Path) -> None:
        if data.startswith(b"x"):
            raise KeyError("boom")
        raise ValueError("own")  # stands for the library's error: caught by the harness

    def run(data: bytes, folder: Path) -> None:
        with contextlib.suppress(ValueError):
            reader(data, folder)

    h = Harness("fake", lambda: [b"a"], run, lambda: ValueError, (), (b"x",))
    assert run_one(h, b"a", tmp_path) is None
    assert isinstance(run_one(h, b"xyz", tmp_path), KeyError)


def test_bench_lists_the_fuzz_rows():
    out = subprocess.run([sys.executable, "-m", "latency_lab", "bench", "--only", "fuzz.study",
                          "--json"], capture_output=True, text=True, timeout=120, check=True,
                         env={**__import__("os").environ, "LATENCY_LAB_FUZZ_SECONDS": "1"})
    row = json.loads(out.stdout.strip().splitlines()[-1])
    assert row["name"] == "fuzz.study" and row["crashes"] == 0 and row["executions"] > 10
    assert {"seconds", "execs_per_s", "engine", "crash_list"} <= set(row)


# The fuzzers' finds, at the library level (the catalogue has them through the CLI).
DEEP = "[" * 5000 + "]" * 5000


def test_study_not_utf8_and_too_deep(tmp_path):
    from protocols import ConfigError, load_study

    p = tmp_path / "s.toml"
    p.write_bytes(b'name = "\xff"\n')
    with pytest.raises(ConfigError, match="UTF-8"):
        load_study(p)
    p.write_text(f"a = {DEEP}\n")
    with pytest.raises(ConfigError, match="nest"):
        load_study(p)


def test_session_header_not_utf8_and_too_deep(tmp_path):
    from protocols.schema import TrialLogError, read_header

    (tmp_path / "session.json").write_bytes(b"\xff{}")
    with pytest.raises(TrialLogError, match="UTF-8"):
        read_header(tmp_path)
    (tmp_path / "session.json").write_text(DEEP)
    with pytest.raises(TrialLogError, match="nest"):
        read_header(tmp_path)


def test_scene_too_deep(tmp_path):
    from renderer_sim import RendererInputError
    from renderer_sim.mixed_reality import load_scene

    for name, text in (("s.json", DEEP), ("s.toml", f"a = {DEEP}\n")):
        (tmp_path / name).write_text(text)
        with pytest.raises(RendererInputError, match="nest"):
            load_scene(tmp_path / name)


def test_trace_meta_too_deep(tmp_path):
    from tracker import TraceFormatError, read_trace

    p = tmp_path / "t.trace.csv"
    p.write_text(f"#latency-lab-trace 1\n#meta {DEEP}\n")
    with pytest.raises(TraceFormatError, match="nest"):
        read_trace(p)


@pytest.mark.parametrize("text", ["[[interleave]]\n", "interleave = 5\n", "trial = 'x'\n",
                                  "session = [1]\n", "analysis = 2\n"])
def test_study_table_that_is_not_a_table(tmp_path, text):
    from protocols import ConfigError, load_study

    p = tmp_path / "s.toml"
    p.write_text(text)
    with pytest.raises(ConfigError, match="must be a table"):
        load_study(p)


def test_trace_rig_that_is_not_a_rig(tmp_path):
    from helpers import write_synthetic_trace

    from tracker import TraceFormatError, read_trace

    p = tmp_path / "t.trace.csv"
    write_synthetic_trace(p, "synthetic://still?duration_s=0.01&rate_hz=1000")
    lines = p.read_text().split("\n")
    meta = json.loads(lines[1][len("#meta"):])
    meta["rig"] = "arm"
    lines[1] = "#meta " + json.dumps(meta)
    p.write_text("\n".join(lines))
    with pytest.raises(TraceFormatError, match="rig"):
        read_trace(p)
