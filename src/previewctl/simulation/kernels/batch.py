"""The loop of a large batch: the time loop outside, every member advanced by each step.

The arrays are laid out time-major, ``(N, channel, member)``: one step of
all members is a few elementwise products and sums over contiguous
``(channel, member)`` slices, so the Python cost per step is fixed and the
work per step grows with the batch, not the number of Python calls. The
outputs are computed after the loop over the whole ``(N, ., member)``
arrays; :mod:`.batch` hands them out as member-major views.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..._validation import FloatArray
from .linear import Exo, Loop, Mats

__all__: list[str] = []

#: one step of every member: out[i, b] = sum_j M[i, j, b] z[j, b] (measured faster than a
#: product and a sum over j, and than a stacked matmul on (member, i, j))
_STEP = "ijb,jb->ib"


def time_major(a: FloatArray) -> FloatArray:
    """``(B, N, c)`` (or ``(B, r, c)`` matrices) to a contiguous ``(N, c, B)``."""
    return np.ascontiguousarray(a.transpose(1, 2, 0))


@dataclass(frozen=True)
class Rows:
    """Time-major rows ``(N, ., size)`` of a batch run."""

    x: FloatArray
    u: FloatArray
    y: FloatArray
    y_measured: FloatArray


def _apply(M: FloatArray, V: FloatArray) -> FloatArray:
    """``sum_j M[:, j] V[:, j]`` per member: ``M (r, c, B)``, ``V (N, c, B)`` -> ``(N, r, B)``."""
    if V.shape[2] == M.shape[2]:
        return np.einsum("rcb,ncb->nrb", M, V)
    # V shared by the members (or M by V's): outer products, one per column
    out = M[None, :, 0] * V[:, None, 0]
    for j in range(1, M.shape[1]):
        out += M[None, :, j] * V[:, None, j]
    return out


def _folded(loop: Loop) -> tuple[FloatArray, FloatArray]:
    """No saturation: ``z+ = A_cl z + B_z v(k) + c(k)``, then ``u = K_u z + v`` over all rows at once.

    ``B_z v(k)`` is formed step by step: as one ``(N, nz, size)`` array it
    would be fresh memory, which costs more to touch on the machines
    measured than the product per step.
    """
    size, nz, m = loop.Bz.shape
    N = loop.v.shape[1]
    # A_cl = Az + Bz Ku
    At, Bt = time_major(loop.Az + loop.Bz @ loop.Ku), time_major(loop.Bz)
    vt, ct = time_major(loop.v), time_major(loop.c)
    Z = np.empty((N + 1, nz, size))
    Z[0] = loop.z0.T
    tb = np.empty((nz, size))
    for k in range(N):
        nxt = Z[k + 1]
        np.einsum(_STEP, At, Z[k], out=nxt)
        for j in range(m):
            np.multiply(Bt[:, j], vt[k, j], out=tb)
            nxt += tb
        nxt += ct[k]
    return Z[:N], _apply(time_major(loop.Ku), Z[:N]) + vt


def _clipped(loop: Loop, lo: FloatArray, hi: FloatArray) -> tuple[FloatArray, FloatArray]:
    """``u = clip(Ku z + v(k), lo, hi)``, ``z+ = Az z + Bz u + c(k)``, step by step."""
    size, nz, m = loop.Bz.shape
    N = loop.v.shape[1]
    At, Bt, Kt = time_major(loop.Az), time_major(loop.Bz), time_major(loop.Ku)
    vt, ct = time_major(loop.v), time_major(loop.c)
    Z, U = np.empty((N + 1, nz, size)), np.empty((N, m, size))
    Z[0] = loop.z0.T
    tb = np.empty((nz, size))
    lo_c, hi_c = lo[:, None], hi[:, None]
    for k in range(N):
        z, u, nxt = Z[k], U[k], Z[k + 1]
        np.einsum(_STEP, Kt, z, out=u)
        u += vt[k]
        np.clip(u, lo_c, hi_c, out=u)
        np.einsum(_STEP, At, z, out=nxt)
        for j in range(m):
            np.multiply(Bt[:, j], u[j], out=tb)
            nxt += tb
        nxt += ct[k]
    return Z[:N], U


def run(loop: Loop, mats: Mats, exo: Exo, lo: FloatArray, hi: FloatArray, clip: bool) -> Rows:
    """``u = sat(Ku z + v(k))``, ``z+ = Az z + Bz u + c(k)`` for all members, then the outputs."""
    Z, U = _clipped(loop, lo, hi) if clip else _folded(loop)
    X = Z[:, : mats.A.shape[1]]
    Cx = _apply(time_major(mats.C), X)
    ny = None if exo.noise_y is None else time_major(exo.noise_y)
    if not np.any(mats.D != 0.0):
        return Rows(X, U, Cx, Cx if ny is None else Cx + ny)
    up = U if exo.w_u is None else U + time_major(exo.w_u)
    up_prev = np.concatenate([np.zeros_like(up[:1]), up[:-1]])
    Dt = time_major(mats.D)
    ym = Cx + _apply(Dt, up_prev)
    return Rows(X, U, Cx + _apply(Dt, up), ym if ny is None else ym + ny)
