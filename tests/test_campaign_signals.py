"""A campaign's [disturbance], its divergence bound (the library's "auto" rule, per case) and the
stability columns closed_loop_radius / unstable, each against pc.simulate of the same case (no Dask)."""

from __future__ import annotations

import warnings

import numpy as np
import pytest
from _campaign import direct, same_rows, servo, servo_designs

import previewctl as pc
from previewctl.campaign import make_plan, parse_campaign, run_serial
from previewctl.campaign.execute import plan_tasks
from previewctl.errors import ConfigError, NotAStepWarning

LQ = {"name": "lq", "kind": "preview", "Q": 20, "R": 1, "horizon": 7}
#: springs 5x stiffer than the design model's (1.25): the nominal LQ loop is unstable (radius 1.21)
UNSTABLE = {"model": "servo", "stiffness": {"dist": "grid", "values": [6.25]}}


def _step(steps: int, time: float, value: float = 1.0, dt: float = 0.2) -> np.ndarray:
    return np.where(np.arange(steps) * dt >= time - 1e-9 * dt, value, 0.0)


def _plain(**changes: object) -> dict:
    """servo() without noise and saturation (the direct runs below need neither)."""
    raw = servo(**changes)
    raw.pop("noise")
    raw.pop("saturation")
    return raw


# -- [disturbance] ----------------------------------------------------------------------------------
def test_an_input_disturbance_with_uncertain_size_and_time_equals_a_direct_simulate() -> None:
    # a load step at the plant input, its size and instant drawn per variant: each row equals pc.simulate
    # of the case with input_disturbance = the step of [disturbance] (the simulate config's meaning:
    # from the first sample at or after time), rebuilt here from the row's columns alone
    raw = servo(campaign={"samples": 6},
                disturbance={"kind": "input", "value": {"dist": "uniform", "low": -0.3, "high": 0.3},
                             "time": {"dist": "uniform", "low": 8.0, "high": 12.0}})
    rows = run_serial(parse_campaign(raw), task_size=4).to_pylist()
    designs = servo_designs()
    assert len(rows) == 12
    for row in rows:
        k0 = int(np.ceil(row["disturbance.time"] / 0.2 - 1e-9))
        w = np.zeros((101, 1))
        w[k0:] = row["disturbance.value"]
        res = direct(row, designs[row["design"]], input_disturbance=w)
        with warnings.catch_warnings():  # only the error integral is read here: a case that does not
            warnings.simplefilter("ignore", NotAStepWarning)  # settle warns that it is no settled step
            m = pc.step_metrics(res.t, res.y[:, 0], reference=res.r[:, 0])
        # ran to the end; "unstable" where the loop's radius (known for the fixed design and for APC,
        # whose feedback does not adapt) exceeds 1, as the direct run says
        assert row["status"] in (("unstable",) if res.unstable else ("ok", "unsettled"))
        assert row["iae"] == pytest.approx(m.iae, rel=1e-8)
        assert row["max_abs_u"] == pytest.approx(np.abs(res.u).max(), rel=1e-8)
    # the disturbance changes the runs: without it the same cases give other IAEs
    quiet = run_serial(parse_campaign(servo(campaign={"samples": 6}))).to_pylist()
    assert all(a["iae"] != b["iae"] for a, b in zip(quiet, rows, strict=True))


def test_a_previewed_disturbance_enters_through_E_and_is_previewed() -> None:
    # a double integrator with E = B (a previewed force), perturbed entry-wise; the design previews d
    # (options.preview_disturbance): each row equals pc.simulate with disturbance = the step series
    A = [[1.0, 0.1], [0.0, 1.0]]
    B = [[0.005], [0.1]]
    raw = _plain(campaign={"samples": 4, "sampling": "random"},
                 plant={"A": A, "B": B, "C": [[1.0, 0.0]], "E": B, "dt": 0.1,
                        "perturbation": [{"matrix": "B", "entries": [[1, 0]], "dist": "uniform",
                                          "low": -0.2, "high": 0.2}]},
                 design=[dict(LQ, options={"preview_disturbance": True})],
                 reference={"kind": "step", "time": 1.0},
                 disturbance={"kind": "previewed", "value": -0.5, "time": 6.0})
    raw["simulation"] = {"steps": 120}
    rows = run_serial(parse_campaign(raw)).to_pylist()
    nominal = pc.DiscreteSystem(A, B, [[1.0, 0.0]], E=B, dt=0.1)
    ctrl = pc.design_preview(nominal, Q=20, R=1, horizon=7, preview_disturbance=True)
    d = np.zeros((120, 1))
    d[60:] = -0.5  # 6.0 s at dt = 0.1
    for row in rows:
        Bi = [[0.005], [0.1 * (1 + row["plant.B[1,0]"])]]
        plant = pc.DiscreteSystem(A, Bi, [[1.0, 0.0]], E=B, dt=0.1)
        res = pc.simulate(plant, ctrl, _step(120, 1.0, dt=0.1), disturbance=d, on_divergence="flag")
        m = pc.step_metrics(res.t, res.y[:, 0], reference=res.r[:, 0])
        assert row["iae"] == pytest.approx(m.iae, rel=1e-8)


