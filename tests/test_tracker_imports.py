"""``import tracker`` stays light: numpy and pyserial, not the analysis or renderer stack."""

from __future__ import annotations

import json
import subprocess
import sys

import pytest

HEAVY = ("numba", "pandas", "matplotlib", "scipy", "tqdm")


@pytest.mark.parametrize("module", ["tracker", "tracker.emulator"])
def test_import_tracker_loads_no_heavy_package_and_not_the_app(module):
    # A fresh interpreter: this test process has imported everything already.
    code = (
        f"import sys, json, {module}\n"
        "print(json.dumps(sorted({m.split('.')[0] for m in sys.modules})))\n"
    )
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                         check=True, timeout=60)
    loaded = set(json.loads(out.stdout))
    assert {"tracker", "numpy", "serial"} <= loaded
    assert not loaded & set(HEAVY), sorted(loaded & set(HEAVY))
    assert "latency_lab" not in loaded  # a library never imports the app
