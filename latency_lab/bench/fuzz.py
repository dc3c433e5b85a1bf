"""Fuzzing of the file readers (``bench --only fuzz.trace`` and ``.trial_log``, ``.study``,
``.scene``): not part of the default test run.

Each harness writes the fuzzer's bytes into a file and hands it to one reader:

``fuzz.trace``
    :func:`tracker.read_trace` (strict, then with ``allow_truncated``); its own error is
    :class:`tracker.TrackerError`.
``fuzz.trial_log``
    :func:`protocols.schema.read_trial_log` (with and without ``convert_units``) and
    :func:`protocols.schema.read_header`; half of the inputs get their rows' CRC-32 recomputed
    first, so that mutations reach the field checks behind the CRC. Its error:
    :class:`protocols.ProtocolError`.
``fuzz.study``
    :func:`protocols.load_study` on a TOML file (:class:`protocols.ProtocolError`).
``fuzz.scene``
    :func:`renderer_sim.mixed_reality.load_scene` on a TOML or a JSON file, with the example
    gallery's mesh file beside it (:class:`renderer_sim.RendererError`).

A reader must return or raise its library's own error: anything else (a ``ValueError`` from
deep inside, a ``KeyError``, a ``RecursionError``, a hang past the per-input timeout) is a
crash. The engine is atheris (coverage-guided libFuzzer, the ``fuzz`` extra) in a child
process, ``python -m latency_lab.bench.fuzz TARGET``, seeded with valid files; where atheris
is not installed, a byte-level mutation of the same seeds in this process (``engine``
``mutate``). Each row reports ``executions``, ``crashes`` (distinct by exception type and the
line that raised it), ``seconds`` and, per crash, its type, message, place and input (base64).

The budget is 60 s per harness (5 s with ``--quick``); ``LATENCY_LAB_FUZZ_SECONDS`` sets it.
"""

from __future__ import annotations

import argparse
import base64
import contextlib
import json
import os
import random
import re
import subprocess
import sys
import tempfile
import time
import traceback
import zlib
from collections.abc import Callable
from pathlib import Path
from typing import Any

__all__ = ["HARNESSES", "Harness", "bench_rows", "fuzz_target", "run_one"]

Row = dict[str, Any]
_EXAMPLES = Path(__file__).resolve().parents[2] / "examples"


class Harness:
    """One reader under fuzzing: ``seeds()`` gives valid inputs, ``run(data, folder)`` feeds
    one input to the reader, ``expected()`` the error class it may raise, ``packages`` the
    packages atheris instruments."""

    def __init__(self, name: str, seeds: Callable[[], list[bytes]],
                 run: Callable[[bytes, Path], None], expected: Callable[[], type[BaseException]],
                 packages: tuple[str, ...], tokens: tuple[bytes, ...]):
        self.name, self.seeds, self.run, self.expected = name, seeds, run, expected
        self.packages, self.tokens = packages, tokens


# --------------------------------------------------------------------------- trace
def _trace_seeds() -> list[bytes]:
    from tracker import TraceWriter, open_source

    out = []
    with tempfile.TemporaryDirectory() as d:
        for i, url in enumerate(("synthetic://sway?duration_s=0.004&rate_hz=1000",
                                 "synthetic://still?duration_s=0.003&rate_hz=1000")):
            src = open_source(url)
            s = src.read_all()
            left, right, _ = src.rig.eyes_from_counts(s.counts)
            path = Path(d) / f"{i}.trace.csv"
            with TraceWriter(path, rig=src.rig, rate_hz=src.rate_hz, source=url) as w:
                w.write(s, left, right)
            data = path.read_bytes()
            out.append(data)
            lines = data.split(b"\n")
            out.append(b"\n".join(lines[:-3]) + b"\n")  # no #end: cut short
            out.append(b"\n".join(lines[:-3])[:-7])  # a torn last row
    return out


def _trace_run(data: bytes, folder: Path) -> None:
    from tracker import read_trace

    p = folder / "input.trace.csv"
    p.write_bytes(data)
    for allow in (False, True):
        try:
            read_trace(p, allow_truncated=allow)
        except _expected_trace():
            pass


def _expected_trace() -> type[BaseException]:
    from tracker import TrackerError

    return TrackerError


