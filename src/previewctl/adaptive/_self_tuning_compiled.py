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
- :func:`law` is ``SelfTuningRuntime._law`` without a disturbance: the velocity
  form (integral) or the positional law (plain), the state the next step needs
  updated in place.

The sums run in another order than BLAS's, so the results agree with the numpy
step to round-off, not to the last bit (``tests/test_self_tuning_compiled.py``).
Without numba the functions stay plain Python (correct and slow).
"""

from __future__ import annotations

import importlib
import math
from collections.abc import Callable
from typing import Any, TypeVar, cast

import numpy as np

__all__ = ["HAVE_NUMBA", "lookahead_error"]


def _load_numba() -> Any:
    try:
        return importlib.import_module("numba")
    except ImportError:  # the accelerator is optional
        return None


_numba: Any = _load_numba()
HAVE_NUMBA: bool = _numba is not None

_F = TypeVar("_F", bound=Callable[..., Any])
def _typed(kinds: str) -> Callable[[_F], _F]:
    """``numba.njit`` with one explicit signature, cached on disk (the plain function without numba).

    One letter per argument: ``"m"``/``"v"`` a read-only matrix/vector of any layout (numba's
    readonly layout "A", which takes C, F, sliced and read-only arrays alike), ``"M"``/``"V"`` a
    writable one, ``"I"`` a writable int64 vector, ``"f"`` float64, ``"i"`` int64, ``"b"`` bool;
    a leading ``"f:"`` for a float64 result (else none). One signature, so no argument layout
    ever compiles a second version inside a step.
    """

    def wrap(fn: _F) -> _F:
        if _numba is None:
            return fn
        t = _numba.types
        table = {
            "m": t.Array(t.float64, 2, "A", readonly=True), "v": t.Array(t.float64, 1, "A", readonly=True),
            "M": t.Array(t.float64, 2, "A"), "V": t.Array(t.float64, 1, "A"), "I": t.Array(t.int64, 1, "A"),
            "f": t.float64, "i": t.int64, "b": t.boolean,
        }
        result, _, args = kinds.rpartition(":")
        res = t.float64 if result == "f" else t.void
        signature = res(*(table[c] for c in args))
        return cast(_F, _numba.njit(signature, cache=True, error_model="numpy")(fn))

    return wrap


@_typed("f:mmmmmiv")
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


@_typed("vvvVmMmfMIV")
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


@_typed("bbvvmmmVVVVV")
def law(
    integral: bool, first: bool, x: Any, y: Any, rw: Any, K_law: Any, Kd_flat: Any, x_prev: Any,
    r_prev: Any, u_last: Any, esum: Any, u: Any,
) -> None:
    """``u(k)`` with the gains in force (``SelfTuningRuntime._law`` without a disturbance).

    Integral: ``u = u(k-1) + K_law [x - x(k-1); e; r(k..k+h) - r(k-1..k+h-1)]`` with
    ``u(k-1)`` the applied input (at ``first``, the positional offset ``sum_{i>=1} Kd[i]
    r(i-1)``); plain: ``u = K_law [x; r(k..k+h)]``. Then ``x_prev``, ``r_prev`` and
    ``u_last`` become this sample's, and ``esum`` gains ``e``.
    """
    n, m = x.shape[0], u.shape[0]
    h1, p = rw.shape
    if integral:
        if first:
            for i in range(m):
                acc = 0.0
                for c in range(p, h1 * p):
                    acc += Kd_flat[i, c] * rw[(c - p) // p, (c - p) % p]
                u_last[i] = acc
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
            u[i] = u_last[i] + acc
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
            u[i] = acc
    for j in range(n):
        x_prev[j] = x[j]
    for j in range(p):
        r_prev[j] = rw[0, j]
    for i in range(m):
        u_last[i] = u[i]
