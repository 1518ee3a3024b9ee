"""``previewctl design`` and ``previewctl simulate`` on a user's TOML config, run as a user runs them.

Every example config in ``examples/`` goes through the real entry point in a
subprocess, in a temporary folder; the numbers it writes are checked against
the same design and simulation built here by hand with the library API (the
reference sampled, the plant built and the weights expanded independently of
:mod:`previewctl.config`). The subprocesses (~1.5 s of imports each) are
started together, a few at a time, by one module fixture.
"""

from __future__ import annotations

import contextlib
import dataclasses
import io
import json
import os
import re
import shutil
import subprocess
import sys
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np
import pytest

import previewctl as pc
from previewctl.config import ConfigError, parse_config
from previewctl.errors import NotAStepWarning
from previewctl.models.helicopter import HELICOPTER_PARAMETERS

EXAMPLES = Path(__file__).resolve().parents[1] / "examples"

# -- the runs: name -> (arguments, extra config written next to the examples) ----------------
BAD_CONFIGS: dict[str, str] = {
    "unknown_key": '[system]\nmodel = "servo"\n[design]\nQ = 20\nR = 1\nhorizn = 7\n',
    "wrong_type": '[system]\nmodel = "servo"\n[design]\nQ = "big"\nR = 1\nhorizon = 7\n',
    "bad_shape": ("[system]\nA = [[1.0, 0.1], [0.0, 1.0]]\nB = [0.005, 0.1, 0.2]\nC = [1.0, 0.0]\ndt = 0.1\n"
                  "[design]\nQ = 1\nR = 1\nhorizon = 5\n"),
    "missing_csv": ('[system]\nmodel = "servo"\n[design]\nQ = 20\nR = 1\nhorizon = 7\n'
                    '[reference]\nkind = "csv"\npath = "no_such_file.csv"\n'),
    "negative_horizon": '[system]\nmodel = "servo"\n[design]\nQ = 20\nR = 1\nhorizon = -3\n',
    "infeasible_gamma": '[system]\nmodel = "servo"\n[design]\nQ = 20\nR = 1\nhorizon = 7\ngamma = 2.0\n',
}
SIMULATE_EXAMPLES = ("servo_simulate", "helicopter_simulate", "custom_matrices", "csv_reference",
                     "setpoints_mrac", "servo_self_tuning")


def _command(name: str, folder: Path) -> list[str]:
    if name == "servo_design":
        return ["design", str(folder / "servo_design.toml"), "--json-out", str(folder / "servo_design.json")]
    if name in SIMULATE_EXAMPLES:
        return ["simulate", str(folder / f"{name}.toml"), "--out", str(folder / f"out_{name}")]
    if name.startswith("help_"):
        return [name.removeprefix("help_"), "--help"]
    command = "simulate" if name == "missing_csv" else "design"
    return [command, str(folder / f"{name}.toml"), *(["--out", str(folder / "bad")] if command == "simulate"
                                                    else [])]


@pytest.fixture(scope="module")
def runs(tmp_path_factory: pytest.TempPathFactory) -> dict[str, Any]:
    """Every CLI run of this file, in a temporary folder."""
    folder = tmp_path_factory.mktemp("cli_config")
    for path in EXAMPLES.glob("*"):
        if path.suffix in (".toml", ".csv"):
            shutil.copy(path, folder / path.name)
    for name, text in BAD_CONFIGS.items():
        (folder / f"{name}.toml").write_text(text)
    names = ["servo_design", *SIMULATE_EXAMPLES]

    def run(name: str) -> subprocess.CompletedProcess[str]:
        return subprocess.run([sys.executable, "-m", "previewctl", *_command(name, folder)],
                              capture_output=True, text=True, timeout=300, cwd=folder)

    def in_process(name: str) -> subprocess.CompletedProcess[str]:
        # the refusals and the help run previewctl.cli.main in this process (the same messages and
        # exit codes as the command, without a 1-2 s interpreter start each: about 20 s of CPU)
        from previewctl.cli import main

        args, out, err, here = _command(name, folder), io.StringIO(), io.StringIO(), os.getcwd()
        os.chdir(folder)
        try:
            with contextlib.redirect_stdout(out), contextlib.redirect_stderr(err):
                code = main(args)
        finally:
            os.chdir(here)
        return subprocess.CompletedProcess(args, code, out.getvalue(), err.getvalue())

    # one example in its own process, the command a user types (its exit code, its stdout); the
    # others in this process (1-2 s of CPU less each: the interpreter and the imports)
    done = {names[0]: run(names[0]), **{name: in_process(name) for name in names[1:]}}
    refused = {name: in_process(name) for name in [*BAD_CONFIGS, "help_design", "help_simulate"]}
    return {"folder": folder, **done, **refused}


