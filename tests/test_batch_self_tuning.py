"""Self-tuning controllers batched (``simulate_batch``, campaigns) make the case-by-case runs.

The reference is the case-by-case route itself: one ``pc.simulate`` (the plain loop with a fresh
``SelfTuningRuntime``) per member. The lockstep kernel (:mod:`previewctl.adaptive.kernels.batch_self_tuning`)
must give every member the same redesign decisions (the runtimes' logs, code by code) and the same
rows to 1e-9 relative (its law sums in another order than one run's BLAS calls). Plants: servos with
mismatched input gain and stiffness (noise, saturation, the paper's H-infinity design), a plant of
this file (an unstable pair of states, the input gain in B and the sensor gain in C) and a design on a
parametrized model; the controller from outputs, which runs member by member, and a small campaign.
"""

from __future__ import annotations

from typing import Any

import numpy as np
import pytest
from _campaign import servo
from test_campaign_batched import _rows, _same

import previewctl as pc
from previewctl.adaptive.estimation import Parametrization
from previewctl.adaptive.kernels import batch_self_tuning as bst
from previewctl.simulation import PlantBatch, simulate_batch
from previewctl.simulation.signals import Exogenous, prepare_batch, resolve_bound

TOL = 1e-9
SQUARE = np.tile(np.r_[np.zeros(60), np.ones(60)], 3)


def _servos(count: int, seed: int) -> list[pc.DiscreteSystem]:
    rng = np.random.default_rng(seed)
    return [pc.models.servomechanism(input_gain=-g, stiffness=s)
            for g, s in zip(rng.uniform(0.55, 1.4, count), rng.uniform(1.0, 1.6, count), strict=True)]


def unstable(gain: float, sensor: float) -> pc.DiscreteSystem:
    """x+ = [[1.02, 0.1], [0, 0.9]] x + [0; gain] u, y = [sensor, 0] x: one unstable mode."""
    return pc.DiscreteSystem([[1.02, 0.1], [0.0, 0.9]], [[0.0], [gain]], [[sensor, 0.0]], dt=0.1)


def _compare(plants: list[pc.DiscreteSystem], design: Any, r: np.ndarray, **kw: Any) -> None:
    batch = PlantBatch.from_systems(plants)
    res = simulate_batch(batch, design, r, **kw)
    # the runtimes' logs: the kernel itself, on the signals simulate_batch checks
    sig = prepare_batch(batch.size, (batch.n, batch.m, batch.p, batch.l), design.horizon, r, Exogenous(**kw))
    *_, logs = bst.run(batch, [design], sig, resolve_bound(None, sig))
    redesigned = 0
    for i, plant in enumerate(plants):
        own = {k: (v[i] if isinstance(v, np.ndarray) and v.ndim == 3 else v) for k, v in kw.items()}
        one = pc.simulate(plant, design, r, on_divergence="flag", **own)
        codes = [c for _, c, _ in logs[i]]
        assert codes == [int(c) for c in one.redesign[one.redesign != 0]], i  # the same decisions
        redesigned += codes.count(1)
        assert bool(res.diverged[i]) == bool(one.diverged)
        k = one.u.shape[0]
        for a, b in ((res.u[i, :k], one.u), (res.y[i, :k], one.y), (res.x[i, :k], one.x)):
            assert np.abs(a - b).max() <= TOL * max(np.abs(b).max(), 1.0), i
    assert redesigned > 0  # the premise: the members redesign


def test_servo_members_make_their_own_runs() -> None:
    st = pc.design_self_tuning(pc.models.servomechanism(), Q=20, R=1, horizon=7, gamma=27.36)
    _compare(_servos(10, 1), st, SQUARE)


def test_noise_and_saturation() -> None:
    st = pc.design_self_tuning(pc.models.servomechanism(), Q=20, R=1, horizon=7, margin=0.0, tolerance=0.0)
    rng = np.random.default_rng(4)
    noise = 1e-3 * rng.standard_normal((9, SQUARE.size, 1))
    _compare(_servos(9, 2), st, SQUARE, noise=noise, u_min=-2.5, u_max=2.5)


