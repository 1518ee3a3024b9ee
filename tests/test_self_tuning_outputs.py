"""The self-tuning preview controller from outputs (``design_self_tuning(..., estimator=est)``, issue 21 item 4).

Expected values: the anchored coordinates against the transfer function's own coefficients (closed form:
``b / (z^2 + a z)`` has ``theta = [a, 0, 0, b]``) and the ARX difference equation's impulse response; the IV
estimate against the true plant's coefficients, least squares on the same data shown biased; the runtime
against the fixed output-feedback controller ``design_preview(..., estimator=est)`` (equal until a
redesign); the loop check and the step-peak check against ``controllers.output_feedback.loop_matrix`` and
``pc.simulate``; a mismatch against the output-feedback design of the true plant (the oracle).
The 20-draw measurement of the issue is ``examples/output_self_tuning_study.py``.
"""

from __future__ import annotations

from typing import Any

import control as ct
import numpy as np
import pytest
from _estimation_plants import iae, runs_as_fixed, square, study_filter

import previewctl as pc
from previewctl.adaptive.io_estimation import IVEstimator, anchor
from previewctl.adaptive.output_tuning import OutputSelfTuningController, loop_radius, step_peak

DT = 0.1
NOMINAL = pc.DiscreteSystem.from_control(ct.tf([1.0], [1.0, 0.8, 0.0], DT))
GAIN07 = pc.DiscreteSystem.from_control(ct.tf([0.7], [1.0, 0.8, 0.0], DT))
DESIGN = {"Q": 10.0, "R": 1.0, "horizon": 10}


# -- the anchored coordinates (I6)-(I7) ------------------------------------------------------------
def test_the_transfer_functions_coefficients_in_closed_form() -> None:
    # b / (z^2 + 0.8 z): y(k) + 0.8 y(k-1) = b u(k-2)
    np.testing.assert_allclose(anchor(NOMINAL).theta0, [0.8, 0.0, 0.0, 1.0], atol=1e-12)
    np.testing.assert_allclose(anchor(GAIN07).theta0, [0.8, 0.0, 0.0, 0.7], atol=1e-12)
    an = anchor(NOMINAL)
    assert an.realize(an.theta0) is NOMINAL  # the design model itself
    # the true plant's coefficients give a model with the true plant's transfer function, in the design
    # model's coordinates: C unchanged, the gain error moved to B
    m = an.realize(anchor(GAIN07).theta0)
    np.testing.assert_array_equal(m.C, NOMINAL.C)
    np.testing.assert_allclose(m.A, NOMINAL.A, atol=1e-14)
    np.testing.assert_allclose(m.B, 0.7 * NOMINAL.B, atol=1e-14)


@pytest.mark.parametrize("system", [pc.models.servomechanism(), NOMINAL,
                                    pc.DiscreteSystem.from_continuous([[0, 1.0], [2.0, 0]], [[0], [1.0]],
                                                                      [[1.0, 0]], dt=0.05)])
def test_a_realized_model_has_the_arx_impulse_response(system: pc.DiscreteSystem) -> None:
    an = anchor(system)
    n = system.n
    rng = np.random.default_rng(3)
    theta = an.theta0 * (1 + 0.1 * rng.standard_normal(2 * n)) + 0.01 * rng.standard_normal(2 * n)
    m = an.realize(theta)
    # the difference equation (I1) driven by a unit impulse: g(k) = -sum a_i g(k-i) + b_k
    a, b = theta[:n], theta[n:]
    g = np.zeros(30)
    for k in range(1, 30):
        g[k] = -sum(a[i - 1] * g[k - i] for i in range(1, min(k, n) + 1)) + (b[k - 1] if k <= n else 0.0)
    markov = [0.0] + [float((m.C @ np.linalg.matrix_power(m.A, k - 1) @ m.B)[0, 0]) for k in range(1, 30)]
    np.testing.assert_allclose(markov, g, rtol=1e-8, atol=1e-10 * np.abs(g).max())
    # the design model's own impulse response from theta0
    np.testing.assert_allclose(an.realize(an.theta0 + 0.0).A, system.A)


