"""Many linear plants (or designs) under fixed preview designs or adaptive laws, simulated at once.

:func:`simulate_batch` runs the loop of :func:`~previewctl.simulation.simulate`
for every member of a :class:`PlantBatch` (e.g. a Monte Carlo sample of
mismatched plants) with one design for all or one design per member: a
fixed preview law (the linear recursion of :mod:`.kernels.batch`) or a kind
that brings its own batch kernel (``Kind.batch_kernel``: APC and MRAC,
:mod:`previewctl.adaptive.kernels.batch`). The
result has a leading member axis; a member that diverges is flagged and its
rows from that sample on are NaN, the others are unaffected.

Examples
--------
>>> import numpy as np
>>> import previewctl as pc
>>> from previewctl.simulation import PlantBatch, simulate_batch
>>> ctrl = pc.design_preview(pc.models.servomechanism(), Q=20, R=1, horizon=7)
>>> plants = PlantBatch.from_systems([pc.models.servomechanism(stiffness=k) for k in (1.0, 1.25, 1.5)])
>>> res = simulate_batch(plants, ctrl, np.ones(200))
>>> res.y.shape, res.diverged.tolist()
((3, 200, 1), [False, False, False])
"""

from __future__ import annotations

import functools
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from typing import Any, Literal

import numpy as np

from .._limits import check_run, samples_of
from .._validation import FloatArray, readonly
from ..kinds import kind_of, runtime_of
from .engine import check_runtime
from .kernels import batch as batch_loop
from .kernels import check_kernel, numba_installed
from .kernels.batch import time_major
from .kernels.linear import (
    Exo,
    LinearLaw,
    Mats,
    closed_loop_radius,
    first_bad,
    fold,
    preview_sum_batch,
    simulate_linear,
)
from .plants import Dims, PlantBatch
from .result import RADIUS_TOL, SimulationResult, channel_label, channel_names, named, radius_reason
from .signals import BatchSignals, Exogenous, check_bound, prepare_batch, resolve_bound, saturated

__all__ = ["BatchResult", "simulate_batch"]

#: up to this many members, each runs the block recursion of one run (fewer
#: Python steps); above, one time loop advances all members together. Measured
#: on the servo, N = 1000: 3.3 ms against 4.8 ms at 8 members, 6.7 against 4.9 at 16
PER_MEMBER_MAX = 8

#: from this many member-steps (members x samples) ``kernel="auto"`` runs the unsaturated loop of a
#: batch compiled (:mod:`.kernels._batch_compiled`), when numba is installed: there the compiled
#: step saves about half of a batch (1000 servos x 1000 samples: 13 against 29 ms). A process's
#: first compiled batch pays numba's import and the cache's load (0.34 s of CPU; 1.1 s to compile
#: with a cold cache; docs/benchmarks.md), which a process running a few dozen such batches (a
#: study, a campaign's worker) repays and a single batch does not (``kernel="numpy"`` keeps the
#: numpy step); the smaller batches (the test suite's, a campaign's small tasks) never import numba
COMPILED_FROM = 500_000


