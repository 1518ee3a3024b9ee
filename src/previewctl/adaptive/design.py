"""Design of the adaptive controllers: :func:`design_mrac` and :func:`design_apc`."""

from __future__ import annotations

import math
from typing import Any, Literal

import numpy as np
import scipy.linalg as sla

from .._docs import accepts_models
from .._validation import FloatArray, as_matrix, check_shape, readonly, weight_matrix
from ..design.augmentation import build_problem
from ..design.preview import design_preview
from ..design.riccati import solve_dare
from ..errors import DesignError, ShapeError
from ..interop import as_system
from ..options import Adapt, ErrorModelName, Form, Law, Method, check_option, renamed_keyword
from .controller import AdaptiveController
from .gain_rule import gamma_from_energy, unit_step_run
from .laws import AdaptationLaw, adaptation_gain

__all__ = ["APC_STEP", "AUTO_PROJECTION_FRACTION", "PAPER_APC", "design_apc", "design_mrac"]


def _lyapunov(A_m: FloatArray, Q: Any, L: Any) -> tuple[FloatArray, FloatArray, FloatArray]:
    """``P`` of eq (13): ``A_m' P A_m - P + L'L = -Q``, with its ``Q`` and ``L'L``."""
    n = A_m.shape[0]
    rho = float(max(abs(np.linalg.eigvals(A_m))))
    if rho >= 1.0:
        raise DesignError(
            f"the reference model is not Schur stable (spectral radius of A_m = {rho:.6g}): the Lyapunov "
            "equation (13) has no positive definite solution; choose a stable reference model"
        )
    Qm = np.eye(n) if Q is None else weight_matrix("lyapunov_Q", Q, n, definite=True)
    if L is None:
        LL = np.zeros((n, n))
    else:
        Lm = as_matrix("L", L, vector_as="row")
        if Lm.shape[1] != n:
            raise ShapeError(f"L must have {n} columns (the model error's size), got {Lm.shape}")
        LL = Lm.T @ Lm
    P = sla.solve_discrete_lyapunov(A_m.T, Qm + LL)
    return 0.5 * (P + P.T), Qm, LL


def _law(law: str, Gamma: Any, size: int, mask: FloatArray, what: str, **kw: Any) -> AdaptationLaw:
    G = adaptation_gain(Gamma, size, mask, what=what)
    return AdaptationLaw.build(law, G, **kw)