# -- the estimate (I3)-(I5): consistent under output noise in closed loop, least squares is not ------
def _closed_loop_data(seed: int, steps: int, std: float) -> tuple[np.ndarray, np.ndarray, np.ndarray,
                                                                   np.ndarray]:
    est = study_filter(NOMINAL)
    fixed = pc.design_preview(NOMINAL, **DESIGN, estimator=est)
    r = square(steps)
    res = pc.simulate(GAIN07, fixed, r, noise=pc.NoiseSpec(std=std, seed=seed), start="positional")
    # the instruments (I2): the noise-free loop of the model in force (the design model) under the same law
    sim = pc.simulate(NOMINAL, fixed, r, start="positional")
    return res.y_measured[:, 0], res.u[:, 0], sim.y[:, 0], sim.u[:, 0]


def _estimates(y: np.ndarray, u: np.ndarray, ys: np.ndarray, us: np.ndarray) -> tuple[Any, np.ndarray]:
    iv = IVEstimator(2, 4, 1.0)
    for k in range(y.size):
        if k >= 2:
            iv.update(float(y[k]), np.array([-ys[k - 1], -ys[k - 2], us[k - 1], us[k - 2]]))
        else:
            iv.update(float(y[k]), np.full(4, np.nan))
        iv.applied(float(u[k]))
    # plain least squares of (I1) on the same samples
    Phi = np.column_stack([-y[1:-1], -y[:-2], u[1:-1], u[:-2]])
    ls = np.linalg.lstsq(Phi, y[2:], rcond=None)[0]
    return iv.estimate(), ls


def test_iv_is_consistent_where_least_squares_is_biased_in_closed_loop() -> None:
    truth = anchor(GAIN07).theta0
    chi_iv, chi_ls = [], []
    for seed in range(5):
        iv, ls = _estimates(*_closed_loop_data(seed, 1500, 0.05))
        assert iv is not None
        chi_iv.append(iv.chi2(truth))   # the true plant, tested with the IV covariance: chi2 with 4 dof
        chi_ls.append(iv.chi2(ls))      # least squares on the same data, in the same metric
    # E chi2_4 = 4; the mean of 5 draws has std 1.26: the bound 9 is 4 standard deviations
    assert np.mean(chi_iv) < 9.0, chi_iv
    # least squares: output noise in the regressors (errors in variables) biases it; the data reject it
    # at 1 % (chi2_4 above 13.28) in every draw, and it is several times further than the IV estimate
    assert np.min(chi_ls) > 13.28 and np.mean(chi_ls) > 4 * np.mean(chi_iv), (chi_ls, chi_iv)


# -- the runtime ----------------------------------------------------------------------------------
@pytest.mark.parametrize(("form", "est_form"), [("integral", "current"), ("plain", "predictor")])
def test_without_a_redesign_it_is_the_fixed_output_feedback_controller(form: str, est_form: str) -> None:
    est = study_filter(NOMINAL, form=est_form)
    # the self-tuning runtime's error sum reads the measured y: the fixed controller that sums y, not the
    # default's filtered sum (docs/estimation.md section 5a)
    fixed = pc.estimator.with_estimator(pc.design_preview(NOMINAL, **DESIGN, form=form), est,
                                        integrate="measurement")
    st = pc.design_self_tuning(NOMINAL, **DESIGN, form=form, estimator=est)
    assert isinstance(st, OutputSelfTuningController)
    r = square(1200)
    noise = pc.NoiseSpec(std=0.01, seed=4)
    b = runs_as_fixed(NOMINAL, fixed, st, r, noise)
    # every check was skipped: too few data, no evidence, or a gate (a false rejection at 1 % is refused
    # by the robust-stability or the input check)
    assert set(np.unique(b.redesign).astype(int)) <= {0, 6, 9, 10, 11}


def test_simulate_never_hands_it_the_state() -> None:
    st = pc.design_self_tuning(NOMINAL, **DESIGN, estimator=study_filter(NOMINAL))
    rt = st.runtime()
    seen = []
    step = rt.step

    def spy(x: Any, y: Any, r_window: Any, d_window: Any = None) -> Any:
        seen.append(x)
        return step(x, y, r_window, d_window)

    rt.step = spy  # type: ignore[method-assign]
    pc.simulate(NOMINAL, rt, np.ones(50), noise=pc.NoiseSpec(std=0.01, seed=1))
    assert len(seen) == 50 and all(x is None for x in seen)
    u = st.runtime().step(None, np.zeros(1), np.ones((DESIGN["horizon"] + 1, 1)))
    assert u.shape == (1,)


