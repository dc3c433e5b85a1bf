r"""The psi method (Kontsevich & Tyler 1999) on the staircases' grid of levels.

A Bayesian adaptive procedure for 2IFC: a posterior over a grid of psychometric-function
parameters (threshold :math:`t`, slope :math:`\beta`, lapse :math:`\lambda`; guess 0.5) is
updated after every response, and the next level is the one, among every level of the grid
``index · base_step_ms`` in ``[floor_ms, ceiling_ms]``, that minimises the expected entropy
of the posterior after the next response. It stops after ``n_trials`` trials.

The psychometric function is :func:`protocols.psychometric.psychometric` (the one definition
the observers and the fits use), so the threshold parameter is the same quantity the
staircases estimate: the level correct on :math:`p_t = 2^{-1/2}` (70.7 %) of trials.

Entropy
-------
``marginal=True`` (the default) is the psi-marginal method (Prins 2013): the entropy of the
threshold's marginal posterior, so that trials are not spent on the slope and lapse, which
are nuisance parameters here. ``marginal=False`` is Kontsevich & Tyler's original, the
entropy of the joint posterior. Both are vectorised numpy over (levels × parameter grid):
with the table :math:`P_{x\theta}` of probabilities correct precomputed (shared by every
procedure of the same grid), a trial costs two products of the posterior with it (well under
10 ms at the default grid: ``latency-lab bench --only protocols.efficiency`` measures it).
The expected entropies are rounded to 1e-9 nats before the smallest is picked (the lowest
level among ties), so the choice does not hinge on the last bits of a sum.

State
-----
:meth:`Psi.to_json` holds the config and the levels and responses; :meth:`Psi.from_json`
replays them through the rule and refuses a document whose levels the rule does not give,
so a resumed session presents the same next levels. There are no reversals
(:attr:`Psi.reversals` is empty); :meth:`Psi.estimate` gives the posterior's threshold (mean,
median, credible interval).

The package ``questplus`` (QUEST+, Watson 2017) was not used: it works on xarray grids of
float intensities, serialises through json_tricks, and its update is slower than this one;
the method here is the same computation on the integer level grid.
"""

from __future__ import annotations

import dataclasses
import functools
import json
import math
from dataclasses import dataclass
from typing import Any, Literal

import numpy as np
from scipy import special

from protocols._errors import ConfigError, ProtocolInputError
from protocols.psychometric import P_TWO_DOWN_ONE_UP, link, link_inverse, to_u
from protocols.staircase import (
    LevelGrid,
    Reversal,
    Staircase,
    StaircaseConfig,
    TrialRecord,
    _on_grid,
)

__all__ = ["Procedure", "ProcedureConfig", "Psi", "PsiConfig", "PsiEstimate",
           "config_from_dict", "procedure_from_config"]

#: The default lapse grid (the fits bound the lapse to [0, 0.06]).
DEFAULT_LAPSES = (0.0, 0.01, 0.02, 0.04)
#: Default slope grids: the Weibull's shape; the normal's and logistic's per ms.
DEFAULT_SLOPES = {"weibull": tuple(float(v) for v in np.round(np.geomspace(1.0, 12.0, 10), 4)),
                  "normal": tuple(float(v) for v in np.round(np.geomspace(0.02, 2.0, 10), 5)),
                  "logistic": tuple(float(v) for v in np.round(np.geomspace(0.03, 3.0, 10), 5))}
_ROUND = 9  # decimals (nats) the expected entropies are rounded to before the choice


def _floats(v: Any, field: str) -> tuple[float, ...]:
    items = v if isinstance(v, list | tuple) else (v,)
    if not items or not all(isinstance(x, int | float) and not isinstance(x, bool)
                            and math.isfinite(x) for x in items):
        raise ConfigError(f"PsiConfig.{field} must be a non-empty list of finite numbers, "
                          f"got {v!r}")
    return tuple(float(x) for x in items)


