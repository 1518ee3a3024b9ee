"""Adaptive control (MRAC) and Adaptive Preview Control: laws, Lyapunov, bad input."""

from __future__ import annotations

import importlib.util
from typing import Any

import control
import numpy as np
import pytest

import previewctl as pc

N_STEP = 300
K0_STEP = 25  # the reference steps at t = 5 s, after the start, so the preview sees it coming


def step_reference(n: int = N_STEP, k0: int = K0_STEP) -> np.ndarray:
    r = np.zeros(n)
    r[k0:] = 1.0
    return r


# -- Gamma = 0 is the fixed controller ------------------------------------------------------
@pytest.mark.parametrize("error_model", ["tracking", "nominal"])
@pytest.mark.parametrize("gamma", [None, 27.36])
def test_apc_with_zero_gamma_is_the_fixed_preview_controller(
    servo: pc.DiscreteSystem, error_model: str, gamma: float | None
) -> None:
    # second route: the fixed controller's positional law in PreviewRuntime (the plain loop)
    r = step_reference()
    fixed = pc.design_preview(servo, Q=20, R=1, horizon=7, gamma=gamma)
    apc = pc.design_apc(servo, Q=20, R=1, horizon=7, gamma=gamma, Gamma=0, error_model=error_model)  # type: ignore[arg-type]
    a = pc.simulate(servo, apc, r)
    b = pc.simulate(servo, fixed, r, fast=False)
    np.testing.assert_allclose(a.u, b.u, rtol=0, atol=1e-12)
    np.testing.assert_allclose(a.y, b.y, rtol=0, atol=1e-12)
    assert np.all(a.gains == apc.K0)


def test_apc_plain_form_with_zero_gamma(servo: pc.DiscreteSystem) -> None:
    r = step_reference()
    fixed = pc.design_preview(servo, Q=20, R=1, horizon=7, form="plain")
    apc = pc.design_apc(servo, Q=20, R=1, horizon=7, form="plain", Gamma=0, error_model="nominal")
    np.testing.assert_allclose(pc.simulate(servo, apc, r).u, pc.simulate(servo, fixed, r, fast=False).u, atol=1e-12)


def test_mrac_with_zero_gamma_follows_its_reference_model_exactly(servo: pc.DiscreteSystem) -> None:
    # the default reference model (12) is the nominal closed loop: A_m = A + B Kx*, B_m = B Kr*,
    # so on the nominal plant x(k) = x_m(k): the model error is zero at every step
    mrac = pc.design_mrac(servo, Q=20, R=1, Gamma=0)
    res = pc.simulate(servo, mrac, np.ones(200))
    assert np.abs(res.ePe).max() < 1e-24
    # Kx* is the LQ gain: another library on the same data
    K, _, _ = control.dlqr(servo.A, servo.B, servo.C.T @ (20 * servo.C), np.eye(1))
    np.testing.assert_allclose(mrac.block(mrac.K0, "x"), -K, rtol=1e-9)
    # Kr* gives unit DC gain: y -> r
    assert res.y[-1, 0] == pytest.approx(1.0, abs=1e-6)


# -- matched uncertainty: the normalized law -------------------------------------------------
def matched_plants(servo: pc.DiscreteSystem) -> list[pc.DiscreteSystem]:
    theta = np.array([[0.3, -0.2, 0.1, 0.05]])  # A_t = A + B theta: in the range of B (matched)
    return [servo.with_matrices(B=0.6 * servo.B), servo.with_matrices(A=servo.A + servo.B @ theta)]


