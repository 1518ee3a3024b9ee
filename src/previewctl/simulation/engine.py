""":func:`simulate`: one closed-loop run of a plant under a controller."""

from __future__ import annotations

import math
import warnings
from typing import Any, Literal

import numpy as np

from .._limits import check_run, samples_of
from ..errors import PreviewStartWarning
from ..interop import as_plant
from ..kinds import kind_of, runtime_of
from ..options import Backend, OnDivergence, Start, check_option
from ..runtime import RuntimeController
from .kernels import check_kernel, fast_kernel, loop_radius, plain_loop
from .plants import Dims, Plant, dims
from .result import SimulationResult, channel_names, divergence_error, instability_error, make_result
from .signals import Exogenous, check_bound, prepare, resolve_bound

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


def _started(rt: Any, start: str) -> Any:
    """The runtime that starts the law as asked (``"rest"``: the kind's ``start`` hook)."""
    if start == "positional":
        return rt
    kind = kind_of(rt)
    if kind is None or kind.start is None:
        raise ValueError(
            f'start="{start}" is for a fixed preview design (a PreviewController), got {type(rt).__name__}; '
            "an adaptive or custom runtime starts as its own step defines"
        )
    return kind.start(rt, start)


def _warn_if_the_window_moves(rt: Any, sig: Any) -> None:
    """:class:`PreviewStartWarning` when the positional law's first window is not constant."""
    kind = kind_of(rt)
    if kind is None or kind.start_warning is None or not kind.start_warning(rt, sig):
        return
    warnings.warn(
        "the reference moves inside the first preview window: the positional law starts as if the "
        "whole window had just jumped from zero (a jump of u(0)); pass start='rest' to start from rest, "
        "or start='positional' to keep this start without the warning",
        PreviewStartWarning,
        stacklevel=3,
    )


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
    divergence_bound: float | Literal["auto"] = "auto",
    on_divergence: OnDivergence = "raise",
    fast: bool = True,
    kernel: Backend = "auto",
    start: Start | None = None,
) -> SimulationResult:
    """Simulate ``plant`` in closed loop with ``controller`` tracking ``reference``.

    The loop is the one of the :mod:`previewctl.simulation` docstring. The
    controller is :meth:`~previewctl.runtime.RuntimeController.reset` first;
    all initial conditions are zero unless given.

    Parameters
    ----------
    plant : DiscreteSystem, NonlinearPlant or LTI model
        May differ from the controller's design model (plant mismatch). A
        python-control ``StateSpace`` or ``TransferFunction`` or a
        scipy.signal ``lti``/``dlti`` is converted by
        :meth:`~previewctl.DiscreteSystem.from_control`: a discrete one as it
        is, a continuous one sampled with a zero-order hold at the
        controller's ``dt`` (exact for the held input;
        :func:`~previewctl.interop.as_plant`). The run is labelled with the
        channel names of the design model, else of the plant
        (:class:`SimulationResult`).
    controller : PreviewController or RuntimeController
        A design is wrapped in its kind's runtime (:func:`previewctl.kinds.runtime_of`).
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
    divergence_bound : "auto" or float
        A run diverges at the first ``k`` with ``max |x(k)| > bound`` or a
        non-finite value. ``"auto"`` (default): ``bound = 1e8 * S`` with ``S``
        the largest magnitude in ``x0``, the reference, the disturbance, the
        noises and the input and state disturbances (1 when all are zero), so
        the test does not depend on the units of the plant. A number is an
        absolute bound on ``|x|`` (``np.inf`` to check finiteness only).
        Besides, for a fixed preview design on a ``DiscreteSystem`` the
        closed loop's spectral radius is computed before the run
        (``res.closed_loop_radius``); above 1 the loop is reported unstable
        (``res.unstable``, ``res.reason``) even when the run is too short to
        blow up. Floating-point overflow and invalid-operation warnings are
        silenced during the run (also inside a NonlinearPlant's ``f``): what
        they signal is caught by these checks instead.
    on_divergence : {"raise", "flag"}
        Raise :class:`SimulationError` when the run diverges or the loop is
        unstable, or return the run (up to the divergence) with
        ``diverged``, ``diverged_at``, ``unstable`` and ``reason`` set.
    start : {"positional", "rest"}, optional
        How a fixed preview law starts. ``"positional"`` (the default): the
        positional law of eq (2) from zero initial conditions; when the
        reference (or a previewed disturbance) moves inside the first
        preview window, ``u(0)`` acts as if the whole window had just jumped
        from zero, and, unless ``start="positional"`` was asked for, a
        :class:`~previewctl.errors.PreviewStartWarning` says so. ``"rest"``:
        the plant at rest before ``k = 0`` (``u(-1) = 0``, ``x(-1) = 0``)
        reacting to what it sees from ``k = 0``: the velocity form of the
        error system summed from rest
        (:class:`~previewctl.runtime.IncrementalPreviewRuntime` with
        ``initial="zero"``), i.e. the positional ``u(k)`` less the constant
        ``sum_{i=1}^{h} K_d[i] r(i-1) (+ K_dist[i] d(i-1))``, as
        :func:`previewctl.walking.generate_walk` starts a walk. Only for a
        fixed design (a ``PreviewController`` or its ``PreviewRuntime``).
    fast : bool
        Let the runtime's kind pick a faster kernel of the same loop
        (:func:`~previewctl.simulation.kernels.fast_kernel`) when it has one:
        for a ``DiscreteSystem`` plant, the vectorized recursion of a fixed
        preview law (:mod:`previewctl.simulation.kernels.recursion`), the
        compiled loop of a direct adaptive law (APC, MRAC), and for a
        self-tuning controller the runtime's compiled redesign and prediction
        test (``SelfTuningRuntime.compile``), as ``kernel`` decides. They agree
        with the plain loop to round-off. ``False`` always runs the plain loop
        (with the runtime as given), whatever ``kernel`` says.
    kernel : {"auto", "numpy", "numba"}
        Whether compiled (numba) code may run, a function of the call and of
        numba's cache files (:mod:`previewctl.adaptive.kernels.tiering`): ``"numpy"`` never;
        ``"numba"`` the compiled route wherever the kind has one, whatever the
        run's length (an ``ImportError`` without numba; numba compiles it on
        first use or loads it from its on-disk cache); ``"auto"`` (default) the
        compiled route when numba is installed and the run is long enough to
        pay for a cold compilation: ``N (40 + 0.15 nz) us >= 10.3 s`` for an
        adaptive law with an ``nz``-entry regressor (the servo's APC at
        ``h = 7``: ``N >= 245 531``), or from ``1.5 s`` when numba's on-disk
        cache already holds the compiled loop (``N >= 35 757``);
        ``N 20 us >= 60 s`` for the self-tuning pieces. Never a function of
        what the process ran before.

    Returns
    -------
    SimulationResult

    Raises
    ------
    ValueError
        Bad shapes (naming the argument, expected and actual shape) or a
        controller that does not fit the plant.
    SimulationError
        The run diverged, or the loop is unstable (``closed_loop_radius > 1``),
        and ``on_divergence="raise"``.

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
    exo = Exogenous.of(locals())  # the exogenous keywords, one bundle
    plant = as_plant(plant, controller)
    dm = dims(plant)
    bound = check_bound(divergence_bound)
    _check_on_divergence(on_divergence)
    choice = check_kernel(kernel)
    chosen = start is not None
    law_start = check_option("start", "positional" if start is None else start, Start)
    rt = _started(runtime_of(controller), law_start)
    check_runtime(rt, dm)
    # the memory the run needs, before allocating it (docs/reliability.md)
    check_run("simulate", samples_of(steps, reference), n=dm.n, m=dm.m, p=dm.p, l=dm.l, horizon=rt.horizon,
              extra=dm.m * getattr(controller, "regressor_size", 0))
    sig = prepare(dm.sizes, rt.horizon, reference, exo)
    limit = resolve_bound(bound, sig)
    if not chosen:
        _warn_if_the_window_moves(rt, sig)
    rt.reset()
    run = fast_kernel(rt, plant, sig, choice) if fast else None
    with np.errstate(over="ignore", invalid="ignore"):
        trace = plain_loop(plant, rt, sig, limit) if run is None else run(limit)
    res = make_result(trace, sig, dm.dt, loop_radius(rt, plant), channel_names(plant, controller))
    if on_divergence == "raise":
        if trace.diverged_at is not None:
            raise divergence_error(trace, res, dm.dt)
        if res.unstable:
            raise instability_error(res)
    return res
