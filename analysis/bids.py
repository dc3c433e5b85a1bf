"""A BIDS-style behavioural export of a study's trial logs.

Writes, into the report directory (BIDS 1.9, "beh" data type):

``dataset_description.json``, ``participants.tsv`` + ``participants.json``
    The dataset and its participants (with the number of sessions each, and ``simulated``:
    ``true`` for a simulated participant, ``false`` for a real one, ``mixed`` for one with
    both kinds of session; a session is simulated when its ``session.json`` says
    ``"simulated": true``).
``sub-<label>/ses-<n>/beh/sub-<label>_ses-<n>_task-latency_beh.tsv``
    One row per trial: ``onset`` (s from the session's first trial) and then the trial-log
    columns, tab-separated, ``n/a`` where a value was not measured.
``..._beh.json``
    The sidecar: every column's description, its units and, for coded columns, its levels;
    plus the task, the software and the session's study config.

BIDS labels are alphanumeric, so a participant ID such as ``P-01`` becomes ``P01``; two IDs
that would collide are refused.
"""

from __future__ import annotations

import json
import math
import os
import re
from pathlib import Path
from typing import Any

import numpy as np

from analysis._errors import DataError
from analysis.load import StudyData
from labio import write_text_atomic
from protocols.schema import TRIAL_COLUMNS

__all__ = ["BIDS_VERSION", "TASK", "bids_label", "export_bids"]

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
    if v is None or (isinstance(v, float) and math.isnan(v)):
        return "n/a"
    if isinstance(v, bool | np.bool_):
        return "1" if v else "0"
    if isinstance(v, float):
        return repr(float(v))
    if isinstance(v, np.integer):
        return str(int(v))
    return str(v)


def _sidecar(header: dict[str, Any]) -> dict[str, Any]:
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
            d["Description"] += " (in the source data directory)"
        cols[name] = d
    return {
        "TaskName": TASK,
        "TaskDescription": "Two-interval forced choice: which of two intervals showed the "
                           "display with injected latency; interleaved 2-down-1-up "
                           "staircases set the latency.",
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


def export_bids(study: StudyData, out_dir: str | os.PathLike[str]) -> dict[str, Path]:
    """Write the export (see the module notes); returns the files by role."""
    out = Path(out_dir)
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
    names = ["onset"] + [c[0] for c in TRIAL_COLUMNS[:-1]]
    for sd in study.sessions:
        lab = labels[sd.participant]
        stem = f"sub-{lab}_ses-{sd.session}_task-{TASK}_beh"
        folder = out / f"sub-{lab}" / f"ses-{sd.session}" / "beh"
        t0 = int(sd.trials["t_trial_start_ns"].min()) if len(sd.trials) else 0
        lines = ["\t".join(names)]
        for r in sd.trials.to_dict("records"):
            onset = (int(r["t_trial_start_ns"]) - t0) / 1e9
            lines.append("\t".join([_cell(onset)] + [_cell(r[c]) for c in names[1:]]))
        files[f"{stem}.tsv"] = write_text_atomic(folder / f"{stem}.tsv", "\n".join(lines) + "\n")
        files[f"{stem}.json"] = write_text_atomic(folder / f"{stem}.json",
                                       json.dumps(_sidecar(sd.header), indent=2) + "\n")
    return files