@pytest.mark.parametrize("which", [0, 1])
def test_mrac_normalized_law_converges_and_its_lyapunov_function_never_increases(
    servo: pc.DiscreteSystem, which: int
) -> None:
    true = matched_plants(servo)[which]
    mrac = pc.design_mrac(servo, Q=20, R=1, Gamma=10.0).with_plant(true)
    r = np.sign(np.sin(np.arange(6000) * 2 * np.pi / 400))  # a square wave: persistently exciting
    res = pc.simulate(true, mrac, r)
    # the law's own certificate: tr(phi Gamma^+ phi') is non-increasing (laws.py, proved for mu in (0, 2))
    v = res.lyapunov_parameter
    assert np.all(np.diff(v) <= 1e-12 * v[0])
    assert v[-1] < 1e-4 * v[0]
    # the model error goes to zero: its peak per period of the square wave falls by 1e5
    per_period = res.ePe.reshape(-1, 400).max(axis=1)
    assert per_period[0] > 1e-3
    assert per_period[-1] < 1e-5 * per_period[0]


def test_mrac_ideal_gains_of_an_input_gain_mismatch(servo: pc.DiscreteSystem) -> None:
    # closed form: with B_t = 0.6 B the ideal gains are K0 / 0.6
    true = servo.with_matrices(B=0.6 * servo.B)
    mrac = pc.design_mrac(servo, Q=20, R=1, Gamma=1.0).with_plant(true)
    np.testing.assert_allclose(mrac.ideal_gains, mrac.K0 / 0.6, rtol=1e-10)


def test_paper_law_lyapunov_function_can_increase(servo: pc.DiscreteSystem) -> None:
    # eq (15) as printed: the terms quadratic in phi are not dominated; (24) increases at some
    # steps and the condition (14) is violated there (reported, not hidden)
    true = servo.with_matrices(B=0.6 * servo.B)
    mrac = pc.design_mrac(servo, Q=20, R=1, Gamma=1.0, law="paper").with_plant(true)
    res = pc.simulate(true, mrac, np.ones(2000))
    assert np.sum(np.diff(res.lyapunov) > 1e-12) > 0
    assert np.nansum(res.condition14_ok == 0) > 0
    assert np.isnan(res.condition14_ok[0])


def test_projection_keeps_gains_in_the_ball(servo: pc.DiscreteSystem) -> None:
    true = servo.with_matrices(B=0.5 * servo.B)
    M = 0.5
    mrac = pc.design_mrac(servo, Q=20, R=1, Gamma=5.0, projection=M)
    res = pc.simulate(true, mrac, np.sign(np.sin(np.arange(2000) * 2 * np.pi / 300)))
    D = res.gains - mrac.K0
    size = np.sqrt(np.einsum("kij,jl,kil->k", D, mrac.law.Gamma_pinv, D))
    assert size.max() <= M * (1 + 1e-12)
    assert size.max() > 0.9 * M  # the bound is active in this run


def test_apc_nominal_reference_on_matched_mismatch(servo: pc.DiscreteSystem) -> None:
    # the nominal preview closed loop as the reference model: with an input gain of 0.7 and all
    # gains adapted, the model error vanishes and the certificate never increases
    true = servo.with_matrices(B=0.7 * servo.B)
    apc = pc.design_apc(servo, Q=20, R=1, horizon=7, Gamma=0.2, error_model="nominal", adapt="all").with_plant(true)
    np.testing.assert_allclose(apc.ideal_gains, apc.K0 / 0.7, rtol=1e-10)
    r = np.sign(np.sin(np.arange(6000) * 2 * np.pi / 300))
    res = pc.simulate(true, apc, r)
    v = res.lyapunov_parameter
    assert np.all(np.diff(v) <= 1e-12 * v[0])
    # model following is reached (the per-period peak of E'PE falls by 1e2) although the 13
    # gains do not all converge: the window of a square wave is not persistently exciting
    per_period = res.ePe.reshape(-1, 300).max(axis=1)
    assert per_period[-1] < 1e-2 * per_period[0]


def test_apc_nominal_on_the_nominal_plant_does_not_adapt(servo: pc.DiscreteSystem) -> None:
    # why the nominal closed loop cannot be the paper's reference model: zero model error
    apc = pc.design_apc(servo, Q=20, R=1, horizon=7, gamma=27.36, Gamma=10.0, error_model="nominal")
    res = pc.simulate(servo, apc, step_reference())
    assert np.abs(res.gains - apc.K0).max() < 1e-12
    assert np.abs(res.ePe).max() < 1e-20


