"""The loop of a large batch: the time loop outside, every member advanced by each step.

The arrays are laid out time-major, ``(N, channel, member)``: one step of
all members is a few elementwise products and sums over contiguous
``(channel, member)`` slices, so the Python cost per step is fixed and the
work per step grows with the batch, not the number of Python calls. The
outputs are computed after the loop over the whole ``(N, ., member)``
arrays; :mod:`.batch` hands them out as member-major views.
"""

from __future__ import annotations

import contextlib
import importlib
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

import numpy as np

from ..._validation import FloatArray
from .linear import Exo, Loop, Mats

__all__ = ["BatchRun", "Rows"]

#: one step of every member: out[i, b] = sum_j M[i, j, b] z[j, b] (measured faster than a
#: product and a sum over j, and than a stacked matmul on (member, i, j))
_STEP = "ijb,jb->ib"



def _einsum() -> Callable[..., Any]:
    """numpy's C einsum without its Python front end (a few microseconds a call), else ``np.einsum``."""
    for where in ("numpy._core._multiarray_umath", "numpy.core.multiarray"):  # numpy 2, numpy 1
        with contextlib.suppress(ImportError, AttributeError):
            return importlib.import_module(where).c_einsum
    return np.einsum  # pragma: no cover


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
    energy: FloatArray | None = None
    """``(size,)``: per member, the sum of squares of every number the loop stored (``x``, ``u``, ``C x``,
    the loop's inputs; the compiled step: ``z``, ``u``, ``C x``; an upper bound of ``sum_k |x(k)|^2``,
    NaN or inf when any was not finite), one pass over the loop's contiguous rows (the compiled
    step: summed as it writes them); ``None`` when not computed."""


@dataclass(frozen=True, eq=False)
class BatchRun:
    """What a kind's batch kernel (``Kind.batch_kernel``) returns to
    :func:`~previewctl.simulation.simulate_batch`.

    Attributes
    ----------
    rows : Rows
        Time-major ``x, u, y, y_measured`` ``(N, ., size)``, NaN from a member's first bad sample on.
    first : ndarray of int, (size,)
        Each member's first bad sample (-1: none), the plain loop's tests.
    reasons : tuple of str
        Why each member stopped (``""``: it did not).
    radius : callable or None
        ``radius() -> (size,)``: each member's closed-loop spectral radius when it is known before
        the run (computed when first asked for; NaN for a member whose loop is not a fixed linear
        one); ``None``: unknown for every member.
    """

    rows: Rows
    first: FloatArray
    reasons: tuple[str, ...]
    radius: Callable[[], FloatArray] | None = None


def _apply(M: FloatArray, V: FloatArray) -> FloatArray:
    """``sum_j M[:, j] V[:, j]`` per member: ``M (r, c, B)``, ``V (N, c, B)`` -> ``(N, r, B)``."""
    if V.shape[2] == M.shape[2]:
        return np.einsum("rcb,ncb->nrb", M, V)
    # V shared by the members (or M by V's): outer products, one per column
    out = M[None, :, 0] * V[:, None, 0]
    for j in range(1, M.shape[1]):
        out += M[None, :, j] * V[:, None, j]
    return out


def _step_matrix(loop: Loop, C: FloatArray) -> FloatArray:
    """``G`` of :func:`_folded` per member, time-major ``(nz + m + p, m + nz, size)``."""
    size, nz, m = loop.Bz.shape
    n, p = C.shape[2], C.shape[1]
    G = np.zeros((size, nz + m + p, m + nz))
    G[:, :nz, :m] = loop.Bz
    G[:, :nz, m:] = loop.Az + loop.Bz @ loop.Ku
    G[:, nz : nz + m, :m] = np.eye(m)
    G[:, nz : nz + m, m:] = loop.Ku
    G[:, nz + m :, m : m + n] = np.broadcast_to(C, (size, p, n))
    return time_major(G)


def _live(loop: Loop) -> tuple[FloatArray, int, int]:
    """``c(k)`` time-major on the channels ``lo .. hi - 1`` of ``z`` where it is not zero, ``lo``, ``hi``."""
    ct = time_major(loop.c)
    live = np.flatnonzero(np.any(ct != 0.0, axis=(0, 2)))
    lo, hi = (int(live[0]), int(live[-1]) + 1) if live.size else (0, 0)
    return np.ascontiguousarray(ct[:, lo:hi]), lo, hi


