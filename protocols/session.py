"""The session runner: instructions, practice, interleaved 2IFC staircases, breaks, the end.

The runner never imports a renderer: a *presenter* (:class:`Presenter`) shows text and
presents each interval at the latency asked for, and an observer answers. Every trial is one
row of the trial log (:mod:`protocols.schema`), flushed and fsynced before the next trial
starts.

A 2IFC trial: the staircase's latency goes into one interval, drawn at random, and the other
interval gets no injected latency. After both, the observer says which interval had the
latency; the response is correct when it names the latency interval, and the staircase moves.

Crashes and aborts
------------------
An abort (the observer or presenter raises :class:`AbortSession`) ends the session cleanly:
the header says ``aborted`` and every trial so far is in the log. An interruption (a
``KeyboardInterrupt``: SIGINT, or SIGTERM as the application raises :class:`Interrupted` for
it) is recorded before it goes on: the header says ``interrupted``, with ``interrupted_by``
(the signal's name). Either way the header also gets ``ended_utc`` and ``last_trial`` (the
number of the last trial written to the log, 0 for none). A crash leaves the header at
``running``. :func:`resume_session` then rebuilds the exact state from the log: it replays the
logged responses through freshly seeded staircases and checks that every logged row follows
(same staircase, level and interval order), so that the levels after the resume are exactly
those of an uninterrupted run given the same responses. A torn last line (a crash
mid-write) is reported, moved aside to ``trials.csv.torn`` and its trial run again; a corrupt
earlier line stops the resume with an error naming the line.
"""

from __future__ import annotations

import contextlib
import datetime as _dt
import math
import os
import platform
import signal
import threading
import time
from collections.abc import Callable, Iterator
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Protocol

import numpy as np

from protocols._errors import (
    AbortSession,
    ConfigError,
    SessionExistsError,
    SessionNotFoundError,
    TrialLogError,
)
from protocols.config import StudyConfig
from protocols.estimate import staircase_threshold
from protocols.interleave import Interleaved
from protocols.observers import IntervalResult, Observer, TrialContext
from protocols.psi import Psi
from protocols.schema import (
    LOG_FORMAT,
    LOG_VERSION,
    TRIALS_FILE,
    TrialLogWriter,
    read_header,
    read_trial_log,
    session_dir,
    software_version,
    write_header,
)

__all__ = [
    "Interrupted",
    "IntervalInfo",
    "NullPresenter",
    "Presenter",
    "SessionResult",
    "SessionRunner",
    "as_presenter",
    "check_session_ids",
    "resume_session",
    "run_session",
]


#: How many times a trial whose frames dropped is presented again (``repeat_dropped``).
MAX_DROPPED_REPEATS = 3


class Interrupted(KeyboardInterrupt):
    """A session interrupted by a signal; ``signal_name`` is recorded in the header.

    A plain ``KeyboardInterrupt`` (Ctrl-C, SIGINT) is recorded as ``SIGINT``; the application
    raises this one from its SIGTERM handler.
    """

    def __init__(self, signal_name: str = "SIGINT"):
        super().__init__(signal_name)
        self.signal_name = signal_name


@contextlib.contextmanager
def _signals_held() -> Iterator[None]:
    """SIGINT and SIGTERM wait while the final status is written (a second Ctrl-C must not
    leave the header at ``running``); a signal that came meanwhile is raised after."""
    if threading.current_thread() is not threading.main_thread():
        yield
        return
    came: list[int] = []
    sigs = (signal.SIGINT, signal.SIGTERM)
    old: dict[int, Any] = {int(s): signal.signal(s, lambda n, f: came.append(n))
                           for s in sigs}
    try:
        yield
    finally:
        for s, h in old.items():
            signal.signal(s, h)
        for n in came[:1]:
            h = old[n]
            if callable(h):
                h(n, None)


@dataclass(frozen=True)
class IntervalInfo:
    """What the presenter needs to present one interval."""

    trial: int
    phase: str
    interval: int
    latency_ms: float
    duration_s: float
    isi_s: float
    trace_path: str  # where to save its trace, relative to session_dir
    session_dir: Path
    condition: str = ""  # the trial's condition (StudyConfig.condition(name)); "": none


