"""Which estimates the group statistics use: explicit exclusions and flagged estimates.

Group statistics (``summary.csv``, ``learning.csv``, the reports' group lines) use the
estimates of staircase ``all``, less:

* **explicit exclusions**: participants (``--exclude P01,P03``), sessions
  (``--exclude-sessions sub-P01/ses-2``) and the entries of an exclusions file
  (``--exclusions FILE``), each with its reason;
* **flagged estimates** (:mod:`analysis.flags`): by default every estimate with a flag;
  ``--exclude-flags CODE,...`` leaves out only those with one of these flags, and
  ``--include-flagged`` none;
* estimates that do not exist (a reversal threshold of staircases without reversals).

Every row of ``thresholds.csv`` says in ``excluded`` why the group left it out ("" where it
is used), and the reports list them.

An exclusions file is TOML::

    [[exclude]]
    participant = "P01"
    reason = "fell asleep"

    [[exclude]]
    participant = "P03"
    session = 2            # this session only; without it, every session
    reason = "the headset slipped"

or CSV with the columns ``participant,session,reason`` (``session`` empty: every session).
Every participant and session it names must be in the data: one that is not is an error that
names the file and the entry, before anything is written.
"""

from __future__ import annotations

import csv
import io
import os
import tomllib
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import pandas as pd

from analysis._errors import AnalysisInputError, DataError
from analysis.flags import FLAGS, flag_codes
from analysis.load import StudyData

__all__ = ["Exclusion", "Exclusions", "load_exclusions", "mark_excluded"]

_KEYS = ("participant", "session", "reason")


@dataclass(frozen=True)
class Exclusion:
    """One explicit exclusion: a participant (``session`` None: every session) or a session.

    ``source`` says where it came from (``--exclude``, a file and its entry), for messages.
    """

    participant: str
    session: int | None = None
    reason: str = ""
    source: str = ""

    @property
    def label(self) -> str:
        return (f"sub-{self.participant}" if self.session is None
                else f"sub-{self.participant}/ses-{self.session}")


@dataclass(frozen=True)
class Exclusions:
    """What the group statistics leave out (see the module notes).

    Attributes
    ----------
    entries : tuple of Exclusion
        Explicit exclusions.
    flags : tuple of str or None
        The flag codes that exclude an estimate; None: every flag.
    include_flagged : bool
        Keep flagged estimates (unless ``flags`` names one of theirs).
    """

    entries: tuple[Exclusion, ...] = ()
    flags: tuple[str, ...] | None = None
    include_flagged: bool = False
    _by: dict[tuple[str, int | None], Exclusion] = field(default_factory=dict, repr=False,
                                                         compare=False)

    def __post_init__(self) -> None:
        if self.flags is not None:
            bad = [f for f in self.flags if f not in FLAGS]
            if bad:
                raise AnalysisInputError(f"--exclude-flags {bad[0]!r}: no such flag; the flags "
                                         f"are {', '.join(FLAGS)}")
        for e in self.entries:
            self._by.setdefault((e.participant, e.session), e)

    def excluding_codes(self) -> set[str] | None:
        """The flag codes that exclude (None: any flag)."""
        if self.flags is not None:
            return set(self.flags)
        return set() if self.include_flagged else None

    def check(self, study: StudyData) -> None:
        """Refuse an exclusion naming a participant or session that is not in ``study``."""
        have = {(s.participant, s.session) for s in study.sessions}
        people = sorted({p for p, _ in have})
        for e in self.entries:
            if e.participant not in people:
                raise DataError(f"{e.source}: participant {e.participant!r} is not in "
                                f"{study.root} (its participants: {', '.join(people)}); fix "
                                f"the exclusion")
            if e.session is not None and (e.participant, e.session) not in have:
                ses = sorted(s for p, s in have if p == e.participant)
                raise DataError(f"{e.source}: {e.label} is not in {study.root} (sub-"
                                f"{e.participant} has sessions {', '.join(map(str, ses))}); "
                                f"fix the exclusion")

    def why(self, participant: str, session: int, flags: str, threshold: Any) -> str:
        """Why the group leaves out this estimate ("" where it uses it)."""
        e = self._by.get((participant, None)) or self._by.get((participant, session))
        if e is not None:
            return f"excluded: {e.label}" + (f" ({e.reason})" if e.reason else "")
        if threshold is None or pd.isna(threshold):
            return "no estimate"
        codes = flag_codes(flags)
        which = self.excluding_codes()
        hit = codes if which is None else [c for c in codes if c in which]
        if hit:
            return "flagged: " + ", ".join(dict.fromkeys(hit))
        return ""


def _entry(d: dict[str, Any], where: str) -> Exclusion:
    unknown = sorted(set(d) - set(_KEYS))
    if unknown:
        raise DataError(f"{where}: unknown key {unknown[0]!r}; an exclusion has "
                        f"{', '.join(_KEYS)}")
    p = d.get("participant")
    if p is None or str(p).strip() == "":
        raise DataError(f"{where}: no participant; every exclusion names one")
    p = str(p).strip().removeprefix("sub-")
    s = d.get("session")
    ses: int | None = None
    if s is not None and str(s).strip() != "":
        try:
            ses = int(str(s).strip().removeprefix("ses-"))
        except ValueError:
            raise DataError(f"{where}: session {s!r} is not a session number") from None
    return Exclusion(p, ses, str(d.get("reason") or "").strip(), where)


def load_exclusions(path: str | os.PathLike[str]) -> list[Exclusion]:
    """Read an exclusions file (TOML, or CSV by its ``.csv`` name; see the module notes)."""
    p = Path(path)
    try:
        text = p.read_text(encoding="utf-8")
    except FileNotFoundError:
        raise DataError(f"{p}: no such exclusions file (--exclusions)") from None
    except (OSError, UnicodeDecodeError) as e:
        raise DataError(f"{p}: cannot read the exclusions file ({e})") from None
    out = []
    if p.suffix.lower() == ".csv":
        reader = csv.DictReader(io.StringIO(text))
        names = [n.strip() for n in reader.fieldnames or []]
        if "participant" not in names:
            raise DataError(f"{p}: no participant column; an exclusions CSV has the header "
                            f"row participant,session,reason")
        for i, r in enumerate(reader, start=2):
            out.append(_entry({k.strip(): v for k, v in r.items() if k is not None},
                              f"{p}:{i}"))
        return out
    try:
        doc = tomllib.loads(text)
    except (tomllib.TOMLDecodeError, RecursionError) as e:
        raise DataError(f"{p}: not valid TOML ({e})") from None
    unknown = sorted(set(doc) - {"exclude"})
    if unknown:
        raise DataError(f"{p}: unknown key {unknown[0]!r}; an exclusions file holds "
                        f"[[exclude]] tables")
    items = doc.get("exclude", [])
    if not isinstance(items, list) or not all(isinstance(x, dict) for x in items):
        raise DataError(f"{p}: exclude must be [[exclude]] tables")
    for i, d in enumerate(items, start=1):
        out.append(_entry(d, f"{p}: [[exclude]] {i}"))
    return out


def mark_excluded(thresholds: pd.DataFrame, exclusions: Exclusions) -> pd.DataFrame:
    """``thresholds`` with its ``excluded`` column filled in for the rows of staircase
    ``all``, which the group statistics use (see :meth:`Exclusions.why`); None (``n/a``) for
    the other rows."""
    thr = thresholds.copy()
    thr["excluded"] = [exclusions.why(str(r["participant"]), int(r["session"]),
                                      r["flags"], r["threshold_ms"])
                       if str(r["staircase"]) == "all" else None
                       for r in thr.to_dict("records")]
    return thr
