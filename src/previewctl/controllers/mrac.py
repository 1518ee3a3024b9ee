"""Model reference adaptive control without preview (Theorem 3.1) as a kind: ``"mrac"``."""

from __future__ import annotations

from typing import Any

import numpy as np

from ..adaptive import AdaptiveController, AdaptiveRuntime, design_mrac
from ..kinds import Kind, Option
from . import _adaptive

__all__ = ["KIND"]


def _to_dict(ctrl: AdaptiveController) -> dict[str, Any]:
    # u = Kx x + Kr r; the reference model's poles
    poles = np.linalg.eigvals(ctrl.A_m)
    return {"Kx": ctrl.block(ctrl.K0, "x").tolist(), "Kr": ctrl.block(ctrl.K0, "r").tolist(),
            "closed_loop_poles": [[float(z.real), float(z.imag)] for z in poles],
            "spectral_radius": float(np.max(np.abs(poles))),
            "adaptive": _adaptive.adaptive_dict(ctrl)}


def _preview_gains(ctrl: AdaptiveController, K: Any) -> tuple[Any, float | None]:
    raise ValueError("an MRAC design has no preview gains (it reads r(k) only)")


KIND = Kind(
    name="mrac",
    design=design_mrac,
    bundle=("Q", "R", "Qx"),
    options=(
        *_adaptive.common_options(Option.number(
            "projection", 'radius of the ball the gains stay in, or "none"', None, positive=True, none=True)),
        Option.internal("reference_model", "(A_m, B_m) of the reference model (default: the LQ loop)", None),
        Option.internal("estimator", "a KalmanEstimator: read the state through it (output feedback)", None),
    ),
    types=(AdaptiveController, AdaptiveRuntime),
    owns=_adaptive.owns("mrac"),
    kernel=_adaptive.kernel,
    batch=True,
    batch_kernel=_adaptive.batch_kernel,
    radius=_adaptive.radius,
    preview=lambda ctrl: None,
    preview_gains=_preview_gains,
    describe=lambda ctrl: f"MRAC (adaptive control without preview, {ctrl.law.kind} law)",
    to_dict=_to_dict,
    figures=("adaptive_gains",),
    adaptive=True,
    doc="model reference adaptive control without preview (Theorem 3.1)",
)
