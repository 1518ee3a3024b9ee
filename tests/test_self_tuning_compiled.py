"""The self-tuning runtime's compiled redesign and prediction test (``SelfTuningRuntime.compile``).

Expected values come from second, independent routes:
- the compiled design against the public ``design_preview`` on the same estimate (a cold
  scipy ``solve_discrete_are``, the Newton polish, the unit-free assumption checks, the numpy
  recursions);
- its small linear algebra against LAPACK (``numpy.linalg.solve``, ``eigvalsh``, ``eigvals``)
  and ``scipy.linalg.solve_discrete_lyapunov``;
- the compiled prediction test against the numpy ``lookahead_error`` and a direct simulation
  of each prediction;
- a whole compiled run against the numpy runtime on the same data (the same redesign
  decisions, the same inputs to round-off), and the controller it builds on demand against
  ``design_preview`` of the model in force.
"""

from __future__ import annotations

import copy
import importlib
import importlib.util
import pickle

import numpy as np
import pytest
import scipy.linalg as sla

import previewctl as pc
from previewctl.adaptive.estimation import lookahead_error
from previewctl.adaptive.kernels import tiering
from previewctl.adaptive.self_tuning import _gains_row
from previewctl.design.augmentation import build_problem
from previewctl.design.preview import compiled_gains, fast_design
from previewctl.design.riccati import WARM_TOL
from previewctl.design.structured import core_game
from previewctl.runtime import runtime_for


# the numba kernels compile (cold: about a minute) in one xdist worker, once per run; the
# other tests of the group load them from numba's cache (pyproject: --dist loadgroup)
class _Lazy:
    """A compiled module, imported at its first use: importing it compiles its kernels (cold: tens of
    seconds), which must happen in the xdist worker that runs this group, not while every worker
    collects the tests."""

    def __init__(self, name: str) -> None:
        self._name = name

    def __getattr__(self, attr: str) -> object:
        return getattr(importlib.import_module(self._name), attr)


kc = _Lazy("previewctl.design._compiled")
est_c = _Lazy("previewctl.adaptive._self_tuning_compiled")

pytestmark = [pytest.mark.skipif(importlib.util.find_spec("numba") is None, reason="numba is not installed"),
              pytest.mark.xdist_group("numba")]

SERVO = pc.models.servomechanism()
DESIGN = {"Q": 20, "R": 1, "horizon": 7, "gamma": 27.36}
SQUARE = np.tile(np.r_[np.zeros(100), np.ones(100)], 20)
ESTIMATES = [{"input_gain": -0.95}, {"stiffness": 1.3}, {"inertia_load": 0.97}, {"input_gain": -1.05}]


def _rel(a: np.ndarray, b: np.ndarray) -> float:
    return float(np.abs(a - b).max() / np.abs(b).max())


def _warm(template: object, gamma: float | None) -> np.ndarray:
    """The design model's core solution: what a runtime starts its first redesign from."""
    if gamma is None:
        return np.asarray(fast_design(template, None)[0].P)  # type: ignore[arg-type]
    return core_game(template, gamma).X  # type: ignore[arg-type]


@pytest.mark.parametrize("gamma", [27.36, None])
@pytest.mark.parametrize("form", ["integral", "plain"])
def test_compiled_design_equals_design_preview(gamma: float | None, form: str) -> None:
    template = build_problem(SERVO, Q=20, R=1, horizon=7, form=form)  # type: ignore[arg-type]
    warm = _warm(template, gamma)
    for kw in ESTIMATES:
        est = pc.models.servomechanism(**kw)
        ref = pc.design_preview(est, Q=20, R=1, horizon=7, gamma=gamma, form=form)  # type: ignore[arg-type]
        fast = compiled_gains(template, est.A, est.B, gamma, warm)
        assert fast is not None, kw
        row = _gains_row(fast)  # type: ignore[arg-type]  # the same gain attributes as a controller
        assert _rel(row, _gains_row(ref)) <= 1e-10
        ctrl = fast.controller()  # the controller built on demand
        assert _rel(_gains_row(ctrl), _gains_row(ref)) <= 1e-10
        np.testing.assert_allclose(ctrl.P, ref.P, rtol=1e-9, atol=1e-12 * np.abs(ref.P).max())
        np.testing.assert_allclose(np.sort_complex(ctrl.closed_loop_poles), np.sort_complex(ref.closed_loop_poles),
                                   atol=1e-9)
        if gamma is not None:
            np.testing.assert_allclose(ctrl.W, ref.W, rtol=1e-9)
        np.testing.assert_array_equal(ctrl.system.A, est.A)


