r"""The self-tuning preview controller that reads the measured outputs only.

:func:`~previewctl.design_self_tuning` with ``estimator=`` (a
:class:`~previewctl.estimator.KalmanEstimator` from
:func:`~previewctl.design_kalman` on the design model) returns an
:class:`OutputSelfTuningController`. Its runtime reads ``y`` (``step(None, y,
r_window)``; ``reads_state = False``, so :func:`~previewctl.simulate` never
hands it the state) and, each sample ``k``:

1. learns: the instrumental-variable moments of the ARX model
   (:mod:`previewctl.adaptive.io_estimation`, eqs (I1)-(I4)) take ``y(k)``, the
   inputs the plant received (``applied(u)``) and the reference;
2. every ``redesign_every`` samples *considers* a redesign (below);
3. controls: the Kalman filter of the model in force gives ``x_hat`` (eq (K5),
   the current or the predictor form of the estimator), and the preview law of
   the gains in force acts on it in velocity form,

   .. math::

       u(k) = u(k-1) + K_x (\hat x(k) - \hat x(k-1)) + K_i e(k)
              + \sum_{i=0}^{h} K_d[i] (r(k+i) - r(k+i-1)),                           \tag{O3}

   with ``u(k-1)`` the applied input and ``u(0)`` the positional law: while no
   redesign happens it is the fixed output-feedback controller
   ``design_preview(..., estimator=est)`` itself (equal to round-off, tested), and
   a redesign moves only future increments (no bump).

Each check uses the first of three models of the plant that describes the data (docs/adaptive.md,
section 6, defends the order):

a. the **gain model** (I9)-(I11) (:class:`~previewctl.adaptive.io_estimation.GainEstimator`), the
   design model with its transfer function times ``g``, while the model in force is one of them, its
   residual variance since the reference moved is at most ``GAIN_FIT = 1.5`` times the filter's ``V``
   and, before a redesign on it, the F-test of it inside the output-error model (I15) does not
   reject it;
b. the **output-error model** (I12)-(I14) (:func:`~previewctl.adaptive.output_error.oe_estimate`),
   the whole transfer function, when its residual variance is within the same bound;
c. the **IV ARX estimate** (I1)-(I5) otherwise.

With several inputs or outputs, or a disturbance input ``E`` (whose ``d(k)`` the runtime must be given:
``d_window``), the same rule runs on two models (docs/adaptive.md, section 6b), in units of the
filter's ``V``: the **channel-gain model** (I18)-(I19)
(:class:`~previewctl.adaptive.io_estimation.ChannelGainEstimator`: a gain per actuator and per sensor,
its likelihood-ratio F-test) and the **output-error model** (I20)
(:func:`~previewctl.adaptive.output_error.oe_estimate_channels`) in the observability-index
coordinates (I16)-(I17) (:class:`~previewctl.adaptive.io_estimation.IndexAnchor`), and, once an unstable
model in force is past the open-loop simulation's growth limit, the **closed-loop output-error model**
(I21)-(I24) (:func:`~previewctl.adaptive.output_error.cloe_estimate_channels`: the model in closed loop
with the laws and filters that were in force, its likelihood-ratio test); no ARX fallback.

A redesign on the estimate needs, in this order (the codes of ``res.redesign``,
:data:`~previewctl.adaptive.self_tuning.REDESIGN_CODES`):

- enough data: the moments determine the model (code 6 otherwise); an output-error estimate from
  :data:`EARLY_SAMPLES_PER_PARAMETER` samples per parameter (instead of 20) only when the loop in force
  is unstable on it and on every extreme of its ellipsoid (the data reject a stable loop in force);
  the next Gauss-Newton starts from the last estimate only if that described the data; a fit that
  described the data is held until the run has :data:`OE_SCHEDULE` times its samples (sooner while the
  loop in force is not stable on it), and a check between fits tests nothing (code 6, "held");
- **evidence**: the Wald test (I5), or (I10) for the gain, rejects the model in force; the ``j``-th
  test of the run at the level ``6 significance / (pi^2 j^2)``, so that the chance of any false
  rejection over the whole run is at most ``significance`` (code 9 otherwise);
- a design: the preview gains and the Kalman filter exist for the model of the estimate in the design
  model's coordinates (eq (I7); codes 4, 5);
- **robust stability**: the new gains with the new filter give a stable loop on the estimate and on
  the models the data cannot reject at that level (code 10 otherwise): the ends of the gain's
  interval; every extreme point of the ellipsoid along its principal axes (IV or output error); on
  the estimate alone when the loop in force is unstable on the output-error estimate and on every
  one of its extremes (the data reject a stable loop in force);
- **a bounded input**: the new design's peak input on a unit step of its own model is at most
  ``max_input_ratio`` times the design model's (code 11).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

import numpy as np
from scipy import special

from .._validation import FloatArray, real_array, vector, window
from ..design.controller import PreviewController
from ..design.spec import PreviewSpec
from ..errors import DesignError, InfeasibleGammaError, ShapeError
from ..estimator import KalmanEstimator, design_kalman, with_estimator
from ..estimator.feedback import lowpass_corner
from ..runtime import RuntimeBase
from ..system import DiscreteSystem
from .io_estimation import (
    GAIN_FIT,
    GROWTH_LIMIT,
    MIN_SAMPLES_PER_PARAMETER,
    Anchor,
    ChannelGainEstimate,
    ChannelGainEstimator,
    GainEstimate,
    GainEstimator,
    IndexAnchor,
    IVEstimate,
    IVEstimator,
    anchor,
    channel_model,
)
from .output_error import (
    CLOE_SAMPLES_PER_PARAMETER,
    ClosedLoopData,
    ClosedLoopEstimate,
    LoopSegment,
    cloe_estimate_channels,
    loop_growth,
    oe_estimate,
    oe_estimate_channels,
)

#: before its 20 samples per parameter, from this many on, an output-error estimate is acted on only when
#: the loop in force is unstable on it and on every extreme model of its 99 % ellipsoid (the data reject
#: a stable loop in force; waiting is not the safe choice): the servo with its stiffness at x0.52 diverges
#: at sample 265, five samples after the output-error model's 20 per parameter
EARLY_SAMPLES_PER_PARAMETER = 10

#: the closed-loop output-error model (I21) is fitted again once the run has this many times the samples of
#: its last fit (about 30 fits over a 4000-sample run instead of 380: each is a pass of the loop over the run)
CLOE_SCHEDULE = 1.1

#: the open-loop output-error model ((I12), and (I20) with several channels) is fitted again once the run has
#: this many times the samples of its last fit that described the data, as the closed-loop one
#: (:data:`CLOE_SCHEDULE`); at every check instead while there is no such fit, while it is an early one
#: (fewer than 20 samples per coefficient: the short fits of a loop that may be diverging), and when the loop
#: in force is not stable on it (waiting is not the safe choice). Between its fits a check tests nothing
#: (code 6, the log says so): each test made keeps its level (the ``j``-th of the run, docs/adaptive.md
#: section 6, *The refit schedule*)
OE_SCHEDULE = 1.1

__all__ = ["CLOE_SCHEDULE", "EARLY_SAMPLES_PER_PARAMETER", "OE_SCHEDULE", "OutputSelfTuningController",
           "OutputSelfTuningRuntime", "design_output_self_tuning", "loop_radius", "step_peak"]


@dataclass(frozen=True, eq=False, repr=False)
class OutputSelfTuningController:
    """A self-tuning preview controller from outputs (``design_self_tuning(..., estimator=est)``).

    Attributes
    ----------
    system : DiscreteSystem
        The design model.
    initial : PreviewController
        The preview design of the design model (the gains in force until the first redesign).
    estimator : KalmanEstimator
        The filter of the design model (the one in force until the first redesign).
    anchor : Anchor or IndexAnchor
        The design model's coordinates and coefficients: observer canonical (eqs (I6)-(I7)) for one
        input and one output without a disturbance input, observability-index (I16)-(I17) otherwise.
    spec : PreviewSpec
        The design bundle every redesign uses.
    gamma, gamma_margin
        The nominal H-infinity level (``None`` for LQ) and ``gamma / gamma_min`` of the design model.
    forgetting, redesign_every, significance, max_input_ratio, gamma_rule
        The estimator and the safeguards (:func:`~previewctl.design_self_tuning`).
    noise_follows_B : bool
        The filter's process noise enters with the input (``G = B``): a redesign uses the new ``B``.
    peak_input : float
        The design model's peak ``|u|`` on a unit step (the scale of ``max_input_ratio``).
    x0_hat : ndarray or None
        The prior estimate ``x(0|-1)``.
    integrate : {"measurement", "filtered"}
        What the integral form's error sum adds up (docs/estimation.md (O3)): the measured ``y``, or
        the filter's output plus the innovation low-passed at the law's slowest pole (recomputed for
        each design put in force).
    """

    system: DiscreteSystem
    initial: PreviewController
    estimator: KalmanEstimator
    anchor: Anchor | IndexAnchor
    spec: PreviewSpec
    gamma: float | None
    gamma_margin: float | None
    forgetting: float
    redesign_every: int
    significance: float
    max_input_ratio: float
    gamma_rule: str
    noise_follows_B: bool
    peak_input: float
    x0_hat: FloatArray | None = None
    integrate: str = "measurement"

    @property
    def m(self) -> int:
        return self.system.m

    @property
    def horizon(self) -> int:
        return int(self.initial.horizon)

    @property
    def form(self) -> str:
        return str(self.spec.form)

    @property
    def fixed(self) -> Any:
        """The fixed output-feedback controller it starts as: ``with_estimator(initial, est,
        integrate=self.integrate)`` (its error sum reads what the runtime's reads)."""
        return with_estimator(self.initial, self.estimator, x0_hat=self.x0_hat,
                              integrate=self.integrate)  # type: ignore[arg-type]

    def __repr__(self) -> str:
        kind = "LQ" if self.gamma is None else f"H-infinity gamma={self.gamma:g}"
        return (f"OutputSelfTuningController({kind}, form={self.form!r}, horizon={self.horizon}, "
                f"estimates the transfer function ({self.models}, order {self.system.n}), "
                f"{self.estimator.form} filter, significance={self.significance:g})")

    @property
    def models(self) -> str:
        """The models its checks try, in order (docs/adaptive.md, section 6)."""
        if isinstance(self.anchor, IndexAnchor):
            return "channel-gain or output-error model"
        return "gain, output-error or IV ARX model"

    def runtime(self) -> OutputSelfTuningRuntime:
        """A fresh runtime (reads ``y`` only)."""
        return OutputSelfTuningRuntime(self)

    def filter_for(self, model: DiscreteSystem) -> KalmanEstimator:
        """The Kalman filter of ``model`` with this controller's ``W``, ``V``, ``S`` and form."""
        est = self.estimator
        G = model.B if self.noise_follows_B else est.G
        return design_kalman(model, W=est.W, V=est.V, S=est.S, G=G, form=est.form)  # type: ignore[arg-type]


def _check_estimator(estimator: Any, sysm: DiscreteSystem) -> KalmanEstimator:
    if not isinstance(estimator, KalmanEstimator):
        raise TypeError(f"estimator must be a KalmanEstimator (from pc.design_kalman), got "
                        f"{type(estimator).__name__}")
    model = estimator.system
    if (model.n, model.m, model.p) != (sysm.n, sysm.m, sysm.p):
        raise ShapeError(f"the estimator's model has (n, m, p) = {(model.n, model.m, model.p)}, the design "
                         f"model {(sysm.n, sysm.m, sysm.p)}: design the filter on the design model "
                         "(pc.design_kalman(system, W=..., V=...)); disturbance states are not supported "
                         "here")
    if not all(np.array_equal(getattr(model, k), getattr(sysm, k)) for k in "ABCDE"):
        raise ValueError("the estimator's model is not the design model (its A, B, C, D or E differ): design "
                         "the filter on the design model itself")
    if not math.isclose(model.dt, sysm.dt, rel_tol=1e-9):
        raise ValueError(f"the estimator samples at dt = {model.dt:g}, the design model at {sysm.dt:g}")
    return estimator


def design_output_self_tuning(
    sysm: DiscreteSystem,
    *,
    initial: PreviewController,
    spec: PreviewSpec,
    gamma_margin: float | None,
    estimator: Any,
    forgetting: float,
    redesign_every: int,
    significance: float | None,
    max_input_ratio: float,
    gamma_rule: str,
    x0_hat: Any = None,
    integrate: str = "measurement",
) -> OutputSelfTuningController:
    """The :class:`OutputSelfTuningController` of checked arguments (:func:`~previewctl.design_self_tuning`).

    Raises
    ------
    ShapeError
        A design model with a feedthrough ``D``, or an estimator of another size.
    ValueError
        An estimator on another model, an unobservable design model, bad settings.
    """
    est = _check_estimator(estimator, sysm)
    anc = anchor(sysm)
    if integrate not in ("measurement", "filtered"):
        raise ValueError(f"integrate must be 'measurement' or 'filtered', got {integrate!r}")
    if significance is None:
        raise ValueError("significance must be a level in (0, 1) for the self-tuning controller from "
                         "outputs: its redesigns rest on the Wald test at that level")
    ratio = float(max_input_ratio) if isinstance(max_input_ratio, (int, float)) and not isinstance(
        max_input_ratio, bool) else math.nan
    if not ratio >= 1.0:
        raise ValueError(f"max_input_ratio must be a number >= 1, got {max_input_ratio!r}")
    x0 = None
    if x0_hat is not None:
        x0 = vector("x0_hat", real_array("x0_hat", x0_hat, "a real vector"), sysm.n).copy()
        x0.setflags(write=False)
    peak = step_peak(initial, est, sysm, integrate)
    return OutputSelfTuningController(
        system=sysm, initial=initial, estimator=est, anchor=anc, spec=spec, gamma=initial.gamma,
        gamma_margin=gamma_margin, forgetting=forgetting, redesign_every=redesign_every,
        significance=float(significance), max_input_ratio=ratio, gamma_rule=gamma_rule,
        noise_follows_B=bool(np.array_equal(est.G, sysm.B)), peak_input=peak, x0_hat=x0,
        integrate=integrate,
    )


def residual_gain(est: KalmanEstimator) -> FloatArray:
    """``G_v`` of the filtered error sum (docs/estimation.md (O3)).

    ``V (C P C' + V)^-1`` in the current form, ``I`` in the predictor form, as
    :attr:`~previewctl.estimator.feedback.OutputFeedbackController.residual_gain`.
    """
    if est.form != "current":
        return np.eye(est.p)
    return np.asarray(np.linalg.solve(est.innovation_covariance, est.V).T)


def _loop(ctrl: PreviewController, est: KalmanEstimator, A_p: FloatArray, B_p: FloatArray,
          C_p: FloatArray, integrate: str = "measurement") -> tuple[FloatArray, FloatArray, FloatArray]:
    """The plant ``(A_p, B_p, C_p)`` under the law of ``ctrl`` on the filter ``est``: ``(F, Cu, Bu)``.

    State ``X = [x_p; x(k|k-1); s(k-1)]`` (and ``e_bar(k-1)`` with ``integrate="filtered"``),
    reference zero: ``y = C_p x_p``, ``e = y - C x_hat``, eq (K5), the law on ``x(k|k)`` (current)
    or ``x(k|k-1)`` (predictor), eq (K6); the error sum adds ``y`` or ``C x_hat + G_v e_bar(k)``,
    ``e_bar(k) = (1 - alpha) e_bar(k-1) + alpha e(k)`` (docs/estimation.md (O3)). ``X(k+1) = F X(k)``,
    ``u(k) = Cu X(k)``; an extra input ``v`` added to ``u`` enters the state as ``Bu v``.
    """
    model = est.system
    n_p, n, p = A_p.shape[0], est.n, C_p.shape[0]
    Kx, Ki = np.asarray(ctrl.Kx), ctrl.Ki
    filtered = Ki is not None and integrate == "filtered"
    ns = 0 if Ki is None else (2 * p if filtered else p)
    W = n_p + n + ns
    Xp = np.eye(W)[:n_p]
    Xe = np.eye(W)[n_p:n_p + n]
    y = C_p @ Xp
    e = y - model.C @ Xe
    xf = Xe + est.M @ e
    xl = xf if est.form == "current" else Xe
    u = Kx @ xl
    rows_s: list[FloatArray] = []
    if Ki is not None:
        y_sum = y
        if filtered:
            alpha = lowpass_corner(ctrl, est)
            e_bar = (1.0 - alpha) * np.eye(W)[n_p + n + p:] + alpha * e
            y_sum = model.C @ xl + residual_gain(est) @ e_bar
        s_new = np.eye(W)[n_p + n:n_p + n + p] + y_sum
        u = u + np.asarray(Ki) @ s_new
        rows_s = [s_new, e_bar] if filtered else [s_new]
    cross = est.L - model.A @ est.M
    F = np.vstack([A_p @ Xp + B_p @ u, model.A @ xf + model.B @ u + cross @ e, *rows_s])
    Bu = np.vstack([B_p, model.B, np.zeros((ns, B_p.shape[1]))])
    return F, u, Bu


def loop_radius(ctrl: PreviewController, est: KalmanEstimator, A_p: FloatArray, B_p: FloatArray,
                C_p: FloatArray, integrate: str = "measurement") -> float:
    """Spectral radius of the loop of plant, filter and law (:func:`_loop`)."""
    F = _loop(ctrl, est, A_p, B_p, C_p, integrate)[0]
    return float(np.max(np.abs(np.linalg.eigvals(F))))


def step_peak(ctrl: PreviewController, est: KalmanEstimator, plant: DiscreteSystem,
              integrate: str = "measurement") -> float:
    """Peak ``|u|`` of the law on the filter, on ``plant`` without noise, for a unit step of the reference.

    The reference is 0 for ``h + 1`` samples, then 1; the run lasts until the loop has settled
    (``ln(1e-4) / ln(radius)`` samples after the step, 50 to 5000).
    """
    F, Cu, Bu = _loop(ctrl, est, plant.A, plant.B, plant.C, integrate)
    rho = float(np.max(np.abs(np.linalg.eigvals(F))))
    if not rho < 1.0:
        return math.inf
    h1 = ctrl.horizon + 1
    settle = int(min(max(math.log(1e-4) / math.log(max(rho, 1e-12)), 50.0), 5000.0))
    N = h1 + settle
    r = np.r_[np.zeros(h1), np.ones(N + h1)]
    Kd, Ki = np.asarray(ctrl.Kd), ctrl.Ki
    # v(k) = sum_i Kd[i] r(k+i) - Ki r(k): what the reference adds to u; the error sum also gets -r(k)
    kd = Kd.sum(axis=2)  # (h+1, m): the gains on a scalar reference
    v = np.array([kd.T @ r[k:k + h1] for k in range(N)])
    if Ki is not None:
        v = v - r[:N, None] * np.asarray(Ki).sum(axis=1)[None, :]
    Bs = np.zeros((F.shape[0], 1))
    if Ki is not None:  # the error sum s(k) gets -r(k) (it follows x_p and x_hat; e_bar does not)
        start = plant.n + est.n
        Bs[start:start + plant.p, 0] = -1.0
    X = np.zeros(F.shape[0])
    peak = 0.0
    for k in range(N):
        u = Cu @ X + v[k]
        peak = max(peak, float(np.abs(u).max()))
        X = F @ X + Bu @ v[k] + Bs[:, 0] * r[k]
    return peak


def _gains_row(ctrl: PreviewController) -> FloatArray:
    parts = [np.asarray(ctrl.Kx)] + ([np.asarray(ctrl.Ki)] if ctrl.Ki is not None else [])
    return np.hstack([*parts, np.hstack(list(np.asarray(ctrl.Kd)))])


class _Law:
    """The preview law in velocity form (O3) with its own memory: ``u(0)`` positional, then increments."""

    def __init__(self) -> None:
        self.reset()

    def reset(self) -> None:
        self.first = True
        self.u = np.zeros(0)
        self.x_prev = np.zeros(0)
        self.r_prev = np.zeros(0)
        self.d_prev: FloatArray | None = None
        self.esum = np.zeros(0)

    def __call__(self, rt: OutputSelfTuningRuntime, xl: FloatArray, e: FloatArray,
                 rw: FloatArray, dw: FloatArray | None = None) -> FloatArray:
        Kx, Ki, Kd, Kdist = rt._Kx, rt._Ki, rt._Kd, rt._Kdist
        if self.first:  # the positional law, eq (2)
            self.esum = e.copy()
            u = Kx @ xl + np.einsum("imp,ip->m", Kd, rw)
            if Ki is not None:
                u = u + Ki @ self.esum
            if Kdist is not None and dw is not None:
                u = u + np.einsum("iml,il->m", Kdist, dw)
            self.first = False
        else:  # (O3): the increment with the gains in force
            self.esum = self.esum + e
            u = self.u + Kx @ (xl - self.x_prev) + np.einsum("imp,ip->m", Kd, rw - self.r_prev)
            if Ki is not None:
                u = u + Ki @ e
            if Kdist is not None and dw is not None and self.d_prev is not None:
                u = u + np.einsum("iml,il->m", Kdist, dw - self.d_prev)
        self.x_prev = np.array(xl)
        self.r_prev = np.array(rw)
        self.d_prev = None if dw is None else np.array(dw)
        self.u = np.asarray(u, dtype=float)
        return self.u


class OutputSelfTuningRuntime(RuntimeBase):
    """The self-tuning preview controller from outputs at run time (module docstring).

    ``step(x, y, r_window)`` ignores ``x`` (``None`` is the usual value);
    :meth:`applied` gives the filter and the estimator the input the plant
    received.

    Beside the controller it runs the noise-free closed loop of the model in
    force with the gains in force, driven by the same reference: its output and
    input are the instruments (I2) of the estimate. On the model in force the
    filter's innovation is zero, so that loop is the model's state under the law.

    Attributes
    ----------
    controller : PreviewController
        The preview design in force.
    filter : KalmanEstimator
        The filter in force.
    log : list of (int, int, str)
        ``(k, code, detail)`` of every redesign check.
    """

    reads_state = False

    def __init__(self, design: OutputSelfTuningController) -> None:
        if not isinstance(design, OutputSelfTuningController):
            raise TypeError(f"design must be an OutputSelfTuningController, got {type(design).__name__}")
        self.design = design
        sysm = design.system
        self.horizon, self.n, self.m, self.p, self.l = design.horizon, sysm.n, sysm.m, sysm.p, sysm.l
        self.dt: float | None = float(sysm.dt)
        # several channels or a disturbance input: the channel-gain and output-error models (I16)-(I20)
        self._channels = isinstance(design.anchor, IndexAnchor)
        self._iv = IVEstimator(sysm.n, 2 * sysm.n, design.forgetting)
        self._gain = GainEstimator(sysm, design.forgetting)
        self._cg = (ChannelGainEstimator(sysm, design.forgetting, design.estimator.V) if self._channels
                    else None)
        self._law, self._sim_law = _Law(), _Law()
        self.reset()

    def __repr__(self) -> str:
        return f"OutputSelfTuningRuntime({self.design!r})"

    def reset(self) -> None:
        d = self.design
        n = self.n
        self._iv.reset()
        self._gain.reset()
        if self._cg is not None:
            self._cg.reset()
        self._law.reset()
        self._sim_law.reset()
        self._k = 0
        self._segments: list[LoopSegment] = []  # the laws and filters in force, by their first sample (I21)
        self._put(d.initial, d.estimator, d.anchor.theta0.copy(), d.gamma)
        self._g_f: float | None = 1.0  # the gain (I9) of the model in force; None once it is not a gain model
        # the channel gains (I18) of the model in force; None once it is not one of them
        self._phi_f: FloatArray | None = np.ones(self.p + self.m)
        self._uh: list[Any] = []  # the applied inputs and the measured outputs (the output-error estimate)
        self._yh: list[Any] = []
        self._dh: list[FloatArray] = []  # the known disturbance d(k) (l > 0)
        self._d_moved = np.zeros(self.l, dtype=bool)  # which disturbances have been nonzero (kept per sample)
        self._rwh: list[FloatArray] = []  # the reference and disturbance windows the law saw (I21)
        self._dwh: list[FloatArray] = []
        self._cloe: IVEstimate | None = None
        self._cloe_at = 0  # the samples of the last closed-loop output-error fit (its schedule)
        self._altered = False  # an applied input differed from the law's output
        self._d = np.zeros(self.l)
        self._moved = 0  # samples since the reference (or the disturbance) first moved
        self._oe: IVEstimate | None = None
        self._oe_at = 0  # the samples of the last output-error fit that described the data (its schedule)
        self._oe_moved = 0  # the samples since the reference moved at that fit
        self._xp = np.zeros(n) if d.x0_hat is None else np.array(d.x0_hat, dtype=float)
        self._xf = self._xp.copy()
        self._e = np.zeros(self.p)
        self._eb = np.zeros(self.p)  # the low-passed innovation of the filtered error sum
        self._xs = np.zeros(n)  # the noise-free loop's model state
        self._zy: list[float] = []  # its outputs and inputs, newest first (n kept): the instruments (I2)
        self._zu: list[float] = []
        self._u_last = np.zeros(self.m)
        self._k = 0
        self._stepped = False
        self._last: IVEstimate | None = None
        self._tests = 0
        self._pvalue = math.nan
        self._rec: dict[str, Any] = {}
        self.log: list[tuple[int, int, str]] = []

    def _put(self, ctrl: PreviewController, est: KalmanEstimator, theta: FloatArray,
             gamma: float | None) -> None:
        """Put a design and its filter in force."""
        self.controller, self.filter = ctrl, est
        self._theta_f = np.asarray(theta, dtype=float)
        self._gamma_f = math.nan if gamma is None else float(gamma)
        self._Kx = np.asarray(ctrl.Kx)
        self._Ki = None if ctrl.Ki is None else np.asarray(ctrl.Ki)
        self._Kd = np.asarray(ctrl.Kd)
        self._Kdist = None if ctrl.Kdist is None else np.asarray(ctrl.Kdist)
        self._gains = _gains_row(ctrl)
        model = est.system
        self._A, self._B, self._C, self._E = model.A, model.B, model.C, model.E
        self._M = est.M
        self._cross = est.L - model.A @ est.M
        self._current = est.form == "current"
        # the filtered error sum (O3): its corner and residual gain follow the design in force
        self._filtered = self.design.integrate == "filtered" and ctrl.Ki is not None
        self._alpha = lowpass_corner(ctrl, est) if self._filtered else 0.0
        self._Gv = residual_gain(est) if self._filtered else np.zeros((0, 0))
        seg = LoopSegment(start=self._k, Kx=self._Kx, Ki=self._Ki, Kd=self._Kd, Kdist=self._Kdist, A=model.A,
                          B=model.B, C=model.C, E=model.E, M=est.M, cross=self._cross, current=self._current)
        if self._segments and self._segments[-1].start == self._k:
            self._segments[-1] = seg
        else:
            self._segments.append(seg)

    # -- one sample ---------------------------------------------------------------------------
    def step(self, x: Any, y: Any, r_window: Any, d_window: Any = None) -> FloatArray:
        """``u(k)`` from ``y(k)`` and the preview window ``r(k..k+h)``; ``x`` is not read.

        A NaN ``y`` is a sample not measured: the filter predicts, the estimator skips it. With a
        disturbance input (``l > 0``) ``d_window = d(k..k+h)`` is required: the disturbance is a known
        input of the filter, the law and the identification.
        """
        if self._stepped:  # no applied() since the last step: the plant got the u we returned
            self.applied(self._u_last)
        n, h1 = self.n, self.horizon + 1
        yv = np.asarray(y, dtype=float).reshape(-1)
        if yv.shape != (self.p,):
            raise ShapeError(f"y must have shape ({self.p},), got {np.shape(y)}")
        rw = window("r_window", r_window, h1, self.p)
        dw: FloatArray | None = None
        if self.l:
            if d_window is None:
                raise ShapeError(f"d_window is required: the design model has a disturbance input (l = "
                                 f"{self.l}) and the self-tuning controller from outputs identifies with it "
                                 f"as a known input; pass d(k..k+h) of shape ({h1}, {self.l}) (zeros if "
                                 "it is known to be zero)")
            dw = window("d_window", real_array("d_window", d_window, "a real array"), h1, self.l)
            self._d = dw[0].copy()
        if self._moved or np.any(rw) or (dw is not None and np.any(dw)):
            self._moved += 1
        missing = bool(np.isnan(yv).any())
        if self._channels:
            return self._step_channels(yv, rw, dw, missing)
        # the instruments (I2): the noise-free loop's regressor
        zy, zu = self._zy, self._zu
        if len(zy) >= n:
            self._iv.update(float(yv[0]), np.concatenate([-np.asarray(zy[:n]), np.asarray(zu[:n])]))
        self._gain.update(float(yv[0]), moved=self._iv.Sz > 0)
        self._yh.append(float(yv[0]))
        code = 0
        if self._k > 0 and self._k % self.design.redesign_every == 0:
            code = self._consider()
        # the noise-free loop, one sample (on the model in force its filter's innovation is zero)
        ys = self._C @ self._xs
        us = self._sim_law(self, self._xs, ys - rw[0], rw)
        zy.insert(0, float(ys[0]))
        zu.insert(0, float(us[0]))
        del zy[n:], zu[n:]
        self._xs = self._A @ self._xs + self._B @ us
        xl, y_law = self._measured(yv, missing)
        u = self._law(self, xl, y_law - rw[0], rw)
        self._u_last = u.copy()
        self._stepped = True
        self._k += 1
        est = self._last
        self._rec = {
            "model_in_force": self._theta_f, "gains": self._gains, "gamma": self._gamma_f,
            "redesign": float(code), "x_hat": np.array(xl), "p_value": self._pvalue,
            "estimate": np.full(2 * self.n, math.nan) if est is None else est.theta,
        }
        return u.copy()

    def _measured(self, yv: FloatArray, missing: bool) -> tuple[FloatArray, FloatArray]:
        """The filter's measurement update (K5): the estimate the law reads and what its error sum adds.

        A channel not measured (NaN): the filter predicts, and the sum adds the filter's output there.
        """
        if missing:
            self._e = np.zeros(self.p)
            self._xf = self._xp.copy()
            y_law = np.where(np.isnan(yv), self._C @ self._xf, yv)
        else:
            self._e = yv - self._C @ self._xp
            self._xf = self._xp + self._M @ self._e
            y_law = yv
        xl = self._xf if self._current else self._xp
        return xl, self._summed(y_law, xl, yv)

    def _summed(self, y_law: FloatArray, xl: FloatArray, yv: FloatArray) -> FloatArray:
        """What the error sum adds: ``y_law``, or ``C x_hat + G_v e_bar(k)`` (filtered; ``e_bar`` held on a
        channel not measured), as the fixed output-feedback runtime (docs/estimation.md (O3))."""
        if not self._filtered:
            return y_law
        held = np.isnan(yv)
        e_bar = (1.0 - self._alpha) * self._eb + self._alpha * self._e
        e_bar[held] = self._eb[held]
        self._eb = e_bar
        return self._C @ xl + self._Gv @ e_bar

    def _step_channels(self, yv: FloatArray, rw: FloatArray, dw: FloatArray | None, missing: bool
                       ) -> FloatArray:
        """:meth:`step` with several channels or a disturbance input: the models (I16)-(I20)."""
        assert self._cg is not None
        self._cg.update(yv, moved=self._moved > 0)
        self._yh.append(yv.copy())
        self._rwh.append(rw.copy())
        if dw is not None:
            self._dwh.append(dw.copy())
        code = 0
        if self._k > 0 and self._k % self.design.redesign_every == 0:
            code = self._consider_channels()
        xl, y_law = self._measured(yv, missing)
        u = self._law(self, xl, y_law - rw[0], rw, dw)
        self._u_last = u.copy()
        self._stepped = True
        self._k += 1
        est = self._last
        q = self.design.anchor.theta0.size
        self._rec = {
            "model_in_force": self._theta_f, "gains": self._gains, "gamma": self._gamma_f,
            "redesign": float(code), "x_hat": np.array(xl), "p_value": self._pvalue,
            "estimate": np.full(q, math.nan) if est is None else est.theta,
        }
        return u.copy()

    def applied(self, u: FloatArray) -> None:
        """The input the plant received (after saturation): the filter, the law and the estimator learn it."""
        uv = np.asarray(u, dtype=float).reshape(-1)
        if uv.shape != (self.m,):
            raise ShapeError(f"u must have shape ({self.m},), got {np.shape(u)}")
        if self._stepped and not np.array_equal(uv, self._u_last):
            self._altered = True  # another input than the law's (a saturation): (I21) is not the loop
        # x(k+1|k) = A x(k|k) + B u(k) + (L - A M) e(k) + E d(k)   (K6)
        self._xp = self._A @ self._xf + self._B @ uv + self._cross @ self._e
        if self.l:
            self._xp = self._xp + self._E @ self._d
        self._u_last = uv.copy()
        self._law.u = uv.copy()
        if self._channels:
            assert self._cg is not None
            self._cg.applied(uv, self._d if self.l else None)
            self._uh.append(uv.copy())
            if self.l:
                self._dh.append(self._d.copy())
                self._d_moved |= self._d != 0.0
            self._stepped = False
            return
        self._iv.applied(float(uv[0]))
        self._gain.applied(float(uv[0]))
        self._uh.append(float(uv[0]))
        self._stepped = False

    def record(self) -> dict[str, Any]:
        """``estimate`` (the last estimate's ``theta``, IV or output error), ``model_in_force``,
        ``gains``, ``gamma``, ``redesign``, ``x_hat`` and ``p_value`` (the last test's)."""
        return dict(self._rec)

    def kernel_data(self) -> None:
        """No fast kernel: the plain loop runs it."""
        return None

    # -- the redesign -------------------------------------------------------------------------
    def _note(self, code: int, detail: str) -> int:
        self.log.append((self._k, code, detail))
        return code

    def _level(self) -> float:
        """The level of the next test: the ``j``-th of the run at ``6 alpha / (pi^2 j^2)``.

        The levels sum to ``alpha``, so the chance of any false rejection over the whole run (both
        models' tests) is at most ``alpha`` (the union bound), not ``alpha`` per test.
        """
        self._tests += 1
        return self.design.significance * 6.0 / (math.pi**2 * self._tests**2)

    def _design(self, cand: DiscreteSystem) -> tuple[PreviewController, KalmanEstimator, float | None] | int:
        """The preview gains and the filter of ``cand``, or the code (4, 5) of why there are none."""
        d = self.design
        gamma = d.gamma
        try:
            try:
                ctrl = d.spec.design(cand, gamma=gamma)
            except InfeasibleGammaError:
                if d.gamma_rule == "keep" or d.gamma_margin is None:
                    raise
                gamma = d.gamma_margin * d.spec.minimal_gamma(cand, rtol=1e-4)
                ctrl = d.spec.design(cand, gamma=gamma)
            filt = d.filter_for(cand)
        except InfeasibleGammaError as exc:
            return self._note(5, str(exc))
        except DesignError as exc:
            return self._note(4, str(exc))
        return ctrl, filt, gamma

    def _consider(self) -> int:
        est = self._iv.estimate()
        if est is not None:
            self._last = est
        noise = self._noise_variance()
        oe: IVEstimate | None = None
        if self._g_f is not None:
            # the gain model (I9) while the model in force is one of it and it describes the data: its
            # residual is the noise (I11) and, before a redesign on it, the output-error model does not
            # fit significantly better (I15)
            gest = self._gain.estimate()
            if gest is not None and gest.s2_fit <= GAIN_FIT * noise:
                code, oe = self._consider_gain(gest, noise)
                if code is not None:
                    return code
        # the output-error model (I12) when the gain model does not fit: the efficient estimate
        early = False
        if oe is None:
            held = self._output_error_held(2 * self.n)
            if held:
                return self._note(6, held)
            oe, early = self._output_error(early=True)
        if oe is not None and oe.sigma2 <= GAIN_FIT * noise:
            if early and not self._in_force_unstable(oe):
                return self._note(6, f"output-error model: {self._iv.Sz:.0f} samples since the reference "
                                     f"moved, fewer than {MIN_SAMPLES_PER_PARAMETER} per coefficient: acted "
                                     "on only when the loop in force is unstable on it and on every extreme")
            return self._consider_estimate(oe, "output-error model: ", dominate=True)
        misfit = "" if oe is None else f" (the output-error model leaves s2 = {oe.sigma2 / noise:.3g} V)"
        if est is None:
            return self._note(6, f"ARX model (IV): the moments do not determine the model yet "
                                 f"({self._iv.samples} samples){misfit}")
        return self._consider_estimate(est, "ARX model (IV): ", suffix=misfit)

    def _nested_misfit(self, gest: GainEstimate, oe: IVEstimate) -> bool:
        """The F-test of the gain model inside the output-error model rejects it at ``significance`` (I15).

        ``F = ((SSE_g - SSE_oe) / (2 n - 1)) / (SSE_oe / (N - 2 n))`` against ``F(2 n - 1, N - 2 n)``:
        the plants ``(A, g B, C)`` are output-error models with ``2 n - 1`` constraints.
        """
        q = 2 * self.n
        N = oe.samples
        sse_oe = oe.sigma2 * (N - q)
        sse_g = gest.s2 * self._gain.Sw
        if not sse_oe > 0.0:
            return sse_g > 0.0
        F = max(sse_g - sse_oe, 0.0) / (q - 1) / (sse_oe / (N - q))
        return float(special.fdtrc(q - 1, N - q, F)) < self.design.significance

    def _output_error(self, early: bool = False) -> tuple[IVEstimate | None, bool]:
        """The output-error estimate (I12)-(I14) on the whole run, from the last one or the model in force.

        With 20 samples per parameter since the reference moved, as the IV estimate; with ``early``,
        from :data:`EARLY_SAMPLES_PER_PARAMETER` on, and the second value says the estimate is early (the
        caller acts on it only when the loop in force is unstable on it and on all its extremes).
        """
        moved = self._iv.Sz
        q = 2 * self.n
        need = (EARLY_SAMPLES_PER_PARAMETER if early else MIN_SAMPLES_PER_PARAMETER) * q
        if moved < need:
            return None, False
        start = self._theta_f if self._oe is None else self._oe.theta
        y = np.asarray(self._yh)
        u = np.r_[np.asarray(self._uh), np.zeros(y.size - len(self._uh))]
        oe = oe_estimate(start, self.n, u, y)
        if oe is not None and oe.sigma2 <= GAIN_FIT * self._noise_variance():
            # the next fit starts here; a fit that does not describe the data is no start (on the chain
            # with its springs at x0.7 an early one left every later fit without an estimate)
            self._oe = oe
            self._oe_at, self._oe_moved = y.size, int(moved)
        return oe, moved < MIN_SAMPLES_PER_PARAMETER * q

    def _in_force_unstable(self, est: IVEstimate) -> bool:
        """The loop in force is unstable on the estimate and on every extreme model of its ellipsoid."""
        d = self.design
        thetas = np.vstack([est.theta[None, :], est.extremes(d.significance)])
        return all(not loop_radius(self.controller, self.filter, *d.anchor.canonical(t), d.integrate) < 1.0
                   for t in thetas)

    def _consider_estimate(self, est: IVEstimate, label: str, dominate: bool = False,
                           suffix: str = "") -> int:
        """The redesign rule on an estimate of ``theta`` and its covariance (IV or output error).

        ``dominate``: when the loop in force is unstable on the estimate and on every extreme model, the
        robust-stability gate asks the new loop to be stable on the estimate only (the data reject a
        stable loop in force; keeping it is not the safe choice), instead of on every extreme.
        """
        d = self.design
        self._last = est
        test = "likelihood-ratio test" if isinstance(est, ClosedLoopEstimate) else "Wald test"  # (I24), (I5)
        pval = est.pvalue(self._theta_f)
        self._pvalue = pval
        if math.isnan(pval):  # the statistic is round-off: not evidence either way (IVEstimate.chi2)
            why = ("the model in force's loop would grow past the limit on these data" if test[0] == "l"
                   else "its covariance is numerically singular")
            return self._note(6, f"{label}the {test}'s statistic is not computed ({why}){suffix}")
        level = self._level()
        if not pval < level:
            return self._note(9, f"{label}{test} p = {pval:.3g} >= {level:.3g} (test {self._tests})"
                                 f"{suffix}")
        try:
            cand = d.anchor.realize(est.theta)
        except ValueError as exc:
            return self._note(4, str(exc))
        made = self._design(cand)
        if isinstance(made, int):
            return made
        ctrl, filt, gamma = made
        # stable on the estimate and on every extreme model the data cannot reject (I5); when the loop in
        # force is unstable on all of them (the output-error model: keeping it is not the safe choice),
        # on the estimate
        models = [d.anchor.canonical(theta) for theta in np.vstack([est.theta[None, :],
                                                                     est.extremes(d.significance)])]
        sums = d.integrate
        dominate = dominate and all(not loop_radius(self.controller, self.filter, *m, sums) < 1.0
                                    for m in models)
        for i, model in enumerate(models):
            rho = loop_radius(ctrl, filt, *model, sums)
            if not rho < 1.0 and (not dominate or i == 0):
                return self._note(10, f"{label}{test} p = {pval:.3g}; the new loop has radius {rho:.4g} "
                                      "on a model "
                                      f"the data cannot reject{suffix}")
        detail = f"{label}{test} p = {pval:.3g} on {est.samples:.0f} samples{suffix}"
        peak = step_peak(ctrl, filt, cand, d.integrate)
        if not peak <= d.max_input_ratio * d.peak_input:
            return self._note(11, f"{label}{test} p = {pval:.3g}; the new design's peak input {peak:.3g} "
                                  "exceeds "
                                  f"{d.max_input_ratio:g} x {d.peak_input:.3g}{suffix}")
        self._put(ctrl, filt, est.theta.copy(), gamma)
        self._g_f = None
        self._phi_f = None
        return self._note(1, detail)

    def _noise_variance(self) -> float:
        """The measurement noise variance a model's residual is held against (I11): the filter's ``V``."""
        return float(self.design.estimator.V[0, 0])

    def _consider_gain(self, gest: GainEstimate, noise: float) -> tuple[int | None, IVEstimate | None]:
        """The redesign rule on the gain model (I9)-(I11): the same steps, one parameter.

        Returns the code and the output-error estimate if one was made; the code is ``None`` when the
        output-error model rejects the gain model (I15): the check goes on with the other models.
        """
        g_f = float(self._g_f)  # type: ignore[arg-type]
        pval = gest.pvalue(g_f)
        self._pvalue = pval
        level = self._level()
        if not pval < level:
            return self._note(9, f"gain model: F-test p = {pval:.3g} >= {level:.3g} (test {self._tests}; "
                                 f"g = {gest.g:.4g}, s2 = {gest.s2_fit / noise:.3g} V)"), None
        oe = self._output_error()[0]
        if oe is not None and self._nested_misfit(gest, oe):
            return None, oe
        return self._redesign_gain(gest, pval), oe

    def _redesign_gain(self, gest: GainEstimate, pval: float) -> int:
        d = self.design
        sysm = d.system
        cand = sysm.with_matrices(B=gest.g * sysm.B)
        made = self._design(cand)
        if isinstance(made, int):
            return made
        ctrl, filt, gamma = made
        lo, hi = gest.interval(d.significance)
        for g in (gest.g, lo, hi):
            rho = loop_radius(ctrl, filt, sysm.A, g * sysm.B, sysm.C, d.integrate)
            if not rho < 1.0:
                return self._note(10, f"gain model: F-test p = {pval:.3g}; the new loop has radius {rho:.4g} "
                                      "at the "
                                      f"gain {g:.4g}, which the data cannot reject")
        peak = step_peak(ctrl, filt, cand, d.integrate)
        if not peak <= d.max_input_ratio * d.peak_input:
            return self._note(11, f"gain model: F-test p = {pval:.3g}; the new design's peak input "
                                  f"{peak:.3g} "
                                  f"exceeds {d.max_input_ratio:g} x {d.peak_input:.3g}")
        n = self.n
        theta = d.anchor.theta0.copy()
        theta[n:] *= gest.g
        self._put(ctrl, filt, theta, gamma)
        self._g_f = gest.g
        return self._note(1, f"gain model: g = {gest.g:.4g}, F-test p = {pval:.3g} on "
                             f"{gest.samples:.0f} samples")

    # -- several channels or a disturbance input: the channel-gain and output-error models ----------
    def _consider_channels(self) -> int:
        """One check with the models (I16)-(I20): the channel-gain model, then the output-error model.

        The same rule as :meth:`_consider` in units of the filter's ``V`` (a model describes the data
        when its weighted residual per observation is at most ``GAIN_FIT``); no ARX fallback (its
        instruments (I2) and its canonical form are single-input single-output).
        """
        assert self._cg is not None
        oe: IVEstimate | None = None
        if self._phi_f is not None:
            gest = self._cg.estimate()
            if gest is not None and gest.s2_fit <= GAIN_FIT:
                code, oe = self._consider_channel_gains(gest)
                if code is not None:
                    return code
        early = False
        if oe is None:
            held = self._output_error_held(self._free_coefficients())
            if held:
                return self._note(6, held)
            oe, early = self._output_error_channels(early=True)
        if oe is not None and oe.sigma2 <= GAIN_FIT:
            if early and not self._in_force_unstable(oe):
                return self._note(6, f"output-error model: {self._moved} samples since the reference moved, "
                                     f"fewer than {MIN_SAMPLES_PER_PARAMETER} per coefficient: acted on only "
                                     "when the loop in force is unstable on it and on every extreme")
            return self._consider_estimate(oe, "output-error model: ", dominate=True)
        if oe is None and self._closed_loop_due():
            cl = self._closed_loop_channels()
            if cl is not None and cl.sigma2 <= GAIN_FIT:
                return self._consider_estimate(cl, "closed-loop output-error model: ")
            if cl is not None:
                return self._note(6, f"no model describes the data: the closed-loop output-error model "
                                     f"leaves s2 = {cl.sigma2:.3g} V")
        q = self._free_coefficients()
        if oe is None:
            return self._note(6, f"output-error model: not determined yet ({self._moved} samples since the "
                                 f"reference moved, {MIN_SAMPLES_PER_PARAMETER} per coefficient needed for "
                                 f"{q}); the channel-gain model does not describe the data")
        return self._note(6, f"no model describes the data: the output-error model leaves s2 = "
                             f"{oe.sigma2:.3g} V, the channel-gain model more (there is no ARX fallback with "
                             "several channels or a disturbance input)")

    def _consider_channel_gains(self, gest: ChannelGainEstimate) -> tuple[int | None, IVEstimate | None]:
        """The redesign rule on the channel-gain model (I18)-(I19), as :meth:`_consider_gain`."""
        d = self.design
        phi_f = np.asarray(self._phi_f, dtype=float)
        pval = gest.pvalue(phi_f)
        self._pvalue = pval
        level = self._level()
        p = self.p
        shown = ", ".join(f"{v:.4g}" for v in gest.phi)
        if not pval < level:
            return self._note(9, f"channel-gain model: F-test p = {pval:.3g} >= {level:.3g} (test "
                                 f"{self._tests}; s, a = {shown}; s2 = {gest.s2_fit:.3g} V)"), None
        oe = self._output_error_channels()[0]
        if oe is not None:
            sse_oe = oe.sigma2 * (oe.samples * p - oe.dof)
            obs = oe.samples * p
            if sse_oe > 0.0:
                F = max(gest.sse - sse_oe, 0.0) / max(oe.dof - gest.rank, 1) / (sse_oe / (obs - oe.dof))
                if float(special.fdtrc(max(oe.dof - gest.rank, 1), obs - oe.dof, F)) < d.significance:
                    return None, oe  # (I15): the output-error model fits significantly better
        sysm = d.system
        cand = channel_model(sysm, gest.phi)
        made = self._design(cand)
        if isinstance(made, int):
            return made, oe
        ctrl, filt, gamma = made
        for phi in np.vstack([gest.phi[None, :], gest.extremes(d.significance)]):
            model = channel_model(sysm, phi)
            rho = loop_radius(ctrl, filt, model.A, model.B, model.C, d.integrate)
            if not rho < 1.0:
                return self._note(10, f"channel-gain model: F-test p = {pval:.3g}; the new loop has radius "
                                      f"{rho:.4g} at the gains {', '.join(f'{v:.4g}' for v in phi)}, which "
                                      "the data cannot reject"), oe
        peak = step_peak(ctrl, filt, cand, d.integrate)
        if not peak <= d.max_input_ratio * d.peak_input:
            return self._note(11, f"channel-gain model: F-test p = {pval:.3g}; the new design's peak input "
                                  f"{peak:.3g} exceeds {d.max_input_ratio:g} x {d.peak_input:.3g}"), oe
        anc = d.anchor
        assert isinstance(anc, IndexAnchor)
        self._put(ctrl, filt, anc.coordinates(cand), gamma)
        self._phi_f = gest.phi.copy()
        return self._note(1, f"channel-gain model: s, a = {shown}, F-test p = {pval:.3g} on "
                             f"{gest.samples:.0f} samples"), oe

    def _output_error_channels(self, early: bool = False) -> tuple[IVEstimate | None, bool]:
        """The output-error estimate (I20) on the whole run, from the last one or the model in force.

        As :meth:`_output_error`: 20 samples per coefficient since the reference moved, or, with
        ``early``, :data:`EARLY_SAMPLES_PER_PARAMETER` (the second value says the estimate is early); the
        next fit starts from this one only if it described the data.
        """
        anc = self.design.anchor
        assert isinstance(anc, IndexAnchor)
        q = self._free_coefficients()
        per = EARLY_SAMPLES_PER_PARAMETER if early else MIN_SAMPLES_PER_PARAMETER
        if self._moved < per * q:
            return None, False
        start = self._theta_f if self._oe is None else self._oe.theta
        y = np.asarray(self._yh)
        N = y.shape[0]
        u = np.zeros((N, self.m))
        u[: len(self._uh)] = np.asarray(self._uh).reshape(-1, self.m)
        dd = None
        if self.l:
            dd = np.zeros((N, self.l))
            dd[: len(self._dh)] = np.asarray(self._dh).reshape(-1, self.l)
        oe = oe_estimate_channels(start, anc, u, dd, y, self.design.estimator.V, per_parameter=per)
        if oe is not None and oe.sigma2 <= GAIN_FIT:
            self._oe = oe
            self._oe_at, self._oe_moved = N, self._moved
        return oe, self._moved < MIN_SAMPLES_PER_PARAMETER * q

    def _output_error_held(self, q: int) -> str:
        """Why this check holds the last output-error fit ((I12) or (I20)) instead of fitting again
        (:data:`OE_SCHEDULE`), or ``""`` when a fit is due: no fit yet that described the data, an early
        one (fewer than 20 samples per coefficient since the reference moved at its fit; ``q``
        coefficients), the run past ``OE_SCHEDULE`` times its samples, or the loop in force not stable on
        it."""
        oe = self._oe
        samples = len(self._yh)
        early = self._oe_moved < MIN_SAMPLES_PER_PARAMETER * q
        if oe is None or early or samples >= OE_SCHEDULE * self._oe_at:
            return ""
        d = self.design
        if not loop_radius(self.controller, self.filter, *d.anchor.canonical(oe.theta), d.integrate) < 1.0:
            return ""
        return (f"output-error model: held, fitted on {self._oe_at} samples; the next fit at "
                f"{math.ceil(OE_SCHEDULE * self._oe_at)} (OE_SCHEDULE) unless the loop in force is unstable "
                "on it")

    def _free_coefficients(self) -> int:
        """The coefficients of (I20) the data determine: ``p n + n m``, and ``n`` per disturbance that moved
        (the columns of ``E_o`` of one that stayed zero are held, :func:`oe_estimate_channels`)."""
        n, m, p = self.n, self.m, self.p
        moved = int(np.count_nonzero(self._d_moved))  # not a pass over the run's d at each call
        return p * n + n * m + n * moved

    def _closed_loop_due(self) -> bool:
        """The closed-loop output-error model (I21) is tried: the model in force's open-loop simulation is out
        of reach (``rho^N`` past ``GROWTH_LIMIT``), 40 samples per coefficient since the reference moved, the
        measured error sum, every applied input the law's own (a saturated input is not the linear loop
        (I21)), and 10 % more samples than at its last fit (the schedule bounds its cost)."""
        anc = self.design.anchor
        assert isinstance(anc, IndexAnchor)
        N = len(self._yh)
        if self.design.integrate != "measurement" or self._altered:
            return False
        if self._moved < CLOE_SAMPLES_PER_PARAMETER * anc.theta0.size or CLOE_SCHEDULE * self._cloe_at > N:
            return False
        Ao = anc.parts(self._theta_f)[0]
        return loop_growth(Ao, N) > GROWTH_LIMIT

    def _closed_loop_channels(self) -> IVEstimate | None:
        """The closed-loop output-error estimate (I21)-(I23) on the whole run, from the last one or the model
        in force."""
        anc = self.design.anchor
        assert isinstance(anc, IndexAnchor)
        N = len(self._yh)
        self._cloe_at = N
        y = np.asarray(self._yh)
        dw = np.asarray(self._dwh) if self.l else None
        x0 = np.zeros(self.n) if self.design.x0_hat is None else np.asarray(self.design.x0_hat)
        data = ClosedLoopData(list(self._segments), np.asarray(self._rwh), dw, y, x0)
        start = self._theta_f if self._cloe is None else self._cloe.theta
        est = cloe_estimate_channels(start, anc, data, self.design.estimator.V)
        if est is not None and est.sigma2 <= GAIN_FIT:
            self._cloe = est
        return est
