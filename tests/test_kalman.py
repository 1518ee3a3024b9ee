"""design_kalman: the steady-state Kalman filter against independent computations (issue 21, item 1).

References, each named beside its test:

* a closed form: the scalar filtering DARE is a quadratic, its positive root (with and without a cross term);
* published numbers: MATLAB runs of ``dlqe``/``kalman(..., 'delayed')`` quoted to 4 decimals in a public
  MATLAB test file (course-notes exercise 12.3, an example adapted from the MATLAB documentation, and a
  MathWorks Answers example) -- they fix MATLAB's conventions: ``dlqe``'s gain is ``M``, ``kalman``'s
  ``L = A M``;
* the dual control DARE written out (scipy on ``(A', C', G W G', V)``, ``s = G S``) and, a second route, the
  DARE with the cross term removed (``A - G S V^-1 C``, ``W - S V^-1 S'``) solved by scipy
  without ``s=``, and the gains written out from (K3)-(K4);
* a third: the time-varying Riccati recursion iterated to convergence;
* python-control's ``dlqe`` (predictor form, no cross term): same ``L``, ``P`` and poles; it refuses a cross
  term (ControlNotImplemented) and has no ``M``, ``Z``.
"""

from __future__ import annotations

import control as ct
import numpy as np
import pytest
import scipy.linalg as sla
from _estimation_plants import Case, cases, cross_covariance, full, mimo, unstable
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

import previewctl as pc
from previewctl.errors import EstimatorDesignError, ShapeError
from previewctl.estimator import KalmanFilterRuntime, design_kalman

CASES = {c.name: c for c in cases()}
TOL = 1e-10


def _noise(case: Case, S: np.ndarray | None) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    sysm = case.system
    G = np.eye(sysm.n) if case.G is None else np.asarray(case.G, dtype=float).reshape(sysm.n, -1)
    W, V = full(case.W, G.shape[1]), full(case.V, sysm.p)
    return G, W, V, (np.zeros((G.shape[1], sysm.p)) if S is None else S)


def _gains(A, C, G, S, V, P):  # (K3)-(K4) written out
    Vt = C @ P @ C.T + V
    L = (A @ P @ C.T + G @ S) @ np.linalg.inv(Vt)
    M = P @ C.T @ np.linalg.inv(Vt)
    Z = P - M @ C @ P
    return L, M, Z


def _decorrelated(case: Case, S: np.ndarray | None):
    """Route 2: the equivalent DARE without a cross term, ``(A - G S V^-1 C, G (W - S V^-1 S') G')``."""
    sysm = case.system
    A, C = sysm.A, sysm.C
    G, W, V, S = _noise(case, S)
    Vi = np.linalg.inv(V)
    As = A - G @ S @ Vi @ C
    Ws = W - S @ Vi @ S.T
    P = sla.solve_discrete_are(As.T, C.T, G @ Ws @ G.T, V)
    return P, *_gains(A, C, G, S, V, P)


def _dual(case: Case, S: np.ndarray | None):
    """Route 1: the dual control DARE written out, scipy on ``(A', C', G W G', V)`` with ``s = G S``."""
    sysm = case.system
    G, W, V, S = _noise(case, S)
    P = sla.solve_discrete_are(sysm.A.T, sysm.C.T, G @ W @ G.T, V, s=G @ S)
    return P, *_gains(sysm.A, sysm.C, G, S, V, P)


def _recursion(case: Case, S: np.ndarray | None, steps: int = 200_000):
    """Route 3: P(k+1) = A P A' + G W G' - (A P C' + G S)(C P C' + V)^-1 (...)' from P(0) = 0, to convergence."""
    sysm = case.system
    A, C = sysm.A, sysm.C
    G, W, V, S = _noise(case, S)
    Q, N = G @ W @ G.T, G @ S
    P = np.zeros_like(A)
    for _ in range(steps):
        K = (A @ P @ C.T + N) @ np.linalg.inv(C @ P @ C.T + V)
        Pn = A @ P @ A.T + Q - K @ (C @ P @ C.T + V) @ K.T
        Pn = 0.5 * (Pn + Pn.T)
        if np.abs(Pn - P).max() <= 1e-14 * np.abs(Pn).max():  # the fixed point to ~1e-14 / (1 - radius^2)
            break
        P = Pn
    else:  # pragma: no cover - a test plant whose filter converges too slowly
        raise AssertionError("the Riccati recursion did not converge")
    return Pn, *_gains(A, C, G, S, V, Pn)