def test_it_learns_the_gain_a_transfer_function_puts_in_c() -> None:
    # the case: the state self-tuning controller never redesigns here (the gain is in C)
    est = study_filter(NOMINAL)
    st = pc.design_self_tuning(NOMINAL, **DESIGN, estimator=est)
    oracle = pc.design_preview(GAIN07, **DESIGN, estimator=study_filter(GAIN07))
    r = square(2000)
    noise = pc.NoiseSpec(std=0.01, seed=7)
    rs = pc.simulate(GAIN07, st, r, noise=noise)
    ro = pc.simulate(GAIN07, oracle, r, noise=noise, start="positional")
    assert np.any(rs.redesign == 1)
    assert iae(rs, r, 1500) <= 1.10 * iae(ro, r, 1500)
    # the model in force has the true plant's DC gain, 0.7 / (1 + 0.8)
    th = rs.model_in_force[-1]
    assert th[2:].sum() / (1 + th[:2].sum()) == pytest.approx(0.7 / 1.8, rel=0.03)
    log = pc.adaptive.redesign_log(rs)
    assert any(reason.startswith("redesigned") for _, reason in log)


# -- the gates: the loop check and the peak input, against independent routes ----------------------
@pytest.mark.parametrize("est_form", ["current", "predictor"])
def test_the_robust_stability_check_is_the_true_loops_radius(est_form: str) -> None:
    from previewctl.controllers.output_feedback import loop_matrix

    servo = pc.models.servomechanism()
    ctrl = pc.design_preview(servo, Q=20, R=1, horizon=7)
    est = pc.design_kalman(servo, W=1e-2, V=1e-4, G=servo.B, form=est_form)
    for plant in (servo, pc.models.servomechanism(input_gain=-1.5), pc.models.servomechanism(stiffness=0.6)):
        F = loop_matrix(pc.estimator.with_estimator(ctrl, est, integrate="measurement"), plant)  # sums y
        expected = float(np.abs(np.linalg.eigvals(F)).max())
        assert loop_radius(ctrl, est, plant.A, plant.B, plant.C) == pytest.approx(expected, rel=1e-10)
        # realization-free: the observer-canonical realization of the same transfer function
        A_o, B_o, C_o = anchor(servo).canonical(anchor(servo).theta0) if plant is servo else (
            plant.A, plant.B, plant.C)
        assert loop_radius(ctrl, est, A_o, B_o, C_o) == pytest.approx(expected, rel=1e-8)


def test_the_step_peak_is_the_simulated_peak() -> None:
    est = study_filter(NOMINAL)
    ctrl = pc.design_preview(NOMINAL, **DESIGN)
    h1 = DESIGN["horizon"] + 1
    r = np.r_[np.zeros(h1), np.ones(300)]
    res = pc.simulate(NOMINAL, pc.estimator.with_estimator(ctrl, est), r, start="positional")
    assert step_peak(ctrl, est, NOMINAL) == pytest.approx(float(np.abs(res.u).max()), rel=1e-12)


def test_a_redesign_needing_more_input_than_allowed_is_refused_and_recorded() -> None:
    weak = NOMINAL.with_matrices(B=0.5 * NOMINAL.B)  # needs about twice the input
    st = pc.design_self_tuning(NOMINAL, **DESIGN, estimator=study_filter(NOMINAL), max_input_ratio=1.0)
    res = pc.simulate(weak, st, square(600), noise=pc.NoiseSpec(std=0.01, seed=2))
    codes = set(np.unique(res.redesign).astype(int))
    assert 11 in codes and 1 not in codes
    np.testing.assert_array_equal(res.model_in_force[-1], anchor(NOMINAL).theta0)


