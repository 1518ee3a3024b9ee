"""The fixed preview law (LQ or H-infinity, eqs (7)-(9)) as a controller kind: ``"preview"``."""

from __future__ import annotations

from typing import Any

import numpy as np

from ..design import PreviewController, design_preview
from ..kinds import Kind, Option
from ..runtime import IncrementalPreviewRuntime, PreviewRuntime, RestStart
from ..system import DiscreteSystem

__all__ = ["KIND"]


def _law(rt: Any) -> PreviewController | None:
    """The fixed law a preview runtime runs (a rest start runs the same loop)."""
    data = rt.kernel_data() if callable(getattr(rt, "kernel_data", None)) else None
    if isinstance(data, RestStart):
        return data.controller
    return data if isinstance(data, PreviewController) else None


def _kernel(rt: Any, plant: Any, sig: Any, choice: Any = "auto") -> Any:
    """The vectorized recursion of the fixed law on a linear plant (``simulation.kernels.linear``).

    numpy whatever ``choice`` says: the fixed law has no compiled kernel (the recursion is BLAS work).
    """
    if not isinstance(plant, DiscreteSystem):
        return None
    data = rt.kernel_data()
    from ..simulation.kernels.linear import simulate_linear

    if isinstance(data, RestStart):
        h = data.controller.horizon
        c = data.offset(sig.r_pad[:h], sig.d_pad[:h] if sig.d_pad.shape[1] else None)
        return lambda bound: simulate_linear(plant, data.controller, sig, bound, offset=c)
    if isinstance(data, PreviewController):
        return lambda bound: simulate_linear(plant, data, sig, bound)
    return None


def _radius(rt: Any, plant: Any) -> float | None:
    law = _law(rt)
    if law is None or not isinstance(plant, DiscreteSystem):
        return None
    from ..simulation.kernels import feedback_radius

    return feedback_radius(plant, law.Kx, law.Ki)


def _start(rt: Any, mode: str) -> Any:
    """``"rest"``: the incremental law from zero (:class:`~previewctl.runtime.IncrementalPreviewRuntime`)."""
    if type(rt) is not PreviewRuntime:
        raise ValueError(
            f'start="{mode}" is for a fixed preview design (a PreviewController), got {type(rt).__name__}; '
            "an adaptive or custom runtime starts as its own step defines"
        )
    return IncrementalPreviewRuntime(rt.controller, initial="zero")


def _start_warning(rt: Any, sig: Any) -> bool:
    """The positional law's first window is not constant: ``u(0)`` acts on a jump from zero."""
    if type(rt) is not PreviewRuntime or rt.horizon == 0:
        return False
    h1 = rt.horizon + 1
    first = sig.r_pad[:h1]
    moves = bool(np.any(first != first[0]))
    if not moves and rt.controller.Kdist is not None and sig.d_pad.shape[1]:
        d = sig.d_pad[:h1]
        moves = bool(np.any(d != d[0]))
    return moves


def _runtime(ctrl: PreviewController) -> PreviewRuntime:
    return PreviewRuntime(ctrl)


def _preview_gains(ctrl: PreviewController, K: Any) -> tuple[Any, float | None]:
    return np.asarray(ctrl.Kd, dtype=float), float(ctrl.system.dt)


KIND = Kind(
    name="preview",
    design=design_preview,
    options=(Option.internal("estimator", "a KalmanEstimator: read the state through it (output feedback)",
                             None),),
    types=(PreviewController, PreviewRuntime),
    runtime=_runtime,
    kernel=_kernel,
    radius=_radius,
    start=_start,
    start_warning=_start_warning,
    preview=lambda ctrl: ctrl,
    preview_gains=_preview_gains,
    describe=lambda ctrl: "",
    batch=True,
    doc="the fixed LQ or H-infinity preview law of eqs (7)-(9)",
)
