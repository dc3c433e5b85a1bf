"""Observers: who answers "which interval had the latency?".

Every observer has ``respond(ctx) -> Response``. ``ctx`` is a :class:`TrialContext`: the
trial (its latency and which interval held it) and what the presenter measured in each
interval. An observer raises :class:`AbortSession` to end the session cleanly.

* :class:`SimulatedObserver` answers from a 2AFC psychometric function of the latency
  (the measured one when the presenter reports it), with a lapse rate, seeded.
* :class:`ScriptedObserver` replays a list of responses (correct/wrong, or interval choices).
* :class:`KeyboardObserver` waits for keys from a :class:`KeySource`: the session window's key
  events (:class:`QueueKeySource`, fed by the window's key callback) or a terminal
  (:class:`TerminalKeySource`). "1"/"2" or the left/right arrows answer; Escape pauses, and a
  second Escape aborts.
* :class:`ModelObserver` answers from the swim the renderer measured in each interval: it
  picks the interval whose swim, plus Gaussian decision noise, is larger.
"""

from __future__ import annotations

import queue
import sys
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from typing import IO, Any, ClassVar, Protocol

import numpy as np

from protocols._errors import AbortSession, ProtocolInputError
from protocols.psychometric import P_TWO_DOWN_ONE_UP, Function, psychometric

__all__ = [
    "AbortSession",
    "ConditionObserver",
    "IntervalResult",
    "KeySource",
    "KeyboardObserver",
    "ModelObserver",
    "Observer",
    "QueueKeySource",
    "Response",
    "ScriptedObserver",
    "SimulatedObserver",
    "TerminalKeySource",
    "TrialContext",
]


@dataclass(frozen=True)
class IntervalResult:
    """What the presenter measured while showing one interval.

    Attributes
    ----------
    requested_latency_ms : float
    measured_latency_ms : float or None
        Motion-to-photon latency the renderer measured (None if not measured).
    swim_rms_px : float or None
        RMS swim the renderer measured.
    trace_path : str or None
        The interval's tracker trace, relative to the session folder.
    extra : dict
    frames_presented, frames_missed : int or None
        Frames (or frameslices) presented, and those done after their deadline (None: not
        counted, e.g. a presenter that does not draw).
    present_lag_median_ms, present_lag_p95_ms : float or None
        The measured presentation lag (``renderer_sim.frame_timing.summarize_frames``).
    present_mode : str or None
        ``vsync``, ``frameslices:N``, ``headless``, ``simulated``, ...
    render_median_ms : float or None
        Median time to draw a frame (the render budget is the refresh period).
    """

    requested_latency_ms: float
    measured_latency_ms: float | None = None
    swim_rms_px: float | None = None
    trace_path: str | None = None
    extra: dict[str, Any] = field(default_factory=dict)
    frames_presented: int | None = None
    frames_missed: int | None = None
    present_lag_median_ms: float | None = None
    present_lag_p95_ms: float | None = None
    present_mode: str | None = None
    render_median_ms: float | None = None


@dataclass(frozen=True)
class TrialContext:
    """Everything an observer may use for one response."""

    latency_ms: float
    latency_interval: int
    intervals: tuple[IntervalResult, IntervalResult]
    trial: int
    prompt_t_ns: int
    condition: str = ""  # the trial's condition ([[conditions]] name); "": none


@dataclass(frozen=True)
class Response:
    """An answer: the interval chosen (1 or 2), when, and how."""

    choice: int
    t_ns: int
    rt_ms: float | None = None
    key: str | None = None

    def __post_init__(self) -> None:
        if self.choice not in (1, 2):
            raise ProtocolInputError(f"Response.choice must be 1 or 2, got {self.choice!r}")


class Observer(Protocol):
    def respond(self, ctx: TrialContext) -> Response: ...


def _other(interval: int) -> int:
    return 3 - interval


