"""Simulated studies: N participants with known thresholds, run through the real session code.

Each simulated participant has a threshold drawn from a normal distribution (by default the
paper's: mean 15.0 ms, SD 3.1 ms, over 12 participants), truncated at ``min_threshold_ms``;
a :class:`~protocols.observers.SimulatedObserver` answers, and a presenter (by default
:class:`~protocols.session.NullPresenter`) stands in for the display. The data directory has
exactly the format of real sessions, so ``analysis`` reads both alike; each ``session.json``
says ``"simulated": true`` (:data:`SIMULATED_KEY`), so that simulated participants are never
taken for real ones. The true thresholds are written to ``DATA_DIR/simulation.json`` next to
them (atomically).
"""

from __future__ import annotations

import json
import os
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from labio import write_text_atomic
from protocols._errors import ProtocolInputError
from protocols.config import StudyConfig
from protocols.observers import ConditionObserver, SimulatedObserver
from protocols.session import NullPresenter, SessionResult, SessionRunner

__all__ = ["SIMULATED_KEY", "SimulatedParticipant", "check_threshold", "draw_participants",
           "simulate_study", "thresholds_above_ceiling"]

#: The session header's key that marks a simulated session (``"simulated": true``).
SIMULATED_KEY = "simulated"


class _SimulatedSessionRunner(SessionRunner):
    """The real session runner, whose header marks the session as simulated from the start."""

    def _new_header(self) -> dict[str, Any]:
        return {**super()._new_header(), SIMULATED_KEY: True}


@dataclass(frozen=True)
class SimulatedParticipant:
    participant: str
    threshold_ms: float
    slope: float
    lapse: float
    seed: int


def draw_participants(n: int = 12, *, mean_ms: float = 15.0, sd_ms: float = 3.1,
                      slope: float = 3.5, lapse: float = 0.02, seed: int = 0,
                      min_threshold_ms: float = 1.0) -> list[SimulatedParticipant]:
    """Draw ``n`` participants (IDs ``S01``, ``S02``, ...), reproducibly from ``seed``."""
    if not isinstance(n, int) or n < 1:
        raise ProtocolInputError(f"n must be an integer >= 1, got {n!r}")
    if not (sd_ms >= 0 and mean_ms > 0 and slope > 0 and 0 <= lapse < 0.5):
        raise ProtocolInputError("need mean_ms > 0, sd_ms >= 0, slope > 0 and lapse in [0, 0.5)")
    rng = np.random.default_rng([seed, 11])
    th = np.maximum(rng.normal(mean_ms, sd_ms, n), min_threshold_ms)
    seeds = rng.integers(0, 2**31, n)
    width = max(2, len(str(n)))
    return [SimulatedParticipant(f"S{i + 1:0{width}d}", float(t), float(slope), float(lapse),
                                 int(s)) for i, (t, s) in enumerate(zip(th, seeds, strict=True))]


