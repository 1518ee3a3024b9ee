"""The self-tuning controller from outputs on several inputs and outputs and with a known disturbance input.

The identification of issue 21's MIMO step (docs/adaptive.md, section 6b; eqs (I16)-(I20) in
``previewctl.adaptive.io_estimation`` and ``output_error``): the observability-index coordinates, the
channel-gain model, the output-error model of the whole transfer function, and the runtime. The
plants here are small ones of this file (a 3-state 2x2 plant whose observability indices are 2 and
1, a 1-input 2-output plant, a SISO plant with a disturbance input), not the study's (the quadruple
tank, the coupled masses) and not the ones the defaults were chosen on.
"""

from __future__ import annotations

from dataclasses import replace
from typing import Any

import numpy as np
import pytest
from _estimation_plants import square_references, study_filter

import previewctl as pc
from previewctl.adaptive.io_estimation import (
    GROWTH_LIMIT,
    MIN_SAMPLES_PER_PARAMETER,
    Anchor,
    ChannelGainEstimator,
    GainEstimator,
    IndexAnchor,
    IVEstimate,
    anchor,
    channel_model,
    index_anchor,
)
from previewctl.adaptive.output_error import (
    ClosedLoopData,
    ClosedLoopEstimate,
    _simulate_loop,
    cloe_estimate_channels,
    oe_estimate_channels,
)
from previewctl.adaptive.output_tuning import loop_radius
from previewctl.controllers.output_feedback import loop_matrix

DT = 0.1
#: three states, two inputs, two outputs: the second output's chain has one row (indices 2 and 1)
A3 = np.array([[0.9, 0.2, 0.0], [-0.1, 0.85, 0.1], [0.05, 0.0, 0.7]])
B3 = np.array([[0.1, 0.0], [0.05, 0.02], [0.0, 0.1]])
C3 = np.array([[1.0, 0.0, 0.0], [0.0, 0.0, 1.0]])
PLANT = pc.DiscreteSystem(A3, B3, C3, dt=DT)
DESIGN: dict[str, Any] = {"Q": 10.0, "R": 1.0, "horizon": 10}


def _markov(system: pc.DiscreteSystem, k: int) -> np.ndarray:
    """``C A^k [B E]``: the transfer function's coefficients (equal for every realization of it)."""
    return system.C @ np.linalg.matrix_power(system.A, k) @ np.hstack([system.B, system.E])


# -- the coordinates (I16)-(I17) ---------------------------------------------------------------------
def test_the_index_form_realizes_the_design_model_and_round_trips() -> None:
    anc = anchor(PLANT)
    assert isinstance(anc, IndexAnchor)
    # chains: output 0 has C_0 and C_0 A, output 1 only C_1 (C_1 A is a combination of the three)
    assert anc.rows == ((0, 0), (0, 1), (1, 0)) and len(anc.free) == 2
    assert anc.theta0.size == 2 * 3 + 3 * 2  # p n + n m
    assert anc.realize(anc.theta0) is PLANT
    theta = anc.theta0 + 0.02 * np.random.default_rng(0).standard_normal(anc.theta0.size)
    model = anc.realize(theta)
    Ao, Bo, Co, _ = anc.parts(theta)
    np.testing.assert_array_equal(model.C, PLANT.C)  # C(theta) = C, eq (I17)
    for k in range(6):  # the same transfer function as the canonical realization (a similarity)
        np.testing.assert_allclose(_markov(model, k), Co @ np.linalg.matrix_power(Ao, k) @ Bo, atol=1e-14)
    np.testing.assert_allclose(anc.coordinates(model), theta, atol=1e-12)


