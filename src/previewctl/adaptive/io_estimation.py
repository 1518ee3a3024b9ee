r"""Identification from inputs and outputs: a gain model and an IV ARX estimate, anchored to a design model.

The self-tuning controller that reads ``y`` only
(:func:`~previewctl.design_self_tuning` with ``estimator=``) learns the plant's
transfer function from the applied input ``u`` and the measured output ``y``,
so that an error in ``C`` (a sensor gain, the gain a sampled transfer function
puts in ``C``) is learned as well as one in ``A`` or ``B``. Guide:
``docs/adaptive.md``, section 6; the equations are numbered (I1)-(I8) there
and here.

The model (SISO, strictly proper, order ``n`` of the design model)
-------------------------------------------------------------------
.. math::

    y(k) + a_1 y(k-1) + \dots + a_n y(k-n) = b_1 u(k-1) + \dots + b_n u(k-n) + \varepsilon(k),
    \qquad y(k) = \varphi(k)^T \theta + \varepsilon(k),                                  \tag{I1}

``theta = [a_1..a_n, b_1..b_n]``, ``phi(k) = [-y(k-1)..-y(k-n), u(k-1)..u(k-n)]``:
the difference equation of ``G(z) = (b_1 z^{n-1} + ... + b_n) / (z^n + a_1 z^{n-1}
+ ... + a_n)``. With white measurement noise ``v`` on ``y`` the equation error is
``epsilon(k) = v(k) + a_1 v(k-1) + ... + a_n v(k-n)`` (a moving average of order
``n``), correlated with ``phi(k)``: least squares is biased, and under feedback
``u`` carries the noise too. The instruments

.. math::

    z(k) = [-\tilde y(k-1) .. -\tilde y(k-n),\ \tilde u(k-1) .. \tilde u(k-n)],             \tag{I2}

the regressor of the *noise-free* closed loop of the model in force with the
controller in force, simulated from the reference alone, are uncorrelated with
``epsilon(k)`` (they are functions of the exogenous reference), and strongly
correlated with ``phi(k)`` (the closed-loop IV of Gilson & Van den Hof 2005; the
model in force only decides how efficient they are, not whether the estimate is
consistent). The instruments delayed past the order (``y``, ``u`` at
``k-n-1 .. k-2n``) are valid too, but weak on smooth, finely sampled signals: on
the servo they gave standard errors of 0.5-2.5 in ``a_i`` and a Wald statistic
at the true plant of 20-70 for 8 degrees of freedom (the weak-instrument regime,
where the normal approximation fails).

The estimate (extended IV, two-stage least squares, forgetting ``lambda``)
-------------------------------------------------------------------------
With the weighted moments ``S_zz = sum w_t z z'``, ``S_zphi``, ``S_zy``
(``w_t = lambda^(K - t)``):

.. math::

    \Pi = S_{zz}^{-1} S_{z\varphi}, \quad H = S_{z\varphi}^T \Pi, \quad
    \hat\theta = H^{-1} \Pi^T S_{zy},                                                    \tag{I3}

and, for ``epsilon = A(q) v`` with white ``v`` of variance ``sigma^2``
(``sigma^2 = mean(w eps^2) / sum_i a_i^2``, ``a_0 = 1``), the covariance of the
estimate is exactly

.. math::

    \operatorname{Cov}\hat\theta = \sigma^2 H^{-1} \Pi^T \Big(\sum_{i,j=0}^{n} a_i a_j
        \lambda^{|i-j|} D_{i-j}\Big) \Pi H^{-1}, \qquad
    D_d = \sum_t w_t^2 z(t) z(t-d)^T, \ D_{-d} = D_d^T,                                   \tag{I4}

since ``sum_t w_t phi_hat(t) eps(t) = sum_s v(s) sum_i a_i w_{s+i} phi_hat(s+i)``
(``phi_hat = Pi' z``; the moving average makes the noise terms of neighbouring
samples correlated, which the ``D_d`` carry). Every moment is a running sum, so
a sample costs ``n + 4`` outer products and a check a few small solves.

The test and the set of models the data cannot reject
-----------------------------------------------------
.. math::

    \chi^2 = (\hat\theta - \theta_f)^T (\operatorname{Cov}\hat\theta)^{-1} (\hat\theta - \theta_f)
    \sim \chi^2_{2n} \text{ when } \theta_f \text{ is the plant},                         \tag{I5}

and the confidence ellipsoid ``{theta : (theta - theta_hat)' Cov^-1 (theta -
theta_hat) <= chi2_{2n}(1 - alpha)}``, whose extreme points along its principal
axes (``theta_hat +- sqrt(chi2 mu_i) v_i``, ``mu_i, v_i`` the eigenpairs of
``Cov``) are what :meth:`IVEstimate.extremes` gives.

Coordinates anchored to the design model
----------------------------------------
For the design model ``(A, B, C)`` (observable) let ``T`` be the similarity to
its observer canonical form, ``T = O_o^{-1} O`` with ``O``, ``O_o`` the
observability matrices of ``(C, A)`` and of the canonical pair:

.. math::

    A_o(\theta) = \begin{bmatrix} -a_1 & 1 & & \\ \vdots & & \ddots & \\ -a_{n-1} & & & 1 \\
                   -a_n & 0 & \cdots & 0 \end{bmatrix}, \quad B_o(\theta) = [b_1; \dots; b_n],
    \quad C_o = [1, 0, \dots, 0],                                                         \tag{I6}

.. math::

    A(\theta) = T^{-1} A_o(\theta) T, \quad B(\theta) = T^{-1} B_o(\theta), \quad
    C(\theta) = C_o T = C.                                                                 \tag{I7}

So ``theta_0`` (the design model's coefficients, ``B_o = T B``) gives back the
design model itself, and a model with the same transfer function as the design
model is the design model in its own coordinates: the estimator's ``W`` and any
``Qx`` keep their meaning. An error in ``C`` appears as the same factor on
``B(theta)`` (the transfer function is what the data determine).

The gain model (one parameter)
------------------------------
:class:`GainEstimator`, eqs (I9)-(I10): the plants ``(A, g B, C)`` of the design model, which hold a
gain error in ``B`` and one in ``C`` alike. The runtime tests it first, while the model in force is
one of them and it describes the data,

.. math::

    s^2 = \frac{1}{N} \sum_t (y(t) - \hat g w(t))^2 \le \texttt{GAIN\_FIT}\, V,                   \tag{I11}

``V`` the measurement noise variance of the design's Kalman filter: a 1-dimensional confidence
interval instead of a ``2 n``-dimensional ellipsoid, whose directions are what the shift-form
coefficients of a finely sampled plant cannot pin down.

Several inputs and outputs, a known disturbance input
-----------------------------------------------------
:func:`anchor` gives the :class:`IndexAnchor` (the observability-index form, eqs (I16)-(I17)) of any
other strictly proper design model, in which :func:`~previewctl.adaptive.output_error.oe_estimate_channels`
estimates the whole transfer function from ``[u, d]`` (I20); :class:`ChannelGainEstimator` is the
channel-gain model (I18)-(I19), a gain per actuator and per sensor (``docs/adaptive.md``, section 6b).
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np
from scipy import special

from .._validation import FloatArray, readonly
from ..errors import ShapeError
from ..system import DiscreteSystem

__all__ = ["GAIN_FIT", "GROWTH_LIMIT", "MIN_SAMPLES_PER_PARAMETER", "Anchor", "ChannelGainEstimate",
           "ChannelGainEstimator", "GainEstimate", "GainEstimator", "IVEstimate", "IVEstimator",
           "IndexAnchor", "anchor", "channel_model", "index_anchor", "wald_pvalue"]

#: the estimate (and so the test) needs this many samples per parameter with nonzero instruments (the
#: noise-free loop at rest before the reference moves carries no information): the chi-square law of (I5)
#: is asymptotic
MIN_SAMPLES_PER_PARAMETER = 20

#: the most an unstable mode of a model simulated from the applied input may grow over the data,
#: ``max |pole|^N``: open-loop simulation amplifies round-off by that much (1e6 of 1e-16 leaves 1e-10 of the
#: signal); the output-error models (I12), (I20) and the channel-gain model (I18) stop there
GROWTH_LIMIT = 1e6

#: the gain model (I9) is taken to describe the data when its residual variance is at most this many times
#: the measurement noise variance of the filter (its ``V``; eq (I11))
GAIN_FIT = 1.5


def _observer_form(theta: FloatArray, n: int) -> tuple[FloatArray, FloatArray, FloatArray]:
    """``(A_o, B_o, C_o)`` of eq (I6)."""
    A = np.zeros((n, n))
    A[:, 0] = -theta[:n]
    A[: n - 1, 1:] = np.eye(n - 1)
    C = np.zeros((1, n))
    C[0, 0] = 1.0
    return A, np.asarray(theta[n:], dtype=float).reshape(n, 1).copy(), C


def _observability(C: FloatArray, A: FloatArray) -> FloatArray:
    rows, M = [], C
    for _ in range(A.shape[0]):
        rows.append(M)
        M = M @ A
    return np.vstack(rows)


@dataclass(frozen=True, eq=False)
class Anchor:
    """The observer-canonical coordinates of a SISO design model (eqs (I6)-(I7)).

    Attributes
    ----------
    system : DiscreteSystem
        The design model.
    T : ndarray, (n, n)
        ``x_o = T x``: the similarity to the observer canonical form.
    theta0 : ndarray, (2 n,)
        The design model's coefficients ``[a_1..a_n, b_1..b_n]`` of eq (I1).
    """

    system: DiscreteSystem
    T: FloatArray
    T_inv: FloatArray
    theta0: FloatArray

    @property
    def n(self) -> int:
        return self.system.n

    def realize(self, theta: FloatArray) -> DiscreteSystem:
        """The model of coefficients ``theta`` in the design model's coordinates, eq (I7).

        ``realize(theta0)`` is the design model itself (the same object).
        """
        th = np.asarray(theta, dtype=float)
        if np.array_equal(th, self.theta0):
            return self.system
        Ao, Bo, _ = _observer_form(th, self.n)
        return self.system.with_matrices(A=self.T_inv @ Ao @ self.T, B=self.T_inv @ Bo)

    def canonical(self, theta: FloatArray) -> tuple[FloatArray, FloatArray, FloatArray]:
        """``(A_o, B_o, C_o)`` of eq (I6): a realization of ``theta`` (for loop checks)."""
        return _observer_form(np.asarray(theta, dtype=float), self.n)


def anchor(system: DiscreteSystem) -> Anchor | IndexAnchor:
    """The coordinates a strictly proper, observable design model is identified in.

    A single-input single-output model without a disturbance input: the :class:`Anchor` of the
    observer canonical form (I6)-(I7); any other (several inputs or outputs, a disturbance input
    ``E``): the :class:`IndexAnchor` of the observability-index form (I16)-(I17).

    Raises
    ------
    ShapeError
        The model has a feedthrough ``D``.
    ValueError
        ``(C, A)`` is not observable (the transfer function has lower order than
        the state: its coefficients do not determine a model in these coordinates),
        or ``C`` has dependent rows.
    """
    if np.any(system.D):
        raise ShapeError("the self-tuning controller from outputs identifies a strictly proper plant; the "
                         f"design model has a feedthrough D = {system.D.tolist()} (refused: a direct term "
                         "would need the input of the same sample in every model; remove D or use a fixed "
                         "design_preview(..., estimator=est))")
    if (system.m, system.p, system.l) != (1, 1, 0):
        return index_anchor(system)
    n = system.n
    A, B, C = system.A, system.B, system.C
    O = _observability(C, A)
    sv = np.linalg.svd(O, compute_uv=False)
    if sv[-1] <= 1e-9 * sv[0]:
        raise ValueError(f"the design model is not observable from its output (the smallest singular "
                         f"value of its observability matrix is {sv[-1]:.3g} of the largest): its transfer "
                         f"function has lower order than n = {n}; use a minimal realization")
    a = np.real(np.poly(A))[1:]
    Ao, _, Co = _observer_form(np.concatenate([a, np.zeros(n)]), n)
    T = np.linalg.solve(_observability(Co, Ao), O)
    T_inv = np.linalg.inv(T)
    b = (T @ B).ravel()
    theta0 = readonly(np.concatenate([a, b]))
    return Anchor(system=system, T=readonly(T), T_inv=readonly(T_inv), theta0=theta0)


@dataclass(frozen=True, eq=False)
class IVEstimate:
    """The IV estimate of eq (I3) with its covariance (I4).

    Attributes
    ----------
    theta : ndarray, (2 n,)
    cov : ndarray, (2 n, 2 n)
    sigma2 : float
        The white measurement noise variance the covariance assumes.
    samples : float
        The effective number of samples ``sum w_t``.
    free : ndarray of bool or None
        The coefficients estimated (``None``: all); the others are held at the model in force.
    root : ndarray or None
        A square root of the information on the free coefficients, ``Cov^-1 = root' root``, when the
        estimate has one from its own factorization (the output-error model: ``root = S V' D / s`` from
        the singular values of the scaled Jacobian (I14)). The statistic (I5) is then ``|root d|^2``,
        with no inverse of ``Cov`` formed: on the data of a diverging loop ``Cov`` has a condition of
        1e17 and more, and a solve with it returns round-off (docs/adaptive.md, section 6).
    """

    theta: FloatArray
    cov: FloatArray
    sigma2: float
    samples: float
    free: FloatArray | None = None
    root: FloatArray | None = None

    @property
    def dof(self) -> int:
        """The number of coefficients estimated (the others held at the model in force)."""
        return int(self.theta.size if self.free is None else np.count_nonzero(self.free))

    def chi2(self, theta_f: FloatArray, cov_f: FloatArray | None = None) -> float:
        """The statistic of eq (I5) for the model ``theta_f`` (itself estimated with ``cov_f``: (I5')).

        ``NaN`` when the covariance is too ill-conditioned for the solve to give a quadratic form
        (a negative value beyond round-off): the test is then not computed, which is not "no evidence".
        """
        d = self.theta - theta_f
        if self.free is not None:  # the held coefficients: not estimated, not tested
            d = d[self.free]
        if self.root is not None and cov_f is None:
            # chi2 = d' Cov^-1 d = |root d|^2   (I5), without forming Cov^-1
            r = self.root @ d
            return float(r @ r)
        cov = self.cov if cov_f is None else self.cov + cov_f
        if self.free is not None:
            cov = cov[np.ix_(self.free, self.free)]
        try:
            stat = float(d @ np.linalg.solve(cov, d))
        except np.linalg.LinAlgError:  # pragma: no cover - estimate() refuses a singular covariance
            return math.inf
        if stat < -1e-8 * max(abs(stat), 1.0):
            return math.nan  # a quadratic form of a positive definite matrix is not negative: round-off
        return stat

    def pvalue(self, theta_f: FloatArray, cov_f: FloatArray | None = None) -> float:
        """p-value of "``theta_f`` is the plant" (eq (I5), or (I5') for an estimated ``theta_f``)."""
        return wald_pvalue(self.chi2(theta_f, cov_f), self.dof)

    def extremes(self, significance: float) -> FloatArray:
        """The ellipsoid's extreme points along its principal axes, ``(2 q, q)`` rows (eq (I5))."""
        q = self.dof
        c = float(special.chdtri(q, significance))  # chi2_q(1 - alpha)
        mu, V = np.linalg.eigh(0.5 * (self.cov + self.cov.T))
        if self.free is not None:  # the held coefficients have zero variance: the axes of the others
            keep = np.argsort(mu)[::-1][:q]
            mu, V = mu[keep], V[:, keep]
        steps = V * np.sqrt(np.clip(mu, 0.0, None) * c)[None, :]
        return np.vstack([self.theta + steps.T, self.theta - steps.T])


def wald_pvalue(stat: float, dof: int) -> float:
    """``P(chi2_dof > stat)`` (``NaN`` for a statistic not computed)."""
    if math.isnan(stat):
        return math.nan
    return float(special.chdtrc(dof, max(stat, 0.0))) if math.isfinite(stat) else 0.0


class IVEstimator:
    """Running moments of eqs (I1)-(I4) for a SISO ARX model of order ``n``.

    The caller gives the instruments ``z(k)`` (eq (I2): the regressor of the noise-free
    closed loop of the model in force, simulated from the reference).

    Parameters
    ----------
    n : int
        The order (the design model's).
    nz : int
        The number of instruments (at least ``2 n``).
    forgetting : float in (0, 1]
        ``lambda``.
    """

    def __init__(self, n: int, nz: int, forgetting: float) -> None:
        self.n, self.nz, self.forgetting = int(n), int(nz), float(forgetting)
        if self.nz < 2 * self.n:
            raise ValueError(f"nz must be at least 2 n = {2 * self.n}, got {nz}")
        self.reset()

    def reset(self) -> None:
        n, nz = self.n, self.nz
        q = 2 * n
        self._y: list[float] = []   # y(k-1), y(k-2), ... (newest first), n kept
        self._u: list[float] = []
        self.Szz = np.zeros((nz, nz))
        self.Szp = np.zeros((nz, q))
        self.Szy = np.zeros(nz)
        self.Spp = np.zeros((q, q))
        self.Spy = np.zeros(q)
        self.Syy = 0.0
        self.Sw = 0.0
        self.Sz = 0.0
        self.D = np.zeros((n + 1, nz, nz))
        self._zs: list[FloatArray] = []  # the last n + 1 instruments, newest first
        self.samples = 0

    def update(self, y: float, z: FloatArray) -> None:
        """Add sample ``k``: ``y(k)`` measured and the instruments ``z(k)``.

        The input ``u(k)`` comes later, through :meth:`applied`. A NaN ``y`` (a missing sample)
        is skipped, and so are the ``n`` samples whose regressors hold it.
        """
        n = self.n
        ys, us = self._y, self._u
        if len(ys) >= n and len(us) >= n:
            phi = np.concatenate([-np.asarray(ys[:n]), np.asarray(us[:n])])
            if math.isfinite(y) and np.all(np.isfinite(phi)) and np.all(np.isfinite(z)):
                self._add(phi, np.asarray(z, dtype=float), y)
            else:  # a missing sample breaks the moving-average chain of (I4)
                self._zs.clear()
        ys.insert(0, float(y))
        del ys[n:]

    def applied(self, u: float) -> None:
        """The input ``u(k)`` the plant received."""
        self._u.insert(0, float(u))
        del self._u[self.n:]

    def _add(self, phi: FloatArray, z: FloatArray, y: float) -> None:
        lam = self.forgetting
        lam2 = lam * lam
        self.Szz *= lam
        self.Szz += np.multiply.outer(z, z)
        self.Szp *= lam
        self.Szp += np.multiply.outer(z, phi)
        self.Szy *= lam
        self.Szy += z * y
        self.Spp *= lam
        self.Spp += np.multiply.outer(phi, phi)
        self.Spy *= lam
        self.Spy += phi * y
        self.Syy = lam * self.Syy + y * y
        self.Sw = lam * self.Sw + 1.0
        # the samples the instruments see: before the reference moves the noise-free loop is at rest (z = 0)
        self.Sz = lam * self.Sz + (1.0 if np.any(z) else 0.0)
        zs = self._zs
        zs.insert(0, z)
        del zs[self.n + 1:]
        # D_d = sum_t w_t^2 z(t) z(t-d)'   (I4)
        self.D *= lam2
        for d, zd in enumerate(zs):
            self.D[d] += np.multiply.outer(z, zd)
        self.samples += 1

    def estimate(self) -> IVEstimate | None:
        """Eqs (I3)-(I4), or ``None`` when the moments do not determine ``theta`` (too little excitation).

        With as many instruments as parameters (``nz = 2 n``, the default of the runtime) eq (I3) is
        ``theta_hat = S_zphi^-1 S_zy`` and (I4) ``sigma^2 S_zphi^-1 M S_zphi^-T``: no ``S_zz`` to invert.
        Rows and columns are equilibrated first (each instrument and each regressor to unit RMS),
        so that the small numerator coefficients of a finely sampled plant keep their digits.
        """
        n, q = self.n, 2 * self.n
        if self.Sz < MIN_SAMPLES_PER_PARAMETER * q:
            return None
        dz = np.sqrt(np.diag(self.Szz))
        dp = np.sqrt(np.diag(self.Spp))
        if not (np.all(dz > 0) and np.all(dp > 0) and np.all(np.isfinite(dz)) and np.all(np.isfinite(dp))):
            return None
        if self.nz == q:
            S = self.Szp / dz[:, None] / dp[None, :]
            sv = np.linalg.svd(S, compute_uv=False)
            if not (sv[-1] > 1e-12 * sv[0]):
                return None
            # theta = S_zphi^-1 S_zy   (I3, square)
            theta = np.linalg.solve(S, self.Szy / dz) / dp
            G = np.linalg.inv(S) / dp[:, None]          # S_zphi^-1 Dz, in equilibrated rows
            zscale = dz
        else:
            Szz = self.Szz / np.outer(dz, dz)
            try:
                L = np.linalg.cholesky(Szz)
            except np.linalg.LinAlgError:
                return None
            Sp = self.Szp / dz[:, None] / dp[None, :]
            Pi = np.linalg.solve(L.T, np.linalg.solve(L, Sp))   # (I3)
            H = 0.5 * (Sp.T @ Pi + (Sp.T @ Pi).T)
            sv = np.linalg.svd(H, compute_uv=False)
            if not (sv[-1] > 1e-12 * sv[0]):
                return None
            Hinv = np.linalg.inv(H)
            theta = Hinv @ (Pi.T @ (self.Szy / dz)) / dp
            G = (Hinv @ Pi.T) / dp[:, None]
            zscale = dz
        rss = self.Syy - 2.0 * theta @ self.Spy + theta @ self.Spp @ theta
        a = np.concatenate([[1.0], theta[:n]])
        sigma2 = max(float(rss), 0.0) / self.Sw / float(a @ a)
        # sum_{i,j} a_i a_j lambda^|i-j| D_{i-j}   (I4)
        lam = self.forgetting
        Mz = np.zeros((self.nz, self.nz))
        for i in range(n + 1):
            for j in range(n + 1):
                d = i - j
                Dd = self.D[d] if d >= 0 else self.D[-d].T
                Mz += a[i] * a[j] * lam ** abs(d) * Dd
        Mz = Mz / np.outer(zscale, zscale)
        cov = sigma2 * (G @ Mz @ G.T)
        cov = 0.5 * (cov + cov.T)
        mu = np.linalg.eigvalsh(cov)
        if not (np.all(np.isfinite(mu)) and mu[0] > 1e-14 * mu[-1] and np.all(np.isfinite(theta))):
            return None  # numerically singular: the data do not determine some direction
        return IVEstimate(theta=theta, cov=cov, sigma2=sigma2, samples=float(self.Sw))


@dataclass(frozen=True, eq=False)
class GainEstimate:
    """The output-error estimate of the gain model (I9): ``g_hat`` with its variance (I10).

    Attributes
    ----------
    g : float
        ``g_hat``.
    var : float
        Its variance ``s^2 / sum w^2``.
    s2 : float
        The residual variance ``mean (y - g_hat w)^2`` (the noise variance if the model holds).
    samples : float
        The effective number of samples.
    s2_fit : float
        The residual variance over the samples since the reference first moved (eq (I11): before,
        ``y`` is mostly noise and would dilute a misfit).
    """

    g: float
    var: float
    s2: float
    samples: float
    s2_fit: float = math.nan

    def chi2(self, g_f: float) -> float:
        """The Wald statistic of "``g_f`` is the plant's gain", ``chi2_1`` under that hypothesis (I10)."""
        return (self.g - g_f) ** 2 / self.var

    def pvalue(self, g_f: float) -> float:
        """``P(F_{1, N-1} > chi2)``: with ``s^2`` estimated, the square of a Student ``t`` (``N - 1`` dof)."""
        stat = self.chi2(g_f)
        if not math.isfinite(stat):
            return 0.0
        return float(special.fdtrc(1, max(self.samples - 1.0, 1.0), max(stat, 0.0)))

    def interval(self, significance: float) -> tuple[float, float]:
        """The gains the data cannot reject at ``significance``: ``g_hat +- sqrt(chi2_1(1 - alpha) var)``."""
        half = math.sqrt(float(special.chdtri(1, significance)) * self.var)
        return self.g - half, self.g + half


class GainEstimator:
    r"""Running moments of the gain model (I9)-(I10).

    .. math::

        y(k) = g\, w(k) + v(k), \qquad w(k) = C x_w(k), \quad x_w(k+1) = A x_w(k) + B u(k),   \tag{I9}

    ``w`` the design model's output driven by the applied input from rest: the family of plants
    ``(A, g B, C)``, which holds a gain error in ``B`` and one in ``C`` alike (the same transfer
    function). ``w(k)`` depends on ``u`` up to ``k - 1`` only (strictly proper), so on the noise up
    to ``k - 1`` whatever the feedback: with white ``v`` the least-squares estimate

    .. math::

        \hat g = \frac{\sum w_t w(t) y(t)}{\sum w_t w(t)^2}, \qquad
        \operatorname{Var} \hat g = \frac{s^2}{\sum w(t)^2}                                    \tag{I10}

    is consistent in closed loop (its error is a martingale over the sum of squares), with one
    parameter instead of ``2 n``.
    """

    def __init__(self, system: DiscreteSystem, forgetting: float) -> None:
        self.A, self.B, self.C = system.A, system.B[:, 0], system.C[0]
        self.forgetting = float(forgetting)
        self.reset()

    def reset(self) -> None:
        self.x = np.zeros(self.A.shape[0])
        self.Sww = self.Swy = self.Syy = self.Sw = self.Sz = 0.0
        self.Fww = self.Fwy = self.Fyy = self.Fn = 0.0  # the same sums since the reference first moved
        self.alive = True  # False once x_w has overflowed (an unstable model driven by another plant's input)

    def update(self, y: float, moved: bool = True) -> None:
        """Add ``y(k)`` (a NaN is skipped); the input comes through :meth:`applied`.

        ``moved``: the reference has moved (the samples of the fit statistic ``s2_fit``).
        """
        w = float(self.C @ self.x)
        if self.alive and math.isfinite(y) and math.isfinite(w):
            lam = self.forgetting
            self.Sww = lam * self.Sww + w * w
            self.Swy = lam * self.Swy + w * y
            self.Syy = lam * self.Syy + y * y
            self.Sw = lam * self.Sw + 1.0
            self.Sz = lam * self.Sz + (1.0 if w != 0.0 else 0.0)
            if moved:
                self.Fww = lam * self.Fww + w * w
                self.Fwy = lam * self.Fwy + w * y
                self.Fyy = lam * self.Fyy + y * y
                self.Fn = lam * self.Fn + 1.0

    def applied(self, u: float) -> None:
        """``x_w(k+1) = A x_w(k) + B u(k)`` (I9)."""
        if self.alive:
            self.x = self.A @ self.x + self.B * float(u)
            if not np.max(np.abs(self.x)) < 1e100:
                self.alive = False

    def estimate(self) -> GainEstimate | None:
        """Eq (I10), or ``None`` before 20 samples since the reference first moved."""
        if not (self.alive and self.Fn >= MIN_SAMPLES_PER_PARAMETER and self.Sww > 0.0
                and math.isfinite(self.Sww)):
            return None
        g = self.Swy / self.Sww
        # the residual variance (every sample: before the model's output moves, y is the noise alone)
        s2 = max(self.Syy - 2.0 * g * self.Swy + g * g * self.Sww, 0.0) / self.Sw
        # noise-free data: round-off of the running sums (a relative 1e-10 of the output) is the floor
        floor = 1e-20 * self.Syy / self.Sw
        s2_fit = max(self.Fyy - 2.0 * g * self.Fwy + g * g * self.Fww, 0.0) / self.Fn
        return GainEstimate(g=g, var=max(s2, floor) / self.Sww, s2=s2, samples=self.Sz, s2_fit=s2_fit)


# -- several inputs and outputs, a known disturbance input: eqs (I16)-(I19) ------------------------------


def _selected_rows(C: FloatArray, A: FloatArray) -> list[tuple[int, int]] | None:
    """The rows ``C_i A^k`` of the observability-index form, chain by chain (I16), or ``None``.

    Row ``(i, k)`` is taken, in the order ``k = 0, 1, ...`` and output ``i`` within, when it is
    independent of those taken (the smallest singular value of the rows scaled to unit length above
    1e-9 of the largest, the test of :func:`anchor`) and ``(i, k - 1)`` was taken; ``n`` rows or
    ``None``.
    """
    n, p = A.shape[0], C.shape[0]
    chosen: list[FloatArray] = []
    picked: list[tuple[int, int]] = []
    alive = [True] * p
    M = C.copy()
    for k in range(n):
        for i in range(p):
            if not alive[i] or len(picked) == n:
                continue
            row = M[i]
            norm = float(np.linalg.norm(row))
            stack = np.vstack([*chosen, row / norm]) if norm > 0 else None
            sv = None if stack is None else np.linalg.svd(stack, compute_uv=False)
            if sv is not None and sv[-1] > 1e-9 * sv[0]:
                chosen.append(row / norm)
                picked.append((i, k))
            else:
                alive[i] = False
        M = M @ A
    return picked if len(picked) == n else None


@dataclass(frozen=True, eq=False)
class IndexAnchor:
    r"""The observability-index coordinates of a design model with several channels (eqs (I16)-(I17)).

    The rows ``C_i A^k`` (output ``i``, ``k < nu_i``, its observability index) of :func:`_selected_rows`
    make ``T``; in ``x_o = T x``

    .. math::

        A_o = T A T^{-1}: \text{row } (i, k) = e_{(i, k+1)}^T \ (k < \nu_i - 1), \text{ free for }
        k = \nu_i - 1; \quad B_o = T B, \ E_o = T E \text{ free}; \quad C_o = [e_{(i, 0)}^T]   \tag{I16}

    (Luenberger's pseudo-canonical form; Ljung 1999, appendix 4A): ``theta = [the p free rows of
    A_o; B_o; E_o]``, ``q = p n + n (m + l)`` numbers, which a transfer function determines, and

    .. math::

        A(\theta) = T^{-1} A_o T, \quad B(\theta) = T^{-1} B_o, \quad E(\theta) = T^{-1} E_o,
        \quad C(\theta) = C_o T = C.                                                           \tag{I17}

    For ``p = 1`` it is the observability (companion) form, another basis than :class:`Anchor`'s.

    Attributes
    ----------
    system : DiscreteSystem
    T, T_inv : ndarray, (n, n)
    rows : tuple of (int, int)
        The ``(i, k)`` of ``x_o``'s entries, chain by chain.
    free : tuple of int
        The entries of ``x_o`` whose row of ``A_o`` is free (``k = nu_i - 1``), one per output.
    theta0 : ndarray, (q,)
        The design model's ``theta``.
    """

    system: DiscreteSystem
    T: FloatArray
    T_inv: FloatArray
    rows: tuple[tuple[int, int], ...]
    free: tuple[int, ...]
    theta0: FloatArray

    @property
    def n(self) -> int:
        return self.system.n

    @property
    def sizes(self) -> tuple[int, int, int, int]:
        """``(n, m, p, l)``."""
        s = self.system
        return s.n, s.m, s.p, s.l

    def parts(self, theta: FloatArray) -> tuple[FloatArray, FloatArray, FloatArray, FloatArray]:
        """``(A_o, B_o, C_o, E_o)`` of ``theta``, eq (I16)."""
        n, m, p, l = self.sizes
        th = np.asarray(theta, dtype=float)
        A = np.zeros((n, n))
        for pos, (i, k) in enumerate(self.rows):
            if pos not in self.free:
                A[pos, self.rows.index((i, k + 1))] = 1.0
        A[list(self.free)] = th[: p * n].reshape(p, n)
        B = th[p * n: p * n + n * m].reshape(n, m)
        E = th[p * n + n * m:].reshape(n, l)
        C = np.zeros((p, n))
        for i in range(p):
            C[i, self.rows.index((i, 0))] = 1.0
        return A, B, C, E

    def coordinates(self, model: DiscreteSystem) -> FloatArray:
        """The ``theta`` of ``model`` (same sizes): its own rows ``C_i A^k`` of the same indices.

        Raises
        ------
        ValueError
            Those rows of ``model`` are dependent (another index structure).
        """
        n = self.n
        T = np.vstack([model.C[i] @ np.linalg.matrix_power(model.A, k) for i, k in self.rows])
        sv = np.linalg.svd(T, compute_uv=False)
        if not sv[-1] > 1e-12 * sv[0]:
            raise ValueError("the model's observability rows of the design model's indices are dependent")
        Ti = np.linalg.inv(T)
        Ao = T @ model.A @ Ti
        return np.concatenate([Ao[list(self.free)].ravel(), (T @ model.B).ravel(),
                               (T @ model.E).reshape(n, -1).ravel()])

    def realize(self, theta: FloatArray) -> DiscreteSystem:
        """The model of ``theta`` in the design model's coordinates, eq (I17) (``theta0``: the model)."""
        th = np.asarray(theta, dtype=float)
        if np.array_equal(th, self.theta0):
            return self.system
        Ao, Bo, _, Eo = self.parts(th)
        changes: dict[str, FloatArray] = {"A": self.T_inv @ Ao @ self.T, "B": self.T_inv @ Bo}
        if self.system.l:
            changes["E"] = self.T_inv @ Eo
        return self.system.with_matrices(**changes)

    def canonical(self, theta: FloatArray) -> tuple[FloatArray, FloatArray, FloatArray]:
        """``(A_o, B_o, C_o)`` of eq (I16): a realization of ``theta`` (for loop checks)."""
        return self.parts(theta)[:3]


def index_anchor(system: DiscreteSystem) -> IndexAnchor:
    """The :class:`IndexAnchor` of an observable design model whose ``C`` has independent rows."""
    n, p = system.n, system.p
    sv = np.linalg.svd(system.C, compute_uv=False)
    if not sv[-1] > 1e-9 * sv[0]:
        raise ValueError(f"the design model's C has dependent rows (singular values {sv.tolist()}): each "
                         "measured output must carry information of its own; drop the repeated outputs")
    rows = _selected_rows(system.C, system.A)
    if rows is None:
        raise ValueError(f"the design model is not observable from its outputs: its transfer function has "
                         f"lower order than n = {n}; use a minimal realization")
    order = sorted(rows)  # chain by chain: (i, 0), (i, 1), ..., (i, nu_i - 1)
    T = np.vstack([system.C[i] @ np.linalg.matrix_power(system.A, k) for i, k in order])
    T_inv = np.linalg.inv(T)
    last = {i: max(k for j, k in order if j == i) for i in range(p)}
    free = tuple(order.index((i, last[i])) for i in range(p))
    Ao = T @ system.A @ T_inv
    theta0 = np.concatenate([Ao[list(free)].ravel(), (T @ system.B).ravel(),
                             (T @ system.E).reshape(n, -1).ravel()])
    return IndexAnchor(system=system, T=readonly(T), T_inv=readonly(T_inv), rows=tuple(order), free=free,
                       theta0=readonly(theta0))


@dataclass(frozen=True, eq=False)
class ChannelGainEstimate:
    """The estimate of the channel-gain model (I18): ``phi = [s; a]`` with its covariance (I19).

    Attributes
    ----------
    phi : ndarray, (p + m,)
        The sensor gains ``s`` (one per output) and the actuator gains ``a`` (one per input).
    cov : ndarray, (p + m, p + m)
        ``sigma^2 H^+`` (eq (I19)); with no disturbance the scale ``(c s, a / c)`` is not determined and
        ``cov`` has rank ``p + m - 1``.
    rank : int
        ``r``, the number of directions the data determine.
    sse : float
        The weighted residual sum ``sum e' V^-1 e`` at ``phi`` (the whole run).
    sigma2 : float
        ``sse`` per weighted observation (1 when the model holds and ``V`` is the noise's covariance),
        with the round-off floor of noise-free data.
    s2_fit : float
        The same over the samples since the reference first moved (eq (I11)).
    samples : float
        The samples where the model's output is not zero.
    outputs : int
        ``p``: each sample is ``p`` observations.
    sse_of : callable
        ``SSE(phi)`` from the moments, for the test (I19).
    """

    phi: FloatArray
    cov: FloatArray
    rank: int
    sse: float
    sigma2: float
    s2_fit: float
    samples: float
    outputs: int
    sse_of: Callable[[FloatArray], float]

    def statistic(self, phi_f: FloatArray) -> float:
        """``F = ((SSE(phi_f) - SSE(phi_hat)) / r) / sigma^2`` (I19)."""
        return max(self.sse_of(np.asarray(phi_f, dtype=float)) - self.sse, 0.0) / self.rank / self.sigma2

    def pvalue(self, phi_f: FloatArray) -> float:
        """``P(F_{r, N p - r} > F)``: the likelihood-ratio form of (I10), equal to it for ``m = p = 1``."""
        stat = self.statistic(phi_f)
        if not math.isfinite(stat):
            return 0.0
        return float(special.fdtrc(self.rank, max(self.samples * self.outputs - self.rank, 1.0), stat))

    def extremes(self, significance: float) -> FloatArray:
        """The gains at the ends of the ellipsoid's principal axes the data determine, ``(2 r, p + m)``."""
        c = float(special.chdtri(self.rank, significance))
        mu, V = np.linalg.eigh(0.5 * (self.cov + self.cov.T))
        keep = np.argsort(mu)[::-1][: self.rank]
        steps = (V[:, keep] * np.sqrt(np.clip(mu[keep], 0.0, None) * c)[None, :]).T
        return np.vstack([self.phi + steps, self.phi - steps])


def channel_model(system: DiscreteSystem, phi: FloatArray) -> DiscreteSystem:
    """The plant of the gains ``phi = [s; a]``, eq (I18): ``(A, B diag(a), diag(s) C, E)``."""
    p = system.p
    s, a = np.asarray(phi[:p], dtype=float), np.asarray(phi[p:], dtype=float)
    if np.all(s == 1.0) and np.all(a == 1.0):
        return system
    return system.with_matrices(B=system.B * a[None, :], C=s[:, None] * system.C)


class ChannelGainEstimator:
    r"""Running moments of the channel-gain model (I18)-(I19), several inputs and outputs.

    .. math::

        y_i(k) = s_i \Big(\sum_j a_j w_{ij}(k) + w_{i,d}(k)\Big) + v_i(k), \quad
        w_{ij} = C_i x_j, \ x_j(k+1) = A x_j(k) + B_j u_j(k), \quad
        w_{i,d} = C_i x_d, \ x_d(k+1) = A x_d(k) + E d(k),                                   \tag{I18}

    the plants ``(A, B diag(a), diag(s) C, E)``: a gain on each actuator and on each sensor (a sensor
    gain scales what the disturbance does to that output too; an actuator gain does not). ``w`` are
    the design model's responses to the applied inputs and the known disturbance from rest, so on the
    noise up to ``k - 1`` only (strictly proper), as in (I9). The weighted least squares
    ``min sum e' V^-1 e`` on the moments ``S = sum xi xi'``, ``xi = [w_1; ...; w_p; y]`` (``w_i =
    [w_i1..w_im, w_id]``), by Gauss-Newton (the model is bilinear in ``(s, a)``; the residual is
    linear in each, so the steps are exact least squares in turn), and

    .. math::

        \operatorname{Cov}\hat\phi = \sigma^2 H^+, \quad H = J'(S_{ww} \otimes V^{-1}) J, \quad
        F = \frac{(\mathrm{SSE}(\phi_f) - \mathrm{SSE}(\hat\phi)) / r}{\sigma^2}
        \sim F(r, N p - r),                                                                   \tag{I19}

    ``J = d vec(D) / d phi`` of the map ``y_hat = D(phi) w``, ``r = rank H`` (``p + m - 1`` without a
    disturbance: ``(c s, a / c)`` is the same plant), ``sigma^2 = SSE / (N p)``. For ``m = p = 1``,
    ``l = 0`` this is (I9)-(I10) with ``g = s a``.

    Parameters
    ----------
    system : DiscreteSystem
        The design model.
    forgetting : float
        ``lambda``.
    V : ndarray, (p, p)
        The measurement noise covariance of the design's filter (the weights).
    """

    def __init__(self, system: DiscreteSystem, forgetting: float, V: FloatArray) -> None:
        self.A, self.B, self.C, self.E = system.A, system.B, system.C, system.E
        self.n, self.m, self.p, self.l = system.n, system.m, system.p, system.l
        self.forgetting = float(forgetting)
        self.Vinv = np.linalg.inv(np.asarray(V, dtype=float))
        self.Vinv = 0.5 * (self.Vinv + self.Vinv.T)
        # an unstable design model: w's round-off grows as rho^N; the model is offered while that is small
        rho = float(np.max(np.abs(np.linalg.eigvals(self.A)), initial=0.0))
        self.horizon_ = math.inf if rho <= 1.0 else math.log(GROWTH_LIMIT) / math.log(rho)
        self.reset()

    def reset(self) -> None:
        n, m, p = self.n, self.m, self.p
        self.Xw = np.zeros((n, m))
        self.xd = np.zeros(n)
        size = p * (m + 1) + p
        self.S = np.zeros((size, size))
        self.F = np.zeros((size, size))  # the same sums since the reference first moved
        self.Sw = self.Sz = self.Fn = 0.0
        self.alive = True
        self._phi = np.ones(p + m)

    def update(self, y: FloatArray, moved: bool = True) -> None:
        """Add ``y(k)`` (a sample with a NaN entry is skipped); the input comes through :meth:`applied`."""
        W = np.hstack([self.C @ self.Xw, (self.C @ self.xd)[:, None]])  # (p, m + 1)
        xi = np.concatenate([W.ravel(), np.asarray(y, dtype=float)])
        if not (self.alive and np.all(np.isfinite(xi))):
            return
        lam = self.forgetting
        outer = np.multiply.outer(xi, xi)
        self.S *= lam
        self.S += outer
        self.Sw = lam * self.Sw + 1.0
        self.Sz = lam * self.Sz + (1.0 if np.any(W) else 0.0)
        if moved:
            self.F *= lam
            self.F += outer
            self.Fn = lam * self.Fn + 1.0

    def applied(self, u: FloatArray, d: FloatArray | None = None) -> None:
        """``x_j(k+1) = A x_j(k) + B_j u_j(k)``, ``x_d(k+1) = A x_d(k) + E d(k)`` (I18)."""
        if not self.alive:
            return
        self.Xw = self.A @ self.Xw + self.B * np.asarray(u, dtype=float)[None, :]
        if self.l and d is not None:
            self.xd = self.A @ self.xd + self.E @ np.asarray(d, dtype=float)
        else:
            self.xd = self.A @ self.xd
        if not max(float(np.max(np.abs(self.Xw), initial=0.0)), float(np.max(np.abs(self.xd)))) < 1e100:
            self.alive = False

    # the map y_hat = D(phi) w of (I18) and the weighted sum of squares on the moments
    def _D(self, phi: FloatArray) -> FloatArray:
        m, p = self.m, self.p
        c = np.r_[phi[p:], 1.0]
        D = np.zeros((p, p * (m + 1)))
        for i in range(p):
            D[i, i * (m + 1):(i + 1) * (m + 1)] = phi[i] * c
        return D

    def _dD(self, phi: FloatArray) -> list[FloatArray]:
        m, p = self.m, self.p
        out = []
        c = np.r_[phi[p:], 1.0]
        for i in range(p):  # d D / d s_i
            Di = np.zeros((p, p * (m + 1)))
            Di[i, i * (m + 1):(i + 1) * (m + 1)] = c
            out.append(Di)
        for j in range(m):  # d D / d a_j
            Dj = np.zeros((p, p * (m + 1)))
            for i in range(p):
                Dj[i, i * (m + 1) + j] = phi[i]
            out.append(Dj)
        return out

    def sse(self, phi: FloatArray, S: FloatArray | None = None) -> float:
        """``sum e' V^-1 e`` at ``phi`` from the moments (``S``: the run's, or ``F``)."""
        S = self.S if S is None else S
        R = np.hstack([-self._D(phi), np.eye(self.p)])
        return float(np.sum(self.Vinv * (R @ S @ R.T)))

    def estimate(self) -> ChannelGainEstimate | None:
        """Eqs (I18)-(I19), or ``None`` before 20 samples per parameter (``20 (p + m - 1)``) since the
        reference first moved (the F law of (I19) is asymptotic, as (I5)'s), and, for an unstable design
        model, after ``ln(GROWTH_LIMIT) / ln(rho)`` samples (the round-off of ``w`` grows as ``rho^N``)."""
        need = MIN_SAMPLES_PER_PARAMETER * (self.p + self.m - 1)
        usable = self.alive and self.Sw <= self.horizon_
        if not (usable and self.Fn >= need and np.all(np.isfinite(self.S))):
            return None
        P = self.p * (self.m + 1)
        Sww, Swy = self.S[:P, :P], self.S[:P, P:]
        if not np.any(Sww):
            return None
        phi = self._phi.copy()
        sse = self.sse(phi)
        H = np.zeros((phi.size, phi.size))
        for _ in range(50):
            dD = self._dD(phi)
            D = self._D(phi)
            G = Swy - Sww @ D.T  # sum w (y - D w)'
            g = np.array([np.sum(self.Vinv * (Dt @ G)) for Dt in dD])
            H = np.array([[np.sum(self.Vinv * (Dt @ Sww @ Du.T)) for Du in dD] for Dt in dD])
            step = np.linalg.pinv(H, rcond=1e-10, hermitian=True) @ g
            t, improved = 1.0, False
            while t > 1e-4:
                cand = phi + t * step
                e_new = self.sse(cand)
                if e_new <= sse:
                    done = sse - e_new <= 1e-10 * max(sse, 1e-300)
                    phi, sse, improved = cand, e_new, True
                    break
                t *= 0.5
            if not improved or done:
                break
        dD = self._dD(phi)
        H = np.array([[np.sum(self.Vinv * (Dt @ Sww @ Du.T)) for Du in dD] for Dt in dD])
        mu = np.linalg.eigvalsh(0.5 * (H + H.T))
        rank = int(np.sum(mu > 1e-10 * mu[-1])) if mu[-1] > 0 else 0
        if rank == 0:
            return None
        self._phi = phi  # the next estimate starts here
        obs = self.p * self.Sw
        syy = float(np.sum(self.Vinv * self.S[P:, P:]))
        sigma2 = max(sse / obs, 1e-20 * syy / obs)
        s2_fit = self.sse(phi, self.F) / (self.p * self.Fn)
        # a sum of squares below zero beyond round-off: the moments have lost their digits
        if min(sse, s2_fit * self.p * self.Fn) < -1e-9 * syy:
            return None
        cov = sigma2 * np.linalg.pinv(H, rcond=1e-10, hermitian=True)
        return ChannelGainEstimate(phi=phi, cov=0.5 * (cov + cov.T), rank=rank, sse=sse, sigma2=sigma2,
                                   s2_fit=s2_fit, samples=self.Sz, outputs=self.p, sse_of=self.sse)
