"""Issue 13 part 3: frame timing per interval in trials.csv, the baseline and its spread in
session.json, render-budget warnings, flagged and repeated trials, and the baseline in
``analyze`` (``--total-latency``). Old logs, written before the columns, stay readable."""

from __future__ import annotations

import json
import subprocess
import sys
import zlib
from pathlib import Path

import numpy as np
import pandas as pd
import pytest
from helpers import short_study

from analysis import AnalysisOptions, analyze, load_data
from latency_lab.live import baseline_spread
from protocols import (
    ConfigError,
    IntervalResult,
    NullPresenter,
    ScriptedObserver,
    SessionRunner,
    StudyConfig,
    read_header,
    read_trial_log,
)
from protocols.config import SessionConfig, study_from_mapping
from protocols.schema import ADDED_COLUMNS, COLUMN_NAMES, TRIAL_COLUMNS
from protocols.session import MAX_DROPPED_REPEATS

SHORT = dict(
    staircase={"step_sizes_ms": [8, 4], "n_reversals": 3, "n_trials": 6},
    staircases=[{"start_ms": 40}, {"start_ms": 0}],
    trial={"interval_s": 0.3, "isi_s": 0.1, "cue": False},
    session={"practice_trials": 1},
)


def _study(**session) -> StudyConfig:
    return study_from_mapping({**SHORT, "session": {**SHORT["session"], **session}})


class TimedPresenter(NullPresenter):
    """Reports frame timing; ``missed(info)`` gives the interval's missed frames."""

    def __init__(self, missed=lambda info: 0, render_ms: float = 5.0):
        super().__init__(baseline_ms=2.0)
        self.display_info.update(refresh_hz=60.0)
        self.missed = missed
        self.render_ms = render_ms
        self.calls: list[tuple[int, int]] = []

    def present_interval(self, info):
        self.calls.append((info.trial, info.interval))
        return IntervalResult(info.latency_ms, info.latency_ms + 2.0, 0.5, None,
                              frames_presented=18, frames_missed=self.missed(info),
                              present_lag_median_ms=1.25, present_lag_p95_ms=2.5,
                              present_mode="vsync", render_median_ms=self.render_ms)


def _run(tmp_path, study, presenter, responses, **kw):
    r = SessionRunner(study, participant="P1", session=1, data_dir=tmp_path,
                      observer=ScriptedObserver(responses), presenter=presenter, seed=5, **kw)
    return r, r.run()


def test_the_schema_has_the_per_interval_columns_with_units_before_the_crc():
    for i in (1, 2):
        for c in (f"frames_presented_interval{i}", f"frames_missed_interval{i}",
                  f"present_lag_median_ms_interval{i}", f"present_lag_p95_ms_interval{i}",
                  f"present_mode_interval{i}"):
            assert c in COLUMN_NAMES and c in ADDED_COLUMNS
    assert {"flags", "repeats"} <= ADDED_COLUMNS
    assert COLUMN_NAMES[-1] == "crc32" and "crc32" not in ADDED_COLUMNS
    assert COLUMN_NAMES.index("trace_interval2") < COLUMN_NAMES.index(
        "frames_presented_interval1")


def test_frame_timing_reaches_the_log_and_flags_without_repeating(tmp_path):
    # interval 2 of trial 3 drops 5 frames (> 3): flagged, not repeated (the default)
    pres = TimedPresenter(missed=lambda info: 5 if (info.trial, info.interval) == (3, 2) else 1)
    warned: list[str] = []
    runner, res = _run(tmp_path, _study(), pres, [True] * 200, warn=warned.append)
    rows = read_trial_log(res.folder).rows
    r = rows[0]
    assert r["frames_presented_interval1"] == 18 and r["frames_missed_interval2"] == 1
    assert r["present_lag_median_ms_interval1"] == 1.25
    assert r["present_lag_p95_ms_interval2"] == 2.5
    assert r["present_mode_interval1"] == "vsync" and r["flags"] == "" and r["repeats"] == 0
    assert rows[2]["flags"] == "dropped_frames:interval2" and rows[2]["repeats"] == 0
    assert sum(1 for x in rows if x["flags"]) == 1
    assert len(pres.calls) == 2 * len(rows)  # nothing presented again
    assert len(warned) == 1 and warned == runner.warnings
    assert warned[0].startswith("trial 3 interval 2: render budget exceeded: 5 of 18 frames")
    assert "max_dropped_frames = 3" in warned[0]