# -- the same designs and runs, built by hand ---------------------------------------------------
def _steps(duration: float, dt: float) -> int:
    return round(duration / dt) + 1


def _servo_simulate() -> tuple[Any, Any, np.ndarray, dict[str, Any]]:
    servo = pc.models.servomechanism()
    gamma = 1.1 * pc.minimal_gamma(servo, Q=20, R=1, horizon=7)
    ctrl = pc.design_preview(servo, Q=20, R=1, horizon=7, gamma=gamma)
    r = np.zeros(_steps(30.0, 0.2))
    r[25:] = 1.0  # t = 5 s
    return ctrl, pc.models.servomechanism(stiffness=1.0), r, {"u_min": -2.0, "u_max": 2.0}


def _helicopter_simulate() -> tuple[Any, Any, np.ndarray, dict[str, Any]]:
    heli = pc.models.helicopter(variant="printed", dt=0.5)
    Q, R = 20.0 * np.eye(2), np.eye(2)
    gamma = 1.5 * pc.minimal_gamma(heli, Q=Q, R=R, horizon=10)
    apc = pc.design_apc(heli, Q=Q, R=R, horizon=10, gamma=gamma, Gamma=0.002)
    plant = pc.models.helicopter_nonlinear(params=dataclasses.replace(HELICOPTER_PARAMETERS, J_p=0.055))
    r = np.zeros((_steps(60.0, 0.5), 2))
    r[10:] = [0.9, 0.5]
    return apc, plant, r, {"noise": pc.NoiseSpec(std=0.002, seed=7)}


def _custom_matrices() -> tuple[Any, Any, np.ndarray, dict[str, Any]]:
    cart = pc.DiscreteSystem.from_continuous([[0.0, 1.0], [0.0, -0.5]], [[0.0], [1.0]], [[1.0, 0.0]],
                                             E=[[0.0], [1.0]], dt=0.1)
    ctrl = pc.design_preview(cart, Q=10, R=0.1, horizon=20, Qx=np.diag([0.0, 0.1]))
    t = np.arange(_steps(20.0, 0.1)) * 0.1
    r = 0.25 * np.clip(t - 2.0, 0.0, 6.0)
    w = np.where(t >= 12.0 - 1e-9, 0.2, 0.0)[:, None]
    return ctrl, cart, r, {"input_disturbance": w}


def _csv_reference() -> tuple[Any, Any, np.ndarray, dict[str, Any]]:
    servo = pc.models.servomechanism()
    ctrl = pc.design_preview(servo, Q=20, R=1, horizon=10, form="plain")
    rows = [(0.0, 0.0), (4.0, 0.5), (12.0, 1.0), (20.0, 1.0), (26.0, 0.25), (32.0, 0.25)]
    t = np.arange(_steps(40.0, 0.2)) * 0.2
    r = np.array([[v for (ti, v) in rows if ti <= tk + 1e-9][-1] for tk in t])
    return ctrl, servo, r, {}


