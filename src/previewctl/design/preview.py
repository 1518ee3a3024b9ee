"""LQ and H-infinity preview design: :func:`design_preview`, :func:`minimal_gamma`.

Besides the public two, the fast redesign path is this package's interface for a controller
that redesigns as it runs (:mod:`previewctl.adaptive.self_tuning`): :func:`rebuild_problem`,
:func:`core_matrices`, :func:`fast_design` and :func:`compiled_gains`. They skip the public
input checks (their inputs come from a validated problem), so they are not in ``__all__``.
"""

from __future__ import annotations

import dataclasses
import math
from typing import Any

import numpy as np

from .._docs import accepts_models
from .._limits import (
    REDUCE_ADVICE,
    augmented_design_bytes,
    check_memory,
    check_order,
    order_limit,
    structured_design_bytes,
)
from .._validation import GAMMA_MAX, FloatArray, check_gamma, check_horizon
from ..errors import DesignError, InfeasibleGammaError, ShapeError
from ..interop import as_system
from ..options import Form, Method, check_option
from ..system import DiscreteSystem
from .assumptions import AssumptionCheck, AssumptionReport, assumptions_of
from .augmentation import PreviewProblem, build_problem, weight_scales
from .augmented_riccati import augmented_design
from .controller import PreviewController, named_gains
from .riccati import WARM_TOL
from .solution import GainSolution, Infeasible
from .structured import structured_hinf, structured_lq
from .threads import small_blas

__all__ = ["design_preview", "minimal_gamma"]


#: the structured route falls back to the augmented solve, when its core
#: Riccati equation cannot be solved, up to this augmented order
FALLBACK_MAX_ORDER = 1200


def _problem(
    system: Any, Q: Any, R: Any, horizon: Any, form: Form, Qx: Any, preview_disturbance: bool
) -> PreviewProblem:
    sysm = as_system(system)
    h = check_horizon(horizon)
    prob = build_problem(
        sysm, Q=Q, R=R, horizon=h, form=form, Qx=Qx, preview_disturbance=preview_disturbance
    )
    return prob


# -- scale invariance: a common factor of the weights is divided out before the solves -------------
def _normalized(prob: PreviewProblem) -> tuple[PreviewProblem, float]:
    """``prob`` with ``Q, R, Qx`` divided by ``c = unit**2``, a power of 4 near ``R``'s scale, and ``unit``.

    The weighted output's matrices ``Cz, Dz, Hs`` (which hold ``Q^(1/2)`` and ``R^(1/2)``) are
    divided by ``unit``.

    A common factor ``c`` of the weights leaves the gains unchanged and scales ``P`` (and ``W``) by
    ``c`` and the H-infinity level by ``sqrt(c)``: the cost of eq (7) weighs ``z`` by ``Q^(1/2)``
    and ``R^(1/2)``, so ``J(cQ, cR) < gamma^2 ||w||^2`` is ``J(Q, R) < (gamma / sqrt(c))^2 ||w||^2``.
    The solvers' tolerances are relative to a unit scale, and weights such as ``Q = 2e-19,
    R = 1e-20`` (or ``1e300``) made them fail; dividing by a power of 4 is exact in floating point
    and so is the square root, so a problem already at unit scale is solved unchanged.
    """
    r = float(np.max(np.abs(prob.R))) if prob.R.size else 1.0
    if not math.isfinite(r) or r <= 0.0:
        return prob, 1.0
    # |k| <= 511: 2**(2k) stays a finite double (R = 1e308 has log2 near 1023.2)
    k = max(-511, min(511, round(math.log2(r) / 2.0)))
    if k == 0:
        return prob, 1.0
    c, unit = math.ldexp(1.0, 2 * k), math.ldexp(1.0, k)
    # the weighted output z = Cz X + Dz v + Hs s carries the square roots of the weights
    return dataclasses.replace(prob, Q=prob.Q / c, R=prob.R / c, Qx=prob.Qx / c, Cz=prob.Cz / unit,
                               Dz=prob.Dz / unit, Hs=prob.Hs / unit), unit


