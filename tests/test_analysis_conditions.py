"""Conditions in analysis: thresholds, group statistics, comparisons, reports, figures and
the BIDS export of a two-condition study run through the session runner; the check that a
log's conditions match its session.json."""

from __future__ import annotations

import json
import shutil
import subprocess
import sys
from pathlib import Path

import pandas as pd
import pytest

from analysis import AnalysisOptions, analyze, load_data
from analysis import figures as figs
from analysis.compare import COMPARISON_COLUMNS
from protocols import draw_participants, simulate_study
from protocols.config import study_from_mapping
from tests.test_analysis_flags import _bids_errors

STUDY = {"conditions": [{"name": "scanline", "update": "scanline"},
                        {"name": "frame1", "update": "frame:1"}]}


@pytest.fixture(scope="module")
def two(tmp_path_factory):
    """Four simulated participants, two conditions, frame1's threshold 8 ms higher."""
    d = tmp_path_factory.mktemp("two") / "data"
    simulate_study(d, study_from_mapping(STUDY), participants=draw_participants(4, seed=1),
                   condition_effects_ms={"frame1": 8.0}, seed=1)
    return d


def _analyze(*args: object) -> subprocess.CompletedProcess[str]:
    return subprocess.run([sys.executable, "-m", "latency_lab", "analyze", *map(str, args),
                           "--bootstrap", "100", "--compare-bootstrap", "50"],
                          capture_output=True, text=True, timeout=240)


@pytest.mark.subprocess
def test_a_two_condition_study_end_to_end(two, tmp_path):
    out = tmp_path / "rep"
    proc = _analyze(two, "--out", out)
    assert proc.returncode == 0, proc.stderr
    assert "ml_weibull frame1" in proc.stdout  # the group table names the condition
    thr = pd.read_csv(out / "thresholds.csv", keep_default_na=False)
    comb = thr[thr["staircase"] == "all"]
    # a row "all" per participant, method and condition, pooled over its own staircases
    assert len(comb) == 4 * 2 * 2
    assert set(comb["condition"]) == {"scanline", "frame1"}
    per = thr[thr["staircase"] != "all"]
    assert {(int(s), c) for s, c in zip(per["staircase"], per["condition"], strict=True)} == {
        (0, "scanline"), (1, "scanline"), (2, "frame1"), (3, "frame1")}
    truth = json.loads((two / "simulation.json").read_text())["truth"]
    want = {(t["participant"], t["condition"]): t["threshold_ms"] for t in truth}
    for r in comb.to_dict("records"):
        assert float(r["true_threshold_ms"]) == pytest.approx(
            want[(r["participant"], r["condition"])], rel=1e-5)
    summ = pd.read_csv(out / "summary.csv", keep_default_na=False)
    assert set(summ["condition"]) == {"scanline", "frame1"}
    ml = summ[summ["method"] == "ml_weibull"].set_index("condition")
    assert float(ml.loc["frame1", "mean_ms"]) > float(ml.loc["scanline", "mean_ms"])
    cmp_ = pd.read_csv(out / "comparisons.csv", keep_default_na=False)
    assert list(cmp_.columns) == list(COMPARISON_COLUMNS)
    assert list(cmp_["participant"]) == ["S01", "S02", "S03", "S04", "group"]
    people = cmp_[cmp_["participant"] != "group"]
    assert (people["condition_a"] == "scanline").all() and (people["condition_b"] == "frame1"
                                                            ).all()
    for r in people.to_dict("records"):
        assert float(r["lr_threshold"]) >= 0 and int(r["df_threshold"]) == 1
        assert 1 / 51 - 1e-6 <= float(r["p_boot_threshold"]) <= 1
        assert int(r["df_threshold_slope"]) == 2 and int(r["n_boot"]) == 50
        assert r["resampling"] == "procedure"  # staircase data: the staircases run again
        assert float(r["ci_low_ms"]) <= float(r["difference_ms"]) <= float(r["ci_high_ms"])
        assert float(r["difference_ms"]) == pytest.approx(
            float(r["threshold_b_ms"]) - float(r["threshold_a_ms"]), abs=1e-3)
    group = cmp_[cmp_["participant"] == "group"].iloc[0]
    assert group["lr_threshold"] == "n/a" and group["session"] == "all"
    assert int(group["n"]) >= 2 and float(group["difference_ms"]) > 0
    assert float(group["d_z_ci_low"]) < float(group["d_z"]) < float(group["d_z_ci_high"])
    md = (out / "report.md").read_text()
    html = (out / "report.html").read_text()
    assert "## Conditions" in md and "<h2>Conditions</h2>" in html
    assert "p_boot_threshold" in md and "Palamedes" in html
    summary = json.loads((out / "summary.json").read_text())
    assert summary["conditions"] == ["scanline", "frame1"]
    assert len(summary["comparisons"]) == 5
    fig = out / "figures"
    for name in ("paired_conditions", "psychometric_sub-S01_scanline",
                 "psychometric_sub-S04_frame1", "staircases_sub-S01", "thresholds"):
        assert (fig / f"{name}.png").is_file() and (fig / f"{name}.svg").is_file(), name
    assert not (fig / "psychometric_sub-S01.png").exists()
    # BIDS: the condition column, n/a where empty, its levels in the sidecar
    tsv = next((out / "bids").rglob("*_beh.tsv"))
    rows = [ln.split("\t") for ln in tsv.read_text().splitlines()]
    col = rows[0].index("condition")
    phase = rows[0].index("phase")
    assert {r[col] for r in rows[1:] if r[phase] == "main"} == {"scanline", "frame1"}
    assert {r[col] for r in rows[1:] if r[phase] == "practice"} <= {"n/a"}
    side = json.loads(tsv.with_suffix(".json").read_text())
    assert set(side["condition"]["Levels"]) == {"scanline", "frame1"}
    assert "frame:1" in side["condition"]["Levels"]["frame1"]
    assert _bids_errors(out / "bids") == []  # the real validator (skipped where absent)


