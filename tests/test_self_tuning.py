"""The self-tuning preview controller (previewctl.adaptive.self_tuning).

Expected values come from independent computations, never from stored outputs:
- the **oracle**: ``design_preview`` of the true plant (the fixed design a user would make
  knowing the plant), run by the same ``simulate`` on the same plant and reference;
- the **fixed controller** of the design model (the controller the self-tuning one starts
  from), for "never worse" and for "no redesign means the same loop";
- closed forms for the estimators (least squares on noise-free data recovers ``[A B]``
  exactly; the regularized information matrix is bounded below by the prior).
"""

from __future__ import annotations

import numpy as np
import pytest

import previewctl as pc
from previewctl.adaptive.estimation import Parametrization, RegularizedRLS, lookahead_error
from previewctl.adaptive.self_tuning import REDESIGN_CODES, design_self_tuning, redesign_log
from previewctl.runtime import runtime_for

DESIGN = {"Q": 20, "R": 1, "horizon": 7, "gamma": 27.36}
SERVO = pc.models.servomechanism()
#: the issue's reference: a square wave 0/1 of period 200, 4000 samples
SQUARE = np.tile(np.r_[np.zeros(100), np.ones(100)], 20)


def iae(res: pc.SimulationResult, start: int = 0) -> float:
    """sum |y - r| of the true output (noise is on the measurement only)."""
    return float(np.abs(res.y[start:] - res.r[start:]).sum())


@pytest.fixture(scope="module")
def st() -> object:
    return design_self_tuning(SERVO, **DESIGN)


# -- reaching the true plant's optimal controller -----------------------------------------------
# stiffness, load inertia and input gain up and down, and a combined change: mismatches the
# defaults were not tuned on (the development runs used stiffness x2, input gain x0.7, load x2)
MISMATCHES = {
    "stiffness x0.6": {"stiffness": 0.75},
    "stiffness x1.7 (fixed diverges)": {"stiffness": 2.125},
    "load inertia x0.6 (fixed diverges)": {"inertia_load": 0.6},
    "load inertia x1.6": {"inertia_load": 1.6},
    "input gain x0.55 (fixed diverges)": {"input_gain": -0.55},
    "input gain x1.3": {"input_gain": -1.3},
    "combined": {"stiffness": 1.5, "inertia_load": 1.2, "input_gain": -0.85},
}


@pytest.mark.parametrize("name", list(MISMATCHES))
def test_reaches_the_true_plant_s_optimal_controller(st: object, name: str) -> None:
    true = pc.models.servomechanism(**MISMATCHES[name])
    oracle = pc.simulate(true, pc.design_preview(true, **DESIGN), SQUARE)
    res = pc.simulate(true, st, SQUARE)
    # after learning (the last 1000 samples) within 10 % of the oracle, the whole run within 30 %
    assert iae(res, 3000) <= 1.10 * iae(oracle, 3000)
    assert iae(res) <= 1.30 * iae(oracle)
    assert (res.redesign == 1).any()
    assert float(np.abs(res.u).max()) < 10.0


def test_where_the_fixed_design_diverges_it_does_not(st: object) -> None:
    true = pc.models.servomechanism(inertia_load=0.6)
    fixed = pc.simulate(true, pc.design_preview(SERVO, **DESIGN), SQUARE, on_divergence="flag")
    assert fixed.diverged or float(np.abs(fixed.y).max()) > 1e3
    res = pc.simulate(true, st, SQUARE, on_divergence="flag")
    assert not res.diverged and float(np.abs(res.y).max()) < 2.0


def test_the_gains_in_force_become_the_oracle_s(st: object) -> None:
    true = pc.models.servomechanism(input_gain=-0.7)
    res = pc.simulate(true, st, SQUARE)
    from previewctl.adaptive.self_tuning import _gains_row

    oracle = _gains_row(pc.design_preview(true, **DESIGN))
    # least squares on noise-free data of a consistent model is exact but for the prior's pull,
    # of the order w / information (w = prior_weight = 1e-3 against ~1e2 of data): 1e-5 here
    assert np.abs(res.gains[-1] - oracle).max() <= 1e-3 * np.abs(oracle).max()
    np.testing.assert_allclose(res.estimate[-1], np.hstack([true.A, true.B]), atol=1e-5)


