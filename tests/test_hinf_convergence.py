"""Layer 2: the H-infinity level recursion that stops at convergence.

Reference routes: the same recursion run over every level (``converge=False``,
the route the library used before) and the augmented Riccati solve. The
converged route replaces the levels from ``c`` on by the LQ limit; the test of
:mod:`previewctl.design.convergence` bounds their distance to it by
``LEVEL_RTOL ||X_inf||`` (1e-12), so gains, blocks of P and W must agree with
the full recursion to 1e-10 (the bound times the conditioning of the gain
formulas, with room) -- in practice they agree to ~1e-14.
"""

from __future__ import annotations

import functools

import numpy as np
import pytest
from _helpers import full_gain, random_system, rel_diff

import previewctl as pc
from previewctl.design import preview, structured
from previewctl.design.augmentation import build_problem
from previewctl.design.convergence import LEVEL_RTOL, powers_applied, stein_sum
from previewctl.design.solution import Infeasible
from previewctl.design.structured import _Levels, core_game, structured_hinf

TOL_FULL = 1e-10


def both(prob: object, gamma: float) -> tuple:
    short = structured_hinf(prob, gamma)  # type: ignore[arg-type]
    full = structured_hinf(prob, gamma, converge=False)  # type: ignore[arg-type]
    return short, full


def assert_same(short: object, full: object, tol: float = TOL_FULL) -> None:
    assert rel_diff(short.K, full.K) < tol  # type: ignore[attr-defined]
    assert rel_diff(short.P_core, full.P_core) < tol  # type: ignore[attr-defined]
    assert rel_diff(short.P_cross, full.P_cross) < tol  # type: ignore[attr-defined]
    assert rel_diff(short.W, full.W) < tol  # type: ignore[attr-defined]


@pytest.mark.parametrize("form", ["integral", "plain"])
@pytest.mark.parametrize("h", [250, 600, 2000])
@pytest.mark.parametrize("factor", [1.001, 1.1, None])
def test_converged_route_equals_full_recursion(servo: pc.DiscreteSystem, form: str, h: int, factor: float | None) -> None:
    kw = {"Q": 20.0, "R": 1.0, "horizon": h, "form": form}
    gamma = 27.36 if factor is None else factor * pc.minimal_gamma(servo, **kw)
    prob = build_problem(servo, **kw)
    short, full = both(prob, gamma)
    # the shortcut was taken (the servo's levels converge in 130-190 levels), and the full one ran all
    assert short.levels is not None and short.levels < prob.L
    assert full.levels is None
    assert_same(short, full)


@pytest.mark.parametrize("form", ["integral", "plain"])
def test_converged_route_equals_augmented(servo: pc.DiscreteSystem, form: str) -> None:
    # moderate horizon so that the augmented solve (order ~ 205) stays fast; the API's contract is 1e-8
    kw = {"Q": 20.0, "R": 1.0, "horizon": 200, "form": form}
    gamma = 1.05 * pc.minimal_gamma(servo, **kw)
    s = pc.design_preview(servo, gamma=gamma, **kw)
    a = pc.design_preview(servo, gamma=gamma, method="augmented", **kw)
    assert structured_hinf(build_problem(servo, **kw), gamma).levels is not None
    assert rel_diff(full_gain(s), full_gain(a)) < 1e-8
    assert rel_diff(s.P, a.P) < 1e-8
    assert rel_diff(s.P_cross, a.P_cross) < 1e-8
    assert rel_diff(s.W, a.W) < 1e-8


def test_short_horizons_run_every_level(servo: pc.DiscreteSystem) -> None:
    # below ~2x the convergence level the recursion never stops early: bit-for-bit the full route
    prob = build_problem(servo, Q=20.0, R=1.0, horizon=100, form="integral")
    short, full = both(prob, 27.36)
    assert short.levels is None
    assert np.array_equal(short.K, full.K) and np.array_equal(short.W, full.W)