def test_compiled_design_with_disturbance_preview_equals_design_preview() -> None:
    plant = pc.DiscreteSystem(SERVO.A, SERVO.B, SERVO.C, SERVO.D, SERVO.B.copy(), dt=SERVO.dt)
    kw = {"Q": 20, "R": 1, "horizon": 5, "preview_disturbance": True}
    for gamma in (40.0, None):
        template = build_problem(plant, Q=20, R=1, horizon=5, form="integral", preview_disturbance=True)
        s2 = pc.models.servomechanism(input_gain=-0.9)
        est = pc.DiscreteSystem(s2.A, s2.B, plant.C, plant.D, plant.E, dt=plant.dt)
        ref = pc.design_preview(est, gamma=gamma, **kw)  # type: ignore[arg-type]
        fast = compiled_gains(template, est.A, est.B, gamma, _warm(template, gamma))
        assert fast is not None and fast.Kdist is not None
        assert _rel(_gains_row(fast.controller()), _gains_row(ref)) <= 1e-10


def test_compiled_design_declines_what_it_cannot_certify() -> None:
    template = build_problem(SERVO, Q=20, R=1, horizon=7, form="integral")
    est = pc.models.servomechanism(input_gain=-0.95)
    warm = _warm(template, 27.36)
    # no warm start, or one of the wrong size: the numpy route decides
    assert compiled_gains(template, est.A, est.B, 27.36, None) is None
    assert compiled_gains(template, est.A, est.B, 27.36, np.eye(3)) is None
    # a gamma below the estimate's minimal level: declined, and design_preview says why
    gmin = pc.minimal_gamma(est, Q=20, R=1, horizon=7, rtol=1e-6)
    assert compiled_gains(template, est.A, est.B, 0.9 * gmin, warm) is None
    with pytest.raises(pc.InfeasibleGammaError):
        pc.design_preview(est, Q=20, R=1, horizon=7, gamma=0.9 * gmin)
    # a warm start far from the solution (Newton not at round-off in 8 steps): declined
    args = [np.array(a, dtype=float) for a in (template.Phi, template.G, template.Psi, template.Cz, template.Dz,
                                               template.Hs)]
    status = kc.redesign(*args, template.L, 27.36, 1e6 * np.eye(5), 1, WARM_TOL)[0]
    assert status == kc.NOT_ROUNDOFF
    # a core above the Kronecker limit
    big = np.eye(kc.KRON_MAX + 1)
    out = kc.redesign(0.5 * big, np.ones((kc.KRON_MAX + 1, 1)), np.ones((kc.KRON_MAX + 1, 1)),
                      np.ones((1, kc.KRON_MAX + 1)), np.zeros((1, 1)), np.ones((1, 1)), 2, -1.0, big, 8, WARM_TOL)
    assert out[0] == kc.TOO_LARGE


def test_small_linear_algebra_against_lapack() -> None:
    rng = np.random.default_rng(7)
    for n in (1, 2, 5, 9):
        A = rng.standard_normal((n, n)) + n * np.eye(n)
        B = rng.standard_normal((n, 3))
        np.testing.assert_allclose(kc._solve(A, B), np.linalg.solve(A, B), rtol=1e-12, atol=1e-13)
        np.testing.assert_allclose(kc._solve(A.T, B), np.linalg.solve(A.T, B), rtol=1e-12, atol=1e-13)
        np.testing.assert_allclose(kc._mm(A.T, B), A.T @ B, rtol=1e-14, atol=1e-14)
        F = rng.standard_normal((n, n))
        F *= 0.9 / max(abs(np.linalg.eigvals(F)))
        M = rng.standard_normal((n, n))
        M = M + M.T
        np.testing.assert_allclose(kc._stein(F, M), sla.solve_discrete_lyapunov(F.T, M), rtol=1e-9, atol=1e-10)
        S = rng.standard_normal((n, n))
        S = S @ S.T
        lam = float(np.linalg.eigvalsh(S).min())
        assert kc._positive_definite(S, 0.5 * lam) and not kc._positive_definite(S, 1.01 * lam)
    with pytest.raises(ZeroDivisionError):
        kc._solve(np.zeros((2, 2)), np.ones((2, 1)))