class SimulatedObserver:
    """Answers correctly with probability ψ(latency), a 2AFC psychometric function.

    Parameters
    ----------
    threshold_ms : float
        The latency detected on 70.7 % of trials (the 2-down-1-up target).
    slope : float
        Slope of the function (Weibull shape; per ms for logistic and normal).
    function : {"weibull", "logistic", "normal"}
    lapse : float
        Lapse rate.
    seed : int
    use_measured : bool
        Use the measured latency of the latency interval when the presenter reports one.
    clock : callable
    """

    def __init__(self, threshold_ms: float, slope: float = 3.5, *, function: Function = "weibull",
                 lapse: float = 0.0, seed: int = 0, use_measured: bool = True,
                 p_threshold: float = P_TWO_DOWN_ONE_UP,
                 clock: Callable[[], int] = time.monotonic_ns):
        psychometric(1.0, threshold_ms, slope, function=function, lapse=lapse,
                     p_threshold=p_threshold)  # validates
        self.threshold_ms = float(threshold_ms)
        self.slope = float(slope)
        self.function = function
        self.lapse = float(lapse)
        self.p_threshold = float(p_threshold)
        self.seed = int(seed)
        self.rng = np.random.default_rng(self.seed)
        self.use_measured = use_measured
        self.clock = clock

    def p_correct(self, latency_ms: float) -> float:
        return float(psychometric(max(latency_ms, 0.0), self.threshold_ms, self.slope,
                                  function=self.function, lapse=self.lapse,
                                  p_threshold=self.p_threshold))

    def respond(self, ctx: TrialContext) -> Response:
        lat = ctx.latency_ms
        measured = ctx.intervals[ctx.latency_interval - 1].measured_latency_ms
        ref = ctx.intervals[_other(ctx.latency_interval) - 1].measured_latency_ms
        if self.use_measured and measured is not None:
            # Latency relative to the reference interval (the platform's own baseline).
            lat = measured - (ref or 0.0)
        correct = self.rng.random() < self.p_correct(lat)
        choice = ctx.latency_interval if correct else _other(ctx.latency_interval)
        return Response(choice, self.clock(), None, None)


class ScriptedObserver:
    """Replays scripted responses: ``correct`` (True/False per trial) or ``choices`` (1/2).

    Raises :class:`AbortSession` when the script runs out (or at ``abort_after``).
    """

    def __init__(self, correct: Sequence[bool] | None = None, *,
                 choices: Sequence[int] | None = None, abort_after: int | None = None,
                 clock: Callable[[], int] = time.monotonic_ns):
        if (correct is None) == (choices is None):
            raise ProtocolInputError("give exactly one of correct=[...] or choices=[...]")
        if choices is not None and any(c not in (1, 2) for c in choices):
            raise ProtocolInputError("choices must be 1 or 2")
        # Either True/False per trial (``correct``) or the interval chosen (``choices``).
        self._by_correct = correct is not None
        self._script: list[int] = ([int(bool(c)) for c in correct] if correct is not None
                                   else [int(c) for c in choices or ()])
        self.abort_after = abort_after
        self.clock = clock
        self.n = 0

    def respond(self, ctx: TrialContext) -> Response:
        if self.n >= len(self._script) or (self.abort_after is not None
                                           and self.n >= self.abort_after):
            raise AbortSession(f"the script ran out after {self.n} responses")
        v = self._script[self.n]
        self.n += 1
        if self._by_correct:
            choice = ctx.latency_interval if v else _other(ctx.latency_interval)
        else:
            choice = v
        return Response(choice, self.clock(), None, None)


class ModelObserver:
    """Answers from the measured swim: the interval with the larger swim plus noise.

    Parameters
    ----------
    noise_px : float
        SD of the Gaussian decision noise added to each interval's RMS swim, in pixels.
    seed : int
    """

    def __init__(self, noise_px: float = 0.5, *, seed: int = 0,
                 clock: Callable[[], int] = time.monotonic_ns):
        if not noise_px >= 0:
            raise ProtocolInputError(f"noise_px must be >= 0, got {noise_px!r}")
        self.noise_px = float(noise_px)
        self.rng = np.random.default_rng(seed)
        self.clock = clock

    def respond(self, ctx: TrialContext) -> Response:
        swims = [iv.swim_rms_px for iv in ctx.intervals]
        if any(s is None for s in swims):
            raise ProtocolInputError("the model observer needs swim_rms_px measured in both "
                                     "intervals")
        d = np.asarray(swims, dtype=float) + self.rng.normal(0.0, self.noise_px, 2)
        return Response(1 if d[0] >= d[1] else 2, self.clock(), None, None)


class ConditionObserver:
    """One observer per condition: each trial goes to the observer of its condition
    (:attr:`TrialContext.condition`), so that a simulated participant can have a different
    threshold in each condition.

    Parameters
    ----------
    observers : mapping
        Condition name -> observer. A trial of a condition not in it (a practice trial has
        condition "") goes to ``default``.
    default : Observer, optional
        Without it such a trial is a :class:`ProtocolInputError` naming the condition.
    """

    def __init__(self, observers: dict[str, Observer], *, default: Observer | None = None):
        if not observers and default is None:
            raise ProtocolInputError("ConditionObserver needs at least one observer")
        self.observers = dict(observers)
        self.default = default

    def respond(self, ctx: TrialContext) -> Response:
        obs = self.observers.get(ctx.condition, self.default)
        if obs is None:
            raise ProtocolInputError(
                f"no observer for condition {ctx.condition!r} (observers for: "
                f"{', '.join(sorted(self.observers))}); give one, or a default")
        return obs.respond(ctx)