def test_apc_tracking_reduces_overshoot_on_the_nominal_servo(servo: pc.DiscreteSystem) -> None:
    # the default reference model (the ideal servo) changes the nominal step response: lower
    # overshoot and IAE than the fixed H-infinity preview controller (the paper's Table 1 trend), with
    # the paper's settings (a ball of the gains' own size, mu = 1: the safe defaults barely move it)
    r = step_reference()
    fixed = pc.simulate(servo, pc.design_preview(servo, Q=20, R=1, horizon=7, gamma=27.36), r)
    apc = pc.simulate(servo, pc.design_apc(servo, Q=20, R=1, horizon=7, gamma=27.36, Gamma=0.01,
                                           **pc.adaptive.design.PAPER_APC), r)
    mf = pc.step_metrics(fixed.t, fixed.y[:, 0], reference=fixed.r[:, 0])
    ma = pc.step_metrics(apc.t, apc.y[:, 0], reference=apc.r[:, 0])
    assert ma.overshoot_pct < mf.overshoot_pct - 1.0
    assert ma.iae < mf.iae
    assert abs(apc.e[-1, 0]) < 1e-6  # integral action kept: no steady-state error
    assert "lyapunov" not in apc.extra  # no ideal gains for the ideal servo


def test_with_plant_rejects_unmatched_mismatch(servo: pc.DiscreteSystem) -> None:
    # a stiffer spring changes the load's row of A, which B does not reach
    mrac = pc.design_mrac(servo, Q=20, R=1, Gamma=1.0)
    with pytest.raises(pc.DesignError, match="not matched"):
        mrac.with_plant(pc.models.servomechanism(stiffness=2.0))
    apc = pc.design_apc(servo, Q=20, R=1, horizon=7, Gamma=1.0)
    with pytest.raises(pc.DesignError, match="tracking reference model has no ideal gains"):
        apc.with_plant(servo)


# -- noise: drift and its cures -----------------------------------------------------------------
NOISY_STEPS = 100_000  # the issue asks for long runs; >= 5000 steps run compiled


def deviation_from_nominal(plant: pc.DiscreteSystem, **kw: float) -> tuple[np.ndarray, pc.SimulationResult]:
    # MRAC on the scalar plant x+ = 0.9 x + 0.5 u, constant reference, noise on the measured state
    design = pc.DiscreteSystem(0.9, 0.5, 1.0, dt=1.0)
    mrac = pc.design_mrac(design, Q=1, R=1, Gamma=2.0, **kw)
    res = pc.simulate(plant, mrac, np.ones(NOISY_STEPS), state_noise=pc.NoiseSpec(std=0.05, seed=7))
    return np.linalg.norm((res.gains - mrac.K0).reshape(NOISY_STEPS, -1), axis=1), res


def test_pure_law_drifts_under_noise_and_sigma_or_dead_zone_bound_it() -> None:
    nominal = pc.DiscreteSystem(0.9, 0.5, 1.0, dt=1.0)
    # the plant is the design model, so the ideal gains are the initial ones: any move is drift
    pure, _ = deviation_from_nominal(nominal)
    sigma, _ = deviation_from_nominal(nominal, sigma=1e-2)
    dead, _ = deviation_from_nominal(nominal, dead_zone=0.2)
    assert pure[-1] > 1.0  # the gains wandered far from the right ones on noise alone
    assert sigma.max() < 0.25 * pure.max()  # leakage holds them near K0
    assert dead.max() == 0.0  # the noise stays inside the dead zone


