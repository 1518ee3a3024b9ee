"""The self-tuning preview controller (estimate the plant online, redesign) as a kind: ``"self_tuning"``."""

from __future__ import annotations

from typing import Any

from ..adaptive import (
    OutputSelfTuningController,
    OutputSelfTuningRuntime,
    SelfTuningController,
    SelfTuningRuntime,
    design_self_tuning,
)
from ..kinds import Kind, Option
from ..options import GammaRule

__all__ = ["KIND"]


def _kernel(rt: Any, plant: Any, sig: Any, choice: Any = "auto") -> Any:
    # the plain loop, with the runtime's redesign and prediction test compiled when the call asks
    # for it (:func:`~previewctl.adaptive.kernels.tiering.self_tuning_compiled`)
    from ..adaptive.kernels import tiering
    from ..simulation.kernels import plain_loop

    if not isinstance(rt, SelfTuningRuntime):
        return None
    if not tiering.self_tuning_compiled(choice, sig.steps) or not rt.compile():
        return None
    return lambda bound: plain_loop(plant, rt, sig, bound)


def _batch_kernel(designs: Any, plants: Any, sig: Any, bound: float) -> Any:
    """Many members at once (``simulate_batch``, campaigns): the lockstep loop of
    :mod:`previewctl.adaptive.kernels.batch_self_tuning`, each member's own redesign checks (the
    controller from outputs member by member)."""
    from ..adaptive.kernels.batch_self_tuning import run
    from ..simulation.kernels.batch import BatchRun

    if not all(isinstance(d, (SelfTuningController, OutputSelfTuningController)) for d in designs):
        raise TypeError("the self-tuning batch kernel runs SelfTuningController or "
                        "OutputSelfTuningController designs")
    rows, first, reasons, _logs = run(plants, list(designs), sig, bound)
    return BatchRun(rows, first, tuple(reasons), None)


def _to_dict(ctrl: SelfTuningController | OutputSelfTuningController) -> dict[str, Any]:
    if isinstance(ctrl, OutputSelfTuningController):
        est = ctrl.estimator
        return {"adaptive": {
            "kind": "self_tuning", "estimates": "transfer function (IV ARX, from u and y)",
            "forgetting": ctrl.forgetting, "redesign_every": ctrl.redesign_every,
            "significance": ctrl.significance, "max_input_ratio": ctrl.max_input_ratio,
            "gamma_rule": ctrl.gamma_rule, "theta0": ctrl.anchor.theta0.tolist(),
        }, "estimator": {"form": est.form, "L": est.L.tolist(), "M": est.M.tolist(),
                         "poles": [[float(z.real), float(z.imag)] for z in est.poles]}}
    return {"adaptive": {
        "kind": "self_tuning", "estimates": "[A B]" if ctrl.model is None else "parameters",
        "forgetting": ctrl.forgetting, "prior_weight": ctrl.prior_weight,
        "redesign_every": ctrl.redesign_every, "window": ctrl.window, "lookahead": ctrl.lookahead,
        "margin": ctrl.margin, "tolerance": ctrl.tolerance, "gamma_rule": ctrl.gamma_rule,
        "early_check": ctrl.early_check, "significance": ctrl.significance, "held_rows": list(ctrl.held_rows),
    }}


KIND = Kind(
    name="self_tuning",
    design=design_self_tuning,
    options=(
        Option.python("model", 'a Parametrization of the plant (from a file: "package.module:NAME"); '
                      "default: the unstructured [A B]", None),
        Option.integers("held_rows", "rows of [A B] held at the design model (unstructured estimate)", ()),
        Option.number("forgetting", 'the estimator\'s forgetting factor, in (0, 1], or "none": 0.995 for the '
                      "state estimate, 1 from outputs", None, positive=True, none=True),
        Option.number("prior_weight", "the weight of the design model as prior", 1e-3, minimum=0.0),
        Option.integer("redesign_every", "samples between two redesign checks", 10, minimum=1),
        Option.integer("window", "samples of the prediction test's window", 100, minimum=1),
        Option.integer("lookahead", "samples the prediction test looks ahead", 20, minimum=1),
        Option.number("margin", "how much better the new model must predict (a fraction)", 0.25, minimum=0.0),
        Option.number("tolerance", "the smallest change of the estimate that counts", 1e-6, minimum=0.0),
        Option.choice("gamma_rule", "gamma infeasible for an estimate: keep the margin, or keep the design",
                      "margin", GammaRule),
        Option.number("early_check", 'significance of the early check (an F-test), or "none"', 0.01,
                      positive=True, none=True),
        Option.number("significance", 'the level at which the data must reject the model in force before a '
                      'redesign (an F-test), or "none"', 0.01, positive=True, none=True),
        Option.internal("estimator", "a KalmanEstimator: identify from u and y, read y only (a TOML file: "
                        "the [estimator] table)", None),
        Option.number("max_input_ratio", "with an estimator: a redesign's peak input on a unit step, at most "
                      "this multiple of the design model's", 4.0, minimum=1.0),
        Option.internal("x0_hat", "with an estimator: the filter's prior estimate x(0|-1) (a TOML file: "
                        "[estimator] x0_hat)", None),
    ),
    types=(SelfTuningController, SelfTuningRuntime, OutputSelfTuningController, OutputSelfTuningRuntime),
    takes_estimator=True,
    kernel=_kernel,
    batch=True,
    batch_kernel=_batch_kernel,
    preview=lambda ctrl: ctrl.initial,
    preview_gains=lambda ctrl, K: (ctrl.initial.Kd, float(ctrl.system.dt)),
    describe=lambda ctrl: ("self-tuning preview control from the outputs (a Kalman filter, the transfer "
                           "function identified from u and y), redesigning the "
                           if isinstance(ctrl, OutputSelfTuningController)
                           else "self-tuning preview control, redesigning the "),
    to_dict=_to_dict,
    figures=("redesigned_gains",),
    adaptive=True,
    doc="the self-tuning preview controller: online estimation of the plant and redesign",
)
