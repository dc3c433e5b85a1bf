"""The numba kernels' threads and chunks: the count follows the affinity mask, the settings
are validated, the pixels do not depend on either, and the wait policy defaults to sleeping."""

from __future__ import annotations

import json
import os
import subprocess
import sys

import numpy as np
import pytest
from hyp import examples
from hypothesis import given, settings
from hypothesis import strategies as st

from renderer_sim import RendererInputError, kernels

pytestmark = pytest.mark.skipif(not kernels.HAVE_NUMBA, reason="needs numba")

POOL = kernels._pool_size()


@pytest.fixture(autouse=True)
def _clean(monkeypatch):
    monkeypatch.delenv(kernels.THREADS_ENV, raising=False)
    monkeypatch.delenv(kernels.CHUNK_LINES_ENV, raising=False)
    yield
    kernels.set_kernel_threads(None)
    kernels.set_kernel_chunk_lines(None)


def test_thread_count_follows_the_affinity_mask_not_cpu_count(monkeypatch):
    monkeypatch.setattr(os, "sched_getaffinity", lambda pid: {0})
    monkeypatch.setattr(os, "cpu_count", lambda: 64)
    assert kernels.available_cpus() == 1
    assert kernels.kernel_threads() == 1
    monkeypatch.setattr(os, "sched_getaffinity", lambda pid: set(range(POOL + 7)))
    assert kernels.kernel_threads() == POOL  # never more than numba's pool


def test_the_kernel_runs_on_that_many_threads_and_restores_the_callers(monkeypatch):
    import numba

    monkeypatch.setattr(os, "sched_getaffinity", lambda pid: {0})
    before = numba.get_num_threads()
    calls = []
    orig = numba.set_num_threads
    monkeypatch.setattr(numba, "set_num_threads", lambda n: (calls.append(n), orig(n))[1])
    lf = np.zeros((2, 1, 4), np.uint8)
    out = np.zeros((1, 4, 1), np.uint8)
    one = np.array([0])
    kernels.render_lines_fixed(lf, out, one, one, one, one, one, 0, 0, 4, 8, 4)
    assert calls == [1, before]
    assert numba.get_num_threads() == before


def test_settings_override_the_environment_which_overrides_the_mask(monkeypatch):
    monkeypatch.setenv(kernels.THREADS_ENV, "1")
    monkeypatch.setenv(kernels.CHUNK_LINES_ENV, "3")
    assert (kernels.kernel_threads(), kernels.kernel_chunk_lines()) == (1, 3)
    kernels.set_kernel_threads(POOL)
    kernels.set_kernel_chunk_lines(0)
    assert (kernels.kernel_threads(), kernels.kernel_chunk_lines()) == (POOL, 0)
    kernels.set_kernel_threads(None)
    kernels.set_kernel_chunk_lines(None)
    monkeypatch.delenv(kernels.CHUNK_LINES_ENV)
    assert (kernels.kernel_threads(), kernels.kernel_chunk_lines()) == (
        1, kernels.DEFAULT_CHUNK_LINES)


@pytest.mark.parametrize("bad", [0, -1, 1.5, True, "2", POOL + 1])
def test_bad_thread_counts_are_refused(bad):
    with pytest.raises(RendererInputError, match="kernel threads"):
        kernels.set_kernel_threads(bad)
    assert kernels.kernel_threads() >= 1  # the setting was left as it was


@pytest.mark.parametrize("bad", [-1, 2.0, False, "8"])
def test_bad_chunk_sizes_are_refused(bad):
    with pytest.raises(RendererInputError, match="kernel chunk lines must be an integer >= 0"):
        kernels.set_kernel_chunk_lines(bad)


@pytest.mark.parametrize(("env", "value"), [
    (kernels.THREADS_ENV, "zero"), (kernels.THREADS_ENV, "0"),
    (kernels.THREADS_ENV, str(POOL + 1)), (kernels.CHUNK_LINES_ENV, "-2"),
    (kernels.CHUNK_LINES_ENV, "8 lines")])
def test_a_bad_environment_value_names_the_variable(monkeypatch, env, value):
    monkeypatch.setenv(env, value)
    lf = np.zeros((2, 1, 4), np.uint8)
    out = np.zeros((1, 4, 1), np.uint8)
    one = np.array([0])
    with pytest.raises(RendererInputError, match=env) as e:
        kernels.render_lines_fixed(lf, out, one, one, one, one, one, 0, 0, 4, 8, 4)
    assert "\n" not in str(e.value)