def test_dead_zone_still_adapts_to_a_real_mismatch() -> None:
    # input gain half the design's (ideal gains 2 K0, closed form), square-wave reference, noise
    design = pc.DiscreteSystem(0.9, 0.5, 1.0, dt=1.0)
    true = pc.DiscreteSystem(0.9, 0.25, 1.0, dt=1.0)
    r = np.sign(np.sin(np.arange(NOISY_STEPS) * 2 * np.pi / 100))
    noise = pc.NoiseSpec(std=0.05, seed=7)
    mrac = pc.design_mrac(design, Q=1, R=1, Gamma=2.0, dead_zone=0.1)
    fixed = pc.simulate(true, pc.design_mrac(design, Q=1, R=1, Gamma=0), r, state_noise=noise)
    res = pc.simulate(true, mrac, r, state_noise=noise)
    assert res.ePe[-1000:].mean() < 0.25 * fixed.ePe[-1000:].mean()
    ideal = 2 * mrac.K0
    assert np.linalg.norm(res.gains[-1] - ideal) < 0.3 * np.linalg.norm(mrac.K0 - ideal)


# -- bad input --------------------------------------------------------------------------------
def test_bad_gamma_shapes_and_signs(servo: pc.DiscreteSystem) -> None:
    with pytest.raises(pc.ShapeError, match=r"Gamma must be a scalar or a square matrix of the regressor's size \(5 x 5\)"):
        pc.design_mrac(servo, Q=20, R=1, Gamma=np.eye(3))
    with pytest.raises(pc.ShapeError, match="Gamma must be a non-negative"):
        pc.design_mrac(servo, Q=20, R=1, Gamma=-1.0)
    with pytest.raises(pc.ShapeError, match="positive semi-definite"):
        pc.design_mrac(servo, Q=20, R=1, Gamma=np.diag([1.0, 1, 1, 1, -1]))
    with pytest.raises(pc.ShapeError, match="zero outside the adapted block"):
        pc.design_apc(servo, Q=20, R=1, horizon=7, Gamma=np.eye(13))
    # the preview block alone (8 x 8) is accepted
    pc.design_apc(servo, Q=20, R=1, horizon=7, Gamma=np.eye(8))


@pytest.mark.parametrize(
    ("kw", "match"),
    [
        ({"sigma": -0.1}, "sigma must be a non-negative"),
        ({"dead_zone": -1.0}, "dead_zone must be a non-negative"),
        ({"projection": 0.0}, "projection must be a positive radius"),
        ({"step": 2.0}, r"step must be in \(0, 2\) for the normalized law"),
        ({"law": "mit"}, r"law must be one of \('paper', 'normalized'\)"),
    ],
)
def test_bad_law_options(servo: pc.DiscreteSystem, kw: dict, match: str) -> None:
    with pytest.raises(ValueError, match=match):
        pc.design_mrac(servo, Q=20, R=1, Gamma=1.0, **kw)


def test_non_schur_reference_model(servo: pc.DiscreteSystem) -> None:
    with pytest.raises(pc.DesignError, match=r"reference model is not Schur stable \(spectral radius of A_m = 1\.1"):
        pc.design_mrac(servo, Q=20, R=1, Gamma=1.0, reference_model=(1.1 * np.eye(4), np.ones((4, 1))))
    with pytest.raises(pc.ShapeError, match=r"A_m must have shape 4 x 4"):
        pc.design_mrac(servo, Q=20, R=1, Gamma=1.0, reference_model=(np.eye(3), np.ones((4, 1))))


def test_bad_apc_options(servo: pc.DiscreteSystem) -> None:
    with pytest.raises(pc.DesignError, match=r"error_model='tracking' .* needs form='integral'"):
        pc.design_apc(servo, Q=20, R=1, horizon=7, Gamma=1.0, form="plain")
    with pytest.raises(ValueError, match=r"adapt must be one of \('preview', 'all'\)"):
        pc.design_apc(servo, Q=20, R=1, horizon=7, Gamma=1.0, adapt="gains")  # type: ignore[arg-type]
    with pytest.raises(ValueError, match=r"error_model must be one of \('tracking', 'nominal'\), got 'ideal'"):
        pc.design_apc(servo, Q=20, R=1, horizon=7, Gamma=1.0, error_model="ideal")  # type: ignore[arg-type]


