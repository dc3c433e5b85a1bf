"""analysis: loading and checking data directories, estimates, group statistics, reports."""

from __future__ import annotations

import base64
import hashlib
import json
import math
import re
import shutil
import zlib
from pathlib import Path

import numpy as np
import pandas as pd
import pytest
from scipy import stats

from analysis import (
    THRESHOLD_COLUMNS,
    AnalysisOptions,
    DataError,
    analyze,
    group_summary,
    learning,
    load_data,
    session_thresholds,
    target_p,
)
from analysis.bids import bids_label
from analysis.validate import ci_coverage
from protocols import (
    NullPresenter,
    ScriptedObserver,
    SessionRunner,
    StudyConfig,
    TrialLogError,
    draw_participants,
    read_trial_log,
    reversal_threshold,
    simulate_study,
)
from protocols.config import SessionConfig

FAST = AnalysisOptions(n_boot=100)


@pytest.fixture(scope="module")
def study_dir(tmp_path_factory):
    """Four simulated participants, two sessions each, thresholds falling 2 ms per session."""
    d = tmp_path_factory.mktemp("study")
    people = draw_participants(4, seed=3)
    res = simulate_study(d, participants=people, sessions=2, learning_ms_per_session=2.0,
                         seed=3)
    return d, res


def _tree_digest(root: Path) -> dict[str, str]:
    return {str(p.relative_to(root)): hashlib.sha256(p.read_bytes()).hexdigest()
            for p in sorted(root.rglob("*")) if p.is_file()}


def _rewrite_log(folder: Path, edit) -> None:
    """Apply ``edit(header_cells, rows_cells)`` to trials.csv and recompute every CRC."""
    p = folder / "trials.csv"
    lines = p.read_text().splitlines()
    head = lines[0].split(",")
    rows = [ln.split(",")[:-1] for ln in lines[1:]]
    head, rows = edit(head, rows)
    out = [",".join(head)]
    for r in rows:
        body = ",".join(r)
        out.append(f"{body},{zlib.crc32(body.encode()):08x}")
    p.write_text("\n".join(out) + "\n")


def _copy(src: Path, dst: Path) -> Path:
    shutil.copytree(src, dst)
    return dst


# --------------------------------------------------------------------------- loading
def test_load_replays_every_staircase_exactly(study_dir):
    d, results = study_dir
    data = load_data(d)
    assert len(data.sessions) == 8
    assert data.participants == ["S01", "S02", "S03", "S04"]
    assert data.truth is not None and len(data.truth["truth"]) == 8
    for sd, res in zip(data.sessions, results, strict=True):
        assert sd.status == "completed"
        assert len(sd.trials) == res.n_trials
        study = sd.study
        for tr, th in zip(sd.tracks, res.thresholds_ms, strict=True):
            est = reversal_threshold(tr.reversal_levels_ms, last=study.reversals_used)
            assert est.threshold_ms == pytest.approx(th, abs=1e-12)
            rows = sd.main[sd.main["staircase"] == tr.index]
            assert np.array_equal(tr.levels_ms, rows["latency_ms"].to_numpy())
            # the replayed reversals are the logged ones
            logged = rows[rows["reversal"]]["staircase_trial"].to_numpy()
            assert np.array_equal(tr.reversal_trials, logged)
            assert tr.finished


def test_missing_and_empty_directories_say_so(tmp_path):
    with pytest.raises(DataError, match="no such data directory"):
        load_data(tmp_path / "nope")
    (tmp_path / "sub-X" / "notasession").mkdir(parents=True)
    with pytest.raises(DataError, match=r"no sessions found \(expected sub-<participant>"):
        load_data(tmp_path)


