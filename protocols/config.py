"""Study configuration: the staircases, the interleaving, the trials and the session.

A study file is TOML::

    [staircase]             # defaults for every staircase (StaircaseConfig fields)
    n_down = 2
    n_up = 1
    step_sizes_ms = [8, 4, 2]
    n_reversals = 16

    [[staircases]]          # one table per staircase; at least its start
    start_ms = 40
    [[staircases]]
    start_ms = 0

    [interleave]
    order = "shuffled"      # or "random"
    seed = 7                # optional: drawn at the session's start and logged if absent

    [trial]
    interval_s = 2.0
    isi_s = 0.5
    cue = true
    response_timeout_s = 0  # 0: wait for ever

    [session]
    practice_trials = 4
    practice_latency_ms = 40
    break_every = 40        # trials between breaks (0: none)
    instructions = "..."
    max_dropped_frames = 3  # an interval that missed more frames flags its trial
    repeat_dropped = false  # true: a flagged trial's intervals are presented again

    [stimulus]              # the light field shown (default: the built-in analytic one)
    lightfield = "views.npy"  # an .npy (N, H, W[, 3]) uint8 file, a folder of images (one
                            # view each, sorted by name), or the lightfield.npy/.json pair
                            # that `latency-lab render --lightfield` writes (its folder, its
                            # .npy or its .json); relative to this file
    pattern = "*.png"       # the image folder's files
    camera_spacing_m = 0.005  # an .npy or image folder's camera spacing (a pair has its own)

    [[conditions]]          # optional: conditions compared within participants (below)
    name = "scanline"
    update = "scanline"
    [[conditions]]
    name = "frame1"
    update = "frame:1"

    [geometry]
    mode = "vga60"          # the video mode: vga60 (25.175 MHz), vga60-25.000 (the paper's
                            # 25.000 MHz clock), 1080p60, 1080p144, 1080p240
    viewing_distance_m = 0.6  # the viewer's distance (a synthetic tracker's centre_z_m)
    capture_z_m = 0.45      # depth of the light field's capture line (a pair has its own)
    display_width_m = 0.375 # the active area's width (default: the light field's pitch)
    host_phase_ns = 0       # host time of the host loop's update 0

Every error names the file, the table and the field, and for a choice the allowed values.

Conditions
----------
A study may compare conditions within each participant: the seed's own questions are such
comparisons (per-scanline against per-frame updates, slow against fast head motion, one
light field against another). Each ``[[conditions]]`` table has a ``name`` (ASCII letters,
digits, ``-`` or ``_``; unique) and sets any of:

``update``
    the viewpoint update policy (``scanline``, ``frame:K``, ...; default: the session's
    ``--update``);
``tracker``
    the tracker URL (default: the session's ``--tracker``);
``motion``
    a table of query parameters set on the tracker URL (the head-motion profile of a
    synthetic tracker: ``motion = {freq_hz = 1.0, amplitude_m = 0.1}``);
``stimulus``
    a table like ``[stimulus]``: the light field shown (default: the study's);
``start_ms``
    the starts of the condition's staircases, one staircase each (default: the starts of
    ``[[staircases]]``);
``staircase``
    a table of staircase settings for this condition's staircases, over ``[staircase]``.
``method``
    ``staircase`` (the default: the paper's 2-down-1-up) or ``psi``: the psi method
    (:mod:`protocols.psi`), one procedure per start, on the staircases' grid of levels
    (``base_step_ms``, ``floor_ms`` and ``ceiling_ms`` of ``[staircase]`` and the
    condition's ``staircase`` table); ``psi`` is then a table of its settings
    (:class:`protocols.psi.PsiConfig`: ``n_trials``, ``function``, ``thresholds_ms``,
    ``slopes``, ``lapses``, ``marginal``).

Each condition gets its own interleaved staircases, and the trial order interleaves across
all of them (seeded and resumable as without conditions). :attr:`StudyConfig.staircases`
is the flat list of every condition's staircases in order, and each trial row names its
condition (``condition``). The renderer and the tracker are the application's: this
library keeps the settings as given (``update`` is checked where the renderer is).

The default geometry
--------------------
The viewer sits at 0.6 m (a seated lab viewer, the synthetic tracker's rest distance) and the
built-in light field was captured on a line at 0.45 m. A real lab's light field is captured
once, on a camera rail at whatever depth its rig allows, and its participants sit where the
room puts them: the two depths coincide only by accident. And only where they coincide is the
per-pixel step of the camera coordinate, ``δ = (p/Δ)(1 - D/z)``, zero: with both at 0.6 m
every line showed one view (δ within ±3 LSB of 0) and the per-pixel ``s += δ`` path went
untested by the demo, replays and sessions. At 0.45 m and 0.6 m, δ is about 0.029 views per
pixel (1900 LSB of the 16-bit fraction): a 512-pixel line spans 15 views.

The default design
------------------
Two staircases, starting at 40 ms and at 0 ms (above and below the expected threshold, as in
the paper's two interleaved staircases), 2-down-1-up (the 70.7 % point), steps of 8, 4 and
then 2 ms (large steps find the region quickly; 2 ms resolves a 15 ms threshold whose
psychometric function rises over about 10 ms), on a 0.5 ms grid between 0 and 100 ms. Each
stops after 16 reversals or 120 trials, whichever comes first (at most 150), and its
threshold is the mean of its last 10 reversals; the study's estimate is the mean of the two.

Why 16 and 10: with simulated observers of known threshold (15 ms, Weibull slope 3.5), a
staircase that starts at 0 ms makes early "reversals" at chance-level latencies, which shrink
the step before it reaches the threshold region; stopped at 12 reversals its average is
1.4 ms low. Sixteen reversals, the first six discarded, bring both staircases within 1 ms
(about -0.3 ms from 40 ms, -0.9 ms from 0 ms; -0.6 ms for their mean; the remaining -0.45 ms
is the asymptotic offset of reversal averages at a 2 ms step), for about 55 trials per
staircase. ``latency-lab bench --only protocols.staircase_bias`` measures it.
"""