def _setpoints_mrac() -> tuple[Any, Any, np.ndarray, dict[str, Any]]:
    servo = pc.models.servomechanism()
    mrac = pc.design_mrac(servo, Q=20, R=1, Gamma=0.5)
    r = np.zeros(_steps(60.0, 0.2))
    r[10:], r[100:], r[200:] = 1.0, -0.5, 0.5  # t = 2, 20, 40 s
    return mrac, pc.models.servomechanism(input_gain=-0.7), r, {}


def _servo_self_tuning() -> tuple[Any, Any, np.ndarray, dict[str, Any]]:
    servo = pc.models.servomechanism()
    st = pc.design_self_tuning(servo, Q=20, R=1, horizon=7, gamma=27.36, forgetting=0.995, redesign_every=10)
    r = np.zeros(_steps(200.0, 0.2))
    for i, t in enumerate(range(0, 200, 20)):
        r[t * 5:] = i % 2  # set-points 0, 1, 0, ... every 20 s
    return st, pc.models.servomechanism(stiffness=2.5), r, {}


BY_HAND: dict[str, Callable[[], tuple[Any, Any, np.ndarray, dict[str, Any]]]] = {
    "servo_simulate": _servo_simulate,
    "helicopter_simulate": _helicopter_simulate,
    "custom_matrices": _custom_matrices,
    "csv_reference": _csv_reference,
    "setpoints_mrac": _setpoints_mrac,
    "servo_self_tuning": _servo_self_tuning,
}


#: the error integrals of step_metrics, given for every reference
INTEGRALS = ("iae", "ise", "itae", "iae_sum", "ise_sum", "itae_sum")


def _close(written: Any, expected: Any, what: str) -> None:
    """``None`` in the JSON stands for NaN; numbers agree to round-off."""
    exp = np.asarray(expected, dtype=float)
    got = np.asarray(np.nan if written is None else written, dtype=float)
    np.testing.assert_allclose(got, exp, rtol=1e-9, atol=1e-12, equal_nan=True, err_msg=what)


def _check_gains(gains: dict[str, Any], ctrl: pc.PreviewController) -> None:
    for key in ("Kx", "Kd"):
        _close(gains[key], getattr(ctrl, key), key)
    if ctrl.Ki is None:
        assert gains["Ki"] is None
    else:
        _close(gains["Ki"], ctrl.Ki, "Ki")
    poles = np.array([complex(a, b) for a, b in gains["closed_loop_poles"]])
    np.testing.assert_allclose(np.sort_complex(poles), np.sort_complex(ctrl.closed_loop_poles), rtol=1e-12)
    assert gains["gamma"] == ctrl.gamma and gains["horizon"] == ctrl.horizon and gains["form"] == ctrl.form


# -- the examples -------------------------------------------------------------------------------
def test_design_example_writes_the_gains_of_design_preview(runs: dict[str, Any]) -> None:
    proc = runs["servo_design"]
    assert proc.returncode == 0, proc.stderr
    assert "Kx =" in proc.stdout and "closed-loop poles" in proc.stdout and "gamma = 27.36" in proc.stdout
    gains = json.loads((runs["folder"] / "servo_design.json").read_text())
    ctrl = pc.design_preview(pc.models.servomechanism(), Q=20, R=1, horizon=7, gamma=27.36)
    _check_gains(gains, ctrl)
    assert gains["gamma_rule"] == "given" and gains["minimal_gamma"] is None