@accepts_models
def design_mrac(
    system: Any,
    *,
    Q: Any,
    R: Any,
    Gamma: Any,
    law: Law = "normalized",
    reference_model: tuple[Any, Any] | None = None,
    Qx: Any = None,
    lyapunov_Q: Any = None,
    L: Any = None,
    step: float = 1.0,
    projection: float | None = None,
    sigma: float = 0.0,
    dead_zone: float = 0.0,
    estimator: Any = None,
) -> Any:
    """Model-reference adaptive control without preview (Theorem 3.1).

    The control law (11) ``u = Kx x + Kr r = K zeta``, ``zeta = [x; r]``,
    makes the plant follow the reference model (12)
    ``x_m(k+1) = A_m x_m(k) + B_m r(k)``; ``K`` is adapted by ``law``
    (:mod:`previewctl.adaptive.laws`) on the model error ``e = x - x_m``
    (19), with ``P`` from the Lyapunov equation (13).

    Parameters
    ----------
    system : DiscreteSystem or discrete-time LTI model
        The design model, eq (1):
        {accepted models}
    Q, R : float or array_like
        Weights of the nominal design: ``Kx*`` is the LQ state feedback for
        the state weight ``C'QC + Qx`` and the control weight ``R``; ``Kr*``
        the static feedforward with unit DC gain from ``r`` to ``y``.
    Gamma : float or array_like (n+p, n+p)
        Adaptation gain on the regressor ``[x; r]``; ``0`` gives the fixed
        nominal controller.
    law : {"normalized", "paper"}
    reference_model : (A_m, B_m), optional
        The reference model (12); default ``A_m = A + B Kx*``,
        ``B_m = B Kr*``. It must be Schur stable; the initial gains are the
        least-squares solution of ``A + B Kx = A_m``, ``B Kr = B_m``.
    Qx : float or array_like (n, n), optional
        Extra state weight of the nominal LQ design.
    lyapunov_Q, L : array_like, optional
        ``Q`` (default I) and ``L`` (default 0) of eq (13).
    step, projection, sigma, dead_zone
        See :class:`~previewctl.adaptive.laws.AdaptationLaw`.

    estimator : KalmanEstimator, optional
        Read the state through this Kalman filter (on ``system``): the
        controller then reads the measured ``y`` only
        (:func:`previewctl.estimator.with_estimator`), the law adapting on
        the estimate (certainty equivalence).

    Returns
    -------
    AdaptiveController
        ``preview is None``; its runs record ``gains`` (``(N, m, n + p)``).

    Raises
    ------
    DesignError
        The nominal LQ design does not exist, or the reference model is not
        Schur stable.
    ValueError
        Bad adaptation settings or a reference model of the wrong size,
        naming the argument.

    Examples
    --------
    >>> import numpy as np
    >>> import previewctl as pc
    >>> servo = pc.models.servomechanism()
    >>> mrac = pc.design_mrac(servo, Q=20, R=1, Gamma=0.5)
    >>> res = pc.simulate(servo.with_matrices(B=0.7 * servo.B), mrac, np.ones(400))
    >>> res.gains.shape
    (400, 1, 5)
    """
    sysm = as_system(system)
    n, m, p = sysm.n, sysm.m, sysm.p
    Qm = weight_matrix("Q", Q, p, definite=False)
    Rm = weight_matrix("R", R, m, definite=True)
    Qxm = np.zeros((n, n)) if Qx is None else weight_matrix("Qx", Qx, n, definite=False)
    A, B, C, D = sysm.A, sysm.B, sysm.C, sysm.D
    sol = solve_dare(A, B, C.T @ Qm @ C + Qxm, Rm, np.zeros((n, m)))
    if sol is None or sol.radius >= 1.0:
        raise DesignError(
            "the nominal LQ design of MRAC does not exist: check H1 (stabilizable) and that the "
            "weighted output sees every unstable mode (pc.check_assumptions(..., form='plain'))"
        )
    Kx = sol.K
    if reference_model is None:
        A_m = A + B @ Kx
        dc = (C + D @ Kx) @ np.linalg.solve(np.eye(n) - A_m, B) + D
        if np.linalg.matrix_rank(dc) < p:
            raise DesignError(
                "no static feedforward gives unit DC gain (the plant has a zero at z = 1 or m < p); "
                "give a reference_model"
            )
        Kr = np.linalg.pinv(dc)
        B_m = B @ Kr
    else:
        A_m = as_matrix("A_m", reference_model[0])
        check_shape("A_m", A_m, (n, n), "the reference model's state matrix")
        B_m = as_matrix("B_m", reference_model[1], vector_as="column")
        check_shape("B_m", B_m, (n, p), "n states by p references")
        Kx = np.linalg.lstsq(B, A_m - A, rcond=None)[0]
        Kr = np.linalg.lstsq(B, B_m, rcond=None)[0]
    P, Ql, LL = _lyapunov(A_m, lyapunov_Q, L)
    K0 = np.hstack([Kx, Kr])
    blocks = (("x", 0, n), ("r", n, n + p))
    mask = np.ones(n + p, dtype=bool)
    rule = _law(law, Gamma, n + p, mask, "the regressor [x; r]", step=step, projection=projection,
                sigma=sigma, dead_zone=dead_zone)
    ctrl = AdaptiveController(
        kind="mrac", law=rule, K0=readonly(K0), blocks=blocks, error_model="model", A_m=readonly(A_m),
        B_bar=readonly(B), P=readonly(P), lyapunov_Q=readonly(Ql), lyapunov_LL=readonly(LL), system=sysm,
        horizon=0, integral=False, A_ref=readonly(A_m), B_ref=readonly(B_m),
    )
    return _with_estimator(ctrl, estimator)


