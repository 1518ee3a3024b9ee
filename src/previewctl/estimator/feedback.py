"""Output feedback: a state-feedback design of any kind that reads ``x``, fed by a Kalman filter.

:func:`with_estimator` composes a design whose kind reads the state
(``Kind.reads_state``: the preview law, APC, MRAC) with a
:class:`~previewctl.estimator.KalmanEstimator`. The result,
:class:`OutputFeedbackController`, reads only the measured ``y``: at each
sample

.. math::

    \\hat x = \\hat x(k|k) \\text{ (current form) or } \\hat x(k|k-1) \\text{ (predictor)},  \\tag{O1}

.. math::

    u(k) = \\mathcal{K}(\\hat x_{1:n},\\ y_s(k),\\ r(k..k+h) - \\hat d_y) - \\hat d_u,  \\tag{O2}

with :math:`\\mathcal{K}` the design's own law, and the filter's time update
fed the input the plant really got (``applied(u)``, after saturation). With a
model augmented by :func:`~previewctl.estimator.with_disturbance_states`, the
disturbance estimates :math:`\\hat d_u` (input) or :math:`\\hat d_y` (output)
are subtracted from the input or from the reference window: the model-based
route to offset-free tracking, beside the integral form's error sum

.. math::

    s(k) = s(k-1) + y_s(k) - r(k), \\qquad
    y_s(k) = y(k) \\ (\\text{integrate="measurement"}),\\ C_a \\hat x
    \\ (\\text{"estimate"}) \\text{ or } C_a \\hat x + G_v \\bar e(k)
    \\ (\\text{"filtered"}),                                                   \\tag{O3}

with :math:`\\bar e(k) = (1 - \\alpha) \\bar e(k-1) + \\alpha e(k)` a low-pass of
the innovation and :math:`G_v \\bar e` the low-passed residual
:math:`y - C_a \\hat x` (:math:`G_v = V (C P C' + V)^{-1}` in the current
form, :math:`I` in the predictor form). The sum of the measurement is
offset-free under any constant disturbance or model error that leaves the loop
stable, and integrates the measurement noise; the sum of the filter's output
(``C_a x(k|k) = y - V (C P C' + V)^-1 e`` in the current form) filters it, and
is offset-free only when the innovation vanishes at steady state, which one
disturbance state per output guarantees; the filtered sum is the measurement
below the corner :math:`\\alpha` (offset-free: :math:`\\bar e = e` at a steady
state) and the estimate above it (``docs/estimation.md`` section 5a). Its
corner is the state-feedback law's slowest pole,
:math:`\\alpha = 1 - \\rho(\\text{law})` (the filter's when the law has none), so
the correction settles as fast as the law itself. The default ``integrate="auto"`` is

.. math::

    \\text{"estimate" if } n_d = p \\text{, else "filtered"}.                \\tag{O4}

The combination of H-infinity gains with a Kalman filter is a
certainty-equivalence design (the gains act on the estimate as if it were the
state); it is not the H-infinity output-feedback synthesis (a second game
Riccati equation for the filter), which is a later step.

This module is layer 3 (beside :mod:`previewctl.design`): it names the design's
kind through :mod:`previewctl.kinds`, never its class.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any, cast

import numpy as np

from .._validation import FloatArray, real_array, vector
from ..kinds import kind_of, runtime_of
from ..options import IntegrateSource, check_option
from .disturbance import with_disturbance_states
from .filtering import KalmanFilterRuntime
from .kalman import KalmanEstimator

__all__ = [
    "OutputFeedbackController",
    "OutputFeedbackRuntime",
    "law_on_estimate",
    "lowpass_corner",
    "signal_layout",
    "with_estimator",
]

_F8 = np.dtype(float)

#: the fast path's product up to this many entries is one ``dot``; past it the narrow rows of
#: ``x(k|k), e(k), s(k)`` are a second product and the wide one is ``u``'s alone
_WIDE_MAX = 4096


@dataclass(frozen=True, eq=False)
class OutputFeedbackController:
    """A state-feedback design read through a Kalman filter (:func:`with_estimator`).

    Attributes
    ----------
    controller : object
        The state-feedback design (a ``PreviewController``, an APC or MRAC design).
    estimator : KalmanEstimator
        The filter; its model is the design's, or the design's augmented by
        disturbance states (``disturbance``).
    disturbance : {"input", "output"} or None
        What the estimator's extra states are (:func:`~previewctl.estimator.with_disturbance_states`).
    channels : tuple of int
        The inputs or outputs those states act on.
    x0_hat : ndarray or None
        The prior estimate ``x(0|-1)`` (of the estimator's whole state); zero when ``None``.
    integrate : {"measurement", "estimate", "filtered"}
        What the integral form's error sum adds up: the measured ``y(k)``,
        the filter's output ``C_a x_hat``, or the filter's output plus the
        low-passed residual (eq (O3); ``"auto"`` of :func:`with_estimator`
        resolved by (O4)).
    lowpass : float
        The corner ``alpha`` of the innovation's low-pass in the filtered
        error sum, ``e_bar(k) = (1 - alpha) e_bar(k-1) + alpha e(k)``
        (``integrate="filtered"``; zero otherwise).
    """

    controller: Any
    estimator: KalmanEstimator
    disturbance: str | None = None
    channels: tuple[int, ...] = ()
    x0_hat: FloatArray | None = None
    integrate: str = "measurement"
    lowpass: float = 0.0

    def __post_init__(self) -> None:
        # a filtered sum without a corner would never move e_bar: the estimate's sum, not offset-free
        if self.integrate == "filtered" and not 0.0 < self.lowpass <= 1.0:
            raise ValueError(f"lowpass must be in (0, 1] with integrate='filtered', got {self.lowpass!r} "
                             "(with_estimator sets it: lowpass_corner)")

    @property
    def system(self) -> Any:
        """The design model (the controller's)."""
        return self.controller.system

    @property
    def horizon(self) -> int:
        return int(self.controller.horizon)

    @property
    def m(self) -> int:
        return int(self.system.m)

    @property
    def form(self) -> str:
        """The estimator's form: ``"current"`` or ``"predictor"``."""
        return self.estimator.form

    @property
    def residual_gain(self) -> FloatArray:
        """``G_v`` of (O3): the map from the innovation ``e(k)`` to the residual ``y(k) - C_a x_hat``.

        ``V (C P C' + V)^-1`` in the current form (``C_a x(k|k) = y - V (C P C' + V)^-1 e``, from
        (K5)), the identity in the predictor form (``C_a x(k|k-1) = y - e``).
        """
        est = self.estimator
        if est.form != "current":
            return np.eye(est.p)
        # Vt symmetric: (Vt^-1 V)' = V Vt^-1
        return np.asarray(np.linalg.solve(est.innovation_covariance, est.V).T)

    def sum_size(self, Ki: Any) -> int:
        """Rows of the law's sum state: ``s(k)`` (p, integral form), and ``e_bar(k)`` (p) when filtered."""
        if Ki is None:
            return 0
        p = self.estimator.p
        return 2 * p if self.integrate == "filtered" else p

    def runtime(self) -> OutputFeedbackRuntime:
        """A fresh runtime (for :func:`previewctl.simulate` or your own loop)."""
        return OutputFeedbackRuntime(self)

    def linear_law(self) -> tuple[FloatArray, FloatArray, FloatArray, FloatArray, int]:
        """``(Ac, Bc, Cc, Dc, nz)``: the whole controller as one linear system, when it is one.

        States ``z = [x(k|k-1) (the filter's); s(k-1) (integral form); r(k..k+h-1); d(k..k+h-1)]``,
        inputs ``[y; r_ahead; d_ahead]`` (``r_ahead(k) = r(k+h)``), output ``u``; the runtime's
        equations, written out: the filter's update and time update (K5)-(K6) around the preview
        law of eq (2) on the estimate.

        Raises
        ------
        ValueError
            The law inside is not a fixed linear one (an adaptive law), or the
            estimator's model has a direct feedthrough ``D``.
        """
        inner, est = self.controller, self.estimator
        gains = tuple(getattr(inner, k, None) for k in ("Kx", "Ki", "Kd", "Kdist"))
        if gains[0] is None or gains[2] is None or hasattr(inner, "law"):
            raise ValueError("only a fixed linear law (a PreviewController) read through a filter is one "
                             "linear system; an adaptive law is not")
        model = est.system
        if np.any(model.D):
            raise ValueError("the estimator's model has a direct feedthrough D: the controller's linear form "
                             "is not written out for it")
        Kx, Ki, Kd, Kdist = (None if g is None else np.asarray(g, dtype=float) for g in gains)
        assert Kx is not None and Kd is not None
        ne, p = est.n, model.p
        h = Kd.shape[0] - 1
        l = 0 if Kdist is None else Kdist.shape[2]
        le = model.l
        ns = self.sum_size(Ki)
        sel, width = signal_layout([("xe", ne), ("s", ns), ("wr", h * p), ("wd", h * l), ("y", p), ("ra", p),
                                    ("da", l)])
        nz = ne + ns + h * p + h * l

        def ahead(i: int, line: str, inp: str, size: int) -> FloatArray:  # r(k+i) or d(k+i)
            return sel(inp, size) if i == h else sel(line, size, i * size)

        xf, e, s_next, u = law_on_estimate(
            self, (Kx, Ki, Kd, Kdist), xe=sel("xe", ne), y=sel("y", p),
            s_prev=sel("s", ns) if ns else None,
            r_at=lambda i: ahead(i, "wr", "ra", p), d_at=lambda i: ahead(i, "wd", "da", l))
        rows = [np.zeros((ne, width))] + ([] if s_next is None else [s_next])
        d_now = ahead(0, "wd", "da", l) if l else np.zeros((0, width))
        # x(k+1|k) = A x(k|k) + B u(k) + Lc e(k) (+ E d(k))   (K6)
        rows[0] = model.A @ xf + model.B @ u + est.cross_gain @ e + (model.E @ d_now if le and l else 0.0)
        for line, inp, size in (("wr", "ra", p), ("wd", "da", l)):
            for i in range(h if size else 0):
                rows.append(ahead(i + 1, line, inp, size))
        nxt = np.vstack(rows)
        return nxt[:, :nz], nxt[:, nz:], u[:, :nz], u[:, nz:], nz

    def to_control(self) -> Any:
        """The whole dynamic controller (filter and law) as a discrete python-control ``StateSpace``.

        Inputs ``[y; r_ahead]`` (``r_ahead(k) = r(k+h)``; then ``d_ahead``
        when the law previews ``d``), output ``u``; states the filter's
        ``x(k|k-1)``, the error sum and the delay lines (:meth:`linear_law`).
        Close it around a plant with ``control.feedback`` on its ``y`` input,
        or use :meth:`closed_loop`.

        Returns
        -------
        control.StateSpace

        Examples
        --------
        >>> import previewctl as pc
        >>> servo = pc.models.servomechanism()
        >>> est = pc.design_kalman(servo, W=1e-4, V=1e-4)
        >>> ctrl = pc.design_preview(servo, Q=20, R=1, horizon=7, estimator=est)
        >>> K = ctrl.to_control()
        >>> K.ninputs, K.noutputs, K.nstates        # y, r_ahead; x_hat (4), s (1), the low-pass (1), 7 delays
        (2, 1, 13)
        """
        import control

        Ac, Bc, Cc, Dc, _ = self.linear_law()
        sysm = self.system
        p, l = sysm.p, Dc.shape[1] - 2 * sysm.p
        inputs = ([f"y[{i}]" for i in range(p)] + [f"r_ahead[{i}]" for i in range(p)]
                  + [f"d_ahead[{i}]" for i in range(l)])
        return control.ss(Ac, Bc, Cc, Dc, sysm.dt, inputs=inputs, outputs=[f"u[{i}]" for i in range(sysm.m)],
                          name="output_feedback_controller")

    def closed_loop(self, plant: Any = None) -> Any:
        """The loop with ``plant`` (the design model by default) as python-control systems.

        A :class:`~previewctl.interop.ClosedLoop`: ``.system`` from
        ``r_ahead`` (and ``d`` when the plant has a disturbance input) to
        ``[y; u; e]``, ``.loop`` broken at the plant input (``L = -K P``, for
        ``control.margin``), with the filter inside the controller ``K``.

        Parameters
        ----------
        plant : DiscreteSystem or discrete-time LTI model, optional
            A plant without direct feedthrough.

        Returns
        -------
        ClosedLoop

        Raises
        ------
        ValueError
            The plant does not fit, has ``D != 0``, or the law is not linear.

        Examples
        --------
        >>> import control as ct
        >>> import previewctl as pc
        >>> servo = pc.models.servomechanism()
        >>> est = pc.design_kalman(servo, W=1e-4, V=1e-4)
        >>> ctrl = pc.design_preview(servo, Q=20, R=1, horizon=7, estimator=est)
        >>> loop = ctrl.closed_loop().loop  # of high order: margins from the frequency response
        >>> gm, pm, *_ = ct.stability_margins(loop, method="frd")  # the state feedback's: 0.578, 33.8
        >>> round(float(gm), 2), round(float(pm), 1)
        (1.29, 15.7)
        """
        import control

        from ..interop import ClosedLoop, as_system

        P = self.system if plant is None else as_system(plant, what="plant")
        Ac, Bc, Cc, Dc, nz = self.linear_law()
        n, m, p = P.n, P.m, P.p
        if (m, p) != (self.system.m, self.system.p):
            raise ValueError(f"the plant has (m, p) = {(m, p)}, the controller "
                             f"{(self.system.m, self.system.p)}")
        if np.any(P.D):
            raise ValueError("the plant has a direct feedthrough D: close the loop with control.feedback on "
                             "to_control()")
        l_in = Dc.shape[1] - 2 * p
        Dy, Dr = Dc[:, :p], Dc[:, p:]
        By, Br = Bc[:, :p], Bc[:, p:]
        h = self.horizon
        # X = [x_p; z], inputs [r_ahead; d_ahead]; the plant's own d(k) is not modelled here (E d = 0)
        A = np.block([[P.A + P.B @ Dy @ P.C, P.B @ Cc], [By @ P.C, Ac]])
        B = np.vstack([P.B @ Dr, Br])
        u_out = np.hstack([Dy @ P.C, Cc])
        ne, ns = self.estimator.n, self.sum_size(getattr(self.controller, "Ki", None))
        r_now = np.zeros((p, n + nz))
        if h:
            r_now[:, n + ne + ns: n + ne + ns + p] = np.eye(p)
        y_out = np.hstack([P.C, np.zeros((p, nz))])
        C = np.vstack([y_out, u_out, y_out - r_now])
        e_now = -np.eye(p, p + l_in) if not h else np.zeros((p, p + l_in))  # e = y - r(k); r_ahead at h = 0
        D = np.vstack([np.zeros((p, p + l_in)), Dr, e_now])
        system = control.ss(A, B, C, D, P.dt, name="output_feedback_closed_loop")
        # broken at the plant input: the controller sees y = C x_p with r = 0; L = -K P
        Al = np.block([[P.A, np.zeros((n, nz))], [By @ P.C, Ac]])
        Bl = np.vstack([P.B, np.zeros((nz, m))])
        loop = control.ss(Al, Bl, -u_out, np.zeros((m, m)), P.dt, name="loop_at_plant_input")
        return ClosedLoop(system=system, loop=loop, horizon=h)

    def __repr__(self) -> str:
        extra = f", {self.disturbance} disturbance states {list(self.channels)}" if self.disturbance else ""
        return (f"OutputFeedbackController({self.controller!r}, {self.estimator!r}{extra}, "
                f"integrate={self.integrate!r})")


def with_estimator(
    controller: Any,
    estimator: KalmanEstimator,
    *,
    disturbance: str | None = None,
    channels: Any = None,
    x0_hat: Any = None,
    integrate: IntegrateSource = "auto",
) -> OutputFeedbackController:
    """The output-feedback controller: ``controller``'s law on ``estimator``'s estimate.

    Parameters
    ----------
    controller : design
        A design whose kind reads the state (``previewctl.kinds.Kind.reads_state``).
    estimator : KalmanEstimator
        From :func:`~previewctl.design_kalman` on the controller's design model,
        or on it augmented by :func:`~previewctl.estimator.with_disturbance_states`.
    disturbance : {"input", "output"}, optional
        The estimator's model has disturbance states of this kind (then
        ``channels`` as given to ``with_disturbance_states``): their estimates
        are subtracted from the input or from the reference window.
    channels : sequence of int, optional
    x0_hat : array_like, optional
        The prior estimate of the estimator's state before ``y(0)`` (zero).
    integrate : {"auto", "measurement", "estimate"}
        What the integral form's error sum ``s(k) = s(k-1) + y_s(k) - r(k)``
        adds up (eq (O3) of ``docs/estimation.md``): ``"measurement"``, the
        measured ``y(k)`` (offset-free under any constant disturbance or model
        error that leaves the loop stable, but the sum integrates the
        measurement noise); ``"estimate"``, the filter's output
        ``C_a x_hat`` (the noise filtered; offset-free when the filter's
        model carries one disturbance state per output, otherwise only on
        the nominal model); ``"filtered"``, ``C_a x_hat + G_v e_bar(k)``
        with ``e_bar`` the innovation low-passed at the law's slowest pole
        (:func:`lowpass_corner`): the measurement below that corner, so
        offset-free as ``"measurement"`` is, the estimate above it.
        ``"auto"`` (default): ``"estimate"`` when the filter has ``p``
        disturbance states, ``"filtered"`` otherwise, so the default is
        always offset-free (O4). (The integral form needs ``D = 0``, so
        ``C_a x_hat`` is the whole model output.)

    Returns
    -------
    OutputFeedbackController

    Raises
    ------
    TypeError
        ``estimator`` is not a ``KalmanEstimator``, or ``controller`` is of no
        kind that reads the state.
    ValueError
        The estimator's model is not the controller's (or its augmentation
        ``disturbance`` says), a sampling time that differs, a bad ``x0_hat``,
        or ``integrate`` not one of its values.

    Examples
    --------
    >>> import numpy as np
    >>> import previewctl as pc
    >>> servo = pc.models.servomechanism()
    >>> ctrl = pc.design_preview(servo, Q=20, R=1, horizon=7)
    >>> of = pc.estimator.with_estimator(ctrl, pc.design_kalman(servo, W=1e-4, V=1e-4))
    >>> res = pc.simulate(servo, of, np.ones(150), noise=pc.NoiseSpec(std=1e-2, seed=1), start="positional")
    >>> bool(abs(res.y[-50:, 0].mean() - 1) < 0.02)
    True
    """
    if not isinstance(estimator, KalmanEstimator):
        raise TypeError(f"estimator must be a KalmanEstimator (from design_kalman), "
                        f"got {type(estimator).__name__}")
    kind = kind_of(controller)
    # a design of a state-reading kind that already reads y through its own filter (the self-tuning
    # controller from outputs carries an ``estimator``) is not wrapped a second time
    own_filter = isinstance(getattr(controller, "estimator", None), KalmanEstimator)
    if kind is None or not kind.reads_state or isinstance(controller, OutputFeedbackController) \
            or hasattr(controller, "step") or own_filter:
        name = "no registered kind" if kind is None else f"kind {kind.name!r}"
        if own_filter:
            name += ", which reads y through its own filter already"
        raise TypeError(f"controller must be a design whose kind reads the state (a PreviewController, "
                        f"an APC or MRAC design), got {type(controller).__name__} ({name})")
    sysm = controller.system
    model = estimator.system
    if not math.isclose(model.dt, sysm.dt, rel_tol=1e-9):
        raise ValueError(f"the estimator samples at dt = {model.dt:g}, the controller at {sysm.dt:g}")
    chans: tuple[int, ...] = ()
    if disturbance is None and channels is None and model.n > sysm.n:
        disturbance, channels = _infer(sysm, model)
    if disturbance is None:
        expected = sysm
        if channels is not None:
            raise ValueError("channels is for disturbance = 'input' or 'output'")
    else:
        if disturbance not in ("input", "output"):
            raise ValueError(f"disturbance must be 'input', 'output' or None, got {disturbance!r}")
        expected = with_disturbance_states(sysm, where=disturbance, channels=channels)  # type: ignore[arg-type]
        size = sysm.m if disturbance == "input" else sysm.p
        chans = tuple(range(size)) if channels is None else tuple(int(c) for c in channels)
    same = (model.A.shape == expected.A.shape and model.C.shape == expected.C.shape
            and all(np.array_equal(getattr(model, k), getattr(expected, k)) for k in "ABCD"))
    if not same:
        what = "the controller's design model" if disturbance is None else \
            f"with_disturbance_states(controller.system, where={disturbance!r}, channels={channels!r})"
        raise ValueError(f"the estimator's model (n = {model.n}, p = {model.p}) must be {what} "
                         f"(n = {expected.n}, p = {expected.p}): design the filter on it")
    x0 = None
    if x0_hat is not None:
        x0 = vector("x0_hat", real_array("x0_hat", x0_hat, "a real vector"), model.n).copy()
        x0.setflags(write=False)
    integrate = check_option("integrate", integrate, IntegrateSource)  # type: ignore[assignment]
    if integrate == "auto":  # (O4): the estimate where offset-free (p disturbance states), else filtered
        integrate = "estimate" if len(chans) == model.p else "filtered"
    lowpass = lowpass_corner(controller, estimator) if integrate == "filtered" else 0.0
    return OutputFeedbackController(controller, estimator, disturbance, chans, x0, integrate, lowpass)


def lowpass_corner(controller: Any, estimator: KalmanEstimator) -> float:
    """The corner ``alpha`` of the filtered error sum (O3): ``1 - rho``, ``rho`` the law's slowest pole.

    ``rho`` is the spectral radius of the state-feedback loop on the design model (the design's
    ``spectral_radius``); for a law without one (an adaptive law), the filter's (``|est.poles|``).
    The innovation's low-pass then settles as fast as the law's own slowest mode: a slower corner
    would keep an offset longer than the state feedback takes to settle, a faster one lets more of
    the measurement noise into the sum (docs/estimation.md section 5a).

    Examples
    --------
    >>> import previewctl as pc
    >>> from previewctl.estimator.feedback import lowpass_corner
    >>> servo = pc.models.servomechanism()
    >>> ctrl = pc.design_preview(servo, Q=20, R=1, horizon=7)
    >>> alpha = lowpass_corner(ctrl, pc.design_kalman(servo, W=1e-5, V=1e-4, G=servo.B))
    >>> round(alpha, 4), round(1 - ctrl.spectral_radius, 4)
    (0.0944, 0.0944)
    """
    rho = getattr(controller, "spectral_radius", None)
    if not isinstance(rho, (int, float)) or not 0.0 <= float(rho) < 1.0:
        rho = float(np.abs(estimator.poles).max()) if estimator.poles.size else 0.0
    return float(min(max(1.0 - float(rho), 1e-6), 1.0))


def _infer(sysm: Any, model: Any) -> tuple[str | None, Any]:
    """The disturbance states of an augmented model: ``("input", channels)`` when each extra column of
    ``A`` is a column of ``B``, ``("output", channels)`` when each extra column of ``C`` is one of ``I``."""
    n = sysm.n
    Bd, Cd = model.A[:n, n:], model.C[:, n:]
    ins = [next((j for j in range(sysm.m) if np.array_equal(Bd[:, i], sysm.B[:, j])), None)
           for i in range(Bd.shape[1])]
    if np.any(Bd) and all(j is not None for j in ins):
        return "input", ins
    eye = np.eye(sysm.p)
    outs = [next((j for j in range(sysm.p) if np.array_equal(Cd[:, i], eye[:, j])), None)
            for i in range(Cd.shape[1])]
    if not np.any(Bd) and all(j is not None for j in outs):
        return "output", outs
    return None, None


def signal_layout(blocks: list[tuple[str, int]]) -> tuple[Callable[..., FloatArray], int]:
    """``(sel, width)`` for a signal vector of named blocks laid end to end: ``sel(name, size, offset=0)``
    is the map (rows) from the vector to ``size`` entries of block ``name`` from ``offset``."""
    cols, at = {}, 0
    for name, size in blocks:
        cols[name] = at
        at += size

    def sel(name: str, size: int, offset: int = 0) -> FloatArray:
        out = np.zeros((size, at))
        out[:, cols[name] + offset: cols[name] + offset + size] = np.eye(size)
        return out

    return sel, at


def law_on_estimate(
    design: OutputFeedbackController,
    gains: tuple[FloatArray, FloatArray | None, FloatArray, FloatArray | None],
    *,
    xe: FloatArray,
    y: FloatArray,
    s_prev: FloatArray | None,
    r_at: Callable[[int], FloatArray],
    d_at: Callable[[int], FloatArray] | None = None,
) -> tuple[FloatArray, FloatArray, FloatArray | None, FloatArray]:
    """One sample of the output-feedback controller as linear maps: ``(x(k|k), e(k), s(k), u(k))``.

    The filter's update (K5) and the preview law of eq (2) on the estimate, with the disturbance
    states' estimates subtracted (module docstring, (O1)-(O2)), written once for every linear form
    of the controller: :meth:`OutputFeedbackController.linear_law`, the runtime's folded step and
    the loop matrix of :mod:`previewctl.controllers.output_feedback`. Each argument is the map
    (rows) from the caller's own signal vector to ``x(k|k-1)``, ``y(k)``, ``s(k-1)`` (``None`` in
    the plain form; ``[s(k-1); e_bar(k-1)]`` with ``integrate="filtered"``, and so is ``s(k)``),
    ``r(k+i)`` and ``d(k+i)``; ``gains`` is ``(Kx, Ki, Kd, Kdist)``.
    """
    Kx, Ki, Kd, Kdist = gains
    est = design.estimator
    n, ne, m = Kx.shape[1], est.n, Kx.shape[0]
    e = y - est.system.C @ xe                  # the innovation (K5)
    xf = xe + est.M @ e                        # x(k|k)
    xl = xf if design.form == "current" else xe
    # the error sum reads y(k), or the filter's output C_a x_hat   (O3)
    y_sum = y if design.integrate == "measurement" else est.system.C @ xl
    d_hat = xl[n:]
    sel_d = np.zeros((m if design.disturbance == "input" else y.shape[0], ne - n))
    if design.disturbance is not None:
        sel_d[list(design.channels), np.arange(ne - n)] = 1.0
    # an output disturbance: the law sees the plant without it, r - d (and y - d, below)
    shift = sel_d @ d_hat if design.disturbance == "output" else np.zeros_like(y)
    u = Kx @ xl[:n]
    for i in range(Kd.shape[0]):
        u = u + Kd[i] @ (r_at(i) - shift)
        if Kdist is not None and d_at is not None:
            u = u + Kdist[i] @ d_at(i)
    s_new = None
    if Ki is not None and s_prev is not None:
        p = y.shape[0]
        if design.integrate == "filtered":
            # e_bar(k) = (1 - alpha) e_bar(k-1) + alpha e(k); y_s = C_a x_hat + G_v e_bar(k)   (O3)
            alpha = design.lowpass
            e_bar = (1.0 - alpha) * s_prev[p:] + alpha * e
            y_sum = est.system.C @ xl + design.residual_gain @ e_bar
            s_prev = s_prev[:p]
        # s(k) = s(k-1) + (y(k) - d) - (r(k) - d): the shift cancels in the error sum
        s_new = s_prev + y_sum - r_at(0)
        u = u + Ki @ s_new
        if design.integrate == "filtered":
            s_new = np.vstack([s_new, e_bar])
    if design.disturbance == "input":
        u = u - sel_d @ d_hat
    return xf, e, s_new, u


class OutputFeedbackRuntime:
    """The run-time form of :class:`OutputFeedbackController`: reads ``y`` only.

    ``step(x, y, r_window, d_window)`` ignores ``x`` (``None`` is the usual
    value; :func:`previewctl.simulate` never passes the true state to a
    runtime whose ``reads_state`` is false); :meth:`applied` gives the filter
    the input the plant really got (without it, the next step assumes the
    input it returned).

    For a fixed preview law in positional form on a model without ``D``, a
    sample is one product: the previous sample's time update and error sum,
    this sample's update and the law, folded together (:meth:`_build_fold`);
    :meth:`applied` only writes the input. Samples with a missing ``y``, the filter off its
    steady state, or inputs that are not float64 arrays of the right shapes
    take the general path (the filter's :meth:`~KalmanFilterRuntime.update`
    and :meth:`~KalmanFilterRuntime.predict` around the law's own step), from
    the same state; the two paths are tested equal.
    """

    reads_state = False

    def __init__(self, design: OutputFeedbackController) -> None:
        if not isinstance(design, OutputFeedbackController):
            raise TypeError(f"design must be an OutputFeedbackController, got {type(design).__name__}")
        self.design = design
        self.inner = runtime_of(design.controller)
        self._filter = KalmanFilterRuntime(design.estimator, x0_hat=design.x0_hat)
        sysm = design.system
        self.horizon = int(self.inner.horizon)
        self.n, self.m, self.p = sysm.n, sysm.m, sysm.p
        self.l = int(getattr(self.inner, "l", 0))
        self.dt = float(sysm.dt)
        self._current = design.estimator.form == "current"
        self._u = np.zeros(self.m)
        self._stepped = False
        self._xh: FloatArray | None = np.zeros(design.estimator.n)  # None: read it off the fast path's o(k)
        self._d: FloatArray | None = None
        self._model_l = design.estimator.system.l
        self._inner_applied = getattr(self.inner, "applied", None)
        # the filtered error sum's low-passed innovation e_bar (O3), and its map to the residual
        self._filtered = design.integrate == "filtered"
        self._eb = np.zeros(self.p if self._filtered else 0)
        self._Gv = design.residual_gain if self._filtered else np.zeros((0, 0))
        self._build_fold()

    # -- the fast path --------------------------------------------------------------------------
    def _build_fold(self) -> None:
        """The fast path's product, and the state it owns.

        One sample of the filter and the law, (K5), the law of eq (2) on the estimate and (K6), is
        ``o(k) = [x(k|k); e(k); s(k); u(k)] = M1 [z(k); y(k); r(k..k+h); d(k..k+h)]`` with
        ``z(k) = [x(k|k-1); s(k-1)] = T2 o(k-1)`` (the time update and the error sum, with ``u(k-1)``
        the input applied). The fast path keeps ``o(k-1)`` and folds ``T2`` into the next sample's
        product: ``o(k) = N [o(k-1); z0; y(k); r; d]`` with ``N = [M1_z T2, M1_z, M1_rest]``, so a sample
        is one product and :meth:`applied` writes ``u`` into ``o(k-1)``. ``z0`` is zero except on the
        first fast sample, which starts from the filter's and the law's own state ``z`` (``o = 0``).
        Past ``_WIDE_MAX`` entries the rows of ``x(k|k), e(k), s(k)``, which read ``r(k)`` at most,
        are a second, narrow product, so the wide one is ``u``'s alone (as many rows as the
        state-feedback step's).
        """
        self._M1: FloatArray | None = None
        self._fast_owns = False
        inner, est, d = self.inner, self.design.estimator, self.design
        ctrl = cast(Any, getattr(inner, "controller", None))
        kd = inner.kernel_data() if callable(getattr(inner, "kernel_data", None)) else None
        fixed = ctrl is not None and kd is ctrl and type(inner).__name__ == "PreviewRuntime"
        if not fixed or np.any(est.system.D) or self._model_l:
            return
        gains: list[Any] = [ctrl.Kx, ctrl.Ki, ctrl.Kd, ctrl.Kdist]
        Kx, Ki, Kd, Kdist = (None if g is None else np.asarray(g, dtype=float) for g in gains)
        assert Kx is not None and Kd is not None
        model = est.system
        ne, p, m = est.n, self.p, self.m
        h1, l = Kd.shape[0], self.l
        ns = d.sum_size(Ki)  # s(k-1), and e_bar(k-1) when filtered
        nz, no = ne + ns, ne + p + ns + m
        sel, width = signal_layout([("xe", ne), ("s", ns), ("y", p), ("rw", h1 * p), ("dw", h1 * l)])
        xf, e, s_next, u = law_on_estimate(
            d, (Kx, Ki, Kd, Kdist), xe=sel("xe", ne), y=sel("y", p),
            s_prev=sel("s", ns) if ns else None, r_at=lambda i: sel("rw", p, i * p),
            d_at=(lambda i: sel("dw", l, i * l)) if l else None)
        s_new = np.zeros((0, width)) if s_next is None else s_next
        M1 = np.vstack([xf, e, s_new, u])
        self._M1 = M1
        # z(k+1) = [x(k+1|k); s(k)] = T2 [x(k|k); e(k); s(k); u(k)]   (K6)
        T2 = np.zeros((nz, no))
        T2[:ne, :ne] = model.A
        T2[:ne, ne:ne + p] = est.cross_gain
        T2[:ne, ne + p + ns:] = model.B
        T2[ne:, ne + p:ne + p + ns] = np.eye(ns)
        self._T2 = T2
        # o(k) = [M1_z T2, M1_z, M1_rest] [o(k-1); z0; y(k); r; d]
        N = np.hstack([M1[:, :nz] @ T2, M1[:, :nz], M1[:, nz:]])
        self._wide = N.size > _WIDE_MAX
        if self._wide:
            head = no + nz + 2 * p  # o(k-1), z0, y(k), r(k): all that x(k|k), e(k), s(k) read
            if np.any(N[:no - m, head:]):  # pragma: no cover - the law's structure (O1)-(O3) excludes it
                raise AssertionError("x(k|k), e(k) or s(k) read the preview window beyond r(k)")
            self._N_top = np.ascontiguousarray(N[:no - m, :head])
            self._N_u = np.ascontiguousarray(N[no - m:])
        self._N = np.ascontiguousarray(N)
        self._sizes = (ne, ns, p, h1 * p, h1 * l, m, no, nz)
        self._u_out = np.zeros(m)
        self._alloc()

    def _alloc(self) -> None:
        """The fast path's two buffers ``w = [o(k-1); z0; y(k); r; d]``, in turn: a sample reads one and
        writes its ``o(k)`` into the head of the other, which the next sample reads (no copy)."""
        _, _, p, nr, nd, m, no, nz = self._sizes
        bufs = []
        for _ in range(2):
            w = np.zeros(no + nz + p + nr + nd)
            at = no + nz
            # (w, o, o's rows x|e|s, o's u, z0, y slot, r slot, d slot, the head the narrow rows read)
            bufs.append((w, w[:no], w[:no - m], w[no - m:no], w[no:at], w[at:at + p], w[at + p:at + p + nr],
                         w[at + p + nr:], w[:at + 2 * p]))
        self._bufs = bufs
        self._cur, self._nxt = bufs
        self._z0_set = False

    def __getstate__(self) -> dict[str, Any]:
        state = {k: v for k, v in self.__dict__.items() if k not in ("_bufs", "_cur", "_nxt")}
        if self._M1 is not None:
            state["_saved"] = (self._cur[0].copy(), self._nxt[0].copy())
        return state

    def __setstate__(self, state: dict[str, Any]) -> None:
        saved = state.pop("_saved", None)
        self.__dict__.update(state)
        if saved is not None:
            z0_set = self._z0_set
            self._alloc()
            self._cur[0][...], self._nxt[0][...] = saved
            self._z0_set = z0_set

    def _z_now(self) -> FloatArray:
        """``z = [x(k|k-1); s(k-1)]`` of the sample in progress (of the next one after :meth:`applied`)."""
        cur = self._cur
        return np.asarray(self._T2 @ cur[1] + cur[4])

    def _to_general(self) -> None:
        """Hand the state from the fast path's buffers to the filter and the law (the general path's)."""
        if not self._fast_owns:
            return
        ne, ns, p = self._sizes[:3]
        flt = self._filter
        z = self._z_now()
        flt._xp[...] = z[:ne]  # x(k|k-1), or x(k+1|k) after applied()
        if self._stepped:  # between step and applied: x(k|k), e(k) and s(k) of this sample
            o = self._nxt[1]
            flt._xf[...] = o[:ne]
            flt._e[...] = o[ne:ne + p]
            flt._updated, flt._missing = True, ()
            sums = o[ne + p:ne + p + ns]
        else:
            flt._updated = False
            sums = z[ne:]
        if ns:  # s, then e_bar when filtered
            self.inner._esum[...] = sums[:p]
            self._eb[...] = sums[p:]
        self._fast_owns = False

    def _to_fast(self) -> None:
        """Take the state from the filter and the law (before a fast sample): ``o(k-1) = 0``, ``z0 = z``."""
        ne, ns = self._sizes[:2]
        cur = self._cur
        cur[1][...] = 0.0
        cur[4][:ne] = self._filter._xp
        if ns:
            p = self._sizes[2]
            cur[4][ne:ne + p] = self.inner._esum
            cur[4][ne + p:] = self._eb
        self._z0_set = True
        self._fast_owns = True

    @property
    def filter(self) -> KalmanFilterRuntime:
        """The Kalman filter at run time (its state brought up to date)."""
        self._to_general()
        return self._filter

    # -- the protocol ---------------------------------------------------------------------------
    def __repr__(self) -> str:
        return f"OutputFeedbackRuntime({self.design!r})"

    def reset(self) -> None:
        """The filter back to ``x0_hat`` and the law to its start."""
        self.inner.reset()
        self._filter.reset(self.design.x0_hat)
        self._eb[...] = 0.0
        self._stepped = False
        self._fast_owns = False
        self._xh = np.zeros(self.design.estimator.n)

    @property
    def estimate(self) -> FloatArray:
        """The estimate the law used at the last step (of the estimator's whole state)."""
        xh = self._xh
        if xh is None:  # the last step was a fast one: read it off o(k)
            ne, p = self._sizes[0], self._sizes[2]
            o = self._nxt[1] if self._stepped else self._cur[1]  # o(k): written, then read by the next sample
            # x(k|k), or x(k|k-1) = x(k|k) - M e(k)   (K5)
            xh = o[:ne].copy() if self._current else o[:ne] - self.design.estimator.M @ o[ne:ne + p]
        return np.array(xh)

    def _fast_step(self, y: Any, r_window: Any, d_window: Any) -> FloatArray | None:
        """The folded step, or ``None`` when this sample takes the general path.

        A non-finite ``y`` (NaN: a channel not measured) makes the product non-finite: the sample then
        goes the general way, from the state the product did not touch (``o(k-1)`` in the buffer read).
        """
        if self._M1 is None:
            return None
        nr, nd = self._sizes[3], self._sizes[4]
        cur = self._cur
        try:
            ok = y.dtype is _F8 and y.shape == cur[5].shape and r_window.dtype is _F8 and r_window.size == nr
            if nd:
                ok = ok and d_window is not None and d_window.dtype is _F8 and d_window.size == nd
        except AttributeError:
            return None
        if not ok:
            return None
        if not self._fast_owns:
            if not self._filter._steady:
                return None
            self._to_fast()
        cur[5][...] = y
        cur[6][...] = r_window.reshape(-1)
        if nd:
            cur[7][...] = d_window.reshape(-1)
        nxt = self._nxt
        if self._wide:
            np.dot(self._N_top, cur[8], out=nxt[2])
            np.dot(self._N_u, cur[0], out=nxt[3])
        else:
            np.dot(self._N, cur[0], out=nxt[1])
        o = nxt[1]
        if not float(o.dot(o)) < math.inf:
            if not float(y.dot(y)) < math.inf:  # a missing (NaN) or infinite y: the general path says which
                return None
            raise ValueError("the estimate x(k|k) is no longer finite (an input or a measurement too large, "
                             "or an unstable model run open loop for too long)")
        self._xh = None
        u = nxt[3].copy()
        self._u_out = u
        return u

    def step(self, x: Any, y: Any, r_window: Any, d_window: Any = None) -> FloatArray:
        """``u(k)`` from ``y(k)`` and the preview window; ``x`` is not read.

        A NaN entry of ``y`` is a channel not measured at this sample (the
        filter predicts it); an all-NaN ``y`` skips the measurement update.
        """
        if self._stepped:  # no applied() since the last step: the plant got the u we computed
            self.applied(self._u)
        fast = self._fast_step(y, r_window, d_window)
        if fast is not None:
            self._u = fast
            self._stepped = True
            return fast
        self._to_general()
        flt = self._filter
        self._d = None if d_window is None or not self._model_l else np.asarray(d_window, dtype=float)[0]
        prior = flt.predicted
        xh = flt.update(y)
        if not self._current:
            xh = prior
        d = self.design
        n = self.n
        rw = r_window
        y_law = np.asarray(y, dtype=float)
        if d.integrate == "estimate":  # the error sum reads the filter's output C_a x_hat   (O3)
            y_law = d.estimator.system.C @ xh
        elif self._filtered:  # C_a x_hat + G_v e_bar(k), e_bar held on a channel not measured   (O3)
            alpha, held = d.lowpass, list(flt._missing)
            e_bar = (1.0 - alpha) * self._eb + alpha * flt._e
            e_bar[held] = self._eb[held]
            self._eb = e_bar
            y_law = d.estimator.system.C @ xh + self._Gv @ e_bar
        elif np.isnan(y_law).any():  # the law's error sum reads y: the model's output where y is missing
            y_law = np.where(np.isnan(y_law), d.estimator.system.C @ xh, y_law)
        if d.disturbance == "output":  # the law sees the plant without the output disturbance: y - d, r - d
            rw = np.array(r_window, dtype=float)
            rw[:, list(d.channels)] -= xh[n:]
            y_law = y_law.copy()
            y_law[list(d.channels)] -= xh[n:]
        u = np.array(self.inner.step(xh[:n], y_law, rw, d_window if self.l else None), dtype=float)
        if d.disturbance == "input":
            u[list(d.channels)] -= xh[n:]
        self._u, self._xh = u, xh
        self._stepped = True
        return u

    def applied(self, u: FloatArray) -> None:
        """The input the plant received (after saturation): the law and the filter learn from it."""
        if self._fast_owns:
            if u is self._u_out:  # the array step returned: a float64 of shape (m,), finite when returned
                ok = True
            else:
                try:
                    ok = u.dtype is _F8 and u.shape == self._u_out.shape and float(u.dot(u)) < math.inf
                except AttributeError:
                    ok = False
            if ok and self._stepped:
                # o(k), in the other buffer, is the next sample's o(k-1), with the input applied:
                # z(k+1) = T2 o(k)   (K6)
                nxt = self._nxt
                nxt[3][...] = u
                if self._z0_set:
                    self._cur[4][...] = 0.0
                    self._z0_set = False
                self._cur, self._nxt = nxt, self._cur
                self._stepped = False
                return  # the law inside is a PreviewRuntime, whose applied() does nothing
            self._to_general()
        if self._inner_applied is not None:
            self._inner_applied(u)
        self._filter.predict(np.asarray(u, dtype=float), self._d)
        self._stepped = False

    def record(self) -> dict[str, Any]:
        """The law's own records, and the estimate ``x_hat`` the law used."""
        rec = dict(self.inner.record())
        rec["x_hat"] = self.estimate
        return rec

    def kernel_data(self) -> None:
        """No fast kernel: the plain loop runs it."""
        return None
