"""The report's figures, read back from their axes: units on every axis, ECDFs over all cases that end at the
fraction that finished, a stability view over every sampled parameter, the worst cases with their input."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
from _campaign import servo

pytest.importorskip("pyarrow")
pytest.importorskip("matplotlib")

from previewctl.campaign import parse_campaign, read_cases, run_campaign, summarize, write_report
from previewctl.campaign.report import (
    _channel_units,
    _plan,
    ecdf_figure,
    parameter_label,
    stability_figure,
    worst_figure,
)
from previewctl.campaign.store import read_info

NAMES = ["iae", "settling_time", "max_abs_u", "u_energy", "overshoot_pct"]


@pytest.fixture(scope="module")
def store(tmp_path_factory: pytest.TempPathFactory) -> Path:
    # a tight input limit: some cases settle, some do not (a limit cycle or a slow crawl), and the
    # oracle H-infinity design at gamma = 9 on each plant fails for part of them (design_failed)
    raw = servo(campaign={"samples": 8}, saturation={"u_min": -1.2, "u_max": 1.2},
                metrics={"names": NAMES, "worst": 1})
    raw["design"] = [raw["design"][0],
                     {"name": "oracle", "kind": "preview", "on": "plant", "Q": 20, "R": 1, "horizon": 7, "gamma": 9.0}]
    raw["plant"]["input_gain"] = {"dist": "uniform", "low": -1.3, "high": -0.7}
    root = tmp_path_factory.mktemp("report")
    run_campaign(parse_campaign(raw), root, execution="process")
    return root


def test_ecdf_curves_end_at_the_fraction_that_finished_and_axes_have_units(store: Path) -> None:
    table = read_cases(store)
    rows = table.to_pylist()
    plan = _plan(read_info(store))[0]
    assert _channel_units(plan) == ("rad", "units of u")  # the servo's output theta_L is in rad
    fig = ecdf_figure(table, NAMES, _channel_units(plan))
    labels = [ax.get_xlabel() for ax in fig.axes]
    assert labels == ["iae [rad·s]", "settling_time [s]", "max_abs_u [units of u]", "u_energy [units of u²·s]",
                      "overshoot_pct [%]"]
    assert all(ax.get_ylabel() == "fraction of all cases [-]" for ax in fig.axes)
    ends = []
    for ax, m in zip(fig.axes, NAMES, strict=True):
        for line in ax.get_lines():
            design = line.get_label().split(":")[0]
            mine = [r for r in rows if r["design"] == design]
            ok = {"ok"} if m == "settling_time" else {"ok", "unsettled"}
            finished = sum(r["status"] in ok and np.isfinite(r[m]) for r in mine)  # counted from the rows
            if finished:
                assert line.get_ydata()[-1] == pytest.approx(finished / len(mine))
                ends.append(finished / len(mine))
    assert min(ends) < 1.0  # the campaign has cases that did not finish: the curves show it


def test_stability_view_covers_every_sampled_parameter(store: Path) -> None:
    table = read_cases(store)
    plan = _plan(read_info(store))[0]
    fig = stability_figure(table, ["plant.stiffness", "plant.inertia_load", "plant.input_gain"], plan)
    # the servo is normalized (docs/models.md): its parameters have no unit
    assert [ax.get_xlabel() for ax in fig.axes] == ["plant.stiffness [-]", "plant.inertia_load [-]",
                                                    "plant.input_gain [-]"]
    assert fig.axes[0].get_ylabel() == "stable fraction of the cases [-]"
    # each curve's points are stable fractions of their bins: the mean over the bins weighted by their
    # counts is the design's stable fraction (bins of equal counts: a plain mean up to ties)
    rows = table.to_pylist()
    for line in fig.axes[0].get_lines():
        design = line.get_label()
        stable = np.mean([r["status"] == "ok" for r in rows if r["design"] == design])
        assert np.nanmean(line.get_ydata()) == pytest.approx(stable, abs=0.15)


def test_worst_cases_show_the_input_and_never_settling_cases_say_so(store: Path) -> None:
    path = write_report(store, worst=2)
    text = path.read_text()
    s = {x.design: x for x in summarize(store, worst=2)}
    rows = read_cases(store).to_pylist()
    unsettled = [r["case_id"] for r in rows if r["design"] == "hinf" and r["status"] == "unsettled"]
    assert unsettled, "the campaign should have unsettled cases"
    assert s["hinf"].worst["settling_time"][0] == (unsettled[0], float("inf"))
    assert f"{unsettled[0]}: not settled" in text
    for name in ("ecdf.png", "stability_map.png", "worst_cases.png"):
        assert (store / "figures" / name).stat().st_size > 1000
    from previewctl.campaign.report import _resimulate

    plan, params = _plan(read_info(store))
    cid = s["hinf"].worst["iae"][0][0]
    fig = worst_figure({("hinf", "iae"): [(cid, _resimulate(plan, cid, params[cid % plan.variants]))]}, "iae", plan)
    assert [ax.get_ylabel() for ax in fig.axes] == ["theta_L [rad]", "u [units of u]"]
    assert fig.axes[-1].get_xlabel() == "t [s]"
    u = fig.axes[1].get_lines()[0].get_ydata()
    assert np.abs(u).max() <= 1.2 + 1e-12  # the applied, saturated input
    assert sorted(line.get_ydata()[0] for line in fig.axes[1].get_lines()[1:]) == [-1.2, 1.2]  # the limits


def test_a_step_inside_the_first_preview_window_gives_no_start_warning(tmp_path: Path) -> None:
    # the step at 0.4 s lies in the first window (7 samples of 0.2 s): the fixed design's worst cases,
    # re-simulated by pc.simulate, start positional as the batch kernel ran them, without a warning
    # that asks for a start= the campaign file has no key for
    import warnings

    from previewctl.errors import PreviewStartWarning

    raw = servo(campaign={"samples": 2}, reference={"time": 0.4}, metrics={"names": ["iae"], "worst": 1})
    raw["design"] = [raw["design"][0]]
    run_campaign(parse_campaign(raw), tmp_path, execution="process")
    with warnings.catch_warnings():
        warnings.simplefilter("error", PreviewStartWarning)
        write_report(tmp_path, figures=False)
    import pyarrow.parquet as pq

    traces = pq.read_table(tmp_path / "worst" / "traces.parquet").to_pylist()
    row = read_cases(tmp_path).to_pylist()[traces[0]["case_id"]]
    e = np.abs(np.array([t["y"] - t["r"] for t in traces]))
    assert float(np.trapezoid(e, [t["t"] for t in traces])) == pytest.approx(row["iae"], rel=1e-8)


def _snapshot(fig: object) -> list[dict]:
    return [{"xlabel": ax.get_xlabel(), "ylabel": ax.get_ylabel(),
             "lines": [(ln.get_label(), np.asarray(ln.get_ydata(), dtype=float).copy()) for ln in ax.get_lines()]}
            for ax in fig.axes]  # type: ignore[attr-defined]


def test_the_figures_the_report_saves_have_units_and_curves_that_end_at_the_finished_fraction(
        store: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    # the figures as write_report saves them (captured at the save), not built here: every axis that
    # carries data has a label with a unit in brackets, the ECDF of every design ends at the fraction of
    # its cases that finished (counted here from the rows), below 1 for some, the stability map has an
    # axis per sampled parameter and a curve per design, the worst cases an output and an input panel
    import re

    from previewctl import _atomic

    saved: dict[str, list[dict]] = {}
    real = _atomic.savefig

    def record(fig, path, **kw):  # type: ignore[no-untyped-def]
        saved[Path(path).stem] = _snapshot(fig)
        return real(fig, path, **kw)

    monkeypatch.setattr(_atomic, "savefig", record)
    write_report(store, worst=1)
    assert set(saved) == {"ecdf", "stability_map", "worst_cases"}
    unit = re.compile(r"^\S.* \[[^\]]+\]$")
    for name, axes in saved.items():
        for ax in axes:
            assert unit.match(ax["xlabel"]) or (name == "worst_cases" and ax is not axes[-1]), (name, ax["xlabel"])
        assert unit.match(axes[0]["ylabel"]), (name, axes[0]["ylabel"])
    rows = read_cases(store).to_pylist()
    designs = list(dict.fromkeys(r["design"] for r in rows))
    ends = []
    for ax, m in zip(saved["ecdf"], NAMES, strict=True):
        curves = {label.split(":")[0]: y for label, y in ax["lines"]}
        assert set(curves) == set(designs), (m, list(curves))
        for d in designs:
            mine = [r for r in rows if r["design"] == d]
            ok = {"ok"} if m == "settling_time" else {"ok", "unsettled"}
            finished = sum(r["status"] in ok and np.isfinite(r[m]) for r in mine)
            y = curves[d]
            assert (y.size == 0 and finished == 0) or y[-1] == pytest.approx(finished / len(mine)), (m, d)
            ends.append(finished / len(mine))
    assert min(ends) < 1.0  # the oracle's failed designs and the unsettled cases are left out of the rise
    sampled = ["plant.stiffness", "plant.inertia_load", "plant.input_gain"]
    assert [ax["xlabel"] for ax in saved["stability_map"]] == [f"{c} [-]" for c in sampled]
    assert [label for label, _ in saved["stability_map"][0]["lines"]] == designs
    worst = saved["worst_cases"]
    assert [ax["ylabel"] for ax in worst] == ["theta_L [rad]", "u [units of u]"] * len(designs)
    assert worst[-1]["xlabel"] == "t [s]"


def test_parameter_labels_carry_the_units_of_every_model_and_signal() -> None:
    # the units of HelicopterParameters (Table 4, SI; its docstring), of the cart-table (zc in m), the
    # models' channel tables for the reference, the noise and an input disturbance; a ratio is [-]
    from types import SimpleNamespace

    import previewctl as pc

    def plan(plant: dict, nominal: object, **tables: object) -> SimpleNamespace:
        raw = servo(plant=plant, **tables)
        return SimpleNamespace(spec=parse_campaign(raw), nominal=nominal)

    heli = plan({"model": "helicopter", "J_p": {"dist": "uniform", "low": 0.045, "high": 0.055}},
                pc.models.helicopter())
    assert parameter_label("plant.J_p", heli) == "plant.J_p [kg·m²]"
    assert parameter_label("plant.hold_scale", heli) == "plant.hold_scale [-]"
    assert parameter_label("reference.value", heli) == "reference.value [rad]"  # theta, the first output
    assert parameter_label("reference.time", heli) == "reference.time [s]"
    walk = plan({"model": "cart_table", "dt": 0.005, "zc": {"dist": "uniform", "low": 0.7, "high": 0.9}},
                pc.walking.cart_table(zc=0.814, dt=0.005))
    assert parameter_label("plant.zc", walk) == "plant.zc [m]"
    assert parameter_label("noise.std", walk) == "noise.std [m]"
    A = [[0.9, 0.1], [0.0, 0.8]]
    mats = plan({"A": A, "B": [[0.0], [1.0]], "C": [[1.0, 0.0]], "dt": 0.1,
                 "perturbation": [{"matrix": "A", "entries": "nonzero", "mode": "absolute",
                                   "dist": "uniform", "low": -0.05, "high": 0.05}]},
                pc.DiscreteSystem(A, [[0.0], [1.0]], [[1.0, 0.0]], dt=0.1),
                disturbance={"kind": "input", "value": {"dist": "uniform", "low": 0.0, "high": 0.1}})
    assert parameter_label("plant.A[0,1]", mats) == "plant.A[0,1] [units of A[0,1]]"
    assert parameter_label("disturbance.value", mats) == "disturbance.value [units of u[0]]"