# -- never worse --------------------------------------------------------------------------------
def test_on_the_design_model_it_is_the_fixed_controller(st: object) -> None:
    fixed = pc.simulate(SERVO, pc.design_preview(SERVO, **DESIGN), SQUARE)
    res = pc.simulate(SERVO, st, SQUARE)
    assert not (res.redesign == 1).any()
    # the velocity form started at the positional offset is the positional law (round-off)
    np.testing.assert_allclose(res.u, fixed.u, atol=1e-10 * np.abs(fixed.u).max())


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_measurement_noise_on_the_nominal_plant_costs_nothing(st: object, seed: int) -> None:
    rng = np.random.default_rng(seed)
    noise = {"noise": 0.01 * rng.standard_normal((4000, 1)), "state_noise": 0.01 * rng.standard_normal((4000, 4))}
    fixed = pc.simulate(SERVO, pc.design_preview(SERVO, **DESIGN), SQUARE, **noise)
    res = pc.simulate(SERVO, st, SQUARE, **noise)
    assert iae(res) <= 1.05 * iae(fixed)


def test_with_noise_it_still_learns_a_mismatch(st: object) -> None:
    true = pc.models.servomechanism(stiffness=2.125)
    rng = np.random.default_rng(7)
    noise = {"noise": 0.01 * rng.standard_normal((4000, 1)), "state_noise": 0.01 * rng.standard_normal((4000, 4))}
    oracle = pc.simulate(true, pc.design_preview(true, **DESIGN), SQUARE, **noise)
    res = pc.simulate(true, st, SQUARE, **noise)
    assert iae(res, 3000) <= 1.10 * iae(oracle, 3000)


def _drifting_run(design: object, r: np.ndarray) -> float:
    """A user's loop on a plant whose input gain drifts from -1 to -0.5 over the run."""
    rt = runtime_for(design)
    rt.reset()
    x, total, N = np.zeros(4), 0.0, len(r)
    for k in range(N):
        plant = pc.models.servomechanism(input_gain=-1.0 + 0.5 * k / N)
        y = plant.C @ x
        u = rt.step(x, y, r[np.minimum(np.arange(k, k + 8), N - 1), None])
        total += abs(float(y[0]) - r[k])
        x = plant.A @ x + plant.B @ u
        if not np.all(np.abs(x) < 1e6):
            return np.inf
    return total


def test_tracks_a_drifting_plant_better_than_the_fixed_controller(st: object) -> None:
    r = SQUARE[:2400]
    fixed = _drifting_run(pc.design_preview(SERVO, **DESIGN), r)
    adaptive = _drifting_run(st, r)
    assert adaptive < 0.5 * fixed


# -- the input the plant received -----------------------------------------------------------------
def test_it_learns_from_the_saturated_input(st: object) -> None:
    # with |u| <= 1.5 the commanded input is clipped; learning from the command would fit B wrongly
    true = pc.models.servomechanism(input_gain=-0.7)
    res = pc.simulate(true, st, 2.0 * SQUARE, u_min=-1.5, u_max=1.5)
    assert float(np.abs(res.u).max()) <= 1.5 + 1e-12
    np.testing.assert_allclose(res.estimate[-1], np.hstack([true.A, true.B]), atol=1e-5)


def test_a_user_loop_may_report_the_applied_input(st: object) -> None:
    true = pc.models.servomechanism(input_gain=-0.7)
    rt = runtime_for(st)
    rt.reset()
    x, N = np.zeros(4), 1200
    for k in range(N):
        u = rt.step(x, true.C @ x, SQUARE[np.minimum(np.arange(k, k + 8), N - 1), None] * 2.0)
        u = np.clip(u, -1.5, 1.5)
        rt.applied(u)  # type: ignore[attr-defined]
        x = true.A @ x + true.B @ u
    np.testing.assert_allclose(rt.record()["estimate"], np.hstack([true.A, true.B]), atol=1e-5)


# -- H-infinity infeasible on the estimate, the plain form, a parametrized model ---------------------
def test_parametrized_model_estimates_the_physical_parameters() -> None:
    par = Parametrization(
        lambda th: pc.models.servomechanism(stiffness=th[0], inertia_load=th[1], input_gain=th[2]),
        theta0=[1.25, 1.0, -1.0], lower=[0.05, 0.05, -20.0], upper=[20.0, 20.0, -0.05],
        names=["stiffness", "inertia_load", "input_gain"],
    )
    stp = design_self_tuning(SERVO, **DESIGN, model=par)
    true = pc.models.servomechanism(stiffness=1.9, inertia_load=1.3, input_gain=-0.8)
    oracle = pc.simulate(true, pc.design_preview(true, **DESIGN), SQUARE)
    res = pc.simulate(true, stp, SQUARE)
    # within 0.5 %: the prior (w = 1e-3 in relative units) pulls the estimate toward theta0 a little
    np.testing.assert_allclose(res.estimate[-1], [1.9, 1.3, -0.8], rtol=5e-3)
    assert iae(res, 3000) <= 1.02 * iae(oracle, 3000)


