"""pc.models.servo_variants and zero_order_hold: many variants at once, equal to the one-by-one
constructor (servomechanism, DiscreteSystem.from_continuous: an independent route, one scipy expm
per variant) to 1e-12."""

from __future__ import annotations

import numpy as np
import pytest

import previewctl as pc
from previewctl.errors import ShapeError
from previewctl.models import servo_variants, zero_order_hold


def test_servo_variants_equal_the_one_by_one_constructor() -> None:
    rng = np.random.default_rng(0)
    size = 40
    kw = {"stiffness": rng.uniform(0.5, 3.0, size), "inertia_motor": rng.uniform(0.5, 2.0, size),
          "inertia_load": rng.lognormal(0.0, 0.3, size), "input_gain": rng.uniform(-1.5, -0.5, size),
          "dt": 0.2 * rng.uniform(0.8, 1.2, size)}
    many = servo_variants(**kw)
    assert many.size == size and many.A.shape == (size, 4, 4) and many.B.shape == (size, 4, 1)
    for i in range(size):
        one = pc.models.servomechanism(**{k: float(v[i]) for k, v in kw.items()})
        for key in ("A", "B", "C", "D"):
            np.testing.assert_allclose(getattr(many, key)[i], getattr(one, key), rtol=0, atol=1e-12)
        sysm = many.system(i)
        assert sysm.dt == one.dt and sysm.state_names == one.state_names and dict(sysm.units) == dict(one.units)


def test_shared_values_broadcast_and_one_variant() -> None:
    many = servo_variants(stiffness=[1.0, 1.25])
    np.testing.assert_allclose(many.A[1], pc.models.servomechanism().A, rtol=0, atol=1e-12)
    assert servo_variants().size == 1


def test_zero_order_hold_of_a_lightly_damped_mimo_batch_with_e() -> None:
    # against from_continuous, member by member: a lightly damped mode, an unstable one, two inputs, E
    rng = np.random.default_rng(1)
    A = np.stack([[[0.0, 1.0, 0.0], [-4.0, -0.02 * s, 0.5], [0.0, 0.0, 0.3 * s]] for s in (1.0, 2.0, 3.0)])
    B = rng.normal(size=(3, 3, 2))
    E = rng.normal(size=(3, 3, 1))
    dt = np.array([0.05, 0.1, 0.2])
    Ad, Bd, Ed = zero_order_hold(A, B, E, dt=dt)
    for i in range(3):
        one = pc.DiscreteSystem.from_continuous(A[i], B[i], np.eye(3), E=E[i], dt=float(dt[i]))
        np.testing.assert_allclose(Ad[i], one.A, rtol=0, atol=1e-12)
        np.testing.assert_allclose(Bd[i], one.B, rtol=0, atol=1e-12)
        np.testing.assert_allclose(Ed[i], one.E, rtol=0, atol=1e-12)


def test_bad_input_names_the_argument() -> None:
    with pytest.raises(ShapeError, match="one length"):
        servo_variants(stiffness=[1.0, 2.0], inertia_load=[1.0, 2.0, 3.0])
    with pytest.raises(ShapeError, match="dt must be positive"):
        servo_variants(dt=[0.2, -0.1])
    with pytest.raises(ShapeError, match="stiffness has non-finite"):
        servo_variants(stiffness=[1.0, np.nan])
    with pytest.raises(ShapeError, match="member 1 overflows"):
        zero_order_hold(np.stack([np.eye(1), 1e4 * np.eye(1)]), np.ones((2, 1, 1)), dt=1.0)


@pytest.mark.parametrize("variant", ["printed", "physical-no-l"])
def test_helicopter_variants_equal_the_one_by_one_constructor(variant: str) -> None:
    import dataclasses

    rng = np.random.default_rng(2)
    kw = {"J_p": rng.uniform(0.04, 0.06, 8), "c_y": rng.uniform(0.005, 0.01, 8), "k_py": 0.005}
    dt = rng.uniform(0.4, 0.6, 8)
    many = pc.models.helicopter_variants(variant=variant, dt=dt, **kw)
    for i in range(8):
        params = dataclasses.replace(pc.models.HELICOPTER_PARAMETERS, J_p=kw["J_p"][i], c_y=kw["c_y"][i], k_py=0.005)
        one = pc.models.helicopter(variant=variant, dt=float(dt[i]), params=params)
        for key in ("A", "B", "C", "D"):
            np.testing.assert_allclose(getattr(many, key)[i], getattr(one, key), rtol=0, atol=1e-12)
        assert many.system(i).output_names == one.output_names
    with pytest.raises(ShapeError, match="'J_x' is not a helicopter parameter"):
        pc.models.helicopter_variants(J_x=[1.0])
