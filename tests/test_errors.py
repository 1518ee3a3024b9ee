"""Bad input gets a clear error: each case with pytest.raises(..., match=...)."""

from __future__ import annotations

import numpy as np
import pytest

import previewctl as pc


def test_wrong_weight_shapes(servo: pc.DiscreteSystem) -> None:
    with pytest.raises(pc.ShapeError, match=r"Q must have shape 1 x 1, got 2 x 2"):
        pc.design_preview(servo, Q=np.eye(2), R=1, horizon=3)
    with pytest.raises(pc.ShapeError, match=r"R given as a diagonal must have length 1, got 3"):
        pc.design_preview(servo, Q=1, R=[1, 2, 3], horizon=3)
    with pytest.raises(pc.ShapeError, match=r"Qx must have shape 4 x 4, got 2 x 2"):
        pc.design_preview(servo, Q=1, R=1, horizon=3, Qx=np.eye(2))


def test_weights_must_be_definite(servo: pc.DiscreteSystem) -> None:
    with pytest.raises(pc.ShapeError, match="R must be positive definite"):
        pc.design_preview(servo, Q=1, R=0.0, horizon=3)
    with pytest.raises(pc.ShapeError, match="Q must be positive semi-definite"):
        pc.design_preview(servo, Q=-1.0, R=1, horizon=3)
    sys = pc.DiscreteSystem(np.eye(2) * 0.5, np.eye(2), np.eye(2), dt=1)
    with pytest.raises(pc.ShapeError, match="Q must be symmetric"):
        pc.design_preview(sys, Q=[[1, 1], [0, 1]], R=1, horizon=3)
    # positive yet numerically singular: the message says which bound (not "smallest eigenvalue 1e-320")
    with pytest.raises(pc.ShapeError, match=r"R must be positive definite: its smallest eigenvalue 1e-320 is "
                                            r"not above 1e-300 .*multiply the weights by a common factor"):
        pc.design_preview(servo, Q=1, R=1e-320, horizon=3)
    with pytest.raises(pc.ShapeError, match=r"R must be positive definite: its smallest eigenvalue 1e-20 is "
                                            r"not above 1e-14 of its largest entry \(1\): numerically singular"):
        pc.design_preview(sys, Q=1, R=[[1, 0], [0, 1e-20]], horizon=3)


def test_nan_and_inf_entries(servo: pc.DiscreteSystem) -> None:
    with pytest.raises(pc.ShapeError, match="Q has a non-finite entry nan"):
        pc.design_preview(servo, Q=np.nan, R=1, horizon=3)
    with pytest.raises(pc.ShapeError, match="R has a non-finite entry inf"):
        pc.design_preview(servo, Q=1, R=np.inf, horizon=3)
    with pytest.raises(pc.ShapeError, match="gamma must be a positive finite number"):
        pc.design_preview(servo, Q=1, R=1, horizon=3, gamma=np.inf)
    with pytest.raises(pc.ShapeError, match="gamma must be a positive finite number"):
        pc.design_preview(servo, Q=1, R=1, horizon=3, gamma=-2.0)


@pytest.mark.parametrize("h", [-1, 2.5, "7", True, None])
def test_bad_horizon(servo: pc.DiscreteSystem, h: object) -> None:
    with pytest.raises(pc.ShapeError, match="horizon must be a non-negative integer"):
        pc.design_preview(servo, Q=1, R=1, horizon=h)  # type: ignore[arg-type]


def test_bad_options(servo: pc.DiscreteSystem) -> None:
    with pytest.raises(ValueError, match=r"form must be one of \('plain', 'integral'\), got 'integrale'"):
        pc.design_preview(servo, Q=1, R=1, horizon=3, form="integrale")  # type: ignore[arg-type]
    with pytest.raises(ValueError, match=r"method must be one of \('structured', 'augmented'\)"):
        pc.design_preview(servo, Q=1, R=1, horizon=3, method="fast")  # type: ignore[arg-type]
    with pytest.raises(TypeError, match=r"system must be a previewctl\.DiscreteSystem"):
        pc.design_preview(np.eye(4), Q=1, R=1, horizon=3)
    with pytest.raises(ValueError, match=r"rtol must be in \(0, 1\)"):
        pc.minimal_gamma(servo, Q=1, R=1, horizon=3, rtol=0.0)


