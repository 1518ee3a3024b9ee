"""Gain update laws of the adaptive controllers (Theorem 3.1, eq (15), repaired).

Notation: the control is ``u(k) = K(k) zeta(k)`` with the regressor ``zeta``
(``[x; r]`` for MRAC, the state, the error sum and the preview window for
APC); ``E`` is the model error, which obeys, for matched uncertainty,

.. math::  E(k+1) = A_m E(k) + \\bar B \\phi(k) \\zeta(k), \\qquad \\phi = K - K^*,

``P`` solves the Lyapunov equation (13) ``A_m' P A_m - P = -(Q + L'L)`` and
``Gamma`` (regressor-sized, positive semi-definite) is the adaptation gain.

``law="paper"``
    Eq (15) as printed, repaired only in its dimensions (the paper's
    ``Gamma z' B' P A_m e`` does not conform; ``Gamma`` acts on the regressor):

    .. math::  K(k+1) = K(k) - \\mu\\, \\bar B^T P A_m E(k)\\, \\zeta(k)^T \\Gamma.

    The cross term of the Lyapunov difference of (24) cancels, but the terms
    quadratic in ``phi`` and ``Gamma`` remain; the proof bounds them by the
    assumption (14), which depends on the signals. Large signals or a large
    ``Gamma`` can make the loop unstable.

``law="normalized"`` (default)
    The normalized gradient law on the error the previous gain produced
    (Goodwin & Sin 1984; Ioannou & Sun 1996, ch. 4 and 6):

    .. math::

        \\epsilon(k) = E(k) - A_m E(k-1), \\qquad
        K(k) = K(k-1) - \\mu\\, (\\bar B^T P \\bar B)^{-1} \\bar B^T P\\, \\epsilon(k)\\,
               \\frac{\\zeta(k-1)^T \\Gamma}{1 + \\zeta(k-1)^T \\Gamma \\zeta(k-1)}.

    With matched uncertainty ``epsilon(k) = Bbar phi(k-1) zeta(k-1)``, so
    ``phi(k) = phi(k-1) (I - mu zeta zeta' Gamma / n^2)`` and
    ``V_phi = tr(phi Gamma^+ phi')`` satisfies
    ``V_phi(k) - V_phi(k-1) <= -mu (2 - mu) |phi zeta|^2 / n^2 <= 0`` for
    ``0 < mu < 2``, whatever the size of the signals.

Robust modifications (either law): ``projection`` keeps ``K - K0`` in the
ball ``tr((K - K0) Gamma^+ (K - K0)') <= M^2`` (radial projection, which is
the metric projection of that norm and keeps ``V_phi`` non-increasing when
the ideal gain lies in the ball); ``sigma`` adds the leakage
``-sigma (K - K0)``; ``dead_zone`` skips the update while the (normalized)
error is below the given size.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

import numpy as np

from .._validation import FloatArray, readonly, real_array
from ..errors import ShapeError
from ..options import Law, check_option, choices

__all__ = ["LAWS", "AdaptationLaw", "Law", "adaptation_gain"]

LAWS: tuple[str, ...] = choices(Law)


def _nonneg(name: str, value: Any, *, allow_none: bool = False) -> float | None:
    if value is None and allow_none:
        return None
    try:
        v = float(value)
    except (TypeError, ValueError):
        raise ShapeError(f"{name} must be a non-negative number, got {value!r}") from None
    if not np.isfinite(v) or v < 0.0:
        raise ShapeError(f"{name} must be a non-negative finite number, got {value!r}")
    return v


def adaptation_gain(Gamma: Any, size: int, mask: FloatArray, *, what: str) -> FloatArray:
    """The regressor-sized ``Gamma`` from a scalar, a diagonal or a matrix.

    ``mask`` (bool, length ``size``) marks the adapted regressor entries. A
    scalar ``g`` means ``g I`` on them; a matrix may be given at the full
    regressor size (entries outside the mask must be zero) or at the size of
    the adapted block.
    """
    n_ad = int(mask.sum())
    arr = real_array("Gamma", Gamma, "a non-negative number, a diagonal or a square matrix")
    if arr.ndim == 0:
        g = _nonneg("Gamma", arr)
        full = np.zeros((size, size))
        idx = np.flatnonzero(mask)
        full[idx, idx] = g
        return full
    if arr.ndim == 1:
        arr = np.diag(arr)
    if arr.ndim != 2 or arr.shape[0] != arr.shape[1] or arr.shape[0] not in (size, n_ad):
        raise ShapeError(
            f"Gamma must be a scalar or a square matrix of the regressor's size ({size} x {size}) "
            f"or of the adapted block's ({n_ad} x {n_ad}, {what}), got shape {arr.shape}"
        )
    if not np.all(np.isfinite(arr)):
        raise ShapeError("Gamma has non-finite entries")
    if arr.shape[0] == n_ad and n_ad != size:
        full = np.zeros((size, size))
        idx = np.flatnonzero(mask)
        full[np.ix_(idx, idx)] = arr
    else:
        full = arr
        off = ~np.outer(mask, mask)
        if np.any(full[off] != 0.0):
            raise ShapeError(f"Gamma must be zero outside the adapted block ({what})")
    scale = max(float(np.abs(full).max()), 1e-300)
    if not np.allclose(full, full.T, rtol=0.0, atol=1e-12 * scale):
        raise ShapeError("Gamma must be symmetric")
    full = 0.5 * (full + full.T)
    diagonal = not np.any(full - np.diag(np.diag(full)))
    least = float(np.diag(full).min()) if diagonal else float(np.linalg.eigvalsh(full).min())
    if full.size and least < -1e-12 * scale:
        raise ShapeError("Gamma must be positive semi-definite (an adaptation gain cannot be negative)")
    return full


@dataclass(frozen=True, eq=False)
class AdaptationLaw:
    """One gain update law with its robust modifications (see the module docstring).

    Attributes
    ----------
    kind : {"paper", "normalized"}
    Gamma : ndarray (nz, nz)
        Adaptation gain on the regressor (zero outside the adapted entries).
    step : float
        ``mu``; in (0, 2) for the normalized law.
    projection : float or None
        Radius ``M`` of the ball around the initial gains (``Gamma^+`` norm).
    sigma : float
        Leakage towards the initial gains.
    dead_zone : float
        Size of the error below which the gains are not updated.
    """

    kind: str
    Gamma: FloatArray
    step: float = 1.0
    projection: float | None = None
    sigma: float = 0.0
    dead_zone: float = 0.0
    Gamma_pinv: FloatArray | None = None
    # derived once (a run calls the products below every sample): Gamma's and Gamma^+'s
    # diagonals when Gamma is diagonal (the usual scalar Gamma), and whether anything adapts
    _diag: FloatArray | None = field(init=False, repr=False, default=None)
    _pdiag: FloatArray | None = field(init=False, repr=False, default=None)
    _active: bool = field(init=False, repr=False, default=False)

    def __post_init__(self) -> None:
        G = self.Gamma
        diagonal = not np.any(G - np.diag(np.diag(G)))
        object.__setattr__(self, "_active", bool(np.any(G != 0.0)))
        if diagonal:
            object.__setattr__(self, "_diag", readonly(np.diag(G)))
            if self.Gamma_pinv is not None:
                object.__setattr__(self, "_pdiag", readonly(np.diag(self.Gamma_pinv)))

    @classmethod
    def build(
        cls,
        kind: str,
        Gamma: FloatArray,
        *,
        step: Any = 1.0,
        projection: Any = None,
        sigma: Any = 0.0,
        dead_zone: Any = 0.0,
    ) -> AdaptationLaw:
        check_option("law", kind, Law)
        mu = _nonneg("step", step)
        assert mu is not None
        if kind == "normalized" and not 0.0 < mu < 2.0:
            raise ShapeError(f"step must be in (0, 2) for the normalized law, got {step!r}")
        if kind == "paper" and mu <= 0.0:
            raise ShapeError(f"step must be positive, got {step!r}")
        proj = _nonneg("projection", projection, allow_none=True)
        if proj is not None and proj <= 0.0:
            raise ShapeError(f"projection must be a positive radius or None, got {projection!r}")
        sig = _nonneg("sigma", sigma)
        if sig is not None and sig >= 1.0:
            raise ShapeError(f"sigma must be in [0, 1) (the leakage multiplies K - K0 by 1 - sigma every "
                             f"sample), got {sigma!r}")
        dz = _nonneg("dead_zone", dead_zone)
        G = np.array(Gamma, dtype=float)
        G.setflags(write=False)
        if not np.any(G - np.diag(np.diag(G))):
            # diagonal (the usual scalar Gamma): element by element, no O(nz^3) factorization
            d = np.diag(G)
            Gp = np.diag(np.divide(1.0, d, out=np.zeros_like(d), where=d > 0.0))
        else:
            Gp = np.linalg.pinv(G, hermitian=True)
        Gp.setflags(write=False)
        return cls(kind, G, mu, proj, float(sig or 0.0), float(dz or 0.0), Gp)

    def parameter_norm2(self, phi: FloatArray) -> float:
        """``tr(phi Gamma^+ phi')``: the parameter part of the Lyapunov function (24)."""
        if self._pdiag is not None:
            return float(((phi * phi) @ self._pdiag).sum())
        assert self.Gamma_pinv is not None
        return float(np.trace(phi @ self.Gamma_pinv @ phi.T))

    def gamma_times(self, zeta: FloatArray) -> FloatArray:
        """``Gamma zeta`` (element by element when ``Gamma`` is diagonal)."""
        if self._diag is not None:
            return self._diag * zeta
        return self.Gamma @ zeta

    @property
    def active(self) -> bool:
        """False when ``Gamma = 0``: the controller is the fixed one."""
        return self._active

    def increment(
        self,
        *,
        K: FloatArray,
        K0: FloatArray,
        direction: FloatArray,
        zeta: FloatArray,
        error_size: float,
        Gz: FloatArray | None = None,
    ) -> FloatArray:
        """Return the next gain from the update direction ``B'P(.)`` (length m).

        ``direction`` is ``Bbar' P A_m E(k)`` (paper) or
        ``(Bbar'P Bbar)^-1 Bbar' P eps(k)`` (normalized); ``zeta`` the
        regressor that goes with it; ``Gz`` is ``Gamma zeta`` when the caller
        has it already.
        """
        if Gz is None:
            Gz = self.gamma_times(zeta)
        scale = self.step / (1.0 + float(zeta @ Gz)) if self.kind == "normalized" else self.step
        new = K - scale * (direction[:, None] * Gz) if error_size > self.dead_zone else K.copy()
        if self.sigma:
            # leakage; K - K0 is zero outside the adapted columns, which never move
            new -= self.sigma * (K - K0)
        if self.projection is not None:
            new = self.project(new, K0)
        return new

    def project(self, K: FloatArray, K0: FloatArray) -> FloatArray:
        """Radial projection of ``K - K0`` onto the ball of radius ``projection``."""
        assert self.projection is not None
        D = K - K0
        size = float(np.sqrt(max(self.parameter_norm2(D), 0.0)))
        if size <= self.projection:
            return K
        return K0 + D * (self.projection / size)
