"""Output feedback (a state-feedback design read through a Kalman filter) as a kind: ``"output_feedback"``.

The design is :func:`previewctl.estimator.with_estimator` (``estimator=`` on
:func:`~previewctl.design_preview`, :func:`~previewctl.design_apc` and
:func:`~previewctl.design_mrac`); its runtime reads ``y`` only
(``reads_state = False``: :func:`~previewctl.simulate` hands it no state).

The loop's spectral radius is that of the true loop, plant and filter and law
together: on the design model it is the larger of the state-feedback loop's
and the filter's (the separation principle, tested), on another plant it is
not, and it is computed from the whole loop
:math:`z = [x_p;\\ \\hat x(k|k-1);\\ s(k-1)]` (:func:`loop_matrix`).
"""

from __future__ import annotations

from typing import Any

import numpy as np

from .._validation import FloatArray
from ..design import PreviewController
from ..estimator import OutputFeedbackController, OutputFeedbackRuntime, with_estimator
from ..estimator.feedback import law_on_estimate, signal_layout
from ..kinds import REQUIRED, Kind, Option, kind_of
from ..options import DisturbanceEntry, IntegrateSource
from ..system import DiscreteSystem

__all__ = ["KIND", "loop_matrix"]


def _design(obj: Any) -> OutputFeedbackController:
    return obj if isinstance(obj, OutputFeedbackController) else obj.design


def _feedback(inner: Any) -> tuple[FloatArray, FloatArray | None] | None:
    """The fixed feedback gains ``(Kx, Ki)`` of the law inside, or ``None`` (an adapting law)."""
    if isinstance(inner, PreviewController):
        return inner.Kx, inner.Ki
    fixed = getattr(inner, "fixed_feedback", None)
    return fixed() if callable(fixed) else None


def loop_matrix(design: OutputFeedbackController, plant: DiscreteSystem) -> FloatArray | None:
    """The state matrix of ``plant`` under ``design`` (reference and disturbances zero), or ``None``.

    The state is ``[x_p; x(k|k-1); s(k-1)]`` (the error sum in the integral
    form only; with ``integrate="filtered"`` also the low-passed innovation
    ``e_bar(k-1)``). ``None`` when the law adapts its feedback, or when the plant
    or the estimator's model has a direct feedthrough ``D``. One sample of the
    controller is :func:`~previewctl.estimator.feedback.law_on_estimate`, the
    runtime's own equations.
    """
    gains = _feedback(design.controller)
    est = design.estimator
    model = est.system
    if gains is None or np.any(plant.D) or np.any(model.D):
        return None
    Kx, Ki = gains
    ne, p, m = est.n, plant.p, plant.m
    ns = design.sum_size(Ki)  # s(k-1), and e_bar(k-1) with integrate="filtered"
    Kd = getattr(design.controller, "Kd", None)  # only the output-disturbance shift reads it at r = 0
    sel, W = signal_layout([("xp", plant.n), ("xe", ne), ("s", ns)])
    y = plant.C @ sel("xp", plant.n)
    zero = np.zeros((p, W))
    xf, e, s_new, u = law_on_estimate(
        design, (Kx, Ki, np.zeros((1, m, p)) if Kd is None else np.asarray(Kd), None),
        xe=sel("xe", ne), y=y, s_prev=sel("s", ns) if ns else None, r_at=lambda i: zero)
    rows = [plant.A @ sel("xp", plant.n) + plant.B @ u,
            model.A @ xf + model.B @ u + est.cross_gain @ e]   # (K6)
    if s_new is not None:
        rows.append(s_new)
    return np.vstack(rows)


def _radius(rt: Any, plant: Any) -> float | None:
    if not isinstance(plant, DiscreteSystem):
        return None
    F = loop_matrix(_design(rt), plant)
    return None if F is None else float(np.max(np.abs(np.linalg.eigvals(F)))) if F.size else 0.0


def _inner(ctrl: OutputFeedbackController) -> Kind:
    kind = kind_of(ctrl.controller)
    assert kind is not None  # with_estimator checked it
    return kind


def _limits(ctrl: OutputFeedbackController, steps: int) -> Any:
    """The inner design's limits (its kind's ``limits`` hook), drawn on the figures as its own."""
    hook = _inner(ctrl).limits
    return () if hook is None else hook(ctrl.controller, steps)


def _preview(ctrl: OutputFeedbackController) -> Any:
    hook = _inner(ctrl).preview
    return None if hook is None else hook(ctrl.controller)


def _describe(ctrl: OutputFeedbackController) -> str:
    inner = _inner(ctrl)
    head = inner.describe(ctrl.controller) if inner.describe is not None else ""
    return f"output feedback (a Kalman filter, {ctrl.form} form) of {head or 'the '}"


def _to_dict(ctrl: OutputFeedbackController) -> dict[str, Any]:
    inner = _inner(ctrl)
    est = ctrl.estimator
    out = inner.to_dict(ctrl.controller) if inner.to_dict is not None else {}
    return out | {"reads_through_estimator": inner.name, "estimator": {
        "form": est.form, "L": est.L.tolist(), "M": est.M.tolist(),
        "poles": [[float(z.real), float(z.imag)] for z in est.poles],
        "disturbance": ctrl.disturbance, "channels": list(ctrl.channels), "integrate": ctrl.integrate,
    }}


KIND = Kind(
    name="output_feedback",
    design=with_estimator,
    bundle=(),
    options=(
        Option.internal("estimator", "the KalmanEstimator (design_kalman)", REQUIRED),
        Option.choice("disturbance", 'the estimator\'s extra states: "input" or "output" disturbances',
                      None, DisturbanceEntry),
        Option.integers("channels", "the inputs or outputs those states act on (default: all)", None),
        Option.array("x0_hat", "the prior estimate x(0|-1) (default zero)", None),
        Option.choice("integrate", 'what the error sum adds up: the measured y ("measurement"), the '
                      'filter\'s output C x_hat ("estimate"), C x_hat plus the low-passed residual '
                      '("filtered"), or "auto" (the estimate with p disturbance states, else filtered)',
                      "auto", IntegrateSource),
    ),
    types=(OutputFeedbackController, OutputFeedbackRuntime),
    radius=_radius,
    preview=_preview,
    preview_gains=lambda ctrl, K: _inner(ctrl).preview_gains(ctrl.controller, K),  # type: ignore[misc]
    describe=_describe,
    to_dict=_to_dict,
    limits=_limits,
    reads_state=False,
    wraps=True,
    doc="a state-feedback design read through a Kalman filter (certainty equivalence)",
)
