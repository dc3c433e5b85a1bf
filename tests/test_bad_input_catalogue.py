"""The bad-input catalogue (issue 14): every case of ``tests/data/bad_inputs.toml`` runs the CLI
in a process of its own (a fork of ``tests/cli_zygote.py``, which has imported the CLI once),
in a fresh working folder holding the files the case names, and checks

* the exit status;
* the number of lines on stderr (one, unless the case says otherwise), none a traceback, and
  the words that line must contain;
* a hash of the working folder (every entry's path, type, mode, size and content hash, and
  symlink targets) before and after: nothing changed, was written or was deleted outside the
  paths the case lets the command write (``writes``, glob patterns of relative paths: a
  pattern covers what lies below it).

The file format is described at the top of the TOML file. A case marked ``xfail = "reason"``
is a known fault whose fix has not landed: it is a strict xfail, so the mark must go when the
fix lands.
"""

from __future__ import annotations

import base64
import contextlib
import fnmatch
import hashlib
import json
import os
import queue
import shutil
import signal
import stat
import subprocess
import sys
import threading
import time
import tomllib
from pathlib import Path
from typing import Any

import pytest
from helpers import error_lines

ROOT = Path(__file__).resolve().parents[1]
CATALOGUE = Path(__file__).with_name("data") / "bad_inputs.toml"
CASES: list[dict[str, Any]] = tomllib.loads(CATALOGUE.read_text(encoding="utf-8"))["case"]


# --------------------------------------------------------------------------- fixtures
class _Forked:
    """One command run by the fork server (tests/cli_zygote.py), used like a Popen: its pid
    takes signals, and :meth:`communicate` waits for it and returns its stdout and stderr."""

    def __init__(self, server: subprocess.Popen[str], replies: queue.Queue[dict[str, int]],
                 argv: list[str], *, cwd: Path, env: dict[str, str], streams: Path):
        self._replies = replies
        self._out, self._err = streams / "stdout.txt", streams / "stderr.txt"
        assert server.stdin is not None
        server.stdin.write(json.dumps({"argv": argv, "cwd": str(cwd), "env": env,
                                       "stdout": str(self._out),
                                       "stderr": str(self._err)}) + "\n")
        server.stdin.flush()
        self.pid = replies.get(timeout=60)["pid"]
        self.returncode: int | None = None

    def _status(self, timeout: float | None) -> int | None:
        if self.returncode is None:
            with contextlib.suppress(queue.Empty):
                self.returncode = self._replies.get(timeout=timeout)["status"]
        return self.returncode

    def poll(self) -> int | None:
        if self.returncode is None:
            with contextlib.suppress(queue.Empty):
                self.returncode = self._replies.get_nowait()["status"]
        return self.returncode

    def send_signal(self, sig: int) -> None:
        if self.poll() is None:
            # Until the server reports the status it has not reaped the child, so the pid is
            # still this child's (a zombie at worst, which ignores the signal).
            with contextlib.suppress(ProcessLookupError):
                os.kill(self.pid, sig)

    def kill(self) -> None:
        self.send_signal(signal.SIGKILL)

    def communicate(self, timeout: float | None = None) -> tuple[str, str]:
        if self._status(timeout) is None:
            raise subprocess.TimeoutExpired(["latency-lab"], timeout or 0)
        read = lambda p: p.read_text(errors="replace") if p.exists() else ""  # noqa: E731
        return read(self._out), read(self._err)


class _Zygote:
    def __init__(self) -> None:
        self.server = subprocess.Popen(
            [sys.executable, str(Path(__file__).with_name("cli_zygote.py"))],
            stdin=subprocess.PIPE, stdout=subprocess.PIPE, text=True, cwd=ROOT)
        # The server's replies, read by a thread of their own: a fast command's pid and status
        # arrive together, and a select() on the buffered pipe would miss the second.
        self.replies: queue.Queue[dict[str, int]] = queue.Queue()
        self._reader = threading.Thread(target=self._read, daemon=True)
        self._reader.start()

    def _read(self) -> None:
        assert self.server.stdout is not None
        for line in self.server.stdout:
            self.replies.put(json.loads(line))

    def run(self, argv: list[str], **kw: Any) -> _Forked:
        assert self.server.poll() is None, "the fork server died"
        return _Forked(self.server, self.replies, argv, **kw)

    def close(self) -> None:
        assert self.server.stdin is not None
        self.server.stdin.close()
        try:
            self.server.wait(timeout=30)
        except subprocess.TimeoutExpired:  # pragma: no cover
            self.server.kill()
            self.server.wait()
        self._reader.join(timeout=30)
        assert self.server.stdout is not None
        self.server.stdout.close()


