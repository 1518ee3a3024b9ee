"""The self-tuning estimators' faster paths make the runs of the paths they replaced.

Issue 25 changed two things without changing what is computed:

- :class:`~previewctl.adaptive.estimation.ParameterEstimator` re-linearizes the user's model
  (``2 q + 1`` builds) only when the estimate has moved since the last linearization by more
  than ``RELINEARIZE_RTOL`` (1e-4 relative: the linearization in force is then within a
  second-order term, ``0.5 |d2[A B]| 1e-8``, of the new one), updates by two matrix products and
  a Cholesky solve instead of ``einsum`` and an LU solve;
- :class:`~previewctl.adaptive.estimation.RegularizedRLS` solves ``G H^-1`` once per sample, for
  the records and the redesign check of that sample together.

The reference is the code before the change, kept verbatim below (``_ReferenceEstimator`` and
``_reference_estimate``), run on the same plants in the same test: the redesign decisions must
be identical and ``u`` and the estimates equal to ``1e-8`` relative (the bound of the kept
linearization's second-order term; measured 1.1e-9 at worst, on the noisy case). The plants:
the servo's three-parameter model on the nominal plant, a weaker input and a stiffer, heavier
load (with measurement noise), and a two-parameter model of a plant of this file (a cart with
friction, unstable under the nominal design's guess of the friction sign).
"""

from __future__ import annotations

import numpy as np
import pytest

import previewctl as pc
from previewctl.adaptive import estimation, self_tuning
from previewctl.adaptive.estimation import Parametrization, RegularizedRLS
from previewctl.system import DiscreteSystem

DESIGN = {"Q": 20, "R": 1, "horizon": 7, "gamma": 27.36}
SQUARE = np.tile(np.r_[np.zeros(100), np.ones(100)], 6)


class _ReferenceEstimator:
    """``ParameterEstimator`` before issue 25 (re-linearized at every check, einsum, LU solve)."""

    def __init__(self, model: Parametrization, *, forgetting: float, prior: np.ndarray):
        self.model = model
        self.forgetting = forgetting
        self.H0 = np.array(prior)
        self.reset()

    def reset(self) -> None:
        self.theta = np.array(self.model.theta0, dtype=float, copy=True)
        self.H = np.array(self.H0, copy=True)
        self.samples = 0
        self.relinearize()

    def relinearize(self) -> None:
        self._theta_c = self.theta.copy()
        self._base, self._sens = self.model.sensitivities(self._theta_c)

    def update(self, phi: np.ndarray, target: np.ndarray) -> None:
        lam = self.forgetting
        J = np.einsum("inr,r->ni", self._sens, phi)
        pred = self._base @ phi + J @ (self.theta - self._theta_c)
        eps = target - pred
        self.H *= lam
        self.H += (1.0 - lam) * self.H0
        self.H += J.T @ J
        rhs = J.T @ eps + (1.0 - lam) * (self.H0 @ (self.model.theta0 - self.theta))
        lo, hi = self.model.bounds
        self.theta = np.clip(self.theta + np.linalg.solve(self.H, rhs), lo, hi)
        self.samples += 1

    def estimate(self) -> np.ndarray:
        return self._base + np.einsum("i,inr->nr", self.theta - self._theta_c, self._sens)


def _reference_estimate(self: RegularizedRLS) -> np.ndarray:
    """``RegularizedRLS.estimate`` before issue 25: one posv per call."""
    sol, info = estimation._posv(self.H, self.G.T)[1:]
    theta = sol.T if info == 0 else np.linalg.solve(self.H, self.G.T).T
    if self.held:
        theta[self._held_idx] = self.theta0[self._held_idx]
    return np.ascontiguousarray(theta)


def servo_model() -> Parametrization:
    return Parametrization(
        lambda th: pc.models.servomechanism(stiffness=th[0], inertia_load=th[1], input_gain=th[2]),
        theta0=[1.25, 1.0, -1.0], lower=[0.05, 0.05, -20.0], upper=[20.0, 20.0, -0.05],
    )


def cart(friction: float, gain: float, dt: float = 0.05) -> DiscreteSystem:
    """A cart ``x'' = -c x' + b u`` sampled by a zero-order hold (position measured)."""
    return DiscreteSystem.from_continuous([[0.0, 1.0], [0.0, -friction]], [[0.0], [gain]], [[1.0, 0.0]], dt=dt)


def cart_model() -> Parametrization:
    return Parametrization(lambda th: cart(th[0], th[1]), theta0=[0.5, 2.0], lower=[-5.0, 0.1], upper=[5.0, 10.0])


def _run(plant: DiscreteSystem, st: object, reference: bool, monkeypatch: pytest.MonkeyPatch, **kw: object):  # type: ignore[no-untyped-def]
    with monkeypatch.context() as mp:
        if reference:
            mp.setattr(self_tuning, "ParameterEstimator", _ReferenceEstimator)
            mp.setattr(RegularizedRLS, "estimate", _reference_estimate)
        return pc.simulate(plant, st, SQUARE, fast=False, on_divergence="flag", **kw)