@pytest.mark.parametrize("gamma", [27.36, 8.2])
def test_level_bound_holds_on_every_later_level(servo: pc.DiscreteSystem, gamma: float) -> None:
    # the bound of the convergence test, checked on the levels of the full recursion (second route):
    # ||X_i - X_inf||_2 <= beta_c for every i >= c, and the identity X_{j-1} - X_j = T_j W_j^-1 T_j'
    prob = build_problem(servo, Q=20.0, R=1.0, horizon=800, form="integral")
    X0 = core_game(prob, gamma).X
    short = _Levels(prob, X0, gamma**2, converge=True)
    lim, c, beta = short.limit, short.stop, short.beta
    assert lim is not None and c < prob.L and beta <= LEVEL_RTOL * lim.x_norm
    Phi, G, Cz, Dz = prob.Phi, prob.G, prob.Cz, prob.Dz
    X = short.X
    worst = 0.0
    for _ in range(c, prob.L):
        worst = max(worst, float(np.linalg.norm(X - lim.X, 2)))
        Rb = Dz.T @ Dz + G.T @ X @ G
        Yx = G.T @ X @ Phi + Dz.T @ Cz
        X = Phi.T @ X @ Phi + Cz.T @ Cz - Yx.T @ np.linalg.solve(Rb, Yx)
        X = 0.5 * (X + X.T)
    # rounding of the levels themselves (~1e-15 ||X||) on top of the exact-arithmetic bound
    assert worst <= beta + 1e-14 * lim.x_norm
    # the Schur-complement identity behind Delta_c >= 0, on the first levels of a run
    for j in (2, 5, 20):
        a = _Levels(build_problem(servo, Q=20.0, R=1.0, horizon=j, form="integral"), X0, gamma**2, converge=False)
        # level j: X_prev = X_{j-1}, X = X_j, T = T_j and W_j = -D
        lhs = a.X_prev - a.X
        rhs = a.T @ np.linalg.solve(-a.D, a.T.T)
        assert rel_diff(rhs, lhs) < 1e-9


@pytest.mark.parametrize("form", ["integral", "plain"])
def test_minimal_gamma_and_infeasibility_unchanged(
    servo: pc.DiscreteSystem, form: str, monkeypatch: pytest.MonkeyPatch
) -> None:
    # the existence checks decide as the full recursion does: the same bisection, bit for bit
    kw = {"Q": 20.0, "R": 1.0, "horizon": 400, "form": form}
    g_short = pc.minimal_gamma(servo, rtol=1e-6, **kw)  # 21 bisection steps (1e-9: 31), the same test
    with monkeypatch.context() as mp:
        mp.setattr(preview, "structured_hinf", functools.partial(structured_hinf, converge=False))
        g_full = pc.minimal_gamma(servo, rtol=1e-6, **kw)
    assert g_short == g_full
    prob = build_problem(servo, **kw)
    with pytest.raises(Infeasible):
        structured_hinf(prob, g_short * (1 - 1e-6))
    if form == "integral":
        # the public refusal below the minimum: its core Riccati failure is confirmed on the dense
        # augmented solve (order 406 here, 8-9 s of CPU), once; the plain form's decision is the
        # structured_hinf refusal above, and the way from it to InfeasibleGammaError is the same code
        with pytest.raises(pc.InfeasibleGammaError, match="infeasible"):
            pc.design_preview(servo, gamma=0.99 * g_short, **kw)
    assert structured_hinf(prob, g_short).W is not None


def test_infeasible_gamma_raises_at_long_horizon(servo: pc.DiscreteSystem) -> None:
    # h = 1e4: an infeasible gamma must raise, never return gains
    kw = {"Q": 20.0, "R": 1.0, "horizon": 10_000, "form": "integral"}
    with pytest.raises(pc.InfeasibleGammaError):
        pc.design_preview(servo, gamma=5.0, **kw)
    ctrl = pc.design_preview(servo, gamma=27.36, **kw)
    # the gains far down the horizon decay like the LQ closed loop (radius 0.906): ~ 0 at 1e4
    assert np.abs(ctrl.Kd[-1]).max() <= 1e-12 * np.abs(ctrl.Kd).max()


