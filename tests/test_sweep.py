"""``simulate --grid``: design sweeps through the whole pipeline, on dask.distributed."""

from __future__ import annotations

import json
import logging

import pytest

from latency_lab.cli import main
from latency_lab.errors import CLIError
from latency_lab.sweep import Design, parse_grid, run_participant, run_sweep, write_sweep
from protocols import draw_participants


def test_grid_is_the_cartesian_product():
    ds = parse_grid(["steps=8/4/2,4/2", "slope=2,3.5", "motion=sway"])
    assert len(ds) == 4
    assert {d.steps for d in ds} == {(8.0, 4.0, 2.0), (4.0, 2.0)}
    assert {d.slope for d in ds} == {2.0, 3.5}
    assert parse_grid([]) == [Design()]
    d = parse_grid(["reversals=12", "used=8"])[0]
    st = d.study()
    assert all(c.n_reversals == 12 for c in st.staircases) and st.reversals_used == 8


@pytest.mark.parametrize(("spec", "msg"), [
    (["speed=1"], "NAME one of steps"), (["steps=8/x"], "bad value '8/x'"),
    (["motion=dance"], "not one of sway"), (["slope=1", "slope=2"], "given twice"),
    (["reversals=6", "used=8"], "exceeds"), (["lapse=0.7"], "bad value"),
])
def test_bad_grids_say_why(spec, msg):
    with pytest.raises(CLIError, match=msg):
        parse_grid(spec)


def test_one_participant_runs_the_whole_pipeline():
    p = draw_participants(1, seed=4)[0]
    r = run_participant(Design(steps=(8.0, 4.0), reversals=6, used=4), p, n_boot=100)
    assert r["true_threshold_ms"] == p.threshold_ms
    assert 20 < r["trials"] < 100
    assert abs(r["ml_ms"] - p.threshold_ms) < 10 and abs(r["reversal_ms"] - p.threshold_ms) < 12
    assert r["ml_ci_low_ms"] <= r["ml_ms"] <= r["ml_ci_high_ms"]
    again = run_participant(Design(steps=(8.0, 4.0), reversals=6, used=4), p, n_boot=100)
    assert {k: v for k, v in again.items() if k not in ("seconds", "worker_pid")} == \
        {k: v for k, v in r.items() if k not in ("seconds", "worker_pid")}


@pytest.mark.slow
def test_local_cluster_and_an_existing_scheduler_give_the_same_results(tmp_path):
    from distributed import LocalCluster

    designs = parse_grid(["steps=8/4", "reversals=4,6", "used=4"])
    a = run_sweep(designs, participants=2, seed=3, workers=1, n_boot=100)
    assert a["workers"] == 1 and a["tasks"] == 4 and len(a["designs"]) == 2
    with LocalCluster(n_workers=2, threads_per_worker=1, processes=True,
                      dashboard_address=None, silence_logs=logging.ERROR) as cluster:
        b = run_sweep(designs, participants=2, seed=3, scheduler=cluster.scheduler_address,
                      n_boot=100)
    assert b["workers"] == 2 and b["scheduler"].startswith("tcp://")
    strip = [{k: v for k, v in r.items() if k not in ("seconds", "worker_pid")}
             for r in a["participants"]]
    assert strip == [{k: v for k, v in r.items() if k not in ("seconds", "worker_pid")}
                     for r in b["participants"]]
    for d in a["designs"]:
        assert {"reversal_bias_ms", "reversal_sd_ms", "ml_bias_ms", "ml_sd_ms",
                "ml_ci_coverage", "trials_mean"} <= set(d)
        assert 0 <= d["ml_ci_coverage"] <= 1
    files = write_sweep(a, tmp_path / "out")
    assert files["figure"].read_bytes()[:4] == b"\x89PNG"
    assert json.loads(files["json"].read_text())["tasks"] == 4


@pytest.mark.slow
def test_simulate_grid_cli(tmp_path, capsys):
    assert main(["simulate", "--out", str(tmp_path / "s"), "--participants", "2", "--grid",
                 "steps=8/4", "--grid", "reversals=4", "--grid", "used=4", "--workers", "1",
                 "--bootstrap", "100", "--json"]) == 0
    js = json.loads(capsys.readouterr().out)
    assert len(js["designs"]) == 1 and js["workers"] == 1
    assert (tmp_path / "s" / "designs.csv").exists()
    assert main(["simulate", "--out", str(tmp_path / "x"), "--grid", "speed=3"]) == 2
    assert "NAME one of" in capsys.readouterr().err
    assert main(["simulate", "--out", str(tmp_path / "y"), "--workers", "2"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "go with --grid" in err[0]
    assert not (tmp_path / "x").exists() and not (tmp_path / "y").exists()