@dataclass(frozen=True, eq=False)
class BatchResult:
    """The runs of a batch, one leading row per member ``i = 0, ..., size-1``.

    Attributes
    ----------
    t : ndarray, (N,)
    x, y, u, r, e, y_measured, d : ndarray, (size, N, .)
        As in :class:`~previewctl.simulation.SimulationResult`, per member.
        The rows of a diverged member from ``diverged_at[i]`` on are NaN in
        ``x, y, u, e, y_measured``.
    dt : float
    diverged : ndarray of bool, (size,)
    diverged_at : ndarray of int, (size,)
        The first bad sample of each member, ``-1`` for a member that did not
        diverge (the same test as :func:`~previewctl.simulation.simulate`).
    reasons : tuple of str
        Why each member diverged or is unstable (``""`` if neither).
    closed_loop_radius : ndarray, (size,)
        Spectral radius of each member's closed loop (plant under its design),
        known before the run.
    unstable : ndarray of bool, (size,)
        ``diverged`` or ``closed_loop_radius > 1``: a member whose run was too
        short to blow up is still unstable.

    run_reasons : tuple of str
        Why each member diverged (``""`` if it did not), from the run alone.
    names : dict
        The channel names and units of the members (``state_names``,
        ``input_names``, ``output_names``, ``units``: the design model's, as
        :func:`~previewctl.simulate` names its runs); :meth:`member` carries
        them.
    loop : (Mats, Kx, Ki) or callable
        The members' plants and gains, for the closed-loop radius (a fixed
        linear law), or the function that computes it (a kind's batch kernel:
        ``Kind.batch_kernel``).

    ``closed_loop_radius``, ``unstable`` and ``reasons`` are computed when
    first asked for (one eigenvalue problem per member, about a tenth of a
    servo batch's time), then kept.
    """

    t: FloatArray
    x: FloatArray
    y: FloatArray
    u: FloatArray
    r: FloatArray
    e: FloatArray
    y_measured: FloatArray
    d: FloatArray
    dt: float
    diverged: FloatArray
    diverged_at: FloatArray
    run_reasons: tuple[str, ...]
    loop: tuple[Mats, FloatArray, FloatArray | None] | Callable[[], FloatArray] = field(repr=False)
    names: dict[str, Any] = field(default_factory=dict, repr=False)

    @functools.cached_property
    def closed_loop_radius(self) -> FloatArray:
        if callable(self.loop):  # a kind's batch kernel: NaN where the loop is not a fixed linear one
            return readonly(np.asarray(self.loop(), dtype=float))
        mats, Kx, Ki = self.loop
        return readonly(closed_loop_radius(mats, Kx, Ki, self.size))

    @functools.cached_property
    def unstable(self) -> FloatArray:
        return readonly(np.asarray(self.diverged, dtype=bool) | (self.closed_loop_radius > 1.0 + RADIUS_TOL),
                        dtype=bool)

    @functools.cached_property
    def reasons(self) -> tuple[str, ...]:
        growing = self.closed_loop_radius > 1.0 + RADIUS_TOL
        return tuple(why or (radius_reason(float(rho)) if grow else "") for why, rho, grow in zip(
            self.run_reasons, self.closed_loop_radius, growing, strict=True))

    @property
    def size(self) -> int:
        """Number of members."""
        return int(self.x.shape[0])

    @property
    def steps(self) -> int:
        """Number of samples ``N``."""
        return int(self.t.shape[0])

    def member(self, i: int) -> SimulationResult:
        """Member ``i`` as a :class:`~previewctl.simulation.SimulationResult`.

        Like ``simulate(..., on_divergence="flag")``: a diverged member holds
        the rows ``0..diverged_at[i]-1``.
        """
        if not -self.size <= i < self.size:
            raise IndexError(f"member {i} out of range for a batch of {self.size}")
        at = int(self.diverged_at[i])
        k = self.steps if at < 0 else at
        keys = ("x", "y", "u", "r", "e", "y_measured", "d")
        rows = {key: readonly(getattr(self, key)[i, :k]) for key in keys}
        return named(SimulationResult(
            t=readonly(self.t[:k]),
            dt=self.dt,
            extra={},
            diverged=at >= 0,
            diverged_at=None if at < 0 else at,
            closed_loop_radius=float(self.closed_loop_radius[i]),
            unstable=bool(self.unstable[i]),
            reason=self.reasons[i],
            **rows,
        ), self.names)

    def label(self, key: str, channel: int) -> str | None:
        """The axis label of a channel (``"theta_L [rad]"``), or ``None``: :meth:`SimulationResult.label`."""
        return channel_label(self.names, key, channel)


def _batched(c: Any) -> bool:
    """A design whose kind's laws the batch kernels run many at once (``Kind.batch``)."""
    kind = kind_of(c)
    return kind is not None and kind.batch and not hasattr(c, "step")