def test_plain_form_and_lq() -> None:
    st_lq = design_self_tuning(SERVO, Q=20, R=1, horizon=7, form="plain")
    true = pc.models.servomechanism(input_gain=-0.7)
    oracle = pc.simulate(true, pc.design_preview(true, Q=20, R=1, horizon=7, form="plain"), SQUARE)
    res = pc.simulate(true, st_lq, SQUARE)
    assert np.isnan(res.gamma).all()
    assert iae(res, 3000) <= 1.10 * iae(oracle, 3000)


def test_gamma_margin_rule_when_gamma_is_infeasible_for_the_estimate() -> None:
    # gamma at 1.01 x the design model's minimum is infeasible for a weaker input: the rule keeps
    # the same margin over the estimate's own minimal gamma (checked with minimal_gamma)
    gmin = pc.minimal_gamma(SERVO, Q=20, R=1, horizon=7, rtol=1e-6)
    st_h = design_self_tuning(SERVO, Q=20, R=1, horizon=7, gamma=1.01 * gmin)
    true = pc.models.servomechanism(input_gain=-0.6)
    gmin_true = pc.minimal_gamma(true, Q=20, R=1, horizon=7, rtol=1e-6)
    assert gmin_true > 1.01 * gmin  # the premise: the nominal gamma is infeasible on the true plant
    res = pc.simulate(true, st_h, SQUARE)
    assert (res.redesign == 1).any()
    np.testing.assert_allclose(res.gamma[-1], 1.01 * gmin_true, rtol=1e-3)
    keep = design_self_tuning(SERVO, Q=20, R=1, horizon=7, gamma=1.01 * gmin, gamma_rule="keep")
    res_keep = pc.simulate(true, keep, SQUARE, on_divergence="flag")
    assert (res_keep.redesign == 5).any() and not (res_keep.redesign == 1).any()


def test_records_and_the_log(st: object) -> None:
    true = pc.models.servomechanism(stiffness=2.125)
    res = pc.simulate(true, st, SQUARE[:800])
    assert res.estimate.shape == (800, 4, 5) and res.model_in_force.shape == (800, 4, 5)
    assert res.prediction_error.shape == (800, 4) and res.redesign.shape == (800,)
    assert res.gains.shape == (800, 1, 4 + 1 + 8)
    log = redesign_log(res)
    assert log and all(reason in REDESIGN_CODES.values() for _, reason in log)
    k_first = next(k for k, reason in log if reason == REDESIGN_CODES[1])
    # the model in force changes at the redesign, and its one-step error drops by orders of magnitude
    assert not np.allclose(res.model_in_force[k_first - 1], res.model_in_force[k_first])
    assert np.abs(res.prediction_error[-100:]).max() < 1e-2 * np.abs(res.prediction_error[:k_first]).max()


# -- the estimators -------------------------------------------------------------------------------------
def test_regularized_rls_recovers_a_consistent_model_and_bounds_its_covariance() -> None:
    rng = np.random.default_rng(3)
    theta = rng.standard_normal((3, 4))
    est = RegularizedRLS(np.zeros((3, 4)), forgetting=0.98, prior=1e-6 * np.eye(4))
    for _ in range(200):
        phi = rng.standard_normal(4)
        est.update(phi, theta @ phi)
    np.testing.assert_allclose(est.estimate(), theta, atol=1e-6)
    for _ in range(5000):  # a long hold: the same regressor again and again
        est.update(np.array([1.0, 0, 0, 0]), theta @ np.array([1.0, 0, 0, 0]))
    # H >= H0: the covariance never exceeds the prior's (no wind-up, no burst)
    assert np.linalg.eigvalsh(est.H).min() >= 1e-6 * (1 - 1e-9)
    assert np.all(np.isfinite(est.estimate()))


def test_regularized_rls_in_adopted_storage_is_the_same_estimator() -> None:
    # two estimators fed the same samples, one re-seated into a slice of a stacked array (as the
    # batched self-tuning kernel does): equal estimates bit for bit, the storage written in place
    rng = np.random.default_rng(8)
    theta = rng.standard_normal((2, 3))
    a, b = (RegularizedRLS(np.zeros((2, 3)), forgetting=0.95, prior=1e-3 * np.eye(3)) for _ in range(2))
    stack = np.zeros((2, 5, 3))
    b.adopt(stack[1])
    np.testing.assert_array_equal(stack[1], a.moments)
    for _ in range(30):
        phi = rng.standard_normal(3)
        a.update(phi, theta @ phi)
        b.update(phi, theta @ phi)
    np.testing.assert_array_equal(b.estimate(), a.estimate())
    np.testing.assert_array_equal(stack[1], a.moments)
    np.testing.assert_array_equal(a.increment, (1 - 0.95) * np.vstack([a.H0, a.theta0 @ a.H0]))
    with pytest.raises(ValueError, match=r"storage must have shape \(5, 3\), got \(3, 3\)"):
        b.adopt(np.zeros((3, 3)))


