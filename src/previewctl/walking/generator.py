r"""Walking pattern generation by preview control of the ZMP (Kajita et al. 2003).

Both horizontal axes are the cart-table model of
:mod:`previewctl.walking.cart_table`, one preview servo (the integral form of
:func:`~previewctl.design_preview`, Katayama et al. 1985) is designed for it
and drives each axis along the ZMP reference of a footstep plan. The law is
Kajita's preview servo, written in the positional form and with the signs of
:class:`~previewctl.PreviewController` (Kajita's ``-G_I``, ``-G_x``, ``-G_p(i)``
are ``K_i``, ``K_x``, ``K_d[i]``):

.. math::

    u(k) = K_x x(k) + K_i \sum_{j=0}^{k} (p(j) - p_{ref}(j))
           + \sum_{i=1}^{h} K_d[i]\, p_{ref}(k+i),
    \qquad h = \operatorname{round}(T_{preview} / \Delta t),

minimising :math:`\sum_k Q e(k)^2 + R\, \Delta u(k)^2` with the ZMP error
:math:`e = p - p_{ref}` and the jerk increment :math:`\Delta u`. The defaults
are the paper's: :math:`Q = 1`, :math:`R = 10^{-6}`, 1.6 s of preview at
:math:`\Delta t` = 5 ms.

The closed loop runs through the simulation kernel layer
(:mod:`previewctl.simulation.kernels`) without a per-sample Python loop: the
reference is known in advance, so the preview feedforward of every sample is
one correlation of the reference with the gains
(:func:`~previewctl.simulation.kernels.linear.preview_sum`); the rest is the
linear recursion :math:`z(k+1) = A_{cl} z(k) + b(k)` with :math:`z = [x;
\sum_{j<k} e(j)]`, evaluated block by block for both axes at once
(:func:`~previewctl.simulation.kernels.recursion.chunked`). It agrees with
:func:`previewctl.simulate` to round-off.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np

from .._limits import check_memory, walk_bytes
from .._validation import FloatArray, readonly
from ..design import PreviewController, design_preview
from ..options import Method, Start, check_option, choices
from ..simulation.kernels.linear import preview_sum
from ..simulation.kernels.recursion import chunked
from ..system import DiscreteSystem
from .cart_table import GRAVITY, cart_table, check_height, check_sampling
from .footsteps import Footstep, FootstepPlan

__all__ = ["WalkResult", "closed_loop", "design_walk_controller", "generate_walk", "preview_horizon"]

STARTS: tuple[str, ...] = choices(Start)


# -- validation ---------------------------------------------------------------
def preview_horizon(preview: Any, dt: float) -> int:
    """The preview length in samples, ``h = round(preview / dt)``; ``preview >= 0`` in s.

    Parameters
    ----------
    preview : float
        The preview time in s, ``>= 0``.
    dt : float
        The sampling time in s.

    Returns
    -------
    int
        ``h``, rounded to the nearest sample.

    Raises
    ------
    ValueError
        ``preview`` negative, not finite or not a number.

    Examples
    --------
    >>> from previewctl.walking import preview_horizon
    >>> preview_horizon(1.6, 0.005), preview_horizon(3.0, 0.001)
    (320, 3000)
    """
    if isinstance(preview, bool):
        raise ValueError(f"preview must be a non-negative duration in s, got {preview!r}")
    try:
        p = float(preview)
    except (TypeError, ValueError):
        raise ValueError(f"preview must be a non-negative duration in s, got {preview!r}") from None
    if not math.isfinite(p) or p < 0.0:
        raise ValueError(f"preview must be a non-negative duration in s, got {preview!r}")
    steps = p / dt
    if not math.isfinite(steps):
        raise ValueError(f"preview / dt must be a finite number of samples, got {p:g} s / {dt:g} s")
    return round(steps)


def _as_plan(footsteps: Any) -> FootstepPlan:
    if isinstance(footsteps, FootstepPlan):
        return footsteps
    if isinstance(footsteps, Sequence) and all(isinstance(f, Footstep) for f in footsteps):
        return FootstepPlan(tuple(footsteps))
    raise ValueError(
        "footsteps must be a FootstepPlan or a sequence of Footstep, "
        f"got {type(footsteps).__name__}"
    )


def _check_controller(ctrl: Any, model: DiscreteSystem) -> PreviewController:
    """A reused design must be an integral-form servo for this very cart-table model."""
    if not isinstance(ctrl, PreviewController):
        raise ValueError(f"controller must be a PreviewController, got {type(ctrl).__name__}")
    if ctrl.form != "integral":
        raise ValueError(f"controller must be an integral-form design, got form={ctrl.form!r}")
    sysm = ctrl.system
    same = (
        sysm.A.shape == model.A.shape
        and math.isclose(sysm.dt, model.dt, rel_tol=1e-9)
        and all(np.allclose(getattr(sysm, k), getattr(model, k), rtol=1e-9, atol=0.0) for k in "ABC")
    )
    if not same:
        raise ValueError(
            f"controller was designed for another model (dt = {sysm.dt:g}, C = {sysm.C.ravel().tolist()}); "
            f"this walk's cart-table model has dt = {model.dt:g}, C = {model.C.ravel().tolist()}"
        )
    return ctrl


# -- the result ---------------------------------------------------------------
@dataclass(frozen=True, eq=False, repr=False)
class WalkResult:
    """A generated walk: trajectories of both axes (columns x, y) and how they were made.

    Attributes
    ----------
    t : ndarray, (N,)
        Sample times ``k dt`` from 0 to the end of the plan, in s.
    zmp_ref : ndarray, (N, 2)
        The ZMP reference of the plan, in m.
    zmp : ndarray, (N, 2)
        The ZMP of the simulated cart-table plant, ``c - (zc_true/g) c''``, in m.
    com, com_vel, com_acc : ndarray, (N, 2)
        CoM position (m), velocity (m/s) and acceleration (m/s^2).
    jerk : ndarray, (N, 2)
        The input ``u(k)``, the CoM jerk in m/s^3.
    margin : ndarray, (N,)
        Signed distance of the ZMP to the edge of the support polygon, in m:
        positive inside, negative outside
        (:func:`~previewctl.walking.support.signed_distance`).
    ref_margin : ndarray, (N,)
        The same for the reference.
    phase : ndarray of int, (N,)
        Index into ``plan.phases`` of each sample.
    plan : FootstepPlan
    controller : PreviewController
        The one design used for both axes.
    zc, zc_true, g, dt : float
        CoM height of the design and of the simulated plant (they differ in a
        mismatch run), gravity, sampling time.
    start : {"rest", "positional"}
        How the law was started (:func:`generate_walk`).
    """

    t: FloatArray
    zmp_ref: FloatArray
    zmp: FloatArray
    com: FloatArray
    com_vel: FloatArray
    com_acc: FloatArray
    jerk: FloatArray
    margin: FloatArray
    ref_margin: FloatArray
    phase: FloatArray
    plan: FootstepPlan
    controller: PreviewController
    zc: float
    zc_true: float
    g: float
    dt: float
    start: str

    @property
    def horizon(self) -> int:
        """Preview length ``h`` in samples."""
        return int(self.controller.horizon)

    @property
    def preview(self) -> float:
        """Preview length in s, ``h dt``."""
        return self.horizon * self.dt

    @property
    def tracking_error(self) -> FloatArray:
        """``|zmp - zmp_ref|`` (N,), the Euclidean ZMP error in m."""
        d = self.zmp - self.zmp_ref
        return np.hypot(d[:, 0], d[:, 1])

    @property
    def max_tracking_error(self) -> float:
        return float(self.tracking_error.max())

    @property
    def min_margin(self) -> float:
        """Smallest margin over the walk (negative: the ZMP left the support polygon)."""
        return float(self.margin.min())

    def __repr__(self) -> str:
        kind = "LQ" if self.controller.gamma is None else f"H-infinity gamma={self.controller.gamma:g}"
        return (
            f"WalkResult({len(self.plan.footsteps)} footsteps, {self.t[-1]:g} s at dt={self.dt:g}, {kind}, "
            f"h={self.horizon}, max ZMP error {self.max_tracking_error:.3g} m, "
            f"min margin {self.min_margin:.3g} m)"
        )


# -- design ---------------------------------------------------------------------
def design_walk_controller(
    *,
    zc: float,
    dt: float = 0.005,
    preview: float = 1.6,
    Q: float = 1.0,
    R: float = 1e-6,
    gamma: float | None = None,
    g: float = GRAVITY,
    method: Method = "structured",
) -> PreviewController:
    """The preview servo of the cart-table model (one design for both axes).

    ``design_preview(cart_table(zc=zc, dt=dt, g=g), Q=Q, R=R,
    horizon=round(preview / dt), gamma=gamma, form="integral", method=method)``.

    Parameters
    ----------
    zc : float
        CoM height in m.
    dt : float
        Sampling time in s.
    preview : float
        Preview length in s.
    Q, R : float
        Weights of the ZMP error and of the jerk increment.
    gamma : float, optional
        ``None``: LQ; a number: the H-infinity preview servo at that level
        (see :func:`~previewctl.minimal_gamma` for the smallest feasible one).
    g : float
        Gravity in m/s^2.
    method : {"structured", "augmented"}
        As in :func:`~previewctl.design_preview`.

    Returns
    -------
    PreviewController
        On the cart-table model of :func:`cart_table` (named ``c, c_dot,
        c_ddot``, ``jerk``, ``zmp``), ``horizon = round(preview / dt)``.

    Raises
    ------
    ValueError
        ``zc``, ``dt`` or ``g`` not positive, ``preview`` negative.
    DesignError
        The design does not exist (e.g. ``InfeasibleGammaError`` for a gamma
        below the minimal one).

    Examples
    --------
    >>> from previewctl.walking import design_walk_controller
    >>> ctrl = design_walk_controller(zc=0.814, dt=0.005, preview=1.6)
    >>> ctrl.horizon, ctrl.Kd.shape, bool(ctrl.spectral_radius < 1)
    (320, (321, 1, 1), True)
    """
    z, gv = check_height(zc, g)
    T = check_sampling(dt)
    h = preview_horizon(preview, T)
    model = cart_table(zc=z, dt=T, g=gv)
    return design_preview(model, Q=Q, R=R, horizon=h, gamma=gamma, form="integral", method=method)


# -- the closed loop ---------------------------------------------------------------
def closed_loop(
    plant: DiscreteSystem,
    ctrl: PreviewController,
    reference: FloatArray,
    *,
    start: Start = "rest",
) -> tuple[FloatArray, FloatArray]:
    """States (N, n, q) and inputs (N, q) of a SISO plant under ``ctrl``, per reference column.

    From ``x(0) = 0``, for the ``q`` columns of ``reference`` (N, q) at once:
    with ``s(k) = sum_{j<k} e(j)`` and ``e = C x - r``,

    .. math::

        u(k) = (K_x + K_i C) x(k) + K_i s(k) + f(k) - K_i r(k) - u_0, \\qquad
        f(k) = \\sum_{i=0}^{h} K_d[i]\\, r(k+i),

        x(k+1) = A x(k) + B u(k), \\qquad s(k+1) = s(k) + C x(k) - r(k).

    ``start="positional"``: ``u_0 = 0``, the positional law of eq (2), as
    :func:`previewctl.simulate` runs it. ``start="rest"``: ``u_0 = \\sum_{i=1}^{h}
    K_d[i] r(i-1)``, which makes ``u`` the sum from rest (``u(-1) = 0``) of the
    increments ``du(k) = K_i e(k) + K_x dx(k) + \\sum_i K_d[i] dr(k+i)`` of the
    error system (Katayama et al. 1985), ``dr(i) = r(i) - r(i-1)`` inside the first
    window: the optimal response of a robot standing still when the plan is
    revealed at ``k = 0``. The positional form instead acts as if the whole
    window ``r(1..h)`` had just jumped from zero, a jolt at ``k = 0`` when the
    reference moves within the first preview window.

    Parameters
    ----------
    plant : DiscreteSystem
        A SISO plant (the cart-table of one axis).
    ctrl : PreviewController
        An integral-form design for ``plant``.
    reference : ndarray, (N, q)
        ``q`` references (the x and y ZMP references), run at once.
    start : {"rest", "positional"}
        How the law starts (above).

    Returns
    -------
    (ndarray (N, n, q), ndarray (N, q))
        The states ``x(k)`` and the inputs ``u(k)`` of every column.

    Raises
    ------
    ValueError
        A plain-form controller (it needs the integral form's ``Ki``).

    Examples
    --------
    >>> import numpy as np
    >>> from previewctl import walking
    >>> cart = walking.cart_table(zc=0.814, dt=0.005)
    >>> ctrl = walking.design_walk_controller(zc=0.814)
    >>> zmp = np.r_[np.zeros(100), 0.1 * np.ones(900)][:, None]  # one axis, a 0.1 m shift
    >>> X, U = walking.closed_loop(cart, ctrl, zmp)
    >>> X.shape, U.shape, bool(abs(X[-1, 0, 0] - 0.1) < 1e-3)
    ((1000, 3, 1), (1000, 1), True)
    """
    A, B, C = plant.A, plant.B, plant.C
    Kx, Ki = ctrl.Kx, ctrl.Ki
    if Ki is None:  # pragma: no cover - the walking designs are integral-form
        raise ValueError("closed_loop needs an integral-form controller")
    n, h = plant.n, ctrl.horizon
    r = np.asarray(reference, dtype=float)
    N, q = r.shape
    # v(k) = f(k) - Ki r(k): the part of u(k) known in advance (the reference held after its end)
    padded = np.vstack([r, np.repeat(r[-1:], h, axis=0)])
    f = np.column_stack([preview_sum(ctrl.Kd, padded[:, j : j + 1], N, "auto")[:, 0] for j in range(q)])
    v = f - r * Ki[0, 0]
    if start == "rest" and h:
        # u(k) = u(-1) + sum_{j<=k} du(j) with u(-1) = 0 is the positional law
        # less its start offset sum_{i=1..h} Kd[i] r(i-1)
        first = r[np.minimum(np.arange(h), N - 1)]
        v = v - ctrl.Kd[1:, 0, 0] @ first
    Ku = np.hstack([Kx + Ki @ C, Ki])  # (1, n+1): u = Ku z + v
    Az = np.block([[A, np.zeros((n, 1))], [C, np.eye(1)]])
    Bz = np.vstack([B, np.zeros((1, 1))])
    # z(k+1) = A_cl z(k) + b(k), b(k) = Bz v(k) + [0; -r(k)], per axis (q, N, n+1)
    b = v.T[:, :, None] * Bz[:, 0][None, None, :]
    b[:, :, n] -= r.T
    Z = chunked(Az + Bz @ Ku, b, np.zeros((q, n + 1)))
    U = Z @ Ku[0] + v.T  # (q, N)
    return Z[:, :, :n].transpose(1, 2, 0), U.T


# -- the generator ------------------------------------------------------------------
def generate_walk(
    footsteps: FootstepPlan | Sequence[Footstep],
    *,
    zc: float,
    dt: float = 0.005,
    preview: float = 1.6,
    Q: float = 1.0,
    R: float = 1e-6,
    gamma: float | None = None,
    g: float = GRAVITY,
    zc_true: float | None = None,
    controller: PreviewController | None = None,
    start: Start = "rest",
) -> WalkResult:
    """Generate the CoM trajectory of a walk by preview control of the ZMP.

    Parameters
    ----------
    footsteps : FootstepPlan or sequence of Footstep
        The plan; a bare sequence of footsteps gets the default timing,
        footprint and transfer of :class:`~previewctl.walking.FootstepPlan`.
    zc : float
        CoM height of the design model, in m.
    dt : float
        Sampling time in s (Kajita 2003: 5 ms).
    preview : float
        Preview length in s (Kajita 2003: 1.6 s); ``h = round(preview / dt)``.
    Q, R : float
        Weights of the ZMP error and of the jerk increment (Kajita 2003: 1 and 1e-6).
    gamma : float, optional
        H-infinity level for the robust preview servo; ``None`` for LQ.
    g : float
        Gravity in m/s^2.
    zc_true : float, optional
        CoM height of the simulated plant (default ``zc``): a different value
        simulates a robot whose CoM is not where the design assumed.
    controller : PreviewController, optional
        Reuse a design of :func:`design_walk_controller` for this ``zc``,
        ``dt`` and ``g`` (``preview``, ``Q``, ``R``, ``gamma`` are then the
        controller's); saves the design time when generating many walks.
    start : {"rest", "positional"}
        How the law starts at ``k = 0`` (:func:`closed_loop`): ``"rest"`` (the
        robot stands still, ``u(-1) = 0``, and reacts optimally to the plan it
        sees from ``k = 0``) or ``"positional"`` (the positional law of the
        API from zero initial conditions, as :func:`previewctl.simulate` runs
        it). They differ only when the reference moves within the first
        preview window, i.e. when ``timing.initial < preview``.

    Returns
    -------
    WalkResult
        Sampled from ``t = 0`` to the end of the plan. The robot starts at rest
        with its CoM above the reference's first point.

    Raises
    ------
    ValueError
        A bad plan, parameter or reused controller (the message names it).
    DesignError
        The preview design does not exist for these parameters.

    Examples
    --------
    >>> from previewctl import walking
    >>> walk = walking.generate_walk(walking.straight_walk(6), zc=0.814)
    >>> walk.com.shape == walk.zmp.shape == (len(walk.t), 2), walk.min_margin > 0
    (True, True)
    >>> bool(abs(walk.com[-1] - walk.plan.final_midpoint).max() < 1e-3)
    True
    """
    plan = _as_plan(footsteps)
    check_option("start", start, Start)
    z, gv = check_height(zc, g)
    z_true = z if zc_true is None else check_height(zc_true, gv, name="zc_true")[0]
    T = check_sampling(dt)
    model = cart_table(zc=z, dt=T, g=gv)
    if controller is None:
        ctrl = design_walk_controller(zc=z, dt=T, preview=preview, Q=Q, R=R, gamma=gamma, g=gv)
    else:
        ctrl = _check_controller(controller, model)
    plant = model if z_true == z else cart_table(zc=z_true, dt=T, g=gv)

    N = math.floor(plan.duration / T + 1e-9) + 1
    check_memory(f"generate_walk: {N} samples ({plan.duration:g} s at dt = {T:g} s)", walk_bytes(N),
                 advice="plan fewer steps, or walk the plan in pieces")
    t = np.arange(N) * T
    ref = plan.zmp_reference(t)
    # the cart-table is invariant to translation: run from rest at the origin
    origin = ref[0].copy()
    X, U = closed_loop(plant, ctrl, ref - origin, start=start)
    return WalkResult(
        **trajectory_fields(plan, plant, t, ref, origin, X, U),
        controller=ctrl,
        zc=z,
        zc_true=z_true,
        g=gv,
        dt=T,
        start=start,
    )


def trajectory_fields(
    plan: FootstepPlan,
    plant: DiscreteSystem,
    t: FloatArray,
    ref: FloatArray,
    origin: FloatArray,
    X: FloatArray,
    U: FloatArray,
) -> dict[str, Any]:
    """The trajectory fields of a :class:`WalkResult` from the closed loop's states and jerks.

    ``X`` (N, 3, 2) and ``U`` (N, 2) are relative to ``origin`` (the walk runs from rest at
    the first reference point); ZMP and CoM are returned in the plan's frame.
    """
    N = t.shape[0]
    com = X[:, 0, :] + origin
    zmp = np.einsum("j,kjq->kq", plant.C[0], X) + origin
    margins = plan.margin(np.vstack([zmp, ref]), np.concatenate([t, t]))
    return {
        "t": readonly(t),
        "zmp_ref": readonly(ref),
        "zmp": readonly(zmp),
        "com": readonly(com),
        "com_vel": readonly(X[:, 1, :]),
        "com_acc": readonly(X[:, 2, :]),
        "jerk": readonly(U),
        "margin": readonly(margins[:N]),
        "ref_margin": readonly(margins[N:]),
        "phase": readonly(plan.phase_index(t), dtype=None),
        "plan": plan,
    }
