"""Batched simulation: every member equals its own plain-loop run.

The reference for every member is ``simulate(plant_i, design_i, r_i, fast=False)``,
the plain loop through ``PreviewRuntime.step`` (the loop written out in the
``previewctl.simulation`` docstring); the batch must agree with it to 1e-12
relative (round-off), on every batch route (one member at a time for small
batches, one time loop for all members above ``PER_MEMBER_MAX``, its step in
numpy or compiled by numba), and flag the same divergence at the same sample.
"""

from __future__ import annotations

import subprocess
import sys

import numpy as np
import pytest

import previewctl as pc
from previewctl.simulation import (
    BatchResult,
    NoiseSpec,
    PlantBatch,
    SimulationResult,
    simulate,
    simulate_batch,
)
from previewctl.simulation import batch as batch_module

H = 7
N = 150
TOL = 1e-12


def _servos(size: int, seed: int) -> list[pc.DiscreteSystem]:
    # stiffness in [1.1, 1.4], inertias in [0.9, 1.1]: all stabilized by the nominal design
    rng = np.random.default_rng(seed)
    k, jm, jl = rng.uniform(1.1, 1.4, size), rng.uniform(0.9, 1.1, size), rng.uniform(0.9, 1.1, size)
    return [
        pc.models.servomechanism(stiffness=a, inertia_motor=b, inertia_load=c)
        for a, b, c in zip(k, jm, jl, strict=True)
    ]


def _servo_e(k: float, feedthrough: float = 0.0) -> pc.DiscreteSystem:
    # the servo (docstring of pc.models.servomechanism) with a load torque d through E and a feedthrough D
    A = np.array([[0, 0, 1, 0], [0, 0, 0, 1], [-k, k, 0, 0], [k, -k, 0, 0]], dtype=float)
    B, C, E = [[0.0], [0.0], [-1.0], [0.0]], [[0.0, 1.0, 0.0, 0.0]], [[0.0], [0.0], [0.0], [1.0]]
    return pc.DiscreteSystem.from_continuous(A, B, C, [[feedthrough]], E, dt=0.2)


@pytest.fixture(scope="module")
def ctrl() -> pc.PreviewController:
    # the paper's section 4.1 weights
    return pc.design_preview(pc.models.servomechanism(), Q=20, R=1, horizon=H)


def _step(steps: int = N, at: int = 25) -> np.ndarray:
    return np.where(np.arange(steps) >= at, 1.0, 0.0)


def _assert_member_equals(res: BatchResult, i: int, ref: SimulationResult, tol: float = TOL) -> None:
    mem = res.member(i)
    assert (mem.diverged_at, mem.steps) == (ref.diverged_at, ref.steps)
    for key in ("x", "y", "u", "e", "y_measured"):
        b = getattr(ref, key)
        scale = max(np.abs(b).max(initial=0.0), 1.0)
        np.testing.assert_allclose(getattr(mem, key), b, rtol=0, atol=tol * scale, err_msg=f"member {i}: {key}")
    np.testing.assert_array_equal(mem.r, ref.r)
    np.testing.assert_array_equal(mem.t, ref.t)


def _route(monkeypatch: pytest.MonkeyPatch, compiled: bool) -> None:
    """``kernel="auto"`` compiles every batch of one time loop (``compiled``) or none."""
    if compiled:
        pytest.importorskip("numba")
    monkeypatch.setattr(batch_module, "COMPILED_FROM", 0 if compiled else 10**18)


@pytest.fixture(params=["one-by-one", "together", "compiled"])
def size(request: pytest.FixtureRequest, monkeypatch: pytest.MonkeyPatch) -> int:
    # 3 <= PER_MEMBER_MAX runs each member alone, 12 > PER_MEMBER_MAX runs one time loop, whose
    # unsaturated step is numpy's or its compiled twin
    _route(monkeypatch, request.param == "compiled")
    size = 3 if request.param == "one-by-one" else 12
    assert (size <= batch_module.PER_MEMBER_MAX) == (request.param == "one-by-one")
    return size


@pytest.fixture(params=["numpy", "compiled"])
def step(request: pytest.FixtureRequest, monkeypatch: pytest.MonkeyPatch) -> str:
    # the step of the one time loop of the batches above PER_MEMBER_MAX
    _route(monkeypatch, request.param == "compiled")
    return str(request.param)