# --------------------------------------------------------------------------- trial log
def _trial_row(trial: int, phase: str, stair: int, level: int) -> dict[str, Any]:
    return {"participant": "P01", "session": 1, "trial": trial, "phase": phase,
            "staircase": stair, "staircase_trial": max(trial - 2, -1), "level_index": level,
            "latency_ms": level * 0.5, "measured_latency_ms": level * 0.5 + 0.25,
            "measured_reference_ms": None if trial % 2 else 0.3, "latency_interval": 1,
            "response": 1 + trial % 2, "correct": trial % 2 == 0, "rt_ms": 412.5,
            "reversal": trial == 3, "step_ms": -4.0, "next_latency_ms": level * 0.5 - 4,
            "swim_latency_px": 1.5, "swim_reference_px": None, "t_trial_start_ns": 10**9 * trial,
            "t_response_ns": 10**9 * trial + 5 * 10**8,
            "trace_interval1": f"traces/trial-{trial:04d}_int-1.trace.csv",
            "trace_interval2": f"traces/trial-{trial:04d}_int-2.trace.csv"}


def _trial_log_seeds() -> list[bytes]:
    from protocols.schema import COLUMN_NAMES, format_row

    header = ",".join(COLUMN_NAMES) + "\n"
    rows = [format_row(_trial_row(1, "practice", -1, 80))]
    rows += [format_row(_trial_row(t, "main", t % 2, 80 - 8 * t)) for t in range(2, 6)]
    full = header + "".join(rows)
    secs = full.replace("latency_ms,measured", "latency_s,measured", 1)
    return [full.encode(), (header + rows[0]).encode(), full.encode()[:-9], header.encode(),
            secs.encode()]


def _fix_crcs(text: str) -> str:
    """Each line after the first with its last field replaced by the CRC-32 of the rest."""
    lines = text.split("\n")
    for i in range(1, len(lines)):
        body, sep, _ = lines[i].rpartition(",")
        if sep:
            lines[i] = f"{body},{zlib.crc32(body.encode('utf-8')):08x}"
    return "\n".join(lines)


def _trial_log_run(data: bytes, folder: Path) -> None:
    from protocols.schema import read_header, read_trial_log

    mode, data = (data[0], data[1:]) if data else (0, data)
    if mode & 1:
        with contextlib.suppress(UnicodeDecodeError):
            data = _fix_crcs(data.decode("utf-8")).encode("utf-8")
    (folder / "trials.csv").write_bytes(data)
    (folder / "session.json").write_bytes(data if mode & 2 else b'{"format": 1}')
    for convert in (False, True):
        try:
            read_trial_log(folder, convert_units=convert)
        except _expected_protocols():
            pass
    try:
        read_header(folder)
    except _expected_protocols():
        pass


def _expected_protocols() -> type[BaseException]:
    from protocols import ProtocolError

    return ProtocolError


# --------------------------------------------------------------------------- study
_STUDY_SEED = b"""[staircase]
step_sizes_ms = [8, 4, 2]
n_down = 2
n_up = 1
n_reversals = 4
n_trials = 16
floor_ms = 0
ceiling_ms = 100
[[staircases]]
start_ms = 40
[[staircases]]
start_ms = 0
[interleave]
[trial]
interval_s = 0.5
isi_s = 0.2
cue = false
[session]
practice_trials = 1
[analysis]
reversals_used = 4
"""


def _study_seeds() -> list[bytes]:
    seeds = [_STUDY_SEED, b""]
    example = _EXAMPLES / "quick-study.toml"
    if example.is_file():
        seeds.append(example.read_bytes())
    return seeds


def _study_run(data: bytes, folder: Path) -> None:
    from protocols import load_study

    p = folder / "study.toml"
    p.write_bytes(data)
    try:
        load_study(p)
    except _expected_protocols():
        pass


# --------------------------------------------------------------------------- scene
_MESH = b"v 0 0 0\nv 0.05 0 0\nv 0 0.05 0\nv 0 0 0.05\nf 1 2 3\nf 1 2 4\nf 1 3 4\nf 2 3 4\n"


