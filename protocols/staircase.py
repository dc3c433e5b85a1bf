"""A transformed up-down staircase on an exact grid of levels (latency in ms).

Rules
-----
Levels are ``index · base_step_ms`` for an integer index: steps move the index by whole grid
units, so no float ever accumulates. After each response:

1. **Run counter.** A correct response extends a run of correct responses (or starts one);
   a wrong response extends or starts a run of wrong ones.
2. **Move.** While the optional *initial rule* is active (``initial_rule``, until the first
   reversal), every response moves: down after a correct one, up after a wrong one
   (1-up/1-down). Otherwise ``n_down`` correct in a run move down and ``n_up`` wrong in a run
   move up. A move resets the run counter.
3. **Reversal.** A move opposite to the previous move is a reversal; its level is the level
   just presented (the peak or valley). Reversals made under the initial rule count toward
   stopping and the step schedule unless ``count_initial_reversals`` is False.
4. **Step size.** The step is ``step_sizes_ms[r]`` with ``r`` the number of counted reversals
   so far (including one made by this response), the last size repeating. Up steps use
   ``up_step_sizes_ms`` when given; Kaernbach's weighted up-down (``weighted_target`` p, with
   1-up/1-down) makes every up step ``p/(1-p)`` times the down step, rounded to the grid.
5. **Bounds.** The level is clipped to ``[floor_ms, ceiling_ms]``.
6. **Stopping** (explicit and logged): ``stop_rule="or"`` stops at ``n_reversals`` counted
   reversals or ``n_trials`` trials, whichever comes first; ``"and"`` needs both. A
   staircase also stops at ``max_trials``. ``finish_reason`` says which rule stopped it.

A staircase draws nothing at random: the random choices of a session (which staircase comes
next, which interval holds the latency) belong to :class:`protocols.Interleaved`, whose
``to_json`` carries the generator's state alongside every staircase's.

These are the conventions of PsychoPy's ``StairHandler`` (run counters, reversal at the
presented level, the step index taken after the reversal, the initial rule);
:meth:`Staircase.from_psychopy` maps its keywords onto them, including its coupling of
``nReversals`` to ``len(stepSizes)`` and its AND-only stopping rule.
"""

from __future__ import annotations

import dataclasses
import json
import math
from dataclasses import dataclass
from fractions import Fraction
from typing import Any, Literal

from protocols._errors import ConfigError, ProtocolInputError

__all__ = ["Reversal", "Staircase", "StaircaseConfig", "TrialRecord"]

_TOL = 1e-9


def _on_grid(value: float, base: float, field: str) -> int:
    k = value / base
    r = round(k)
    if abs(k - r) > _TOL * max(1.0, abs(k)):
        raise ConfigError(f"StaircaseConfig.{field}={value!r} is not a multiple of "
                         f"base_step_ms={base!r}")
    return int(r)


class LevelGrid:
    """``index -> ms`` on the grid ``index × base_step_ms``: the correctly rounded double of
    the exact rational grid point (a 0.1 ms grid gives 0.3, not 3 * 0.1 =
    0.30000000000000004), in integer arithmetic (Python's int division rounds correctly, as
    float(Fraction) does, and ten times faster). The staircases' and psi's levels; a plain
    object, so that a procedure pickles."""

    __slots__ = ("den", "num")

    def __init__(self, base_step_ms: float):
        q = Fraction(repr(float(base_step_ms))).limit_denominator(10**9)
        self.num, self.den = q.numerator, q.denominator

    def __call__(self, index: int) -> float:
        return (index * self.num) / self.den


