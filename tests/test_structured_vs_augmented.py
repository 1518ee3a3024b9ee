"""Layer 2/3: the structured route against the full augmented Riccati solve.

The augmented solve (one scipy DARE of order n + L q, then eq (9)) is the
independent route; the structured route must give the same gains, the same
blocks of P and the same W to 1e-8 relative (the API's contract), for LQ and
H-infinity, both forms, SISO and MIMO, h in {0, 1, 7, 100}.
"""

from __future__ import annotations

import numpy as np
import pytest
from _helpers import full_gain, random_system, rel_diff
from hypothesis import HealthCheck, assume, given, settings
from hypothesis import strategies as st

import previewctl as pc

TOL = 1e-8


def compare(
    sys: pc.DiscreteSystem, tol_p: float = TOL, **kw: object
) -> tuple[pc.PreviewController, pc.PreviewController]:
    """Gains to TOL (the API contract); the blocks of P and W to ``tol_p``."""
    s = pc.design_preview(sys, method="structured", **kw)  # type: ignore[arg-type]
    a = pc.design_preview(sys, method="augmented", **kw)  # type: ignore[arg-type]
    assert rel_diff(full_gain(s), full_gain(a)) < TOL
    for name in ("Kx", "Kd"):
        assert rel_diff(getattr(s, name), getattr(a, name)) < TOL, name
    if s.Ki is not None:
        assert rel_diff(s.Ki, a.Ki) < TOL
    assert rel_diff(s.P, a.P) < tol_p
    if s.P_cross.size:
        assert rel_diff(s.P_cross, a.P_cross) < tol_p
    if s.W is not None:
        assert rel_diff(s.W, a.W) < tol_p
    np.testing.assert_allclose(np.sort_complex(s.closed_loop_poles), np.sort_complex(a.closed_loop_poles), atol=1e-8)
    return s, a


def mimo() -> pc.DiscreteSystem:
    # 2 inputs, 2 outputs, 4 states, one unstable mode (seeded)
    return random_system(11, 4, 2, 2, radius=1.05)


@pytest.mark.parametrize("form", ["plain", "integral"])
@pytest.mark.parametrize("h", [0, 1, 7, 100])
def test_servo_lq(servo: pc.DiscreteSystem, form: str, h: int) -> None:
    compare(servo, Q=20, R=1, horizon=h, form=form)


@pytest.mark.parametrize("form", ["plain", "integral"])
@pytest.mark.parametrize("h", [0, 1, 7, 100])
@pytest.mark.parametrize("factor", [1.001, 1.1, 3.0])
def test_servo_hinf(servo: pc.DiscreteSystem, form: str, h: int, factor: float) -> None:
    g = pc.minimal_gamma(servo, Q=20, R=1, horizon=h, form=form)
    compare(servo, Q=20, R=1, horizon=h, form=form, gamma=factor * g)


@pytest.mark.parametrize("form", ["plain", "integral"])
@pytest.mark.parametrize("h", [0, 1, 7, 50])  # 50: the dense augmented reference of order N0 + 51 q (100: 6x its CPU)
def test_mimo_lq_and_hinf(form: str, h: int) -> None:
    sys = mimo()
    kw = {"Q": np.diag([3.0, 1.0]), "R": np.diag([1.0, 0.5]), "horizon": h, "form": form}
    compare(sys, **kw)
    g = pc.minimal_gamma(sys, **kw)
    compare(sys, gamma=1.001 * g, **kw)
    compare(sys, gamma=2.0 * g, **kw)


@pytest.mark.parametrize("form", ["plain", "integral"])
@pytest.mark.parametrize("h", [0, 1, 7])
def test_disturbance_preview(form: str, h: int) -> None:
    sys = random_system(5, 3, 1, 1, l=1, radius=0.95)
    kw = {"Q": 2.0, "R": 0.5, "horizon": h, "form": form, "preview_disturbance": True}
    s, _ = compare(sys, **kw)
    assert s.Kdist is not None and s.Kdist.shape == (h + 1, 1, 1)
    g = pc.minimal_gamma(sys, **kw)
    compare(sys, gamma=1.01 * g, **kw)


def test_plain_with_feedthrough_and_state_weight() -> None:
    sys = random_system(8, 3, 2, 1).with_matrices(D=[[0.3, -0.2]])
    kw = {"Q": 2.0, "R": np.eye(2), "horizon": 5, "form": "plain", "Qx": 0.1}
    compare(sys, **kw)
    compare(sys, gamma=2 * pc.minimal_gamma(sys, **kw), **kw)


def test_integral_with_state_increment_weight(servo: pc.DiscreteSystem) -> None:
    kw = {"Q": 20.0, "R": 1.0, "horizon": 7, "Qx": np.diag([0.0, 0.0, 1.0, 1.0])}
    compare(servo, **kw)
    compare(servo, gamma=1.05 * pc.minimal_gamma(servo, **kw), **kw)


@st.composite
def problems(draw: st.DrawFn) -> tuple[pc.DiscreteSystem, dict]:
    seed = draw(st.integers(0, 10_000))
    n = draw(st.integers(1, 4))
    m = draw(st.integers(1, 2))
    p = draw(st.integers(1, m))
    form = draw(st.sampled_from(["plain", "integral"]))
    h = draw(st.integers(0, 12))
    radius = draw(st.floats(0.3, 1.4))
    sys = random_system(seed, n, m, p, radius=radius)
    q = draw(st.floats(0.1, 10.0))
    r = draw(st.floats(0.05, 5.0))
    return sys, {"Q": q, "R": r, "horizon": h, "form": form}


# derandomize: the same examples on every run, so CI cannot turn red by chance
@settings(max_examples=60, deadline=None, derandomize=True, suppress_health_check=[HealthCheck.too_slow])
@given(problems(), st.sampled_from([None, 1.001, 1.05, 2.0]))
def test_property_random_stabilizable_systems(problem: tuple, factor: float | None) -> None:
    sys, kw = problem
    assume(pc.check_assumptions(sys, **kw).ok)
    # keep away from numerically degenerate draws (nearly uncontrollable or huge gains)
    try:
        lq = pc.design_preview(sys, **kw)
    except pc.DesignError:
        assume(False)
        raise
    assume(np.abs(lq.K_core).max() < 1e4)
    if factor is None:
        compare(sys, **kw)
    else:
        g = pc.minimal_gamma(sys, **kw)
        # Where gamma_min is set by the stabilizing solution ceasing to exist, P is
        # ill-conditioned next to it (hypothesis found random plants where the game
        # equation's Stein operator has rcond ~ 1e-18 at 1.001 gamma_min): both routes then
        # carry ~1e-8 errors in P and W. The contract is on the gains, kept at 1e-8.
        s, _ = compare(sys, gamma=factor * g, tol_p=1e-6 if factor < 1.01 else TOL, **kw)
        assert s.spectral_radius < 1.0
        assert np.linalg.eigvalsh(s.W).min() > 0.0