def test_for_one_output_the_index_form_is_the_companion_form() -> None:
    # closed form: x_o = O x, A_o's last row is -[a_n .. a_1] of det(zI - A), B_o = O B
    siso = pc.DiscreteSystem(A3, B3[:, :1], C3[:1], dt=DT, E=[[0.0], [1.0], [0.0]])
    anc = anchor(siso)  # the disturbance input sends it to the index form
    assert isinstance(anc, IndexAnchor)
    a = np.real(np.poly(A3))
    np.testing.assert_allclose(anc.theta0[:3], -a[:0:-1], atol=1e-14)
    O = np.vstack([C3[0] @ np.linalg.matrix_power(A3, k) for k in range(3)])
    np.testing.assert_allclose(anc.theta0[3:6], (O @ B3[:, 0]), atol=1e-15)
    assert isinstance(anchor(siso.with_matrices(E=np.zeros((3, 0)))), Anchor)  # SISO, l = 0: as before


# -- the output-error model (I20) ---------------------------------------------------------------------
def test_without_noise_output_error_finds_the_true_transfer_function_with_a_disturbance() -> None:
    true = PLANT.with_matrices(A=A3 * np.array([[1.0, 1.2, 1.0], [1.0, 0.95, 1.0], [1.0, 1.0, 1.1]]),
                               E=[[0.0], [0.1], [0.05]])
    nominal = PLANT.with_matrices(E=[[0.0], [0.1], [0.05]])
    anc = index_anchor(nominal)
    rng = np.random.default_rng(1)
    N = 600
    u, d = rng.standard_normal((N, 2)), rng.standard_normal((N, 1))
    x, y = np.zeros(3), np.zeros((N, 2))
    for k in range(N):
        y[k] = true.C @ x
        x = true.A @ x + true.B @ u[k] + true.E @ d[k]
    est = oe_estimate_channels(anc.theta0, anc, u, d, y, np.eye(2) * 1e-4, iterations=30)
    assert est is not None and est.free is None
    model = anc.realize(est.theta)
    for k in range(8):  # the second route: the true plant's own Markov parameters
        np.testing.assert_allclose(_markov(model, k), _markov(true, k), atol=1e-9)
    # a disturbance that never moved: its column of E_o is held (not determined), the rest estimated
    held = oe_estimate_channels(anc.theta0, anc, u, np.zeros((N, 1)), y - 0.0, np.eye(2) * 1e-4)
    assert held is not None and held.free is not None and held.dof == anc.theta0.size - 3


# -- the channel-gain model (I18)-(I19) ---------------------------------------------------------------
def _gain_run(estimator: Any, true: pc.DiscreteSystem, steps: int, std: float, seed: int,
              d_scale: float = 0.0) -> None:
    rng = np.random.default_rng(seed)
    x = np.zeros(true.n)
    for _ in range(steps):
        u = rng.standard_normal(true.m)
        d = d_scale * rng.standard_normal(true.l) if true.l else None
        y = true.C @ x + std * rng.standard_normal(true.p)
        estimator.update(y, moved=True)
        estimator.applied(u, d) if d is not None else estimator.applied(u)
        x = true.A @ x + true.B @ u + (true.E @ d if d is not None else 0.0)


def test_without_noise_the_channel_gains_are_exact() -> None:
    gains = np.array([0.7, 1.3, 1.4, 0.6])  # s (2 outputs), a (2 inputs)
    true = channel_model(PLANT, gains)
    est = ChannelGainEstimator(PLANT, 1.0, np.eye(2) * 1e-4)
    _gain_run(est, true, 200, 0.0, 2)
    g = est.estimate()
    assert g is not None and g.rank == 3  # no disturbance: (c s, a / c) is one plant
    np.testing.assert_allclose(np.outer(g.phi[:2], g.phi[2:]), np.outer(gains[:2], gains[2:]), rtol=1e-9)
    # with a known disturbance the sensor gains scale it and the actuator gains do not: all four determined
    withd = PLANT.with_matrices(E=[[0.1], [0.0], [0.1]])
    est = ChannelGainEstimator(withd, 1.0, np.eye(2) * 1e-4)
    _gain_run(est, channel_model(withd, gains), 200, 0.0, 3, d_scale=1.0)
    g = est.estimate()
    assert g is not None and g.rank == 4
    np.testing.assert_allclose(g.phi, gains, rtol=1e-9)