# -- two routes to the same answer: batch versus per-plant plain loop ----------------
@pytest.mark.parametrize(
    "options",
    [
        {},
        {"u_min": -2.0, "u_max": 2.0},
        {"input_disturbance": 0.1, "state_disturbance": [0.0, 0.0, 1e-3, 0.0], "x0": [0.1, 0.0, 0.0, -0.1]},
    ],
    ids=["nominal", "saturation", "disturbances"],
)
def test_batch_equals_per_plant_plain_loop(size: int, ctrl: pc.PreviewController, options: dict) -> None:
    plants = _servos(size, seed=size)
    res = simulate_batch(plants, ctrl, _step(), **options)
    assert res.x.shape == (size, N, 4)
    assert res.u.shape == (size, N, 1)
    assert not res.diverged.any()
    for i, plant in enumerate(plants):
        _assert_member_equals(res, i, simulate(plant, ctrl, _step(), fast=False, **options))
    if "u_min" in options:
        # the limits clip the first (negative) peak of every member, two samples each. (At +-1.8
        # one member falls into a limit cycle that winds the integrator up, where any two
        # implementations drift apart by the amplified round-off: no case for 1e-12.)
        assert res.u.min() == -2.0
        assert np.count_nonzero(res.u == -2.0) == 2 * size


def test_per_member_signals_and_noise(size: int, ctrl: pc.PreviewController) -> None:
    rng = np.random.default_rng(5)
    plants = _servos(size, seed=1)
    r = np.cumsum(rng.standard_normal((size, N, 1)) * 0.05, axis=1)  # one reference per member
    x0 = rng.standard_normal((size, 4)) * 0.1
    w_u = rng.standard_normal((size, N, 1)) * 0.02
    n_x = rng.standard_normal((N, 4)) * 1e-3  # shared by all members
    noise = NoiseSpec(0.01, seed=9)
    res = simulate_batch(plants, ctrl, r, x0=x0, input_disturbance=w_u, state_noise=n_x, noise=noise)
    # a NoiseSpec draws (size, N, p) from its seed, one slice per member
    draw = np.random.default_rng(9).standard_normal((size, N, 1)) * 0.01
    np.testing.assert_allclose(res.y_measured - res.y, draw, rtol=0, atol=1e-14)
    for i, plant in enumerate(plants):
        ref = simulate(
            plant, ctrl, r[i], x0=x0[i], input_disturbance=w_u[i], state_noise=n_x, noise=draw[i], fast=False,
            start="positional",  # the batch starts the positional law as it is
        )
        _assert_member_equals(res, i, ref)


def test_feedthrough_and_previewed_disturbance(size: int) -> None:
    # an integral design (on D = 0) driving plants with D != 0: the sensor reads u_p(k-1), which the
    # vectorized loop carries as an extra state
    design = pc.design_preview(_servo_e(1.25), Q=20, R=1, horizon=H, preview_disturbance=True)
    plants = [_servo_e(k, feedthrough=0.05) for k in np.linspace(1.1, 1.4, size)]
    d = np.where(np.arange(N) > 90, 0.3, 0.0)
    options = {"disturbance": d, "input_disturbance": 0.05, "noise": np.full((N, 1), 0.01)}
    res = simulate_batch(plants, design, _step(), **options)
    for i, plant in enumerate(plants):
        _assert_member_equals(res, i, simulate(plant, design, _step(), fast=False, **options))
    np.testing.assert_array_equal(res.d[0, :, 0], d)


def test_one_design_per_member_plain_and_integral() -> None:
    servo = pc.models.servomechanism()
    for form in ("integral", "plain"):
        designs = [pc.design_preview(servo, Q=q, R=1, horizon=H, form=form) for q in (1, 5, 20, 100, 400)]
        plants = PlantBatch.from_systems([servo] * len(designs))
        res = simulate_batch(plants, designs, _step())
        for i, design in enumerate(designs):
            _assert_member_equals(res, i, simulate(servo, design, _step(), fast=False))
        # the designs differ, so do the runs (the members really get their own gains)
        assert np.abs(np.diff(res.u, axis=0)).max(axis=(1, 2)).min() > 1e-3


