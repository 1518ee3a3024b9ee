"""Adaptive designs in a campaign run batched (one simulate_batch per task), with the rows of the
case-by-case route (one pc.simulate per case: ``run_cases(..., one_by_one=True)``, the route of
earlier versions) to 1e-9, and the same statuses, divergence samples and errors."""

from __future__ import annotations

from typing import Any

import numpy as np
from _campaign import same_rows, servo

from previewctl.campaign import make_plan, parse_campaign
from previewctl.campaign.evaluate import run_cases
from previewctl.campaign.execute import plan_tasks

TOL = 1e-9


def _rows(raw: dict[str, Any], one_by_one: bool, task_size: int | None = None) -> Any:
    import pyarrow as pa

    plan, params = make_plan(parse_campaign(raw))
    tasks = plan_tasks(plan, np.arange(plan.cases, dtype=np.int64), task_size)
    return pa.concat_tables([run_cases(plan, ids, params[ids % plan.variants], one_by_one=one_by_one)
                             for ids in tasks])


def _same(a: Any, b: Any) -> None:
    assert a.column_names == b.column_names and a.num_rows == b.num_rows
    for name in a.column_names:
        x, y = a.column(name).to_pylist(), b.column(name).to_pylist()
        if name not in ("error",) and x and isinstance(next((v for v in x if v is not None), None), float):
            xa, ya = np.array(x, dtype=float), np.array(y, dtype=float)
            scale = np.maximum(np.abs(np.nan_to_num(ya)), 1.0)
            assert np.array_equal(np.isnan(xa), np.isnan(ya)), name
            ok = ~np.isnan(ya)
            assert np.all(np.abs(xa[ok] - ya[ok]) <= TOL * scale[ok]), (name, np.abs(xa - ya)[ok].max())
        else:
            assert x == y, name


ADAPTIVE = [
    {"name": "apc", "kind": "apc", "Q": 20, "R": 1, "horizon": 7, "Gamma": 0.01},
    {"name": "apc_fast", "kind": "apc", "Q": 20, "R": 1, "horizon": 7, "Gamma": 0.2, "options": {"law": "paper"}},
    {"name": "mrac", "kind": "mrac", "Q": 20, "R": 1, "Gamma": 0.01},
    {"name": "apc_oracle", "kind": "apc", "on": "plant", "Q": 20, "R": 1, "horizon": 7, "Gamma": 0.01},
]


def test_adaptive_designs_batched_give_the_case_by_case_rows() -> None:
    raw = servo(design=[servo()["design"][0], *ADAPTIVE],
                plant={"model": "servo", "stiffness": {"dist": "uniform", "low": 0.9, "high": 2.0},
                       "inertia_load": {"dist": "lognormal", "median": 1.0, "sigma": 0.15},
                       "input_gain": {"dist": "uniform", "low": -1.6, "high": -0.4}},
                campaign={"samples": 10})
    batched, cases = _rows(raw, False), _rows(raw, True)
    _same(batched, cases)
    status = batched.column("status").to_pylist()
    assert "ok" in status and len(set(status)) > 1  # some cases do not settle: the statuses are compared


def test_batched_adaptive_rows_do_not_depend_on_the_task_size() -> None:
    raw = servo(design=[ADAPTIVE[0], ADAPTIVE[2]], campaign={"samples": 14})
    whole = _rows(raw, False)
    for size in (3, 10):
        assert same_rows(whole, _rows(raw, False, task_size=size)) == []  # bitwise


def test_an_uncertain_reference_and_disturbance_with_adaptive_designs() -> None:
    raw = servo(design=[ADAPTIVE[0]], campaign={"samples": 9},
                reference={"kind": "step", "time": {"dist": "uniform", "low": 1.0, "high": 3.0}},
                disturbance={"kind": "input", "value": {"dist": "uniform", "low": -0.3, "high": 0.3},
                             "time": 10.0})
    _same(_rows(raw, False), _rows(raw, True))


def test_the_plants_of_a_task_built_at_once_are_the_plants_built_one_by_one() -> None:
    # Plan.plant_matrices (servo_variants: one stacked expm) against Plan.plant (servomechanism per
    # variant), with a timing mismatch (hold_scale) drawn and a fixed parameter
    raw = servo(plant={"model": "servo", "inertia_motor": 1.1,
                       "stiffness": {"dist": "uniform", "low": 0.9, "high": 2.0},
                       "input_gain": {"dist": "uniform", "low": -1.3, "high": -0.7},
                       "hold_scale": {"dist": "uniform", "low": 0.9, "high": 1.1}}, campaign={"samples": 20})
    plan, params = make_plan(parse_campaign(raw))
    rows = [plan.values(p) for p in params]
    mats = plan.plant_matrices(rows)
    assert mats is not None
    for i, values in enumerate(rows):
        one = plan.plant(values)
        for M, key in zip(mats, "ABCDE", strict=True):
            np.testing.assert_allclose(M[i], getattr(one, key), rtol=0, atol=1e-12)
    # the helicopter too, and a model without a vectorized constructor (the cart-table) case by case
    heli, heli_params = make_plan(parse_campaign(servo(
        plant={"model": "helicopter", "J_p": {"dist": "uniform", "low": 0.03, "high": 0.05},
               "c_y": {"dist": "uniform", "low": 0.005, "high": 0.01}},
        design=[{"name": "lq", "kind": "preview", "Q": 10, "R": 1, "horizon": 5}], reference={"kind": "step"},
        campaign={"samples": 6})))
    heli_rows = [heli.values(p) for p in heli_params]
    mats = heli.plant_matrices(heli_rows)
    assert mats is not None
    for i, values in enumerate(heli_rows):
        one = heli.plant(values)
        for M, key in zip(mats, "ABCDE", strict=True):
            np.testing.assert_allclose(M[i], getattr(one, key), rtol=0, atol=1e-12)
    cart, cart_params = make_plan(parse_campaign(servo(
        plant={"model": "cart_table", "zc": {"dist": "uniform", "low": 0.7, "high": 0.9}}, nominal={"zc": 0.8},
        design=[{"name": "lq", "kind": "preview", "Q": 10, "R": 1e-6, "horizon": 50}], reference={"kind": "step", "time": 0.5},
        simulation={"duration": 1.0}, campaign={"samples": 2})))
    assert cart.plant_matrices([cart.values(p) for p in cart_params]) is None
