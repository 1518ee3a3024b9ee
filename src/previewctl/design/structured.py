"""Preview gains without forming the augmented system.

LQ (Katayama et al. 1985; Tomizuka & Rosenthal 1979)
----------------------------------------------------
The delay line is autonomous and its samples enter the core only through
``s_0``, so the core block of the augmented solution is the plant-sized DARE
solution ``X`` and the cross blocks follow a linear recursion,

.. math::

    N_0 = A_c^T X \\Psi + (C_z + D_z K_X)^T H_s, \\qquad N_j = A_c^T N_{j-1},

with ``A_c = Phi + G K_X``, ``R_b = D_z'D_z + G'XG``. The gains are

.. math::

    K_X = -R_b^{-1}(G^T X \\Phi + D_z^T C_z), \\quad
    K_{s_0} = -R_b^{-1}(G^T X \\Psi + D_z^T H_s), \\quad
    K_{s_j} = -R_b^{-1} G^T N_{j-1} \\; (j \\ge 1),

O(L N0^2) work and memory O(L N0 q).

H-infinity (the game equation (8) and gains (9))
------------------------------------------------
Write the value of the game with the penalty ``-gamma^2 |s|^2`` charged when
a sample *reaches the core* (``U = xi' P xi - gamma^2 sum_j |s_j|^2``) and
let ``U^(j)`` be ``U`` maximized over all but the first ``j`` samples of the
delay line. Because a sample chosen by the maximizer travels ``L`` steps
before it acts, one finds ``U^(j)(X, s_0..s_{j-1}) = min_u [|z|^2 -
gamma^2 |s_0|^2 + U^(j-1)(X+, s_1..s_{j-1})]``: each level is one *LQ*
Riccati step of the core, and the bottom level ``U^(0)`` is the value of the
core game in which the disturbance ``s_0`` is known to the controller,
``X_0`` the stabilizing solution of the plant-sized game equation

.. math::

    X = \\Phi^T X \\Phi + C_z^T C_z - Y^T V^{-1} Y,\\;
    V = \\begin{bmatrix} D_z^T D_z & D_z^T H_s \\\\ H_s^T D_z & H_s^T H_s - \\gamma^2 I
    \\end{bmatrix} + [G\\;\\Psi]^T X [G\\;\\Psi],\\;
    Y = [G\\;\\Psi]^T X \\Phi + [D_z\\;H_s]^T C_z.

Hence the core block of ``P`` is ``X_L``, the LQ Riccati map applied ``L``
times to ``X_0``; the controller is the minimizer of the top level (it is
eq (9)'s gain); the cross blocks are products of the level closed loops
``A_{c,j}``; and ``W`` of eq (9) is the last diagonal block, obtained by a
rank-``q`` downdate per level:

.. math::

    W = -D_L,\\quad D_1 = S_{ss}(X_0) - \\gamma^2 I,\\quad
    D_{j} = D_{j-1} - T_{j-1}^T G R_{b,j}^{-1} G^T T_{j-1},\\quad
    T_j = A_{c,j}^T T_{j-1},\\; T_1 = N_0^{(1)}.

The existence conditions of eq (8)-(9) are then checked on this data: ``X_0``
stabilizing (which makes ``P`` stabilizing), ``W > 0``, and ``Phi + G K_X``
stable (with ``W > 0`` the Lyapunov identity ``P - A_cl' P A_cl >= 0`` makes
this equivalent to ``P >= 0``). The derivation is in ``docs/design.md``;
``tests/test_structured_vs_augmented.py`` checks every block against the
augmented solve.
"""

from __future__ import annotations

import math

import numpy as np

from ..augmentation import PreviewProblem
from .riccati import RESIDUAL_TOL, RiccatiSolution, solve_dare
from .solution import (
    STABILITY_MARGIN,
    GainSolution,
    Infeasible,
    check_closed_loop,
    check_w,
)

__all__ = ["structured_hinf", "structured_lq"]


