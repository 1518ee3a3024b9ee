"""When the H-infinity level recursion may stop: the test, its bound, the closed-form tail.

The structured H-infinity route (:mod:`previewctl.design.structured`) runs the
LQ Riccati map ``X_{j+1} = Ric(X_j)`` upward from the core game solution
``X_0``, one level per preview sample. The levels converge to the stabilizing
LQ solution ``X_inf`` and, once they have, every further level is the LQ one:
the rest of the design is the LQ block recursion. This module decides, with a
proof, when that point is reached.

The bound
---------
Let ``A = Phi + G K_inf`` be the LQ closed loop, ``Rb(X) = Dz'Dz + G'XG``,
``Delta_j = X_j - X_inf`` and ``Z = A Z A' + I`` (``Z = sum_i A^i A'^i >= I``).
Two exact identities of the Riccati map (``Rb > 0`` is all they need),

.. math::

    \\Delta_{j+1} = A^T (\\Delta_j - \\Delta_j G Rb(X_j)^{-1} G^T \\Delta_j) A
                 = A_{c,j}^T \\Delta_j A_{c,j} + (K_j - K_\\infty)^T Rb(X_\\infty) (K_j - K_\\infty),

give ``A_{c,j}' Delta_j A_{c,j} <= Delta_{j+1} <= A' Delta_j A``: once a level
has ``Delta_c >= 0``, every later level has ``0 <= Delta_i <= A'^{i-c} Delta_c
A^{i-c}``, hence (``tr(E A^n Z A'^n) <= tr(E Z)`` for ``E >= 0``)

.. math::

    \\|X_i - X_\\infty\\|_2 \\le \\operatorname{tr}(\\Delta_i Z) \\le
    \\operatorname{tr}(\\Delta_c Z)  \\quad (i \\ge c),

and ``tr(Delta_i Z)`` falls at least by the factor ``1 - 1/lambda_max(Z)`` per
level. ``Delta_c >= 0`` holds as soon as ``W_c > 0`` (the ``W`` of eq (9) for
horizon ``c``): the last sample of level ``j`` has the cross block ``T_j`` and
the diagonal block ``-W_j``, so the Schur complement that removes it gives
``X_{j-1} - X_j = T_j W_j^{-1} T_j'``; ``W_j`` is non-decreasing in ``j``, so the
levels do not increase from ``c`` on, and as they converge to ``X_inf`` (the
test passes only within ``1e-12 ||X_inf||`` of it, where the map contracts: its
quadratic term is at most ``||G Rb^{-1} G'|| ||Delta||^2``),
``Delta_c = sum_{j > c} T_j W_j^{-1} T_j' >= 0``.

The test
--------
Stop at the first level ``c`` (``1 <= c < L``) with ``W_c > 0`` and
``beta_c <= LEVEL_RTOL ||X_inf||_2``, where ``beta_c`` is evaluated as
``min(tr(|Delta_c| Z), cond(Z) max|lambda(Delta_c)|)`` (``|.|`` on the
eigenvalues: upper bounds of ``tr(Delta_c Z)`` and of ``cond(Z) ||Delta_c||_2``
that the rounding of the computed ``Delta_c`` cannot make smaller; the second
holds because ``||A^n||_2^2 <= cond(Z) ||A^n||_Z^2 <= cond(Z)``). Levels
``c .. L-1`` are then replaced by ``X_inf``; the error of each is below
``beta_c`` and decaying. ``X_inf`` is the Newton-polished solution of the LQ
equation, accepted only with a closed loop of spectral radius below 1
(so it *is* the stabilizing solution) and a residual at round-off.

The existence conditions stay those of the full recursion: ``W`` and the top
closed loop are accepted from the shortened recursion only when their margin
exceeds the bound on what the replaced levels can change (see
:func:`w_tail_bound` and :func:`certified_stable`); otherwise the full recursion
decides.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from .._validation import FloatArray
from .augmentation import PreviewProblem
from .riccati import _polish, _stein, solve_dare
from .solution import STABILITY_MARGIN

__all__ = [
    "LEVEL_RTOL",
    "LevelLimit",
    "certified_stable",
    "level_bound",
    "level_bounds",
    "limit_of",
    "powers_applied",
    "powers_rows",
    "stein_sum",
    "w_tail_bound",
]

#: the level recursion stops once every later level is within this (relative to
#: ``||X_inf||_2``) of the LQ solution
LEVEL_RTOL = 1e-12

#: the search for ``X_inf`` starts when consecutive levels differ by this (relative)
START_RTOL = 1e-6


@dataclass(frozen=True, eq=False)
class LevelLimit:
    """The LQ fixed point of the levels and what the bound needs of it."""

    X: FloatArray
    K: FloatArray
    Rb: FloatArray
    A: FloatArray
    Z: FloatArray
    z_max: float
    """Largest eigenvalue of ``Z`` (``>= 1``)."""
    z_cond: float
    """Condition number of ``Z``."""
    m_norm: float
    """``||G Rb^{-1} G'||_2``."""
    x_norm: float
    """``||X||_2``."""
    screen: float
    """``min(1, cond(Z) / sqrt(N0))``: :func:`level_bound` is at least this times ``||X - X_inf||_F``."""
    radius: float
    """Spectral radius of ``A``."""
    poles: FloatArray
    """The eigenvalues of ``A`` (the closed-loop poles of the LQ limit)."""


