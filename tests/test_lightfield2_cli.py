"""2-axis light fields as a stimulus: resolve_stage knows them (.npy of rows x cols views, a
folder of row_col images), checks them, refuses them where only 1-axis ones are drawn, and
``latency-lab replay --lightfield`` draws them, with the vertical columns in metrics.csv."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pandas as pd
import pytest

from latency_lab.cli import main
from latency_lab.commands.replay import METRIC_COLUMNS
from latency_lab.errors import CLIError
from latency_lab.stimulus import resolve_stage
from latency_lab.stimulus2 import is_2axis
from protocols.config import load_study
from renderer_sim.images import encode_png
from renderer_sim.lightfield2 import LightFieldGeometry2, synthetic_lightfield2
from renderer_sim.simulator2 import T_SUMMARY_COLUMNS

SYNTH = "synthetic://sway?amplitude_m=0.15&freq_hz=0.5&rate_hz=5000&duration_s=1"
STUDY = "[stimulus]\ncamera_spacing_m = 0.01\n"


def _study(tmp_path: Path, text: str):
    p = tmp_path / "study.toml"
    p.write_text(text)
    return load_study(p)


@pytest.fixture(scope="module")
def lf2_npy(tmp_path_factory):
    d = tmp_path_factory.mktemp("lf2")
    g = LightFieldGeometry2(n_rows=8, n_cols=16, width_px=192, height_px=160,
                            pixel_pitch_m=0.3 / 192, camera_spacing_m=0.01)
    lf = synthetic_lightfield2("planes", geometry=g)
    lf.save_npy(d / "lf2.npy")
    return d / "lf2.npy"


def test_a_2axis_npy_takes_the_config_geometry(tmp_path, lf2_npy):
    study = _study(tmp_path, STUDY + '[geometry]\ncapture_z_m = 0.5\n')
    st = resolve_stage(study, lightfield=str(lf2_npy), allow_2axis=True)
    assert st.lightfield2 is not None
    g = st.lightfield2.geometry
    assert (g.n_rows, g.n_cols, g.height_px, g.width_px) == (8, 16, 160, 192)
    assert g.capture_z_m == 0.5 and g.camera_spacing_m == 0.01 and g.t_spacing_m == 0.01
    assert st.stimulus["kind"] == "npy_2axis" and st.stimulus["shape"] == [8, 16, 160, 192]
    assert st.stimulus["lightfield_geometry"]["n_rows"] == 8
    assert st.lightfield.data.shape == (16, 160, 192)  # row 0, for the 1-axis records
    with pytest.raises(CLIError, match=r"lf2\.npy: a 2-axis light field .* replay only") as e:
        resolve_stage(study, lightfield=str(lf2_npy))
    assert "\n" not in str(e.value)


def test_a_row_col_folder_is_a_2axis_field_and_other_folders_are_not(tmp_path):
    views = tmp_path / "grid"
    views.mkdir()
    for r in range(4):
        for c in range(6):
            (views / f"{r}_{c:02d}.png").write_bytes(
                encode_png(np.full((160, 192), 10 * r + c, np.uint8)))
    assert is_2axis(views)
    st = resolve_stage(_study(tmp_path, STUDY + "[geometry]\nviewing_distance_m = 0.45\n"),
                       lightfield=str(views), allow_2axis=True)
    assert st.lightfield2 is not None and st.stimulus["kind"] == "folder_2axis"
    assert int(st.lightfield2.data[2, 3, 0, 0]) == 23 and st.stimulus["files"] == 24
    one = tmp_path / "one"
    one.mkdir()
    for k in range(3):
        (one / f"v{k}.png").write_bytes(encode_png(np.zeros((4, 4), np.uint8)))
    assert not is_2axis(one)
    np.save(tmp_path / "colour.npy", np.zeros((4, 8, 8, 3), np.uint8))
    assert not is_2axis(tmp_path / "colour.npy")  # (N, H, W, 3): the 1-axis colour field
    np.save(tmp_path / "grey2.npy", np.zeros((2, 4, 8, 8), np.uint8))
    assert is_2axis(tmp_path / "grey2.npy")


def test_too_few_rows_for_the_viewing_distance_are_refused(tmp_path):
    # 2 rows of 400 px views: a centred viewer at 0.6 m sees about 3 rows top to bottom
    np.save(tmp_path / "flat.npy", np.zeros((2, 16, 400, 192), np.uint8))
    with pytest.raises(CLIError, match=r"flat\.npy: the light field's 2x16 views of 192x400 "
                                       r"px have too few rows.*rows 0 to 1") as e:
        resolve_stage(_study(tmp_path, STUDY), lightfield=str(tmp_path / "flat.npy"),
                      allow_2axis=True)
    assert "\n" not in str(e.value)


def test_replay_draws_a_2axis_field_with_the_vertical_columns(tmp_path, lf2_npy, capsys):
    trace = tmp_path / "sway.trace.csv"
    assert main(["tracker", "record", "--source", SYNTH, "--duration", "1", "--out",
                 str(trace)]) == 0
    capsys.readouterr()
    (tmp_path / "study.toml").write_text(STUDY)
    out = tmp_path / "r"
    p = subprocess.run([sys.executable, "-m", "latency_lab", "replay", str(trace),
                        "--latency-ms", "20", "--config", str(tmp_path / "study.toml"),
                        "--lightfield", str(lf2_npy), "--out", str(out), "--json",
                        "--save-frames", "--duration", "0.6"], capture_output=True, text=True,
                       timeout=180)
    assert p.returncode == 0, p.stderr
    res = json.loads(p.stdout)
    assert res["stimulus"]["kind"] == "npy_2axis"
    assert res["swim_v_rms_px"] >= 0 and res["t_err_rms"] >= 0
    met = pd.read_csv(out / "metrics.csv")
    assert tuple(met.columns) == METRIC_COLUMNS + T_SUMMARY_COLUMNS
    assert np.isfinite(met["swim_v_rms_px"]).all() and len(met) > 20
    assert len(list((out / "frames").glob("*.png"))) == len(met)


def test_replay_per_line_has_the_vertical_columns(tmp_path, lf2_npy, capsys):
    trace = tmp_path / "sway.trace.csv"
    assert main(["tracker", "record", "--source", SYNTH, "--duration", "1", "--out",
                 str(trace)]) == 0
    (tmp_path / "study.toml").write_text(STUDY)
    assert main(["replay", str(trace), "--latency-ms", "5", "--config",
                 str(tmp_path / "study.toml"), "--lightfield", str(lf2_npy), "--out",
                 str(tmp_path / "r"), "--per-line", "--duration", "0.3"]) == 0
    lines = pd.read_csv(tmp_path / "r" / "lines.csv")
    assert list(lines.columns[-2:]) == ["t_err_rms", "swim_v_px"]
    assert np.isfinite(lines["swim_v_px"]).all() and len(lines) > 1000
