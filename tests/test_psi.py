"""The psi method (protocols.psi): its configs, the rule against a brute-force computation,
its estimate on simulated observers, its JSON state, and psi procedures in Interleaved."""

from __future__ import annotations

import dataclasses
import json
import time
from pathlib import Path

import numpy as np
import pytest

from protocols import ConfigError, Interleaved, ProtocolInputError, Staircase, StaircaseConfig
from protocols.psi import (
    Psi,
    PsiConfig,
    config_from_dict,
    procedure_from_config,
    procedure_from_json,
)
from protocols.psychometric import psychometric
from protocols.validate import grid_observer

# Written by Interleaved before psi procedures and labels (two staircases, 5 trials done, the
# sixth pending) and what it presented next for the responses in V1_NEXT_RESPONSES.
V1_JSON = (Path(__file__).parent / "data" / "interleaved_v1.json").read_text()
V1_NEXT_RESPONSES = [0, 1, 1, 0, 1, 1, 0, 0, 1, 1, 1, 1]
V1_NEXT = [(0, 32.0, 1), (0, 36.0, 1), (1, 8.0, 2), (1, 4.0, 1), (0, 36.0, 1), (0, 34.0, 1),
           (1, 6.0, 2), (0, 34.0, 1), (1, 8.0, 2), (1, 8.0, 1)]

SMALL = PsiConfig(start_ms=20, n_trials=30, base_step_ms=1.0, floor_ms=0, ceiling_ms=40,
                  thresholds_ms=(4.0, 8.0, 12.0, 16.0, 20.0, 30.0), slopes=(2.0, 4.0),
                  lapses=(0.0, 0.04))


def run(p, p_correct, rng):
    while not p.finished:
        p.update(bool(rng.random() < p_correct(p.level)))
    return p


def brute_expected_entropy(p: Psi, marginal: bool) -> np.ndarray:
    """The expected posterior entropy at each level, by explicit loops over the grid."""
    cfg = p.config
    post = p.posterior
    t, s, lam = cfg.threshold_grid(), cfg.slope_grid(), np.asarray(cfg.lapses)
    out = []
    for x in np.arange(cfg.floor_ms, cfg.ceiling_ms + cfg.base_step_ms / 2, cfg.base_step_ms):
        like = np.zeros(post.shape)
        for i, ti in enumerate(t):
            for j, sj in enumerate(s):
                for k, lk in enumerate(lam):
                    like[i, j, k] = psychometric(x, ti, sj, function=cfg.function, lapse=lk)
        like = np.clip(like, 1e-12, 1 - 1e-12)
        e = 0.0
        for lik in (like, 1 - like):
            joint = post * lik
            pr = joint.sum()
            q = joint / pr
            if marginal:
                q = q.sum(axis=(1, 2))
            q = q[q > 0]
            e += pr * float(-(q * np.log(q)).sum())
        out.append(e)
    return np.array(out)


def test_config_dict_round_trip_names_its_kind():
    cfg = PsiConfig(start_ms=30, n_trials=50, slopes=(2.0, 3.0), function="normal",
                    thresholds_ms=(5.0, 10.0, 20.0))
    d = cfg.to_dict()
    assert d["kind"] == "psi"
    assert json.loads(json.dumps(d)) == d
    assert PsiConfig.from_dict(d) == cfg
    assert config_from_dict(d) == cfg
    sc = StaircaseConfig(start_ms=8)
    assert config_from_dict(sc.to_dict()) == sc
    assert config_from_dict({**sc.to_dict(), "kind": "staircase"}) == sc
    assert isinstance(procedure_from_config(cfg), Psi)
    assert isinstance(procedure_from_config(sc), Staircase)