# -- bad input -------------------------------------------------------------------------------------
def test_bad_input_gets_clear_errors() -> None:
    servo = pc.models.servomechanism()
    with pytest.raises(pc.ShapeError, match=r"estimator's model has \(n, m, p\) = \(4, 1, 1\), the design "
                                            r"model \(2, 1, 1\)"):
        pc.design_self_tuning(NOMINAL, **DESIGN, estimator=pc.design_kalman(servo, W=1e-4, V=1e-4))
    with pytest.raises(ValueError, match="estimator's model is not the design model"):
        pc.design_self_tuning(NOMINAL, **DESIGN, estimator=study_filter(GAIN07))
    with pytest.raises(TypeError, match="estimator must be a KalmanEstimator"):
        pc.design_self_tuning(NOMINAL, **DESIGN, estimator="kalman")
    with pytest.raises(ValueError, match="significance must be a level"):
        pc.design_self_tuning(NOMINAL, **DESIGN, estimator=study_filter(NOMINAL), significance=None)
    with pytest.raises(ValueError, match="max_input_ratio must be a number >= 1"):
        pc.design_self_tuning(NOMINAL, **DESIGN, estimator=study_filter(NOMINAL), max_input_ratio=0.5)
    with pytest.raises(ValueError, match="x0_hat is the Kalman filter's prior"):
        pc.design_self_tuning(NOMINAL, **DESIGN, x0_hat=[0.0, 0.0])
    with pytest.raises(ValueError, match="held_rows are for the state-measuring estimate"):
        pc.design_self_tuning(NOMINAL, **DESIGN, estimator=study_filter(NOMINAL), held_rows=[0])
    direct = NOMINAL.with_matrices(D=[[0.1]])  # a feedthrough stays refused (several channels are not)
    with pytest.raises(pc.ShapeError, match=r"strictly proper plant; the design model has a feedthrough D"):
        pc.design_self_tuning(direct, Q=1, R=1, horizon=3, form="plain",
                              estimator=pc.design_kalman(direct, W=1e-2, V=1e-4))
    # the state-measuring controller reads x: step(None, ...) says how to get one that reads y
    rt = pc.design_self_tuning(NOMINAL, **DESIGN).runtime()
    with pytest.raises(ValueError, match=r"x is None, but this controller reads the state.*estimator="):
        rt.step(None, np.zeros(1), np.ones((DESIGN["horizon"] + 1, 1)))
    rt = pc.design_self_tuning(NOMINAL, **DESIGN, estimator=study_filter(NOMINAL)).runtime()
    with pytest.raises(pc.ShapeError, match=r"y must have shape \(1,\)"):
        rt.step(None, np.zeros(2), np.ones((DESIGN["horizon"] + 1, 1)))


# -- a TOML file: [estimator] with [design] kind = "self_tuning" ------------------------------------
def test_an_estimator_table_with_the_self_tuning_kind() -> None:
    from previewctl.config import design_from_config, parse_config

    data = {"system": {"model": "servo"}, "design": {"kind": "self_tuning", "Q": 20, "R": 1, "horizon": 7,
                                                     "options": {"significance": 0.02}},
            "estimator": {"V": 1e-4, "W": 1e-2, "G": "B", "x0_hat": [0, 0, 0, 0.1]},
            "reference": {"kind": "step", "value": 1.0, "time": 1.0}, "simulation": {"duration": 5.0},
            "noise": {"std": 0.01, "seed": 2}}
    cfg = parse_config(data)
    des = design_from_config(cfg)
    assert des.kind == "self_tuning" and isinstance(des.controller, OutputSelfTuningController)
    servo = pc.models.servomechanism()
    ref = pc.design_self_tuning(servo, Q=20, R=1, horizon=7, significance=0.02, x0_hat=[0, 0, 0, 0.1],
                                estimator=pc.design_kalman(servo, W=1e-2, V=1e-4, G=servo.B))
    sim = cfg.simulation
    a = pc.simulate(cfg.model, des.controller, sim.reference, **sim.keywords())
    b = pc.simulate(servo, ref, sim.reference, **sim.keywords())
    np.testing.assert_array_equal(a.u, b.u)
    assert pc.kinds.get("self_tuning").to_dict(des.controller)["adaptive"]["significance"] == 0.02
    bad = dict(data, estimator={"V": 1e-4, "W": 1e-2, "disturbance": "input"})
    with pytest.raises(pc.ConfigError, match=r"estimator\.disturbance: a self_tuning design identifies"):
        design_from_config(parse_config(bad))