@pytest.mark.parametrize(
    ("table", "match"),
    [
        ({"kind": "input", "valeu": 1.0}, r"unknown key disturbance.valeu \(did you mean value\?\)"),
        ({"kind": "step", "value": 1.0}, r'disturbance.kind: expected one of "input", "previewed", got \'step\''),
        ({"kind": "input"}, r"disturbance.value: required"),
        ({"kind": "input", "value": 1.0, "time": -1.0}, r"disturbance.time: expected a non-negative number, got -1.0"),
        ({"kind": "input", "value": 1.0, "time": {"dist": "normal", "mean": 5.0, "std": 1.0}},
         r"disturbance.time: a time must stay >= 0; the normal distribution reaches -inf"),
        ({"kind": "input", "value": [1.0, 2.0]},
         r"disturbance.value: expected a number or a list of 1 numbers \(one per input, m = 1\), got \[1.0, 2.0\]"),
        ({"kind": "previewed", "value": 1.0}, r'disturbance.kind: "previewed" enters through E, and the plant has none'),
    ],
)
def test_bad_disturbance_tables_name_the_key(table: dict, match: str) -> None:
    with pytest.raises(ConfigError, match=match):
        make_plan(parse_campaign(servo(disturbance=table)))


# -- the divergence bound -------------------------------------------------------------------------
def test_the_default_bound_is_the_library_s_auto_rule_per_case() -> None:
    # springs 5x stiffer than the design model's: the nominal LQ loop is unstable and the runs blow up.
    # The set-point is drawn per case from 1e-3 to 1e2 besides a fixed load step of 0.1 at the input, so
    # "auto" (1e8 x the largest of |r| and |w_u|) differs per case and not in proportion to the state:
    # each row's divergence sample is the one pc.simulate(divergence_bound="auto") reports for its case,
    # whichever other cases share its batch (task sizes 1, 3 and 8); a batch-wide bound would give the
    # small set-points a later one
    raw = _plain(campaign={"samples": 8, "sampling": "random"}, plant=UNSTABLE,
                 reference={"kind": "step", "time": 2.0,
                            "value": {"dist": "discrete", "values": [1e-3, 1e-2, 1.0, 1e2]}},
                 disturbance={"kind": "input", "value": 0.1, "time": 4.0},
                 simulation={"duration": 300.0}, design=[LQ])
    spec = parse_campaign(raw)
    assert spec.divergence_bound == "auto"
    table = run_serial(spec, task_size=3)
    ctrl = pc.design_preview(pc.models.servomechanism(), Q=20, R=1, horizon=7)
    plant = pc.models.servomechanism(stiffness=6.25)
    w = np.where(np.arange(1501) >= 20, 0.1, 0.0)[:, None]
    ats, later = {}, 0
    for row in table.to_pylist():
        r = _step(1501, 2.0, row["reference.value"])
        res = pc.simulate(plant, ctrl, r, input_disturbance=w, on_divergence="flag")
        assert res.diverged and row["status"] == "diverged" and row["unstable"] is True
        assert row["diverged_at"] == res.diverged_at, row["case_id"]
        assert row["error"] == res.reason
        ats[row["reference.value"]] = row["diverged_at"]
        wide = pc.simulate(plant, ctrl, r, input_disturbance=w, on_divergence="flag", divergence_bound=1e10)
        later += wide.diverged_at > res.diverged_at
    assert len(set(ats.values())) >= 2 and later >= 1  # the premise: the bounds differ per case
    for size in (1, 8):
        assert same_rows(run_serial(spec, task_size=size), table) == []


