"""Publication figures (:mod:`analysis.figures`): PNG at 300 dpi and SVG, journal widths,
nothing outside the canvas, psignifit-style psychometric plots, staircase panels per group,
threshold dot plots with flagged estimates hollow, difference images with a colour scale,
and the replay plots whose curves coincide."""

from __future__ import annotations

import math
import re
import xml.etree.ElementTree as ET
from pathlib import Path
from types import SimpleNamespace

import numpy as np
import pandas as pd
import pytest
from PIL import Image

from analysis import AnalysisOptions, analyze, fit_psychometric, sim_figures
from analysis import figures as figs
from analysis.load import StaircaseTrack
from protocols import draw_participants, simulate_study


@pytest.fixture
def drawn(monkeypatch):
    """Every figure :mod:`analysis.figures` and :mod:`analysis.sim_figures` save, by file
    name, checked for what lies outside its canvas before it is written."""
    seen: dict[str, tuple[object, list[str]]] = {}
    save = figs._save

    def spy(fig, path):
        seen[Path(path).name] = (fig, figs.outside_canvas(fig))
        return save(fig, path)

    for mod in (figs, sim_figures):
        monkeypatch.setattr(mod, "_save", spy)
    return seen


def _check_files(png: Path, widths_in=(figs.SINGLE_IN, figs.DOUBLE_IN)) -> None:
    """Both formats exist; the PNG is at 300 dpi at a journal column width; the SVG is
    XML whose size in points is the PNG's."""
    assert png.is_file() and figs.svg_path(png).is_file(), png
    with Image.open(png) as im:
        dpi = im.info["dpi"]
        w = im.size[0]
    assert round(dpi[0]) == round(dpi[1]) == 300, (png, dpi)
    assert any(abs(w - 300 * x) <= 1 for x in widths_in), (png, w)
    root = ET.parse(figs.svg_path(png)).getroot()
    assert root.tag.endswith("svg")
    sw = float(re.sub("pt$", "", root.get("width", "0")))
    assert sw == pytest.approx(w / 300 * 72, abs=1.0), (png, sw)


@pytest.fixture(scope="module")
def study(tmp_path_factory):
    d = tmp_path_factory.mktemp("study")
    simulate_study(d, participants=draw_participants(1, seed=3), sessions=2, seed=3)
    return d


def test_analyze_writes_every_figure_in_both_formats_with_nothing_clipped(study, tmp_path,
                                                                          drawn):
    out = tmp_path / "r"
    img = np.full((6, 8), 100.0)
    strip = sim_figures.difference_strip_figure([(img, img - 90.0, "a", "b")],
                                         tmp_path / "src" / "strip.png")
    res = analyze(study, out, AnalysisOptions(n_boot=20, reference=(15.0, 3.1, 12)),
                  bids=False, extra_figures={"frame strip": strip})
    names = {"staircases_sub-S01.png", "psychometric_sub-S01.png", "thresholds.png",
             "paired.png", "learning.png", "strip.png"}  # the extra one with its SVG
    assert set(drawn) == names
    for name, (_, bad) in drawn.items():
        assert bad == [], name
        _check_files(out / "figures" / name)
    assert {p.name for p in (out / "figures").iterdir()} == names | {
        n.replace(".png", ".svg") for n in names}
    md = (out / "report.md").read_text()
    html = (out / "report.html").read_text()
    for name in names:
        assert f"(figures/{name})" in md and f"(figures/{name[:-4]}.svg)" in md
        assert f"href='figures/{name[:-4]}.svg'" in html
    assert len(re.findall(r"src='data:image/png;base64,", html)) == len(names)
    assert "300 dpi" in md and "300 dpi" in html
    assert all(v.suffix == ".png" for k, v in res.files.items() if k.startswith("figure:"))


def _fit(levels, n, k, lapse=(0.0, 0.06)):
    lv = np.repeat(levels, n)
    cor = np.concatenate([np.r_[np.ones(kk), np.zeros(nn - kk)] for nn, kk in zip(n, k,
                                                                                 strict=True)])
    return fit_psychometric(lv, cor, lapse=lapse, stimulus_range=(0.0, 100.0), n_boot=20)