def test_missing_and_unknown_columns_are_named(study_dir, tmp_path):
    d, _ = study_dir
    bad = _copy(d, tmp_path / "d")
    ses = bad / "sub-S01" / "ses-1"

    def drop(head, rows):
        i = head.index("rt_ms")
        j = head.index("swim_latency_px")
        keep = [k for k in range(len(head)) if k not in (i, j)]
        head = [head[k] for k in keep] + ["mood"]
        return head, [[r[k] for k in keep if k < len(r)] + ["ok"] for r in rows]

    _rewrite_log(ses, drop)
    with pytest.raises(TrialLogError, match=r"trials.csv:1: .*missing columns rt_ms, "
                                            r"swim_latency_px; unknown column mood"):
        load_data(bad)


def test_times_in_other_units_are_converted_never_mixed(study_dir, tmp_path):
    d, _ = study_dir
    conv = _copy(d, tmp_path / "d")
    ses = conv / "sub-S02" / "ses-1"
    before = read_trial_log(ses).rows

    def to_seconds(head, rows):
        i = head.index("latency_ms")
        head[i] = "latency_s"
        for r in rows:
            r[i] = repr(float(r[i]) / 1000)
        return head, rows

    _rewrite_log(ses, to_seconds)
    with pytest.raises(TrialLogError, match=r"latency_s -> latency_ms .*convert_units=True"):
        read_trial_log(ses)  # the session runner's reader refuses: it would append ms rows
    data = load_data(conv)
    sd = next(s for s in data.sessions if s.participant == "S02" and s.session == 1)
    assert np.allclose(sd.trials["latency_ms"], [r["latency_ms"] for r in before], atol=1e-9)
    assert any("converted latency_s -> latency_ms" in n for n in data.notes)
    ref = load_data(d)
    a = session_thresholds(sd, FAST)[0]
    b = session_thresholds(next(s for s in ref.sessions if s.participant == "S02"
                                and s.session == 1), FAST)[0]
    assert [r["threshold_ms"] for r in a] == pytest.approx([r["threshold_ms"] for r in b])


def test_logs_of_different_schema_versions_are_refused_by_name(study_dir, tmp_path):
    d, _ = study_dir
    mixed = _copy(d, tmp_path / "d")
    h = mixed / "sub-S03" / "ses-2" / "session.json"
    hd = json.loads(h.read_text())
    hd["version"] = 2
    h.write_text(json.dumps(hd))
    with pytest.raises(DataError, match=r"different log schema versions.*version 1 .*"
                                        r"version 2 \(.*sub-S03/ses-2\)"):
        load_data(mixed)


def test_a_header_for_another_folder_and_a_foreign_log_are_refused(study_dir, tmp_path):
    d, _ = study_dir
    bad = _copy(d, tmp_path / "d")
    (bad / "sub-S01" / "ses-2").rename(bad / "sub-S01" / "ses-7")
    with pytest.raises(DataError, match=r"header is for participant 'S01' session 2, but the "
                                        r"folder is sub-S01/ses-7"):
        load_data(bad)
    bad2 = _copy(d, tmp_path / "d2")
    ses = bad2 / "sub-S04" / "ses-1"

    def shift(head, rows):
        i = head.index("latency_ms")
        k = head.index("staircase")
        j = head.index("staircase_trial")
        for r in rows:
            if r[k] == "0" and r[j] == "5":
                r[i] = repr(float(r[i]) + 2.0)
        return head, rows

    _rewrite_log(ses, shift)
    with pytest.raises(DataError, match=r"staircase 0 trial 5 was logged at .* the log does "
                                        r"not belong to this config"):
        load_data(bad2)


def test_a_corrupt_row_names_its_line(study_dir, tmp_path):
    d, _ = study_dir
    bad = _copy(d, tmp_path / "d")
    p = bad / "sub-S01" / "ses-1" / "trials.csv"
    lines = p.read_text().splitlines()
    lines[9] = lines[9].replace(",main,", ",mian,", 1)
    p.write_text("\n".join(lines) + "\n")
    with pytest.raises(TrialLogError, match=r"trials.csv:10: .*CRC"):
        load_data(bad)