def _rel(a: np.ndarray, b: np.ndarray) -> float:
    return float(np.abs(a - b).max() / max(np.abs(b).max(), 1e-300))


def _design(case: Case, S=None, form="current"):
    return design_kalman(case.system, W=case.W, V=case.V, S=S, G=case.G, form=form)


@pytest.mark.parametrize("cross", [False, True], ids=["S=0", "S"])
@pytest.mark.parametrize("name", sorted(CASES))
def test_gains_equal_the_dual_dare_the_decorrelated_dare_and_the_recursion(name: str, cross: bool) -> None:
    case = CASES[name]
    S = cross_covariance(case) if cross else None
    est = _design(case, S)
    for P, L, M, Z in (_dual(case, S), _decorrelated(case, S), _recursion(case, S)):
        assert _rel(est.P, P) < TOL
        assert _rel(est.L, L) < TOL
        assert _rel(est.M, M) < TOL
        assert _rel(est.Z, Z) < TOL
    # the poles are those of A - L C, inside the unit circle
    np.testing.assert_allclose(np.sort_complex(est.poles),
                               np.sort_complex(np.linalg.eigvals(case.system.A - est.L @ case.system.C)),
                               rtol=0, atol=1e-12)
    assert np.abs(est.poles).max() < 1.0


@pytest.mark.parametrize("name", sorted(CASES))
def test_residuals_and_the_error_covariance_identity(name: str) -> None:
    # (K2) at P, and P as the stationary covariance of e+ = (A - L C) e + G w - L v for *this* L (a Lyapunov
    # identity that holds only for the optimal gain together with (K2))
    case = CASES[name]
    S = cross_covariance(case, rho=0.5, seed=3)
    est = _design(case, S)
    A, C = case.system.A, case.system.C
    G, W, V, S = _noise(case, S)
    P, L = est.P, est.L
    F = A - L @ C
    lyap = F @ P @ F.T + G @ W @ G.T + L @ V @ L.T - G @ S @ L.T - L @ S.T @ G.T
    assert _rel(lyap, P) < TOL
    assert est.residual < 1e-12
    np.testing.assert_allclose(est.L, A @ est.M + G @ S @ np.linalg.inv(C @ P @ C.T + V), rtol=0,
                               atol=TOL * np.abs(est.L).max())
    np.testing.assert_allclose(est.cross_gain, G @ S @ np.linalg.inv(C @ P @ C.T + V), atol=1e-12)
    # both covariances are symmetric positive semi-definite, and filtering never loses: Z <= P
    for X in (est.P, est.Z, est.P - est.Z):
        assert np.array_equal(X, X.T) or _rel(X, X.T) < 1e-14
        assert np.linalg.eigvalsh(X).min() >= -1e-12 * np.abs(est.P).max()


@pytest.mark.parametrize("name", sorted(CASES))
def test_python_control_dlqe_is_the_predictor_form(name: str) -> None:
    # control.dlqe(A, G, C, W, V) (python-control 0.10) returns MATLAB's L = A M (its estimator is
    # x_e[n+1] = A x_e[n] + B u + L (y - C x_e - D u)), P = P(k|k-1) and eig(A - L C); no M or Z
    case = CASES[name]
    G, W, V, _ = _noise(case, None)
    L, P, E = ct.dlqe(case.system.A, G, case.system.C, W, V)
    for form in ("current", "predictor"):  # the gains do not depend on the form
        est = _design(case, form=form)
        assert _rel(est.L, np.asarray(L)) < 1e-9
        assert _rel(est.P, np.asarray(P)) < 1e-9
        np.testing.assert_allclose(np.sort_complex(est.poles), np.sort_complex(E), atol=1e-9)
    # where it does not agree: it has no cross-covariance
    with pytest.raises(ct.ControlNotImplemented):
        ct.dlqe(case.system.A, G, case.system.C, W, V, cross_covariance(case))