@dataclass(frozen=True)
class PsiConfig:
    """Parameters of one psi procedure.

    Attributes
    ----------
    start_ms : float
        The first level (later levels are chosen by the method).
    n_trials : int
        Trials to run.
    base_step_ms, floor_ms, ceiling_ms : float
        The grid of levels, as :class:`protocols.StaircaseConfig`'s (both bounds required).
    function : {"weibull", "normal", "logistic"}
    thresholds_ms : tuple of float, optional
        The threshold grid (default every 1 ms above the floor up to the ceiling, or every
        ``base_step_ms`` where that is coarser).
    slopes : tuple of float, optional
        The slope grid (default :data:`DEFAULT_SLOPES` of the function).
    lapses : tuple of float
        The lapse grid (default :data:`DEFAULT_LAPSES`).
    guess : float
        0.5 for 2IFC.
    p_threshold : float
        The proportion correct that defines the threshold (70.7 %).
    marginal : bool
        Minimise the entropy of the threshold's marginal posterior (psi-marginal) rather
        than the joint posterior's.
    """

    start_ms: float = 40.0
    n_trials: int = 60
    base_step_ms: float = 0.5
    floor_ms: float = 0.0
    ceiling_ms: float = 100.0
    function: Literal["weibull", "normal", "logistic"] = "weibull"
    thresholds_ms: tuple[float, ...] | None = None
    slopes: tuple[float, ...] | None = None
    lapses: tuple[float, ...] = DEFAULT_LAPSES
    guess: float = 0.5
    p_threshold: float = P_TWO_DOWN_ONE_UP
    marginal: bool = True

    def __post_init__(self) -> None:
        b = self.base_step_ms
        if not (isinstance(b, int | float) and not isinstance(b, bool) and math.isfinite(b)
                and b > 0):
            raise ConfigError(f"PsiConfig.base_step_ms must be finite and > 0, got {b!r}")
        for name in ("start_ms", "floor_ms", "ceiling_ms"):
            v = getattr(self, name)
            if not (isinstance(v, int | float) and not isinstance(v, bool) and math.isfinite(v)):
                raise ConfigError(f"PsiConfig.{name} must be a finite number of ms, got {v!r}")
            _on_grid(v, b, name)
        if not self.floor_ms < self.ceiling_ms:
            raise ConfigError(f"PsiConfig.floor_ms ({self.floor_ms}) must be below "
                              f"ceiling_ms ({self.ceiling_ms})")
        if not self.floor_ms <= self.start_ms <= self.ceiling_ms:
            raise ConfigError(f"PsiConfig.start_ms={self.start_ms} lies outside [floor_ms, "
                              f"ceiling_ms] = [{self.floor_ms}, {self.ceiling_ms}]")
        n = self.n_trials
        if not isinstance(n, int) or isinstance(n, bool) or n < 1:
            raise ConfigError(f"PsiConfig.n_trials must be an integer >= 1, got {n!r}")
        if self.function not in DEFAULT_SLOPES:
            raise ConfigError(f"PsiConfig.function must be one of "
                              f"{', '.join(DEFAULT_SLOPES)}, got {self.function!r}")
        if not isinstance(self.marginal, bool):
            raise ConfigError(f"PsiConfig.marginal must be true or false, got {self.marginal!r}")
        if not (isinstance(self.guess, int | float) and 0 <= self.guess < 1):
            raise ConfigError(f"PsiConfig.guess must be in [0, 1), got {self.guess!r}")
        for name in ("thresholds_ms", "slopes", "lapses"):
            v = getattr(self, name)
            if v is not None:
                object.__setattr__(self, name, _floats(v, name))
        if self.thresholds_ms is not None:
            t = np.asarray(self.thresholds_ms)
            if self.function == "weibull" and not (t > 0).all():
                raise ConfigError("PsiConfig.thresholds_ms must be > 0 for the Weibull")
            if not (np.diff(t) > 0).all():
                raise ConfigError("PsiConfig.thresholds_ms must increase")
        if self.slopes is not None and not all(s > 0 for s in self.slopes):
            raise ConfigError("PsiConfig.slopes must be > 0")
        for lam in self.lapses:
            room = 1 - self.guess - lam
            q = (self.p_threshold - self.guess) / room if room > 0 else -1.0
            if not (lam >= 0 and 0 < q < 1):
                raise ConfigError(f"PsiConfig.lapses: {lam!r} leaves p_threshold "
                                  f"{self.p_threshold:.4g} outside (guess, 1 - lapse)")

    # The stopping rule in a staircase's terms, for code that reads them.
    @property
    def n_reversals(self) -> None:
        return None

    @property
    def max_trials(self) -> int:
        return self.n_trials

    def threshold_grid(self) -> np.ndarray:
        if self.thresholds_ms is not None:
            return np.asarray(self.thresholds_ms, dtype=np.float64)
        step = max(1.0, self.base_step_ms)
        lo = self.floor_ms + step if self.function == "weibull" or self.floor_ms <= 0 \
            else self.floor_ms
        return np.arange(lo, self.ceiling_ms + step / 2, step, dtype=np.float64)

    def slope_grid(self) -> np.ndarray:
        return np.asarray(self.slopes or DEFAULT_SLOPES[self.function], dtype=np.float64)

    def to_dict(self) -> dict[str, Any]:
        d: dict[str, Any] = {"kind": "psi"}
        for f in dataclasses.fields(self):
            v = getattr(self, f.name)
            d[f.name] = list(v) if isinstance(v, tuple) else v
        return d

    @classmethod
    def from_dict(cls, d: dict[str, Any]) -> PsiConfig:
        d = dict(d)
        kind = d.pop("kind", "psi")
        if kind != "psi":
            raise ConfigError(f"PsiConfig: kind must be 'psi', got {kind!r}")
        known = {f.name for f in dataclasses.fields(cls)}
        unknown = sorted(set(d) - known)
        if unknown:
            raise ConfigError(f"unknown psi setting {unknown[0]!r}; allowed: "
                              f"{', '.join(sorted(known))}")
        for k in ("thresholds_ms", "slopes", "lapses"):
            if isinstance(d.get(k), list):
                d[k] = tuple(d[k])
        return cls(**d)


