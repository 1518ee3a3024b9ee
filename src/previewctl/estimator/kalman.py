r"""The steady-state Kalman filter of a discrete plant: :func:`design_kalman`, :class:`KalmanEstimator`.

The model, the equations and MATLAB's names
-------------------------------------------
The plant of eq (1) of the paper with process and measurement noise:

.. math::

    x(k+1) = A x(k) + B u(k) + E d(k) + G w(k), \qquad
    y(k) = C x(k) + D u(k) + v(k),                                          \tag{K1}

with zero-mean white ``w`` (q) and ``v`` (p), ``E[w w'] = W``,
``E[v v'] = V``, ``E[w v'] = S`` (``G = I``, ``S = 0`` by default). The
steady-state filter (Anderson & Moore 1979, ch. 4 and 5.5; the cross term as
in their eq (5.5.9)) is built on the stabilizing solution ``P`` of the
filtering Riccati equation

.. math::

    P = A P A^T + G W G^T - (A P C^T + G S)(C P C^T + V)^{-1}(C P A^T + S^T G^T),  \tag{K2}

the steady-state covariance of the one-step prediction error
``x(k) - x(k|k-1)``. Its gains are MATLAB ``kalman``'s

.. math::

    L = (A P C^T + G S)(C P C^T + V)^{-1}, \qquad
    M = P C^T (C P C^T + V)^{-1},                                            \tag{K3}

and the covariance of the filtered error ``x(k) - x(k|k)`` is

.. math::

    Z = P - M C P = (I - M C) P (I - M C)^T + M V M^T.                      \tag{K4}

The estimator, with the innovation ``e(k) = y(k) - C x(k|k-1) - D u(k)``
(covariance ``C P C' + V``):

.. math::

    x(k|k) = x(k|k-1) + M e(k),                                              \tag{K5}

.. math::

    x(k+1|k) = A x(k|k-1) + B u(k) + E d(k) + L e(k)
             = A x(k|k) + B u(k) + E d(k) + G S (C P C^T + V)^{-1} e(k),    \tag{K6}

so ``L = A M`` without a cross term. ``form="current"`` uses ``x(k|k)`` (MATLAB's
default ``'current'`` type, its ``kest`` outputs ``x[n|n]``), ``form="predictor"``
``x(k|k-1)`` (MATLAB's ``'delayed'`` type, and python-control's ``dlqe``). The
estimator's error has the poles ``eig(A - L C)`` in both forms.

MATLAB ``kalman(sys, Qn, Rn, Nn)`` on ``sys = ss(A, [B G], C, [D 0], Ts)``
returns the same ``L``, ``P``, ``M`` (``Mx`` since R2021a) and ``Z`` with
``Qn = W``, ``Rn = V``, ``Nn = S``; its ``H`` (noise feedthrough to ``y``) is
zero here. The known disturbance ``d`` of eq (1) enters (K6) as a known input.

References
----------
B. D. O. Anderson and J. B. Moore, *Optimal Filtering*, Prentice-Hall, 1979.
S. W. Chan, G. C. Goodwin and K. S. Sin, "Convergence properties of the Riccati
difference equation in optimal filtering of nonstabilizable systems", IEEE TAC 29(2), 1984.
MathWorks, ``kalman`` reference page (Control System Toolbox), the discrete-time estimator.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np

from .._docs import accepts_models
from .._limits import REDUCE_ADVICE, check_order
from .._validation import FloatArray, readonly
from ..design.riccati import RESIDUAL_TOL, solve_dare, warm_dare
from ..errors import EstimatorDesignError
from ..interop import as_system
from ..options import EstimatorForm, check_option
from ..system import DiscreteSystem
from ._checks import noise_model, require_detectable, require_noise_on_circle

__all__ = ["POLISH_TOL", "KalmanEstimator", "design_kalman"]

#: the QZ solution of (K2) is refined by Newton steps when its relative residual is above this (round-off
#: of a well-conditioned equation); below it a step changes P by about as much, far under the tests' 1e-10
POLISH_TOL = 1e-13


@dataclass(frozen=True, eq=False, repr=False)
class KalmanEstimator:
    r"""A steady-state Kalman filter, the result of :func:`design_kalman` (MATLAB ``kalman``'s names).

    Attributes
    ----------
    L : ndarray, (n, p)
        The predictor gain of eq (K3), ``x(k+1|k) = A x(k|k-1) + B u(k) + L e(k)``.
    M : ndarray, (n, p)
        The innovation gain of eq (K3), ``x(k|k) = x(k|k-1) + M e(k)``
        (MATLAB's ``M``, ``Mx`` since R2021a).
    P : ndarray, (n, n)
        The stabilizing solution of eq (K2): the steady-state covariance of
        ``x(k) - x(k|k-1)``.
    Z : ndarray, (n, n)
        Eq (K4): the steady-state covariance of ``x(k) - x(k|k)``.
    poles : ndarray, (n,)
        The estimator's poles, ``eig(A - L C)`` (the error dynamics in both forms).
    innovation_covariance : ndarray, (p, p)
        ``C P C' + V``, the covariance of the innovation ``e(k)``.
    form : {"current", "predictor"}
        The estimate the controller uses: ``x(k|k)`` or ``x(k|k-1)``.
    W, V, S, G : ndarray
        The noise model of eq (K1) (``S`` zero and ``G = I`` when not given).
    system : DiscreteSystem
        The design model.
    residual : float
        Relative residual of eq (K2) at ``P`` (at most ``design.riccati.RESIDUAL_TOL``).
    """

    L: FloatArray
    M: FloatArray
    P: FloatArray
    Z: FloatArray
    poles: FloatArray
    innovation_covariance: FloatArray
    form: str
    W: FloatArray
    V: FloatArray
    S: FloatArray
    G: FloatArray
    system: DiscreteSystem
    residual: float

    def __repr__(self) -> str:
        radius = float(np.abs(self.poles).max()) if self.poles.size else 0.0
        return (f"KalmanEstimator(form={self.form!r}, n={self.n}, p={self.p}, "
                f"pole radius={radius:.4g})")

    @property
    def n(self) -> int:
        """Number of estimated states."""
        return int(self.P.shape[0])

    @property
    def m(self) -> int:
        """Number of control inputs of the design model."""
        return self.system.m

    @property
    def p(self) -> int:
        """Number of measured outputs."""
        return int(self.V.shape[0])

    @property
    def cross_gain(self) -> FloatArray:
        """``L - A M = G S (C P C' + V)^{-1}`` of eq (K6): zero without a cross-covariance."""
        return np.asarray(self.L - self.system.A @ self.M)

    def to_control(self) -> Any:
        r"""The estimator as a discrete python-control ``StateSpace`` from ``[u; y]`` to the estimate.

        Its state is ``x(k|k-1)``, updated by eq (K6):
        ``x(k+1|k) = (A - L C) x(k|k-1) + (B - L D) u(k) + L y(k) (+ E d(k))``.
        Its output is the estimate of the form: ``x(k|k) = (I - M C) x(k|k-1)
        - M D u(k) + M y(k)`` (eq (K5), ``"current"``), or ``x(k|k-1)``
        (``"predictor"``). The inputs are ``u``, then ``y``, then ``d`` when the
        model has a disturbance input ``E``; the outputs are named after the
        states with ``_hat`` (``xhat[i]`` for unnamed states). MATLAB's
        ``kest`` also outputs ``y_hat`` first; here ``C`` of the output is the
        user's to apply.

        Returns
        -------
        control.StateSpace

        Examples
        --------
        >>> import numpy as np
        >>> import previewctl as pc
        >>> servo = pc.models.servomechanism()
        >>> est = pc.design_kalman(servo, W=1e-4, V=1e-4)
        >>> kest = est.to_control()
        >>> kest.input_labels, kest.output_labels[:2]
        (['u', 'theta_L'], ['theta_M_hat', 'theta_L_hat'])
        >>> bool(np.allclose(np.sort_complex(kest.poles()), np.sort_complex(est.poles)))
        True
        """
        import control

        sysm, n, m, p, l = self.system, self.n, self.m, self.p, self.system.l
        L, M, A, B, C, D = self.L, self.M, sysm.A, sysm.B, sysm.C, sysm.D
        b = np.hstack([B - L @ D, L, sysm.E])
        if self.form == "current":
            c = np.eye(n) - M @ C
            d = np.hstack([-M @ D, M, np.zeros((n, l))])
        else:
            c = np.eye(n)
            d = np.zeros((n, m + p + l))
        hat = ([f"{s}_hat" for s in sysm.state_labels] if sysm.state_names is not None
               else [f"xhat[{i}]" for i in range(n)])
        return control.ss(A - L @ C, b, c, d, sysm.dt,
                          inputs=sysm.input_labels + sysm.output_labels + sysm.disturbance_labels,
                          outputs=hat)


@accepts_models
def design_kalman(
    system: Any,
    *,
    W: Any,
    V: Any,
    S: Any = None,
    G: Any = None,
    form: EstimatorForm = "current",
) -> KalmanEstimator:
    r"""Design the steady-state Kalman filter of a discrete plant (MATLAB ``kalman``, eqs (K1)-(K6)).

    The model is eq (K1) of :mod:`previewctl.estimator.kalman`:
    ``x(k+1) = A x + B u + E d + G w``, ``y = C x + D u + v`` with
    ``E[w w'] = W``, ``E[v v'] = V``, ``E[w v'] = S``. The gains come from the
    stabilizing solution ``P`` of the filtering Riccati equation

    .. math::

        P = A P A^T + G W G^T - (A P C^T + G S)(C P C^T + V)^{-1}(C P A^T + S^T G^T),  \tag{K2}

    .. math::

        L = (A P C^T + G S)(C P C^T + V)^{-1}, \quad M = P C^T (C P C^T + V)^{-1},
        \quad Z = P - M C P,                                                         \tag{K3-K4}

    solved as the dual control equation (``scipy.linalg.solve_discrete_are``
    on ``(A', C', G W G', V)`` with the cross term ``s = G S``,
    :func:`previewctl.design.riccati.solve_dare`), refined by Newton steps
    when its residual is above round-off (``POLISH_TOL``), and checked
    (residual, ``|eig(A - L C)| < 1``).

    Parameters
    ----------
    system : DiscreteSystem or discrete-time LTI model
        The design model, eq (K1):
        {accepted models}
    W : float or array_like
        Process-noise covariance: ``(n, n)`` on the state, or ``(q, q)`` with
        ``G``; a scalar means ``W I``, a 1-D array a diagonal. Symmetric
        positive semi-definite.
    V : float or array_like, (p, p)
        Measurement-noise covariance (scalar and diagonal as for ``W``).
        Symmetric positive definite.
    S : array_like, (n, p) or (q, p), optional
        Cross-covariance ``E[w v']`` (MATLAB's ``N``); ``[[W, S], [S', V]]``
        must be positive semi-definite. Zero when omitted.
    G : array_like, (n, q), optional
        How the process noise enters the state (``G w``); the identity when
        omitted.
    form : {"current", "predictor"}
        The estimate a controller uses: ``x(k|k)`` after the measurement of
        sample ``k`` (MATLAB's ``'current'``, the default there too), or the
        one-step prediction ``x(k|k-1)`` (MATLAB's ``'delayed'``). The gains
        are the same; the form decides :meth:`KalmanEstimator.to_control`'s
        output and :attr:`KalmanFilterRuntime.estimate
        <previewctl.estimator.KalmanFilterRuntime.estimate>`.

    Returns
    -------
    KalmanEstimator
        ``L``, ``M``, ``P``, ``Z``, ``poles``, with MATLAB ``kalman``'s meanings.

    Raises
    ------
    ShapeError
        A covariance of the wrong shape, not symmetric, not positive
        (semi-)definite, with NaN entries, or a joint covariance
        ``[[W, S], [S', V]]`` that is not positive semi-definite.
    EstimatorDesignError
        ``(C, A)`` is not detectable; a mode on the unit circle gets no
        process noise (no stabilizing solution); or the Riccati solution
        fails its checks. The message says what to try.

    Notes
    -----
    python-control's ``dlqe(A, G, C, W, V)`` returns the same ``L`` (its
    estimator is the predictor form ``x_e[n+1] = A x_e[n] + B u[n] + L (y[n] -
    C x_e[n] - D u[n])``), ``P`` and poles; it has no cross-covariance, no
    ``M`` and no ``Z``. MATLAB's obsolete ``dlqe`` returns the filter gain
    ``M`` instead (``L = A M`` without a cross term). Tested against both
    conventions, a hand-written dual DARE and the Riccati recursion iterated
    to convergence (``tests/test_kalman.py``).

    Examples
    --------
    The servo of the paper measures the load angle only; its estimator from
    that output:

    >>> import numpy as np
    >>> import previewctl as pc
    >>> servo = pc.models.servomechanism()
    >>> est = pc.design_kalman(servo, W=1e-4, V=1e-4)
    >>> est.L.shape, est.M.shape, est.form
    ((4, 1), (4, 1), 'current')
    >>> bool(np.abs(est.poles).max() < 1)
    True
    >>> bool(np.allclose(est.L, servo.A @ est.M))    # no cross term: L = A M
    True

    A scalar random walk observed in noise, ``x+ = x + w``, ``y = x + v``:
    ``P = (W + sqrt(W^2 + 4 W V)) / 2`` (the positive root of ``P^2 = W (P + V)``)

    >>> est = pc.design_kalman(pc.DiscreteSystem([[1.0]], [[1.0]], [[1.0]], dt=1.0), W=1.0, V=2.0)
    >>> round(float(est.P[0, 0]), 12), round(float(1 + np.sqrt(1 + 8)) / 2, 12)
    (2.0, 2.0)
    """
    sysm = as_system(system)
    form = check_option("form", form, EstimatorForm)  # type: ignore[assignment]
    # the detectability and noise checks cost n^3 as the solve does: the guard comes first
    check_order(f"design_kalman: the filtering Riccati equation (K2) of {sysm.n} states", sysm.n,
                advice=REDUCE_ADVICE)
    noise = noise_model(sysm, W=W, V=V, S=S, G=G)
    A, C = sysm.A, sysm.C
    require_detectable(A, C, system=sysm)
    require_noise_on_circle(noise, sysm)
    # (K2) is the control DARE of the dual (A', C', G W G', V, G S): X = P, K = -L'. The QZ solution
    # is refined by Newton steps only when its residual is above round-off (POLISH_TOL); the steps from it
    # are warm_dare's, accepted at round-off with a stable A - L C (the stabilizing solution is unique)
    dual = (A.T, C.T, noise.GWG, noise.V, noise.GS)
    sol = solve_dare(*dual, newton_steps=0)
    if sol is not None and not sol.residual <= POLISH_TOL:
        sol = warm_dare(*dual, sol.X if np.all(np.isfinite(sol.X)) else None)
    if sol is None or not np.isfinite(sol.residual) or sol.residual > RESIDUAL_TOL or not sol.radius < 1.0:
        detail = ("scipy could not solve it" if sol is None else
                  f"relative residual {sol.residual:.2g}, spectral radius of A - L C {sol.radius:.6g}")
        raise EstimatorDesignError(
            f"the filtering Riccati equation (K2) has no stabilizing solution that passes its checks "
            f"({detail}); the model may be nearly undetectable or have lightly excited modes near the "
            "unit circle: give those modes more process noise (W), or scale the model's states")
    P = 0.5 * (sol.X + sol.X.T)
    L = -sol.K.T
    Vt = C @ P @ C.T + noise.V
    Vt = 0.5 * (Vt + Vt.T)
    # M = P C' (C P C' + V)^-1   (K3)
    M = np.linalg.solve(Vt, C @ P).T
    # Z = (I - M C) P (I - M C)' + M V M'   (K4, Joseph's form: symmetric and PSD in floating point)
    F = np.eye(sysm.n) - M @ C
    Z = F @ P @ F.T + M @ noise.V @ M.T
    Z = 0.5 * (Z + Z.T)
    poles = np.linalg.eigvals(A - L @ C)
    return KalmanEstimator(
        L=readonly(L), M=readonly(M), P=readonly(P), Z=readonly(Z), poles=readonly(poles, dtype=None),
        innovation_covariance=readonly(Vt), form=form, W=readonly(noise.W), V=readonly(noise.V),
        S=readonly(noise.S), G=readonly(noise.G), system=sysm, residual=float(sol.residual),
    )
