"""A BIDS export of a study's trial logs: a dataset of its own that the BIDS validator passes.

Writes, into its own root (``REPORT_DIR/bids/`` under ``latency-lab analyze``, or
``--bids-out DIR``; a new or empty folder), BIDS 1.9 with the "beh" data type:

``dataset_description.json``, ``README``
    The dataset, and what it holds in words.
``participants.tsv`` + ``participants.json``
    The dataset and its participants (with the number of sessions each, and ``simulated``:
    ``true`` for a simulated participant, ``false`` for a real one, ``mixed`` for one with
    both kinds of session; a session is simulated when its ``session.json`` says
    ``"simulated": true``).
``sub-<label>/ses-<n>/beh/sub-<label>_ses-<n>_task-latency_beh.tsv``
    One row per trial: ``onset`` (s from the session's first trial) and then the trial-log
    columns, tab-separated, ``n/a`` wherever a value is missing (never an empty cell).
``..._beh.json``
    The sidecar: every column's description, its units and, for coded columns, its levels;
    plus the task, the instructions, the software and the session's study config.
``sourcedata/sub-<label>/ses-<n>/traces/``
    The per-interval tracker traces that the session recorded (``latency-lab session``
    does; ``simulate`` and ``demo`` sessions record none), copied; ``trace_interval1`` and
    ``trace_interval2`` name them relative to the dataset's root. Where a session has no
    trace files those columns are left out of its table, so no path points nowhere; a
    single missing file is ``n/a``. ``sourcedata/`` is outside what BIDS validates.
``.bidsignore``
    Only where files that are not BIDS must sit in the root (``bidsignore``: e.g. an
    output folder's manifest).

BIDS labels are alphanumeric, so a participant ID such as ``P-01`` becomes ``P01``; two IDs
that would collide are refused.
"""

from __future__ import annotations

import json
import math
import os
import re
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd

from analysis._errors import DataError
from analysis.load import SessionData, StudyData
from labio import write_atomic, write_text_atomic
from protocols.schema import TRIAL_COLUMNS

__all__ = ["BIDS_VERSION", "TASK", "bids_label", "check_bids_dir", "export_bids"]

_TRACES = ("trace_interval1", "trace_interval2")

BIDS_VERSION = "1.9.0"
TASK = "latency"

_UNITS = {"ms": "ms", "px": "pixel", "ns": "ns"}
_LEVELS = {
    "phase": {"practice": "practice trial (not used by the staircases)",
              "main": "main trial"},
    "correct": {"1": "the response named the latency interval", "0": "it did not"},
    "reversal": {"1": "this response reversed its staircase", "0": "it did not"},
    "latency_interval": {"1": "first interval", "2": "second interval"},
    "response": {"1": "first interval", "2": "second interval"},
}


def bids_label(participant: str) -> str:
    """The alphanumeric BIDS label of a participant ID (``P-01`` -> ``P01``)."""
    lab = re.sub(r"[^A-Za-z0-9]", "", participant)
    if not lab:
        raise DataError(f"participant ID {participant!r} has no letters or digits for a BIDS "
                        f"label")
    return lab


def _cell(v: Any) -> str:
    if v is None or (isinstance(v, float) and math.isnan(v)) or v is pd.NA or v == "":
        return "n/a"
    if isinstance(v, bool | np.bool_):
        return "1" if v else "0"
    if isinstance(v, float):
        return repr(float(v))
    if isinstance(v, np.integer):
        return str(int(v))
    return str(v)


def _condition_column(header: dict[str, Any]) -> dict[str, Any]:
    """The sidecar of ``condition``: its levels, each condition with what it sets, from the
    session's study config (``[[conditions]]``)."""
    cfg = header.get("config")
    conds = cfg.get("conditions") if isinstance(cfg, dict) else None
    d: dict[str, Any] = {
        "LongName": "Experimental condition",
        "Description": "the trial's condition, a [[conditions]] name of the study config; "
                       "n/a: a practice trial, or a study without conditions"}
    levels = {}
    for c in conds if isinstance(conds, list) else []:
        if not isinstance(c, dict) or "name" not in c:
            continue
        sets = [f"{k} {json.dumps(v, sort_keys=True)}" for k, v in sorted(c.items())
                if k not in ("name", "staircases") and v not in (None, [], {}, "")]
        levels[str(c["name"])] = (f"condition {c['name']}"
                                  + (f": {'; '.join(sets)}" if sets else "")
                                  + (f" (staircases {', '.join(map(str, c['staircases']))})"
                                     if isinstance(c.get("staircases"), list) else ""))
    if levels:
        d["Levels"] = levels
    return d


