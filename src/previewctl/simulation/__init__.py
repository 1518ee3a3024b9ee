"""Closed-loop simulation of a plant under a (preview) runtime controller.

At each sample ``k = 0, ..., N-1`` the loop is

.. math::

    u_c(k) &= \\text{controller.step}(x(k) + n_x(k),\\; y_m(k),\\; r(k..k+h),\\; d(k..k+h)), \\\\
    u(k) &= \\operatorname{sat}_{[u_{min}, u_{max}]}(u_c(k)), \\qquad
    u_p(k) = u(k) + w_u(k), \\\\
    x(k+1) &= A x(k) + B u_p(k) + E d(k) + w_x(k), \\qquad
    y(k) = C x(k) + D u_p(k),

(for a :class:`NonlinearPlant`, ``x(k+1)`` integrates ``f`` over one sample
with ``u_p(k)`` and ``d(k)`` held). The measurement handed to the controller
is ``y_m(k) = C x(k) + D u_p(k-1) + n_y(k)``: the sensor reads before the new
input is applied, so there is no algebraic loop when ``D != 0``
(``u_p(-1) = 0``). The results hold the true ``x``, ``y``, the applied ``u``
(after saturation, before ``w_u``) and ``e = y - r``.

The reference and the previewed disturbance are held at their last value past
the end of the given arrays; all initial conditions are zero unless given.

Modules: :mod:`.plants` (what is driven), :mod:`.signals` (the exogenous
inputs and their checks), :mod:`.kernels` (the kernel layer: the plain loop,
one ``controller.step`` per sample, and the vectorized and compiled kernels
chosen by the runtime's ``kernel_data()``), :mod:`.engine` (:func:`simulate`),
:mod:`.batch` (:func:`simulate_batch`), :mod:`.result`.
"""

from .batch import BatchResult, simulate_batch
from .engine import simulate
from .plants import NonlinearPlant, PlantBatch
from .result import SimulationError, SimulationResult
from .signals import NoiseSpec

__all__ = [
    "BatchResult",
    "NoiseSpec",
    "NonlinearPlant",
    "PlantBatch",
    "SimulationError",
    "SimulationResult",
    "simulate",
    "simulate_batch",
]