def _scalar_root(a: float, c: float, W: float, V: float, s: float) -> float:
    # c^2 P^2 + (V (1 - a^2) - c^2 W + 2 a c s) P + (s^2 - W V) = 0: (K2) for n = p = q = 1, its positive root
    b = V * (1 - a * a) - c * c * W + 2 * a * c * s
    return (-b + np.sqrt(b * b - 4 * c * c * (s * s - W * V))) / (2 * c * c)


@pytest.mark.parametrize(("a", "c", "W", "V", "s", "g"), [
    (0.8, 0.5, 0.3, 1.1, 0.0, 1.0), (1.0, 1.0, 1.0, 2.0, 0.0, 1.0), (1.3, 2.0, 0.1, 0.5, 0.1, 1.0),
    (-0.6, 0.7, 2.0, 0.3, -0.4, 1.0), (0.9, 1.5, 0.2, 0.1, 0.05, 3.0)])
def test_scalar_closed_form(a: float, c: float, W: float, V: float, s: float, g: float) -> None:
    sysm = pc.DiscreteSystem([[a]], [[1.0]], [[c]], dt=1.0)
    est = design_kalman(sysm, W=W, V=V, S=[[s]], G=[[g]])
    P = _scalar_root(a, c, g * g * W, V, g * s)
    vt = c * c * P + V
    assert est.P[0, 0] == pytest.approx(P, rel=1e-12)
    assert est.L[0, 0] == pytest.approx((a * P * c + g * s) / vt, rel=1e-12)
    assert est.M[0, 0] == pytest.approx(P * c / vt, rel=1e-12)
    assert est.Z[0, 0] == pytest.approx(P - P * P * c * c / vt, rel=1e-12)
    assert est.innovation_covariance[0, 0] == pytest.approx(vt, rel=1e-12)


def test_matlab_published_values() -> None:
    # MATLAB runs quoted in a public MATLAB test file (kalman_gain_ss tests): P, the predictor gain K = A Kf
    # (MATLAB kalman's L, 'delayed' checked equal there) and the filter gain Kf (dlqe's M), to 4 decimals
    one = design_kalman(pc.DiscreteSystem([[0.8]], [[2.0]], [[0.5]], dt=1.0), W=0.3, V=1.1)
    assert round(float(one.P[0, 0]), 4) == 0.6741
    assert round(float(one.L[0, 0]), 4) == 0.2126
    two = design_kalman(pc.DiscreteSystem([[-0.9, 0.7], [-0.3, 0.1]], [[1.0], [0.0]], [[1.0, 1.0]], dt=1.0),
                        W=[[1.0, 0.0], [0.0, 3.0]], V=0.1)
    np.testing.assert_array_equal(np.round(two.P, 4), [[4.7687, 0.9438], [0.9438, 3.2369]])
    np.testing.assert_array_equal(np.round(two.L, 4), [[-0.2216], [-0.1297]])
    np.testing.assert_array_equal(np.round(two.M, 4), [[0.5716], [0.4184]])
    three = design_kalman(pc.DiscreteSystem([[0.7, 1.0], [0.0, 1.0]], [[1.0], [0.0]], [[0.3, 0.0]], dt=1.0),
                          W=[1e-4, 1e-2], V=0.01, form="predictor")
    np.testing.assert_array_equal(np.round(three.P, 4), [[0.0857, 0.0444], [0.0444, 0.0368]])
    np.testing.assert_array_equal(np.round(three.M, 4), [[1.4515], [0.7514]])
    np.testing.assert_array_equal(np.round(three.L, 4), [[1.7674], [0.7514]])  # = A M (MathWorks Answers)


