"""Small vectorised helpers of the arm code: cross and dot products over component-major arrays,
a batched Cholesky solve, and a decorator that keeps numpy's harmless underflows quiet."""

from __future__ import annotations

import functools
from collections.abc import Callable
from typing import ParamSpec, TypeVar

import numpy as np

__all__ = ["cross", "dot", "solve_spd", "underflow_ok"]

_P = ParamSpec("_P")
_R = TypeVar("_R")


def underflow_ok(fn: Callable[_P, _R]) -> Callable[_P, _R]:
    """Run ``fn`` with numpy's underflow reports off.

    Tiny angles and damped steps underflow to subnormals or zero, harmlessly; the public
    methods should not raise for that even where ``np.seterr(all="raise")`` is in force.
    """

    @functools.wraps(fn)
    def wrapper(*args: _P.args, **kwargs: _P.kwargs) -> _R:
        with np.errstate(under="ignore"):
            return fn(*args, **kwargs)

    return wrapper


def dot(u: np.ndarray, v: np.ndarray) -> np.ndarray:
    """Dot product over axis 0 of component-major (3, n) arrays."""
    return np.einsum("kn,kn->n", u, v)


def cross(u: np.ndarray, v: np.ndarray) -> np.ndarray:
    """Cross product over axis 0 of component-major (3, ...) arrays."""
    return np.stack(
        (u[1] * v[2] - u[2] * v[1], u[2] * v[0] - u[0] * v[2], u[0] * v[1] - u[1] * v[0])
    )


def solve_spd(A: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Solve ``A x = b`` for a batch of symmetric positive definite matrices.

    ``A`` is (m, m, n) and ``b`` (m, n): a Cholesky factorisation written out over the m ≤ 6
    rows, each operation vectorised over the n samples.
    """
    m = A.shape[0]
    L: list[list[np.ndarray]] = [[] for _ in range(m)]
    for i in range(m):
        for j in range(i + 1):
            s = A[i, j].copy()
            for k in range(j):
                s -= L[i][k] * L[j][k]
            if j == i:
                L[i].append(np.sqrt(np.maximum(s, 1e-300)))
            else:
                L[i].append(s / L[j][j])
    y: list[np.ndarray] = []
    for i in range(m):
        s = b[i].copy()
        for k in range(i):
            s -= L[i][k] * y[k]
        y.append(s / L[i][i])
    x: list[np.ndarray] = [np.empty(0)] * m
    for i in reversed(range(m)):
        s = y[i].copy()
        for k in range(i + 1, m):
            s -= L[k][i] * x[k]
        x[i] = s / L[i][i]
    return np.stack(x)
