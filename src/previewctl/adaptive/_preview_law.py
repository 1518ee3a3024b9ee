"""The self-tuning runtime's law, one body for numpy and numba (issue 23, item 3).

:func:`preview_law` is the fixed preview law with the gains in force, written with numpy
calls that numba also compiles: :class:`~previewctl.adaptive.self_tuning.SelfTuningRuntime`
runs it as it is (the numpy route), and :mod:`._self_tuning_compiled` hands the same function
to ``numba.njit`` (after :meth:`~previewctl.adaptive.self_tuning.SelfTuningRuntime.compile`).
This module does not import numba.
"""

from __future__ import annotations

from typing import Any

import numpy as np

__all__ = ["preview_law"]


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
    # the regressor is written into one new vector through ufuncs with an output: no other
    # temporary (numba allocates each one; a concatenation costs it about 0.5 us, docs/architecture.md)
    v = np.empty(K_law.shape[1])
    if integral:
        if first:
            r_before = np.ascontiguousarray(rw[:-1]).reshape(-1)  # r(0..h-1)
            u_last[:] = np.ascontiguousarray(Kd_flat[:, p:]) @ r_before + dist_first
        np.subtract(x, x_prev, v[:n])
        e = v[n : n + p]
        np.subtract(y, rw[0], e)
        esum += e
        dr = v[n + p :].reshape(rw.shape)  # r(k..k+h) - r(k-1..k+h-1), row by row
        np.subtract(rw[0], r_prev, dr[0])
        np.subtract(rw[1:], rw[:-1], dr[1:])
        np.add(u_last, K_law @ v + dist, u)
    else:
        v[:n] = x
        v[n:].reshape(rw.shape)[:, :] = rw
        np.add(K_law @ v, dist, u)
    x_prev[:] = x
    r_prev[:] = rw[0]
    u_last[:] = u