from __future__ import annotations

import dataclasses
import hashlib
import json
import math
import os
import tomllib
from dataclasses import dataclass, field
from typing import Any, Literal

from protocols._errors import ConfigError
from protocols._stimulus_seq import _SEQUENCE_DEFAULTS, STIMULUS_KEYS, _check_sequence_keys
from protocols.psi import ProcedureConfig, PsiConfig, config_from_dict
from protocols.staircase import StaircaseConfig

__all__ = [
    "DEFAULT_CAPTURE_Z_M",
    "DEFAULT_STAIRCASE",
    "DEFAULT_VIEWING_DISTANCE_M",
    "ConditionConfig",
    "ConfigError",
    "GeometryConfig",
    "SessionConfig",
    "StimulusConfig",
    "StudyConfig",
    "TrialConfig",
    "load_study",
]

#: The default viewing distance and capture-line depth (see "The default geometry" above:
#: they differ, as a real lab's do, so that the per-pixel step δ is exercised).
DEFAULT_VIEWING_DISTANCE_M = 0.6
DEFAULT_CAPTURE_Z_M = 0.45

#: The default staircase of the default design (see the module notes).
DEFAULT_STAIRCASE = StaircaseConfig(
    start_ms=40.0, n_down=2, n_up=1, step_sizes_ms=(8.0, 4.0, 2.0), base_step_ms=0.5,
    floor_ms=0.0, ceiling_ms=100.0, initial_rule=False, n_reversals=16, n_trials=120,
    stop_rule="or", max_trials=150)


@dataclass(frozen=True)
class TrialConfig:
    """One 2IFC trial: two intervals of ``interval_s`` separated by ``isi_s``."""

    interval_s: float = 2.0
    isi_s: float = 0.5
    cue: bool = True
    response_timeout_s: float = 0.0

    def __post_init__(self) -> None:
        for name in ("interval_s", "isi_s", "response_timeout_s"):
            v = getattr(self, name)
            if not (isinstance(v, int | float) and not isinstance(v, bool) and math.isfinite(v)):
                raise ConfigError(f"trial.{name} must be a number of seconds, got {v!r}")
        if not self.interval_s > 0:
            raise ConfigError(f"trial.interval_s must be > 0, got {self.interval_s}")
        if self.isi_s < 0 or self.response_timeout_s < 0:
            raise ConfigError("trial.isi_s and trial.response_timeout_s must be >= 0")
        if not isinstance(self.cue, bool):
            raise ConfigError(f"trial.cue must be true or false, got {self.cue!r}")