@dataclass(frozen=True)
class PsiEstimate:
    """The posterior's threshold: its mean, median and equal-tailed credible interval;
    the posterior means of the slope and the lapse."""

    threshold_ms: float
    median_ms: float
    ci_low_ms: float
    ci_high_ms: float
    sd_ms: float
    slope: float
    lapse: float
    n_trials: int
    level: float


class _Tables:
    """The grid and the probability tables of a config (shared, read-only)."""

    def __init__(self, cfg: PsiConfig):
        b = float(cfg.base_step_ms)
        self.lo = _on_grid(cfg.floor_ms, b, "floor_ms")
        self.hi = _on_grid(cfg.ceiling_ms, b, "ceiling_ms")
        self.index = np.arange(self.lo, self.hi + 1)
        x = self.index * b
        t, s, lam = cfg.threshold_grid(), cfg.slope_grid(), np.asarray(cfg.lapses)
        if t.size == 0:
            raise ConfigError("PsiConfig: the threshold grid is empty")
        self.thresholds, self.slopes, self.lapses = t, s, lam
        self.shape = (t.size, s.size, lam.size)
        q = (cfg.p_threshold - cfg.guess) / (1 - cfg.guess - lam)  # (L,)
        f = cfg.function
        with np.errstate(under="ignore", over="ignore", invalid="ignore"):
            z = (s[None, None, :, None] * (to_u(f, x)[:, None, None, None]
                                           - to_u(f, t)[None, :, None, None])
                 + link_inverse(f, q)[None, None, None, :])
            z = np.where(np.isnan(z), -np.inf, z)
            p = cfg.guess + (1 - cfg.guess - lam)[None, None, None, :] * link(f, z)
        p = np.clip(p.reshape(x.size, -1), 1e-12, 1 - 1e-12)
        self.p = p
        self.log_p = np.log(p)
        self.log_q = np.log1p(-p)
        self.joint_term = p * self.log_p + (1 - p) * self.log_q
        for a in (self.p, self.log_p, self.log_q, self.joint_term):
            a.setflags(write=False)


@functools.lru_cache(maxsize=16)
def _tables(key: PsiConfig) -> _Tables:
    return _Tables(key)


def _table_key(cfg: PsiConfig) -> PsiConfig:
    """The config with the fields the tables do not depend on set to defaults."""
    return dataclasses.replace(cfg, start_ms=cfg.floor_ms, n_trials=1, marginal=True)


