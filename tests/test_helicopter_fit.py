"""The fit of the helicopter's classical rows (benchmarks/fit_helicopter.py) and the paper's ordering on it."""

from __future__ import annotations

import math
import re
from pathlib import Path

import numpy as np
import pytest
from _helpers import run_script

import previewctl as pc
from previewctl.reproduce.helicopter import (
    CLASSICAL_TARGETS,
    FITTED,
    ClassicalNumbers,
    apc_wins,
    classical_numbers,
)

SCRIPT = Path(__file__).resolve().parent.parent / "benchmarks" / "fit_helicopter.py"
R_CMD = np.zeros((120, 2))
R_CMD[10:] = [0.9, 0.5]  # the report's command: [theta, psi] = [0.9, 0.5] from sample 10


def _settling_sample(y: np.ndarray, final: float, band: float = 0.02) -> float:
    """Last exit from the 2 % band, linearly interpolated (stepinfo's definition), as a sample index."""
    dist = np.abs(y - final) / abs(final)
    k = int(np.flatnonzero(dist > band)[-1])
    return k + (dist[k] - band) / (dist[k] - dist[k + 1])


def test_targets_are_the_printed_tables() -> None:
    # Tables 2-3 of the paper, classical preview column: settling 19 / 16, IAE 2.2628 / 1.0922
    assert CLASSICAL_TARGETS == {"theta": (19.0, 2.2628), "psi": (16.0, 1.0922)}


def test_classical_numbers_against_an_independent_run() -> None:
    # second route: the LQ preview design simulated here, IAE summed and settling found by hand
    model = pc.models.helicopter(variant=FITTED.variant, discretization=FITTED.discretization)
    ctrl = pc.design_preview(model, Q=np.diag(FITTED.q), R=np.diag(FITTED.r), horizon=10)
    sim = pc.simulate(model, ctrl, R_CMD, start="positional")  # the recorded numbers start so
    n = classical_numbers(FITTED.variant, FITTED.discretization, FITTED.q, FITTED.r)
    np.testing.assert_allclose(n.iae, np.abs(sim.e).sum(axis=0), rtol=1e-12)
    for c, final in enumerate((0.9, 0.5)):
        assert n.settling[c] == pytest.approx(_settling_sample(sim.y[:, c], final), rel=1e-12)
        assert n.overshoot[c] == pytest.approx(max(0.0, 100 * (sim.y[:, c].max() / final - 1)), abs=1e-9)
    expected = [abs(n.settling[0] / 19 - 1), abs(n.iae[0] / 2.2628 - 1),
                abs(n.settling[1] / 16 - 1), abs(n.iae[1] / 1.0922 - 1)]
    np.testing.assert_allclose(n.errors, expected, rtol=1e-12)
    assert n.error == max(expected)


def test_objective_penalizes_overshoot_above_the_tolerance() -> None:
    # the stated objective: error + each point of overshoot above 0.5 %
    n = ClassicalNumbers((2.0, 0.1), (19.0, 16.0), (2.2628, 1.0922), 1.0, None, True)
    assert n.error == 0.0
    assert n.objective() == pytest.approx(1.5)
    assert n.objective(None) == 0.0
    assert n.objective(3.0) == 0.0


def test_a_failed_design_has_infinite_error() -> None:
    # a negative weight makes Q indefinite: the design raises, the fit sees an infinite error
    n = classical_numbers("printed", "raw", (-1.0, 1.0), (1.0, 1.0))
    assert not n.ok and math.isinf(n.error)


def test_fitted_error_is_what_is_recorded_and_a_local_minimum() -> None:
    n = classical_numbers(FITTED.variant, FITTED.discretization, FITTED.q, FITTED.r)
    assert n.error == pytest.approx(FITTED.error, abs=5e-4)
    assert max(n.overshoot) < 0.5  # the paper's "-" (the constrained fit)
    # no move of 0.02 decade, along a weight or in 12 random directions, does better than 1e-4
    # (the weights are recorded to 4 digits; the objective, a maximum, has kinks, hence the directions)
    w0 = np.log10([FITTED.q[0], FITTED.q[1], FITTED.r[1]])
    rng = np.random.default_rng(1)
    dirs = [*np.eye(3), *-np.eye(3), *(d / np.linalg.norm(d) for d in rng.normal(size=(12, 3)))]
    for d in dirs:
        w = 10.0 ** (w0 + 0.02 * d)
        moved = classical_numbers(FITTED.variant, FITTED.discretization, (w[0], w[1]), (1.0, w[2]))
        assert moved.objective() >= n.objective() - 1e-4