def _scene_seeds() -> list[bytes]:
    from renderer_sim.mixed_reality.scene import BUILTIN_SCENES

    seeds = []
    gallery = _EXAMPLES / "scenes" / "gallery.toml"
    if gallery.is_file():
        seeds.append(b"T" + gallery.read_bytes().replace(b"pyramid.obj", b"mesh.obj"))
    for scene in BUILTIN_SCENES.values():
        seeds.append(b"J" + json.dumps(scene, indent=1).encode())
    seeds.append(b'T[materials.m]\nalbedo = [0.5, 0.5, 0.5]\n[[objects]]\nmesh = "mesh.obj"\n'
                 b'material = "m"\n[[lights]]\ntype = "point"\nposition = [0, 0.1, 0.1]\n')
    return seeds


def _scene_run(data: bytes, folder: Path) -> None:
    from renderer_sim.mixed_reality import load_scene

    kind, data = (data[:1], data[1:]) if data else (b"T", data)
    mesh = folder / "mesh.obj"
    if not mesh.exists():
        mesh.write_bytes(_MESH)
    p = folder / ("scene.json" if kind == b"J" else "scene.toml")
    p.write_bytes(data)
    try:
        load_scene(p)
    except _expected_renderer():
        pass


def _expected_renderer() -> type[BaseException]:
    from renderer_sim import RendererError

    return RendererError


_NUM_TOKENS = (b"nan", b"NaN", b"inf", b"-inf", b"1e309", b"-1", b"0", b"1e-320", b"-0",
               b"9223372036854775808", b"99999999999", b"0x10", b"1_0", b"\x00", b"\xff",
               b"\xc3\x28", b"\r\n", b"\"", b",", b"[", b"]", b"{", b"}", b"=", b"true",
               b"null", b"[]", b"{}", b"\"\"",
               b"[" * 1100, b"{\"a\": " * 1100, b"a = " + b"[" * 1100)

HARNESSES: dict[str, Harness] = {
    "trace": Harness("trace", _trace_seeds, _trace_run, _expected_trace, ("tracker",),
                     _NUM_TOKENS + (b"#end", b"#meta", b"#latency-lab-trace 1", b"t_ns",
                                    b"rate_hz", b"rig", b"\"dh\"", b"count_0")),
    "trial_log": Harness("trial_log", _trial_log_seeds, _trial_log_run, _expected_protocols,
                         ("protocols",),
                         _NUM_TOKENS + (b"practice", b"main", b"latency_s", b"rt_us",
                                        b"crc32", b"00000000")),
    "study": Harness("study", _study_seeds, _study_run, _expected_protocols, ("protocols",),
                     _NUM_TOKENS + (b"[staircase]", b"[[staircases]]", b"[trial]",
                                    b"[session]", b"[analysis]", b"[interleave]",
                                    b"step_sizes_ms", b"n_reversals", b"start_ms",
                                    b"ceiling_ms", b"floor_ms", b"base_step_ms")),
    "scene": Harness("scene", _scene_seeds, _scene_run, _expected_renderer,
                     ("renderer_sim",),
                     _NUM_TOKENS + (b"[[objects]]", b"[[lights]]", b"[materials.x]",
                                    b"\"mesh\"", b"\"sphere\"", b"\"torus\"", b"segments",
                                    b"\"spot\"", b"\"point\"", b"mesh.obj", b"\"bumps\"",
                                    b"scale", b"tessellation_m", b"1e9")),
}


# --------------------------------------------------------------------------- one input
class _Crashes:
    """The distinct crashes found: keyed by exception type and the line that raised it."""

    def __init__(self) -> None:
        self.found: dict[str, dict[str, Any]] = {}

    def add(self, exc: BaseException, data: bytes) -> None:
        tb = traceback.extract_tb(exc.__traceback__)
        ours = [f for f in tb if any(f"{os.sep}{pkg}{os.sep}" in f.filename
                                     for pkg in _PACKAGES)] or tb
        where = f"{_short(ours[-1].filename)}:{ours[-1].lineno}" if ours else "?"
        key = f"{type(exc).__name__} at {where}"
        if key not in self.found:
            self.found[key] = {"type": type(exc).__name__, "message": str(exc)[:300],
                               "where": where, "input_b64": base64.b64encode(data[:4096])
                               .decode("ascii")}


_PACKAGES = ("tracker", "protocols", "renderer_sim", "analysis", "labio")


def _short(filename: str) -> str:
    parts = Path(filename).parts
    for i, part in enumerate(parts):
        if part in _PACKAGES:
            return "/".join(parts[i:])
    return filename


