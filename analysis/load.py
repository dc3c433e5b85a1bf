"""Loading a data directory of sessions, checked, into tables.

A data directory holds ``sub-<participant>/ses-<n>/`` folders in the layout of
:mod:`protocols.schema` (the session runner, ``latency-lab session`` and the simulated studies
all write it). :func:`load_data` reads every session header and trial log with the schema's
own reader, so every row's CRC, type and allowed values are checked, and then checks what only
a whole study shows:

* the folder names agree with the headers, and every row with its header;
* all sessions share one schema version (there is one today; logs of another are refused,
  naming the file and the version, until a converter exists);
* times written in other units are converted to ms and listed (``SessionData.notes``), never
  mixed silently;
* each staircase is replayed from the session's own config and its logged responses, which
  must give exactly the logged levels; the replay gives the reversals.

Nothing is written to the data directory.
"""

from __future__ import annotations

import json
import os
import re
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd

from analysis._errors import DataError
from protocols import StudyConfig, TrialLogError, read_header, read_trial_log
from protocols.psi import ProcedureConfig, Psi, procedure_from_config
from protocols.schema import HEADER_FILE, LOG_VERSION, TRIAL_COLUMNS

__all__ = ["DataError", "SessionData", "StaircaseTrack", "StudyData", "load_data"]

_SUB = re.compile(r"^sub-([A-Za-z0-9_-]+)$")
_SES = re.compile(r"^ses-([0-9]+)$")


@dataclass(frozen=True)
class StaircaseTrack:
    """One staircase of a session, replayed from its config and the logged responses.

    Attributes
    ----------
    index : int
    levels_ms, correct : ndarray
        Level and response of each trial, in order.
    reversal_trials : ndarray of int
        0-based trials (within the staircase) whose response reversed the direction and
        counts as a reversal.
    reversal_levels_ms : ndarray
    finished : bool
        Whether the staircase reached its stopping rule.
    finish_reason : str
    posterior : protocols.psi.PsiEstimate or None
        A psi procedure's posterior threshold (it has no reversals); None for a staircase.
    """

    index: int
    levels_ms: np.ndarray
    correct: np.ndarray
    reversal_trials: np.ndarray
    reversal_levels_ms: np.ndarray
    finished: bool
    finish_reason: str
    #: A psi procedure's posterior (protocols.psi.PsiEstimate); None for a staircase.
    posterior: Any = None


@dataclass
class SessionData:
    """One session: its header, its trials and its replayed staircases.

    Attributes
    ----------
    participant : str
    session : int
    path : Path
        The session folder.
    header : dict
        ``session.json``.
    study : StudyConfig
        The design the session ran.
    trials : pandas.DataFrame
        Every logged trial (practice included), one row each, columns as in
        :data:`protocols.schema.TRIAL_COLUMNS` (crc32 excepted).
    tracks : list of StaircaseTrack
    status : str
        ``completed``, ``aborted`` or ``running`` (crashed and not resumed).
    notes : list of str
        What the reader noticed: unit conversions, a torn last line, an unfinished session.
    warnings : list of str
        What was cut short, each naming its file: a torn last line of the trial log, a session
        that did not complete. ``analyze`` prints them and ``strict=True`` refuses them.
    """

    participant: str
    session: int
    path: Path
    header: dict[str, Any]
    study: StudyConfig
    trials: pd.DataFrame
    tracks: list[StaircaseTrack]
    status: str
    notes: list[str] = field(default_factory=list)
    warnings: list[str] = field(default_factory=list)

    @property
    def main(self) -> pd.DataFrame:
        """The main-phase trials (practice removed)."""
        return self.trials[self.trials["phase"] == "main"]

    @property
    def simulated(self) -> bool:
        """Whether the session is simulated (its header says ``"simulated": true``, as
        ``protocols.simulate_study`` writes it), not a real participant's."""
        return self.header.get("simulated") is True

    @property
    def stimulus_range_ms(self) -> tuple[float, float]:
        """The lowest floor and highest ceiling of the session's staircases."""
        return self.study.stimulus_range_ms

    @property
    def display(self) -> dict[str, Any]:
        """The header's ``display`` (the baseline measurement, the refresh rate, ...)."""
        d = self.header.get("display")
        return d if isinstance(d, dict) else {}

    def _display_ms(self, key: str) -> float | None:
        v = self.display.get(key)
        if isinstance(v, bool) or not isinstance(v, int | float) or not np.isfinite(v):
            return None
        return float(v)

    @property
    def baseline_ms(self) -> float | None:
        """The session's own latency measured before it began (``display.baseline_latency_ms``
        in ``session.json``), None where the header has none."""
        return self._display_ms("baseline_latency_ms")

    @property
    def baseline_iqr_ms(self) -> float | None:
        """The baseline's interquartile range (``display.baseline_iqr_ms``), if recorded."""
        return self._display_ms("baseline_iqr_ms")

    @property
    def refresh_hz(self) -> float | None:
        """The display's refresh rate: measured (``display.display_refresh_hz``) or the video
        mode's (``display.refresh_hz``)."""
        v = self._display_ms("display_refresh_hz")
        return v if v is not None else self._display_ms("refresh_hz")

    @property
    def flagged_trials(self) -> int:
        """Main-phase trials the session flagged (``flags`` not empty: frames dropped beyond
        ``[session] max_dropped_frames``); 0 for logs written before the column existed."""
        if "flags" not in self.trials:
            return 0
        f = self.main["flags"].fillna("").astype(str)
        return int((f != "").sum())