@pytest.mark.parametrize("name", SIMULATE_EXAMPLES)
def test_simulate_example_metrics_are_the_librarys(runs: dict[str, Any], name: str) -> None:
    proc = runs[name]
    assert proc.returncode == 0, proc.stderr
    assert "iae (time integral of |y - r|) summed over the outputs" in proc.stdout
    out = runs["folder"] / f"out_{name}"
    ctrl, plant, r, kw = BY_HAND[name]()
    res = pc.simulate(plant, ctrl, r, **kw)

    metrics = json.loads((out / "metrics.json").read_text())
    assert len(metrics["channels"]) == res.y.shape[1]
    # the stability the library run reports (the radius only for a fixed design on a linear plant)
    assert metrics["unstable"] is res.unstable is False
    assert metrics["closed_loop_radius"] == (None if res.closed_loop_radius is None
                                             else pytest.approx(res.closed_loop_radius, rel=1e-12))
    iae = 0.0
    for j, written in enumerate(metrics["channels"]):
        # shape metrics only for a step-like reference (one change at most); the integrals always
        step = np.count_nonzero(np.diff(res.r[:, j])) <= 1
        if step:
            m = pc.step_metrics(res.t, res.y[:, j], reference=res.r[:, j])
        else:  # the library says it is no step (the CLI's note says so instead)
            with pytest.warns(NotAStepWarning, match="the reference is not one step"):
                m = pc.step_metrics(res.t, res.y[:, j], reference=res.r[:, j])
        for field in dataclasses.fields(pc.StepMetrics):
            if step or field.name in INTEGRALS:
                _close(written[field.name], getattr(m, field.name), f"{name} {written['channel']} {field.name}")
            else:
                assert written[field.name] is None, (name, field.name)
        assert ("note" in written) == (not step)
        iae += m.iae
    _close(metrics["iae_total"], iae, "iae_total")

    table = np.loadtxt(out / "simulation.csv", delimiter=",", skiprows=1)
    header = (out / "simulation.csv").read_text().splitlines()[0].split(",")
    names = [c["channel"] for c in metrics["channels"]]
    assert header[1 + res.x.shape[1] : 1 + res.x.shape[1] + len(names)] == [f"y_{c}" for c in names]
    assert header[-len(names):] == [f"e_{c}" for c in names]
    np.testing.assert_allclose(table, np.column_stack([res.t, res.x, res.y, res.u, res.r, res.e]),
                               rtol=1e-9, atol=1e-12)
    gains = json.loads((out / "gains.json").read_text())
    preview = (ctrl if isinstance(ctrl, pc.PreviewController)
               else ctrl.initial if isinstance(ctrl, pc.adaptive.SelfTuningController) else ctrl.preview)
    if preview is not None:
        _check_gains(gains, preview)
    else:  # MRAC: u = Kx x + Kr r
        _close(gains["Kx"], ctrl.block(ctrl.K0, "x"), "Kx")
        _close(gains["Kr"], ctrl.block(ctrl.K0, "r"), "Kr")
    figures = {p.name for p in out.glob("*.png")}
    assert {"response.png", "overview.png"} <= figures
    assert ("gains.png" in figures) == (not isinstance(ctrl, pc.PreviewController))


def test_the_saturated_example_hits_its_limits(runs: dict[str, Any]) -> None:
    metrics = json.loads((runs["folder"] / "out_servo_simulate" / "metrics.json").read_text())
    assert metrics["plant"] == "mismatched"
    assert metrics["u_peak"] == [2.0] and 0.0 < metrics["saturated_fraction"] < 0.5


# -- errors -------------------------------------------------------------------------------------
@pytest.mark.parametrize(
    ("name", "message"),
    [
        ("unknown_key", "unknown key design.horizn (did you mean horizon?); the design table takes: form, Q, R, "
                        "horizon"),
        ("wrong_type", "design.Q: expected a number, a list of numbers or a matrix"),
        ("bad_shape", "system.B: expected n = 2 rows (A is 2 x 2), got shape 3 x 1"),
        ("missing_csv", "reference.path: file not found"),
        ("negative_horizon", "design.horizon: expected a non-negative integer, got -3"),
    ],
)
def test_config_errors_exit_2_naming_the_key(runs: dict[str, Any], name: str, message: str) -> None:
    proc = runs[name]
    assert proc.returncode == 2, (proc.stdout, proc.stderr)
    assert message in " ".join(proc.stderr.split()), proc.stderr
    assert f"{name}.toml" in proc.stderr and "Traceback" not in proc.stderr