@dataclass(frozen=True)
class StaircaseConfig:
    """Parameters of one staircase (see the module notes for the rules).

    Attributes
    ----------
    start_ms : float
        First level.
    n_down, n_up : int
        Correct responses in a run to step down; wrong responses in a run to step up.
    step_sizes_ms : tuple of float
        Step sizes indexed by the number of counted reversals; the last one repeats.
    up_step_sizes_ms : tuple of float, optional
        Different step sizes for up steps (default: the same as down).
    weighted_target : float, optional
        Kaernbach's weighted up-down: with 1-up/1-down, up steps are ``p/(1-p)`` times the
        down steps, converging on ``p``. Excludes ``up_step_sizes_ms``.
    base_step_ms : float
        The grid: every level, step and bound is a multiple of it.
    floor_ms, ceiling_ms : float or None
        Bounds (None: unbounded). The floor is 0 by default; set it to a measured baseline.
    initial_rule : bool
        1-up/1-down until the first reversal.
    count_initial_reversals : bool
        Whether reversals made under the initial rule count.
    n_reversals, n_trials : int or None
        Stopping targets (at least one must be set).
    stop_rule : {"or", "and"}
    max_trials : int or None
        Hard cap on trials (None only for PsychoPy compatibility).
    strict_bounds : bool
        Refuse a start outside ``[floor_ms, ceiling_ms]`` (False for PsychoPy compatibility:
        StairHandler presents such a start as it is and clips only after the first move).
    """

    start_ms: float = 40.0
    n_down: int = 2
    n_up: int = 1
    step_sizes_ms: tuple[float, ...] = (8.0, 4.0, 2.0)
    up_step_sizes_ms: tuple[float, ...] | None = None
    weighted_target: float | None = None
    base_step_ms: float = 0.5
    floor_ms: float | None = 0.0
    ceiling_ms: float | None = 100.0
    initial_rule: bool = False
    count_initial_reversals: bool = True
    n_reversals: int | None = 12
    n_trials: int | None = None
    stop_rule: Literal["or", "and"] = "or"
    max_trials: int | None = 200
    strict_bounds: bool = True

    def __post_init__(self) -> None:
        steps = tuple(float(s) for s in (self.step_sizes_ms if isinstance(
            self.step_sizes_ms, list | tuple) else (self.step_sizes_ms,)))
        object.__setattr__(self, "step_sizes_ms", steps)
        if self.up_step_sizes_ms is not None:
            object.__setattr__(self, "up_step_sizes_ms",
                               tuple(float(s) for s in self.up_step_sizes_ms))
        b = self.base_step_ms
        if not (isinstance(b, int | float) and math.isfinite(b) and b > 0):
            raise ConfigError(f"StaircaseConfig.base_step_ms must be finite and > 0, got {b!r}")
        for name in ("n_down", "n_up"):
            v = getattr(self, name)
            if not isinstance(v, int) or isinstance(v, bool) or v < 1:
                raise ConfigError(f"StaircaseConfig.{name} must be an integer >= 1, got {v!r}")
        if not steps:
            raise ConfigError("StaircaseConfig.step_sizes_ms must hold at least one step")
        for name, seq in (("step_sizes_ms", steps), ("up_step_sizes_ms", self.up_step_sizes_ms)):
            for s in seq or ():
                if not (math.isfinite(s) and s > 0):
                    raise ConfigError(f"StaircaseConfig.{name} must be > 0, got {s!r}")
                _on_grid(s, b, name)
        if not math.isfinite(self.start_ms):
            raise ConfigError(f"StaircaseConfig.start_ms must be finite, got {self.start_ms!r}")
        _on_grid(self.start_ms, b, "start_ms")
        for name in ("floor_ms", "ceiling_ms"):
            v = getattr(self, name)
            if v is not None:
                if not math.isfinite(v):
                    raise ConfigError(f"StaircaseConfig.{name} must be finite or None")
                _on_grid(v, b, name)
        if (self.floor_ms is not None and self.ceiling_ms is not None
                and not self.floor_ms < self.ceiling_ms):
            raise ConfigError(f"StaircaseConfig.floor_ms ({self.floor_ms}) must be below "
                             f"ceiling_ms ({self.ceiling_ms})")
        if self.strict_bounds and (
                (self.floor_ms is not None and self.start_ms < self.floor_ms)
                or (self.ceiling_ms is not None and self.start_ms > self.ceiling_ms)):
            raise ConfigError(f"StaircaseConfig.start_ms={self.start_ms} lies outside "
                             f"[floor_ms, ceiling_ms] = [{self.floor_ms}, {self.ceiling_ms}]")
        if self.weighted_target is not None:
            p = self.weighted_target
            if not 0.5 < p < 1:
                raise ConfigError(f"StaircaseConfig.weighted_target must be in (0.5, 1), got {p!r}")
            if self.n_down != 1 or self.n_up != 1:
                raise ConfigError("StaircaseConfig.weighted_target (Kaernbach) needs n_down=1 "
                                 "and n_up=1")
            if self.up_step_sizes_ms is not None:
                raise ConfigError("StaircaseConfig: give weighted_target or up_step_sizes_ms, "
                                 "not both")
        if self.stop_rule not in ("or", "and"):
            raise ConfigError(f"StaircaseConfig.stop_rule must be 'or' or 'and', got "
                             f"{self.stop_rule!r}")
        if self.n_reversals is None and self.n_trials is None:
            raise ConfigError("StaircaseConfig: set n_reversals, n_trials or both")
        for name in ("n_reversals", "n_trials", "max_trials"):
            v = getattr(self, name)
            if v is not None and (not isinstance(v, int) or isinstance(v, bool) or v < 1):
                raise ConfigError(f"StaircaseConfig.{name} must be an integer >= 1 or None, "
                                 f"got {v!r}")

    # -- grid helpers ----------------------------------------------------------------------
    def down_steps(self) -> tuple[int, ...]:
        """Down steps in grid units."""
        return tuple(_on_grid(s, self.base_step_ms, "step_sizes_ms") for s in self.step_sizes_ms)

    def up_steps(self) -> tuple[int, ...]:
        """Up steps in grid units (Kaernbach: rounded to the grid, at least one unit)."""
        if self.weighted_target is not None:
            ratio = self.weighted_target / (1.0 - self.weighted_target)
            return tuple(max(1, round(d * ratio)) for d in self.down_steps())
        if self.up_step_sizes_ms is not None:
            return tuple(_on_grid(s, self.base_step_ms, "up_step_sizes_ms")
                         for s in self.up_step_sizes_ms)
        return self.down_steps()

    def to_dict(self) -> dict[str, Any]:
        d = dataclasses.asdict(self)
        for k in ("step_sizes_ms", "up_step_sizes_ms"):
            if d[k] is not None:
                d[k] = list(d[k])
        return d

    @classmethod
    def from_dict(cls, d: dict[str, Any]) -> StaircaseConfig:
        known = {f.name for f in dataclasses.fields(cls)}
        unknown = sorted(set(d) - known)
        if unknown:
            raise ConfigError(f"unknown staircase setting {unknown[0]!r}; allowed: "
                             f"{', '.join(sorted(known))}")
        d = dict(d)
        for k in ("step_sizes_ms", "up_step_sizes_ms"):
            v = d.get(k)
            if isinstance(v, list):
                d[k] = tuple(v)
            items = d[k] if isinstance(d.get(k), tuple) else (v,)
            if (v is not None or k == "step_sizes_ms") and not all(
                    isinstance(x, int | float) and not isinstance(x, bool) for x in items):
                raise ConfigError(f"{k} must be a number or a list of numbers (ms), got {v!r}")
        return cls(**d)


