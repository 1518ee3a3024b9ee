"""simulate_batch under the adaptive laws (APC, MRAC): every member equals its own pc.simulate.

The reference of every test is an independent second route: the case-by-case loop
``pc.simulate(plant_i, design_i, ...)`` (the plain loop with ``AdaptiveRuntime.step``), which
shares no code with the batched kernel (``adaptive/kernels/batch.py``) beyond the
design. Agreement is to 1e-9 of each signal's scale (the batch sums in another order than the
BLAS calls of one run: round-off).
"""

from __future__ import annotations

from typing import Any

import numpy as np
import pytest

import previewctl as pc
from previewctl.simulation import PlantBatch, simulate_batch

TOL = 1e-9


def _servo(k: float, j: float, b: float = -1.0) -> pc.DiscreteSystem:
    return pc.models.servomechanism(stiffness=k, inertia_load=j, input_gain=b)


def _servos(size: int, seed: int = 0) -> list[pc.DiscreteSystem]:
    rng = np.random.default_rng(seed)
    return [_servo(k, j, b) for k, j, b in zip(rng.uniform(0.8, 2.0, size), rng.uniform(0.7, 1.4, size),
                                                rng.uniform(-1.3, -0.7, size), strict=True)]


def _unstable(a: float) -> pc.DiscreteSystem:
    # an open-loop unstable 3-state plant (a pole at a > 1), one input, one output
    A = np.array([[a, 0.1, 0.0], [0.0, 0.9, 0.2], [0.0, -0.1, 0.8]])
    return pc.DiscreteSystem(A, [[0.0], [0.1], [1.0]], [[1.0, 0.0, 0.0]], dt=0.1)


def _mimo(scale: float, feedthrough: bool = False) -> pc.DiscreteSystem:
    # 4 states, 2 inputs, 2 outputs, coupled, a gain in B and in C (and a D term)
    A = np.array([[0.9, 0.1, 0.0, 0.0], [0.0, 0.8, 0.1, 0.0], [0.0, 0.0, 0.95, 0.05], [0.05, 0.0, 0.0, 0.85]])
    B = scale * np.array([[0.1, 0.0], [0.0, 0.2], [0.1, 0.1], [0.0, 0.1]])
    C = np.array([[1.0, 0.0, 0.5, 0.0], [0.0, 2.0 * scale, 0.0, 1.0]])
    D = np.array([[0.0, 0.01], [0.0, 0.0]]) if feedthrough else None
    return pc.DiscreteSystem(A, B, C, D, dt=0.05)


def _oscillator(zeta: float, w: float) -> pc.DiscreteSystem:
    # a lightly damped mode: x'' + 2 zeta w x' + w^2 x = u, sampled with a zero-order hold
    A = [[0.0, 1.0], [-w * w, -2.0 * zeta * w]]
    return pc.DiscreteSystem.from_continuous(A, [[0.0], [1.0]], [[1.0, 0.0]], dt=0.1)


def _equal_to_simulate(plants: list[pc.DiscreteSystem], design: Any, r: Any, **kw: Any) -> Any:
    """The batch against one pc.simulate per member; returns the batch result."""
    res = simulate_batch(plants, design, r, **kw)
    designs = design if isinstance(design, list) else [design] * len(plants)
    for i, (plant, d) in enumerate(zip(plants, designs, strict=True)):
        per = {k: (v[i] if isinstance(v, np.ndarray) and v.ndim == (2 if k == "x0" else 3) else v)
               for k, v in kw.items()}
        ref = pc.simulate(plant, d, r[i] if np.ndim(r) == 3 else r, on_divergence="flag", **per)
        assert bool(res.diverged[i]) == ref.diverged, i
        k = ref.y.shape[0]
        if ref.diverged:
            assert int(res.diverged_at[i]) == ref.diverged_at and res.reasons[i] == ref.reason
            assert np.isnan(res.y[i, k:]).all()
        for key in ("x", "u", "y", "y_measured"):
            got, want = getattr(res, key)[i, :k], getattr(ref, key)
            scale = max(float(np.abs(want).max()), 1.0)
            np.testing.assert_allclose(got, want, rtol=0, atol=TOL * scale, err_msg=f"member {i}, {key}")
        want_rho = np.nan if ref.closed_loop_radius is None else ref.closed_loop_radius
        np.testing.assert_allclose(res.closed_loop_radius[i], want_rho, rtol=1e-12, equal_nan=True)
        assert bool(res.unstable[i]) == ref.unstable
    return res


def _step(N: int, at: int = 5, p: int = 1) -> np.ndarray:
    r = np.zeros((N, p))
    r[at:] = 1.0
    return r


