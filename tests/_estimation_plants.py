"""Plants of the estimator tests (none of them tuned on): each with a noise model that makes sense for it."""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import control as ct
import numpy as np

import previewctl as pc


@dataclass(frozen=True)
class Case:
    name: str
    system: pc.DiscreteSystem
    W: Any
    V: Any
    G: Any = None


def chain() -> pc.DiscreteSystem:
    """A lightly damped 3-mass chain (springs 1, dampers 0.02), force on mass 1, position of mass 3 measured."""
    k, c = 1.0, 0.02
    K = np.array([[2 * k, -k, 0], [-k, 2 * k, -k], [0, -k, k]])
    Cd = c / k * K
    A = np.block([[np.zeros((3, 3)), np.eye(3)], [-K, -Cd]])
    B = np.array([[0, 0, 0, 1.0, 0, 0]]).T
    C = np.array([[0, 0, 1.0, 0, 0, 0]])
    return pc.DiscreteSystem.from_continuous(A, B, C, dt=0.1)


def unstable() -> pc.DiscreteSystem:
    """An inverted pendulum (poles +-sqrt(2) rad/s) sampled at 0.05 s; the angle is measured."""
    return pc.DiscreteSystem.from_continuous([[0, 1.0], [2.0, 0]], [[0], [1.0]], [[1.0, 0]], dt=0.05)


def nonminimum_phase() -> pc.DiscreteSystem:
    """G(s) = (1 - s) / ((s + 1)(s + 2)) at 0.1 s."""
    return pc.DiscreteSystem.from_control(ct.tf([-1.0, 1.0], [1.0, 3.0, 2.0]), dt=0.1)


def mimo() -> pc.DiscreteSystem:
    """Two coupled lightly damped modes, two inputs, two outputs (a 2x2 plant with cross-coupling)."""
    A = np.array([[0.95, 0.2, 0.05, 0.0], [-0.2, 0.95, 0.0, 0.05],
                  [0.0, 0.03, 0.8, 0.3], [0.02, 0.0, -0.3, 0.8]])
    B = np.array([[1.0, 0.0], [0.2, 0.1], [0.0, 1.0], [0.1, 0.5]])
    C = np.array([[1.0, 0.0, 0.5, 0.0], [0.0, 0.3, 1.0, 0.0]])
    return pc.DiscreteSystem(A, B, C, dt=0.1)


def gain_in_c() -> pc.DiscreteSystem:
    """The issue's transfer function 0.7 / (z^2 + 0.8 z): the sampled realization puts the gain in C."""
    return pc.DiscreteSystem.from_control(ct.tf([0.7], [1.0, 0.8, 0.0], 0.1))


def cases() -> list[Case]:
    servo = pc.models.servomechanism()
    ch, un, nmp, mi, gc = chain(), unstable(), nonminimum_phase(), mimo(), gain_in_c()
    return [
        Case("servo", servo, 1e-4, 1e-4),
        Case("servo-input-noise", servo, 0.05, 1e-4, G=servo.B),
        Case("chain", ch, np.diag([1e-4] * 3 + [1e-2] * 3), 1e-4),
        Case("unstable", un, [1e-5, 1e-3], 1e-4),
        Case("nonminimum-phase", nmp, 1e-2, 1e-3),
        Case("mimo", mi, np.diag([1.0, 0.5, 2.0, 0.3]) * 1e-2, [[2e-3, 5e-4], [5e-4, 1e-3]]),
        Case("gain-in-C", gc, 1e-2, 1e-3),
    ]


def cross_covariance(case: Case, rho: float = 0.3, seed: int = 0) -> np.ndarray:
    """An S with [[W, S], [S', V]] positive definite: S = rho W^1/2 U V^1/2 with U of orthonormal columns' norm <= 1."""
    sysm = case.system
    q = sysm.n if case.G is None else np.asarray(case.G).reshape(sysm.n, -1).shape[1]
    W = _full(case.W, q)
    V = _full(case.V, sysm.p)
    rng = np.random.default_rng(seed)
    U = rng.standard_normal((q, sysm.p))
    U /= np.linalg.norm(U, 2)
    return rho * _sqrt(W) @ U @ _sqrt(V)


def _full(value: Any, size: int) -> np.ndarray:
    arr = np.asarray(value, dtype=float)
    if arr.ndim == 0:
        return float(arr) * np.eye(size)
    if arr.ndim == 1:
        return np.diag(arr)
    return arr


def _sqrt(M: np.ndarray) -> np.ndarray:
    w, v = np.linalg.eigh(M)
    return (v * np.sqrt(np.clip(w, 0, None))) @ v.T


def full(value: Any, size: int) -> np.ndarray:
    """A covariance given as a scalar, a diagonal or a matrix, as a matrix."""
    return _full(value, size)


# -- the self-tuning-from-outputs tests' signals and their nominal check -------------------------------
def square(steps: int, period: int = 200) -> np.ndarray:
    """A 0/1 square wave of ``period`` samples, starting low."""
    return np.resize(np.r_[np.zeros(period // 2), np.ones(period // 2)], steps)


def square_references(steps: int, p: int) -> np.ndarray:
    """(steps, p) references: :func:`square` of period 100 on the first output; on a second, the same a
    quarter period later."""
    r = np.zeros((steps, p))
    r[:, 0] = square(steps, 100)
    if p > 1:
        r[:, 1] = square(steps + 25, 100)[25:]
    return r


def study_filter(system: pc.DiscreteSystem, **kw: Any) -> Any:
    """The output self-tuning study's Kalman filter of ``system`` (docs/output-self-tuning-study.md)."""
    return pc.design_kalman(system, W=1e-2, V=1e-4, G=system.B, **kw)


def iae(res: Any, r: np.ndarray, start: int = 0) -> float:
    """Sum of ``|y - r|`` on the first output from ``start``."""
    return float(np.abs(res.y[start:, 0] - r[start:]).sum())


def runs_as_fixed(plant: pc.DiscreteSystem, fixed: Any, st: Any, r: np.ndarray, noise: pc.NoiseSpec) -> Any:
    """The self-tuning run of ``st`` on ``plant``, checked to redesign never and to apply the input of
    ``fixed`` (the same estimator and error sum) to 1e-9 of its peak; the self-tuning result."""
    a = pc.simulate(plant, fixed, r, noise=noise, start="positional")
    b = pc.simulate(plant, st, r, noise=noise)
    assert not np.any(b.redesign == 1)
    np.testing.assert_allclose(b.u, a.u, rtol=0, atol=1e-9 * np.abs(a.u).max())
    return b
