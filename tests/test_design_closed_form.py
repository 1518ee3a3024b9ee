"""Layer 1: designs with closed-form answers, and another library's output."""

from __future__ import annotations

import control
import numpy as np
import pytest

import previewctl as pc
from previewctl.design.augmentation import build_problem

# scalar plant x+ = a x + b u, y = c x, weights q (error) and rho (control)
A, B, C, QW, RHO = 1.1, 0.5, 2.0, 3.0, 0.7


def scalar_dare(a: float, b: float, cq: float, rho: float) -> float:
    """Positive root of X = a^2 X + cq - (a b X)^2 / (rho + b^2 X), cq = c^2 q.

    Multiplying out: b^2 X^2 + ((1 - a^2) rho - cq b^2) X - cq rho = 0.
    """
    beta = (1 - a**2) * rho - cq * b**2
    return (-beta + np.sqrt(beta**2 + 4 * b**2 * cq * rho)) / (2 * b**2)


def scalar() -> pc.DiscreteSystem:
    return pc.DiscreteSystem(A, B, C, dt=1.0)


@pytest.mark.parametrize("method", ["structured", "augmented"])
@pytest.mark.parametrize("h", [0, 1, 5])
def test_scalar_plain_lq_closed_form(method: str, h: int) -> None:
    # Tomizuka's preview gains: Kd[0] = 0, Kd[j] = b c q Ac^(j-1) / (rho + b^2 X)
    X = scalar_dare(A, B, C**2 * QW, RHO)
    Rb = RHO + B**2 * X
    Kx = -A * B * X / Rb
    Ac = A + B * Kx
    kd = [0.0] + [B * C * QW * Ac ** (j - 1) / Rb for j in range(1, h + 1)]
    ctrl = pc.design_preview(scalar(), Q=QW, R=RHO, horizon=h, form="plain", method=method)
    assert ctrl.P[0, 0] == pytest.approx(X, rel=1e-12)
    assert ctrl.Kx[0, 0] == pytest.approx(Kx, rel=1e-12)
    np.testing.assert_allclose(ctrl.Kd[:, 0, 0], kd, rtol=1e-11, atol=1e-14)
    assert ctrl.closed_loop_poles[0] == pytest.approx(Ac, rel=1e-12)


@pytest.mark.parametrize("method", ["structured", "augmented"])
@pytest.mark.parametrize("gamma", [2.0, 5.0, 40.0])
def test_scalar_plain_hinf_h0_closed_form(method: str, gamma: float) -> None:
    # With h = 0 the worst-case future reference enters only the error term, and the
    # game equation (8) collapses to the LQ DARE with q~ = q gamma^2 / (gamma^2 - q):
    # X0 = DARE(q~); P11 = one LQ Riccati step of X0; Kx from X0; W = gamma^2 - q.
    qt = QW * gamma**2 / (gamma**2 - QW)
    X0 = scalar_dare(A, B, C**2 * qt, RHO)
    P11 = A**2 * X0 + C**2 * QW - (A * B * X0) ** 2 / (RHO + B**2 * X0)
    ctrl = pc.design_preview(scalar(), Q=QW, R=RHO, horizon=0, gamma=gamma, form="plain", method=method)
    assert ctrl.Kx[0, 0] == pytest.approx(-A * B * X0 / (RHO + B**2 * X0), rel=1e-11)
    assert ctrl.P[0, 0] == pytest.approx(P11, rel=1e-11)
    assert ctrl.W[0, 0] == pytest.approx(gamma**2 - QW, rel=1e-11)
    assert ctrl.Kd[0, 0, 0] == 0.0


@pytest.mark.parametrize("method", ["structured", "augmented"])
def test_scalar_plain_hinf_h1_closed_form(method: str) -> None:
    # h = 1: one more LQ step. X1 = Ric(X0); Kx = -a b X1 / (rho + b^2 X1);
    # Kd[1] = b c q / (rho + b^2 X1); W = gamma^2 - q + (b c q)^2 / (rho + b^2 X1).
    gamma = 3.0
    qt = QW * gamma**2 / (gamma**2 - QW)
    X0 = scalar_dare(A, B, C**2 * qt, RHO)
    X1 = A**2 * X0 + C**2 * QW - (A * B * X0) ** 2 / (RHO + B**2 * X0)
    Rb = RHO + B**2 * X1
    ctrl = pc.design_preview(scalar(), Q=QW, R=RHO, horizon=1, gamma=gamma, form="plain", method=method)
    assert ctrl.Kx[0, 0] == pytest.approx(-A * B * X1 / Rb, rel=1e-11)
    np.testing.assert_allclose(ctrl.Kd[:, 0, 0], [0.0, B * C * QW / Rb], rtol=1e-11, atol=1e-15)
    assert ctrl.W[0, 0] == pytest.approx(gamma**2 - QW + (B * C * QW) ** 2 / Rb, rel=1e-11)


