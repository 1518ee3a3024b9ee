"""The adaptive preview controller against a CoM-height mismatch (issue 6, walking.adaptive).

References: with ``Gamma = 0`` the adaptive walk must be the fixed walk of
``walking.generate_walk`` (an independent route: the vectorized Schur solve of
the closed loop against the per-sample adaptive runtime in ``pc.simulate``),
under both start conventions; the rule for ``Gamma`` against
``previewctl.reproduce.common.gamma_by_rule``; the nominal model error ``E'PE``
zero on the nominal robot and smaller with adaptation than without on a
mismatched one; bad input rejected.
"""

from __future__ import annotations

import dataclasses
from typing import Any

import numpy as np
import pytest

import previewctl as pc
import previewctl.walking as walking
from previewctl.reproduce.common import gamma_by_rule
from previewctl.walking.adaptive import RestStartRuntime, adaptive_gamma_rule, rest_offset

ZC, DT = 0.814, 0.005


@pytest.fixture(scope="module")
def plan() -> walking.FootstepPlan:
    # the default timing: the first ZMP move (1.0 s) is inside the 1.6 s preview, so the
    # start from rest differs from the positional one
    return walking.straight_walk(3, stride=0.3, width=0.2)


@pytest.fixture(scope="module")
def mismatched(plan: walking.FootstepPlan) -> dict[str, walking.AdaptiveWalkResult]:
    """CoM 10 % higher than modelled: nominal model, all gains; without adaptation and by the rule."""
    kw = {"zc": ZC, "zc_true": 1.1 * ZC, "error_model": "nominal", "adapt": "all"}
    return {
        "fixed": walking.generate_adaptive_walk(plan, Gamma=0.0, **kw),
        "rule": walking.generate_adaptive_walk(plan, **kw),
    }


def rel(a: np.ndarray, b: np.ndarray) -> float:
    return float(np.abs(a - b).max() / np.abs(b).max())


# -- Gamma = 0 is the fixed walk -------------------------------------------------------
@pytest.mark.parametrize("start", ["rest", "positional"])
@pytest.mark.parametrize("error_model", ["nominal", "tracking"])
def test_gamma_zero_reproduces_the_fixed_walk(plan: walking.FootstepPlan, start: Any, error_model: Any) -> None:
    fixed = walking.generate_walk(plan, zc=ZC, zc_true=1.1 * ZC, start=start)
    w = walking.generate_adaptive_walk(plan, zc=ZC, zc_true=1.1 * ZC, Gamma=0.0, start=start,
                                       error_model=error_model)
    assert w.start == start and w.zc_true == fixed.zc_true
    for key in ("com", "com_vel", "com_acc", "zmp", "jerk"):
        assert rel(getattr(w, key), getattr(fixed, key)) < 1e-9, key
    np.testing.assert_allclose(w.margin, fixed.margin, rtol=0, atol=1e-9)
    np.testing.assert_array_equal(w.zmp_ref, fixed.zmp_ref)
    # the same nominal servo, and the gains never move
    np.testing.assert_array_equal(w.controller.Kd, fixed.controller.Kd)
    assert np.all(w.gains == w.K0) and np.all(w.gain_change == 0.0)


def test_the_start_from_rest_is_an_initial_error_sum(plan: walking.FootstepPlan) -> None:
    """RestStartRuntime(Gamma = 0) is IncrementalPreviewRuntime(initial="zero"), sample by sample."""
    fixed = walking.generate_walk(plan, zc=ZC)
    r = fixed.zmp_ref[:, 1] - fixed.zmp_ref[0, 1]
    s0 = rest_offset(fixed.controller, r)
    assert s0.shape == (1,) and s0[0] != 0.0  # the reference moves within the first window
    model = walking.cart_table(zc=ZC, dt=DT)
    apc = pc.design_apc(model, Q=1.0, R=1e-6, horizon=fixed.horizon, Gamma=0.0, error_model="nominal")
    a = pc.simulate(model, RestStartRuntime(apc, s0), r)
    b = pc.simulate(model, pc.runtime.runtime_for(fixed.controller, implementation="incremental",
                                                  initial="zero"), r)
    assert rel(a.u, b.u) < 1e-9 and rel(a.x, b.x) < 1e-9
    # the nominal reference model starts from rest as well: no model error on the nominal robot
    assert np.abs(a.ePe).max() < 1e-20
    # a plan that stands still for the whole first window needs no offset: rest == positional
    still = walking.straight_walk(2, timing=walking.StepTiming(initial=2.0))
    assert not np.any(rest_offset(fixed.controller, still.zmp_reference(np.arange(400) * DT)))
    w1 = walking.generate_adaptive_walk(still, zc=ZC, zc_true=0.9 * ZC, Gamma=0.05, start="rest")
    w2 = walking.generate_adaptive_walk(still, zc=ZC, zc_true=0.9 * ZC, Gamma=0.05, start="positional")
    np.testing.assert_array_equal(w1.com, w2.com)


