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
    # the stop level: at most the loop's (the loop looks every fourth level and after a wait)
    assert at_once.levels <= loop.levels


def test_short_horizons_keep_the_loop(monkeypatch: pytest.MonkeyPatch) -> None:
    # below the convergence level the levels are not formed at once: the loop, bit for bit
    prob = build_problem(pc.models.servomechanism(), Q=20.0, R=1.0, horizon=100, form="integral")
    sol, seen = design(prob, 27.36, True, monkeypatch)
    assert seen == [False]
    full = structured.structured_hinf(prob, 27.36, converge=False)
    assert np.array_equal(sol.K, full.K) and np.array_equal(sol.W, full.W)
