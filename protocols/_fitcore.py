"""The compiled core of the psychometric fits (numba), used by :mod:`protocols.fit`.

It holds the negative log-likelihood of the model of :mod:`protocols.fit` at
θ = (u(t), ln β, λ), its gradient and Fisher information, the Fisher-scoring optimiser with
Levenberg-Marquardt damping and an active set for the box bounds, the loop that refits
bootstrap samples, and the coarse grid that starts the optimiser. Functions are picked by the
integer :data:`CODES`.

The links
---------
The core has its own jitted copy of the links of :mod:`protocols.psychometric`:
:func:`link_values` gives G(z), 1 - G(z) and G'(z), each accurate in its tails, and
:func:`link_inverse` gives G⁻¹(q) (with :func:`ndtri` for Φ⁻¹, which numba lacks).
``tests/test_protocols_fitcore.py`` checks them against :func:`protocols.psychometric.link`,
:func:`~protocols.psychometric.link_inverse` and :func:`~protocols.psychometric.psychometric`
over grids that reach far into the tails.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

__all__ = ["CODES", "STALL_GAIN", "STALL_STEPS", "TINY", "fit_many", "fit_one", "grid_starts",
           "link_inverse", "link_values", "ndtri", "nll", "score", "solve"]

#: The integer code of each function in the compiled core.
CODES = {"logistic": 0, "normal": 1, "weibull": 2}
#: Probabilities are kept at least this large before their logarithm is taken.
TINY = 1e-300
#: fit_one stops after STALL_STEPS accepted steps in a row that each gain less than
#: STALL_GAIN in the NLL.
#: The bootstrap refits' convergence tolerance (relative NLL gain of a step): 1e-7 of an NLL
#: of about 30 moves a refitted threshold by about 1e-5 ms and an interval end by 3e-4 ms
#: (far below the bootstrap's own Monte Carlo error), and saves a third of the refits'
#: iterations (``bench --only analysis.fit_scaling``).
BOOT_TOL = 1e-7
#: The bootstrap refits' crawl limit (:data:`STALL_GAIN` of the fits): a refit of a
#: step-like sample (the slope at its bound) creeps in the lapse rate, gaining ~1e-5 a step
#: for hundreds of steps (2 % of the refits of 100 trials ran to the 200-step cap); 3 steps
#: in a row that each gain less than 1e-5 stop it, within about 0.005 standard errors of the
#: optimum.
BOOT_STALL_GAIN = 1e-5
STALL_GAIN = 1e-6
STALL_STEPS = 3


@njit(cache=True, inline="always")
def link_values(code, z):
    """G(z), 1 - G(z) and G'(z), each accurate in its tails."""
    if code == 0:
        if z >= 0.0:
            e = math.exp(-z)
            g = 1.0 / (1.0 + e)
            h = e / (1.0 + e)
        else:
            e = math.exp(z)
            g = e / (1.0 + e)
            h = 1.0 / (1.0 + e)
        return g, h, g * h
    if code == 1:
        r = 0.7071067811865476
        g = 0.5 * math.erfc(-z * r)
        h = 0.5 * math.erfc(z * r)
        d = 0.3989422804014327 * math.exp(-0.5 * z * z) if abs(z) < 40.0 else 0.0
        return g, h, d
    if z > 6.0:  # e^z > 403: 1 - G = exp(-e^z) < 1e-175
        ez = math.exp(z) if z < 700.0 else 1e304
        h = math.exp(-ez)
        return 1.0, h, ez * h
    ez = math.exp(z)
    h = math.exp(-ez)
    return -math.expm1(-ez), h, ez * h


