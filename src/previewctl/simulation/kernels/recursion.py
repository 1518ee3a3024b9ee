r"""The closed-loop recursions of a linear plant under a fixed linear law.

Once the preview feedforward is precomputed, the loop of a
:class:`~previewctl.DiscreteSystem` under a
:class:`~previewctl.PreviewController` is the linear recursion

.. math::

    u(k) = \operatorname{sat}(K_u z(k) + v(k)), \qquad
    z(k+1) = A_z z(k) + B_z u(k) + c(k),

which without saturation folds into :math:`z(k+1) = A_{cl} z(k) + b(k)`,
:math:`A_{cl} = A_z + B_z K_u`, :math:`b = B_z v + c`. How it is evaluated
was chosen on measurements (``benchmarks/bench_simulate.py``):

* one run, no saturation: :func:`chunked`, blocks of ``L ~ sqrt(N)`` samples.
  Inside every block the recursion starts from zero, all blocks advanced
  together (``L`` matrix products on ``(N/L, nz)`` arrays); the block
  starts follow from ``S(j+1) = A_cl^L S(j) + W_j(L)`` (``N/L`` small
  products), and ``z(jL + i) = W_j(i) + A_cl^i S(j)`` is one matrix
  product. ``L + N/L`` Python steps instead of ``N``; the sums are the
  same as the plain loop's up to the order of round-off. (A modal form,
  one ``lfilter`` per eigenvalue, was measured too: several times slower,
  and it loses accuracy with the conditioning of the eigenvectors, which is
  ~5e4 for the cart-table loop and its nearly double pole at 0.983.)
* saturation: one step at a time with the clip (:func:`saturated`).

A large batch of plants takes another route, :mod:`.batch`.
"""

from __future__ import annotations

import math

import numpy as np

from ..._validation import FloatArray

__all__: list[str] = []

#: largest entry of A_cl^i accepted in a block: products with a state below
#: 1e150 stay finite, so an unstable loop never turns 0 * inf into NaN
POWER_LIMIT = 1e150
MAX_BLOCK = 256


def sequential(Acl: FloatArray, b: FloatArray, z0: FloatArray) -> FloatArray:
    """``Z[0] = z0``, ``Z[k+1] = Acl Z[k] + b[k]``: rows ``0..N-1``, one product per step."""
    N = b.shape[0]
    Z = np.empty((N, z0.shape[0]))
    z = z0
    for k in range(N):
        Z[k] = z
        z = Acl @ z + b[k]
    return Z


def block_length(Acl: FloatArray, steps: int) -> tuple[int, FloatArray]:
    """Block length ``L`` and the powers ``A_cl^0 .. A_cl^L`` (``L + 1`` of them).

    ``L ~ sqrt(N)`` (at most :data:`MAX_BLOCK`), shortened to keep every
    power below :data:`POWER_LIMIT`.
    """
    L = min(MAX_BLOCK, max(1, math.isqrt(steps)))
    nz = Acl.shape[0]
    P = np.empty((L + 1, nz, nz))
    P[0] = np.eye(nz)
    for i in range(L):
        np.matmul(Acl, P[i], out=P[i + 1])
    big = ~(np.abs(P).reshape(L + 1, -1).max(axis=1) <= POWER_LIMIT)
    if big.any():
        L = int(np.argmax(big)) - 1
    return L, P[: L + 1]


def chunked(Acl: FloatArray, b: FloatArray, z0: FloatArray) -> FloatArray:
    """The rows of :func:`sequential`, computed block by block (module docstring).

    ``b`` is ``(N, nz)`` and ``z0`` ``(nz,)`` for one run, or ``(q, N, nz)`` and
    ``(q, nz)`` for ``q`` runs of the same loop (e.g. the two axes of a walk),
    advanced together.
    """
    if b.ndim == 2:
        return chunked(Acl, b[None], z0[None])[0]
    q, N, nz = b.shape
    L, P = block_length(Acl, N)
    if L < 4:
        return np.stack([sequential(Acl, b[i], z0[i]) for i in range(q)])
    nb = -(-N // L)
    # b of run r, block j, sample i at Bb[i, r, j]: every W[i] below is contiguous
    Bb = np.zeros((q, nb * L, nz))
    Bb[:, :N] = b
    Bb = np.ascontiguousarray(Bb.reshape(q, nb, L, nz).transpose(2, 0, 1, 3))
    # W_j(i): the recursion from zero inside block j, all blocks (and runs) at once
    W = np.empty((L + 1, q, nb, nz))
    W[0] = 0.0
    AT = Acl.T
    for i in range(L):
        np.matmul(W[i], AT, out=W[i + 1])
        W[i + 1] += Bb[i]
    # S(j+1) = A_cl^L S(j) + W_j(L), S(0) = z0
    S = np.empty((q, nb, nz))
    s, ALT, WL = z0, P[L].T, W[L]
    for j in range(nb):
        S[:, j] = s
        s = s @ ALT + WL[:, j]
    # z(jL + i) = W_j(i) + A_cl^i S(j): one product with M[c, i nz + a] = P[i, a, c]
    M = P[:L].transpose(2, 0, 1).reshape(nz, L * nz)
    Z = (S @ M).reshape(q, nb, L, nz)
    Z += W[:L].transpose(1, 2, 0, 3)
    return Z.reshape(q, nb * L, nz)[:, :N]


def saturated(
    Az: FloatArray,
    Bz: FloatArray,
    Ku: FloatArray,
    v: FloatArray,
    c: FloatArray,
    z0: FloatArray,
    lo: FloatArray,
    hi: FloatArray,
) -> tuple[FloatArray, FloatArray]:
    """``u = clip(Ku z + v(k), lo, hi)``, ``z+ = Az z + Bz u + c(k)``; rows ``0..N-1`` of ``z`` and ``u``."""
    N = v.shape[0]
    Z, U = np.empty((N, z0.shape[0])), np.empty((N, Ku.shape[0]))
    z = z0
    for k in range(N):
        Z[k] = z
        U[k] = u = np.clip(Ku @ z + v[k], lo, hi)
        z = Az @ z + Bz @ u + c[k]
    return Z, U
