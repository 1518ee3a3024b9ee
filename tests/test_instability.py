"""Instability is reported both ways: never missed for a slowly growing loop, never claimed for a
stable loop driven by large signals (issue 11, item 1).

Expected values come from independent routes: the closed-loop matrix written out by hand from the
law of eq (2) and its eigenvalues, the growth rate read off the simulated trajectory, and linearity
(a stable loop's response to 1e9 r is 1e9 times its response to r).
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

import previewctl as pc

SERVO = pc.models.servomechanism()
DESIGN = {"Q": 20, "R": 1, "horizon": 7, "gamma": 27.36}
STEP = np.r_[np.zeros(25), np.ones(275)]


def hand_radius(plant: pc.DiscreteSystem, ctrl: pc.PreviewController) -> float:
    """Spectral radius of the integral-form loop written out from eq (2), by hand.

    With sigma(k) the error sum before sample k, u = Kx x + Ki (sigma + C x - r) + feedforward:
    x+ = (A + B (Kx + Ki C)) x + B Ki sigma + ...,  sigma+ = sigma + C x - r.
    """
    A, B, C = plant.A, plant.B, plant.C
    assert ctrl.Ki is not None
    M = np.block([[A + B @ (ctrl.Kx + ctrl.Ki @ C), B @ ctrl.Ki], [C, np.eye(plant.p)]])
    return float(np.abs(np.linalg.eigvals(M)).max())


def test_a_slowly_growing_loop_is_reported_unstable() -> None:
    # the case: input gain x0.3, radius about 1.06; max |y| reaches 1e6 in 300 samples, far below
    # any absolute bound on |x| that a stable run with large signals would not also cross
    weak = SERVO.with_matrices(B=0.3 * SERVO.B)
    ctrl = pc.design_preview(SERVO, **DESIGN)
    rho = hand_radius(weak, ctrl)
    assert 1.03 < rho < 1.1
    with pytest.raises(pc.SimulationError, match=r"unstable: spectral radius 1\.0\d+ > 1") as info:
        pc.simulate(weak, ctrl, STEP)
    assert info.value.step == STEP.size and info.value.result.unstable
    res = pc.simulate(weak, ctrl, STEP, on_divergence="flag")
    assert res.unstable and not res.diverged and res.steps == STEP.size
    assert res.closed_loop_radius == pytest.approx(rho, rel=1e-12)
    assert "spectral radius" in res.reason
    # second route: the growth the run itself shows, |y| growing like rho^k over its last 100 samples
    # (the dominant mode: a complex pair, so take the envelope over a window of samples)
    env = np.maximum.accumulate(np.abs(res.y[:, 0]))
    rate = (np.log(env[-1]) - np.log(env[-101])) / 100
    assert np.exp(rate) == pytest.approx(rho, rel=0.01)
    # the same verdict from the plain loop (fast=False), which never saw the fast kernel
    slow = pc.simulate(weak, ctrl, STEP, on_divergence="flag", fast=False)
    assert slow.unstable and slow.closed_loop_radius == res.closed_loop_radius


def test_a_stable_loop_with_a_huge_reference_is_not_diverged() -> None:
    # linearity: the response to 1e9 r is 1e9 times the response to r (an absolute bound of 1e8 on |x|
    # flagged this run as diverged at step 19)
    ctrl = pc.design_preview(SERVO, **DESIGN)
    base = pc.simulate(SERVO, ctrl, STEP)
    big = pc.simulate(SERVO, ctrl, 1e9 * STEP)
    assert not big.diverged and not big.unstable and big.reason == ""
    np.testing.assert_allclose(big.y, 1e9 * base.y, rtol=0, atol=1e-6 * 1e9)
    tiny = pc.simulate(SERVO, ctrl, 1e-9 * STEP)
    np.testing.assert_allclose(tiny.y, 1e-9 * base.y, rtol=0, atol=1e-6 * 1e-9)
    assert base.closed_loop_radius == pytest.approx(hand_radius(SERVO, ctrl), rel=1e-12)
    assert base.closed_loop_radius < 1
    # an absolute bound is still available and still absolute
    with pytest.raises(pc.SimulationError, match="exceeded divergence_bound = 1e\\+08"):
        pc.simulate(SERVO, ctrl, 1e9 * STEP, divergence_bound=1e8)


def test_the_auto_bound_is_relative_to_the_signals() -> None:
    # a diverging loop is still stopped, at a bound that scales with the reference: the run with a 1e6
    # times larger reference stops at the same sample (the state is 1e6 times larger at every sample)
    flipped = pc.models.servomechanism(input_gain=1.0)
    ctrl = pc.design_preview(SERVO, **DESIGN)
    a = pc.simulate(flipped, ctrl, np.ones(2000), on_divergence="flag")
    b = pc.simulate(flipped, ctrl, 1e6 * np.ones(2000), on_divergence="flag")
    assert a.diverged and b.diverged and a.unstable
    assert a.diverged_at == b.diverged_at
    assert "1e+08" in a.reason and "1e+14" in b.reason


def test_batch_reports_each_members_radius() -> None:
    ctrl = pc.design_preview(SERVO, **DESIGN)
    plants = [SERVO, SERVO.with_matrices(B=0.3 * SERVO.B), SERVO.with_matrices(B=0.7 * SERVO.B)]
    out = pc.simulate_batch(plants, ctrl, STEP)
    for i, plant in enumerate(plants):
        assert out.closed_loop_radius[i] == pytest.approx(hand_radius(plant, ctrl), rel=1e-12)
    assert out.unstable.tolist() == [False, True, hand_radius(plants[2], ctrl) > 1]
    assert not out.diverged.any()
    member = out.member(1)
    assert member.unstable and "spectral radius" in member.reason


def test_runs_without_a_known_radius_report_none() -> None:
    # laws that adapt the feedback and incremental runtimes: the loop is time-varying or has
    # another state; no radius
    apc = pc.design_apc(SERVO, **DESIGN, Gamma=0.01, adapt="all", error_model="nominal")
    res = pc.simulate(SERVO, apc, STEP)
    assert res.closed_loop_radius is None and not res.unstable
    mrac = pc.design_mrac(SERVO, Q=20, R=1, Gamma=0.01)
    assert pc.simulate(SERVO, mrac, STEP).closed_loop_radius is None
    inc = pc.runtime.IncrementalPreviewRuntime(pc.design_preview(SERVO, **DESIGN))
    assert pc.simulate(SERVO, inc, STEP).closed_loop_radius is None


@pytest.mark.parametrize("form", ["integral", "plain"])
def test_apc_adapting_the_preview_gains_has_the_fixed_design_s_radius(form: str) -> None:
    # adapt="preview": the feedback gains never move, so the loop's own dynamics are the fixed
    # design's (second route: the fixed design's radius, and by hand for the integral form)
    model = "tracking" if form == "integral" else "nominal"
    heavy = pc.models.servomechanism(inertia_load=0.5)
    for plant in (SERVO, heavy):
        apc = pc.design_apc(SERVO, **DESIGN, form=form, Gamma=0.05, error_model=model)
        fixed = pc.design_preview(SERVO, **DESIGN, form=form)
        a = pc.simulate(plant, apc, STEP, on_divergence="flag")
        f = pc.simulate(plant, fixed, STEP, on_divergence="flag")
        assert a.closed_loop_radius == pytest.approx(f.closed_loop_radius, rel=1e-12)
        if form == "integral":
            assert a.closed_loop_radius == pytest.approx(hand_radius(plant, fixed), rel=1e-9)
        assert a.unstable == f.unstable
    # unstable on half the load inertia (radius 1.065): reported like the fixed loop's, raised by default
    with pytest.raises(pc.SimulationError):
        pc.simulate(heavy, pc.design_apc(SERVO, **DESIGN, Gamma=0.05), STEP)


def test_cli_simulate_exits_1_on_an_unstable_loop(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    from previewctl.cli import main

    # the CLI case: input gain -0.3 (nominal -1), 60 s: exited 0 with u peaking at 4.6e7
    path = tmp_path / "servo.toml"
    path.write_text('[system]\nmodel = "servo"\n[design]\nQ = 20\nR = 1\nhorizon = 7\ngamma = 27.36\n'
                    '[reference]\nkind = "step"\nvalue = 1.0\n[simulation]\nduration = 60.0\n'
                    "[plant]\ninput_gain = -0.3\n")
    assert main(["simulate", str(path), "--out", str(tmp_path / "out")]) == 1
    err = capsys.readouterr().err
    assert "simulation failed: servo.toml: the closed loop is unstable: spectral radius" in err