@pytest.fixture(scope="session")
def zygote():
    """The fork server: each case's command runs in a fork of one process that has imported
    the whole CLI (an interpreter of its own per case would spend ~1 s importing)."""
    z = _Zygote()
    yield z
    z.close()


def _trace_text(spec: dict[str, Any], cache: dict[str, str]) -> str:
    """A trace recorded from ``spec["trace"]`` (a source URL), then edited as the spec says."""
    from tracker import TraceWriter, open_source

    url = spec["trace"]
    if url not in cache:
        d = Path(os.environ.get("TMPDIR", "/tmp"))
        src = open_source(url)
        s = src.read_all()
        left, right, _ = src.rig.eyes_from_counts(s.counts)
        p = d / f"catalogue-{os.getpid()}-{len(cache)}.trace.csv"
        with TraceWriter(p, rig=src.rig, rate_hz=src.rate_hz, source=url) as w:
            w.write(s, left, right)
        cache[url] = p.read_text(encoding="utf-8")
        p.unlink()
    lines = cache[url].split("\n")[:-1]  # ends with a line end
    head = lines[2].split(",")
    meta = json.loads(lines[1][len("#meta"):])
    for key, value in spec.get("meta_set", {}).items():
        meta[key] = value
    for key in spec.get("meta_del", []):
        meta.pop(key, None)
    lines[1] = "#meta " + json.dumps(meta)
    for row, col, value in spec.get("cells", []):
        cells = lines[3 + int(row)].split(",")
        cells[head.index(col)] = str(value)
        lines[3 + int(row)] = ",".join(cells)
    for lineno, text in spec.get("lines", []):  # 1-based; "DELETE" deletes the line
        lines[int(lineno) - 1] = text
    lines = [ln for ln in lines if ln != "DELETE"]
    if spec.get("drop_end") or spec.get("tear"):
        lines = lines[:-1]
    text = "\n".join(lines) + "\n"
    if spec.get("tear"):
        text = text[:-9]
    return text


@pytest.fixture(scope="session")
def trees(tmp_path_factory):
    """Folders that cases copy: ``sim_data`` (a simulated study, 2 participants),
    ``real_data`` (the same as if recorded: participants P01, P02, nothing marked simulated),
    built once per test session."""
    from protocols.simulate import simulate_study

    base = tmp_path_factory.mktemp("catalogue-trees")
    out: dict[str, Path] = {}

    def get(name: str) -> Path:
        if name in out:
            return out[name]
        if name == "sim_data":
            simulate_study(base / "sim_data", n=2, seed=1)
        elif name == "real_data":
            sim = get("sim_data")
            real = base / "real_data"
            for ses in sorted(sim.glob("sub-*/ses-*")):
                pid = ses.parent.name.replace("sub-S", "sub-P")
                dst = real / pid / ses.name
                shutil.copytree(ses, dst)
                header = json.loads((dst / "session.json").read_text())
                header.pop("simulated", None)
                header["participant"] = pid[4:]
                (dst / "session.json").write_text(json.dumps(header, indent=2))
                rows = (dst / "trials.csv").read_text().split("\n")
                (dst / "trials.csv").write_text("\n".join(_recrc(r, pid[4:], i)
                                                          for i, r in enumerate(rows)))
        elif name == "report_sim":  # analyze's own earlier output, of sim_data
            subprocess.run([sys.executable, "-m", "latency_lab", "analyze", str(get("sim_data")),
                            "--out", str(base / name), "--no-figures", "--bootstrap", "10"],
                           check=True, capture_output=True, stdin=subprocess.DEVNULL)
        else:
            raise KeyError(name)
        out[name] = base / name
        return out[name]

    return get


def _recrc(row: str, pid: str, i: int) -> str:
    import zlib

    if i == 0 or not row:
        return row
    cells = row.split(",")
    cells[0] = pid
    body = ",".join(cells[:-1])
    return f"{body},{zlib.crc32(body.encode('utf-8')):08x}"