def simulate_study(data_dir: str | os.PathLike[str], study: StudyConfig | None = None, *,
                   participants: list[SimulatedParticipant] | None = None,
                   sessions: int = 1, learning_ms_per_session: float = 0.0,
                   presenter_factory: Callable[[SimulatedParticipant, int], Any] | None = None,
                   seed: int = 0, progress: Callable[[int, int], Any] | None = None,
                   software_version: str | None = None,
                   condition_effects_ms: dict[str, float] | None = None,
                   **draw: Any) -> list[SessionResult]:
    """Run a whole simulated study into ``data_dir``.

    Parameters
    ----------
    data_dir : path-like
    study : StudyConfig, optional
        The design (default: the default design).
    participants : list of SimulatedParticipant, optional
        Default: :func:`draw_participants` with ``draw`` keywords and ``seed``.
    sessions : int
        Sessions per participant.
    learning_ms_per_session : float
        How much each participant's threshold falls per session (the paper saw thresholds
        fall over sessions); the threshold never goes below 1 ms.
    presenter_factory : callable, optional
        ``(participant, session) -> presenter``; default a NullPresenter.
    seed : int
    progress : callable, optional
        Called with ``(done, total)`` sessions.
    software_version : str, optional
        Recorded in each session header (default: the installed latency-lab's version).
    condition_effects_ms : dict, optional
        Condition name -> ms added to each participant's threshold in that condition (a
        known difference between conditions; the threshold never goes below 1 ms). Each
        condition's observer draws its own random responses. ``simulation.json``'s truth
        then has a row per condition (``condition``).
    """
    study = study or StudyConfig()
    effects = dict(condition_effects_ms or {})
    unknown = sorted(set(effects) - set(study.condition_names))
    if unknown:
        raise ProtocolInputError(
            f"condition_effects_ms names {unknown[0]!r}, which is not a condition of the study "
            f"(its conditions: {', '.join(study.condition_names) or 'none'})")
    if not all(isinstance(v, int | float) and np.isfinite(v) for v in effects.values()):
        raise ProtocolInputError("condition_effects_ms values must be finite numbers of ms")
    people = participants or draw_participants(seed=seed, **draw)
    out = Path(data_dir)
    out.mkdir(parents=True, exist_ok=True)
    results = []
    total = len(people) * sessions
    truth = []
    for p in people:
        for s in range(1, sessions + 1):
            th = max(1.0, p.threshold_ms - learning_ms_per_session * (s - 1))
            obs: Any = SimulatedObserver(th, p.slope, lapse=p.lapse, seed=p.seed + 1000 * s)
            # Each condition's own observer and draws; the study's first condition, where
            # its effect is 0, answers with the participant's own observer.
            by_cond: dict[str, tuple[float, Any]] = {}
            for j, name in enumerate(study.condition_names, start=1):
                th_c = max(1.0, th + float(effects.get(name, 0.0)))
                by_cond[name] = (th_c, obs if j == 1 and th_c == th else SimulatedObserver(
                    th_c, p.slope, lapse=p.lapse, seed=p.seed + 1000 * s + 100_003 * j))
            if by_cond:
                obs = ConditionObserver({n: o for n, (_, o) in by_cond.items()}, default=obs)
            pres = presenter_factory(p, s) if presenter_factory else NullPresenter()
            runner = _SimulatedSessionRunner(study, participant=p.participant, session=s,
                                             data_dir=out, observer=obs, presenter=pres,
                                             seed=p.seed * 7 + s,
                                             software_version=software_version)
            results.append(runner.run())
            if by_cond:
                truth += [{"participant": p.participant, "session": s, "condition": name,
                           "threshold_ms": th_c, "slope": p.slope, "lapse": p.lapse,
                           "function": "weibull"} for name, (th_c, _) in by_cond.items()]
            else:
                truth.append({"participant": p.participant, "session": s,
                              "threshold_ms": th, "slope": p.slope, "lapse": p.lapse,
                              "function": "weibull"})
            if progress is not None:
                progress(len(results), total)
    write_text_atomic(out / "simulation.json", json.dumps({
        "format": "latency-lab-simulation", "version": 1, "seed": seed,
        "sessions": sessions, "learning_ms_per_session": learning_ms_per_session,
        "truth": truth}, indent=2) + "\n")
    return results


def _ceiling_ms(study: StudyConfig | None) -> float | None:
    """The highest level the study's staircases can present (None: no ceiling)."""
    ceilings = [c.ceiling_ms for c in (study or StudyConfig()).staircases]
    return None if any(c is None for c in ceilings) else max(c for c in ceilings if c is not None)


def check_threshold(threshold_ms: float, study: StudyConfig | None = None) -> None:
    """:class:`ProtocolInputError` where a simulated threshold lies above the ceiling of the
    study's staircases (default: the default design's, 100 ms): they cannot present a latency
    that high, so every estimate would be wrong. The message names the ceiling."""
    ceiling = _ceiling_ms(study)
    if ceiling is not None and threshold_ms > ceiling:
        raise ProtocolInputError(
            f"a simulated threshold of {threshold_ms:g} ms is above the staircases' ceiling "
            f"of {ceiling:g} ms, which they cannot measure; use a threshold below {ceiling:g} "
            f"ms, or a study design with a higher ceiling_ms")


def thresholds_above_ceiling(people: list[SimulatedParticipant],
                             study: StudyConfig | None = None) -> tuple[int, float | None]:
    """How many of ``people`` have a threshold above the staircases' ceiling, and the
    ceiling (None, and 0, where the staircases have none)."""
    ceiling = _ceiling_ms(study)
    if ceiling is None:
        return 0, None
    return sum(p.threshold_ms > ceiling for p in people), ceiling
