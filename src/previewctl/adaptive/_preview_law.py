"""The self-tuning runtime's law, one body for numpy and numba (issue 23, item 3).

:func:`preview_law` is the fixed preview law with the gains in force, written with numpy
calls that numba also compiles: :class:`~previewctl.adaptive.self_tuning.SelfTuningRuntime`
runs it as it is (the numpy route), and :mod:`._self_tuning_compiled` hands the same function
to numba (after :meth:`~previewctl.adaptive.self_tuning.SelfTuningRuntime.compile`).

Numba's numpy-style code pays for every new array (an allocation and reference counts) and
takes generic paths on tiny arrays (its N-d ``concatenate``, a BLAS call for a 1 x 13
product): written with concatenations, the compiled law took 1.8-3.5x the element-loop twin
it replaced at h = 7. So the law writes its regressor into one new vector through two vector
primitives, :func:`subtract` and :func:`gemv_add`: numpy calls when Python runs them, element
loops when numba compiles the law (:func:`register_primitives`); compiled it takes 1.6x the
twin (docs/architecture.md, "What `duplicates` still reports"). This module imports numba
only in :func:`register_primitives`.
"""

from __future__ import annotations

from typing import Any

import numpy as np

__all__ = ["gemv_add", "preview_law", "register_primitives", "subtract"]


def subtract(a: Any, b: Any, out: Any) -> None:
    """``out = a - b`` (vectors or matrices of one shape); numba compiles it as an element loop."""
    np.subtract(a, b, out)


def gemv_add(K: Any, v: Any, c: Any, base: Any, out: Any) -> None:
    """``out = base + (K v + c)``; numba compiles it as an element loop (no BLAS call, no temporary)."""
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
    # the regressor is written into one new vector by the two primitives above: numpy calls here,
    # element loops compiled (_self_tuning_compiled), so that numba allocates no other temporary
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


def register_primitives() -> None:
    """Give numba element loops for :func:`subtract` and :func:`gemv_add` (imports numba).

    Called by :mod:`._self_tuning_compiled` before it compiles :func:`preview_law`. The loops live
    in this file so that numba's cache of the compiled law, stamped with this file, goes stale
    whenever they change.
    """
    from numba.extending import overload

    @overload(subtract)
    def _subtract(a: Any, b: Any, out: Any) -> Any:
        if a.ndim == 1:
            def vec(a: Any, b: Any, out: Any) -> None:
                for i in range(out.shape[0]):
                    out[i] = a[i] - b[i]
            return vec

        def mat(a: Any, b: Any, out: Any) -> None:
            for i in range(out.shape[0]):
                for j in range(out.shape[1]):
                    out[i, j] = a[i, j] - b[i, j]
        return mat

    @overload(gemv_add)
    def _gemv_add(K: Any, v: Any, c: Any, base: Any, out: Any) -> Any:
        def impl(K: Any, v: Any, c: Any, base: Any, out: Any) -> None:
            # four partial sums, as BLAS's dot does: the long rows of h = 320 do not wait on one
            # accumulator (the order differs from numpy's by round-off only)
            top = 4 * (K.shape[1] // 4)
            for i in range(K.shape[0]):
                s0, s1, s2, s3 = 0.0, 0.0, 0.0, 0.0
                for j in range(0, top, 4):
                    s0 += K[i, j] * v[j]
                    s1 += K[i, j + 1] * v[j + 1]
                    s2 += K[i, j + 2] * v[j + 2]
                    s3 += K[i, j + 3] * v[j + 3]
                for j in range(top, K.shape[1]):
                    s0 += K[i, j] * v[j]
                out[i] = base[i] + (((s0 + s1) + (s2 + s3)) + c[i])
        return impl
