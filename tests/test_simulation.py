"""Closed-loop simulation: closed forms, preview, nonlinear plants, options, errors.

Each expected value names its source next to it. The two implementations of
the loop (the vectorized path for a linear plant and a fixed design, and the
plain step-by-step loop) must agree to 1e-12.
"""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest

import previewctl as pc
from previewctl.runtime import PreviewRuntime
from previewctl.simulation import (
    NoiseSpec,
    NonlinearPlant,
    SimulationError,
    SimulationResult,
    simulate,
)

H = 7


def _servo_continuous() -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    # the docstring of pc.models.servomechanism: state [theta_M, theta_L, w_M, w_L],
    # J_M th_M'' = -k (th_M - th_L) + b u, J_L th_L'' = k (th_M - th_L); k = 1.25, J = 1, b = -1
    k = 1.25
    A = np.array([[0, 0, 1, 0], [0, 0, 0, 1], [-k, k, 0, 0], [k, -k, 0, 0]], dtype=float)
    B = np.array([[0.0], [0.0], [-1.0], [0.0]])
    C = np.array([[0.0, 1.0, 0.0, 0.0]])
    return A, B, C


LOAD_TORQUE = np.array([[0.0], [0.0], [0.0], [1.0]])


@pytest.fixture(scope="module")
def servo() -> pc.DiscreteSystem:
    return pc.models.servomechanism()


@pytest.fixture(scope="module")
def servo_e() -> pc.DiscreteSystem:
    A, B, C = _servo_continuous()
    return pc.DiscreteSystem.from_continuous(A, B, C, E=LOAD_TORQUE, dt=0.2)


@pytest.fixture(scope="module")
def integral(servo: pc.DiscreteSystem) -> pc.PreviewController:
    # the paper's section 4.1 weights: Q = 20, R = 1, h = 7
    return pc.design_preview(servo, Q=20, R=1, horizon=H)


@pytest.fixture(scope="module")
def integral_e(servo_e: pc.DiscreteSystem) -> pc.PreviewController:
    return pc.design_preview(servo_e, Q=20, R=1, horizon=H, preview_disturbance=True)


class ZeroController:
    """A RuntimeController that applies u = 0 and records its step count."""

    horizon = 0
    m = 1

    def __init__(self) -> None:
        self.k = 0

    def reset(self) -> None:
        self.k = 0

    def step(self, x, y, r_window, d_window=None):  # type: ignore[no-untyped-def]
        self.k += 1
        return np.zeros(1)

    def record(self) -> dict[str, np.ndarray]:
        return {"calls": np.array(self.k)}


def _scalar(a: float, b: float = 0.5) -> pc.DiscreteSystem:
    return pc.DiscreteSystem([[a]], [[b]], [[1.0]], dt=0.1)


def _assert_same_run(a: SimulationResult, b: SimulationResult, tol: float = 1e-12) -> None:
    assert a.x.shape == b.x.shape
    for key in ("x", "y", "u", "e", "y_measured"):
        ref = getattr(b, key)
        scale = max(np.abs(ref).max(), 1.0)
        np.testing.assert_allclose(getattr(a, key), ref, rtol=0, atol=tol * scale, err_msg=key)


# -- layer 1: closed forms ---------------------------------------------------
def test_scalar_plain_lq_closed_form() -> None:
    a, b, Q, R, h = 1.2, 0.5, 2.0, 1.0, 5
    ctrl = pc.design_preview(_scalar(a, b), Q=Q, R=R, horizon=h, form="plain")
    # scalar DARE P = Q + a^2 P - (a b P)^2 / (R + b^2 P), positive root of
    # b^2 P^2 + (R (1 - a^2) - Q b^2) P - Q R = 0
    c1 = R * (1 - a * a) - Q * b * b
    P = (-c1 + math.sqrt(c1 * c1 + 4 * b * b * Q * R)) / (2 * b * b)
    s = R + b * b * P
    Kx = -a * b * P / s
    acl = a + b * Kx
    # preview gains by dynamic programming on V = P x^2 - 2 x sum_j acl^j Q r(k+j):
    # Kd[0] = 0, Kd[i] = b acl^(i-1) Q / (R + b^2 P)  (Tomizuka 1975; Katayama et al. 1985)
    Kd = np.array([0.0] + [b * acl ** (i - 1) * Q / s for i in range(1, h + 1)])
    np.testing.assert_allclose(ctrl.Kx.ravel(), [Kx], rtol=1e-10)
    np.testing.assert_allclose(ctrl.Kd.ravel(), Kd, rtol=1e-9, atol=1e-14)
    # constant r: u = Kx x + F rbar, F = sum Kd, so x(k) = x_ss + acl^k (x0 - x_ss),
    # x_ss = b F rbar / (1 - acl)
    rbar, x0, N = 1.0, 0.3, 40
    F = Kd.sum()
    x_ss = b * F * rbar / (1 - acl)
    k = np.arange(N)
    x_expected = x_ss + acl**k * (x0 - x_ss)
    for fast in (True, False):
        res = simulate(_scalar(a, b), ctrl, np.full(N, rbar), x0=[x0], fast=fast)
        np.testing.assert_allclose(res.x[:, 0], x_expected, rtol=1e-12, atol=1e-14)
        np.testing.assert_allclose(res.u[:, 0], Kx * x_expected + F * rbar, rtol=1e-11, atol=1e-14)
        np.testing.assert_allclose(res.t, k * 0.1)
        np.testing.assert_allclose(res.e[:, 0], x_expected - rbar, atol=1e-14)