@dataclass(frozen=True)
class SessionConfig:
    """Practice, breaks and the text shown to the participant."""

    practice_trials: int = 4
    practice_latency_ms: float = 40.0
    break_every: int = 40
    instructions: str = (
        "Move your head gently from side to side while you watch the object. "
        "Each trial has two intervals. One of them has latency: the object swims. "
        "Press 1 (or the left arrow) if it was the first interval, 2 (or the right arrow) "
        "if it was the second. Press Escape to pause.")
    max_dropped_frames: int = 3
    repeat_dropped: bool = False

    def __post_init__(self) -> None:
        for name in ("practice_trials", "break_every", "max_dropped_frames"):
            v = getattr(self, name)
            if not isinstance(v, int) or isinstance(v, bool) or v < 0:
                raise ConfigError(f"session.{name} must be an integer >= 0, got {v!r}")
        v = self.practice_latency_ms
        if not (isinstance(v, int | float) and math.isfinite(v) and v >= 0):
            raise ConfigError(f"session.practice_latency_ms must be >= 0, got {v!r}")
        if not isinstance(self.instructions, str):
            raise ConfigError("session.instructions must be text")
        if not isinstance(self.repeat_dropped, bool):
            raise ConfigError(f"session.repeat_dropped must be true or false, got "
                              f"{self.repeat_dropped!r}")


def _number(v: Any) -> bool:
    return isinstance(v, int | float) and not isinstance(v, bool) and math.isfinite(v)


@dataclass(frozen=True)
class StimulusConfig:
    """The light field a session shows: None for the built-in analytic one, else a path
    (an ``.npy``, an image folder, or a ``lightfield.npy``/``lightfield.json`` pair),
    relative to ``base_dir`` (the config file's folder; not part of the design's hash)."""

    lightfield: str | None = None
    pattern: str = "*.png"
    camera_spacing_m: float | None = None
    base_dir: str = field(default="", compare=False)
    #: A light-field sequence (a folder of ``frame_NNNN/`` light fields), its content frame
    #: rate (a number or "num/den"; default: its manifest's), how a line chooses its content
    #: frame, and what the injected latency applies to (issue 17; renderer_sim.seq_render).
    sequence: str | None = None
    fps: float | str | None = None
    content_policy: str = "line"
    latency_applies: str = "viewpoint"

    def __post_init__(self) -> None:
        if self.lightfield is not None and (not isinstance(self.lightfield, str)
                                            or not self.lightfield):
            raise ConfigError(f"stimulus.lightfield must be a path (text), got "
                              f"{self.lightfield!r}")
        if not isinstance(self.pattern, str) or not self.pattern:
            raise ConfigError(f"stimulus.pattern must be a glob pattern such as '*.png', got "
                              f"{self.pattern!r}")
        v = self.camera_spacing_m
        if v is not None and not (_number(v) and v > 0):
            raise ConfigError(f"stimulus.camera_spacing_m must be a number of metres > 0, got "
                              f"{v!r}")
        _check_sequence_keys(self)

    def path(self) -> str | None:
        """The light field's path, resolved against ``base_dir``; None for the built-in."""
        if self.lightfield is None:
            return None
        return os.path.join(self.base_dir, os.path.expanduser(self.lightfield))

    def sequence_path(self) -> str | None:
        """The sequence folder's path, resolved against ``base_dir``; None without one."""
        if self.sequence is None:
            return None
        return os.path.join(self.base_dir, os.path.expanduser(self.sequence))

    def latency_split_ns(self, latency_ns: int) -> tuple[int, int]:
        """``(viewpoint_ns, content_ns)``: what an injected latency delays, the poses and the
        content, as ``latency_applies`` says."""
        lat = int(latency_ns)
        return ((0 if self.latency_applies == "content" else lat),
                (0 if self.latency_applies == "viewpoint" else lat))

    def to_dict(self) -> dict[str, Any]:
        d: dict[str, Any] = {"lightfield": self.lightfield, "pattern": self.pattern,
                             "camera_spacing_m": self.camera_spacing_m}
        # The sequence keys only where set: a study without them hashes as before.
        d.update({k: getattr(self, k) for k, v in _SEQUENCE_DEFAULTS.items()
                  if getattr(self, k) != v})
        return d


