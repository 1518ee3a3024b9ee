"""The rows of a campaign against an independent route, and their independence of the task size (no Dask)."""

from __future__ import annotations

import numpy as np
import pytest
from _campaign import SERVO, direct, same_rows, servo

import previewctl as pc
from previewctl.campaign import batch_metrics, parse_campaign, run_serial
from previewctl.errors import NotAStepWarning

METRIC_NAMES = SERVO["metrics"]["names"]


@pytest.mark.filterwarnings("ignore::previewctl.errors.NotAStepWarning")  # unsettled cases compared too
def test_every_row_equals_a_direct_simulate_of_its_case() -> None:
    # independent route: the plant built from the row's parameters with pc.models.servomechanism, the
    # designs with pc.design_preview / pc.design_apc on the nominal servo, pc.simulate with the row's seed,
    # the metrics by pc.step_metrics (stepinfo definitions). simulate_batch equals simulate to round-off.
    rows = run_serial(parse_campaign(servo()), task_size=5).to_pylist()
    nominal = pc.models.servomechanism()
    gamma = 1.2 * pc.minimal_gamma(nominal, Q=20, R=1, horizon=7)
    designs = {"hinf": pc.design_preview(nominal, Q=20, R=1, horizon=7, gamma=gamma),
               "apc": pc.design_apc(nominal, Q=20, R=1, horizon=7, Gamma=0.01)}
    assert len(rows) == 24
    for row in rows:
        assert row["gamma"] == (pytest.approx(gamma, rel=1e-12) if row["design"] == "hinf" else None) or (
            row["design"] == "apc" and np.isnan(row["gamma"]))
        res = direct(row, designs[row["design"]])
        m = pc.step_metrics(res.t, res.y[:, 0], reference=res.r[:, 0])
        expect = {
            "iae": m.iae, "ise": m.ise, "itae": m.itae, "iae_sum": m.iae_sum, "overshoot_pct": m.overshoot_pct,
            "undershoot_pct": m.undershoot_pct, "rise_time": m.rise_time, "settling_time": m.settling_time,
            "peak": m.peak, "max_abs_error": np.abs(res.e).max(), "final_abs_error": abs(res.e[-1, 0]),
            "max_abs_u": np.abs(res.u).max(), "u_energy": float(np.trapezoid(res.u[:, 0] ** 2, res.t)),
        }
        for key, value in expect.items():
            # interpolated crossing times amplify round-off where the response is flat: 1e-7 s
            tol = {"rise_time": 1e-7, "settling_time": 1e-7}.get(key, 0.0)
            assert row[key] == pytest.approx(value, rel=1e-8, abs=tol, nan_ok=True), (row["case_id"], key)
        # stable: the error over the last 10 % of the 101 samples (11) within 0.1 x max |r| = 0.1
        # unstable: the radius of the loop above 1 (known for the fixed design and for APC, whose
        # feedback gains do not adapt), from the direct run
        settled = bool(np.abs(res.e[-11:]).max() <= 0.1)
        status = "unstable" if res.unstable else ("ok" if settled else "unsettled")
        assert row["stable"] is (status == "ok") and row["status"] == status
        assert row["unstable"] is bool(res.unstable)
        assert row["diverged_at"] == -1 and np.isnan(row["divergence_time"])
    assert sum(r["stable"] for r in rows) >= 20  # most of these plants are tracked


@pytest.mark.parametrize("task_size", [1, 4, 9, 100])
def test_rows_do_not_depend_on_the_task_size(task_size: int) -> None:
    # bitwise: each case's row depends only on its variant and design (the batch kernel is fed groups
    # padded to one algorithm, the seeds come from the variant index)
    spec = parse_campaign(servo(campaign={"samples": 10}))
    assert same_rows(run_serial(spec, task_size=task_size), run_serial(spec, task_size=7)) == []


def test_a_design_that_fails_for_some_plants_is_reported_per_case() -> None:
    # the H-infinity design of each case's own plant (on = "plant") at gamma = 9: feasible for the stiff
    # springs, infeasible for soft ones (the minimal gamma falls as the stiffness grows); those cases are
    # rows with status "design_failed" and the reason, the others run
    raw = servo(campaign={"samples": 8, "sampling": "random"},
                plant={"model": "servo", "stiffness": {"dist": "grid", "values": [0.6, 3.0]}},
                design=[{"name": "oracle", "kind": "preview", "on": "plant", "Q": 20, "R": 1, "horizon": 7,
                         "gamma": 9.0}])
    rows = run_serial(parse_campaign(raw), task_size=3).to_pylist()
    g_soft = pc.minimal_gamma(pc.models.servomechanism(stiffness=0.6), Q=20, R=1, horizon=7)
    g_stiff = pc.minimal_gamma(pc.models.servomechanism(stiffness=3.0), Q=20, R=1, horizon=7)
    assert g_stiff < 9.0 < g_soft  # the premise, from the library's own bisection (11.9 and 6.4)
    for row in rows:
        if row["plant.stiffness"] == 0.6:
            assert row["status"] == "design_failed" and row["stable"] is None
            assert "InfeasibleGammaError" in row["error"] and np.isnan(row["iae"])
        else:
            assert row["status"] == "ok" and row["stable"] is True and np.isfinite(row["iae"])


