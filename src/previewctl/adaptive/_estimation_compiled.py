"""The self-tuning controller's prediction test compiled with numba (optional).

:func:`lookahead_error` is :func:`previewctl.adaptive.estimation.lookahead_error`
written with explicit loops: the same predictions, summed start by start
instead of step by step, so the totals agree to round-off, not to the last
bit (``tests/test_self_tuning_compiled.py``). Used by
:meth:`~previewctl.adaptive.self_tuning.SelfTuningRuntime.compile`. Without
numba the function stays plain Python (correct and slow).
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
def _typed(fn: _F) -> _F:
    """``numba.njit`` with one signature, cached: the arrays of any layout and read only (numba's
    readonly layout "A", which takes C, F, sliced and read-only arrays alike); the plain function
    without numba."""
    if _numba is None:
        return fn
    t = _numba.types
    M = t.Array(t.float64, 2, "A", readonly=True)
    signature = t.float64(M, M, M, M, M, t.int64, t.Array(t.float64, 1, "A", readonly=True))
    return cast(_F, _numba.njit(signature, cache=True, error_model="numpy")(fn))


@_typed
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
