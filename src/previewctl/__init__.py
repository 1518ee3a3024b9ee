"""previewctl: discrete-time preview control.

LQ and H-infinity preview design on the delay-line augmentation of
"Design of Adaptive Preview Control" (eqs (1)-(9)), computed by plant-sized
recursions that stay fast for previews of thousands of samples.

>>> import previewctl as pc
>>> ctrl = pc.design_preview(pc.models.servomechanism(), Q=20, R=1, horizon=7)

``__all__`` is the public contract (the API document): the models, the preview and
adaptive designs, :func:`simulate` and :func:`step_metrics`, and the documented
subpackages. More names stay reachable as ``pc.<name>`` (``pc.NoiseSpec``,
``pc.simulate_batch``, ``pc.runtime_for``, ...); they and the subpackages that
need matplotlib, numba or click are loaded on first use, so ``import previewctl``
costs little more than ``import scipy.linalg`` (``benchmarks/bench_import.py``).
"""

from __future__ import annotations

import importlib
from typing import Any

from ._version import __version__
from .adaptive import AdaptiveController, design_apc, design_mrac, design_self_tuning
from .design import PreviewController, design_preview, minimal_gamma
from .design.assumptions import check_assumptions
from .errors import DesignError, InfeasibleGammaError, ShapeError
from .metrics import StepMetrics, step_metrics
from .simulation import SimulationError, SimulationResult, simulate
from .system import DiscreteSystem

__all__ = [
    "AdaptiveController",
    "DesignError",
    "DiscreteSystem",
    "InfeasibleGammaError",
    "PreviewController",
    "ShapeError",
    "SimulationError",
    "SimulationResult",
    "StepMetrics",
    "__version__",
    "adaptive",
    "check_assumptions",
    "design_apc",
    "design_mrac",
    "design_preview",
    "design_self_tuning",
    "kinds",
    "minimal_gamma",
    "models",
    "plots",
    "runtime",
    "simulate",
    "simulation",
    "step_metrics",
    "walking",
]

#: names reachable as ``pc.<name>`` outside ``__all__``: name -> the module that defines it
_LAZY: dict[str, str] = {
    "AssumptionCheck": "design.assumptions",
    "AssumptionReport": "design.assumptions",
    "BatchResult": "simulation",
    "NoiseSpec": "simulation",
    "NonlinearPlant": "simulation",
    "PlantBatch": "simulation",
    "simulate_batch": "simulation",
    "IncrementalPreviewRuntime": "runtime",
    "PreviewRuntime": "runtime",
    "RuntimeController": "runtime",
    "runtime_for": "runtime",
    "ConfigError": "errors",
    "PreviewSpec": "design",
    "EstimatorDesignError": "errors",
    "Constraints": "constrained",
    "design_constrained_preview": "constrained",
    "ConstrainedPreviewController": "constrained",
    "AntiWindupRuntime": "constrained",
    "ConstraintError": "errors",
    "InfeasibleConstraintsError": "errors",
    "PreviewStartWarning": "errors",
    "BindingLimitWarning": "errors",
    "NotAStepWarning": "errors",
    "KalmanEstimator": "estimator",
    "KalmanFilterRuntime": "estimator",
    "design_kalman": "estimator",
}

#: subpackages and modules loaded on first access (``pc.walking``, ``pc.plots``, ...)
_SUBMODULES: frozenset[str] = frozenset({
    "adaptive", "campaign", "config", "constrained", "controllers", "design",
    "errors", "estimator", "experiments", "kinds", "metrics", "models", "nonlinear", "options", "plots",
    "reproduce", "runtime", "simulation", "system", "walking",
})


#: modules that moved into a package, still reachable as ``pc.<name>`` (attribute access only)
_MOVED: dict[str, str] = {"assumptions": "design.assumptions", "augmentation": "design.augmentation"}


def __getattr__(name: str) -> Any:
    if name in _MOVED:
        return importlib.import_module(f"{__name__}.{_MOVED[name]}")
    if name in _SUBMODULES:
        return importlib.import_module(f"{__name__}.{name}")
    if name in _LAZY:
        value = getattr(importlib.import_module(f"{__name__}.{_LAZY[name]}"), name)
        globals()[name] = value
        return value
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")


def __dir__() -> list[str]:
    return sorted(set(globals()) | _SUBMODULES | set(_MOVED) | set(_LAZY))
