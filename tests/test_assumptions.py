"""The assumption report: readable, and right on constructed cases."""

from __future__ import annotations

import numpy as np

import previewctl as pc


def test_report_is_readable_and_ok(servo: pc.DiscreteSystem) -> None:
    rep = pc.check_assumptions(servo, Q=20, R=1, horizon=7, form="plain")
    assert rep.ok and not rep.failed
    text = str(rep)
    assert "plain preview design" in text and "[ok  ] H1" in text and "h = 7" in text


def test_stabilizable_but_not_controllable_passes_h1() -> None:
    # an uncontrollable *stable* mode is fine for H1 (stabilizable, PBH)
    sys = pc.DiscreteSystem(np.diag([0.5, 1.2]), [[0.0], [1.0]], [[1.0, 1.0]], dt=1)
    rep = pc.check_assumptions(sys, form="plain")
    assert rep.checks[0].name == "H1" and rep.checks[0].holds


def test_jordan_block_at_one_uncontrollable_fails_h1() -> None:
    # double integrator with B acting on nothing: eigenvalue 1 (twice, a Jordan block)
    sys = pc.DiscreteSystem([[1.0, 1.0, 0.0], [0.0, 1.0, 0.0], [0.0, 0.0, 0.3]], [[0.0], [0.0], [1.0]], [[1.0, 0.0, 1.0]], dt=1)
    rep = pc.check_assumptions(sys, form="plain")
    assert not rep.ok and rep.failed[0].name == "H1"
    assert "z = 1" in rep.failed[0].detail


def test_double_integrator_is_fine() -> None:
    # a Jordan block at z = 1 that B does reach: eigenvalue perturbations of ~1e-8 must
    # not fool the rank decisions (the staircase decides on singular values)
    sys = pc.DiscreteSystem([[1.0, 1.0], [0.0, 1.0]], [[0.5], [1.0]], [[1.0, 0.0]], dt=1)
    assert pc.check_assumptions(sys, form="plain").ok
    assert pc.check_assumptions(sys, form="integral").ok


def test_failed_form_is_reported_not_raised() -> None:
    sys = pc.DiscreteSystem(0.5, 1.0, 1.0, 0.3, dt=1)
    rep = pc.check_assumptions(sys, form="integral")
    assert not rep.ok and "strictly proper" in rep.failed[0].detail


def test_failure_detail_gives_the_margin_and_the_tolerance() -> None:
    # diag(0.5, 1.2) with B = e1: the mode 1.2 is exactly uncontrollable, so its PBH matrix
    # [A - 1.2 I, B] has the zero row [0, 0, 0]: margin exactly 0
    from previewctl.design.assumptions import RANK_TOL

    sys = pc.DiscreteSystem(np.diag([0.5, 1.2]), [[1.0], [0.0]], [[1.0, 1.0]], dt=1)
    detail = pc.check_assumptions(sys, form="plain").failed[0].detail
    assert "z = 1.2+0j" in detail and f"(PBH margin 0 <= {RANK_TOL:g} relative)" in detail


def test_complex_pair_reported_once_each() -> None:
    # an unstable oscillator 1.1 e^{+-0.5j} that B does not reach: both members named, once
    th, r = 0.5, 1.1
    A = np.zeros((3, 3))
    A[:2, :2] = r * np.array([[np.cos(th), -np.sin(th)], [np.sin(th), np.cos(th)]])
    A[2, 2] = 0.3
    sys = pc.DiscreteSystem(A, [[0.0], [0.0], [1.0]], [[1.0, 0.0, 1.0]], dt=1)
    detail = pc.check_assumptions(sys, form="plain").failed[0].detail
    re, im = r * np.cos(th), r * np.sin(th)
    assert f"z = {re:.4g}+{im:.4g}j, {re:.4g}-{im:.4g}j (PBH" in detail
