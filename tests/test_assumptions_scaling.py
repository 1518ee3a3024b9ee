"""The assumption checks do not depend on units, and keep their verdicts on constructed plants.

Every expected verdict here is known by construction: the plant is built with (or
without) an uncontrollable mode, a zero at z = 1 or an unobservable mode, then hidden
by an orthogonal change of basis and put in other units. A change of units
``A' = T^-1 A T, B' = T^-1 B S_u, C' = S_y C T`` (diagonal ``T, S_u, S_y``) is the same
plant, so it must get the same report; the LQ design of the same plant in other units
has the gains ``Kx' = S_u^-1 Kx T`` (the state and input in the new units), which is
the known answer the design tests compare with.
"""

from __future__ import annotations

import re
from pathlib import Path

import numpy as np
import pytest
from _helpers import run_script

import previewctl as pc
from previewctl.design.assumptions import CIRCLE_BAND, RANK_TOL

BENCH = Path(__file__).resolve().parent.parent / "benchmarks"


def in_units(sys_: pc.DiscreteSystem, T: np.ndarray, Su: float = 1.0, Sy: float = 1.0) -> pc.DiscreteSystem:
    """The same plant with the state ``x = T x'``, the input ``u = Su u'``, the output ``y' = Sy y``."""
    Ti = np.linalg.inv(T)
    return pc.DiscreteSystem(Ti @ sys_.A @ T, Ti @ sys_.B * Su, Sy * sys_.C @ T, dt=sys_.dt)


def hidden(A: np.ndarray, B: np.ndarray, C: np.ndarray, seed: int = 3) -> pc.DiscreteSystem:
    """``(V A V', V B, C V')`` for a random orthogonal ``V``: the structure no longer shows in zeros."""
    V, _ = np.linalg.qr(np.random.default_rng(seed).standard_normal((A.shape[0], A.shape[0])))
    return pc.DiscreteSystem(V @ A @ V.T, V @ B, C @ V.T, dt=1)


SERVO_UNITS = {
    "issue's units diag(1e-3, 1, 1e3, 1)": (np.diag([1e-3, 1.0, 1e3, 1.0]), 1.0, 1.0),
    "state x 1e4": (1e4 * np.eye(4), 1.0, 1.0),
    "state x 1e8": (1e8 * np.eye(4), 1.0, 1.0),
    "state x 1e-8": (1e-8 * np.eye(4), 1.0, 1.0),
    "input x 1e4": (np.eye(4), 1e4, 1.0),
    "input x 1e8": (np.eye(4), 1e8, 1.0),
    "output x 1e8": (np.eye(4), 1.0, 1e8),
    "badly scaled: states over 24 decades, input 1e-6, output 1e6": (
        np.diag([1e-12, 1e-4, 1e4, 1e12]),
        1e-6,
        1e6,
    ),
    "extreme: states over 100 decades (entries of A' up to 1e100)": (np.diag([1e-50, 1.0, 1e50, 1.0]), 1.0, 1.0),
}


@pytest.mark.parametrize("form", ["integral", "plain"])
@pytest.mark.parametrize("units", list(SERVO_UNITS), ids=list(SERVO_UNITS))
def test_servo_in_other_units_gets_the_original_report(form: str, units: str) -> None:
    # the same plant: the report of the original servo (all ok, the doctest of
    # check_assumptions) is the known answer, line by line and word by word
    servo = pc.models.servomechanism()
    T, Su, Sy = SERVO_UNITS[units]
    original = pc.check_assumptions(servo, Q=20.0, R=1.0, horizon=7, form=form)  # type: ignore[arg-type]
    scaled = pc.check_assumptions(in_units(servo, T, Su, Sy), Q=20.0, R=1.0, horizon=7, form=form)  # type: ignore[arg-type]
    assert original.ok
    assert str(scaled) == str(original)


@pytest.mark.parametrize("form", ["integral", "plain"])
def test_helicopter_with_each_input_and_output_in_its_own_units(form: str) -> None:
    # two inputs and two outputs, each in other units, states over 12 decades: the same plant,
    # so the original report (all ok) is the known answer
    heli = pc.models.helicopter()
    T = wide_units(heli.n, 6, seed=1)
    Ti = np.linalg.inv(T)
    Su, Sy = np.array([1e-4, 1e3]), np.array([[1e5], [1e-2]])
    other = pc.DiscreteSystem(Ti @ heli.A @ T, Ti @ heli.B * Su, Sy * (heli.C @ T), dt=heli.dt)
    original = pc.check_assumptions(heli, Q=1, R=1, horizon=5, form=form)  # type: ignore[arg-type]
    assert original.ok
    assert str(pc.check_assumptions(other, Q=1, R=1, horizon=5, form=form)) == str(original)  # type: ignore[arg-type]