def _noise() -> dict[str, np.ndarray]:
    rng = np.random.default_rng(5)
    return {"noise": 1e-3 * rng.standard_normal((SQUARE.size, 1)),
            "state_noise": 1e-3 * rng.standard_normal((SQUARE.size, 4))}


CASES = {
    "servo model, nominal plant": (servo_model, pc.models.servomechanism, {}, {}),
    "servo model, input gain x0.7": (servo_model, lambda: pc.models.servomechanism(input_gain=-0.7), {}, {}),
    "servo model, stiffer and heavier, noise": (
        servo_model, lambda: pc.models.servomechanism(stiffness=1.9, inertia_load=1.3, input_gain=-0.8),
        {"margin": 0.0, "tolerance": 0.0}, "noise"),
    "cart model, other friction and gain": (cart_model, lambda: cart(-0.3, 3.0), {"margin": 0.0}, {}),
    "unstructured [A B], input gain x0.7": (None, lambda: pc.models.servomechanism(input_gain=-0.7), {}, {}),
}


@pytest.mark.parametrize("case", list(CASES), ids=list(CASES))
def test_same_runs_as_the_paths_replaced(case: str, monkeypatch: pytest.MonkeyPatch) -> None:
    make_model, make_plant, safeguards, noise = CASES[case]
    model = None if make_model is None else make_model()
    design_model = pc.models.servomechanism() if make_model is not cart_model else cart(0.5, 2.0)
    design = DESIGN if make_model is not cart_model else {"Q": 10, "R": 1, "horizon": 5}
    st = pc.design_self_tuning(design_model, **design, model=model, **safeguards)  # type: ignore[arg-type]
    kw = _noise() if noise else {}
    ref = _run(make_plant(), st, True, monkeypatch, **kw)
    new = _run(make_plant(), st, False, monkeypatch, **kw)
    if case != "servo model, nominal plant":
        assert (ref.redesign == 1).any()  # the premise: the runs redesign
    np.testing.assert_array_equal(new.redesign, ref.redesign)
    np.testing.assert_allclose(new.u, ref.u, rtol=0, atol=1e-8 * np.abs(ref.u).max())
    np.testing.assert_allclose(new.estimate, ref.estimate, rtol=0, atol=1e-8 * np.abs(ref.estimate).max())


def test_a_parameter_estimator_rebuilds_only_when_the_estimate_moved() -> None:
    calls = []
    base = servo_model()
    counted = Parametrization(lambda th: calls.append(1) or base.build(th), theta0=base.theta0)
    est = estimation.ParameterEstimator(counted, forgetting=0.99, prior=np.eye(3))
    assert len(calls) == 7  # the first linearization: 2 q + 1 builds
    est.relinearize()
    assert len(calls) == 7  # the same theta: the same linearization
    true = pc.models.servomechanism(input_gain=-0.8)
    phi = np.r_[np.ones(4), 0.5]
    est.update(phi, true.A @ phi[:4] + true.B[:, 0] * phi[4])
    assert not np.array_equal(est.theta, base.theta0)
    est.relinearize()
    assert len(calls) == 14
    # the linearization in force describes the model at its point: [A B] there, to round-off
    np.testing.assert_allclose(est.estimate(), base.matrices(est.theta), atol=1e-12)
    # a move within RELINEARIZE_RTOL keeps the linearization; its first-order model at the moved
    # estimate is the model there to second order (~0.5 |d2[A B]| move^2, below 1e-8 here)
    here = est.theta.copy()
    est.theta = here * (1.0 + 0.5 * estimation.RELINEARIZE_RTOL)
    est.relinearize()
    assert len(calls) == 14
    np.testing.assert_allclose(est.estimate(), base.matrices(est.theta), rtol=0, atol=1e-8)
    est.theta = here * (1.0 + 3.0 * estimation.RELINEARIZE_RTOL)
    est.relinearize()
    assert len(calls) == 21


def test_rls_estimate_is_solved_once_per_sample() -> None:
    rng = np.random.default_rng(0)
    rls = RegularizedRLS(np.zeros((2, 3)), forgetting=0.98, prior=np.eye(3))
    for _ in range(5):
        rls.update(rng.standard_normal(3), rng.standard_normal(2))
    a = rls.estimate()
    a[0, 0] = 99.0  # a copy: the caller may change it
    b = rls.estimate()
    np.testing.assert_allclose(b, _reference_estimate(rls), rtol=1e-13)
    rls.update(rng.standard_normal(3), rng.standard_normal(2))
    np.testing.assert_allclose(rls.estimate(), _reference_estimate(rls), rtol=1e-13)
    assert not np.allclose(rls.estimate(), b)