@dataclass(frozen=True)
class Reversal:
    """A reversal: the 0-based trial of the response that reversed the direction, and the
    level presented on it."""

    trial: int
    level_ms: float
    level_index: int
    counted: bool


@dataclass(frozen=True)
class TrialRecord:
    """One trial of a staircase: the level presented, the response, what followed."""

    trial: int
    level_ms: float
    level_index: int
    correct: bool
    reversal: bool
    step_ms: float
    next_level_ms: float


class Staircase:
    """The staircase state machine.

    Attributes
    ----------
    config : StaircaseConfig

    Examples
    --------
    >>> s = Staircase(StaircaseConfig(start_ms=40, n_reversals=2))
    >>> s.level
    40.0
    >>> _ = s.update(True); _ = s.update(True)   # two correct: one step down
    >>> s.level
    32.0
    """

    def __init__(self, config: StaircaseConfig | None = None):
        self.config = config or StaircaseConfig()
        c = self.config
        self._down = c.down_steps()
        self._up = c.up_steps()
        self._base = float(c.base_step_ms)
        self._ms = LevelGrid(self._base)
        self._lo = None if c.floor_ms is None else _on_grid(c.floor_ms, self._base, "floor_ms")
        self._hi = (None if c.ceiling_ms is None
                    else _on_grid(c.ceiling_ms, self._base, "ceiling_ms"))
        self._idx = _on_grid(c.start_ms, self._base, "start_ms")
        self._run = 0  # > 0: correct responses in a run; < 0: wrong ones
        self._direction = 0  # -1 down, +1 up, 0 not yet moved
        self._initial = bool(c.initial_rule)
        self._reversals: list[Reversal] = []
        self._history: list[TrialRecord] = []
        self.finished = False
        self.finish_reason: str | None = None

    # -- state -----------------------------------------------------------------------------
    @property
    def level(self) -> float:
        """The next level to present, in ms."""
        return self._ms(self._idx)

    @property
    def level_index(self) -> int:
        return self._idx

    @property
    def reversals(self) -> list[Reversal]:
        return list(self._reversals)

    @property
    def reversal_levels_ms(self) -> list[float]:
        """Levels of the counted reversals."""
        return [r.level_ms for r in self._reversals if r.counted]

    @property
    def history(self) -> list[TrialRecord]:
        return list(self._history)

    @property
    def n_trials(self) -> int:
        return len(self._history)

    @property
    def n_counted_reversals(self) -> int:
        return sum(1 for r in self._reversals if r.counted)

    # -- the rule --------------------------------------------------------------------------
    def update(self, correct: bool) -> TrialRecord:
        """Record the response to the current level and move to the next."""
        if self.finished:
            raise RuntimeError(f"the staircase has finished ({self.finish_reason})")
        if not isinstance(correct, bool | int) or correct not in (0, 1):
            raise ProtocolInputError(f"correct must be True or False, got {correct!r}")
        correct = bool(correct)
        c = self.config
        trial = len(self._history)
        presented = self._idx
        if correct:
            self._run = self._run + 1 if self._run > 0 else 1
        else:
            self._run = self._run - 1 if self._run < 0 else -1
        initial = self._initial
        if initial:
            move = -1 if correct else 1
        elif self._run >= c.n_down:
            move = -1
        elif self._run <= -c.n_up:
            move = 1
        else:
            move = 0
        reversal = move != 0 and self._direction != 0 and move != self._direction
        if move:
            self._direction = move
        if reversal:
            counted = c.count_initial_reversals or not initial
            self._reversals.append(Reversal(trial, self._ms(presented), presented, counted))
            self._initial = False  # the initial rule ends at the first reversal
        r = min(self.n_counted_reversals, len(self._down) - 1)
        step = 0
        if move < 0:
            step = -self._down[min(r, len(self._down) - 1)]
        elif move > 0:
            step = self._up[min(r, len(self._up) - 1)]
        if move:
            new = self._idx + step
            if self._lo is not None:
                new = max(new, self._lo)
            if self._hi is not None:
                new = min(new, self._hi)
            self._idx = new
            self._run = 0
        rec = TrialRecord(trial, self._ms(presented), presented, correct, reversal,
                          self._ms(step), self._ms(self._idx))
        self._history.append(rec)
        self._check_stop()
        return rec

    def _check_stop(self) -> None:
        c = self.config
        n = len(self._history)
        rev_ok = c.n_reversals is not None and self.n_counted_reversals >= c.n_reversals
        trials_ok = c.n_trials is not None and n >= c.n_trials
        if c.stop_rule == "or":
            done = rev_ok or trials_ok
        else:
            done = ((c.n_reversals is None or rev_ok) and (c.n_trials is None or trials_ok))
        if done:
            self.finished = True
            parts = [p for p, ok in (("n_reversals", rev_ok), ("n_trials", trials_ok)) if ok]
            self.finish_reason = f" {c.stop_rule} ".join(parts)
        elif c.max_trials is not None and n >= c.max_trials:
            self.finished = True
            self.finish_reason = "max_trials"

    # -- serialisation ---------------------------------------------------------------------
    def to_json(self) -> str:
        """The whole state (config and history) as JSON; :meth:`from_json` restores it."""
        return json.dumps({
            "format": "latency-lab-staircase", "version": 1,
            "config": self.config.to_dict(),
            "responses": [r.correct for r in self._history],
            "state": {"level_index": self._idx, "run": self._run, "direction": self._direction,
                      "initial": self._initial, "finished": self.finished,
                      "finish_reason": self.finish_reason,
                      "reversals": [dataclasses.asdict(r) for r in self._reversals]},
        })

    @classmethod
    def from_json(cls, text: str) -> Staircase:
        """Restore from :meth:`to_json`: the responses are replayed through the rule and the
        result checked against the stored state, so a tampered or inconsistent file fails."""
        try:
            d = json.loads(text)
        except json.JSONDecodeError as e:
            raise ProtocolInputError(f"staircase JSON is malformed: {e.msg} at char {e.pos}"
                                     ) from None
        if not isinstance(d, dict) or d.get("format") != "latency-lab-staircase":
            raise ProtocolInputError("not a latency-lab staircase JSON document")
        if d.get("version") != 1:
            raise ProtocolInputError(f"unsupported staircase version {d.get('version')!r}")
        s = cls(StaircaseConfig.from_dict(d["config"]))
        for i, correct in enumerate(d["responses"]):
            if s.finished:
                raise ProtocolInputError(f"staircase JSON holds responses after it finished "
                                 f"(response {i})")
            s.update(bool(correct))
        st = d["state"]
        mine = {"level_index": s._idx, "run": s._run, "direction": s._direction,
                "initial": s._initial, "finished": s.finished,
                "finish_reason": s.finish_reason,
                "reversals": [dataclasses.asdict(r) for r in s._reversals]}
        for k, v in mine.items():
            if st.get(k) != v:
                raise ProtocolInputError(f"staircase JSON state {k!r} is {st.get(k)!r} but the "
                                 f"responses give {v!r}")
        return s

    # -- PsychoPy ----------------------------------------------------------------------------
    @classmethod
    def from_psychopy(cls, **kwargs: Any) -> Staircase:
        """A staircase that behaves as ``psychopy.data.StairHandler(**kwargs)`` with
        ``stepType='lin'``: for the same responses, the same levels and reversals.

        Accepted keywords: ``startVal``, ``nUp`` (default 1), ``nDown`` (3), ``stepSizes``
        (4; a number or a list), ``nReversals`` (None), ``nTrials`` (0),
        ``applyInitialRule`` (True), ``minVal``, ``maxVal`` (None), ``stepType`` (required,
        'lin' only: StairHandler's default is 'db'); ``extraInfo``, ``method``, ``name``,
        ``autoLog``, ``originPath`` are ignored.

        Notes
        -----
        StairHandler raises ``nReversals`` to ``len(stepSizes)`` when it is smaller (or None),
        and stops only when both ``nReversals`` reversals *and* ``nTrials`` trials are done;
        that is reproduced here (``stop_rule="and"``, no trial cap). One deliberate
        difference: StairHandler adds step sizes to a float level, so a step such as 0.1
        accumulates rounding error; here levels are exact grid values (the grid is the
        greatest common divisor of the start, steps and bounds), so such levels can differ
        from StairHandler's in the last bits. With steps that are binary fractions (8, 4,
        2, 0.5, ...), levels agree exactly.
        """
        allowed = {"startVal", "nUp", "nDown", "stepSizes", "nReversals", "nTrials",
                   "applyInitialRule", "minVal", "maxVal", "stepType", "extraInfo", "method",
                   "name", "autoLog", "originPath"}
        unknown = sorted(set(kwargs) - allowed)
        if unknown:
            raise ConfigError(f"from_psychopy: unknown StairHandler keyword {unknown[0]!r}; "
                             f"accepted: {', '.join(sorted(allowed))}")
        if "startVal" not in kwargs:
            raise ConfigError("from_psychopy: startVal is required")
        if kwargs.get("stepType") != "lin":
            # Left out, StairHandler steps in dB: taking it as 'lin' would give other levels.
            raise ConfigError(
                f"from_psychopy: only stepType='lin' is supported, got "
                f"{kwargs.get('stepType', 'db (StairHandler default)')!r}: add stepType='lin'")
        steps = kwargs.get("stepSizes", 4)
        steps = [float(s) for s in (steps if isinstance(steps, list | tuple) else [steps])]
        n_rev = kwargs.get("nReversals")
        n_rev = len(steps) if n_rev is None else max(int(n_rev), len(steps))
        n_trials = int(kwargs.get("nTrials", 0) or 0)
        start = float(kwargs["startVal"])
        lo, hi = kwargs.get("minVal"), kwargs.get("maxVal")
        values = [start, *steps] + [float(v) for v in (lo, hi) if v is not None]
        base = _grid_of(values)
        cfg = StaircaseConfig(
            start_ms=start, n_down=int(kwargs.get("nDown", 3)), n_up=int(kwargs.get("nUp", 1)),
            step_sizes_ms=tuple(steps), base_step_ms=base,
            floor_ms=None if lo is None else float(lo),
            ceiling_ms=None if hi is None else float(hi),
            initial_rule=bool(kwargs.get("applyInitialRule", True)),
            count_initial_reversals=True, n_reversals=n_rev,
            n_trials=n_trials if n_trials > 0 else None, stop_rule="and", max_trials=None,
            strict_bounds=False)
        return cls(cfg)


def _grid_of(values: list[float]) -> float:
    """The largest step that divides every value (as decimal fractions)."""
    fr = [Fraction(repr(v)).limit_denominator(10**9) for v in values if v != 0]
    if not fr:
        return 1.0
    num = 0
    den = 1
    for f in fr:
        den = den * f.denominator // math.gcd(den, f.denominator)
    for f in fr:
        num = math.gcd(num, abs(f.numerator * (den // f.denominator)))
    return float(Fraction(num, den))
