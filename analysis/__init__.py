"""analysis: trial logs into thresholds, fits with confidence intervals, figures and reports.

It builds on ``protocols`` only (and on ``labio``, the shared file writer): the trial-log
schema, and the fits, which it re-exports (:func:`fit_psychometric`,
:func:`reversal_threshold`). :func:`load_data` reads and checks a data directory,
:func:`session_thresholds` estimates each session's thresholds, :func:`group_summary` and
:func:`learning` summarise them, and :func:`analyze` writes the whole report
(``latency-lab analyze DATA_DIR --out REPORT_DIR``). Every error it raises on purpose derives
from :class:`AnalysisError`; those about bad data or bad options are also ``ValueError``.
"""

from analysis._errors import AnalysisError, AnalysisFileNotFoundError, AnalysisInputError, DataError
from analysis.bids import export_bids
from analysis.estimates import THRESHOLD_COLUMNS, AnalysisOptions, session_thresholds, target_p
from analysis.group import PAPER, group_summary, learning
from analysis.load import SessionData, StaircaseTrack, StudyData, load_data
from analysis.report import AnalysisResult, analyze
from protocols.estimate import ReversalEstimate, reversal_threshold
from protocols.fit import Bootstrap, PsychometricFit, fit_psychometric

__all__ = [
    "PAPER",
    "THRESHOLD_COLUMNS",
    "AnalysisError",
    "AnalysisFileNotFoundError",
    "AnalysisInputError",
    "AnalysisOptions",
    "AnalysisResult",
    "Bootstrap",
    "DataError",
    "PsychometricFit",
    "ReversalEstimate",
    "SessionData",
    "StaircaseTrack",
    "StudyData",
    "analyze",
    "export_bids",
    "fit_psychometric",
    "group_summary",
    "learning",
    "load_data",
    "reversal_threshold",
    "session_thresholds",
    "target_p",
]
