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
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from scipy import special

from .._validation import FloatArray, readonly
from ..errors import ShapeError
from ..system import DiscreteSystem

__all__ = ["GAIN_FIT", "MIN_SAMPLES_PER_PARAMETER", "Anchor", "GainEstimate", "GainEstimator", "IVEstimate",
           "IVEstimator", "anchor", "wald_pvalue"]

#: the estimate (and so the test) needs this many samples per parameter with nonzero instruments (the
#: noise-free loop at rest before the reference moves carries no information): the chi-square law of (I5)
#: is asymptotic
MIN_SAMPLES_PER_PARAMETER = 20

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


def anchor(system: DiscreteSystem) -> Anchor:
    """The :class:`Anchor` of a SISO, strictly proper, observable design model.

    Raises
    ------
    ShapeError
        The model is not SISO, has a feedthrough ``D`` or a disturbance input.
    ValueError
        ``(C, A)`` is not observable (the transfer function has lower order than
        the state: its coefficients do not determine a model in these coordinates).
    """
    if (system.m, system.p) != (1, 1):
        raise ShapeError(f"the self-tuning controller from outputs identifies a single-input single-output "
                         f"plant (m = p = 1) for now; the design model has (m, p) = ({system.m}, "
                         f"{system.p}). For several channels use the state-measuring design_self_tuning "
                         "(no estimator) or a fixed design_preview(..., estimator=est)")
    if np.any(system.D):
        raise ShapeError("the self-tuning controller from outputs identifies a strictly proper plant; the "
                         f"design model has a feedthrough D = {system.D.tolist()}")
    if system.l:
        raise ShapeError(f"the self-tuning controller from outputs identifies from u and y only; the design "
                         f"model has a disturbance input E (l = {system.l}), which it would not see")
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
    """

    theta: FloatArray
    cov: FloatArray
    sigma2: float
    samples: float

    def chi2(self, theta_f: FloatArray, cov_f: FloatArray | None = None) -> float:
        """The statistic of eq (I5) for the model ``theta_f`` (itself estimated with ``cov_f``: (I5')."""
        d = self.theta - theta_f
        cov = self.cov if cov_f is None else self.cov + cov_f
        try:
            return float(d @ np.linalg.solve(cov, d))
        except np.linalg.LinAlgError:  # pragma: no cover - estimate() refuses a singular covariance
            return math.inf

    def pvalue(self, theta_f: FloatArray, cov_f: FloatArray | None = None) -> float:
        """p-value of "``theta_f`` is the plant" (eq (I5), or (I5') for an estimated ``theta_f``)."""
        return wald_pvalue(self.chi2(theta_f, cov_f), self.theta.size)

    def extremes(self, significance: float) -> FloatArray:
        """The ellipsoid's extreme points along its principal axes, ``(2 q, q)`` rows (eq (I5))."""
        q = self.theta.size
        c = float(special.chdtri(q, significance))  # chi2_q(1 - alpha)
        mu, V = np.linalg.eigh(0.5 * (self.cov + self.cov.T))
        steps = V * np.sqrt(np.clip(mu, 0.0, None) * c)[None, :]
        return np.vstack([self.theta + steps.T, self.theta - steps.T])


def wald_pvalue(stat: float, dof: int) -> float:
    """``P(chi2_dof > stat)``."""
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