def test_both_routes_agree(monkeypatch: pytest.MonkeyPatch, ctrl: pc.PreviewController, step: str) -> None:
    plants = _servos(20, seed=3)
    together = simulate_batch(plants, ctrl, _step())
    monkeypatch.setattr(batch_module, "PER_MEMBER_MAX", 1000)
    alone = simulate_batch(plants, ctrl, _step())
    np.testing.assert_allclose(together.x, alone.x, rtol=0, atol=TOL * np.abs(alone.x).max())
    np.testing.assert_allclose(together.u, alone.u, rtol=0, atol=TOL * np.abs(alone.u).max())


def _nmp_unstable(a: float, feedthrough: float) -> pc.DiscreteSystem:
    # an open-loop unstable plant (pole 1.1 a, a = 1: poles 1.1, 0.6), C adj(zI - A) B = -1.5 z + 2.25:
    # a zero at z = 1.5 (non-minimum phase), and a feedthrough D
    A = np.array([[1.1 * a, 0.2], [0.0, 0.6]])
    return pc.DiscreteSystem(A, [[1.0], [0.5]], [[1.0, -5.0]], [[feedthrough]], dt=0.1)


@pytest.mark.parametrize("case", ["mimo", "nmp-feedthrough", "design-per-member"])
def test_compiled_step_equals_the_numpy_step(case: str) -> None:
    # the two steps of the one time loop (kernel="numba" and "numpy") against each other (1e-12,
    # round-off: the same products in the same order) and a few members against simulate's plain
    # loop, on plants other than the servo: the helicopter (MIMO, gains in B and C varied), an
    # unstable non-minimum-phase plant with a feedthrough and per-member signals (every signal
    # and start per member: the compiled step's per-member branches), one design per member
    pytest.importorskip("numba")
    rng = np.random.default_rng(11)
    size, steps = 10, 120
    options: dict = {}
    if case == "mimo":
        nominal = pc.models.helicopter()
        design: object = pc.design_preview(nominal, Q=np.diag([20.0, 20.0]), R=np.eye(2), horizon=5)
        plants = [pc.DiscreteSystem(nominal.A, nominal.B * g, nominal.C * c, dt=nominal.dt)
                  for g, c in zip(rng.uniform(0.9, 1.1, size), rng.uniform(0.95, 1.05, size), strict=True)]
        r = np.column_stack([_step(steps), 0.5 * _step(steps, at=60)])
        options = {"noise": NoiseSpec(0.01, seed=3)}
    elif case == "nmp-feedthrough":
        design = pc.design_preview(_nmp_unstable(1.0, 0.0), Q=10, R=1, horizon=6)
        plants = [_nmp_unstable(a, 0.02) for a in rng.uniform(0.97, 1.03, size)]
        r = np.cumsum(rng.standard_normal((size, steps, 1)) * 0.05, axis=1)
        options = {"x0": rng.standard_normal((size, 2)) * 0.1, "input_disturbance": rng.standard_normal(
            (size, steps, 1)) * 0.01, "state_disturbance": rng.standard_normal((size, steps, 2)) * 1e-3}
    else:
        servo = pc.models.servomechanism()
        design = [pc.design_preview(servo, Q=q, R=1, horizon=H) for q in np.geomspace(1, 400, size)]
        plants = _servos(size, seed=12)
        r = _step(steps)
    numpy_step = simulate_batch(plants, design, r, kernel="numpy", **options)
    compiled = simulate_batch(plants, design, r, kernel="numba", **options)
    assert not numpy_step.diverged.any()
    for key in ("x", "u", "y", "y_measured"):
        a, b = getattr(compiled, key), getattr(numpy_step, key)
        np.testing.assert_allclose(a, b, rtol=0, atol=TOL * np.abs(b).max(), err_msg=key)
    for i in (0, size - 1):
        member_options = {k: (v[i] if isinstance(v, np.ndarray) else v) for k, v in options.items()}
        if isinstance(options.get("noise"), NoiseSpec):
            member_options["noise"] = compiled.y_measured[i] - compiled.y[i]
        ctrl_i = design[i] if isinstance(design, list) else design
        ref = simulate(plants[i], ctrl_i, r[i] if r.ndim == 3 else r, fast=False, start="positional",
                       **member_options)
        _assert_member_equals(compiled, i, ref)


