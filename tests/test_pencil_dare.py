"""``design.riccati.pencil_dare`` is ``scipy.linalg.solve_discrete_are`` without its call overhead.

The reference is scipy itself on the same data: the same algorithm (the balanced, deflated
extended pencil and the ordered QZ) through the same LAPACK routines, so the solutions agree
to the last bit or, where a LAPACK build orders its work differently, to round-off; and the
problems scipy refuses (no finite solution, eigenvalues on the circle, non-symmetric
weights) are refused with the same kind of error.
"""

from __future__ import annotations

import numpy as np
import pytest
import scipy.linalg as sla

import previewctl as pc
from previewctl.design.augmentation import build_problem
from previewctl.design.riccati import pencil_dare


def _both(A, B, Q, R, S):  # type: ignore[no-untyped-def]
    out = []
    for solve in (lambda: sla.solve_discrete_are(A, B, Q, R, s=S), lambda: pencil_dare(A, B, Q, R, S)):
        try:
            out.append(solve())
        except (ValueError, np.linalg.LinAlgError) as exc:
            out.append(type(exc))
    return out


def _problems(seed: int):  # type: ignore[no-untyped-def]
    rng = np.random.default_rng(seed)
    for k in range(40):
        n, m = int(rng.integers(1, 8)), int(rng.integers(1, 4))
        A = rng.standard_normal((n, n)) * rng.uniform(0.3, 1.6) / np.sqrt(n)
        B = rng.standard_normal((n, m)) * 10.0 ** rng.uniform(-3, 3)
        C = rng.standard_normal((n, n))
        R = np.eye(m) * 10.0 ** rng.uniform(-3, 3)
        if k % 4 == 1 and m > 1:
            R[-1, -1] = -1e3  # a game equation (indefinite R), as the H-infinity core's
        S = 0.1 * rng.standard_normal((n, m)) if k % 3 == 0 else np.zeros((n, m))
        yield A, B, C.T @ C, R, S


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_same_solutions_as_scipy(seed: int) -> None:
    solved = 0
    for A, B, Q, R, S in _problems(seed):
        ref, got = _both(A, B, Q, R, S)
        if isinstance(ref, type):
            assert got is ref
            continue
        solved += 1
        np.testing.assert_allclose(got, ref, rtol=0, atol=1e-13 * np.abs(ref).max())
    assert solved >= 30


def test_the_servo_cores_lq_and_game() -> None:
    prob = build_problem(pc.models.servomechanism(), Q=20, R=1, horizon=5, form="integral")
    Phi, G, Psi, Cz, Dz = prob.Phi, prob.G, prob.Psi, prob.Cz, prob.Dz
    ref, got = _both(Phi, G, Cz.T @ Cz, Dz.T @ Dz, Cz.T @ Dz)
    np.testing.assert_array_equal(got, ref)
    Bg = np.hstack([G, Psi])
    Rg = np.block([[Dz.T @ Dz, np.zeros((1, 1))], [np.zeros((1, 1)), -(27.36**2) * np.eye(1)]])
    ref, got = _both(Phi, Bg, Cz.T @ Cz, Rg, np.zeros((5, 2)))
    np.testing.assert_allclose(got, ref, rtol=0, atol=1e-13 * np.abs(ref).max())


def test_refusals_are_scipys() -> None:
    # an uncontrollable mode on the circle: no stabilizing solution
    A = np.diag([1.0, 0.5])
    B = np.array([[0.0], [1.0]])
    ref, got = _both(A, B, np.eye(2), np.eye(1), np.zeros((2, 1)))
    assert isinstance(ref, type) and got is ref
    # a non-symmetric weight
    with pytest.raises(ValueError, match="symmetric"):
        pencil_dare(np.eye(2) * 0.5, np.ones((2, 1)), np.array([[1.0, 0.5], [0.0, 1.0]]), np.eye(1), np.zeros((2, 1)))
    with pytest.raises(ValueError, match="finite"):
        pencil_dare(np.eye(2) * np.nan, np.ones((2, 1)), np.eye(2), np.eye(1), np.zeros((2, 1)))