def test_stability_certificate_against_eigenvalues() -> None:
    rng = np.random.default_rng(11)
    certified = 0
    for _ in range(300):
        n = int(rng.integers(1, 8))
        F = rng.standard_normal((n, n))
        rho = float(max(abs(np.linalg.eigvals(F))))
        F *= rng.uniform(0.2, 1.3) / rho  # radius spread around 1
        rho = float(max(abs(np.linalg.eigvals(F))))
        ok = kc._stable_within(F, kc.BAND)
        if ok:
            certified += 1
            assert rho < 1.0 - kc.BAND
        if rho < 0.999:
            assert ok  # a clear margin is always certified
        if rho >= 1.0:
            assert not ok
    assert certified > 100
    assert not kc._stable_within(np.array([[np.nan]]), kc.BAND)


def test_compiled_lookahead_equals_numpy_and_direct_predictions() -> None:
    rng = np.random.default_rng(5)
    A = SERVO.A
    B = SERVO.B
    X = rng.standard_normal((41, 4))
    U = rng.standard_normal((40, 1))
    W = 0.1 * rng.standard_normal((40, 4))
    scale = np.sqrt(np.mean(X * X, axis=0))
    for Wd in (None, W):
        ref = lookahead_error(A, B, X, U, Wd, 6, scale)
        got = est_c.lookahead_error(A, B, X, U, np.zeros((0, 4)) if Wd is None else Wd, 6, scale)
        assert got == pytest.approx(ref, rel=1e-12)
    # a direct simulation of each prediction (route 3)
    total = 0.0
    for s in range(41 - 6):
        z = X[s].copy()
        for j in range(6):
            z = A @ z + B @ U[s + j]
            total += float(np.sum(((z - X[s + j + 1]) / scale) ** 2))
    assert est_c.lookahead_error(A, B, X, U, np.zeros((0, 4)), 6, scale) == pytest.approx(total, rel=1e-12)


def _drifting_run(design: pc.adaptive.SelfTuningController, compiled: bool) -> tuple[np.ndarray, list[int], object]:
    """A user's loop on a plant whose input gain drifts from -1 to -0.5."""
    N, h1 = len(SQUARE), 8
    r_pad = np.r_[SQUARE, np.full(h1, SQUARE[-1])][:, None]
    rt = runtime_for(design)
    if compiled:
        assert rt.compile()
    rt.reset()
    x = np.zeros(4)
    us = []
    for k in range(N):
        u = rt.step(x, SERVO.C @ x, r_pad[k : k + h1])
        us.append(u)
        x = SERVO.A @ x + (1.0 - 0.5 * k / N) * (SERVO.B @ u)
    return np.array(us), [code for _, code, _ in rt.log], rt


@pytest.mark.parametrize("gamma", [27.36, None])
def test_compiled_run_makes_the_numpy_decisions(gamma: float | None) -> None:
    st = pc.design_self_tuning(SERVO, **{**DESIGN, "gamma": gamma}, margin=0.0, tolerance=0.0)
    u_np, codes_np, _ = _drifting_run(st, compiled=False)
    u_c, codes_c, rt = _drifting_run(st, compiled=True)
    assert codes_c == codes_np and codes_np.count(1) > 50
    assert _rel(u_c, u_np) <= 1e-9
    # the controller in force, built on demand, is design_preview's of the model in force
    ab = rt._model_params  # type: ignore[attr-defined]
    est = pc.DiscreteSystem(ab[:, :4], ab[:, 4:], SERVO.C, SERVO.D, dt=SERVO.dt)
    ref = pc.design_preview(est, **{**DESIGN, "gamma": gamma})
    assert _rel(_gains_row(rt.controller), _gains_row(ref)) <= 1e-9  # type: ignore[attr-defined]
    # copies and pickles carry the pending design
    for clone in (copy.deepcopy(rt), pickle.loads(pickle.dumps(rt))):
        assert _rel(_gains_row(clone.controller), _gains_row(ref)) <= 1e-9  # type: ignore[attr-defined]