def test_fit_script_reproduces_the_fitted_weights() -> None:
    # the script's own search on the fitted reading (a coarse grid and Nelder-Mead) finds FITTED's error,
    # and weights that give FITTED's four numbers to 1 % (the valley is flat along the yaw weights, so the
    # weights themselves are not unique: docs/reproduction.md)
    out = run_script(SCRIPT, "--quick")
    m = re.search(r"fitted: variant='(\S+)' discretization='(\S+)' q=\(([\d.e+-]+), ([\d.e+-]+)\) "
                  r"r=\(1, ([\d.e+-]+)\) error=([\d.]+)", out)
    assert m, out
    assert (m[1], m[2]) == (FITTED.variant, FITTED.discretization)
    assert float(m[6]) == pytest.approx(FITTED.error, abs=2e-3)
    found = classical_numbers(FITTED.variant, FITTED.discretization, (float(m[3]), float(m[4])), (1.0, float(m[5])))
    recorded = classical_numbers(FITTED.variant, FITTED.discretization, FITTED.q, FITTED.r)
    np.testing.assert_allclose([*found.settling, *found.iae], [*recorded.settling, *recorded.iae], rtol=0.01)
    assert "Sensitivity of the best fit" in out


# -- the paper's ordering (APC better than classical preview), on the issue's reading ---------------
# Issue 15's outside study: "equations" B without l, raw, Q = diag(4.79, 3.20), R = I, LQ preview, h = 10.

ISSUE_Q, ISSUE_R = np.diag([4.79, 3.20]), np.eye(2)


@pytest.fixture(scope="module")
def issue_plant() -> tuple[pc.DiscreteSystem, pc.SimulationResult]:
    model = pc.models.helicopter(variant="equations-no-l", discretization="raw")
    return model, pc.simulate(model, pc.design_preview(model, Q=ISSUE_Q, R=ISSUE_R, horizon=10), R_CMD,
                              start="positional")


def _apc(model: pc.DiscreteSystem, Gamma: float, law: str) -> pc.SimulationResult:
    ctrl = pc.design_apc(model, Q=ISSUE_Q, R=ISSUE_R, horizon=10, Gamma=Gamma, law=law, projection="gains", projection_fraction=1.0, step=1.0)  # type: ignore[arg-type]
    return pc.simulate(model, ctrl, R_CMD, on_divergence="flag")


def test_issue_numbers_of_the_classical_row(issue_plant: tuple[pc.DiscreteSystem, pc.SimulationResult]) -> None:
    # the issue's outside computation: theta 0 % / 18.68 / 2.2453, psi 0.04 % / 16.28 / 1.0730, |u| <= 5.35 V;
    # ours agrees to 0.1 % (the IAE) -- a second, independent implementation
    n = classical_numbers("equations-no-l", "raw", (4.79, 3.20), (1.0, 1.0))
    np.testing.assert_allclose(n.settling, [18.68, 16.28], atol=0.01)
    np.testing.assert_allclose(n.iae, [2.2453, 1.0730], rtol=1e-3)
    assert n.overshoot[0] < 1e-9 and n.overshoot[1] == pytest.approx(0.04, abs=0.005)
    assert n.u_max == pytest.approx(5.35, abs=0.005)


@pytest.mark.parametrize("Gamma", [0.0045, 0.01, 0.04])
def test_apc_with_the_papers_law_beats_classical_in_the_issues_window(
    issue_plant: tuple[pc.DiscreteSystem, pc.SimulationResult], Gamma: float
) -> None:
    # the issue's claim (Gamma 0.0045-0.040): better theta and psi IAE and settling than classical preview
    model, classical = issue_plant
    assert apc_wins(_apc(model, Gamma, "paper"), classical)


def test_apc_outside_the_window_does_not_beat_classical(
    issue_plant: tuple[pc.DiscreteSystem, pc.SimulationResult],
) -> None:
    # a Gamma of 0.1 (about the size the servo's rule gives here) overshoots and settles later
    model, classical = issue_plant
    assert not apc_wins(_apc(model, 0.1, "paper"), classical)


def test_apc_with_the_normalized_law_never_beats_classical(
    issue_plant: tuple[pc.DiscreteSystem, pc.SimulationResult],
) -> None:
    # the issue's claim, over 21 log-spaced Gammas in [1e-4, 1]
    model, classical = issue_plant
    assert not any(apc_wins(_apc(model, float(g), "normalized"), classical) for g in np.geomspace(1e-4, 1.0, 21))