# --------------------------------------------------------------------------- estimates
def test_target_p_follows_the_rule():
    assert target_p(StudyConfig()) == pytest.approx(2 ** -0.5, abs=1e-15)
    cfg = StudyConfig.from_dict({**StudyConfig().to_dict()})
    three = [dict(c, n_down=3) for c in cfg.to_dict()["staircases"]]
    assert target_p(StudyConfig.from_dict({**cfg.to_dict(), "staircases": three})) == \
        pytest.approx(0.5 ** (1 / 3))


def test_session_thresholds_rows(study_dir):
    d, results = study_dir
    data = load_data(d)
    sd = data.sessions[0]
    rows, fits = session_thresholds(sd, FAST, true_threshold_ms=15.0)
    kinds = {(r["staircase"], r["method"]) for r in rows}
    assert kinds == {("0", "reversals"), ("1", "reversals"), ("all", "reversals"),
                     ("all", "ml_weibull"), ("0", "ml_weibull"), ("1", "ml_weibull")}
    rev = {r["staircase"]: r for r in rows if r["method"] == "reversals"}
    assert rev["all"]["threshold_ms"] == pytest.approx(np.mean(results[0].thresholds_ms))
    assert rev["0"]["n_reversals"] == 10 and rev["0"]["ci_low_ms"] is None
    ml = next(r for r in rows if r["method"] == "ml_weibull" and r["staircase"] == "all")
    assert ml["threshold_ms"] == pytest.approx(fits["all"].threshold())
    assert 0 <= ml["ci_low_ms"] <= ml["threshold_ms"] <= ml["ci_high_ms"] <= 100
    assert ml["n_trials"] == len(sd.main)
    assert ml["p_threshold"] == pytest.approx(2 ** -0.5)
    assert all(r["true_threshold_ms"] == 15.0 for r in rows)
    # skipping reversals and averaging fewer change the reversal estimate as specified
    r2, _ = session_thresholds(sd, AnalysisOptions(n_boot=50, reversals=4, skip=2,
                                                   per_staircase_fits=False))
    t0 = sd.tracks[0].reversal_levels_ms[2:][-4:].mean()
    assert next(r for r in r2 if r["staircase"] == "0")["threshold_ms"] == pytest.approx(t0)
    assert {r["staircase"] for r in r2 if r["method"] == "ml_weibull"} == {"all"}


def test_degenerate_sessions_are_flagged_not_fatal(tmp_path):
    study = StudyConfig(session=SessionConfig(practice_trials=2))
    r = SessionRunner(study, participant="ALL", session=1, data_dir=tmp_path,
                      observer=ScriptedObserver([True] * 400), presenter=NullPresenter(),
                      seed=1).run()
    assert r.status == "completed"
    r2 = SessionRunner(study, participant="ABORT", session=1, data_dir=tmp_path,
                       observer=ScriptedObserver([True] * 2), presenter=NullPresenter(),
                       seed=1).run()
    assert r2.status == "aborted"
    data = load_data(tmp_path)
    rows = {s.participant: session_thresholds(s, FAST)[0] for s in data.sessions}
    allc = next(x for x in rows["ALL"] if x["method"] == "ml_weibull" and x["staircase"] == "all")
    assert "all correct" in allc["flags"]
    assert math.isfinite(allc["threshold_ms"]) and allc["threshold_ms"] <= 1.0
    for x in rows["ABORT"]:
        # a staircase without reversals has no reversal threshold (n/a), never 0
        if x["method"] == "reversals":
            assert x["threshold_ms"] is None, x
            assert "few_reversals" in x["flags"] or "no_trials" in x["flags"], x
        else:
            assert math.isfinite(x["threshold_ms"])
        assert x["flags"], x
    assert any("aborted" in n for n in data.notes)
    res = analyze(tmp_path, tmp_path / "report", FAST)
    assert (res.out_dir / "report.html").exists()


# --------------------------------------------------------------------------- group
def _thr(rows):
    return pd.DataFrame(rows, columns=["participant", "session", "staircase", "method",
                                       "threshold_ms"])