@st.composite
def frames(draw):
    rng = np.random.default_rng(draw(st.integers(0, 2**32 - 1)))
    n, h, w = draw(st.integers(2, 8)), draw(st.integers(1, 5)), draw(st.integers(1, 24))
    lf = rng.integers(0, 256, (n, h, w), dtype=np.uint8)
    hr = draw(st.integers(h, 40))
    m = draw(st.integers(1, hr))
    lines = rng.choice(hr, size=m, replace=False).astype(np.int64)
    rows = rng.integers(0, h, m).astype(np.int64)
    frac, wb = 12, draw(st.integers(1, 8))
    one = 1 << frac
    s0 = rng.integers(-one, (n + 1) * one, m).astype(np.int64)
    ds = rng.integers(-one // 3, one // 3, m).astype(np.int64)
    nch = draw(st.sampled_from([1, 2]))
    chan = rng.integers(0, nch, m).astype(np.int64)
    return lf, (hr, w, nch), lines, rows, s0, ds, chan, frac, wb, draw(st.booleans())


@settings(max_examples=examples(25), deadline=None)
@given(c=frames(), threads=st.integers(1, POOL), chunk=st.sampled_from([0, 1, 2, 3, 8, 16, 999]))
def test_frames_are_identical_across_thread_counts_and_chunk_sizes(c, threads, chunk):
    lf, shape, lines, rows, s0, ds, chan, frac, wb, nearest = c
    w = lf.shape[2]
    x = np.arange(w)
    s_px = s0[:, None] + ds[:, None] * x[None, :] + (x[None, :] % 5) * 11
    ref = np.full(shape, 9, np.uint8)
    ref_px = np.full(shape, 9, np.uint8)
    cref = kernels.render_lines_fixed(lf, ref, lines, rows, s0, ds, chan, 0, 0, w, frac, wb,
                                      nearest, kernel="numpy")
    kernels.render_pixels_fixed(lf, ref_px, lines, rows, s_px, chan, 0, 0, w, frac, wb,
                                nearest, kernel="numpy")
    kernels.set_kernel_threads(threads)
    kernels.set_kernel_chunk_lines(chunk)
    out = np.full(shape, 9, np.uint8)
    out_px = np.full(shape, 9, np.uint8)
    cnt = kernels.render_lines_fixed(lf, out, lines, rows, s0, ds, chan, 0, 0, w, frac, wb,
                                     nearest)
    kernels.render_pixels_fixed(lf, out_px, lines, rows, s_px, chan, 0, 0, w, frac, wb, nearest)
    np.testing.assert_array_equal(out, ref)
    np.testing.assert_array_equal(cnt, cref)
    np.testing.assert_array_equal(out_px, ref_px)


def _child_env(**changes: str | None) -> dict[str, str]:
    env = {k: v for k, v in os.environ.items()
           if k not in ("OMP_WAIT_POLICY", "GOMP_SPINCOUNT")}
    for k, v in changes.items():
        if v is not None:
            env[k] = v
    return env


CHILD = ("import json, os; from renderer_sim import kernels; import numba; "
         "numba.get_num_threads(); "
         "maps = open('/proc/self/maps').read(); "
         "print(json.dumps([os.environ.get('OMP_WAIT_POLICY'), 'libgomp' in maps]))")


@pytest.mark.parametrize(("changes", "policy"), [
    ({}, "PASSIVE"),
    ({"OMP_WAIT_POLICY": "ACTIVE"}, "ACTIVE"),
    ({"GOMP_SPINCOUNT": "300000"}, None),
])
def test_openmp_threads_sleep_unless_the_caller_chose(changes, policy):
    p = subprocess.run([sys.executable, "-c", CHILD], env=_child_env(**changes),
                       capture_output=True, text=True, timeout=120, check=True)
    got, _ = json.loads(p.stdout)
    assert got == policy


def test_the_bench_row_is_registered_and_its_before_child_runs_the_old_schedule(monkeypatch):
    from latency_lab.bench import live_cpu
    from latency_lab.commands.bench import BENCHMARKS, select_benchmarks

    assert BENCHMARKS["live.cpu_loaded"] is live_cpu.bench_cpu_loaded
    assert "live.cpu_loaded" in select_benchmarks(["live"])
    m = live_cpu._run_child(dict(live_cpu._VARIANTS)["before"], 2, 1)
    assert (m["chunk_lines"], m["gomp_spincount"], m["omp_wait_policy"]) == (0, "300000", "")
    assert len(m["idle"]) == len(m["loaded"]) == 1 and min(m["idle"] + m["loaded"]) > 0

    def fake(env, frames, repeat):
        return {"idle": [10.0, 30.0, 20.0], "loaded": [9.0, 5.0, 7.0], "threads": 2,
                "chunk_lines": int(env.get(kernels.CHUNK_LINES_ENV) or 8),
                "threading_layer": "omp", "omp_wait_policy": "", "gomp_spincount": "",
                "available_cpus": 2}

    monkeypatch.setattr(live_cpu, "_run_child", fake)
    rows = live_cpu.bench_cpu_loaded(quick=True, repeat=1)
    assert [r["variant"] for r in rows] == ["before", "after"]
    assert rows[0]["chunk_lines"] == 0 and rows[1]["chunk_lines"] == 8
    r = rows[1]
    assert (r["realtime_factor_idle"], r["realtime_factor_loaded"]) == (20.0, 7.0)
    assert r["loaded_over_idle"] == 0.35 and r["meets_goal"] is False
    assert "while True: pass" in r["busy_process"] and r["repeats"] == 3
