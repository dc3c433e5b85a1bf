"""The renderer.sequence bench row: registered, its rows, bit-exact kernels, blending in time
beating the latched content policies, and the latency's cost where it applies."""

from __future__ import annotations

from latency_lab.bench.sequence import bench_sequence
from latency_lab.commands.bench import BENCHMARKS, PLOTS, select_benchmarks


def test_registered_in_the_bench():
    assert "renderer.sequence" in BENCHMARKS
    assert select_benchmarks(["renderer.sequence"]) == ["renderer.sequence"]
    assert "renderer.sequence" in PLOTS


def test_rows():
    rows = bench_sequence(quick=True, repeat=1, shape=(4, 8, 32), n_metrics=40)
    keys = [(r["content_policy"], r["kernel"], r.get("latency_applies")) for r in rows]
    assert keys == [("frame", "numba", None), ("frame", "numpy", None),
                    ("line", "numba", None), ("line", "numpy", None),
                    ("blend", "numba", None), ("blend", "numpy", None),
                    ("still", "numba", None),
                    ("line", "metrics-only", "viewpoint"), ("line", "metrics-only", "content"),
                    ("line", "metrics-only", "both")]
    assert all(r["bitexact_vs_numpy"] for r in rows[:6])
    for r in rows:
        assert r["realtime_factor"] > 0 and r["ms_per_frame"] > 0
    by = {k: r for k, r in zip(keys, rows, strict=True)}
    blend, line, frame = (by[(p, "numba", None)] for p in ("blend", "line", "frame"))
    assert blend["content_err_rms_ms"] < 0.2 < line["content_err_rms_ms"]
    assert line["content_err_rms_ms"] <= frame["content_err_rms_ms"]
    assert blend["error"] < line["error"] <= frame["error"]
    view, content, both = (by[("line", "metrics-only", a)] for a in
                           ("viewpoint", "content", "both"))
    assert content["s_err_rms"] < 0.1 * view["s_err_rms"]
    assert both["s_err_rms"] == view["s_err_rms"]
    assert view["content_err_rms_ms"] < 50 < content["content_err_rms_ms"]
    assert both["content_err_rms_ms"] == content["content_err_rms_ms"]