def _unscaled(sol: GainSolution, c: float) -> GainSolution:
    """The solution at ``c`` times the weights ``sol`` was solved with: ``P`` and ``W`` times ``c``."""
    if c == 1.0:
        return sol

    def times(M: Any) -> Any:
        return None if M is None else M * c

    return dataclasses.replace(sol, P_core=sol.P_core * c, P_cross=sol.P_cross * c, W=times(sol.W),
                               P_full=times(sol.P_full), game_X=times(sol.game_X))


def _solve(prob: PreviewProblem, gamma: float | None, method: Method) -> GainSolution:
    """The gains of ``prob`` at ``gamma`` (None: LQ), solved at unit weights (:func:`_normalized`)."""
    scaled, unit = _normalized(prob)
    if gamma is not None and gamma / unit > GAMMA_MAX:
        raise ShapeError(f"gamma = {gamma:g} is too large: above {GAMMA_MAX:g} times the weights' scale "
                         f"sqrt(||R||) = {unit:g} gamma**2 overflows the design's arithmetic, and the "
                         "H-infinity design has long become the LQ one: use gamma=None")
    sol = _solve_scaled(scaled, None if gamma is None else gamma / unit, method)
    return _unscaled(sol, unit * unit)


def _solve_scaled(prob: PreviewProblem, gamma: float | None, method: Method) -> GainSolution:
    h = prob.horizon
    if method == "augmented":
        check_memory(f"design_preview(method='augmented', horizon={h})",
                     augmented_design_bytes(prob.N0 + prob.L * prob.q),
                     advice="use method='structured' (the default), whose memory grows only linearly in h")
        check_order(f"design_preview(method='augmented', horizon={h}): the augmented Riccati equation",
                    prob.N0 + prob.L * prob.q,
                    advice="use method='structured' (the default), whose Riccati equation has the plant's "
                           "order only")
        return augmented_design(prob, gamma)
    _check_structured_memory(prob)
    try:
        return structured_lq(prob) if gamma is None else structured_hinf(prob, gamma)
    except Infeasible as exc:
        # the only numerical step that can fail silently is scipy's solve of the
        # core equation; confirm a failure there on the augmented route
        limit = order_limit()
        fallback = FALLBACK_MAX_ORDER if limit is None else min(FALLBACK_MAX_ORDER, limit)
        if exc.condition == "riccati" and prob.N0 + prob.L * prob.q <= fallback:
            return augmented_design(prob, gamma)
        raise


def _check_structured_memory(prob: PreviewProblem) -> None:
    """Refuse a structured solve whose levels would not fit the memory limit (before allocating)."""
    check_memory(f"design_preview(horizon={prob.horizon})",
                 structured_design_bytes(prob.L - 1, N0=prob.N0, q=prob.q, m=prob.m),
                 advice="use a shorter preview horizon")


def _feasible(prob: PreviewProblem, gamma: float) -> bool:
    try:
        structured_hinf(prob, gamma, gains=False)
    except Infeasible:
        return False
    return True


def _bisect_gamma(prob: PreviewProblem, rtol: float, gamma_max: float = 1e12) -> float:
    """Smallest feasible gamma of ``prob`` to relative accuracy ``rtol`` (``gamma_max`` at unit weights).

    The bisection runs on the problem with its weights at unit scale (:func:`_normalized`) and
    returns that level times ``unit``: exact for any common factor of the weights.
    """
    prob, unit = _normalized(prob)

    def feasible_near(g: float) -> float | None:
        # g, or a level just above it, if feasible: round weights can put a singular level on the
        # bracket's powers of 4 (gamma = sqrt(Q) in the plain form: a level of the recursion with
        # a singular W), infeasible at that one point
        for x in (g, g * (1.0 + 2.0**-20)):
            if _feasible(prob, x):
                return x
        return None

    # a feasible upper bound: start at the scale of the weights and grow
    hi = 1.0
    while not _feasible(prob, hi):
        hi *= 4.0
        if hi > gamma_max:
            raise DesignError(
                f"no gamma up to {gamma_max * unit:g} is feasible; check the assumptions "
                f"(pc.check_assumptions) and that the LQ design (gamma=None) exists{_ratio_hint(prob)}"
            )
    lo = hi
    while (near := feasible_near(lo)) is not None:
        hi = near
        lo /= 4.0
        if lo < 1e-12 * hi:
            return hi * unit  # every positive gamma is feasible, down to round-off
    # invariant: lo infeasible, hi feasible
    while hi / lo > 1.0 + rtol:
        mid = math.sqrt(lo * hi)
        if _feasible(prob, mid):
            hi = mid
        else:
            lo = mid
    return hi * unit


