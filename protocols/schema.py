"""The trial-log schema: one module that the session runner writes and ``analysis`` reads.

Data layout
-----------
A session lives in ``DATA_DIR/sub-<participant>/ses-<session>/``:

``session.json``
    The session header: format and version, participant, session, the full study config and
    its hash, software version, seeds, display mode, host, start and end times, status
    (``running``, ``completed``, ``aborted``, or ``interrupted`` by a signal, named in
    ``interrupted_by``), ``ended_utc`` and ``last_trial`` (the last trial in the log) once it
    ended, and ``resumes``. Rewritten atomically (write, fsync, rename). Its ``display``
    holds the presenter's record, with ``stimulus`` (the light field: ``kind`` builtin, npy,
    folder or pair, its ``path`` and ``sha256``, ``shape``, ``lightfield_geometry``) and
    ``geometry`` (``video_mode``, ``pixel_clock_hz``, ``viewing_distance_m``,
    ``capture_z_m``, ``display_width_m``, ``pixel_pitch_m``, ``host_phase_ns``, ...); a header
    written before they were recorded lacks them (:func:`header_stage` reads either).
``trials.csv``
    The trial log: a header line, then one row per trial, appended, each row flushed and
    fsynced before the next trial starts. Columns are listed in :data:`TRIAL_COLUMNS` (units
    in the names); the last column, ``crc32``, is the CRC-32 of the row's other fields joined
    by commas (8 lower-case hex digits), so that any corrupted row is detected.
``traces/``
    Each interval's tracker trace (``trial-0001_int-1.trace.csv``), replayable with
    ``latency-lab replay``.

Reading (:func:`read_trial_log`) checks every row: field count, types, allowed values and the
CRC. A last line without its line end (torn by a crash mid-write) is reported separately; a
corrupt earlier line raises :class:`TrialLogError` naming the line. A header with missing or
unknown columns is refused, naming them all. Times written in another unit (a column
``latency_s`` or ``rt_us`` where the schema has ``latency_ms`` and ``rt_ms``) are refused as
well, unless the reader asks for ``convert_units=True`` (as ``analysis`` does): then they are
converted to the schema's unit and each conversion is listed in :attr:`TrialLog.conversions`,
so that nothing is mixed silently. The session runner never converts: it must not append
rows in one unit to a log in another.

Logs written before the per-interval frame-timing columns and the condition
(:data:`ADDED_COLUMNS`: ``frames_presented_interval1`` ... ``repeats``, ``condition``) existed
are still version 1 and read whole: those columns read as empty, and ``--resume`` appends rows
in the log's own columns.
"""

from __future__ import annotations

import importlib.metadata
import json
import math
import os
import zlib
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from labio import fsync_dir, write_text_atomic
from protocols._errors import ProtocolInputError, TrialLogError

__all__ = [
    "ADDED_COLUMNS",
    "HEADER_FILE",
    "LOG_FORMAT",
    "LOG_VERSION",
    "TRIALS_FILE",
    "TRIAL_COLUMNS",
    "TrialLog",
    "TrialLogError",
    "TrialLogWriter",
    "header_stage",
    "read_header",
    "read_trial_log",
    "session_dir",
    "software_version",
    "write_header",
]

LOG_FORMAT = "latency-lab-session"
LOG_VERSION = 1
HEADER_FILE = "session.json"
TRIALS_FILE = "trials.csv"

