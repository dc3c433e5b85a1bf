"""Flags on every fit, one rule for degenerate staircases, honest group numbers, exclusions."""

from __future__ import annotations

import json
import math
import shutil
import subprocess
import sys
from pathlib import Path

import numpy as np
import pandas as pd
import pytest

from analysis import AnalysisOptions, analyze, group_summary, learning, load_data
from analysis.exclusions import Exclusion, Exclusions, load_exclusions
from analysis.flags import FLAGS, fit_flags, flag_codes, staircase_flags
from analysis.load import StaircaseTrack
from latency_lab.cli import main
from protocols import (
    StaircaseConfig,
    draw_participants,
    fit_psychometric,
    simulate_study,
    staircase_threshold,
)
from protocols.estimate import staircase_threshold_text

FAST = AnalysisOptions(n_boot=200)


@pytest.fixture(scope="module")
def twelve(tmp_path_factory):
    """A simulated study like the demo's: twelve participants, one session each."""
    d = tmp_path_factory.mktemp("twelve") / "data"
    simulate_study(d, participants=draw_participants(12, seed=0), seed=0)
    return d


@pytest.fixture(scope="module")
def twelve_report(twelve, tmp_path_factory):
    return analyze(twelve, tmp_path_factory.mktemp("rep") / "r", FAST, figures=False,
                   bids=False)


def _codes(fit, **kw):
    return flag_codes("; ".join(fit_flags(fit, **kw)))


# --------------------------------------------------------------------------- fit flags
def test_a_step_has_its_slope_at_the_bound_and_is_step_like():
    x = np.repeat([14.0, 16.0], 30)
    y = np.r_[np.tile([1, 0], 15), np.ones(30)]  # chance at 14 ms, perfect at 16 ms
    fit = fit_psychometric(x, y, stimulus_range=(0, 100))
    codes = _codes(fit)
    assert fit.params["slope"] == pytest.approx(30.0)
    assert "slope_at_bound" in codes and "step_like" in codes
    assert "slope 30 at its upper bound 30" in "; ".join(fit_flags(fit))


def test_lapses_at_high_latency_put_the_lapse_at_its_bound():
    rng = np.random.default_rng(2)
    x = np.repeat([2.0, 6.0, 10.0, 14.0, 18.0, 30.0, 40.0], 40)
    p = np.where(x < 10, 0.55, 0.8)  # never above 80 % correct: lapses of 20 %
    y = (rng.random(x.size) < p).astype(float)
    fit = fit_psychometric(x, y, stimulus_range=(0, 100))
    assert fit.params["lapse"] == pytest.approx(0.06)
    assert "lapse_at_bound" in _codes(fit)
    fixed = fit_psychometric(x, y, stimulus_range=(0, 100), lapse=0.06)
    assert "lapse_at_bound" not in _codes(fixed)  # a fixed lapse is not at a bound


def test_an_interval_reaching_the_ceiling_and_a_bad_fit_are_flagged():
    fit = fit_psychometric(np.repeat([10.0, 20.0], 15), np.r_[np.ones(8), np.zeros(7),
                                                               np.ones(9), np.zeros(6)],
                           stimulus_range=(0, 100), n_boot=200)
    ci = fit.ci()
    assert ci[1] > 99.9 and "ci_at_bound" in _codes(fit, ci=ci)
    assert "ci_at_bound" not in _codes(fit, ci=(12.0, 40.0))
    assert "poor_fit" in _codes(fit, deviance_p=0.01)
    assert "poor_fit" not in _codes(fit, deviance_p=0.2)
    assert "parametric bootstrap" in "; ".join(fit_flags(fit, deviance_p=0.01))


def test_data_that_fall_with_latency_are_non_monotone():
    x = np.repeat([5.0, 15.0, 25.0, 35.0], 30)
    p = {5.0: 0.9, 15.0: 0.8, 25.0: 0.7, 35.0: 0.55}
    rng = np.random.default_rng(0)
    y = (rng.random(x.size) < np.vectorize(p.get)(x)).astype(float)
    assert "non_monotone" in _codes(fit_psychometric(x, y, stimulus_range=(0, 100)))
    up = (rng.random(x.size) < np.vectorize(p.get)(40 - x)).astype(float)
    assert "non_monotone" not in _codes(fit_psychometric(x, up, stimulus_range=(0, 100)))