@accepts_models
def design_preview(
    system: Any,
    *,
    Q: Any,
    R: Any,
    horizon: int,
    gamma: float | None = None,
    form: Form = "integral",
    method: Method = "structured",
    Qx: Any = None,
    preview_disturbance: bool = False,
    estimator: Any = None,
) -> Any:
    """Design an LQ or H-infinity preview controller.

    Parameters
    ----------
    system : DiscreteSystem or discrete-time LTI model
        The design model, eq (1):
        {accepted models}
    Q : float or array_like (p, p)
        Weight of the tracking error ``y - r``.
    R : float or array_like (m, m)
        Weight of the control (plain form) or of its increment (integral
        form); positive definite.
    horizon : int
        Preview length ``h >= 0`` (assumption H3): the controller sees
        ``r(k), ..., r(k+h)``.
    gamma : float, optional
        ``None`` for the LQ optimal preview controller; a number for the
        H-infinity preview controller achieving ``||z||_2 / ||w||_2 < gamma``
        (eq (7)), from the game Riccati equation (8) and the gains (9).
    form : {"integral", "plain"}
        ``"integral"``: the error-system servo of Katayama et al. (1985),
        states ``[e; dx]``, cost on ``e`` and ``du``, integral action.
        ``"plain"``: Takaba's augmentation, ``xi = [x; r(k..k+h)]``, cost on
        ``C x + D u - r`` and ``u``. See :mod:`previewctl.design.augmentation`.
    method : {"structured", "augmented"}
        ``"structured"`` (default) solves only plant-sized Riccati equations
        and computes the preview gains by recursions over the horizon (see
        :mod:`previewctl.design.structured`); ``"augmented"`` solves the
        Riccati equation of the full augmented system (6), the reference.
        Both give the same gains to round-off.
    Qx : float or array_like (n, n), optional
        Extra weight on the state (plain) or on its increment (integral).
    preview_disturbance : bool
        Also preview the disturbance ``d`` entering through ``E``.
    estimator : KalmanEstimator, optional
        Read the state through this Kalman filter
        (:func:`~previewctl.design_kalman` on ``system``, or on it with
        disturbance states): the controller then reads the measured ``y``
        only (:func:`previewctl.estimator.with_estimator`; the H-infinity
        gains on the estimate are a certainty-equivalence design).

    Returns
    -------
    PreviewController
        Or, with ``estimator``, an
        :class:`~previewctl.estimator.OutputFeedbackController` around it.

    Raises
    ------
    DesignError
        An assumption (H1, H2, no zero at z = 1 for the integral form) fails,
        or the Riccati equation has no stabilizing solution.
    InfeasibleGammaError
        ``gamma`` is below the achievable level; the message gives the
        minimal feasible gamma.
    ShapeError
        Weights of the wrong size, a negative ``horizon``, or a
        continuous-time ``system``.
    TypeError
        ``system`` is not a model.

    Examples
    --------
    >>> import previewctl as pc
    >>> servo = pc.models.servomechanism()
    >>> ctrl = pc.design_preview(servo, Q=20, R=1, horizon=7, gamma=27.36)
    >>> ctrl.Kd.shape, ctrl.spectral_radius < 1
    ((8, 1, 1), True)
    """
    check_option("method", method, Method)
    g = check_gamma(gamma)
    prob = _problem(system, Q, R, horizon, form, Qx, preview_disturbance)
    ctrl = _checked_design(prob, g, method)
    if estimator is None:
        return ctrl
    from ..estimator.feedback import with_estimator

    return with_estimator(ctrl, estimator)


