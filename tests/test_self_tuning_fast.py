"""The self-tuning controller's fast redesign path and its early redesign check.

Expected values come from a second, independent route:
- the fast path (``fast_design``: no input validation, the existence certificate instead of
  the separate rank tests, Newton warm-started from a nearby solution) against the public
  ``design_preview`` on the same estimate (a cold scipy ``solve_discrete_are``, the Newton
  polish and the unit-free assumption checks);
- the Kronecker Stein solve against ``scipy.linalg.solve_discrete_lyapunov``;
- the early check's F-test against its nominal significance level (the F distribution) on
  simulated windows where the model in force is the plant, and the early-checked run against
  the oracle (the fixed design of the true plant) on the same run.
"""

from __future__ import annotations

import numpy as np
import pytest
import scipy.linalg as sla

import previewctl as pc
from previewctl.adaptive.estimation import f_test
from previewctl.adaptive.self_tuning import _gains_row, design_self_tuning
from previewctl.design.augmentation import build_problem
from previewctl.design.preview import fast_design, rebuild_problem
from previewctl.design.riccati import _stein

SERVO = pc.models.servomechanism()
DESIGN = {"Q": 20, "R": 1, "horizon": 7, "gamma": 27.36}
SQUARE = np.tile(np.r_[np.zeros(100), np.ones(100)], 20)
ESTIMATES = [{"input_gain": -0.7}, {"stiffness": 2.125}, {"inertia_load": 0.6}, {"input_gain": -1.3}]


def iae(res: pc.SimulationResult) -> float:
    return float(np.abs(res.y - res.r).sum())


def _rel(a: np.ndarray, b: np.ndarray) -> float:
    return float(np.abs(a - b).max() / np.abs(b).max())


@pytest.mark.parametrize("gamma", [27.36, None])
@pytest.mark.parametrize("form", ["integral", "plain"])
def test_fast_path_gains_equal_design_preview(gamma: float | None, form: str) -> None:
    # route 2: the public design_preview on the same estimate, cold (scipy DARE + polish + checks)
    template = build_problem(SERVO, Q=20, R=1, horizon=7, form=form)  # type: ignore[arg-type]
    _, warm = fast_design(template, gamma)
    for kw in ESTIMATES:
        est = pc.models.servomechanism(**kw)
        ref = pc.design_preview(est, Q=20, R=1, horizon=7, gamma=gamma, form=form)  # type: ignore[arg-type]
        for start in (None, warm):  # cold and warm-started from the design model's solution
            fast, _ = fast_design(rebuild_problem(template, est), gamma, start)
            assert _rel(_gains_row(fast), _gains_row(ref)) <= 1e-10
            np.testing.assert_allclose(fast.P, ref.P, rtol=1e-9, atol=1e-12 * np.abs(ref.P).max())
            if gamma is not None:
                np.testing.assert_allclose(fast.W, ref.W, rtol=1e-9)


def test_fast_path_with_disturbance_preview_equals_design_preview() -> None:
    # the same route on a plant with a previewed disturbance (Psi and Kdist from E)
    sysm = pc.models.servomechanism()
    plant = pc.DiscreteSystem(sysm.A, sysm.B, sysm.C, sysm.D, sysm.B.copy(), dt=sysm.dt)
    kw = {"Q": 20, "R": 1, "horizon": 5, "gamma": 40.0, "preview_disturbance": True}
    template = build_problem(plant, Q=20, R=1, horizon=5, form="integral", preview_disturbance=True)
    _, warm = fast_design(template, 40.0)
    s2 = pc.models.servomechanism(input_gain=-0.8)
    est = pc.DiscreteSystem(s2.A, s2.B, plant.C, plant.D, plant.E, dt=plant.dt)
    ref = pc.design_preview(est, **kw)  # type: ignore[arg-type]
    fast, _ = fast_design(rebuild_problem(template, est), 40.0, warm)
    assert _rel(_gains_row(fast), _gains_row(ref)) <= 1e-10