#: (name, type, description). Types: "int", "int?" and "float?" (may be empty: not
#: measured), "float",
#: "str", "bool" (0/1), "interval" (1/2), "phase" (practice/main).
TRIAL_COLUMNS: tuple[tuple[str, str, str], ...] = (
    ("participant", "str", "participant ID"),
    ("session", "int", "session number"),
    ("trial", "int", "1-based trial number in the session, practice included"),
    ("phase", "phase", "practice or main"),
    ("staircase", "int", "0-based staircase index; -1 for practice"),
    ("staircase_trial", "int", "0-based trial number within the staircase; -1 for practice"),
    ("level_index", "int", "the level on the staircase grid (level = index x base step)"),
    ("latency_ms", "float", "injected latency requested for the latency interval"),
    ("measured_latency_ms", "float?", "latency measured in the latency interval"),
    ("measured_reference_ms", "float?", "latency measured in the reference interval"),
    ("latency_interval", "interval", "which interval (1 or 2) held the latency"),
    ("response", "interval", "the interval the participant chose"),
    ("correct", "bool", "1 if the response named the latency interval"),
    ("rt_ms", "float?", "response time from the response prompt"),
    ("reversal", "bool", "1 if this response reversed the staircase"),
    ("step_ms", "float", "signed step applied after this trial (0: none)"),
    ("next_latency_ms", "float", "the staircase's next level"),
    ("swim_latency_px", "float?", "RMS swim measured in the latency interval"),
    ("swim_reference_px", "float?", "RMS swim measured in the reference interval"),
    ("t_trial_start_ns", "int", "host monotonic clock at the first interval's onset"),
    ("t_response_ns", "int", "host monotonic clock at the response"),
    ("trace_interval1", "str", "interval 1's tracker trace, relative to the session folder"),
    ("trace_interval2", "str", "interval 2's tracker trace, relative to the session folder"),
    *(col for i in (1, 2) for col in (
        (f"frames_presented_interval{i}", "int?",
         f"frames (or frameslices) presented in interval {i}"),
        (f"frames_missed_interval{i}", "int?",
         f"frames or slices of interval {i} done after their deadline"),
        (f"present_lag_median_ms_interval{i}", "float?",
         f"median presentation lag in interval {i} (present done minus simulated photon time)"),
        (f"present_lag_p95_ms_interval{i}", "float?",
         f"95th percentile of the presentation lag in interval {i}"),
        (f"present_mode_interval{i}", "str",
         f"how interval {i} was presented (vsync, frameslices:N, headless, simulated)"),
    )),
    ("flags", "str", "why the trial is suspect, ';'-separated (dropped_frames:interval1, ...); "
                     "empty: none"),
    ("repeats", "int?", "times the trial's intervals were presented again before the "
                        "response because frames dropped (repeat_dropped)"),
    ("condition", "str", "the trial's condition (its [[conditions]] name); empty: the study "
                         "has none, or a practice trial"),
    ("crc32", "crc", "CRC-32 of the other fields"),
)
COLUMN_NAMES = tuple(c[0] for c in TRIAL_COLUMNS)

#: Columns added to version 1 after its first release (issue 13's frame timing, issue 15's
#: condition). A log whose
#: header lacks them is still version 1: they read as empty (None, or "" for text), and a
#: resumed session appends rows in the log's own columns (:class:`TrialLogWriter`).
ADDED_COLUMNS = frozenset(COLUMN_NAMES[COLUMN_NAMES.index("frames_presented_interval1"):-1])


def session_dir(data_dir: str | os.PathLike[str], participant: str, session: int) -> Path:
    """``DATA_DIR/sub-<participant>/ses-<session>``."""
    return Path(data_dir) / f"sub-{participant}" / f"ses-{int(session)}"


# --------------------------------------------------------------------------- header
def software_version() -> str:
    """The installed latency-lab's version, for headers ("unknown" in a tree not installed)."""
    try:
        return importlib.metadata.version("latency-lab")
    except importlib.metadata.PackageNotFoundError:
        return "unknown"


def write_header(folder: str | os.PathLike[str], header: dict[str, Any]) -> None:
    """Write ``session.json`` atomically (a crash leaves the old or the new, never half)."""
    write_text_atomic(Path(folder) / HEADER_FILE,
                      json.dumps(header, indent=2, sort_keys=True) + "\n")