def test_for_one_channel_the_channel_gain_test_is_the_gain_models() -> None:
    # two routes: (I18)-(I19) with m = p = 1, l = 0 against (I9)-(I10): g = s a, the same F(1, N - 1) p-value
    siso = pc.DiscreteSystem(A3, B3[:, :1], C3[:1], dt=DT)
    true = siso.with_matrices(B=1.1 * siso.B)
    ch, gm = ChannelGainEstimator(siso, 1.0, np.eye(1) * 1e-4), GainEstimator(siso, 1.0)
    rng = np.random.default_rng(4)
    x = np.zeros(3)
    for _ in range(300):
        u, y = rng.standard_normal(1), true.C @ x + 0.01 * rng.standard_normal(1)
        ch.update(y, moved=True)
        gm.update(float(y[0]), moved=True)
        ch.applied(u)
        gm.applied(float(u[0]))
        x = true.A @ x + true.B @ u
    c, g = ch.estimate(), gm.estimate()
    assert c is not None and g is not None and c.rank == 1
    assert c.phi[0] * c.phi[1] == pytest.approx(g.g, rel=1e-9)
    assert c.pvalue(np.ones(2)) == pytest.approx(g.pvalue(1.0), rel=1e-6)
    assert c.pvalue(np.ones(2)) < 1e-10  # a 10 % gain error at noise std 0.01 is seen


# -- the runtime -------------------------------------------------------------------------------------
@pytest.mark.parametrize(("form", "est_form", "integrate"), [("integral", "current", "measurement"),
                                                             ("plain", "predictor", "measurement"),
                                                             ("integral", "current", "filtered"),
                                                             ("integral", "predictor", "filtered")])
def test_without_a_redesign_it_is_the_fixed_output_feedback_controller(form: str, est_form: str,
                                                                        integrate: str) -> None:
    design = {**DESIGN, "form": form}
    est = pc.design_kalman(PLANT, W=1e-2, V=1e-4, G=PLANT.B, form=est_form)
    st = replace(pc.design_self_tuning(PLANT, **design, estimator=est, redesign_every=10**6),
                 integrate=integrate)
    assert st.fixed.integrate == integrate
    r = square_references(300, 2)
    noise = pc.NoiseSpec(std=0.01, seed=5)
    a = pc.simulate(PLANT, st, r, noise=noise)
    b = pc.simulate(PLANT, st.fixed, r, noise=noise, start="positional")
    np.testing.assert_allclose(a.u, b.u, atol=1e-9)


@pytest.mark.parametrize("integrate", ["measurement", "filtered"])
def test_the_robust_stability_check_is_the_true_loops_radius_with_either_error_sum(integrate: str) -> None:
    # two routes: the runtime's loop (plant, filter, law) against the output-feedback kind's loop matrix
    ctrl = pc.design_preview(PLANT, **DESIGN)
    est = study_filter(PLANT)
    fixed = pc.estimator.with_estimator(ctrl, est, integrate=integrate)  # type: ignore[arg-type]
    for true in (channel_model(PLANT, np.array([0.5, 1.0, 1.6, 1.0])), PLANT.with_matrices(A=1.08 * A3)):
        F = loop_matrix(fixed, true)
        assert F is not None
        expected = float(np.max(np.abs(np.linalg.eigvals(F))))
        assert loop_radius(ctrl, est, true.A, true.B, true.C, integrate) == pytest.approx(expected, rel=1e-10)


def test_with_a_previewed_disturbance_it_is_the_fixed_controller_until_a_redesign() -> None:
    plant = PLANT.with_matrices(E=[[0.0], [0.1], [0.05]])
    st = pc.design_self_tuning(plant, **DESIGN, preview_disturbance=True, estimator=study_filter(plant),
                               redesign_every=10**6)
    r = square_references(300, 2)
    dist = np.resize(np.r_[np.zeros(30), np.ones(40)], 300)[:, None]
    noise = pc.NoiseSpec(std=0.01, seed=6)
    a = pc.simulate(plant, st, r, disturbance=dist, noise=noise)
    b = pc.simulate(plant, st.fixed, r, disturbance=dist, noise=noise, start="positional")
    np.testing.assert_allclose(a.u, b.u, atol=1e-9)


