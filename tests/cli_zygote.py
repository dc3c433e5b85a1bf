"""A fork server for the CLI: imports latency-lab once, then runs each command in a fork.

The bad-input catalogue runs ~200 command lines. Each in a fresh interpreter would spend most
of its second importing numpy, numba, scipy, pandas and matplotlib; a fork of this process,
which has imported them already, starts at once and is still a real process of its own: its
own working folder, environment, standard streams, exit status and signals.

Protocol, one JSON object per line: the test writes ``{"argv": [...], "cwd": ..., "env":
{...}, "stdout": PATH, "stderr": PATH}``; this process answers ``{"pid": N}`` as soon as the
child runs, then ``{"status": S}`` when it ends (``S`` as ``Popen.returncode``: the exit code,
or minus the signal that killed it). It is single-threaded, so forking it is safe.
"""

from __future__ import annotations

import importlib
import json
import os
import sys


def _preload() -> None:
    from latency_lab import cli

    for name in cli.COMMANDS:
        importlib.import_module(f"latency_lab.commands.{name}")
    for name in ("analysis", "renderer_sim.mixed_reality", "protocols", "tracker"):
        importlib.import_module(name)


def _child(req: dict) -> None:
    try:
        os.chdir(req["cwd"])
        os.environ.clear()
        os.environ.update(req["env"])
        null = os.open(os.devnull, os.O_RDONLY)
        out = os.open(req["stdout"], os.O_WRONLY | os.O_CREAT | os.O_TRUNC, 0o644)
        err = os.open(req["stderr"], os.O_WRONLY | os.O_CREAT | os.O_TRUNC, 0o644)
        for src, dst in ((null, 0), (out, 1), (err, 2)):
            os.dup2(src, dst)
            os.close(src)
        sys.argv = ["latency-lab", *req["argv"]]
        from latency_lab.cli import main

        code = main(req["argv"])
        sys.stdout.flush()
        sys.stderr.flush()
    except SystemExit as e:
        code = e.code if isinstance(e.code, int) else 1
    except BaseException:  # pragma: no cover - reported to the test as exit 199
        import traceback

        traceback.print_exc()
        code = 199
    os._exit(code)


def serve() -> None:
    _preload()
    reply = sys.stdout
    for line in sys.stdin:
        req = json.loads(line)
        reply.flush()
        sys.stderr.flush()
        pid = os.fork()
        if pid == 0:
            _child(req)
        reply.write(json.dumps({"pid": pid}) + "\n")
        reply.flush()
        _, status = os.waitpid(pid, 0)
        code = os.waitstatus_to_exitcode(status)
        reply.write(json.dumps({"status": code}) + "\n")
        reply.flush()


if __name__ == "__main__":
    serve()
