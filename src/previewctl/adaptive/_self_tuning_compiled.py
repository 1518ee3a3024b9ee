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
- :func:`law` is :func:`previewctl.adaptive._preview_law.preview_law` compiled: the same
  function body the numpy route (``SelfTuningRuntime._law``) runs, one source for both
  (issue 23, item 3), its two vector primitives given element loops first
  (:func:`~previewctl.adaptive._preview_law.register_primitives`); compiled it costs about
  0.5 us more a call on the servo than the element-loop twin it replaced (1.6x at h = 7, 1.3x at
  h = 320 in the quieter runs of ``benchmarks/bench_twins.py``): its one new vector, its views
  and the two disturbance arguments.

In :func:`lookahead_error` and :func:`learn` the sums run in another order than BLAS's, so
the results agree with the numpy step to round-off, not to the last bit
(``tests/test_self_tuning_compiled.py``). Without numba the functions stay plain Python
(correct and slow).
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np

from .._numba import HAVE_NUMBA, numba, typed
from ._preview_law import preview_law, register_primitives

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


if numba is not None:
    register_primitives()

#: the preview law with the gains in force, compiled from the numpy route's own body; ``K_law`` and
#: ``Kd_flat`` are C-ordered (the runtime keeps them so), ``rw`` any layout
law = typed(":bbvvmOOVVVVVvv")(preview_law)