def limit_of(prob: PreviewProblem, X_guess: FloatArray) -> LevelLimit | None:
    """The stabilizing LQ solution of the core, polished from a level near it; ``None`` if unsure."""
    Phi, G, Cz, Dz = prob.Phi, prob.G, prob.Cz, prob.Dz
    Q, R, S = Cz.T @ Cz, Dz.T @ Dz, Cz.T @ Dz
    # Newton from the guess without the closed loop's test at each step: the result is accepted
    # only with a stable closed loop and a residual at round-off, the solve below decides otherwise
    sol = _polish(Phi, G, Q, R, S, X_guess, 6, guard=False)
    if sol is None or sol.residual > 1e-14 or sol.radius >= 1.0 - STABILITY_MARGIN:
        sol = solve_dare(Phi, G, Q, R, S)
    # a solution of the DARE with a stable closed loop is the stabilizing one
    if sol is None or sol.residual > 1e-13 or sol.radius >= 1.0 - STABILITY_MARGIN:
        return None
    A = Phi + G @ sol.K
    Rb = R + G.T @ sol.X @ G
    try:
        Z = _stein(A.T, np.eye(A.shape[0]))  # Z = A Z A' + I (Kronecker solve up to order 12)
        z_eig = np.linalg.eigvalsh(0.5 * (Z + Z.T))
        M = G @ np.linalg.solve(Rb, G.T)
        # M and X are symmetric positive semi-definite: their 2-norms are their largest eigenvalues
        m_norm = float(np.abs(np.linalg.eigvalsh(0.5 * (M + M.T))).max(initial=0.0))
        x_norm = float(np.abs(np.linalg.eigvalsh(sol.X)).max(initial=0.0))
        poles = np.linalg.eigvals(A)
    except (np.linalg.LinAlgError, ValueError):
        return None
    if not (np.all(np.isfinite(Z)) and z_eig[0] >= 1.0 - 1e-8):
        return None
    return LevelLimit(
        X=sol.X,
        K=sol.K,
        Rb=Rb,
        A=A,
        Z=Z,
        z_max=float(z_eig[-1]),
        z_cond=float(z_eig[-1] / z_eig[0]),
        m_norm=m_norm,
        x_norm=x_norm,
        screen=min(1.0, float(z_eig[-1] / z_eig[0]) / math.sqrt(A.shape[0])),
        radius=float(np.abs(poles).max(initial=0.0)),
        poles=poles,
    )


def level_bound(lim: LevelLimit, X: FloatArray) -> float:
    """``beta = min(tr(|D| Z), cond(Z) ||D||_2)``, ``D = X - X_inf``: bounds ``||X_i - X_inf||_2`` later.

    Both are bounds of ``||A'^n D A^n||_2`` for ``D >= 0``: the first by the
    trace argument of the module docstring, the second from ``||A^n||_2^2 <=
    cond(Z) ||A^n||_Z^2 <= cond(Z)``.
    """
    D = X - lim.X
    lam, V = np.linalg.eigh(0.5 * (D + D.T))
    # tr(|D| Z) = sum_i |lam_i| v_i' Z v_i
    trace_bound = float(np.abs(lam) @ np.einsum("ij,ik,kj->j", V, lim.Z, V))
    return min(trace_bound, lim.z_cond * float(np.abs(lam).max()))


def level_bounds(lim: LevelLimit, D: FloatArray) -> FloatArray:
    """:func:`level_bound` of a stack of differences ``D[k] = X_k - X_inf`` at once."""
    lam, V = np.linalg.eigh(0.5 * (D + D.transpose(0, 2, 1)))
    a = np.abs(lam)
    trace_bound = np.einsum("kj,kij,ia,kaj->k", a, V, lim.Z, V)
    out: FloatArray = np.minimum(trace_bound, lim.z_cond * a.max(axis=1))
    return out


