"""A PsychoPy ``MultiStairHandler``-style constructor: interleaved staircases from a
``conditions`` list of dicts.

``MultiStair(conditions=[{"label": "near", "startVal": 40, "stepSizes": [8, 4, 2],
"nUp": 1, "nDown": 2, "nReversals": 10, "nTrials": 30, "minVal": 0, "maxVal": 100}, ...],
method="random", seed=1)`` behaves as ``psychopy.data.MultiStairHandler(stairType='simple',
method=..., conditions=..., nTrials=50)``: each condition is one
:meth:`protocols.Staircase.from_psychopy` staircase (its StairHandler keywords: ``startVal``,
``nUp``, ``nDown``, ``stepSizes``, ``nReversals``, ``nTrials`` (default the handler's
``nTrials``, 50), ``applyInitialRule``, ``minVal``, ``maxVal``, and ``stepType``, which
must be given as 'lin': StairHandler's default is 'db', which is not supported); every
other key (``label`` is required) stays in the condition dict that each trial hands back, as
PsychoPy's does. It is an :class:`protocols.Interleaved` (labels: the conditions' labels), so
the session runner, its JSON state and resumption work as for any interleaved staircases, and
it can be driven the PsychoPy way::

    for level_ms, condition in stairs:
        stairs.addResponse(correct)

What matches PsychoPy (``tests/test_multistair_psychopy.py`` against recorded
``MultiStairHandler`` runs): with ``method="sequential"`` the whole trial sequence (which
condition, which level), every condition's levels, reversal intensities and trial count, and
when each stops; with ``"random"``, where responses depend only on the condition and the level,
every condition's own sequence (levels, reversals, trials).

What cannot match: the order of the conditions under ``"random"`` and ``"fullRandom"``.
PsychoPy shuffles with its own ``numpy.random.RandomState(randomSeed)``; here one seeded
``numpy.random.Generator`` orders the trials (and draws the latency interval), so a seed
gives a different, but equally reproducible and resumable, order. ``"random"`` is a shuffled
pass over the running conditions in both. ``"fullRandom"`` is here one uniform pick among the
running conditions each trial (``Interleaved(order="random")``); PsychoPy draws passes of n
picks with replacement, and a condition that finishes inside such a pass and is drawn again
ends PsychoPy's loop early (its StairHandler raises StopIteration); here it is not drawn.
Levels are exact grid values, as :meth:`~protocols.Staircase.from_psychopy` notes.
"""

from __future__ import annotations

import json
from collections.abc import Iterator, Sequence
from typing import Any, Literal

from protocols._errors import ConfigError, ProtocolInputError
from protocols.interleave import Interleaved
from protocols.staircase import Staircase, StaircaseConfig, TrialRecord

__all__ = ["STAIRHANDLER_KEYS", "MultiStair"]

#: The condition keys that go to the condition's StairHandler (the rest is condition data).
STAIRHANDLER_KEYS = ("startVal", "nUp", "nDown", "stepSizes", "nReversals", "nTrials",
                     "applyInitialRule", "minVal", "maxVal", "stepType")
_ORDERS: dict[str, Literal["shuffled", "random", "sequential"]] = {
    "random": "shuffled", "fullRandom": "random", "sequential": "sequential"}