def test_a_staircase_running_into_its_floor_repeatedly():
    cfg = StaircaseConfig(start_ms=0.0)
    lv = np.array([0, 0, 4, 0, 2, 0, 2, 0, 4, 8, 6], float)  # starts at the floor: not a hit
    tr = StaircaseTrack(1, lv, np.ones(lv.size, bool), np.array([], np.int64),
                        np.array([]), True, "")
    (f,) = staircase_flags(tr, cfg, name="1")
    assert f == "staircase_at_limit (staircase 1: ran into its floor 0 ms 3 times)"
    tr2 = StaircaseTrack(0, lv[:6], np.ones(6, bool), np.array([], np.int64), np.array([]),
                         False, "")
    assert flag_codes("; ".join(staircase_flags(tr2, cfg))) == ["unfinished"]


def test_the_demo_like_study_flags_every_fit_at_a_bound(twelve_report):
    thr = twelve_report.thresholds
    ml = thr[thr["method"] == "ml_weibull"]
    assert len(ml) == 36
    codes = [flag_codes(f) for f in ml["flags"]]
    at_slope = ml["slope"].to_numpy() >= 30 - 1e-9
    at_lapse = ml["lapse"].to_numpy() >= 0.06 - 1e-9
    at_top = ml["ci_high_ms"].to_numpy() >= 100 - 1e-6
    assert at_slope.any() and at_lapse.any() and at_top.any()  # the data have them
    for c, s, lam, top in zip(codes, at_slope, at_lapse, at_top, strict=True):
        assert ("slope_at_bound" in c) == s
        assert ("lapse_at_bound" in c) == lam
        if top:
            assert "ci_at_bound" in c
    poor = ml["deviance_p"].to_numpy() < 0.05
    assert [("poor_fit" in c) for c in codes] == list(poor)
    assert set().union(*codes) <= set(FLAGS)


# --------------------------------------------------------------------------- one rule
def test_the_degenerate_staircase_rule():
    none = staircase_threshold([], n_trials=12, last=8)
    assert math.isnan(none.threshold_ms) and not none.defined and none.flag == "no reversals"
    assert staircase_threshold_text(none.threshold_ms, none.flag) == "n/a (no reversals)"
    assert staircase_threshold_text(None) == "n/a"
    assert not staircase_threshold([], n_trials=0).defined
    one = staircase_threshold([12.0], n_trials=9, last=8)
    assert one.threshold_ms == 12.0 and math.isnan(one.sd_ms) and "1 of 8" in one.flag
    full = staircase_threshold([10.0, 14.0, 12.0], n_trials=30, last=2)
    assert (full.threshold_ms, full.flag) == (13.0, "")
    assert staircase_threshold_text(13.0) == "13.0 ms"


SHORT = """
[staircase]
step_sizes_ms = [8, 4]
n_reversals = 3
n_trials = 6

[[staircases]]
start_ms = 40
[[staircases]]
start_ms = 0

[trial]
interval_s = 0.1
isi_s = 0.05
cue = false

[session]
practice_trials = 1
"""


@pytest.fixture(scope="module")
def recorded(tmp_path_factory):
    """A real session (headless, with a simulated observer) whose second staircase, started
    at the floor, makes no reversal; and what ``latency-lab session`` printed."""
    root = tmp_path_factory.mktemp("rec")
    cfg = root / "short.toml"
    cfg.write_text(SHORT)
    data = root / "data"
    p = subprocess.run([sys.executable, "-m", "latency_lab", "session", "--participant",
                        "P01", "--display", "headless", "--observer",
                        "simulated:threshold=12,seed=4", "--config", str(cfg), "--data",
                        str(data)], capture_output=True, text=True, timeout=120)
    assert p.returncode == 0, p.stderr
    return data, p.stdout


