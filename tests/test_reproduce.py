"""previewctl reproduce: end to end in a temporary folder, numbers checked against the library."""

from __future__ import annotations

import csv
import json
from pathlib import Path

import numpy as np
import pytest
from _helpers import run_cli

import previewctl as pc
from previewctl.adaptive.gain_rule import gamma_by_rule
from previewctl.reproduce import BenchmarkResult
from previewctl.reproduce.helicopter import FITTED, FITTED_PLANT, classical_numbers, run_helicopter
from previewctl.reproduce.servo import STEP_SAMPLE


@pytest.fixture(scope="module")
def servo_out(tmp_path_factory: pytest.TempPathFactory) -> Path:
    out = tmp_path_factory.mktemp("reproduce")
    proc = run_cli("reproduce", "servo", "--out", str(out))
    assert proc.returncode == 0, proc.stderr
    assert "servo: design/channel" in proc.stdout
    return out / "servo"


def test_servo_files(servo_out: Path) -> None:
    for name in ("metrics.json", "metrics.csv", "report.md", "figure2.png"):
        assert (servo_out / name).exists(), name
    rows = json.loads((servo_out / "metrics.json").read_text())
    # the paper's three designs, and the self-tuning controller as a row beyond the paper
    assert {r["design"] for r in rows} == {"adaptive", "preview", "apc", "self_tuning"}
    assert all(r["channel"] == "theta_L" for r in rows)
    with (servo_out / "metrics.csv").open() as fh:
        assert len(list(csv.DictReader(fh))) == len(rows)
    report = (servo_out / "report.md").read_text()
    assert "IAE convention" in report and "(3.456)" in report


def test_servo_preview_row_against_an_independent_run(servo_out: Path) -> None:
    # second route: design and simulate the classical preview controller here, by hand
    servo = pc.models.servomechanism()
    ctrl = pc.design_preview(servo, Q=20, R=1, horizon=7, gamma=27.36)
    r = np.zeros(200)
    r[STEP_SAMPLE:] = 1.0
    res = pc.simulate(servo, ctrl, r, fast=False)
    rows = {x["design"]: x for x in json.loads((servo_out / "metrics.json").read_text())}
    row = rows["preview"]
    # the paper's IAE convention: the sum over samples
    assert row["iae_sum"] == pytest.approx(np.abs(res.e[:, 0]).sum(), rel=1e-10)
    assert row["iae"] == pytest.approx(pc.step_metrics(res.t, res.y[:, 0], reference=r).iae, rel=1e-10)
    assert row["overshoot_pct"] == pytest.approx(100 * (res.y.max() - 1.0), rel=1e-9)
    assert row["peak_sample"] == int(np.argmax(res.y[:, 0]))
    # the paper's printed values beside ours
    assert row["paper_iae"] == 3.4556 and row["paper_overshoot_pct"] == 12.2
    # the self-tuning row: on the nominal plant nothing is learned, so it is the fixed design's run
    st = rows["self_tuning"]
    assert st["iae_sum"] == pytest.approx(np.abs(res.e[:, 0]).sum(), rel=1e-9)
    assert st["paper_iae"] is None


def test_usage_error() -> None:
    assert run_cli("reproduce", "boat").returncode == 2


@pytest.fixture(scope="module")
def heli_result() -> BenchmarkResult:
    return run_helicopter()


def test_helicopter_rows_and_plants(heli_result: BenchmarkResult) -> None:
    res = heli_result
    plants = {r.plant for r in res.rows}
    assert plants == {"linear", "nonlinear", "linear-physical", FITTED_PLANT}
    assert {r.channel for r in res.rows} == {"theta", "psi"}
    # the linear preview row against an independent simulation with the recorded gamma
    heli = pc.models.helicopter()
    gamma = res.choices["printed"]["gamma"]
    ctrl = pc.design_preview(heli, Q=20 * np.eye(2), R=np.eye(2), horizon=10, gamma=gamma)
    r = np.zeros((120, 2))
    r[10:] = [0.9, 0.5]
    sim = pc.simulate(heli, ctrl, r, start="positional")  # the rows are of the positional law
    row = next(x for x in res.rows if x.plant == "linear" and x.design == "preview" and x.channel == "psi")
    assert row.iae_sum == pytest.approx(np.abs(sim.e[:, 1]).sum(), rel=1e-10)
    # gamma follows the stated rule: the servo's margin over the no-preview minimum
    g0 = pc.minimal_gamma(heli, Q=20 * np.eye(2), R=np.eye(2), horizon=0)
    assert gamma == pytest.approx(res.choices["gamma_margin"] * g0, rel=1e-12)
    assert res.choices["gamma_margin"] == pytest.approx(27.36 / 24.5914, rel=1e-4)


def test_helicopter_fitted_rows(heli_result: BenchmarkResult) -> None:
    rows = [r for r in heli_result.rows if r.plant == FITTED_PLANT]
    assert {r.design for r in rows} == {"adaptive", "preview", "apc", "self_tuning"}
    # the classical row is the fit's own computation (tests/test_helicopter_fit.py checks that one by hand)
    n = classical_numbers(FITTED.variant, FITTED.discretization, FITTED.q, FITTED.r)
    for c, ch in enumerate(("theta", "psi")):
        row = next(r for r in rows if r.design == "preview" and r.channel == ch)
        assert row.iae_sum == pytest.approx(n.iae[c], rel=1e-12)
        assert row.settling_sample == pytest.approx(n.settling[c], rel=1e-12)
        assert row.paper["iae"] == {"theta": 2.2628, "psi": 1.0922}[ch]  # Tables 2-3
    # APC runs the paper's law with Gamma by the servo's rule, on the fitted plant
    model = pc.models.helicopter(variant=FITTED.variant, discretization=FITTED.discretization)
    Q, R = np.diag(FITTED.q), np.diag(FITTED.r)
    r = np.zeros((120, 2))
    r[10:] = [0.9, 0.5]
    paper = {"law": "paper", "projection": "gains", "projection_fraction": 1.0, "step": 1.0}  # PAPER_APC, by hand
    apc0 = pc.design_apc(model, Q=Q, R=R, horizon=10, Gamma=0.0, **paper)
    g = gamma_by_rule(apc0, pc.simulate(model, apc0, r))
    choice = heli_result.choices[FITTED_PLANT]
    assert choice["Gamma_apc"] == pytest.approx(g, rel=1e-12)
    sim = pc.simulate(model, pc.design_apc(model, Q=Q, R=R, horizon=10, Gamma=g, **paper), r)
    row = next(x for x in rows if x.design == "apc" and x.channel == "theta")
    assert row.iae_sum == pytest.approx(np.abs(sim.e[:, 0]).sum(), rel=1e-10)
    # the self-tuning controller starts from the true plant: on it, it stays the classical design
    st = next(x for x in rows if x.design == "self_tuning" and x.channel == "psi")
    assert st.iae_sum == pytest.approx(n.iae[1], rel=1e-3)
    assert "3 free weights" in choice["fitted"] and "4 printed numbers" in choice["fitted"]
