"""The gain model (I9)-(I11) and the output-error model (I12)-(I14) of the self-tuning controller from outputs.

Expected values: the gain of the true plant over the design model's (closed form: ``(A, g B, C)`` and
``(A, B, g C)`` have the transfer function ``g G``, so without noise ``y = g w`` exactly); the true
plant's difference-equation coefficients (``anchor(true).theta0``, its observer canonical form) for the
output-error estimate; the chi-square laws of the Wald statistics at the true plant; the runtime against
the fixed output-feedback controller ``design_preview(..., estimator=est)`` summing the measured ``y``
(``integrate="measurement"``, as the self-tuning runtime does; equal on the nominal plant)
and against the output-feedback design of the true plant (the oracle) on a mismatch. The 20-draw
measurement is ``examples/output_self_tuning_study.py``.
"""

from __future__ import annotations

from typing import Any

import control as ct
import numpy as np
import pytest
from _estimation_plants import iae, runs_as_fixed, square, study_filter

import previewctl as pc
from previewctl.adaptive.io_estimation import GainEstimator, anchor
from previewctl.adaptive.output_error import oe_estimate

SERVO = {"Q": 20.0, "R": 1.0, "horizon": 7}
CHAIN = {"Q": 10.0, "R": 1.0, "horizon": 20}


def chain(k: float = 1.0) -> pc.DiscreteSystem:
    """Three masses, springs ``k``, dampers 0.02, force on mass 1, position of mass 3 (a lightly damped plant)."""
    K = k * np.array([[2.0, -1, 0], [-1, 2, -1], [0, -1, 1]])
    A = np.block([[np.zeros((3, 3)), np.eye(3)], [-K, -0.02 * K / k]])
    return pc.DiscreteSystem.from_continuous(A, np.array([[0, 0, 0, 1.0, 0, 0]]).T,
                                             np.array([[0, 0, 1.0, 0, 0, 0]]), dt=0.1)



def _sums_y(nominal: pc.DiscreteSystem, design: dict[str, Any], est: Any) -> Any:
    """The fixed output-feedback controller whose error sum reads the measured ``y``, as the
    self-tuning runtime's does (``integrate="measurement"``; the library's default low-passes it)."""
    return pc.estimator.with_estimator(pc.design_preview(nominal, **design), est, integrate="measurement")

def _fixed_loop(nominal: pc.DiscreteSystem, true: pc.DiscreteSystem, design: dict[str, Any], steps: int,
                std: float, seed: int = 0) -> tuple[np.ndarray, np.ndarray]:
    """The measured ``y`` and applied ``u`` of the fixed output-feedback controller on ``true``."""
    fixed = _sums_y(nominal, design, study_filter(nominal))
    res = pc.simulate(true, fixed, square(steps), noise=pc.NoiseSpec(std=std, seed=seed), start="positional",
                      on_divergence="flag")  # a slowly unstable loop: its data are what the estimate sees
    return res.y_measured[:, 0], res.u[:, 0]


def _gain(nominal: pc.DiscreteSystem, y: np.ndarray, u: np.ndarray) -> Any:
    g = GainEstimator(nominal, 1.0)
    for yk, uk in zip(y, u, strict=True):
        g.update(float(yk))
        g.applied(float(uk))
    return g.estimate()


# -- the gain model (I9)-(I10) ----------------------------------------------------------------------
@pytest.mark.parametrize(("true", "g"), [(pc.models.servomechanism().with_matrices(
    C=0.6 * pc.models.servomechanism().C), 0.6), (pc.models.servomechanism(input_gain=-0.6), 0.6)])
def test_without_noise_the_gain_model_is_exact(true: pc.DiscreteSystem, g: float) -> None:
    servo = pc.models.servomechanism()
    y, u = _fixed_loop(servo, true, SERVO, 600, 0.0)
    est = _gain(servo, y, u)
    assert est.g == pytest.approx(g, rel=1e-10)  # closed form: y = g w
    assert est.s2 <= 1e-14 * np.mean(y**2)  # round-off of the running sums


