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
D. R. Vaughan, "A nonrecursive algebraic solution for the discrete Riccati equation", IEEE TAC 15(5), 1970.
T. Pappas, A. J. Laub and N. R. Sandell, "On the numerical solution of the discrete-time algebraic Riccati
equation", IEEE TAC 25(4), 1980.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any, NamedTuple

import numpy as np
from scipy.linalg import lapack

from .._docs import accepts_models
from .._limits import REDUCE_ADVICE, check_order
from .._validation import FloatArray, readonly
from ..design.riccati import RESIDUAL_TOL, solve_dare, warm_dare
from ..errors import EstimatorDesignError
from ..interop import as_system
from ..options import EstimatorForm, check_option
from ..system import DiscreteSystem
from ._checks import NoiseModel, noise_model, require_detectable, require_noise_on_circle

__all__ = ["POLISH_TOL", "KalmanEstimator", "design_kalman"]

#: a solution of (K2) (from the pencil's eigenvectors, or its QZ) is taken as it is when its relative
#: residual is at most this (round-off of a well-conditioned equation), else refined by Newton steps or
#: replaced by the QZ solve; below it a step changes P by about as much, far under the tests' 1e-10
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

    solved from the stable generalized eigenvectors of its symplectic pencil
    (Vaughan 1970; Pappas, Laub & Sandell 1980), accepted when its relative
    residual is at round-off (``POLISH_TOL``) with a stable ``A - L C``;
    otherwise as the dual control equation (``scipy.linalg.solve_discrete_are``'s
    ordered QZ on ``(A', C', G W G', V)`` with the cross term ``s = G S``,
    :func:`previewctl.design.riccati.solve_dare`) or by Newton steps
    (:func:`~previewctl.design.riccati.warm_dare`). Checked in every case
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
    # (K2) from the stable generalized eigenvectors of its symplectic pencil, accepted at round-off with a
    # stable A - L C (the stabilizing solution is unique); otherwise the control design's route: the dual
    # control DARE (A', C', G W G', V, G S), X = P, K = -L', by ordered QZ, refined by Newton steps only
    # above round-off (POLISH_TOL), the steps warm_dare's
    sol = _certified(A, C, noise, _subspace_dare(A, C, noise))
    if sol is None or not sol.residual <= POLISH_TOL or not sol.radius < 1.0:
        dual = (A.T, C.T, noise.GWG, noise.V, noise.GS)
        if sol is not None and sol.radius < 1.0:  # Newton steps from it, else the QZ solve with its steps
            qz = warm_dare(*dual, sol.P)
        else:
            qz = solve_dare(*dual, newton_steps=0)
            if qz is not None and not qz.residual <= POLISH_TOL:
                qz = warm_dare(*dual, qz.X if np.all(np.isfinite(qz.X)) else None)
        sol = None if qz is None else _certified(A, C, noise, qz.X)
    if sol is None or not np.isfinite(sol.residual) or sol.residual > RESIDUAL_TOL or not sol.radius < 1.0:
        detail = ("scipy could not solve it" if sol is None else
                  f"relative residual {sol.residual:.2g}, spectral radius of A - L C {sol.radius:.6g}")
        raise EstimatorDesignError(
            f"the filtering Riccati equation (K2) has no stabilizing solution that passes its checks "
            f"({detail}); the model may be nearly undetectable or have lightly excited modes near the "
            "unit circle: give those modes more process noise (W), or scale the model's states")
    P, L, Vt = sol.P, sol.L, sol.Vt
    # M = P C' (C P C' + V)^-1   (K3)
    M = _solve(Vt, C @ P).T
    # Z = (I - M C) P (I - M C)' + M V M'   (K4, Joseph's form: symmetric and PSD in floating point)
    F = np.eye(sysm.n) - M @ C
    Z = F @ P @ F.T + M @ noise.V @ M.T
    Z = 0.5 * (Z + Z.T)
    poles = sol.poles
    return KalmanEstimator(
        L=readonly(L), M=readonly(M), P=readonly(P), Z=readonly(Z), poles=readonly(poles, dtype=None),
        innovation_covariance=readonly(Vt), form=form, W=readonly(noise.W), V=readonly(noise.V),
        S=readonly(noise.S), G=readonly(noise.G), system=sysm, residual=float(sol.residual),
    )


_ggev, _geev, _gesv = lapack.dggev, lapack.dgeev, lapack.dgesv


def _solve(M: FloatArray, rhs: FloatArray) -> FloatArray:
    """``M^-1 rhs`` by LAPACK ``gesv``, the routine of ``np.linalg.solve`` without its call overhead."""
    x, info = _gesv(M, rhs)[2:]
    if info != 0:
        raise np.linalg.LinAlgError("singular matrix")
    return np.asarray(x)


def _subspace_dare(A: FloatArray, C: FloatArray, noise: NoiseModel) -> FloatArray | None:
    r"""``P`` of (K2) from the stable generalized eigenvectors of its symplectic pencil, or ``None``.

    With the cross term removed (``A_s = A - G S V^-1 C``, ``W_s = W - S V^-1 S'``, eq (K2) is the same
    equation), (K2) is the control DARE of ``F = A_s'``, ``B = C'``, ``Q = G W_s G'``, ``R = V``, whose
    pencil ``[[F, 0], [-Q, I]] - z [[I, C' V^-1 C], [0, F']]`` has ``n`` eigenvalues inside the unit circle
    (the estimator's poles) and ``n`` outside, and ``P = U_2 U_1^-1`` for a basis ``[U_1; U_2]`` of the
    stable ones' eigenvectors (Vaughan 1970; Pappas, Laub & Sandell 1980, who avoid ``A^-1`` with the
    pencil). One LAPACK call (``dggev``) where the ordered QZ of
    :func:`~previewctl.design.riccati.pencil_dare` takes a dozen; the eigenvectors of a complex pair
    are stored as its real and imaginary parts, which span the same real subspace. Eigenvectors lose
    accuracy where eigenvalues cluster: the caller accepts the result only at round-off
    (:func:`_certified`), and solves by QZ otherwise.
    """
    n = A.shape[0]
    if n == 0:
        return np.zeros((0, 0))
    try:
        Gc = C.T @ _solve(noise.V, C)
    except np.linalg.LinAlgError:  # pragma: no cover - V is checked positive definite
        return None
    Q = noise.GWG if noise.A_s is A else noise.G @ noise.W_s @ noise.G.T
    F = noise.A_s.T
    left = np.zeros((2 * n, 2 * n))
    left[:n, :n] = F
    left[n:, :n] = -Q
    left[n:, n:] = np.eye(n)
    right = np.zeros((2 * n, 2 * n))
    right[:n, :n] = np.eye(n)
    right[:n, n:] = Gc
    right[n:, n:] = noise.A_s
    ar, ai, be, _, vr, _, info = _ggev(left, right, compute_vl=0, compute_vr=1, overwrite_a=1, overwrite_b=1)
    if info != 0:
        return None
    # |alpha| < |beta|: inside the circle (an infinite eigenvalue, beta = 0, is outside)
    stable = np.hypot(ar, ai) < np.abs(be)
    if int(stable.sum()) != n:  # eigenvalues on (or rounded onto) the circle: the QZ route decides
        return None
    U = vr[:, stable]
    try:
        X = _solve(U[:n].T, U[n:].T).T
    except np.linalg.LinAlgError:
        return None
    return 0.5 * (X + X.T)


class _Solution(NamedTuple):
    P: FloatArray
    L: FloatArray
    Vt: FloatArray
    residual: float
    poles: FloatArray
    radius: float


def _certified(A: FloatArray, C: FloatArray, noise: NoiseModel, X: FloatArray | None) -> _Solution | None:
    """``X`` with its gain (K3), the residual of (K2) and the poles of ``A - L C``; ``None`` if not finite.

    The residual is :func:`~previewctl.design.riccati.riccati_residual`'s on the dual equation,
    ``||Res(P)||_F / (||G W G'||_F + ||P||_F + ||A P A'||_F)``, and the poles are those of the estimator
    (``est.poles``), so one eigenvalue computation gives both them and the stability certificate.
    """
    if X is None or not np.all(np.isfinite(X)):
        return None
    P = 0.5 * (X + X.T)
    APC = A @ P @ C.T + noise.GS
    Vt = C @ P @ C.T + noise.V
    Vt = 0.5 * (Vt + Vt.T)
    try:
        # L = (A P C' + G S)(C P C' + V)^-1   (K3)
        L = _solve(Vt, APC.T).T
    except np.linalg.LinAlgError:
        return None
    APA = A @ P @ A.T
    # Res(P) = A P A' + G W G' - L (A P C' + G S)' - P   (K2)
    res = APA + noise.GWG - L @ APC.T - P
    res = 0.5 * (res + res.T)
    scale = _fro(noise.GWG) + _fro(P) + _fro(APA)
    rel = _fro(res) / max(scale, 1e-300)
    Acl = A - L @ C
    if not np.all(np.isfinite(Acl)):
        return None
    if Acl.size:
        wr, wi, *_, info = _geev(Acl, compute_vl=0, compute_vr=0)
        if info != 0:
            return None
        # np.linalg.eigvals' convention: a real array when every eigenvalue is real
        poles = wr + 1j * wi if np.any(wi) else np.array(wr)
        radius = float(np.hypot(wr, wi).max())
    else:
        poles, radius = np.zeros(0), 0.0
    return _Solution(P=P, L=L, Vt=Vt, residual=rel, poles=poles, radius=radius)


def _fro(M: FloatArray) -> float:
    return math.sqrt(float(np.vdot(M, M)))
