"""Interleaving and observers."""

from __future__ import annotations

import os
import threading
import time

import numpy as np
import pytest

from protocols import (
    AbortSession,
    Interleaved,
    IntervalResult,
    KeyboardObserver,
    ModelObserver,
    QueueKeySource,
    ScriptedObserver,
    SimulatedObserver,
    StaircaseConfig,
    TerminalKeySource,
    TrialContext,
)

CFG = StaircaseConfig(start_ms=40, n_reversals=4, n_trials=None, max_trials=60)


def _drive(inter, rng, n=400):
    seq = []
    while not inter.finished and len(seq) < n:
        nt = inter.next_trial()
        seq.append((nt.staircase, nt.level_index, nt.latency_interval))
        inter.update(bool(rng.random() < 0.75))
    return seq


def test_shuffled_passes_visit_each_active_staircase_once():
    cfgs = [CFG, StaircaseConfig(start_ms=0, n_reversals=4, max_trials=60),
            StaircaseConfig(start_ms=20, n_reversals=4, max_trials=60)]
    inter = Interleaved(cfgs, seed=5, order="shuffled")
    seq = _drive(inter, np.random.default_rng(1))
    first_passes = [s for s, _, _ in seq[:9]]
    for k in range(3):
        assert sorted(first_passes[3 * k:3 * k + 3]) == [0, 1, 2]
    assert inter.finished
    # Once a staircase finishes it never comes up again.
    for k, s in enumerate(inter.staircases):
        last = max(i for i, (sc, _, _) in enumerate(seq) if sc == k)
        assert sum(1 for sc, _, _ in seq if sc == k) == s.n_trials
        assert last == max(i for i, (sc, _, _) in enumerate(seq[:last + 1]) if sc == k)


def test_seeded_and_serialisable_with_the_rng_state():
    rng = np.random.default_rng(2)
    resp = rng.random(500) < 0.7
    for order in ("shuffled", "random"):
        a = Interleaved([CFG, StaircaseConfig(start_ms=0)], seed=11, order=order)
        b = Interleaved([CFG, StaircaseConfig(start_ms=0)], seed=11, order=order)
        sa, sb = [], []
        for i in range(25):
            sa.append(a.next_trial())
            a.update(bool(resp[i]))
            sb.append(b.next_trial())
            b.update(bool(resp[i]))
        assert sa == sb
        c = Interleaved.from_json(a.to_json())
        for i in range(25, 60):
            if a.finished:
                break
            assert a.next_trial() == c.next_trial()
            a.update(bool(resp[i]))
            c.update(bool(resp[i]))
    other = Interleaved([CFG, StaircaseConfig(start_ms=0)], seed=12, order="random")
    so = []
    for i in range(25):
        so.append(other.next_trial())
        other.update(bool(resp[i]))
    assert [(t.staircase, t.latency_interval) for t in so] != [
        (t.staircase, t.latency_interval) for t in sa]


def _ctx(latency_interval=1, measured=(None, None), swim=(None, None), prompt=0):
    ivs = tuple(IntervalResult(0.0, measured[i], swim[i]) for i in range(2))
    return TrialContext(20.0, latency_interval, ivs, 1, prompt)


def test_simulated_observer_follows_its_psychometric_function():
    obs = SimulatedObserver(15.0, 3.5, seed=4)
    for lat in (0.0, 15.0, 40.0):
        p = obs.p_correct(lat)
        n = 4000
        hits = sum(obs.respond(TrialContext(lat, 1, (IntervalResult(lat), IntervalResult(0.0)),
                                            i, 0)).choice == 1 for i in range(n))
        assert abs(hits / n - p) < 4 * np.sqrt(p * (1 - p) / n)
    # With a measured latency, it answers from measured minus the reference's.
    m = SimulatedObserver(15.0, 3.5, seed=1)
    ctx = TrialContext(0.0, 2, (IntervalResult(0.0, 5.0), IntervalResult(0.0, 65.0)), 1, 0)
    assert sum(m.respond(ctx).choice == 2 for _ in range(200)) == 200


def test_scripted_observer_replays_and_aborts_when_out():
    obs = ScriptedObserver([True, False])
    assert obs.respond(_ctx(2)).choice == 2
    assert obs.respond(_ctx(2)).choice == 1
    with pytest.raises(AbortSession):
        obs.respond(_ctx())
    assert ScriptedObserver(choices=[2]).respond(_ctx(1)).choice == 2


def test_model_observer_picks_the_interval_that_swims_more():
    obs = ModelObserver(noise_px=0.1, seed=0)
    assert obs.respond(_ctx(swim=(0.2, 3.0))).choice == 2
    assert obs.respond(_ctx(swim=(3.0, 0.2))).choice == 1
    with pytest.raises(ValueError, match="swim"):
        obs.respond(_ctx())


def test_keyboard_from_window_events_with_rt_pause_and_abort():
    src = QueueKeySource()
    obs = KeyboardObserver(src, timeout_s=5)
    t0 = time.monotonic_ns()

    def press(keys):
        for k in keys:
            time.sleep(0.01)
            src.push(k, time.monotonic_ns())

    th = threading.Thread(target=press, args=(["x", "right"],))
    th.start()
    r = obs.respond(_ctx(prompt=t0))
    th.join()
    assert r.choice == 2 and r.key == "right" and 5 < r.rt_ms < 2000
    paused = []
    obs2 = KeyboardObserver(src, on_pause=lambda: paused.append(1), timeout_s=5)
    press(["escape", "1", "2"])  # pause, resume with 1 (not an answer), then answer 2
    assert obs2.respond(_ctx(prompt=t0)).choice == 2 and paused == [1]
    press(["escape", "escape"])
    with pytest.raises(AbortSession, match="second Escape"):
        obs2.respond(_ctx(prompt=t0))


def test_keyboard_terminal_fallback_over_a_real_pipe():
    r_fd, w_fd = os.pipe()
    with os.fdopen(r_fd, "r") as rf, os.fdopen(w_fd, "w") as wf:
        wf.write("left\n2\n")
        wf.flush()
        obs = KeyboardObserver(TerminalKeySource(rf))
        assert obs.respond(_ctx()).choice == 1
        assert obs.respond(_ctx()).choice == 2
        wf.close()
        with pytest.raises(AbortSession, match="end of input"):
            obs.respond(_ctx())