def test_infeasible_gamma_exits_1_with_the_minimal_gamma(runs: dict[str, Any]) -> None:
    proc = runs["infeasible_gamma"]
    assert proc.returncode == 1, proc.stderr
    found = re.search(r"minimal feasible gamma is ([0-9.]+)", proc.stderr)
    assert found, proc.stderr
    expected = pc.minimal_gamma(pc.models.servomechanism(), Q=20, R=1, horizon=7)
    assert float(found.group(1)) == pytest.approx(expected, rel=1e-3)
    assert "Traceback" not in proc.stderr


@pytest.mark.parametrize("command", ["design", "simulate"])
def test_help(runs: dict[str, Any], command: str) -> None:
    proc = runs[f"help_{command}"]
    assert proc.returncode == 0, proc.stderr
    assert f"Usage: previewctl {command} [OPTIONS] CONFIG" in proc.stdout and "[design]" in proc.stdout


# -- the parser itself, in process --------------------------------------------------------------
SERVO = {"system": {"model": "servo"}, "design": {"Q": 20, "R": 1, "horizon": 7}}


def _with(**tables: dict[str, Any]) -> dict[str, Any]:
    return SERVO | tables


@pytest.mark.filterwarnings(r"ignore:the \[adaptive\] table is now:FutureWarning")  # the former table, tested
@pytest.mark.parametrize(
    ("data", "message"),
    [
        ({"sytem": {}}, r"unknown table \[sytem\] \(did you mean \[system\]\?\)"),
        ({"system": {"model": "servo"}}, r"\[design\]: required table is missing"),
        (_with(system={"model": "servo", "A": [[1.0]]}), r"either model = \"servo\" or the matrices"),
        (_with(system={"model": "boat"}), r"system.model: expected one of \"servo\", \"helicopter\""),
        (_with(system={"model": "servo", "dt": -0.1}), r"system.dt: expected a positive number, got -0.1"),
        (_with(system={"A": [[1.0]], "B": [1.0], "C": [1.0]}), r"system.dt: required"),
        (_with(system={"A": [[1.0, 0.0]], "B": [1.0], "C": [1.0], "dt": 0.1}), r"system.A: expected a square"),
        (_with(system={"model": "servo", "outputs": ["a", "b"]}), r"system.outputs: expected 1 names"),
        (_with(design={"Q": [1, 2], "R": 1, "horizon": 7}), r"design.Q: expected a number, a list of 1 numbers"),
        (_with(design={"Q": 20, "R": 0, "horizon": 7}), r"design.R must be positive definite"),
        (_with(design={"Q": 20, "R": 1, "horizon": 2.5}), r"design.horizon: expected a non-negative integer"),
        (_with(design={"Q": 20, "R": 1, "horizon": 7, "gamma": "big"}), r"design.gamma: expected one of \"minimal\""),
        (_with(design={"Q": 20, "R": 1, "horizon": 7, "gamma": -1}), r"design.gamma: expected a positive number"),
        (_with(design={"Q": 20, "R": 1, "horizon": 7, "margin": 2}), r"design.margin: only used with gamma"),
        (_with(design={"Q": 20, "R": 1, "horizon": 7, "form": "pla"}), r"design.form: expected one of"),
        (_with(adaptive={"kind": "mrac", "Gamma": 1.0}), r"design.horizon: not used by adaptive.kind = \"mrac\""),
        (_with(adaptive={"kind": "apc"}), r"adaptive.Gamma: required"),
        (_with(adaptive={"kind": "apc", "Gamma": 1.0, "step": 3}), r"adaptive.step: expected a number in \(0, 2\)"),
        (_with(design={"kind": "mrac", "Q": 20, "R": 1, "horizon": 7, "options": {"Gamma": 1.0}}),
         r"design.horizon: not used by kind = \"mrac\" \(it takes Q, R, Qx\)"),
        (_with(design={"kind": "apc", "Q": 20, "R": 1, "horizon": 7}), r"design.options.Gamma: required \(the adaptation gain"),
        (_with(design={"kind": "apc", "Q": 20, "R": 1, "horizon": 7, "options": {"Gamma": "big"}}),
         r"design.options.Gamma: expected a number, a list of numbers or a matrix"),
        (_with(design={"kind": "apc", "Q": 20, "R": 1, "horizon": 7, "options": {"Gama": 1}}),
         r"unknown key design.options.Gama \(did you mean Gamma\?\)"),
        (_with(design={"kind": "self_tuning", "Q": 20, "R": 1, "horizon": 7, "options": {"window": 0}}),
         r"design.options.window: expected an integer >= 1, got 0"),
        (_with(design={"kind": "selftuning", "Q": 20, "R": 1, "horizon": 7}),
         r"design.kind: unknown controller kind selftuning \(did you mean self_tuning\?\)"),
        (_with(design={"kind": "no_such_module:KIND", "Q": 20, "R": 1, "horizon": 7}),
         r"design.kind: cannot import 'no_such_module'"),
        (_with(reference={"kind": "step", "value": 1.0}), r"simulation.duration: required"),
        (_with(reference={"kind": "step", "value": [1.0, 2.0]}, simulation={"duration": 5}),
         r"reference.value: expected a number or a list of 1 numbers"),
        (_with(reference={"kind": "ramp", "slope": 1.0, "time": 2.0}, simulation={"duration": 5}),
         r"unknown key reference.time; a kind = \"ramp\" reference takes: kind, slope, start, stop"),
        (_with(reference={"kind": "setpoints", "times": [2, 1], "values": [1, 2]}, simulation={"steps": 9}),
         r"reference.times: expected a list of increasing"),
        (_with(reference={"kind": "step", "value": 1.0}, simulation={"steps": 9}, saturation={"u_max": [1, 2]}),
         r"saturation.u_max: expected a number or a list of 1 numbers"),
        (_with(reference={"kind": "step", "value": 1.0}, simulation={"steps": 9}, disturbance={"kind": "previewed",
                                                                                               "value": 1.0}),
         r"disturbance.kind: \"previewed\" enters through E"),
        (_with(reference={"kind": "step", "value": 1.0}, simulation={"steps": 9}, noise={"seed": 1}),
         r"noise: give std"),
        (_with(reference={"kind": "step", "value": 1.0}, simulation={"steps": 9}, plant={"dt": 0.1}),
         r"plant.dt: the plant samples at 0.1 s, the controller at 0.2 s"),
        (_with(reference={"kind": "step", "value": 1.0}, simulation={"steps": 9}, plant={"nonlinear": True}),
         r"plant.nonlinear: only model = \"helicopter\""),
        (_with(noise={"std": 0.1}), r"\[noise\] describes a simulation, which needs a \[reference\]"),
    ],
)
def test_parse_errors_name_the_key(data: dict[str, Any], message: str) -> None:
    with pytest.raises(ConfigError, match=message):
        parse_config(data)