def _folded(
    loop: Loop, C: FloatArray, compiled: bool = False
) -> tuple[FloatArray, FloatArray, FloatArray, FloatArray]:
    r"""No saturation: ``x``, ``u`` and ``C x`` of every step from one product per step.

    The rows ``R[k] = [v(k); z(k); u(k-1); C x(k-1)]`` hold the input beside
    the state, so that a step is one elementwise product-and-sum over
    ``(channel, member)`` slices,

    .. math::

        \begin{bmatrix} z(k+1) \\ u(k) \\ C x(k) \end{bmatrix} =
        \begin{bmatrix} B_z & A_{cl} \\ I & K_u \\ 0 & [C\ 0] \end{bmatrix}
        \begin{bmatrix} v(k) \\ z(k) \end{bmatrix} + \begin{bmatrix} c(k) \\ 0 \\ 0 \end{bmatrix},
        \qquad A_{cl} = A_z + B_z K_u,

    written straight into the next row (the outputs are made while the step's
    data are in cache, not in passes over the whole run afterwards); ``c(k)``
    is added only on the channels where it is not zero (the error sum's
    ``-r(k)``). The squares of all the rows are then summed per member in one
    pass over the contiguous ``R`` (:attr:`Rows.energy`: simulate_batch's divergence
    screen, measured 2 ms on a 1000 x 1000 servo batch against 5 ms for the
    passes over the strided x, u and y views; issue 25).

    ``compiled``: the same step by :func:`._batch_compiled.folded` (numba), entry by entry of
    ``G``: the entries zero in every member skipped, those every member shares (the design's
    gains, ``C``) one number times a row; its energy sums ``|z|^2 + |u|^2 + |C x|^2``. Returns
    time-major views ``(N, ., size)`` of ``x``, ``u``, ``C x`` and the energy ``(size,)``.
    """
    size, nz, m = loop.Bz.shape
    N = loop.v.shape[1]
    n, p = C.shape[2], C.shape[1]
    Gt = _step_matrix(loop, C)
    cs, lo, hi = _live(loop)
    if compiled:
        from . import _batch_compiled  # imports numba: only on this route

        first = Gt[:, :, :1]
        kinds = np.where(np.all(Gt == first, axis=2), np.where(first[:, :, 0] == 0.0, _batch_compiled.ZERO,
                                                                _batch_compiled.SHARED), _batch_compiled.OWN)
        out = np.empty((N, n + m + p, size))
        energy = np.empty(size)

        def own(a: FloatArray) -> FloatArray:
            # C-ordered and writable: one type for numba whatever the caller's signals were (a
            # read-only view would be another type, compiled again)
            return np.require(a, dtype=float, requirements=["C", "W"])

        _batch_compiled.folded(Gt, kinds.astype(np.int64), own(time_major(loop.v)), own(cs), lo,
                               own(loop.z0.T), n, out, energy)
        return out[:, :n], out[:, n : n + m], out[:, n + m :], energy
    R = np.empty((N + 1, m + nz + m + p, size))
    R[:N, :m] = time_major(loop.v)
    R[N, :m] = 0.0
    R[0, m : m + nz] = loop.z0.T
    R[0, m + nz :] = 0.0  # u(-1), C x(-1): not outputs, zero for the energy
    step = _einsum()
    for k in range(N):
        nxt = R[k + 1, m:]
        step(_STEP, Gt, R[k, : m + nz], out=nxt)
        if hi:
            nxt[lo:hi] += cs[k]
    flat = R.reshape(-1, size)
    energy = step("ib,ib->b", flat, flat)
    return R[:N, m : m + n], R[1:, m + nz : m + nz + m], R[1:, m + nz + m :], energy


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


def run(
    loop: Loop, mats: Mats, exo: Exo, lo: FloatArray, hi: FloatArray, clip: bool, compiled: bool = False
) -> Rows:
    """``u = sat(Ku z + v(k))``, ``z+ = Az z + Bz u + c(k)`` for all members, then the outputs.

    ``compiled``: the unsaturated loop by its numba twin (:func:`_folded`); a saturated one runs
    in numpy either way.
    """
    n = mats.A.shape[1]
    energy = None
    if clip:
        Z, U = _clipped(loop, lo, hi)
        X = Z[:, :n]
        Cx = _apply(time_major(mats.C), X)
    else:
        X, U, Cx, energy = _folded(loop, mats.C, compiled)
    ny = None if exo.noise_y is None else time_major(exo.noise_y)
    if not np.any(mats.D != 0.0):
        return Rows(X, U, Cx, Cx if ny is None else Cx + ny, energy)
    up = U if exo.w_u is None else U + time_major(exo.w_u)
    up_prev = np.concatenate([np.zeros_like(up[:1]), up[:-1]])
    Dt = time_major(mats.D)
    ym = Cx + _apply(Dt, up_prev)
    return Rows(X, U, Cx + _apply(Dt, up), ym if ny is None else ym + ny, energy)