@dataclass(frozen=True)
class GeometryConfig:
    """Viewing distance, display size, capture-line depth, video mode and host-loop phase
    (see "The default geometry" in the module notes). None: taken from the light field."""

    mode: str = "vga60"
    viewing_distance_m: float = DEFAULT_VIEWING_DISTANCE_M
    capture_z_m: float | None = None
    display_width_m: float | None = None
    display_height_m: float | None = None
    host_phase_ns: int = 0

    def __post_init__(self) -> None:
        if not isinstance(self.mode, str) or not self.mode:
            raise ConfigError(f"geometry.mode must be a video mode's name such as 'vga60', got "
                              f"{self.mode!r}")
        v = self.viewing_distance_m
        if not (_number(v) and v > 0.05):
            raise ConfigError(f"geometry.viewing_distance_m must be a number of metres > 0.05 "
                              f"(in front of the screen), got {v!r}")
        for name in ("capture_z_m", "display_width_m", "display_height_m"):
            v = getattr(self, name)
            if v is not None and not (_number(v) and v > 0):
                raise ConfigError(f"geometry.{name} must be a number of metres > 0, got {v!r}")
        v = self.host_phase_ns
        if not isinstance(v, int) or isinstance(v, bool):
            raise ConfigError(f"geometry.host_phase_ns must be an integer number of ns, got "
                              f"{v!r}")

    def to_dict(self) -> dict[str, Any]:
        return dataclasses.asdict(self)


#: The keys a ``[[conditions]]`` table may have.
CONDITION_KEYS = frozenset({"name", "update", "tracker", "motion", "stimulus", "start_ms",
                            "staircase", "method", "psi"})
#: The adaptive methods a condition may use: the paper's staircases, or the psi method
#: (:mod:`protocols.psi`).
METHODS = ("staircase", "psi")


def _name_ok(name: Any) -> bool:
    return (isinstance(name, str) and 0 < len(name) <= 64
            and all(ch.isascii() and (ch.isalnum() or ch in "-_") for ch in name))


@dataclass(frozen=True)
class ConditionConfig:
    """One experimental condition (see "Conditions" in the module notes).

    ``staircases`` are indices into :attr:`StudyConfig.staircases`; ``motion`` holds the
    tracker URL's query parameters as ``(key, text)`` pairs, sorted by key; None settings
    leave the session's own.
    """

    name: str
    staircases: tuple[int, ...]
    update: str | None = None
    tracker: str | None = None
    motion: tuple[tuple[str, str], ...] = ()
    stimulus: StimulusConfig | None = None
    method: str = "staircase"

    def __post_init__(self) -> None:
        if not _name_ok(self.name):
            raise ConfigError(f"conditions: name {self.name!r} must be 1 to 64 ASCII letters, "
                              "digits, - or _ (it names files and BIDS values)")
        where = f"condition {self.name!r}"
        if not (isinstance(self.staircases, tuple) and self.staircases and all(
                isinstance(i, int) and not isinstance(i, bool) and i >= 0
                for i in self.staircases)):
            raise ConfigError(f"{where}: needs at least one staircase")
        for key in ("update", "tracker"):
            v = getattr(self, key)
            if v is not None and not (isinstance(v, str) and v.strip()):
                raise ConfigError(f"{where}: {key} must be text, got {v!r}")
        if not isinstance(self.motion, tuple) or not all(
                isinstance(kv, tuple) and len(kv) == 2 and all(isinstance(x, str) for x in kv)
                and kv[0] for kv in self.motion):
            raise ConfigError(f"{where}: motion must be a table of URL parameters")
        object.__setattr__(self, "motion", tuple(sorted(self.motion)))
        if self.stimulus is not None and not isinstance(self.stimulus, StimulusConfig):
            raise ConfigError(f"{where}: stimulus must be a table like [stimulus]")
        if self.method not in METHODS:
            raise ConfigError(f"{where}: method must be one of {', '.join(METHODS)}; got "
                              f"{self.method!r}")

    def to_dict(self) -> dict[str, Any]:
        return {"name": self.name, "staircases": list(self.staircases),
                "update": self.update, "tracker": self.tracker,
                "motion": dict(self.motion),
                "stimulus": None if self.stimulus is None else self.stimulus.to_dict(),
                "method": self.method}

    @classmethod
    def from_dict(cls, d: dict[str, Any]) -> ConditionConfig:
        stim = d.get("stimulus")
        return cls(name=d["name"], staircases=tuple(d["staircases"]), update=d.get("update"),
                   tracker=d.get("tracker"),
                   motion=tuple((str(k), str(v)) for k, v in (d.get("motion") or {}).items()),
                   stimulus=None if stim is None else StimulusConfig(**stim),
                   method=d.get("method", "staircase"))