@pytest.mark.parametrize(
    ("plant_kw", "w_u"),
    [({}, None), ({}, 0.1), ({"stiffness": 2.0}, None), ({"stiffness": 2.0}, 0.1)],
    ids=["nominal", "input-disturbance", "stiffness-2", "stiffness-2+disturbance"],
)
def test_integral_action_removes_steady_state_error(
    integral: pc.PreviewController, plant_kw: dict[str, float], w_u: float | None
) -> None:
    # integral action (internal model of a constant, Katayama et al. 1985): for a
    # step r and a constant input disturbance, e -> 0 on any plant the loop
    # stabilizes. The mismatched loop (stiffness 2.0) has spectral radius ~0.993,
    # so it needs ~3000 samples to settle below 1e-7.
    plant = pc.models.servomechanism(**plant_kw)
    res = simulate(plant, integral, np.ones(3000), input_disturbance=w_u)
    assert np.abs(res.e[-50:]).max() < 1e-6
    assert np.abs(res.y[-1, 0] - 1.0) < 1e-6


def test_plain_form_under_mismatch_keeps_an_offset(servo: pc.DiscreteSystem) -> None:
    # without integral action a constant input disturbance leaves e(inf) != 0 (contrast)
    ctrl = pc.design_preview(servo, Q=20, R=1, horizon=H, form="plain")
    clean = simulate(servo, ctrl, np.ones(400))
    dist = simulate(servo, ctrl, np.ones(400), input_disturbance=0.1)
    assert abs(dist.e[-1, 0] - clean.e[-1, 0]) > 1e-2


# -- preview: anticipation -----------------------------------------------------
def test_preview_anticipates_a_step(servo: pc.DiscreteSystem, integral: pc.PreviewController) -> None:
    k0 = 30
    r = np.zeros(60)
    r[k0:] = 1.0
    res = simulate(servo, integral, r)
    # causality of eq (2): r(k0) enters u(k) only through r(k..k+h), i.e. for k >= k0 - h
    assert np.abs(res.u[: k0 - H]).max() < 1e-12
    assert abs(res.u[k0 - H, 0]) > 0.1
    # the output moves before the step: y(k0 - 1) is a few percent of the step already
    assert abs(res.y[k0 - 1, 0]) > 1e-2
    # horizon 0: u(k) sees r(k) only, so nothing moves before k0 + 1 (u(k0) acts on y(k0 + 1))
    no_preview = pc.design_preview(servo, Q=20, R=1, horizon=0)
    res0 = simulate(servo, no_preview, r)
    assert np.abs(res0.y[: k0 + 1]).max() < 1e-12
    assert np.abs(res0.u[:k0]).max() < 1e-12
    assert abs(res0.y[k0 + 1, 0]) > 1e-5


def test_reference_held_past_its_end(servo: pc.DiscreteSystem, integral: pc.PreviewController) -> None:
    r = np.linspace(0.0, 1.0, 20)
    res = simulate(servo, integral, r, steps=50, start="positional")  # the ramp moves in the first window
    assert res.r.shape == (50, 1)
    np.testing.assert_array_equal(res.r[:20, 0], r)
    np.testing.assert_array_equal(res.r[20:, 0], 1.0)
    short = simulate(servo, integral, r, steps=10, start="positional")
    np.testing.assert_array_equal(short.r[:, 0], r[:10])
    # the last window r(9..16) still previews beyond the truncated run
    np.testing.assert_allclose(short.u, res.u[:10], rtol=1e-13)