@pytest.mark.parametrize("units", ["issue's units diag(1e-3, 1, 1e3, 1)", "state x 1e8", "input x 1e8"])
def test_servo_in_other_units_designs_the_transformed_gains(units: str) -> None:
    # LQ integral design: with x = T x' and u = Su u', the cost (Q on e, R on du) is the same
    # only when Su = 1, so the inputs scaled case compares with R / Su^2 (same cost in u').
    servo = pc.models.servomechanism()
    T, Su, Sy = SERVO_UNITS[units]
    ref = pc.design_preview(servo, Q=20, R=1, horizon=7)
    ctrl = pc.design_preview(in_units(servo, T, Su, Sy), Q=20, R=Su**2, horizon=7)
    assert ref.Ki is not None and ctrl.Ki is not None
    np.testing.assert_allclose(ctrl.Kx, ref.Kx @ T / Su, rtol=1e-8, atol=1e-12 * np.abs(ref.Kx @ T / Su).max())
    np.testing.assert_allclose(ctrl.Ki, ref.Ki / Su, rtol=1e-8)
    np.testing.assert_allclose(ctrl.Kd, ref.Kd / Su, rtol=1e-8, atol=1e-12 * np.abs(ref.Kd / Su).max())


# ----------------------------------------------------------------------------- rejections

WIDE = {
    "as built": (1.0, 1.0, 0),
    "units over 20 decades": (1.0, 1.0, 10),
    "input x 1e8, output x 1e-8": (1e8, 1e-8, 10),
}


def wide_units(n: int, decades: int, seed: int = 7) -> np.ndarray:
    return np.diag(10.0 ** np.random.default_rng(seed).uniform(-decades, decades, n))


def uncontrollable_unstable() -> pc.DiscreteSystem:
    # the mode at 1.2 drives the others (A0[3, 4]) but B does not reach it: not stabilizable
    A = np.diag([0.5, 0.3, -0.4, 0.8, 1.2])
    A[0, 1], A[2, 3], A[3, 4] = 0.7, 0.4, 0.9
    B = np.array([[1.0], [1.0], [0.5], [1.0], [0.0]])
    return hidden(A, B, np.ones((1, 5)))


@pytest.mark.parametrize("case", list(WIDE), ids=list(WIDE))
def test_uncontrollable_unstable_mode_is_rejected_in_any_units(case: str) -> None:
    Su, Sy, decades = WIDE[case]
    sys_ = in_units(uncontrollable_unstable(), wide_units(5, decades), Su, Sy)
    rep = pc.check_assumptions(sys_, form="plain")
    assert rep.failed[0].name == "H1" and "z = 1.2+0j" in rep.failed[0].detail
    with pytest.raises(pc.DesignError, match=r"assumption H1 fails: .*not stabilizable.*z = 1\.2"):
        pc.design_preview(sys_, Q=1, R=1, horizon=3, form="plain")


@pytest.mark.parametrize("case", list(WIDE), ids=list(WIDE))
def test_uncontrollable_jordan_block_on_the_circle_is_rejected(case: str) -> None:
    # a Jordan block of size 3 at z = 1 that B does not reach; hidden by V its computed
    # eigenvalues spread by ~eps^(1/3) ~ 6e-6 around 1, some inside the circle
    A = np.diag([0.5, 0.3, 1.0, 1.0, 1.0])
    A[2, 3] = A[3, 4] = 1.0
    A[0, 2] = 0.5
    B = np.array([[1.0], [1.0], [0.0], [0.0], [0.0]])
    Su, Sy, decades = WIDE[case]
    sys_ = in_units(hidden(A, B, np.ones((1, 5))), wide_units(5, decades), Su, Sy)
    for form in ("plain", "integral"):
        rep = pc.check_assumptions(sys_, form=form)  # type: ignore[arg-type]
        assert rep.failed[0].name == "H1" and "z = 1+0j" in rep.failed[0].detail


def test_uncontrollable_mode_on_the_circle_is_rejected() -> None:
    # an undamped oscillator e^{+-0.4j} that B does not reach
    th = 0.4
    A = np.zeros((4, 4))
    A[:2, :2] = [[np.cos(th), -np.sin(th)], [np.sin(th), np.cos(th)]]
    A[2, 2], A[3, 3], A[2, 0] = 0.5, -0.2, 1.0
    B = np.array([[0.0], [0.0], [1.0], [1.0]])
    sys_ = in_units(hidden(A, B, np.ones((1, 4))), wide_units(4, 8))
    rep = pc.check_assumptions(sys_, form="plain")
    assert rep.failed[0].name == "H1"
    assert f"{np.cos(th):.4g}+{np.sin(th):.4g}j" in rep.failed[0].detail