@pytest.mark.subprocess
@pytest.mark.slow
def test_session_and_analyze_report_the_same_thresholds(recorded, tmp_path):
    data, out = recorded
    line = next(ln for ln in out.splitlines() if ln.startswith("session completed"))
    printed = line.split("(reversal averages): ", 1)[1]
    assert "0.0 ms" not in printed and "n/a (no reversals)" in printed
    r = subprocess.run([sys.executable, "-m", "latency_lab", "analyze", str(data), "--out",
                        str(tmp_path / "rep"), "--bootstrap", "20", "--no-figures",
                        "--no-bids"], capture_output=True, text=True, timeout=120)
    assert r.returncode == 0, r.stderr
    thr = pd.read_csv(tmp_path / "rep" / "thresholds.csv", dtype={"staircase": str},
                      keep_default_na=False)
    rev = thr[(thr["method"] == "reversals") & (thr["staircase"] != "all")]
    got = []
    for t, f in zip(rev["threshold_ms"], rev["flags"], strict=True):
        flag = f.split(" (", 1)[1].rstrip(")") if f.startswith("few_reversals") else ""
        got.append(staircase_threshold_text(None if t == "n/a" else float(t), flag))
    assert ", ".join(got) == printed


# --------------------------------------------------------------------------- group
def test_group_statistics_leave_out_flagged_estimates_and_say_so(twelve, twelve_report,
                                                                 tmp_path, capsys):
    thr = twelve_report.thresholds
    comb = thr[(thr["staircase"] == "all") & (thr["method"] == "ml_weibull")]
    flagged = comb[comb["flags"] != ""]
    assert len(flagged)  # the study has some
    row = twelve_report.group_row("ml_weibull")
    assert row["n"] == len(comb) - len(flagged) and row["n_excluded"] == len(flagged)
    clean = comb[comb["flags"] == ""]["threshold_ms"].to_numpy(float)
    assert row["mean_ms"] == pytest.approx(clean.mean())
    for p in flagged["participant"]:
        assert f"sub-{p}/ses-1 (flagged: " in row["excluded"]
    out = tmp_path / "rep"
    assert main(["analyze", str(twelve), "--out", str(out), "--bootstrap", "50",
                 "--no-figures", "--no-bids"]) == 0
    text = capsys.readouterr().out
    p0 = flagged["participant"].iloc[0]
    assert any(ln.startswith("excluded: ml_weibull:") and f"sub-{p0}/ses-1" in ln
               for ln in text.splitlines()), text
    for f in ("report.md", "report.html"):
        body = (out / f).read_text()
        assert "Exclusions" in body and f"sub-{p0}/ses-1 (flagged: " in body, f
    assert main(["analyze", str(twelve), "--out", str(out), "--bootstrap", "50",
                 "--no-figures", "--no-bids", "--include-flagged"]) == 0
    capsys.readouterr()
    summ = pd.read_csv(out / "summary.csv")
    assert (summ["n"] == 12).all() and (summ["n_excluded"] == 0).all()


def test_undefined_statistics_are_n_a_never_0(twelve, tmp_path, capsys):
    one = tmp_path / "one"
    one.mkdir()
    (twelve / "sub-S04").rename(one / "sub-S04")  # a clean participant
    try:
        assert main(["analyze", str(one), "--out", str(tmp_path / "rep"), "--bootstrap",
                     "50", "--include-flagged"]) == 0
    finally:
        (one / "sub-S04").rename(twelve / "sub-S04")
    text = capsys.readouterr().out
    rep = tmp_path / "rep"
    for f in ("report.md", "report.html"):
        body = (rep / f).read_text()
        assert "SD n/a ms across 1 participant" in body, f
        assert "SD 0.0" not in body and "1 participants" not in body
    assert "n/a" in next(ln for ln in text.splitlines() if ln.startswith("ml_weibull"))
    summ = pd.read_csv(rep / "summary.csv", keep_default_na=False)
    assert set(summ["sd_ms"]) == {"n/a"} and set(summ["ci_low_ms"]) == {"n/a"}
    lr = pd.read_csv(rep / "learning.csv", keep_default_na=False)
    assert set(lr["slope_ms_per_session"]) == {"n/a"}
    assert not (rep / "figures" / "learning.png").exists()  # one session: no learning plot
    assert not (rep / "figures" / "paired.png").exists()  # nor one between sessions
    assert (rep / "figures" / "thresholds.png").exists()
    df = pd.DataFrame({"participant": ["A", "B"], "session": [1, 1], "staircase": "all",
                       "method": "m", "threshold_ms": [10.0, 12.0], "flags": ["x (y)", ""]})
    assert group_summary(df).iloc[0]["n"] == 1
    assert group_summary(df, include_flagged=True).iloc[0]["n"] == 2
    assert learning(df).iloc[0]["slope_ms_per_session"] is None