def structured_lq(prob: PreviewProblem) -> GainSolution:
    """LQ preview gains from the plant-sized DARE and the recursion above."""
    Phi, G, Psi, Cz, Dz, Hs, L = prob.Phi, prob.G, prob.Psi, prob.Cz, prob.Dz, prob.Hs, prob.L
    sol = solve_dare(Phi, G, Cz.T @ Cz, Dz.T @ Dz, Cz.T @ Dz)
    if sol is None or sol.residual > RESIDUAL_TOL:
        raise Infeasible(
            "the LQ Riccati equation of the core has no stabilizing solution", "riccati"
        )
    if sol.radius >= 1.0 - STABILITY_MARGIN:
        raise Infeasible(
            f"the LQ closed loop is not stable (spectral radius {sol.radius:.6g})", "stability"
        )
    X, Kx = sol.X, sol.K
    Rb = Dz.T @ Dz + G.T @ X @ G
    Ac = Phi + G @ Kx
    m, N0, q = G.shape[1], Phi.shape[0], Psi.shape[1]
    K_slots = np.empty((L, m, q))
    P_cross = np.empty((L, N0, q))
    if L:
        # N_0 = Ac' X Psi + (Cz + Dz Kx)' Hs ; K_s0 = -Rb^-1 (G' X Psi + Dz' Hs)
        N = Ac.T @ X @ Psi + (Cz + Dz @ Kx).T @ Hs
        K_slots[0] = -np.linalg.solve(Rb, G.T @ X @ Psi + Dz.T @ Hs)
        # N_j = Ac'^j N_0, in blocks of B ~ sqrt(L): the first block by the recursion, each
        # next one as Ac'^B times the previous block -- about 2 sqrt(L) small products
        # instead of L (the long-horizon walking designs have L in the thousands)
        AcT = Ac.T
        B = max(1, math.isqrt(L))
        P_cross[0] = N
        for j in range(1, min(B, L)):
            P_cross[j] = AcT @ P_cross[j - 1]
        AcT_B = np.linalg.matrix_power(AcT, B)
        for start in range(B, L, B):
            stop = min(start + B, L)
            # (N0, N0) @ (N0, (stop-start) q): one product per block
            prev = P_cross[start - B : stop - B].transpose(1, 0, 2).reshape(N0, -1)
            P_cross[start:stop] = (AcT_B @ prev).reshape(N0, stop - start, q).transpose(1, 0, 2)
        # K_sj = -Rb^-1 G' N_{j-1}, j >= 1
        RbG = np.linalg.solve(Rb, G.T)
        K_slots[1:] = -np.einsum("mn,jnq->jmq", RbG, P_cross[: L - 1])
    return GainSolution(
        K_core=Kx,
        K_slots=K_slots,
        P_core=X,
        P_cross=P_cross,
        W=None,
        closed_loop_poles=np.linalg.eigvals(Ac),
        game_radius=None,
        residual=sol.residual,
    )


def core_game(prob: PreviewProblem, gamma: float) -> RiccatiSolution:
    """Stabilizing solution of the plant-sized game equation; raises Infeasible."""
    Phi, G, Psi, Cz, Dz, Hs = prob.Phi, prob.G, prob.Psi, prob.Cz, prob.Dz, prob.Hs
    m, q = G.shape[1], Psi.shape[1]
    Bg = np.hstack([G, Psi])
    Dg = np.hstack([Dz, Hs])
    Rg = Dg.T @ Dg
    Rg[m:, m:] -= gamma**2 * np.eye(q)
    sol = solve_dare(Phi, Bg, Cz.T @ Cz, Rg, Cz.T @ Dg)
    if sol is None or sol.residual > RESIDUAL_TOL:
        raise Infeasible(
            "the game Riccati equation (8) has no stabilizing solution at this gamma", "riccati"
        )
    if sol.radius >= 1.0 - STABILITY_MARGIN:
        raise Infeasible(
            "the solution of the game Riccati equation (8) is not stabilizing "
            f"(worst-case closed-loop spectral radius {sol.radius:.6g})",
            "stabilizing",
        )
    return sol


