"""The H-infinity levels formed at once (issue 25): ``_Levels._closed_form`` against the loop.

``X_j = X_inf + A'^j (I + Delta_0 S_j)^{-1} Delta_0 A^j`` is the closed-form solution of the
Riccati difference equation that the level loop iterates. Reference routes: the same design with the
levels run one by one (the loop, ``CLOSED_FORM_MIN`` raised) and the full recursion over every level
(``converge=False``); the converged designs agree with the full recursion to 1e-10 by the bound of
:mod:`previewctl.design.convergence` (``tests/test_hinf_convergence.py``), and here with both.
Plants: the servo, a lightly damped oscillator, an unstable and a non-minimum-phase plant, a MIMO
plant with a previewed disturbance and a gain in ``B`` and ``C``.
"""

from __future__ import annotations

import numpy as np
import pytest
import scipy.linalg as sla
from _helpers import random_system, rel_diff

import previewctl as pc
from previewctl.design import structured
from previewctl.design.augmentation import build_problem


def oscillator(zeta: float = 0.02, gain: float = 1.0) -> pc.DiscreteSystem:
    w, dt = 2.0, 0.05
    Ac = np.array([[0.0, 1.0], [-w * w, -2 * zeta * w]])
    Bc = np.array([[0.0], [gain * w * w]])
    return pc.DiscreteSystem.from_continuous(Ac, Bc, np.array([[1.0, 0.0]]), dt=dt)


def nonminimum_phase() -> pc.DiscreteSystem:
    # (1 - s) / (s + 1)^2 sampled at 0.1 s: a right-half-plane zero
    Ac = np.array([[0.0, 1.0], [-1.0, -2.0]])
    return pc.DiscreteSystem.from_continuous(Ac, np.array([[0.0], [1.0]]), np.array([[1.0, -1.0]]), dt=0.1)


def mimo() -> pc.DiscreteSystem:
    s = random_system(3, 4, 2, 2, l=1, radius=0.95)
    return s.with_matrices(B=s.B @ np.diag([3.0, 0.2]), C=np.diag([10.0, 0.1]) @ s.C)


CASES = {
    "servo": (pc.models.servomechanism(), {"Q": 20.0, "R": 1.0}, 27.36),
    "oscillator": (oscillator(), {"Q": 10.0, "R": 1.0}, None),
    "unstable": (random_system(5, 3, 1, 1, radius=1.2), {"Q": 5.0, "R": 1.0}, None),
    "nonminimum_phase": (nonminimum_phase(), {"Q": 10.0, "R": 1.0}, None),
    "mimo": (mimo(), {"Q": 4.0, "R": 1.0, "preview_disturbance": True}, None),
}


def design(prob: object, gamma: float, closed: bool, monkeypatch: pytest.MonkeyPatch) -> tuple:
    seen: list[bool] = []
    real = structured._Levels._closed_form

    def spy(self: object, *args: object) -> bool:
        out = real(self, *args)  # type: ignore[arg-type]
        seen.append(out)
        return out

    with monkeypatch.context() as mp:
        mp.setattr(structured._Levels, "_closed_form", spy)
        mp.setattr(structured, "CLOSED_FORM_MIN", structured.CLOSED_FORM_MIN if closed else 10**9)
        sol = structured.structured_hinf(prob, gamma)  # type: ignore[arg-type]
    return sol, seen