def test_apc_on_servo_variants_with_noise_and_saturation() -> None:
    nominal = pc.models.servomechanism()
    apc = pc.design_apc(nominal, Q=20, R=1, horizon=7, Gamma=0.01)
    plants = _servos(12)
    noise = np.random.default_rng(1).normal(scale=1e-3, size=(12, 120, 1))
    res = _equal_to_simulate(plants, apc, _step(120, 10), noise=noise, u_min=-3.0, u_max=3.0)
    # the adapted preview gains never move the feedback: the loop's radius is the design's
    assert np.isfinite(res.closed_loop_radius).all()


@pytest.mark.parametrize("options", [
    {"law": "paper", "Gamma": 0.002},
    {"error_model": "nominal", "Gamma": 0.02},
    {"adapt": "all", "Gamma": 0.005, "projection": 2.0},
    {"Gamma": 0.05, "sigma": 0.01, "dead_zone": 1e-3, "projection": None},
    {"Gamma": np.diag(np.linspace(0.01, 0.03, 8)) + 0.002 * np.eye(8, k=1) + 0.002 * np.eye(8, k=-1)},
])
def test_apc_options_on_servo_variants(options: dict[str, Any]) -> None:
    apc = pc.design_apc(pc.models.servomechanism(), Q=20, R=1, horizon=7, **options)
    res = _equal_to_simulate(_servos(10, seed=2), apc, _step(100, 3), state_noise=np.full((100, 4), 1e-4))
    if options.get("adapt") == "all":
        assert np.isnan(res.closed_loop_radius).all()  # the feedback adapts: no radius before the run


def test_apc_on_an_unstable_plant_with_input_disturbance() -> None:
    nominal = _unstable(1.05)
    apc = pc.design_apc(nominal, Q=10, R=1, horizon=5, Gamma=0.02)
    plants = [_unstable(a) for a in np.linspace(1.0, 1.12, 9)]
    w = np.zeros((80, 1))
    w[40:] = 0.2
    _equal_to_simulate(plants, apc, _step(80), input_disturbance=w)


def test_apc_on_a_mimo_plant_with_per_member_references_and_x0() -> None:
    nominal = _mimo(1.0)
    apc = pc.design_apc(nominal, Q=np.diag([10.0, 5.0]), R=np.eye(2), horizon=4, Gamma=0.01)
    plants = [_mimo(s) for s in np.linspace(0.7, 1.3, 10)]
    rng = np.random.default_rng(3)
    r = np.repeat(_step(90, 5, 2)[None], 10, axis=0) * rng.uniform(0.5, 1.5, (10, 1, 2))
    _equal_to_simulate(plants, apc, r, x0=rng.normal(scale=0.1, size=(10, 4)))


def test_apc_plain_form_on_a_mimo_plant_with_feedthrough() -> None:
    nominal = _mimo(1.0, feedthrough=True)
    apc = pc.design_apc(nominal, Q=np.diag([10.0, 5.0]), R=np.eye(2), horizon=4, Gamma=0.01, form="plain",
                        error_model="nominal")
    plants = [_mimo(s, feedthrough=True) for s in np.linspace(0.8, 1.2, 9)]
    _equal_to_simulate(plants, apc, _step(90, 5, 2), noise=np.full((90, 2), 1e-3))


@pytest.mark.parametrize(("error_model", "preview"), [("tracking", True), ("nominal", True), ("nominal", False)])
def test_apc_with_disturbance_preview_on_a_lightly_damped_plant(error_model: str, preview: bool) -> None:
    base = _oscillator(0.02, 2.0)
    nominal = pc.DiscreteSystem(base.A, base.B, base.C, E=base.B * 0.5, dt=0.1)
    apc = pc.design_apc(nominal, Q=50, R=1, horizon=6, Gamma=0.01, preview_disturbance=preview,
                        error_model=error_model)
    plants = []
    for zeta, w in zip(np.linspace(0.005, 0.05, 9), np.linspace(1.6, 2.4, 9), strict=True):
        o = _oscillator(zeta, w)
        plants.append(pc.DiscreteSystem(o.A, o.B, o.C, E=o.B * 0.5, dt=0.1))
    d = np.zeros((150, 1))
    d[70:] = -0.5
    _equal_to_simulate(plants, apc, _step(150), disturbance=d)


def test_mrac_on_the_servo_and_a_lightly_damped_plant() -> None:
    mrac = pc.design_mrac(pc.models.servomechanism(), Q=20, R=1, Gamma=0.01)
    res = _equal_to_simulate(_servos(9, seed=4), mrac, _step(100))
    assert np.isnan(res.closed_loop_radius).all()
    osc = pc.design_mrac(_oscillator(0.02, 2.0), Q=20, R=1, Gamma=0.05, law="paper", projection=5.0)
    _equal_to_simulate([_oscillator(z, 2.0) for z in np.linspace(0.01, 0.04, 9)], osc, _step(100))