@njit(cache=True)
def ndtri(p):
    """Φ⁻¹(p) for 0 < p < 1: Acklam's rational approximation plus one Halley step."""
    a = (-3.969683028665376e01, 2.209460984245205e02, -2.759285104469687e02,
         1.383577518672690e02, -3.066479806614716e01, 2.506628277459239e00)
    b = (-5.447609879822406e01, 1.615858368580409e02, -1.556989798598866e02,
         6.680131188771972e01, -1.328068155288572e01)
    c = (-7.784894002430293e-03, -3.223964580411365e-01, -2.400758277161838e00,
         -2.549732539343734e00, 4.374664141464968e00, 2.938163982698783e00)
    d = (7.784695709041462e-03, 3.224671290700398e-01, 2.445134137142996e00,
         3.754408661907416e00)
    if p > 0.5:  # 1 - p is exact here; refine in the lower tail, where erfc is accurate
        return -ndtri(1.0 - p)
    lo = 0.02425
    if p < lo:
        q = math.sqrt(-2.0 * math.log(p))
        x = ((((((c[0] * q + c[1]) * q + c[2]) * q + c[3]) * q + c[4]) * q + c[5])
             / ((((d[0] * q + d[1]) * q + d[2]) * q + d[3]) * q + 1.0))
    else:
        q = p - 0.5
        r = q * q
        x = ((((((a[0] * r + a[1]) * r + a[2]) * r + a[3]) * r + a[4]) * r + a[5]) * q
             / (((((b[0] * r + b[1]) * r + b[2]) * r + b[3]) * r + b[4]) * r + 1.0))
    e = 0.5 * math.erfc(-x * 0.7071067811865476) - p
    u = e * 2.5066282746310002 * math.exp(0.5 * x * x)
    return x - u / (1.0 + 0.5 * x * u)


@njit(cache=True, inline="always")
def link_inverse(code, q):
    if code == 0:
        return math.log(q / (1.0 - q))
    if code == 1:
        return ndtri(q)
    return math.log(-math.log1p(-q))


@njit(cache=True)
def nll(code, u, n, k, m, s, lam, guess, pt):
    """Negative log-likelihood at θ = (m, s, λ) = (u(t), ln β, λ)."""
    b = math.exp(s)
    scale = 1.0 - guess - lam
    c = link_inverse(code, (pt - guess) / scale)
    tot = 0.0
    for j in range(u.shape[0]):
        nj = n[j]
        if nj == 0:
            continue
        kj = k[j]
        if u[j] == -np.inf:
            p = guess
            q = 1.0 - guess
        else:
            g, h, _ = link_values(code, b * (u[j] - m) + c)
            p = guess + scale * g
            q = scale * h + lam
        if kj > 0:
            tot -= kj * math.log(max(p, TINY))
        if nj > kj:
            tot -= (nj - kj) * math.log(max(q, TINY))
    return tot


@njit(cache=True)
def score(code, u, n, k, m, s, lam, guess, pt, grad, info):
    """Gradient of the NLL and the Fisher information, in place."""
    score_nll(code, u, n, k, m, s, lam, guess, pt, grad, info)