def _configs(conditions: Sequence[dict[str, Any]], n_trials: int
             ) -> tuple[list[StaircaseConfig], list[str]]:
    if isinstance(conditions, dict | str) or not isinstance(conditions, Sequence) \
            or not conditions:
        raise ConfigError("MultiStair: conditions must be a non-empty list of dicts")
    configs, labels = [], []
    for i, cond in enumerate(conditions):
        if not isinstance(cond, dict):
            raise ConfigError(f"MultiStair: conditions[{i}] must be a dict, got "
                              f"{type(cond).__name__}")
        for key in ("label", "startVal"):
            if key not in cond:
                raise ConfigError(f"MultiStair: conditions[{i}] needs a {key!r} (PsychoPy's "
                                  f"MultiStairHandler requires 'label' and 'startVal')")
        label = cond["label"]
        if not isinstance(label, str) or not label:
            raise ConfigError(f"MultiStair: conditions[{i}]['label'] must be a non-empty "
                              f"string, got {label!r}")
        if cond.get("stepType") != "lin":
            raise ConfigError(f"MultiStair: conditions[{i}] ({label!r}) has stepType "
                              f"{cond.get('stepType', 'db (StairHandler default)')!r}; only "
                              f"'lin' is supported: add 'stepType': 'lin'")
        kw = {k: cond[k] for k in STAIRHANDLER_KEYS if k in cond}
        kw.setdefault("nTrials", n_trials)
        try:
            configs.append(Staircase.from_psychopy(**kw).config)
        except ConfigError as e:
            raise ConfigError(f"MultiStair: conditions[{i}] ({label!r}): {e}") from None
        labels.append(label)
    return configs, labels


class MultiStair(Interleaved):
    """Interleaved staircases built from PsychoPy-style condition dicts (module notes).

    Parameters
    ----------
    conditions : list of dict
        One dict per staircase, each with ``label`` and ``startVal``.
    method : {"random", "sequential", "fullRandom"}
    seed : int
        Seed of the trial order (PsychoPy's ``randomSeed``; required here).
    nTrials : int
        A condition's ``nTrials`` where it gives none (PsychoPy's default 50).
    """

    def __init__(self, conditions: Sequence[dict[str, Any]], *,
                 method: Literal["random", "sequential", "fullRandom"] = "random",
                 seed: int, nTrials: int = 50):
        if method not in _ORDERS:
            raise ConfigError(f"MultiStair: method must be 'random', 'sequential' or "
                              f"'fullRandom', got {method!r}")
        configs, labels = _configs(conditions, nTrials)
        super().__init__(configs, seed=seed, order=_ORDERS[method], labels=labels)
        self.method = method
        self.conditions: list[dict[str, Any]] = [dict(c) for c in conditions]

    # -- the PsychoPy way ------------------------------------------------------------------
    def __iter__(self) -> Iterator[tuple[float, dict[str, Any]]]:
        return self

    def __next__(self) -> tuple[float, dict[str, Any]]:
        """The next trial's level and its condition dict (StopIteration when all are done)."""
        if self.finished:
            raise StopIteration
        nt = self.next_trial()
        return nt.level_ms, self.conditions[nt.staircase]

    def addResponse(self, result: bool | int) -> TrialRecord:
        """Record 1/True (correct) or 0/False for the current trial."""
        return self.update(result)  # type: ignore[arg-type]

    def staircase(self, label: str) -> Staircase:
        """The staircase of the condition labelled ``label`` (the first, if several)."""
        if label not in self.labels:
            raise ProtocolInputError(f"MultiStair: no condition labelled {label!r}; labels: "
                                     f"{', '.join(self.labels)}")
        s = self.staircases[self.labels.index(label)]
        assert isinstance(s, Staircase)
        return s

    # -- state -----------------------------------------------------------------------------
    def to_json(self) -> str:
        """:meth:`Interleaved.to_json` with the method and the condition dicts."""
        d = json.loads(super().to_json())
        d["multistair"] = {"method": self.method, "conditions": self.conditions}
        return json.dumps(d)

    @classmethod
    def from_json(cls, text: str) -> MultiStair:
        inter = Interleaved.from_json(text)
        extra = json.loads(text).get("multistair")
        if not isinstance(extra, dict):
            raise ProtocolInputError("not a MultiStair JSON document (no 'multistair' entry)")
        obj = cls.__new__(cls)
        obj.__dict__.update(inter.__dict__)
        obj.method = extra["method"]
        obj.conditions = [dict(c) for c in extra["conditions"]]
        return obj