def test_it_learns_a_sensor_gain_on_one_output_and_an_actuator_gain() -> None:
    true = channel_model(PLANT, np.array([1.0, 0.6, 1.0, 1.4]))  # sensor 2 at x0.6, actuator 2 at x1.4
    st = pc.design_self_tuning(PLANT, **DESIGN, estimator=study_filter(PLANT))
    rt = st.runtime()
    res = pc.simulate(true, rt, square_references(600, 2), noise=pc.NoiseSpec(std=0.01, seed=7))
    made = [detail for _, code, detail in rt.log if code == 1]
    assert made and all(m.startswith("channel-gain model") for m in made)
    model = rt.filter.system  # the model in force: the true transfer function to the noise's precision
    for k in range(4):
        np.testing.assert_allclose(_markov(model, k), _markov(true, k), atol=0.02 * np.abs(_markov(true, k)).max())
    assert res.model_in_force.shape == (600, PLANT.p * PLANT.n + PLANT.n * PLANT.m)


def test_a_nominal_one_input_two_output_plant_does_not_redesign() -> None:
    plant = pc.DiscreteSystem(A3, B3[:, :1], C3, dt=DT)  # m = 1, p = 2: a reference on one output
    st = pc.design_self_tuning(plant, Q=np.diag([10.0, 0.0]), R=1.0, horizon=10, form="plain",
                               estimator=study_filter(plant))
    r = np.zeros((800, 2))
    r[:, 0] = square_references(800, 1)[:, 0]
    for seed in (8, 9):
        res = pc.simulate(plant, st, r, noise=pc.NoiseSpec(std=0.01, seed=seed))
        assert not np.any(res.redesign == 1)


def test_on_an_unstable_plant_the_channel_gains_stop_before_round_off_grows() -> None:
    # two coupled inverted pendula at 0.05 s: the open-loop responses w of (I18) carry round-off that
    # grows as rho^N; the model is offered for ln(GROWTH_LIMIT) / ln(rho) samples (without the limit the
    # nominal plant redesigned from sample ~230 on, where that growth passes 1e7)
    A = np.array([[0, 1.0, 0, 0], [1.5, 0, 0.3, 0], [0, 0, 0, 1.0], [0.3, 0, 1.5, 0]])
    B = np.array([[0, 0], [1.0, 0], [0, 0], [0, 1.0]])
    plant = pc.DiscreteSystem.from_continuous(A, B, np.array([[1.0, 0, 0, 0], [0, 0, 1.0, 0]]), dt=0.05)
    rho = float(np.max(np.abs(np.linalg.eigvals(plant.A))))
    est = ChannelGainEstimator(plant, 1.0, np.eye(2) * 1e-4)
    assert est.horizon_ == pytest.approx(np.log(GROWTH_LIMIT) / np.log(rho), rel=1e-12)
    st = pc.design_self_tuning(plant, **DESIGN, estimator=study_filter(plant))
    for seed in (10, 11):
        rt = st.runtime()
        res = pc.simulate(plant, rt, square_references(600, 2), noise=pc.NoiseSpec(std=0.01, seed=seed))
        assert not np.any(res.redesign == 1)
        assert rt._cg is not None and rt._cg.estimate() is None  # past its horizon


def test_bad_input_gets_clear_errors() -> None:
    plant = PLANT.with_matrices(E=[[0.0], [0.1], [0.05]])
    rt = pc.design_self_tuning(plant, **DESIGN, estimator=study_filter(plant)).runtime()
    with pytest.raises(pc.ShapeError, match=r"d_window is required: the design model has a disturbance input"):
        rt.step(None, np.zeros(2), np.zeros((DESIGN["horizon"] + 1, 2)))
    twice = pc.DiscreteSystem(A3, B3, np.vstack([C3[0], 2.0 * C3[0]]), dt=DT)
    with pytest.raises(ValueError, match="C has dependent rows"):
        index_anchor(twice)
    direct = PLANT.with_matrices(D=np.full((2, 2), 0.1))
    with pytest.raises(pc.ShapeError, match="feedthrough D"):
        pc.design_self_tuning(direct, **DESIGN, form="plain", estimator=pc.design_kalman(direct, W=1e-2, V=1e-4))


