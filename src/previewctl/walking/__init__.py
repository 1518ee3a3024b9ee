"""Biped walking pattern generation by preview control of the ZMP (Kajita et al. 2003).

The pipeline: a footstep plan (:class:`Footstep`, :class:`StepTiming`,
:class:`FootstepPlan`, or :func:`straight_walk`) defines a ZMP reference and
its support polygons; :func:`generate_walk` designs one preview servo for the
cart-table model (:func:`cart_table`) and returns the CoM and ZMP
trajectories of both axes (:class:`WalkResult`); :mod:`previewctl.walking.plot`
draws them and ``previewctl walk`` does all of it from the shell.
:func:`generate_constrained_walk` holds the ZMP inside the support region by
constrained preview control (:class:`ConstrainedWalkResult`, a push-recovery
scenario included); :func:`generate_adaptive_walk` adapts the preview gains.

>>> from previewctl import walking
>>> walk = walking.generate_walk(walking.straight_walk(n_steps=6, stride=0.3, width=0.2), zc=0.814)
>>> walk.zmp_ref.shape[1], walk.min_margin > 0
(2, True)
"""

from .adaptive import AdaptiveWalkResult, generate_adaptive_walk
from .cart_table import GRAVITY, cart_table
from .constrained import ConstrainedWalkResult, generate_constrained_walk
from .footsteps import Footprint, Footstep, FootstepPlan, StepTiming, SupportPhase, straight_walk
from .generator import WalkResult, closed_loop, design_walk_controller, generate_walk, preview_horizon
from .plot import plot_timeseries, plot_top_view, save_figures

__all__ = [
    "GRAVITY",
    "AdaptiveWalkResult",
    "ConstrainedWalkResult",
    "Footprint",
    "Footstep",
    "FootstepPlan",
    "StepTiming",
    "SupportPhase",
    "WalkResult",
    "cart_table",
    "closed_loop",
    "design_walk_controller",
    "generate_adaptive_walk",
    "generate_constrained_walk",
    "generate_walk",
    "plot_timeseries",
    "plot_top_view",
    "preview_horizon",
    "save_figures",
    "straight_walk",
]