def _checked_design(prob: PreviewProblem, g: float | None, method: Method) -> PreviewController:
    """:func:`design_preview` on a built problem: the assumption checks, the solve, the errors."""
    # small dense work on one BLAS thread (previewctl.design.threads); the augmented route's
    # order grows with the horizon and keeps the default threads when it is large
    check_core_order("design_preview", prob)
    order = _order(prob) if method == "augmented" else prob.N0
    with small_blas(order):
        report = assumptions_of(prob)
        report.raise_if_failed()
        try:
            sol = _solve(prob, g, method)
        except Infeasible as exc:
            if g is None:
                raise DesignError(f"the LQ preview design does not exist: {exc.reason}"
                                  f"{_ratio_hint(prob)}") from None
            raise _infeasible_gamma(prob, g, exc) from None
    return PreviewController.from_solution(prob, sol, gamma=g, method=method, assumptions=report)


#: a weight ratio past the double-precision digits: a failed solve may be the arithmetic's, not the problem's
RATIO_DIGITS = 1e15


def _ratio_hint(prob: PreviewProblem) -> str:
    """The hint of a failed design whose weights are more than :data:`RATIO_DIGITS` apart (either way)."""
    _, big, r = weight_scales(prob.Q, prob.R, prob.Qx)
    if r <= 0.0 or big <= 0.0 or 1.0 / RATIO_DIGITS <= big / r <= RATIO_DIGITS:
        return ""
    return (f"; the weights are {big / r:.3g} apart (largest of Q, Qx over R), past the {RATIO_DIGITS:.0e} "
            "(or its inverse) that double precision resolves: the design may exist but cannot be computed; "
            "bring the weights closer (a common factor of Q, R and Qx changes nothing)")


# -- the fast redesign path (a self-tuning controller's re-estimates) ----------------------------
def rebuild_problem(template: PreviewProblem, system: DiscreteSystem) -> PreviewProblem:
    """``template`` (built by :func:`build_problem`) for another ``(A, B)`` with the same ``C, D, E``.

    Only the core ``Phi, G`` depend on ``(A, B)``; the weights, ``Psi`` (``C`` and
    ``E``), ``Cz, Dz, Hs`` and ``L`` are the template's (the weights were validated
    when it was built).
    """
    Phi, G = core_matrices(template.form, system.A, system.B, system.C)
    return dataclasses.replace(template, system=system, Phi=Phi, G=G)


def core_matrices(form: str, A: FloatArray, B: FloatArray, C: FloatArray) -> tuple[FloatArray, FloatArray]:
    """The core ``(Phi, G)`` of ``form`` for the plant ``(A, B, C)`` (as :func:`build_problem`)."""
    if form == "plain":
        return A.copy(), B.copy()
    # Phi = [[I, C A], [0, A]], G = [C B; B]
    n, p = A.shape[0], C.shape[0]
    Phi = np.zeros((p + n, p + n))
    Phi[:p, :p] = np.eye(p)
    Phi[:p, p:] = C @ A
    Phi[p:, p:] = A
    return Phi, np.vstack([C @ B, B])


def _certified_report(form: str, horizon: int) -> AssumptionReport:
    """The report of a fast redesign: the assumptions as implied by the certified solution."""
    why = "implied by the certified stabilizing solution (fast redesign: not tested separately)"
    names = ["H1"] + (["no zero at z=1"] if form == "integral" else []) + ["H2"]
    checks = [AssumptionCheck(name, True, why) for name in names]
    checks.append(AssumptionCheck("H3", True, f"preview length h = {horizon} >= 0"))
    return AssumptionReport(form, tuple(checks))