def zero_at_one() -> pc.DiscreteSystem:
    # G(z) = (z - 1) / ((z - 0.5)(z - 0.2)) in controllable canonical form, in a skew basis
    A = np.array([[0.7, -0.1], [1.0, 0.0]])
    B = np.array([[1.0], [0.0]])
    C = np.array([[1.0, -1.0]])
    W = np.array([[1.0, 2.0], [0.5, 3.0]])
    Wi = np.linalg.inv(W)
    return pc.DiscreteSystem(W @ A @ Wi, W @ B, C @ Wi, dt=1)


@pytest.mark.parametrize("case", list(WIDE), ids=list(WIDE))
def test_transmission_zero_at_one_is_rejected_in_any_units(case: str) -> None:
    Su, Sy, decades = WIDE[case]
    sys_ = in_units(zero_at_one(), wide_units(2, decades), Su, Sy)
    with pytest.raises(pc.DesignError, match=r"no zero at z=1 fails: .*transmission zero at z = 1"):
        pc.design_preview(sys_, Q=1, R=1, horizon=2, form="integral")
    # the plain form has no integral action and does not need it
    assert pc.check_assumptions(sys_, form="plain").ok


def test_zero_near_one_is_not_a_zero_at_one() -> None:
    # G(z) = (z - (1 - 1e-4)) / ((z - 0.5)(z - 0.2)): the zero is at 0.9999, so integral action
    # exists (the DC gain 1e-4 / 0.4 is small but not zero) and the design must be accepted
    z0 = 1.0 - 1e-4
    A = np.array([[0.7, -0.1], [1.0, 0.0]])
    sys_ = in_units(pc.DiscreteSystem(A, [[1.0], [0.0]], [[1.0, -z0]], dt=1), np.diag([1e-5, 1e5]))
    assert pc.check_assumptions(sys_, form="integral").ok
    assert pc.design_preview(sys_, Q=1, R=1, horizon=2).spectral_radius < 1.0


def oscillator_unseen() -> pc.DiscreteSystem:
    # an undamped oscillator at e^{+-0.3j} that the output does not see (it drives nothing seen)
    th = 0.3
    A = np.zeros((5, 5))
    A[:2, :2] = [[np.cos(th), -np.sin(th)], [np.sin(th), np.cos(th)]]
    A[2, 2], A[3, 3], A[4, 4] = 0.5, 0.2, -0.6
    A[0, 2], A[3, 0] = 1.0, 0.3
    return hidden(A, np.ones((5, 1)), np.array([[0.0, 0.0, 1.0, 0.0, 0.0]]))


@pytest.mark.parametrize("case", list(WIDE), ids=list(WIDE))
@pytest.mark.parametrize("form", ["plain", "integral"])
def test_undetectable_mode_on_the_circle_is_rejected_in_any_units(case: str, form: str) -> None:
    Su, Sy, decades = WIDE[case]
    sys_ = in_units(oscillator_unseen(), wide_units(5, decades), Su, Sy)
    with pytest.raises(pc.DesignError, match=r"assumption H2 fails: .*z = 0\.9553\+0\.2955j.*not seen by the weighted output"):
        pc.design_preview(sys_, Q=1, R=1, horizon=2, form=form)  # type: ignore[arg-type]


def test_integrator_not_weighted_fails_h2_at_one() -> None:
    # two outputs, Q weighs only the first: the integrator of the second error is unseen (z = 1)
    sys_ = pc.DiscreteSystem(np.diag([0.5, 0.6]), np.eye(2), np.eye(2), dt=1)
    sys_ = in_units(sys_, np.diag([1e-6, 1e6]))
    rep = pc.check_assumptions(sys_, Q=np.diag([1.0, 0.0]), form="integral")
    assert rep.failed[0].name == "H2" and "z = 1+0j" in rep.failed[0].detail
    assert pc.check_assumptions(sys_, Q=np.diag([1.0, 1e-6]), form="integral").ok


# ----------------------------------------------------------------------------- acceptances


