"""The self-tuning runtime's law on the numpy route (issue 23, item 3).

:func:`preview_law` is the fixed preview law with the gains in force:
:class:`~previewctl.adaptive.self_tuning.SelfTuningRuntime` runs it as it is; after
:meth:`~previewctl.adaptive.self_tuning.SelfTuningRuntime.compile` the runtime runs the
element-loop twin :func:`previewctl.adaptive._self_tuning_compiled.law` instead. Issue 23 tried
this body as the one source of both routes, compiled by numba with its two vector primitives
(:func:`subtract`, :func:`gemv_add`) given element loops: 1.3-2.5x the twin's time a call at
h = 7, so the twin stays (docs/architecture.md, "What `duplicates` still reports";
``benchmarks/bench_twins.py`` keeps that candidate and measures it). The regressor is written into
one new vector through the two primitives (numpy calls, no other temporary).
"""

from __future__ import annotations

from typing import Any

import numpy as np

__all__ = ["gemv_add", "preview_law", "subtract"]


def subtract(a: Any, b: Any, out: Any) -> None:
    """``out = a - b`` (vectors or matrices of one shape)."""
    np.subtract(a, b, out)


def gemv_add(K: Any, v: Any, c: Any, base: Any, out: Any) -> None:
    """``out = base + (K v + c)``."""
    np.add(base, K @ v + c, out)


def preview_law(
    integral: bool, first: bool, x: Any, y: Any, rw: Any, K_law: Any, Kd_flat: Any, x_prev: Any,
    r_prev: Any, u_last: Any, esum: Any, u: Any, dist: Any, dist_first: Any,
) -> None:
    """``u(k)`` of the preview law with the gains in force, and the state the next sample needs.

    Integral form, the velocity form summed from the applied input ``u(k-1)`` (at ``first``
    the positional offset ``u(-1) = sum_{i>=1} Kd[i] r(i-1)`` plus ``dist_first``):

    .. math::

        u(k) = u(k-1) + K_{law} [x(k) - x(k-1);\\; e(k);\\; r(k..k+h) - r(k-1..k+h-1)]
               + \\text{dist};

    plain form, the positional law (2): ``u(k) = K_law [x(k); r(k..k+h)] + dist``. ``K_law`` is
    ``[Kx, Ki, Kd[0..h]]`` (integral) or ``[Kx, Kd[0..h]]`` (plain) with ``Kd`` row-major
    (``Kd_flat``, ``(m, (h+1) p)``); ``dist`` and ``dist_first`` are the previewed
    disturbance's terms (zeros without one). ``u`` is written; ``x_prev``, ``r_prev``,
    ``u_last`` become this sample's, and ``esum`` gains ``e(k) = y(k) - r(k)``.
    """
    n, p = x.shape[0], y.shape[0]
    # the regressor is written into one new vector by the two primitives above
    v = np.empty(K_law.shape[1])
    if integral:
        if first:
            r_before = np.ascontiguousarray(rw[:-1]).reshape(-1)  # r(0..h-1)
            gemv_add(np.ascontiguousarray(Kd_flat[:, p:]), r_before, dist_first, np.zeros(u.shape[0]), u_last)
        subtract(x, x_prev, v[:n])
        e = v[n : n + p]
        subtract(y, rw[0], e)
        esum += e
        dr = v[n + p :].reshape(rw.shape)  # r(k..k+h) - r(k-1..k+h-1), row by row
        subtract(rw[0], r_prev, dr[0])
        subtract(rw[1:], rw[:-1], dr[1:])
        gemv_add(K_law, v, dist, u_last, u)
    else:
        v[:n] = x
        v[n:].reshape(rw.shape)[:, :] = rw
        gemv_add(K_law, v, dist, np.zeros(u.shape[0]), u)
    x_prev[:] = x
    r_prev[:] = rw[0]
    u_last[:] = u
