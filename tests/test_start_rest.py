"""simulate(..., start="rest") and the warning of the positional start (issue 12).

Second routes: the incremental runtime summed from rest, stepped by the plain loop; the walking
generator's own closed loop (start="rest"), which the walking tests check against Kajita's servo.
"""

from __future__ import annotations

import warnings

import numpy as np
import pytest

import previewctl as pc
from previewctl import walking
from previewctl.errors import PreviewStartWarning
from previewctl.runtime import IncrementalPreviewRuntime

SERVO = pc.models.servomechanism()
CTRL = pc.design_preview(SERVO, Q=20, R=1, horizon=7, gamma=27.36)
RAMP = np.minimum(np.arange(200) * 0.05, 1.0)  # moves from k = 0: inside the first window


def test_rest_is_the_incremental_law_from_zero() -> None:
    ref = pc.simulate(SERVO, IncrementalPreviewRuntime(CTRL, initial="zero"), RAMP, fast=False)
    for fast in (True, False):
        res = pc.simulate(SERVO, CTRL, RAMP, start="rest", fast=fast)
        np.testing.assert_allclose(res.u, ref.u, rtol=0, atol=1e-12 * np.abs(ref.u).max())
        np.testing.assert_allclose(res.y, ref.y, rtol=0, atol=1e-12 * np.abs(ref.y).max())
    # closed form: from rest (x(0) = x(-1) = 0, r(-1) = 0) the first input is the increments of the
    # window, Kd[0] r(0) + sum_{i>=1} Kd[i] (r(i) - r(i-1)) + Ki e(0), with y(0) = 0
    res = pc.simulate(SERVO, CTRL, RAMP, start="rest")
    assert CTRL.Ki is not None
    u0 = CTRL.Kd[0, 0, 0] * RAMP[0] + sum(CTRL.Kd[i, 0, 0] * (RAMP[i] - RAMP[i - 1]) for i in range(1, 8))
    assert res.u[0, 0] == pytest.approx(u0 + CTRL.Ki[0, 0] * (0.0 - RAMP[0]), rel=1e-12)
    # and the positional start's u(0) is that plus the start offset sum_{i>=1} Kd[i] r(i-1)
    with pytest.warns(PreviewStartWarning):
        pos = pc.simulate(SERVO, CTRL, RAMP, fast=False)
    c = sum(CTRL.Kd[i, 0, 0] * RAMP[i - 1] for i in range(1, 8))
    assert pos.u[0, 0] - res.u[0, 0] == pytest.approx(c, rel=1e-12)


def test_rest_equals_the_walking_generators_start() -> None:
    model = walking.cart_table(zc=0.814, dt=0.005)
    ctrl = walking.design_walk_controller(zc=0.814)
    walk = walking.generate_walk(walking.straight_walk(4), zc=0.814, controller=ctrl, start="rest")
    ref = walk.zmp_ref - walk.zmp_ref[0]
    for axis in (0, 1):
        res = pc.simulate(model, ctrl, ref[:, axis], start="rest")
        np.testing.assert_allclose(res.u[:, 0], walk.jerk[:, axis], rtol=0, atol=1e-9 * np.abs(walk.jerk).max())


def test_the_positional_start_warns_when_the_first_window_moves() -> None:
    with pytest.warns(PreviewStartWarning, match="start='rest'"):
        pc.simulate(SERVO, CTRL, RAMP)
    with warnings.catch_warnings():
        warnings.simplefilter("error", PreviewStartWarning)
        pc.simulate(SERVO, CTRL, np.r_[np.zeros(25), np.ones(100)])  # moves after the first window
        pc.simulate(SERVO, CTRL, RAMP, start="rest")
        # asked for by name, the positional start is the user's choice: no warning, the same run
        chosen = pc.simulate(SERVO, CTRL, RAMP, start="positional")
    with pytest.warns(PreviewStartWarning, match="start='positional' to keep this start"):
        default = pc.simulate(SERVO, CTRL, RAMP)
    np.testing.assert_array_equal(chosen.u, default.u)


def test_rest_needs_a_fixed_design() -> None:
    apc = pc.design_apc(SERVO, Q=20, R=1, horizon=7, Gamma=0.01)
    with pytest.raises(ValueError, match='start="rest" is for a fixed preview design'):
        pc.simulate(SERVO, apc, RAMP, start="rest")
    with pytest.raises(ValueError, match="start must be one of"):
        pc.simulate(SERVO, CTRL, RAMP, start="still")  # type: ignore[arg-type]
