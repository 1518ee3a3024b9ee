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
for its first few hundred samples). With several channels the runtime then turns to the closed-loop
output-error estimate (:func:`cloe_estimate_channels`, eqs (I21)-(I24)): the model simulated in closed
loop with the laws and filters that were in force, bounded wherever they stabilize it, its
covariance the sandwich of the loop's noise response and its test the likelihood ratio
(:class:`ClosedLoopEstimate`; docs/adaptive.md, section 6b, item 3).
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from .._validation import FloatArray
from .io_estimation import GAIN_FIT, GROWTH_LIMIT, MIN_SAMPLES_PER_PARAMETER, IndexAnchor, IVEstimate

__all__ = ["CLOE_SAMPLES_PER_PARAMETER", "CLOE_TOLERANCE", "GROWTH_LIMIT", "MODAL_CONDITION", "STEP_LIMIT",
           "ClosedLoopData", "ClosedLoopEstimate", "LoopSegment", "cloe_estimate_channels", "loop_growth",
           "oe_estimate", "oe_estimate_channels"]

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
    tolerance: float = 1e-10, target: float | None = None,
) -> IVEstimate | None:
    """Damped Gauss-Newton from ``theta`` and the estimate's covariance (I14): both models' fit.

    ``simulate(theta, with_jacobian)`` gives ``(y_hat, J or None)`` or ``None`` (overflow);
    ``grows(theta)``: the model would overflow the data's length; ``residual(y_hat)`` the whitened
    residual vector and ``jacobian(J)`` its Jacobian on the ``free`` coefficients. It steps while a
    step lowers the residual (halving the step up to 10 times), for ``iterations`` steps, and up to
    ``STEP_LIMIT`` times more while the last step still halved it (far from the minimum yet: not a
    fit) or, up to twice as many, while it is above ``target`` (the sum a fit would leave: not a fit yet),
    and stops once a step
    lowers it by at most ``tolerance`` of itself. ``floor``: the mean square of
    the whitened output (the covariance's round-off floor).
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
    for it in range((STEP_LIMIT if target is None else 2 * STEP_LIMIT) * iterations):
        if it >= iterations and not still_falling and not (target is not None and sse > target):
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
                    done = sse - e_new <= tolerance * sse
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


#: the closed-loop output-error fit (I21) stops once a Gauss-Newton step lowers the residual by at most this
#: fraction: it starts from the last estimate, whose residual a step changes by about ``q / N`` of itself
#: (the estimate's own noise), and each step is a pass of the loop over the whole run
CLOE_TOLERANCE = 1e-6

#: the closed-loop output-error estimate (I21) waits for this many samples per coefficient, twice the
#: open-loop models' 20: on the nominal coupled pendula of the tests (q = 16, 20 noise draws) the Wald
#: statistic of the true model had the mean 42.8 and the maximum 203 for 16 degrees of freedom at 341
#: samples, 18.4 and 32.9 at 700
CLOE_SAMPLES_PER_PARAMETER = 40

#: the modal simulation of (I20) is used while the eigenvector matrix of ``A_o`` has at most this condition
#: (distinct, well-separated poles); otherwise the state recursion, slower but exact for any ``A_o``
MODAL_CONDITION = 1e8


def _modes(Ao: FloatArray) -> tuple[FloatArray, FloatArray, FloatArray] | None:
    """``(lambda, V, V^-1)`` of ``A_o`` (one of each conjugate pair kept, its weight 2 in :func:`_modal`), or
    ``None`` when ``V`` is ill-conditioned (:data:`MODAL_CONDITION`)."""
    lam, Vm = np.linalg.eig(Ao)
    if not np.linalg.cond(Vm) < MODAL_CONDITION:
        return None
    Vi = np.linalg.inv(Vm)
    keep = ~(np.iscomplex(lam) & (lam.imag < 0))
    return lam[keep], Vm[:, keep], Vi[keep]


def _modal(modes: tuple[FloatArray, FloatArray, FloatArray], out: FloatArray, into: FloatArray,
           sig: FloatArray) -> FloatArray:
    """``R[k, a, r, s] = sum_j (out' A_o^(k-1-j) into)[a, r] sig[j, s]``, ``(N, out rows, into cols, w)``.

    In the modal form ``A_o = V diag(lambda) V^-1`` each mode is a first-order filter
    (``scipy.signal.lfilter``), exact in any order and far better conditioned than a polynomial of degree
    ``n``: the adjugate route of the first version lost 310 of a 500 output on a 2x2 chain of order 6 (its
    poles within 0.003 of ``z = 1``), this one 0.41.
    """
    from scipy import signal  # deferred: scipy.signal is slow to import (tests/test_import.py)

    lam, Vm, Vi = modes
    N, w = sig.shape
    res = np.zeros((N, out.shape[0], into.shape[1], w))
    left, right = out @ Vm, Vi @ into
    with np.errstate(all="ignore"):
        for i, li in enumerate(lam):
            f = signal.lfilter([0.0, 1.0], [1.0, -li], sig.astype(complex), axis=0)  # (N, w)
            term = np.einsum("ar,ns->nars", np.multiply.outer(left[:, i], right[i]), f)
            res += (2.0 * term.real) if np.iscomplex(li) else term.real
    return res


def _state(Ao: FloatArray, G: FloatArray, ud: FloatArray,
           modes: tuple[FloatArray, FloatArray, FloatArray] | None) -> FloatArray:
    """``x(k)`` (N, n) of ``x(k+1) = A_o x(k) + G ud(k)`` from rest: modal, or the recursion."""
    from scipy import signal  # deferred: scipy.signal is slow to import (tests/test_import.py)

    N, n = ud.shape[0], Ao.shape[0]
    X = np.zeros((N, n))
    if modes is None:
        # sample by sample (a blocked form with the powers A_o^i lost 1e-7 of the state on the servo's
        # near-Jordan A_o, against 1e-10 here: both against the recursion in long double); the inputs'
        # term for all samples at once
        drive = ud @ G.T
        x = np.zeros(n)
        for k in range(N):
            X[k] = x
            x = Ao @ x + drive[k]
        return X
    lam, Vm, Vi = modes
    drive = ud @ (Vi @ G).T  # (N, modes)
    for i, li in enumerate(lam):
        z = signal.lfilter([0.0, 1.0], [1.0, -li], drive[:, i])
        X += (2.0 if np.iscomplex(li) else 1.0) * np.real(np.multiply.outer(z, Vm[:, i]))
    return X


def _recursion(Ao: FloatArray, out: FloatArray, into: FloatArray, sig: FloatArray) -> FloatArray:
    """:func:`_modal` by the state recursion itself (any ``A_o``).

    ``Z(k+1) = A_o Z(k) + into (x) sig(k)`` with ``Z`` as an ``(n, rows of into x w)`` matrix, one product
    per sample; the output map ``out Z(k)`` for all samples at once after the loop.
    """
    N, w = sig.shape
    n, rr = Ao.shape[0], into.shape[1]
    drive = (into[None, :, :, None] * sig[:, None, None, :]).reshape(N, n, rr * w)
    Zs = np.empty((N, n, rr * w))
    Z = np.zeros((n, rr * w))
    with np.errstate(all="ignore"):
        for k in range(N):
            Zs[k] = Z
            Z = Ao @ Z + drive[k]
        res = np.matmul(out, Zs)  # (N, out rows, rr w)
    return res.reshape(N, out.shape[0], rr, w)


_StateMemo = dict[bytes, tuple[tuple[FloatArray, FloatArray, FloatArray] | None, FloatArray]]


def _simulate_channels(theta: FloatArray, anc: IndexAnchor, ud: FloatArray, jacobian: bool,
                       memo: _StateMemo | None = None) -> tuple[FloatArray, FloatArray | None] | None:
    """``y_hat`` (N, p) of (I20) and, if asked, ``d y_hat / d theta`` (N, p, q); ``None`` on overflow.

    ``memo``: the modes and the state of the last ``theta`` simulated (Gauss-Newton simulates an accepted
    step twice, without and then with the sensitivities: the second reuses the first's state, the same
    numbers).

    ``x(k+1) = A_o x(k) + [B_o E_o] [u; d](k)`` from rest, ``y_hat = C_o x``, by the modal responses of
    :func:`_modal` (the state recursion when the modes are ill-conditioned); the sensitivities
    ``d y_hat / d A_o[r, c] = C_o (qI - A_o)^-1 e_r x_c`` and ``d y_hat / d [B_o E_o][r, j] = C_o (qI -
    A_o)^-1 e_r [u, d]_j`` are the responses to ``[x, u, d]`` entering row ``r``.
    """
    n, m, p, l = anc.sizes
    Ao, Bo, Co, Eo = anc.parts(theta)
    G = np.concatenate([Bo, Eo], axis=1)  # the state's inputs [u, d]
    N = ud.shape[0]
    key = np.asarray(theta, dtype=float).tobytes()
    if memo is not None and key in memo:
        modes, X = memo[key]
    else:
        modes = _modes(Ao)
        with np.errstate(all="ignore"):
            X = _state(Ao, G, ud, modes)
        if memo is not None:
            memo.clear()
            memo[key] = (modes, X)
    I = np.eye(n)

    def responses(out: FloatArray, into: FloatArray, sig: FloatArray) -> FloatArray:
        return _recursion(Ao, out, into, sig) if modes is None else _modal(modes, out, into, sig)

    with np.errstate(all="ignore"):
        yh = X @ Co.T
        if not (np.all(np.isfinite(yh)) and np.all(np.isfinite(X))):
            return None
        if not jacobian:
            return yh, None
        resp = responses(Co, I, np.concatenate([X, ud], axis=1))  # (N, p, n, n + m + l)
    q = p * n + n * (m + l)
    J = np.zeros((N, p, q))
    for row, r in enumerate(anc.free):
        J[:, :, row * n:(row + 1) * n] = resp[:, :, r, :n]
    for r in range(n):
        J[:, :, p * n + r * m: p * n + (r + 1) * m] = resp[:, :, r, n:n + m]
        if l:
            base = p * n + n * m
            J[:, :, base + r * l: base + (r + 1) * l] = resp[:, :, r, n + m:]
    if not np.all(np.isfinite(J)):
        return None
    return yh, J


def loop_growth(Ao: FloatArray, N: int) -> float:
    """``max(1, max |eig A_o|)^N``: how much the open-loop simulation of (I20) amplifies round-off."""
    return _growth_of(Ao, N)


def _growth_of(Ao: FloatArray, N: int) -> float:
    rho = float(np.max(np.abs(np.linalg.eigvals(Ao)), initial=0.0))
    return float(np.exp(min(N * np.log(max(rho, 1.0)), 700.0)))


_Whitening = Callable[[FloatArray], FloatArray]


def _whitened(V: FloatArray, y: FloatArray, keep: FloatArray, free: FloatArray
              ) -> tuple[FloatArray, _Whitening, _Whitening, float]:
    """The whitening ``Lw`` (``Lw V Lw' = I``) of the measured samples ``keep`` of ``y`` ``(N, p)``, and
    what Gauss-Newton (:func:`_fit`) takes of it: the whitened residual of a simulated ``yh``, the
    whitened Jacobian of the ``free`` coefficients of ``J`` ``(N, p, q)``, and the mean square of the
    whitened data (the residual's floor). Shared by (I20) and (I21)."""
    Lw = np.linalg.inv(np.linalg.cholesky(np.asarray(V, dtype=float)))
    yk = y[keep]
    Nk, p, qf = yk.shape[0], y.shape[1], int(np.count_nonzero(free))

    def residual(yh: FloatArray) -> FloatArray:
        return ((yk - yh[keep]) @ Lw.T).ravel()

    def jac(J: FloatArray) -> FloatArray:
        return np.einsum("ab,nbq->naq", Lw, J[keep][:, :, free]).reshape(Nk * p, qf)

    return Lw, residual, jac, float(np.mean(((yk @ Lw.T).ravel()) ** 2))


def oe_estimate_channels(theta: FloatArray, anc: IndexAnchor, u: FloatArray, d: FloatArray | None,
                         y: FloatArray, V: FloatArray, *, iterations: int = 6,
                         per_parameter: int = MIN_SAMPLES_PER_PARAMETER) -> IVEstimate | None:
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
    per_parameter : int
        The samples per estimated coefficient it needs (the runtime's early estimate asks for
        :data:`~previewctl.adaptive.output_tuning.EARLY_SAMPLES_PER_PARAMETER`).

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
    if per_parameter * qf > Nk or _growth_of(anc.parts(th)[0], N) > GROWTH_LIMIT:
        return None
    _, residual, jac, floor = _whitened(V, y, keep, free)

    # whitened, the residual of a model that describes the data sums to about N p - q: Gauss-Newton goes on
    # past ``iterations`` while it is GAIN_FIT times that (the servo with a load input and its stiffness at
    # x0.6, 221 samples of a diverging loop: 2.9e7 V after 6 steps, 0.90 V after 30)
    memo: _StateMemo = {}
    return _fit(th, iterations, simulate=lambda c, with_j: _simulate_channels(c, anc, ud, with_j, memo),
                grows=lambda c: _growth_of(anc.parts(c)[0], N) > GROWTH_LIMIT, residual=residual,
                jacobian=jac, free=free, samples=Nk, floor=floor, target=GAIN_FIT * (Nk * p - qf))


# -- closed-loop output error (CLOE) of several channels: eqs (I21)-(I23) ------------------------------------


@dataclass(frozen=True, eq=False)
class LoopSegment:
    """The law and the filter in force from sample ``start`` on (the runtime's velocity form (O3)).

    Attributes
    ----------
    start : int
    Kx, Ki, Kd, Kdist
        The preview gains (``Ki``, ``Kdist`` may be ``None``).
    A, B, C, E, M, cross : ndarray
        The filter's model and gains: ``x(k|k) = x(k|k-1) + M e``, ``x(k+1|k) = A x(k|k) + B u + cross e
        + E d`` (eqs (K5)-(K6)).
    current : bool
        The law reads ``x(k|k)`` (else ``x(k|k-1)``).
    """

    start: int
    Kx: FloatArray
    Ki: FloatArray | None
    Kd: FloatArray
    Kdist: FloatArray | None
    A: FloatArray
    B: FloatArray
    C: FloatArray
    E: FloatArray
    M: FloatArray
    cross: FloatArray
    current: bool


@dataclass(frozen=True, eq=False)
class ClosedLoopEstimate(IVEstimate):
    r"""The closed-loop output-error estimate (I21)-(I23): its test is the likelihood ratio (I24).

    .. math::

        \Lambda = \frac{\mathrm{SSE}(\theta_f) - \mathrm{SSE}(\hat\theta)}{s^2}
        \approx \sum_i \lambda_i \chi^2_{1,i}, \quad
        \lambda = \operatorname{eig}\big((J'J)^{-1} J' S S' J\big), \qquad
        P(\Lambda > x) \approx P\big(\chi^2_\nu > x / c\big), \
        c = \frac{\sum \lambda_i^2}{\sum \lambda_i}, \
        \nu = \frac{(\sum \lambda_i)^2}{\sum \lambda_i^2}                                         \tag{I24}

    (the residual at the plant is ``S v``, coloured: the statistic is a weighted sum of chi-squares,
    matched in mean and variance by a scaled chi-square, Satterthwaite 1946). It is invariant to the
    parametrization, where the Wald statistic (I5) on the sandwich covariance is not: on the nominal coupled
    pendula of the tests one draw of 20 had ``chi2`` = 186-368 for 16 degrees of freedom at 640-900
    samples, while its ``Lambda`` was 83 against the mean ``sum lambda_i`` = 66 (p = 0.25).

    Attributes
    ----------
    sse : float
        ``SSE(theta_hat)``, whitened by ``V``.
    weights : ndarray
        ``lambda_i`` of (I24).
    sse_of : callable
        ``SSE(theta)`` of the same data (NaN where the loop of ``theta`` would grow past the limit).
    """

    sse: float = math.nan
    weights: FloatArray | None = None
    sse_of: Callable[[FloatArray], float] | None = None

    def chi2(self, theta_f: FloatArray, cov_f: FloatArray | None = None) -> float:
        """``Lambda`` of (I24) for the model ``theta_f`` (``cov_f`` is not used)."""
        assert self.sse_of is not None
        return max(self.sse_of(np.asarray(theta_f, dtype=float)) - self.sse, 0.0) / max(self.sigma2, 1e-300)

    def pvalue(self, theta_f: FloatArray, cov_f: FloatArray | None = None) -> float:
        """``P(chi2_nu > Lambda / c)`` of (I24); NaN when ``SSE(theta_f)`` is not computed."""
        from scipy import special

        stat = self.chi2(theta_f)
        lam = np.asarray(self.weights, dtype=float)
        if not (math.isfinite(stat) and lam.size and np.sum(lam) > 0):
            return math.nan
        c = float(np.sum(lam**2) / np.sum(lam))
        nu = float(np.sum(lam) ** 2 / np.sum(lam**2))
        return float(special.chdtrc(nu, stat / c))


def _segment_maps(seg: LoopSegment, Ao: FloatArray, Bo: FloatArray, Co: FloatArray, missing: FloatArray
                  ) -> tuple[FloatArray, FloatArray, FloatArray, FloatArray, FloatArray]:
    """One sample of the model-theta loop (I21) as matrices: ``(F, Gv, Cu, Du, Bx)``.

    State ``X = [x_m; x(k|k-1); u(k-1); x_l(k-1)]`` (model, filter, the law's memory). With the measured
    ``y = C_o x_m + v`` (``missing``: the channels not measured, ``e = 0`` there as in the runtime):
    ``X(k+1) = F X + Gv v + Bx u_ex``, ``u = Cu X + Du v + u_ex``, ``u_ex`` the exogenous part of the law
    (``Kd`` and ``Kdist`` on the windows' increments, ``-Ki r(k)``).
    """
    n, m, p = Ao.shape[0], Bo.shape[1], Co.shape[0]
    W = 3 * n + m
    I = np.eye(W)
    Xm, Xp, Up, Xl = I[:n], I[n:2 * n], I[2 * n:2 * n + m], I[2 * n + m:]
    y_x, y_v = Co @ Xm, np.eye(p)
    if np.any(missing):
        e_x, e_v = np.zeros((p, W)), np.zeros((p, p))
        keep = (~missing).astype(float)[:, None]
        ylaw_x = keep * y_x + (1.0 - keep) * (seg.C @ Xp)
        ylaw_v = keep * y_v
    else:
        e_x, e_v = y_x - seg.C @ Xp, y_v
        ylaw_x, ylaw_v = y_x, y_v
    xf_x, xf_v = Xp + seg.M @ e_x, seg.M @ e_v
    xl_x, xl_v = (xf_x, xf_v) if seg.current else (Xp, np.zeros((n, p)))
    Cu = Up + seg.Kx @ (xl_x - Xl)
    Du = seg.Kx @ xl_v
    if seg.Ki is not None:
        Cu = Cu + seg.Ki @ ylaw_x
        Du = Du + seg.Ki @ ylaw_v
    F = np.vstack([Ao @ Xm + Bo @ Cu, seg.A @ xf_x + seg.B @ Cu + seg.cross @ e_x, Cu, xl_x])
    Gv = np.vstack([Bo @ Du, seg.A @ xf_v + seg.B @ Du + seg.cross @ e_v, Du, xl_v])
    Bx = np.vstack([Bo, seg.B, np.eye(m), np.zeros((n, m))])
    return F, Gv, Cu, Du, Bx


class ClosedLoopData:
    """What the closed-loop output-error estimate (I21) needs of a run: segments, windows, data.

    Parameters
    ----------
    segments : list of LoopSegment
        The laws and filters in force, by their first sample (the first at 0).
    r_windows : ndarray, (N, h + 1, p)
        The reference windows the law saw.
    d_windows : ndarray, (N, h + 1, l) or None
        The known disturbance windows.
    y : ndarray, (N, p)
        The measured outputs (NaN: not measured).
    x0_hat : ndarray, (n,)
        The filter's prior ``x(0|-1)``.
    """

    def __init__(self, segments: list[LoopSegment], r_windows: FloatArray, d_windows: FloatArray | None,
                 y: FloatArray, x0_hat: FloatArray) -> None:
        self.segments = segments
        self.r = np.asarray(r_windows, dtype=float)
        self.dw = None if d_windows is None else np.asarray(d_windows, dtype=float)
        self.y = np.asarray(y, dtype=float)
        self.x0 = np.asarray(x0_hat, dtype=float)
        N = self.y.shape[0]
        self.missing = np.isnan(self.y)
        self.keys = [row.tobytes() for row in self.missing]  # the missing-channel pattern of each sample
        # u_ex(k) = sum_i Kd[i] (r(k+i) - r(k+i-1)) - Ki r(k) + sum_i Kdist[i] (d(k+i) - d(k+i-1)), with the
        # windows before sample 0 taken as zero (the runtime's first, positional step)
        dr = np.diff(self.r, axis=0, prepend=np.zeros((1, *self.r.shape[1:])))
        ddw = None if self.dw is None else np.diff(self.dw, axis=0, prepend=np.zeros((1, *self.dw.shape[1:])))
        self.seg_of = np.zeros(N, dtype=int)
        for i, seg in enumerate(segments):
            self.seg_of[seg.start:] = i
        m = segments[0].Kx.shape[0]
        self.u_ex = np.zeros((N, m))
        for i, seg in enumerate(segments):
            sl = self.seg_of == i
            u = np.einsum("imp,kip->km", seg.Kd, dr[sl])
            if seg.Ki is not None:
                u = u - self.r[sl, 0, :] @ seg.Ki.T
            if seg.Kdist is not None and ddw is not None:
                u = u + np.einsum("iml,kil->km", seg.Kdist, ddw[sl])
            self.u_ex[sl] = u
        self.d0 = None if self.dw is None else self.dw[:, 0, :]

    def maps(self, Ao: FloatArray, Bo: FloatArray, Co: FloatArray
             ) -> list[dict[bytes, tuple[FloatArray, ...]]]:
        """Per segment, the matrices of :func:`_segment_maps` for each missing-channel pattern that occurs."""
        out: list[dict[bytes, tuple[FloatArray, ...]]] = []
        for i, seg in enumerate(self.segments):
            table: dict[bytes, tuple[FloatArray, ...]] = {}
            for mask in {self.keys[k] for k in np.flatnonzero(self.seg_of == i)}:
                pattern = np.frombuffer(mask, dtype=bool)
                table[mask] = _segment_maps(seg, Ao, Bo, Co, pattern)
            out.append(table)
        return out


def _loop_growth(data: ClosedLoopData, Ao: FloatArray, Bo: FloatArray, Co: FloatArray) -> float:
    """``prod_segments max(1, rho(F))^length``: how much the model-theta loop may amplify round-off."""
    total = 0.0
    for i, table in enumerate(data.maps(Ao, Bo, Co)):
        length = int(np.count_nonzero(data.seg_of == i))
        if table and length:
            F = next(iter(table.values()))[0]
            total += length * math.log(max(float(np.max(np.abs(np.linalg.eigvals(F)))), 1.0))
    return float(np.exp(min(total, 700.0)))


def _simulate_loop(theta: FloatArray, anc: IndexAnchor, data: ClosedLoopData, jacobian: bool
                   ) -> tuple[FloatArray, FloatArray | None] | None:
    """``y_hat`` (N, p) of the model-theta loop (I21) and, if asked, ``d y_hat / d theta`` (N, p, q).

    The sensitivities (I22) run through the same loop: ``dX(k+1) = F dX(k) + e_m (dA_o x_m + dB_o u + dE_o
    d)`` (the filter and the law do not depend on ``theta``).
    """
    n, m, p, l = anc.sizes
    Ao, Bo, Co, Eo = anc.parts(theta)
    maps = data.maps(Ao, Bo, Co)
    N = data.y.shape[0]
    q = p * n + n * (m + l)
    cols = 1 + (q if jacobian else 0)
    W = 3 * n + m
    X = np.zeros((W, cols))
    X[n:2 * n, 0] = data.x0
    Y = np.zeros((N, p, cols))
    # the scatter of d(A_o x + B_o u + E_o d) / d theta: A_o's free rows, B_o, E_o row by row (column 0 is
    # the value)
    a_rows, a_cols = np.asarray(anc.free)[:, None], 1 + np.arange(p * n).reshape(p, n)
    b_rows, b_cols = np.arange(n)[:, None], 1 + p * n + np.arange(n * m).reshape(n, m)
    e_cols = 1 + p * n + n * m + np.arange(n * l).reshape(n, l)
    segs, seg_of, keys, u_ex = data.segments, data.seg_of, data.keys, data.u_ex
    with np.errstate(all="ignore"):
        for k in range(N):
            F, _, Cu, _, Bx = maps[seg_of[k]][keys[k]]
            xm = X[:n, 0].copy()
            Y[k] = Co @ X[:n]
            u = Cu @ X[:, 0] + u_ex[k]
            X = F @ X
            X[:, 0] += Bx @ u_ex[k]
            if l and data.d0 is not None:
                d = data.d0[k]
                X[:n, 0] += Eo @ d
                X[n:2 * n, 0] += segs[seg_of[k]].E @ d
            if jacobian:
                X[a_rows, a_cols] += xm[None, :]
                X[b_rows, b_cols] += u[None, :]
                if l and data.d0 is not None:
                    X[b_rows, e_cols] += data.d0[k][None, :]
    if not np.all(np.isfinite(Y)):
        return None
    return Y[:, :, 0], (Y[:, :, 1:] if jacobian else None)


def _noise_root(theta: FloatArray, anc: IndexAnchor, data: ClosedLoopData, G: FloatArray,
                Lw: FloatArray) -> tuple[FloatArray, float]:
    """``Z = S_w' G`` and ``E |S_w xi|^2`` (I23): the loop's response to the measurement noise.

    ``S`` maps the noise ``v`` to the residual at the plant, ``eps = v + C_o dx_m``, ``dX(k+1) = F dX +
    Gv v``; whitened, ``S_w = Lw S Lw^-1``. ``G`` (N, p, q): the whitened Jacobian (zero on samples not
    measured). ``Z`` by the adjoint recursion ``mu(k) = F' mu(k+1) + H' Lw' G(k)``, ``(S' g)(k) = g(k) +
    Gv' mu(k+1)``; the expected energy by ``P(k+1) = F P F' + Gv V Gv'``.
    """
    n, m, p, _ = anc.sizes
    Ao, Bo, Co, _ = anc.parts(theta)
    maps = data.maps(Ao, Bo, Co)
    N = data.y.shape[0]
    q = G.shape[2]
    W = 3 * n + m
    Lc = np.linalg.inv(Lw)  # v = Lc xi
    V = Lc @ Lc.T
    Z = np.zeros((N, p, q))
    mu = np.zeros((W, q))
    for k in range(N - 1, -1, -1):
        F, Gv, *_ = maps[data.seg_of[k]][data.keys[k]]
        g = Lw.T @ G[k]  # (p, q): S' acts on the unwhitened residual's weights
        Z[k] = Lc.T @ (g + Gv.T @ mu)
        mu = F.T @ mu
        mu[:n] += Co.T @ g
    P = np.zeros((W, W))
    energy = 0.0
    keep = ~np.any(data.missing, axis=1)
    LH = Lw @ Co
    for k in range(N):
        F, Gv, *_ = maps[data.seg_of[k]][data.keys[k]]
        if keep[k]:
            energy += p + float(np.sum((LH @ P[:n, :n]) * LH))
        P = F @ P @ F.T + Gv @ V @ Gv.T
    return Z.reshape(N * p, q), energy


def cloe_estimate_channels(theta: FloatArray, anc: IndexAnchor, data: ClosedLoopData, V: FloatArray, *,
                           iterations: int = 6, per_parameter: int = CLOE_SAMPLES_PER_PARAMETER
                           ) -> IVEstimate | None:
    r"""The closed-loop output-error estimate (I21)-(I23) of a model with several channels.

    .. math::

        \hat y(k, \theta) = C_o x_m(k), \quad
        X(k+1) = F_k(\theta) X(k) + B_k u_{ex}(k) + E_k(\theta) d(k), \qquad
        \min_\theta \sum_k e(k)' V^{-1} e(k), \ e = y - \hat y(\theta)                          \tag{I21}

    the model ``theta`` (the coordinates (I16)) in closed loop with the filters and laws in force over the
    data (``data.segments``, the runtime's velocity form (O3)), driven by the reference windows and the
    known disturbance only (Landau's CLOE; Ljung 1999, chapter 13). Its regressors are functions of the
    reference, so the estimate is consistent in closed loop whatever the noise, and the simulation is
    bounded wherever the law in force stabilizes the model (an unstable plant the controller holds, where
    the open-loop simulation of (I20) grows as ``rho^N``). Gauss-Newton on the sensitivities (I22) through
    the same loop. At the plant the residual is the loop's response to the noise, ``e = S v`` (coloured),
    so the covariance is the sandwich

    .. math::

        \operatorname{Cov}\hat\theta = s^2 (J'J)^{-1} J' S S' J (J'J)^{-1}, \qquad
        s^2 = \frac{|e|^2}{E|S \xi|^2 - \operatorname{tr}((J'J)^{-1} J' S S' J)}              \tag{I23}

    (whitened by ``V``; ``xi`` white of unit variance; the denominator is the expected residual energy at
    the fit, which absorbs the part of the coloured noise its sensitivities span), and the Wald test (I5)
    uses its root; the runtime's test is the likelihood ratio (I24) of :class:`ClosedLoopEstimate`.

    Returns
    -------
    ClosedLoopEstimate or None
        ``None`` before ``per_parameter`` measured samples per coefficient
        (:data:`CLOE_SAMPLES_PER_PARAMETER`), when the model's loop would amplify round-off past
        :data:`GROWTH_LIMIT`, or when the Jacobian is singular.
    """
    p = anc.sizes[2]
    th = np.asarray(theta, dtype=float).copy()
    y = data.y
    N = y.shape[0]
    keep = ~np.any(data.missing, axis=1)
    Nk = int(keep.sum())
    q = th.size
    if per_parameter * q > Nk:
        return None

    def grows(c: FloatArray) -> bool:
        Ao, Bo, Co, _ = anc.parts(c)
        return _loop_growth(data, Ao, Bo, Co) > GROWTH_LIMIT

    if grows(th):
        return None
    free = np.ones(q, dtype=bool)
    Lw, residual, jac, floor = _whitened(V, y, keep, free)
    est = _fit(th, iterations, simulate=lambda c, with_j: _simulate_loop(c, anc, data, with_j),
               grows=grows, residual=residual, jacobian=jac, free=free, samples=Nk, floor=floor,
               tolerance=CLOE_TOLERANCE)
    if est is None:
        return None
    sim = _simulate_loop(est.theta, anc, data, True)
    if sim is None or sim[1] is None:
        return None
    res = residual(sim[0])
    G = np.zeros((N, p, q))
    G[keep] = np.einsum("ab,nbq->naq", Lw, sim[1][keep])
    Z, energy = _noise_root(est.theta, anc, data, G, Lw)
    Jw = G[keep].reshape(Nk * p, q)
    scale = np.sqrt(np.sum(Jw * Jw, axis=0))
    if not np.all(scale > 0):
        return None
    A = (Jw / scale).T @ (Jw / scale)  # (D^-1 J'J D^-1)
    Zs = Z / scale
    _, sz, Vzt = np.linalg.svd(Zs, full_matrices=False)
    if not sz[-1] > 1e-12 * sz[0]:
        return None
    Ai = np.linalg.inv(A)
    # E |e(theta_hat)|^2 = tr((I - P_J) S S') = E |S xi|^2 - tr((J'J)^-1 J' S S' J): the fit absorbs the
    # part of the coloured noise its sensitivities span (far more than q when S shares the loop's modes)
    absorbed = float(np.trace(Ai @ (Zs.T @ Zs)))
    s2 = float(res @ res) / max(energy - absorbed, 1.0)
    s2_cov = max(s2, 1e-20 * floor)
    # Cov = s2 A^-1 (Z'Z) A^-1 (scaled); Cov^-1 = A (Z'Z)^-1 A / s2 = root' root, root = S^-1 V' A / s
    cs = s2_cov * Ai @ (Zs.T @ Zs) @ Ai
    cov = cs / np.outer(scale, scale)
    root = ((Vzt / sz[:, None]) @ A) * scale[None, :] / math.sqrt(s2_cov)
    # the weights of the likelihood-ratio statistic under the model: the eigenvalues of (J'J)^-1 J'S S'J
    weights = np.clip(np.linalg.eigvals(Ai @ (Zs.T @ Zs)).real, 0.0, None)

    def sse_of(c: FloatArray) -> float:
        if grows(c):
            return math.nan
        sim_c = _simulate_loop(c, anc, data, False)
        if sim_c is None:
            return math.nan
        r_c = residual(sim_c[0])
        return float(r_c @ r_c)

    return ClosedLoopEstimate(theta=est.theta, cov=0.5 * (cov + cov.T), sigma2=s2, samples=float(Nk),
                              root=root, sse=float(res @ res), weights=weights, sse_of=sse_of)