# --------------------------------------------------------------------------- exclusions
def test_exclusions_on_the_command_line_and_in_files(twelve, twelve_report, tmp_path,
                                                     capsys):
    out = tmp_path / "rep"
    toml = tmp_path / "excl.toml"
    toml.write_text('[[exclude]]\nparticipant = "S02"\nreason = "fell asleep"\n\n'
                    '[[exclude]]\nparticipant = "S05"\nsession = 1\n'
                    'reason = "the headset slipped"\n')
    assert main(["analyze", str(twelve), "--out", str(out), "--bootstrap", "50",
                 "--no-figures", "--no-bids", "--include-flagged", "--exclude", "S01,S03",
                 "--exclude-sessions", "sub-S04/ses-1", "--exclusions", str(toml)]) == 0
    text = capsys.readouterr().out
    summ = pd.read_csv(out / "summary.csv")
    assert (summ["n"] == 7).all() and (summ["n_excluded"] == 5).all()
    md = (out / "report.md").read_text()
    assert "sub-S02 (every session): excluded, fell asleep" in md
    assert "sub-S05/ses-1: excluded, the headset slipped" in md
    assert "sub-S04/ses-1: excluded, no reason given [--exclude-sessions]" in md
    assert "fell asleep" in (out / "report.html").read_text() and "fell asleep" in text
    thr = pd.read_csv(out / "thresholds.csv", dtype={"staircase": str})
    allr = thr[thr["staircase"] == "all"].set_index(["participant", "method"])
    assert allr.loc[("S02", "reversals"), "excluded"] == "excluded: sub-S02 (fell asleep)"
    js = json.loads((out / "summary.json").read_text())
    assert {e["participant"] for e in js["exclusions"]["entries"]} == {
        "S01", "S02", "S03", "S04", "S05"}
    csvf = tmp_path / "excl.csv"
    csvf.write_text("participant,session,reason\nS06,,left early\n")
    assert [(e.participant, e.session, e.reason) for e in load_exclusions(csvf)] == [
        ("S06", None, "left early")]
    # --exclude-flags: only these flags leave an estimate out
    comb = twelve_report.thresholds
    comb = comb[(comb["staircase"] == "all") & (comb["method"] == "ml_weibull")]
    slope = sum("slope_at_bound" in f for f in comb["flags"])
    assert main(["analyze", str(twelve), "--out", str(out), "--bootstrap", "50",
                 "--no-figures", "--no-bids", "--exclude-flags", "slope_at_bound"]) == 0
    capsys.readouterr()
    summ = pd.read_csv(out / "summary.csv").set_index("method")
    assert summ.loc["ml_weibull", "n_excluded"] == slope
    ex = Exclusions((Exclusion("S01"),), ("poor_fit",))
    assert ex.why("S01", 1, "", 1.0).startswith("excluded: sub-S01")
    assert ex.why("S02", 1, "slope_at_bound (x)", 1.0) == ""
    assert ex.why("S02", 1, "poor_fit (x)", 1.0) == "flagged: poor_fit"


def test_bad_exclusions_are_one_line_and_write_nothing(twelve, tmp_path, capsys):
    out = tmp_path / "rep"
    bad = tmp_path / "excl.toml"
    bad.write_text('[[exclude]]\nparticipant = "P99"\nreason = "x"\n')

    def refused(args, *needles):
        assert main(["analyze", str(twelve), "--out", str(out), "--no-figures",
                     "--bootstrap", "20", *args]) == 2
        err = [ln for ln in capsys.readouterr().err.splitlines() if ln.strip()]
        assert len(err) == 1 and "Traceback" not in err[0], err
        for n in needles:
            assert n in err[0], err[0]
        assert not out.exists() and [p.name for p in tmp_path.iterdir()] == [bad.name]

    refused(["--exclusions", str(bad)], str(bad), "[[exclude]] 1", "'P99'", "S01")
    refused(["--exclude", "P98"], "--exclude", "'P98'")
    refused(["--exclude-sessions", "sub-S01/ses-4"], "sub-S01/ses-4", "sessions 1")
    refused(["--exclude-sessions", "S01-2"], "--exclude-sessions 'S01-2'")
    refused(["--exclude-flags", "wobbly"], "--exclude-flags 'wobbly'", "slope_at_bound")
    bad.write_text('[[exclude]]\nparticipant = "S01"\nwhy = "x"\n')
    refused(["--exclusions", str(bad)], str(bad), "unknown key 'why'")
    bad.write_text("who,reason\nS01,x\n")
    bad = bad.rename(tmp_path / "excl.csv")
    refused(["--exclusions", str(bad)], str(bad), "participant")