def test_a_diverging_case_is_flagged_with_its_time() -> None:
    # the nominal H-infinity design on springs 4x stiffer diverges (the fixed design of the paper's
    # servo loses stability between 2.5 and 5 times the stiffness, docs/adaptation-scenarios.md);
    # the row's divergence time is the one simulate reports for the same case
    raw = servo(campaign={"samples": 2}, plant={"model": "servo", "stiffness": {"dist": "grid", "values": [5.0]}},
                noise={}, saturation={}, simulation={"duration": 200.0, "divergence_bound": 1e3},
                design=[{"name": "lq", "kind": "preview", "Q": 20, "R": 1, "horizon": 7}])
    raw.pop("noise")
    raw.pop("saturation")
    rows = run_serial(parse_campaign(raw)).to_pylist()
    ctrl = pc.design_preview(pc.models.servomechanism(), Q=20, R=1, horizon=7)
    r = np.where(np.arange(1001) * 0.2 >= 2.0, 1.0, 0.0)
    res = pc.simulate(pc.models.servomechanism(stiffness=5.0), ctrl, r, divergence_bound=1e3, on_divergence="flag")
    assert res.diverged
    for row in rows:
        assert row["status"] == "diverged" and row["stable"] is False
        assert row["diverged_at"] == res.diverged_at
        assert row["divergence_time"] == pytest.approx(res.diverged_at * 0.2)
        assert np.isnan(row["iae"])


@pytest.mark.parametrize(
    "design",
    [
        {"name": "mrac", "kind": "mrac", "Q": 20, "R": 1, "Gamma": 0.5},
        {"name": "st", "kind": "self_tuning", "Q": 20, "R": 1, "horizon": 7, "gamma": 27.36,
         "options": {"redesign_every": 20}},
    ],
)
def test_adaptive_kinds_equal_their_direct_run(design: dict) -> None:
    # MRAC and the self-tuning controller run one simulate per case: rebuilt here from the row
    raw = servo(campaign={"samples": 2}, design=[design])
    rows = run_serial(parse_campaign(raw)).to_pylist()
    nominal = pc.models.servomechanism()
    opts = design.get("options", {})
    if design["kind"] == "mrac":
        ctrl = pc.design_mrac(nominal, Q=20, R=1, Gamma=0.5)
    else:
        ctrl = pc.design_self_tuning(nominal, Q=20, R=1, horizon=7, gamma=27.36, **opts)
    for row in rows:
        res = direct(row, ctrl)
        m = pc.step_metrics(res.t, res.y[:, 0], reference=res.r[:, 0])
        assert row["status"] == "ok"
        assert row["iae"] == pytest.approx(m.iae, rel=1e-12)
        assert row["max_abs_u"] == pytest.approx(np.abs(res.u).max(), rel=1e-12)


def test_batch_metrics_of_two_outputs() -> None:
    # the helicopter-like two-output case: integrals summed over the channels, shapes the worst channel,
    # each channel as pc.step_metrics gives it
    rng = np.random.default_rng(3)
    t = np.arange(120) * 0.1
    r = np.stack([np.where(t >= 1.0, 1.0, 0.0), np.where(t >= 2.0, -0.5, 0.0)], axis=1)
    y = r * (1 - np.exp(-t))[:, None] + 0.01 * rng.standard_normal((120, 2))
    u = rng.standard_normal((120, 2))
    out = batch_metrics(t, y[None], r[None], u[None], ("iae", "overshoot_pct", "settling_time", "max_abs_u"), 0.02)
    # the noise (0.01) is the whole 2 % band of the -0.5 step: its last sample is no steady state
    with pytest.warns(NotAStepWarning, match=r"channel 1: the response has not settled"):
        m = pc.step_metrics(t, y, reference=r)
    assert out["iae"][0] == pytest.approx(m.iae.sum(), rel=1e-12)
    assert out["overshoot_pct"][0] == pytest.approx(m.overshoot_pct.max(), rel=1e-12)
    assert out["settling_time"][0] == pytest.approx(np.max(m.settling_time), rel=1e-12)
    assert out["max_abs_u"][0] == np.abs(u).max()