# -- two routes: vectorized path versus the plain loop --------------------------
def test_fast_equals_reference_with_all_exogenous_inputs(
    servo_e: pc.DiscreteSystem, integral_e: pc.PreviewController
) -> None:
    rng = np.random.default_rng(7)
    N = 150
    r = np.zeros(N)
    r[40:] = 1.0
    kw = {
        "x0": [0.1, -0.2, 0.0, 0.05],
        "disturbance": np.where(np.arange(N) > 80, 0.3, 0.0),
        "noise": NoiseSpec(0.01, seed=11),
        "state_noise": rng.standard_normal((N, 4)) * 1e-3,
        "input_disturbance": rng.standard_normal((N, 1)) * 0.05,
        "state_disturbance": np.array([0.0, 0.0, 1e-3, 0.0]),
    }
    fast = simulate(servo_e, integral_e, r, **kw)
    ref = simulate(servo_e, integral_e, r, fast=False, **kw)
    _assert_same_run(fast, ref)
    np.testing.assert_array_equal(fast.d, ref.d)


def test_fast_equals_reference_plain_form_with_feedthrough(servo: pc.DiscreteSystem) -> None:
    plant = servo.with_matrices(D=[[0.2]])
    ctrl = pc.design_preview(plant, Q=20, R=1, horizon=H, form="plain")
    r = np.sin(np.arange(100) * 0.1)
    kw = {"noise": NoiseSpec(0.02, seed=1), "input_disturbance": 0.05}
    fast = simulate(plant, ctrl, r, start="positional", **kw)
    ref = simulate(plant, ctrl, r, fast=False, start="positional", **kw)
    _assert_same_run(fast, ref)
    # the measurement reads the input held from the previous sample: y_m(k) = C x(k) + D u_p(k-1) + n
    n_y = NoiseSpec(0.02, seed=1).sample(100, 1)
    up_prev = np.vstack([[0.0], ref.u[:-1] + 0.05])
    np.testing.assert_allclose(ref.y_measured, ref.x @ plant.C.T + up_prev @ plant.D.T + n_y, atol=1e-14)
    np.testing.assert_allclose(ref.y, ref.x @ plant.C.T + (ref.u + 0.05) @ plant.D.T, atol=1e-14)


def test_saturation_respected_on_both_routes(
    servo: pc.DiscreteSystem, integral: pc.PreviewController
) -> None:
    r = np.ones(200)
    free = simulate(servo, integral, r)
    assert np.abs(free.u).max() > 1.0  # the limits below are active
    fast = simulate(servo, integral, r, u_min=-0.5, u_max=0.5)
    ref = simulate(servo, integral, r, u_min=-0.5, u_max=0.5, fast=False)
    _assert_same_run(fast, ref)
    assert fast.u.min() == -0.5
    assert fast.u.max() <= 0.5
    one_sided = simulate(servo, integral, r, u_min=[-0.8])
    assert one_sided.u.min() == -0.8
    assert one_sided.u.max() > 0.5


# -- nonlinear plants ----------------------------------------------------------
def test_linear_nonlinear_plant_matches_zoh_model(integral_e: pc.PreviewController) -> None:
    A, B, C = _servo_continuous()
    E = LOAD_TORQUE
    plant = NonlinearPlant(
        f=lambda t, x, u, d: A @ x + B @ u + E @ d,
        output=lambda x, u: C @ x,
        n=4,
        m=1,
        p=1,
        l=1,
        dt=0.2,
        rtol=1e-11,
        atol=1e-13,
    )
    # DiscreteSystem.from_continuous is the exact ZOH sampling (Van Loan 1978)
    zoh = pc.DiscreteSystem.from_continuous(A, B, C, E=E, dt=0.2)
    r = np.zeros(40)
    r[15:] = 1.0
    d = np.where(np.arange(40) > 25, 0.2, 0.0)
    kw = {"x0": [0.1, 0.0, 0.0, -0.1], "disturbance": d}
    nl = simulate(plant, integral_e, r, **kw)
    lin = simulate(zoh, integral_e, r, **kw)
    np.testing.assert_allclose(nl.x, lin.x, rtol=0, atol=1e-8)
    np.testing.assert_allclose(nl.u, lin.u, rtol=0, atol=1e-8)
    np.testing.assert_allclose(nl.t, lin.t)


