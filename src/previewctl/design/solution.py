"""The gains of a preview design on the augmented state, before naming them."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .._validation import FloatArray

__all__ = ["GainSolution", "Infeasible", "check_closed_loop", "check_w"]

#: tolerances of the existence conditions, relative to the data's scale
STABILITY_MARGIN = 1e-10  # spectral radius must be below 1 - this
DEFINITE_TOL = 1e-10  # W > this * gamma^2, P >= -this * ||P||


class Infeasible(Exception):
    """Internal: an existence condition failed. ``reason`` says which."""

    def __init__(self, reason: str, condition: str) -> None:
        super().__init__(reason)
        self.reason = reason
        self.condition = condition


def check_w(W: FloatArray, g2: float) -> None:
    """Raise unless ``W = gamma^2 I - Lbar' P Lbar > 0`` (eq (8)), to a tolerance relative to ``gamma^2``."""
    w_min = float(np.linalg.eigvalsh(W).min())
    if w_min <= DEFINITE_TOL * g2:
        raise Infeasible(
            f"W = gamma^2 I - Lbar' P Lbar of eq (9) is not positive definite "
            f"(smallest eigenvalue {w_min:.6g})",
            "W",
        )


def spectral_radius(M: FloatArray) -> float:
    """Largest modulus of the eigenvalues of ``M`` (0 for an empty matrix)."""
    return float(max(abs(np.linalg.eigvals(M)))) if M.size else 0.0


def check_closed_loop(Ac: FloatArray) -> None:
    """Raise unless the preview closed loop ``Ac`` is Schur stable (with a margin)."""
    rho = spectral_radius(Ac)
    if rho >= 1.0 - STABILITY_MARGIN:
        raise Infeasible(
            f"the preview closed loop is not stable (spectral radius {rho:.6g}); equivalently "
            "P of eq (8) is not positive semi-definite",
            "stability",
        )


@dataclass(frozen=True, eq=False)
class GainSolution:
    """Control law ``v = K_core X + sum_j K_slots[j] s(k+j)`` on the augmented state.

    ``P_core`` and ``P_cross[j]`` are the blocks ``(X, X)`` and ``(X, s_j)``
    of the solution ``P`` of the augmented Riccati equation (8) (the LQ
    equation when ``gamma`` is None). ``W = gamma^2 I - Lbar' P Lbar`` of
    eq (9) for an H-infinity design. ``P_full`` is set by the augmented
    route only.
    """

    K_core: FloatArray
    K_slots: FloatArray
    P_core: FloatArray
    P_cross: FloatArray
    W: FloatArray | None
    closed_loop_poles: FloatArray
    game_radius: float | None
    residual: float
    P_full: FloatArray | None = None
    route: str = "structured"
    """Which computation produced the gains: ``structured`` or ``augmented``."""
    levels: int | None = None
    """Structured H-infinity only: the levels the recursion ran before the LQ limit
    took over (see :mod:`previewctl.design.convergence`); ``None`` when it ran all."""
    game_X: FloatArray | None = None
    """Structured H-infinity only: ``X_0``, the stabilizing solution of the core game
    equation (the warm start of a nearby redesign)."""

    @property
    def K(self) -> FloatArray:
        """The gain as one row block over ``xi = [X; s_0; ...; s_{L-1}]``."""
        return np.hstack([self.K_core, *list(self.K_slots)])