def test_compile_says_false_where_it_does_not_apply(monkeypatch: pytest.MonkeyPatch) -> None:
    aug = pc.design_self_tuning(SERVO, Q=20, R=1, horizon=3, method="augmented")
    assert aug.runtime().compile() is False
    monkeypatch.setattr(importlib.import_module("previewctl.design._compiled"), "HAVE_NUMBA", False)
    assert pc.design_self_tuning(SERVO, Q=20, R=1, horizon=3).runtime().compile() is False


def test_simulate_uses_the_compiled_pieces_when_asked(monkeypatch: pytest.MonkeyPatch) -> None:
    weak = pc.models.servomechanism(input_gain=-0.7)
    st = pc.design_self_tuning(SERVO, **DESIGN)
    assert st.runtime().compile()  # in this process from now on: no say in the route (issue 23, item 4)
    seen: list[bool] = []
    real = pc.adaptive.SelfTuningRuntime.compile

    def spy(self: pc.adaptive.SelfTuningRuntime) -> bool:
        seen.append(True)
        return real(self)

    monkeypatch.setattr(pc.adaptive.SelfTuningRuntime, "compile", spy)
    res_auto = pc.simulate(weak, st, SQUARE)  # auto, a short run: numpy pieces
    assert not seen
    res_c = pc.simulate(weak, st, SQUARE, kernel="numba")
    assert seen
    res_np = pc.simulate(weak, st, SQUARE, fast=False)  # the plain numpy runtime
    np.testing.assert_array_equal(res_auto.u, res_np.u)
    np.testing.assert_array_equal(res_c.redesign, res_np.redesign)
    assert (res_c.redesign == 1).any()
    np.testing.assert_allclose(res_c.y, res_np.y, rtol=0, atol=1e-9)
    # auto compiles only for a run that pays for a cold compilation: N 20 us >= 60 s
    assert not tiering.self_tuning_compiled("auto", 10**6) and tiering.self_tuning_compiled("auto", 3 * 10**6)


def _sim_pair(plant: pc.DiscreteSystem, design: pc.adaptive.SelfTuningController, **kw: object) -> tuple:
    """The same simulate run with the numpy runtime and with a compiled one."""
    rt = design.runtime()
    assert rt.compile()
    return pc.simulate(plant, design, SQUARE, fast=False, **kw), pc.simulate(plant, rt, SQUARE, **kw), rt


def test_compiled_step_learns_the_applied_input_under_saturation() -> None:
    # simulate hands the runtime the saturated input (applied); the compiled step learns from it too
    weak = pc.models.servomechanism(input_gain=-0.5)
    st = pc.design_self_tuning(SERVO, **DESIGN)
    ref, got, rt = _sim_pair(weak, st, u_max=2.0)
    assert rt._lean is not None  # type: ignore[attr-defined]
    assert (np.abs(ref.u) >= 2.0 - 1e-12).any()  # the input did saturate
    np.testing.assert_array_equal(got.redesign, ref.redesign)
    np.testing.assert_allclose(got.u, ref.u, rtol=0, atol=1e-9 * np.abs(ref.u).max())
    np.testing.assert_allclose(got.estimate, ref.estimate, rtol=0, atol=1e-9 * np.abs(ref.estimate).max())
    np.testing.assert_allclose(got.prediction_error, ref.prediction_error, rtol=0, atol=1e-10)


def test_compiled_step_in_the_plain_form_and_after_reset() -> None:
    stiff = pc.models.servomechanism(stiffness=2.0)
    st = pc.design_self_tuning(SERVO, Q=20, R=1, horizon=7, form="plain", margin=0.0, tolerance=0.0)
    ref, got, rt = _sim_pair(stiff, st, on_divergence="flag")
    assert (ref.redesign == 1).any()
    np.testing.assert_array_equal(got.redesign, ref.redesign)
    np.testing.assert_allclose(got.u, ref.u, rtol=0, atol=1e-9 * np.abs(ref.u).max())
    again = pc.simulate(stiff, rt, SQUARE, on_divergence="flag")  # simulate resets the runtime
    np.testing.assert_array_equal(again.u, got.u)


