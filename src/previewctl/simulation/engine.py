""":func:`simulate`: one closed-loop run of a plant under a controller."""

from __future__ import annotations

import math
from typing import Any

import numpy as np

from .._limits import check_run, samples_of
from ..options import OnDivergence, check_option
from ..runtime import RuntimeController, runtime_for
from .kernels import fast_kernel, plain_loop
from .plants import Dims, Plant, dims
from .result import SimulationResult, divergence_error, make_result
from .signals import check_bound, prepare

__all__ = ["simulate"]



def check_runtime(rt: RuntimeController, dm: Dims) -> None:
    """The controller fits the plant: sizes, previewed disturbance, sampling time.

    ``m`` is always checked; ``n``, ``p``, ``l`` and ``dt`` when the runtime
    gives them (:class:`~previewctl.runtime.RuntimeBase`; ``dt = None`` skips
    the sampling-time check).
    """
    if rt.m != dm.m:
        raise ValueError(f"the controller has m = {rt.m} inputs, the plant m = {dm.m}")
    n, p = getattr(rt, "n", None), getattr(rt, "p", None)
    if n is not None and p is not None and (n, p) != (dm.n, dm.p):
        raise ValueError(f"the controller was designed for (n, p) = {(n, p)}, the plant has {(dm.n, dm.p)}")
    l = getattr(rt, "l", 0)
    if l not in (0, dm.l):
        raise ValueError(f"the controller previews l = {l} disturbances, the plant has {dm.l}")
    dt = getattr(rt, "dt", None)
    if dt is not None and not math.isclose(dt, dm.dt, rel_tol=1e-9):
        raise ValueError(f"the controller was designed for dt = {dt:g}, the plant samples at {dm.dt:g}")


def _check_on_divergence(on_divergence: str) -> None:
    check_option("on_divergence", on_divergence, OnDivergence)


def simulate(
    plant: Plant,
    controller: Any,
    reference: Any,
    *,
    steps: int | None = None,
    x0: Any = None,
    disturbance: Any = None,
    noise: Any = None,
    state_noise: Any = None,
    input_disturbance: Any = None,
    state_disturbance: Any = None,
    u_min: Any = None,
    u_max: Any = None,
    divergence_bound: float = 1e8,
    on_divergence: OnDivergence = "raise",
    fast: bool = True,
) -> SimulationResult:
    """Simulate ``plant`` in closed loop with ``controller`` tracking ``reference``.

    The loop is the one of the :mod:`previewctl.simulation` docstring. The
    controller is :meth:`~previewctl.runtime.RuntimeController.reset` first;
    all initial conditions are zero unless given.

    Parameters
    ----------
    plant : DiscreteSystem or NonlinearPlant
        May differ from the controller's design model (plant mismatch).
    controller : PreviewController or RuntimeController
        A design is wrapped by :func:`~previewctl.runtime.runtime_for`.
    reference : array_like, (N,) or (N, p)
        ``r(0..N-1)``; the controller sees ``r(k..k+h)``, the last value held
        past the end.
    steps : int, optional
        Number of samples; defaults to ``N`` (shorter: truncated, longer:
        ``r`` held).
    x0 : array_like, (n,), optional
        Initial plant state (zero).
    disturbance : array_like, (N, l) or (N,), optional
        ``d(k)`` through ``E`` (or passed to a NonlinearPlant's ``f``),
        previewed as ``d(k..k+h)`` by a controller that uses it; held past
        the end.
    noise : array_like (N, p) or NoiseSpec, optional
        Measurement noise ``n_y`` added to the ``y`` the controller reads.
    state_noise : array_like (N, n) or NoiseSpec, optional
        Measurement noise ``n_x`` on the state the state feedback reads. The
        state is measured exactly unless this is given; note that the plain
        form reads only ``x``, so ``noise`` alone does not reach it.
    input_disturbance : scalar, (m,) or (N, m), optional
        Unpreviewed ``w_u`` added to the applied ``u`` at the plant input (a
        constant when 0-D or 1-D).
    state_disturbance : (n,) or (N, n), optional
        Unpreviewed ``w_x`` added to ``x(k+1)``.
    u_min, u_max : scalar or (m,), optional
        Actuator saturation applied to the controller's output before the
        plant; ``res.u`` is the saturated value.
    divergence_bound : float
        A run diverges at the first ``k`` with ``max |x(k)| > bound`` or a
        non-finite value (``np.inf`` to check finiteness only). Floating-point
        overflow and invalid-operation warnings are silenced during the run
        (also inside a NonlinearPlant's ``f``): what they signal is caught
        by this check instead.
    on_divergence : {"raise", "flag"}
        Raise :class:`SimulationError`, or return the run up to the
        divergence with ``diverged=True`` and ``diverged_at=k``.
    fast : bool
        Let :func:`~previewctl.simulation.kernels.fast_kernel` pick a faster
        kernel for the runtime's law when there is one: for a
        ``DiscreteSystem`` plant, the vectorized recursion of a fixed preview
        law (:mod:`previewctl.simulation.kernels.recursion`) and, for runs of
        ``FAST_ADAPTIVE_MIN_STEPS`` or more with numba installed, the compiled
        adaptive loop. They agree with the plain loop to round-off. ``False``
        always runs the plain loop.

    Returns
    -------
    SimulationResult

    Raises
    ------
    ValueError
        Bad shapes (naming the argument, expected and actual shape) or a
        controller that does not fit the plant.
    SimulationError
        The run diverged and ``on_divergence="raise"``.

    See Also
    --------
    simulate_batch : many plants (or designs) under fixed linear designs at once.

    Examples
    --------
    >>> import numpy as np
    >>> import previewctl as pc
    >>> from previewctl.simulation import simulate
    >>> servo = pc.models.servomechanism()
    >>> ctrl = pc.design_preview(servo, Q=20, R=1, horizon=7)
    >>> res = simulate(servo, ctrl, np.ones(150))
    >>> res.y.shape, bool(abs(res.e[-1, 0]) < 1e-6)
    ((150, 1), True)
    """
    dm = dims(plant)
    bound = check_bound(divergence_bound)
    _check_on_divergence(on_divergence)
    rt = runtime_for(controller)
    check_runtime(rt, dm)
    # the memory the run needs, before allocating it (docs/reliability.md)
    check_run("simulate", samples_of(steps, reference), n=dm.n, m=dm.m, p=dm.p, l=dm.l, horizon=rt.horizon,
              extra=dm.m * getattr(controller, "regressor_size", 0))
    kw = {
        "steps": steps,
        "x0": x0,
        "disturbance": disturbance,
        "noise": noise,
        "state_noise": state_noise,
        "input_disturbance": input_disturbance,
        "state_disturbance": state_disturbance,
        "u_min": u_min,
        "u_max": u_max,
    }
    sig = prepare(dm.sizes, rt.horizon, reference, kw)
    rt.reset()
    kernel = fast_kernel(rt, plant, sig) if fast else None
    with np.errstate(over="ignore", invalid="ignore"):
        trace = plain_loop(plant, rt, sig, bound) if kernel is None else kernel(bound)
    res = make_result(trace, sig, dm.dt)
    if trace.diverged_at is not None and on_divergence == "raise":
        raise divergence_error(trace, res, dm.dt)
    return res
