"""Online estimation of the plant for the self-tuning preview controller.

Two estimators of the one-step model ``x(k) = A x(k-1) + B u(k-1) + E d(k-1)``
from the measured state and the input the plant received, and the test that
decides whether an estimate is good enough to redesign on.

:class:`RegularizedRLS`
    Recursive least squares of the unstructured ``[A B]`` with exponential
    forgetting *regularized toward the prior* (Kulhavy & Zarrop 1993): in
    information form

    .. math::

        H(k) &= \\lambda H(k-1) + (1 - \\lambda) H_0 + \\varphi(k) \\varphi(k)^T, \\\\
        G(k) &= \\lambda G(k-1) + (1 - \\lambda) \\Theta_0 H_0 + x(k) \\varphi(k)^T,
        \\qquad \\hat\\Theta(k) = G(k) H(k)^{-1},

    with ``phi = [x(k-1); u(k-1)]``, ``H(0) = H_0`` and ``G(0) = Theta_0 H_0``
    (``Theta_0 = [A B]`` of the design model). Plain forgetting lets ``H``
    decay to zero in directions the data do not excite, so the covariance
    ``H^-1`` grows without bound during a long hold and the estimate bursts
    when excitation returns; here ``H(k) >= H_0`` for every ``k``, so the
    covariance stays below ``H_0^-1``, and an unexcited direction relaxes to
    the prior (after about ``ln(|phi|^2 / w) / (1 - lambda)`` samples for
    ``H_0 = w I``) instead of drifting. Rows known exactly (an integrator
    chain) can be held at the prior.
:class:`ParameterEstimator`
    The physical parameters ``theta`` of a user's :class:`Parametrization`
    (``theta -> DiscreteSystem``) by the recursive Gauss-Newton (prediction
    error) method with the same regularized forgetting, the model linearized
    about the estimate and re-linearized at every redesign check; the
    estimate is kept inside the given bounds.

:func:`lookahead_error` is the validation both use: the ``M``-step-ahead
prediction error of a model over the recent window, from each measured state
with the applied inputs. A one-step (equation) error is what least squares
minimizes, so it always favours the fit, and with noisy states it favours a
biased one (errors in variables: the noise on ``x(k-1)`` shrinks the estimated
``A``); a model that is biased that way predicts worse several steps ahead,
where a model that really fits the plant predicts better.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np
from scipy import special
from scipy.linalg import lapack

from .._validation import FloatArray, readonly
from ..system import DiscreteSystem

__all__ = ["ParameterEstimator", "Parametrization", "RegularizedRLS", "f_test", "lookahead_error"]


_posv = lapack.dposv

#: :meth:`ParameterEstimator.relinearize` rebuilds the linearization only once the estimate has moved
#: by more than this since the last one (largest ``|theta_i - theta_c,i| / max(|theta_c,i|, 1)``, the
#: scale of the finite-difference steps): the first-order model in force is then within about
#: ``0.5 |d2[A B]/dtheta2| (1e-4)^2``, some 1e-8 relative, of the model at the estimate
RELINEARIZE_RTOL = 1e-4


def check_forgetting(forgetting: Any) -> float:
    lam = float(forgetting) if isinstance(forgetting, (int, float, np.floating)) else math.nan
    if isinstance(forgetting, bool) or not (0.0 < lam <= 1.0):
        raise ValueError(f"forgetting must be a number in (0, 1], got {forgetting!r}")
    return lam


class RegularizedRLS:
    """Least squares of ``target = Theta phi`` with forgetting regularized toward ``Theta_0``.

    Parameters
    ----------
    theta0 : ndarray, (q, r)
        The prior ``Theta_0`` (``[A B]`` of the design model).
    forgetting : float in (0, 1]
        ``lambda``; the memory is about ``1 / (1 - lambda)`` samples.
    prior : ndarray, (r, r)
        ``H_0``, positive definite: the prior's information.
    held : sequence of int
        Rows of ``Theta`` held at the prior (known exactly).
    """

    def __init__(self, theta0: FloatArray, *, forgetting: float, prior: FloatArray, held: Sequence[int] = ()):
        self.theta0 = readonly(theta0)
        self.forgetting = check_forgetting(forgetting)
        self.H0 = readonly(prior)
        self.held = tuple(int(i) for i in held)
        self._G0 = self.theta0 @ self.H0
        # H and G as the two blocks of one matrix [H; G]: one update of three operations
        self._M0 = (1.0 - self.forgetting) * np.vstack([self.H0, self._G0])
        self._held_idx = list(self.held)
        self.reset()

    def reset(self) -> None:
        r = self.H0.shape[0]
        self._M = np.vstack([self.H0, self._G0])
        self.H = self._M[:r]
        self.G = self._M[r:]
        self._z = np.empty(self._M.shape[0])
        self._theta: FloatArray | None = None  # the estimate of the data so far, once computed
        self.samples = 0

    @property
    def moments(self) -> FloatArray:
        """``[H; G]``, the live storage :meth:`update` writes (a compiled update writes it in place, then
        calls :meth:`changed`)."""
        return self._M

    @property
    def increment(self) -> FloatArray:
        """``(1 - lambda) [H_0; G_0]``, what each :meth:`update` adds besides the sample."""
        return self._M0

    def adopt(self, storage: FloatArray) -> None:
        """Keep ``[H; G]`` in ``storage`` from now on (a slice of a batch's stacked array), its values copied.

        ``storage`` must have the shape of :attr:`moments`; ``H`` and ``G`` become views of it.
        """
        if storage.shape != self._M.shape:
            raise ValueError(f"storage must have shape {self._M.shape}, got {storage.shape}")
        storage[...] = self._M
        r = self.H0.shape[0]
        self._M, self.H, self.G = storage, storage[:r], storage[r:]
        self._theta = None

    def changed(self) -> None:
        """Say that ``H`` and ``G`` changed outside :meth:`update` (a compiled update of ``[H; G]``)."""
        self._theta = None

    def update(self, phi: FloatArray, target: FloatArray) -> None:
        """Add one sample: ``target ~ Theta phi``."""
        self._theta = None
        # H = lam H + (1 - lam) H0 + phi phi',  G = lam G + (1 - lam) Theta0 H0 + target phi'
        r = phi.shape[0]
        z = self._z
        z[:r] = phi
        z[r:] = target
        M = self._M
        M *= self.forgetting
        M += self._M0
        M += np.multiply.outer(z, phi)
        self.samples += 1

    def estimate(self) -> FloatArray:
        """``Theta = G H^-1``, held rows at the prior.

        Solved once per sample: the records of a run and the redesign check of the same
        sample share one Cholesky solve (a new array each call).
        """
        if self._theta is None:
            # H is symmetric positive definite (H >= H0 > 0): Cholesky, LAPACK posv
            sol, info = _posv(self.H, self.G.T)[1:]
            theta = sol.T if info == 0 else np.linalg.solve(self.H, self.G.T).T
            if self.held:
                theta[self._held_idx] = self.theta0[self._held_idx]
            self._theta = np.ascontiguousarray(theta)
        return self._theta.copy()


@dataclass(frozen=True, eq=False)
class Parametrization:
    """A model known up to a few physical parameters: ``theta -> DiscreteSystem``.

    Parameters
    ----------
    build : callable
        ``build(theta) -> DiscreteSystem`` (e.g. a ZOH discretization of the
        physical equations); the same sizes and sampling time for every
        ``theta``.
    theta0 : array_like, (q,)
        The design values; ``build(theta0)`` must be the design model.
    lower, upper : array_like (q,), optional
        Bounds the estimate is kept in (default: unbounded).
    names : sequence of str, optional
        Parameter names for records and reports.
    step : float
        Relative finite-difference step for the sensitivities ``dA/dtheta``.

    Examples
    --------
    >>> import previewctl as pc
    >>> servo = pc.adaptive.Parametrization(
    ...     lambda th: pc.models.servomechanism(stiffness=th[0], inertia_load=th[1], input_gain=th[2]),
    ...     theta0=[1.25, 1.0, -1.0], lower=[0.1, 0.1, -10.0], upper=[10.0, 10.0, -0.05],
    ...     names=["stiffness", "inertia_load", "input_gain"])
    >>> servo.size
    3
    """

    build: Callable[[FloatArray], DiscreteSystem]
    theta0: Any
    lower: Any = None
    upper: Any = None
    names: Sequence[str] | None = None
    step: float = 1e-6
    _bounds: tuple[FloatArray, FloatArray] = field(init=False, repr=False)

    def __post_init__(self) -> None:
        if not callable(self.build):
            raise TypeError(f"Parametrization.build must be callable, got {type(self.build).__name__}")
        th = np.asarray(self.theta0, dtype=float)
        if th.ndim != 1 or th.size == 0 or not np.all(np.isfinite(th)):
            raise ValueError(f"theta0 must be a finite vector of parameters, got shape {th.shape}")
        object.__setattr__(self, "theta0", readonly(th))
        lo = np.full(th.size, -np.inf) if self.lower is None else np.asarray(self.lower, dtype=float)
        hi = np.full(th.size, np.inf) if self.upper is None else np.asarray(self.upper, dtype=float)
        for name, b in (("lower", lo), ("upper", hi)):
            if b.shape != th.shape:
                raise ValueError(f"{name} must have shape {th.shape} (a bound per parameter), got {b.shape}")
        if not np.all(lo <= th) or not np.all(th <= hi):
            raise ValueError(f"theta0 = {th.tolist()} is outside the bounds [{lo.tolist()}, {hi.tolist()}]")
        if self.names is not None and len(self.names) != th.size:
            raise ValueError(f"names must give {th.size} names, got {len(self.names)}")
        if not (isinstance(self.step, (int, float)) and self.step > 0):
            raise ValueError(f"step must be a positive number, got {self.step!r}")
        object.__setattr__(self, "_bounds", (readonly(lo), readonly(hi)))

    @property
    def size(self) -> int:
        return int(np.size(self.theta0))

    @property
    def bounds(self) -> tuple[FloatArray, FloatArray]:
        return self._bounds

    def system(self, theta: Any) -> DiscreteSystem:
        """``build(theta)`` checked to be a :class:`~previewctl.DiscreteSystem`."""
        sys = self.build(np.asarray(theta, dtype=float))
        if not isinstance(sys, DiscreteSystem):
            raise TypeError(f"Parametrization.build must return a DiscreteSystem, got {type(sys).__name__}")
        return sys

    def matrices(self, theta: Any) -> FloatArray:
        """``[A B]`` of ``build(theta)``."""
        s = self.system(theta)
        return np.hstack([s.A, s.B])

    def sensitivities(self, theta: FloatArray) -> tuple[FloatArray, FloatArray]:
        """``[A B]`` at ``theta`` and its derivatives ``d[A B]/dtheta_i`` (q, n, n+m), central differences."""
        base = self.matrices(theta)
        out = np.empty((theta.size, *base.shape))
        for i in range(theta.size):
            h = self.step * max(abs(float(theta[i])), 1.0)
            up, dn = theta.copy(), theta.copy()
            up[i] += h
            dn[i] -= h
            out[i] = (self.matrices(up) - self.matrices(dn)) / (2.0 * h)
        return base, out


class ParameterEstimator:
    """Recursive Gauss-Newton estimate of a :class:`Parametrization`'s ``theta``.

    With ``Theta(theta) = [A B](theta)`` linearized about ``theta_c`` (the
    point of the last re-linearization), the one-step prediction at the
    current estimate is ``Theta(theta_c) phi + J (theta - theta_c)`` with
    ``J[:, i] = dTheta/dtheta_i phi`` (n, q). The update, with the same
    regularized forgetting as :class:`RegularizedRLS`:

    .. math::

        H(k) &= \\lambda H(k-1) + (1-\\lambda) H_0 + J^T J, \\\\
        \\hat\\theta(k) &= \\hat\\theta(k-1) + H(k)^{-1} \\left(J^T \\epsilon(k)
            + (1-\\lambda) H_0 (\\theta_0 - \\hat\\theta(k-1))\\right),

    ``epsilon`` the one-step prediction error; then clipped to the bounds.
    """

    def __init__(self, model: Parametrization, *, forgetting: float, prior: FloatArray):
        self.model = model
        self.forgetting = check_forgetting(forgetting)
        self.H0 = readonly(prior)
        self.reset()

    def reset(self) -> None:
        self.theta = np.array(self.model.theta0, dtype=float, copy=True)
        self.H = np.array(self.H0, copy=True)
        self.samples = 0
        self._H0_rest = (1.0 - self.forgetting) * self.H0  # (1 - lambda) H0 of every update
        self._prior_pull = self._H0_rest @ self.model.theta0  # (1 - lambda) H0 theta0 of every update
        self._lo, self._hi = self.model.bounds
        self._theta_c: FloatArray | None = None
        self.relinearize()

    def relinearize(self) -> None:
        """Recompute ``Theta(theta_c)`` and its sensitivities at the current estimate.

        The user's model is built ``2 q + 1`` times for it (the central differences of
        :meth:`Parametrization.sensitivities`). When the estimate has moved by at most
        :data:`RELINEARIZE_RTOL` since the last linearization (relative, per parameter, on the
        scale of the finite-difference steps), the linearization in force is kept: its first-order
        model at the estimate differs from the new linearization's by a second-order term, about
        1e-8 relative (``build`` is taken to be a smooth function of ``theta``). On the servo with
        0.7 times its input gain the estimate moves some 1.6e-6 between checks once it has
        settled: 8 of the run's 399 checks rebuild the model (before, every one whose estimate
        had moved at all), with the same redesign decisions and ``u`` within 1e-8 of the route
        before (tests/test_self_tuning_paths.py; measured 1.1e-9 of ``max |u|`` at worst).
        """
        if self._theta_c is not None:
            move = np.abs(self.theta - self._theta_c) / np.maximum(np.abs(self._theta_c), 1.0)
            if float(move.max(initial=0.0)) <= RELINEARIZE_RTOL:
                return
        self._theta_c = self.theta.copy()
        self._base, self._sens = self.model.sensitivities(self._theta_c)
        q, n, r = self._sens.shape
        # the sensitivities as two matrices: J = dTheta/dtheta phi is one product (n*q, r) @ (r,),
        # and sum_i dtheta_i dTheta/dtheta_i one (q,) @ (q, n*r)
        self._sens_phi = np.ascontiguousarray(self._sens.transpose(1, 0, 2).reshape(n * q, r))
        self._sens_theta = self._sens.reshape(q, n * r)

    def update(self, phi: FloatArray, target: FloatArray) -> None:
        theta = self.theta
        q = theta.shape[0]
        J = (self._sens_phi @ phi).reshape(-1, q)  # (n, q): J[:, i] = dTheta/dtheta_i phi
        eps = target - self._base @ phi - J @ (theta - self._theta_c)
        H = self.H
        H *= self.forgetting
        H += self._H0_rest
        JT = J.T
        H += JT @ J
        # J' eps + (1 - lambda) H0 (theta0 - theta)
        rhs = JT @ eps + self._prior_pull - self._H0_rest @ theta
        # H >= (1 - lambda) H0 + J'J is symmetric positive definite: Cholesky (LAPACK posv)
        step, info = _posv(H, rhs)[1:]
        if info != 0:  # pragma: no cover - H0 = 0 and no excitation: as the plain solve would
            step = np.linalg.solve(H, rhs)
        # clipped to the bounds (np.maximum / np.minimum: a fraction of np.clip's call cost)
        self.theta = np.minimum(np.maximum(theta + step, self._lo), self._hi)
        self.samples += 1

    def estimate(self) -> FloatArray:
        """``[A B]`` of the model at the current ``theta`` (first order about ``theta_c``)."""
        return self._base + ((self.theta - self._theta_c) @ self._sens_theta).reshape(self._base.shape)


def lookahead_error(
    A: FloatArray, B: FloatArray, X: FloatArray, U: FloatArray, W: FloatArray | None, steps: int,
    scale: FloatArray,
) -> Any:
    """Sum of squared ``1..steps``-step-ahead prediction errors over a window, scaled per state.

    Parameters
    ----------
    A, B : ndarray
        The model.
    X : ndarray, (T, n)
        Measured states ``x(k0), ..., x(k0 + T - 1)``.
    U : ndarray, (T - 1, m)
        The inputs the plant received between them.
    W : ndarray (T - 1, n) or None
        Known exogenous terms ``E d`` added to each step.
    steps : int
        Prediction length ``M``; predictions start at every ``x(k0 + s)``
        with ``s + M <= T - 1``.
    scale : ndarray, (n,)
        Positive per-state scale the errors are divided by.

    Returns
    -------
    float, or ndarray (b,)
        The sum; with a leading axis of ``b`` windows on every argument (``A (b, n, n)``,
        ``X (b, T, n)``, ``scale (b, n)``, ...: the batched self-tuning kernel's members, one
        window each) the ``b`` sums, by the same operations.
    """
    T = X.shape[-2]
    S = T - steps
    if S < 1:
        return math.nan if X.ndim == 2 else np.full(X.shape[0], math.nan)
    # in scaled states (x / scale): A_s = diag(1/s) A diag(s), the input terms divided by s
    inv = 1.0 / scale
    AsT = np.swapaxes(A * scale[..., None, :] * inv[..., :, None], -1, -2)
    BT = np.swapaxes(B, -1, -2)
    drive = (U @ BT if W is None else U @ BT + W) * inv[..., None, :]  # (T - 1, n), the scaled B u (+ E d)
    Xs = X * inv[..., None, :]
    Z = Xs[..., :S, :]  # rows are the predictions from each start
    if X.ndim == 2:
        total = 0.0
        for j in range(steps):
            Z = Z @ AsT
            Z += drive[j : j + S]
            err = Z - Xs[j + 1 : j + 1 + S]
            total += float(np.vdot(err, err))
        return total
    totals = np.zeros(X.shape[0])
    for j in range(steps):
        Z = Z @ AsT
        Z += drive[:, j : j + S]
        err = Z - Xs[:, j + 1 : j + 1 + S]
        totals += np.einsum("bsn,bsn->b", err, err)
    return totals


def f_test(
    force: FloatArray, phi: FloatArray, target: FloatArray, rows: Sequence[int], lag: int = 2
) -> float:
    """p-value of "the model in force is the plant": an F-test on its errors with lagged instruments.

    The one-step errors of the model in force, ``e(t) = target(t) - Theta_f
    phi(t)``, are regressed on the regressors ``lag`` samples earlier, ``z(t) =
    phi(t - lag)``; for each tested state ``i`` let ``RSS_0,i = sum e_i^2`` and
    ``RSS_1,i`` the residual sum of squares of that regression (``N`` samples,
    ``r`` instruments). The statistic

    .. math::

        F = \\frac{1}{k r} \\sum_i \\frac{RSS_{0,i} - RSS_{1,i}}{s_i^2}, \\qquad
        s_i^2 = \\frac{RSS_{1,i}}{N - r},

    over the ``k`` tested states, is distributed as ``F(k r, k (N - r))`` when the
    model in force is the plant and the errors are white and Gaussian
    (exactly for one state; the variances are estimated per state). The
    instruments are what makes the test valid under measurement noise: with
    noise ``v`` on the measured state the errors of the true model are
    ``v(t+1) - A v(t)``, correlated with ``phi(t)`` (errors in variables: the
    reason a least-squares fit always beats the true model on noisy data) but
    not with ``phi(t - 2)``; and their lag-one correlation only makes the test
    conservative. A plant that differs from the model in force makes ``e(t)`` a
    function of the state, which the earlier state predicts.

    Parameters
    ----------
    force : ndarray, (n, n + m)
        ``[A B]`` of the model in force.
    phi : ndarray, (N, n + m)
        Regressors ``[x(t); u(t)]``, oldest first.
    target : ndarray, (N, n)
        ``x(t + 1)`` minus the known terms ``E d(t)``.
    rows : sequence of int
        The states tested.
    lag : int
        The instruments' delay (2: free of white measurement noise).

    Returns
    -------
    float
        The p-value (small: the model in force mispredicts in a way the past
        data explain); NaN when there are no more samples than instruments.
    """
    Z = phi[: phi.shape[0] - lag]
    E = (target - phi @ force.T)[lag:][:, list(rows)]
    N, r = Z.shape
    k = E.shape[1]
    if k == 0 or r >= N:
        return math.nan
    coef, *_ = np.linalg.lstsq(Z, E, rcond=None)
    R1 = E - Z @ coef
    rss0 = np.einsum("ti,ti->i", E, E)
    rss1 = np.einsum("ti,ti->i", R1, R1)
    # a state the model in force predicts exactly (no noise) gets the variance of round-off, not zero
    floor = 1e-16 * np.einsum("ti,ti->i", target[:, list(rows)], target[:, list(rows)]) + 1e-300
    s2 = np.maximum(rss1, floor) / (N - r)
    stat = float(np.sum((rss0 - rss1) / s2)) / (k * r)
    return float(special.fdtrc(k * r, k * (N - r), max(stat, 0.0)))