def test_divergence_bound_takes_auto_or_a_positive_number() -> None:
    assert parse_campaign(servo(simulation={"duration": 20.0, "divergence_bound": 1e4})).divergence_bound == 1e4
    with pytest.raises(ConfigError, match=r'simulation.divergence_bound: expected "auto" or a positive number, '
                                          r"got -1.0"):
        parse_campaign(servo(simulation={"duration": 20.0, "divergence_bound": -1.0}))


# -- closed_loop_radius and unstable ----------------------------------------------------------------
def test_an_unstable_loop_too_short_to_blow_up_is_unstable_not_stable() -> None:
    # the same unstable loop (springs 5x stiffer) over 10 s only: the run stays far below the bound, and
    # the row says "unstable" with the closed loop's spectral radius > 1, as pc.simulate reports it; a
    # second route, the 300 s run above, shows the loop really blows up
    raw = _plain(campaign={"samples": 2}, plant=UNSTABLE,
                 simulation={"duration": 10.0}, design=[LQ])
    rows = run_serial(parse_campaign(raw)).to_pylist()
    ctrl = pc.design_preview(pc.models.servomechanism(), Q=20, R=1, horizon=7)
    plant = pc.models.servomechanism(stiffness=6.25)
    short = pc.simulate(plant, ctrl, _step(51, 2.0), on_divergence="flag")
    long = pc.simulate(plant, ctrl, _step(1501, 2.0), on_divergence="flag")
    assert not short.diverged and short.unstable and long.diverged
    for row in rows:
        assert row["status"] == "unstable" and row["unstable"] is True and row["stable"] is False
        assert row["closed_loop_radius"] == pytest.approx(short.closed_loop_radius, rel=1e-12)
        assert row["closed_loop_radius"] > 1 and row["diverged_at"] == -1
        assert "spectral radius" in row["error"]
        assert np.isfinite(row["iae"])  # the run reached its end: its metrics are kept


def test_rows_carry_the_radius_of_their_loop() -> None:
    # the spectral radius pc.simulate computes for the case's loop: the fixed design's, and APC's, whose
    # feedback gains do not adapt (adapt="preview": the loop of its LQ design); an adaptive law that
    # moves the feedback has no fixed loop (NaN), and is unstable only when it diverges
    raw = servo(campaign={"samples": 4})
    raw["design"].append({"name": "apc_all", "kind": "apc", "Q": 20, "R": 1, "horizon": 7, "Gamma": 0.01,
                          "options": {"adapt": "all", "error_model": "nominal"}})
    rows = run_serial(parse_campaign(raw)).to_pylist()
    designs = servo_designs()
    for row in rows:
        if row["design"] in designs:
            res = direct(row, designs[row["design"]])
            assert row["closed_loop_radius"] == pytest.approx(res.closed_loop_radius, rel=1e-12)
            assert row["unstable"] is bool(res.unstable)
            if row["design"] == "hinf":
                assert row["closed_loop_radius"] < 1 and row["unstable"] is False
        else:
            assert np.isnan(row["closed_loop_radius"]) and row["unstable"] is (row["status"] == "diverged")
    assert {r["design"] for r in rows} == {"hinf", "apc", "apc_all"}


# -- tasks ---------------------------------------------------------------------------------------
def test_auto_task_sizes_follow_the_design_kind() -> None:
    # task_size = "auto": 1024 cases of a design the batch kernels run (fixed, APC, and since issue 25
    # the self-tuning controller: one batch-kernel call), 20000 // steps cases of one run case by case
    # (the self-tuning controller from outputs, with an estimator; 101 samples: 198); a task never
    # mixes designs, and every case is in one task
    designs = [*servo()["design"], {"name": "st", "kind": "self_tuning", "Q": 20, "R": 1, "horizon": 7}]
    plan, _ = make_plan(parse_campaign(servo(campaign={"samples": 2100, "sampling": "random"}, design=designs)))
    assert plan.spec.task_size is None and [plan.task_size(i) for i in range(3)] == [1024, 1024, 1024]
    tasks = plan_tasks(plan, np.arange(plan.cases))
    assert [t.size for t in tasks] == [1024, 1024, 52] * 3
    assert all(np.unique(t // plan.variants).size == 1 for t in tasks)
    np.testing.assert_array_equal(np.concatenate(tasks), np.arange(plan.cases))
    fixed, _ = make_plan(parse_campaign(servo(execution={"task_size": 500})))
    assert fixed.task_size(1) == 500
    with pytest.raises(ConfigError, match=r'execution.task_size: expected "auto" or an integer >= 1, got 0'):
        parse_campaign(servo(execution={"task_size": 0}))