def _default_staircases() -> tuple[StaircaseConfig, ...]:
    return (DEFAULT_STAIRCASE, dataclasses.replace(DEFAULT_STAIRCASE, start_ms=0.0))


@dataclass(frozen=True)
class StudyConfig:
    """A whole study design (see the module notes for the default and its reasons)."""

    #: Every staircase (or psi procedure, :mod:`protocols.psi`) of the study, of all its
    #: conditions in order.
    staircases: tuple[ProcedureConfig, ...] = field(default_factory=_default_staircases)
    order: Literal["shuffled", "random"] = "shuffled"
    seed: int | None = None
    trial: TrialConfig = field(default_factory=TrialConfig)
    session: SessionConfig = field(default_factory=SessionConfig)
    reversals_used: int = 10
    #: A published result to show beside the study's thresholds in the reports (``[mean_ms,
    #: sd_ms]`` or ``[mean_ms, sd_ms, n]``; ``[analysis] reference_ms``); None: none shown.
    reference_ms: tuple[float, ...] | None = None
    stimulus: StimulusConfig = field(default_factory=StimulusConfig)
    geometry: GeometryConfig = field(default_factory=GeometryConfig)
    #: The conditions (``[[conditions]]``; see the module notes); empty: none, every
    #: staircase measures the one condition of the study.
    conditions: tuple[ConditionConfig, ...] = ()

    def __post_init__(self) -> None:
        if not self.staircases:
            raise ConfigError("a study needs at least one staircase")
        if not isinstance(self.conditions, tuple) or not all(
                isinstance(c, ConditionConfig) for c in self.conditions):
            raise ConfigError("conditions must be a tuple of ConditionConfig")
        names = [c.name for c in self.conditions]
        twice = sorted({n for n in names if names.count(n) > 1})
        if twice:
            raise ConfigError(f"[[conditions]]: two conditions are named {twice[0]!r}; "
                              "give each its own name")
        if self.conditions:
            owned = sorted(i for c in self.conditions for i in c.staircases)
            if owned != list(range(len(self.staircases))):
                raise ConfigError("conditions: every staircase must belong to exactly one "
                                  f"condition (staircases 0..{len(self.staircases) - 1}; the "
                                  f"conditions hold {owned})")
        if self.order not in ("shuffled", "random"):
            raise ConfigError(f"interleave.order must be one of shuffled, random; got "
                              f"{self.order!r}")
        if self.seed is not None and (not isinstance(self.seed, int) or isinstance(
                self.seed, bool) or self.seed < 0):
            raise ConfigError(f"interleave.seed must be a non-negative integer, got "
                              f"{self.seed!r}")
        if not isinstance(self.reversals_used, int) or self.reversals_used < 1:
            raise ConfigError(f"analysis.reversals_used must be an integer >= 1, got "
                              f"{self.reversals_used!r}")
        r = self.reference_ms
        if r is not None:
            ok = (isinstance(r, tuple | list) and len(r) in (2, 3)
                  and all(isinstance(v, int | float) and not isinstance(v, bool)
                          and math.isfinite(v) for v in r)
                  and r[1] >= 0 and (len(r) == 2 or (float(r[2]).is_integer() and r[2] >= 1)))
            if not ok:
                raise ConfigError(f"analysis.reference_ms must be [mean_ms, sd_ms] or "
                                  f"[mean_ms, sd_ms, n] (sd >= 0, n a whole number >= 1), "
                                  f"got {r!r}")
            object.__setattr__(self, "reference_ms", tuple(float(v) for v in r))

    def to_dict(self) -> dict[str, Any]:
        return {
            "staircases": [s.to_dict() for s in self.staircases],
            "order": self.order,
            "seed": self.seed,
            "trial": dataclasses.asdict(self.trial),
            "session": dataclasses.asdict(self.session),
            "reversals_used": self.reversals_used,
            # Only where set: the default design's dict (and hash) stays as it was.
            **({"analysis": {"reference_ms": list(self.reference_ms)}}
               if self.reference_ms is not None else {}),
            # Only where they are not the defaults: the default design's dict and hash stay
            # those of the logs written before these tables existed (which resume).
            **({"stimulus": self.stimulus.to_dict()}
               if self.stimulus != StimulusConfig() else {}),
            **({"geometry": self.geometry.to_dict()}
               if self.geometry != GeometryConfig() else {}),
            **({"conditions": [c.to_dict() for c in self.conditions]}
               if self.conditions else {}),
        }

    @classmethod
    def from_dict(cls, d: dict[str, Any]) -> StudyConfig:
        return cls(
            staircases=tuple(config_from_dict(s) for s in d["staircases"]),
            order=d["order"], seed=d["seed"], trial=TrialConfig(**d["trial"]),
            session=SessionConfig(**d["session"]), reversals_used=d.get("reversals_used", 10),
            reference_ms=d.get("analysis", {}).get("reference_ms"),
            stimulus=StimulusConfig(**d.get("stimulus", {})),
            geometry=GeometryConfig(**d.get("geometry", {})),
            conditions=tuple(ConditionConfig.from_dict(c) for c in d.get("conditions", [])))

    @property
    def condition_names(self) -> tuple[str, ...]:
        """The conditions' names in order; () where the study has none."""
        return tuple(c.name for c in self.conditions)

    def condition_of(self, staircase: int) -> str:
        """The name of the condition that staircase ``staircase`` measures; "" where the
        study has no conditions (and for practice trials, ``staircase`` -1)."""
        for c in self.conditions:
            if staircase in c.staircases:
                return c.name
        return ""

    def condition(self, name: str) -> ConditionConfig:
        """The condition named ``name`` (a ConfigError naming the study's conditions if none)."""
        for c in self.conditions:
            if c.name == name:
                return c
        raise ConfigError(f"no condition {name!r} in this study; its conditions: "
                          f"{', '.join(self.condition_names) or 'none'}")

    @property
    def stimulus_range_ms(self) -> tuple[float, float]:
        """The lowest floor and the highest ceiling of the staircases: where thresholds lie."""
        floors = [c.floor_ms for c in self.staircases if c.floor_ms is not None]
        ceilings = [c.ceiling_ms for c in self.staircases if c.ceiling_ms is not None]
        if len(floors) < len(self.staircases) or len(ceilings) < len(self.staircases):
            raise ConfigError("the stimulus range needs floor_ms and ceiling_ms on every "
                              "staircase")
        return min(floors), max(ceilings)

    def sha256(self) -> str:
        """Hash of the canonical JSON of the design (the seed excluded: it is logged apart)."""
        d = self.to_dict()
        d.pop("seed")
        return hashlib.sha256(json.dumps(d, sort_keys=True).encode()).hexdigest()