def make_files(work: Path, files: dict[str, dict[str, Any]], trees, cache) -> None:
    """Create the case's files in ``work`` (see the TOML file's notes)."""
    for rel, spec in files.items():
        p = work / rel
        p.parent.mkdir(parents=True, exist_ok=True)
        if "text" in spec:
            p.write_text(spec["text"], encoding="utf-8")
        elif "hex" in spec:
            p.write_bytes(bytes.fromhex(spec["hex"]))
        elif "base64" in spec:
            p.write_bytes(base64.b64decode(spec["base64"]))
        elif "copy" in spec:
            src = ROOT / spec["copy"]
            if src.is_dir():
                shutil.copytree(src, p)
            else:
                shutil.copyfile(src, p)
        elif "symlink" in spec:
            os.symlink(spec["symlink"], p)
        elif "tree" in spec:
            shutil.copytree(trees(spec["tree"]), p)
            for sub, text in spec.get("append", {}).items():
                with open(p / sub, "a", encoding="utf-8") as fh:
                    fh.write(text)
            for sub, (old, new) in spec.get("replace", {}).items():
                (p / sub).write_text((p / sub).read_text(encoding="utf-8").replace(old, new, 1),
                                     encoding="utf-8")
            for sub, text in spec.get("write", {}).items():
                (p / sub).write_text(text, encoding="utf-8")
            for sub, hexed in spec.get("write_hex", {}).items():
                (p / sub).write_bytes(bytes.fromhex(hexed))
        elif "trace" in spec:
            p.write_text(_trace_text(spec, cache), encoding="utf-8")
        elif spec.get("dir"):
            p.mkdir(exist_ok=True)
        else:
            raise ValueError(f"{rel}: unknown file spec {spec}")
        for sub, text in spec.get("add", {}).items():  # extra files inside a folder
            (p / sub).parent.mkdir(parents=True, exist_ok=True)
            (p / sub).write_text(text, encoding="utf-8")


# --------------------------------------------------------------------------- tree hash
def tree_state(root: Path) -> dict[str, tuple]:
    """Every entry below ``root``: relative path -> (type, mode, size, sha256 or target)."""
    state: dict[str, tuple] = {}
    for dirpath, dirnames, filenames in os.walk(root):
        for name in dirnames + filenames:
            p = Path(dirpath) / name
            rel = p.relative_to(root).as_posix()
            st = p.lstat()
            if stat.S_ISLNK(st.st_mode):
                state[rel] = ("link", st.st_mode, 0, os.readlink(p))
            elif stat.S_ISDIR(st.st_mode):
                state[rel] = ("dir", st.st_mode, 0, "")
            elif stat.S_ISREG(st.st_mode):
                state[rel] = ("file", st.st_mode, st.st_size,
                              hashlib.sha256(p.read_bytes()).hexdigest())
            else:
                state[rel] = ("other", st.st_mode, 0, "")
    return state


def _allowed(rel: str, patterns: list[str]) -> bool:
    parts = rel.split("/")
    return any(fnmatch.fnmatchcase("/".join(parts[:i]), pat)
               for pat in patterns for i in range(1, len(parts) + 1))


def changes_outside(before: dict, after: dict, patterns: list[str]) -> list[str]:
    """What changed, appeared or vanished outside the allowed ``patterns``."""
    out = []
    for rel in sorted(set(before) | set(after)):
        if before.get(rel) != after.get(rel) and not _allowed(rel, patterns):
            what = ("deleted" if rel not in after else "written" if rel not in before
                    else "changed")
            out.append(f"{rel} {what}")
    return out


# --------------------------------------------------------------------------- the test
def _params():
    for case in CASES:
        marks = []
        if "xfail" in case:
            marks.append(pytest.mark.xfail(reason=case["xfail"], strict=True))
        yield pytest.param(case, id=case["name"], marks=marks)


def test_catalogue_is_well_formed():
    names = [c["name"] for c in CASES]
    assert len(names) == len(set(names)), "case names must be unique"
    assert len(CASES) >= 80
    allowed = {"name", "argv", "files", "exit", "stderr", "stderr_lines", "writes", "xfail",
               "signal_after", "timeout", "expect", "git", "env", "row", "stdout_lacks",
               "stderr_lacks"}
    for c in CASES:
        assert set(c) <= allowed, (c["name"], set(c) - allowed)
        assert isinstance(c["argv"], list) and isinstance(c["exit"], int), c["name"]
    rows = {c["row"] for c in CASES if "row" in c}
    assert rows == set(range(1, 16)), f"issue 14's rows without a case: {set(range(1, 16)) - rows}"


