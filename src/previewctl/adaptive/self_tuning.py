"""The self-tuning (certainty-equivalence) preview controller: :func:`design_self_tuning`.

The indirect route to adaptive preview control: estimate the plant online,
and redesign the preview controller on the estimate with the library's own
design (:func:`~previewctl.design_preview`: LQ or H-infinity, either form,
disturbance preview). Where the direct laws of :func:`~previewctl.design_apc`
adapt gains toward copying a nominal loop and never see ``Q``, ``R`` or
``gamma``, this controller aims at the true plant's optimal preview
controller, the design a user would have made had they known the plant.

Per sample ``k`` (:class:`SelfTuningRuntime`):

1. learn: the estimator (:mod:`previewctl.adaptive.estimation`) takes
   ``x(k) = A x(k-1) + B u(k-1) + E d(k-1)`` with the measured state and the
   input the plant **received** (``applied(u)``, after saturation; the
   commanded ``u`` when nobody calls it), and records the one-step prediction
   error of the model in force;
2. every ``redesign_every`` samples, *consider* a redesign on the estimate,
   with the safeguards below; a redesign that passes them takes effect at once;
3. control with the gains in force. In the integral form the law runs in
   velocity form, ``u(k) = u(k-1) + du(k)`` with ``u(k-1)`` the applied input
   (:class:`~previewctl.runtime.IncrementalPreviewRuntime`'s increments), so a
   gain change moves only future increments: no bump, and integral action
   without wind-up under saturation. Started with the positional offset, it
   equals the fixed positional law to round-off while no redesign happens and
   the input is not saturated. The plain form has no integrator and runs the
   positional law (a gain change can step ``u`` there).

The safeguards (the defaults are the safe ones: a controller built with the
design arguments only may never redesign at all on a plant its design model
describes well):

- **evidence of mismatch**: the model in force must mispredict the recent
  window: its ``lookahead``-step prediction error (:func:`~previewctl.adaptive.
  estimation.lookahead_error`, states scaled by their window RMS) must exceed
  ``tolerance`` times the window's signal energy;
- **a better model**: the estimate must predict the same window ``lookahead``
  steps ahead better than the model in force by the factor ``1 - margin``.
  Multi-step prediction rejects the least-squares bias that measurement noise
  on the state causes (errors in variables), which a one-step test would
  accept;
- **early, to restore stability**: before the window is full (from
  ``lookahead + n + m + 1`` samples on), the two tests above run on the
  samples so far, an F-test with delayed instruments
  (:func:`~previewctl.adaptive.estimation.f_test`) must reject "the model in
  force is the plant" at the level ``early_check`` (default 0.01; ``None``
  waits for the full window), and the gains in force must not stabilize the
  estimate (core closed loop of spectral radius >= 1). The instruments
  ``phi(t - 2)`` are free of the measurement noise in the errors, so noise
  alone passes the test at most at that rate; a plant the design
  destabilizes is caught within a few dozen samples, and a stable mismatch
  waits for the full window (an estimate from a few excited samples among
  many noisy ones is worse than the nominal design there);
- **a design that exists**: the estimate must pass the design's existence
  checks; otherwise the last good gains stay in force. A redesign takes the
  fast path (:func:`~previewctl.design.preview.fast_design`): the existence
  certificate of the Riccati solution (a residual at round-off and a stable
  closed loop make it the stabilizing solution, which implies the
  assumptions) instead of the separate rank tests, Newton's method
  warm-started from the design in force; the same gains as
  :func:`~previewctl.design_preview` on the estimate, and when the fast path
  fails the checked route decides (with its assumption checks and errors). For an H-infinity
  design whose ``gamma`` is infeasible on the estimate, ``gamma_rule="margin"``
  (default) redesigns at the same margin over the estimate's minimal gamma
  as ``gamma`` has over the design model's; ``"keep"`` skips the redesign;
- **bounded learning**: the regularized forgetting keeps the covariance below
  the prior's, so long holds cannot wind it up and no estimate bursts.

Records (``res.<name>`` after :func:`~previewctl.simulate`): ``estimate``
(the estimated ``[A B]``, or ``theta`` for a :class:`~previewctl.adaptive.
estimation.Parametrization`), ``model_in_force`` (the same for the model the
gains were designed on), ``gains`` (the gains in force ``[Kx, Ki, Kd[1..h]]``
flattened like :func:`~previewctl.design_apc`'s regressor gains), ``gamma``
(the level in force; NaN for LQ), ``redesign`` (a code per sample,
:data:`REDESIGN_CODES`), ``prediction_error`` (the model in force's one-step
error of ``x(k)``).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any, Literal, get_args, overload

import numpy as np

from .._docs import accepts_models
from .._validation import FloatArray, vector, window
from ..design.augmentation import PreviewProblem, build_problem
from ..design.controller import PreviewController
from ..design.preview import (
    CompiledGains,
    compiled_gains,
    core_matrices,
    design_preview,
    fast_design,
    rebuild_problem,
)
from ..design.solution import Infeasible, spectral_radius
from ..design.spec import PreviewSpec
from ..design.structured import core_game
from ..errors import DesignError, InfeasibleGammaError
from ..estimator import KalmanEstimator
from ..interop import as_system
from ..options import GammaRule, check_option
from ..runtime import RuntimeBase, state_given
from ..system import DiscreteSystem
from ._preview_law import preview_law
from .estimation import (
    ParameterEstimator,
    Parametrization,
    RegularizedRLS,
    check_forgetting,
    f_test,
    lookahead_error,
)
from .output_tuning import OutputSelfTuningController, design_output_self_tuning

__all__ = [
    "REDESIGN_CODES",
    "SelfTuningController",
    "SelfTuningRuntime",
    "design_self_tuning",
    "redesign_log",
]

GAMMA_RULES: tuple[str, ...] = get_args(GammaRule)
#: the default forgetting factor of the state estimate (memory about 200 samples)
STATE_FORGETTING = 0.995
#: the default forgetting factor of the estimate from outputs (none: its precision grows; docs/adaptive.md)
OUTPUT_FORGETTING = 1.0

#: ``res.redesign[k]``: what the check at sample ``k`` decided (0: no check at ``k``)
REDESIGN_CODES: dict[int, str] = {
    0: "no check at this sample",
    1: "redesigned on the estimate",
    2: "skipped: the model in force predicts the recent data (no evidence of mismatch)",
    3: "skipped: the estimate does not predict the recent data better by the margin",
    4: "skipped: no design exists for the estimate (assumptions or Riccati checks failed)",
    5: "skipped: gamma is infeasible for the estimate (gamma_rule='keep' or no feasible level)",
    6: "skipped: not enough data yet (fewer samples than the window, or than the early check needs; from "
       "outputs: no model determined yet, or none that describes the data; the log names the model)",
    7: "skipped: early check (window not full): no significant mismatch of the model in force (F-test)",
    8: "skipped: early check (window not full): the gains in force stabilize the estimate",
    9: "skipped: the data do not reject the model in force at the significance level (F-test; from outputs, "
       "the F-test of the gain or channel-gain model or the Wald test of the output-error or ARX model, "
       "as the log says)",
    10: "skipped: the new gains and filter are unstable on a model the data cannot reject (from outputs; "
        "the log names the model that decided)",
    11: "skipped: the new design's peak input exceeds max_input_ratio times the design model's "
        "(from outputs)",
}


@dataclass(frozen=True, eq=False, repr=False)
class SelfTuningController:
    """A self-tuning preview controller design (:func:`design_self_tuning`).

    Attributes
    ----------
    system : DiscreteSystem
        The design model (the estimator's prior).
    initial : PreviewController
        The preview design of the design model: the gains in force until the
        first redesign.
    Q, R, horizon, gamma, form, Qx, preview_disturbance, method
        The design arguments every redesign uses (``gamma`` the nominal level).
    model : Parametrization or None
        ``None``: the unstructured ``[A B]`` is estimated.
    held_rows : tuple of int
        Rows of ``[A B]`` held at the design model (unstructured estimate).
    forgetting, prior_weight, redesign_every, window, lookahead, margin, tolerance, early_check
        The estimator and the safeguards (:func:`design_self_tuning`).
    gamma_rule : {"margin", "keep"}
    gamma_margin : float or None
        ``gamma / gamma_min`` of the design model (H-infinity only).
    """

    system: DiscreteSystem
    initial: PreviewController
    Q: Any
    R: Any
    horizon: int
    gamma: float | None
    form: str
    Qx: Any
    preview_disturbance: bool
    method: str
    model: Parametrization | None
    held_rows: tuple[int, ...]
    forgetting: float
    prior_weight: float
    redesign_every: int
    window: int
    lookahead: int
    margin: float
    tolerance: float
    gamma_rule: str
    gamma_margin: float | None
    early_check: float | None = 0.01
    significance: float | None = 0.01

    @property
    def m(self) -> int:
        return self.system.m

    def __repr__(self) -> str:
        est = "[A B]" if self.model is None else f"theta ({self.model.size} parameters)"
        kind = "LQ" if self.gamma is None else f"H-infinity gamma={self.gamma:g}"
        return (
            f"SelfTuningController({kind}, form={self.form!r}, horizon={self.horizon}, estimates {est}, "
            f"forgetting={self.forgetting}, redesign_every={self.redesign_every})"
        )

    def runtime(self) -> SelfTuningRuntime:
        """A fresh runtime controller (for :func:`previewctl.simulate` or your own loop)."""
        return SelfTuningRuntime(self)

    @property
    def spec(self) -> PreviewSpec:
        """The design bundle every redesign uses (``gamma`` the nominal level)."""
        return PreviewSpec(Q=self.Q, R=self.R, horizon=self.horizon, gamma=self.gamma,
                           form=self.form, method=self.method, Qx=self.Qx,  # type: ignore[arg-type]
                           preview_disturbance=self.preview_disturbance)

    def redesign(self, system: DiscreteSystem, gamma: float | None = None) -> PreviewController:
        """The preview design of ``system`` with this controller's design arguments."""
        return self.spec.design(system, gamma=self.gamma if gamma is None else gamma)


def _positive_int(name: str, value: Any, low: int = 1) -> int:
    if isinstance(value, bool) or not isinstance(value, (int, np.integer)) or value < low:
        raise ValueError(f"{name} must be an integer >= {low}, got {value!r}")
    return int(value)


def _fraction(name: str, value: Any) -> float:
    real = isinstance(value, (int, float, np.floating)) and not isinstance(value, bool)
    v = float(value) if real else math.nan
    if not 0.0 <= v < 1.0:
        raise ValueError(f"{name} must be a number in [0, 1), got {value!r}")
    return v


@overload
def design_self_tuning(
    system: Any,
    *,
    Q: Any,
    R: Any,
    horizon: int,
    gamma: float | None = None,
    form: Literal["plain", "integral"] = "integral",
    Qx: Any = None,
    preview_disturbance: bool = False,
    method: Literal["structured", "augmented"] = "structured",
    model: Parametrization | None = None,
    held_rows: Any = (),
    forgetting: float | None = None,
    prior_weight: float = 1e-3,
    redesign_every: int = 10,
    window: int = 100,
    lookahead: int = 20,
    margin: float = 0.25,
    tolerance: float = 1e-6,
    gamma_rule: GammaRule = "margin",
    early_check: float | None = 0.01,
    significance: float | None = 0.01,
    estimator: None = None,
    max_input_ratio: float = 4.0,
    x0_hat: Any = None,
) -> SelfTuningController: ...


@overload
def design_self_tuning(
    system: Any,
    *,
    Q: Any,
    R: Any,
    horizon: int,
    gamma: float | None = None,
    form: Literal["plain", "integral"] = "integral",
    Qx: Any = None,
    preview_disturbance: bool = False,
    method: Literal["structured", "augmented"] = "structured",
    model: Parametrization | None = None,
    held_rows: Any = (),
    forgetting: float | None = None,
    prior_weight: float = 1e-3,
    redesign_every: int = 10,
    window: int = 100,
    lookahead: int = 20,
    margin: float = 0.25,
    tolerance: float = 1e-6,
    gamma_rule: GammaRule = "margin",
    early_check: float | None = 0.01,
    significance: float | None = 0.01,
    estimator: KalmanEstimator,
    max_input_ratio: float = 4.0,
    x0_hat: Any = None,
) -> OutputSelfTuningController: ...


@accepts_models
def design_self_tuning(
    system: Any,
    *,
    Q: Any,
    R: Any,
    horizon: int,
    gamma: float | None = None,
    form: Literal["plain", "integral"] = "integral",
    Qx: Any = None,
    preview_disturbance: bool = False,
    method: Literal["structured", "augmented"] = "structured",
    model: Parametrization | None = None,
    held_rows: Any = (),
    forgetting: float | None = None,
    prior_weight: float = 1e-3,
    redesign_every: int = 10,
    window: int = 100,
    lookahead: int = 20,
    margin: float = 0.25,
    tolerance: float = 1e-6,
    gamma_rule: GammaRule = "margin",
    early_check: float | None = 0.01,
    significance: float | None = 0.01,
    estimator: Any = None,
    max_input_ratio: float = 4.0,
    x0_hat: Any = None,
) -> SelfTuningController | OutputSelfTuningController:
    """A self-tuning (certainty-equivalence) preview controller.

    The preview design of :func:`~previewctl.design_preview` redesigned
    online on an estimate of the plant; see the module docstring for the
    loop, the safeguards and the records, and ``docs/adaptive.md`` for the
    choices.

    Parameters
    ----------
    system : DiscreteSystem or discrete-time LTI model
        The design model, eq (1), the first design and the estimator's
        prior:
        {accepted models}
    Q, R, horizon, gamma, form, Qx, preview_disturbance, method
        As in :func:`~previewctl.design_preview`; every redesign uses them.
    model : Parametrization, optional
        Estimate these physical parameters instead of the unstructured
        ``[A B]``; ``model.build(model.theta0)`` must be ``system``.
    held_rows : sequence of int
        Rows of ``[A B]`` known exactly (unstructured estimate only).
    forgetting : float in (0, 1], optional
        ``lambda`` of the estimator (memory about ``1/(1-lambda)`` samples).
        ``None``: 0.995 for the state estimate (``STATE_FORGETTING``), 1 (no
        forgetting: a time-invariant plant, whose estimate keeps getting more
        precise) with ``estimator`` (``OUTPUT_FORGETTING``).
    prior_weight : float > 0
        ``w`` of the prior information ``H_0 = w I`` (``[A B]``; for a
        parametrization ``w`` times the identity in relative parameter units,
        ``H_0 = w diag(1/theta0^2)``).
    redesign_every : int >= 1
        Samples between redesign checks.
    window, lookahead : int
        The validation window (samples kept) and the prediction length of the
        safeguards, ``lookahead < window``.
    margin : float in [0, 1)
        The estimate must predict the window better than the model in force
        by the factor ``1 - margin``.
    tolerance : float >= 0
        The model in force's prediction error must exceed ``tolerance`` times
        the window's signal energy before any redesign.
    gamma_rule : {"margin", "keep"}
        What to do when ``gamma`` is infeasible for an estimate.
    early_check : float in (0, 1) or None
        Before the window is full, the checks run on the samples so far (from
        ``lookahead + n + m + 1`` of them) with two more safeguards: an F-test
        (:func:`~previewctl.adaptive.estimation.f_test`) of "the model in force
        is the plant" must reject at this significance level, and the gains in
        force must not stabilize the estimate (an early redesign restores
        stability; a stable mismatch waits for the full window). ``None``: no
        check before the window is full.
    significance : float in (0, 1) or None
        With the window full, the first redesign (the one that replaces the
        design model's gains) also needs the same F-test to reject "the design
        model is the plant" at this level: evidence of mismatch at a stated
        confidence, valid under measurement noise on the state (its
        instruments are free of that noise), where the in-sample lookahead
        comparison alone lets an estimate fitted to the noise win (a lightly
        damped chain with noise std 0.01 on its state redesigned in 6 of 10
        draws on the exact plant, with up to 4.8x the fixed design's IAE).
        Once the data have rejected the design model, later redesigns refine
        the estimate without it (requiring it of each intermediate model in
        force stalled a mismatched chain at 1.30x the oracle). ``None``: no
        test (the behaviour before). With ``estimator``: the level of the Wald
        tests (I5) of the model in force against the IV estimate over the whole
        run (the ``j``-th at ``6 significance / (pi^2 j^2)``), and of the
        confidence ellipsoid the new gains must be stable on (required).
    estimator : KalmanEstimator, optional
        From :func:`~previewctl.design_kalman` on ``system``: the controller
        then reads the measured ``y`` only (``step(None, y, r_window)``),
        identifies the plant's transfer function from ``u`` and ``y`` (a gain,
        output-error or instrumental-variable ARX model with one input and one
        output; a channel-gain or output-error model with several, or with a
        known disturbance input), and redesigns the preview gains and the
        filter on it (an
        :class:`~previewctl.adaptive.output_tuning.OutputSelfTuningController`;
        ``docs/adaptive.md`` section 6). ``forgetting``, ``redesign_every``,
        ``significance`` and ``gamma_rule`` apply; ``model``, ``held_rows``,
        ``window``, ``lookahead``, ``margin``, ``tolerance``,
        ``prior_weight`` and ``early_check`` are the state estimate's.
    max_input_ratio : float >= 1
        With ``estimator``: a redesign's peak input on a unit step of its own
        model may be at most this multiple of the design model's.
    x0_hat : array_like, optional
        With ``estimator``: the filter's prior estimate ``x(0|-1)`` (zero).

    Returns
    -------
    SelfTuningController or OutputSelfTuningController

    Raises
    ------
    DesignError
        The design model itself has no preview design.
    ValueError
        Bad estimator settings (naming the argument), or a parametrization
        whose model at ``theta0`` differs from ``system``, or an
        ``estimator`` designed on another model.
    ShapeError
        With ``estimator``: a filter of another size, or a design model with
        a feedthrough ``D``.

    Examples
    --------
    >>> import numpy as np
    >>> import previewctl as pc
    >>> servo = pc.models.servomechanism()
    >>> st = pc.design_self_tuning(servo, Q=20, R=1, horizon=7)
    >>> true = pc.models.servomechanism(stiffness=2.5)            # the plant is stiffer
    >>> r = np.tile(np.r_[np.zeros(100), np.ones(100)], 10)
    >>> res = pc.simulate(true, st, r)
    >>> bool((res.redesign == 1).any())                             # it redesigned on the estimate
    True
    """
    sysm = as_system(system)
    check_option("gamma_rule", gamma_rule, GammaRule)
    lam = check_forgetting(
        (STATE_FORGETTING if estimator is None else OUTPUT_FORGETTING) if forgetting is None else forgetting)
    if isinstance(prior_weight, bool) or not isinstance(prior_weight, (int, float)) or not prior_weight > 0:
        raise ValueError(f"prior_weight must be a positive number, got {prior_weight!r}")
    every = _positive_int("redesign_every", redesign_every)
    win = _positive_int("window", window, 2)
    ahead = _positive_int("lookahead", lookahead)
    if ahead >= win:
        raise ValueError(f"lookahead must be smaller than window ({win}), got {ahead}")
    marg = _fraction("margin", margin)
    if isinstance(tolerance, bool) or not isinstance(tolerance, (int, float)) or not tolerance >= 0:
        raise ValueError(f"tolerance must be a non-negative number, got {tolerance!r}")
    if significance is not None:
        real = isinstance(significance, (int, float, np.floating)) and not isinstance(significance, bool)
        if not (real and 0.0 < float(significance) < 1.0):
            raise ValueError(f"significance must be a level in (0, 1) or None, got {significance!r}")
        significance = float(significance)
    if early_check is not None:
        real = isinstance(early_check, (int, float, np.floating)) and not isinstance(early_check, bool)
        if not (real and 0.0 < float(early_check) < 1.0):
            raise ValueError(
                f"early_check must be a significance level in (0, 1) or None, got {early_check!r}"
            )
        early_check = float(early_check)
    rows = tuple(int(i) for i in np.atleast_1d(np.asarray(held_rows, dtype=int))) if len(held_rows) else ()
    if any(not 0 <= i < sysm.n for i in rows):
        raise ValueError(f"held_rows must be state indices in 0..{sysm.n - 1}, got {list(rows)}")
    if estimator is not None and (model is not None or rows):
        raise ValueError("model and held_rows are for the state-measuring estimate; with an estimator the "
                         "transfer function is identified from u and y (leave them out)")
    if estimator is None and x0_hat is not None:
        raise ValueError("x0_hat is the Kalman filter's prior estimate: it needs estimator=")
    if model is not None:
        if not isinstance(model, Parametrization):
            raise TypeError(f"model must be a Parametrization or None, got {type(model).__name__}")
        if rows:
            raise ValueError("held_rows is for the unstructured estimate; a Parametrization fixes its own")
        _check_parametrization(model, sysm)
    initial = design_preview(
        sysm, Q=Q, R=R, horizon=horizon, gamma=gamma, form=form, method=method, Qx=Qx,
        preview_disturbance=preview_disturbance,
    )
    g_margin = None
    if gamma is not None:
        # the minimal gamma of this very design problem: the whole bundle, Qx and preview_disturbance too
        bundle = PreviewSpec(Q=Q, R=R, horizon=horizon, form=form, Qx=Qx,
                             preview_disturbance=preview_disturbance)
        g_margin = float(gamma) / bundle.minimal_gamma(sysm, rtol=1e-4)
    if estimator is not None:
        spec = PreviewSpec(Q=Q, R=R, horizon=horizon, gamma=initial.gamma, form=form, method=method,
                           Qx=Qx, preview_disturbance=preview_disturbance)
        return design_output_self_tuning(
            sysm, initial=initial, spec=spec, gamma_margin=g_margin, estimator=estimator, forgetting=lam,
            redesign_every=every, significance=significance, max_input_ratio=max_input_ratio,
            gamma_rule=gamma_rule, x0_hat=x0_hat)
    return SelfTuningController(
        system=sysm, initial=initial, Q=Q, R=R, horizon=initial.horizon, gamma=initial.gamma, form=form,
        Qx=Qx, preview_disturbance=preview_disturbance, method=method, model=model, held_rows=rows,
        forgetting=lam, prior_weight=float(prior_weight), redesign_every=every, window=win, lookahead=ahead,
        margin=marg, tolerance=float(tolerance), gamma_rule=gamma_rule, gamma_margin=g_margin,
        early_check=early_check, significance=significance,
    )


def _check_parametrization(model: Parametrization, sysm: DiscreteSystem) -> None:
    s0 = model.system(model.theta0)
    if (s0.n, s0.m, s0.p, s0.l) != (sysm.n, sysm.m, sysm.p, sysm.l):
        raise ValueError(
            f"the parametrization's model at theta0 has sizes (n, m, p, l) = {(s0.n, s0.m, s0.p, s0.l)}, "
            f"the design system {(sysm.n, sysm.m, sysm.p, sysm.l)}"
        )
    if not math.isclose(s0.dt, sysm.dt, rel_tol=1e-9):
        raise ValueError(
            f"the parametrization's model samples at dt = {s0.dt:g}, the design system at {sysm.dt:g}"
        )
    ref = np.hstack([sysm.A, sysm.B])
    miss = float(np.abs(np.hstack([s0.A, s0.B]) - ref).max())
    if miss > 1e-8 * max(float(np.abs(ref).max()), 1.0):
        raise ValueError(
            f"the parametrization's model at theta0 differs from the design system by {miss:.3g} in [A B]: "
            "theta0 must describe the design model"
        )


def _row(Kx: FloatArray, Ki: FloatArray | None, Kd: FloatArray, Kdist: FloatArray | None) -> FloatArray:
    """The gains ``[Kx, Ki, Kd[0..h], Kdist[0..h]]`` flattened (``Ki``, ``Kdist`` when present)."""
    parts = [Kx] + ([Ki] if Ki is not None else []) + [np.hstack(list(Kd))]
    if Kdist is not None:
        parts.append(np.hstack(list(Kdist)))
    return np.hstack(parts)


def _gains_row(ctrl: PreviewController) -> FloatArray:
    """:func:`_row` of a controller: what ``res.gains`` records."""
    return _row(ctrl.Kx, ctrl.Ki, np.asarray(ctrl.Kd), ctrl.Kdist)


class SelfTuningRuntime(RuntimeBase):
    """The self-tuning preview controller at run time (see the module docstring).

    Drive it from your own loop like any runtime: :meth:`reset`, then per
    sample :meth:`step` and, if the plant may receive another input than the
    one returned (saturation, a rate limit, a manual override), :meth:`applied`
    with the input it really received.

    Attributes
    ----------
    controller : PreviewController
        The design in force.
    log : list of (int, int, str)
        ``(k, code, detail)`` of every redesign check.
    """

    def __init__(self, design: SelfTuningController) -> None:
        self.design = design
        sysm = design.system
        self.horizon, self.n, self.m, self.p, self.l = design.horizon, sysm.n, sysm.m, sysm.p, sysm.l
        self.dt: float | None = float(sysm.dt)
        self._integral = design.form == "integral"
        self._uses_d = design.initial.Kdist is not None
        self._theta0 = np.hstack([sysm.A, sysm.B])
        if design.model is None:
            self._est: RegularizedRLS | ParameterEstimator = RegularizedRLS(
                self._theta0, forgetting=design.forgetting,
                prior=design.prior_weight * np.eye(sysm.n + sysm.m), held=design.held_rows,
            )
            self._test_rows = [i for i in range(sysm.n) if i not in design.held_rows]
        else:
            th0 = np.where(design.model.theta0 != 0.0, design.model.theta0, 1.0)
            self._est = ParameterEstimator(
                design.model, forgetting=design.forgetting, prior=design.prior_weight * np.diag(1.0 / th0**2)
            )
            self._test_rows = list(range(sysm.n))
        # the early check needs lookahead + (n + m) + 1 transitions: at least n + m + 2 starts for
        # the multi-step test and more one-step residuals than parameters per state for the F-test
        self._early_min = design.lookahead + sysm.n + sysm.m + 1
        # the design model's problem, rebuilt for each estimate (the fast redesign path, and the core
        # closed loop of the early check)
        self._template: PreviewProblem = build_problem(
            sysm, Q=design.Q, R=design.R, horizon=design.horizon, form=design.form,  # type: ignore[arg-type]
            Qx=design.Qx, preview_disturbance=design.preview_disturbance,
        )
        self._fast = design.method == "structured"
        self._compiled = False  # compile() succeeded: compiled redesigns and prediction tests
        self._test_c: Any = None  # the compiled prediction test, after compile()
        self._lean: tuple[Any, Any] | None = None  # the compiled (learn, law) after compile()
        self._controller: PreviewController | None = None
        self._pending: CompiledGains | None = None
        # the warm start of the first redesign's Riccati solve: the design model's core solution (LQ), or
        # its core game solution X_0 (H-infinity)
        self._warm0: FloatArray | None = np.asarray(design.initial.P)
        if design.gamma is not None:
            try:
                self._warm0 = core_game(self._template, design.gamma).X
            except Infeasible:  # cannot happen for a design that exists; then the first redesign is cold
                self._warm0 = None
        self._zero_n = np.zeros(sysm.n)
        self._zero_m = np.zeros(sysm.m)  # the law's disturbance terms without a previewed disturbance
        self._no_w = np.zeros((0, sysm.n))  # the compiled prediction test's "no known terms"
        # the next check's prediction test of the model in force, when computed outside (the batched
        # kernel, for every member at once: adaptive.kernels.batch_self_tuning); used once
        self._j_force: float | None = None
        self.reset()

    def __repr__(self) -> str:
        return f"SelfTuningRuntime({self.design!r})"

    # -- state ------------------------------------------------------------------
    def reset(self) -> None:
        d = self.design
        n, m = self.n, self.m
        self._est.reset()
        # warm start of the next redesign's Riccati solve (the core solution of the design in force)
        self._warm: FloatArray | None = self._warm0
        self._set_controller(d.initial, self._theta0.copy(), d.gamma)
        self._departed = False  # a redesign has replaced the design model's gains
        W = d.window + 1
        # a ring of the last W transitions [x(k-1), u(k-1), E d(k-1)], stored twice so that the
        # newest W rows are always the contiguous slice [pos, pos + W)
        self._W = W
        self._buf = np.zeros((2 * W, 2 * n + m))
        self._ring = np.array([0, 0, W], dtype=np.int64)  # [pos, filled, W]: the compiled step's too
        self._k = 0
        self._phi = np.zeros(n + m)
        self._x_prev = np.zeros(n)
        self._r_prev = np.zeros(self.p)
        self._d_prev = np.zeros(self.l)
        self._u_last = np.zeros(m)
        self._esum = np.zeros(self.p)
        self._rec: dict[str, Any] = {}
        self._failed: tuple[FloatArray, int] | None = None
        self._why = ""
        self.log: list[tuple[int, int, str]] = []

    @property
    def controller(self) -> PreviewController:
        """The design in force (built on first access after a compiled redesign)."""
        if self._controller is None:
            assert self._pending is not None
            self._controller = self._pending.controller()
            self._pending = None
        return self._controller

    def _set_controller(
        self, ctrl: PreviewController | CompiledGains, ab: FloatArray, gamma: float | None
    ) -> None:
        """Put a design in force: a controller, or a compiled redesign (controller built on demand)."""
        if isinstance(ctrl, CompiledGains):
            self._controller, self._pending = None, ctrl
        else:
            self._controller, self._pending = ctrl, None
        n, p = self.n, self.p
        self._AB_f = np.array(ab, dtype=float)
        self._A_f, self._B_f = self._AB_f[:, :n], self._AB_f[:, n:]
        self._gamma_f = math.nan if gamma is None else float(gamma)
        Kx, Ki, Kd, Kdist = ctrl.Kx, ctrl.Ki, np.asarray(ctrl.Kd), ctrl.Kdist
        self._Kdist = Kdist
        self._K_core = np.hstack([Ki, Kx]) if Ki is not None else np.asarray(Kx)
        self._gains = _row(Kx, Ki, Kd, Kdist)
        # the law as one product: [Kx, Ki, Kd[0..h]] (integral) or [Kx, Kd[0..h]] (plain), row-major
        h1 = self.horizon + 1
        kd = np.array(Kd.transpose(1, 0, 2).reshape(self.m, h1 * p), dtype=float, order="C")  # a copy
        self._Kd_flat = kd
        self._K_law = np.hstack([Kx, Ki, kd]) if Ki is not None else np.hstack([Kx, kd])
        # what the gains were designed on: [A B], or theta for a parametrization
        est = self._est
        self._model_params = est.theta.copy() if isinstance(est, ParameterEstimator) else ab.copy()

    def compile(self) -> bool:
        """Run the redesigns, the prediction tests and the step compiled with numba from now on.

        A redesign then runs :func:`previewctl.design._compiled.redesign` (Newton's
        method warm-started from the design in force and the structured
        recursions, in loops: some 0.1 ms where the numpy fast path takes 1-2 ms
        on the servo), the safeguards' prediction test
        :func:`previewctl.adaptive._self_tuning_compiled.lookahead_error`, and, for
        the unstructured estimate of a plant without a disturbance input, the
        per-sample learning and law (``learn`` and ``law`` of that module). The
        compiled design is accepted only when it is certain (its Riccati residual
        at round-off, every existence condition with a safety band); otherwise
        the numpy route decides, so which redesigns happen and the gains they give
        are the numpy route's, to round-off (tested). The :attr:`controller` of a
        compiled redesign is built when first asked for.

        It compiles now, in this call: about a minute the first time on a
        machine (numba caches the result on disk), about a second in a later
        process, nothing more once the pieces are in the process; so call it
        before a real-time loop, not inside it. ``True`` when the compiled pieces
        are in use; ``False`` (and everything stays numpy) without numba or with
        ``method="augmented"``.

        Returns
        -------
        bool

        Examples
        --------
        >>> import numpy as np
        >>> import previewctl as pc
        >>> servo = pc.models.servomechanism()
        >>> rt = pc.design_self_tuning(servo, Q=20, R=1, horizon=7).runtime()
        >>> on = rt.compile()  # False without numba
        >>> u = rt.step(np.zeros(4), np.zeros(1), np.ones((8, 1)))
        >>> u.shape
        (1,)
        """
        if not self._fast:
            return False
        from ..design import _compiled
        from . import _self_tuning_compiled

        if not (_compiled.HAVE_NUMBA and _self_tuning_compiled.HAVE_NUMBA):
            return False
        # compile (or load from numba's cache) now, on the design model, not in the first redesign
        t = self._template
        A, B = self._theta0[:, : self.n], self._theta0[:, self.n :]
        compiled_gains(t, A, B, self.design.gamma, self._warm0 if self._warm0 is not None else np.eye(t.N0))
        # (the prediction test, learning and law have one explicit signature each: compiled, or
        # loaded from the cache, when their module was imported above)
        self._test_c = _self_tuning_compiled.lookahead_error
        self._compiled = True
        if isinstance(self._est, RegularizedRLS) and self.l == 0:
            self._lean = (_self_tuning_compiled.learn, _self_tuning_compiled.law)
        return True

    def kernel_data(self) -> SelfTuningController:
        """The design: ``simulate`` then runs this runtime compiled when that pays (:meth:`compile`)."""
        return self.design

    def _lookahead(
        self, A: FloatArray, B: FloatArray, X: FloatArray, U: FloatArray, Wd: FloatArray | None,
        scale: FloatArray,
    ) -> float:
        """The prediction test (:func:`~previewctl.adaptive.estimation.lookahead_error`; compiled after
        :meth:`compile`)."""
        steps = self.design.lookahead
        if self._test_c is None:
            return lookahead_error(A, B, X, U, Wd, steps, scale)
        return float(self._test_c(A, B, X, U, self._no_w if Wd is None else Wd, steps, scale))

    def applied(self, u: FloatArray) -> None:
        """The input the plant received at the last step (after saturation): the estimator learns it."""
        self._u_last = vector("u", u, self.m).copy()

    # -- one sample ---------------------------------------------------------------
    def step(self, x: Any, y: Any, r_window: Any, d_window: Any = None) -> FloatArray:
        """Learn from ``x(k)``, maybe redesign, return ``u(k)`` with the gains in force."""
        h1 = self.horizon + 1
        xv = vector("x", state_given(x), self.n)
        yv = vector("y", y, self.p)
        rw = window("r_window", r_window, h1, self.p)
        if self._lean is not None:
            return self._lean_step(xv, yv, rw)
        dw = None
        if self.l:
            if d_window is None and self._uses_d:
                raise ValueError(
                    f"this controller previews the disturbance: pass d_window of shape ({h1}, {self.l})"
                )
            dw = None if d_window is None else window("d_window", d_window, h1, self.l)
        code = 0
        if self._k > 0:
            n = self.n
            phi = self._phi
            phi[:n] = self._x_prev
            phi[n:] = self._u_last
            if self.l:
                ed = self.design.system.E @ self._d_prev
                target = xv - ed
            else:
                ed, target = self._zero_n, xv
            pred_err = target - self._AB_f @ phi
            self._est.update(phi, target)
            # push the transition into the ring (twice: rows pos and pos + W)
            buf, ring, W = self._buf, self._ring, self._W
            pos = int(ring[0])
            buf[pos, : phi.shape[0]] = phi
            buf[pos, phi.shape[0] :] = ed
            buf[pos + W] = buf[pos]
            ring[0] = pos + 1 if pos + 1 < W else 0
            if ring[1] < W:
                ring[1] += 1
            if self._k % self.design.redesign_every == 0:
                code = self._consider(xv)
        else:
            pred_err = self._zero_n
        u = self._law(xv, yv, rw, dw)  # x_prev, r_prev, u_last become this sample's
        self._keep_records(code, pred_err)
        if dw is not None:
            self._d_prev = dw[0].copy()
        self._k += 1
        return u

    def _lean_step(self, xv: FloatArray, yv: FloatArray, rw: FloatArray) -> FloatArray:
        """:meth:`step` with the compiled learning and law (after :meth:`compile`; no disturbance,
        the unstructured estimate): the same sequence, in two calls."""
        assert self._lean is not None
        learn, law = self._lean
        code = 0
        if self._k > 0:
            pred_err = np.empty(self.n)
            est = self._est
            assert isinstance(est, RegularizedRLS)
            learn(xv, self._x_prev, self._u_last, self._phi, self._AB_f, est.moments, est.increment,
                  est.forgetting, self._buf, self._ring, pred_err)
            est.samples += 1
            est.changed()
            if self._k % self.design.redesign_every == 0:
                code = self._consider(xv)
        else:
            pred_err = self._zero_n
        u = np.empty(self.m)
        law(self._integral, self._k == 0, xv, yv, rw, self._K_law, self._Kd_flat, self._x_prev, self._r_prev,
            self._u_last, self._esum, u, self._zero_m, self._zero_m)
        self._keep_records(code, pred_err)
        self._k += 1
        return u

    def _keep_records(self, code: int, pred_err: FloatArray) -> None:
        # the estimate is added by record() when asked for (the estimator does not change before the
        # next step, so it is the same value; a user's loop that never records does not pay for it)
        self._rec = {
            "model_in_force": self._model_params, "gains": self._gains,
            "gamma": self._gamma_f, "redesign": float(code), "prediction_error": pred_err,
        }

    def record(self) -> dict[str, Any]:
        rec = self._rec
        if rec and "estimate" not in rec:
            est = self._est
            rec["estimate"] = est.theta.copy() if isinstance(est, ParameterEstimator) else est.estimate()
        return dict(rec)

    def _law(self, xv: FloatArray, yv: FloatArray, rw: FloatArray, dw: FloatArray | None) -> FloatArray:
        """``u(k)`` with the gains in force: :func:`~previewctl.adaptive._preview_law.preview_law` (the
        numpy route; :meth:`compile` runs its element-loop twin), plus the previewed disturbance's terms."""
        Kdist = self._Kdist
        dist = dist_first = self._zero_m
        if Kdist is not None and dw is not None:
            if not self._integral:
                dist = np.einsum("iml,il->m", Kdist, dw)
            else:
                # du gains sum_i Kdist[i] (d(k+i) - d(k+i-1)); u(-1) sum_{i>=1} Kdist[i] d(i-1)
                dd = dw - np.vstack([self._d_prev[None, :], dw[:-1]])
                dist = np.einsum("iml,il->m", Kdist, dd)
                if self._k == 0:
                    dist_first = np.einsum("iml,il->m", Kdist[1:], dw[:-1])
        u = np.empty(self.m)
        preview_law(self._integral, self._k == 0, xv, yv, rw, self._K_law, self._Kd_flat, self._x_prev,
                    self._r_prev, self._u_last, self._esum, u, dist, dist_first)
        return u

    # -- learning and redesign ----------------------------------------------------------
    def _consider(self, x_now: FloatArray) -> int:
        d = self.design
        k = self._k
        n, m = self.n, self.m
        if isinstance(self._est, ParameterEstimator):
            self._est.relinearize()
        W, pos, filled = self._W, int(self._ring[0]), int(self._ring[1])
        early = filled < W
        if early:
            if d.early_check is None or filled < self._early_min:
                return self._note(k, 6, f"{filled} of {W} samples")
            rows = self._buf[pos + W - filled : pos + W]  # every transition so far, the oldest first
        else:
            rows = self._buf[pos + 1 : pos + W]  # the last `window` transitions
        X = np.vstack([rows[:, :n], x_now[None, :]])  # the states they connect
        U = rows[:, n : n + m]
        Wd = rows[:, n + m :] if self.l else None
        scale = np.sqrt(np.mean(X * X, axis=0)) + 1e-12 * (1.0 + float(np.abs(X).max()))
        energy = float(np.sum((X / scale) ** 2)) * d.lookahead
        given, self._j_force = self._j_force, None
        # the batched kernel may have computed the model in force's test for every member at once
        j_force = given if given is not None else self._lookahead(self._A_f, self._B_f, X, U, Wd, scale)
        if not j_force > d.tolerance * energy:
            return self._note(k, 2, f"error {j_force:.3g} <= {d.tolerance:g} x energy {energy:.3g}")
        ab = self._est.estimate()
        A_c, B_c = ab[:, :n], ab[:, n:]
        j_cand = self._lookahead(A_c, B_c, X, U, Wd, scale)
        if not j_cand < (1.0 - d.margin) * j_force:
            return self._note(k, 3, f"estimate {j_cand:.3g} vs in force {j_force:.3g}")
        detail = f"estimate {j_cand:.3g} vs in force {j_force:.3g}"
        if early:
            target = X[1:] - Wd if Wd is not None else X[1:]
            pval = f_test(self._AB_f, rows[:, : n + m], target, self._test_rows)
            assert d.early_check is not None
            if not pval < d.early_check:
                return self._note(k, 7, f"F-test p = {pval:.3g} >= {d.early_check:g} on {filled} samples")
            # an early redesign is for restoring stability: the gains in force on the estimate
            Phi, G = core_matrices(d.form, A_c, B_c, d.system.C)
            rho = spectral_radius(Phi + G @ self._K_core)
            if rho < 1.0:
                return self._note(k, 8, f"the gains in force stabilize the estimate (radius {rho:.4g})")
            detail += f"; early, on {filled} samples (F-test p = {pval:.3g}, radius in force {rho:.4g})"
        elif d.significance is not None and not self._departed:
            # the window full: before the design model's gains are first replaced, the same test at the
            # stated confidence (then the data have rejected the design model, and the estimate refines)
            target = X[1:] - Wd if Wd is not None else X[1:]
            pval = f_test(self._AB_f, rows[:, : n + m], target, self._test_rows)
            if not pval < d.significance:
                return self._note(k, 9, f"F-test p = {pval:.3g} >= {d.significance:g} on the window")
            detail += f"; F-test p = {pval:.3g}"
        failed = self._failed
        if failed is not None and np.abs(ab - failed[0]).max() <= 1e-3 * float(np.abs(failed[0]).max()):
            # the same estimate as the last one no design exists for: do not redo the failing design
            return self._note(k, failed[1], "the estimate has not moved since the last failed design")
        code = self._redesign(ab, A_c, B_c)
        if code in (4, 5):
            self._failed = (ab, code)
        elif code == 1:
            self._departed = True
        return self._note(k, code, detail if code == 1 else self._why)

    def _design(self, cand: DiscreteSystem, gamma: float | None) -> PreviewController:
        """The design on ``cand``: the fast path (:func:`~previewctl.design.preview.fast_design`, warm)."""
        if not self._fast:
            return self.design.redesign(cand, gamma)
        ctrl, warm = fast_design(rebuild_problem(self._template, cand), gamma, self._warm)
        if warm is not None:
            self._warm = warm
        return ctrl

    def _redesign(self, ab: FloatArray, A_c: FloatArray, B_c: FloatArray) -> int:
        """Design on the estimate and put it in force (1), or say why not (4, 5; ``self._why``)."""
        d = self.design
        sysm = d.system
        if self._compiled and np.all(np.isfinite(ab)):
            fast = compiled_gains(self._template, A_c, B_c, d.gamma, self._warm)
            if fast is not None:  # else the numpy route below decides
                self._warm = fast.warm
                self._set_controller(fast, ab, d.gamma)
                self._failed = None
                return 1
        try:
            cand = DiscreteSystem(A_c, B_c, sysm.C, sysm.D, sysm.E, dt=sysm.dt)
        except ValueError as exc:
            self._why = str(exc)
            return 4
        gamma = d.gamma
        try:
            ctrl = self._design(cand, gamma)
        except InfeasibleGammaError as exc:
            if d.gamma_rule == "keep" or d.gamma_margin is None:
                self._why = str(exc)
                return 5
            try:
                gmin = d.spec.minimal_gamma(cand, rtol=1e-4)
                gamma = d.gamma_margin * gmin
                ctrl = self._design(cand, gamma)
            except DesignError as exc2:
                self._why = str(exc2)
                return 5
        except DesignError as exc:
            self._why = str(exc)
            return 4
        self._set_controller(ctrl, ab, gamma)
        self._failed = None
        return 1

    def _note(self, k: int, code: int, detail: str) -> int:
        self.log.append((k, code, detail))
        return code


def redesign_log(res: Any) -> list[tuple[int, str]]:
    """``(k, reason)`` of every redesign check along a run (``res.redesign`` decoded).

    Parameters
    ----------
    res : SimulationResult
        A run of a :func:`~previewctl.design_self_tuning` controller (it
        records ``redesign``, one code per sample).

    Returns
    -------
    list of (int, str)
        The samples ``k`` where a redesign was checked, each with its
        outcome (:data:`REDESIGN_CODES`: a redesign, or why none was made).

    Raises
    ------
    AttributeError
        ``res`` has no ``redesign`` record (not a self-tuning run).

    Examples
    --------
    >>> import numpy as np
    >>> import previewctl as pc
    >>> servo = pc.models.servomechanism()
    >>> st = pc.design_self_tuning(servo, Q=20, R=1, horizon=7, gamma=27.36)
    >>> r = np.tile(np.r_[np.zeros(100), np.ones(100)], 3)
    >>> res = pc.simulate(pc.models.servomechanism(input_gain=-0.7), st, r)
    >>> log = pc.adaptive.redesign_log(res)
    >>> log[0][0], any(reason.startswith("redesigned") for _, reason in log)
    (10, True)
    """
    codes = np.asarray(res.redesign, dtype=int)
    return [(int(k), REDESIGN_CODES[int(codes[k])]) for k in np.flatnonzero(codes)]
