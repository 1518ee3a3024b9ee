"""Layer 3: residuals, existence conditions and the H-infinity bound itself.

The bound of eq (7) is checked on the closed loop directly: the peak over a
frequency grid of the largest singular value of the transfer w -> z of the
augmented closed loop ``(F + G K, Lbar, H + D K)``. A grid gives a lower bound
of the norm, so it must stay below gamma; and since no stabilizing controller
beats the optimal level, at gamma = 1.001 gamma_min it must lie within
[gamma_min, gamma) -- which checks minimal_gamma independently of the
existence test it bisects on.
"""

from __future__ import annotations

import itertools
from functools import partial

import numpy as np
import pytest
from _helpers import full_gain, random_system
from hypothesis import HealthCheck, assume, event, given, settings
from hypothesis import strategies as st

import previewctl as pc
from previewctl.design import preview
from previewctl.design.augmentation import build_problem
from previewctl.design.riccati import riccati_residual
from previewctl.design.solution import Infeasible
from previewctl.design.structured import structured_hinf


def closed_loop_peak_gain(sys: pc.DiscreteSystem, ctrl: pc.PreviewController, **kw: object) -> float:
    prob = build_problem(sys, **kw)  # type: ignore[arg-type]
    aug = prob.augmented()
    K = full_gain(ctrl)
    Acl, Ccl = aug.F + aug.G @ K, aug.H + aug.D @ K
    N = Acl.shape[0]
    # dense near theta = 0, where servo peaks sit, and uniform elsewhere
    thetas = np.unique(np.concatenate([np.geomspace(1e-5, np.pi, 1500), np.linspace(0, np.pi, 1500)]))
    peak = 0.0
    for th in thetas:
        T = Ccl @ np.linalg.solve(np.exp(1j * th) * np.eye(N) - Acl, aug.Lbar) + aug.Dw
        peak = max(peak, float(np.linalg.svd(T, compute_uv=False)[0]))
    return peak


@pytest.mark.parametrize("form", ["integral", "plain"])
@pytest.mark.parametrize("h", [0, 1, 7, 20])
def test_closed_loop_norm_is_below_gamma_and_above_minimal(servo: pc.DiscreteSystem, form: str, h: int) -> None:
    kw = {"Q": 20.0, "R": 1.0, "horizon": h, "form": form}
    g_min = pc.minimal_gamma(servo, rtol=1e-8, **kw)
    for factor in (1.001, 1.5):
        ctrl = pc.design_preview(servo, gamma=factor * g_min, **kw)
        peak = closed_loop_peak_gain(servo, ctrl, **kw)
        assert peak < factor * g_min
        if factor == 1.001:
            # the grid may miss the very top of the peak: allow 1e-6 below gamma_min
            assert peak > g_min * (1 - 1e-6)


def test_closed_loop_norm_mimo() -> None:
    sys = random_system(11, 4, 2, 2, radius=1.05)
    kw = {"Q": np.diag([3.0, 1.0]), "R": np.diag([1.0, 0.5]), "horizon": 5, "form": "integral"}
    g_min = pc.minimal_gamma(sys, rtol=1e-8, **kw)
    ctrl = pc.design_preview(sys, gamma=1.001 * g_min, **kw)
    peak = closed_loop_peak_gain(sys, ctrl, **kw)
    assert g_min * (1 - 1e-4) < peak < 1.001 * g_min


def test_longer_preview_never_needs_a_larger_gamma(servo: pc.DiscreteSystem) -> None:
    # more information cannot hurt the controller: gamma_min(h) is non-increasing
    gs = [pc.minimal_gamma(servo, Q=20, R=1, horizon=h, rtol=1e-8) for h in range(0, 12)]
    assert all(b <= a * (1 + 1e-7) for a, b in itertools.pairwise(gs))
    assert gs[-1] < 0.5 * gs[0]


@pytest.mark.parametrize("gamma", [None, 27.36, 9.0])
def test_augmented_riccati_residual_and_conditions(servo: pc.DiscreteSystem, gamma: float | None) -> None:
    # residual of eq (8) (or the LQ equation) at the augmented solution, W > 0, P >= 0, stable
    kw = {"Q": 20.0, "R": 1.0, "horizon": 7, "form": "integral"}
    ctrl = pc.design_preview(servo, gamma=gamma, method="augmented", **kw)
    aug = build_problem(servo, **kw).augmented()
    P = ctrl.P_full
    assert P is not None
    if gamma is None:
        Bb, Rg, S = aug.G, aug.D.T @ aug.D, aug.H.T @ aug.D
    else:
        q = aug.Lbar.shape[1]
        Bb = np.hstack([aug.G, aug.Lbar])
        Rg = np.zeros((2, 2))
        Rg[:1, :1] = aug.D.T @ aug.D
        Rg[1:, 1:] = -(gamma**2) * np.eye(q)
        S = np.hstack([aug.H.T @ aug.D, np.zeros((P.shape[0], q))])
        assert np.linalg.eigvalsh(ctrl.W).min() > 0
    _, rel = riccati_residual(aug.F, Bb, aug.H.T @ aug.H, Rg, S, P)
    assert rel < 1e-12
    assert np.linalg.eigvalsh(P).min() > -1e-9 * np.abs(P).max()
    assert max(abs(np.linalg.eigvals(aug.F + aug.G @ full_gain(ctrl)))) < 1