@pytest.mark.parametrize("radius", [1.0 - CIRCLE_BAND / 2, 1.0 - 1e-5])
def test_uncontrollable_stable_mode_next_to_the_circle_is_accepted(radius: float) -> None:
    # stabilizable: the uncontrollable mode is strictly inside (inside the tested band too);
    # the design exists and keeps that mode as a closed-loop pole
    A = np.diag([0.5, 0.3, -0.4, 0.8, radius])
    A[0, 1], A[2, 3], A[3, 4] = 0.7, 0.4, 0.9
    B = np.array([[1.0], [1.0], [0.5], [1.0], [0.0]])
    sys_ = in_units(hidden(A, B, np.ones((1, 5))), wide_units(5, 10))
    assert pc.check_assumptions(sys_, form="plain").ok
    ctrl = pc.design_preview(sys_, Q=1, R=1, horizon=2, form="plain")
    assert np.isclose(ctrl.spectral_radius, radius, rtol=0, atol=1e-7)


def test_unobservable_unstable_mode_off_the_circle_passes_h2() -> None:
    # H2 concerns the unit circle only: an unseen mode at 1.5 that B reaches is moved by the
    # stabilizing solution (to its mirror 1/1.5, since the cost does not see it)
    A = np.diag([1.5, 0.5, 0.2])
    A[1, 0] = 0.0
    A[0, 1] = 1.0
    sys_ = in_units(hidden(A, np.ones((3, 1)), np.array([[0.0, 1.0, 1.0]])), wide_units(3, 6))
    assert pc.check_assumptions(sys_, form="plain").ok
    ctrl = pc.design_preview(sys_, Q=1, R=1, horizon=2, form="plain")
    assert np.isclose(np.abs(ctrl.closed_loop_poles).max(), 1.0 / 1.5, atol=1e-9)


@pytest.mark.parametrize("T", [np.eye(3), np.diag([1e8, 1.0, 1e-8])], ids=["as built", "units over 16 decades"])
def test_weakly_but_exactly_controllable_unstable_mode_is_accepted(T: np.ndarray) -> None:
    # the unstable mode 1.1 is reached only through a coupling of 1e-6: controllable with a PBH
    # margin ~1e-6 >> RANK_TOL, in every unit; the design exists and is stabilizing
    A = np.array([[1.1, 1e-6, 0.0], [0.0, 0.5, 1.0], [0.0, 0.0, 0.2]])
    B = np.array([[0.0], [0.0], [1.0]])
    C = np.array([[1.0, 1.0, 1.0]])
    sys_ = in_units(pc.DiscreteSystem(A, B, C, dt=1), T)
    assert pc.check_assumptions(sys_, form="plain").ok
    assert pc.design_preview(sys_, Q=1, R=1, horizon=2, form="plain").spectral_radius < 1.0


@pytest.mark.parametrize(("b", "holds"), [(1e-12, True), (1e-24, False)])
@pytest.mark.parametrize("scale", [1e-6, 1.0, 1e6])
def test_decoupled_mode_is_judged_by_a_unit_free_size(b: float, holds: bool, scale: float) -> None:
    # x1+ = 1.2 x1 + b u, y = x1 + x2: rescaling x1 multiplies b and divides its output
    # coefficient, so only their product (the residue of the mode, b here) is unit-free; the
    # balanced PBH margin is its square root relative to the size of A: 1e-6 passes, 1e-12
    # (below RANK_TOL: a Riccati solution of size ~1e24) fails, in every unit of x1
    A = np.diag([1.2, 0.5])
    sys_ = in_units(pc.DiscreteSystem(A, [[b], [1.0]], [[1.0, 1.0]], dt=1), np.diag([scale, 1.0]))
    assert pc.check_assumptions(sys_, form="plain").checks[0].holds is holds


def test_tolerances_are_the_documented_ones() -> None:
    # the values docs/design.md states and justifies
    assert RANK_TOL == 1e-9 and CIRCLE_BAND == 1e-3


def test_random_plants_agree_with_the_exact_structure() -> None:
    # random plants in Kalman form: the controllable part has random (also unstable) modes, the
    # one uncontrollable mode is unstable (1.3) or stable (0.7); hidden, in random units: the
    # verdict is the construction's
    rng = np.random.default_rng(11)
    for trial in range(20):
        n = 6
        A = np.triu(rng.standard_normal((n, n))) * 0.3
        diag = rng.uniform(-1.5, 1.5, n)
        bad = trial % 2 == 1
        diag[-1] = 1.3 if bad else 0.7
        A[np.diag_indices(n)] = diag
        B = rng.standard_normal((n, 1))
        B[-1] = 0.0  # the last state (Kalman form) is not reached...
        A[-1, :-1] = 0.0  # ...and nothing feeds it: its mode is uncontrollable
        sys_ = in_units(hidden(A, B, rng.standard_normal((1, n)), seed=trial), wide_units(n, 6, seed=trial))
        assert pc.check_assumptions(sys_, form="plain").checks[0].holds is (not bad)