def run_one(harness: Harness, data: bytes, folder: Path) -> BaseException | None:
    """Feed one input: None if the reader returned or raised its own error, else the
    exception (a crash)."""
    try:
        harness.run(data, folder)
    except Exception as exc:
        return exc
    return None


# --------------------------------------------------------------------------- engines
def _mutate(rng: random.Random, data: bytes, seeds: list[bytes],
            tokens: tuple[bytes, ...]) -> bytes:
    b = bytearray(data)
    for _ in range(rng.choice((1, 1, 2, 3, 6))):
        op = rng.randrange(8)
        pos = rng.randrange(len(b) + 1)
        if op == 0 and b:
            b[min(pos, len(b) - 1)] ^= 1 << rng.randrange(8)
        elif op == 1 and b:
            del b[pos:pos + rng.randrange(1, 16)]
        elif op == 2:
            b[pos:pos] = bytes([rng.randrange(256)])
        elif op == 3:
            b[pos:pos + rng.randrange(0, 4)] = rng.choice(tokens)
        elif op == 4 and b:
            i = rng.randrange(len(b))
            b[pos:pos] = b[i:i + rng.randrange(1, 64)]
        elif op == 5:
            other = rng.choice(seeds)
            i = rng.randrange(len(other) + 1)
            b = b[:pos] + bytearray(other[i:])
        elif op == 6:
            m = re.search(rb"-?\d+(\.\d+)?", bytes(b[pos:]))
            if m:
                b[pos + m.start():pos + m.end()] = rng.choice(tokens[:14])
        else:
            del b[pos:]
    return bytes(b)


def _fuzz_mutate(harness: Harness, seconds: float, runs: int | None, seed: int) -> Row:
    rng = random.Random(seed)
    seeds = harness.seeds()
    crashes = _Crashes()
    n = 0
    t0 = time.perf_counter()
    with tempfile.TemporaryDirectory(prefix="latency-lab-fuzz-") as d:
        folder = Path(d)
        while (runs is None and time.perf_counter() - t0 < seconds) or (
                runs is not None and n < runs):
            data = rng.choice(seeds) if n < len(seeds) else _mutate(
                rng, rng.choice(seeds), seeds, harness.tokens)
            exc = run_one(harness, data, folder)
            n += 1
            if exc is not None:
                crashes.add(exc, data)
    return {"engine": "mutate", "executions": n, "seconds": time.perf_counter() - t0,
            "crashes": len(crashes.found), "crash_list": list(crashes.found.values())}


def _atheris_child(target: str, seconds: float, runs: int | None, stats_path: str,
                   corpus: str) -> None:
    """Run in the child process: atheris over one harness until the budget is spent."""
    import atheris  # type: ignore[import-untyped]

    harness = HARNESSES[target]
    with atheris.instrument_imports(include=list(harness.packages)):
        for pkg in harness.packages:
            __import__(pkg)
        harness.seeds()  # imports the reader modules under instrumentation
        harness.run(b"", Path(tempfile.mkdtemp(prefix="latency-lab-fuzz-")))
    folder = Path(tempfile.mkdtemp(prefix="latency-lab-fuzz-"))
    crashes = _Crashes()
    state = {"n": 0, "last": 0.0}
    t0 = time.perf_counter()

    def flush(done: bool = False) -> None:
        Path(stats_path).write_text(json.dumps({
            "executions": state["n"], "seconds": time.perf_counter() - t0, "done": done,
            "crashes": len(crashes.found), "crash_list": list(crashes.found.values())}))

    def one(data: bytes) -> None:
        state["n"] += 1
        exc = run_one(harness, data, folder)
        now = time.perf_counter()
        if exc is not None:
            crashes.add(exc, data)
            flush()
        elif now - state["last"] > 0.5:
            state["last"] = now
            flush()
        if (runs is None and now - t0 >= seconds) or (runs is not None and state["n"] >= runs):
            flush(done=True)
            os._exit(0)

    for i, s in enumerate(harness.seeds()):
        (Path(corpus) / f"seed-{i}").write_bytes(s)
    tokens = Path(corpus).parent / "tokens.dict"
    tokens.write_text("".join('"' + "".join(f"\\x{c:02x}" for c in t) + '"\n'
                              for t in harness.tokens))
    argv = [sys.argv[0], corpus, f"-dict={tokens}", "-timeout=10", "-rss_limit_mb=4096",
            f"-max_total_time={int(seconds) + 30}", "-print_final_stats=1"]
    atheris.Setup(argv, one)
    flush()
    atheris.Fuzz()