#: the options of the APC rows of ``previewctl reproduce`` and of the scenario study
#: (:mod:`previewctl.experiments.adaptation`): the normalized law, the tracking reference model, the
#: preview gains adapted within a ball of their own nominal size (``projection_fraction=1``, this
#: library's default before the safe one). Passed explicitly, so those numbers do not move with
#: the defaults of :func:`design_apc`.
PAPER_APC: dict[str, Any] = {"law": "normalized", "error_model": "tracking", "adapt": "preview",
                             "projection": "gains", "projection_fraction": 1.0, "step": 1.0}

#: ``projection="auto"``: the adaptation adds at most this fraction of the design's own input
#: (a scale-free, Gamma-independent bound; the study behind the value is in docs/adaptive.md)
AUTO_PROJECTION_FRACTION = 0.01

#: the default step ``mu`` of the normalized law in :func:`design_apc`: the adaptation loop's gain
#: ``mu zeta'Gamma zeta / (1 + zeta'Gamma zeta)`` stays below it whatever ``Gamma`` (docs/adaptive.md)
APC_STEP = 0.25


def _with_estimator(ctrl: AdaptiveController, estimator: Any) -> Any:
    """``ctrl``, or ``ctrl`` read through ``estimator`` (:func:`previewctl.estimator.with_estimator`)."""
    if estimator is None:
        return ctrl
    from ..estimator.feedback import with_estimator

    return with_estimator(ctrl, estimator)


def _fraction(value: Any) -> float:
    if isinstance(value, bool) or not isinstance(value, (int, float, np.integer, np.floating)):
        raise ValueError(f"projection_fraction must be a positive number, got {value!r}")
    c = float(value)
    if not (math.isfinite(c) and c > 0.0):
        raise ValueError(f"projection_fraction must be a positive finite number, got {value!r}")
    return c