def test_compiled_step_flags_the_same_divergence(ctrl: pc.PreviewController) -> None:
    # a diverging member through the compiled step (at any size with kernel="numba"): the first bad
    # sample is the plain loop's, the others unaffected
    pytest.importorskip("numba")
    plants = _servos(5, seed=6)
    plants[2] = pc.models.servomechanism(input_gain=1.0)  # the sign of b reversed: unstable loop
    res = simulate_batch(plants, ctrl, np.ones(300), kernel="numba")
    ref = simulate(plants[2], ctrl, np.ones(300), fast=False, on_divergence="flag")
    assert res.diverged.tolist() == [False, False, True, False, False]
    assert int(res.diverged_at[2]) == ref.diverged_at
    _assert_member_equals(res, 2, ref, tol=1e-10)
    _assert_member_equals(res, 4, simulate(plants[4], ctrl, np.ones(300), fast=False))


def test_the_rule_takes_the_compiled_step_from_compiled_from(monkeypatch: pytest.MonkeyPatch,
                                                               ctrl: pc.PreviewController) -> None:
    # which step ran (the two give the same numbers, so the route is seen by a spy on the compiled
    # kernel): "auto" from COMPILED_FROM member-steps on, "numpy" never, "numba" at any size, and a
    # saturated batch in numpy whatever the option says
    pytest.importorskip("numba")
    from previewctl.simulation.kernels import _batch_compiled

    calls: list[int] = []
    real = _batch_compiled.folded

    def spy(*args: object) -> None:
        calls.append(1)
        real(*args)  # type: ignore[arg-type]

    monkeypatch.setattr(_batch_compiled, "folded", spy)
    plants, r = _servos(12, seed=2), _step(40)
    runs = [
        (12 * 40, {}, 1), (12 * 40 + 1, {}, 0), (0, {"kernel": "numpy"}, 0),
        (10**18, {"kernel": "numba"}, 1), (0, {"kernel": "numba", "u_min": -2.0, "u_max": 2.0}, 0),
    ]
    for threshold, options, expected in runs:
        monkeypatch.setattr(batch_module, "COMPILED_FROM", threshold)
        calls.clear()
        simulate_batch(plants, ctrl, r, **options)
        assert len(calls) == expected, (threshold, options)
    calls.clear()
    simulate_batch(plants[:3], ctrl, r, kernel="numba")  # a small batch: the one time loop, compiled
    assert calls == [1]


def test_kernel_choice() -> None:
    # "auto" compiles from COMPILED_FROM member-steps: a small batch in a new process imports no
    # numba (the tests' batches, a campaign's small tasks); "numba" without numba says how to get it
    code = ("import sys, numpy as np, previewctl as pc; from previewctl.simulation import batch, simulate_batch; "
            "s = pc.models.servomechanism(); c = pc.design_preview(s, Q=20, R=1, horizon=7); "
            "simulate_batch([s] * 20, c, np.ones(200)); print(20 * 200 < batch.COMPILED_FROM, 'numba' in sys.modules); "
            "sys.modules['numba'] = None\n"
            "try:\n    simulate_batch([s] * 20, c, np.ones(200), kernel='numba')\n"
            "except ImportError as e:\n    print(e)")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=120)
    assert out.returncode == 0, out.stderr
    assert out.stdout.splitlines() == ["True False", "kernel='numba' needs numba: pip install 'previewctl[fast]'"]
    with pytest.raises(ValueError, match="kernel must be one of"):
        simulate_batch(_servos(3, seed=1), pc.design_preview(pc.models.servomechanism(), Q=20, R=1, horizon=H),
                       _step(), kernel="cuda")


def test_plant_batch_from_arrays_equals_from_systems(ctrl: pc.PreviewController) -> None:
    plants = _servos(10, seed=4)
    stacked = PlantBatch(np.stack([p.A for p in plants]), np.stack([p.B for p in plants]), plants[0].C, dt=0.2)
    assert (stacked.size, stacked.n, stacked.m, stacked.p, stacked.l, len(stacked)) == (10, 4, 1, 1, 0, 10)
    assert stacked.C.shape == (10, 1, 4)  # the shared C, one copy per member
    np.testing.assert_array_equal(stacked.system(3).A, plants[3].A)
    a = simulate_batch(stacked, ctrl, _step())
    b = simulate_batch(PlantBatch.from_systems(plants), ctrl, _step())
    np.testing.assert_array_equal(a.x, b.x)
    assert "size=10" in repr(stacked)


