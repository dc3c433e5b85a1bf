"""The renderer.lightfield_2axis bench row: registered, its rows, bit-exact kernels, and the
vertical parallax paying off against one row of views."""

from __future__ import annotations

import pytest

from latency_lab.bench.lightfield2 import bench_lightfield_2axis
from latency_lab.commands.bench import BENCHMARKS, PLOTS, select_benchmarks


def test_registered_in_the_bench():
    assert "renderer.lightfield_2axis" in BENCHMARKS
    assert "renderer.lightfield_2axis" in select_benchmarks(["renderer.lightfield_2axis"])
    assert "renderer.lightfield_2axis" in PLOTS


def test_rows_kernels_policies_and_the_one_row_baseline():
    rows = bench_lightfield_2axis(quick=True, repeat=1, shape=(6, 8, 32, 40))
    keys = [(r["field"], r["stereo"], r["policy"], r["kernel"]) for r in rows]
    assert keys == [("6x8x32x40", "mono", "scanline", "numba"),
                    ("6x8x32x40", "mono", "scanline", "numpy"),
                    ("6x8x32x40", "mono", "scanline", "gl"),
                    ("6x8x32x40", "line", "scanline", "numba"),
                    ("6x8x32x40", "line", "scanline", "numpy"),
                    ("6x8x32x40", "mono", "scanline", "metrics-only"),
                    ("6x8x32x40", "mono", "pixel", "numba"),
                    ("6x8x32x40", "mono", "frame:1", "numba"),
                    ("one row", "mono", "scanline", "numba"),
                    ("1-axis (one row)", "mono", "scanline", "numba")]
    gl = rows.pop(2)
    assert gl.get("bitexact_vs_numpy") is True or "skipped" in gl
    keys.pop(2)
    assert all(r["bitexact_vs_numpy"] for r in rows[:4])
    for r in rows:
        assert r["realtime_factor"] > 0 and r["ms_per_frame"] > 0 and r["error"] >= 0
    by = {k: r for k, r in zip(keys, rows, strict=True)}
    full = by[("6x8x32x40", "mono", "scanline", "numba")]
    one = by[("one row", "mono", "scanline", "numba")]
    assert one["error"] > full["error"]  # no vertical parallax: the head moves up and down
    assert one["error"] == by[("1-axis (one row)", "mono", "scanline", "numba")]["error"]
    late = by[("6x8x32x40", "mono", "frame:1", "numba")]
    assert late["swim_v_rms_px"] > 10 * full["swim_v_rms_px"]
    assert by[("1-axis (one row)", "mono", "scanline", "numba")]["swim_v_rms_px"] is None
    met = by[("6x8x32x40", "mono", "scanline", "metrics-only")]
    assert met["frames"] == 300 and met["t_err_rms"] == met["error"]
    assert met["swim_v_rms_px"] == pytest.approx(full["swim_v_rms_px"], rel=0.5)


def test_without_gl_there_is_no_gl_row():
    rows = bench_lightfield_2axis(quick=True, repeat=1, shape=(2, 3, 8, 8), gl=False)
    assert all(r["kernel"] != "gl" for r in rows)
