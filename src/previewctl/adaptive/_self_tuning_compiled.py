"""The self-tuning runtime's per-sample work and prediction test, compiled with numba (optional).

Used after :meth:`~previewctl.adaptive.self_tuning.SelfTuningRuntime.compile`:

- :func:`lookahead_error` is :func:`previewctl.adaptive.estimation.lookahead_error`
  written with explicit loops: the same predictions, summed start by start
  instead of step by step;
- :func:`learn` is the first part of ``SelfTuningRuntime.step`` for the
  unstructured estimate without a disturbance: the one-step prediction error
  of the model in force, the update of
  :class:`~previewctl.adaptive.estimation.RegularizedRLS` and the push into the
  window's ring, in the same order of operations;
- :func:`law` is :func:`previewctl.adaptive._preview_law.preview_law` (the numpy route's
  law) written with explicit loops: a compiled twin, argued in docs/architecture.md ("What
  `duplicates` still reports"). Issue 23 tried the one source (the numpy body compiled, its
  two vector primitives given element loops): 1.3-2.5x this twin's time a call at h = 7 and
  1.1-2.2x at h = 320 over the runs measured (``benchmarks/bench_twins.py``, which keeps that
  candidate), so the twin stays; the two are tested equal to the law's formula
  (``tests/test_self_tuning_compiled.py``).

In :func:`lookahead_error`, :func:`learn` and :func:`law` the sums run in another order than BLAS's, so
the results agree with the numpy step to round-off, not to the last bit
(``tests/test_self_tuning_compiled.py``). Without numba the functions stay plain Python
(correct and slow).
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np

from .._numba import HAVE_NUMBA, typed

__all__ = ["HAVE_NUMBA", "law", "learn", "lookahead_error"]


@typed("f:mmmmmiv")
def lookahead_error(A: Any, B: Any, X: Any, U: Any, W: Any, steps: int, scale: Any) -> float:
    """Sum of squared ``1..steps``-step-ahead prediction errors, states divided by ``scale``.

    ``W`` has ``T - 1`` rows of known terms ``E d`` or zero rows (no known terms).
    """
    T, n = X.shape
    m = U.shape[1]
    S = T - steps
    if S < 1:
        return math.nan
    inv = np.empty(n)
    for i in range(n):
        inv[i] = 1.0 / scale[i]
    # scaled model: As = diag(1/s) A diag(s), drive = (B u (+ E d)) / s, Xs = X / s
    As = np.empty((n, n))
    for i in range(n):
        for k in range(n):
            As[i, k] = A[i, k] * scale[k] * inv[i]
    drive = np.empty((T - 1, n))
    for t in range(T - 1):
        for i in range(n):
            acc = 0.0
            for k in range(m):
                acc += B[i, k] * U[t, k]
            if W.shape[0]:
                acc += W[t, i]
            drive[t, i] = acc * inv[i]
    Xs = np.empty((T, n))
    for t in range(T):
        for i in range(n):
            Xs[t, i] = X[t, i] * inv[i]
    z = np.empty(n)
    zn = np.empty(n)
    total = 0.0
    for s in range(S):
        for i in range(n):
            z[i] = Xs[s, i]
        for j in range(steps):
            t = s + j
            for i in range(n):
                acc = drive[t, i]
                for k in range(n):
                    acc += As[i, k] * z[k]
                zn[i] = acc
            for i in range(n):
                z[i] = zn[i]
                e = zn[i] - Xs[t + 1, i]
                total += e * e
    return total


@typed(":vvvVmMmfMIV")
def learn(
    x: Any, x_prev: Any, u_last: Any, phi: Any, AB_f: Any, M: Any, M0: Any, lam: float, buf: Any,
    ring: Any, pred_err: Any,
) -> None:
    """Learn from ``x(k)``: ``pred_err = x - [A B]_f phi``, the RLS update, the ring push.

    ``phi = [x(k-1); u(k-1)]`` is written; ``M = [H; G]`` of the estimator becomes ``lam M + M0
    + [phi; x] phi'`` (in that order, as :meth:`RegularizedRLS.update`); ``ring = [pos, filled,
    W]``: the transition ``[phi, 0]`` goes to rows ``pos`` and ``pos + W`` of ``buf``.
    """
    n = x.shape[0]
    r = phi.shape[0]
    for i in range(n):
        phi[i] = x_prev[i]
    for i in range(r - n):
        phi[n + i] = u_last[i]
    for i in range(n):
        acc = 0.0
        for j in range(r):
            acc += AB_f[i, j] * phi[j]
        pred_err[i] = x[i] - acc
    for i in range(M.shape[0]):
        zi = phi[i] if i < r else x[i - r]
        for j in range(r):
            M[i, j] = M[i, j] * lam + M0[i, j] + zi * phi[j]
    pos, filled, W = ring[0], ring[1], ring[2]
    for j in range(buf.shape[1]):
        v = phi[j] if j < r else 0.0
        buf[pos, j] = v
        buf[pos + W, j] = v
    ring[0] = pos + 1 if pos + 1 < W else 0
    if filled < W:
        ring[1] = filled + 1


@typed(":bbvvmOOVVVVVvv")
def law(
    integral: bool, first: bool, x: Any, y: Any, rw: Any, K_law: Any, Kd_flat: Any, x_prev: Any,
    r_prev: Any, u_last: Any, esum: Any, u: Any, dist: Any, dist_first: Any,
) -> None:
    """:func:`~previewctl.adaptive._preview_law.preview_law` in element loops: the same arguments.

    Integral form ``u(k) = u(k-1) + K_law [x(k) - x(k-1); e(k); r(k..k+h) - r(k-1..k+h-1)] + dist``
    (at ``first``, ``u(-1) = sum_{i>=1} Kd[i] r(i-1) + dist_first``), plain form
    ``u(k) = K_law [x(k); r(k..k+h)] + dist``; ``x_prev``, ``r_prev``, ``u_last`` become this
    sample's and ``esum`` gains ``e(k) = y(k) - r(k)``.
    """
    n, m = x.shape[0], u.shape[0]
    h1, p = rw.shape
    if integral:
        if first:
            for i in range(m):
                acc = 0.0
                for t in range(h1 - 1):
                    for j in range(p):
                        acc += Kd_flat[i, (t + 1) * p + j] * rw[t, j]
                u_last[i] = acc + dist_first[i]
        for i in range(m):
            acc = 0.0
            for j in range(n):
                acc += K_law[i, j] * (x[j] - x_prev[j])
            for j in range(p):
                acc += K_law[i, n + j] * (y[j] - rw[0, j])
            for t in range(h1):
                for j in range(p):
                    before = r_prev[j] if t == 0 else rw[t - 1, j]
                    acc += K_law[i, n + p + t * p + j] * (rw[t, j] - before)
            u[i] = u_last[i] + (acc + dist[i])
        for j in range(p):
            esum[j] += y[j] - rw[0, j]
    else:
        for i in range(m):
            acc = 0.0
            for j in range(n):
                acc += K_law[i, j] * x[j]
            for t in range(h1):
                for j in range(p):
                    acc += K_law[i, n + t * p + j] * rw[t, j]
            u[i] = acc + dist[i]
    for j in range(n):
        x_prev[j] = x[j]
    for j in range(p):
        r_prev[j] = rw[0, j]
    for i in range(m):
        u_last[i] = u[i]