# -- divergence -----------------------------------------------------------------------
def test_divergence_is_flagged_per_member(size: int, ctrl: pc.PreviewController) -> None:
    plants = _servos(size, seed=6)
    bad = 1
    plants[bad] = pc.models.servomechanism(input_gain=1.0)  # the sign of b reversed: unstable loop
    res = simulate_batch(plants, ctrl, np.ones(300))
    ref = simulate(plants[bad], ctrl, np.ones(300), fast=False, on_divergence="flag")
    assert ref.diverged_at is not None
    assert res.diverged.tolist() == [i == bad for i in range(size)]
    assert int(res.diverged_at[bad]) == ref.diverged_at
    assert "exceeded divergence_bound" in res.reasons[bad]
    assert res.reasons[0] == ""
    assert np.all(np.isnan(res.x[bad, ref.diverged_at :]))
    assert np.all(np.isfinite(res.x[bad, : ref.diverged_at]))
    _assert_member_equals(res, bad, ref, tol=1e-10)
    # the others run on, unaffected
    for i in (0, size - 1):
        _assert_member_equals(res, i, simulate(plants[i], ctrl, np.ones(300), fast=False))
    assert int(res.diverged_at[0]) == -1


def test_bound_close_to_the_signals_is_searched_exactly(ctrl: pc.PreviewController, step: str) -> None:
    # the batch's quick test (sum over the run of |x(k)|^2 <= bound^2) is only sufficient: with the
    # bound just above the largest state it fails for every member, and the exact per-sample search
    # must find that none exceeds it (reference: simulate with the same bound, member by member)
    plants = _servos(12, seed=8)
    free = simulate_batch(plants, ctrl, _step(), divergence_bound=np.inf)
    bound = 1.01 * float(np.abs(free.x).max())
    res = simulate_batch(plants, ctrl, _step(), divergence_bound=bound)
    assert float(np.sum(free.x[0] ** 2)) > bound**2  # the quick test alone would have flagged them
    assert not res.diverged.any()
    tight = 0.9 * bound  # below the largest state: some member crosses it
    res_t = simulate_batch(plants, ctrl, _step(), divergence_bound=tight)
    for i, plant in enumerate(plants):
        ref = simulate(plant, ctrl, _step(), divergence_bound=tight, on_divergence="flag", fast=False)
        assert int(res_t.diverged_at[i]) == (-1 if ref.diverged_at is None else ref.diverged_at)
    assert res_t.diverged.any()


def test_together_plain_form_without_exogenous_inputs(step: str) -> None:
    # the one-loop route with nothing added to the state (plain form, no disturbances: c = 0)
    servo = pc.models.servomechanism()
    design = pc.design_preview(servo, Q=20, R=1, horizon=H, form="plain")
    plants = _servos(12, seed=4)
    res = simulate_batch(plants, design, _step())
    for i in (0, 5, 11):
        _assert_member_equals(res, i, simulate(plants[i], design, _step(), fast=False))


def test_overflow_without_warnings(step: str) -> None:
    # bound = inf: only non-finite values count; x = 10^k overflows float64 at k = 309
    plants = PlantBatch(np.array([[[0.5]], [[10.0]]] * 6), [[1.0]], [[1.0]], dt=0.1)
    design = pc.design_preview(pc.DiscreteSystem([[0.5]], [[1.0]], [[1.0]], dt=0.1), Q=1, R=1, horizon=2)
    res = simulate_batch(plants, design, np.zeros(400), x0=[1.0], divergence_bound=np.inf)
    single = simulate(plants.system(1), design, np.zeros(400), x0=[1.0], divergence_bound=np.inf,
                      on_divergence="flag", fast=False)
    assert res.diverged.tolist() == [False, True] * 6
    assert int(res.diverged_at[1]) == single.diverged_at


# -- results ----------------------------------------------------------------------------
def test_result_arrays_are_read_only(ctrl: pc.PreviewController) -> None:
    res = simulate_batch(_servos(10, seed=7), ctrl, _step(50))
    assert (res.size, res.steps) == (10, 50)
    np.testing.assert_allclose(res.t, np.arange(50) * 0.2)
    for key in ("x", "y", "u", "r", "e", "y_measured", "diverged"):
        with pytest.raises(ValueError, match="read-only"):
            getattr(res, key)[0, 0] = 1.0
    np.testing.assert_allclose(res.e, res.y - res.r, atol=0)
    with pytest.raises(IndexError, match="member 10 out of range for a batch of 10"):
        res.member(10)
    assert res.member(-1).steps == 50