def rotations(angles: np.ndarray) -> np.ndarray:
    A = np.zeros((2 * angles.size, 2 * angles.size))
    for k, th in enumerate(angles):
        A[2 * k : 2 * k + 2, 2 * k : 2 * k + 2] = [[np.cos(th), -np.sin(th)], [np.sin(th), np.cos(th)]]
    return A


def test_many_modes_on_the_circle_one_uncontrollable() -> None:
    # 30 undamped oscillators (60 eigenvalues on the circle: more test points than
    # _DIRECT_POINTS, so the Schur route decides); B misses the one at e^{+-0.7j}
    angles = 0.1 * np.arange(1, 31)
    B = np.random.default_rng(2).standard_normal((60, 1))
    B[12:14] = 0.0  # the block of angle 0.7
    sys_ = in_units(hidden(rotations(angles), B, np.ones((1, 60))), wide_units(60, 4))
    rep = pc.check_assumptions(sys_, form="plain")
    assert rep.failed[0].name == "H1"
    assert f"z = {np.cos(0.7):.4g}+{np.sin(0.7):.4g}j" in rep.failed[0].detail
    assert rep.failed[0].detail.count("j") == 2  # that pair only


@pytest.mark.parametrize("seed", [0, 1])
def test_schur_route_agrees_with_one_svd_per_point(seed: int, monkeypatch: pytest.MonkeyPatch) -> None:
    # the second, independent route: one SVD per point. The triangular route's value is an
    # upper bound (inverse iteration) that must agree to a few per cent, and give the same verdicts
    from previewctl.design import assumptions

    rng = np.random.default_rng(seed)
    A = rng.standard_normal((40, 40)) / np.sqrt(40)
    C = rng.standard_normal((1, 40))
    points = np.linalg.eigvals(A)[:20].astype(complex)
    direct = assumptions._pbh_margins(A, C, 1.0, points)
    monkeypatch.setattr(assumptions, "_DIRECT_POINTS", 0)
    schur = assumptions._pbh_margins(A, C, 1.0, points)
    assert np.all(schur >= direct * (1 - 1e-9)) and np.all(schur <= direct * 1.05)
    for build in (uncontrollable_unstable, oscillator_unseen, zero_at_one):
        for form in ("plain", "integral"):
            monkeypatch.setattr(assumptions, "_DIRECT_POINTS", 0)
            via_schur = str(pc.check_assumptions(build(), form=form))  # type: ignore[arg-type]
            monkeypatch.setattr(assumptions, "_DIRECT_POINTS", 10**6)
            via_svd = str(pc.check_assumptions(build(), form=form))  # type: ignore[arg-type]
            margin = re.compile(r"\(PBH margin [^)]*\)")
            assert margin.sub("", via_schur) == margin.sub("", via_svd)


def test_benchmark_runs_quick() -> None:
    assert "| checks alone |" in run_script(BENCH / "bench_assumptions.py", "--quick")


@pytest.mark.parametrize("T", [np.eye(3), np.diag([1e-5, 1e3, 1e6])], ids=["as built", "other units"])
def test_feedthrough_plant_h2_uses_the_shifted_matrix(T: np.ndarray) -> None:
    # plain form with D != 0: A~ = A - B (Dz'Dz)^-1 Dz'Cz differs from A (its own eigenvalues).
    # The oscillator e^{+-0.3j} feeds nothing the output sees: unobservable in z whatever D is;
    # once C sees it, H2 holds
    th = 0.3
    A = np.zeros((3, 3))
    A[:2, :2] = [[np.cos(th), -np.sin(th)], [np.sin(th), np.cos(th)]]
    A[2, 2] = 0.5
    B, D = np.array([[1.0], [0.0], [1.0]]), np.array([[0.5]])
    Ti = np.linalg.inv(T)
    blind = pc.DiscreteSystem(Ti @ A @ T, Ti @ B, np.array([[0.0, 0.0, 1.0]]) @ T, D, dt=1)
    rep = pc.check_assumptions(blind, form="plain")
    assert rep.failed[0].name == "H2" and "z = 0.9553+0.2955j" in rep.failed[0].detail
    seeing = pc.DiscreteSystem(Ti @ A @ T, Ti @ B, np.array([[1.0, 0.0, 1.0]]) @ T, D, dt=1)
    assert pc.check_assumptions(seeing, form="plain").ok