def structured_hinf(prob: PreviewProblem, gamma: float, *, gains: bool = True) -> GainSolution:
    """H-infinity preview gains by the level recursion of the module docstring."""
    Phi, G, Psi, Cz, Dz, Hs, L = prob.Phi, prob.G, prob.Psi, prob.Cz, prob.Dz, prob.Hs, prob.L
    m, N0, q = G.shape[1], Phi.shape[0], Psi.shape[1]
    sol0 = core_game(prob, gamma)
    X0 = sol0.X
    g2 = gamma**2
    if L == 0:
        # no delay line: u acts before w, so the w-block must be concave:
        # W = gamma^2 I - Hs'Hs - Psi' X Psi > 0   (eq (9) with Lbar = Psi)
        W = g2 * np.eye(q) - Hs.T @ Hs - Psi.T @ X0 @ Psi
        check_w(W, g2)
        Kx = sol0.K[:m]
        Ac = Phi + G @ Kx
        check_closed_loop(Ac)
        return GainSolution(
            K_core=Kx,
            K_slots=np.empty((0, m, q)),
            P_core=X0,
            P_cross=np.empty((0, N0, q)),
            W=W,
            closed_loop_poles=np.linalg.eigvals(Ac),
            game_radius=sol0.radius,
            residual=sol0.residual,
        )

    DzCz, DzHs, DzDz = Dz.T @ Cz, Dz.T @ Hs, Dz.T @ Dz
    CzCz = Cz.T @ Cz
    Acs = np.empty((L, N0, N0))  # A_{c,j}, j = 1..L
    n0s = np.empty((L, N0, q))  # N^(j)_0
    X = X0
    D = T = np.zeros((0, 0))
    for j in range(L):
        Rb = DzDz + G.T @ X @ G
        Yx = G.T @ X @ Phi + DzCz
        Ys = G.T @ X @ Psi + DzHs
        RbYx = np.linalg.solve(Rb, Yx)
        Kx = -RbYx
        Ac = Phi + G @ Kx
        n0 = Ac.T @ X @ Psi + (Cz + Dz @ Kx).T @ Hs
        if j == 0:
            # the s_0 block of U^(1): the u-minimized core game block minus gamma^2
            D = Hs.T @ Hs - g2 * np.eye(q) + Psi.T @ X @ Psi - Ys.T @ np.linalg.solve(Rb, Ys)
            T = n0
        else:
            v = G.T @ T
            D = D - v.T @ np.linalg.solve(Rb, v)
            T = Ac.T @ T
        Acs[j], n0s[j] = Ac, n0
        if j == L - 1:
            Rb_top, Kx_top, Ys_top = Rb, Kx, Ys
        # X_{j+1} = LQ Riccati map of X_j
        X = Phi.T @ X @ Phi + CzCz - Yx.T @ RbYx
        X = 0.5 * (X + X.T)
    W = -0.5 * (D + D.T)
    check_w(W, g2)
    check_closed_loop(Acs[L - 1])

    K_slots = np.empty((L, m, q))
    P_cross = np.empty((L, N0, q))
    if gains:
        # slot 0: -Rb^-1 (G' X_{L-1} Psi + Dz' Hs)
        K_slots[0] = -np.linalg.solve(Rb_top, Ys_top)
        # slot k+1: -Rb^-1 G' N^(L-1)_k, N^(L-1)_k = Ac_{L-1}' ... Ac_{L-k}' N^(L-1-k)_0
        Z = G.T.copy()
        RbI = np.linalg.inv(Rb_top)
        for k in range(L - 1):
            if k:
                Z = Z @ Acs[L - 1 - k].T  # A_{c,L-k} is stored at index L-k-1
            K_slots[k + 1] = -RbI @ (Z @ n0s[L - 2 - k])
        # cross blocks of P at the top level: N^(L)_k = Ac_L' ... Ac_{L-k+1}' N^(L-k)_0
        M = np.eye(N0)
        for k in range(L):
            if k:
                M = M @ Acs[L - k].T  # A_{c,L-k+1}
            P_cross[k] = M @ n0s[L - 1 - k]
    return GainSolution(
        K_core=Kx_top,
        K_slots=K_slots,
        P_core=X,
        P_cross=P_cross,
        W=W,
        closed_loop_poles=np.linalg.eigvals(Acs[L - 1]),
        game_radius=sol0.radius,
        residual=sol0.residual,
    )