# -- bad input --------------------------------------------------------------------------
def test_plant_batch_checks() -> None:
    A2 = np.stack([np.eye(2)] * 3)
    with pytest.raises(ValueError, match="needs at least one 3-D matrix"):
        PlantBatch(np.eye(2), [[1.0], [0.0]], [[1.0, 0.0]], dt=0.1)
    with pytest.raises(ValueError, match=r"the same number of members, got \[2, 3\]"):
        PlantBatch(A2, np.zeros((2, 2, 1)), [[1.0, 0.0]], dt=0.1)
    with pytest.raises(ValueError, match=r"B must have members of shape \(2, 1\), got \(3, 1\)"):
        PlantBatch(A2, np.zeros((3, 1)), [[1.0, 0.0]], dt=0.1)
    with pytest.raises(ValueError, match="A has non-finite entries"):
        PlantBatch(A2 * np.nan, [[1.0], [0.0]], [[1.0, 0.0]], dt=0.1)
    with pytest.raises(ValueError, match="dt must be a positive finite sampling time"):
        PlantBatch(A2, [[1.0], [0.0]], [[1.0, 0.0]], dt=0.0)
    with pytest.raises(ValueError, match=r"C must be \(size, rows, cols\) or a shared"):
        PlantBatch(A2, [[1.0], [0.0]], [1.0, 0.0], dt=0.1)
    with pytest.raises(TypeError, match="non-empty sequence of DiscreteSystem"):
        PlantBatch.from_systems([])
    servo = pc.models.servomechanism()
    with pytest.raises(ValueError, match=r"plant 1 has \(n, m, p, l\) = \(1, 1, 1, 0\)"):
        PlantBatch.from_systems([servo, pc.DiscreteSystem([[0.5]], [[1.0]], [[1.0]], dt=0.2)])
    with pytest.raises(ValueError, match=r"plant 1 samples at dt = 0\.1, plant 0 at 0\.2"):
        PlantBatch.from_systems([servo, pc.models.servomechanism(dt=0.1)])


def test_simulate_batch_checks(ctrl: pc.PreviewController) -> None:
    plants = _servos(3, seed=8)
    r = _step(20)
    with pytest.raises(TypeError, match="simulate_batch needs designs of a kind it batches"):
        simulate_batch(plants, pc.PreviewRuntime(ctrl), r)
    with pytest.raises(ValueError, match=r"one design or one per member \(3\), got 2"):
        simulate_batch(plants, [ctrl, ctrl], r)
    other_h = pc.design_preview(plants[0], Q=20, R=1, horizon=3)
    with pytest.raises(ValueError, match="design 1 differs from design 0 in horizon"):
        simulate_batch(plants, [ctrl, other_h, ctrl], r)
    scalar = pc.design_preview(pc.DiscreteSystem([[0.5]], [[1.0]], [[1.0]], dt=0.2), Q=1, R=1, horizon=H)
    with pytest.raises(ValueError, match=r"designed for \(n, p\) = \(1, 1\), the plant has \(4, 1\)"):
        simulate_batch(plants, scalar, r)
    with pytest.raises(ValueError, match=r"reference per member must have shape \(3, N, 1\)"):
        simulate_batch(plants, ctrl, np.ones((2, 20, 1)))
    with pytest.raises(ValueError, match=r"x0 must have shape \(4,\) or \(3, 4\), got \(2, 4\)"):
        simulate_batch(plants, ctrl, r, x0=np.zeros((2, 4)))
    with pytest.raises(ValueError, match="the plants have no disturbance input"):
        simulate_batch(plants, ctrl, r, disturbance=np.ones(20))
    with pytest.raises(ValueError, match="noise must have at least steps = 20 rows per member, got 5"):
        simulate_batch(plants, ctrl, r, noise=np.zeros((3, 5, 1)))
    with pytest.raises(ValueError, match="u_min must not exceed u_max"):
        simulate_batch(plants, ctrl, r, u_min=1.0, u_max=0.0)
    with pytest.raises(ValueError, match='divergence_bound must be "auto" or a positive number'):
        simulate_batch(plants, ctrl, r, divergence_bound=0.0)
    with pytest.raises(ValueError, match="reference has non-finite entries"):
        simulate_batch(plants, ctrl, np.full((3, 20, 1), np.nan))
