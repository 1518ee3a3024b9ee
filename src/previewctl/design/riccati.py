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
from typing import Any

import numpy as np
import scipy.linalg as sla
from scipy.linalg import lapack

from .._limits import REDUCE_ADVICE, check_order
from .._validation import FloatArray

__all__ = ["RiccatiSolution", "pencil_dare", "riccati_residual", "solve_dare", "warm_dare"]

#: a solution whose relative residual exceeds this is not a solution
RESIDUAL_TOL = 1e-8

#: a warm-started Newton solution is accepted only at round-off (else the cold solve runs)
WARM_TOL = 1e-13

#: DAREs up to this order go to :func:`pencil_dare` (scipy's algorithm without its call overhead),
#: larger ones (the augmented route) to scipy itself, whose overhead is negligible there
_PENCIL_MAX = 64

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
    # every dense Riccati equation (designs, Kalman filters, MRAC) passes here: its time grows as
    # the cube of its order (the callers check first with their own words where they can)
    check_order("a Riccati equation", A.shape[0], advice=REDUCE_ADVICE)
    with warnings.catch_warnings():
        # ill-conditioning is judged below by the residual and the closed loop
        warnings.simplefilter("ignore", sla.LinAlgWarning)
        try:
            with np.errstate(all="ignore"):
                # the same algorithm; scipy's call overhead matters only on small equations
                small = A.shape[0] <= _PENCIL_MAX
                X = pencil_dare(A, B, Q, R, S) if small else sla.solve_discrete_are(A, B, Q, R, s=S)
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
    guard: bool = True,
) -> RiccatiSolution | None:
    """Newton steps from ``X`` (:func:`solve_dare`'s polish), stopping when the residual no longer decreases.

    ``guard``: stop before a step whose closed loop ``A + B K`` is not Schur stable (where the
    Stein equation of the step may have no solution). ``guard=False`` leaves that test to the
    caller, who accepts the result only with a stable closed loop and a residual at round-off
    (:func:`~previewctl.design.convergence.limit_of`): a solution of the DARE with a stable closed
    loop is the stabilizing one whatever the path to it, and the step saves an eigenvalue problem.
    """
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
            if guard and _radius(Acl) >= 1.0:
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


# -- scipy's DARE algorithm without its call overhead ------------------------------------------
_gebal, _gges, _tgsen = lapack.dgebal, lapack.dgges, lapack.dtgsen
_geqrf, _orgqr, _getrf, _trtrs = lapack.dgeqrf, lapack.dorgqr, lapack.dgetrf, lapack.dtrtrs
_LWORK: dict[tuple[str, int, int], int] = {}  # LAPACK's optimal workspace, by routine and size


def _lwork(name: str, rows: int, cols: int, query: Any) -> int:
    key = (name, rows, cols)
    if key not in _LWORK:
        _LWORK[key] = max(int(query()), 1)
    return _LWORK[key]


def _norm1(M: FloatArray) -> float:
    return float(np.abs(M).sum(axis=0).max(initial=0.0))