def test_psychometric_plot_is_psignifit_style(tmp_path, drawn):
    n = np.array([5, 20, 50, 20, 5])
    fit = _fit(np.array([0.0, 5.0, 10.0, 15.0, 30.0]), n, np.array([2, 11, 38, 19, 5]))
    sd = SimpleNamespace(participant="P1", session=1)
    lo, hi = 8.0, 12.5
    png = figs.psychometric_figure([sd], {(1, "all"): fit}, tmp_path / "psy.png",
                                   ci={1: (lo, hi)}, flags={1: "poor_fit (p 0.01)"})
    _check_files(png, (figs.SINGLE_IN,))
    fig, bad = drawn["psy.png"]
    assert bad == []
    ax = fig.axes[0]
    pts = ax.collections[0]
    # marker AREA proportional to the trials at the level, not clipped at the axes
    area = pts.get_sizes() / n
    assert np.allclose(area, area[0]) and not pts.get_clip_on()
    assert ax.get_xlim()[0] < 0.0 < 30.0 < ax.get_xlim()[1]  # the 0 ms point drawn whole
    assert ax.get_ylim()[1] > 1.0
    labels = [t.get_text() for t in fig.legends[0].get_texts()]
    assert labels[:3] == ["10 trials", "20 trials", "50 trials"]
    assert {"fit", "threshold, CI", "guess 0.5", "1 − λ (lapse)"} <= set(labels)
    # the size legend's markers have the data's area per trial
    ms = [h.get_markersize() for h in fig.legends[0].legend_handles[:3]]
    assert np.allclose(np.square(ms) / np.array([10, 20, 50]), area[0])
    hlines = {round(float(ln.get_ydata()[0]), 6) for ln in ax.get_lines()
              if len(set(np.asarray(ln.get_ydata(), float))) == 1}
    lam = fit.params["lapse"]
    assert {0.5, round(1 - lam, 6)} <= hlines
    bars = [c for c in ax.collections[1:] if c.get_segments()]
    seg = [s for c in bars for s in c.get_segments()
           if np.allclose(s[:, 1], fit.p_threshold)]
    assert seg and np.allclose(sorted(seg[0][:, 0]), [lo, hi])  # the CI at the threshold's p
    assert "poor_fit" in ax.get_title(loc="left") and "[8.0, 12.5]" in ax.get_title(loc="left")


def _track(i, levels, correct):
    lv = np.asarray(levels, float)
    return StaircaseTrack(index=i, levels_ms=lv, correct=np.asarray(correct),
                          reversal_trials=np.array([2]), reversal_levels_ms=lv[[2]],
                          finished=True, finish_reason="")


def test_staircase_tracks_get_a_panel_each_or_one_per_group_key(tmp_path, drawn):
    tracks = [_track(i, [0.0, 0.0, 4.0, 8.0, 4.0], [1, 1, 0, 1, 1]) for i in range(3)]
    ses = [SimpleNamespace(participant="P1", session=s, tracks=tracks) for s in (1, 2)]
    rows = pd.DataFrame({"session": [1, 1, 1], "staircase": ["0", "all", "all"],
                         "method": ["ml_weibull", "ml_weibull", "reversals"],
                         "threshold_ms": [3.0, 4.0, 5.0]})
    figs.staircase_figure(ses, rows, "ml_weibull", tmp_path / "a.png")
    fig, bad = drawn["a.png"]
    shown = [ax for ax in fig.axes if ax.get_visible()]
    assert bad == [] and len(shown) == 6
    assert "ses-1, staircase 0: ML 3.0 ms" in shown[0].get_title()
    # points at the 0 ms floor are drawn whole: a margin below and no clipping
    assert shown[0].get_ylim()[0] < 0.0
    assert all(not ln.get_clip_on() for ln in shown[0].get_lines() if ln.get_marker() == "o")
    figs.staircase_figure(ses[:1], rows, "ml_weibull", tmp_path / "b.png",
                          group=lambda tr: f"condition {'AB'[tr.index // 2]}")
    fig, bad = drawn["b.png"]
    shown = [ax for ax in fig.axes if ax.get_visible()]
    assert bad == [] and len(shown) == 2
    assert [ax.get_title() for ax in shown[:2]] == ["ses-1, condition A", "ses-1, condition B"]
    figs.staircase_figure(ses[:1], rows, "ml_weibull", tmp_path / "c.png",
                          group=lambda tr: "all")
    fig, _ = drawn["c.png"]
    assert "ML 4.0 ms" in fig.axes[0].get_title() and "rev. 5.0 ms" in fig.axes[0].get_title()


