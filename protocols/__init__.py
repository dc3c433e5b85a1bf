"""protocols: staircases, 2IFC trials, observers, the crash-safe session runner and the fits.

A pure library: it imports no renderer and no tracker. The session runner is given a
"present interval" callable and an observer; everything it records goes to an append-only,
fsynced trial log (:mod:`protocols.schema`) from which :func:`resume_session` rebuilds the
exact state after a crash.

Every error it raises on purpose derives from :class:`ProtocolError`: bad input is also a
``ValueError`` (:class:`ConfigError`, :class:`TrialLogError`, :class:`ProtocolInputError`), a
session folder in the way or missing a ``FileExistsError`` or ``FileNotFoundError``, and
:class:`AbortSession` ends a session cleanly.
"""

from protocols._errors import (
    AbortSession,
    ConfigError,
    ProtocolError,
    ProtocolInputError,
    SessionExistsError,
    SessionNotFoundError,
    TrialLogError,
)
from protocols.bayes import BayesFit, fit_bayes
from protocols.config import ConditionConfig, SessionConfig, StudyConfig, TrialConfig, load_study
from protocols.estimate import ReversalEstimate, reversal_threshold, staircase_threshold
from protocols.fit import Bootstrap, PsychometricFit, fit_psychometric
from protocols.interleave import Interleaved, NextTrial
from protocols.multistair import MultiStair
from protocols.observers import (
    ConditionObserver,
    IntervalResult,
    KeyboardObserver,
    ModelObserver,
    QueueKeySource,
    Response,
    ScriptedObserver,
    SimulatedObserver,
    TerminalKeySource,
    TrialContext,
)
from protocols.psi import Psi, PsiConfig
from protocols.psychometric import P_TWO_DOWN_ONE_UP, PsychometricFunction, psychometric
from protocols.schema import read_header, read_trial_log, session_dir
from protocols.session import (
    IntervalInfo,
    NullPresenter,
    SessionResult,
    SessionRunner,
    as_presenter,
    resume_session,
    run_session,
)
from protocols.simulate import draw_participants, simulate_study
from protocols.staircase import Reversal, Staircase, StaircaseConfig, TrialRecord

__all__ = [
    "P_TWO_DOWN_ONE_UP",
    "AbortSession",
    "BayesFit",
    "Bootstrap",
    "ConditionConfig",
    "ConditionObserver",
    "ConfigError",
    "Interleaved",
    "IntervalInfo",
    "IntervalResult",
    "KeyboardObserver",
    "ModelObserver",
    "MultiStair",
    "NextTrial",
    "NullPresenter",
    "ProtocolError",
    "ProtocolInputError",
    "Psi",
    "PsiConfig",
    "PsychometricFit",
    "PsychometricFunction",
    "QueueKeySource",
    "Response",
    "Reversal",
    "ReversalEstimate",
    "ScriptedObserver",
    "SessionConfig",
    "SessionExistsError",
    "SessionNotFoundError",
    "SessionResult",
    "SessionRunner",
    "SimulatedObserver",
    "Staircase",
    "StaircaseConfig",
    "StudyConfig",
    "TerminalKeySource",
    "TrialConfig",
    "TrialContext",
    "TrialLogError",
    "TrialRecord",
    "as_presenter",
    "draw_participants",
    "fit_bayes",
    "fit_psychometric",
    "load_study",
    "psychometric",
    "read_header",
    "read_trial_log",
    "resume_session",
    "reversal_threshold",
    "run_session",
    "session_dir",
    "simulate_study",
    "staircase_threshold",
]