def test_plain_minimal_gamma_is_sqrt_q_for_scalar_h0() -> None:
    # from the closed form above: feasible iff gamma^2 > q (q~ > 0 then), so gamma* = sqrt(q)
    g = pc.minimal_gamma(scalar(), Q=QW, R=RHO, horizon=0, form="plain", rtol=1e-9)
    assert g == pytest.approx(np.sqrt(QW), rel=2e-9)
    assert g >= np.sqrt(QW)


def test_lq_core_gain_matches_python_control_dlqr() -> None:
    # another library on the same data: control.dlqr on the integral-form error system
    sys = pc.DiscreteSystem([[1.0, 0.1], [0.0, 1.0]], [[0.005], [0.1]], [[1.0, 0.0]], dt=0.1)
    prob = build_problem(sys, Q=4.0, R=0.3, horizon=0, form="integral")
    K, S, _ = control.dlqr(prob.Phi, prob.G, prob.Cz.T @ prob.Cz, prob.Dz.T @ prob.Dz)
    ctrl = pc.design_preview(sys, Q=4.0, R=0.3, horizon=0)
    np.testing.assert_allclose(ctrl.K_core, -K, rtol=1e-10)
    np.testing.assert_allclose(ctrl.P, S, rtol=1e-10)


def test_double_integrator_plain_lq_matches_dlqr() -> None:
    # double integrator, T = 1: x+ = [[1, 1], [0, 1]] x + [0.5, 1] u, error weight on position
    sys = pc.DiscreteSystem([[1.0, 1.0], [0.0, 1.0]], [[0.5], [1.0]], [[1.0, 0.0]], dt=1.0)
    K, S, _ = control.dlqr(sys.A, sys.B, np.array([[1.0, 0.0], [0.0, 0.0]]), np.array([[1.0]]))
    ctrl = pc.design_preview(sys, Q=1.0, R=1.0, horizon=4, form="plain")
    np.testing.assert_allclose(ctrl.Kx, -K, rtol=1e-10)
    np.testing.assert_allclose(ctrl.P, S, rtol=1e-10)


def test_integral_first_preview_gain_is_minus_ki(servo: pc.DiscreteSystem) -> None:
    # structural identity of the error system: Psi = [-I; 0] equals minus the e-column of
    # Phi, so the gain on dr(k+1) is -Ki, for LQ and for every level of the H-inf recursion
    for gamma in (None, 27.36, 12.0):
        ctrl = pc.design_preview(servo, Q=20, R=1, horizon=7, gamma=gamma)
        np.testing.assert_allclose(ctrl.Kd[1], -ctrl.Ki, rtol=1e-12)
        assert not ctrl.Kd[0].any()


def test_lq_preview_gains_do_not_depend_on_the_horizon(servo: pc.DiscreteSystem) -> None:
    # LQ: the gains are the first terms of one sequence; a longer horizon appends terms
    short = pc.design_preview(servo, Q=20, R=1, horizon=5)
    long = pc.design_preview(servo, Q=20, R=1, horizon=40)
    np.testing.assert_allclose(long.Kd[:6], short.Kd, rtol=1e-13)
    np.testing.assert_allclose(long.Kx, short.Kx, rtol=1e-13)


def test_hinf_tends_to_lq_for_large_gamma(servo: pc.DiscreteSystem) -> None:
    # gamma -> inf: the game equation tends to the LQ one (the API's "limit gamma -> inf")
    lq = pc.design_preview(servo, Q=20, R=1, horizon=7)
    hi = pc.design_preview(servo, Q=20, R=1, horizon=7, gamma=1e6)
    assert np.abs(hi.Kd - lq.Kd).max() < 1e-6 * np.abs(lq.Kd).max()
