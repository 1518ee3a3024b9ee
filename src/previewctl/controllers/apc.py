"""Adaptive preview control (the paper's "Adaptive Preview Control Design") as a kind: ``"apc"``."""

from __future__ import annotations

from typing import Any

from ..adaptive import AdaptiveController, AdaptiveRuntime, design_apc
from ..adaptive.design import APC_STEP, AUTO_PROJECTION_FRACTION
from ..kinds import Kind, Option
from ..options import Adapt, ErrorModelName
from . import _adaptive

__all__ = ["KIND"]


def _preview_gains(ctrl: AdaptiveController, K: Any) -> tuple[Any, float | None]:
    gains = ctrl.K0 if K is None else K
    block = ctrl.block(gains, "r")  # (m, (h+1) p), sample by sample
    m, p = ctrl.m, ctrl.system.p
    return block.reshape(m, ctrl.horizon + 1, p).transpose(1, 0, 2), float(ctrl.system.dt)


KIND = Kind(
    name="apc",
    design=design_apc,
    options=(
        *_adaptive.common_options(Option.number(
            "projection", 'radius of the ball the gains stay in: a number, "auto" (the adaptation adds at '
            'most projection_fraction of the design\'s own input), "gains" (projection_fraction of the '
            'design gains) or "none"', "auto", positive=True, words=("auto", "gains"), none=True),
            step=APC_STEP, gamma_words=("rule",)),
        Option.choice("adapt", "the adapted gains: the preview gains only, or all", "preview", Adapt),
        Option.choice("error_model", "the error model: the ideal servo or the nominal preview loop",
                      "tracking", ErrorModelName),
        Option.number("projection_fraction", 'the size of the "auto" bound (relative to the design\'s '
                      'input) or of the "gains" ball (relative to the design gains)',
                      AUTO_PROJECTION_FRACTION, positive=True),
        Option.internal("reference", "the former name of error_model (deprecated)", None),
        Option.internal("estimator", "a KalmanEstimator: read the state through it (output feedback)", None),
    ),
    types=(AdaptiveController, AdaptiveRuntime),
    owns=_adaptive.owns("apc"),
    kernel=_adaptive.kernel,
    batch=True,
    batch_kernel=_adaptive.batch_kernel,
    radius=_adaptive.radius,
    preview=lambda ctrl: ctrl.preview,
    preview_gains=_preview_gains,
    describe=lambda ctrl: "adaptive preview control (APC) on the ",
    to_dict=_adaptive.to_dict,
    figures=("adaptive_gains", "preview_gains"),
    adaptive=True,
    doc="adaptive preview control: the preview law with gains adapted online (Theorem 3.1 with preview)",
)