def test_g_on_the_state_is_the_same_as_its_covariance() -> None:
    # G w with E[w w'] = W is process noise G W G' on the state (and S -> G S): two routes to one filter
    case = CASES["servo-input-noise"]
    S = cross_covariance(case)
    with_g = _design(case, S)
    G = np.asarray(case.G)
    on_state = design_kalman(case.system, W=G @ full(case.W, 1) @ G.T, V=case.V, S=G @ S)
    for field in ("L", "M", "P", "Z"):
        assert _rel(getattr(with_g, field), getattr(on_state, field)) < TOL


@pytest.mark.parametrize("form", ["current", "predictor"])
@pytest.mark.parametrize("name", ["servo", "mimo", "unstable"])
def test_to_control_is_the_runtime(name: str, form: str) -> None:
    # the python-control model of the estimator and KalmanFilterRuntime give the same estimates
    case = CASES[name]
    est = _design(case, cross_covariance(case), form=form)
    kest = est.to_control()
    sysm = case.system
    rng = np.random.default_rng(4)
    N = 60
    u = rng.standard_normal((N, sysm.m))
    y = rng.standard_normal((N, sysm.p))
    resp = ct.forced_response(kest, T=np.arange(N) * sysm.dt, U=np.hstack([u, y]).T)
    kf = KalmanFilterRuntime(est)
    out = []
    for k in range(N):
        kf.update(y[k])
        out.append(kf.estimate)
        kf.predict(u[k])
    np.testing.assert_allclose(np.array(out), resp.outputs.T, rtol=0, atol=1e-11)
    assert kest.dt == sysm.dt
    assert kest.input_labels[: sysm.m] == sysm.input_labels


def test_stochastic_error_covariances_match_p_and_z() -> None:
    # a plant driven by seeded noise with a cross-covariance: the empirical covariance of x - x(k|k-1) and
    # x - x(k|k) against P and Z. N = 40000 samples; the error's correlation time (pole radius 0.83) leaves
    # N (1 - r^2) / (1 + r^2) ~ 7000 effective samples, a relative standard error sqrt(2 / 7000) ~ 1.7 % on a
    # variance: 8 % is 4.7 sigma
    sysm = mimo()
    W = np.diag([1.0, 0.5, 2.0, 0.3]) * 1e-2
    V = np.array([[2e-3, 5e-4], [5e-4, 1e-3]])
    S = cross_covariance(Case("mimo", sysm, W, V), rho=0.4)
    est = design_kalman(sysm, W=W, V=V, S=S)
    assert np.abs(est.poles).max() < 0.85
    J = np.block([[W, S], [S.T, V]])
    rng = np.random.default_rng(21)
    N, n = 40_000, sysm.n
    noise = rng.standard_normal((N, n + sysm.p)) @ np.linalg.cholesky(J).T
    kf = KalmanFilterRuntime(est)
    x = np.zeros(n)
    ep, ef = np.empty((N, n)), np.empty((N, n))
    for k in range(N):
        w, v = noise[k, :n], noise[k, n:]
        u = np.array([np.sin(0.01 * k), np.cos(0.013 * k)])
        ep[k] = x - kf.predicted
        ef[k] = x - kf.update(sysm.C @ x + v)
        kf.predict(u)
        x = sysm.A @ x + sysm.B @ u + w
    burn = 200
    for err, ref in ((ep[burn:], est.P), (ef[burn:], est.Z)):
        emp = err.T @ err / len(err)
        scale = np.sqrt(np.outer(np.diag(ref), np.diag(ref)))
        assert np.abs(emp - ref).max() / scale.max() < 0.08
        np.testing.assert_allclose(np.diag(emp), np.diag(ref), rtol=0.08)
        assert np.abs(err.mean(axis=0)).max() < 0.05 * np.sqrt(np.diag(ref)).max()