def fast_design(
    prob: PreviewProblem, gamma: float | None, warm: FloatArray | None = None
) -> tuple[PreviewController, FloatArray | None]:
    """The structured design of ``prob`` for a redesign loop: ``(controller, warm start of the next)``.

    What it skips against :func:`design_preview`: the validation of the public
    inputs (``prob`` is a :func:`rebuild_problem` of a validated problem) and the
    unit-free rank tests of :func:`~previewctl.design.assumptions.assumptions_of`, which
    the existence certificate makes redundant when the design succeeds: a core
    Riccati solution with a relative residual at ``RESIDUAL_TOL`` and a Schur-stable
    closed loop is the stabilizing solution, which exists only if ``(Phi, G)`` is
    stabilizable (H1, and no zero at z = 1 in the integral form) and the weighted
    output sees every mode on the unit circle (H2). The H-infinity existence
    conditions (``X_0`` stabilizing, ``W > 0``, the preview closed loop stable) are
    checked exactly as in :func:`design_preview`. ``warm`` (the core solution of a
    nearby problem: ``P_core`` for LQ, ``game_X`` for H-infinity) starts Newton's
    method there (:func:`~previewctl.design.riccati.warm_dare`), the same solution
    at a fraction of the cost. When anything fails, :func:`design_preview`'s own
    route decides (assumption checks, augmented fallback, the same errors), so a
    failure raises what :func:`design_preview` raises.
    """
    with small_blas(prob.N0):
        try:
            sol = structured_lq(prob, warm=warm) if gamma is None else structured_hinf(prob, gamma, warm=warm)
        except Infeasible:
            sol = None
    if sol is None:
        return _checked_design(prob, gamma, "structured"), None
    ctrl = PreviewController.from_solution(
        prob, sol, gamma=gamma, method="structured", assumptions=_certified_report(prob.form, prob.horizon)
    )
    return ctrl, (sol.P_core if gamma is None else sol.game_X)


@dataclasses.dataclass(frozen=True, eq=False)
class CompiledGains:
    """A redesign by the compiled kernel (:mod:`previewctl.design._compiled`): gains now, the rest on demand.

    ``Kx, Ki, Kd, Kdist`` are what a runtime needs for its law; :meth:`controller`
    builds the :class:`PreviewController` (its system, assumption report and poles)
    only when someone asks for it.
    """

    prob: PreviewProblem
    A: FloatArray
    B: FloatArray
    gamma: float | None
    Kx: FloatArray
    Ki: FloatArray | None
    Kd: FloatArray
    Kdist: FloatArray | None
    solution: tuple[Any, ...]
    warm: FloatArray

    def controller(self) -> PreviewController:
        """The :class:`PreviewController` of this design (what :func:`fast_design` returns)."""
        K_core, K_slots, P_core, P_cross, W, residual, game_X, A_cl = self.solution
        tpl = self.prob.system
        system = DiscreteSystem(self.A, self.B, tpl.C, tpl.D, tpl.E, dt=tpl.dt)
        prob = rebuild_problem(self.prob, system)
        sol = GainSolution(
            K_core=K_core, K_slots=K_slots, P_core=P_core, P_cross=P_cross,
            W=None if self.gamma is None else W, closed_loop_poles=np.linalg.eigvals(A_cl),
            game_radius=None, residual=residual, game_X=None if self.gamma is None else game_X,
        )
        return PreviewController.from_solution(
            prob, sol, gamma=self.gamma, method="structured",
            assumptions=_certified_report(prob.form, prob.horizon),
        )


def compiled_gains(
    template: PreviewProblem, A: FloatArray, B: FloatArray, gamma: float | None, warm: FloatArray | None
) -> CompiledGains | None:
    """:func:`fast_design` of ``template`` rebuilt for ``(A, B)``, compiled; ``None`` if the kernel declines.

    The kernel (:func:`previewctl.design._compiled.redesign`) makes the same
    design as the numpy route when Newton's method from ``warm`` reaches
    round-off and every existence condition holds with its safety band; in every
    other case (and without a warm start) it declines, and the caller runs
    :func:`fast_design`, which decides as :func:`design_preview` does.
    """
    from . import _compiled

    if warm is None:
        return None
    Phi, G = core_matrices(template.form, A, B, template.system.C)

    def own(M: FloatArray) -> FloatArray:  # writable C-ordered float64: the kernel's one signature
        return np.array(M, dtype=float, order="C")

    try:
        out = _compiled.redesign(
            own(Phi), own(G), own(template.Psi), own(template.Cz), own(template.Dz), own(template.Hs),
            template.L, -1.0 if gamma is None else float(gamma), own(warm), 8, WARM_TOL,
        )
    except ZeroDivisionError:  # a singular solve: the numpy route decides
        return None
    status, K_core, K_slots, P_core, P_cross, W, residual, X_next, A_cl = out
    if status != _compiled.OK:
        return None
    Kx, Ki, Kd, Kdist = named_gains(template, K_core, K_slots)
    return CompiledGains(
        prob=template, A=A, B=B, gamma=gamma, Kx=Kx, Ki=Ki, Kd=Kd, Kdist=Kdist,
        solution=(K_core, K_slots, P_core, P_cross, W, residual, X_next, A_cl), warm=X_next,
    )