@njit(cache=True)
def score_nll(code, u, n, k, m, s, lam, guess, pt, grad, info):
    """:func:`score` in place, and returns :func:`nll` (the same sum, bit for bit): one pass
    over the levels where the optimiser needs both (a step tried, then its derivatives)."""
    b = math.exp(s)
    scale = 1.0 - guess - lam
    qt = (pt - guess) / scale
    c = link_inverse(code, qt)
    _, _, dc = link_values(code, c)
    dc_dlam = qt / scale / max(dc, TINY)  # d G^{-1}(q_λ)/dλ
    for i in range(3):
        grad[i] = 0.0
        for j in range(3):
            info[i, j] = 0.0
    tot = 0.0
    d0 = d1 = d2 = 0.0
    for j in range(u.shape[0]):
        nj = n[j]
        if nj == 0:
            continue
        kj = k[j]
        if u[j] == -np.inf:  # p = guess whatever θ: in the NLL, not in its derivatives
            if kj > 0:
                tot -= kj * math.log(max(guess, TINY))
            if nj > kj:
                tot -= (nj - kj) * math.log(max(1.0 - guess, TINY))
            continue
        z0 = b * (u[j] - m)
        g, h, d = link_values(code, z0 + c)
        p0 = guess + scale * g
        q0 = scale * h + lam
        if kj > 0:
            tot -= kj * math.log(max(p0, TINY))
        if nj > kj:
            tot -= (nj - kj) * math.log(max(q0, TINY))
        p = max(p0, TINY)
        q = max(q0, TINY)
        w = scale * d
        d0 = -w * b
        d1 = w * z0
        d2 = -g + w * dc_dlam
        pq = p * q
        r = (kj - nj * p) / pq
        f = nj / pq
        grad[0] -= r * d0
        grad[1] -= r * d1
        grad[2] -= r * d2
        info[0, 0] += f * d0 * d0
        info[0, 1] += f * d0 * d1
        info[0, 2] += f * d0 * d2
        info[1, 0] += f * d1 * d0
        info[1, 1] += f * d1 * d1
        info[1, 2] += f * d1 * d2
        info[2, 0] += f * d2 * d0
        info[2, 1] += f * d2 * d1
        info[2, 2] += f * d2 * d2
    return tot


@njit(cache=True)
def solve(mat, rhs, free, out):
    """out = mat⁻¹ rhs on the free coordinates (Gaussian elimination, partial pivoting); any
    dimension (the fits' 3, the joint fits of :mod:`analysis.compare`)."""
    d = rhs.shape[0]
    idx = np.empty(d, np.int64)
    nf = 0
    for i in range(d):
        out[i] = 0.0
        if free[i]:
            idx[nf] = i
            nf += 1
    if nf == 0:
        return False
    a = np.empty((nf, nf + 1))
    for r in range(nf):
        for cc in range(nf):
            a[r, cc] = mat[idx[r], idx[cc]]
        a[r, nf] = rhs[idx[r]]
    for col in range(nf):
        piv = col
        for r in range(col + 1, nf):
            if abs(a[r, col]) > abs(a[piv, col]):
                piv = r
        if abs(a[piv, col]) < 1e-300:
            return False
        if piv != col:
            for cc in range(nf + 1):
                tmp = a[col, cc]
                a[col, cc] = a[piv, cc]
                a[piv, cc] = tmp
        for r in range(col + 1, nf):
            f = a[r, col] / a[col, col]
            for cc in range(col, nf + 1):
                a[r, cc] -= f * a[col, cc]
    for r in range(nf - 1, -1, -1):
        acc = a[r, nf]
        for cc in range(r + 1, nf):
            acc -= a[r, cc] * out[idx[cc]]
        out[idx[r]] = acc / a[r, r]
    return True