#: What the sessions recorded before ``display.stimulus``/``display.geometry`` existed
#: showed: the built-in light field on its first geometry (capture line at 0.6 m) on VGA at
#: 25.175 MHz, with the host loop's phase 0.
_OLD_STAGE: dict[str, dict[str, Any]] = {
    "stimulus": {"kind": "builtin", "name": "synthetic:planes", "path": None, "sha256": None,
                 "shape": [128, 512, 512]},
    "geometry": {"video_mode": "vga60", "pixel_clock_hz": 25_175_000, "capture_z_m": 0.6,
                 "pixel_pitch_m": 0.3 / 512, "camera_spacing_m": 0.005,
                 "display_width_m": 0.375, "host_phase_ns": 0},
}


def header_stage(header: dict[str, Any]) -> dict[str, Any]:
    """``{"stimulus": ..., "geometry": ..., "recorded": bool}`` of a session header; for a
    header written before they were recorded, what those sessions showed (``recorded``
    False)."""
    disp = header.get("display") or {}
    if isinstance(disp, dict) and isinstance(disp.get("stimulus"), dict) and isinstance(
            disp.get("geometry"), dict):
        return {"stimulus": dict(disp["stimulus"]), "geometry": dict(disp["geometry"]),
                "recorded": True}
    return {"stimulus": dict(_OLD_STAGE["stimulus"]), "geometry": dict(_OLD_STAGE["geometry"]),
            "recorded": False}


def read_header(folder: str | os.PathLike[str]) -> dict[str, Any]:
    p = Path(folder) / HEADER_FILE
    try:
        text = p.read_text(encoding="utf-8")
    except FileNotFoundError:
        raise TrialLogError(p, "no session header (session.json)") from None
    except UnicodeDecodeError as e:
        raise TrialLogError(p, f"not UTF-8 text (byte {e.start})") from None
    try:
        d = json.loads(text)
    except json.JSONDecodeError as e:
        raise TrialLogError(p, f"not valid JSON: {e.msg}", line=e.lineno) from None
    except RecursionError:
        raise TrialLogError(p, "not a session header: its JSON nests too deeply") from None
    if not isinstance(d, dict) or d.get("format") != LOG_FORMAT:
        raise TrialLogError(p, f"not a latency-lab session header (format {LOG_FORMAT!r})")
    if d.get("version") != LOG_VERSION:
        raise TrialLogError(p, f"unsupported session format version {d.get('version')!r}",
                            field="version")
    for key in ("participant", "session", "config", "config_sha256", "status", "seeds"):
        if key not in d:
            raise TrialLogError(p, "the header lacks a required key", field=key)
    return d


# --------------------------------------------------------------------------- rows
def _fmt(v: Any, kind: str) -> str:
    if kind in ("float", "float?"):
        if v is None or (isinstance(v, float) and math.isnan(v)):
            if kind == "float":
                raise ProtocolInputError("a required float is missing")
            return ""
        return repr(float(v))
    if kind == "bool":
        return "1" if v else "0"
    if kind == "int?":
        return "" if v is None else str(int(v))
    if kind in ("int", "interval"):
        return str(int(v))
    s = "" if v is None else str(v)
    if any(ch in s for ch in ",\n\r\""):
        raise ProtocolInputError(f"text field {s!r} must not contain commas, quotes or line "
                                 "ends")
    return s


def format_row(row: dict[str, Any], columns: tuple[str, ...] | None = None) -> str:
    """The CSV line (with its line end) for a row dict holding every column but crc32 (the
    :data:`ADDED_COLUMNS` may be left out: empty). ``columns``: write only these (a log
    written before columns were added keeps its own), in this order, crc32 last."""
    kinds = {c[0]: c[1] for c in TRIAL_COLUMNS}
    names = COLUMN_NAMES if columns is None else columns
    cells = [_fmt(row.get(name) if name in ADDED_COLUMNS else row[name], kinds[name])
             for name in names if name != "crc32"]
    body = ",".join(cells)
    return f"{body},{zlib.crc32(body.encode('utf-8')):08x}\n"