def test_pendulum_runs_and_tracks() -> None:
    g_l, c = 9.81, 0.5  # x'' = -(g/L) sin x - c x' + u
    pend = NonlinearPlant(
        f=lambda t, x, u: np.array([x[1], -g_l * np.sin(x[0]) - c * x[1] + u[0]]),
        output=lambda x, u: x[:1],
        n=2,
        m=1,
        p=1,
        dt=0.05,
    )
    lin = pc.DiscreteSystem.from_continuous([[0, 1], [-g_l, -c]], [0, 1], [1, 0], dt=0.05)
    ctrl = pc.design_preview(lin, Q=50, R=1, horizon=10)
    r = np.zeros(160)
    r[20:] = 1.0  # a 1 rad step: sin is far from linear
    res = simulate(pend, ctrl, r)
    lin_res = simulate(lin, ctrl, r)
    assert np.all(np.isfinite(res.x))
    assert abs(res.e[-1, 0]) < 1e-3  # integral action on the nonlinear plant
    assert np.abs(res.x - lin_res.x).max() > 1e-2  # the nonlinearity shows


def test_nonlinear_plant_checks() -> None:
    with pytest.raises(ValueError, match=r"NonlinearPlant.n must be an integer >= 1"):
        NonlinearPlant(f=lambda t, x, u: x, output=lambda x, u: x, n=0, m=1, p=1, dt=0.1)
    with pytest.raises(ValueError, match=r"NonlinearPlant.dt must be a positive number"):
        NonlinearPlant(f=lambda t, x, u: x, output=lambda x, u: x, n=1, m=1, p=1, dt=-0.1)
    bad = NonlinearPlant(f=lambda t, x, u: np.zeros(3), output=lambda x, u: x[:1], n=2, m=1, p=1, dt=0.1)
    with pytest.raises(ValueError, match=r"NonlinearPlant.f must return shape \(2,\), got \(3,\)"):
        simulate(bad, ZeroController(), np.zeros(5))


# -- noise -----------------------------------------------------------------------
def test_noise_is_seeded_and_reproducible(servo: pc.DiscreteSystem, integral: pc.PreviewController) -> None:
    r = np.ones(80)
    a = simulate(servo, integral, r, noise=NoiseSpec(0.01, seed=3))
    b = simulate(servo, integral, r, noise=NoiseSpec(0.01, seed=3))
    c = simulate(servo, integral, r, noise=NoiseSpec(0.01, seed=4))
    np.testing.assert_array_equal(a.y, b.y)
    assert np.abs(a.y - c.y).max() > 1e-6
    # D = 0: y_m - y is the draw of np.random.default_rng(3), scaled by std
    draw = np.random.default_rng(3).standard_normal((80, 1)) * 0.01
    np.testing.assert_allclose(a.y_measured - a.y, draw, rtol=0, atol=1e-15)
    # state noise reaches the state feedback; array noise equals the same NoiseSpec draw
    s1 = simulate(servo, integral, r, state_noise=NoiseSpec([0.0, 0.01, 0.0, 0.0], seed=5))
    s2 = simulate(servo, integral, r, state_noise=NoiseSpec(0.01, seed=5).sample(80, 4) * [0, 1, 0, 0])
    np.testing.assert_array_equal(s1.u, s2.u)
    assert np.abs(s1.u - simulate(servo, integral, r).u).max() > 1e-4


# -- divergence --------------------------------------------------------------------
def test_divergence_raises_at_the_step_it_happens() -> None:
    # x(k) = 1.1^k under u = 0: the first k with 1.1^k > 1e8
    k_expected = math.floor(math.log(1e8) / math.log(1.1)) + 1
    with pytest.raises(SimulationError, match=f"diverged at step {k_expected}") as err:
        simulate(_scalar(1.1), ZeroController(), np.zeros(400), x0=[1.0])
    assert err.value.step == k_expected
    assert err.value.result.x.shape == (k_expected, 1)
    res = simulate(_scalar(1.1), ZeroController(), np.zeros(400), x0=[1.0], on_divergence="flag")
    assert (res.diverged, res.diverged_at) == (True, k_expected)
    assert res.x.shape == (k_expected, 1) == res.u.shape == res.y.shape
    np.testing.assert_allclose(res.x[:, 0], 1.1 ** np.arange(k_expected), rtol=1e-12)
    # the controller's record() is stacked per step and readable as an attribute
    np.testing.assert_array_equal(res.extra["calls"], np.arange(1, k_expected + 1))
    np.testing.assert_array_equal(res.calls, res.extra["calls"])
    assert isinstance(err.value, RuntimeError)