# --------------------------------------------------------------------------- keyboard
class KeySource(Protocol):
    """Where key presses come from: ``get(timeout_s)`` returns ``(name, t_ns)`` or None."""

    def get(self, timeout_s: float | None) -> tuple[str, int] | None: ...


class QueueKeySource:
    """Key events pushed by a window's key callback (thread-safe)."""

    def __init__(self, pump: Callable[[], Any] | None = None):
        self._q: queue.Queue[tuple[str, int]] = queue.Queue()
        self.pump = pump

    def push(self, name: str, t_ns: int) -> None:
        """The window's key callback: ``window.on_key(source.push)``."""
        self._q.put((str(name), int(t_ns)))

    def drain(self) -> list[tuple[str, int]]:
        """Take every queued key event, oldest first."""
        out = []
        while True:
            try:
                out.append(self._q.get_nowait())
            except queue.Empty:
                return out

    def clear(self) -> None:
        self.drain()

    def get(self, timeout_s: float | None) -> tuple[str, int] | None:
        deadline = None if timeout_s is None else time.monotonic() + timeout_s
        while True:
            if self.pump is not None:
                self.pump()  # let the window deliver its events
            try:
                return self._q.get(timeout=0.005 if self.pump is not None else (
                    None if deadline is None else max(0.0, deadline - time.monotonic())))
            except queue.Empty:
                if deadline is not None and time.monotonic() >= deadline:
                    return None


class TerminalKeySource:
    """Keys typed at a terminal, one per line ("1", "2", "left", "right", "esc")."""

    def __init__(self, stream: IO[str] | None = None,
                 clock: Callable[[], int] = time.monotonic_ns):
        self.stream = stream if stream is not None else sys.stdin
        self.clock = clock

    def get(self, timeout_s: float | None) -> tuple[str, int] | None:
        line = self.stream.readline()
        if line == "":
            raise AbortSession("the terminal closed (end of input)")
        name = line.strip().lower()
        return ({"esc": "escape", "q": "escape"}.get(name, name), self.clock())


class KeyboardObserver:
    """A participant answering with keys.

    Parameters
    ----------
    source : KeySource
    keys : dict
        Key name to interval (default "1"/"left" -> 1, "2"/"right" -> 2).
    on_pause : callable, optional
        Called after the first Escape (show a pause screen); any answer key resumes and a
        second Escape aborts.
    timeout_s : float, optional
        Give up waiting after this long (raises AbortSession).
    clock : callable
        The clock the key times are on (for response times).
    """

    DEFAULT_KEYS: ClassVar[dict[str, int]] = {"1": 1, "2": 2, "left": 1, "right": 2,
                                              "num_1": 1, "num_2": 2}

    def __init__(self, source: KeySource, *, keys: dict[str, int] | None = None,
                 on_pause: Callable[[], Any] | None = None, on_resume: Callable[[], Any] | None
                 = None, timeout_s: float | None = None,
                 clock: Callable[[], int] = time.monotonic_ns):
        self.source = source
        self.keys = dict(self.DEFAULT_KEYS if keys is None else keys)
        if any(v not in (1, 2) for v in self.keys.values()):
            raise ProtocolInputError("keys must map to interval 1 or 2")
        self.on_pause = on_pause
        self.on_resume = on_resume
        self.timeout_s = timeout_s
        self.clock = clock

    def respond(self, ctx: TrialContext) -> Response:
        paused = False
        while True:
            ev = self.source.get(self.timeout_s)
            if ev is None:
                raise AbortSession(f"no response within {self.timeout_s} s")
            name, t = ev
            if name == "escape":
                if paused:
                    raise AbortSession("aborted with a second Escape")
                paused = True
                if self.on_pause is not None:
                    self.on_pause()
                continue
            if name in self.keys:
                if paused:
                    paused = False
                    if self.on_resume is not None:
                        self.on_resume()
                    continue  # the key that resumes does not answer
                rt = (t - ctx.prompt_t_ns) / 1e6 if t >= ctx.prompt_t_ns else None
                return Response(self.keys[name], t, rt, name)
