"""The fits' compiled links against the one definition in protocols.psychometric.

The numba core (:mod:`protocols._fitcore`) keeps its own jitted copy of G, 1 - G, G' and G⁻¹.
These tests hold the copy to :func:`protocols.psychometric.link`,
:func:`~protocols.psychometric.link_inverse` and :func:`~protocols.psychometric.psychometric`
over grids that reach far into both tails, for every function.
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from protocols._fitcore import CODES, link_inverse, link_values, nll
from protocols.psychometric import FUNCTIONS, link, psychometric, to_u
from protocols.psychometric import link_inverse as np_link_inverse

Z = np.concatenate([np.linspace(-40.0, 40.0, 801), [-700.0, -300.0, -60.0, 6.0, 6.5, 60.0,
                                                     300.0, 700.0]])
Q = np.concatenate([np.geomspace(1e-300, 0.5, 301), 1.0 - np.geomspace(1e-16, 0.5, 101)])
X = np.concatenate([[0.0, 1e-12, 1e-6], np.geomspace(1e-3, 1e4, 300), np.linspace(0.5, 80, 160)])
#: (threshold, slope, lapse) per function: shallow to steep, with and without lapses.
PARAMS = {"weibull": [(15.0, 3.5, 0.0), (2.0, 0.3, 0.04), (60.0, 30.0, 0.01)],
          "logistic": [(15.0, 0.5, 0.0), (2.0, 0.01, 0.04), (60.0, 20.0, 0.01)],
          "normal": [(15.0, 0.3, 0.0), (2.0, 0.01, 0.04), (60.0, 12.0, 0.01)]}


def _close(have: np.ndarray, want: np.ndarray, **tol) -> None:
    with np.errstate(under="ignore"):  # tolerances times subnormal values
        np.testing.assert_allclose(have, want, **tol)


def _one_minus_g(fn: str, z: np.ndarray) -> np.ndarray:
    """1 - G(z) without cancellation: G(-z) for the symmetric links, exp(-e^z) for Weibull."""
    with np.errstate(over="ignore", under="ignore"):
        return np.exp(-np.exp(z)) if fn == "weibull" else link(fn, -z)


@pytest.mark.parametrize("fn", FUNCTIONS)
def test_the_jitted_link_and_its_complement_match_the_numpy_link(fn):
    code = CODES[fn]
    got = np.array([link_values(code, float(z)) for z in Z])
    g, h, d = got.T
    want_g = link(fn, Z)
    want_h = _one_minus_g(fn, Z)
    for have, want in ((g, want_g), (h, want_h)):
        big = want > 1e-290  # subnormal results may lose relative precision
        _close(have[big], want[big], rtol=1e-12)
        _close(have[~big], want[~big], rtol=0, atol=1e-290)
    _close(g + h, 1.0, rtol=0, atol=4e-16)
    with np.errstate(over="ignore", under="ignore"):  # G' by its own formula
        if fn == "weibull":
            want_d = np.exp(Z - np.exp(Z))
        elif fn == "logistic":
            want_d = link(fn, Z) * link(fn, -Z)
        else:
            want_d = np.exp(-0.5 * Z * Z) / math.sqrt(2 * math.pi)
    big = want_d > 1e-290
    _close(d[big], want_d[big], rtol=1e-12)
    _close(d[~big], want_d[~big], rtol=0, atol=1e-290)
    assert np.all(d >= 0)


@pytest.mark.parametrize("fn", FUNCTIONS)
def test_the_jitted_inverse_link_matches_the_numpy_inverse(fn):
    code = CODES[fn]
    got = np.array([link_inverse(code, float(q)) for q in Q])
    _close(got, np_link_inverse(fn, Q), rtol=1e-12, atol=1e-12)
    # and it inverts the jitted link
    back = np.array([link_values(code, float(z))[0] for z in got])
    _close(back, Q, rtol=1e-9)


@pytest.mark.parametrize("fn", FUNCTIONS)
def test_the_compiled_likelihood_uses_the_psychometric_function(fn):
    """One trial at x: the core's NLL is -ln psi(x) when correct, -ln(1 - psi(x)) when not."""
    code = CODES[fn]
    u = to_u(fn, X)
    one = np.ones(1, np.int64)
    zero = np.zeros(1, np.int64)
    for t, b, lam in PARAMS[fn]:
        m, s = float(to_u(fn, t)), math.log(b)
        p_core = np.array([math.exp(-nll(code, u[i:i + 1], one, one, m, s, lam, 0.5, 2 ** -0.5))
                           for i in range(X.size)])
        q_core = np.array([math.exp(-nll(code, u[i:i + 1], one, zero, m, s, lam, 0.5,
                                         2 ** -0.5)) for i in range(X.size)])
        psi = psychometric(X, t, b, function=fn, lapse=lam)
        _close(p_core, psi, rtol=1e-12, err_msg=f"{fn} {t} {b} {lam}")
        _close(q_core, 1.0 - psi, rtol=1e-12, atol=1e-15,
                                   err_msg=f"{fn} {t} {b} {lam}")


