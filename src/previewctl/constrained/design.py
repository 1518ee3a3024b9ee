"""The constrained preview design: :func:`design_constrained_preview`."""

from __future__ import annotations

import math
from typing import Any

from .._docs import accepts_models
from ..design import design_preview
from ..design.augmentation import build_problem
from ..errors import ConstraintError
from ..interop import as_system
from ..options import Backend, Form, OnInfeasible, check_option
from .constraints import Constraints
from .horizon import build_horizon
from .runtime import ConstrainedPreviewController

__all__ = ["design_constrained_preview"]


@accepts_models
def design_constrained_preview(
    system: Any,
    *,
    Q: Any,
    R: Any,
    horizon: int,
    constraints: Constraints,
    form: Form = "integral",
    Qx: Any = None,
    max_iter: int | None = None,
    on_infeasible: OnInfeasible = "soften",
    tol: float = 1e-9,
    backend: Backend = "auto",
    estimator: Any = None,
) -> Any:
    """Design a constrained LQ preview controller (receding horizon, exact preview cost).

    At every sample the controller minimizes the preview cost of
    :func:`~previewctl.design_preview` over the ``N`` stages of the preview
    (``N = h + 1`` plain, ``h`` integral) with the design's Riccati solution as
    terminal cost, eq (1) of ``docs/constrained.md``,

    .. math::

        \\min_v \\sum_{i=0}^{N-1} |C_z X_i + D_z v_i + H_s s_i|^2 + X_N' P X_N
        + \\sum_{\\text{soft } j} \\rho_j \\max(0, c_j - \\bar c_j, \\underline c_j - c_j)

    subject to the hard limits, and applies the first input. With no limit
    active the minimizer is the unconstrained preview law, so the controller
    is ``design_preview``'s exactly.

    Parameters
    ----------
    system : DiscreteSystem or discrete-time LTI model
        The design model, eq (1):
        {accepted models}
    Q, R, horizon, form, Qx
        As in :func:`~previewctl.design_preview` (LQ: no ``gamma``).
    constraints : Constraints
        The limits, built on the same system (its channel labels).
    max_iter : int, optional
        Iteration cap of the solver per step; default ``4 * rows + 50``. When it
        is reached the controller applies the current iterate's first input
        clipped into the hard input and rate limits of the stage, and flags the
        step (``status`` 2 in the record).
    on_infeasible : {"soften", "raise"}
        When the hard limits admit no input: ``"soften"`` lets the hard output
        and state limits give way at the soft price (flagged, ``status`` 1);
        ``"raise"`` raises :class:`~previewctl.errors.InfeasibleConstraintsError`.
        Input and rate limits always hold.
    tol : float
        Feasibility tolerance of a limit, relative to the size of its bounds.
    backend : {"auto", "numba", "numpy"}
        The solver's route: compiled (numba, when installed, for ``"auto"``) or
        the interpreted reference; both give the same result (tested).
    estimator : KalmanEstimator, optional
        Read the state through this Kalman filter (:func:`~previewctl.design_kalman`
        on ``system``), as :func:`~previewctl.design_preview` does: the controller
        then reads the measured ``y`` only and solves its problem from the
        estimate (certainty equivalence). The input and rate limits hold at every
        sample whatever the estimate; output and state limits hold on the
        estimate's prediction, not on the true plant.

    Returns
    -------
    ConstrainedPreviewController
        Or, with ``estimator``, an
        :class:`~previewctl.estimator.OutputFeedbackController` around it.

    Raises
    ------
    ConstraintError
        Constraints of another system, output limits on a plant with ``D != 0``
        (plain form), an integral design with ``horizon = 0``.
    DesignError
        The unconstrained design does not exist (as :func:`~previewctl.design_preview`).

    Notes
    -----
    The soft price (``Constraints(soft_weight=None)``) of a row is
    ``rho_j = 1e3 s_j / M_jj``: the multiplier that moves the row by itself by
    1000 times the size ``s_j`` of its bounds (``M_jj`` is its sensitivity to its
    own multiplier). The L1 penalty is exact (the soft problem has the hard
    problem's solution whenever that one is feasible) when ``rho`` exceeds the
    hard problem's multipliers (Kerrigan & Maciejowski 2000); the record says
    whether a soft limit gave way.

    Examples
    --------
    >>> import numpy as np
    >>> import previewctl as pc
    >>> servo = pc.models.servomechanism()
    >>> lim = pc.Constraints(servo, u={"u": (-0.5, 0.5)})
    >>> ctrl = pc.design_constrained_preview(servo, Q=20, R=1, horizon=7, constraints=lim)
    >>> res = pc.simulate(servo, ctrl, np.ones(200))
    >>> bool(np.max(np.abs(res.u)) <= 0.5 + 1e-12), round(float(res.y[-1, 0]), 3)
    (True, 1.0)
    """
    check_option("form", form, Form)
    check_option("on_infeasible", on_infeasible, OnInfeasible)
    check_option("backend", backend, Backend)
    if not isinstance(constraints, Constraints):
        raise TypeError(f"constraints must be a previewctl.Constraints, got {type(constraints).__name__}")
    try:
        tol_f = float(tol)
    except (TypeError, ValueError):
        raise ConstraintError(f"tol must be a positive number, got {tol!r}") from None
    if not (math.isfinite(tol_f) and 0.0 < tol_f < 1e-2):
        raise ConstraintError(f"tol must be in (0, 1e-2), got {tol!r}")
    sysm = as_system(system)
    ctrl = design_preview(sysm, Q=Q, R=R, horizon=horizon, form=form, Qx=Qx)
    prob = build_problem(sysm, Q=Q, R=R, horizon=ctrl.horizon, form=form, Qx=Qx)
    qp = build_horizon(ctrl, prob, constraints, tol=tol_f)
    if max_iter is None:
        cap = 4 * qp.rows + 50
    else:
        if isinstance(max_iter, bool) or not isinstance(max_iter, int) or max_iter < 1:
            raise ConstraintError(f"max_iter must be a positive integer, got {max_iter!r}")
        cap = max_iter
    out = ConstrainedPreviewController(
        preview=ctrl,
        constraints=constraints,
        qp=qp,
        max_iter=cap,
        on_infeasible=on_infeasible,
        tol=tol_f,
        backend=backend,
    )
    if estimator is None:
        return out
    from ..estimator.feedback import with_estimator

    return with_estimator(out, estimator)
