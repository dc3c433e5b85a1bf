"""The layers of ARCHITECTURE.md, checked by import-linter's contracts in pyproject.toml.

``./run-tests`` runs ``lint-imports`` on the tree itself; these tests prove that the contracts
bite: a copy of the tree with one deliberately wrong import must fail the check, naming the
contract and the import, while the unchanged copy passes.
"""

from __future__ import annotations

import os
import shutil
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
PACKAGES = ("labio", "tracker", "renderer_sim", "protocols", "analysis", "latency_lab")
LINT_IMPORTS = Path(sys.executable).with_name("lint-imports")

pytestmark = pytest.mark.skipif(not LINT_IMPORTS.exists(), reason="import-linter not installed")


@pytest.fixture(scope="module")
def tree(tmp_path_factory):
    """A copy of the project's packages and pyproject.toml, for lint-imports to read."""
    dst = tmp_path_factory.mktemp("tree")
    for pkg in PACKAGES:
        shutil.copytree(ROOT / pkg, dst / pkg, ignore=shutil.ignore_patterns("__pycache__"))
    shutil.copy(ROOT / "pyproject.toml", dst / "pyproject.toml")
    return dst


def _lint(root: Path) -> subprocess.CompletedProcess[str]:
    env = {**os.environ, "PYTHONPATH": str(root)}
    return subprocess.run(
        [str(LINT_IMPORTS), "--no-cache", str(root / "pyproject.toml")],
        cwd=root, env=env, capture_output=True, text=True, timeout=300,
    )


def _with_line(path: Path, line: str):
    """Append ``line`` to ``path``; returns a function that restores the file."""
    old = path.read_text()
    path.write_text(old + "\n" + line + "\n")
    return lambda: path.write_text(old)


def test_the_copied_tree_keeps_every_contract(tree):
    r = _lint(tree)
    assert r.returncode == 0, r.stdout + r.stderr
    assert "broken" not in r.stdout.lower().replace("0 broken", "")


@pytest.mark.parametrize(
    ("module", "bad_import", "contract"),
    [
        ("tracker/delay.py", "import latency_lab.cli  # noqa", "no library imports the app"),
        ("renderer_sim/timing.py", "import tracker  # noqa",
         "renderer_sim imports no tracker"),
        ("protocols/staircase.py", "import renderer_sim  # noqa",
         "protocols imports neither tracker nor renderer_sim"),
        ("analysis/group.py", "import tracker  # noqa", "analysis imports only protocols"),
        ("labio/atomic.py", "import protocols  # noqa",
         "labio imports no other package of the project"),
    ],
)
def test_a_wrong_import_breaks_its_contract(tree, module, bad_import, contract):
    restore = _with_line(tree / module, bad_import)
    try:
        r = _lint(tree)
    finally:
        restore()
    assert r.returncode != 0, r.stdout
    broken = r.stdout[r.stdout.find("Broken contracts"):]
    assert contract in broken, r.stdout
    dotted = module.removesuffix(".py").replace("/", ".")
    assert dotted in broken, r.stdout