def _parse(cell: str, kind: str) -> Any:
    if kind == "float":
        v = float(cell)
        if not math.isfinite(v):
            raise ValueError("not finite")
        return v
    if kind == "float?":
        if cell == "":
            return None
        v = float(cell)
        if not math.isfinite(v):
            raise ValueError("not finite")
        return v
    if kind == "int":
        return int(cell)
    if kind == "int?":
        return None if cell == "" else int(cell)
    if kind == "bool":
        if cell not in ("0", "1"):
            raise ValueError("must be 0 or 1")
        return cell == "1"
    if kind == "interval":
        if cell not in ("1", "2"):
            raise ValueError("must be 1 or 2")
        return int(cell)
    if kind == "phase":
        if cell not in ("practice", "main"):
            raise ValueError("must be practice or main")
        return cell
    return cell


class TrialLogWriter:
    """Appends rows to ``trials.csv``; each is flushed and fsynced before ``write`` returns.

    A log that exists keeps its own columns: one written before the :data:`ADDED_COLUMNS`
    gets rows without them (:attr:`columns`), so that every row matches its header.
    """

    def __init__(self, folder: str | os.PathLike[str]):
        self.path = Path(folder) / TRIALS_FILE
        new = not self.path.exists() or self.path.stat().st_size == 0
        self.columns: tuple[str, ...] = COLUMN_NAMES
        if not new:
            with open(self.path, encoding="utf-8") as fh:
                got = tuple(fh.readline().rstrip("\n").split(","))
            if got != COLUMN_NAMES and set(COLUMN_NAMES) - set(got) <= ADDED_COLUMNS \
                    and set(got) <= set(COLUMN_NAMES) and got[-1:] == ("crc32",):
                self.columns = got
        self._fh = open(self.path, "a", encoding="utf-8", newline="\n")  # noqa: SIM115
        if new:
            self._fh.write(",".join(COLUMN_NAMES) + "\n")
            self._sync()
            fsync_dir(self.path.parent)

    def _sync(self) -> None:
        self._fh.flush()
        os.fsync(self._fh.fileno())

    def write(self, row: dict[str, Any]) -> None:
        self._fh.write(format_row(row, None if self.columns == COLUMN_NAMES else self.columns))
        self._sync()

    def close(self) -> None:
        if not self._fh.closed:
            self._sync()
            self._fh.close()

    def __enter__(self) -> TrialLogWriter:
        return self

    def __exit__(self, *exc: Any) -> None:
        self.close()


#: Time units a column name may carry, in milliseconds.
_UNITS_MS = {"s": 1e3, "ms": 1.0, "us": 1e-3, "ns": 1e-6}


def _unit_variant(name: str) -> tuple[str, float] | None:
    """(schema column, factor to ms) when ``name`` is a float ``*_ms`` column in another unit."""
    stem, _, unit = name.rpartition("_")
    if not stem or unit not in _UNITS_MS or unit == "ms":
        return None
    target = f"{stem}_ms"
    kinds = {c[0]: c[1] for c in TRIAL_COLUMNS}
    if kinds.get(target) not in ("float", "float?"):
        return None
    return target, _UNITS_MS[unit]


def _map_header(p: Path, got: list[str], convert_units: bool
                ) -> tuple[list[str], dict[str, float], tuple[str, ...]]:
    """The schema column of each header cell, the unit factors, and the conversions made."""
    if got == list(COLUMN_NAMES):
        return got, {}, ()
    names: list[str] = []
    factors: dict[str, float] = {}
    notes: list[str] = []
    unknown: list[str] = []
    for g in got:
        if g in COLUMN_NAMES:
            names.append(g)
            continue
        v = _unit_variant(g)
        if v is None:
            unknown.append(g)
            names.append(g)
            continue
        names.append(v[0])
        factors[v[0]] = v[1]
        notes.append(f"{g} -> {v[0]} (x {v[1]:g})")
    missing = [c for c in COLUMN_NAMES if c not in names and c not in ADDED_COLUMNS]
    dup = sorted({n for n in names if names.count(n) > 1})
    parts = []
    if missing:
        parts.append("missing column" + ("s " if len(missing) > 1 else " ") + ", ".join(missing))
    if unknown:
        parts.append("unknown column" + ("s " if len(unknown) > 1 else " ") + ", ".join(unknown))
    if dup:
        parts.append("duplicate column" + ("s " if len(dup) > 1 else " ") + ", ".join(dup))
    if parts:
        raise TrialLogError(p, "the column header does not match the trial-log schema: "
                            + "; ".join(parts), line=1)
    if factors and not convert_units:
        raise TrialLogError(p, "times are not in the schema's units ("
                            + ", ".join(notes) + "); read it with convert_units=True to "
                            "convert them", line=1)
    if names[-1] != "crc32":
        raise TrialLogError(p, "the last column must be crc32", line=1)
    return names, factors, tuple(notes)


