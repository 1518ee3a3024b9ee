"""Output-feedback preview control: a state-feedback design read through a Kalman filter (issue 21, item 2-3).

References:
- the separation principle: on the design model the loop's poles are the state-feedback loop's and the
  filter's (eig(A - L C)), so the loop radius is the larger of the two (closed form of the composition);
- the loop matrix against the runtime itself, column by column (a second route: the code that runs);
- the true state fed to the same law without noise (the limit output feedback approaches);
- offset-free tracking: the steady state of a constant input disturbance and a gain error is e = 0
  (integral action, or a disturbance state in the estimator), and is not without either (the control);
- the filter inside the runtime against a KalmanFilterRuntime fed the same y and the saturated u by hand.
"""

from __future__ import annotations

from typing import Any

import numpy as np
import pytest
from _estimation_plants import chain, mimo, nonminimum_phase, unstable

import previewctl as pc
from previewctl import kinds
from previewctl.controllers.output_feedback import loop_matrix
from previewctl.estimator import (
    KalmanFilterRuntime,
    OutputFeedbackRuntime,
    with_disturbance_states,
    with_estimator,
)

SERVO = pc.models.servomechanism()  # measures the load angle only (C = [0 1 0 0])

#: (plant, W, V, Q, R, horizon): noise models that make sense for each plant, not tuned on the results
PLANTS: dict[str, tuple[Any, Any, Any, float, float, int]] = {
    "servo": (SERVO, 1e-4, 1e-4, 20.0, 1.0, 7),
    "chain": (chain(), np.diag([1e-4] * 3 + [1e-2] * 3), 1e-4, 10.0, 1.0, 20),
    "unstable": (unstable(), [1e-5, 1e-3], 1e-4, 10.0, 1.0, 20),
    "nonminimum-phase": (nonminimum_phase(), 1e-2, 1e-3, 10.0, 1.0, 20),
    "mimo": (mimo(), np.diag([1.0, 0.5, 2.0, 0.3]) * 1e-2, [[2e-3, 5e-4], [5e-4, 1e-3]], 10.0, 1.0, 10),
}


def _designs(name: str, *, form: str = "integral", est_form: str = "current", gamma: Any = None) -> tuple:
    plant, W, V, Q, R, h = PLANTS[name]
    est = pc.design_kalman(plant, W=W, V=V, form=est_form)
    sf = pc.design_preview(plant, Q=Q, R=R, horizon=h, form=form, gamma=gamma)
    return plant, sf, pc.design_preview(plant, Q=Q, R=R, horizon=h, form=form, gamma=gamma, estimator=est), est


def _radius(A: np.ndarray) -> float:
    return float(np.max(np.abs(np.linalg.eigvals(A))))


