"""Randomly interleaved staircases, seeded, serialisable with their random state.

``order="shuffled"`` runs the active staircases in passes, each pass a fresh random
permutation; ``order="random"`` picks one of the active staircases uniformly every trial;
``order="sequential"`` runs them in passes in their order (PsychoPy's
``MultiStairHandler(method='sequential')``). A finished staircase leaves the pool (and the
rest of the current pass).

The procedures may be staircases (:class:`protocols.StaircaseConfig`) or psi procedures
(:class:`protocols.psi.PsiConfig`), built by :func:`protocols.psi.procedure_from_config`;
each may carry a label (a condition's name), which its trials name (:attr:`NextTrial.label`).

The interleaver also draws each trial's interval order from the same generator, so one seeded
``numpy.random.Generator`` fixes the whole trial sequence; :meth:`Interleaved.to_json`
includes its state, and the state after replaying the same responses is identical.
"""

from __future__ import annotations

import json
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Literal

import numpy as np

from protocols._errors import ProtocolInputError
from protocols.psi import (
    Procedure,
    ProcedureConfig,
    config_from_dict,
    procedure_from_config,
    procedure_from_json,
)
from protocols.staircase import TrialRecord

__all__ = ["Interleaved", "NextTrial"]


@dataclass(frozen=True)
class NextTrial:
    """What to present next: which staircase, its level, and which interval holds it."""

    staircase: int
    level_ms: float
    level_index: int
    latency_interval: int  # 1 or 2
    trial: int  # 0-based across all staircases
    staircase_trial: int  # 0-based within the staircase
    label: str = ""  # the staircase's label (its condition), "" where none


class Interleaved:
    """K staircases interleaved at random.

    Parameters
    ----------
    configs : sequence of StaircaseConfig or PsiConfig
    seed : int
        Seed of the generator that orders the trials and the intervals.
    order : {"shuffled", "random", "sequential"}
    labels : sequence of str, optional
        One label per procedure (e.g. its condition's name); default all "".
    """

    def __init__(self, configs: Sequence[ProcedureConfig], *,
                 seed: int, order: Literal["shuffled", "random", "sequential"] = "shuffled",
                 labels: Sequence[str] | None = None):
        if not configs:
            raise ProtocolInputError("Interleaved needs at least one staircase")
        if order not in ("shuffled", "random", "sequential"):
            raise ProtocolInputError(f"order must be 'shuffled', 'random' or 'sequential', "
                                     f"got {order!r}")
        if not isinstance(seed, int | np.integer) or isinstance(seed, bool):
            raise ProtocolInputError(f"seed must be an integer, got {seed!r}")
        labels = tuple(labels) if labels is not None else ("",) * len(configs)
        if len(labels) != len(configs) or not all(isinstance(x, str) for x in labels):
            raise ProtocolInputError(f"labels must be {len(configs)} strings, one per "
                                     f"staircase, got {labels!r}")
        self.configs = tuple(configs)
        self.labels: tuple[str, ...] = labels
        self.seed = int(seed)
        self.order = order
        self.staircases: list[Procedure] = [procedure_from_config(c) for c in self.configs]
        self.rng = np.random.default_rng(self.seed)
        self._pass: list[int] = []
        self._pending: NextTrial | None = None
        self.n_trials = 0

    @property
    def finished(self) -> bool:
        return all(s.finished for s in self.staircases)

    def _active(self) -> list[int]:
        return [i for i, s in enumerate(self.staircases) if not s.finished]

    def next_trial(self) -> NextTrial:
        """The next trial (the same one until :meth:`update` is called)."""
        if self._pending is not None:
            return self._pending
        active = self._active()
        if not active:
            raise RuntimeError("all staircases have finished")
        if self.order == "random":
            k = active[int(self.rng.integers(len(active)))]
        else:
            self._pass = [i for i in self._pass if i in active]
            if not self._pass:
                self._pass = (list(active) if self.order == "sequential"
                              else [active[i] for i in self.rng.permutation(len(active))])
            k = self._pass.pop(0)
        interval = 1 + int(self.rng.integers(2))
        s = self.staircases[k]
        self._pending = NextTrial(k, s.level, s.level_index, interval, self.n_trials,
                                  s.n_trials, self.labels[k])
        return self._pending

    def update(self, correct: bool) -> TrialRecord:
        """Record the response to the pending trial; returns the staircase's TrialRecord."""
        if self._pending is None:
            raise RuntimeError("update() called with no pending trial: call next_trial() first")
        rec = self.staircases[self._pending.staircase].update(correct)
        self._pending = None
        self.n_trials += 1
        return rec

    # -- serialisation -------------------------------------------------------------------
    def to_json(self) -> str:
        """State including every procedure and the generator's state (``labels`` only where
        some label is not empty, so a document without labels is as before)."""
        d = {
            "format": "latency-lab-interleaved", "version": 1, "seed": self.seed,
            "order": self.order, "n_trials": self.n_trials, "pass": list(self._pass),
            "pending": None if self._pending is None else self._pending.__dict__,
            "rng": self.rng.bit_generator.state,
            "staircases": [json.loads(s.to_json()) for s in self.staircases],
        }
        if any(self.labels):
            d["labels"] = list(self.labels)
        if self._pending is not None and not self._pending.label:
            d["pending"] = {k: v for k, v in self._pending.__dict__.items() if k != "label"}
        return json.dumps(d)

    @classmethod
    def from_json(cls, text: str) -> Interleaved:
        """Restore from :meth:`to_json` (staircases, psi procedures and labels; a document
        written before psi and labels loads as it did)."""
        try:
            d = json.loads(text)
        except json.JSONDecodeError as e:
            raise ProtocolInputError(f"interleaved JSON is malformed: {e.msg} at char {e.pos}"
                                     ) from None
        if (not isinstance(d, dict) or d.get("format") != "latency-lab-interleaved"
                or d.get("version") != 1):
            raise ProtocolInputError("not a latency-lab interleaved-staircases JSON document (v1)")
        configs = [config_from_dict(s["config"]) for s in d["staircases"]]
        obj = Interleaved(configs, seed=d["seed"], order=d["order"], labels=d.get("labels"))
        obj.staircases = [procedure_from_json(json.dumps(s)) for s in d["staircases"]]
        obj.rng.bit_generator.state = d["rng"]
        obj._pass = list(d["pass"])
        obj._pending = None if d["pending"] is None else NextTrial(**d["pending"])
        obj.n_trials = int(d["n_trials"])
        return obj
