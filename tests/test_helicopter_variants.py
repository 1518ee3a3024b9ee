"""The helicopter's readings (input matrix variants) and discretizations, each against a second route."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest
import scipy.linalg as sla
from scipy.signal import cont2discrete

import previewctl as pc

P = pc.models.HELICOPTER_PARAMETERS
T = 0.5

# Table 4 of the paper, typed again here (not read from the library)
KPP, KYY, KYP, KPY = 0.185 * 0.20962, 0.185 * 0.050271, 0.0083316, 0.0041362
JP, JY, L = 0.0500, 0.0500 + 0.0039, 0.0168

#: the readings written out by hand from the table in models/helicopter.py's docstring
#: (torques per volt, rows: pitch, yaw; columns: v_p, v_y), with the moment arm ``a``
BY_HAND = {
    "printed": lambda a: [[a * KPP, KPY], [a * KYY, KPY]],
    "equations": lambda a: [[a * KPP, KPY], [0.0, a * KYY + KPY]],
    "physical": lambda a: [[a * KPP, KPY], [KYP, a * KYY]],
    "swapped": lambda a: [[a * KPP, KPY], [KPY, a * KYY]],
    "kyp-yaw": lambda a: [[a * KPP, KPY], [a * KYY, KYP]],
    "kyp-pitch": lambda a: [[a * KPP, KYP], [a * KYY, KPY]],
    "diagonal": lambda a: [[a * KPP, 0.0], [0.0, a * KYY]],
}


def test_every_variant_is_listed_once_with_its_no_l_twin() -> None:
    assert set(pc.models.HELICOPTER_VARIANTS) == {*BY_HAND, *(f"{v}-no-l" for v in BY_HAND)}
    assert pc.models.HELICOPTER_DISCRETIZATIONS == ("zoh", "euler", "raw")


@pytest.mark.parametrize("variant", pc.models.HELICOPTER_VARIANTS)
def test_input_matrix_by_hand(variant: str) -> None:
    base, arm = (variant[:-5], 1.0) if variant.endswith("-no-l") else (variant, L)
    expected = np.array(BY_HAND[base](arm)) / np.array([[JP], [JY]])
    np.testing.assert_allclose(P.input_matrix(variant), expected, rtol=1e-14)  # type: ignore[arg-type]
    B = pc.models.helicopter_continuous(variant=variant)[1]  # type: ignore[arg-type]
    np.testing.assert_array_equal(B[:2], 0.0)
    np.testing.assert_allclose(B[2:], expected, rtol=1e-14)


@pytest.mark.parametrize("base", list(BY_HAND))
def test_no_l_is_the_moment_arm_set_to_one(base: str) -> None:
    # second route: l only enters the motor terms, so "-no-l" is Table 4 with l = 1
    unit_arm = dataclasses.replace(P, l=1.0)
    np.testing.assert_allclose(P.input_matrix(f"{base}-no-l"), unit_arm.input_matrix(base), rtol=1e-14)  # type: ignore[arg-type]


def test_default_is_unchanged_printed_zoh() -> None:
    # the default before the variants existed: printed B, ZOH at 0.5 s (DiscreteSystem.from_continuous)
    A, B, C = pc.models.helicopter_continuous()
    ref = pc.DiscreteSystem.from_continuous(A, B, C, dt=0.5)
    for heli in (pc.models.helicopter(), pc.models.helicopter(variant="printed", discretization="zoh")):
        np.testing.assert_array_equal(heli.A, ref.A)
        np.testing.assert_array_equal(heli.B, ref.B)
        assert heli.dt == 0.5


@pytest.mark.parametrize("variant", ["printed", "equations-no-l", "physical", "diagonal-no-l"])
def test_zoh_against_scipy_and_expm(variant: str) -> None:
    # two independent routes: scipy.signal.cont2discrete(method="zoh") and A_d = expm(A T)
    A, B, C = pc.models.helicopter_continuous(variant=variant)  # type: ignore[arg-type]
    Ad, Bd, *_ = cont2discrete((A, B, C, np.zeros((2, 2))), T, method="zoh")
    heli = pc.models.helicopter(variant=variant, discretization="zoh")  # type: ignore[arg-type]
    np.testing.assert_allclose(heli.A, Ad, rtol=1e-12, atol=1e-14)
    np.testing.assert_allclose(heli.B, Bd, rtol=1e-10, atol=1e-14)
    np.testing.assert_allclose(heli.A, sla.expm(A * T), rtol=1e-12, atol=1e-14)


@pytest.mark.parametrize("variant", ["printed", "equations-no-l", "kyp-pitch"])
def test_euler_by_hand_and_against_scipy(variant: str) -> None:
    heli = pc.models.helicopter(variant=variant, discretization="euler")  # type: ignore[arg-type]
    m, g, h, cp, cy = 1.326, 9.81, 0.0139, 0.01, 0.0071428
    # forward Euler written out: x(k+1) = x + T (A x + B u)
    A_hand = np.array([
        [1.0, 0.0, T, 0.0],
        [0.0, 1.0, 0.0, T],
        [-T * m * g * h / JP, 0.0, 1.0 - T * cp / JP, 0.0],
        [0.0, 0.0, 0.0, 1.0 - T * cy / JY],
    ])
    np.testing.assert_allclose(heli.A, A_hand, rtol=1e-14)
    np.testing.assert_allclose(heli.B[2:], T * P.input_matrix(variant), rtol=1e-14)  # type: ignore[arg-type]
    np.testing.assert_array_equal(heli.B[:2], 0.0)
    A, B, C = pc.models.helicopter_continuous(variant=variant)  # type: ignore[arg-type]
    Ad, Bd, *_ = cont2discrete((A, B, C, np.zeros((2, 2))), T, method="euler")  # scipy's forward Euler
    np.testing.assert_allclose(heli.A, Ad, rtol=1e-14)
    np.testing.assert_allclose(heli.B, Bd, rtol=1e-14)


def test_raw_is_the_printed_continuous_matrices() -> None:
    # appendix A's matrices with Table 4's numbers, used unchanged as x(k+1) = A x(k) + B u(k)
    heli = pc.models.helicopter(variant="printed", discretization="raw")
    A = np.array([
        [0.0, 0.0, 1.0, 0.0],
        [0.0, 0.0, 0.0, 1.0],
        [-1.326 * 9.81 * 0.0139 / JP, 0.0, -0.01 / JP, 0.0],
        [0.0, 0.0, 0.0, -0.0071428 / JY],
    ])
    np.testing.assert_allclose(heli.A, A, rtol=1e-14)
    np.testing.assert_allclose(heli.B[2:], [[L * KPP / JP, KPY / JP], [L * KYY / JY, KPY / JY]], rtol=1e-14)
    np.testing.assert_array_equal(heli.C, np.hstack([np.eye(2), np.zeros((2, 2))]))
    assert heli.dt == 0.5
    # and its dt is only the time axis: a different dt leaves A and B alone
    np.testing.assert_array_equal(pc.models.helicopter(discretization="raw", dt=0.1).A, heli.A)


def test_discretizations_differ_and_agree_as_dt_shrinks() -> None:
    # ZOH and Euler agree to first order in dt (A_d = I + A dt + O(dt^2)); raw does not depend on dt
    zoh, eul = (pc.models.helicopter(variant="physical", discretization=d, dt=1e-4) for d in ("zoh", "euler"))  # type: ignore[arg-type]
    np.testing.assert_allclose(zoh.A, eul.A, atol=1e-7)
    np.testing.assert_allclose(zoh.B / 1e-4, eul.B / 1e-4, atol=1e-4)


def test_bad_discretization_and_variant_name_the_argument() -> None:
    with pytest.raises(ValueError, match=r"discretization must be one of \('zoh', 'euler', 'raw'\), got 'ZOH'"):
        pc.models.helicopter(discretization="ZOH")  # type: ignore[arg-type]
    with pytest.raises(ValueError, match="did you mean 'equations-no-l'"):
        pc.models.helicopter(variant="equations-nol")  # type: ignore[arg-type]
    with pytest.raises(pc.errors.ShapeError, match="dt must be a positive"):
        pc.models.helicopter(discretization="raw", dt=-1.0)
