"""One step of the usual adaptive law, compiled with numba on request (:meth:`AdaptiveRuntime.compile`).

The lean step of :class:`~previewctl.adaptive.controller.AdaptiveRuntime` (the
normalized law with a diagonal ``Gamma``, no dead zone) for the error models
of APC (``error_model="tracking"``, the ideal servo; ``"nominal"``, the nominal
preview loop run beside the plant) and of MRAC's reference model,
written with explicit loops over preallocated arrays, so that a step from a
user's loop costs one call. The arithmetic is the general step's in another
order of summation: the results agree to round-off, not to the last bit.

numba is optional and imported only by :func:`compiled_step`; a compile costs
seconds once per machine (numba's on-disk cache), a fraction of a second after.
"""

from __future__ import annotations

import functools
import math
from collections.abc import Callable
from typing import Any

import numpy as np

from .._validation import FloatArray

__all__ = ["MODEL", "NOMINAL", "TRACKING", "compiled_step", "step"]

#: the error models the compiled step knows (the codes of ``kind``)
MODEL, NOMINAL, TRACKING = 0, 1, 2


def step(
    kind: int, integral: bool, update: bool, x: FloatArray, y: FloatArray, rw: FloatArray,
    K: FloatArray, K0: FloatArray, s: FloatArray, z: FloatArray, z_prev: FloatArray, E: FloatArray,
    E_prev: FloatArray, state: FloatArray, A_m: FloatArray, B_m: FloatArray, Mn: FloatArray,
    gdiag: FloatArray, pdiag: FloatArray, proj: float, mu: float, sigma: float,
    slots: FloatArray, r_all: bool, Knew: FloatArray, u: FloatArray,
    s_m: FloatArray, A: FloatArray, B: FloatArray, C: FloatArray, z_m: FloatArray,
) -> None:
    """One sample: ``s``, ``zeta(k)``, ``E(k)``, the update ``K(k-1) -> K(k)``, ``u(k) = K zeta``, the model.

    ``rw`` is the window ``r(k..k+h)`` flattened sample by sample; ``state`` the
    model's (``x(k-1)`` of the ideal servo, ``x_m`` of MRAC's reference model or
    of the nominal loop, whose error sum is ``s_m`` and plant ``A, B, C``; ``z_m``
    scratch for its regressor), advanced in place; ``slots`` the regressor's ``[x0, x1, s0, s1, r0, r1]``;
    ``proj < 0`` means no projection. ``z`` and ``E`` are copied into
    ``z_prev`` and ``E_prev`` at the end (the next step's previous sample).
    """
    n, p = x.shape[0], y.shape[0]
    m, nz = K.shape
    nE = E.shape[0]
    if integral:
        for i in range(p):
            s[i] += y[i] - rw[i]
    x0, s0, r0, r1 = int(slots[0]), int(slots[2]), int(slots[4]), int(slots[5])
    for i in range(n):
        z[x0 + i] = x[i]
    if integral:
        for i in range(p):
            z[s0 + i] = s[i]
    width = r1 - r0 if r_all else p
    for i in range(width):
        z[r0 + i] = rw[i]
    if kind == TRACKING:
        for i in range(p):
            E[i] = y[i] - rw[i]
        for i in range(n):
            E[p + i] = x[i] - state[i]
    else:
        for i in range(n):
            E[i] = x[i] - state[i]
        if kind == NOMINAL and integral:
            # the model's error sum, with its own output y_m(k) = C x_m(k)
            for i in range(p):
                acc = 0.0
                for j in range(n):
                    acc += C[i, j] * state[j]
                s_m[i] += acc - rw[i]
                E[n + i] = s[i] - s_m[i]
    if update:
        # eps(k) = E(k) - A_m E(k-1); K(k) = K(k-1) - mu (Mn eps) (Gamma z(k-1))' / (1 + z'Gamma z)
        q = 0.0
        for j in range(nz):
            q += z_prev[j] * gdiag[j] * z_prev[j]
        scale = mu / (1.0 + q)
        for a in range(m):
            d = 0.0
            for i in range(nE):
                eps = E[i]
                for j in range(nE):
                    eps -= A_m[i, j] * E_prev[j]
                d += Mn[a, i] * eps
            for j in range(nz):
                Knew[a, j] = K[a, j] - scale * (d * (gdiag[j] * z_prev[j]))
                if sigma != 0.0:
                    Knew[a, j] -= sigma * (K[a, j] - K0[a, j])
        if proj >= 0.0:
            size2 = 0.0
            for a in range(m):
                for j in range(nz):
                    D = Knew[a, j] - K0[a, j]
                    size2 += D * D * pdiag[j]
            size = math.sqrt(max(size2, 0.0))
            if size > proj:
                for a in range(m):
                    for j in range(nz):
                        Knew[a, j] = K0[a, j] + (Knew[a, j] - K0[a, j]) * (proj / size)
        for a in range(m):
            for j in range(nz):
                K[a, j] = Knew[a, j]
    for a in range(m):
        acc = 0.0
        for j in range(nz):
            acc += K[a, j] * z[j]
        u[a] = acc
    if kind == TRACKING:
        for i in range(n):
            state[i] = x[i]
    else:
        # x_m(k+1) = M x_m + N v: the nominal preview loop (A, B and v = K0 zeta_m, zeta_m = [x_m; s_m;
        # r(k..k+h)]) or the reference model (12) (A_m, B_m and v = r(k))
        nominal = kind == NOMINAL
        if nominal:
            for i in range(n):
                z_m[x0 + i] = state[i]
            if integral:
                for i in range(p):
                    z_m[s0 + i] = s_m[i]
            for i in range(width):
                z_m[r0 + i] = rw[i]
            v = np.empty(m)
            for a in range(m):
                acc = 0.0
                for j in range(nz):
                    acc += K0[a, j] * z_m[j]
                v[a] = acc
        else:
            v = np.empty(p)
            for j in range(p):
                v[j] = rw[j]
        nxt = np.empty(n)
        for i in range(n):
            acc = 0.0
            for j in range(n):
                acc += (A[i, j] if nominal else A_m[i, j]) * state[j]
            for j in range(v.shape[0]):
                acc += (B[i, j] if nominal else B_m[i, j]) * v[j]
            nxt[i] = acc
        for i in range(n):
            state[i] = nxt[i]
    for j in range(nz):
        z_prev[j] = z[j]
    for i in range(nE):
        E_prev[i] = E[i]