def test_the_former_reference_keyword_still_works_with_a_warning(servo: pc.DiscreteSystem) -> None:
    # design_apc(reference=...) was renamed error_model= (a reference is the signal): the old
    # keyword gives the same controller as the new one (second route: the new keyword)
    new = pc.design_apc(servo, Q=20, R=1, horizon=7, Gamma=0.1, error_model="nominal")
    with pytest.warns(DeprecationWarning, match=r"design_apc\(reference=\.\.\.\) is now design_apc\(error_model") as rec:
        old = pc.design_apc(servo, Q=20, R=1, horizon=7, Gamma=0.1, reference="nominal")
    assert rec[0].filename == __file__  # the warning points at the caller's line
    assert old.error_model == new.error_model == "nominal"
    np.testing.assert_array_equal(old.K0, new.K0)
    np.testing.assert_array_equal(old.A_m, new.A_m)
    with pytest.warns(DeprecationWarning, match="AdaptiveController.reference is now"):
        assert new.reference == "nominal"
    with pytest.raises(ValueError, match=r"error_model='nominal' and its former name reference='tracking'"), \
            pytest.warns(DeprecationWarning, match="is now design_apc"):
        pc.design_apc(servo, Q=20, R=1, horizon=7, Gamma=0.1, error_model="nominal", reference="tracking")


def test_runtime_rejects_bad_windows(servo: pc.DiscreteSystem) -> None:
    rt = pc.design_apc(servo, Q=20, R=1, horizon=7, Gamma=1.0).runtime()
    with pytest.raises(ValueError, match=r"r_window must have shape \(8, 1\)"):
        rt.step(np.zeros(4), np.zeros(1), np.zeros((7, 1)))


def test_auto_projection_keeps_the_tracking_apc_bounded(servo: pc.DiscreteSystem) -> None:
    # the tracking model has no ideal gain and no Lyapunov function: with an input gain 1.5 times
    # the design's, the unprojected preview gains grow with alternating sign until the state
    # diverges; the default projection bounds them, and with fixed stable feedback (adapt="preview")
    # bounded gains mean a bounded loop
    true = servo.with_matrices(B=1.5 * servo.B)
    r = step_reference()
    # (with the law's full step mu = 1; the default mu = 0.25 does not diverge here)
    free = pc.design_apc(servo, Q=20, R=1, horizon=7, gamma=27.36, Gamma=0.125, projection=None, step=1.0)
    assert pc.simulate(true, free, r, on_divergence="flag").diverged
    # projection="gains": the ball of radius c |K0a| (c = projection_fraction; 1 = the gains' own size)
    # in the Gamma^+ norm: for Gamma = g I that is the radius c |K0a|_F / sqrt(g) (closed form)
    for c in (0.02, 1.0):
        apc = pc.design_apc(servo, Q=20, R=1, horizon=7, gamma=27.36, Gamma=0.125, projection="gains",
                            projection_fraction=c, step=1.0)
        K0a = apc.block(apc.K0, "r")
        assert apc.law.projection == pytest.approx(c * np.linalg.norm(K0a) / np.sqrt(0.125))
        res = pc.simulate(true, apc, r, on_divergence="flag")
        assert not res.diverged
        D = apc.block(res.gains - apc.K0, "r")
        assert np.linalg.norm(D, axis=(1, 2)).max() <= c * np.linalg.norm(K0a) * (1 + 1e-12)
        assert abs(res.e[-1, 0]) < 1e-3
    # all gains adapted towards the nominal loop keeps the Lyapunov argument: no projection by default;
    # preview gains only (the default adapt) get the ball with either model
    nominal_all = pc.design_apc(servo, Q=20, R=1, horizon=7, Gamma=0.1, error_model="nominal", adapt="all")
    assert nominal_all.law.projection is None
    assert pc.design_apc(servo, Q=20, R=1, horizon=7, Gamma=0.1, error_model="nominal").law.projection is not None


