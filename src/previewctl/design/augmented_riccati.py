"""The reference route: one Riccati solve of the full augmented system (6).

This is the design as the paper states it (Takaba 2003): form ``F, G,
Lbar, H`` of eq (6), solve the LQ Riccati equation (``gamma=None``) or the
game Riccati equation (8), and take the gains of eq (9). Its cost grows as
the cube of ``n + L q``; it is kept as the independent check of the
structured route.
"""

from __future__ import annotations

import numpy as np

from .augmentation import PreviewProblem
from .riccati import RESIDUAL_TOL, solve_dare
from .solution import DEFINITE_TOL, STABILITY_MARGIN, GainSolution, Infeasible, check_closed_loop, check_w

__all__ = ["augmented_design"]


def augmented_design(prob: PreviewProblem, gamma: float | None) -> GainSolution:
    """LQ or H-infinity preview gains from the full augmented Riccati equation."""
    aug = prob.augmented()
    F, G, Lb, H, D = aug.F, aug.G, aug.Lbar, aug.H, aug.D
    N0, L, q, m = prob.N0, prob.L, prob.q, prob.m
    if gamma is None:
        sol = solve_dare(F, G, H.T @ H, D.T @ D, H.T @ D)
        if sol is None or sol.residual > RESIDUAL_TOL:
            raise Infeasible("the augmented LQ Riccati equation has no stabilizing solution", "riccati")
        P, K, W, game_radius = sol.X, sol.K, None, None
    else:
        if np.any(aug.Dw != 0.0):  # pragma: no cover - no form builds this today
            raise NotImplementedError("a direct feedthrough of w into z is not supported")
        g2 = gamma**2
        Bb = np.hstack([G, Lb])
        Rg = np.zeros((m + q, m + q))
        Rg[:m, :m] = D.T @ D
        Rg[m:, m:] = -g2 * np.eye(q)
        S = np.hstack([H.T @ D, np.zeros((F.shape[0], q))])
        # the game Riccati equation (8)
        sol = solve_dare(F, Bb, H.T @ H, Rg, S)
        if sol is None or sol.residual > RESIDUAL_TOL:
            raise Infeasible(
                "the game Riccati equation (8) has no stabilizing solution at this gamma", "riccati"
            )
        P = sol.X
        if sol.radius >= 1.0 - STABILITY_MARGIN:
            raise Infeasible(
                "the solution of the game Riccati equation (8) is not stabilizing "
                f"(worst-case closed-loop spectral radius {sol.radius:.6g})",
                "stabilizing",
            )
        game_radius = sol.radius
        # W = gamma^2 I - Lbar' P Lbar > 0   (condition of eq (8))
        W = g2 * np.eye(q) - Lb.T @ P @ Lb
        W = 0.5 * (W + W.T)
        check_w(W, g2)
        p_min = float(np.linalg.eigvalsh(P).min())
        if p_min < -DEFINITE_TOL * max(float(np.abs(P).max()), 1.0):
            raise Infeasible(
                f"the solution P of eq (8) is not positive semi-definite (smallest eigenvalue "
                f"{p_min:.6g})",
                "stability",
            )
        # P~ = P + P Lbar W^-1 Lbar' P ;  K = -(D'D + G'P~G)^-1 (G'P~F + D'H)   (9)
        PL = P @ Lb
        Pt = P + PL @ np.linalg.solve(W, PL.T)
        K = -np.linalg.solve(D.T @ D + G.T @ Pt @ G, G.T @ Pt @ F + D.T @ H)
    Acl_core = prob.Phi + prob.G @ K[:, :N0]
    check_closed_loop(Acl_core)
    K_slots = K[:, N0:].reshape(m, L, q).transpose(1, 0, 2).copy()
    P_cross = P[:N0, N0:].reshape(N0, L, q).transpose(1, 0, 2).copy()
    return GainSolution(
        K_core=K[:, :N0],
        K_slots=K_slots,
        P_core=P[:N0, :N0],
        P_cross=P_cross,
        W=W,
        closed_loop_poles=np.linalg.eigvals(Acl_core),
        game_radius=game_radius,
        residual=sol.residual,
        P_full=P,
        route="augmented",
    )