# -- the rule for Gamma -----------------------------------------------------------------
def test_gamma_rule(plan: walking.FootstepPlan) -> None:
    fixed = walking.generate_walk(plan, zc=ZC, start="positional")
    r = fixed.zmp_ref - fixed.zmp_ref[0]
    model = walking.cart_table(zc=ZC, dt=DT)
    ctrl = fixed.controller
    # adapt="preview": the rule of previewctl.reproduce, on pc.simulate's nominal run
    apc = pc.design_apc(model, Q=1.0, R=1e-6, horizon=ctrl.horizon, Gamma=0.0, adapt="preview")
    ref_rule = [gamma_by_rule(apc, pc.simulate(model, apc, r[:, j])) for j in range(2)]
    np.testing.assert_allclose(adaptive_gamma_rule(model, ctrl, r, adapt="preview", start="positional"),
                               ref_rule, rtol=1e-10)
    # adapt="all": max_k zeta(k)' Gamma zeta(k) = 1 on the nominal walk, zeta the whole regressor
    w = walking.generate_adaptive_walk(plan, zc=ZC, error_model="nominal", adapt="all")
    assert np.all(w.Gamma > 0) and w.Gamma[0] < w.Gamma[1]  # x travels 0.6 m, y sways 0.1 m
    s0 = rest_offset(ctrl, r[:, 1])
    res = pc.simulate(model, RestStartRuntime(w.designs[1], s0), r[:, 1])  # nominal: the gains stay K0
    s = np.cumsum(res.e[:, 0]) + s0
    h = ctrl.horizon
    idx = np.minimum(np.arange(len(s))[:, None] + np.arange(h + 1), len(s) - 1)
    zeta = np.column_stack([res.x, s, r[idx, 1]])
    assert float((zeta**2).sum(axis=1).max()) * w.Gamma[1] == pytest.approx(1.0, rel=1e-9)


# -- adaptation on a mismatched robot ----------------------------------------------------
def test_nominal_model_error_decreases_with_adaptation(mismatched: dict[str, walking.AdaptiveWalkResult]) -> None:
    fixed, ad = mismatched["fixed"], mismatched["rule"]
    assert ad.error_model == "nominal" and ad.adapt == "all"
    # the mismatch excites the model error; the adaptation lowers it on both axes, total and peak
    # (by 1-2 %: a CoM-height error is not matched, the gains can remove only the part of it
    # that the input explains; docs/walking.md)
    assert np.all(fixed.ePe.sum(axis=0) > 1.0)
    assert np.all(ad.ePe.sum(axis=0) < 0.995 * fixed.ePe.sum(axis=0))
    assert np.all(ad.ePe.max(axis=0) < fixed.ePe.max(axis=0))
    # and it decays at the end of the walk, once the robot stands
    late = ad.t > ad.t[-1] - 0.5
    assert np.all(ad.ePe[late].max(axis=0) < 1e-2 * ad.ePe.max(axis=0))
    assert np.all(ad.gain_change[-1] > 0.0)


def test_nominal_robot_gives_no_model_error_and_no_adaptation(plan: walking.FootstepPlan) -> None:
    w = walking.generate_adaptive_walk(plan, zc=ZC, Gamma=1.0)
    assert np.abs(w.ePe).max() < 1e-20 and np.abs(w.gain_change).max() < 1e-12
    fixed = walking.generate_walk(plan, zc=ZC)
    assert rel(w.com, fixed.com) < 1e-9


@pytest.mark.parametrize(("error_model", "adapt"), [("nominal", "all"), ("tracking", "preview")])
def test_the_adaptive_walk_stays_finite(plan: walking.FootstepPlan, error_model: Any, adapt: Any) -> None:
    w = walking.generate_adaptive_walk(plan, zc=ZC, zc_true=1.25 * ZC, error_model=error_model, adapt=adapt)
    N = len(w.t)
    assert w.gains.shape == (N, 2, w.designs[0].regressor_size) and w.ePe.shape == (N, 2)
    for key in ("zmp", "com", "com_vel", "com_acc", "jerk", "margin", "gains", "ePe"):
        assert np.all(np.isfinite(getattr(w, key))), key
    # the CoM still comes to rest above the final midpoint (integral action)
    assert w.com_final_error < 5e-3
    assert np.isfinite(w.max_tracking_error) and "APC error_model" in repr(w)


def test_result_is_frozen_and_read_only(mismatched: dict[str, walking.AdaptiveWalkResult]) -> None:
    w = mismatched["rule"]
    assert isinstance(w, walking.WalkResult)
    with pytest.raises(dataclasses.FrozenInstanceError):
        w.Gamma = np.zeros(2)
    with pytest.raises(ValueError, match="read-only"):
        w.gains[0, 0, 0] = 1.0


# -- bad input -----------------------------------------------------------------------------
@pytest.mark.parametrize(
    ("kwargs", "match"),
    [
        ({"zc_true": 0.0}, "zc_true must be a positive"),
        ({"zc_true": -0.8}, "zc_true must be a positive"),
        ({"zc": 0.0}, "zc must be a positive"),
        ({"Gamma": -0.1}, "Gamma must be a non-negative"),
        ({"Gamma": (0.1, -1.0)}, r"Gamma must be a non-negative .* for the y axis"),
        ({"Gamma": (0.1, 0.2, 0.3)}, r"pair \(x, y\)"),
        ({"Gamma": "auto"}, "Gamma must be 'rule'"),
        ({"Gamma": float("nan")}, "Gamma must be a non-negative finite"),
        ({"error_model": "model"}, "error_model must be one of"),
        ({"adapt": "feedback"}, "adapt must be one of"),
        ({"law": "gradient"}, "law must be one of"),
        ({"start": "now"}, "start must be one of"),
    ],
)
def test_bad_input_is_rejected(kwargs: dict[str, Any], match: str) -> None:
    args = {"zc": ZC, "zc_true": 0.9 * ZC, **kwargs}
    with pytest.raises(ValueError, match=match):
        walking.generate_adaptive_walk(walking.straight_walk(2), **args)
