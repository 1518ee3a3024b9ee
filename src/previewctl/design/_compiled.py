"""The structured preview design compiled with numba, for a redesign loop (optional).

One function, :func:`redesign`, makes the design of
:func:`~previewctl.design.preview.fast_design` on a built problem: Newton's
method on the core Riccati equation started from a nearby solution (LQ: the
DARE of the core; H-infinity: the game equation (8)), then the preview gains
by the recursions of :mod:`previewctl.design.structured` (LQ: ``N_j = A_c'
N_{j-1}``; H-infinity: every level of the game recursion and the gains of
eq (9), without the convergence shortcut, which pays only for long
horizons). It is the same arithmetic as the numpy route in the same order, so
the gains agree with it to round-off (``tests/test_self_tuning_compiled.py``).

It is an accelerator of the *success* path only. It accepts its result when
the warm Newton iteration reached round-off (relative residual at most
``warm_tol``, as :func:`~previewctl.design.riccati.warm_dare` requires) and
every existence condition holds with a safety band (:data:`BAND`) a hundred
times wider than the tolerances of :mod:`previewctl.design.solution`: the
core closed loop and the preview closed loop with spectral radius below ``1 -
BAND``, ``W`` of eq (9) with smallest eigenvalue above ``BAND gamma^2``.
Anything else (no warm start, Newton not at round-off, a condition within the
band or failed, a core of order above
:data:`KRON_MAX`) returns a nonzero status, and the caller runs the numpy
route (as it does when the kernel raises ``ZeroDivisionError`` on a
singular solve), which then decides exactly as :func:`~previewctl.design_preview`
would (its checks, its errors). So the compiled path changes the cost of a
redesign, never which designs exist.

Written for a short cold compilation (numba compiles each jitted function as a
library of its own and optimizes every callee again inside each caller): the
pieces :func:`redesign` calls once are inlined into it, and the array
expressions, ``np.hstack`` and array assignments are small typed helpers called
at each site (:func:`_add`, :func:`_sub`, :func:`_neg`, :func:`_hcat`,
:func:`_put`): 7.5-7.9 s of CPU cold where the same arithmetic written with
them inline and the pieces compiled apart took 27-28 s (docs/architecture.md).

Without numba the functions stay plain Python (correct and slow; the
self-tuning runtime uses them only after :meth:`SelfTuningRuntime.compile`
found numba).
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np

from .._numba import HAVE_NUMBA, typed
from .._numba import inline as _inline
from .._numba import jit as _jit

__all__ = ["BAND", "HAVE_NUMBA", "KRON_MAX", "OK", "STATUS", "redesign"]


#: the existence conditions must hold by this much (relative) for the compiled result to stand
BAND = 1e-8
#: the Newton step's Stein equation is solved as one Kronecker system up to this core order
KRON_MAX = 12

#: :func:`redesign`'s status codes
OK, NO_WARM, NOT_ROUNDOFF, NEAR_BOUNDARY, TOO_LARGE = 0, 1, 2, 3, 4
STATUS = {
    OK: "designed",
    NO_WARM: "no warm start of the right size",
    NOT_ROUNDOFF: "the warm Newton iteration did not reach round-off with a stable closed loop",
    NEAR_BOUNDARY: "an existence condition failed or is within the safety band",
    TOO_LARGE: f"the core order exceeds {KRON_MAX}",
}


@typed("f:m")
def _fro(M: Any) -> float:
    return math.sqrt(float(np.sum(M * M)))


# -- small dense linear algebra in plain loops: for the 2 x 2 .. 12 x 12 blocks of a core, a BLAS
# or LAPACK call costs more than its arithmetic, and numba compiles these in seconds where its
# bindings of np.linalg take a minute


@typed("O:mm")
def _mm(A: Any, B: Any) -> Any:
    """``A @ B`` (any layouts, so ``A.T`` costs no copy)."""
    n, k = A.shape
    r = B.shape[1]
    C = np.zeros((n, r))
    for i in range(n):
        for l in range(k):
            a = A[i, l]
            for j in range(r):
                C[i, j] += a * B[l, j]
    return C


@typed("O:mm")
def _solve(A: Any, B: Any) -> Any:
    """``A^-1 B`` by Gaussian elimination with partial pivoting (LAPACK ``gesv``'s algorithm).

    Raises ``ZeroDivisionError`` on an exactly singular or non-finite pivot (the caller then
    takes the numpy route).
    """
    n = A.shape[0]
    r = B.shape[1]
    M = np.empty((n, n))
    X = np.empty((n, r))
    for i in range(n):
        for j in range(n):
            M[i, j] = A[i, j]
        for j in range(r):
            X[i, j] = B[i, j]
    for c in range(n):
        p = c
        big = abs(M[c, c])
        for i in range(c + 1, n):
            if abs(M[i, c]) > big:
                big = abs(M[i, c])
                p = i
        if not (big > 0.0 and math.isfinite(big)):
            raise ZeroDivisionError("singular matrix")
        if p != c:
            for j in range(n):
                M[c, j], M[p, j] = M[p, j], M[c, j]
            for j in range(r):
                X[c, j], X[p, j] = X[p, j], X[c, j]
        piv = M[c, c]
        for i in range(c + 1, n):
            f = M[i, c] / piv
            if f != 0.0:
                for j in range(c + 1, n):
                    M[i, j] -= f * M[c, j]
                for j in range(r):
                    X[i, j] -= f * X[c, j]
    for c in range(n - 1, -1, -1):
        piv = M[c, c]
        for j in range(r):
            acc = X[c, j]
            for k in range(c + 1, n):
                acc -= M[c, k] * X[k, j]
            X[c, j] = acc / piv
    return X


@typed("b:mf")
def _positive_definite(M: Any, floor: float) -> bool:
    """Whether the symmetric ``M - floor I`` is positive definite (a Cholesky factorization exists)."""
    n = M.shape[0]
    Lf = np.zeros((n, n))
    for j in range(n):
        d = M[j, j] - floor
        for k in range(j):
            d -= Lf[j, k] * Lf[j, k]
        if not d > 0.0:
            return False
        Lf[j, j] = math.sqrt(d)
        for i in range(j + 1, n):
            acc = 0.5 * (M[i, j] + M[j, i])
            for k in range(j):
                acc -= Lf[i, k] * Lf[j, k]
            Lf[i, j] = acc / Lf[j, j]
    return True


@typed("O:m")
def _sym(M: Any) -> Any:
    return 0.5 * (M + M.T)


@typed("O:mm")
def _add(A: Any, B: Any) -> Any:
    """``A + B`` as a call: numba lowers each array expression as its own loop nest, which LLVM
    then optimizes at every site (most of the redesign's compile time when it had them inline)."""
    n, r = A.shape
    C = np.empty((n, r))
    for i in range(n):
        for j in range(r):
            C[i, j] = A[i, j] + B[i, j]
    return C


@typed("O:mm")
def _sub(A: Any, B: Any) -> Any:
    """``A - B`` as a call (:func:`_add`)."""
    n, r = A.shape
    C = np.empty((n, r))
    for i in range(n):
        for j in range(r):
            C[i, j] = A[i, j] - B[i, j]
    return C


@typed("O:m")
def _neg(A: Any) -> Any:
    """``-A`` as a call (:func:`_add`)."""
    n, r = A.shape
    C = np.empty((n, r))
    for i in range(n):
        for j in range(r):
            C[i, j] = -A[i, j]
    return C


@typed("O:mm")
def _hcat(A: Any, B: Any) -> Any:
    """``[A, B]`` (numba's ``np.hstack`` compiles a generic N-d concatenation: a second per call site)."""
    n, a = A.shape
    b = B.shape[1]
    C = np.empty((n, a + b))
    for i in range(n):
        for j in range(a):
            C[i, j] = A[i, j]
        for j in range(b):
            C[i, a + j] = B[i, j]
    return C


@_jit
def _put(T: Any, j: int, M: Any) -> None:
    """``T[j] = M`` as a loop (numba's array assignment compiles a shape check with a formatted message)."""
    for a in range(M.shape[0]):
        for b in range(M.shape[1]):
            T[j, a, b] = M[a, b]


@_jit
def _put_neg(T: Any, j: int, M: Any) -> None:
    """``T[j] = -M`` as a loop."""
    for a in range(M.shape[0]):
        for b in range(M.shape[1]):
            T[j, a, b] = -M[a, b]


@typed("b:mf")
def _stable_within(F: Any, band: float) -> bool:
    """A certificate of ``rho(F) < 1 - band`` by repeated squaring: ``rho(F) <= ||F^k||_F^(1/k)``.

    Squares ``F`` (rescaled, to keep the powers finite) up to ``k = 2^40``; ``True`` as soon as
    ``||F^k||_F < (1 - band)^k``. ``False`` means *not certified* (the radius is at or near
    ``1 - band``, or ``F`` is not finite): the caller then takes the numpy route, which
    computes the eigenvalues. A few 2 x 2 .. 12 x 12 products where numba's complex
    eigenvalue routine costs some 20 us.
    """
    if F.size == 0:
        return True
    if not np.all(np.isfinite(F)):
        return False
    target = math.log1p(-band)  # log(1 - band) per power
    P = F.copy()
    log_c = 0.0  # F^k = exp(log_c) P
    k = 1.0
    for _ in range(41):
        s = _fro(P)
        if s == 0.0:
            return True
        if not math.isfinite(s):
            return False
        if log_c + math.log(s) < k * target:
            return True
        P = P / s
        log_c += math.log(s)
        P = _mm(P, P)
        log_c *= 2.0
        k *= 2.0
    return False


@_inline
def _newton_data(A: Any, B: Any, Q: Any, R: Any, S: Any, X: Any, q_norm: float) -> Any:
    """``K(X)``, the residual at ``X``, its relative size (:func:`previewctl.design.riccati._newton_data`)."""
    BX = _mm(B.T, X)
    Y = _add(_mm(BX, A), S.T)
    K = _solve(_add(R, _mm(BX, B)), _neg(Y))
    AXA = _mm(_mm(A.T, X), A)
    res = _sym(_add(_add(_sub(AXA, X), _mm(Y.T, K)), Q))
    scale = q_norm + _fro(X) + _fro(AXA)
    return K, res, _fro(res) / max(scale, 1e-300)


@_inline
def _stein(F: Any, M: Any) -> Any:
    """``X`` with ``X - F' X F = M``: row-major ``vec(F' X F) = kron(F', F') vec(X)``."""
    N = F.shape[0]
    lhs = np.empty((N * N, N * N))
    rhs = np.empty((N * N, 1))
    for i in range(N):
        for j in range(N):
            rhs[i * N + j, 0] = M[i, j]
            for k in range(N):
                fki = F[k, i]
                for l in range(N):
                    lhs[i * N + j, k * N + l] = -fki * F[l, j]
            lhs[i * N + j, i * N + j] += 1.0
    return _solve(lhs, rhs).reshape((N, N))


@_inline
def _warm_newton(A: Any, B: Any, Q: Any, R: Any, S: Any, X0: Any, steps: int) -> Any:
    """Newton's method from ``X0`` (:func:`~previewctl.design.riccati._polish`): ``(X, K, rel)``.

    Unlike the numpy route it does not stop at an unstable intermediate closed loop
    (an eigenvalue computation per step): the caller accepts the result only with
    the residual at round-off *and* a certified stable closed loop, which makes it
    the stabilizing solution (unique) wherever the iteration went on the way. A
    singular solve raises ``ZeroDivisionError``. (One call of :func:`_newton_data`
    in the loop, so that numba inlines it once.)
    """
    q_norm = _fro(Q)
    Xn = _sym(X0)
    X, K, res, rel = Xn, np.zeros((B.shape[1], A.shape[0])), Xn, math.inf
    for it in range(steps + 1):
        K_n, res_n, rel_n = _newton_data(A, B, Q, R, S, Xn, q_norm)
        if it > 0 and not rel_n < rel:
            break
        X, K, res, rel = Xn, K_n, res_n, rel_n
        if it == steps or not rel >= 1e-15:  # at round-off, or not finite
            break
        Xn = _sym(_add(X, _stein(_add(A, _mm(B, K)), res)))
    return X, K, rel


@_inline
def _lq(Phi: Any, G: Any, Psi: Any, Cz: Any, Dz: Any, Hs: Any, L: int, X: Any, K: Any, out: Any) -> None:
    """:func:`~previewctl.design.structured.structured_lq`'s gains on the core solution ``X``, gain ``K``.

    ``N_0 = Ac' X Psi + (Cz + Dz Kx)' Hs``, ``N_j = Ac' N_{j-1}``, ``K_s0 = -Rb^-1 (G' X Psi +
    Dz' Hs)``, ``K_sj = -Rb^-1 G' N_{j-1}``; fills ``out = (K_slots, P_cross)``.
    """
    K_slots, P_cross = out
    if L == 0:
        return
    GX = _mm(G.T, X)
    Rb = _add(_mm(Dz.T, Dz), _mm(GX, G))
    AcT = _add(Phi, _mm(G, K)).T
    _put_neg(K_slots, 0, _solve(Rb, _add(_mm(GX, Psi), _mm(Dz.T, Hs))))
    RbG = _solve(Rb, G.T)
    _put(P_cross, 0, _add(_mm(_mm(AcT, X), Psi), _mm(_add(Cz, _mm(Dz, K)).T, Hs)))
    for j in range(1, L):
        _put(P_cross, j, _mm(AcT, P_cross[j - 1]))
    for j in range(1, L):
        _put_neg(K_slots, j, _mm(RbG, P_cross[j - 1]))


@_inline
def _levels(Phi: Any, G: Any, Psi: Any, Cz: Any, Dz: Any, Hs: Any, L: int, X0: Any, g2: float) -> Any:
    """Every level of the game recursion (``_Levels(converge=False)``), ``L >= 1``.

    Returns ``(Acs, n0s, D, Rb_top, Kx_top, Ys_top, X_L)``.
    """
    m, N0, q = G.shape[1], Phi.shape[0], Psi.shape[1]
    Bc = _hcat(_hcat(G, Phi), Psi)
    Ec = _hcat(_hcat(Dz, Cz), Hs)
    EcE = _mm(Ec.T, Ec)
    Im = np.eye(m)
    Acs = np.empty((L, N0, N0))
    n0s = np.empty((L, N0, q))
    D = np.zeros((q, q))
    T = np.zeros((N0, q))
    Rb_top = np.zeros((m, m))
    Kx_top = np.zeros((m, N0))
    Ys_top = np.zeros((m, q))
    X = X0.copy()
    for j in range(L):
        H = _add(_mm(_mm(Bc.T, X), Bc), EcE)
        Rb = H[:m, :m]
        Yx = H[:m, m : m + N0]
        Ys = H[:m, m + N0 :]
        RbI = _solve(Rb, Im)
        RbYx = _mm(RbI, Yx)  # = -K_x
        Ac = _sub(Phi, _mm(G, RbYx))
        n0 = _sub(H[m : m + N0, m + N0 :], _mm(RbYx.T, Ys))
        if j == 0:
            Hd = H[m + N0 :, m + N0 :].copy()  # H_dd - gamma^2 I
            for i in range(q):
                Hd[i, i] -= g2
            D = _sub(Hd, _mm(_mm(Ys.T, RbI), Ys))
            T = n0
        else:
            v = _mm(G.T, T)
            D = _sub(D, _mm(_mm(v.T, RbI), v))
            T = _mm(Ac.T, T)
        _put(Acs, j, Ac)
        _put(n0s, j, n0)
        if j == L - 1:
            Rb_top = Rb.copy()
            Kx_top = _neg(RbYx)
            Ys_top = Ys.copy()
        X = _sym(_sub(H[m : m + N0, m : m + N0], _mm(Yx.T, RbYx)))
    return Acs, n0s, D, Rb_top, Kx_top, Ys_top, X


@_inline
def _assemble(G: Any, L: int, Acs: Any, n0s: Any, Rb_top: Any, Ys_top: Any, out: Any) -> None:
    """``_assemble_full``'s gains and cross blocks: fills ``out = (K_slots, P_cross)``."""
    K_slots, P_cross = out
    N0 = Acs.shape[1]
    # slot 0: -Rb^-1 (G' X_{L-1} Psi + Dz' Hs); slot k+1: -Rb^-1 G' N^(L-1)_k
    _put_neg(K_slots, 0, _solve(Rb_top, Ys_top))
    RbI = _solve(Rb_top, np.eye(Rb_top.shape[0]))
    Z = G.T.copy()
    for k in range(L - 1):
        if k:
            Z = _mm(Z, Acs[L - 1 - k].T)
        _put_neg(K_slots, k + 1, _mm(RbI, _mm(Z, n0s[L - 2 - k])))
    # cross blocks at the top level: N^(L)_k = Ac_L' ... Ac_{L-k+1}' N^(L-k)_0
    M = np.eye(N0)
    for k in range(L):
        if k:
            M = _mm(M, Acs[L - k].T)
        _put(P_cross, k, _mm(M, n0s[L - 1 - k]))


@_jit
def redesign(
    Phi: Any, G: Any, Psi: Any, Cz: Any, Dz: Any, Hs: Any, L: int, gamma: float, X_warm: Any,
    newton_steps: int, warm_tol: float,
) -> Any:
    """The structured design of the problem ``(Phi, G, Psi, Cz, Dz, Hs, L)``, warm from ``X_warm``.

    ``gamma <= 0``: LQ. Returns ``(status, K_core, K_slots, P_core, P_cross, W, residual,
    X_next, A_cl)``: the :class:`~previewctl.design.solution.GainSolution` fields, the warm
    start of the next redesign (``P_core`` for LQ, the core game solution ``X_0`` for
    H-infinity) and the closed loop whose eigenvalues are ``closed_loop_poles`` (computed
    by the caller when asked for); the arrays are meaningful only when ``status == OK``.
    A singular solve raises ``ZeroDivisionError`` (the caller then takes the numpy route).
    """
    m, N0, q = G.shape[1], Phi.shape[0], Psi.shape[1]
    K_slots = np.zeros((L, m, q))
    P_cross = np.zeros((L, N0, q))
    W = np.zeros((q, q))
    Z = np.zeros((N0, N0))
    Zm = np.zeros((m, N0))
    if N0 > KRON_MAX:
        return TOO_LARGE, Zm, K_slots, Z, P_cross, W, math.inf, Z, Z
    if X_warm.shape[0] != N0 or X_warm.shape[1] != N0:
        return NO_WARM, Zm, K_slots, Z, P_cross, W, math.inf, Z, Z
    QQ = _mm(Cz.T, Cz)
    # LQ: the core DARE; H-infinity: the core game equation (8), stabilizing (its worst-case closed
    # loop stable), with B = [G, Psi], D = [Dz, Hs] and R = D'D - gamma^2 on the disturbance block.
    # One Newton call for both (numba inlines it once)
    lq = gamma <= 0.0
    g2 = gamma * gamma
    if lq:
        Bn, Dn = G, Dz
    else:
        Bn, Dn = _hcat(G, Psi), _hcat(Dz, Hs)
    Rn = _mm(Dn.T, Dn)
    if not lq:
        for i in range(q):
            Rn[m + i, m + i] -= g2
    X, K, rel = _warm_newton(Phi, Bn, QQ, Rn, _mm(Cz.T, Dn), X_warm, newton_steps)
    if not rel <= warm_tol:
        return NOT_ROUNDOFF, Zm, K_slots, Z, P_cross, W, math.inf, Z, Z
    A_cl = _add(Phi, _mm(Bn, K))
    if not _stable_within(A_cl, BAND):
        return NEAR_BOUNDARY, Zm, K_slots, Z, P_cross, W, math.inf, Z, Z
    if lq:
        # the cross-block recursion
        _lq(Phi, G, Psi, Cz, Dz, Hs, L, X, K, (K_slots, P_cross))
        return OK, K, K_slots, X, P_cross, W, rel, X, A_cl
    X0 = X
    if L == 0:
        # no delay line: W = gamma^2 I - Hs'Hs - Psi' X Psi > 0, the core gain from the game's
        Wn = np.zeros((q, q))
        for i in range(q):
            Wn[i, i] = g2
        Wn = _sub(_sub(Wn, _mm(Hs.T, Hs)), _mm(_mm(Psi.T, X0), Psi))
        Kx = K[:m].copy()
        Ac = _add(Phi, _mm(G, Kx))
        if not (_positive_definite(Wn, BAND * g2) and _stable_within(Ac, BAND)):
            return NEAR_BOUNDARY, Zm, K_slots, Z, P_cross, W, math.inf, Z, Z
        return OK, Kx, K_slots, X0, P_cross, Wn, rel, X0, Ac
    Acs, n0s, D, Rb_top, Kx_top, Ys_top, XL = _levels(Phi, G, Psi, Cz, Dz, Hs, L, X0, g2)
    Wn = _neg(_sym(D))
    Ac = Acs[L - 1].copy()
    if not (_positive_definite(Wn, BAND * g2) and _stable_within(Ac, BAND)):
        return NEAR_BOUNDARY, Zm, K_slots, Z, P_cross, W, math.inf, Z, Z
    _assemble(G, L, Acs, n0s, Rb_top, Ys_top, (K_slots, P_cross))
    return OK, Kx_top, K_slots, XL, P_cross, Wn, rel, X0, Ac
