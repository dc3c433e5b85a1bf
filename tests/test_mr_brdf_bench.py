"""The bench row ``mixed_reality.brdf`` through the real CLI (its own module: the CLI makes
and releases its own GL context, which must not share a module with the ``gl_ctx`` tests)."""

from __future__ import annotations

import json

import pytest


@pytest.mark.slow
def test_bench_row_mixed_reality_brdf(capsys):
    from latency_lab.cli import main

    assert main(["bench", "--quick", "--repeat", "1", "--only", "mixed_reality.brdf",
                 "--json"]) == 0
    rows = [json.loads(ln) for ln in capsys.readouterr().out.strip().splitlines()]
    by = {r["brdf"]: r for r in rows}
    assert sorted(by) == ["blinn-phong", "cook-torrance"]
    assert all(r["psnr_db"] >= 35.0 and r["seconds"] > 0 for r in rows)
    assert "shadows+cook_torrance" in by["cook-torrance"]["variants"]
    assert not any("cook_torrance" in v for v in by["blinn-phong"]["variants"])
    assert by["cook-torrance"]["furnace_max_albedo"] <= 1.0 + 1e-3
    assert by["cook-torrance"]["furnace_max_diff_vs_reference"] < 1e-3