# --------------------------------------------------------------------------- BIDS
def _validator() -> Path:
    exe = Path(sys.executable).parent / "bids-validator-deno"
    if not exe.exists():
        found = shutil.which("bids-validator-deno")
        if found is None:
            pytest.skip("bids-validator-deno is not installed (the dev extra has it)")
        exe = Path(found)
    return exe


def _bids_errors(root: Path) -> list[str]:
    """The real BIDS validator's errors on ``root`` (warnings are allowed)."""
    p = subprocess.run([str(_validator()), str(root), "--format", "json", "--max-rows", "-1"],
                       capture_output=True, text=True, timeout=120)
    issues = json.loads(p.stdout)["issues"]["issues"]
    errors = [f"{i.get('code')} {i.get('location')}" for i in issues
              if i.get("severity") == "error"]
    assert (p.returncode == 0) == (not errors), (p.returncode, errors, p.stderr[-500:])
    return errors


def _no_empty_cells(root: Path) -> None:
    for t in [*root.rglob("*_beh.tsv"), root / "participants.tsv"]:
        for ln in t.read_text().splitlines():
            assert "" not in ln.split("\t"), (t, ln)


def test_the_demo_like_export_is_valid_bids(twelve, tmp_path):
    analyze(twelve, tmp_path / "rep", FAST, figures=False)
    root = tmp_path / "rep" / "bids"
    assert sorted(p.name for p in root.iterdir() if p.is_file()) == [
        "README", "dataset_description.json", "participants.json", "participants.tsv"]
    assert not list((tmp_path / "rep").glob("sub-*"))  # not the report's own folder
    assert _bids_errors(root) == []
    _no_empty_cells(root)
    tsv = next(root.rglob("*_beh.tsv"))
    head = tsv.read_text().splitlines()[0].split("\t")
    assert not {"trace_interval1", "trace_interval2"} & set(head)  # no traces recorded
    assert "n/a" in tsv.read_text()  # rt_ms: not measured by a simulated observer
    side = json.loads(tsv.with_suffix(".json").read_text())
    assert "trace_interval1" not in side and side["latency_ms"]["Units"] == "ms"
    assert "No session recorded per-interval tracker traces" in (root / "README").read_text()
    # a deliberately broken export fails
    broken = tmp_path / "broken"
    shutil.copytree(root, broken)
    (broken / "notes.txt").write_text("not BIDS")
    assert any(e.startswith("NOT_INCLUDED /notes.txt") for e in _bids_errors(broken))
    (broken / "notes.txt").unlink()
    (broken / "dataset_description.json").unlink()
    assert _bids_errors(broken)


@pytest.mark.subprocess
@pytest.mark.slow
def test_a_real_sessions_export_is_valid_bids_with_its_traces(recorded, tmp_path):
    data, _ = recorded
    analyze(data, tmp_path / "rep", AnalysisOptions(n_boot=20), figures=False)
    root = tmp_path / "rep" / "bids"
    assert _bids_errors(root) == []
    _no_empty_cells(root)
    tsv = root / "sub-P01" / "ses-1" / "beh" / "sub-P01_ses-1_task-latency_beh.tsv"
    df = pd.read_csv(tsv, sep="\t", keep_default_na=False)
    paths = [p for c in ("trace_interval1", "trace_interval2") for p in df[c] if p != "n/a"]
    assert len(paths) == 2 * len(df)  # every interval's trace, none dangling
    for p in paths:
        assert p.startswith("sourcedata/sub-P01/ses-1/traces/") and (root / p).is_file()
    src = data / "sub-P01" / "ses-1" / df["trace_interval1"].iloc[0].split("ses-1/", 1)[1]
    assert (root / df["trace_interval1"].iloc[0]).read_bytes() == src.read_bytes()