def test_repeat_dropped_presents_the_trial_again_and_the_staircase_ignores_it(tmp_path):
    bad = {(2, 1): 1, (4, 2): 2}  # trial -> how many presentations of it drop frames
    seen: dict[int, int] = {}

    def missed(info):
        if info.interval == 1:
            seen[info.trial] = seen.get(info.trial, 0) + 1
        return 9 if seen[info.trial] <= bad.get((info.trial, info.interval), 0) else 0

    resp = [True, False, True, True, False, True] * 30
    pres = TimedPresenter(missed=missed)
    _, res = _run(tmp_path / "a", _study(repeat_dropped=True), pres, resp)
    rows = read_trial_log(res.folder).rows
    assert [r["repeats"] for r in rows[:5]] == [0, 1, 0, 2, 0]
    assert all(r["flags"] == "" for r in rows)
    assert len(pres.calls) == 2 * len(rows) + 2 * 3
    # the same responses without any drop give the same staircase levels, trial for trial
    _, ref = _run(tmp_path / "b", _study(repeat_dropped=True), TimedPresenter(), resp)
    keys = ("staircase", "staircase_trial", "level_index", "latency_ms", "correct",
            "next_latency_ms")
    assert ([tuple(r[k] for k in keys) for r in rows]
            == [tuple(r[k] for k in keys) for r in read_trial_log(ref.folder).rows])


def test_a_trial_that_keeps_dropping_is_logged_flagged_after_the_last_repeat(tmp_path):
    pres = TimedPresenter(missed=lambda info: 7 if info.trial == 1 else 0)
    _, res = _run(tmp_path, _study(repeat_dropped=True), pres, [True] * 200)
    first = read_trial_log(res.folder).rows[0]
    assert first["repeats"] == MAX_DROPPED_REPEATS
    assert first["flags"] == "dropped_frames:interval1;dropped_frames:interval2"


def test_a_median_render_time_above_the_refresh_period_warns(tmp_path):
    warned: list[str] = []
    _run(tmp_path, _study(), TimedPresenter(render_ms=26.5), [True] * 200, warn=warned.append)
    assert warned and "median render time 26.5 ms is above the 16.7 ms refresh period" in \
        warned[0]


def test_the_config_takes_the_threshold_and_refuses_bad_values():
    s = _study(max_dropped_frames=0, repeat_dropped=True).session
    assert s.max_dropped_frames == 0 and s.repeat_dropped is True
    assert SessionConfig().max_dropped_frames == 3 and SessionConfig().repeat_dropped is False
    with pytest.raises(ConfigError, match=r"session\.max_dropped_frames"):
        _study(max_dropped_frames=-1)
    with pytest.raises(ConfigError, match=r"session\.repeat_dropped must be true or false"):
        _study(repeat_dropped="yes")


# --------------------------------------------------------------------------- old logs
OLD = [c for c in COLUMN_NAMES if c not in ADDED_COLUMNS]


def _to_old_schema(folder: Path, *, drop_baseline: bool = False) -> None:
    """Rewrite a session as the schema was before the frame-timing columns."""
    p = folder / "trials.csv"
    lines = p.read_text().splitlines()
    head = lines[0].split(",")
    keep = [head.index(c) for c in OLD[:-1]]
    out = [",".join(OLD)]
    for ln in lines[1:]:
        cells = ln.split(",")
        body = ",".join(cells[i] for i in keep)
        out.append(f"{body},{zlib.crc32(body.encode()):08x}")
    p.write_text("\n".join(out) + "\n")
    h = json.loads((folder / "session.json").read_text())
    for k in ("max_dropped_frames", "repeat_dropped"):
        h["config"]["session"].pop(k)
    if drop_baseline:
        h["display"] = {"mode": "none"}
    (folder / "session.json").write_text(json.dumps(h))


def test_an_old_log_reads_with_the_new_columns_empty(tmp_path):
    _, res = _run(tmp_path, _study(), TimedPresenter(), [True] * 200)
    _to_old_schema(res.folder)
    rows = read_trial_log(res.folder).rows
    assert rows and all(r["frames_missed_interval1"] is None and r["flags"] == ""
                        and r["present_mode_interval2"] == "" and r["repeats"] is None
                        for r in rows)
    assert list(rows[0]) == [c[0] for c in TRIAL_COLUMNS[:-1]]
    sd = load_data(tmp_path).sessions[0]
    assert sd.flagged_trials == 0 and sd.baseline_ms == 2.0


