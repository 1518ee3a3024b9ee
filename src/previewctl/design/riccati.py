"""Discrete algebraic Riccati equations with the checks scipy leaves to us.

``scipy.linalg.solve_discrete_are`` solves

.. math::

    X = A^T X A - (A^T X B + S)(R + B^T X B)^{-1}(B^T X A + S^T) + Q

by an ordered QZ decomposition of the symplectic pencil. It accepts an
indefinite ``R`` (the game equations (8) of H-infinity design) and then may
return a solution that is not stabilizing, or garbage, without complaint. The
helpers here refine the solution by Newton steps, and report the residual and
the spectral radius of the closed loop so that the callers can check the
existence conditions themselves.
"""

from __future__ import annotations

import math
import warnings
from dataclasses import dataclass

import numpy as np
import scipy.linalg as sla
from scipy.linalg import lapack

from .._validation import FloatArray

__all__ = ["RiccatiSolution", "riccati_residual", "solve_dare", "warm_dare"]

#: a solution whose relative residual exceeds this is not a solution
RESIDUAL_TOL = 1e-8

#: a warm-started Newton solution is accepted only at round-off (else the cold solve runs)
WARM_TOL = 1e-13

#: Stein equations up to this order are solved as one Kronecker system (N^2 unknowns):
#: a few microseconds where scipy's solver spends its call overhead
_KRON_MAX = 12


@dataclass(frozen=True, eq=False)
class RiccatiSolution:
    """A solution ``X`` with its gain ``K = -(R + B'XB)^{-1}(B'XA + S')``."""

    X: FloatArray
    K: FloatArray
    residual: float
    """Relative residual ``||Res(X)||_F / (||Q||_F + ||X||_F + ||A'XA||_F)``."""
    radius: float
    """Spectral radius of ``A + B K``."""


def riccati_residual(
    A: FloatArray, B: FloatArray, Q: FloatArray, R: FloatArray, S: FloatArray, X: FloatArray
) -> tuple[FloatArray, float]:
    """Return the residual matrix of the DARE at ``X`` and its relative size."""
    AXA = A.T @ X @ A
    Y = B.T @ X @ A + S.T
    res = AXA - X - Y.T @ np.linalg.solve(R + B.T @ X @ B, Y) + Q
    res = 0.5 * (res + res.T)
    scale = np.linalg.norm(Q) + np.linalg.norm(X) + np.linalg.norm(AXA)
    return res, float(np.linalg.norm(res)) / max(float(scale), 1e-300)


def _gain(A: FloatArray, B: FloatArray, R: FloatArray, S: FloatArray, X: FloatArray) -> FloatArray:
    return -np.linalg.solve(R + B.T @ X @ B, B.T @ X @ A + S.T)


def solve_dare(
    A: FloatArray,
    B: FloatArray,
    Q: FloatArray,
    R: FloatArray,
    S: FloatArray,
    *,
    newton_steps: int = 4,
) -> RiccatiSolution | None:
    """Solve the DARE and polish it with Newton steps; ``None`` if scipy fails.

    The Newton step (Hewer 1971; valid for an indefinite ``R`` near a
    stabilizing solution, Lancaster & Rodman 1995) solves the Stein equation
    ``dX - Acl' dX Acl = Res(X)`` with ``Acl = A + B K(X)`` and stops when the
    residual no longer decreases.
    """
    with warnings.catch_warnings():
        # ill-conditioning is judged below by the residual and the closed loop
        warnings.simplefilter("ignore", sla.LinAlgWarning)
        try:
            with np.errstate(all="ignore"):
                X = sla.solve_discrete_are(A, B, Q, R, s=S)
        except (np.linalg.LinAlgError, ValueError):
            return None
        return _polish(A, B, Q, R, S, X, newton_steps)