def test_overflow_is_caught_without_warnings() -> None:
    # bound = inf: only non-finite values count; 10^k overflows float64 at k = 309
    res = simulate(
        _scalar(10.0),
        ZeroController(),
        np.zeros(400),
        x0=[1.0],
        divergence_bound=np.inf,
        on_divergence="flag",
    )
    assert res.diverged_at == 309
    assert np.all(np.isfinite(res.x))


def test_destabilizing_plant_mismatch_flags_on_both_routes(integral: pc.PreviewController) -> None:
    flipped = pc.models.servomechanism(input_gain=1.0)  # the sign of b reversed
    runs = [simulate(flipped, integral, np.ones(300), on_divergence="flag", fast=f) for f in (True, False)]
    assert runs[0].diverged_at == runs[1].diverged_at is not None
    _assert_same_run(runs[0], runs[1], tol=1e-10)
    with pytest.raises(SimulationError, match="exceeded divergence_bound"):
        simulate(flipped, integral, np.ones(300))
    plain = pc.design_preview(_scalar(0.5), Q=1, R=1, horizon=2, form="plain")
    big = [
        simulate(_scalar(10.0), plain, np.ones(500), divergence_bound=np.inf, on_divergence="flag", fast=f)
        for f in (True, False)
    ]
    assert big[0].diverged_at == big[1].diverged_at is not None


# -- bad input -----------------------------------------------------------------------
def test_bad_shapes_raise_value_error(servo: pc.DiscreteSystem, integral: pc.PreviewController) -> None:
    r = np.ones(10)
    with pytest.raises(ValueError, match=r"reference must have shape \(N, 1\) or \(N,\).*got \(10, 2\)"):
        simulate(servo, integral, np.ones((10, 2)))
    with pytest.raises(ValueError, match=r"x0 must have shape \(4,\), got \(3,\)"):
        simulate(servo, integral, r, x0=np.zeros(3))
    with pytest.raises(ValueError, match=r"noise must have at least steps = 10 rows, got 9"):
        simulate(servo, integral, r, noise=np.zeros((9, 1)))
    with pytest.raises(ValueError, match=r"state_noise must have shape \(N, 4\)"):
        simulate(servo, integral, r, state_noise=np.zeros((10, 3)))
    with pytest.raises(ValueError, match=r"input_disturbance must be a scalar, a constant of shape \(1,\)"):
        simulate(servo, integral, r, input_disturbance=np.zeros((2, 2, 2)))
    with pytest.raises(ValueError, match="the plant has no disturbance input"):
        simulate(servo, integral, r, disturbance=np.ones(10))
    with pytest.raises(ValueError, match="u_min must not exceed u_max"):
        simulate(servo, integral, r, u_min=1.0, u_max=-1.0)
    with pytest.raises(ValueError, match=r"u_max must be a scalar or have shape \(1,\)"):
        simulate(servo, integral, r, u_max=[1.0, 2.0])
    with pytest.raises(ValueError, match="steps must be a positive integer"):
        simulate(servo, integral, r, steps=0)
    with pytest.raises(ValueError, match="on_divergence must be one of"):
        simulate(servo, integral, r, on_divergence="ignore")  # type: ignore[arg-type]
    with pytest.raises(ValueError, match='divergence_bound must be "auto" or a positive number'):
        simulate(servo, integral, r, divergence_bound=-1.0)
    with pytest.raises(ValueError, match="reference has non-finite entries"):
        simulate(servo, integral, np.array([1.0, np.nan]))
    with pytest.raises(ValueError, match=r"noise.std must be a scalar or have shape \(1,\)"):
        simulate(servo, integral, r, noise=NoiseSpec([0.1, 0.2], seed=0))


