"""The bench row ``mixed_reality.camera_lighting`` through the real CLI (its own module: the
CLI makes and releases its own GL context)."""

from __future__ import annotations

import json

import pytest


@pytest.mark.slow
def test_bench_row_mixed_reality_camera_lighting(capsys):
    from latency_lab.cli import main

    assert main(["bench", "--quick", "--repeat", "1", "--only",
                 "mixed_reality.camera_lighting", "--json"]) == 0
    rows = [json.loads(ln) for ln in capsys.readouterr().out.strip().splitlines()]
    assert [r["k"] for r in rows] == [1, 4, 16, 64]
    assert all(r["seconds_per_update"] > 0 and r["seconds_per_module"] > 0 for r in rows)
    assert all(0 < r["n_shadowed"] <= r["k"] for r in rows)
    by = {r["k"]: r["psnr_db"] for r in rows}
    assert by[16] >= 35.0 and by[16] > by[1] + 5.0