def test_score_nll_is_nll_and_score_in_one_pass():
    from protocols._fitcore import CODES, nll, score, score_nll

    rng = np.random.default_rng(5)
    u = np.concatenate([[-np.inf], np.log(np.arange(2.0, 62.0, 4.0))])
    for code in CODES.values():
        for _ in range(20):
            n = rng.integers(0, 30, u.size).astype(np.int64)
            k = rng.binomial(n, 0.7).astype(np.int64)
            m, s, lam = rng.uniform(1, 4), rng.uniform(-1, 3), rng.uniform(0, 0.06)
            g1, i1, g2, i2 = np.empty(3), np.empty((3, 3)), np.empty(3), np.empty((3, 3))
            score(code, u, n, k, m, s, lam, 0.5, 2 ** -0.5, g1, i1)
            f = score_nll(code, u, n, k, m, s, lam, 0.5, 2 ** -0.5, g2, i2)
            assert f == nll(code, u, n, k, m, s, lam, 0.5, 2 ** -0.5)  # bit for bit
            assert np.array_equal(g1, g2) and np.array_equal(i1, i2)


def test_bootstrap_refits_stop_sooner_within_a_negligible_distance():
    """The refits' looser tolerance (BOOT_TOL, BOOT_STALL_GAIN) against the fits' own."""
    from protocols import fit_psychometric
    from protocols._fitcore import BOOT_STALL_GAIN, BOOT_TOL, STALL_GAIN, fit_one

    rng = np.random.default_rng(8)
    levels = np.arange(2.0, 62.0, 4.0)
    x = rng.choice(levels, 100)
    y = rng.random(100) < psychometric(x, 15.0, 3.5, lapse=0.02)
    f = fit_psychometric(x, y, stimulus_range=(0, 100))
    p = psychometric(f.levels, f.params["threshold"], f.params["slope"],
                     lapse=f.params["lapse"])
    kk = rng.binomial(f.n_trials, p, size=(300, f.levels.size)).astype(np.int64)
    u, nn = to_u("weibull", f.levels), f.n_trials.astype(np.int64)
    its = {"tight": 0, "boot": 0}
    ths: dict[str, list[float]] = {"tight": [], "boot": []}
    for row in kk:
        ends = {}
        for name, tol, stall in (("tight", 1e-9, STALL_GAIN),
                                 ("boot", BOOT_TOL, BOOT_STALL_GAIN)):
            th = f._theta()
            res = fit_one(CODES["weibull"], u, nn, row, 0.5, f.p_threshold, f._lo, f._hi, th,
                          200, tol, stall)
            its[name] += res[1]
            ends[name] = res[0]
            ths[name].append(float(np.exp(th[0])))
        assert ends["boot"] - ends["tight"] < 0.01, ends  # NLL: LR within 0.02
    # A step-like sample's threshold lies on a flat ridge (0.1 ms apart at 5e-6 in the NLL);
    # what the bootstrap gives, its percentile interval, does not move.
    for q in (2.5, 50, 97.5):
        assert abs(np.percentile(ths["boot"], q) - np.percentile(ths["tight"], q)) < 0.02
    assert its["boot"] < 0.8 * its["tight"], its