def _known(path: str, table: str, got: dict[str, Any], allowed: set[str]) -> None:
    if not isinstance(got, dict):
        raise ConfigError(f"{path}: [{table}] must be a table, not {type(got).__name__}")
    unknown = sorted(set(got) - allowed)
    if unknown:
        raise ConfigError(f"{path}: unknown key {unknown[0]!r} in [{table}]; allowed: "
                          f"{', '.join(sorted(allowed))}")


def load_study(path: str | os.PathLike[str]) -> StudyConfig:
    """Read a study TOML file (see the module notes); unspecified settings keep defaults."""
    p = str(path)
    try:
        with open(p, "rb") as fh:
            raw = tomllib.load(fh)
    except FileNotFoundError:
        raise ConfigError(f"{p}: no such study file") from None
    except tomllib.TOMLDecodeError as e:
        raise ConfigError(f"{p}: not valid TOML: {e}") from None
    except UnicodeDecodeError as e:
        raise ConfigError(f"{p}: not a UTF-8 text file (byte {e.start})") from None
    except RecursionError:
        raise ConfigError(f"{p}: not a study file: its arrays or tables nest too "
                          "deeply") from None
    return study_from_mapping(raw, source=p)


def study_from_mapping(raw: dict[str, Any], *, source: str = "<config>") -> StudyConfig:
    """Build a StudyConfig from the TOML mapping (the tables of the module notes)."""
    tables = {"staircase", "staircases", "interleave", "trial", "session", "analysis",
              "stimulus", "geometry", "conditions"}
    _known(source, "top level", raw, tables)
    sc_fields = {f.name for f in dataclasses.fields(StaircaseConfig)}
    base = raw.get("staircase", {})
    if not isinstance(base, dict):
        raise ConfigError(f"{source}: [staircase] must be a table")
    _known(source, "staircase", base, sc_fields)
    items = raw.get("staircases")
    if items is None:
        items = [{"start_ms": s.start_ms} for s in _default_staircases()]
    if not isinstance(items, list) or not items:
        raise ConfigError(f"{source}: [[staircases]] must list at least one staircase")
    defaults = DEFAULT_STAIRCASE.to_dict()
    scs: list[ProcedureConfig] = []
    for i, item in enumerate(items, start=1):
        if not isinstance(item, dict):
            raise ConfigError(f"{source}: [[staircases]] #{i} must be a table")
        _known(source, f"staircases #{i}", item, sc_fields)
        d = {**defaults, **base, **item}
        try:
            scs.append(StaircaseConfig.from_dict(d))
        except (TypeError, ValueError) as e:
            raise ConfigError(f"{source}: [[staircases]] #{i}: {e}") from None
    inter = raw.get("interleave", {})
    _known(source, "interleave", inter, {"order", "seed"})
    trial = raw.get("trial", {})
    _known(source, "trial", trial, {f.name for f in dataclasses.fields(TrialConfig)})
    sess = raw.get("session", {})
    _known(source, "session", sess, {f.name for f in dataclasses.fields(SessionConfig)})
    ana = raw.get("analysis", {})
    _known(source, "analysis", ana, {"reversals_used", "reference_ms"})
    stim = raw.get("stimulus", {})
    _known(source, "stimulus", stim, set(STIMULUS_KEYS))
    geo = raw.get("geometry", {})
    _known(source, "geometry", geo, {f.name for f in dataclasses.fields(GeometryConfig)})
    # Paths in the file are relative to the file (a mapping from elsewhere: to the cwd).
    base_dir = os.path.dirname(source) if os.path.isfile(source) else ""
    conditions: tuple[ConditionConfig, ...] = ()
    if "conditions" in raw:
        scs, conditions = _conditions(source, raw["conditions"], items,
                                      {**defaults, **base}, stim, base_dir)
    base = base_dir
    try:
        return StudyConfig(staircases=tuple(scs), order=inter.get("order", "shuffled"),
                           seed=inter.get("seed"), trial=TrialConfig(**trial),
                           session=SessionConfig(**sess),
                           reversals_used=ana.get("reversals_used", 10),
                           reference_ms=ana.get("reference_ms"),
                           stimulus=StimulusConfig(**stim, base_dir=base),
                           geometry=GeometryConfig(**geo), conditions=conditions)
    except ConfigError as e:
        raise ConfigError(f"{source}: {e}") from None