def check_core_order(what: str, prob: PreviewProblem) -> None:
    """:func:`~previewctl._limits.check_order` of the core Riccati equation, before any check runs.

    Its order ``N0`` is the plant's ``n`` (plain form) or ``n + p`` (integral form); the
    assumption checks cost ``N0^3`` too, so the guard comes first.
    """
    n = prob.system.n
    p = prob.N0 - n
    detail = f"{n} states" if p == 0 else f"{n} states + {p} output{'s' * (p > 1)}, {prob.form} form"
    check_order(f"{what}: the Riccati equation of this design ({detail})", prob.N0, advice=REDUCE_ADVICE)


def _order(prob: PreviewProblem) -> int:
    """Order of the augmented system (6)."""
    return prob.N0 + prob.L * prob.q


def _infeasible_gamma(prob: PreviewProblem, gamma: float, exc: Infeasible) -> InfeasibleGammaError:
    try:
        gmin: float | None = _bisect_gamma(prob, 1e-4)
    except DesignError:
        gmin = None
    where = f"{prob.form} preview design with horizon {prob.horizon}"
    if gmin is not None:
        hint = (
            f"the minimal feasible gamma is {gmin:.6g} (to 1e-4); choose gamma above it, "
            "or call pc.minimal_gamma(...) for more digits"
        )
    else:
        hint = "no feasible gamma was found; check pc.check_assumptions(...)" + _ratio_hint(prob)
    return InfeasibleGammaError(
        f"gamma = {gamma:g} is infeasible for this {where}: {exc.reason}; {hint}",
        gamma=gamma,
        reason=exc.reason,
        minimal_gamma=gmin,
    )


@accepts_models
def minimal_gamma(
    system: Any,
    *,
    Q: Any,
    R: Any,
    horizon: int,
    form: Form = "integral",
    rtol: float = 1e-6,
    Qx: Any = None,
    preview_disturbance: bool = False,
) -> float:
    """The smallest feasible H-infinity level gamma, by bisection.

    Feasibility (a positive semi-definite stabilizing solution of eq (8)
    with ``W > 0``) is monotone in gamma; the bisection runs on ``log
    gamma`` with the structured existence test until the bracket is within
    ``rtol`` and returns its feasible end, so ``design_preview(...,
    gamma=minimal_gamma(...))`` succeeds.

    Parameters
    ----------
    system : DiscreteSystem or discrete-time LTI model
        The design model, eq (1):
        {accepted models}
    Q, R, horizon, form, Qx, preview_disturbance
        As in :func:`design_preview`.
    rtol : float
        Relative width of the final bracket ``[lo, hi]`` of gamma.

    Returns
    -------
    float
        The feasible end ``hi`` of the bracket: the game Riccati equation (8)
        has a stabilizing solution with ``W > 0`` at it, and ``hi / lo <= 1 +
        rtol`` with ``lo`` infeasible.

    Raises
    ------
    DesignError
        The LQ design itself does not exist (an assumption fails), or no
        gamma up to 1e12 is feasible.
    ShapeError
        As :func:`design_preview`.

    Examples
    --------
    >>> import previewctl as pc
    >>> servo = pc.models.servomechanism()
    >>> g = pc.minimal_gamma(servo, Q=20, R=1, horizon=7, form="plain")
    >>> ctrl = pc.design_preview(servo, Q=20, R=1, horizon=7, gamma=g, form="plain")
    """
    try:
        rt = float(rtol)
    except (TypeError, ValueError):
        raise ValueError(f"rtol must be a number in (0, 1), got {rtol!r}") from None
    if not 0.0 < rt < 1.0:
        raise ValueError(f"rtol must be in (0, 1), got {rtol!r}")
    prob = _problem(system, Q, R, horizon, form, Qx, preview_disturbance)
    _check_structured_memory(prob)  # each bisection step is a structured H-infinity solve
    check_core_order("minimal_gamma", prob)
    with small_blas(prob.N0):
        assumptions_of(prob).raise_if_failed()
        return _bisect_gamma(prob, rt)