@njit(cache=True)
def fit_one(code, u, n, k, guess, pt, lo, hi, theta, max_iter, tol=1e-9, stall=STALL_GAIN):
    """Minimise the NLL from ``theta`` (updated in place). Returns (nll, iterations, status).

    Converged: a nearly undamped step gains less than ``tol`` (1 + NLL) (the fits: 1e-9; the
    bootstrap's refits :data:`BOOT_TOL`).

    status 0: converged; 1: no step improves (a minimum on the bounds or a flat ridge);
    2: out of iterations.
    """
    for i in range(3):
        theta[i] = min(max(theta[i], lo[i]), hi[i])
    grad = np.empty(3)
    info = np.empty((3, 3))
    # Each step tried is scored in the same pass as its NLL (score_nll), so that an
    # accepted step's derivatives are there for the next iteration.
    f = score_nll(code, u, n, k, theta[0], theta[1], theta[2], guess, pt, grad, info)
    grad_t = np.empty(3)
    info_t = np.empty((3, 3))
    mat = np.empty((3, 3))
    step = np.empty(3)
    neg = np.empty(3)
    trial = np.empty(3)
    free = np.empty(3, np.bool_)
    mu = 1e-3
    stalled = 0
    for it in range(max_iter):
        any_free = False
        for i in range(3):
            at_lo = theta[i] <= lo[i] and grad[i] > 0.0
            at_hi = theta[i] >= hi[i] and grad[i] < 0.0
            free[i] = hi[i] > lo[i] and not (at_lo or at_hi)
            any_free = any_free or free[i]
            neg[i] = -grad[i]
        if not any_free:
            return f, it, 1
        accepted = False
        f_new = f
        for _ in range(40):
            for i in range(3):
                for j in range(3):
                    mat[i, j] = info[i, j]
                mat[i, i] += mu * info[i, i] + 1e-12
            if not solve(mat, neg, free, step):
                mu *= 10.0
                continue
            for i in range(3):
                trial[i] = min(max(theta[i] + step[i], lo[i]), hi[i])
            f_new = score_nll(code, u, n, k, trial[0], trial[1], trial[2], guess, pt, grad_t,
                              info_t)
            if f_new <= f:
                accepted = True
                break
            mu *= 8.0
        if not accepted:
            return f, it, 1
        for i in range(3):
            grad[i] = grad_t[i]
            for j in range(3):
                info[i, j] = info_t[i, j]
        moved = 0.0
        for i in range(3):
            moved = max(moved, abs(trial[i] - theta[i]))
            theta[i] = trial[i]
        # Converged when a nearly undamped (Gauss-Newton) step gains nothing, or nothing
        # moves: on a flat ridge (a slope the data do not pin down) the parameters may
        # still drift while the likelihood no longer changes.
        done = f - f_new < tol * (1.0 + abs(f)) and (mu <= 1e-2 or moved < 1e-7)
        # A crawl: a step-like function (the slope at its bound) makes Fisher scoring creep
        # along a curved valley, gaining a little each step for hundreds of steps. Stop after
        # STALL_STEPS steps in a row that each gain less than STALL_GAIN in the NLL: the
        # estimate is then within a statistically negligible distance of the optimum (a
        # change of 1e-6 in the NLL is about 0.0014 standard errors).
        stalled = stalled + 1 if f - f_new < stall else 0
        done = done or stalled >= STALL_STEPS
        f = f_new
        mu = max(mu * 0.2, 1e-10)
        if done:
            return f, it + 1, 0
    return f, max_iter, 2


@njit(cache=True)
def fit_many(code, u, n, k, guess, pt, lo, hi, theta0, max_iter, theta, nll_out, status,
             tol=BOOT_TOL, stall=BOOT_STALL_GAIN):
    """Fit every row of ``n``/``k`` (B x L), each started from ``theta0``; each row's
    estimate, NLL and status go to ``theta``, ``nll_out`` and ``status``.

    One thread on purpose: a parallel kernel's OpenMP pool does not survive a fork (session
    children, sweep workers), and one fit with its bootstrap is already ~30 ms; sweeps
    parallelise over datasets instead.
    """
    for r in range(n.shape[0]):
        for i in range(3):
            theta[r, i] = theta0[i]
        f, _, st = fit_one(code, u, n[r], k[r], guess, pt, lo, hi, theta[r], max_iter, tol,
                           stall)
        nll_out[r] = f
        status[r] = st


@njit(cache=True)
def grid_starts(code, u, n, k, guess, pt, ms, ss, lams):
    """For each (slope, lapse) of the grid, the threshold of the grid with the lowest NLL."""
    out = np.empty((ss.size * lams.size, 4))
    r = 0
    for lam in lams:
        for s in ss:
            best = np.inf
            for m in ms:
                f = nll(code, u, n, k, m, s, lam, guess, pt)
                if f < best:
                    best = f
                    out[r, 0] = m
            out[r, 1] = s
            out[r, 2] = lam
            out[r, 3] = best
            r += 1
    return out