def _designs(controller: Any, batch: PlantBatch) -> tuple[list[Any], Any]:
    """One design for all members or one per member, each fitting the plants, and their kind."""
    if _batched(controller):
        ctrls = [controller]
    elif isinstance(controller, Sequence) and controller:
        ctrls = list(controller)
    else:
        ctrls = []
    if not ctrls or not all(_batched(c) for c in ctrls):
        raise TypeError(
            "simulate_batch needs designs of a kind it batches (a PreviewController, an APC or MRAC "
            "AdaptiveController, a SelfTuningController) or a sequence of them, one per member; got "
            f"{type(controller).__name__} (loop over simulate for runtimes and the other kinds)"
        )
    if len(ctrls) not in (1, batch.size):
        raise ValueError(f"give one design or one per member ({batch.size}), got {len(ctrls)}")
    kinds = [kind_of(c) for c in ctrls]
    kind = kinds[0]
    assert kind is not None  # _batched: every design is of a registered kind
    others = [i for i, k in enumerate(kinds) if k is not kind]
    if others:
        other = kinds[others[0]]
        raise ValueError(f"design {others[0]} is of kind {other.name if other else None!r}, design 0 of "
                         f"{kind.name!r}: one kind per batch")
    dm = Dims(batch.n, batch.m, batch.p, batch.l, batch.dt)
    if kind.batch_kernel is not None:
        horizons = {c.horizon for c in ctrls}
        if len(horizons) > 1:
            raise ValueError(f"the designs of one batch need one horizon, got {sorted(horizons)}")
        for c in {id(c): c for c in ctrls}.values():  # sizes and dt, once per distinct design
            check_runtime(runtime_of(c), dm)
        return ctrls, kind
    first = ctrls[0]
    for i, c in enumerate(ctrls):
        shape = (c.horizon, c.Ki is None, c.Kdist is None)
        if shape != (first.horizon, first.Ki is None, first.Kdist is None):
            raise ValueError(
                f"design {i} differs from design 0 in horizon, form or disturbance preview: "
                f"(horizon, plain, no d preview) = {shape} against "
                f"{(first.horizon, first.Ki is None, first.Kdist is None)}"
            )
        check_runtime(runtime_of(c), dm)
    return ctrls, kind


def _gains(ctrls: list[LinearLaw]) -> tuple[FloatArray, FloatArray | None]:
    kis = [c.Ki for c in ctrls if c.Ki is not None]
    return np.stack([c.Kx for c in ctrls]), (np.stack(kis) if kis else None)


def _together(
    batch: PlantBatch, ctrls: list[LinearLaw], sig: BatchSignals, compiled: bool
) -> tuple[list[FloatArray], FloatArray | None]:
    """All members in one time loop: time-major rows ``(N, ., size)`` of x, u, y, y_m, and the
    loop's energy per member when it summed it (:attr:`~.kernels.batch.Rows.energy`)."""
    N = sig.steps
    mats = Mats(batch.A, batch.B, batch.C, batch.D, batch.E)
    exo = Exo(sig.x0, sig.r, sig.d, sig.noise_y, sig.noise_x, sig.w_u, sig.w_x)
    ff = preview_sum_batch(np.stack([c.Kd for c in ctrls]), sig.r_pad, N)
    kdist = [c.Kdist for c in ctrls if c.Kdist is not None]
    if kdist and sig.d_pad is not None:
        ff = ff + preview_sum_batch(np.stack(kdist), sig.d_pad, N)
    Kx, Ki = _gains(ctrls)
    loop = fold(mats, Kx, Ki, ff, exo, batch.size)
    rows = batch_loop.run(loop, mats, exo, sig.u_lo, sig.u_hi, saturated(sig.u_lo, sig.u_hi), compiled)
    return [rows.x, rows.u, rows.y, rows.y_measured], rows.energy


def member_by_member(
    batch: Any, sig: Any, run: Callable[[int, Any, Any], Any]
) -> tuple[list[FloatArray], FloatArray, list[str]]:
    """Each member of ``batch`` by ``run(i, system_i, signals_i)`` (a trace with ``x, u, y,
    y_measured, diverged_at, reason``): time-major rows ``(N, ., size)`` (NaN after a
    divergence), the first bad sample of each member (-1: none) and why. The one-by-one route of
    the batch kernels (here and :mod:`previewctl.adaptive.kernels.batch_self_tuning`)."""
    sizes = (batch.n, batch.m, batch.p, batch.l)
    out = [np.full((sig.steps, c, batch.size), np.nan) for c in (batch.n, batch.m, batch.p, batch.p)]
    first, reasons = np.full(batch.size, -1), [""] * batch.size
    for i in range(batch.size):
        tr = run(i, batch.system(i), sig.member(i, sizes))
        k = tr.x.shape[0]
        for a, rows in zip(out, (tr.x, tr.u, tr.y, tr.y_measured), strict=True):
            a[:k, :, i] = rows
        if tr.diverged_at is not None:
            first[i], reasons[i] = tr.diverged_at, tr.reason
    return out, first, reasons


def _one_by_one(
    batch: PlantBatch, ctrls: list[LinearLaw], sig: BatchSignals, bound: float
) -> tuple[list[FloatArray], FloatArray, list[str]]:
    """Each member by the single-run vectorized path (:func:`member_by_member`)."""
    def run(i: int, plant: Any, member: Any) -> Any:
        return simulate_linear(plant, ctrls[i if len(ctrls) > 1 else 0], member, bound)

    return member_by_member(batch, sig, run)