def test_figures_of_conditions_keep_their_text_inside(two, tmp_path, monkeypatch):
    seen: dict[str, list[str]] = {}
    save = figs._save

    def spy(fig, path):
        seen[Path(path).name] = figs.outside_canvas(fig)
        return save(fig, path)

    monkeypatch.setattr(figs, "_save", spy)
    res = analyze(two, tmp_path / "r", AnalysisOptions(n_boot=20, compare_boot=10),
                  bids=False)
    assert {"paired_conditions.png", "psychometric_sub-S01_frame1.png",
            "staircases_sub-S01.png", "thresholds.png"} <= set(seen)
    for name, bad in seen.items():
        assert bad == [], name
    assert "thresholds between conditions" in {k.removeprefix("figure:") for k in res.files}


def test_a_study_without_conditions_keeps_its_rows(tmp_path):
    d = tmp_path / "data"
    simulate_study(d, participants=draw_participants(2, seed=2), seed=2)
    res = analyze(d, tmp_path / "r", AnalysisOptions(n_boot=20), figures=False, bids=False)
    assert set(res.thresholds["condition"]) == {""}
    assert set(res.summary["condition"]) == {""}
    assert not (tmp_path / "r" / "comparisons.csv").exists()
    assert "## Conditions" not in (tmp_path / "r" / "report.md").read_text()
    thr = (tmp_path / "r" / "thresholds.csv").read_text().splitlines()
    head = thr[0].split(",")
    k = head.index("condition")
    assert head[-2:] == ["condition", "posterior_median_ms"]  # new columns go at the end
    assert thr[1].split(",")[k] == ""  # empty, as flags


@pytest.mark.subprocess
def test_a_log_whose_conditions_do_not_match_its_session_json_is_refused(two, tmp_path):
    data = tmp_path / "data"
    shutil.copytree(two, data)
    header = data / "sub-S02" / "ses-1" / "session.json"
    h = json.loads(header.read_text())
    h["config"]["conditions"][1]["name"] = "fast"
    header.write_text(json.dumps(h))
    with pytest.raises(ValueError, match="condition 'frame1' does not match"):
        load_data(data)
    out = tmp_path / "rep"
    proc = _analyze(data, "--out", out)
    assert proc.returncode == 2, proc.stderr
    err = proc.stderr.strip().splitlines()
    assert len(err) == 1, proc.stderr
    assert "trials.csv:" in err[0] and str(header) in err[0] and "'condition'" in err[0]
    assert not out.exists()