def _sidecar(header: dict[str, Any], names: list[str]) -> dict[str, Any]:
    cols: dict[str, Any] = {
        "onset": {"LongName": "Trial onset", "Description": "Time of the trial's first "
                  "interval, from the session's first trial", "Units": "s"},
    }
    for name, kind, desc in TRIAL_COLUMNS[:-1]:
        d: dict[str, Any] = {"Description": desc}
        unit = name.rsplit("_", 1)[-1]
        if unit in _UNITS and kind != "str":
            d["Units"] = _UNITS[unit]
        if name in _LEVELS:
            d["Levels"] = _LEVELS[name]
        if name.startswith("trace_"):
            d["Description"] = (f"{d['Description'].split(',')[0]}: a file under sourcedata/, "
                                f"relative to the dataset's root")
        if name == "condition":
            d = _condition_column(header)
        if name in names:
            cols[name] = d
    return {
        "TaskName": TASK,
        "TaskDescription": "Two-interval forced choice: which of two intervals showed the "
                           "display with injected latency; interleaved 2-down-1-up "
                           "staircases set the latency.",
        "Instructions": "In each trial the display is shown twice; one of the two intervals "
                        "has extra latency. Answer which interval it was (1 or 2).",
        "SoftwareName": "latency-lab",
        "SoftwareVersion": header.get("software_version", "unknown"),
        "SessionStatus": header.get("status"),
        "StudyConfig": header.get("config"),
        **cols,
    }


def _simulated(study: StudyData, participant: str) -> str:
    """``true``, ``false`` or ``mixed``: the participant's sessions are simulated."""
    kinds = {s.header.get("simulated") is True for s in study.sessions
             if s.participant == participant}
    return "mixed" if len(kinds) > 1 else "true" if kinds == {True} else "false"


def check_bids_dir(path: str | os.PathLike[str]) -> None:
    """Refuse a BIDS root that exists and is not an empty folder (nothing is written)."""
    p = Path(path)
    if p.exists() and (not p.is_dir() or any(p.iterdir())):
        raise DataError(f"{p}: the BIDS export needs a new or empty folder, and this one "
                        f"{'is not a folder' if not p.is_dir() else 'is not empty'}; choose "
                        f"another folder for it")


def _readme(study: StudyData, traced: int) -> str:
    n_p, n_s = len(study.participants), len(study.sessions)
    sim = study.simulated_participants
    return "\n".join([
        f"latency-lab study ({study.root.name})",
        "",
        f"Behavioural data of {n_p} participant{'s' if n_p != 1 else ''} in {n_s} "
        f"session{'s' if n_s != 1 else ''} of a latency-perception experiment: in each "
        "two-interval forced-choice trial one interval showed the display with injected "
        "latency, and the participant said which. Interleaved 2-down-1-up staircases set the "
        "latency. Exported from the latency-lab trial logs by `latency-lab analyze`.",
        "",
        "* participants.tsv: one row per participant; `simulated` says whether the "
        "participant is simulated (latency-lab simulate or demo) rather than a person."
        + (f" Simulated here: {', '.join(sim)}." if sim else ""),
        "* sub-<label>/ses-<n>/beh/*_beh.tsv: one row per trial (practice included, column "
        "`phase`), `onset` in seconds from the session's first trial; the sidecar JSON "
        "describes every column, its units and levels, and holds the session's study config.",
        "* Times are in ms unless a column's Units say otherwise; `n/a` marks a value that "
        "was not measured or does not apply.",
        (f"* sourcedata/: the tracker trace of each interval ({traced} session"
         f"{'s' if traced != 1 else ''} recorded them), named by the `trace_interval1` and "
         "`trace_interval2` columns relative to the dataset's root."
         if traced else "* No session recorded per-interval tracker traces (simulated and "
         "demo sessions do not), so the trace columns are left out."),
        "",
    ])