def test_resume_of_an_old_session_appends_rows_in_its_own_columns(tmp_path):
    study = _study()
    # abort after 3 trials, rewrite it as an old log, then resume with today's code
    class Stop(ScriptedObserver):
        def respond(self, ctx):
            if ctx.trial == 4:
                from protocols import AbortSession
                raise AbortSession("stop")
            return super().respond(ctx)

    r = SessionRunner(study, participant="P1", session=1, data_dir=tmp_path,
                      observer=Stop([True] * 200), presenter=TimedPresenter(), seed=5)
    assert r.run().status == "aborted"
    _to_old_schema(r.folder)
    r2 = SessionRunner(study, participant="P1", session=1, data_dir=tmp_path,
                       observer=ScriptedObserver([True] * 200), presenter=TimedPresenter(),
                       seed=5)
    res = r2.resume()
    assert res.status == "completed"
    text = (r.folder / "trials.csv").read_text().splitlines()
    assert text[0].split(",") == OLD
    assert all(len(ln.split(",")) == len(OLD) for ln in text[1:])
    rows = read_trial_log(r.folder).rows
    assert [x["trial"] for x in rows] == list(range(1, len(rows) + 1)) and len(rows) > 4


# --------------------------------------------------------------------------- the presenters
def test_baseline_spread_and_the_refresh_rate():
    b = baseline_spread([1.0, 2.0, 3.0, 4.0, 5.0],
                        [0, 16_666_667, 33_333_333, 50_000_000, 66_666_667], 59.94)
    assert b["baseline_iqr_ms"] == 2.0 and abs(b["baseline_sd_ms"] - np.std(
        [1, 2, 3, 4, 5], ddof=1)) < 1e-12
    assert abs(b["display_refresh_hz"] - 60.0) < 0.01
    assert "present times" in b["display_refresh_source"]
    e = baseline_spread([], [], 59.94)
    assert e["baseline_iqr_ms"] is None and e["display_refresh_hz"] == 59.94
    assert e["display_refresh_source"] == "the video mode"


def test_the_simulated_display_reports_simulated_frames_without_lag(tmp_path):
    from latency_lab.pipeline import EyeTrack, SimulatedDisplay
    from protocols import IntervalInfo

    track = EyeTrack.from_source("synthetic://sway?rate_hz=1000&duration_s=1.5")
    d = SimulatedDisplay(track)
    assert d.display_info["display_refresh_hz"] == d.renderer.config.mode.refresh_hz
    assert d.display_info["baseline_sd_ms"] == 0.0
    r = d.present_interval(IntervalInfo(1, "main", 1, 0.0, 0.5, 0.1, "t.csv", tmp_path))
    assert r.present_mode == "simulated" and r.frames_missed == 0
    assert r.frames_presented == r.extra["frames"] >= 1
    assert r.present_lag_median_ms == 0.0 and r.present_lag_p95_ms == 0.0


# --------------------------------------------------------------------------- analyze
@pytest.mark.subprocess
def test_analyze_reports_the_baseline_and_total_latency(tmp_path):
    data = tmp_path / "data"
    for p, missed in (("A", 0), ("B", 9)):
        r = SessionRunner(_study(), participant=p, session=1, data_dir=data,
                          observer=ScriptedObserver([True, True, False] * 60),
                          presenter=TimedPresenter(missed=lambda i, m=missed: m), seed=5)
        r.run()
    _to_old_schema(data / "sub-B" / "ses-1", drop_baseline=True)
    res = analyze(data, tmp_path / "plain", AnalysisOptions(n_boot=20), figures=False,
                  bids=False)
    assert "total_threshold_ms" not in res.thresholds
    out = tmp_path / "rep"
    p = subprocess.run([sys.executable, "-m", "latency_lab", "analyze", str(data), "--out",
                        str(out), "--bootstrap", "20", "--no-figures", "--no-bids",
                        "--total-latency", "--include-flagged"], capture_output=True,
                       text=True, timeout=120)
    assert p.returncode == 0, p.stderr
    thr = pd.read_csv(out / "thresholds.csv", dtype={"staircase": str})
    a, b = thr[thr["participant"] == "A"], thr[thr["participant"] == "B"]
    assert (a["baseline_ms"] == 2.0).all() and b["baseline_ms"].isna().all()
    assert np.allclose(a["total_threshold_ms"], a["threshold_ms"] + 2.0)
    assert b["total_threshold_ms"].isna().all()
    summ = pd.read_csv(out / "summary.csv", dtype={"session": str})
    assert set(summ["method"]) == {"reversals", "ml_weibull", "total:reversals",
                                   "total:ml_weibull"}
    plain = summ[summ["method"] == "ml_weibull"].iloc[0]
    tot = summ[summ["method"] == "total:ml_weibull"].iloc[0]
    assert plain["n"] == 2 and tot["n"] == 1 and plain["baseline_median_ms"] == 2.0
    assert plain["baseline_n"] == 1 and plain["flagged_trials"] == 0
    assert "1 session(s) without a baseline left out" in tot["flags"]
    md = (out / "report.md").read_text()
    assert "## Baseline per session" in md and "sub-B/ses-1" in md
    assert "without a baseline in session.json" in md
    assert "Baseline per session" in (out / "report.html").read_text()


