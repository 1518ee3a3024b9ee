"""The kernel layer: every closed loop of :mod:`previewctl.simulation` runs here.

A *kernel* advances the loop of the :mod:`previewctl.simulation` docstring over
a whole run and returns a :class:`~previewctl.simulation.result.Trace`. There
is one interface between a runtime controller and the kernels:

- :func:`plain_loop` (:mod:`.plain`) runs **any** runtime controller on any
  plant, one ``step`` per sample; it is the reference every other kernel is
  tested against, and the only kernel a new controller kind needs;
- a runtime may describe its law by ``kernel_data()`` (a frozen design
  object, see :class:`~previewctl.runtime.RuntimeBase`); :func:`fast_kernel`
  maps that data to a faster kernel of the same loop when one exists:

  ========================================  ==========================================
  ``kernel_data()``                         kernel
  ========================================  ==========================================
  :class:`~previewctl.PreviewController`    :mod:`.linear` + :mod:`.recursion`
                                            (the law folded into a linear recursion)
  :class:`~previewctl.AdaptiveController`   :mod:`.adaptive` (numba :mod:`._adaptive_compiled`,
                                            numpy twin :mod:`._adaptive_numpy`)
  ``SelfTuningController``                  :func:`plain_loop` with the runtime's compiled
                                            redesign and prediction test
                                            (``SelfTuningRuntime.compile``) when
                                            :func:`.tiering.use_compiled_self_tuning`
  ========================================  ==========================================

  :mod:`.batch` runs many linear plants under fixed laws at once
  (:func:`~previewctl.simulation.simulate_batch`).

The choice is made by :func:`functools.singledispatch` on the type of the
kernel data, so a new kind of law registers its kernel here without touching
:func:`~previewctl.simulation.simulate`.
"""

from __future__ import annotations

import functools
from collections.abc import Callable
from typing import Any

from ...adaptive.controller import AdaptiveController
from ...adaptive.self_tuning import SelfTuningController
from ...design.controller import PreviewController
from ...runtime import RestStart
from ...system import DiscreteSystem
from ..result import Trace
from ..signals import Signals
from . import tiering
from .plain import plain_loop

__all__ = ["FAST_ADAPTIVE_MIN_STEPS", "Kernel", "fast_kernel", "loop_radius", "plain_loop"]

#: A kernel bound to its plant, law and signals: ``kernel(divergence_bound) -> Trace``.
Kernel = Callable[[float], Trace]

#: runs shorter than this always use the plain adaptive loop; longer ones use the compiled one
#: when numba is installed and it pays for the run, compilation or cache load included
#: (:func:`.tiering.use_compiled`)
FAST_ADAPTIVE_MIN_STEPS = 5000


def fast_kernel(rt: Any, plant: Any, sig: Signals) -> Kernel | None:
    """A faster kernel for ``rt``'s law on ``plant``, or ``None`` (then the plain loop runs).

    Parameters
    ----------
    rt : RuntimeController
        Asked for ``kernel_data()``; runtimes without it get ``None``.
    plant : DiscreteSystem or NonlinearPlant
    sig : Signals
        The checked signals of the run.
    """
    data = kernel_data(rt)
    if data is None:
        return None
    return _kernel_for(data, plant, sig, rt)


def kernel_data(rt: Any) -> object | None:
    """``rt.kernel_data()``, or ``None`` for a runtime without it."""
    data_of = getattr(rt, "kernel_data", None)
    return data_of() if callable(data_of) else None


@functools.singledispatch
def _kernel_for(data: object, plant: Any, sig: Signals, rt: Any) -> Kernel | None:
    """No kernel registered for this kind of law: the plain loop runs it."""
    return None


@_kernel_for.register
def _fixed(data: PreviewController, plant: Any, sig: Signals, rt: Any) -> Kernel | None:
    if not isinstance(plant, DiscreteSystem):
        return None
    from .linear import simulate_linear

    return lambda bound: simulate_linear(plant, data, sig, bound)


@_kernel_for.register
def _rest(data: RestStart, plant: Any, sig: Signals, rt: Any) -> Kernel | None:
    if not isinstance(plant, DiscreteSystem):
        return None
    from .linear import simulate_linear

    h = data.controller.horizon
    c = data.offset(sig.r_pad[:h], sig.d_pad[:h] if sig.d_pad.shape[1] else None)
    return lambda bound: simulate_linear(plant, data.controller, sig, bound, offset=c)


@_kernel_for.register
def _adaptive(data: AdaptiveController, plant: Any, sig: Signals, rt: Any) -> Kernel | None:
    if not isinstance(plant, DiscreteSystem) or sig.steps < FAST_ADAPTIVE_MIN_STEPS:
        return None
    # compile (or load numba's cache) only when it pays for this run (:mod:`.tiering`)
    if not tiering.use_compiled(sig.steps, data.regressor_size):
        return None
    from .adaptive import adaptive_trace

    return lambda bound: Trace(**adaptive_trace(plant, data, sig, bound))


@_kernel_for.register
def _self_tuning(data: SelfTuningController, plant: Any, sig: Signals, rt: Any) -> Kernel | None:
    # the plain loop, with the runtime's redesign and prediction test compiled when that pays for
    # the run (:func:`.tiering.use_compiled_self_tuning`: never a cold compilation)
    if not tiering.use_compiled_self_tuning(sig.steps) or not rt.compile():
        return None
    return lambda bound: plain_loop(plant, rt, sig, bound)


def loop_radius(rt: Any, plant: Any) -> float | None:
    """The spectral radius of ``rt``'s closed loop with ``plant`` when it is known before the run.

    Known on a linear plant (a ``DiscreteSystem``) for a fixed linear law (a
    ``PreviewController`` kernel data) and for an adaptive law that never
    moves its feedback gains (:meth:`AdaptiveController.fixed_feedback`:
    APC with ``adapt="preview"``); ``None`` otherwise (adaptive laws that
    adapt the feedback, self-tuning, incremental runtimes, nonlinear plants).
    """
    data = kernel_data(rt)
    if isinstance(data, RestStart):
        data = data.controller  # the same loop, started otherwise
    if not isinstance(plant, DiscreteSystem):
        return None
    if isinstance(data, PreviewController):
        gains: tuple[Any, Any] | None = (data.Kx, data.Ki)
    elif isinstance(data, AdaptiveController):
        gains = data.fixed_feedback()
    else:
        gains = None
    if gains is None:
        return None
    from .linear import Mats, closed_loop_radius

    Kx, Ki = gains
    return float(closed_loop_radius(Mats.of(plant), Kx[None], None if Ki is None else Ki[None], 1)[0])
