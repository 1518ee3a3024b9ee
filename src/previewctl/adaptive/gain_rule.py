"""The one rule for the adaptation gain: ``Gamma = g I`` with ``g = 1 / max_k |zeta_a(k)|^2``.

Along the nominal run of a design with ``Gamma = 0`` (the fixed controller),
``zeta_a`` are the adapted entries of the regressor. With ``Gamma = g I`` the
normalized law's ``zeta' Gamma zeta <= 1`` on that run: at the largest
regressor one update makes half of a full one-step correction. The rule looks
at no mismatched run and at no reported result; the paper's reproduction, the
adaptation scenarios and the adaptive walk all use it.
"""

from __future__ import annotations

from typing import Any

import numpy as np

from .._validation import FloatArray
from .controller import AdaptiveController

__all__ = ["default_adapted", "gamma_by_rule", "gamma_from_energy"]


def gamma_from_energy(energy: Any) -> FloatArray:
    """``1 / max_k energy(k)`` along axis 0 (one value per column of a 2-D input).

    Parameters
    ----------
    energy : array_like, (N,) or (N, q)
        ``|zeta_a(k)|^2`` along a nominal run (``q`` runs side by side).

    Raises
    ------
    ValueError
        The regressor is zero along the run (a reference that never moves):
        there is nothing to scale by.
    """
    peak = np.max(np.asarray(energy, dtype=float), axis=0)
    if not np.all(peak > 0.0):
        raise ValueError("the rule for Gamma needs a reference that moves (the nominal regressor is zero)")
    return np.asarray(1.0 / peak, dtype=float)


def default_adapted(fixed: AdaptiveController) -> FloatArray:
    """The entries the rule counts by default: the preview window for APC, everything for MRAC."""
    adapted = np.zeros(fixed.regressor_size, dtype=bool)
    names = ("r",) if fixed.kind == "apc" else ("x", "r")
    for name, i, j in fixed.blocks:
        if name in names:
            adapted[i:j] = True
    return adapted


def gamma_by_rule(fixed: AdaptiveController, run: Any, *, adapted: Any = None) -> float:
    """``g = 1 / max_k |zeta_a(k)|^2`` along the nominal run of the design with ``Gamma = 0``.

    Parameters
    ----------
    fixed : AdaptiveController
        The design with ``Gamma = 0``.
    run : SimulationResult
        Its nominal run (anything with ``x``, ``y``, ``r`` and, with
        disturbance preview, ``d``).
    adapted : array_like of bool, (regressor size,), optional
        Marks ``zeta_a``; :func:`default_adapted` by default.
    """
    zeta = fixed.regressors_along(run)
    mask = default_adapted(fixed) if adapted is None else np.asarray(adapted, dtype=bool)
    return float(gamma_from_energy(np.sum(zeta[:, mask] ** 2, axis=1)))