@accepts_models
def design_apc(
    system: Any,
    *,
    Q: Any,
    R: Any,
    horizon: int,
    Gamma: Any,
    gamma: float | None = None,
    form: Form = "integral",
    law: Law = "normalized",
    adapt: Adapt = "preview",
    error_model: ErrorModelName = "tracking",
    Qx: Any = None,
    preview_disturbance: bool = False,
    lyapunov_Q: Any = None,
    L: Any = None,
    step: float = APC_STEP,
    projection: float | Literal["auto", "gains"] | None = "auto",
    projection_fraction: float = AUTO_PROJECTION_FRACTION,
    sigma: float = 0.0,
    dead_zone: float = 0.0,
    method: Method = "structured",
    reference: ErrorModelName | None = None,
    estimator: Any = None,
) -> Any:
    """Adaptive Preview Control: a preview controller whose gains adapt online.

    The preview controller of :func:`~previewctl.design_preview` (LQ or
    H-infinity, either form) in its positional form ``u = K zeta`` with the
    regressor ``zeta = [x; s; r(k); ...; r(k+h)]`` (``s`` the error sum,
    integral form only; ``d(k..k+h)`` appended with disturbance preview);
    the preview gains (``adapt="preview"``) or all of them (``"all"``) are
    adapted by the same laws as MRAC.

    The error model (docs/adaptive.md; the paper's "reference model"):
    ``error_model="tracking"`` (default, integral form) is the ideal servo
    of the paper's Fig. 1, "the plant output follows Phi(r)": the model
    error is the error system's state ``[y - r; x(k) - x(k-1)]``, with
    ``A_m`` its nominal closed loop. ``error_model="nominal"`` is the
    nominal preview closed loop (Theorem 3.1 read literally,
    ``B_m = B Kp*`` with the preview gains); on the nominal plant it gives
    a zero model error and APC equals the fixed preview controller.

    Parameters are those of :func:`~previewctl.design_preview` and of
    :func:`design_mrac`; ``Gamma`` is a scalar, or a matrix of the
    regressor's size or of the adapted block's size.

    The defaults are safe by construction (``docs/adaptive.md``, section
    "Defaults that never make things worse"). With ``adapt="preview"`` the
    feedback gains never move, so the loop is the fixed design's, stable
    wherever that is, driven by the input the adaptation adds,
    ``v(k) = (K(k) - K0) zeta(k)``. ``projection="auto"`` (default) bounds
    that input by ``c = projection_fraction`` (default
    :data:`AUTO_PROJECTION_FRACTION` = 0.01) times the design's own input:
    along the design's unit-step run (the fixed law on its own model, a
    unit step on every reference after ``h + 1`` samples at rest,
    :func:`~previewctl.adaptive.gain_rule.unit_step_run`) with peak input
    ``u_peak`` and peak adapted regressor ``z_peak``, the gains stay in
    ``|K - K0|_F <= c u_peak / z_peak`` (the ball
    ``tr((K - K0) Gamma^+ (K - K0)') <= M^2`` with
    ``M = c u_peak / (z_peak sqrt(lambda_max(Gamma)))``), so
    ``|v(k)| <= c u_peak |zeta_a(k)| / z_peak``: at most ``c u_peak`` on
    references of the run's size, whatever ``Gamma`` and the units. The
    step ``mu`` (default :data:`APC_STEP` = 0.25) bounds the adaptation
    loop's gain ``mu zeta'Gamma zeta / (1 + zeta'Gamma zeta) < mu`` whatever
    ``Gamma``: with ``mu = 1`` and a large ``Gamma`` the law corrects the
    whole model error every sample, and on a plant whose error model it
    does not match (non-minimum phase, a gain in ``C``) that correction
    chatters at period 2 at the edge of the ball. Measured: at most 2.9 %
    worse than the fixed controller on 7 plants and their mismatches, and
    on held-out plants (``tests/test_apc_defaults.py``) at most 1.8 %, but
    for one whose fixed loop tracks almost perfectly (3.6-9 %).
    ``projection="gains"``: the earlier ball ``|K - K0|_F <= c |K0a|_F``
    (``K0a`` the initial adapted gains), which ``previewctl reproduce``
    keeps with ``c = 1`` and ``mu = 1`` (:data:`PAPER_APC`). With
    ``error_model="nominal", adapt="all"`` both words mean no projection:
    the matched-case Lyapunov argument (24) holds and the ideal gains may
    lie far from ``K0``. A number sets the radius ``M`` itself (in the
    ``Gamma^+`` norm, so it scales with ``sqrt(Gamma)``); ``None`` disables
    the projection.

    ``Gamma="rule"``: ``Gamma = g I`` on the adapted entries with
    ``g = 1 / max_k |zeta_a(k)|^2`` along the same unit-step run (the rule
    of :mod:`previewctl.adaptive.gain_rule`, on references of unit size;
    for another reference, :func:`~previewctl.adaptive.gain_rule.gamma_by_rule`
    on its own nominal run).

    Parameters
    ----------
    system : DiscreteSystem or discrete-time LTI model
        The design model, eq (1):
        {accepted models}
    Q, R, horizon, gamma, form, Qx, preview_disturbance, method
        The preview design, as in :func:`~previewctl.design_preview`
        (``gamma``: LQ when ``None``, else the H-infinity level of eq (7)).
    Gamma : float, array_like or "rule"
        Adaptation gain (eq (15)): a scalar, or a matrix of the regressor's
        size or of the adapted block's, or ``"rule"`` (above); ``0`` gives
        the fixed preview controller.
    law : {"normalized", "paper"}
        The update law (:mod:`previewctl.adaptive.laws`).
    adapt : {"preview", "all"}
        Adapt the preview gains only, or every gain.
    error_model : {"tracking", "nominal"}
        The error model (the paper's reference model), above.
    lyapunov_Q, L : array_like, optional
        ``Q`` (default I) and ``L`` (default 0) of the Lyapunov equation (13).
    step : float
        ``mu`` of the law (:class:`~previewctl.adaptive.laws.AdaptationLaw`);
        default :data:`APC_STEP`, above.
    sigma, dead_zone
        See :class:`~previewctl.adaptive.laws.AdaptationLaw`.
    projection, projection_fraction
        The projection of the adapted gains, above: a radius, ``"auto"``,
        ``"gains"`` or ``None``; ``c``.
    reference : {"tracking", "nominal"}, optional
        Deprecated: the former name of ``error_model`` (a ``reference`` is
        the signal of :func:`~previewctl.simulate`); it still works, with a
        :class:`DeprecationWarning`.

    estimator : KalmanEstimator, optional
        Read the state through this Kalman filter (on ``system``): the
        controller then reads the measured ``y`` only
        (:func:`previewctl.estimator.with_estimator`), the law adapting on
        the estimate (certainty equivalence).

    Returns
    -------
    AdaptiveController
        Simulated by :func:`~previewctl.simulate`; its runs record ``gains``
        (``res.gains``, ``(N, m, nz)``).

    Raises
    ------
    DesignError
        The preview design does not exist (an assumption fails, or an
        infeasible ``gamma``: :class:`~previewctl.InfeasibleGammaError`).
    ValueError
        Bad adaptation settings (a ``Gamma`` of the wrong size or not
        positive semi-definite, an unknown option), naming the argument.

    Examples
    --------
    >>> import numpy as np
    >>> import previewctl as pc
    >>> servo = pc.models.servomechanism()
    >>> apc = pc.design_apc(servo, Q=20, R=1, horizon=7, gamma=27.36, Gamma=0.01)
    >>> r = np.r_[np.zeros(25), np.ones(275)]
    >>> res = pc.simulate(servo, apc, r)
    >>> res.gains.shape
    (300, 1, 13)
    """
    error_model = renamed_keyword("design_apc", "reference", "error_model", reference, error_model,
                                  "tracking", ": a reference is the signal the plant follows")
    check_option("error_model", error_model, ErrorModelName)
    check_option("adapt", adapt, Adapt)
    sysm = as_system(system)
    if error_model == "tracking" and form != "integral":
        raise DesignError(
            "error_model='tracking' is the ideal servo of the error system and needs form='integral'; "
            "use error_model='nominal' with the plain form"
        )
    ctrl = design_preview(
        sysm, Q=Q, R=R, horizon=horizon, gamma=gamma, form=form, method=method, Qx=Qx,
        preview_disturbance=preview_disturbance,
    )
    m, p, h = sysm.m, sysm.p, ctrl.horizon
    integral = form == "integral"
    parts: list[tuple[str, FloatArray]] = [("x", ctrl.Kx)]
    if integral:
        assert ctrl.Ki is not None
        parts.append(("s", ctrl.Ki))
    parts.append(("r", np.hstack(list(ctrl.Kd))))
    if ctrl.Kdist is not None:
        parts.append(("d", np.hstack(list(ctrl.Kdist))))
    blocks, start = [], 0
    for name, Kb in parts:
        blocks.append((name, start, start + Kb.shape[1]))
        start += Kb.shape[1]
    K0 = np.hstack([Kb for _, Kb in parts])
    mask = np.zeros(start, dtype=bool)
    for name, i, j in blocks:
        if adapt == "all" or name in ("r", "d"):
            mask[i:j] = True
    A, B, C = sysm.A, sysm.B, sysm.C
    if error_model == "nominal":
        if integral:
            assert ctrl.Ki is not None
            Acl = A + B @ ctrl.Kx
            # E = [x - x_m; s - s_m]:  E+ = A_m E + Bbar phi zeta
            A_m = np.block([[Acl, B @ ctrl.Ki], [C @ Acl, np.eye(p) + C @ B @ ctrl.Ki]])
            B_bar = np.vstack([B, C @ B])
        else:
            A_m, B_bar = A + B @ ctrl.Kx, B
    else:
        prob = build_problem(sysm, Q=Q, R=R, horizon=h, form="integral", Qx=Qx)
        A_m, B_bar = prob.Phi + prob.G @ ctrl.K_core, prob.G
    if np.linalg.matrix_rank(B_bar) < m:
        raise DesignError("the adaptive law needs Bbar of full column rank (independent inputs)")
    P, Ql, LL = _lyapunov(A_m, lyapunov_Q, L)
    what = "the preview window" if adapt == "preview" else "the whole regressor"
    # the design's own run (a unit step on every reference, the fixed law on the design model): the
    # scale of the "auto" bound and of Gamma="rule"
    lazy: list[tuple[FloatArray, FloatArray]] = []

    def own_run() -> tuple[FloatArray, FloatArray]:
        if not lazy:
            lazy.append(unit_step_run(sysm, K0, blocks, h, integral))
        return lazy[0]

    if isinstance(Gamma, str):
        if Gamma != "rule":
            raise ShapeError("Gamma must be a non-negative number, a diagonal or a square matrix, or 'rule', "
                             f"got str {Gamma!r}")
        _, Z = own_run()
        # g = 1 / max_k |zeta_a(k)|^2 along the design's own run (adaptive/gain_rule.py)
        Gamma = float(gamma_from_energy(np.sum(Z[:, mask] ** 2, axis=1)))
    G_full = adaptation_gain(Gamma, start, mask, what=what)
    radius: float | None
    if isinstance(projection, str):
        if projection not in ("auto", "gains"):
            raise ShapeError(f"projection must be a positive number, None, 'auto' or 'gains', "
                             f"got {projection!r}")
        c = _fraction(projection_fraction)
        # all gains adapted towards the nominal loop: the matched-case Lyapunov argument holds and a
        # ball would stop the gains short of the ideal ones (no projection, as before)
        lyapunov = error_model == "nominal" and adapt == "all"
        probe = AdaptationLaw.build(law, G_full, step=step)
        radius = None
        if projection == "gains":
            K0a = np.where(mask[None, :], K0, 0.0)
            size = float(np.sqrt(max(probe.parameter_norm2(K0a), 0.0)))
            radius = c * size if size > 0.0 and not lyapunov else None
        elif not lyapunov and probe.active:
            U, Z = own_run()
            u_peak = float(np.linalg.norm(U, axis=1).max())
            z_peak = float(np.linalg.norm(Z[:, mask], axis=1).max())
            # |(K - K0) zeta_a| <= |K - K0|_F |zeta_a| <= c u_peak on references of the run's size:
            # |K - K0|_F <= c u_peak / z_peak, which tr(D Gamma^+ D') <= M^2 implies for
            # M = that / sqrt(lambda_max(Gamma)) (D's rows lie in the range of Gamma)
            diagonal = not np.any(G_full - np.diag(np.diag(G_full)))
            lam = float(np.diag(G_full).max() if diagonal else np.linalg.eigvalsh(G_full).max())
            if u_peak > 0.0 and z_peak > 0.0 and lam > 0.0:
                radius = c * u_peak / z_peak / math.sqrt(lam)
    else:
        radius = projection
    rule = AdaptationLaw.build(law, G_full, step=step, projection=radius, sigma=sigma, dead_zone=dead_zone)
    ctrl = AdaptiveController(
        kind="apc", law=rule, K0=readonly(K0), blocks=tuple(blocks), error_model=error_model,
        A_m=readonly(A_m), B_bar=readonly(B_bar), P=readonly(P), lyapunov_Q=readonly(Ql),
        lyapunov_LL=readonly(LL), system=sysm, horizon=h, integral=integral, preview=ctrl,
    )
    return _with_estimator(ctrl, estimator)