def test_user_loop_updating_x_in_place(servo: pc.DiscreteSystem) -> None:
    # a user's loop that updates the state array in place must give the same controls as one that
    # builds a new array each step (the tracking model keeps x(k-1))
    apc = pc.design_apc(servo, Q=20, R=1, horizon=7, gamma=27.36, Gamma=0.125)
    r = step_reference(80)
    out = []
    for inplace in (False, True):
        rt = apc.runtime()
        x = np.zeros(4)
        us = []
        for k in range(80):
            idx = np.minimum(np.arange(k, k + 8), 79)
            u = rt.step(x, servo.C @ x, r[idx, None])
            us.append(u.copy())
            if inplace:
                x[:] = servo.A @ x + servo.B @ u
            else:
                x = servo.A @ x + servo.B @ u
        out.append(np.array(us))
    np.testing.assert_array_equal(out[0], out[1])


@pytest.mark.xdist_group("numba")  # compiles the numba kernels: in the one worker that does
def test_long_runs_use_the_compiled_loop_with_the_same_numbers(servo: pc.DiscreteSystem) -> None:
    # simulate(kernel="numba") runs the compiled adaptive kernel (numba);
    # second route: the plain runtime loop (fast=False)
    pytest.importorskip("numba")
    apc = pc.design_apc(servo, Q=20, R=1, horizon=7, gamma=27.36, Gamma=0.125)
    r = np.sign(np.sin(np.arange(5000) * 2 * np.pi / 200))
    true = servo.with_matrices(B=0.8 * servo.B)
    fast = pc.simulate(true, apc, r, kernel="numba")
    slow = pc.simulate(true, apc, r, fast=False)
    np.testing.assert_allclose(fast.u, slow.u, rtol=0, atol=1e-12 * np.abs(slow.u).max())
    np.testing.assert_allclose(fast.gains, slow.gains, rtol=0, atol=1e-12 * np.abs(slow.gains).max())


def test_simulate_rejects_an_adaptive_design_for_another_plant(servo: pc.DiscreteSystem) -> None:
    apc = pc.design_apc(servo, Q=20, R=1, horizon=7, Gamma=0.1)
    other_dt = pc.models.servomechanism(dt=0.1)
    with pytest.raises(ValueError, match=r"designed for dt = 0\.2, the plant samples at 0\.1"):
        pc.simulate(other_dt, apc, np.ones(50))
    heli = pc.models.helicopter()
    with pytest.raises(ValueError, match=r"the controller has m = 1 inputs, the plant m = 2"):
        pc.simulate(heli, apc, np.ones((50, 2)))


# -- the lean step: the usual case written out, the same numbers as the general step ------------
@pytest.mark.parametrize(
    "make",
    [
        lambda s: pc.design_apc(s, Q=20, R=1, horizon=7, gamma=27.36, Gamma=0.05),
        lambda s: pc.design_apc(s, Q=20, R=1, horizon=7, Gamma=0.05, error_model="nominal", adapt="all",
                                sigma=1e-3),
        lambda s: pc.design_apc(s, Q=20, R=1, horizon=5, Gamma=5.0, projection=0.05),  # the ball binds
        lambda s: pc.design_mrac(s, Q=20, R=1, Gamma=1.0),
    ],
    ids=["apc-tracking", "apc-nominal-sigma", "apc-projected", "mrac"],
)
def test_the_lean_step_equals_the_general_step(servo: pc.DiscreteSystem, make: Any) -> None:
    # second route: the same runtime fed lists, which take the general step (the full checks and
    # AdaptationLaw.increment); float64 arrays take the lean one. Same arithmetic, so equal exactly.
    design = make(servo)
    true = pc.models.servomechanism(input_gain=-0.8)  # the nominal input gain is -1
    h1 = design.horizon + 1
    r = np.r_[np.zeros(10), np.ones(150), 0.5 * np.ones(100)]
    R = np.array([r[min(k + i, len(r) - 1)] for k in range(len(r)) for i in range(h1)]).reshape(len(r), h1, 1)
    runs = []
    for as_list in (False, True):
        rt = design.runtime()
        assert rt._lean
        x, us, Ks = np.zeros(4), [], []
        for k in range(len(r)):
            y = true.C @ x
            u = rt.step(x.tolist(), y.tolist(), R[k].tolist()) if as_list else rt.step(x, y, R[k])
            us.append(u)
            Ks.append(rt.gains)
            x = true.A @ x + true.B @ u
        runs.append((np.array(us), np.array(Ks)))
    (u_lean, K_lean), (u_gen, K_gen) = runs
    assert np.abs(K_gen - K_gen[0]).max() > 1e-6  # the gains moved: the update is exercised
    np.testing.assert_array_equal(u_lean, u_gen)
    np.testing.assert_array_equal(K_lean, K_gen)