@pytest.mark.parametrize("case", list(_params()))
def test_bad_input(case, tmp_path, trees, zygote):
    work = tmp_path / "work"
    work.mkdir()
    make_files(work, case.get("files", {}), trees, _TRACES)
    env = {k: v for k, v in os.environ.items() if k not in ("LATENCY_LAB_DEBUG", "DISPLAY",
                                                             "WAYLAND_DISPLAY")}
    xdg = tmp_path / "xdg-data"  # a per-user default folder: hashed as "$XDG/..."
    xdg.mkdir()
    env["XDG_DATA_HOME"] = str(xdg)
    env["COLUMNS"] = "200"
    env.update(case.get("env", {}))
    if case.get("git"):
        subprocess.run(["git", "init", "-q", str(work)], check=True)
        env.update(GIT_CONFIG_GLOBAL="/dev/null", GIT_CONFIG_SYSTEM="/dev/null")
    before = {**tree_state(work), **{f"$XDG/{k}": v for k, v in tree_state(xdg).items()}}
    timeout = case.get("timeout", 60)
    proc = zygote.run(case["argv"], cwd=work, env=env, streams=tmp_path)
    if "signal_after" in case:  # {file = GLOB that must exist first, delay = S, signal}
        sig = case["signal_after"]
        deadline = time.monotonic() + timeout
        while (proc.poll() is None and time.monotonic() < deadline
               and not any(work.glob(sig.get("file", "*")))):
            time.sleep(0.05)
        time.sleep(float(sig.get("delay", 0)))
        proc.send_signal(getattr(signal, sig["signal"]))
    try:
        out, err = proc.communicate(timeout=timeout)
    except subprocess.TimeoutExpired:
        proc.kill()
        out, err = proc.communicate()
        pytest.fail(f"ran past {timeout} s; stderr: {err[-2000:]}")
    after = {**tree_state(work), **{f"$XDG/{k}": v for k, v in tree_state(xdg).items()}}
    lines = error_lines(err)  # a loaded machine's render-budget warnings are not the input's
    problems = []
    if proc.returncode != case["exit"]:
        problems.append(f"exit status {proc.returncode}, expected {case['exit']}")
    n_lines = case.get("stderr_lines", 1)
    if len(lines) != n_lines:
        problems.append(f"{len(lines)} lines on stderr, expected {n_lines}")
    if "Traceback" in err:
        problems.append("a traceback on stderr")
    if "internal error" in err:
        problems.append("an internal error")
    for word in case.get("stderr", []):
        if word.lower() not in err.lower():
            problems.append(f"stderr lacks {word!r}")
    for word in case.get("stderr_lacks", []):
        if word in err:
            problems.append(f"stderr has {word!r}")
    for word in case.get("stdout_lacks", []):
        if word in out:
            problems.append(f"stdout has {word!r}")
    problems += changes_outside(before, after, case.get("writes", []))
    for exp in case.get("expect", []):
        problems += _check_expect(work, exp)
    assert not problems, "; ".join(problems) + f"\nstderr:\n{err[-3000:]}"


def _check_expect(work: Path, exp: dict[str, Any]) -> list[str]:
    """``{path = GLOB, json = {KEY = VALUE}}`` or ``{path = GLOB, contains = [WORDS]}`` or
    ``{path = GLOB, absent = true}``: checks on a file the command wrote."""
    hits = sorted(work.glob(exp["path"]))
    if exp.get("absent"):
        return [f"{h.relative_to(work)} exists" for h in hits]
    if not hits:
        return [f"no file {exp['path']}"]
    out = []
    for h in hits:
        text = h.read_text(encoding="utf-8", errors="replace")
        for word in exp.get("contains", []):
            if word not in text:
                out.append(f"{h.relative_to(work)} lacks {word!r}")
        for key, value in exp.get("json", {}).items():
            got: Any = json.loads(text)
            for k in key.split("."):
                got = got.get(k) if isinstance(got, dict) else None
            if got != value and not (isinstance(value, list) and got in value):
                out.append(f"{h.relative_to(work)}: {key} is {got!r}, expected {value!r}")
    return out


_TRACES: dict[str, str] = {}
