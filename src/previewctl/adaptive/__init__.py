"""Adaptive control (Theorem 3.1) and Adaptive Preview Control.

:func:`design_mrac` is the paper's "Adaptive Control Design" (no preview);
:func:`design_apc` its "Adaptive Preview Control Design" (direct laws);
:func:`design_self_tuning` the indirect route beyond the paper: online
estimation of the plant and redesign of the preview controller. The update laws
are in :mod:`previewctl.adaptive.laws`, the model errors in
:mod:`previewctl.adaptive.error_models`; the choices are explained in
``docs/adaptive.md``. The adaptive closed loop's kernels (:mod:`.kernels`:
:func:`simulate_adaptive_linear`, numba and numpy bodies) are loaded on first use.
"""

from .controller import AdaptiveController, AdaptiveRuntime
from .design import design_apc, design_mrac
from .estimation import Parametrization
from .laws import AdaptationLaw
from .output_tuning import OutputSelfTuningController, OutputSelfTuningRuntime
from .self_tuning import SelfTuningController, SelfTuningRuntime, design_self_tuning, redesign_log


def __getattr__(name: str) -> object:
    # the compiled adaptive kernel imports numba: load it on first use
    if name == "simulate_adaptive_linear":
        from .kernels.loop import simulate_adaptive_linear

        return simulate_adaptive_linear
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")


__all__ = [
    "AdaptationLaw",
    "AdaptiveController",
    "AdaptiveRuntime",
    "OutputSelfTuningController",
    "OutputSelfTuningRuntime",
    "Parametrization",
    "SelfTuningController",
    "SelfTuningRuntime",
    "design_apc",
    "design_mrac",
    "design_self_tuning",
    "redesign_log",
    "simulate_adaptive_linear",
]