def test_one_design_per_member() -> None:
    nominal = pc.models.servomechanism()
    designs = [pc.design_apc(nominal, Q=20, R=1, horizon=7, Gamma=g, sigma=s)
               for g, s in zip(np.linspace(0.005, 0.05, 9), [0.0, 0.01] * 4 + [0.0], strict=True)]
    designs[3] = pc.design_apc(_servo(1.5, 1.1), Q=20, R=1, horizon=7, Gamma=0.02)  # another model
    _equal_to_simulate(_servos(9, seed=5), designs, _step(80))


def test_a_diverging_member_is_flagged_and_leaves_the_others_alone() -> None:
    # the nominal design does not hold the plants whose unstable pole is far from its model's
    nominal = _unstable(1.02)
    apc = pc.design_apc(nominal, Q=10, R=1, horizon=3, Gamma=0.05, projection=None)
    plants = [_unstable(a) for a in (1.0, 1.02, 1.5, 1.9, 1.04, 1.01, 1.03, 1.0, 2.5)]
    res = _equal_to_simulate(plants, apc, _step(60), divergence_bound=1e3)
    assert res.diverged.any() and not res.diverged.all()


def test_a_member_does_not_depend_on_the_other_members() -> None:
    # bitwise: the campaign's rows must not depend on how the cases were cut into tasks
    apc = pc.design_apc(pc.models.servomechanism(), Q=20, R=1, horizon=7, Gamma=0.01)
    plants = _servos(30, seed=6)
    r = _step(60)
    whole = simulate_batch(plants, apc, r)
    part = simulate_batch(plants[5:14], apc, r)
    np.testing.assert_array_equal(whole.y[5:14], part.y)
    np.testing.assert_array_equal(whole.u[5:14], part.u)


def test_designs_of_another_structure_or_kind_are_refused() -> None:
    nominal = pc.models.servomechanism()
    plants = PlantBatch.from_systems(_servos(3))
    a = pc.design_apc(nominal, Q=20, R=1, horizon=7, Gamma=0.01)
    with pytest.raises(ValueError, match="structure"):
        simulate_batch(plants, [a, a, pc.design_apc(nominal, Q=20, R=1, horizon=7, Gamma=0.01, law="paper")],
                       np.ones(20))
    with pytest.raises(ValueError, match="one horizon"):
        simulate_batch(plants, [a, a, pc.design_apc(nominal, Q=20, R=1, horizon=5, Gamma=0.01)], np.ones(20))
    with pytest.raises(ValueError, match="one kind per batch"):
        simulate_batch(plants, [a, a, pc.design_preview(nominal, Q=20, R=1, horizon=7)], np.ones(20))
    other_dt = pc.design_apc(pc.models.servomechanism(dt=0.1), Q=20, R=1, horizon=7, Gamma=0.01)
    with pytest.raises(ValueError, match="dt"):
        simulate_batch(plants, other_dt, np.ones(20))
    st = pc.design_self_tuning(nominal, Q=20, R=1, horizon=7)
    with pytest.raises(TypeError, match="kind it batches"):  # a runtime, not a design
        simulate_batch(plants, st.runtime(), np.ones(20))


@pytest.mark.parametrize("backend", ["numpy", "numba"])
def test_the_single_run_kernels_add_the_nominal_loops_disturbance_as_the_runtime_does(backend: str) -> None:
    # error_model="nominal" without disturbance preview on a plant with E and a disturbance: the
    # runtime's nominal loop adds E d(k) (it reads the d window the loop gives); so do the single-run
    # kernels (simulate_adaptive_linear), as the batch does (reference: pc.simulate, the plain loop)
    from previewctl.adaptive.kernels.loop import HAVE_NUMBA, simulate_adaptive_linear

    if backend == "numba" and not HAVE_NUMBA:
        pytest.skip("numba is not installed")
    base = _oscillator(0.02, 2.0)
    plant = pc.DiscreteSystem(base.A, base.B, base.C, E=base.B * 0.5, dt=0.1)
    apc = pc.design_apc(plant, Q=50, R=1, horizon=6, Gamma=0.01, error_model="nominal")
    d = np.zeros((120, 1))
    d[50:] = -0.5
    ref = pc.simulate(plant, apc, _step(120), disturbance=d, fast=False)
    out = simulate_adaptive_linear(plant, apc, _step(120), disturbance=d, backend=backend)
    np.testing.assert_allclose(out["u"], ref.u, rtol=0, atol=TOL * np.abs(ref.u).max())
    rt = apc.runtime()
    assert rt.compile() is False  # the compiled step has no disturbance: the numpy step stays