def test_the_gain_estimate_is_consistent_in_closed_loop() -> None:
    servo = pc.models.servomechanism()
    true = servo.with_matrices(C=0.6 * servo.C)
    stats = []
    for seed in range(5):
        y, u = _fixed_loop(servo, true, SERVO, 1000, 0.01, seed)
        est = _gain(servo, y, u)
        stats.append(est.chi2(0.6))
        # the residual variance is the noise's (std 0.01)
        assert est.s2 == pytest.approx(1e-4, rel=0.15)
    # chi2_1 at the true gain: mean 1, the mean of 5 draws has std 0.63; the bound is 4 of them
    assert np.mean(stats) < 3.6, stats


# -- the output-error model (I12)-(I14) -------------------------------------------------------------
@pytest.mark.parametrize(("nominal", "true", "design"), [
    (pc.DiscreteSystem.from_control(ct.tf([1.0], [1.0, 0.8, 0.0], 0.1)),
     pc.DiscreteSystem.from_control(ct.tf([1.0], [1.0, 0.4, 0.0], 0.1)), {"Q": 10.0, "R": 1.0, "horizon": 10}),
    (chain(), chain(0.85), CHAIN),
])
def test_without_noise_output_error_finds_the_true_coefficients(nominal: pc.DiscreteSystem,
                                                                 true: pc.DiscreteSystem,
                                                                 design: dict[str, Any]) -> None:
    y, u = _fixed_loop(nominal, true, design, 600, 0.0)
    # Gauss-Newton from the design model's coefficients to the true plant's (its observer canonical form)
    est = oe_estimate(anchor(nominal).theta0, nominal.n, u, y, iterations=30)
    assert est is not None
    truth = anchor(true).theta0
    np.testing.assert_allclose(est.theta, truth, rtol=0, atol=1e-6 * np.abs(truth).max())


def test_the_output_error_estimate_is_consistent_in_closed_loop() -> None:
    nominal = pc.DiscreteSystem.from_control(ct.tf([1.0], [1.0, 0.8, 0.0], 0.1))
    true = pc.DiscreteSystem.from_control(ct.tf([1.0], [1.0, 0.4, 0.0], 0.1))
    truth = anchor(true).theta0
    stats = []
    for seed in range(5):
        y, u = _fixed_loop(nominal, true, {"Q": 10.0, "R": 1.0, "horizon": 10}, 1000, 0.01, seed)
        est = oe_estimate(anchor(nominal).theta0, 2, u, y)
        assert est is not None and est.sigma2 == pytest.approx(1e-4, rel=0.15)
        stats.append(est.chi2(truth))
    # chi2_4 at the true plant: mean 4, the mean of 5 draws has std 1.26; the bound is 4 of them
    assert np.mean(stats) < 9.1, stats


# -- the runtime: the issue's own plants ------------------------------------------------------------
@pytest.mark.parametrize(("nominal", "design"), [(pc.models.servomechanism(), SERVO), (chain(), CHAIN)])
def test_on_the_nominal_servo_and_chain_it_is_the_fixed_controller(nominal: pc.DiscreteSystem,
                                                                   design: dict[str, Any]) -> None:
    est = study_filter(nominal)
    fixed = _sums_y(nominal, design, est)
    st = pc.design_self_tuning(nominal, **design, estimator=est)
    r = square(800)  # the 20-draw, 4000-sample measurement is the study's
    for seed in range(2):
        noise = pc.NoiseSpec(std=0.01, seed=seed)
        runs_as_fixed(nominal, fixed, st, r, noise)