class Presenter(Protocol):
    """Shows text and presents intervals (the session window, or a simulation)."""

    display_info: dict[str, Any]

    def show(self, kind: str, text: str) -> None:
        """``kind``: instructions, practice, cue, respond, break, pause, resume, end."""

    def wait_continue(self, kind: str) -> None:
        """Wait until the participant is ready to go on (may raise AbortSession)."""

    def present_interval(self, info: IntervalInfo) -> IntervalResult:
        """Present one interval at ``info.latency_ms``; report what was measured."""


class NullPresenter:
    """Presents nothing and waits for nothing: for simulated sessions and tests.

    Parameters
    ----------
    baseline_ms : float
        Latency reported for every interval on top of the injected one (the platform's own).
    """

    def __init__(self, baseline_ms: float = 0.0):
        self.baseline_ms = float(baseline_ms)
        self.display_info: dict[str, Any] = {"mode": "none", "baseline_latency_ms":
                                             self.baseline_ms}
        self.shown: list[tuple[str, str]] = []

    def show(self, kind: str, text: str) -> None:
        self.shown.append((kind, text))

    def wait_continue(self, kind: str) -> None:
        pass

    def present_interval(self, info: IntervalInfo) -> IntervalResult:
        return IntervalResult(info.latency_ms, info.latency_ms + self.baseline_ms, None, None)


class _CallablePresenter(NullPresenter):
    """Wraps a bare "present interval" callable ``f(info) -> IntervalResult``."""

    def __init__(self, fn: Callable[[IntervalInfo], IntervalResult]):
        super().__init__()
        self._fn = fn
        self.display_info = {"mode": getattr(fn, "__name__", "callable")}

    def present_interval(self, info: IntervalInfo) -> IntervalResult:
        return self._fn(info)


def as_presenter(obj: Any) -> Presenter:
    """A presenter, or a plain callable ``f(IntervalInfo) -> IntervalResult`` wrapped as one
    (it then shows no text and waits for nothing)."""
    if hasattr(obj, "present_interval"):
        return obj
    if callable(obj):
        return _CallablePresenter(obj)
    raise ConfigError(f"presenter must have present_interval() or be callable, got "
                      f"{type(obj).__name__}")


@dataclass
class SessionResult:
    """How a session ended, where its files are, and its staircases' reversal thresholds."""

    status: str
    folder: Path
    n_trials: int
    thresholds_ms: list[float] = field(default_factory=list)
    notices: list[str] = field(default_factory=list)


def _utc() -> str:
    return _dt.datetime.now(_dt.UTC).isoformat(timespec="seconds")


def _config_difference(a: Any, b: Any, path: str = "") -> str | None:
    """The first path at which two JSON-like values differ, with both values."""
    if isinstance(a, dict) and isinstance(b, dict):
        for k in sorted(set(a) | set(b)):
            if k not in a or k not in b:
                return f"{path + '.' if path else ''}{k}: present in only one"
            d = _config_difference(a[k], b[k], f"{path + '.' if path else ''}{k}")
            if d:
                return d
        return None
    if isinstance(a, list | tuple) and isinstance(b, list | tuple):
        if len(a) != len(b):
            return f"{path}: {len(a)} entries in the log, {len(b)} in the config"
        for i, (x, y) in enumerate(zip(a, b, strict=True)):
            d = _config_difference(x, y, f"{path}[{i}]")
            if d:
                return d
        return None
    if a != b:
        return f"{path}: the log has {a!r}, the config has {b!r}"
    return None


def check_session_ids(participant: str, session: int) -> None:
    """Raise :class:`ConfigError` unless the participant ID is letters, digits, ``-`` and ``_``
    (it names the folder ``sub-<ID>``: nothing like ``../x`` can leave the data folder) and the
    session is an integer >= 1. Cheap: the application checks them before any long step."""
    if (not isinstance(participant, str) or not participant
            or not all(ch.isascii() and (ch.isalnum() or ch in "-_") for ch in participant)):
        raise ConfigError(f"participant ID {participant!r} must be ASCII letters, digits, - "
                          "or _ (as analyze reads sub-<ID> folders)")
    if not isinstance(session, int) or isinstance(session, bool) or session < 1:
        raise ConfigError(f"session must be an integer >= 1, got {session!r}")


