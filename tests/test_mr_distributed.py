"""``latency-lab render --workers N / --scheduler ADDRESS / --frames N``: the display rendered
on dask.distributed, bit-identical to one process; animations; a worker that dies; a
scheduler that does not answer."""

from __future__ import annotations

import json
import logging
import os
import signal
import socket
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest
from helpers import one_line_error

from latency_lab.cli import main
from renderer_sim.display import read_png
from renderer_sim.mixed_reality.scene import BUILTIN_SCENES

ROOT = Path(__file__).resolve().parents[1]

pytestmark = pytest.mark.filterwarnings(
    # dask's own, on a LocalCluster it starts and stops in this process
    "ignore::DeprecationWarning:distributed", "ignore::ResourceWarning")


def _pngs(folder: Path) -> dict[str, bytes]:
    return {p.relative_to(folder).as_posix(): p.read_bytes()
            for p in sorted(folder.rglob("*.png"))}


@pytest.mark.slow
def test_two_workers_render_the_same_bytes_as_one_process(tmp_path, capsys):
    one, two = tmp_path / "one", tmp_path / "two"
    args = ["render", "museum-case", "--display", "small", "--views=-0.05,0.05"]
    assert main([*args, "--out", str(one)]) == 0
    assert main([*args, "--out", str(two), "--workers", "2"]) == 0
    assert "on 2 dask workers (LocalCluster)" in capsys.readouterr().out
    a, b = _pngs(one), _pngs(two)
    assert len(a) == 18 and a.keys() == b.keys()
    assert all(a[k] == b[k] for k in a), [k for k in a if a[k] != b[k]]
    extra = json.loads((two / "manifest.json").read_text())["extra"]
    used = extra["cluster"]["workers_used"]
    assert len(used) == 2 and used[0]["worker"] != used[1]["worker"]
    assert sorted(used[0]["modules"] + used[1]["modules"]) == list(range(16))
    by = extra["rendered_by"]
    assert {int(k) for k in by} == set(range(16))
    assert all(by[str(k)] == w["worker"] for w in used for k in w["modules"])
    # each worker made one renderer: one shadow pass and one camera upload for its modules
    assert [w["shadow_passes"] for w in extra["cluster"]["per_worker"]] == [1, 1]
    assert extra["stats"]["modules_rendered"] == 16


def _animated_scene(tmp_path: Path, video: Path) -> Path:
    d = json.loads(json.dumps(BUILTIN_SCENES["museum-case"]))
    d["name"] = "museum-moving"
    d["camera"]["source"] = f"video:{video}"
    d["animation"] = {
        "objects": [{"name": "vase", "move_m_s": [0.02, 0.0, 0.0],
                     "spin_deg_s": [0.0, 120.0, 0.0]}],
        "lights": [{"light": 0, "turn_deg_s": 90.0, "axis": [0.0, 1.0, 0.0],
                    "pivot": [0.0, 0.0, -0.06]}]}
    path = tmp_path / "moving.json"
    path.write_text(json.dumps(d))
    return path


@pytest.fixture(scope="module")
def room_video(tmp_path_factory):
    """Five frames of a 64x48 'room' at 10 fps whose colour changes every frame."""
    pytest.importorskip("imageio_ffmpeg")
    from renderer_sim.video import VideoWriter

    path = tmp_path_factory.mktemp("video") / "room.mp4"
    with VideoWriter(path, fps=10) as w:
        for i in range(5):
            f = np.zeros((48, 64, 3), np.uint8)
            f[..., i % 3] = 200
            f[:16, :16] = 255
            w.write(f)
    return path


@pytest.mark.slow
def test_an_animation_on_two_workers_equals_one_process(tmp_path, capsys, room_video):
    scene = _animated_scene(tmp_path, room_video)
    one, two = tmp_path / "one", tmp_path / "two"
    args = ["render", str(scene), "--frames", "3", "--fps", "10", "--camera",
            f"video:{room_video}"]
    assert main([*args, "--out", str(one)]) == 0
    assert main([*args, "--out", str(two), "--workers", "2", "--views=0"]) == 0
    capsys.readouterr()
    a, b = _pngs(one), _pngs(two)
    assert len(a) == 48 and len(b) == 51 and set(a) <= set(b)
    assert all(a[k] == b[k] for k in a), [k for k in a if a[k] != b[k]]
    assert "frame_0002/view_+0.0000.png" in b
    # the vase moves and spins, the light turns and the camera changes: every frame differs
    frames = [read_png(one / f"frame_{i:04d}" / "module_008.png") for i in range(3)]
    assert all(np.abs(frames[i].astype(int) - frames[i + 1]).max() > 20 for i in range(2))
    for folder, read in ((one, 3), (two, 3)):
        top = json.loads((folder / "manifest.json").read_text())
        assert top["format"] == "latency-lab.mr-animation" and top["n_frames"] == 3
        assert [f["t_s"] for f in top["frames"]] == pytest.approx([0.0, 0.1, 0.2])
        assert top["camera_frames_read"] == read  # once a frame, by the client alone
        assert top["animation"]["objects"][0]["name"] == "vase"
        frame = json.loads((folder / "frame_0001" / "manifest.json").read_text())
        assert frame["extra"]["camera_time_s"] == pytest.approx(0.1)
    top = json.loads((two / "manifest.json").read_text())
    # the workers got each picture once (scattered) and uploaded it once
    assert [w["camera_uploads"] for w in top["cluster"]["per_worker"]] == [3, 3]
    assert {int(k) for k in top["rendered_by"]} == set(range(16))
    assert len(top["frame_overhead"]) == 3
    assert all(f["wall_s"] >= f["render_s"] > 0 for f in top["frame_overhead"])


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