def test_rebuild_is_build_problem() -> None:
    # route 2: augmentation.build_problem of the estimate
    for form in ("integral", "plain"):
        template = build_problem(SERVO, Q=20, R=1, horizon=7, form=form)  # type: ignore[arg-type]
        est = pc.models.servomechanism(stiffness=2.0, input_gain=-0.8)
        a, b = rebuild_problem(template, est), build_problem(est, Q=20, R=1, horizon=7, form=form)  # type: ignore[arg-type]
        for name in ("Phi", "G", "Psi", "Cz", "Dz", "Hs"):
            np.testing.assert_array_equal(getattr(a, name), getattr(b, name))
        assert a.L == b.L and a.system is est


def test_fast_path_failures_raise_what_design_preview_raises() -> None:
    template = build_problem(SERVO, Q=20, R=1, horizon=7, form="integral")
    # gamma below the estimate's minimum: the same InfeasibleGammaError, with the minimal gamma
    weak = pc.models.servomechanism(input_gain=-0.6)
    with pytest.raises(pc.InfeasibleGammaError) as fast_exc:
        fast_design(rebuild_problem(template, weak), 10.0)
    with pytest.raises(pc.InfeasibleGammaError) as ref_exc:
        pc.design_preview(weak, Q=20, R=1, horizon=7, gamma=10.0)
    assert fast_exc.value.minimal_gamma == pytest.approx(ref_exc.value.minimal_gamma)
    # an estimate whose unstable mode the input cannot reach: the assumption H1 is named
    A = SERVO.A.copy()
    A[0, :] = [1.1, 0, 0, 0]
    B = SERVO.B.copy()
    B[0, 0] = 0.0
    bad = pc.DiscreteSystem(A, B, SERVO.C, SERVO.D, dt=SERVO.dt)
    with pytest.raises(pc.DesignError, match="H1"):
        pc.design_preview(bad, Q=20, R=1, horizon=7)
    with pytest.raises(pc.DesignError, match="H1"):
        fast_design(rebuild_problem(build_problem(SERVO, Q=20, R=1, horizon=7, form="integral"), bad), None)


def test_kronecker_stein_solve_equals_scipy() -> None:
    # route 2: scipy.linalg.solve_discrete_lyapunov (X - F' X F = M)
    rng = np.random.default_rng(0)
    F = 0.3 * rng.standard_normal((5, 5))
    M = rng.standard_normal((5, 5))
    M = M + M.T
    np.testing.assert_allclose(_stein(F, M), sla.solve_discrete_lyapunov(F.T, M), rtol=1e-12, atol=1e-12)


def test_a_run_s_gains_are_design_preview_s_on_the_model_in_force() -> None:
    # every redesign of the run went through the fast path; route 2: design_preview on the recorded
    # model in force
    st = design_self_tuning(SERVO, **DESIGN)
    res = pc.simulate(pc.models.servomechanism(stiffness=2.125), st, SQUARE[:1200])
    ks = np.flatnonzero(res.redesign == 1)
    assert ks.size >= 2
    for k in ks:
        ab = res.model_in_force[k]
        est = pc.DiscreteSystem(ab[:, :4], ab[:, 4:], SERVO.C, SERVO.D, dt=SERVO.dt)
        ref = _gains_row(pc.design_preview(est, **DESIGN))  # type: ignore[arg-type]
        assert _rel(res.gains[k], ref) <= 1e-10


# -- the early check ------------------------------------------------------------------------------------
def _window(A: np.ndarray, B: np.ndarray, rng: np.random.Generator, N: int, noise: float, drive: float = 1.0):
    """A window of x+ = A x + B u, u white of std ``drive`` (0: a hold), white noise on the measured x."""
    x = np.zeros(4)
    X, U = [], []
    for _ in range(N + 1):
        u = drive * rng.standard_normal(1)
        X.append(x.copy())
        U.append(u)
        x = A @ x + B @ u
    Xm = np.array(X) + noise * rng.standard_normal((N + 1, 4))
    phi = np.hstack([Xm[:-1], np.array(U)[:-1]])
    return phi, Xm[1:]