def test_threshold_dot_plot_draws_flagged_estimates_hollow_and_lists_them(tmp_path, drawn):
    df = pd.DataFrame({
        "participant": ["A", "A", "B", "B", "A", "B"], "session": [1, 2, 1, 2, 1, 1],
        "staircase": "all", "method": ["ml_weibull"] * 4 + ["reversals"] * 2,
        "threshold_ms": [10.0, 12.0, 0.0, 14.0, 9.0, 13.0],
        "ci_low_ms": [8.0, 10.0, 0.0, 11.0, math.nan, math.nan],
        "ci_high_ms": [12.0, 15.0, 100.0, 17.0, math.nan, math.nan],
        "flags": ["", "", "ci_at_bound (reaches 100 ms); step_like", "", "", ""],
        "excluded": ["", "", "flagged", "", "", ""]})
    png = figs.threshold_figure(df, "ml_weibull", tmp_path / "t.png",
                                reference={"mean_ms": 15.0, "sd_ms": 3.1, "n": 12})
    _check_files(png, (figs.DOUBLE_IN,))
    fig, bad = drawn["t.png"]
    assert bad == []
    ml = fig.axes[1]
    # the participants' means of the used estimates: A (10 + 12) / 2, B 14 only
    assert ml.get_title() == "ml_weibull: group 12.5 ± 2.1 ms, n = 2"
    hollow = [ln for ln in ml.get_lines() if ln.get_marker() == "o"
              and ln.get_markerfacecolor() in ("white", (1.0, 1.0, 1.0, 1.0))]
    assert [float(ln.get_xdata()[0]) for ln in hollow] == [0.0]
    assert ml.get_xlim()[0] < 0.0 and not hollow[0].get_clip_on()
    text = " ".join(t.get_text() for t in fig.texts)
    assert "sub-B ses-1 ml_weibull: ci_at_bound, step_like" in text
    labels = [t.get_text() for t in fig.legends[0].get_texts()]
    assert "flagged" in labels and "reference 15.0 ± 3.1 ms, n = 12" in labels
    figs.paired_figure(df, "ml_weibull", tmp_path / "p.png")
    fig, bad = drawn["p.png"]
    assert bad == [] and [t.get_text() for t in fig.axes[1].get_xticklabels()] == [
        "ses-1", "ses-2"]


def test_difference_images_have_a_diverging_colour_scale_centred_on_0(tmp_path, drawn):
    img = np.full((20, 30), 128.0)
    diff = np.linspace(-10, 40, 600).reshape(20, 30)
    png = sim_figures.difference_strip_figure([(img, diff, "0 ms", "minus ideal"),
                                        (img, -diff, "20 ms", "minus ideal")],
                                       tmp_path / "d.png", title="strip")
    _check_files(png, (figs.DOUBLE_IN,))
    fig, bad = drawn["d.png"]
    assert bad == []
    cbar = [ax for ax in fig.axes if ax.get_label() == "<colorbar>"]
    assert len(cbar) == 1 and "difference (grey levels)" in cbar[0].get_ylabel()
    im = fig.axes[2].images[0]  # row 2, column 1: the first difference
    assert im.get_cmap().name == "RdBu_r"
    assert im.norm.vmin == -40.0 and im.norm.vmax == 40.0 and im.norm(0.0) == 0.5


def test_replay_curves_that_coincide_stay_visible_and_the_legend_says_so(tmp_path, drawn):
    t = np.linspace(0, 3, 50)
    err = np.abs(np.sin(t * 3))
    sim_figures.registration_figure(t, 1.625 * err, err, tmp_path / "reg.png", title="x")
    fig, bad = drawn["reg.png"]
    assert bad == [] and len(fig.axes) == 2  # one panel each: neither curve hides the other
    assert all(len(ax.get_lines()) == 1 for ax in fig.axes)
    assert fig.axes[0].get_lines()[0].get_linestyle() != fig.axes[1].get_lines()[0].get_linestyle()
    labels = " ".join(x.get_text() for x in fig.legends[0].get_texts())
    assert "1.625 px per view" in labels and "coincide" in labels
    sim_figures.registration_figure(t, 1.625 * err + t, err, tmp_path / "reg2.png")
    assert "coincide" not in " ".join(x.get_text() for x in drawn["reg2.png"][0].legends[0]
                                      .get_texts())
    line = np.arange(480)
    first = 32.0 + line * 0.03
    sim_figures.latency_across_frame_figure(line, first, first + 0.02, tmp_path / "lat.png")
    fig, bad = drawn["lat.png"]
    a, b = fig.axes[0].get_lines()
    assert bad == [] and a.get_zorder() < b.get_zorder() and b.get_marker() == "x"
    assert a.get_linewidth() > b.get_linewidth()  # the one under shows around the one above
    assert "coincide" in fig.legends[0].get_texts()[1].get_text()
    sim_figures.latency_across_frame_figure(line, first, first + 3.0, tmp_path / "lat2.png")
    assert "coincide" not in drawn["lat2.png"][0].legends[0].get_texts()[1].get_text()


def test_replay_writes_its_plots_in_both_formats(tmp_path):
    from latency_lab.cli import main
    from latency_lab.commands.replay import replay

    tr = tmp_path / "sway.trace.csv"
    assert main(["tracker", "record", "--source", "synthetic://sway?amplitude_m=0.15&"
                 "freq_hz=0.5&rate_hz=2000&duration_s=0.6", "--duration", "0.6", "--out",
                 str(tr)]) == 0
    res = replay(tr, 5.0, duration_s=0.4, out_dir=tmp_path / "o")
    for k in ("latency_plot", "error_plot"):
        png = Path(res["files"][k])
        _check_files(png, (figs.DOUBLE_IN,))
        assert res["files"][f"{k}_svg"] == str(figs.svg_path(png))