def test_structured_core_residual(servo: pc.DiscreteSystem) -> None:
    # the structured LQ core block solves the plant-sized DARE
    prob = build_problem(servo, Q=20.0, R=1.0, horizon=7, form="integral")
    ctrl = pc.design_preview(servo, Q=20, R=1, horizon=7)
    _, rel = riccati_residual(prob.Phi, prob.G, prob.Cz.T @ prob.Cz, prob.Dz.T @ prob.Dz, prob.Cz.T @ prob.Dz, ctrl.P)
    assert rel < 1e-13
    assert ctrl.riccati_residual < 1e-13


def test_eq9_gain_is_the_saddle_point_gain(servo: pc.DiscreteSystem) -> None:
    # eq (9) (u-first, P~ = P + P Lbar W^-1 Lbar' P) and the u-rows of -V^-1 [G Lbar]' P F of
    # eq (8) are the same stationary point: two formulas, one gain
    kw = {"Q": 20.0, "R": 1.0, "horizon": 7, "form": "integral"}
    g = 27.36
    ctrl = pc.design_preview(servo, gamma=g, method="augmented", **kw)
    aug = build_problem(servo, **kw).augmented()
    P = ctrl.P_full
    Bb = np.hstack([aug.G, aug.Lbar])
    V = np.diag([0.0, -(g**2)]) + Bb.T @ P @ Bb
    V[:1, :1] += aug.D.T @ aug.D
    Y = Bb.T @ P @ aug.F + np.vstack([aug.D.T @ aug.H, np.zeros((1, P.shape[0]))])
    K_saddle = -np.linalg.solve(V, Y)[:1]
    np.testing.assert_allclose(full_gain(ctrl), K_saddle, rtol=1e-9, atol=1e-12)


# -- the converged level recursion against the full one, on random plants and gammas ----------------


@st.composite
def long_problems(draw: st.DrawFn) -> tuple[pc.DiscreteSystem, dict]:
    seed = draw(st.integers(0, 10_000))
    n = draw(st.integers(1, 4))
    m = draw(st.integers(1, 2))
    p = draw(st.integers(1, m))
    form = draw(st.sampled_from(["plain", "integral"]))
    h = draw(st.integers(40, 400))
    radius = draw(st.floats(0.3, 1.2))
    sys = random_system(seed, n, m, p, radius=radius)
    return sys, {"Q": draw(st.floats(0.1, 10.0)), "R": draw(st.floats(0.05, 5.0)), "horizon": h, "form": form}


# derandomized: the same examples on every run
@settings(max_examples=40, deadline=None, derandomize=True, suppress_health_check=[HealthCheck.too_slow])
@given(long_problems(), st.floats(0.9, 3.0))
def test_property_converged_recursion_equals_full(problem: tuple, factor: float) -> None:
    # second route: the same recursion over every level (converge=False). Same feasibility answer at
    # every gamma, including infeasible ones (factor < 1); where feasible the same gains, P blocks and
    # W to 1e-10 (the test's bound is 1e-12 on every replaced level)
    sys, kw = problem
    assume(pc.check_assumptions(sys, **kw).ok)
    try:
        lq = pc.design_preview(sys, **kw)
    except pc.DesignError:
        assume(False)
        raise
    assume(np.abs(lq.K_core).max() < 1e4)
    prob = build_problem(sys, **kw)
    g = factor * pc.minimal_gamma(sys, **kw)
    outcomes = []
    for conv in (True, False):
        try:
            outcomes.append(structured_hinf(prob, g, converge=conv))
        except Infeasible as exc:
            outcomes.append(exc.condition)
    short, full = outcomes
    event("shortcut taken" if not isinstance(short, str) and short.levels is not None else "all levels")
    if isinstance(full, str):
        assert short == full
        return
    assert not isinstance(short, str)
    for name in ("K", "P_core", "P_cross", "W"):
        a, b = getattr(short, name), getattr(full, name)
        assert np.abs(a - b).max() <= 1e-10 * max(np.abs(b).max(), 1e-300), name


@settings(max_examples=10, deadline=None, derandomize=True, suppress_health_check=[HealthCheck.too_slow])
@given(long_problems())
def test_property_minimal_gamma_unchanged(problem: tuple) -> None:
    # the bisection sees the same feasibility answers with and without the shortcut
    sys, kw = problem
    assume(pc.check_assumptions(sys, **kw).ok)
    try:
        g_short = pc.minimal_gamma(sys, rtol=1e-6, **kw)
    except pc.DesignError:
        assume(False)
        raise
    orig = preview.structured_hinf
    preview.structured_hinf = partial(structured_hinf, converge=False)  # type: ignore[assignment]
    try:
        g_full = pc.minimal_gamma(sys, rtol=1e-6, **kw)
    finally:
        preview.structured_hinf = orig
    assert g_short == g_full