def test_the_current_form_estimates_better_and_the_forms_share_gains() -> None:
    case = CASES["unstable"]
    cur, pred = _design(case), _design(case, form="predictor")
    for field in ("L", "M", "P", "Z", "poles"):
        np.testing.assert_array_equal(getattr(cur, field), getattr(pred, field))
    assert np.trace(cur.Z) < np.trace(cur.P)
    assert cur.form == "current" and pred.form == "predictor"
    assert "pole radius" in repr(cur)


def test_results_are_frozen_and_read_only() -> None:
    est = _design(CASES["servo"])
    with pytest.raises(AttributeError):
        est.L = est.L  # type: ignore[misc]
    with pytest.raises(ValueError, match="read-only"):
        est.P[0, 0] = 1.0


def test_python_control_models_are_accepted() -> None:
    G = ct.tf([0.7], [1.0, 0.8, 0.0], 0.1)
    a = design_kalman(G, W=1e-2, V=1e-3)
    b = design_kalman(pc.DiscreteSystem.from_control(G), W=1e-2, V=1e-3)
    np.testing.assert_array_equal(a.L, b.L)
    with pytest.raises(ShapeError, match="dt="):
        design_kalman(ct.tf([1.0], [1.0, 1.0]), W=1, V=1)


# -- errors ---------------------------------------------------------------------------------------------------


@pytest.mark.parametrize(("kwargs", "match"), [
    ({"W": [[1e-4, 1e-5], [0.0, 1e-4]]}, "W must be symmetric"),
    ({"W": [1e-4, -1e-4]}, "W must be positive semi-definite"),
    ({"W": [[1e-4, 0, 0]] * 3}, r"W must have shape 2 x 2.*got 3 x 3"),
    ({"W": [np.nan, 1e-4]}, "W has a non-finite entry"),
    ({"V": 0.0}, "V must be positive definite"),
    ({"V": [[1.0, 0], [0, 1.0]]}, r"V must have shape 1 x 1"),
    ({"V": np.inf}, "V has a non-finite entry"),
    ({"S": [[1e-4], [0.0]]}, r"joint covariance \[\[W, S\], \[S', V\]\] must be positive semi-definite"),
    ({"S": [[0.0, 0.0]]}, r"S must have shape 2 x 1"),
    ({"G": [[1.0, 0.0, 0.0]]}, "G must have n = 2 rows"),
    ({"W": "big"}, "W must be a number"),
])
def test_bad_noise_models_name_the_argument(kwargs: dict, match: str) -> None:
    args = {"W": [1e-5, 1e-3], "V": 1e-4, **kwargs}
    with pytest.raises(ShapeError, match=match):
        design_kalman(unstable(), **args)


def test_bad_form_suggests_the_closest() -> None:
    with pytest.raises(ValueError, match=r"form must be one of \('current', 'predictor'\).*'predictor'"):
        design_kalman(unstable(), W=1e-3, V=1e-3, form="predicter")  # type: ignore[arg-type]


def test_an_undetectable_pair_is_refused_with_a_remedy() -> None:
    # an unstable mode (z = 1.2) the output does not see
    sysm = pc.DiscreteSystem([[0.5, 0.0], [0.0, 1.2]], [[1.0], [1.0]], [[1.0, 0.0]], dt=0.1)
    with pytest.raises(EstimatorDesignError, match=r"not detectable.*z = 1\.2.*measure an output"):
        design_kalman(sysm, W=1e-2, V=1e-2)
    # a stable unobservable mode is fine (detectable): its estimate converges open loop
    ok = design_kalman(sysm.with_matrices(A=[[1.2, 0.0], [0.0, 0.5]]), W=1e-2, V=1e-2)
    assert np.abs(ok.poles).max() < 1.0
    # the units of the state do not change the verdict (balanced PBH test)
    T = np.diag([1e-6, 1e5])
    scaled = sysm.with_matrices(A=np.linalg.inv(T) @ sysm.A @ T, B=np.linalg.inv(T) @ sysm.B, C=sysm.C @ T)
    with pytest.raises(EstimatorDesignError, match="not detectable"):
        design_kalman(scaled, W=1e-2, V=1e-2)