def _fuzz_atheris(harness: Harness, seconds: float, runs: int | None) -> Row:
    total = {"executions": 0, "seconds": 0.0}
    crashes: dict[str, dict[str, Any]] = {}
    t0 = time.perf_counter()
    with tempfile.TemporaryDirectory(prefix="latency-lab-fuzz-") as d:
        corpus = Path(d) / "corpus"
        corpus.mkdir()
        for attempt in range(5):  # a hang or a hard crash ends the child: go on in another
            left = seconds - (time.perf_counter() - t0)
            if left <= 0.5 and runs is None:
                break
            stats = Path(d) / f"stats-{attempt}.json"
            cmd = [sys.executable, "-m", "latency_lab.bench.fuzz", harness.name,
                   "--seconds", f"{left:.1f}", "--stats", str(stats), "--corpus", str(corpus)]
            if runs is not None:
                cmd += ["--runs", str(runs - total["executions"])]
            proc = subprocess.run(cmd, stdin=subprocess.DEVNULL, capture_output=True,
                                  text=True, errors="replace",
                                  cwd=d, timeout=left + 120, check=False)
            got = json.loads(stats.read_text()) if stats.is_file() else {}
            total["executions"] += int(got.get("executions", 0))
            for c in got.get("crash_list", []):
                crashes.setdefault(f"{c['type']} at {c['where']}", c)
            if got.get("done"):
                break
            tail = " ".join(proc.stderr.strip().splitlines()[-3:])[-300:]
            kind = "timeout" if "timeout" in proc.stderr else (
                "out-of-memory" if "out-of-memory" in proc.stderr else f"exit {proc.returncode}")
            art = sorted(Path(d).glob("crash-*")) + sorted(Path(d).glob("timeout-*")) + sorted(
                Path(d).glob("oom-*"))
            crashes.setdefault(f"{kind} {attempt}", {
                "type": kind, "message": tail, "where": "libFuzzer",
                "input_b64": base64.b64encode(art[-1].read_bytes()[:4096]).decode("ascii")
                if art else ""})
            for a in art:
                a.unlink()
            if runs is not None and total["executions"] >= runs:
                break
    return {"engine": "atheris", "executions": total["executions"],
            "seconds": time.perf_counter() - t0, "crashes": len(crashes),
            "crash_list": list(crashes.values())}


def _have_atheris() -> bool:
    try:
        import atheris  # noqa: F401
    except ImportError:
        return False
    return True


def fuzz_target(target: str, *, seconds: float = 60.0, runs: int | None = None,
                engine: str | None = None, seed: int = 0) -> Row:
    """Fuzz one harness for ``seconds`` (or exactly ``runs`` inputs); its row."""
    harness = HARNESSES[target]
    engine = engine or ("atheris" if _have_atheris() else "mutate")
    if engine == "atheris":
        row = _fuzz_atheris(harness, seconds, runs)
    else:
        row = _fuzz_mutate(harness, seconds, runs, seed)
    row["execs_per_s"] = row["executions"] / max(row["seconds"], 1e-9)
    return {"name": f"fuzz.{target}", "budget_s": seconds if runs is None else None, **row}


def _budget(quick: bool) -> float:
    env = os.environ.get("LATENCY_LAB_FUZZ_SECONDS")
    return float(env) if env else (5.0 if quick else 60.0)


def bench_rows(target: str) -> Callable[..., list[Row]]:
    """The benchmark ``fuzz.<target>``: one row (``repeat`` is ignored)."""
    def run(*, quick: bool = False, repeat: int = 1) -> list[Row]:
        del repeat
        return [fuzz_target(target, seconds=_budget(quick))]

    run.__name__ = f"bench_fuzz_{target}"
    return run


def _main() -> None:
    ap = argparse.ArgumentParser(prog="python -m latency_lab.bench.fuzz")
    ap.add_argument("target", choices=list(HARNESSES))
    ap.add_argument("--seconds", type=float, default=60.0)
    ap.add_argument("--runs", type=int)
    ap.add_argument("--stats", required=True)
    ap.add_argument("--corpus", required=True)
    a = ap.parse_args()
    _atheris_child(a.target, a.seconds, a.runs, a.stats, a.corpus)


if __name__ == "__main__":
    _main()