def test_group_summary_matches_the_t_interval():
    rng = np.random.default_rng(0)
    v = rng.normal(15, 3, 12)
    df = _thr([(f"P{i}", 1, "all", "m", t) for i, t in enumerate(v)]
              + [(f"P{i}", 1, "0", "m", 99.0) for i in range(12)])
    s = group_summary(df, level=0.95).iloc[0]
    assert s["n"] == 12 and s["session"] == "1"
    assert s["mean_ms"] == pytest.approx(v.mean())
    assert s["sd_ms"] == pytest.approx(v.std(ddof=1))
    lo, hi = stats.t.interval(0.95, 11, loc=v.mean(), scale=stats.sem(v))
    assert (s["ci_low_ms"], s["ci_high_ms"]) == pytest.approx((lo, hi))
    one = group_summary(_thr([("P", 1, "all", "m", 12.0)])).iloc[0]
    assert one["sd_ms"] is None and "one participant" in one["flags"]  # n/a, never 0


def test_learning_slope_is_the_within_participant_slope():
    rng = np.random.default_rng(1)
    rows = []
    for i in range(10):
        base = rng.normal(15, 4)
        for s in (1, 2, 3, 4):
            rows.append((f"P{i}", s, "all", "m", base - 0.8 * s + rng.normal(0, 0.5)))
    df = _thr(rows)
    lr = learning(df).iloc[0]
    # the same model by least squares with one dummy per participant
    x = np.zeros((40, 11))
    y = np.array([r[4] for r in rows])
    for k, r in enumerate(rows):
        x[k, int(r[0][1:])] = 1.0
        x[k, 10] = r[1]
    beta, res, *_ = np.linalg.lstsq(x, y, rcond=None)
    se = math.sqrt(res[0] / (40 - 11) / ((x[:, 10] - x[:, 10].mean()) ** 2).sum())
    assert lr["slope_ms_per_session"] == pytest.approx(beta[10])
    assert -0.8 - 0.3 < lr["slope_ms_per_session"] < -0.8 + 0.3
    assert lr["ci_low"] < -0.8 < lr["ci_high"]
    assert lr["ci_high"] - lr["slope_ms_per_session"] == pytest.approx(
        stats.t.ppf(0.975, 29) * se, rel=1e-6)
    one = learning(_thr([("P", 1, "all", "m", 1.0), ("Q", 1, "all", "m", 2.0)])).iloc[0]
    assert "one session" in one["flags"] and one["slope_ms_per_session"] is None


# --------------------------------------------------------------------------- report
def test_analyze_writes_the_whole_report_and_leaves_the_data_alone(study_dir, tmp_path):
    d, _ = study_dir
    before = _tree_digest(d)
    out = tmp_path / "report"
    res = analyze(d, out, AnalysisOptions(n_boot=200))
    assert _tree_digest(d) == before
    thr = pd.read_csv(out / "thresholds.csv", dtype={"staircase": str})
    assert list(thr.columns[:8]) == ["participant", "session", "staircase", "method",
                                     "threshold_ms", "ci_low_ms", "ci_high_ms", "flags"]
    assert list(thr.columns) == list(THRESHOLD_COLUMNS)
    assert len(thr) == 8 * 6
    assert np.isfinite(thr["threshold_ms"]).all()
    summ = pd.read_csv(out / "summary.csv", dtype={"session": str})
    assert set(summ["session"]) == {"1", "2", "all"}
    assert set(summ["method"]) == {"reversals", "ml_weibull"}
    lr = pd.read_csv(out / "learning.csv")
    assert set(lr["method"]) == {"reversals", "ml_weibull"}
    js = json.loads((out / "summary.json").read_text())
    assert js["sessions"] == 8 and js["paper"] is None  # no reference unless asked
    assert "ml_weibull" in js["truth"]
    figs = sorted(p.name for p in (out / "figures").glob("*.png"))
    assert figs == sorted([f"staircases_sub-S0{i}.png" for i in range(1, 5)]
                          + [f"psychometric_sub-S0{i}.png" for i in range(1, 5)]
                          + ["thresholds.png", "paired.png", "learning.png"])
    for f in figs:
        assert (out / "figures" / f).read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
        assert (out / "figures" / f).with_suffix(".svg").is_file()
    html = (out / "report.html").read_text()
    imgs = re.findall(r"src='([^']*)'", html)
    assert len(imgs) == len(figs)
    assert all(s.startswith("data:image/png;base64,") for s in imgs)
    assert base64.b64decode(imgs[0].split(",", 1)[1])[:4] == b"\x89PNG"
    assert "Reference" not in html and "paper" not in html.lower()
    md = (out / "report.md").read_text()
    assert "figures/thresholds.png" in md and "## Learning across sessions" in md
    assert res.group_row()["n"] == 4