class Psi:
    """The psi procedure: the same interface as :class:`protocols.Staircase`.

    Examples
    --------
    >>> p = Psi(PsiConfig(start_ms=40, n_trials=2))
    >>> p.level
    40.0
    >>> _ = p.update(True); p.level < 40
    True
    """

    def __init__(self, config: PsiConfig | None = None):
        self.config = config or PsiConfig()
        c = self.config
        self._t = _tables(_table_key(c))
        self._base = float(c.base_step_ms)
        self._ms = LevelGrid(self._base)  # the staircases' exact levels
        self._idx = _on_grid(c.start_ms, self._base, "start_ms")
        self._log_post = np.zeros(self._t.p.shape[1])
        self._post = np.full(self._t.p.shape[1], 1.0 / self._t.p.shape[1])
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
        return []

    @property
    def reversal_levels_ms(self) -> list[float]:
        return []

    @property
    def n_counted_reversals(self) -> int:
        return 0

    @property
    def history(self) -> list[TrialRecord]:
        return list(self._history)

    @property
    def n_trials(self) -> int:
        return len(self._history)

    @property
    def posterior(self) -> np.ndarray:
        """The posterior over (thresholds, slopes, lapses), a copy."""
        return self._post.reshape(self._t.shape).copy()

    # -- the rule --------------------------------------------------------------------------
    def expected_entropy(self) -> np.ndarray:
        """The expected entropy (nats) after the next response, for every level of the grid
        (floor to ceiling)."""
        t, post = self._t, self._post
        if self.config.marginal:
            nt = t.shape[0]
            m_c = (t.p * post).reshape(t.p.shape[0], nt, -1).sum(axis=2)  # (X, T)
            m_all = post.reshape(nt, -1).sum(axis=1)
            m_w = np.maximum(m_all[None, :] - m_c, 0.0)
            pc = m_c.sum(axis=1)
            pw = np.maximum(1.0 - pc, 0.0)
            return (-special.xlogy(m_c, m_c).sum(axis=1) + special.xlogy(pc, pc)
                    - special.xlogy(m_w, m_w).sum(axis=1) + special.xlogy(pw, pw))
        pc = t.p @ post
        pw = np.maximum(1.0 - pc, 0.0)
        h_post = -special.xlogy(post, post).sum()
        return (h_post - t.joint_term @ post + special.xlogy(pc, pc)
                + special.xlogy(pw, pw))

    def _choose(self) -> int:
        e = np.round(self.expected_entropy(), _ROUND)
        return int(self._t.index[int(np.argmin(e))])

    def update(self, correct: bool) -> TrialRecord:
        """Record the response to the current level and choose the next."""
        if self.finished:
            raise RuntimeError(f"the psi procedure has finished ({self.finish_reason})")
        if not isinstance(correct, bool | int) or correct not in (0, 1):
            raise ProtocolInputError(f"correct must be True or False, got {correct!r}")
        correct = bool(correct)
        trial = len(self._history)
        presented = self._idx
        j = presented - self._t.lo
        self._log_post = self._log_post + (self._t.log_p[j] if correct else self._t.log_q[j])
        w = np.exp(self._log_post - self._log_post.max())
        self._post = w / w.sum()
        if trial + 1 >= self.config.n_trials:
            self.finished = True
            self.finish_reason = "n_trials"
        else:
            self._idx = self._choose()
        rec = TrialRecord(trial, self._ms(presented), presented, correct, False,
                          self._ms(self._idx - presented), self._ms(self._idx))
        self._history.append(rec)
        return rec

    # -- the estimate ------------------------------------------------------------------------
    def estimate(self, level: float = 0.95) -> PsiEstimate:
        """The threshold's marginal posterior: mean, median, equal-tailed ``level`` credible
        interval (quantiles interpolated on the grid), SD; posterior means of slope, lapse."""
        if not 0 < level < 1:
            raise ProtocolInputError(f"level must be in (0, 1), got {level!r}")
        t = self._t
        post = self._post.reshape(t.shape)
        mt = post.sum(axis=(1, 2))
        cdf = np.cumsum(mt)
        cdf /= cdf[-1]

        def quantile(q: float) -> float:
            return float(np.interp(q, cdf, t.thresholds))

        mean = float(mt @ t.thresholds)
        sd = float(math.sqrt(max(float(mt @ (t.thresholds - mean) ** 2), 0.0)))
        return PsiEstimate(mean, quantile(0.5), quantile((1 - level) / 2),
                           quantile((1 + level) / 2), sd,
                           float(post.sum(axis=(0, 2)) @ t.slopes),
                           float(post.sum(axis=(0, 1)) @ t.lapses), self.n_trials, level)

    # -- serialisation ---------------------------------------------------------------------
    def to_json(self) -> str:
        """The config, the levels presented and the responses; :meth:`from_json` restores."""
        return json.dumps({
            "format": "latency-lab-psi", "version": 1, "config": self.config.to_dict(),
            "trials": [[r.level_index, r.correct] for r in self._history],
            "state": {"level_index": self._idx, "finished": self.finished,
                      "finish_reason": self.finish_reason},
        })

    @classmethod
    def from_json(cls, text: str) -> Psi:
        """Restore from :meth:`to_json`, replaying the responses through the rule; a level
        the rule does not give, or a state that differs, is refused."""
        try:
            d = json.loads(text)
        except json.JSONDecodeError as e:
            raise ProtocolInputError(f"psi JSON is malformed: {e.msg} at char {e.pos}"
                                     ) from None
        if not isinstance(d, dict) or d.get("format") != "latency-lab-psi":
            raise ProtocolInputError("not a latency-lab psi JSON document")
        if d.get("version") != 1:
            raise ProtocolInputError(f"unsupported psi version {d.get('version')!r}")
        p = cls(PsiConfig.from_dict(d["config"]))
        for i, item in enumerate(d["trials"]):
            if p.finished:
                raise ProtocolInputError(f"psi JSON holds trials after it finished (trial {i})")
            if not (isinstance(item, list) and len(item) == 2 and item[0] == p._idx):
                raise ProtocolInputError(f"psi JSON trial {i} presents {item!r}, but the rule "
                                         f"gives level index {p._idx}")
            p.update(bool(item[1]))
        st = d["state"]
        mine = {"level_index": p._idx, "finished": p.finished, "finish_reason": p.finish_reason}
        for k, v in mine.items():
            if st.get(k) != v:
                raise ProtocolInputError(f"psi JSON state {k!r} is {st.get(k)!r} but the "
                                         f"trials give {v!r}")
        return p