def test_a_bids_export_into_a_non_empty_folder_is_refused(twelve, tmp_path, capsys):
    from analysis.bids import export_bids

    mine = tmp_path / "mine"
    mine.mkdir()
    (mine / "thesis.tex").write_text("precious")
    with pytest.raises(ValueError, match="needs a new or empty folder"):
        export_bids(load_data(twelve), mine)
    assert [p.name for p in mine.iterdir()] == ["thesis.tex"]
    args = ["analyze", str(twelve), "--out", str(tmp_path / "rep"), "--bootstrap", "20",
            "--no-figures", "--bids-out", str(mine)]
    assert main(args) == 2
    err = [ln for ln in capsys.readouterr().err.splitlines() if ln.strip()]
    assert len(err) == 1 and str(mine) in err[0] and "--force" in err[0], err
    assert [p.name for p in mine.iterdir()] == ["thesis.tex"]
    assert not (tmp_path / "rep").exists()
    assert main([*args, "--force"]) == 0
    capsys.readouterr()
    assert (mine / ".bidsignore").read_text() == "latency-lab-output.json\n"
    assert not (tmp_path / "rep" / "bids").exists()
    assert _bids_errors(mine) == []
    aside = [p for p in tmp_path.iterdir() if p.name.startswith("mine.replaced-")]
    assert len(aside) == 1 and (aside[0] / "thesis.tex").read_text() == "precious"
    assert main(args) == 0  # its own earlier export is replaced without --force
    capsys.readouterr()
    assert main(["analyze", str(twelve), "--out", str(tmp_path / "rep"), "--bootstrap", "20",
                 "--no-figures", "--bids-out", str(tmp_path / "rep" / "b")]) == 2
    assert "replaced whole" in capsys.readouterr().err


def test_the_study_config_can_name_the_reference(twelve, tmp_path):
    d = tmp_path / "data"
    shutil.copytree(twelve / "sub-S01", d / "sub-S01")
    h = d / "sub-S01" / "ses-1" / "session.json"
    hd = json.loads(h.read_text())
    hd["config"]["analysis"] = {"reference_ms": [15.0, 3.1, 12]}
    h.write_text(json.dumps(hd))
    res = analyze(d, tmp_path / "rep", AnalysisOptions(n_boot=20), figures=False, bids=False)
    assert res.reference == {"mean_ms": 15.0, "sd_ms": 3.1, "n": 12}
    assert "Reference: 15.0 ms, SD 3.1 ms across 12 participants." in (
        tmp_path / "rep" / "report.md").read_text()
    hd["config"]["analysis"] = {"reference_ms": [15.0]}
    h.write_text(json.dumps(hd))
    with pytest.raises(ValueError, match=r"session.json: .*analysis.reference_ms must be"):
        analyze(d, tmp_path / "rep2", AnalysisOptions(n_boot=20), figures=False, bids=False)


def test_the_study_config_names_the_reference_that_the_report_shows(tmp_path):
    """[analysis] reference_ms in the study TOML reaches session.json's config and from
    there the report; without it no reference is shown; a bad one is a one-line error."""
    from protocols import ConfigError, StudyConfig, load_study

    cfg = tmp_path / "study.toml"
    cfg.write_text("[analysis]\nreference_ms = [15.0, 3.1, 12]\n")
    study = load_study(cfg)
    assert study.reference_ms == (15.0, 3.1, 12.0)
    d = study.to_dict()
    assert d["analysis"] == {"reference_ms": [15.0, 3.1, 12.0]}
    assert StudyConfig.from_dict(d) == study
    assert "analysis" not in StudyConfig().to_dict()  # the default design's dict unchanged
    for bad in ("[15.0]", "[15.0, -1]", "[15.0, 3.1, 0.5]", '["a", 1]', "[15.0, nan]"):
        cfg.write_text(f"[analysis]\nreference_ms = {bad}\n")
        with pytest.raises(ConfigError, match=r"study.toml: analysis.reference_ms must be"):
            load_study(cfg)