def test_mimo_converged_route() -> None:
    sys = random_system(11, 4, 2, 2, radius=1.05)
    kw = {"Q": np.diag([3.0, 1.0]), "R": np.diag([1.0, 0.5]), "horizon": 300, "form": "integral"}
    g = pc.minimal_gamma(sys, **kw)
    prob = build_problem(sys, **kw)
    for factor in (1.001, 2.0):
        short, full = both(prob, factor * g)
        assert short.levels is not None
        assert_same(short, full)


def test_stein_sum_and_powers_against_plain_loops() -> None:
    # closed forms checked against the plain sums they replace
    rng = np.random.default_rng(3)
    A = rng.standard_normal((4, 4))
    A *= 0.9 / max(abs(np.linalg.eigvals(A)))
    M = rng.standard_normal((4, 4))
    M = M @ M.T
    for n in (0, 1, 2, 7, 64, 100):
        S, An = stein_sum(A, M, n)
        ref = sum((np.linalg.matrix_power(A, i) @ M @ np.linalg.matrix_power(A, i).T for i in range(n)), np.zeros((4, 4)))
        np.testing.assert_allclose(S, ref, rtol=1e-12, atol=1e-12 * max(1.0, np.abs(ref).max()))
        np.testing.assert_allclose(An, np.linalg.matrix_power(A, n), rtol=1e-12, atol=1e-14)
    N = rng.standard_normal((4, 2))
    for count in (1, 2, 5, 17, 50):
        out = np.empty((count, 4, 2))
        powers_applied(A.T, N, count, out)
        ref = np.stack([np.linalg.matrix_power(A.T, k) @ N for k in range(count)])
        np.testing.assert_allclose(out, ref, rtol=1e-12, atol=1e-14)


@pytest.mark.parametrize(
    "patch",
    [
        ("w_tail_bound", lambda *a, **k: None),  # the W bound cannot be formed
        ("w_tail_bound", lambda *a, **k: 1e30),  # W too close to the threshold to decide
        ("certified_stable", lambda *a, **k: False),  # the closed loop cannot be certified
    ],
)
def test_undecided_checks_run_every_level(servo: pc.DiscreteSystem, monkeypatch: pytest.MonkeyPatch, patch: tuple) -> None:
    # when the shortened route cannot decide an existence condition, the full recursion decides:
    # the result is then the full route's, bit for bit (second route: converge=False)
    prob = build_problem(servo, Q=20.0, R=1.0, horizon=600, form="integral")
    full = structured_hinf(prob, 27.36, converge=False)
    monkeypatch.setattr(structured, patch[0], patch[1])
    short = structured_hinf(prob, 27.36)
    assert short.levels is None
    assert np.array_equal(short.K, full.K) and np.array_equal(short.W, full.W)
    # and an infeasible gamma still raises through the fallback
    with pytest.raises(Infeasible):
        structured_hinf(prob, 5.0)


def test_just_below_minimal_gamma_both_routes_raise_the_same_condition(servo: pc.DiscreteSystem) -> None:
    # 1e-4 below gamma_min both routes raise, naming the same condition (at long horizons the
    # servo's gamma_min is set by the core game equation: W grows with the horizon)
    kw = {"Q": 20.0, "R": 1.0, "horizon": 600, "form": "integral"}
    g = pc.minimal_gamma(servo, rtol=1e-10, **kw)
    prob = build_problem(servo, **kw)
    conditions = []
    for conv in (True, False):
        with pytest.raises(Infeasible) as exc:
            structured_hinf(prob, g * (1 - 1e-4), converge=conv)
        conditions.append(exc.value.condition)
    assert conditions[0] == conditions[1]
