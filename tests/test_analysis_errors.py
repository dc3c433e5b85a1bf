"""analysis' errors share one base and keep the builtin their callers catch; its report files
are written whole (no temporary file is left beside them)."""

from __future__ import annotations

import pytest

import analysis
from analysis import (
    AnalysisError,
    AnalysisFileNotFoundError,
    AnalysisInputError,
    AnalysisOptions,
    DataError,
    analyze,
    load_data,
)
from analysis.validate import ci_coverage
from protocols import draw_participants, simulate_study

TINY = AnalysisOptions(n_boot=10, per_staircase_fits=False)


@pytest.fixture(scope="module")
def one_session(tmp_path_factory):
    d = tmp_path_factory.mktemp("one")
    simulate_study(d, participants=draw_participants(1, seed=5), seed=5)
    return d


@pytest.mark.parametrize(("cls", "builtin"), [
    (DataError, ValueError), (AnalysisInputError, ValueError),
    (AnalysisFileNotFoundError, FileNotFoundError),
])
def test_each_error_is_an_analysis_error_and_the_builtin_callers_expect(cls, builtin):
    assert issubclass(cls, AnalysisError)
    assert issubclass(cls, builtin)
    assert getattr(analysis, cls.__name__) is cls


def test_data_error_is_still_importable_from_load():
    from analysis.load import DataError as load_data_error

    assert load_data_error is DataError


def test_bad_options_and_data_raise_analysis_errors(tmp_path):
    with pytest.raises(AnalysisInputError, match="analysis option n_boot"):
        AnalysisOptions(n_boot=1)
    with pytest.raises(AnalysisInputError, match="kinds must name"):
        ci_coverage(1, kinds=("bca",))  # type: ignore[arg-type]
    with pytest.raises(DataError, match="no such data directory"):
        load_data(tmp_path / "missing")


def test_a_missing_extra_figure_is_an_analysis_error(one_session, tmp_path):
    with pytest.raises(AnalysisFileNotFoundError, match="no such figure"):
        analyze(one_session, tmp_path / "r", TINY, figures=False, bids=False,
                extra_figures={"strip": tmp_path / "nope.png"})


def test_the_report_leaves_no_temporary_files(one_session, tmp_path):
    src = tmp_path / "strip.png"
    src.write_bytes(b"\x89PNG\r\n\x1a\n")
    res = analyze(one_session, tmp_path / "r", TINY, extra_figures={"strip": src})
    names = sorted(p.name for p in res.out_dir.rglob("*") if p.is_file())
    assert not [n for n in names if n.endswith(".tmp") or n.startswith(".")], names
    assert (res.out_dir / "figures" / "strip.png").read_bytes() == src.read_bytes()
    assert "thresholds.csv" in names and "report.html" in names