class SessionRunner:
    """Runs (or resumes) one session of a study.

    Parameters
    ----------
    study : StudyConfig
    participant : str
        ID (letters, digits, ``-`` and ``_``).
    session : int
    data_dir : path-like
    observer : Observer
    presenter : Presenter or callable
        A presenter, or a bare "present interval" callable ``f(IntervalInfo)``.
    clock : callable
        Host monotonic clock in ns (trial timestamps).
    seed : int, optional
        Overrides ``study.seed``; without either a fresh seed is drawn and logged.
    software_version : str, optional
        The version recorded in a new session's header (the application passes its own);
        default: the installed latency-lab's version.
    warn : callable, optional
        Called with one line whenever an interval exceeded the render budget (more frames
        missed than ``[session] max_dropped_frames``, or a median render time above the
        refresh period); the application prints it on the terminal. The lines are kept in
        :attr:`warnings` too.
    on_event : callable, optional
        Called as ``on_event(name, t_ns, fields)`` at each session event, on the main thread,
        with the event's host time (``clock``) and a dict of its fields: ``session_start``
        (``resumed``, ``after_trial``), ``trial_start`` (``trial``, ``phase``, ``staircase``,
        ``staircase_trial``, ``level_index``, ``latency_ms``, ``latency_interval``,
        ``repeat``, ``condition``; at ``t_trial_start_ns``), ``response`` (``trial``, ``response``,
        ``correct``, ``rt_ms``; at ``t_response_ns``), ``abort`` (``trial``: the last
        logged, ``reason``) and ``session_end`` (``status``: completed, aborted,
        interrupted or crashed; ``trials``). The application sends them as LSL markers
        (``session --lsl-markers``).

    Frame timing
    ------------
    Each interval's frame timing (:class:`IntervalResult` ``frames_presented`` ...) goes into
    the trial's ``*_interval1``/``*_interval2`` columns. An interval that missed more than
    ``max_dropped_frames`` frames flags its trial (``flags``: ``dropped_frames:interval1``);
    with ``repeat_dropped`` the trial's two intervals are presented again, before the
    response and with the same latency and order (the staircase sees only the last
    presentation: nothing is logged or updated for the dropped one), at most
    :data:`MAX_DROPPED_REPEATS` times; ``repeats`` counts them, and a trial still dropping
    after them is logged flagged.
    """

    def __init__(self, study: StudyConfig, *, participant: str, session: int = 1,
                 data_dir: str | os.PathLike[str], observer: Observer, presenter: Presenter,
                 clock: Callable[[], int] = time.monotonic_ns, seed: int | None = None,
                 software_version: str | None = None,
                 warn: Callable[[str], Any] | None = None,
                 on_event: Callable[[str, int, dict[str, Any]], Any] | None = None):
        check_session_ids(participant, session)
        self.study = study
        self.participant = participant
        self.session = session
        self.folder = session_dir(data_dir, participant, session)
        self.observer = observer
        self.presenter = as_presenter(presenter)
        self.clock = clock
        self.software_version = software_version
        if seed is None:
            seed = study.seed
        if seed is None:
            entropy = np.random.SeedSequence().entropy
            assert isinstance(entropy, int)  # a SeedSequence made without one draws an int
            seed = entropy % (2**63)
        self.seed = int(seed)
        self._header: dict[str, Any] = {}
        self._trial_no = 0
        self._practice_done = 0
        self._writer: TrialLogWriter | None = None
        self.inter = Interleaved(study.staircases, seed=self.seed, order=study.order)
        self._practice_rng = np.random.default_rng([self.seed, 2])
        self.notices: list[str] = []
        self.warn = warn
        self.warnings: list[str] = []
        self.on_event = on_event

    def _event(self, name: str, t_ns: int, **fields: Any) -> None:
        if self.on_event is not None:
            self.on_event(name, t_ns, fields)

    # -- files -----------------------------------------------------------------------------
    def _new_header(self) -> dict[str, Any]:
        version = self.software_version
        return {
            "format": LOG_FORMAT, "version": LOG_VERSION,
            "participant": self.participant, "session": self.session,
            "config": self.study.to_dict(), "config_sha256": self.study.sha256(),
            "software_version": software_version() if version is None else version,
            "seeds": {"trials": self.seed},
            "display": dict(getattr(self.presenter, "display_info", {}) or {}),
            "host": {"node": platform.node(), "platform": platform.platform(),
                     "python": platform.python_version()},
            "started_utc": _utc(), "status": "running", "resumes": [],
        }

    def _set_status(self, status: str, **extra: Any) -> None:
        self._header["status"] = status
        self._header.update(extra)
        write_header(self.folder, self._header)

    # -- one trial -------------------------------------------------------------------------
    def _trial(self, phase: str, latency_ms: float, latency_interval: int,
               staircase: int, staircase_trial: int, level_index: int) -> dict[str, Any]:
        cfg = self.study.trial
        trial_no = self._trial_no + 1
        condition = self.study.condition_of(staircase)
        repeats = 0
        while True:
            results: list[IntervalResult] = []
            t_start = self.clock()
            self._event("trial_start", t_start, trial=trial_no, phase=phase,
                        staircase=staircase, staircase_trial=staircase_trial,
                        level_index=level_index, latency_ms=latency_ms,
                        latency_interval=latency_interval, repeat=repeats,
                        condition=condition)
            traces = []
            for interval in (1, 2):
                if cfg.cue:
                    self.presenter.show("cue", f"Interval {interval}")
                lat = latency_ms if interval == latency_interval else 0.0
                trace = f"traces/trial-{trial_no:04d}_int-{interval}.trace.csv"
                info = IntervalInfo(trial_no, phase, interval, lat, cfg.interval_s, cfg.isi_s,
                                    trace, self.folder, condition)
                res = self.presenter.present_interval(info)
                self._check_budget(trial_no, interval, res)
                results.append(res)
                traces.append(res.trace_path or "")
            flags = self._dropped(results)
            if not (flags and self.study.session.repeat_dropped
                    and repeats < MAX_DROPPED_REPEATS):
                break
            repeats += 1
            self.notices.append(f"trial {trial_no}: frames dropped ({', '.join(flags)}); its "
                                f"intervals are presented again (repeat {repeats})")
        prompt = self.clock()
        self.presenter.show("respond", "Which interval had the latency? 1 or 2")
        ctx = TrialContext(latency_ms, latency_interval, (results[0], results[1]), trial_no,
                           prompt, condition)
        resp = self.observer.respond(ctx)
        self._event("response", resp.t_ns, trial=trial_no, response=resp.choice,
                    correct=resp.choice == latency_interval, rt_ms=resp.rt_ms)
        lat_res = results[latency_interval - 1]
        ref_res = results[2 - latency_interval]
        return {
            "participant": self.participant, "session": self.session, "trial": trial_no,
            "phase": phase, "staircase": staircase, "staircase_trial": staircase_trial,
            "level_index": level_index, "latency_ms": latency_ms,
            "measured_latency_ms": lat_res.measured_latency_ms,
            "measured_reference_ms": ref_res.measured_latency_ms,
            "latency_interval": latency_interval, "response": resp.choice,
            "correct": resp.choice == latency_interval, "rt_ms": resp.rt_ms,
            "swim_latency_px": lat_res.swim_rms_px, "swim_reference_px": ref_res.swim_rms_px,
            "t_trial_start_ns": t_start, "t_response_ns": resp.t_ns,
            "trace_interval1": traces[0], "trace_interval2": traces[1],
            **{f"{k}_interval{i}": getattr(r, k) for i, r in enumerate(results, start=1)
               for k in ("frames_presented", "frames_missed", "present_lag_median_ms",
                         "present_lag_p95_ms", "present_mode")},
            "flags": ";".join(flags), "repeats": repeats, "condition": condition,
        }

    def _dropped(self, results: list[IntervalResult]) -> list[str]:
        """``dropped_frames:intervalN`` for each interval that missed more frames than
        ``[session] max_dropped_frames``."""
        limit = self.study.session.max_dropped_frames
        return [f"dropped_frames:interval{i}" for i, r in enumerate(results, start=1)
                if r.frames_missed is not None and r.frames_missed > limit]

    def _check_budget(self, trial: int, interval: int, res: IntervalResult) -> None:
        """Warn (one line) when the interval exceeded the render budget."""
        limit = self.study.session.max_dropped_frames
        why = []
        if res.frames_missed is not None and res.frames_missed > limit:
            why.append(f"{res.frames_missed} of {res.frames_presented} frames missed their "
                       f"deadline (more than [session] max_dropped_frames = {limit})")
        hz = (getattr(self.presenter, "display_info", None) or {}).get("refresh_hz")
        if (res.render_median_ms is not None and isinstance(hz, int | float) and hz > 0
                and res.render_median_ms > 1e3 / hz):
            why.append(f"the median render time {res.render_median_ms:.1f} ms is above the "
                       f"{1e3 / hz:.1f} ms refresh period")
        if why:
            msg = (f"trial {trial} interval {interval}: render budget exceeded: "
                   f"{'; '.join(why)}; close other programs or lower the load")
            self.warnings.append(msg)
            if self.warn is not None:
                self.warn(msg)

    def _practice_trial(self) -> None:
        interval = 1 + int(self._practice_rng.integers(2))
        lat = float(self.study.session.practice_latency_ms)
        row = self._trial("practice", lat, interval, -1, -1, -1)
        with _signals_held():  # the row, the counters and the header's last_trial agree
            row.update(reversal=False, step_ms=0.0, next_latency_ms=lat)
            self._commit(row)
            self._practice_done += 1

    def _main_trial(self) -> None:
        nt = self.inter.next_trial()
        row = self._trial("main", nt.level_ms, nt.latency_interval, nt.staircase,
                          nt.staircase_trial, nt.level_index)
        with _signals_held():  # a signal now waits until the staircase and the log agree
            rec = self.inter.update(row["correct"])
            row.update(reversal=rec.reversal, step_ms=rec.step_ms,
                       next_latency_ms=rec.next_level_ms)
            self._commit(row)

    def _commit(self, row: dict[str, Any]) -> None:
        assert self._writer is not None
        self._writer.write(row)  # flushed and fsynced before the next trial starts
        self._trial_no = row["trial"]

    # -- the session -----------------------------------------------------------------------
    def run(self) -> SessionResult:
        """Run a new session; the folder must not hold one already (see :func:`resume_session`)."""
        if (self.folder / TRIALS_FILE).exists():
            raise SessionExistsError(f"{self.folder}: a session is already recorded here; "
                                     "resume it (latency-lab session --resume) or pick another "
                                     "session")
        self.folder.mkdir(parents=True, exist_ok=True)
        (self.folder / "traces").mkdir(exist_ok=True)
        self._header = self._new_header()
        write_header(self.folder, self._header)
        self._writer = TrialLogWriter(self.folder)
        return self._loop(first_text=self.study.session.instructions)

    def _loop(self, first_text: str) -> SessionResult:
        s = self.study.session
        self._event("session_start", self.clock(), resumed=bool(self._header.get("resumes")),
                    after_trial=self._trial_no)
        try:
            self.presenter.show("instructions", first_text)
            self.presenter.wait_continue("instructions")
            while self._practice_done < s.practice_trials:
                self.presenter.show("practice", f"Practice trial {self._practice_done + 1} of "
                                                f"{s.practice_trials}")
                self._practice_trial()
            main_done = self.inter.n_trials
            while not self.inter.finished:
                if s.break_every and main_done and main_done % s.break_every == 0:
                    self.presenter.show("break", "Take a short break. Press a key to go on.")
                    self.presenter.wait_continue("break")
                self._main_trial()
                main_done += 1
        except AbortSession as e:
            with _signals_held():
                self._close()
                self._set_status("aborted", ended_utc=_utc(), abort_reason=str(e),
                                 last_trial=self._trial_no, summary=self._summary())
                self._event("abort", self.clock(), trial=self._trial_no, reason=str(e))
                self._event("session_end", self.clock(), status="aborted",
                            trials=self._trial_no)
            return SessionResult("aborted", self.folder, self._trial_no, self._thresholds(),
                                 self.notices)
        except KeyboardInterrupt as e:
            with _signals_held():
                self._close()
                name = getattr(e, "signal_name", "SIGINT")
                self._set_status("interrupted", ended_utc=_utc(), interrupted_by=name,
                                 last_trial=self._trial_no, summary=self._summary())
                self._event("session_end", self.clock(), status="interrupted",
                            trials=self._trial_no)
            raise
        except BaseException:
            self._close()  # the header stays "running": resume_session picks it up
            with contextlib.suppress(Exception):
                self._event("session_end", self.clock(), status="crashed",
                            trials=self._trial_no)
            raise
        self.presenter.show("end", "Thank you: the session is complete.")
        self._close()
        self._set_status("completed", ended_utc=_utc(), last_trial=self._trial_no,
                         summary=self._summary())
        self._event("session_end", self.clock(), status="completed", trials=self._trial_no)
        return SessionResult("completed", self.folder, self._trial_no, self._thresholds(),
                             self.notices)

    def _close(self) -> None:
        if self._writer is not None:
            self._writer.close()
            self._writer = None

    def _estimate(self, s: Any) -> tuple[float, str, str]:
        """A procedure's threshold, its flag and how it was estimated: a staircase's
        reversal average (``protocols.staircase_threshold``), a psi procedure's posterior
        mean (NaN and "no trials" before its first trial)."""
        if isinstance(s, Psi):
            if s.n_trials == 0:
                return math.nan, "no trials", "posterior"
            return s.estimate().threshold_ms, "", "posterior"
        est = staircase_threshold(s.reversal_levels_ms, n_trials=s.n_trials,
                                  last=self.study.reversals_used)
        return est.threshold_ms, est.flag, "reversals"

    def _thresholds(self) -> list[float]:
        return [self._estimate(s)[0] for s in self.inter.staircases]

    def _summary(self) -> dict[str, Any]:
        out = []
        for i, s in enumerate(self.inter.staircases):
            th, flag, how = self._estimate(s)
            out.append({"staircase": i, "condition": self.study.condition_of(i),
                        "trials": s.n_trials,
                        "reversals": s.n_counted_reversals, "finished": s.finished,
                        "finish_reason": s.finish_reason,
                        "threshold_ms": th if math.isfinite(th) else None,
                        "flag": flag, **({"estimate": how} if how != "reversals" else {})})
        return {"trials": self._trial_no, "staircases": out}

    # -- resume ----------------------------------------------------------------------------
    def _rebuild(self) -> None:
        header = read_header(self.folder)
        if header["participant"] != self.participant or header["session"] != self.session:
            raise TrialLogError(self.folder / "session.json",
                                f"is for participant {header['participant']!r} session "
                                f"{header['session']}, not {self.participant!r} "
                                f"{self.session}")
        mine = self.study.to_dict()
        theirs = dict(header["config"])
        with contextlib.suppress(Exception):  # settings added since take their defaults
            theirs = StudyConfig.from_dict(theirs).to_dict()
        mine.pop("seed", None)
        theirs.pop("seed", None)
        diff = _config_difference(theirs, mine)
        if diff:
            raise ConfigError(f"refusing to resume {self.folder}: it was recorded with a "
                              f"different study config ({diff})")
        if header["status"] == "completed":
            raise ConfigError(f"{self.folder}: this session is already complete")
        self.seed = int(header["seeds"]["trials"])
        self.inter = Interleaved(self.study.staircases, seed=self.seed, order=self.study.order)
        self._practice_rng = np.random.default_rng([self.seed, 2])
        log = read_trial_log(self.folder)
        if log.torn is not None:
            self._set_aside_torn(log.torn, log.torn_line)
        path = log.path
        for line, row in enumerate(log.rows, start=2):
            if row["participant"] != self.participant or row["session"] != self.session:
                raise TrialLogError(path, "row is for another participant or session",
                                    line=line, field="participant")
            if row["trial"] != self._trial_no + 1:
                raise TrialLogError(path, f"trial {row['trial']} follows trial "
                                    f"{self._trial_no}", line=line, field="trial")
            if row["phase"] == "practice":
                if self.inter.n_trials:
                    raise TrialLogError(path, "a practice trial after the main trials began",
                                        line=line, field="phase")
                interval = 1 + int(self._practice_rng.integers(2))
                if row["latency_interval"] != interval:
                    raise TrialLogError(path, f"practice interval order {row['latency_interval']}"
                                        f" does not follow from the seed (expected {interval})",
                                        line=line, field="latency_interval")
                self._practice_done += 1
            else:
                nt = self.inter.next_trial()
                expect = {"staircase": nt.staircase, "staircase_trial": nt.staircase_trial,
                          "level_index": nt.level_index, "latency_interval": nt.latency_interval}
                for k, v in expect.items():
                    if row[k] != v:
                        raise TrialLogError(path, f"{k} is {row[k]!r} but the study design "
                                            f"and the trials before it give {v!r}", line=line,
                                            field=k)
                cond = self.study.condition_of(nt.staircase)
                if row.get("condition", "") != cond:
                    raise TrialLogError(path, f"condition is {row.get('condition')!r} but "
                                        f"staircase {nt.staircase} measures "
                                        f"{cond or 'no condition'!r} in session.json",
                                        line=line, field="condition")
                if row["correct"] != (row["response"] == row["latency_interval"]):
                    raise TrialLogError(path, "correct does not match the response", line=line,
                                        field="correct")
                rec = self.inter.update(row["correct"])
                if rec.reversal != row["reversal"] or abs(rec.next_level_ms
                                                          - row["next_latency_ms"]) > 1e-9:
                    raise TrialLogError(path, "the logged staircase step does not follow",
                                        line=line, field="next_latency_ms")
            self._trial_no = row["trial"]
        self._header = header

    def _set_aside_torn(self, torn: str, line: int | None) -> None:
        p = self.folder / TRIALS_FILE
        with open(self.folder / (TRIALS_FILE + ".torn"), "a", encoding="utf-8") as fh:
            fh.write(f"# {_utc()} line {line}: {torn}\n")
            fh.flush()
            os.fsync(fh.fileno())
        size = p.stat().st_size
        with open(p, "r+b") as fh:
            fh.truncate(size - len(torn.encode("utf-8")))
            fh.flush()
            os.fsync(fh.fileno())
        self.notices.append(f"{p}:{line}: the last line was torn (a crash while writing it); "
                            f"it was moved to {TRIALS_FILE}.torn and its trial will be run "
                            "again")

    def resume(self) -> SessionResult:
        """Continue a crashed or aborted session from its log."""
        if not (self.folder / "session.json").exists():
            raise SessionNotFoundError(f"{self.folder}: no session to resume")
        self._rebuild()
        # How the last run ended goes into its resume entry; the header's end fields are
        # the next end's.
        ended: dict[str, Any] = {k: self._header.pop(k) for k in (
            "ended_utc", "abort_reason", "interrupted_by", "last_trial") if k in self._header}
        self._header.setdefault("resumes", []).append(
            {"utc": _utc(), "after_trial": self._trial_no, "notices": list(self.notices),
             "previous_status": self._header.get("status"), **ended})
        self._set_status("running")
        self._writer = TrialLogWriter(self.folder)
        return self._loop(first_text="Welcome back. The session continues where it stopped. "
                                     + self.study.session.instructions)


def run_session(study: StudyConfig, **kwargs: Any) -> SessionResult:
    """Run a new session (see :class:`SessionRunner` for the arguments)."""
    return SessionRunner(study, **kwargs).run()


def resume_session(study: StudyConfig, **kwargs: Any) -> SessionResult:
    """Resume a session from its log (see the module notes)."""
    return SessionRunner(study, **kwargs).resume()