def test_a_mode_on_the_unit_circle_without_process_noise_is_refused() -> None:
    # an undamped oscillator (eigenvalues e^{+-j 0.3}) observed, but with no process noise on it: the gain would
    # decay to zero (the stabilizing solution does not exist)
    c, s = np.cos(0.3), np.sin(0.3)
    osc = pc.DiscreteSystem([[c, -s], [s, c]], [[0.0], [1.0]], [[1.0, 0.0]], dt=0.1)
    with pytest.raises(EstimatorDesignError, match=r"unit circle and get no process noise.*give them process noise"):
        design_kalman(osc, W=0.0, V=1e-2)
    # the same with noise entering through B (G = B): fine
    est = design_kalman(osc, W=1e-3, V=1e-2, G=osc.B)
    assert np.abs(est.poles).max() < 1.0
    # the noise fully explained by a second sensor that sees nothing else (y2 = v2, E[w v2] = S with
    # W - S V^-1 S' = 0): with the correlated part removed, the mode on the circle gets no noise
    two = osc.with_matrices(C=[[1.0, 0.0], [0.0, 0.0]])
    with pytest.raises(EstimatorDesignError, match=r"once the part of w correlated with v"):
        design_kalman(two, W=1e-2, V=[1e-2, 1e-2], S=[[0.0, 1e-2]], G=osc.B)
    assert design_kalman(two, W=1e-2, V=[1e-2, 1e-2], S=[[0.0, 0.5e-2]], G=osc.B).residual < 1e-12


# -- properties over random plants ------------------------------------------------------------------------------