def test_flagged_trials_are_counted_per_session_and_in_the_summary(tmp_path):
    r = SessionRunner(_study(), participant="A", session=1, data_dir=tmp_path,
                      observer=ScriptedObserver([True, True, False] * 60),
                      presenter=TimedPresenter(missed=lambda i: 9 if i.trial % 2 else 0),
                      seed=5)
    r.run()
    sd = load_data(tmp_path).sessions[0]
    main = sd.main
    assert sd.flagged_trials == int((main["trial"] % 2 == 1).sum()) > 0
    res = analyze(tmp_path, tmp_path.parent / (tmp_path.name + "-rep"),
                  AnalysisOptions(n_boot=20), figures=False, bids=False)
    assert (res.thresholds["flagged_trials"] == sd.flagged_trials).all()
    assert (res.summary["flagged_trials"] == sd.flagged_trials).all()
    md = (res.out_dir / "report.md").read_text()
    assert "| A | 1 | 2.00 |" in md


# --------------------------------------------------------------------------- a real session
HEADLESS = short_study(start_ms=40, session="max_dropped_frames = 0\n")


@pytest.mark.subprocess
@pytest.mark.slow
def test_a_headless_session_records_frame_timing_and_warns_per_missed_interval(tmp_path):
    cfg = tmp_path / "s.toml"
    cfg.write_text(HEADLESS)
    data = tmp_path / "data"
    p = subprocess.run([sys.executable, "-m", "latency_lab", "session", "--participant", "P1",
                        "--display", "headless", "--observer", "simulated:threshold=12,seed=4",
                        "--config", str(cfg), "--data", str(data)],
                       capture_output=True, text=True, timeout=180)
    assert p.returncode == 0, p.stderr
    assert "IQR" in p.stdout and "refresh" in p.stdout
    folder = data / "sub-P1" / "ses-1"
    disp = read_header(folder)["display"]
    assert disp["baseline_iqr_ms"] >= 0 and disp["display_refresh_hz"] > 0
    assert "baseline_latency_ms" in disp and "baseline_sd_ms" in disp
    rows = read_trial_log(folder).rows
    assert rows
    n_missed = 0
    for r in rows:
        for i in (1, 2):
            mode = r[f"present_mode_interval{i}"]  # the live loop's choice, said in the header
            assert mode and mode == disp.get("present_mode", mode)
            assert r[f"frames_presented_interval{i}"] >= 1
            # missed counts the skipped slices too (never presented): on a loaded machine it
            # can exceed the frames presented (CI: 12 missed of 11 presented)
            assert r[f"frames_missed_interval{i}"] >= 0
            assert r[f"present_lag_median_ms_interval{i}"] is not None
            assert r[f"present_lag_p95_ms_interval{i}"] >= r[f"present_lag_median_ms_interval{i}"]
            n_missed += r[f"frames_missed_interval{i}"] > 0
        assert (r["flags"] != "") == any(r[f"frames_missed_interval{i}"] > 0 for i in (1, 2))
    warned = [ln for ln in p.stderr.splitlines() if "render budget exceeded" in ln]
    assert all(ln.startswith("latency-lab session: warning: trial ") for ln in warned)
    assert sum("frames missed their deadline" in ln for ln in warned) == n_missed