def test_not_stabilizable_names_h1() -> None:
    # the second mode (z = 1.2) is not reached by B
    sys = pc.DiscreteSystem(np.diag([0.5, 1.2]), [[1.0], [0.0]], [[1.0, 1.0]], dt=1)
    with pytest.raises(pc.DesignError, match=r"assumption H1 fails: .*not stabilizable.*z = 1\.2"):
        pc.design_preview(sys, Q=1, R=1, horizon=2, form="plain")
    with pytest.raises(pc.DesignError, match="assumption H1 fails"):
        pc.minimal_gamma(sys, Q=1, R=1, horizon=2, form="plain")


def test_integral_form_with_zero_at_one_names_it() -> None:
    # y = x1 - x2 with x1, x2 driven identically: transfer (z - 1)-free? build one with a zero at 1:
    # G(z) = (z - 1) / ((z - 0.5)(z - 0.2)) in controllable canonical form
    A = np.array([[0.7, -0.1], [1.0, 0.0]])
    B = np.array([[1.0], [0.0]])
    C = np.array([[1.0, -1.0]])
    sys = pc.DiscreteSystem(A, B, C, dt=1)
    with pytest.raises(pc.DesignError, match=r"no zero at z=1 fails: .*transmission zero at z = 1"):
        pc.design_preview(sys, Q=1, R=1, horizon=2, form="integral")
    # the plain form has no integral action and does not need it
    pc.design_preview(sys, Q=1, R=1, horizon=2, form="plain")


def test_integral_form_needs_as_many_inputs_as_outputs() -> None:
    sys = pc.DiscreteSystem(np.diag([0.5, 0.6]), [[1.0], [1.0]], np.eye(2), dt=1)
    with pytest.raises(pc.DesignError, match=r"fewer inputs \(m = 1\) than outputs \(p = 2\)"):
        pc.design_preview(sys, Q=1, R=1, horizon=2)


def test_h2_unit_circle_mode_not_weighted() -> None:
    # an undamped oscillator the error does not see: H2 fails (it is on the unit circle)
    th = 0.3
    A = np.block([[np.array([[np.cos(th), -np.sin(th)], [np.sin(th), np.cos(th)]]), np.zeros((2, 1))],
                  [np.zeros((1, 2)), np.array([[0.5]])]])
    B = np.array([[1.0], [0.0], [1.0]])
    C = np.array([[0.0, 0.0, 1.0]])
    sys = pc.DiscreteSystem(A, B, C, dt=1)
    with pytest.raises(pc.DesignError, match=r"assumption H2 fails: .*not seen by the weighted output"):
        pc.design_preview(sys, Q=1, R=1, horizon=2, form="plain")
    # weighting the oscillator's states repairs it
    pc.design_preview(sys, Q=1, R=1, horizon=2, form="plain", Qx=np.diag([1.0, 1.0, 0.0]))


def test_integral_form_needs_strictly_proper_plant() -> None:
    sys = pc.DiscreteSystem(0.5, 1.0, 1.0, 0.2, dt=1)
    with pytest.raises(pc.DesignError, match=r"integral form needs a strictly proper plant \(D = 0\)"):
        pc.design_preview(sys, Q=1, R=1, horizon=2)


def test_preview_disturbance_needs_e(servo: pc.DiscreteSystem) -> None:
    with pytest.raises(pc.DesignError, match=r"preview_disturbance=True needs a disturbance input"):
        pc.design_preview(servo, Q=1, R=1, horizon=2, preview_disturbance=True)