def _polish(
    A: FloatArray,
    B: FloatArray,
    Q: FloatArray,
    R: FloatArray,
    S: FloatArray,
    X: FloatArray,
    newton_steps: int,
) -> RiccatiSolution | None:
    if not np.all(np.isfinite(X)):
        return None
    X = 0.5 * (X + X.T)
    q_norm = _fro(Q)
    try:
        K, res, rel = _newton_data(A, B, Q, R, S, X, q_norm)
        for _ in range(newton_steps):
            if rel < 1e-15:
                break
            Acl = A + B @ K
            if _radius(Acl) >= 1.0:
                break
            dX = _stein(Acl, res)
            Xn = X + dX
            Xn = 0.5 * (Xn + Xn.T)
            K_n, res_n, rel_n = _newton_data(A, B, Q, R, S, Xn, q_norm)
            if not rel_n < rel:
                break
            X, K, res, rel = Xn, K_n, res_n, rel_n
    except np.linalg.LinAlgError:
        return None
    radius = _radius(A + B @ K) if A.size else 0.0
    return RiccatiSolution(X=X, K=K, residual=rel, radius=radius)


_gesv = lapack.dgesv
_geev = lapack.dgeev


def _fro(M: FloatArray) -> float:
    return math.sqrt(float(np.vdot(M, M)))


def _newton_data(
    A: FloatArray, B: FloatArray, Q: FloatArray, R: FloatArray, S: FloatArray, X: FloatArray, q_norm: float
) -> tuple[FloatArray, FloatArray, float]:
    """``K(X)``, the residual matrix at ``X`` and its relative size (as :func:`riccati_residual`)."""
    BX = B.T @ X
    Y = BX @ A + S.T
    K = _solve(R + BX @ B, -Y)
    AXA = A.T @ X @ A
    res = AXA - X + Y.T @ K + Q  # -Y' (R + B'XB)^-1 Y = Y' K
    res = 0.5 * (res + res.T)
    scale = q_norm + _fro(X) + _fro(AXA)
    return K, res, _fro(res) / max(scale, 1e-300)


def _solve(M: FloatArray, rhs: FloatArray) -> FloatArray:
    """``M^-1 rhs`` by LAPACK ``gesv`` (a fraction of ``np.linalg.solve``'s call cost on small data)."""
    if not (np.all(np.isfinite(M)) and np.all(np.isfinite(rhs))):
        raise np.linalg.LinAlgError("non-finite data")
    x, info = _gesv(M, rhs)[2:]
    if info != 0:
        raise np.linalg.LinAlgError("singular matrix")
    return np.asarray(x)


def _radius(M: FloatArray) -> float:
    """Spectral radius (LAPACK ``geev`` without vectors); ``inf`` if it fails."""
    if not np.all(np.isfinite(M)):
        return math.inf
    wr, wi, *_, info = _geev(M, compute_vl=0, compute_vr=0)
    if info != 0:
        return math.inf
    return float(np.sqrt(wr * wr + wi * wi).max(initial=0.0))


def _stein(F: FloatArray, M: FloatArray) -> FloatArray:
    """``X`` with ``X - F^T X F = M`` (the Newton step's Stein equation)."""
    N = F.shape[0]
    if N > _KRON_MAX:
        return np.asarray(sla.solve_discrete_lyapunov(F.T, M))
    # row-major vec: vec(F' X F) = kron(F', F') vec(X)
    FT = F.T
    kron = np.multiply.outer(FT, FT).transpose(0, 2, 1, 3).reshape(N * N, N * N)
    return _solve(np.eye(N * N) - kron, M.ravel()).reshape(N, N)


def warm_dare(
    A: FloatArray,
    B: FloatArray,
    Q: FloatArray,
    R: FloatArray,
    S: FloatArray,
    X_warm: FloatArray | None,
    *,
    newton_steps: int = 8,
) -> RiccatiSolution | None:
    """The stabilizing solution by Newton steps from ``X_warm``, else :func:`solve_dare`.

    For a sequence of nearby equations (the redesigns of a self-tuning
    controller): the Newton iteration started at the previous solution is
    accepted only when its relative residual is at round-off
    (:data:`WARM_TOL`) and its closed loop ``A + B K`` is Schur stable: a
    solution of the DARE with a stable closed loop *is* the stabilizing
    solution (it is unique), so the warm start changes the cost, not the
    answer. Otherwise the cold solve runs.
    """
    if X_warm is not None and X_warm.shape == A.shape:
        sol = _polish(A, B, Q, R, S, np.asarray(X_warm, dtype=float), newton_steps)
        if sol is not None and sol.residual <= WARM_TOL and sol.radius < 1.0:
            return sol
    return solve_dare(A, B, Q, R, S)