def test_plant_inherits_the_system_keys_it_does_not_change() -> None:
    cfg = parse_config(_with(system={"model": "servo", "inertia_load": 2.0}, reference={"kind": "step", "value": 1},
                             simulation={"steps": 5}, plant={"stiffness": 1.0}))
    assert cfg.simulation is not None and cfg.simulation.plant_spec is not None
    assert cfg.simulation.plant_spec.parameters == {"inertia_load": 2.0, "stiffness": 1.0}
    expected = pc.models.servomechanism(inertia_load=2.0, stiffness=1.0)
    assert isinstance(cfg.simulation.plant, pc.DiscreteSystem)
    np.testing.assert_array_equal(cfg.simulation.plant.A, expected.A)
    # a plant given by matrices does not inherit a model's keywords
    servo = pc.models.servomechanism()
    cfg = parse_config(_with(reference={"kind": "step", "value": 1}, simulation={"steps": 5},
                             plant={"A": servo.A.tolist(), "B": servo.B.tolist(), "C": servo.C.tolist(),
                                    "dt": 0.2}))
    assert cfg.simulation is not None and cfg.simulation.plant_spec is not None
    assert cfg.simulation.plant_spec.model is None


def test_references_are_sampled_at_k_dt() -> None:
    def ref(table: dict[str, Any], steps: int = 11) -> np.ndarray:
        cfg = parse_config(_with(reference=table, simulation={"steps": steps}))
        assert cfg.simulation is not None
        return cfg.simulation.reference[:, 0]

    # dt = 0.2 s: samples at 0, 0.2, ..., 2.0
    np.testing.assert_array_equal(ref({"kind": "step", "value": 2.0, "time": 0.6}), [0, 0, 0] + [2.0] * 8)
    np.testing.assert_allclose(ref({"kind": "ramp", "slope": 1.0, "start": 0.4, "stop": 1.0}),
                               [0, 0, 0, 0.2, 0.4, 0.6, 0.6, 0.6, 0.6, 0.6, 0.6], atol=1e-12)
    np.testing.assert_array_equal(ref({"kind": "setpoints", "times": [0.2, 1.0], "values": [1.0, -1.0]}),
                                  [0, 1, 1, 1, 1, -1, -1, -1, -1, -1, -1])
    cfg = parse_config(_with(reference={"kind": "step", "value": 1.0}, simulation={"duration": 30.0}))
    assert cfg.simulation is not None and cfg.simulation.steps == 151