@pytest.mark.parametrize("method", ["structured", "augmented"])
def test_infeasible_gamma_gives_the_minimal_one(servo: pc.DiscreteSystem, method: str) -> None:
    g_min = pc.minimal_gamma(servo, Q=20, R=1, horizon=7)
    with pytest.raises(pc.InfeasibleGammaError, match=r"gamma = 5 is infeasible .* minimal feasible gamma is 8\.83") as info:
        pc.design_preview(servo, Q=20, R=1, horizon=7, gamma=5.0, method=method)
    assert info.value.gamma == 5.0
    assert info.value.minimal_gamma == pytest.approx(g_min, rel=2e-4)
    assert isinstance(info.value, pc.DesignError) and isinstance(info.value, ValueError)


def test_just_below_minimal_gamma_is_infeasible(servo: pc.DiscreteSystem) -> None:
    g_min = pc.minimal_gamma(servo, Q=20, R=1, horizon=7, rtol=1e-9)
    pc.design_preview(servo, Q=20, R=1, horizon=7, gamma=g_min * (1 + 1e-6))
    for method in ("structured", "augmented"):
        with pytest.raises(pc.InfeasibleGammaError):
            pc.design_preview(servo, Q=20, R=1, horizon=7, gamma=g_min * (1 - 1e-6), method=method)


def test_scipy_garbage_is_caught(servo: pc.DiscreteSystem) -> None:
    # at gamma = 10 and h = 1, scipy's solve_discrete_are returns a "solution" of the augmented
    # equation (8) without complaint; it is indefinite and the closed loop is unstable
    import scipy.linalg as sla

    from previewctl.design.augmentation import build_problem

    aug = build_problem(servo, Q=20.0, R=1.0, horizon=1, form="integral").augmented()
    Bb = np.hstack([aug.G, aug.Lbar])
    Rg = np.diag([1.0, -100.0])
    S = np.hstack([aug.H.T @ aug.D, np.zeros((aug.F.shape[0], 1))])
    P = sla.solve_discrete_are(aug.F, Bb, aug.H.T @ aug.H, Rg, s=S)
    assert np.linalg.eigvalsh(P).min() < 0  # scipy's answer is not a valid design
    with pytest.raises(pc.InfeasibleGammaError, match=r"not positive semi-definite|not stable"):
        pc.design_preview(servo, Q=20, R=1, horizon=1, gamma=10.0, method="augmented")
    with pytest.raises(pc.InfeasibleGammaError, match="not stable"):
        pc.design_preview(servo, Q=20, R=1, horizon=1, gamma=10.0)


def test_structured_falls_back_to_augmented_when_the_core_solve_fails(
    servo: pc.DiscreteSystem, monkeypatch: pytest.MonkeyPatch
) -> None:
    # simulate scipy failing on the plant-sized equation: the structured route must not
    # report infeasibility on its own word, but confirm on the augmented solve
    from previewctl.design import structured

    monkeypatch.setattr(structured, "solve_dare", lambda *a, **k: None)
    ref = pc.design_preview(servo, Q=20, R=1, horizon=7, gamma=27.36, method="augmented")
    ctrl = pc.design_preview(servo, Q=20, R=1, horizon=7, gamma=27.36)
    assert ctrl.method == "structured"
    assert ctrl.route == "augmented"
    np.testing.assert_array_equal(ctrl.Kd, ref.Kd)
    lq = pc.design_preview(servo, Q=20, R=1, horizon=7)
    assert lq.route == "augmented"
    assert pc.design_preview(servo, Q=20, R=1, horizon=7, method="augmented").route == "augmented"


def test_one_config_error() -> None:
    """Both configurations (design/simulate and walk) raise the one ConfigError, with hints."""
    from previewctl import config, errors
    from previewctl.walking import config as walk_config

    assert config.ConfigError is walk_config.ConfigError is errors.ConfigError
    assert issubclass(errors.ConfigError, ValueError)
    with pytest.raises(errors.ConfigError, match=r"unknown key robot\.zcc \(did you mean zc\?\)"):
        walk_config.parse_config({"robot": {"zcc": 0.8}})
    with pytest.raises(errors.ConfigError, match=r"unknown table \[robots\] \(did you mean \[robot\]\?\)"):
        walk_config.parse_config({"robots": {}})