def _divergence(
    X: FloatArray, U: FloatArray, Y: FloatArray, bound: float, energy: FloatArray | None = None
) -> tuple[FloatArray, list[str]]:
    """:func:`~.linear.first_bad` on time-major rows, searched only in the members that may be bad.

    ``energy``: the loop's own sum of squares per member (x, u, C x and its inputs, an upper bound
    of ``sum_k |x(k)|^2``; finite only when u and y are), in place of a pass over the rows.
    """
    size = X.shape[2]
    # sum_k |x(k)|^2 <= bound^2 bounds every entry (one pass over X); NaN, inf and a sum that
    # overflows, like a member close to the bound, only send it to the exact search below
    if energy is not None:
        # y = C x + D (u + w_u) (+ noise, checked finite): finite when x and u are
        ok = np.isfinite(energy) & (energy <= bound * bound)
    else:
        sq = np.einsum("nib,nib->ib", X, X).sum(axis=0)
        ok = np.isfinite(sq) & (sq <= bound * bound)
        ok &= np.isfinite(U.sum(axis=(0, 1))) & np.isfinite(Y.sum(axis=(0, 1)))
    first, reasons = np.full(size, -1), [""] * size
    suspects = np.flatnonzero(~ok)
    if suspects.size:
        sub = [a[:, :, suspects].transpose(2, 0, 1) for a in (X, U, Y)]
        f, why = first_bad(sub[0], sub[1], sub[2], bound)
        first[suspects] = f
        for j, i in enumerate(suspects):
            reasons[i] = why[j]
    return first, reasons


def _member_major(a: FloatArray) -> FloatArray:
    """A read-only ``(size, N, .)`` view of time-major rows."""
    view = a.transpose(2, 0, 1)
    view.setflags(write=False)
    return view