def _square(steps: int, p: int, period: int) -> np.ndarray:
    r = ((np.arange(steps) // (period // 2)) % 2).astype(float)
    return np.tile(r[:, None], (1, p)) * np.linspace(1.0, 0.5, p)[None]


# -- stability: the separation principle, and the loop the runtime really runs ----------------------
@pytest.mark.parametrize("name", sorted(PLANTS))
@pytest.mark.parametrize(("form", "est_form", "integrate"), [
    ("integral", "current", "measurement"), ("plain", "current", "measurement"),
    ("integral", "predictor", "measurement"), ("integral", "current", "estimate"),
    ("integral", "predictor", "estimate"), ("integral", "current", "filtered"),
    ("integral", "predictor", "filtered"),
])
def test_nominal_loop_radius_is_the_larger_of_the_law_and_the_filter(name: str, form: str, est_form: str,
                                                                     integrate: str) -> None:
    # with the error sum of C x_hat too: s(k) = s(k-1) + C x(k) - C (x - x_hat), the error autonomous; the
    # filtered sum adds the innovation's low-pass, whose input (the innovation) the nominal loop leaves
    # autonomous too: its p poles at 1 - alpha = the law's radius (O3), so the loop's radius is unchanged
    plant, sf, of, est = _designs(name, form=form, est_form=est_form)
    of = with_estimator(sf, est, integrate=integrate)
    F = loop_matrix(of, plant)
    assert F is not None
    lowpass = np.full(plant.p if integrate == "filtered" else 0, 1.0 - of.lowpass)
    if integrate == "filtered":
        assert of.lowpass == pytest.approx(1.0 - sf.spectral_radius, rel=1e-12)
    expected = np.concatenate([np.linalg.eigvals(_state_feedback_loop(sf, plant)), est.poles, lowpass])
    got = np.linalg.eigvals(F)
    # the same spectrum (the separation principle): each eigenvalue of one found in the other
    assert max(np.min(np.abs(got[:, None] - expected[None]), axis=1)) < 1e-6
    res = pc.simulate(plant, of, np.ones((30, plant.p)), start="positional")
    # the low-pass pole sits on the law's slowest one: a double eigenvalue, computed to about sqrt(eps)
    rel = 1e-7 if integrate == "filtered" else 1e-9
    assert res.closed_loop_radius == pytest.approx(max(_radius(_state_feedback_loop(sf, plant)),
                                                       float(np.abs(est.poles).max())), rel=rel)


def _state_feedback_loop(sf: Any, plant: Any) -> np.ndarray:
    """[x; s] of the plant under u = Kx x + Ki s, s+ = s + C x (r = 0): written out."""
    A, B, C = plant.A, plant.B, plant.C
    if sf.Ki is None:
        return A + B @ sf.Kx
    # s(k) = s(k-1) + C x(k); u = Kx x + Ki s(k); state [x; s(k-1)]
    n, p = A.shape[0], C.shape[0]
    top = np.hstack([A + B @ (sf.Kx + sf.Ki @ C), B @ sf.Ki])
    bottom = np.hstack([C, np.eye(p)])
    return np.vstack([top, bottom[:, :n + p]])


@pytest.mark.parametrize(("name", "disturbance", "form", "integrate"), [
    ("servo", None, "integral", "auto"), ("servo", "input", "integral", "auto"),
    ("nonminimum-phase", "output", "plain", "auto"),
    ("nonminimum-phase", "output", "integral", "measurement"),  # the shift of y and r cancels in the sum
    ("nonminimum-phase", "output", "integral", "estimate"),
    ("servo", None, "integral", "estimate"), ("servo", None, "integral", "measurement"),
    ("mimo", None, "integral", "filtered"),
])
def test_the_loop_matrix_is_the_runtimes_loop_on_a_mismatched_plant(name: str, disturbance: str | None,
                                                                     form: str, integrate: str) -> None:
    # second route: one step of the real runtime from each unit state, r = 0, read off as columns
    model0 = PLANTS[name][0]
    true = pc.DiscreteSystem(model0.A, 1.3 * model0.B, 0.9 * model0.C, dt=model0.dt)
    model = model0 if disturbance is None else with_disturbance_states(model0, where=disturbance)
    W = np.diag([1e-4] * model0.n + [1e-3] * (model.n - model0.n))
    est = pc.design_kalman(model, W=W, V=1e-4)
    of = with_estimator(pc.design_preview(model0, Q=20, R=1, horizon=7, form=form), est, integrate=integrate)
    assert of.disturbance == disturbance
    F = loop_matrix(of, true)
    assert F is not None
    npl, ne, ns, p = true.n, est.n, F.shape[0] - true.n - est.n, true.p
    cols = []
    for j in range(F.shape[0]):
        z = np.zeros(F.shape[0])
        z[j] = 1.0
        rt = of.runtime()
        rt.reset()
        rt.filter.reset(z[npl:npl + ne])
        if ns:
            rt.inner._esum[...] = z[npl + ne:npl + ne + p]  # the error sum s(k-1)
            rt._eb[...] = z[npl + ne + p:]  # the filtered sum's e_bar(k-1)
        xp = z[:npl]
        u = rt.step(None, true.C @ xp, np.zeros((8, true.p)))
        rt.applied(u)
        nxt = [true.A @ xp + true.B @ u, rt.filter.predicted]
        if ns:
            nxt += [rt.inner.error_sum, rt._eb]
        cols.append(np.concatenate(nxt))
    np.testing.assert_allclose(np.column_stack(cols), F, rtol=0, atol=1e-12)


def test_a_mismatched_plant_can_be_unstable_though_law_and_filter_are_not() -> None:
    # the radius is the true loop's: at 1.5x the input gain the state-feedback loop is stable (0.92) and the
    # loop through the filter, designed on the nominal model, is not (1.04)
    _, sf, of, _est = _designs("servo")
    plant = pc.models.servomechanism(input_gain=-1.5)
    res = pc.simulate(plant, of, np.ones(20), start="positional", on_divergence="flag")
    sf_res = pc.simulate(plant, sf, np.ones(20), start="positional", on_divergence="flag")
    assert sf_res.closed_loop_radius < 1 < res.closed_loop_radius and res.unstable
    assert res.closed_loop_radius == pytest.approx(_radius(loop_matrix(of, plant)), rel=1e-12)
    with pytest.raises(pc.SimulationError):
        pc.simulate(plant, of, np.ones(20), start="positional")


# -- the controller reads y only -----------------------------------------------------------------
def test_simulate_never_hands_the_state(monkeypatch: pytest.MonkeyPatch) -> None:
    seen: list[Any] = []
    step = OutputFeedbackRuntime.step

    def spy(self: Any, x: Any, *args: Any, **kw: Any) -> Any:
        seen.append(x)
        return step(self, x, *args, **kw)

    monkeypatch.setattr(OutputFeedbackRuntime, "step", spy)
    _, _, of, _ = _designs("servo")
    pc.simulate(SERVO, of, np.ones(40), x0=np.ones(4), state_noise=np.ones((40, 4)), start="positional")
    assert len(seen) == 40 and all(x is None for x in seen)


def test_a_state_feedback_runtime_refuses_no_state() -> None:
    for ctrl in (pc.design_preview(SERVO, Q=20, R=1, horizon=7),
                 pc.design_apc(SERVO, Q=20, R=1, horizon=7, Gamma=0.01)):
        with pytest.raises(ValueError, match=r"x is None, but this controller reads the state"):
            kinds.runtime_of(ctrl).step(None, np.zeros(1), np.zeros((8, 1)))


# -- performance with noise on the measured output only ---------------------------------------------
#: the issue's 1.3, with the default error sum without disturbance states, the filtered sum (O3)-(O4)
#: (2000 samples, V the sensor's variance, W = 1e-5 on the input; outside the tests, 20 draws, median [max]):
#: servo 1.238 [1.255], chain 1.004 [1.006], unstable 1.148 [1.170], non-minimum phase (docs/estimation.md
#: 5a). Summing y, the default before, gave the servo 1.298 [1.323] (11/20 within 1.3), and its bound was 1.45.
IAE_BOUND = {"servo": 1.3, "chain": 1.3, "unstable": 1.3, "nonminimum-phase": 1.3}


@pytest.mark.parametrize("name", sorted(IAE_BOUND))
def test_noisy_output_feedback_is_near_the_true_state(name: str) -> None:
    # the criterion: noise std 1 % of the step on y only, sum |true y - r| over a 2000-sample
    # square wave, against the same law fed the true state without noise
    plant, _W, _V, Q, R, h = PLANTS[name]
    sf = pc.design_preview(plant, Q=Q, R=R, horizon=h)
    est = pc.design_kalman(plant, W=1e-5 * np.eye(plant.m), V=1e-4 * np.eye(plant.p), G=plant.B)
    of = pc.design_preview(plant, Q=Q, R=R, horizon=h, estimator=est)
    r = _square(2000, plant.p, 400)
    ideal = pc.simulate(plant, sf, r, start="positional")
    ratios = []
    for seed in range(3):
        res = pc.simulate(plant, of, r, noise=pc.NoiseSpec(std=0.01, seed=seed), start="positional")
        ratios.append(np.abs(res.y - r).sum() / np.abs(ideal.y - r).sum())
    assert min(ratios) >= 1.0 and max(ratios) < IAE_BOUND[name], ratios


def test_h_infinity_gains_with_a_filter_track_too() -> None:
    # certainty equivalence: the H-infinity law on the estimate; the same criterion as the LQ law's
    gamma = 1.2 * pc.minimal_gamma(SERVO, Q=20, R=1, horizon=7)
    sf = pc.design_preview(SERVO, Q=20, R=1, horizon=7, gamma=gamma)
    est = pc.design_kalman(SERVO, W=1e-5, V=1e-4, G=SERVO.B)
    of = pc.design_preview(SERVO, Q=20, R=1, horizon=7, gamma=gamma, estimator=est)
    r = _square(2000, 1, 400)
    ideal = pc.simulate(SERVO, sf, r, start="positional")
    res = pc.simulate(SERVO, of, r, noise=pc.NoiseSpec(std=0.01, seed=4), start="positional")
    assert np.abs(res.y - r).sum() / np.abs(ideal.y - r).sum() < IAE_BOUND["servo"]


@pytest.mark.parametrize("name", [*sorted(IAE_BOUND), "mimo"])
def test_integrating_the_estimate_keeps_the_noise_out_of_the_error_sum(name: str) -> None:
    # the same criterion with integrate="estimate" (O3): the error sum adds up C x(k|k), not the noisy y.
    # Paired draws (same seed): never worse than summing y by more than the noise between draws, and
    # within the 1.3x on every plant whose noise-free IAE is not tiny (20 draws, outside the
    # tests: servo 1.298 -> 1.196 median, docs/estimation.md section 5). The 2x2 plant's noise-free IAE
    # is so small that only the comparison is meaningful there.
    plant, _W, _V, Q, R, h = PLANTS[name]
    sf = pc.design_preview(plant, Q=Q, R=R, horizon=h)
    est = pc.design_kalman(plant, W=1e-5 * np.eye(plant.m), V=1e-4 * np.eye(plant.p), G=plant.B)
    by_y, by_xhat = with_estimator(sf, est, integrate="measurement"), with_estimator(sf, est, integrate="estimate")
    assert (by_y.integrate, by_xhat.integrate) == ("measurement", "estimate")
    r = _square(2000, plant.p, 400)
    ideal = np.abs(pc.simulate(plant, sf, r, start="positional").e).sum()
    for seed in range(2):
        noise = pc.NoiseSpec(std=0.01, seed=seed)
        a = np.abs(pc.simulate(plant, by_y, r, noise=noise, start="positional").e).sum() / ideal
        b = np.abs(pc.simulate(plant, by_xhat, r, noise=noise, start="positional").e).sum() / ideal
        assert 1.0 - 1e-3 <= b < a + 0.005, (a, b)
        if name != "mimo":
            assert b < 1.3, b


def test_integrate_auto_is_the_estimate_only_where_that_is_offset_free() -> None:
    # (O4): the estimate with one disturbance state per output (offset-free there), else the filtered sum,
    # whose corner is the law's slowest pole
    ctrl = pc.design_preview(SERVO, Q=20, R=1, horizon=7)
    plain = pc.design_kalman(SERVO, W=1e-4, V=1e-4)
    aug = with_disturbance_states(SERVO, where="input")
    assert with_estimator(ctrl, plain).integrate == "filtered"
    assert with_estimator(ctrl, plain).lowpass == pytest.approx(1.0 - ctrl.spectral_radius, rel=1e-12)
    assert with_estimator(ctrl, plain, integrate="measurement").lowpass == 0.0
    assert with_estimator(ctrl, pc.design_kalman(aug, W=[1e-4] * 4 + [1e-6], V=1e-4)).integrate == "estimate"
    # fewer disturbance states than outputs: the innovation need not vanish, so the filtered sum
    mimo = PLANTS["mimo"][0]
    one = with_disturbance_states(mimo, where="output", channels=[1])
    est_one = pc.design_kalman(one, W=[1e-3] * 4 + [1e-4], V=1e-4)
    assert with_estimator(pc.design_preview(mimo, Q=10, R=1, horizon=5), est_one).integrate == "filtered"
    with pytest.raises(ValueError, match=r"integrate must be one of"):
        with_estimator(ctrl, plain, integrate="smoothed")
    # a filtered sum built by hand without its corner would be the estimate's sum: refused
    with pytest.raises(ValueError, match=r"lowpass must be in \(0, 1\] with integrate='filtered'"):
        pc.estimator.OutputFeedbackController(ctrl, plain, integrate="filtered")


@pytest.mark.parametrize(("disturbance", "integrate", "offset_free"), [
    (None, "measurement", True), (None, "estimate", False), ("output", "estimate", True),
    ("input", "estimate", True), ("output", "measurement", True), (None, "filtered", True),
    ("output", "filtered", True),
])
def test_the_steady_offset_of_each_error_sum_is_the_loops_dc_gain(disturbance: str | None, integrate: str,
                                                                   offset_free: bool) -> None:
    # a 30 % input-gain error on the 2x2 plant (stable, no integrator, so u(inf) != 0 and the filter's model
    # is wrong at steady state). Two routes to the steady error: a long noise-free run, and the DC gain
    # from r to e of the whole loop (python-control on closed_loop(plant)). Summing C x_hat is offset-free
    # only with one disturbance state per output (the innovation then vanishes, (O4)); summing y always.
    import control as ct

    mimo = PLANTS["mimo"][0]
    true = mimo.with_matrices(B=0.7 * mimo.B)
    model = mimo if disturbance is None else with_disturbance_states(mimo, where=disturbance)
    est = pc.design_kalman(model, W=[1e-3] * 4 + [1e-3] * (model.n - 4), V=1e-4)
    of = with_estimator(pc.design_preview(mimo, Q=10, R=1, horizon=5), est, integrate=integrate)
    r = np.tile([1.0, -0.5], (1500, 1))
    res = pc.simulate(true, of, r, start="positional")
    dc = np.real(ct.dcgain(of.closed_loop(true).system))  # rows [y; u; e], columns r_ahead
    e_dc = dc[-2:] @ np.array([1.0, -0.5])
    np.testing.assert_allclose(res.e[-1], e_dc, rtol=0, atol=1e-8)
    if offset_free:
        assert np.abs(res.e[-1]).max() < 1e-8
    else:
        assert np.abs(res.e[-1]).max() > 1e-3


# -- offset-free tracking ----------------------------------------------------------------------------
def _steady(ctrl: Any, plant: Any, **kw: Any) -> float:
    res = pc.simulate(plant, ctrl, np.ones(2000), start="positional", **kw)
    return float(res.y[-1, 0])


def test_offset_free_by_the_integral_form() -> None:
    # a constant unmeasured input disturbance on a plant with a 30 % gain error: the integral form's
    # error sum reads the measured y, so e -> 0 (its steady state is y = r)
    plant = pc.DiscreteSystem(SERVO.A, 0.7 * SERVO.B, SERVO.C, dt=SERVO.dt)
    est = pc.design_kalman(SERVO, W=1e-4, V=1e-4)
    integral = pc.design_preview(SERVO, Q=20, R=1, horizon=7, estimator=est)
    assert abs(_steady(integral, plant, input_disturbance=0.3) - 1.0) < 1e-6


@pytest.mark.parametrize("name", ["unstable", "nonminimum-phase"])
@pytest.mark.parametrize("error", ["B x1.3", "C x0.7"])
def test_the_default_error_sum_is_offset_free_under_a_disturbance_and_a_gain_error(name: str, error: str) -> None:
    # the default without disturbance states (the filtered sum, (O4)) on plants no default was chosen on: a
    # constant input disturbance and a gain error in B or in C leave no steady error, where summing C x_hat
    # (the control) leaves one; the run's last error against the loop's DC gain (python-control), two routes
    import control as ct

    plant = PLANTS[name][0]
    est = pc.design_kalman(plant, W=1e-5, V=1e-4, G=plant.B)
    of = pc.design_preview(plant, Q=10, R=1, horizon=20, estimator=est)
    assert of.integrate == "filtered"
    true = plant.with_matrices(B=1.3 * plant.B) if error.startswith("B") else plant.with_matrices(C=0.7 * plant.C)
    by_estimate = with_estimator(of.controller, est, integrate="estimate")
    for ctrl, offset_free in ((of, True), (by_estimate, False)):
        res = pc.simulate(true, ctrl, np.ones(3000), start="positional", input_disturbance=0.05)
        assert res.closed_loop_radius < 1.0
        if offset_free:
            assert abs(res.e[-1, 0]) < 1e-8
            assert abs(np.real(np.ravel(ct.dcgain(ctrl.closed_loop(true).system)))[-1]) < 1e-8  # [y; u; e] from r
        else:
            assert abs(res.e[-1, 0]) > 1e-3


def test_a_disturbance_state_removes_the_disturbance_and_the_gain_error() -> None:
    # the model route: an input disturbance state in the filter, whose estimate the law subtracts. The
    # plain form's own steady state is not y = r (its cost weighs u, not du: 0.3076 on the servo); the
    # disturbance and the gain error leave it where it is, and without the disturbance state they move it
    plant = pc.DiscreteSystem(SERVO.A, 0.7 * SERVO.B, SERVO.C, dt=SERVO.dt)
    aug = with_disturbance_states(SERVO, where="input")
    est_d = pc.design_kalman(aug, W=np.diag([1e-4] * 4 + [1e-2]), V=1e-4)
    plain_d = pc.design_preview(SERVO, Q=20, R=1, horizon=7, form="plain", estimator=est_d)
    plain = pc.design_preview(SERVO, Q=20, R=1, horizon=7, form="plain",
                              estimator=pc.design_kalman(SERVO, W=1e-4, V=1e-4))
    nominal = _steady(pc.design_preview(SERVO, Q=20, R=1, horizon=7, form="plain"), SERVO)
    assert abs(_steady(plain_d, plant, input_disturbance=0.3) - nominal) < 1e-6
    assert abs(_steady(plain, plant, input_disturbance=0.3) - nominal) > 0.05  # the control


def test_an_output_disturbance_state_estimates_an_offset_of_the_measurement() -> None:
    # a plant without an integrator (on the servo an output offset is not detectable: refused)
    plant = PLANTS["nonminimum-phase"][0]
    with pytest.raises(pc.EstimatorDesignError, match="not detectable"):
        with_disturbance_states(SERVO, where="output")
    aug = with_disturbance_states(plant, where="output")
    est = pc.design_kalman(aug, W=np.diag([1e-4] * plant.n + [1e-2]), V=1e-4)
    ctrl = pc.design_preview(plant, Q=10, R=1, horizon=20, estimator=est)
    offset = np.full((1500, 1), 0.2)  # a constant at the measured output
    res = pc.simulate(plant, ctrl, np.ones(1500), noise=offset, start="positional")
    # the filter attributes it to the disturbance state; the law sees y - d and r - d, its error sum the
    # filter's output C x_hat + d_hat (integrate="auto" with p disturbance states), whose steady state is
    # the measured one (the innovation vanishes, (O4)): the measured output settles at r
    assert abs(res.extra["x_hat"][-1, -1] - 0.2) < 1e-6
    assert abs(res.y_measured[-1, 0] - 1.0) < 1e-6


# -- the filter inside, x0_hat, missing samples, saturation -----------------------------------------
def test_the_filter_sees_the_saturated_input() -> None:
    _, _sf, of, est = _designs("servo")
    r = np.r_[np.zeros(5), np.ones(95)]
    res = pc.simulate(SERVO, of, r, noise=pc.NoiseSpec(std=0.01, seed=3), u_max=0.4, u_min=-0.4,
                      start="positional")
    assert np.all(np.abs(res.u) <= 0.4) and np.isclose(np.abs(res.u).max(), 0.4)
    # by hand: a filter fed the same measurements and the inputs the plant got (saturated)
    kf = KalmanFilterRuntime(est)
    for k in range(100):
        xh = kf.update(res.y_measured[k])
        kf.predict(res.u[k])
    np.testing.assert_allclose(res.extra["x_hat"][-1], xh, rtol=0, atol=1e-12)


def test_a_missing_measurement_skips_the_update() -> None:
    # a user's loop with samples lost (NaN): the runtime's filter equals one fed the same NaN by hand
    _, _, of, est = _designs("servo")
    rt, kf = of.runtime(), KalmanFilterRuntime(est)
    rt.reset()
    rng = np.random.default_rng(5)
    x = np.zeros(SERVO.n)
    for k in range(120):
        y = SERVO.C @ x + 0.01 * rng.standard_normal(1)
        if k in (30, 31, 60):
            y = np.array([np.nan])
        u = rt.step(None, y, np.ones((8, 1)))
        rt.applied(u)
        kf.update(y)
        kf.predict(u)
        np.testing.assert_allclose(rt.filter.predicted, kf.predicted, rtol=0, atol=1e-12)
        x = SERVO.A @ x + SERVO.B @ u
    assert abs((SERVO.C @ x)[0] - 1.0) < 0.05 and np.isfinite(u).all()


def test_x0_hat_is_the_filters_prior_not_the_plants_state() -> None:
    est = pc.design_kalman(SERVO, W=1e-4, V=1e-4)
    ctrl = pc.design_preview(SERVO, Q=20, R=1, horizon=7)
    x0 = np.array([0.2, 0.1, 0.0, 0.0])
    wrong = with_estimator(ctrl, est)
    right = with_estimator(ctrl, est, x0_hat=x0)
    r = np.zeros(60)
    a = pc.simulate(SERVO, wrong, r, x0=x0, start="positional")
    b = pc.simulate(SERVO, right, r, x0=x0, start="positional")
    np.testing.assert_allclose(b.extra["x_hat"][0], x0 + est.M @ (SERVO.C @ x0 - SERVO.C @ x0), atol=1e-15)
    assert np.abs(b.y).sum() < np.abs(a.y).sum()


def test_apc_and_mrac_take_an_estimator() -> None:
    est = pc.design_kalman(SERVO, W=1e-4, V=1e-4)
    for ctrl in (pc.design_apc(SERVO, Q=20, R=1, horizon=7, Gamma=0.01, estimator=est),
                 pc.design_mrac(SERVO, Q=20, R=1, Gamma=0.5, estimator=est)):
        assert kinds.kind_of(ctrl).name == "output_feedback"
        res = pc.simulate(SERVO, ctrl, np.r_[np.zeros(5), np.ones(295)], noise=pc.NoiseSpec(std=0.01, seed=1),
                          start="positional")
        assert abs(res.y[-50:, 0].mean() - 1.0) < 0.05


def test_bad_compositions_are_refused() -> None:
    est = pc.design_kalman(SERVO, W=1e-4, V=1e-4)
    ctrl = pc.design_preview(SERVO, Q=20, R=1, horizon=7)
    with pytest.raises(TypeError, match="must be a KalmanEstimator"):
        with_estimator(ctrl, "kalman")
    with pytest.raises(TypeError, match="whose kind reads the state"):
        with_estimator(with_estimator(ctrl, est), est)
    other = pc.design_kalman(pc.models.servomechanism(stiffness=2.0), W=1e-4, V=1e-4)
    with pytest.raises(ValueError, match="must be the controller's design model"):
        with_estimator(ctrl, other)
    with pytest.raises(ValueError, match="x0_hat must have shape"):
        with_estimator(ctrl, est, x0_hat=[1.0, 2.0])


# -- the [estimator] table -------------------------------------------------------------------------
def _config(estimator: dict[str, Any], design: dict[str, Any] | None = None) -> dict[str, Any]:
    return {"system": {"model": "servo"}, "design": design or {"Q": 20, "R": 1, "horizon": 7},
            "estimator": estimator,
            "reference": {"kind": "step", "value": 1.0, "time": 1.0}, "simulation": {"duration": 20.0},
            "noise": {"std": 0.01, "seed": 2}}


@pytest.mark.parametrize("table", [
    {"V": 1e-4, "W": 1e-5, "G": "B"},
    {"V": 1e-4, "W": [1e-4, 1e-4, 1e-3, 1e-3], "form": "predictor"},
    {"V": 1e-4, "W": 1e-4, "disturbance": "input", "disturbance_W": 1e-2, "x0_hat": [0, 0, 0, 0, 0.1]},
])
def test_an_estimator_table_designs_what_the_python_call_designs(table: dict[str, Any]) -> None:
    from previewctl.config import design_from_config, parse_config

    cfg = parse_config(_config(table))
    des = design_from_config(cfg)
    # the Python route, written out from the table
    model = SERVO if "disturbance" not in table else with_disturbance_states(SERVO, where="input")
    G = SERVO.B if table.get("G") == "B" else None
    W = np.diag(np.broadcast_to(np.asarray(table["W"], dtype=float), (4 if G is None else 1,)))
    if "disturbance" in table:
        W = np.diag([table["W"]] * 4 + [table["disturbance_W"]])
    est = pc.design_kalman(model, W=W, V=table["V"], G=G, form=table.get("form", "current"))
    ref = pc.design_preview(SERVO, Q=20, R=1, horizon=7, estimator=est)
    if "x0_hat" in table:
        ref = with_estimator(ref.controller, est, x0_hat=table["x0_hat"])
    assert des.kind == "output_feedback" and kinds.kind_of(des.controller).name == "output_feedback"
    np.testing.assert_array_equal(des.controller.estimator.L, est.L)
    sim = cfg.simulation
    a = pc.simulate(cfg.model, des.controller, sim.reference, **sim.keywords())
    b = pc.simulate(SERVO, ref, sim.reference, **sim.keywords())
    np.testing.assert_array_equal(a.u, b.u)


@pytest.mark.parametrize(("table", "message"), [
    ({"W": 1e-4}, r"estimator.V: required"),
    ({"V": 1e-4, "W": [1, 2]}, r"estimator.W: expected a number, a list of 4 numbers"),
    ({"V": 1e-4, "W": 1e-4, "G": [[1.0]]}, r'estimator.G: expected "B" or a matrix of n = 4 rows'),
    ({"V": 1e-4, "W": 1e-4, "form": "filter"}, r'estimator.form: expected one of "current", "predictor"'),
    ({"V": 1e-4, "W": 1e-4, "channels": [0]}, r'estimator.channels: only with disturbance'),
    ({"V": 1e-4, "W": 1e-4, "x0_hat": [1.0]}, r"estimator.x0_hat: expected a list of 4 numbers"),
    ({"V": 1e-4, "W": 1e-4, "Wx": 1}, r"unknown key estimator.Wx \(did you mean W\?\)"),
])
def test_a_bad_estimator_table_names_the_key(table: dict[str, Any], message: str) -> None:
    from previewctl.config import parse_config

    with pytest.raises(pc.ConfigError, match=message):
        parse_config(_config(table))


def test_an_estimator_for_a_kind_that_does_not_read_the_state_is_refused_or_infeasible() -> None:
    from previewctl.config import design_from_config, parse_config

    # V not positive definite: the filter's own check, named under the table
    with pytest.raises((pc.ConfigError, pc.DesignError), match=r"V"):
        design_from_config(parse_config(_config({"V": 0.0, "W": 1e-4})))


# -- export: the whole dynamic controller as python-control systems ----------------------------------
@pytest.mark.parametrize(("est_form", "disturbance", "integrate"), [
    ("current", None, "auto"), ("predictor", None, "auto"), ("current", "input", "auto"),
    ("current", None, "estimate"), ("predictor", None, "estimate"), ("current", "input", "measurement"),
    ("current", None, "measurement"), ("current", "input", "filtered"),
])
def test_to_control_is_the_runtime(est_form: str, disturbance: str | None, integrate: str) -> None:
    import control as ct

    model = SERVO if disturbance is None else with_disturbance_states(SERVO, where=disturbance)
    est = pc.design_kalman(model, W=np.diag([1e-4] * model.n), V=1e-4, form=est_form)
    of = with_estimator(pc.design_preview(SERVO, Q=20, R=1, horizon=7), est, integrate=integrate)
    r = np.r_[np.zeros(10), np.ones(60), 0.5 * np.ones(50)]
    # a mismatched plant (the loop may even be unstable: the controller's map from y to u is what is compared)
    res = pc.simulate(pc.models.servomechanism(inertia_load=1.3), of, r, noise=pc.NoiseSpec(std=0.01, seed=1),
                      start="positional", on_divergence="flag")
    K = of.to_control()
    h = of.horizon
    ahead = np.r_[r, np.full(h, r[-1])][h:h + len(r)]
    U = np.vstack([res.y_measured[:, 0], ahead])
    out = ct.forced_response(K, T=np.arange(len(r)) * SERVO.dt, U=U)
    np.testing.assert_allclose(np.ravel(out.outputs), res.u[:, 0], rtol=1e-10, atol=1e-10)


def test_the_closed_loop_is_simulate_and_its_poles_are_the_loops() -> None:
    import control as ct

    true = pc.models.servomechanism(inertia_load=1.3)
    _, _, of, _ = _designs("servo")
    cl = of.closed_loop(true)
    F = loop_matrix(of, true)
    poles = cl.system.poles()
    assert max(np.min(np.abs(np.linalg.eigvals(F)[:, None] - poles[None]), axis=1)) < 1e-9
    closed = ct.feedback(cl.loop, ct.ss([], [], [], np.eye(1), SERVO.dt), sign=-1)
    assert max(np.min(np.abs(np.linalg.eigvals(F)[:, None] - closed.poles()[None]), axis=1)) < 1e-9
    # the reference path: r_ahead = r(k + h) drives the same run simulate makes (noise-free)
    r = np.r_[np.zeros(12), np.ones(60)]
    res = pc.simulate(true, of, r, start="positional")
    h = of.horizon
    ahead = np.r_[r, np.full(h, r[-1])][h:h + len(r)]
    out = ct.forced_response(cl.system, T=np.arange(len(r)) * SERVO.dt, U=ahead[None])
    np.testing.assert_allclose(out.outputs[0], res.y[:, 0], rtol=0, atol=1e-10)
    np.testing.assert_allclose(out.outputs[1], res.u[:, 0], rtol=0, atol=1e-10)
    np.testing.assert_allclose(out.outputs[2], res.e[:, 0], rtol=0, atol=1e-10)


def test_an_adaptive_law_has_no_linear_form() -> None:
    est = pc.design_kalman(SERVO, W=1e-4, V=1e-4)
    with pytest.raises(ValueError, match="only a fixed linear law"):
        pc.design_apc(SERVO, Q=20, R=1, horizon=7, Gamma=0.01, estimator=est).to_control()


def test_the_filter_hears_the_known_disturbance() -> None:
    # a plant with a disturbance input E, the disturbance previewed by the law: the filter's time update
    # reads d(k) (eq (K6)); by hand, a filter fed y, u and d gives the same estimates
    plant = pc.DiscreteSystem(SERVO.A, SERVO.B, SERVO.C, E=SERVO.B, dt=SERVO.dt)
    est = pc.design_kalman(plant, W=1e-4, V=1e-4)
    of = pc.design_preview(plant, Q=20, R=1, horizon=7, preview_disturbance=True, estimator=est)
    d = np.r_[np.zeros(20), 0.3 * np.ones(60)]
    res = pc.simulate(plant, of, np.ones(80), disturbance=d, noise=pc.NoiseSpec(std=0.01, seed=2),
                      start="positional")
    kf = KalmanFilterRuntime(est)
    for k in range(80):
        xh = kf.update(res.y_measured[k])
        kf.predict(res.u[k], np.array([d[k]]))
    np.testing.assert_allclose(res.extra["x_hat"][-1], xh, rtol=0, atol=1e-12)


_FOLDED = [("servo", "current", "integral", None), ("servo", "predictor", "integral", None),
           ("servo", "current", "plain", "input"), ("nonminimum-phase", "current", "integral", "output"),
           ("mimo", "predictor", "integral", None), ("servo", "current", "integral", "input"),
           ("mimo", "current", "integral", "output")]


@pytest.mark.parametrize(("name", "est_form", "form", "disturbance", "integrate", "wide"), [
    *((*case, integrate, False) for case in _FOLDED for integrate in ("measurement", "estimate", "filtered")),
    # a long window (h = 800): the narrow rows of x(k|k), e(k), s(k) are a second product
    ("servo", "predictor", "integral", None, "estimate", True),
    ("nonminimum-phase", "current", "integral", "output", "measurement", True),
])
def test_the_folded_step_equals_the_general_one(name: str, est_form: str, form: str, disturbance: Any,
                                                integrate: str, wide: bool) -> None:
    # the fast path (one product for the update and the law) against the general path of the same runtime,
    # over a run with a dropout (which leaves the steady state and comes back) and saturation
    plant, W, V, Q, R, h = PLANTS[name]
    if wide:
        h = 800
    model = plant if disturbance is None else with_disturbance_states(plant, where=disturbance)
    Wx = np.diag(W) if np.ndim(W) == 2 else np.broadcast_to(np.asarray(W, dtype=float), (plant.n,))
    Wm = np.diag(np.r_[Wx, [1e-2] * (model.n - plant.n)])
    est = pc.design_kalman(model, W=Wm, V=V, form=est_form)
    of = with_estimator(pc.design_preview(plant, Q=Q, R=R, horizon=h, form=form), est, integrate=integrate)
    fast, slow = of.runtime(), of.runtime()
    slow._M1 = None
    assert fast._M1 is not None and fast._wide is wide
    rng = np.random.default_rng(7)
    x = np.zeros(plant.n)
    for k in range(150):
        y = plant.C @ x + 0.01 * rng.standard_normal(plant.p)
        if k in (40, 41):
            y = np.full(plant.p, np.nan)
        rw = np.ones((h + 1, plant.p)) * (k >= 10)
        ua, ub = fast.step(None, y, rw), slow.step(None, y, rw)
        np.testing.assert_allclose(ua, ub, rtol=1e-12, atol=1e-12)
        u = np.clip(ua, -2.0, 2.0)
        fast.applied(u)
        slow.applied(u)
        x = plant.A @ x + plant.B @ u
    np.testing.assert_allclose(fast.record()["x_hat"], slow.record()["x_hat"], rtol=1e-12, atol=1e-12)


def test_a_campaign_design_reads_through_an_estimator() -> None:
    # a [[design]] with an estimator table: each case's row is the simulate of the same controller
    pytest.importorskip("pyarrow")
    spec = {
        "campaign": {"name": "of", "seed": 5, "samples": 3},
        "plant": {"model": "servo", "inertia_load": {"dist": "uniform", "low": 0.9, "high": 1.1}},
        "design": [{"name": "of", "kind": "preview", "Q": 20, "R": 1, "horizon": 7,
                    "estimator": {"V": 1e-4, "W": 1e-5, "G": "B"}}],
        "reference": {"kind": "step", "time": 1.0},
        "simulation": {"duration": 10.0},
        "metrics": {"names": ["iae", "max_abs_u"]},
    }
    rows = pc.campaign.run_serial(spec)
    assert rows.column("controller").to_pylist() == ["output_feedback"] * 3
    est = pc.design_kalman(SERVO, W=1e-5, V=1e-4, G=SERVO.B)
    of = pc.design_preview(SERVO, Q=20, R=1, horizon=7, estimator=est)
    for row in rows.to_pylist():
        plant = pc.models.servomechanism(inertia_load=row["plant.inertia_load"])
        res = pc.simulate(plant, of, (np.arange(51) * 0.2 >= 1.0).astype(float), start="positional")
        assert row["max_abs_u"] == pytest.approx(float(np.abs(res.u).max()), rel=1e-12)
    bad = dict(spec, design=[dict(spec["design"][0], estimator={"V": 1e-4})])
    with pytest.raises(pc.ConfigError, match=r"estimator.W: required"):
        pc.campaign.run_serial(bad)


def test_a_copied_runtime_goes_on_as_the_original() -> None:
    # the fast path's two buffers are rebuilt by copy and pickle (a copied view would no longer be a view)
    import copy
    import pickle

    _, _, of, _ = _designs("servo")
    rt = of.runtime()
    rng = np.random.default_rng(3)
    ys = 0.01 * rng.standard_normal((60, 1))
    rw = np.ones((8, 1))
    for k in range(30):
        rt.applied(rt.step(None, ys[k], rw))
    twins = [copy.deepcopy(rt), pickle.loads(pickle.dumps(rt))]
    u_mid = rt.step(None, ys[30], rw)  # and one copied between step and applied
    twins.append(copy.deepcopy(rt))
    for twin in twins[:2]:
        np.testing.assert_array_equal(twin.step(None, ys[30], rw), u_mid)
    for k in range(30, 60):
        if k > 30:
            u_mid = rt.step(None, ys[k], rw)
            for twin in twins:
                np.testing.assert_array_equal(twin.step(None, ys[k], rw), u_mid)
        rt.applied(u_mid)
        for twin in twins:
            twin.applied(u_mid)


def test_a_campaign_estimator_table_passes_every_option_of_the_wrap() -> None:
    # integrate (and the other with_estimator keywords) reach the campaign's design as they reach
    # `previewctl simulate`'s: the design on the nominal plant is the Python call's
    from previewctl.campaign import parse_campaign
    from previewctl.campaign.plan import design_on

    spec = parse_campaign({
        "campaign": {"name": "of", "seed": 5, "samples": 2},
        "plant": {"model": "servo", "inertia_load": {"dist": "uniform", "low": 0.9, "high": 1.1}},
        "design": [{"name": "of", "kind": "preview", "Q": 20, "R": 1, "horizon": 7,
                    "estimator": {"V": 1e-4, "W": 1e-5, "G": "B", "integrate": "estimate"}}],
        "reference": {"kind": "step", "time": 1.0},
        "simulation": {"duration": 10.0},
    })
    ctrl, _ = design_on(spec.designs[0], SERVO)
    est = pc.design_kalman(SERVO, W=1e-5, V=1e-4, G=SERVO.B)
    lq = pc.design_preview(SERVO, Q=20, R=1, horizon=7)
    ref = pc.estimator.with_estimator(lq, est, integrate="estimate")
    r = (np.arange(51) * 0.2 >= 1.0).astype(float)
    a = pc.simulate(SERVO, ctrl, r, start="positional")
    b = pc.simulate(SERVO, ref, r, start="positional")
    np.testing.assert_array_equal(a.u, b.u)
    measured = pc.simulate(SERVO, pc.estimator.with_estimator(lq, est, integrate="measurement"), r,
                           start="positional")
    assert not np.array_equal(a.u, measured.u)  # the option changed the law