def test_controller_must_fit_the_plant(servo: pc.DiscreteSystem, integral: pc.PreviewController) -> None:
    scalar_ctrl = pc.design_preview(_scalar(0.5), Q=1, R=1, horizon=2, form="plain")
    with pytest.raises(ValueError, match=r"designed for \(n, p\) = \(1, 1\), the plant has \(4, 1\)"):
        simulate(servo, scalar_ctrl, np.ones(5))
    with pytest.raises(ValueError, match=r"designed for dt = 0\.2, the plant samples at 0\.1"):
        simulate(pc.models.servomechanism(dt=0.1), integral, np.ones(5))
    with pytest.raises(TypeError, match="plant must be a DiscreteSystem or a NonlinearPlant"):
        simulate("servo", integral, np.ones(5))  # type: ignore[arg-type]
    with pytest.raises(TypeError, match="controller must be a PreviewController"):
        simulate(servo, object(), np.ones(5))


def test_runtime_object_runs_the_plain_loop_and_is_reset(
    servo: pc.DiscreteSystem, integral: pc.PreviewController
) -> None:
    rt = PreviewRuntime(integral)
    r = np.ones(60)
    first = simulate(servo, rt, r)
    second = simulate(servo, rt, r)  # reset at the start: same run
    np.testing.assert_array_equal(first.u, second.u)
    _assert_same_run(first, simulate(servo, integral, r))
    assert first.extra == {}


# -- results -----------------------------------------------------------------------
def test_to_csv_round_trip(tmp_path: Path, servo: pc.DiscreteSystem, integral: pc.PreviewController) -> None:
    res = simulate(servo, integral, np.ones(30), noise=NoiseSpec(0.01, seed=2))
    path = tmp_path / "run.csv"
    res.to_csv(path)
    header = path.read_text().splitlines()[0]
    # the servo's channel names (pc.models.servomechanism carries them; an unnamed plant: x0, y0, ...)
    assert header == "t,x_theta_M,x_theta_L,x_w_M,x_w_L,y_theta_L,u_u,r_theta_L,e_theta_L"
    back = np.loadtxt(path, delimiter=",", skiprows=1)
    np.testing.assert_array_equal(back, np.column_stack([res.t, res.x, res.y, res.u, res.r, res.e]))


def test_result_is_frozen_and_to_dict(servo: pc.DiscreteSystem, integral: pc.PreviewController) -> None:
    res = simulate(servo, integral, np.ones(20))
    with pytest.raises(AttributeError):
        res.x = np.zeros(1)  # type: ignore[misc]
    with pytest.raises(ValueError, match="read-only"):
        res.x[0, 0] = 1.0
    with pytest.raises(AttributeError, match="no attribute or recorded trace 'gains'"):
        _ = res.gains
    d = res.to_dict()
    assert set(d) >= {"t", "x", "y", "u", "r", "e", "y_measured", "d", "extra", "diverged", "diverged_at"}
    np.testing.assert_array_equal(d["x"], res.x)
    assert (d["diverged"], d["diverged_at"], res.steps) == (False, None, 20)


# -- the vectorized path: more routes to the plain loop's answer ---------------------------
def test_fast_equals_reference_integral_form_with_feedthrough(servo: pc.DiscreteSystem) -> None:
    # an integral design (D = 0 model) on a plant with D != 0: the sensor reads u_p(k-1) (module
    # docstring), which the vectorized loop carries as an extra state
    ctrl = pc.design_preview(servo, Q=20, R=1, horizon=H)
    plant = servo.with_matrices(D=[[0.05]])
    r = np.where(np.arange(150) >= 30, 1.0, 0.0)
    kw = {"noise": NoiseSpec(0.01, seed=4), "input_disturbance": 0.05, "x0": [0.0, 0.1, 0.0, 0.0]}
    fast = simulate(plant, ctrl, r, start="positional", **kw)
    ref = simulate(plant, ctrl, r, fast=False, start="positional", **kw)
    _assert_same_run(fast, ref)
    sat = [simulate(plant, ctrl, r, u_min=-2.0, u_max=2.0, fast=f, **kw) for f in (True, False)]
    _assert_same_run(sat[0], sat[1])


def _cart_table(zc: float = 0.814, g: float = 9.81, T: float = 0.005) -> pc.DiscreteSystem:
    # Kajita et al. (2003): c''' = u, ZMP p = c - (zc/g) c''; the exact ZOH of the triple integrator
    A = [[1.0, T, T * T / 2], [0.0, 1.0, T], [0.0, 0.0, 1.0]]
    return pc.DiscreteSystem(A, [T**3 / 6, T * T / 2, T], [1.0, 0.0, -zc / g], dt=T)


