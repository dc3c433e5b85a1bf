"""The `analysis` extra (pandas, matplotlib) is optional: a machine that runs sessions or
records traces does without it, and a command that needs it says how to install it.

Each test runs the CLI in a fresh interpreter in which pandas and matplotlib cannot be
imported (a ``sitecustomize`` that puts ``None`` in ``sys.modules`` for them, as a missing
package would behave).
"""

from __future__ import annotations

import json
import os
import subprocess
import sys

import pytest

pytestmark = pytest.mark.subprocess

BLOCK = """
import sys
for name in ("pandas", "matplotlib"):
    sys.modules[name] = None  # `import pandas` now raises ModuleNotFoundError
"""


@pytest.fixture
def without_analysis(tmp_path):
    site = tmp_path / "site"
    site.mkdir()
    (site / "sitecustomize.py").write_text(BLOCK)
    env = {**os.environ, "PYTHONPATH": os.pathsep.join(
        [str(site), *filter(None, [os.environ.get("PYTHONPATH")])])}

    def run(*args: str, timeout: float = 120) -> subprocess.CompletedProcess[str]:
        return subprocess.run([sys.executable, "-m", "latency_lab", *args], env=env,
                              capture_output=True, text=True, timeout=timeout, cwd=tmp_path)

    return run


def test_the_session_and_the_tracker_commands_load_without_pandas_or_matplotlib(
        without_analysis, tmp_path):
    code = ("import sys, json, latency_lab.commands.session, latency_lab.commands.tracker\n"
            "print(json.dumps(sorted({m.split('.')[0] for m in sys.modules})))")
    env_run = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                             timeout=60, env={**os.environ, "PYTHONPATH": str(tmp_path)})
    loaded = set(json.loads(env_run.stdout))
    assert not loaded & {"pandas", "matplotlib"}, sorted(loaded & {"pandas", "matplotlib"})
    out = tmp_path / "t.csv"
    r = without_analysis("tracker", "record", "--source",
                         "synthetic://sway?rate_hz=1000&duration_s=1", "--duration", "0.5",
                         "--out", str(out))
    assert r.returncode == 0, r.stderr
    assert out.read_text().startswith("#latency-lab-trace")


def test_analyze_without_the_extra_is_one_line_naming_it(without_analysis, tmp_path):
    r = without_analysis("analyze", str(tmp_path), "--out", str(tmp_path / "report"))
    assert r.returncode == 1
    lines = r.stderr.strip().splitlines()
    assert len(lines) == 1 and "Traceback" not in r.stderr, r.stderr
    assert "internal error" not in lines[0]
    assert "pip install 'latency-lab[analysis]'" in lines[0]