@pytest.mark.parametrize("name", list(CASES))
@pytest.mark.parametrize("form", ["integral", "plain"])
def test_levels_at_once_equal_the_loop_and_the_full_recursion(name: str, form: str,
                                                              monkeypatch: pytest.MonkeyPatch) -> None:
    system, weights, gamma = CASES[name]
    kw = {**weights, "horizon": 800, "form": form}
    preview_d = kw.pop("preview_disturbance", False)
    if gamma is None:
        # 1.3 x the smallest level of a 50-sample preview: a longer preview never needs a larger one
        short = {**kw, "horizon": 50}
        gamma = 1.3 * pc.minimal_gamma(system, **short, preview_disturbance=preview_d)
    prob = build_problem(system, **kw, preview_disturbance=preview_d)
    at_once, seen = design(prob, gamma, True, monkeypatch)
    # the levels are formed at once when Delta_0 = X_0 - X_inf >= 0 (X_inf here by scipy's DARE, a
    # second route), by the loop otherwise
    X_inf = sla.solve_discrete_are(prob.Phi, prob.G, prob.Cz.T @ prob.Cz, prob.Dz.T @ prob.Dz, s=prob.Cz.T @ prob.Dz)
    delta = structured.core_game(prob, gamma).X - X_inf
    psd = bool(np.linalg.eigvalsh(0.5 * (delta + delta.T)).min() > -1e-9 * np.abs(X_inf).max())
    assert seen == [psd]
    if name == "servo" or (form == "plain" and name in ("oscillator", "nonminimum_phase")):
        assert psd  # where Delta_0 >= 0 (an integral form's, or an unstable plant's, often is not)
    loop, seen_loop = design(prob, gamma, False, monkeypatch)
    assert seen_loop == []
    full = structured.structured_hinf(prob, gamma, converge=False)
    assert at_once.levels is not None and at_once.levels < prob.L
    for ref in (loop, full):
        for a, b in ((at_once.K, ref.K), (at_once.P_core, ref.P_core), (at_once.P_cross, ref.P_cross),
                     (at_once.W, ref.W)):
            assert rel_diff(a, b) < 1e-10
    # the stop level: at most the loop's (the loop looks every fourth level and after a wait), give or
    # take the one level where the stop test's bound sits at its tolerance to within the two routes'
    # round-off (134 against 133 on the servo's integral form under numpy 2.5 / scipy 1.18)
    assert at_once.levels <= loop.levels + 1


def test_short_horizons_keep_the_loop(monkeypatch: pytest.MonkeyPatch) -> None:
    # below the convergence level the levels are not formed at once: the loop, bit for bit
    prob = build_problem(pc.models.servomechanism(), Q=20.0, R=1.0, horizon=100, form="integral")
    sol, seen = design(prob, 27.36, True, monkeypatch)
    assert seen == [False]
    full = structured.structured_hinf(prob, 27.36, converge=False)
    assert np.array_equal(sol.K, full.K) and np.array_equal(sol.W, full.W)


@pytest.mark.parametrize("name", ["servo", "mimo"])
def test_closed_loop_products_in_closed_form_equal_the_pass(name: str) -> None:
    # the products of the levels' closed loops that the gains and W need, V_i = A_{c,c-1}' ...
    # A_{c,i+1}' N_0^(i), T_c = V_0 and the downdate sum_j v_j' Rb_j^-1 v_j of W_c, from the closed
    # form's identities (A_{c,a} ... A_{c,a+n-1} = (I + S_n Delta_a)^-1 A^n and its Gramian) against
    # the pass over the same levels' closed loops, one product per level (_products); two routes on
    # the same level data, so round-off apart. Plants: the servo (one input, one previewed signal)
    # and the MIMO plant (two inputs, three previewed channels: a reference per output and d)
    system, weights, gamma = CASES[name]
    kw = {**weights, "horizon": 800, "form": "integral"}
    preview_d = kw.pop("preview_disturbance", False)
    if gamma is None:
        gamma = 1.3 * pc.minimal_gamma(system, **{**kw, "horizon": 50}, preview_disturbance=preview_d)
    prob = build_problem(system, **kw, preview_disturbance=preview_d)
    lv = structured._Levels(prob, structured.core_game(prob, gamma).X, gamma**2, True)
    assert lv._cf is not None and 1 < lv.stop < prob.L  # the closed form ran and stopped early
    c = lv.stop
    closed = (lv.V.copy(), lv.T.copy(), lv.D.copy())
    lv._cf, lv._done = None, -1  # the same levels, the products by the pass
    lv._finish(c)
    for a, b in zip(closed, (lv.V, lv.T, lv.D), strict=True):
        assert rel_diff(a, b) < 1e-12