@dataclass
class StudyData:
    """Every session of a data directory.

    Attributes
    ----------
    root : Path
    sessions : list of SessionData
        Sorted by participant, then session.
    truth : dict or None
        ``simulation.json`` of a simulated study (the true thresholds), if present.
    """

    root: Path
    sessions: list[SessionData]
    truth: dict[str, Any] | None = None

    @property
    def trials(self) -> pd.DataFrame:
        """All trials of all sessions in one table."""
        return pd.concat([s.trials for s in self.sessions], ignore_index=True)

    @property
    def participants(self) -> list[str]:
        return sorted({s.participant for s in self.sessions})

    @property
    def notes(self) -> list[str]:
        return [f"sub-{s.participant}/ses-{s.session}: {n}" for s in self.sessions
                for n in s.notes]

    @property
    def warnings(self) -> list[str]:
        """Every session's :attr:`SessionData.warnings`, one line each, naming the file; and
        :attr:`pooling`, where simulated participants are pooled with real ones."""
        pooled = self.pooling
        return [w for s in self.sessions for w in s.warnings] + ([pooled] if pooled else [])

    @property
    def simulated_participants(self) -> list[str]:
        """The participants with a simulated session (:attr:`SessionData.simulated`)."""
        return sorted({s.participant for s in self.sessions if s.simulated})

    @property
    def pooling(self) -> str | None:
        """The warning that simulated participants are pooled with real ones, or None."""
        sim = self.simulated_participants
        real = sorted({s.participant for s in self.sessions if not s.simulated})
        if not (sim and real):
            return None

        def some(ids: list[str]) -> str:
            return ", ".join(ids[:4]) + (f" and {len(ids) - 4} more" if len(ids) > 4 else "")

        return (f"{self.root}: pools {len(sim)} simulated participant"
                f"{'s' if len(sim) != 1 else ''} ({some(sim)}) with {len(real)} real "
                f"participant{'s' if len(real) != 1 else ''} ({some(real)}): their "
                f"session.json says \"simulated\": true; analyse real and simulated data "
                f"apart")


def _replay(cfgs: list[ProcedureConfig], main: pd.DataFrame, path: Path
            ) -> list[StaircaseTrack]:
    tracks = []
    for i, cfg in enumerate(cfgs):
        rows = main[main["staircase"] == i].sort_values("staircase_trial")
        if not rows.empty and not np.array_equal(rows["staircase_trial"].to_numpy(),
                                                 np.arange(len(rows))):
            raise DataError(f"{path}: staircase {i}'s trials are not numbered 0, 1, 2, ... "
                            f"(a trial is missing or duplicated)")
        s = procedure_from_config(cfg)
        levels = rows["latency_ms"].to_numpy(np.float64)
        correct = rows["correct"].to_numpy(bool)
        idx = rows["level_index"].to_numpy(np.int64)
        for j in range(len(rows)):
            if s.finished:
                raise DataError(f"{path}: staircase {i} has trials after it finished "
                                f"({s.finish_reason}), from its trial {j}")
            if s.level_index != idx[j] or abs(s.level - levels[j]) > 1e-9:
                raise DataError(
                    f"{path}: staircase {i} trial {j} was logged at {levels[j]:g} ms (index "
                    f"{idx[j]}) but its config and the responses before it give "
                    f"{s.level:g} ms (index {s.level_index}): the log does not belong to "
                    f"this config")
            s.update(bool(correct[j]))
        rev = [r for r in s.reversals if r.counted]
        tracks.append(StaircaseTrack(
            i, levels, correct, np.array([r.trial for r in rev], np.int64),
            np.array([r.level_ms for r in rev], np.float64), s.finished,
            s.finish_reason or "",
            s.estimate() if isinstance(s, Psi) and s.n_trials else None))
    return tracks


def _check_conditions(study: StudyConfig, rows: list[dict[str, Any]], log_path: Any,
                      header_path: Path) -> None:
    """Every main-phase row names the condition that ``session.json``'s ``[[conditions]]``
    give its staircase ("" without conditions; practice rows are not checked)."""
    names = tuple(getattr(study, "condition_names", ()) or ())
    of = getattr(study, "condition_of", None)
    n = len(study.staircases)
    for i, r in enumerate(rows, start=2):
        got = str(r.get("condition") or "")
        if r.get("phase") != "main":
            continue
        st = int(r["staircase"])
        want = str(of(st)) if callable(of) and 0 <= st < n else ""
        if got != want:
            known = (f"its [[conditions]] are {', '.join(names)}" if names
                     else "it has no [[conditions]]")
            raise TrialLogError(
                log_path, f"the row's condition {got!r} does not match {header_path} "
                f"(config.conditions gives staircase {st} the condition {want!r}; {known}): "
                "the log and its session.json disagree; analyse the session with the "
                "session.json it was recorded with", line=i, field="condition")


