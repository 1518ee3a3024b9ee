"""Model errors of the adaptive controllers: what ``E`` is, and its ``A_m``, ``Bbar``.

Three models, each giving the error ``E(k)`` from the measurements and the
pair ``(A_m, Bbar)`` of the matched error dynamics
``E(k+1) = A_m E(k) + Bbar phi(k) zeta(k)``:

``ModelFollowing``  (MRAC, Theorem 3.1)
    The reference model (12) ``x_m(k+1) = A_m x_m(k) + B_m r(k)``;
    ``E = x - x_m``, ``Bbar = B``.
``NominalClosedLoop``  (APC, ``error_model="nominal"``)
    The nominal preview closed loop (design model, initial gains) run beside
    the plant on the same preview window: ``E = [x - x_m; s - s_m]`` with
    ``s`` the error sum (integral form) or ``E = x - x_m`` (plain form). With
    the positional law ``u = Kx x + Ki s + sum Kd[i] r(k+i)``:
    ``A_m = [[A + B Kx, B Ki], [C (A + B Kx), I + C B Ki]]``, ``Bbar = [B; C B]``.
``ServoTracking``  (APC, ``error_model="tracking"``, the default)
    The ideal servo of Fig. 1: the plant output follows the previewed
    reference exactly and the plant is at rest on it, so the model state of
    the error system (Katayama et al. 1985) is ``X_m = 0`` and the model error
    is the error system's state itself, ``E = [y - r; x(k) - x(k-1)]``;
    ``A_m = Phi + G K_core`` is the nominal closed loop of the error system,
    ``Bbar = G = [C B; B]``. There is no ideal gain: the laws act as
    normalized gradients that reduce the part of ``E(k)`` the nominal closed
    loop does not explain (see docs/adaptive.md).
"""

from __future__ import annotations

from typing import Protocol

import numpy as np

from .._validation import FloatArray

__all__ = ["ErrorModel", "ModelFollowing", "NominalClosedLoop", "ServoTracking"]


class ErrorModel(Protocol):
    """What the adaptive runtime needs from a model."""

    size: int

    def reset(self) -> None: ...

    def error(self, x: FloatArray, y: FloatArray, r_window: FloatArray, s: FloatArray) -> FloatArray: ...

    def advance(self, r_window: FloatArray, d_window: FloatArray | None) -> None: ...


class ModelFollowing:
    """The reference model (12): ``x_m+ = A_m x_m + B_m r(k)``, ``E = x - x_m``."""

    def __init__(self, A_m: FloatArray, B_m: FloatArray) -> None:
        self.A_m, self.B_m = A_m, B_m
        self.size = int(A_m.shape[0])
        self.x_m = np.zeros(self.size)

    def reset(self) -> None:
        self.x_m = np.zeros(self.size)

    def error(self, x: FloatArray, y: FloatArray, r_window: FloatArray, s: FloatArray) -> FloatArray:
        # e(k) = x(k) - x_m(k)   (19)
        return x - self.x_m

    def advance(self, r_window: FloatArray, d_window: FloatArray | None) -> None:
        # x_m(k+1) = A_m x_m(k) + B_m r(k)   (12)
        self.x_m = self.A_m @ self.x_m + self.B_m @ r_window[0]


class NominalClosedLoop:
    """The nominal preview closed loop, run beside the plant."""

    def __init__(
        self,
        A: FloatArray,
        B: FloatArray,
        C: FloatArray,
        E: FloatArray,
        K0: FloatArray,
        regressor: object,
        integral: bool,
    ) -> None:
        self.A, self.B, self.C, self.E, self.K0 = A, B, C, E, K0
        self.regressor = regressor
        self.integral = integral
        self.n, self.p = A.shape[0], C.shape[0]
        self.size = self.n + (self.p if integral else 0)
        self.reset()

    def reset(self) -> None:
        self.x_m = np.zeros(self.n)
        self.s_m = np.zeros(self.p)

    def error(self, x: FloatArray, y: FloatArray, r_window: FloatArray, s: FloatArray) -> FloatArray:
        if not self.integral:
            return x - self.x_m
        # the model's error sum, with its own output y_m(k) = C x_m(k)
        self.s_m = self.s_m + (self.C @ self.x_m - r_window[0])
        return np.concatenate([x - self.x_m, s - self.s_m])

    def advance(self, r_window: FloatArray, d_window: FloatArray | None) -> None:
        zeta_m = self.regressor(self.x_m, self.s_m, r_window, d_window)  # type: ignore[operator]
        u_m = self.K0 @ zeta_m
        x_next = self.A @ self.x_m + self.B @ u_m
        if d_window is not None and self.E.shape[1]:
            x_next = x_next + self.E @ d_window[0]
        self.x_m = x_next


class ServoTracking:
    """The ideal servo: ``E = [y - r(k); x(k) - x(k-1)]`` (model state zero)."""

    def __init__(self, n: int, p: int) -> None:
        self.n, self.p = n, p
        self.size = n + p
        self.reset()

    def reset(self) -> None:
        self.x_prev = np.zeros(self.n)
        self._x = np.zeros(self.n)

    def error(self, x: FloatArray, y: FloatArray, r_window: FloatArray, s: FloatArray) -> FloatArray:
        self._x = np.array(x, dtype=float, copy=True)  # the caller may update x in place
        return np.concatenate([y - r_window[0], x - self.x_prev])

    def advance(self, r_window: FloatArray, d_window: FloatArray | None) -> None:
        self.x_prev = self._x
