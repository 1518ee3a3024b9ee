"""previewctl: discrete-time preview control.

LQ and H-infinity preview design on the delay-line augmentation of
"Design of Adaptive Preview Control" (eqs (1)-(9)), computed by plant-sized
recursions that stay fast for previews of thousands of samples.

>>> import previewctl as pc
>>> ctrl = pc.design_preview(pc.models.servomechanism(), Q=20, R=1, horizon=7)
"""

from . import adaptive, models, plots, walking
from ._version import __version__
from .adaptive import AdaptiveController, design_apc, design_mrac, design_self_tuning
from .assumptions import AssumptionCheck, AssumptionReport, check_assumptions
from .design import PreviewController, design_preview, minimal_gamma
from .errors import DesignError, InfeasibleGammaError, ShapeError
from .metrics import StepMetrics, step_metrics
from .model import DiscreteSystem
from .runtime import IncrementalPreviewRuntime, PreviewRuntime, RuntimeController, runtime_for
from .simulation import (
    BatchResult,
    NoiseSpec,
    NonlinearPlant,
    PlantBatch,
    SimulationError,
    SimulationResult,
    simulate,
    simulate_batch,
)

__all__ = [
    "AdaptiveController",
    "AssumptionCheck",
    "AssumptionReport",
    "BatchResult",
    "DesignError",
    "DiscreteSystem",
    "IncrementalPreviewRuntime",
    "InfeasibleGammaError",
    "NoiseSpec",
    "NonlinearPlant",
    "PlantBatch",
    "PreviewController",
    "PreviewRuntime",
    "RuntimeController",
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
    "minimal_gamma",
    "models",
    "plots",
    "runtime_for",
    "simulate",
    "simulate_batch",
    "step_metrics",
    "walking",
]