@pytest.mark.parametrize("drive", [1.0, 0.0])
def test_f_test_holds_its_level_under_measurement_noise(drive: float) -> None:
    # H0 (the model in force is the plant, white noise on the measured state), with an exciting
    # input and during a hold (the data are then noise only): the rejection rate at level 0.05 is
    # at most the level (the F distribution), up to Monte Carlo error (3 sigma of 200 draws: 0.046)
    rng = np.random.default_rng(1)
    AB = np.hstack([SERVO.A, SERVO.B])
    p_iv, p_eq = [], []
    for _ in range(200):
        phi, target = _window(SERVO.A, SERVO.B, rng, 40, 0.05, drive)
        p_iv.append(f_test(AB, phi, target, range(4)))
        p_eq.append(f_test(AB, phi, target, range(4), lag=0))
    assert np.mean(np.array(p_iv) < 0.05) <= 0.05 + 0.046
    if drive == 0.0:
        # the same test on the undelayed regressors sees the errors-in-variables correlation of
        # the noise-only data and rejects the true model: why the instruments are delayed
        assert np.mean(np.array(p_eq) < 0.05) > 0.5


def test_f_test_detects_a_mismatch() -> None:
    rng = np.random.default_rng(2)
    true = pc.models.servomechanism(inertia_load=0.5)
    phi, target = _window(true.A, true.B, rng, 40, 0.01)
    assert f_test(np.hstack([SERVO.A, SERVO.B]), phi, target, range(4)) < 1e-6


def test_early_check_shortens_the_learning_transient_under_noise() -> None:
    # load inertia x0.5 (the nominal design diverges on it) with noise 0.01 on y and x: waiting for
    # the full window let the loop grow (whole run about 4.4x the oracle); with the early check the
    # whole run is within the 30 % of the oracle (the fixed design of the true plant)
    true = pc.models.servomechanism(inertia_load=0.5)
    rng = np.random.default_rng(20240)
    noise = {"noise": 0.01 * rng.standard_normal((4000, 1)), "state_noise": 0.01 * rng.standard_normal((4000, 4))}
    oracle = iae(pc.simulate(true, pc.design_preview(true, **DESIGN), SQUARE, **noise))
    late = pc.simulate(true, design_self_tuning(SERVO, **DESIGN, early_check=None), SQUARE, **noise)
    early = pc.simulate(true, design_self_tuning(SERVO, **DESIGN), SQUARE, **noise)
    assert iae(late) > 2.0 * oracle
    assert iae(early) <= 1.3 * oracle
    first = int(np.flatnonzero(early.redesign == 1)[0])
    assert first < 100  # before the 100-sample window is full


def test_a_stable_mismatch_waits_for_the_full_window() -> None:
    # stiffness x0.5: the nominal gains still stabilize the plant; the early checks find the mismatch
    # (code 8: the gains in force stabilize the estimate) and leave the redesign to the full window
    true = pc.models.servomechanism(stiffness=0.625)
    rng = np.random.default_rng(20240)
    noise = {"noise": 0.01 * rng.standard_normal((600, 1)), "state_noise": 0.01 * rng.standard_normal((600, 4))}
    res = pc.simulate(true, design_self_tuning(SERVO, **DESIGN), SQUARE[:600], **noise)
    codes = np.asarray(res.redesign, dtype=int)
    assert (codes[:101] != 1).all() and (codes == 1).any()
    assert (codes[:101] == 8).any()


def test_early_check_leaves_the_nominal_noisy_plant_alone() -> None:
    # 10 noise draws on the design model: no redesign at all, so the run is the fixed controller's
    st = design_self_tuning(SERVO, **DESIGN)
    fixed = pc.design_preview(SERVO, **DESIGN)
    for seed in range(10, 20):
        rng = np.random.default_rng(seed)
        noise = {"noise": 0.01 * rng.standard_normal((1200, 1)), "state_noise": 0.01 * rng.standard_normal((1200, 4))}
        res = pc.simulate(SERVO, st, SQUARE[:1200], **noise)
        assert not (res.redesign == 1).any()
        np.testing.assert_allclose(res.u, pc.simulate(SERVO, fixed, SQUARE[:1200], **noise).u, atol=1e-9)