def pencil_dare(A: FloatArray, B: FloatArray, Q: FloatArray, R: FloatArray, S: FloatArray) -> FloatArray:
    """``scipy.linalg.solve_discrete_are(A, B, Q, R, s=S)`` for real data, step for step.

    The same algorithm (Arnold & Laub 1984; scipy's implementation): the extended
    symplectic pencil ``H - z J`` of order ``2 N + m``, balanced by ``gebal`` keeping
    its structure, deflated by the QR factorization of its last ``m`` columns, ordered
    QZ (``gges``, then ``tgsen`` with the eigenvalues inside the unit circle first),
    ``X = U_21 U_11^-1`` by an LU factorization, the same conditioning and symmetry
    tests. The LAPACK routines are called directly: scipy's argument checks and
    wrappers take four fifths of its time on a 5 x 5 core (about 0.3 ms; this
    about 0.07 ms). The callers' data are real, finite-checked and of matching
    shapes; ``Q`` and ``R`` must be symmetric as scipy requires.

    Raises
    ------
    ValueError
        Non-finite or non-symmetric data, or a failed reordering (as scipy).
    numpy.linalg.LinAlgError
        No finite solution, or eigenvalues too close to the unit circle (as scipy).
    """
    N, m = B.shape
    for name, M in (("q", Q), ("r", R)):
        if _norm1(M - M.T) > np.spacing(_norm1(M)) * 100:
            raise ValueError(f"Matrix {name} should be symmetric.")
    K = 2 * N + m
    H = np.zeros((K, K))
    H[:N, :N] = A
    H[:N, 2 * N :] = B
    H[N : 2 * N, :N] = -Q
    H[N : 2 * N, N : 2 * N] = np.eye(N)
    H[N : 2 * N, 2 * N :] = -S
    H[2 * N :, :N] = S.T
    H[2 * N :, 2 * N :] = R
    J = np.zeros((K, K))
    J[:N, :N] = np.eye(N)
    J[N : 2 * N, N : 2 * N] = A.T
    J[2 * N :, N : 2 * N] = -B.T
    if not (np.isfinite(H).all() and np.isfinite(J).all()):  # every entry of the data is in H or J
        raise ValueError("the Riccati data must be finite")
    # balancing that keeps the symplectic structure (scipy's, after Benner 1997)
    Mb = np.abs(H) + np.abs(J)
    np.fill_diagonal(Mb, 0.0)
    sca = _gebal(Mb, scale=1, permute=0)[3]
    balanced = not bool(np.all(sca == 1.0))  # powers of two: scipy's allclose(sca, 1)
    if balanced:
        sca = np.log2(sca)
        half = np.round((sca[N : 2 * N] - sca[:N]) / 2)
        sca = np.exp2(np.concatenate((half, -half, sca[2 * N :])))
        scale = sca[:, None] * np.reciprocal(sca)
        H *= scale
        J *= scale
    # deflate the pencil by the columns of R: the full Q of the QR factorization of H[:, -m:]
    last = H[:, -m:]
    lw = _lwork("geqrf", K, m, lambda: _geqrf(last, lwork=-1)[2][0])
    qr, tau, _, info = _geqrf(last, lwork=lw)
    qfull = np.zeros((K, K))
    qfull[:, :m] = qr
    lw = _lwork("orgqr", K, m, lambda: _orgqr(qfull, tau, lwork=-1)[1][0])
    qq, _, info = _orgqr(qfull, tau, lwork=lw, overwrite_a=1)
    Z = qq[:, m:].T
    Hd, Jd = Z @ H[:, : 2 * N], Z @ J[:, : 2 * N]
    # ordered QZ: gges without sorting, then tgsen with the stable eigenvalues first ('iuc')
    lw = _lwork("gges", 2 * N, 2 * N, lambda: _gges(_no_select, Hd, Jd, lwork=-1)[-2][0])
    AA, BB, _, ar, ai, be, vsl, vsr, _, info = _gges(
        _no_select, Hd, Jd, lwork=lw, overwrite_a=1, overwrite_b=1, sort_t=0
    )
    if info < 0:  # pragma: no cover - an argument error
        raise ValueError(f"Illegal value in argument {-info} of gges")
    if info > 2 * N:
        raise np.linalg.LinAlgError("the QZ iteration of the Riccati pencil failed")
    alpha = ar + 1j * ai
    select = np.zeros(2 * N, dtype=bool)
    nonzero = be != 0
    select[nonzero] = np.abs(alpha[nonzero] / be[nonzero]) < 1.0
    *_, U, _, _, _, _, info = _tgsen(select, AA, BB, vsl, vsr, ijob=0, lwork=4 * 2 * N + 16, liwork=1)
    if info < 0:  # pragma: no cover - an argument error
        raise ValueError(f"Illegal value in argument {-info} of tgsen")
    if info == 1:
        raise ValueError("reordering of the Riccati pencil failed (ill-conditioned)")
    u00, u10 = U[:N, :N], U[N:, :N]
    # X = u10 u00^-1 with u00 = P L U (scipy: lu, then two triangular solves)
    lu, piv, info = _getrf(u00)
    uu = np.triu(lu)
    sv = np.linalg.svd(uu, compute_uv=False)
    if not sv[-1] > 0.0 or sv[-1] / sv[0] < np.spacing(1.0):
        raise np.linalg.LinAlgError("Failed to find a finite solution.")
    y, _ = _trtrs(uu, u10.T, lower=0, trans=1)  # U' y = u10'
    ul = np.tril(lu, -1) + np.eye(N)
    z, _ = _trtrs(ul, y, lower=1, trans=1, unitdiag=1)  # L' z = y
    perm = np.arange(N)
    for i, p in enumerate(piv):  # the row interchanges of getrf, as the permutation P
        perm[i], perm[p] = perm[p], perm[i]
    x = np.empty((N, N))
    x[:, perm] = z.T  # x = z' P'
    if balanced:
        x *= sca[:N, None] * sca[:N]
    u_sym = u00.T @ u10
    n_u_sym = _norm1(u_sym)
    u_sym = u_sym - u_sym.T
    if _norm1(u_sym) > max(np.spacing(1000.0), 0.1 * n_u_sym):
        raise np.linalg.LinAlgError(
            "The associated symplectic pencil has eigenvalues too close to the unit circle"
        )
    return np.asarray((x + x.T) / 2)


def _no_select(*_: Any) -> None:  # gges's selection callback, unused (sort_t = 0)
    return None