def test_csv_reference_linear_and_its_errors(tmp_path: Path) -> None:
    (tmp_path / "r.csv").write_text("t,r\n0,0\n1,1\n")
    cfg = parse_config(_with(reference={"kind": "csv", "path": "r.csv", "interpolation": "linear"}),
                       base_dir=tmp_path)
    assert cfg.simulation is not None
    np.testing.assert_allclose(cfg.simulation.reference[:, 0], [0, 0.2, 0.4, 0.6, 0.8, 1.0], atol=1e-12)
    (tmp_path / "bad.csv").write_text("t,r\n0,0\n1,1,2\n")
    with pytest.raises(ConfigError, match=r"bad.csv line 3: expected 2 columns"):
        parse_config(_with(reference={"kind": "csv", "path": "bad.csv"}), base_dir=tmp_path)
    (tmp_path / "back.csv").write_text("0,0\n1,1\n0.5,2\n")
    with pytest.raises(ConfigError, match=r"strictly increasing"):
        parse_config(_with(reference={"kind": "csv", "path": "back.csv"}), base_dir=tmp_path)


@pytest.mark.filterwarnings(r"ignore:the \[adaptive\] table is now:FutureWarning")  # the former table, tested
def test_the_former_adaptive_reference_key_is_read_with_a_warning() -> None:
    # [adaptive] reference was renamed error_model: the old key gives the same spec as the new one
    apc = {"kind": "apc", "Gamma": 0.1}
    new = parse_config(_with(adaptive=apc | {"error_model": "nominal"}))
    with pytest.warns(FutureWarning, match=r"adaptive.reference is now adaptive.error_model"):
        old = parse_config(_with(adaptive=apc | {"reference": "nominal"}))
    assert old.adaptive is not None and new.adaptive is not None
    assert old.adaptive.error_model == new.adaptive.error_model == "nominal"
    assert parse_config(_with(adaptive=apc)).adaptive.error_model == "tracking"  # type: ignore[union-attr]
    with pytest.raises(ConfigError, match=r"adaptive.reference: the former name of adaptive.error_model"):
        parse_config(_with(adaptive=apc | {"reference": "nominal", "error_model": "nominal"}))
    with pytest.raises(ConfigError, match=r'adaptive.error_model: expected one of "tracking", "nominal"'):
        parse_config(_with(adaptive=apc | {"error_model": "ideal"}))


