r"""The output-error estimate of the transfer function from inputs and outputs (eqs (I12)-(I14)).

The self-tuning controller from outputs (:mod:`previewctl.adaptive.output_tuning`) tries it when the
gain model (I9) does not describe the data (an error in ``A``). Guide: ``docs/adaptive.md``,
section 6.

The model: the coefficients ``theta = [a_1..a_n, b_1..b_n]`` of eq (I1), but the error is on the
output,

.. math::

    y(k) = \frac{B(q)}{A(q)} u(k) + v(k) = \hat y(k, \theta) + v(k),                        \tag{I12}

``y_hat`` simulated from the applied input from rest (a plant at rest at ``k = 0``). ``y_hat(k)``
depends on ``u`` up to ``k - 1`` (strictly proper), so on the noise up to ``k - 1`` whatever the
feedback: with white ``v`` the residual at the plant's ``theta`` is ``v`` itself, and the
least-squares estimate is consistent in closed loop with the noise model right (``H = 1``: white
measurement noise; Ljung 1999, chapter 13, the direct method). It is the efficient estimate for that
noise (the equation error of the ARX form is ``A(q) v``, ``sum a_i^2`` times the variance: 64 on the
servo, 924 on the 3-mass chain). Gauss-Newton from the model in force, with the sensitivities

.. math::

    \frac{\partial \hat y(k)}{\partial a_j} = -\frac{q^{-j}}{A(q)} \hat y(k), \qquad
    \frac{\partial \hat y(k)}{\partial b_j} = \frac{q^{-j}}{A(q)} u(k)                        \tag{I13}

(the prefilter ``1 / A(q)`` of the refined IV of Young & Jakeman 1979), and the covariance

.. math::

    \operatorname{Cov}\hat\theta = s^2 (J^T J)^{-1}, \qquad
    s^2 = \frac{\sum (y - \hat y)^2}{N - 2 n}.                                                    \tag{I14}

Open-loop simulation of an unstable ``A(q)`` amplifies round-off by ``max |pole|^N``: the estimate is
offered only while that stays below :data:`GROWTH_LIMIT` (an unstable plant, the inverted pendulum,
for its first few hundred samples).
"""

from __future__ import annotations

import numpy as np

from .._validation import FloatArray
from .io_estimation import MIN_SAMPLES_PER_PARAMETER, IVEstimate

__all__ = ["GROWTH_LIMIT", "oe_estimate"]

#: the most an unstable mode of the model may grow over the run, ``max |pole|^N``: open-loop simulation
#: amplifies round-off by that much (1e6 of 1e-16 leaves 1e-10 of the signal)
GROWTH_LIMIT = 1e6


def _simulate(theta: FloatArray, n: int, u: FloatArray) -> tuple[FloatArray, FloatArray] | None:
    """``y_hat`` of (I12) and the Jacobian (I13), ``(N,)`` and ``(N, 2 n)``; ``None`` if it overflows."""
    from scipy import signal  # deferred: scipy.signal is slow to import (tests/test_import.py)

    a = np.r_[1.0, theta[:n]]
    b = np.r_[0.0, theta[n:]]
    with np.errstate(all="ignore"):
        yh = signal.lfilter(b, a, u)
        fy = signal.lfilter([1.0], a, yh)
        fu = signal.lfilter([1.0], a, u)
    if not (np.all(np.isfinite(yh)) and np.all(np.isfinite(fy)) and np.all(np.isfinite(fu))):
        return None
    N = u.size
    J = np.zeros((N, 2 * n))
    for j in range(1, n + 1):
        J[j:, j - 1] = -fy[:-j]
        J[j:, n + j - 1] = fu[:-j]
    return yh, J


def _growth(theta: FloatArray, n: int, N: int) -> float:
    """``max(1, max |pole|)^N`` of the model ``theta``."""
    rho = float(np.max(np.abs(np.roots(np.r_[1.0, theta[:n]])), initial=0.0))
    return float(np.exp(min(N * np.log(max(rho, 1.0)), 700.0)))