@pytest.mark.parametrize(("true", "route"), [
    (pc.models.servomechanism().with_matrices(C=1.4 * pc.models.servomechanism().C), "gain model"),
    (pc.models.servomechanism(stiffness=0.75), "output-error model"),
])
def test_a_servo_mismatch_the_fixed_design_cannot_stabilize_is_learned(true: pc.DiscreteSystem,
                                                                       route: str) -> None:
    # sensor gain x1.4 (C) and stiffness x0.6 (A): the fixed output-feedback design diverges on both
    servo = pc.models.servomechanism()
    st = pc.design_self_tuning(servo, **SERVO, estimator=study_filter(servo))
    fixed = _sums_y(servo, SERVO, study_filter(servo))
    oracle = _sums_y(true, SERVO, study_filter(true))
    r = square(1200)
    noise = pc.NoiseSpec(std=0.01, seed=3)
    rf = pc.simulate(true, fixed, r, noise=noise, start="positional", on_divergence="flag")
    assert rf.diverged
    rt = st.runtime()
    rs = pc.simulate(true, rt, r, noise=noise)
    ro = pc.simulate(true, oracle, r, noise=noise, start="positional")
    assert not rs.diverged and iae(rs, r, 900) <= 1.10 * iae(ro, r, 900)
    assert any(code == 1 and detail.startswith(route) for _, code, detail in rt.log)


def test_the_chains_springs_are_learned_from_the_output_error_model() -> None:
    true = chain(0.7)
    st = pc.design_self_tuning(chain(), **CHAIN, estimator=study_filter(chain()))
    oracle = _sums_y(true, CHAIN, study_filter(true))
    r = square(1200)
    noise = pc.NoiseSpec(std=0.01, seed=5)
    rt = st.runtime()
    rs = pc.simulate(true, rt, r, noise=noise)
    ro = pc.simulate(true, oracle, r, noise=noise, start="positional")
    assert not rs.diverged and iae(rs, r, 900) <= 1.10 * iae(ro, r, 900)
    assert any(code == 1 and detail.startswith("output-error model") for _, code, detail in rt.log)


@pytest.mark.parametrize("v_scale", [0.25, 4.0])
def test_a_filter_v_off_the_noise_does_not_make_the_nominal_plant_redesign(v_scale: float) -> None:
    # the model-choice rule (I11) reads the filter's V; the nominal guarantee must not: with V a quarter or
    # four times the noise's variance the nominal chain stays the fixed output-feedback controller
    nominal = chain()
    est = pc.design_kalman(nominal, W=1e-2, V=1e-4 * v_scale, G=nominal.B)
    fixed = _sums_y(nominal, CHAIN, est)
    st = pc.design_self_tuning(nominal, **CHAIN, estimator=est)
    r = square(800)
    noise = pc.NoiseSpec(std=0.01, seed=8)
    runs_as_fixed(nominal, fixed, st, r, noise)


# -- the data of a diverging loop (the servo with its stiffness at x0.6) ----------------------------
@pytest.mark.parametrize("seed", [1000, 1001, 1002, 1003, 1004])
def test_output_error_finds_the_plant_on_the_data_of_a_diverging_loop(seed: int) -> None:
    # the fixed design's loop on the servo with its stiffness at x0.6 has spectral radius 1.08: after 261
    # samples (the first check with 20 samples per parameter since the reference moved) y is near 1e6
    # and the covariance (I14) has a condition of 1e17. Expected: the true plant's coefficients are not
    # rejected (chi2_8 at the truth), the design model is (its simulated output misses by 1e3 and more),
    # and the fit is the noise (std 0.01), from the design model's coefficients in the default steps
    servo, true = pc.models.servomechanism(), pc.models.servomechanism(stiffness=0.75)
    y, u = _fixed_loop(servo, true, SERVO, 261, 0.01, seed)
    assert np.abs(y).max() > 1e4  # the loop is diverging
    est = oe_estimate(anchor(servo).theta0, servo.n, u, y)
    assert est is not None
    assert est.sigma2 == pytest.approx(1e-4, rel=0.5)  # the residual is the noise: it describes the data
    assert est.pvalue(anchor(true).theta0) > 1e-4
    stat = est.chi2(anchor(servo).theta0)
    assert np.isfinite(stat) and stat > 1e6  # a solve with the covariance gave chi2 < 0, read as p = 1
    assert est.pvalue(anchor(servo).theta0) == 0.0