@settings(max_examples=40, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(seed=st.integers(0, 10_000), n=st.integers(1, 6), p=st.integers(1, 3), radius=st.floats(0.3, 1.6),
       rho=st.floats(0.0, 0.9))
def test_random_plants_give_the_decorrelated_solution(seed: int, n: int, p: int, radius: float, rho: float) -> None:
    # a random plant (generically detectable), random W >= 0 of random rank, V > 0, S inside the joint bound
    rng = np.random.default_rng(seed)
    A = rng.standard_normal((n, n))
    A *= radius / max(abs(np.linalg.eigvals(A)).max(), 1e-12)
    C = rng.standard_normal((p, n))
    sysm = pc.DiscreteSystem(A, rng.standard_normal((n, 1)), C, dt=0.1)
    q = int(rng.integers(1, n + 1))
    G = rng.standard_normal((n, q))
    Wh = rng.standard_normal((q, q))
    W = Wh @ Wh.T + 0.1 * np.eye(q)
    Vh = rng.standard_normal((p, p))
    V = Vh @ Vh.T + 0.1 * np.eye(p)
    case = Case("random", sysm, W, V, G)
    S = cross_covariance(case, rho=rho, seed=seed)
    est = design_kalman(sysm, W=W, V=V, S=S, G=G)
    P, L, M, Z = _decorrelated(case, S)
    assert _rel(est.P, P) < 1e-8 and _rel(est.L, L) < 1e-8 and _rel(est.M, M) < 1e-8 and _rel(est.Z, Z) < 1e-8
    assert np.abs(est.poles).max() < 1.0
    assert est.residual < 1e-10


def test_to_control_with_feedthrough_is_the_runtime_given_u() -> None:
    # D != 0: the current estimate reads D u(k) (feedthrough -M D of the python-control model)
    sysm = pc.DiscreteSystem([[0.9, 0.2], [-0.1, 0.7]], [[1.0], [0.5]], [[1.0, 0.0]], [[0.4]], dt=0.1)
    est = design_kalman(sysm, W=1e-2, V=1e-3, S=[[2e-3], [0.0]])
    rng = np.random.default_rng(8)
    N = 40
    u, y = rng.standard_normal((N, 1)), rng.standard_normal((N, 1))
    resp = ct.forced_response(est.to_control(), T=np.arange(N) * 0.1, U=np.hstack([u, y]).T)
    kf = KalmanFilterRuntime(est)
    out = []
    for k in range(N):
        out.append(kf.update(y[k], u[k]))
        kf.predict(u[k])
    np.testing.assert_allclose(np.array(out), resp.outputs.T, atol=1e-12)
    # a model with a known disturbance: d is the last input of the estimator
    withE = pc.DiscreteSystem([[0.8]], [[1.0]], [[1.0]], E=[[0.5]], dt=0.1)
    kest = design_kalman(withE, W=1e-2, V=1e-2, form="predictor").to_control()
    assert kest.ninputs == 3 and kest.input_labels[-1] == withE.disturbance_labels[0]
    np.testing.assert_allclose(kest.B[:, 2], [0.5])


# -- the two routes of the solve: stable eigenvectors of the pencil, and the ordered QZ --------------------------


@pytest.mark.parametrize("cross", [False, True], ids=["S=0", "S"])
@pytest.mark.parametrize("name", sorted(CASES))
def test_the_eigenvector_route_is_taken_and_is_the_qz_solution(name: str, cross: bool, monkeypatch) -> None:
    # two routes to one P: the stable generalized eigenvectors of the symplectic pencil (the default route,
    # accepted at round-off) and, with that route switched off, the control design's ordered QZ of the
    # extended pencil with its Newton steps; both the stabilizing solution, equal to 1e-10 (their difference
    # is the equation's conditioning times round-off)
    from previewctl.estimator import kalman
    from previewctl.estimator._checks import noise_model

    case = CASES[name]
    S = cross_covariance(case) if cross else None
    sysm = case.system
    noise = noise_model(sysm, W=case.W, V=case.V, S=S, G=case.G)
    sol = kalman._certified(sysm.A, sysm.C, noise, kalman._subspace_dare(sysm.A, sysm.C, noise))
    assert sol is not None and sol.residual <= kalman.POLISH_TOL and sol.radius < 1.0  # the route is taken
    fast = _design(case, S)
    monkeypatch.setattr(kalman, "_subspace_dare", lambda *a: None)
    qz = _design(case, S)
    for f in ("P", "L", "M", "Z"):
        assert _rel(getattr(fast, f), getattr(qz, f)) < TOL
    np.testing.assert_allclose(np.sort_complex(fast.poles), np.sort_complex(qz.poles), atol=1e-12)
    assert fast.poles.dtype == qz.poles.dtype  # complex poles stay complex, real ones real (numpy's eigvals)


def test_an_inaccurate_eigenvector_solution_is_refined_or_replaced() -> None:
    # where the eigenvectors are not accurate to round-off (a badly scaled model: the chain in units over
    # ten decades; a slow filter, the servo with W = 1e-10 on its input) the QZ route or Newton steps from
    # the eigenvector solution decide, and the result passes the same checks: the dual DARE to 1e-8, a
    # residual at round-off (the slow servo's QZ solve alone fails to reorder its pencil)
    from _estimation_plants import chain

    from previewctl.estimator import kalman
    from previewctl.estimator._checks import noise_model

    ch = chain()
    T = np.diag(10.0 ** np.arange(0, 12, 2))
    Ti = np.linalg.inv(T)
    scaled = pc.DiscreteSystem(T @ ch.A @ Ti, T @ ch.B, ch.C @ Ti, dt=0.1)
    servo = pc.models.servomechanism()
    for sysm, W, G in ((scaled, np.diag(np.diag(T) ** 2) * 1e-4, None), (servo, 1e-10, servo.B)):
        noise = noise_model(sysm, W=W, V=1e-4, S=None, G=G)
        sol = kalman._certified(sysm.A, sysm.C, noise, kalman._subspace_dare(sysm.A, sysm.C, noise))
        assert sol is None or sol.residual > kalman.POLISH_TOL  # the eigenvectors alone are not accepted
        est = design_kalman(sysm, W=W, V=1e-4, G=G)
        assert est.residual < 1e-13 and np.abs(est.poles).max() < 1.0
        if sysm is scaled:
            P = sla.solve_discrete_are(sysm.A.T, sysm.C.T, noise.GWG, noise.V)
            assert _rel(est.P, P) < 1e-8