@pytest.mark.parametrize(("kw", "match"), [
    ({"start_ms": 40.25}, "start_ms=40.25 is not a multiple of base_step_ms"),
    ({"start_ms": 120.0}, "start_ms=120.0 lies outside"),
    ({"n_trials": 0}, "n_trials must be an integer >= 1"),
    ({"floor_ms": 50.0, "ceiling_ms": 50.0, "start_ms": 50.0}, "must be below ceiling_ms"),
    ({"function": "gumbel"}, "function must be one of weibull"),
    ({"thresholds_ms": (0.0, 5.0)}, "must be > 0 for the Weibull"),
    ({"thresholds_ms": (5.0, 4.0)}, "thresholds_ms must increase"),
    ({"slopes": (0.0,)}, "slopes must be > 0"),
    ({"lapses": (0.3,)}, "lapses: 0.3 leaves p_threshold"),
    ({"lapses": ()}, "lapses must be a non-empty list"),
])
def test_bad_configs_are_refused_naming_the_field(kw, match):
    with pytest.raises(ConfigError, match=match):
        PsiConfig(**kw)


def test_unknown_settings_and_kinds_are_refused():
    with pytest.raises(ConfigError, match="unknown psi setting 'n_trails'"):
        config_from_dict({"kind": "psi", "n_trails": 3})
    with pytest.raises(ConfigError, match="unknown procedure kind 'quest'"):
        config_from_dict({"kind": "quest"})
    with pytest.raises(ConfigError, match="unknown staircase setting"):
        config_from_dict({"n_trails": 3})


@pytest.mark.parametrize("marginal", [True, False])
def test_the_rule_minimises_the_brute_force_expected_entropy(marginal):
    cfg = dataclasses.replace(SMALL, marginal=marginal)
    p = Psi(cfg)
    rng = np.random.default_rng(3)
    for _ in range(6):
        e = brute_expected_entropy(p, marginal)
        np.testing.assert_allclose(p.expected_entropy(), e, rtol=1e-9, atol=1e-9)
        rec = p.update(bool(rng.random() < 0.75))
        if not p.finished:
            best = cfg.floor_ms + cfg.base_step_ms * int(np.argmin(
                np.round(brute_expected_entropy(p, marginal), 9)))
            assert p.level == best
            assert rec.next_level_ms == best
            assert rec.step_ms == best - rec.level_ms


def test_levels_lie_on_the_grid_and_it_stops_after_n_trials():
    cfg = PsiConfig(start_ms=40, n_trials=25)
    p = run(Psi(cfg), grid_observer(15, 3.5, lapse=0.02), np.random.default_rng(0))
    h = p.history
    assert len(h) == 25 and p.n_trials == 25 and p.finished and p.finish_reason == "n_trials"
    assert h[0].level_ms == 40.0
    for r in h:
        assert 0 <= r.level_ms <= 100 and r.level_index * 0.5 == r.level_ms
        assert not r.reversal
    assert p.reversals == [] and p.reversal_levels_ms == [] and p.n_counted_reversals == 0
    with pytest.raises(RuntimeError, match="finished"):
        p.update(True)
    with pytest.raises(ProtocolInputError, match="correct must be True or False"):
        Psi(cfg).update(2)  # type: ignore[arg-type]


def test_estimates_the_default_observers_threshold():
    """Over simulated sessions of 80 trials the posterior mean lands near the true 70.7 %
    point (15 ms) and its 95 % credible interval covers it in most sessions."""
    pc = grid_observer(15, 3.5, lapse=0.02)
    rng = np.random.default_rng(11)
    est, covered = [], 0
    for _ in range(12):
        e = run(Psi(PsiConfig(n_trials=80)), pc, rng).estimate()
        assert e.ci_low_ms <= e.median_ms <= e.ci_high_ms
        est.append(e.threshold_ms)
        covered += e.ci_low_ms <= 15 <= e.ci_high_ms
    assert abs(np.mean(est) - 15) < 1.5
    assert np.std(est) < 3.5
    assert covered >= 9


def test_json_resume_gives_the_same_next_levels():
    pc = grid_observer(15, 3.5, lapse=0.02)
    responses = [bool(v) for v in np.random.default_rng(5).random(40) < 0.8]
    whole = Psi(SMALL)
    for r in responses[:30]:
        whole.update(r)
    part = Psi(SMALL)
    for r in responses[:12]:
        part.update(r)
    resumed = Psi.from_json(part.to_json())
    assert resumed.level == part.level
    np.testing.assert_array_equal(resumed.posterior, part.posterior)
    for r in responses[12:30]:
        resumed.update(r)
    assert [x.level_ms for x in resumed.history] == [x.level_ms for x in whole.history]
    assert resumed.estimate() == whole.estimate()
    assert procedure_from_json(whole.to_json()).history == whole.history
    del pc