needs_numba = pytest.mark.skipif(importlib.util.find_spec("numba") is None, reason="numba is not installed")


@pytest.mark.xdist_group("numba")  # compiles the numba kernels: in the one worker that does
@needs_numba
@pytest.mark.parametrize(
    "make",
    [
        lambda s: pc.design_apc(s, Q=20, R=1, horizon=7, gamma=27.36, Gamma=0.05),
        lambda s: pc.design_apc(s, Q=20, R=1, horizon=5, Gamma=5.0, projection=0.05, sigma=1e-3),
        lambda s: pc.design_apc(s, Q=20, R=1, horizon=7, gamma=27.36, Gamma=0.05, error_model="nominal",
                                adapt="all"),
        lambda s: pc.design_apc(s, Q=20, R=1, horizon=7, form="plain", Gamma=0.05, error_model="nominal"),
        lambda s: pc.design_mrac(s, Q=20, R=1, Gamma=1.0),
    ],
    ids=["apc-tracking", "apc-projected-leaky", "apc-nominal", "apc-plain", "mrac"],
)
def test_the_compiled_step_agrees_with_the_numpy_step(servo: pc.DiscreteSystem, make: Any) -> None:
    # second route: the same runtime without compile() (the numpy lean step, itself equal to the general
    # step); other summation order, so equal to round-off. Mid-run, one sample through the general step
    # (lists) and a reset: the compiled runtime carries on from the same state
    design = make(servo)
    true = pc.models.servomechanism(input_gain=-0.8)
    h1 = design.horizon + 1
    r = np.r_[np.zeros(10), np.ones(150), 0.5 * np.ones(100)]
    R = np.array([r[min(k + i, len(r) - 1)] for k in range(len(r)) for i in range(h1)]).reshape(len(r), h1, 1)
    runs = []
    for compiled in (False, True):
        rt = design.runtime()
        if compiled:
            assert rt.compile()
        rows = []
        for _ in range(2):  # the second run after reset()
            rt.reset()
            x = np.zeros(4)
            for k in range(len(r)):
                y = true.C @ x
                u = rt.step(x.tolist(), y.tolist(), R[k].tolist()) if k == 100 else rt.step(x, y, R[k])
                rows.append(np.r_[u, rt.gains.ravel(), rt.record()["ePe"]])
                x = true.A @ x + true.B @ u
        runs.append(np.array(rows))
    numpy_run, compiled_run = runs
    assert np.abs(numpy_run[:, 1:-1] - numpy_run[0, 1:-1]).max() > 1e-3  # the gains moved
    np.testing.assert_allclose(compiled_run, numpy_run, rtol=0, atol=1e-11 * np.abs(numpy_run).max())


def test_compile_declines_what_it_does_not_cover(servo: pc.DiscreteSystem) -> None:
    # the paper's law and disturbance preview keep the numpy step (compile() says False)
    paper = pc.design_apc(servo, Q=20, R=1, horizon=7, Gamma=0.01, law="paper").runtime()
    assert paper.compile() is False
    sE = pc.DiscreteSystem(servo.A, servo.B, servo.C, E=servo.B, dt=servo.dt)
    dist = pc.design_apc(sE, Q=20, R=1, horizon=7, Gamma=0.01, preview_disturbance=True).runtime()
    assert dist.compile() is False