def _psi_config(staircase: dict[str, Any], psi: dict[str, Any]) -> PsiConfig:
    """A psi procedure on a staircase's grid (its start, base step, floor and ceiling)."""
    grid = {k: staircase[k] for k in ("start_ms", "base_step_ms", "floor_ms", "ceiling_ms")
            if staircase.get(k) is not None}
    bad = sorted(set(psi) & {"kind", *grid})
    if bad:
        raise ConfigError(f"psi.{bad[0]} is not a psi setting here: the grid and the start "
                          "come from the staircase settings and start_ms")
    return PsiConfig.from_dict({**grid, **psi})


def _url_value(v: Any) -> str | None:
    """A motion parameter as URL text (None: not a scalar)."""
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, str):
        return v
    if _number(v):
        return repr(v) if isinstance(v, float) else str(v)
    return None


def _conditions(source: str, items: Any, staircases: list[dict[str, Any]],
                base: dict[str, Any], stim: dict[str, Any], base_dir: str
                ) -> tuple[list[ProcedureConfig], tuple[ConditionConfig, ...]]:
    """The flat staircase list and the conditions of ``[[conditions]]`` (module notes)."""
    if not isinstance(items, list) or not items:
        raise ConfigError(f"{source}: [[conditions]] must list at least one condition "
                          "(or leave it out)")
    sc_fields = {f.name for f in dataclasses.fields(StaircaseConfig)}
    scs: list[ProcedureConfig] = []
    out: list[ConditionConfig] = []
    seen: dict[str, int] = {}
    for i, item in enumerate(items, start=1):
        where = f"[[conditions]] #{i}"
        if not isinstance(item, dict):
            raise ConfigError(f"{source}: {where} must be a table")
        _known(source, f"conditions #{i}", item, set(CONDITION_KEYS))
        name = item.get("name")
        if name is None:
            raise ConfigError(f"{source}: {where} has no name; give it name = \"...\"")
        if not _name_ok(name):
            raise ConfigError(f"{source}: {where}: name {name!r} must be 1 to 64 ASCII "
                              "letters, digits, - or _ (it names files and BIDS values)")
        if name in seen:
            raise ConfigError(f"{source}: [[conditions]] #{seen[name]} and #{i} are both "
                              f"named {name!r}; give each its own name")
        seen[name] = i
        where = f"{where} ({name})"
        own = item.get("staircase", {})
        if not isinstance(own, dict):
            raise ConfigError(f"{source}: {where}: staircase must be a table of staircase "
                              "settings")
        bad = sorted(set(own) - sc_fields)
        if bad:
            raise ConfigError(f"{source}: {where}: unknown key {bad[0]!r} in its staircase "
                              f"table; allowed: {', '.join(sorted(sc_fields))}")
        method = item.get("method", "staircase")
        psi = item.get("psi")
        if psi is not None and method != "psi":
            raise ConfigError(f"{source}: {where}: a psi table needs method = \"psi\"")
        if psi is not None and not isinstance(psi, dict):
            raise ConfigError(f"{source}: {where}: psi must be a table of psi settings")
        if "start_ms" in item:
            starts = item["start_ms"]
            starts = starts if isinstance(starts, list) else [starts]
            if not starts or not all(_number(v) for v in starts):
                raise ConfigError(f"{source}: {where}: start_ms must be a number or a list "
                                  f"of numbers (ms), got {item['start_ms']!r}")
            each = [{**base, **own, "start_ms": v} for v in starts]
        else:
            each = [{**base, **own, **sc} for sc in staircases]
        first = len(scs)
        for j, d in enumerate(each, start=1):
            try:
                if method == "psi":
                    scs.append(_psi_config(d, psi or {}))
                else:
                    scs.append(StaircaseConfig.from_dict(d))
            except (TypeError, ValueError) as e:
                what = "psi procedure" if method == "psi" else "staircase"
                raise ConfigError(f"{source}: {where}: {what} {j}: {e}") from None
        motion = item.get("motion", {})
        if not isinstance(motion, dict):
            raise ConfigError(f"{source}: {where}: motion must be a table of tracker URL "
                              "parameters, such as motion = {freq_hz = 1.0}")
        pairs = []
        for k, v in motion.items():
            text = _url_value(v)
            if text is None:
                raise ConfigError(f"{source}: {where}: motion.{k} must be a number, text or "
                                  f"true/false, got {v!r}")
            pairs.append((str(k), text))
        cstim = item.get("stimulus")
        stimulus = None
        if cstim is not None:
            _known(source, f"conditions #{i} stimulus", cstim, set(STIMULUS_KEYS))
            try:
                stimulus = StimulusConfig(**{**stim, **cstim}, base_dir=base_dir)
            except ConfigError as e:
                raise ConfigError(f"{source}: {where}: {e}") from None
        try:
            out.append(ConditionConfig(
                name=name, staircases=tuple(range(first, len(scs))),
                update=item.get("update"), tracker=item.get("tracker"), motion=tuple(pairs),
                stimulus=stimulus, method=method))
        except ConfigError as e:
            raise ConfigError(f"{source}: {where}: {e}") from None
    return scs, tuple(out)