@dataclass(frozen=True)
class TrialLog:
    """A trial log read and checked.

    Attributes
    ----------
    path : str
    rows : list of dict
        One dict per complete row, typed (crc32 removed).
    torn : str or None
        The text of a torn last line (written without its line end), if any.
    torn_line : int or None
    conversions : tuple of str
        Columns converted to the schema's units (``"latency_s -> latency_ms (x 1000)"``).
    """

    path: str
    rows: list[dict[str, Any]]
    torn: str | None = None
    torn_line: int | None = None
    conversions: tuple[str, ...] = ()


def read_trial_log(folder: str | os.PathLike[str], *, convert_units: bool = False) -> TrialLog:
    """Read and check ``trials.csv`` (see the module notes).

    Parameters
    ----------
    folder : path-like
        The session folder.
    convert_units : bool
        Convert time columns written in s, us or ns to the schema's ms (listed in
        ``conversions``) instead of refusing them.

    Raises
    ------
    TrialLogError
        Missing, unknown or (unless converted) re-unitised columns, naming them; a wrong
        number of fields, a bad value or a CRC mismatch on any complete line, naming the line
        and field. A torn *last* line is returned, not raised.
    """
    p = Path(folder) / TRIALS_FILE
    try:
        text = p.read_text(encoding="utf-8")
    except FileNotFoundError:
        raise TrialLogError(p, "no trial log (trials.csv)") from None
    except UnicodeDecodeError as e:
        raise TrialLogError(p, f"not UTF-8 text (byte {e.start})") from None
    lines = text.split("\n")
    torn = None
    torn_line = None
    if lines and lines[-1] == "":
        lines.pop()
    elif lines:
        torn = lines.pop()
        torn_line = len(lines) + 1
    if not lines:
        if torn is not None:
            return TrialLog(str(p), [], torn, torn_line)
        raise TrialLogError(p, "empty trial log (no header line)", line=1)
    names, factors, notes = _map_header(p, lines[0].split(","), convert_units)
    kinds = {c[0]: c[1] for c in TRIAL_COLUMNS}
    cols = [(name, kinds[name]) for name in names[:-1]]
    absent = {c: "" if kinds[c] == "str" else None for c in ADDED_COLUMNS if c not in names}
    rows = []
    for i, line in enumerate(lines[1:], start=2):
        cells = line.split(",")
        if len(cells) != len(names):
            raise TrialLogError(p, f"expected {len(names)} fields, found {len(cells)}",
                                line=i)
        body = line[: line.rfind(",")]
        if f"{zlib.crc32(body.encode('utf-8')):08x}" != cells[-1]:
            raise TrialLogError(p, "the row's CRC does not match: the line is corrupt",
                                line=i, field="crc32")
        row: dict[str, Any] = dict(absent)
        for (name, kind), cell in zip(cols, cells[:-1], strict=True):
            try:
                row[name] = _parse(cell, kind)
            except ValueError as e:
                raise TrialLogError(p, f"bad value {cell!r}: {e}", line=i, field=name) from None
        for name, f in factors.items():
            if row[name] is not None:
                row[name] = row[name] * f
        rows.append({name: row[name] for name in COLUMN_NAMES[:-1]})
    return TrialLog(str(p), rows, torn, torn_line, notes)