# -- the closed-loop output-error model (I21)-(I23): an unstable plant past the growth limit --------------
def _pendula(a: float = 1.5) -> pc.DiscreteSystem:
    """Two coupled inverted pendula at 0.05 s (``a`` on each, coupling 0.3), a torque on each, both angles."""
    A = np.array([[0, 1.0, 0, 0], [a, 0, 0.3, 0], [0, 0, 0, 1.0], [0.3, 0, a, 0]])
    B = np.array([[0, 0], [1.0, 0], [0, 0], [0, 1.0]])
    return pc.DiscreteSystem.from_continuous(A, B, np.array([[1.0, 0, 0, 0], [0, 0, 1.0, 0]]), dt=0.05)


def _loop_data(rt: Any, y: np.ndarray) -> ClosedLoopData:
    return ClosedLoopData(list(rt._segments), np.asarray(rt._rwh), None, y, np.zeros(rt.n))


def test_the_closed_loop_output_error_model_is_the_loop_that_ran_and_learns_an_error_in_A() -> None:
    # noise-free, a 50 % error in A on an unstable 2x2 plant: the open-loop models stop at the growth limit
    # (175 samples), the closed-loop one (I21) takes over and redesigns
    nominal, true = _pendula(), _pendula(2.25)
    st = pc.design_self_tuning(nominal, **DESIGN, estimator=study_filter(nominal))
    rt = st.runtime()
    pc.simulate(true, rt, square_references(900, 2))
    made = [detail for _, code, detail in rt.log if code == 1]
    assert made and all(d.startswith("closed-loop output-error model") for d in made)
    assert len(rt._segments) >= 2  # the loop switched: the simulation must follow every law in force
    anc = st.anchor
    theta = anc.coordinates(true)
    y = np.asarray(rt._yh)
    data = _loop_data(rt, y)
    yh, J = _simulate_loop(theta, anc, data, True)
    # the second route: pc.simulate's plant under the runtime itself (round-off of a stable loop)
    np.testing.assert_allclose(yh, y, rtol=0, atol=1e-10 * np.abs(y).max())
    for j in (0, anc.theta0.size - 1):  # the sensitivities (I22) against central differences
        h = 1e-6 * max(1.0, abs(theta[j]))
        e = np.zeros_like(theta)
        e[j] = h
        fd = (_simulate_loop(theta + e, anc, data, False)[0] - _simulate_loop(theta - e, anc, data, False)[0])
        # (central differences carry 1e-5 of the largest sensitivity in truncation and round-off here)
        np.testing.assert_allclose(J[:, :, j], fd / (2 * h), rtol=0, atol=1e-4 * np.abs(fd / (2 * h)).max())
    # noise-free data: the estimate is the plant (from the design model, 50 % off)
    est = cloe_estimate_channels(anc.theta0, anc, data, 1e-4 * np.eye(2), iterations=20)
    assert est is not None
    np.testing.assert_allclose(est.theta, theta, rtol=0, atol=1e-8 * np.abs(theta).max())
    np.testing.assert_allclose(rt._theta_f, theta, rtol=0, atol=1e-6 * np.abs(theta).max())  # in force