def _signature(numba: Any) -> Any:
    """:func:`step`'s one signature (:func:`compiled_step`)."""
    t = numba.types
    vin, vout = t.Array(t.float64, 1, "C", readonly=True), t.Array(t.float64, 1, "C")
    vany = t.Array(t.float64, 1, "A", readonly=True)
    kin, kout = t.Array(t.float64, 2, "C", readonly=True), t.Array(t.float64, 2, "C")
    many = t.Array(t.float64, 2, "A", readonly=True)
    f, b = t.float64, t.boolean
    return t.void(
        t.int64, b, b, vin, vin, vany,  # kind, integral, update, x, y, rw
        kout, kin, vout, vout, vout, vout,  # K, K0, s, z, z_prev, E
        vout, vout, many, many, many,  # E_prev, state, A_m, B_m, Mn
        vin, vin, f, f, f,  # gdiag, pdiag, proj, mu, sigma
        vin, b, kout, vout,  # slots, r_all, Knew, u
        vout, many, many, many, vout,  # s_m, A, B, C, z_m
    )


@functools.cache
def compiled_step() -> Callable[..., Any] | None:
    """:func:`step` compiled by numba (one signature, cached on disk), or ``None`` without numba."""
    from .. import _numba  # imports numba: only here, on request

    if not _numba.HAVE_NUMBA:
        return None
    return _numba.numba.njit(_signature(_numba.numba), cache=True, error_model="numpy")(step)