def oe_estimate(theta: FloatArray, n: int, u: FloatArray, y: FloatArray, *,
                iterations: int = 6) -> IVEstimate | None:
    """The output-error estimate (I12)-(I14) by Gauss-Newton from ``theta``.

    Parameters
    ----------
    theta : ndarray, (2 n,)
        The starting coefficients (the model in force, or the last estimate).
    n : int
        The order.
    u, y : ndarray, (N,)
        The applied inputs and the measured outputs from rest (``y`` may hold NaN: skipped).
    iterations : int
        The most Gauss-Newton steps (each halved until the residual decreases).

    Returns
    -------
    IVEstimate or None
        ``theta``, its covariance (I14) and ``s^2`` (as ``sigma2``), or ``None`` when the data do not
        determine ``theta`` (too few samples, a simulation that overflows, a singular Jacobian).

    Examples
    --------
    ``y(k) + 0.4 y(k-1) = u(k-2)`` without noise, from the coefficients of ``1 / (z^2 + 0.8 z)``:

    >>> import numpy as np
    >>> from previewctl.adaptive.output_error import oe_estimate
    >>> u = np.random.default_rng(0).standard_normal(400)
    >>> y = np.zeros(400)
    >>> for k in range(2, 400):
    ...     y[k] = -0.4 * y[k - 1] + u[k - 2]
    >>> est = oe_estimate(np.array([0.8, 0.0, 0.0, 1.0]), 2, u, y, iterations=20)
    >>> np.round(est.theta, 6) + 0.0
    array([0.4, 0. , 0. , 1. ])
    """
    th = np.asarray(theta, dtype=float).copy()
    u = np.asarray(u, dtype=float)
    y = np.asarray(y, dtype=float)
    keep = np.isfinite(y)
    N = int(keep.sum())
    q = 2 * n
    if MIN_SAMPLES_PER_PARAMETER * q > N or _growth(th, n, u.size) > GROWTH_LIMIT:
        return None
    sim = _simulate(th, n, u)
    if sim is None:
        return None
    yh, J = sim
    sse = float(np.sum((y[keep] - yh[keep]) ** 2))
    for _ in range(iterations):
        Jk = J[keep]
        scale = np.sqrt(np.sum(Jk * Jk, axis=0))
        if not np.all(scale > 0):
            return None
        step = np.linalg.lstsq(Jk / scale, y[keep] - yh[keep], rcond=None)[0] / scale
        t = 1.0
        improved = False
        while t > 1e-3:
            cand = th + t * step
            s = None if _growth(cand, n, u.size) > GROWTH_LIMIT else _simulate(cand, n, u)
            if s is not None:
                e_new = float(np.sum((y[keep] - s[0][keep]) ** 2))
                if e_new <= sse:
                    th, (yh, J), improved = cand, s, True
                    done = sse - e_new <= 1e-10 * sse
                    sse = e_new
                    break
            t *= 0.5
        if not improved or done:
            break
    Jk = J[keep]
    scale = np.sqrt(np.sum(Jk * Jk, axis=0))
    if not np.all(scale > 0):
        return None
    # from the singular values of J itself (the condition of J'J is their ratio squared)
    _, sv, Vt = np.linalg.svd(Jk / scale, full_matrices=False)
    if not sv[-1] > 1e-12 * sv[0]:
        return None
    s2 = sse / (N - q)
    # Cov theta = s^2 (J'J)^-1   (I14); noise-free data: round-off (1e-10 of the output) is the floor
    cov = max(s2, 1e-20 * float(np.mean(y[keep] ** 2))) * (Vt.T / sv**2) @ Vt / np.outer(scale, scale)
    cov = 0.5 * (cov + cov.T)
    return IVEstimate(theta=th, cov=cov, sigma2=s2, samples=float(N))