def test_json_that_the_rule_does_not_give_is_refused():
    p = Psi(SMALL)
    for r in (True, True, False):
        p.update(r)
    d = json.loads(p.to_json())
    bad = json.loads(json.dumps(d))
    bad["trials"][1][0] += 1
    with pytest.raises(ProtocolInputError, match="psi JSON trial 1 presents"):
        Psi.from_json(json.dumps(bad))
    bad = json.loads(json.dumps(d))
    bad["state"]["level_index"] += 1
    with pytest.raises(ProtocolInputError, match="state 'level_index'"):
        Psi.from_json(json.dumps(bad))
    with pytest.raises(ProtocolInputError, match="not a latency-lab psi JSON"):
        Psi.from_json('{"format": "x"}')
    with pytest.raises(ProtocolInputError, match="malformed"):
        Psi.from_json("{")


def test_a_trial_is_fast():
    """Update and next level at the default grid: well under 10 ms (the bench measures it on
    a quiet machine; this bound leaves room for a loaded one)."""
    p = Psi(PsiConfig(n_trials=40))
    rng = np.random.default_rng(2)
    times = []
    while not p.finished:
        t0 = time.perf_counter()
        p.update(bool(rng.random() < 0.8))
        times.append(time.perf_counter() - t0)
    assert np.median(times) < 0.03


def test_interleaved_runs_psi_beside_staircases_and_round_trips():
    configs = [PsiConfig(start_ms=40, n_trials=12), StaircaseConfig(start_ms=0, n_reversals=3),
               PsiConfig(start_ms=10, n_trials=8, function="normal")]
    rng = np.random.default_rng(4)
    responses = [bool(v) for v in rng.random(200) < 0.75]

    def drive(inter, rs):
        out = []
        for r in rs:
            if inter.finished:
                break
            nt = inter.next_trial()
            out.append((nt.staircase, nt.level_ms, nt.latency_interval, nt.label))
            inter.update(r)
        return out

    whole = Interleaved(configs, seed=9, labels=["a", "b", "a"])
    seq = drive(whole, responses)
    assert whole.finished
    assert {s for s, *_ in seq} == {0, 1, 2}
    assert all(lab == ("b" if s == 1 else "a") for s, _, _, lab in seq)
    part = Interleaved(configs, seed=9, labels=["a", "b", "a"])
    head = drive(part, responses[:9])
    part.next_trial()  # pending across the save
    resumed = Interleaved.from_json(part.to_json())
    assert resumed.labels == ("a", "b", "a")
    assert isinstance(resumed.staircases[0], Psi) and isinstance(resumed.staircases[1], Staircase)
    assert head + drive(resumed, responses[9:]) == seq


def test_an_interleaved_json_from_before_psi_still_loads():
    inter = Interleaved.from_json(V1_JSON)
    assert inter.labels == ("", "")
    got = []
    for r in V1_NEXT_RESPONSES:
        if inter.finished:
            break
        nt = inter.next_trial()
        got.append((nt.staircase, nt.level_ms, nt.latency_interval))
        inter.update(bool(r))
    assert got == V1_NEXT
    # and a document without labels is written as before
    assert "labels" not in json.loads(Interleaved([StaircaseConfig()], seed=1).to_json())


def test_sequential_order_and_labels():
    inter = Interleaved([StaircaseConfig(start_ms=s, n_reversals=2) for s in (40, 20, 0)],
                        seed=1, order="sequential", labels=["x", "y", "z"])
    order = []
    for _ in range(9):
        nt = inter.next_trial()
        order.append((nt.staircase, nt.label))
        inter.update(True)
    assert order == [(0, "x"), (1, "y"), (2, "z")] * 3
    with pytest.raises(ProtocolInputError, match="labels must be 3 strings"):
        Interleaved([StaircaseConfig()] * 3, seed=1, labels=["a"])
    with pytest.raises(ProtocolInputError, match="order must be"):
        Interleaved([StaircaseConfig()], seed=1, order="zigzag")  # type: ignore[arg-type]
