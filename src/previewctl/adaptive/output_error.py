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

from the singular values of the column-scaled Jacobian ``J D^-1 = U S V'``, and with it the square root of
the information ``R = S V' D / s`` (``Cov^-1 = R' R``, :attr:`IVEstimate.root
<previewctl.adaptive.io_estimation.IVEstimate>`): the Wald statistic (I5) is ``|R d|^2``, never a solve
with ``Cov``, whose condition passes 1e17 on the data of a diverging loop (docs/adaptive.md, section 6).
Gauss-Newton goes past its ``iterations`` while a step still halves the residual (:data:`STEP_LIMIT`).

Open-loop simulation of an unstable ``A(q)`` amplifies round-off by ``max |pole|^N``: the estimate is
offered only while that stays below :data:`GROWTH_LIMIT` (an unstable plant, the inverted pendulum,
for its first few hundred samples).
"""

from __future__ import annotations

import math
from collections.abc import Callable

import numpy as np

from .._validation import FloatArray
from .io_estimation import GROWTH_LIMIT, MIN_SAMPLES_PER_PARAMETER, IndexAnchor, IVEstimate

__all__ = ["GROWTH_LIMIT", "STEP_LIMIT", "oe_estimate", "oe_estimate_channels"]

#: Gauss-Newton goes past its ``iterations`` while each step still halves the residual, up to this many
#: times as many steps: from the nominal model on the data of a diverging loop (the servo with its
#: stiffness at x0.6, 260 samples, the output near 1e6) the residual falls by 10-400 per step for 8
#: steps; stopped at 6 it was 1e3-1e5 times the noise, read as "no model describes the data".
STEP_LIMIT = 4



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


def _fit(
    theta: FloatArray, iterations: int, *,
    simulate: Callable[[FloatArray, bool], tuple[FloatArray, FloatArray | None] | None],
    grows: Callable[[FloatArray], bool], residual: Callable[[FloatArray], FloatArray],
    jacobian: Callable[[FloatArray], FloatArray], free: FloatArray, samples: int, floor: float,
) -> IVEstimate | None:
    """Damped Gauss-Newton from ``theta`` and the estimate's covariance (I14): both models' fit.

    ``simulate(theta, with_jacobian)`` gives ``(y_hat, J or None)`` or ``None`` (overflow);
    ``grows(theta)``: the model would overflow the data's length; ``residual(y_hat)`` the whitened
    residual vector and ``jacobian(J)`` its Jacobian on the ``free`` coefficients. It steps while a
    step lowers the residual (halving the step up to 10 times), for ``iterations`` steps, and up to
    ``STEP_LIMIT`` times more while the last step still halved it (far from the minimum yet: not a
    fit). ``floor``: the mean square of the whitened output (the covariance's round-off floor).
    """
    th = np.asarray(theta, dtype=float).copy()
    q = th.size
    sim = simulate(th, True)
    if sim is None or sim[1] is None:
        return None
    yh, J = sim[0], sim[1]
    res = residual(yh)
    sse = float(res @ res)
    done = False
    still_falling = False
    for it in range(STEP_LIMIT * iterations):
        if it >= iterations and not still_falling:
            break
        Jw = jacobian(J)
        scale = np.sqrt(np.sum(Jw * Jw, axis=0))
        if not np.all(scale > 0):
            return None
        step = np.zeros(q)
        step[free] = np.linalg.lstsq(Jw / scale, res, rcond=None)[0] / scale
        t, improved = 1.0, False
        while t > 1e-3:
            cand = th + t * step
            s = None if grows(cand) else simulate(cand, False)
            if s is not None:
                r_new = residual(s[0])
                e_new = float(r_new @ r_new)
                if e_new <= sse:
                    full = s if s[1] is not None else simulate(cand, True)
                    if full is None or full[1] is None:
                        return None
                    th, yh, J, improved = cand, full[0], np.asarray(full[1]), True
                    res = r_new
                    done = sse - e_new <= 1e-10 * sse
                    still_falling = e_new < 0.5 * sse  # far from the minimum yet: not a fit
                    sse = e_new
                    break
            t *= 0.5
        if not improved or done:
            break
    Jw = jacobian(J)
    scale = np.sqrt(np.sum(Jw * Jw, axis=0))
    if not np.all(scale > 0):
        return None
    # from the singular values of J itself (the condition of J'J is their ratio squared)
    _, sv, Vt = np.linalg.svd(Jw / scale, full_matrices=False)
    if not sv[-1] > 1e-12 * sv[0]:
        return None
    s2 = sse / (res.size - int(np.count_nonzero(free)))
    # Cov theta = s^2 (J'J)^-1   (I14); noise-free data: round-off (1e-10 of the output) is the floor
    s2_cov = max(s2, 1e-20 * floor)
    cf = s2_cov * (Vt.T / sv**2) @ Vt / np.outer(scale, scale)
    cov = np.zeros((q, q))
    cov[np.ix_(free, free)] = 0.5 * (cf + cf.T)
    # Cov^-1 = root' root, root = S V' diag(scale) / s: the Wald statistic (I5) without an inverse
    root = (sv[:, None] * Vt) * scale[None, :] / math.sqrt(s2_cov)  # on the free coefficients
    return IVEstimate(theta=th, cov=cov, sigma2=s2, samples=float(samples),
                      free=None if np.all(free) else free, root=root)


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
        The Gauss-Newton steps (each halved until the residual decreases) after which it stops unless
        the last step still halved the residual; never more than :data:`STEP_LIMIT` times as many.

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
    th = np.asarray(theta, dtype=float)
    u = np.asarray(u, dtype=float)
    y = np.asarray(y, dtype=float)
    keep = np.isfinite(y)
    N = int(keep.sum())
    if MIN_SAMPLES_PER_PARAMETER * 2 * n > N or _growth(th, n, u.size) > GROWTH_LIMIT:
        return None
    return _fit(th, iterations, simulate=lambda c, _: _simulate(c, n, u),
                grows=lambda c: _growth(c, n, u.size) > GROWTH_LIMIT,
                residual=lambda yh: y[keep] - yh[keep], jacobian=lambda J: J[keep],
                free=np.ones(th.size, dtype=bool), samples=N, floor=float(np.mean(y[keep] ** 2)))


# -- several inputs and outputs, a known disturbance input: eq (I20) ---------------------------------------


def _adjugate(A: FloatArray) -> tuple[FloatArray, FloatArray]:
    """``a(z) = det(zI - A)`` (``[1, a_1..a_n]``) and ``B_k`` with ``adj(zI - A) = sum_k B_k z^(n-1-k)``.

    Faddeev-LeVerrier: ``B_0 = I``, ``B_k = A B_(k-1) + a_k I``.
    """
    n = A.shape[0]
    a = np.real(np.poly(A))
    Bk = np.empty((n, n, n))
    Bk[0] = np.eye(n)
    for k in range(1, n):
        Bk[k] = A @ Bk[k - 1] + a[k] * np.eye(n)
    return a, Bk


def _simulate_channels(theta: FloatArray, anc: IndexAnchor, ud: FloatArray, jacobian: bool
                       ) -> tuple[FloatArray, FloatArray | None] | None:
    """``y_hat`` (N, p) of (I20) and, if asked, ``d y_hat / d theta`` (N, p, q); ``None`` on overflow.

    Every transfer function of the model shares ``a(q)``: ``e_c' (zI - A_o)^-1 e_r`` has the numerator
    ``sum_k B_k[c, r] z^(n-1-k)`` (:func:`_adjugate`), each filtered by ``scipy.signal.lfilter``.
    """
    from scipy import signal  # deferred: scipy.signal is slow to import (tests/test_import.py)

    n, m, p, l = anc.sizes
    Ao, Bo, Co, Eo = anc.parts(theta)
    a, Bk = _adjugate(Ao)
    G = np.concatenate([Bo, Eo], axis=1)  # the state's inputs [u, d]
    N = ud.shape[0]
    with np.errstate(all="ignore"):
        # x_c = sum_j e_c' (zI - A)^-1 G_j [u, d]_j: numerators sum_k (B_k G)[c, j] z^(n-1-k)
        BG = np.einsum("kcr,rj->kcj", Bk, G)
        X = np.zeros((N, n))
        for c in range(n):
            for j in range(m + l):
                if np.any(BG[:, c, j]) and np.any(ud[:, j]):
                    X[:, c] += signal.lfilter(np.r_[0.0, BG[:, c, j]], a, ud[:, j])
        yh = X @ Co.T
        if not np.all(np.isfinite(yh)):
            return None
        if not jacobian:
            return yh, None
        # d y_i / d A_o[r, c] = C_i (zI - A)^-1 e_r x_c,
        # d y_i / d [B_o E_o][r, j] = C_i (zI - A)^-1 e_r [u, d]_j   (I20)
        Gam = np.einsum("ic,kcr->kir", Co, Bk)  # (n, p, n): numerators of C_i (zI - A)^-1 e_r
        q = p * n + n * (m + l)
        J = np.zeros((N, p, q))
        sig = np.concatenate([X, ud], axis=1)
        for i in range(p):
            for r in range(n):
                num = np.r_[0.0, Gam[:, i, r]]
                if not np.any(num):
                    continue
                f = signal.lfilter(num, a, sig, axis=0)
                if r in anc.free:
                    row = anc.free.index(r)
                    J[:, i, row * n:(row + 1) * n] = f[:, :n]
                J[:, i, p * n + r * m: p * n + (r + 1) * m] = f[:, n:n + m]
                if l:
                    base = p * n + n * m
                    J[:, i, base + r * l: base + (r + 1) * l] = f[:, n + m:]
    if not np.all(np.isfinite(J)):
        return None
    return yh, J


def _growth_of(Ao: FloatArray, N: int) -> float:
    rho = float(np.max(np.abs(np.linalg.eigvals(Ao)), initial=0.0))
    return float(np.exp(min(N * np.log(max(rho, 1.0)), 700.0)))


def oe_estimate_channels(theta: FloatArray, anc: IndexAnchor, u: FloatArray, d: FloatArray | None,
                         y: FloatArray, V: FloatArray, *, iterations: int = 6) -> IVEstimate | None:
    r"""The output-error estimate of a model with several channels (I20) by Gauss-Newton from ``theta``.

    .. math::

        y(k) = C_o (qI - A_o(\theta))^{-1} (B_o(\theta) u(k) + E_o(\theta) d(k)) + v(k),
        \qquad \min_\theta \sum_k e(k)' V^{-1} e(k)                                              \tag{I20}

    in the coordinates (I16) of ``anc``: the weighted least squares of (I12) (``V`` the filter's
    measurement noise covariance, so the residual at the plant is white with unit variance after
    whitening), its Jacobian by the same filters, ``Cov = s^2 (J'J)^-1`` with ``s^2 = SSE / (N p - q)``
    in those units (I14). The columns of ``E_o`` of a disturbance that is zero over the data are not
    determined: they are held at ``theta`` (``free`` of the result says which were estimated).

    Parameters
    ----------
    theta : ndarray, (q,)
        The starting coefficients (the model in force, or the last estimate).
    anc : IndexAnchor
    u : ndarray, (N, m)
        The applied inputs from rest.
    d : ndarray, (N, l) or None
        The known disturbance.
    y : ndarray, (N, p)
        The measured outputs (a sample with a NaN entry is skipped).
    V : ndarray, (p, p)
        The weights' covariance.
    iterations : int
        The Gauss-Newton steps after which it stops unless the last step still halved the residual (as
        :func:`oe_estimate`).

    Returns
    -------
    IVEstimate or None
        ``sigma2`` is ``s^2`` in units of ``V`` (1 when the model holds).

    Examples
    --------
    Two inputs, two outputs, without noise, from a model 20 % off in ``A``:

    >>> import numpy as np
    >>> import previewctl as pc
    >>> from previewctl.adaptive.io_estimation import index_anchor
    >>> from previewctl.adaptive.output_error import oe_estimate_channels
    >>> A = np.array([[0.9, 0.1], [0.0, 0.7]])
    >>> true = pc.DiscreteSystem(A, np.eye(2), np.array([[1.0, 0.0], [0.5, 1.0]]), dt=0.1)
    >>> anc = index_anchor(true.with_matrices(A=0.8 * A))
    >>> u = np.random.default_rng(0).standard_normal((300, 2))
    >>> x, y = np.zeros(2), np.zeros((300, 2))
    >>> for k in range(300):
    ...     y[k] = true.C @ x
    ...     x = true.A @ x + u[k]
    >>> est = oe_estimate_channels(anc.theta0, anc, u, None, y, np.eye(2), iterations=20)
    >>> bool(np.allclose(anc.realize(est.theta).A, true.A, atol=1e-8))
    True
    """
    n, m, p, l = anc.sizes
    th = np.asarray(theta, dtype=float).copy()
    u = np.asarray(u, dtype=float).reshape(-1, m)
    N = u.shape[0]
    dd = np.zeros((N, l)) if d is None or not l else np.asarray(d, dtype=float).reshape(N, l)
    ud = np.concatenate([u, dd], axis=1)
    y = np.asarray(y, dtype=float).reshape(N, p)
    keep = np.all(np.isfinite(y), axis=1)
    Nk = int(keep.sum())
    q = th.size
    free = np.ones(q, dtype=bool)
    for j in range(l):  # a disturbance that never moved: its column of E_o is held
        if not np.any(dd[:, j]):
            base = p * n + n * m
            free[base + j: base + n * l: l] = False
    qf = int(free.sum())
    if MIN_SAMPLES_PER_PARAMETER * qf > Nk or _growth_of(anc.parts(th)[0], N) > GROWTH_LIMIT:
        return None
    Lw = np.linalg.inv(np.linalg.cholesky(np.asarray(V, dtype=float)))  # whitening: Lw V Lw' = I

    def residual(yh: FloatArray) -> FloatArray:
        return ((y[keep] - yh[keep]) @ Lw.T).ravel()

    def jac(J: FloatArray) -> FloatArray:
        return np.einsum("ab,nbq->naq", Lw, J[keep][:, :, free]).reshape(Nk * p, qf)

    return _fit(th, iterations, simulate=lambda c, with_j: _simulate_channels(c, anc, ud, with_j),
                grows=lambda c: _growth_of(anc.parts(c)[0], N) > GROWTH_LIMIT, residual=residual,
                jacobian=jac, free=free, samples=Nk, floor=float(np.mean(((y[keep] @ Lw.T).ravel()) ** 2)))