def _copy_traces(sd: SessionData, out: Path, lab: str) -> dict[str, str]:
    """Copy the session's trace files under ``sourcedata/``; the logged path -> the new one."""
    found: dict[str, str] = {}
    for col in _TRACES:
        if col not in sd.trials:
            continue
        for v in sd.trials[col]:
            if not isinstance(v, str) or not v or v in found:
                continue
            src = sd.path / v
            if not src.is_file():
                continue
            rel = Path("sourcedata") / f"sub-{lab}" / f"ses-{sd.session}" / v
            write_atomic(out / rel, src.read_bytes())
            found[v] = rel.as_posix()
    return found


def export_bids(study: StudyData, out_dir: str | os.PathLike[str], *,
                bidsignore: Sequence[str] = ()) -> dict[str, Path]:
    """Write the export (see the module notes) into ``out_dir``; returns the files by role.

    Parameters
    ----------
    study : StudyData
    out_dir : path-like
        The BIDS root: a new or empty folder (anything else is refused, nothing written).
    bidsignore : sequence of str
        Patterns of files in the root that are not BIDS, for a ``.bidsignore``.
    """
    out = Path(out_dir)
    check_bids_dir(out)
    labels: dict[str, str] = {}
    for p in study.participants:
        lab = bids_label(p)
        if lab in labels.values():
            other = next(k for k, v in labels.items() if v == lab)
            raise DataError(f"participants {other!r} and {p!r} both map to the BIDS label "
                            f"{lab!r}")
        labels[p] = lab
    files: dict[str, Path] = {}
    files["dataset_description"] = write_text_atomic(out / "dataset_description.json", json.dumps({
        "Name": f"latency-lab study ({study.root.name})", "BIDSVersion": BIDS_VERSION,
        "DatasetType": "raw",
        "GeneratedBy": [{"Name": "latency-lab", "Description": "latency-lab analyze"}],
    }, indent=2) + "\n")
    n_ses = {p: sum(1 for s in study.sessions if s.participant == p) for p in labels}
    table = "participant_id\tsource_id\tn_sessions\tsimulated\n" + "".join(
        f"sub-{labels[p]}\t{p}\t{n_ses[p]}\t{_simulated(study, p)}\n" for p in labels)
    files["participants"] = write_text_atomic(out / "participants.tsv", table)
    files["participants_json"] = write_text_atomic(out / "participants.json", json.dumps({
        "participant_id": {"Description": "BIDS participant label"},
        "source_id": {"Description": "participant ID in the latency-lab data directory"},
        "n_sessions": {"Description": "sessions in the data directory"},
        "simulated": {"Description": "whether the participant is simulated (latency-lab "
                                     "simulate or demo) rather than a real person",
                      "Levels": {"true": "every session is simulated",
                                 "false": "a real participant: no session is simulated",
                                 "mixed": "some sessions are simulated, some are not"}},
    }, indent=2) + "\n")
    traced = 0
    for sd in study.sessions:
        lab = labels[sd.participant]
        stem = f"sub-{lab}_ses-{sd.session}_task-{TASK}_beh"
        folder = out / f"sub-{lab}" / f"ses-{sd.session}" / "beh"
        moved = _copy_traces(sd, out, lab)
        traced += bool(moved)
        names = ["onset"] + [c[0] for c in TRIAL_COLUMNS[:-1]
                             if moved or c[0] not in _TRACES]
        t0 = int(sd.trials["t_trial_start_ns"].min()) if len(sd.trials) else 0
        lines = ["\t".join(names)]
        for r in sd.trials.to_dict("records"):
            onset = (int(r["t_trial_start_ns"]) - t0) / 1e9
            cells = [moved.get(r[c]) if c in _TRACES else r[c] for c in names[1:]]
            lines.append("\t".join([_cell(onset)] + [_cell(v) for v in cells]))
        files[f"{stem}.tsv"] = write_text_atomic(folder / f"{stem}.tsv", "\n".join(lines) + "\n")
        files[f"{stem}.json"] = write_text_atomic(folder / f"{stem}.json",
                                       json.dumps(_sidecar(sd.header, names), indent=2) + "\n")
    files["README"] = write_text_atomic(out / "README", _readme(study, traced))
    if bidsignore:
        files[".bidsignore"] = write_text_atomic(out / ".bidsignore",
                                                 "".join(f"{b}\n" for b in bidsignore))
    return files