def test_a_scheduler_that_does_not_answer_is_one_line(tmp_path, capsys):
    import dask
    import distributed  # noqa: F401 - its defaults in dask.config before the set below

    addr = f"tcp://127.0.0.1:{_free_port()}"
    t0 = time.perf_counter()
    with dask.config.set({"distributed.comm.timeouts.connect": "1s"}):
        one_line_error(capsys, 1, ["render", "plain", "--out", str(tmp_path / "r"),
                                   "--scheduler", addr], addr, "within 1 s",
                       "distributed.comm.timeouts.connect")
    assert time.perf_counter() - t0 < 20
    assert not (tmp_path / "r").exists() and not list(tmp_path.iterdir())
    one_line_error(capsys, 2, ["render", "plain", "--out", str(tmp_path / "r"),
                               "--scheduler", "nonsense"], "not a dask scheduler address")


@pytest.mark.parametrize(("extra", "needle"), [
    (["--workers", "0"], "--workers must be an integer >= 1"),
    (["--workers", "-3"], "--workers must be an integer >= 1"),
    (["--workers", "2", "--scheduler", "tcp://127.0.0.1:1"], "not both"),
    (["--frames", "0"], "--frames must be an integer >= 1"),
    (["--fps", "10"], "--fps goes with --frames"),
    (["--frames", "2", "--fps", "0"], "--fps must be a rate > 0"),
    (["--frames", "2", "--fps", "nan"], "--fps must be a rate > 0"),
    (["--workers", "2", "--lightfield", "4"], "leave out --workers/--scheduler"),
    (["--frames", "2", "--reference"], "leave out --frames"),
])
def test_bad_cluster_and_animation_flags_exit_2(tmp_path, capsys, extra, needle):
    one_line_error(capsys, 2, ["render", "plain", "--out", str(tmp_path / "r"), *extra],
                   needle)
    assert not list(tmp_path.iterdir())


@pytest.mark.slow
def test_a_worker_that_dies_mid_render_leaves_no_output(tmp_path):
    from distributed import Client, LocalCluster

    out = tmp_path / "anim"
    with LocalCluster(n_workers=2, threads_per_worker=1, processes=True,
                      dashboard_address=None, silence_logs=logging.CRITICAL,
                      scheduler_kwargs={"dashboard_address": "127.0.0.1:0"}) as cluster, \
            Client(cluster) as client:
        pids = client.run(os.getpid)
        env = dict(os.environ, PYTHONPATH=str(ROOT))
        proc = subprocess.Popen(
            [sys.executable, "-m", "latency_lab", "render", "still-life", "--out", str(out),
             "--scheduler", cluster.scheduler_address, "--frames", "60", "--fps", "30"],
            cwd=tmp_path, env=env, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
        try:
            deadline = time.monotonic() + 60
            while not list(tmp_path.glob(".anim.partial-*/frame_0001")):  # frames are coming
                assert proc.poll() is None, proc.communicate()
                assert time.monotonic() < deadline
                time.sleep(0.02)
            victim = sorted(pids.values())[0]
            os.kill(victim, signal.SIGKILL)  # a worker this test started
            _, err = proc.communicate(timeout=60)
        finally:
            if proc.poll() is None:
                proc.kill()
                proc.wait()
    assert proc.returncode == 1, err
    lines = [ln for ln in err.splitlines() if ln.strip()]
    assert len(lines) == 1 and "Traceback" not in err, err
    assert "left while rendering frame" in lines[0] and "nothing was written" in lines[0]
    assert not out.exists()  # no half-rendered animation stands as complete
    assert not list(tmp_path.glob(".anim.partial-*"))


@pytest.mark.slow
def test_the_distributed_bench_rows_measure_their_overheads():
    from latency_lab.bench.mixed_reality import bench_distributed

    rows = bench_distributed(quick=True, display_name="small", local=(1,), simulated=(1, 2))
    assert [(r["mode"], r["workers"]) for r in rows] == [
        ("one_process", 0), ("local", 1), ("simulated_remote", 1), ("simulated_remote", 2)]
    for r in rows[1:]:
        assert r["seconds_per_frame"] >= r["render_s"] > 0 and r["overhead_s"] > 0
        assert r["assembly_s"] >= 0 and r["scatter_s"] > 0  # museum-case sends its camera
        assert r["image_mb_per_frame"] == pytest.approx(16 * 320 * 240 * 3 / 1e6)
    two = rows[-1]
    assert two["transfer_s"] > 0 and two["worker_render_s_min"] <= two["render_s"]
    assert two["seconds_per_frame"] == pytest.approx(
        two["render_s"] + two["transfer_s"] + two["assembly_s"])
