"""Built-in models against the values printed in the paper."""

from __future__ import annotations

import numpy as np
import pytest

import previewctl as pc

# Section 4.1 of the paper (Takaba 2003's servomechanism), printed to 4 decimals.
A_PRINTED = np.array(
    [
        [0.9752, 0.0248, 0.1983, 0.0017],
        [0.0248, 0.9752, 0.0017, 0.1983],
        [-0.2459, 0.2459, 0.9752, 0.0248],
        [0.2459, -0.2459, 0.0248, 0.9752],
    ]
)
B_PRINTED = np.array([[-0.0199], [-0.0001], [-0.1983], [-0.0017]])


def test_servo_is_the_zoh_of_the_two_inertia_model() -> None:
    # two unit inertias, spring 1.25, no damping, input -1 on the motor, ZOH at 0.2 s:
    # equal to the printed matrices within their rounding (half a unit of the 4th decimal)
    servo = pc.models.servomechanism()
    assert servo.dt == 0.2
    np.testing.assert_allclose(servo.A, A_PRINTED, rtol=0, atol=5e-5)
    np.testing.assert_allclose(servo.B, B_PRINTED, rtol=0, atol=5e-5)
    np.testing.assert_array_equal(servo.C, [[0, 1, 0, 0]])


def test_servo_other_stiffness_is_not_the_printed_model() -> None:
    # the check above can fail: a 10 % stiffer spring leaves the rounding band
    stiff = pc.models.servomechanism(stiffness=1.375)
    assert np.abs(stiff.A - A_PRINTED).max() > 1e-3


def test_paper_design_parameters() -> None:
    assert pc.models.PaperDesign(Q=20.0, R=1.0, gamma=27.36, horizon=7) == pc.models.SERVO_PAPER


# -- the 2DOF helicopter of appendix A ---------------------------------------------------------
HELI = pc.models.HELICOPTER_PARAMETERS


def test_helicopter_printed_matrices_entry_by_entry() -> None:
    # appendix A's linear model with the Table 4 numbers, computed by hand here
    A, B, _ = pc.models.helicopter_continuous()
    assert A[2, 0] == pytest.approx(-1.326 * 9.81 * 0.0139 / 0.05)
    assert A[2, 2] == pytest.approx(-0.01 / 0.05)
    assert A[3, 3] == pytest.approx(-0.0071428 / 0.0539)
    np.testing.assert_allclose(
        B[2:], [[0.0168 * 0.185 * 0.20962 / 0.05, 0.0041362 / 0.05], [0.0168 * 0.185 * 0.050271 / 0.0539, 0.0041362 / 0.0539]]
    )


@pytest.mark.parametrize("variant", pc.models.HELICOPTER_VARIANTS)
def test_helicopter_nonlinear_plant_linearizes_to_the_linear_model(variant: str) -> None:
    # second route: central finite differences of the equations of motion at the equilibrium
    plant = pc.models.helicopter_nonlinear(variant=variant)  # type: ignore[arg-type]
    A, B, _ = pc.models.helicopter_continuous(variant=variant)  # type: ignore[arg-type]
    x0, u0, eps = np.zeros(4), np.zeros(2), 1e-6
    np.testing.assert_allclose(plant.f(0.0, x0, u0), 0.0, atol=1e-12)  # level flight is an equilibrium
    Jx = np.column_stack([(plant.f(0, x0 + eps * e, u0) - plant.f(0, x0 - eps * e, u0)) / (2 * eps) for e in np.eye(4)])
    Ju = np.column_stack([(plant.f(0, x0, u0 + eps * e) - plant.f(0, x0, u0 - eps * e)) / (2 * eps) for e in np.eye(2)])
    np.testing.assert_allclose(Jx, A, atol=1e-7)
    np.testing.assert_allclose(Ju, B, atol=1e-7)


def test_helicopter_discrete_and_variants() -> None:
    heli = pc.models.helicopter()
    assert heli.dt == 0.5
    A, B, C = pc.models.helicopter_continuous()
    ref = pc.DiscreteSystem.from_continuous(A, B, C, dt=0.5)
    np.testing.assert_array_equal(heli.A, ref.A)
    # the variants with the moment arm differ from the printed matrix only in its yaw row,
    # except "kyp-pitch" (k_yp in the pitch row) and "diagonal"; tests/test_helicopter_variants.py has them all
    Bs = {v: pc.models.helicopter_continuous(variant=v)[1] for v in pc.models.HELICOPTER_VARIANTS}  # type: ignore[arg-type]
    for v in Bs:
        if not v.endswith("-no-l") and v not in ("kyp-pitch", "diagonal"):
            np.testing.assert_array_equal(Bs[v][:3], Bs["printed"][:3])
    assert Bs["physical"][3, 0] == pytest.approx(HELI.k_yp / HELI.J_y)
    assert Bs["equations"][3, 0] == 0.0
    with pytest.raises(ValueError, match="variant must be one of"):
        pc.models.helicopter(variant="quanser")  # type: ignore[arg-type]


def test_helicopter_equilibrium_voltages_balance_gravity() -> None:
    # pitch: torque m g R_c at theta = 0; yaw: zero torque
    for v in pc.models.HELICOPTER_VARIANTS:
        ve = HELI.equilibrium_voltages(v)
        torque = HELI.input_matrix(v) @ ve * np.array([HELI.J_p, HELI.J_y])
        np.testing.assert_allclose(torque, [HELI.m * HELI.g * HELI.R_c, 0.0], atol=1e-12)