def _load_session(folder: Path, participant: str, session: int) -> SessionData:
    header = read_header(folder)
    if str(header["participant"]) != participant or int(header["session"]) != session:
        raise DataError(f"{folder / HEADER_FILE}: the header is for participant "
                        f"{header['participant']!r} session {header['session']}, but the "
                        f"folder is sub-{participant}/ses-{session}")
    try:
        study = StudyConfig.from_dict(header["config"])
    except (KeyError, TypeError, ValueError) as e:
        raise DataError(f"{folder / HEADER_FILE}: the study config in the header is not "
                        f"valid ({e})") from None
    log = read_trial_log(folder, convert_units=True)
    notes = [f"converted {c}" for c in log.conversions]
    warnings: list[str] = []
    if log.torn is not None:
        notes.append(f"the last line ({log.torn_line}) was torn by a crash and is ignored")
        warnings.append(f"{log.path}: the last line ({log.torn_line}) is torn (cut off by a "
                        "crash mid-write) and is ignored")
    status = str(header.get("status", ""))
    if status != "completed":
        notes.append(f"the session is {status or 'of unknown status'}; its trials are used")
        warnings.append(f"{folder / HEADER_FILE}: the session is "
                        f"{status or 'of unknown status'}, not completed; its "
                        f"{len(log.rows)} logged trials are used")
    cols = [c[0] for c in TRIAL_COLUMNS[:-1]]
    df = pd.DataFrame(log.rows, columns=cols)
    for i, r in enumerate(log.rows, start=2):
        if str(r["participant"]) != participant or int(r["session"]) != session:
            raise TrialLogError(log.path, f"the row is for participant {r['participant']!r} "
                                f"session {r['session']}, not the session's", line=i,
                                field="participant")
    _check_conditions(study, log.rows, log.path, folder / HEADER_FILE)
    df["participant"] = df["participant"].astype(str)
    tracks = _replay(list(study.staircases), df[df["phase"] == "main"], folder)
    return SessionData(participant, session, folder, header, study, df, tracks, status, notes,
                       warnings)


def load_data(data_dir: str | os.PathLike[str], *,
              progress: Callable[[int, int], Any] | None = None) -> StudyData:
    """Read and check every session of ``data_dir`` (see the module notes).

    Parameters
    ----------
    data_dir : path-like
    progress : callable, optional
        Called with ``(done, total)`` sessions.

    Raises
    ------
    DataError
        No such directory, no sessions in it, sessions of different schema versions, folders
        that do not match their headers, logs that do not match their configs.
    protocols.TrialLogError
        A malformed header or trial log, naming the file, line and field.
    """
    root = Path(data_dir)
    if not root.is_dir():
        raise DataError(f"{root}: no such data directory")
    found: list[tuple[str, int, Path]] = []
    for sub in sorted(root.iterdir()):
        m = _SUB.match(sub.name)
        if not (m and sub.is_dir()):
            continue
        for ses in sorted(sub.iterdir()):
            n = _SES.match(ses.name)
            if n and ses.is_dir() and (ses / HEADER_FILE).exists():
                found.append((m.group(1), int(n.group(1)), ses))
    if not found:
        raise DataError(f"{root}: no sessions found (expected sub-<participant>/ses-<n>/ "
                        f"folders holding {HEADER_FILE} and trials.csv)")
    versions: dict[Any, Path] = {}
    for _, _, ses in found:
        try:
            v = json.loads((ses / HEADER_FILE).read_text(encoding="utf-8")).get("version")
        except (ValueError, OSError, AttributeError):
            continue  # read_header names the problem below
        versions.setdefault(v, ses)
    if len(versions) > 1:
        listed = ", ".join(f"version {v!r} ({p})" for v, p in versions.items())
        raise DataError(f"{root}: sessions of different log schema versions cannot be "
                        f"analysed together: {listed}; this version reads {LOG_VERSION}")
    sessions = []
    for i, (p, s, ses) in enumerate(found):
        sessions.append(_load_session(ses, p, s))
        if progress is not None:
            progress(i + 1, len(found))
    truth = None
    sim = root / "simulation.json"
    if sim.exists():
        try:
            truth = json.loads(sim.read_text(encoding="utf-8"))
        except ValueError as e:
            raise DataError(f"{sim}: not valid JSON ({e})") from None
    return StudyData(root, sorted(sessions, key=lambda d: (d.participant, d.session)), truth)
