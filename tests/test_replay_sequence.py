"""``latency-lab replay`` draws a light-field sequence (issue 17): named by the config's
[stimulus] sequence or as --lightfield FOLDER, the injected latency split between the
viewpoint (the delay line) and the content as latency_applies says (the flags over the
config), the content-time error in metrics.csv, lines.csv and the summary, and the
refusals (--vq with a sequence, the sequence flags without one, a session)."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pandas as pd
import pytest

from latency_lab.cli import main
from latency_lab.commands.replay import METRIC_COLUMNS, replay
from latency_lab.errors import CLIError
from latency_lab.stimulus import resolve_stage
from latency_lab.stimulus_seq import is_sequence
from protocols.config import load_study
from renderer_sim.display import read_png
from renderer_sim.lightfield import LightFieldGeometry
from renderer_sim.sequence import LightFieldSequence

SYNTH = "synthetic://sway?amplitude_m=0.15&freq_hz=0.5&rate_hz=2000&duration_s=1"
GEOM = LightFieldGeometry(n_views=40, width_px=256, height_px=192, pixel_pitch_m=0.001,
                          capture_z_m=0.55, camera_spacing_m=0.008)
#: Content frame f is filled with 40·f + 20: what a frame shows tells which it drew.
VALUES = 40 * np.arange(6) + 20


@pytest.fixture(scope="module")
def files(tmp_path_factory):
    d = tmp_path_factory.mktemp("seq")
    data = np.ascontiguousarray(np.broadcast_to(
        VALUES.astype(np.uint8)[:, None, None, None], (6, 40, 192, 256)))
    LightFieldSequence(data, GEOM, fps=10).save_folder(d / "seq")
    tr = d / "sway.trace.csv"
    assert main(["tracker", "record", "--source", SYNTH, "--duration", "1", "--out",
                 str(tr)]) == 0
    return d, tr


def _config(d: Path, name: str, extra: str = "") -> Path:
    p = d / name
    p.write_text(f'[stimulus]\nsequence = "seq"\n{extra}')
    return p


def test_a_sequence_folder_is_known_by_its_manifest(files, tmp_path):
    d, _ = files
    assert is_sequence(d / "seq") and not is_sequence(d / "seq" / "frame_0000")
    st = resolve_stage(load_study(_config(d, "plain.toml")), allow_sequence=True)
    assert st.sequence is not None and st.sequence.n_frames == 6
    assert st.lightfield.geometry == GEOM
    assert st.stimulus["kind"] == "sequence" and st.stimulus["fps"] == "10/1"
    assert st.stimulus["frames"] == 6 and len(st.stimulus["sha256"]) == 64
    # Only replay draws one: other commands refuse it in one line naming the key and replay.
    with pytest.raises(CLIError, match=r"stimulus\.sequence in .*drawn by latency-lab replay"):
        resolve_stage(load_study(_config(d, "plain.toml")))
    # A folder of frame_NNNN/ light fields without a manifest needs the config's fps.
    (tmp_path / "bare").mkdir()
    (tmp_path / "bare" / "frame_0000").symlink_to(d / "seq" / "frame_0000")
    assert is_sequence(tmp_path / "bare")
    with pytest.raises(CLIError, match=r"manifest\.json.*stimulus\.fps"):
        resolve_stage(_bare_study(tmp_path, ""), allow_sequence=True)
    st = resolve_stage(_bare_study(tmp_path, "fps = 5\n"), allow_sequence=True)
    assert st.sequence is not None and st.stimulus["fps"] == "5/1"


def _bare_study(tmp_path: Path, extra: str):
    p = tmp_path / "bare.toml"
    p.write_text(f'[stimulus]\nsequence = "bare"\n{extra}')
    return load_study(p)


def test_replay_cli_splits_the_latency_and_reports_the_content_error(files, tmp_path):
    d, tr = files
    cfg = _config(d, "content.toml", 'content_policy = "blend"\nlatency_applies = "content"\n')
    p = subprocess.run([sys.executable, "-m", "latency_lab", "replay", str(tr), "--latency-ms",
                        "20", "--config", str(cfg), "--out", str(tmp_path / "o"), "--json",
                        "--per-line"], capture_output=True, text=True, timeout=120)
    assert p.returncode == 0, p.stderr
    res = json.loads(p.stdout)
    st = res["stimulus"]
    assert st["kind"] == "sequence" and st["path"] == str((d / "seq").resolve())
    assert (st["frames"], st["fps"], st["content_policy"], st["latency_applies"]) == (
        6, "10/1", "blend", "content")
    assert st["latency_split_ms"] == {"viewpoint": 0.0, "content": 20.0}
    # the poses are not delayed: the viewpoint's latency is the pipeline's alone
    assert res["latency_mean_ms"] < 1.0
    # blended content shown 20 ms late: the error is the 20 ms and the scan-out's fraction
    assert 20.0 < res["content_err_rms_ms"] < 21.0 and 20.0 < res["content_err_max_ms"] < 21.0
    met = pd.read_csv(tmp_path / "o" / "metrics.csv")
    assert tuple(met.columns) == METRIC_COLUMNS + ("content_err_rms_ms", "content_err_max_ms")
    assert met["content_err_rms_ms"].between(20.0, 21.0).all()
    lines = pd.read_csv(tmp_path / "o" / "lines.csv")
    assert "content_err_ns" in lines.columns
    assert (-lines["content_err_ns"]).between(20e6, 21e6).all()


def test_the_flags_override_the_config(files, tmp_path):
    d, tr = files
    cfg = _config(d, "content.toml", 'content_policy = "blend"\nlatency_applies = "content"\n')
    vp = replay(tr, 20.0, out_dir=tmp_path / "v", config=cfg, plots=False,
                latency_applies="viewpoint", content_policy="line")
    st = vp["stimulus"]
    assert st["latency_split_ms"] == {"viewpoint": 20.0, "content": 0.0}
    assert st["content_policy"] == "line" and st["latency_applies"] == "viewpoint"
    assert 20.0 < vp["latency_mean_ms"] < 21.0
    # content on time, chosen at each latch: at most a frame period (100 ms) behind
    assert 0.0 < vp["content_err_max_ms"] <= 100.5
    both = replay(tr, 20.0, out_dir=tmp_path / "b", config=cfg, plots=False,
                  latency_applies="both")
    assert both["stimulus"]["latency_split_ms"] == {"viewpoint": 20.0, "content": 20.0}
    assert both["latency_mean_ms"] == pytest.approx(vp["latency_mean_ms"], abs=1e-9)
    assert 20.0 < both["content_err_max_ms"] < 21.0  # blend from the config


def test_replay_lightfield_folder_draws_the_frames_of_the_sequence(files, tmp_path, capsys):
    d, tr = files
    out = tmp_path / "f"
    assert main(["replay", str(tr), "--latency-ms", "10", "--lightfield", str(d / "seq"),
                 "--content-policy", "frame", "--duration", "0.5", "--save-frames",
                 "--out", str(out)]) == 0
    text = capsys.readouterr().out
    assert "sequence: 6 frames at 10/1 fps, content policy frame; latency applied to " \
           "viewpoint (viewpoint 10 ms, content 0 ms)" in text
    pngs = sorted((out / "frames").glob("*.png"))
    assert len(pngs) >= 18
    # 60 Hz display, 10 fps content from the raster's start: display frame k shows content
    # frame k // 6 (looped), one value over the whole view
    for k in (0, 5, 6, 13, 25):
        img = read_png(pngs[k])
        vals = np.unique(img[img > 0])
        assert vals.tolist() == [VALUES[(k // 6) % 6]], k


def test_refusals_are_one_line(files, tmp_path, capsys):
    d, tr = files
    cases = [
        (["--lightfield", str(d / "seq"), "--vq", "16"], "--vq"),
        (["--content-policy", "blend"], "--content-policy goes with a light-field sequence"),
        (["--latency-applies", "content"], "--latency-applies goes with"),
        (["--lightfield", str(d / "seq"), "--update", "pixel"], "--update pixel"),
    ]
    for args, needle in cases:
        out = tmp_path / "o"
        assert main(["replay", str(tr), "--latency-ms", "5", "--out", str(out), *args]) == 2
        err = capsys.readouterr().err.strip().splitlines()
        assert len(err) == 1 and needle in err[0], err
        assert not out.exists()


def test_simulate_draws_no_stimulus_so_a_sequence_study_simulates(tmp_path, capsys):
    # The model observer answers to the latency level alone: the folder is not even read.
    cfg = tmp_path / "study.toml"
    cfg.write_text('[stimulus]\nsequence = "not-there"\nlatency_applies = "content"\n')
    assert main(["simulate", "--config", str(cfg), "--out", str(tmp_path / "sim"),
                 "--participants", "1"]) == 0
    assert list((tmp_path / "sim").glob("sub-*"))


def test_a_gl_replay_of_a_sequence_says_it_drew_on_the_cpu(files, tmp_path):
    d, tr = files
    res = replay(tr, 10.0, out_dir=tmp_path / "g", lightfield=d / "seq", plots=False,
                 kernel="gl", duration_s=0.3)
    assert any("--kernel gl: a light-field sequence is drawn by the CPU kernel" in w
               for w in res["warnings"])
    plain = replay(tr, 10.0, out_dir=tmp_path / "n", lightfield=d / "seq", plots=False,
                   duration_s=0.3)
    assert not any("--kernel gl" in w for w in plain["warnings"])