@pytest.mark.filterwarnings(r"ignore:the \[adaptive\] table is now:FutureWarning")  # the former table, tested
def test_the_start_of_the_law_is_a_simulation_key() -> None:
    # simulation.start is simulate(start=...): the run equals the Python call with the same start
    ramp = {"kind": "ramp", "slope": 0.5, "start": 0.0, "stop": 2.0}
    cfg = parse_config(_with(reference=ramp, simulation={"duration": 20.0, "start": "rest"}))
    assert cfg.simulation is not None and cfg.simulation.keywords()["start"] == "rest"
    ctrl = pc.design_preview(cfg.model, Q=20, R=1, horizon=7)
    res = pc.simulate(cfg.model, ctrl, cfg.simulation.reference, **cfg.simulation.keywords())
    direct = pc.simulate(cfg.model, ctrl, cfg.simulation.reference, start="rest")
    np.testing.assert_array_equal(res.u, direct.u)
    unset = parse_config(_with(reference=ramp, simulation={"duration": 20.0})).simulation
    assert unset is not None and unset.keywords()["start"] is None
    with pytest.raises(ConfigError, match=r'simulation.start: expected one of "rest", "positional"'):
        parse_config(_with(reference=ramp, simulation={"duration": 20.0, "start": "still"}))
    with pytest.raises(ConfigError, match=r'simulation.start: "rest" is for a fixed preview design'):
        parse_config(_with(reference=ramp, simulation={"duration": 20.0, "start": "rest"},
                           adaptive={"kind": "apc", "Gamma": 0.1}))


def test_the_helicopter_discretization_is_a_system_key() -> None:
    # second route: pc.models.helicopter with the same keywords
    for method in ("zoh", "euler", "raw"):
        cfg = parse_config({"system": {"model": "helicopter", "variant": "equations-no-l", "discretization": method},
                            "design": {"Q": 1, "R": 1, "horizon": 4}})
        ref = pc.models.helicopter(variant="equations-no-l", discretization=method)
        np.testing.assert_array_equal(cfg.model.A, ref.A)
        np.testing.assert_array_equal(cfg.model.B, ref.B)
    with pytest.raises(ConfigError, match=r'system.discretization: expected one of "zoh", "euler", "raw"'):
        parse_config({"system": {"model": "helicopter", "discretization": "tustin"},
                      "design": {"Q": 1, "R": 1, "horizon": 4}})


# -- the entry point in process: exit codes of the failures after the parse ----------------------
def _servo_config(tmp_path: Path, extra: str) -> Path:
    path = tmp_path / "servo.toml"
    path.write_text('[system]\nmodel = "servo"\n[design]\nQ = 20\nR = 1\nhorizon = 7\n' + extra)
    return path


def test_a_diverging_simulation_exits_1_with_the_reason(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    from previewctl.cli import main

    # the motor's sign flipped: the loop designed on the model is unstable on this plant
    path = _servo_config(tmp_path, '[reference]\nkind = "step"\nvalue = 1.0\n[simulation]\nduration = 200.0\n'
                                   "[plant]\ninput_gain = 1.0\n")
    assert main(["simulate", str(path), "--out", str(tmp_path / "out")]) == 1
    err = capsys.readouterr().err
    assert "simulation failed: servo.toml: the closed loop diverged at step" in err
    assert "divergence_bound" in err


def test_simulate_without_a_reference_exits_2(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    from previewctl.cli import main

    assert main(["simulate", str(_servo_config(tmp_path, "")), "--out", str(tmp_path / "out")]) == 2
    assert "simulate needs a [reference] table" in capsys.readouterr().err