def test_an_unobservable_design_model_is_refused() -> None:
    # two identical modes, one output: the transfer function has order 1, not 2
    A = np.diag([0.9, 0.9])
    sysm = pc.DiscreteSystem(A, [[1.0], [1.0]], [[1.0, 1.0]], dt=DT)
    with pytest.raises(ValueError, match="not observable from its output"):
        pc.design_self_tuning(sysm, Q=1, R=1, horizon=3, estimator=pc.design_kalman(sysm, W=1e-2, V=1e-4))


def test_a_non_minimum_phase_gain_error_is_learned() -> None:
    # K (1 - s) / ((s + 1)(s + 2)) at 0.1 s, designed with K = 1, the plant's K = 0.6 (a plant no default was
    # chosen on); against the output-feedback design of the true plant
    nmp = pc.DiscreteSystem.from_control(ct.tf([-1.0, 1.0], [1.0, 3.0, 2.0]), dt=DT)
    true = pc.DiscreteSystem.from_control(ct.tf([-0.6, 0.6], [1.0, 3.0, 2.0]), dt=DT)
    kw = {"Q": 10.0, "R": 1.0, "horizon": 20}
    st = pc.design_self_tuning(nmp, **kw, estimator=study_filter(nmp))
    oracle = pc.design_preview(true, **kw, estimator=study_filter(true))
    fixed = pc.design_preview(nmp, **kw, estimator=study_filter(nmp))
    r = square(2000)
    noise = pc.NoiseSpec(std=0.01, seed=11)
    rs = pc.simulate(true, st, r, noise=noise)
    ro = pc.simulate(true, oracle, r, noise=noise, start="positional")
    rf = pc.simulate(true, fixed, r, noise=noise, start="positional")
    assert iae(rs, r, 1500) <= 1.10 * iae(ro, r, 1500) < iae(rf, r, 1500)


def test_with_estimator_refuses_a_design_that_reads_y_through_its_own_filter() -> None:
    st = pc.design_self_tuning(NOMINAL, **DESIGN, estimator=study_filter(NOMINAL))
    with pytest.raises(TypeError, match="reads y through its own filter already"):
        pc.estimator.with_estimator(st, study_filter(NOMINAL))


def test_a_campaign_self_tuning_design_with_an_estimator_tunes_from_outputs() -> None:
    # a campaign's [[design]] of kind self_tuning with an estimator table designs what the Python
    # call designs (design_self_tuning(..., estimator=)), not a state self-tuning law behind a filter
    from previewctl.campaign import parse_campaign
    from previewctl.campaign.plan import design_on

    servo = pc.models.servomechanism()
    spec = parse_campaign({
        "campaign": {"name": "st", "seed": 1, "samples": 2},
        "plant": {"model": "servo", "inertia_load": {"dist": "uniform", "low": 0.9, "high": 1.1}},
        "design": [{"name": "st", "kind": "self_tuning", "Q": 20, "R": 1, "horizon": 7,
                    "estimator": {"V": 1e-4, "W": 1e-5, "G": "B"}}],
        "reference": {"kind": "step", "time": 1.0},
        "simulation": {"duration": 10.0},
    })
    ctrl, _ = design_on(spec.designs[0], servo)
    assert isinstance(ctrl, OutputSelfTuningController)
    est = pc.design_kalman(servo, W=1e-5, V=1e-4, G=servo.B)
    ref = pc.design_self_tuning(servo, Q=20, R=1, horizon=7, estimator=est)
    r = (np.arange(51) * 0.2 >= 1.0).astype(float)
    np.testing.assert_array_equal(pc.simulate(servo, ctrl, r).u, pc.simulate(servo, ref, r).u)
    with pytest.raises(pc.ConfigError, match="disturbance states are for a fixed design"):
        design_on(parse_campaign({**spec.raw, "design": [dict(spec.raw["design"][0], estimator={
            "V": 1e-4, "W": 1e-5, "G": "B", "disturbance": "input"})]}).designs[0], servo)