def test_the_square_root_statistic_is_the_wald_statistic() -> None:
    # two routes to (I5) on well-conditioned data: |root d|^2 and d' Cov^-1 d by a solve
    from dataclasses import replace

    nominal = pc.DiscreteSystem.from_control(ct.tf([1.0], [1.0, 0.8, 0.0], 0.1))
    true = pc.DiscreteSystem.from_control(ct.tf([1.0], [1.0, 0.4, 0.0], 0.1))
    y, u = _fixed_loop(nominal, true, {"Q": 10.0, "R": 1.0, "horizon": 10}, 1000, 0.01, 2)
    est = oe_estimate(anchor(nominal).theta0, 2, u, y)
    assert est is not None and est.root is not None
    for theta in (anchor(true).theta0, anchor(nominal).theta0, est.theta + 1e-3):
        assert est.chi2(theta) == pytest.approx(replace(est, root=None).chi2(theta), rel=1e-8)


def test_a_statistic_lost_to_round_off_is_not_evidence_of_a_good_model() -> None:
    # an indefinite covariance (round-off of a numerically singular one) gives no statistic, not p = 1
    from previewctl.adaptive.io_estimation import IVEstimate

    est = IVEstimate(theta=np.zeros(2), cov=np.array([[1.0, 0.0], [0.0, -1e-3]]), sigma2=1.0, samples=100.0)
    assert np.isnan(est.chi2(np.array([0.0, 1.0])))
    assert np.isnan(est.pvalue(np.array([0.0, 1.0])))


@pytest.mark.parametrize(("stiffness", "seed"), [(0.75, 1000), (0.75, 1001), (0.65, 1000), (0.6, 1003)])
def test_the_servo_with_its_stiffness_at_0_6_is_rescued_in_every_draw(stiffness: float, seed: int) -> None:
    # x0.6 (0.75): the fixed design diverges near sample 300; seeds 1000 and 1001 diverged while the Wald
    # test said p = 1 on the exploding data. x0.52 and x0.48 (0.65, 0.6): the loop passes the simulator's
    # bound at about 265, five samples after the output-error model's 20 samples per parameter; the early
    # estimate (10 per parameter, the loop in force unstable on all its extremes) redesigns at 180
    servo, true = pc.models.servomechanism(), pc.models.servomechanism(stiffness=stiffness)
    st = pc.design_self_tuning(servo, **SERVO, estimator=study_filter(servo))
    oracle = _sums_y(true, SERVO, study_filter(true))
    r = square(800)
    noise = pc.NoiseSpec(std=0.01, seed=seed)
    rt = st.runtime()
    rs = pc.simulate(true, rt, r, noise=noise, on_divergence="flag")
    assert not rs.diverged
    first = next(k for k, code, detail in rt.log if code == 1)
    assert first <= 180 and rt.log[[k for k, _, _ in rt.log].index(first)][2].startswith("output-error")
    ro = pc.simulate(true, oracle, r, noise=noise, start="positional")
    assert iae(rs, r, 600) <= 1.10 * iae(ro, r, 600)


def test_a_fit_that_does_not_describe_the_data_is_no_start_for_the_next() -> None:
    # the chain with its springs at x0.7, seed 1007: the early output-error fit at 240 leaves 1.4e4 V; taken
    # as the start of the later fits, none of them returned an estimate after 250 and the loop diverged
    # near 720
    true = chain(0.7)
    st = pc.design_self_tuning(chain(), **CHAIN, estimator=study_filter(chain()))
    r = square(900)
    rt = st.runtime()
    rs = pc.simulate(true, rt, r, noise=pc.NoiseSpec(std=0.01, seed=1007), on_divergence="flag")
    assert not rs.diverged
    assert any(code == 1 and detail.startswith("output-error model") for _, code, detail in rt.log)
