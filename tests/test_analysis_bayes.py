"""analyze --bayes: a Bayesian fit (psignifit 4's priors) beside each pooled ML fit."""

from __future__ import annotations

import subprocess
import sys

import numpy as np
import pandas as pd

from analysis.estimates import AnalysisOptions, session_thresholds
from analysis.load import load_data
from protocols import StudyConfig, fit_bayes, simulate_study


def test_bayes_rows_sit_beside_the_ml_fit_with_their_interval(tmp_path):
    simulate_study(tmp_path / "d", StudyConfig(), n=1, seed=3)
    sd = load_data(tmp_path / "d").sessions[0]
    rows, _ = session_thresholds(sd, AnalysisOptions(n_boot=50, bayes=True))
    by = {r["method"]: r for r in rows if r["staircase"] == "all"}
    ml, b = by["ml_weibull"], by["bayes_weibull"]
    assert b["ci_low_ms"] <= b["threshold_ms"] <= b["ci_high_ms"]
    assert b["ci_low_ms"] <= b["posterior_median_ms"] <= b["ci_high_ms"]
    assert abs(b["threshold_ms"] - ml["threshold_ms"]) < 5  # the same data, two estimators
    # the same numbers as the library's own fit of the pooled trials
    x = np.concatenate([t.levels_ms for t in sd.tracks])
    y = np.concatenate([t.correct for t in sd.tracks]).astype(float)
    f = fit_bayes(x, y, stimulus_range=sd.stimulus_range_ms, p_threshold=b["p_threshold"])
    assert b["threshold_ms"] == f.threshold() and (b["ci_low_ms"], b["ci_high_ms"]) == f.ci()
    plain, _ = session_thresholds(sd, AnalysisOptions(n_boot=50))
    assert not any(r["method"].startswith("bayes") for r in plain)


def test_analyze_cli_bayes_writes_bayes_rows_and_group_statistics(tmp_path):
    simulate_study(tmp_path / "d", StudyConfig(), n=2, seed=4)
    out = tmp_path / "r"
    r = subprocess.run([sys.executable, "-m", "latency_lab", "analyze", str(tmp_path / "d"),
                        "--out", str(out), "--bayes", "--bootstrap", "50", "--no-figures"],
                       capture_output=True, text=True, timeout=300)
    assert r.returncode == 0, r.stderr
    thr = pd.read_csv(out / "thresholds.csv")
    bay = thr[thr["method"] == "bayes_weibull"]
    assert len(bay) == 2 and bay["posterior_median_ms"].notna().all()
    summ = pd.read_csv(out / "summary.csv")
    assert "bayes_weibull" in set(summ["method"])


def test_the_binomial_bayes_option_fixes_eta_and_needs_bayes(tmp_path):
    simulate_study(tmp_path / "d", StudyConfig(), n=1, seed=5)
    sd = load_data(tmp_path / "d").sessions[0]
    rows, _ = session_thresholds(sd, AnalysisOptions(n_boot=50, bayes=True,
                                                     overdispersion=False))
    b = next(r for r in rows if r["method"] == "bayes_weibull")
    x = np.concatenate([t.levels_ms for t in sd.tracks])
    y = np.concatenate([t.correct for t in sd.tracks]).astype(float)
    f = fit_bayes(x, y, stimulus_range=sd.stimulus_range_ms, p_threshold=b["p_threshold"],
                  overdispersion=False)
    assert f.params["eta"] == 0 and b["threshold_ms"] == f.threshold()
    out = tmp_path / "r"
    r = subprocess.run([sys.executable, "-m", "latency_lab", "analyze", str(tmp_path / "d"),
                        "--out", str(out), "--bayes-binomial"],
                       capture_output=True, text=True, timeout=120)
    assert r.returncode == 2 and "add --bayes" in r.stderr
    assert len(r.stderr.strip().splitlines()) == 1 and not out.exists()
