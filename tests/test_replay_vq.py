"""``latency-lab replay --vq``: the light field drawn vector-quantised (renderer_sim.vq),
the summary's ``vq``, frames that differ from the uncompressed replay's while the geometry's
metrics do not, and a 1-axis field drawn as one row."""

from __future__ import annotations

import json

import numpy as np
import pandas as pd
import pytest

from latency_lab.cli import main
from renderer_sim.images import read_png
from renderer_sim.lightfield2 import LightFieldGeometry2, synthetic_lightfield2

SYNTH = "synthetic://sway?amplitude_m=0.15&freq_hz=0.5&rate_hz=5000&duration_s=1"


@pytest.fixture(scope="module")
def setup(tmp_path_factory):
    d = tmp_path_factory.mktemp("vq")
    g = LightFieldGeometry2(n_rows=6, n_cols=12, width_px=160, height_px=120,
                            pixel_pitch_m=0.3 / 160, camera_spacing_m=0.01)
    synthetic_lightfield2("planes", geometry=g).save_npy(d / "lf2.npy")
    (d / "study.toml").write_text("[stimulus]\ncamera_spacing_m = 0.01\n")
    assert main(["tracker", "record", "--source", SYNTH, "--duration", "1", "--out",
                 str(d / "t.trace.csv")]) == 0
    return d


def _replay(d, out, *extra):
    return main(["replay", str(d / "t.trace.csv"), "--latency-ms", "20", "--config",
                 str(d / "study.toml"), "--out", str(out), "--json", "--save-frames",
                 "--duration", "0.5", *extra])


def test_replay_draws_the_field_vector_quantised(setup, tmp_path, capsys):
    d = setup
    capsys.readouterr()
    assert _replay(d, tmp_path / "vq", "--lightfield", str(d / "lf2.npy"), "--vq", "64") == 0
    res = json.loads(capsys.readouterr().out)
    v = res["vq"]
    assert v["block"] == "2x2x2x2" and 2 <= v["codes"] <= 64
    assert v["compression_ratio"] > 10 and v["megabytes"] < 6 * 12 * 120 * 160 / 2**20 / 10
    assert 15 < v["field_psnr_db"] < 60 and 15 < v["frame_psnr_db"] < 60
    assert _replay(d, tmp_path / "raw", "--lightfield", str(d / "lf2.npy")) == 0
    raw = json.loads(capsys.readouterr().out)
    assert "vq" not in raw
    # the geometry's metrics are the same; the frames are not (the codebook's error)
    a, b = pd.read_csv(tmp_path / "vq" / "metrics.csv"), pd.read_csv(tmp_path / "raw" /
                                                                      "metrics.csv")
    pd.testing.assert_frame_equal(a, b)
    fa = sorted((tmp_path / "vq" / "frames").glob("*.png"))
    fb = sorted((tmp_path / "raw" / "frames").glob("*.png"))
    assert len(fa) == len(fb) > 10
    assert not np.array_equal(read_png(fa[5]), read_png(fb[5]))
    man = json.loads((tmp_path / "vq" / "latency-lab-output.json").read_text())
    assert man["arguments"]["vq"] == "64"


def test_a_1axis_field_is_drawn_as_one_row(setup, tmp_path, capsys):
    d = setup
    one = np.load(d / "lf2.npy")[3]  # (12, 120, 160): a 1-axis field
    np.save(tmp_path / "lf1.npy", one)
    capsys.readouterr()
    assert _replay(d, tmp_path / "one", "--lightfield", str(tmp_path / "lf1.npy"),
                   "--vq", "256") == 0
    res = json.loads(capsys.readouterr().out)
    assert res["vq"]["block"] == "1x2x2x2" and res["vq"]["compression_ratio"] > 4
    assert "t_err_rms" in res  # drawn by the 2-axis renderer, one row
    assert main(["replay", str(d / "t.trace.csv"), "--latency-ms", "20", "--config",
                 str(d / "study.toml"), "--lightfield", str(tmp_path / "lf1.npy"), "--out",
                 str(tmp_path / "txt"), "--duration", "0.3", "--vq", "16:4x4"]) == 0
    out = capsys.readouterr().out
    assert "vector-quantised: " in out and "4x4" in out and "against the uncompressed" in out