def test_the_closed_loop_covariance_and_test_carry_the_noise_colouring() -> None:
    # a Monte Carlo over noise draws (the reference): at the plant the residual is the loop's response to the
    # noise (I23), so the Wald statistic of the true model has the chi2_q mean q only with the sandwich (the
    # white-noise covariance s^2 (J'J)^-1 gives several times q: 70 for q = 16 over 40 draws of 400
    # samples), and the likelihood ratio (I24) has the mean sum(lambda_i) of its weights
    plant = _pendula()
    est = study_filter(plant)
    st = pc.design_self_tuning(plant, **DESIGN, estimator=est)
    r = square_references(700, 2)  # CLOE_SAMPLES_PER_PARAMETER x 16 = 640 samples
    rt = st.runtime()
    # the law in force and the windows: a noisy nominal run, which does not redesign (without noise the
    # estimate's round-off, 1e-12, is significant against a covariance at its round-off floor)
    pc.simulate(plant, rt, r, noise=pc.NoiseSpec(std=0.01, seed=99))
    assert len(rt._segments) == 1
    anc = st.anchor
    q = anc.theta0.size
    wald, naive, ratio, mean, pvalues = [], [], [], [], []
    for seed in range(10):
        res = pc.simulate(plant, st.fixed, r, noise=pc.NoiseSpec(std=0.01, seed=100 + seed), start="positional")
        data = _loop_data(rt, res.y_measured)
        fit = cloe_estimate_channels(anc.theta0, anc, data, est.V)
        assert isinstance(fit, ClosedLoopEstimate) and fit.weights is not None
        wald.append(IVEstimate.chi2(fit, anc.theta0))  # the Wald form (I5) on the sandwich's root
        J = _simulate_loop(fit.theta, anc, data, True)[1].reshape(-1, q) / 0.01
        d = fit.theta - anc.theta0
        naive.append(d @ (J.T @ J) @ d / fit.sigma2)
        ratio.append(fit.chi2(anc.theta0))
        mean.append(float(np.sum(fit.weights)))
        pvalues.append(fit.pvalue(anc.theta0))
    # the mean of 10 chi2_16 draws: 16 +- 1.8 (one standard deviation); the white-noise form is far above
    assert q - 4 * 1.8 < np.mean(wald) < q + 4 * 1.8
    assert np.mean(naive) > 2 * q
    # (I24): the statistic's mean is sum(lambda) (about 66 here, four times q); its p-values are not small
    assert 0.6 < np.mean(ratio) / np.mean(mean) < 1.4
    assert min(pvalues) > 1e-3


def test_an_early_output_error_estimate_rescues_a_diverging_loop_through_the_channel_models() -> None:
    # two masses, the force on the first, the position of the second measured (non-collocated), a load input
    # (zero here) that sends it through the models (I16)-(I20): the coupling spring at x0.6 makes the fixed loop
    # unstable on the plant (radius 1.023, y near 400 by sample 400); the early output-error estimate
    # (EARLY_SAMPLES_PER_PARAMETER x 8 free coefficients = 80 moved samples, before the 160 of the usual
    # rule) is acted on because the loop in force is unstable on it and on every extreme (section 6, item 4)
    def masses(k: float) -> pc.DiscreteSystem:
        K = np.array([[1.0 + k, -k], [-k, k]])
        A = np.block([[np.zeros((2, 2)), np.eye(2)], [-K, -0.02 * np.eye(2)]])
        sys_ = pc.DiscreteSystem.from_continuous(A, [[0.0], [0.0], [1.0], [0.0]], [[0.0, 1.0, 0, 0]], dt=DT)
        return sys_.with_matrices(E=[[0.0], [0.0], [0.0], [0.1]])

    nominal, true = masses(1.0), masses(0.6)
    st = pc.design_self_tuning(nominal, **DESIGN, estimator=study_filter(nominal))
    assert loop_radius(st.initial, st.estimator, true.A, true.B, true.C) > 1.0
    rt = st.runtime()
    r = square_references(400, 1)  # the reference moves at sample 50 - h = 40
    res = pc.simulate(true, rt, r, noise=pc.NoiseSpec(std=0.01, seed=20), on_divergence="flag")
    first = next(k for k, code, detail in rt.log if code == 1 and detail.startswith("output-error model"))
    assert first - 40 < MIN_SAMPLES_PER_PARAMETER * 8  # an early estimate
    assert not res.diverged and np.abs(res.y).max() < 5.0
    assert loop_radius(rt.controller, rt.filter, true.A, true.B, true.C) < 1.0