def w_tail_bound(lim: LevelLimit, T: FloatArray, X_prev: FloatArray, w_max: float) -> float | None:
    """Bound of ``||W_full - W_short||_2`` when the levels from ``c`` on are replaced by the limit.

    ``W_L = W_c + sum_{j=c}^{L-1} T_j' G Rb_j^{-1} G' T_j``: both the true tail
    and the tail with the limit's data are positive semi-definite, so their
    difference is at most the larger of the two. The true one is at most
    ``||M|| lambda_max(W_L) tr(X_{c-1} - X_inf)`` (from ``T_j T_j' <=
    lambda_max(W_j) (X_{j-1} - X_j)`` and ``Rb_j >= Rb_inf``), the limit's at most
    ``||M|| tr(T_c' Z T_c)``; ``lambda_max(W_L) <= lambda_max(W_c) / (1 - ||M||
    tr(X_{c-1} - X_inf))``. ``None`` when that denominator is not safely
    positive.
    """
    t = float(np.trace(X_prev - lim.X))
    a = lim.m_norm * max(t, 0.0)
    if a >= 0.5:
        return None
    true_tail = a * w_max / (1.0 - a)
    short_tail = lim.m_norm * float(np.trace(T.T @ lim.Z @ T))
    return max(true_tail, short_tail)


def certified_stable(lim: LevelLimit, beta: float) -> bool:
    """Whether every closed loop ``Phi + G K(X)`` with ``||X - X_inf||_2 <= beta`` is stable with margin.

    In the ``Z``-weighted norm ``||A||_Z^2 = 1 - 1/lambda_max(Z)``; a level's
    closed loop differs from ``A`` by ``G (K_j - K_inf) = -G Rb_j^{-1} G'
    Delta_j A``, of norm at most ``||M|| beta ||A||``, so its spectral radius is
    at most ``sqrt(1 - 1/lambda_max(Z)) + sqrt(cond Z) ||M|| beta ||A||`` (``||A||_F`` in place of
    ``||A||_2``, an upper bound).
    """
    # ||A||_F >= ||A||_2: the bound stays a bound, without an SVD
    pert = math.sqrt(lim.z_cond) * lim.m_norm * beta * math.sqrt(float(np.vdot(lim.A, lim.A)))
    return math.sqrt(1.0 - 1.0 / lim.z_max) + pert < 1.0 - STABILITY_MARGIN


def stein_sum(A: FloatArray, M: FloatArray, n: int) -> tuple[FloatArray, FloatArray]:
    """``S_n = sum_{i<n} A^i M A'^i`` and ``A^n`` by doubling (``O(log n)`` products)."""
    N = A.shape[0]
    S_r, P_r = np.zeros((N, N)), np.eye(N)  # covers i < a
    S_b, P_b = M.copy(), A.copy()  # S_{2^k}, A^{2^k}
    k = n
    while k:
        if k & 1:
            S_r = S_r + P_r @ S_b @ P_r.T
            P_r = P_r @ P_b
        k >>= 1
        if k:
            S_b = S_b + P_b @ S_b @ P_b.T
            P_b = P_b @ P_b
    return 0.5 * (S_r + S_r.T), P_r


def powers_rows(A: FloatArray, Nt: FloatArray, count: int, out: FloatArray) -> None:
    """``out[k q : (k + 1) q] = Nt A^k`` for ``k < count`` (``Nt`` is ``(q, n0)``), by doubling.

    With the first ``s`` row blocks known, the next ``s`` are they times ``A^s`` (one product of
    contiguous rows, written straight into ``out``) and ``A^2s = (A^s)^2``: about ``2 log2(count)``
    products instead of ``count``, and no copy between them. ``out`` is ``(>= count q, n0)``, C-ordered.
    """
    if count <= 0:
        return
    q = Nt.shape[0]
    out[:q] = Nt
    power = A
    done = 1
    while done < count:
        step = min(done, count - done)
        np.matmul(out[: step * q], power, out=out[done * q : (done + step) * q])
        done += step
        if done < count:
            power = power @ power


def powers_applied(AT: FloatArray, N: FloatArray, count: int, out: FloatArray) -> None:
    """``out[k] = AT^k N`` for ``k < count``, by doubling (:func:`powers_rows` on the transposes)."""
    if count <= 0:
        return
    n0, q = N.shape
    rows = np.empty((count * q, n0))
    powers_rows(AT.T, N.T, count, rows)
    out[:count] = rows.reshape(count, q, n0).transpose(0, 2, 1)