#: A procedure Interleaved and the session runner can run, and its config.
Procedure = Staircase | Psi
ProcedureConfig = StaircaseConfig | PsiConfig


def config_from_dict(d: dict[str, Any]) -> ProcedureConfig:
    """A :class:`PsiConfig` for a dict with ``"kind": "psi"``, a
    :class:`protocols.StaircaseConfig` for one with ``"kind": "staircase"`` or none."""
    if not isinstance(d, dict):
        raise ConfigError(f"a procedure's config must be a table, got {d!r}")
    kind = d.get("kind", "staircase")
    if kind == "psi":
        return PsiConfig.from_dict(d)
    if kind == "staircase":
        return StaircaseConfig.from_dict({k: v for k, v in d.items() if k != "kind"})
    raise ConfigError(f"unknown procedure kind {kind!r}; choose 'staircase' or 'psi'")


def procedure_from_config(cfg: ProcedureConfig) -> Procedure:
    """The procedure a config describes: a :class:`Psi` or a :class:`protocols.Staircase`."""
    if isinstance(cfg, PsiConfig):
        return Psi(cfg)
    if isinstance(cfg, StaircaseConfig):
        return Staircase(cfg)
    raise ConfigError(f"not a procedure config: {cfg!r}")


def procedure_from_json(text: str) -> Procedure:
    """A procedure's :meth:`to_json` back, a psi procedure or a staircase by its format."""
    try:
        fmt = json.loads(text).get("format")
    except (json.JSONDecodeError, AttributeError):
        fmt = None
    return Psi.from_json(text) if fmt == "latency-lab-psi" else Staircase.from_json(text)