def test_bids_export_has_tsv_and_sidecars_with_units(study_dir, tmp_path):
    d, _ = study_dir
    out = tmp_path / "r" / "bids"
    analyze(d, tmp_path / "r", AnalysisOptions(n_boot=20), figures=False)
    assert not list((tmp_path / "r").glob("sub-*"))  # the export has its own root
    desc = json.loads((out / "dataset_description.json").read_text())
    assert desc["BIDSVersion"].startswith("1.") and desc["Name"]
    tsvs = sorted(out.glob("sub-*/ses-*/beh/*_beh.tsv"))
    assert len(tsvs) == 8
    t = tsvs[0]
    assert t.name == "sub-S01_ses-1_task-latency_beh.tsv"
    df = pd.read_csv(t, sep="\t", na_values="n/a", keep_default_na=False)
    assert df["onset"].iloc[0] == 0.0 and (df["onset"].diff().dropna() >= 0).all()
    src = load_data(d).sessions[0].trials
    assert np.array_equal(df["latency_ms"].to_numpy(), src["latency_ms"].to_numpy())
    assert df["rt_ms"].isna().all()  # not measured by the simulated observer: n/a
    side = json.loads(t.with_suffix(".json").read_text())
    assert side["TaskName"] == "latency"
    assert side["latency_ms"]["Units"] == "ms" and side["onset"]["Units"] == "s"
    assert side["correct"]["Levels"]["1"].startswith("the response named")
    assert set(df.columns) - {"onset"} <= set(side)
    parts = pd.read_csv(out / "participants.tsv", sep="\t")
    assert list(parts["participant_id"]) == [f"sub-S0{i}" for i in range(1, 5)]
    assert bids_label("P-0_1") == "P01"


def test_report_directory_must_differ_from_the_data(study_dir):
    d, _ = study_dir
    with pytest.raises(DataError, match="must not be the data directory"):
        analyze(d, d, FAST)


@pytest.mark.parametrize(("kw", "field"), [
    ({"reversals": 0}, "reversals"), ({"skip": -1}, "skip"), ({"function": "probit"},
                                                              "function"),
    ({"lapse": (0.1, 0.0)}, "lapse"), ({"n_boot": 3}, "n_boot"), ({"ci_level": 1.0},
                                                                   "ci_level"),
    ({"ci_kind": "bca"}, "ci_kind"), ({"p_threshold": 0.3}, "p_threshold"),
])
def test_bad_options_name_the_field(kw, field):
    with pytest.raises(ValueError, match=f"analysis option {field}"):
        AnalysisOptions(**kw)


@pytest.mark.slow
def test_the_default_95_interval_covers_the_true_threshold_92_to_98_percent():
    """Over 500 simulated sessions of the default design (the issue's coverage goal)."""
    # The non-parametric interval is not asserted on: leave out its 1000 refits per dataset.
    r = ci_coverage(500, seed=11, kinds=("expanded", "parametric"))
    assert 0.92 <= r["coverage_expanded"] <= 0.98, r
    assert abs(r["bias_ms"]) < 0.5
    # the plain percentile interval is the one that falls short: the reason for the default
    assert r["coverage_parametric"] < r["coverage_expanded"]
