"""The kernel layer: every closed loop of :mod:`previewctl.simulation` runs here.

A *kernel* advances the loop of the :mod:`previewctl.simulation` docstring over
a whole run and returns a :class:`~previewctl.simulation.result.Trace`. There
is one interface between a runtime controller and the kernels:

- :func:`plain_loop` (:mod:`.plain`) runs **any** runtime controller on any
  plant, one ``step`` per sample; it is the reference every other kernel is
  tested against, and the only kernel a new controller kind needs;
- a runtime's controller kind (:mod:`previewctl.kinds`: ``Kind.kernel``) may
  hand out a faster kernel of the same loop; :func:`fast_kernel` asks for it.
  The built-in kinds' kernels (:mod:`previewctl.controllers`) are

  ========================  =====================================================
  kind                      kernel
  ========================  =====================================================
  ``"preview"``             :mod:`.linear` + :mod:`.recursion` (the fixed law
                            folded into a linear recursion)
  ``"apc"``, ``"mrac"``     :mod:`previewctl.adaptive.kernels` (numba and
                            numpy bodies of the adaptive loop) for long runs
  ``"self_tuning"``         :func:`plain_loop` with the runtime's compiled
                            redesign and prediction test
                            (``SelfTuningRuntime.compile``)
  ========================  =====================================================

  :mod:`.batch` runs many linear plants under fixed laws at once
  (:func:`~previewctl.simulation.simulate_batch`).

The choice goes through the kind's declaration, so a new kind brings its
kernel with it, and this layer names no controller class. It is a pure
function of the call: the runtime, the plant, the signals' sizes and
:func:`previewctl.simulate`'s ``kernel`` option (:func:`check_kernel`), never
of what the process ran before (the adaptive kinds' rule:
:mod:`previewctl.adaptive.kernels.tiering`).
"""

from __future__ import annotations

import functools
import importlib.util
import inspect
import sys
from collections.abc import Callable
from typing import Any, cast

from ...kinds import kind_of
from ...options import Backend, check_option
from ...system import DiscreteSystem
from ..result import Trace
from ..signals import Signals
from .plain import plain_loop

__all__ = [
    "Kernel", "check_kernel", "fast_kernel", "feedback_radius", "kernel_data", "loop_radius",
    "numba_installed", "plain_loop",
]

#: A kernel bound to its plant, law and signals: ``kernel(divergence_bound) -> Trace``.
Kernel = Callable[[float], Trace]


def numba_installed() -> bool:
    """Whether numba can be imported (found without importing it; ``sys.modules["numba"] = None``,
    Python's way to block an import, says no)."""
    if "numba" in sys.modules:
        return sys.modules["numba"] is not None
    try:
        return importlib.util.find_spec("numba") is not None
    except (ImportError, ValueError):
        return False


def check_kernel(kernel: Any) -> Backend:
    """``simulate``'s ``kernel`` option, checked: one of ``"auto"``, ``"numpy"``, ``"numba"``.

    ``"numba"`` without numba installed is an ``ImportError`` that says how to install it.

    Examples
    --------
    >>> check_kernel("numpy")
    'numpy'
    >>> check_kernel("fortran")
    Traceback (most recent call last):
    ...
    ValueError: kernel must be one of ('auto', 'numba', 'numpy'), got 'fortran'
    """
    choice = check_option("kernel", kernel, Backend)
    if choice == "numba" and not numba_installed():
        raise ImportError("kernel='numba' needs numba: pip install 'previewctl[fast]'")
    return cast(Backend, choice)


def fast_kernel(rt: Any, plant: Any, sig: Signals, kernel: Backend = "auto") -> Kernel | None:
    """A faster kernel for ``rt``'s law on ``plant``, or ``None`` (then the plain loop runs).

    The runtime's kind (:func:`previewctl.kinds.kind_of`) hands out its kernel
    (``Kind.kernel(rt, plant, sig, kernel)``); a runtime of no registered kind, or a
    kind without a kernel, runs in the plain loop.

    Parameters
    ----------
    rt : RuntimeController
    plant : DiscreteSystem or NonlinearPlant
    sig : Signals
        The checked signals of the run.
    kernel : {"auto", "numpy", "numba"}
        The caller's choice (:func:`check_kernel`), passed on to the kind.
    """
    kind = kind_of(rt)
    if kind is None or kind.kernel is None:
        return None
    hook: Callable[..., Any] = kind.kernel
    out: Kernel | None = hook(rt, plant, sig, kernel) if _takes_choice(hook) else hook(rt, plant, sig)
    return out


@functools.cache
def _takes_choice(hook: Callable[..., Any]) -> bool:
    """Whether a kind's ``kernel`` hook takes the caller's choice (a fourth positional argument);
    a hook written for the former ``kernel(rt, plant, sig)`` is called without it."""
    try:
        params = list(inspect.signature(hook).parameters.values())
    except (TypeError, ValueError):
        return True
    if any(p.kind is inspect.Parameter.VAR_POSITIONAL for p in params):
        return True
    positional = (inspect.Parameter.POSITIONAL_ONLY, inspect.Parameter.POSITIONAL_OR_KEYWORD)
    return sum(p.kind in positional for p in params) >= 4


def kernel_data(rt: Any) -> object | None:
    """``rt.kernel_data()``, or ``None`` for a runtime without it."""
    data_of = getattr(rt, "kernel_data", None)
    return data_of() if callable(data_of) else None


def loop_radius(rt: Any, plant: Any) -> float | None:
    """The spectral radius of ``rt``'s closed loop with ``plant`` when it is known before the run.

    The runtime's kind says (``Kind.radius``): known on a linear plant for a
    fixed linear law and for an adaptive law that never moves its feedback
    gains (APC with ``adapt="preview"``); ``None`` otherwise (laws that adapt
    the feedback, self-tuning, incremental runtimes, nonlinear plants, a
    runtime of no registered kind).
    """
    kind = kind_of(rt)
    if kind is None or kind.radius is None:
        return None
    return kind.radius(rt, plant)


def feedback_radius(plant: DiscreteSystem, Kx: Any, Ki: Any) -> float:
    """The spectral radius of ``plant`` under the state feedback ``Kx`` and the error-sum gain ``Ki``
    (``None`` in the plain form), the loop of a fixed preview law."""
    from .linear import Mats, closed_loop_radius

    return float(closed_loop_radius(Mats.of(plant), Kx[None], None if Ki is None else Ki[None], 1)[0])
