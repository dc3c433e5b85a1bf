"""``latency-lab render SCENE --frames N --fps F --lightfield K`` writes a light-field
sequence (issue 17): frame_NNNN/lightfield.npy + .json and the manifest that
LightFieldSequence reads; the frames are the demo's (renderer_sim.sequence_demo), the object
turns between them, and replay draws the folder. The example scene file is the demo's
spinning scene."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from helpers import one_line_error

from renderer_sim.sequence import LightFieldSequence

pytest.importorskip("moderngl")

ROOT = Path(__file__).resolve().parent.parent
SCENE = ROOT / "examples" / "scenes" / "museum-case-spinning.toml"
SYNTH = "synthetic://sway?amplitude_m=0.15&freq_hz=0.5&rate_hz=2000&duration_s=1"


def _cli(*argv: str, cwd: Path) -> subprocess.CompletedProcess[str]:
    return subprocess.run([sys.executable, "-m", "latency_lab", *argv], capture_output=True,
                          text=True, timeout=180, cwd=cwd)


def test_the_example_scene_is_the_demos_spinning_scene():
    from renderer_sim.mixed_reality.scene import load_scene
    from renderer_sim.sequence_demo import spinning_scene

    a, b = load_scene(SCENE), spinning_scene()
    assert repr(a).replace(f"base_dir={str(SCENE.parent)!r}", "base_dir='.'") == repr(b)


def test_render_frames_lightfield_writes_a_sequence_that_replays(gl, tmp_path):
    from renderer_sim.sequence_demo import lightfield_geometry, spinning_sequence

    p = _cli("render", str(SCENE), "--frames", "3", "--fps", "4", "--lightfield", "24",
             "--lightfield-size", "160x120", "--modules", "0", "--out", "spin", cwd=tmp_path)
    assert p.returncode == 0, p.stderr
    assert "a 24-view light field a frame (a sequence at 4/1 fps)" in p.stdout
    spin = tmp_path / "spin"
    man = json.loads((spin / "manifest.json").read_text())
    assert (man["format"], man["frames"], man["fps"]) == (
        "latency-lab.lightfield-sequence", 3, "4/1")
    assert [f["t_s"] for f in man["frame_times"]] == [0.0, 0.25, 0.5]
    assert man["animation"]["objects"][0]["name"] == "vase"
    for f in range(3):  # the module images stay beside each frame's light field
        assert (spin / f"frame_{f:04d}" / "module_000.png").exists()
    seq = LightFieldSequence.from_folder(spin)
    assert seq.data.shape == (3, 24, 120, 160, 3) and str(seq.clock.fps) == "4"
    from renderer_sim.mixed_reality.hpo import get_display

    assert seq.geometry == lightfield_geometry(get_display("small"), 24, 160, 120)
    # the object turns (22.5 degrees a frame) and the frames are the library demo's
    assert np.abs(seq.data[1].astype(int) - seq.data[0]).max() > 40
    demo = spinning_sequence(2, 4, n_views=24, width=160, height=120, ctx=gl)
    np.testing.assert_array_equal(np.asarray(seq.data[:2]), demo.data)
    # replay draws it
    assert _cli("tracker", "record", "--source", SYNTH, "--duration", "1", "--out", "t.csv",
                cwd=tmp_path).returncode == 0
    r = _cli("replay", "t.csv", "--latency-ms", "20", "--lightfield", "spin",
             "--latency-applies", "content", "--out", "r", "--json", cwd=tmp_path)
    assert r.returncode == 0, r.stderr
    res = json.loads(r.stdout)
    assert res["stimulus"]["kind"] == "sequence" and res["stimulus"]["frames"] == 3
    assert res["stimulus"]["latency_split_ms"] == {"viewpoint": 0.0, "content": 20.0}


@pytest.mark.parametrize(("extra", "needle"), [
    (["--frames", "2", "--lightfield", "4", "--workers", "2"], "--workers/--scheduler"),
    (["--frames", "2", "--lightfield", "4", "--quilt", "2x2"], "--quilt"),
    (["--lightfield", "4", "--workers", "2"], "--lightfield renders one still frame"),
])
def test_bad_sequence_renders_are_one_line(tmp_path, capsys, extra, needle):
    out = tmp_path / "o"
    one_line_error(capsys, 2, ["render", "museum-case", "--out", str(out), *extra], needle)
    assert not out.exists()