def simulate_batch(
    plants: PlantBatch | Sequence[Any],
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
    kernel: Any = "auto",  # a Backend, checked by check_kernel (Any: callers pass signals as **arrays)
) -> BatchResult:
    """Simulate every member of a batch of linear plants under fixed preview designs or adaptive laws.

    Member ``i`` runs the loop of :func:`~previewctl.simulation.simulate`
    (the same results, up to round-off, as
    ``simulate(plants.system(i), design_i, reference_i, ...)``), all members
    at once: the time loop is outside and each step advances every member
    with one elementwise product (see :mod:`previewctl.simulation.kernels.recursion`);
    under APC or MRAC each member adapts its own gains
    (:mod:`previewctl.adaptive.kernels.batch`; the recorded gains
    of a single run are not kept); under a self-tuning controller each
    member estimates its plant and redesigns by its own checks
    (:mod:`previewctl.adaptive.kernels.batch_self_tuning`: the learning and
    the law in lockstep, the checks member by member; the records are not kept).

    Parameters
    ----------
    plants : PlantBatch or sequence of DiscreteSystem
        The plants (e.g. a Monte Carlo sample of mismatched models); a
        sequence is stacked with :meth:`PlantBatch.from_systems`.
    controller : design or sequence of designs
        A :class:`~previewctl.PreviewController`, an APC / MRAC
        :class:`~previewctl.AdaptiveController` or a self-tuning controller
        (a kind with ``batch=True``),
        one for all members, or one per member of one kind (the same
        horizon, form and disturbance preview; for the adaptive laws also
        the same error model, law and adapted gains: e.g. a sweep over
        ``Gamma`` or the weights).
    reference : array_like, (N,), (N, p) or (size, N, p)
        Shared by all members, or one per member (3-D). Held past its end.
    steps, x0, disturbance, noise, state_noise, input_disturbance, state_disturbance, u_min, u_max
        As in :func:`~previewctl.simulation.simulate`; every signal may also
        be given per member with a leading axis of length ``size``
        (``(size, N, c)`` for series, ``(size, n)`` for ``x0``). A
        :class:`NoiseSpec` draws ``(size, N, c)`` samples from its seed.
    divergence_bound : "auto" or float
        As in ``simulate`` (``"auto"``: relative to the largest signal of the
        whole batch); a member that diverges is flagged (``diverged[i]``,
        ``diverged_at[i]``) and does not stop the others. Each member's
        closed-loop spectral radius is reported (``closed_loop_radius``,
        ``unstable``).
    kernel : {"auto", "numpy", "numba"}
        The route of a fixed law's unsaturated batch: ``"numpy"`` the numpy steps (member by
        member up to ``PER_MEMBER_MAX`` members, one time loop above), ``"numba"`` the one time
        loop with its compiled step (:mod:`.kernels._batch_compiled`) at any size (an
        ``ImportError`` without numba), ``"auto"`` that compiled step from ``COMPILED_FROM``
        member-steps (``size x N``) when numba is installed, else the numpy steps. A saturated
        batch and the adaptive and self-tuning laws run in numpy whatever it says. The routes
        agree to round-off; a process's first compiled batch pays numba's import (0.3 s) and,
        with a cold cache, its compilation (1 s).

    Returns
    -------
    BatchResult

    Raises
    ------
    ValueError
        Bad shapes (naming the argument, expected and actual shape) or a
        design that does not fit the plants.
    TypeError
        A controller of a kind that is not batched, or a runtime (loop over
        ``simulate``).

    Examples
    --------
    >>> import numpy as np
    >>> import previewctl as pc
    >>> from previewctl.simulation import simulate_batch
    >>> ctrl = pc.design_preview(pc.models.servomechanism(), Q=20, R=1, horizon=7)
    >>> plants = [pc.models.servomechanism(inertia_load=j) for j in (0.5, 1.0, 2.0)]
    >>> res = simulate_batch(plants, ctrl, np.ones(300))
    >>> res.y.shape, res.unstable.tolist()  # the nominal design does not hold half or twice the load
    ((3, 300, 1), [True, False, True])
    >>> apc = pc.design_apc(pc.models.servomechanism(), Q=20, R=1, horizon=7, Gamma=0.01)
    >>> res = simulate_batch(plants, apc, np.ones(300))  # each member adapts its own gains
    >>> one = pc.simulate(plants[1], apc, np.ones(300))
    >>> bool(np.abs(res.u[1] - one.u).max() < 1e-9)
    True
    """
    exo = Exogenous.of(locals())  # the exogenous keywords, one bundle
    choice = check_kernel(kernel)
    batch = plants if isinstance(plants, PlantBatch) else PlantBatch.from_systems(plants)
    ctrls, kind = _designs(controller, batch)
    bound = check_bound(divergence_bound)
    size = batch.size
    check_run("simulate_batch", samples_of(steps, reference), n=batch.n, m=batch.m, p=batch.p, l=batch.l,
              horizon=ctrls[0].horizon, members=size)  # before allocating (docs/reliability.md)
    sig = prepare_batch(size, (batch.n, batch.m, batch.p, batch.l), ctrls[0].horizon, reference, exo)
    bound = resolve_bound(bound, sig)
    N = sig.steps
    loop: Any
    with np.errstate(over="ignore", invalid="ignore", divide="ignore"):
        if kind.batch_kernel is not None:  # the kind's own kernel (the adaptive laws)
            run = kind.batch_kernel(ctrls, batch, sig, bound)
            X, U, Y, YM = run.rows.x, run.rows.u, run.rows.y, run.rows.y_measured
            first, reasons = np.asarray(run.first), list(run.reasons)
            loop = run.radius if run.radius is not None else (lambda: np.full(size, np.nan))
        elif size <= PER_MEMBER_MAX and choice != "numba":
            (X, U, Y, YM), first, reasons = _one_by_one(batch, ctrls, sig, bound)
        else:
            compiled = choice == "numba" or (
                choice == "auto" and size * N >= COMPILED_FROM and numba_installed())
            (X, U, Y, YM), energy = _together(batch, ctrls, sig, compiled)
            first, reasons = _divergence(X, U, Y, bound, energy)
        if kind.batch_kernel is None:
            loop = (Mats(batch.A, batch.B, batch.C, batch.D, batch.E), *_gains(ctrls))
        for i in np.flatnonzero(first >= 0):
            for a in (X, U, Y, YM):
                a[first[i] :, :, i] = np.nan
        r = np.broadcast_to(time_major(sig.r), (N, batch.p, size))
        E = Y - r
    d = np.zeros((size, N, batch.l)) if sig.d is None else np.broadcast_to(sig.d, (size, N, batch.l))
    return BatchResult(
        t=readonly(np.arange(N) * batch.dt),
        x=_member_major(X),
        y=_member_major(Y),
        u=_member_major(U),
        r=_member_major(r),
        e=_member_major(E),
        y_measured=_member_major(YM),
        d=readonly(d),
        dt=batch.dt,
        diverged=readonly(first >= 0, dtype=bool),
        diverged_at=readonly(first, dtype=int),
        run_reasons=tuple(reasons),
        loop=loop,
        names=channel_names(ctrls[0].system, ctrls[0]),
    )