def test_mrac_does_not_move_on_the_nominal_plant(issue_plant: tuple[pc.DiscreteSystem, pc.SimulationResult]) -> None:
    # closed form: the reference model (12) is the nominal loop, so the model error and the update are zero;
    # the run with a large Gamma equals the run with Gamma = 0 (the issue: 2.37 / 1.18 against the paper's 8.50 / 4.85)
    model, _ = issue_plant
    runs = [pc.simulate(model, pc.design_mrac(model, Q=ISSUE_Q, R=ISSUE_R, Gamma=g), R_CMD) for g in (0.0, 1.0)]
    np.testing.assert_allclose(runs[1].y, runs[0].y, atol=1e-9)
    np.testing.assert_allclose(np.abs(runs[0].e).sum(axis=0), [2.37, 1.18], atol=0.01)


def test_a_column_scale_of_b_is_absorbed_by_the_weights() -> None:
    # closed form: "printed-no-l" is "printed" with its v_p column divided by l, so u_p(no-l) = l u_p and
    # (Q, diag(1, r)) on "printed" gives the outputs of (Q l^2, diag(1, r l^2)) on "printed-no-l" (all
    # weights times l^2, R_11 / l^2 -> 1): the fit cannot tell the two apart; only the voltages differ
    l2 = pc.models.HELICOPTER_PARAMETERS.l ** 2
    runs = []
    for variant, q, r in (("printed", (50.0, 20.0), (1.0, 0.5)), ("printed-no-l", (50.0 * l2, 20.0 * l2), (1.0, 0.5 * l2))):
        model = pc.models.helicopter(variant=variant, discretization="raw")  # type: ignore[arg-type]
        runs.append(pc.simulate(model, pc.design_preview(model, Q=np.diag(q), R=np.diag(r), horizon=10), R_CMD,
                                start="positional"))
    np.testing.assert_allclose(runs[1].y, runs[0].y, atol=1e-8)
    np.testing.assert_allclose(runs[1].u[:, 0], pc.models.HELICOPTER_PARAMETERS.l * runs[0].u[:, 0], atol=1e-8)
    np.testing.assert_allclose(runs[1].u[:, 1], runs[0].u[:, 1], atol=1e-8)


def test_the_psi_ordering_is_not_fixed_by_the_fit() -> None:
    # FITTED and the issue's weights fit the classical row equally well (both ~1-2 %), yet at Gamma = 0.01 APC's
    # psi IAE is higher than classical's at FITTED and lower at the issue's weights; theta IAE and both settling
    # samples improve at both (computed here, both routes through the library's designs and simulate)
    model = pc.models.helicopter(variant=FITTED.variant, discretization=FITTED.discretization)
    for (Q, R), psi_better in (((np.diag(FITTED.q), np.diag(FITTED.r)), False), ((ISSUE_Q, ISSUE_R), True)):
        c = pc.simulate(model, pc.design_preview(model, Q=Q, R=R, horizon=10), R_CMD, start="positional")
        a = pc.simulate(model, pc.design_apc(model, Q=Q, R=R, horizon=10, Gamma=0.01, law="paper", projection="gains", projection_fraction=1.0, step=1.0), R_CMD)
        iae_c, iae_a = np.abs(c.e).sum(axis=0), np.abs(a.e).sum(axis=0)
        assert iae_a[0] < 0.97 * iae_c[0]
        assert (iae_a[1] < iae_c[1]) == psi_better
        assert abs(iae_a[1] / iae_c[1] - 1) < 0.003  # psi IAE moves by less than 0.3 % either way
        assert classical_numbers(FITTED.variant, FITTED.discretization, (Q[0, 0], Q[1, 1]), (1.0, R[1, 1])).error < 0.02


def test_apc_with_the_rules_gamma_is_worse_than_classical_on_the_fitted_plant() -> None:
    # docs/reproduction.md: with the servo's rule for Gamma (about 0.086 here) APC loses on all four numbers
    from previewctl.adaptive.gain_rule import gamma_by_rule

    model = pc.models.helicopter(variant=FITTED.variant, discretization=FITTED.discretization)
    Q, R = np.diag(FITTED.q), np.diag(FITTED.r)
    apc0 = pc.design_apc(model, Q=Q, R=R, horizon=10, Gamma=0.0, law="paper", projection="gains", projection_fraction=1.0, step=1.0)
    g = gamma_by_rule(apc0, pc.simulate(model, apc0, R_CMD))
    assert 0.05 < g < 0.15
    a = classical_numbers(FITTED.variant, FITTED.discretization, FITTED.q, FITTED.r)  # the classical row
    run = pc.simulate(model, pc.design_apc(model, Q=Q, R=R, horizon=10, Gamma=g, law="paper", projection="gains", projection_fraction=1.0, step=1.0), R_CMD)
    iae = np.abs(run.e).sum(axis=0)
    assert iae[0] > 1.1 * a.iae[0] and iae[1] > 1.05 * a.iae[1]
    for c, final in enumerate((0.9, 0.5)):
        assert _settling_sample(run.y[:, c], final) > a.settling[c]