def test_an_unstable_plant_with_gains_in_b_and_c() -> None:
    st = pc.design_self_tuning(unstable(1.0, 1.0), Q=10, R=1, horizon=5)
    plants = [unstable(g, c) for g, c in ((0.6, 1.0), (1.5, 0.8), (0.8, 1.3), (1.0, 1.0), (2.0, 0.7), (0.7, 0.9))]
    _compare(plants, st, SQUARE)


def test_a_parametrized_model() -> None:
    model = Parametrization(
        lambda th: pc.models.servomechanism(stiffness=th[0], inertia_load=th[1], input_gain=th[2]),
        theta0=[1.25, 1.0, -1.0], lower=[0.05, 0.05, -20.0], upper=[20.0, 20.0, -0.05])
    st = pc.design_self_tuning(pc.models.servomechanism(), Q=20, R=1, horizon=7, model=model)
    _compare(_servos(4, 3), st, SQUARE)


def test_one_design_per_member_and_a_diverging_member() -> None:
    designs = [pc.design_self_tuning(pc.models.servomechanism(), Q=q, R=1, horizon=7) for q in (5, 20, 40)]
    plants = [*_servos(2, 5), pc.models.servomechanism(input_gain=0.8)]  # the last: the input's sign flipped
    batch = PlantBatch.from_systems(plants)
    res = simulate_batch(batch, designs, SQUARE)
    for i, (plant, d) in enumerate(zip(plants, designs, strict=True)):
        one = pc.simulate(plant, d, SQUARE, on_divergence="flag")
        assert bool(res.diverged[i]) == bool(one.diverged)
        k = one.u.shape[0]
        assert np.abs(res.u[i, :k] - one.u).max() <= TOL * max(np.abs(one.u).max(), 1.0)
        if one.diverged:
            assert res.diverged_at[i] == one.diverged_at and np.isnan(res.u[i, k:]).all()


def test_the_controller_from_outputs_runs_member_by_member() -> None:
    nominal = pc.models.servomechanism()
    kf = pc.design_kalman(nominal, W=1e-4, V=1e-4)
    st = pc.design_self_tuning(nominal, Q=20, R=1, horizon=7, estimator=kf)
    plants = _servos(3, 6)
    res = simulate_batch(plants, st, SQUARE)
    assert not bst.lockstep(PlantBatch.from_systems(plants), [st])
    for i, plant in enumerate(plants):
        one = pc.simulate(plant, st, SQUARE, on_divergence="flag")
        np.testing.assert_array_equal(res.u[i], one.u)  # the same route: bit for bit


def test_a_campaign_runs_self_tuning_cases_batched_with_the_case_by_case_rows() -> None:
    raw = servo(design=[{"name": "st", "kind": "self_tuning", "Q": 20, "R": 1, "horizon": 7}],
                plant={"model": "servo", "stiffness": {"dist": "uniform", "low": 0.9, "high": 2.0},
                       "input_gain": {"dist": "uniform", "low": -1.6, "high": -0.5}},
                campaign={"samples": 12})
    _same(_rows(raw, False), _rows(raw, True))


@pytest.mark.parametrize("bad", ["form", "window"])
def test_designs_of_another_structure_are_refused(bad: str) -> None:
    base = pc.design_self_tuning(pc.models.servomechanism(), Q=20, R=1, horizon=7)
    other = (pc.design_self_tuning(pc.models.servomechanism(), Q=20, R=1, horizon=7, form="plain")
             if bad == "form" else pc.design_self_tuning(pc.models.servomechanism(), Q=20, R=1, horizon=7, window=50))
    with pytest.raises(ValueError, match=f"one {bad}"):
        simulate_batch(_servos(2, 7), [base, other], SQUARE)