def test_long_preview_cart_table_matches_plain_loop() -> None:
    # h = 320 (1.6 s of preview at 5 ms), Q = 1, R = 1e-6: Kajita et al. (2003)
    cart = _cart_table()
    ctrl = pc.design_preview(cart, Q=1, R=1e-6, horizon=320)
    k = np.arange(1200)
    zmp = 0.3 * np.maximum(0, (k - 200) // 160 + 1)  # a step of 0.3 m every 0.8 s
    fast = simulate(cart, ctrl, zmp, start="positional")
    ref = simulate(cart, ctrl, zmp, fast=False, start="positional")
    # tolerance: the plain loop's own round-off on this loop is ~2e-13 of the signal scale
    # (benchmarks/bench_simulate.py, against an extended-precision run); the gains are ~1e4
    _assert_same_run(fast, ref, tol=1e-12)
    # the ZMP cannot jump (jerk input), but halfway through every step it is on the reference
    mid = 200 + 80 + 160 * np.arange(6)
    assert np.abs(fast.e[mid]).max() < 1e-3
    # preview: the CoM moves before the first step (t = 1 s)
    assert fast.x[199, 0] > 0.05


@pytest.mark.parametrize("steps", [1, 3, 15, 16, 17, 250, 4097])
def test_block_recursion_equals_step_by_step(steps: int) -> None:
    from previewctl.simulation.kernels import recursion

    rng = np.random.default_rng(steps)
    Acl = rng.standard_normal((5, 5))
    Acl *= 0.97 / max(abs(np.linalg.eigvals(Acl)))
    b, z0 = rng.standard_normal((steps, 5)), rng.standard_normal(5)
    seq = recursion.sequential(Acl, b, z0)
    np.testing.assert_array_equal(seq[0], z0)
    if steps > 1:
        np.testing.assert_allclose(seq[1], Acl @ z0 + b[0], rtol=1e-15)
    got = recursion.chunked(Acl, b, z0)
    assert got.shape == (steps, 5)
    np.testing.assert_allclose(got, seq, rtol=0, atol=1e-13 * np.abs(seq).max())


def test_block_recursion_never_makes_nan_from_large_powers() -> None:
    from previewctl.simulation.kernels import recursion

    # A_cl = 1e4: powers above 1e150 (i >= 38) would turn 0 * inf into NaN on a state that is
    # still exactly zero; the block is shortened to L = 37 (1e4^37 = 1e148) instead
    Acl = np.array([[1e4]])
    L, P = recursion.block_length(Acl, 2500)
    assert (L, P.shape) == (37, (38, 1, 1))
    b = np.zeros((2500, 1))
    b[2000] = 1.0
    with np.errstate(over="ignore", invalid="ignore"):
        got = recursion.chunked(Acl, b, np.zeros(1))
        seq = recursion.sequential(Acl, b, np.zeros(1))
    np.testing.assert_array_equal(got[:2001], 0.0)
    np.testing.assert_array_equal(np.isfinite(got), np.isfinite(seq))
    ok = np.isfinite(seq)
    np.testing.assert_allclose(got[ok], seq[ok], rtol=1e-13)
    assert not np.any(np.isnan(got))


def test_package_layout_keeps_the_import_path() -> None:
    import previewctl.simulation as sim

    # the names of the former single module stay importable from previewctl.simulation
    for name in ("simulate", "SimulationResult", "NonlinearPlant", "NoiseSpec", "SimulationError"):
        assert name in sim.__all__
        assert getattr(pc, name) is getattr(sim, name)
    assert sim.simulate_batch.__module__ == "previewctl.simulation.batch"
    from previewctl.simulation.kernels import plain_loop

    assert plain_loop.__module__ == "previewctl.simulation.kernels.plain"


def test_bench_simulate_quick_runs_and_writes_nothing() -> None:
    from _helpers import run_script

    root = Path(__file__).resolve().parent.parent
    doc = root / "docs" / "benchmarks.md"
    before = doc.read_text() if doc.exists() else None
    out = run_script(root / "benchmarks" / "bench_simulate.py", "--quick")
    assert "| servo | 7 |" in out
    assert "| cart-table, lateral sway | 320 |" in out
    assert "servo mismatch" in out
    assert (doc.read_text() if doc.exists() else None) == before