def test_lookahead_error_is_zero_for_the_true_model() -> None:
    rng = np.random.default_rng(4)
    A, B = SERVO.A, SERVO.B
    U = rng.standard_normal((50, 1))
    X = np.zeros((51, 4))
    for k in range(50):
        X[k + 1] = A @ X[k] + B @ U[k]
    assert lookahead_error(A, B, X, U, None, 10, np.ones(4)) < 1e-20
    assert lookahead_error(0.99 * A, B, X, U, None, 10, np.ones(4)) > 1e-6


# -- bad input ---------------------------------------------------------------------------------------------
@pytest.mark.parametrize(
    ("kw", "match"),
    [
        ({"forgetting": 0.0}, "forgetting must be a number in"),
        ({"forgetting": 1.5}, "forgetting must be a number in"),
        ({"redesign_every": 0}, "redesign_every must be an integer >= 1"),
        ({"redesign_every": 2.5}, "redesign_every must be an integer >= 1"),
        ({"window": 10, "lookahead": 10}, "lookahead must be smaller than window"),
        ({"prior_weight": -1.0}, "prior_weight must be a positive number"),
        ({"margin": 1.0}, "margin must be a number in"),
        ({"gamma_rule": "maybe"}, "gamma_rule must be one of"),
        ({"held_rows": [7]}, "held_rows must be state indices"),
        ({"early_check": 0.0}, "early_check must be a significance level in"),
        ({"early_check": 1.5}, "early_check must be a significance level in"),
        ({"early_check": True}, "early_check must be a significance level in"),
        ({"significance": 0.0}, r"significance must be a level in \(0, 1\)"),
        ({"significance": "high"}, r"significance must be a level in \(0, 1\)"),
    ],
)
def test_bad_settings_are_named(kw: dict, match: str) -> None:
    with pytest.raises(ValueError, match=match):
        design_self_tuning(SERVO, **DESIGN, **kw)


def test_a_parametrization_that_does_not_match_the_design_model() -> None:
    par = Parametrization(lambda th: pc.models.servomechanism(stiffness=th[0]), theta0=[2.0])
    with pytest.raises(ValueError, match="differs from the design system"):
        design_self_tuning(SERVO, **DESIGN, model=par)
    other_dt = Parametrization(lambda th: pc.models.servomechanism(stiffness=th[0], dt=0.1), theta0=[1.25])
    with pytest.raises(ValueError, match=r"samples at dt = 0\.1"):
        design_self_tuning(SERVO, **DESIGN, model=other_dt)


def test_a_plant_of_another_size_or_sampling_time_is_refused(st: object) -> None:
    with pytest.raises(ValueError, match=r"dt = 0\.2"):
        pc.simulate(pc.models.servomechanism(dt=0.1), st, SQUARE[:50])
    cart = pc.walking.cart_table(zc=0.8, dt=0.2)
    with pytest.raises(ValueError, match="designed for"):
        pc.simulate(cart, st, SQUARE[:50])


def test_noise_on_the_state_of_a_held_out_chain_never_triggers_a_redesign() -> None:
    # issue 21: a lightly damped 3-mass chain (not tuned on), the exact plant, noise std 0.01 on the
    # measured state. Without the F-test at the full window (significance=None) the in-sample lookahead
    # comparison let an estimate fitted to the noise win in 6 of 10 draws (up to 4.8x the fixed
    # controller's IAE, max |u| 39 against 6); with it no draw redesigns. Reference: the fixed design of
    # the true plant (here the design model itself), run on the same noise.
    from _estimation_plants import chain

    plant = chain()
    r = ((np.arange(1200) // 200) % 2).astype(float)
    fixed = pc.design_preview(plant, Q=10, R=1, horizon=20)
    st = pc.design_self_tuning(plant, Q=10, R=1, horizon=20)
    loose = pc.design_self_tuning(plant, Q=10, R=1, horizon=20, significance=None)
    redesigned_loose = 0
    for seed in range(4):
        noise = pc.NoiseSpec(std=0.01, seed=seed)
        a = pc.simulate(plant, fixed, r, state_noise=noise, start="positional")
        b = pc.simulate(plant, st, r, state_noise=noise, on_divergence="flag")
        assert not np.any(b.extra["redesign"] == 1)
        assert np.abs(b.y - b.r).sum() <= 1.02 * np.abs(a.y - a.r).sum()
        assert np.abs(b.u).max() <= 1.2 * np.abs(a.u).max()
        c = pc.simulate(plant, loose, r, state_noise=noise, on_divergence="flag")
        redesigned_loose += int(np.any(c.extra["redesign"] == 1))
    assert redesigned_loose >= 2  # the control: the test is what keeps the nominal plant untouched