def test_compiled_pieces_with_a_parametrization_or_a_disturbance_keep_the_numpy_step() -> None:
    model = pc.adaptive.Parametrization(
        lambda th: pc.models.servomechanism(stiffness=th[0], input_gain=th[1]), theta0=[1.25, -1.0]
    )
    st = pc.design_self_tuning(SERVO, **DESIGN, model=model)
    ref, got, rt = _sim_pair(pc.models.servomechanism(input_gain=-0.6), st)
    assert rt._lean is None  # type: ignore[attr-defined]  # the parameter estimator steps in numpy
    np.testing.assert_array_equal(got.redesign, ref.redesign)
    np.testing.assert_allclose(got.u, ref.u, rtol=0, atol=1e-9 * np.abs(ref.u).max())
    plant = pc.DiscreteSystem(SERVO.A, SERVO.B, SERVO.C, SERVO.D, SERVO.B.copy(), dt=SERVO.dt)
    rt_d = pc.design_self_tuning(plant, Q=20, R=1, horizon=5).runtime()
    assert rt_d.compile() and rt_d._lean is None  # type: ignore[attr-defined]


def test_compiled_step_takes_any_array_layout() -> None:
    st = pc.design_self_tuning(SERVO, **DESIGN)
    a, b = st.runtime(), st.runtime()
    assert b.compile()
    states = np.asfortranarray(np.random.default_rng(1).standard_normal((4, 30)))  # columns: strided rows
    window = np.ones((8, 2))[:, :1]  # a sliced (non-contiguous) window
    window.flags.writeable = False
    for k in range(30):
        x = states[:, k]  # a strided view
        ua, ub = a.step(x, SERVO.C @ x, window), b.step(x, SERVO.C @ x, window)
        np.testing.assert_allclose(ub, ua, rtol=1e-12, atol=1e-12)


@pytest.mark.parametrize("integral", [True, False])
def test_the_preview_law_against_its_formula_numpy_and_compiled(integral: bool) -> None:
    # adaptive/_preview_law.preview_law (the numpy route) and its element-loop twin
    # (_self_tuning_compiled.law, compiled), on a
    # random MIMO law (m = 2, p = 2, n = 3, h = 4) with strided windows and a disturbance term,
    # against the law written from its formula: integral u(k) = u(k-1) + K [x - x(k-1); y - r(k);
    # r(k..k+h) - r(k-1..k+h-1)] + dist (u(-1) = sum_{i>=1} Kd[i] r(i-1) + dist_first at k = 0),
    # plain u(k) = K [x; r(k..k+h)] + dist
    from previewctl.adaptive._preview_law import preview_law

    rng = np.random.default_rng(23)
    n, m, p, h1 = 3, 2, 2, 5
    Kd_flat = rng.standard_normal((m, h1 * p))
    K_law = np.hstack([rng.standard_normal((m, n + p)) if integral else rng.standard_normal((m, n)), Kd_flat])
    dist, dist_first = rng.standard_normal(m), rng.standard_normal(m)
    for route in (preview_law, est_c.law):
        x_prev, r_prev, u_last, esum = np.zeros(n), np.zeros(p), np.zeros(m), np.zeros(p)
        xp_ref, rp_ref, ul_ref, es_ref = x_prev.copy(), r_prev.copy(), u_last.copy(), esum.copy()
        for k in range(4):
            x, y = rng.standard_normal(n), rng.standard_normal(p)
            rw = np.asfortranarray(rng.standard_normal((h1, 2 * p)))[:, ::2]  # strided rows and columns
            u = np.empty(m)
            route(integral, k == 0, x, y, rw, K_law, Kd_flat, x_prev, r_prev, u_last, esum, u, dist, dist_first)
            if integral:
                if k == 0:
                    ul_ref = sum(Kd_flat[:, i * p : (i + 1) * p] @ rw[i - 1] for i in range(1, h1)) + dist_first
                dr = np.vstack([rw[0] - rp_ref, rw[1:] - rw[:-1]]).ravel()
                ref = ul_ref + K_law @ np.concatenate([x - xp_ref, y - rw[0], dr]) + dist
                es_ref = es_ref + (y - rw[0])
            else:
                ref = K_law @ np.concatenate([x, rw.ravel()]) + dist
            np.testing.assert_allclose(u, ref, rtol=1e-13, atol=1e-13)
            np.testing.assert_allclose(esum, es_ref, rtol=0, atol=1e-14)
            np.testing.assert_array_equal(x_prev, x)
            np.testing.assert_array_equal(r_prev, rw[0])
            np.testing.assert_array_equal(u_last, u)
            xp_ref, rp_ref, ul_ref = x.copy(), rw[0].copy(), u.copy()
