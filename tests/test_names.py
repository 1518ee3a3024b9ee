"""Channel names and units on DiscreteSystem (issue 12): validation, python-control both ways, the models,
the TOML configuration, simulation results, CSV headers and figure labels.

References: python-control's own ``input_labels``, ``output_labels`` and ``state_labels`` of the same
model (``ct.ss(..., states=, inputs=, outputs=)``, ``ct.tf(..., inputs=, outputs=)``,
``ct.sample_system``), and the physical channels of the models as docs/models.md lists them.
"""

from __future__ import annotations

import pickle
from pathlib import Path

import control as ct
import numpy as np
import pytest
from _helpers import run_cli

import previewctl as pc
from previewctl import plots
from previewctl.config import ConfigError, parse_config
from previewctl.walking import cart_table

A2 = [[1.0, 0.1], [0.0, 1.0]]
B2 = [0.005, 0.1]
C2 = [1.0, 0.0]


def _cart(**kw: object) -> pc.DiscreteSystem:
    return pc.DiscreteSystem(A2, B2, C2, dt=0.1, **kw)  # type: ignore[arg-type]


# -- on the system ---------------------------------------------------------------------------------
def test_names_units_and_labels() -> None:
    model = _cart(states=["pos", "vel"], inputs="force", outputs=["pos"],
                units={"pos": "m", "vel": "m/s", "force": "N"})
    assert model.state_names == ("pos", "vel") and model.input_names == ("force",)
    assert model.output_labels == ["pos"] and model.state_labels == ["pos", "vel"]
    assert dict(model.units) == {"pos": "m", "vel": "m/s", "force": "N"}
    with pytest.raises(TypeError):
        model.units["pos"] = "km"  # type: ignore[index]
    assert _cart(states=np.array(["p", "v"])).state_names == ("p", "v")  # numpy strings become str
    assert type(_cart(states=np.array(["p", "v"])).state_names[0]) is str
    bare = _cart()
    # unnamed groups read as python-control's generic names
    assert (bare.state_names, bare.input_names, bare.output_names) == (None, None, None)
    assert (bare.state_labels, bare.input_labels, bare.output_labels) == (["x[0]", "x[1]"], ["u[0]"], ["y[0]"])
    assert bare.disturbance_labels == [] and dict(bare.units) == {}


@pytest.mark.parametrize(
    ("kw", "error", "match"),
    [
        ({"states": ["a"]}, pc.ShapeError, r"states must have 2 names \(one per channel\), got 1: \['a'\]"),
        ({"inputs": ["u", "v"]}, pc.ShapeError, r"inputs must have 1 names"),
        ({"states": ["a", "a"]}, ValueError, r"states must be distinct: 'a' is both states\[0\] and states\[1\]"),
        ({"outputs": [3]}, TypeError, r"outputs must be strings, got int 3"),
        ({"outputs": [""]}, ValueError, r"outputs\[0\] is an empty name"),
        ({"inputs": 7}, TypeError, r"inputs must be a list of 1 strings"),
        ({"disturbances": ["d"]}, pc.ShapeError, r"disturbances must have 0 names"),
        ({"units": {"q": "m"}}, ValueError, r"units: 'q' is not a channel of the system; the channels are x\[0\]"),
        ({"units": {"u[0]": 3}}, TypeError, r"units\['u\[0\]'\] must be a string"),
        ({"units": ["m"]}, TypeError, r"units must be a mapping of channel name to unit"),
    ],
)
def test_bad_names_are_named(kw: dict, error: type, match: str) -> None:
    with pytest.raises(error, match=match):
        _cart(**kw)


def test_equality_is_identity_and_repr_shows_names() -> None:
    # equality and hashing stay by identity (eq=False): names never change how systems compare
    a, b = _cart(outputs=["pos"]), _cart(outputs=["pos"])
    assert a != b and a == a and len({a, b}) == 2
    assert repr(a) == "DiscreteSystem(n=2, m=1, p=1, l=0, dt=0.1, outputs=['pos'])"
    assert repr(_cart()) == "DiscreteSystem(n=2, m=1, p=1, l=0, dt=0.1)"


def test_with_names_and_with_matrices_keep_or_drop_them() -> None:
    model = _cart(states=["pos", "vel"], inputs=["force"], outputs=["pos"], units={"pos": "m", "force": "N"})
    renamed = model.with_names(inputs=["F"], units={"F": "kN"})
    assert renamed.input_names == ("F",) and renamed.state_names == ("pos", "vel")
    assert dict(renamed.units) == {"pos": "m", "F": "kN"}  # the unit of the old name went with it
    np.testing.assert_array_equal(renamed.A, model.A)
    scaled = model.with_matrices(B=0.5 * model.B)
    assert scaled.names() == model.names()
    bigger = model.with_matrices(A=np.eye(3), B=np.ones(3), C=np.ones((1, 3)))
    # a new state dimension drops the state names; "pos" keeps its unit as the output's
    assert bigger.state_names is None and bigger.output_names == ("pos",) and dict(bigger.units) == {
        "pos": "m", "force": "N"}


def test_pickle_keeps_names_units_and_read_only_matrices() -> None:
    model = pc.models.helicopter()
    back = pickle.loads(pickle.dumps(model))
    assert back.names() == model.names() and dict(back.units) == dict(model.units)
    assert not back.A.flags.writeable
    np.testing.assert_array_equal(back.B, model.B)


# -- python-control both ways ---------------------------------------------------------------------------
def test_to_control_carries_the_names_to_python_controls_labels() -> None:
    E = [[0.0], [1.0]]
    model = pc.DiscreteSystem(A2, B2, C2, None, E, dt=0.1, states=["pos", "vel"], inputs=["force"],
                            outputs=["pos"], disturbances=["wind"])
    ss = model.to_control()
    assert ss.input_labels == ["force", "wind"]
    assert ss.output_labels == ["pos"] and ss.state_labels == ["pos", "vel"]
    back = pc.DiscreteSystem.from_control(ss, disturbance_inputs=[1])
    assert back.names() == model.names()
    np.testing.assert_array_equal(back.E, model.E)
    # unnamed: python-control's generic labels out, no names back in
    bare = _cart().to_control()
    assert (bare.input_labels, bare.output_labels, bare.state_labels) == (["u[0]"], ["y[0]"], ["x[0]", "x[1]"])
    assert pc.DiscreteSystem.from_control(bare).names() == _cart().names()


def test_from_control_reads_python_controls_labels() -> None:
    ss = ct.ss(A2, [[0.005], [0.1]], [[1.0, 0.0]], 0, 0.1, states=["p", "v"], inputs=["F"], outputs=["y_p"])
    model = pc.DiscreteSystem.from_control(ss)
    assert model.state_labels == ss.state_labels and model.input_labels == ss.input_labels
    assert model.output_labels == ss.output_labels
    # a continuous state-space model: the sampled (zero-order hold) state is the same state
    cont = ct.ss([[0.0, 1.0], [0.0, -2.0]], [[0.0], [2.0]], [[1.0, 0.0]], 0, states=["theta", "omega"],
                 inputs=["v"], outputs=["theta"])
    motor = pc.DiscreteSystem.from_control(cont, dt=0.01, units={"theta": "rad", "omega": "rad/s", "v": "V"})
    assert motor.state_labels == cont.state_labels and motor.output_labels == ["theta"]
    assert motor.units["omega"] == "rad/s"
    # keywords override the model's names
    assert pc.DiscreteSystem.from_control(ss, outputs=["pos"]).output_names == ("pos",)


def test_transfer_function_names_and_no_state_names() -> None:
    G = ct.tf([1.0], [0.5, 1.0, 0.0], inputs="v", outputs="theta")
    model = pc.DiscreteSystem.from_control(G, dt=0.01)
    # the names python-control itself keeps when it samples the transfer function
    Gd = ct.sample_system(G, 0.01)
    assert model.input_labels == Gd.input_labels == ["v"] and model.output_labels == Gd.output_labels == ["theta"]
    assert model.state_names is None  # the realization is previewctl's: its states have no physical names
    mimo = ct.tf([[[1.0], [2.0]]], [[[1.0, 0.5], [1.0, 0.2]]], 0.1, inputs=["a", "b"], outputs=["y"])
    assert pc.DiscreteSystem.from_control(mimo).input_names == ("a", "b")


def test_models_round_trip_through_python_control() -> None:
    for model in (pc.models.servomechanism(), pc.models.helicopter(), cart_table(zc=0.8, dt=0.01)):
        ss = model.to_control()
        assert (ss.state_labels, ss.input_labels, ss.output_labels) == (
            model.state_labels, model.input_labels, model.output_labels)
        assert pc.DiscreteSystem.from_control(ss).names() == {**model.names(), "units": None}  # no units in ct


def test_the_models_carry_their_physical_names_and_units() -> None:
    # docs/models.md: the servo's state [theta_M, theta_L, w_M, w_L], output theta_L, normalized input
    servo = pc.models.servomechanism()
    assert servo.state_labels == ["theta_M", "theta_L", "w_M", "w_L"] and servo.output_labels == ["theta_L"]
    assert servo.units["theta_L"] == "rad" and servo.units["w_M"] == "rad/s" and "u" not in servo.units
    # the helicopter: state [theta, psi, theta', psi'], output [theta, psi], inputs the voltages
    for disc in ("zoh", "euler", "raw"):
        heli = pc.models.helicopter(discretization=disc)
        assert heli.output_labels == ["theta", "psi"] and heli.input_labels == ["dv_p", "dv_y"]
        assert heli.units["dv_p"] == "V" and heli.units["psi_dot"] == "rad/s"
    # the cart-table: [c, c', c''] in m, m/s, m/s^2, the jerk in m/s^3, the ZMP in m
    ct_ = cart_table(zc=0.8, dt=0.01)
    assert ct_.state_labels == ["c", "c_dot", "c_ddot"] and ct_.input_labels == ["jerk"]
    assert [ct_.units[k] for k in ("c", "c_dot", "c_ddot", "jerk", "zmp")] == ["m", "m/s", "m/s^2", "m/s^3", "m"]


def test_closed_loop_signals_carry_the_plants_names() -> None:
    servo = pc.models.servomechanism()
    cl = pc.design_preview(servo, Q=20, R=1, horizon=7).closed_loop()
    assert cl.system.input_labels == ["r_ahead_theta_L"]
    assert cl.system.output_labels == ["theta_L", "u", "e_theta_L"]
    assert (cl.loop.input_labels, cl.loop.output_labels) == (["u_in_u"], ["-u"])
    # python-control indexes the signals by these names
    assert cl.system.output_index == {"theta_L": 0, "u": 1, "e_theta_L": 2}
    # an output and an input of the same name: python-control's generic names instead
    same = pc.DiscreteSystem(A2, B2, C2, dt=0.1, inputs=["a"], outputs=["a"])
    cl2 = pc.design_preview(same, Q=1, R=1, horizon=2).closed_loop()
    assert cl2.system.output_labels == ["y[0]", "u[0]", "e[0]"] and cl2.system.input_labels == ["r_ahead_a"]


# -- simulation results, CSV and figures -------------------------------------------------------------
@pytest.fixture(scope="module")
def servo_run() -> pc.SimulationResult:
    servo = pc.models.servomechanism()
    return pc.simulate(servo, pc.design_preview(servo, Q=20, R=1, horizon=7), np.ones(40))


def test_results_carry_the_names_to_the_csv(servo_run: pc.SimulationResult, tmp_path: Path) -> None:
    res = servo_run
    assert res.output_names == ("theta_L",) and res.input_names == ("u",)
    assert res.label("y", 0) == "theta_L [rad]" and res.label("u", 0) == "u" and res.label("x", 3) == "w_L [rad/s]"
    res.to_csv(tmp_path / "run.csv")
    header = (tmp_path / "run.csv").read_text().splitlines()[0]
    assert header == "t,x_theta_M,x_theta_L,x_w_M,x_w_L,y_theta_L,u_u,r_theta_L,e_theta_L"
    # given names win; an unnamed run keeps the positional headers
    assert res.columns(outputs=["pos"])[5] == "y_pos"
    servo = pc.models.servomechanism()
    plant = pc.DiscreteSystem(servo.A, servo.B, servo.C, dt=servo.dt)
    bare = pc.simulate(plant, pc.design_preview(plant, Q=20, R=1, horizon=7), np.ones(10))
    assert bare.columns() == ["t", "x0", "x1", "x2", "x3", "y0", "u0", "r0", "e0"]
    assert bare.label("y", 0) is None


def test_names_come_from_the_design_model_then_the_plant() -> None:
    heli = pc.models.helicopter()
    ctrl = pc.design_preview(heli, Q=20, R=1, horizon=5)
    r = np.ones((30, 2))
    # a nonlinear plant has no names: the design model's label the run
    res = pc.simulate(pc.models.helicopter_nonlinear(), ctrl, r, start="rest")
    assert res.output_names == ("theta", "psi") and res.label("u", 1) == "dv_y [V]"
    # an unnamed design model on a named plant: the plant's
    bare = pc.DiscreteSystem(heli.A, heli.B, heli.C, dt=heli.dt)
    res2 = pc.simulate(heli, pc.design_preview(bare, Q=20, R=1, horizon=5), r, start="rest")
    assert res2.state_names == heli.state_names and res2.units["theta"] == "rad"


def test_python_api_figures_are_labelled_with_names_and_units(servo_run: pc.SimulationResult,
                                                             tmp_path: Path) -> None:
    fig = plots.plot_overview(servo_run, path=None)
    try:
        labels = [a.get_ylabel() for a in fig.axes]
        assert labels == ["theta_L [rad]", "error y - r: theta_L [rad]", "u"]
    finally:
        import matplotlib.pyplot as plt

        plt.close(fig)
    heli = pc.models.helicopter()
    ctrl = pc.design_preview(heli, Q=20, R=1, horizon=5)
    res = pc.simulate(heli, ctrl, np.ones((20, 2)), start="rest")
    fig = plots.plot_response(res, path=tmp_path / "response.png")
    assert [a.get_ylabel() for a in fig.axes] == ["theta [rad]", "psi [rad]"]
    fig = plots.plot_control(res, path=tmp_path / "control.png", input_labels=["Vp", "Vy"])  # given labels win
    assert [a.get_ylabel() for a in fig.axes] == ["Vp", "Vy"]
    fig = plots.plot_preview_gains(ctrl, path=tmp_path / "gains.png")
    assert [a.get_title() for a in fig.axes] == ["theta -> dv_p", "psi -> dv_p", "theta -> dv_y", "psi -> dv_y"]


# -- the TOML configuration ------------------------------------------------------------------------------
MATRICES = {"A": A2, "B": B2, "C": C2, "dt": 0.1}
DESIGN = {"Q": 10, "R": 1, "horizon": 5}


def test_config_names_reach_the_model() -> None:
    cfg = parse_config({"system": MATRICES | {"outputs": ["position"], "inputs": ["force"],
                                              "states": ["position", "velocity"],
                                              "units": {"position": "m", "force": "N"}},
                        "design": DESIGN})
    assert cfg.model.output_names == ("position",) and cfg.model.state_names == ("position", "velocity")
    assert cfg.outputs == ("position",) and cfg.inputs == ("force",)
    assert cfg.labels() == (["position [m]"], ["force [N]"])
    servo = parse_config({"system": {"model": "servo"}, "design": DESIGN})
    assert servo.model.state_names == ("theta_M", "theta_L", "w_M", "w_L")
    assert servo.labels() == (["theta_L [rad]"], ["u"])
    renamed = parse_config({"system": {"model": "servo", "outputs": ["load"]}, "design": DESIGN})
    assert renamed.labels() == (["load"], ["u"])  # a renamed channel loses the old name's unit
    bare = parse_config({"system": MATRICES, "design": DESIGN})
    assert (bare.outputs, bare.inputs, bare.model.output_names) == (("y0",), ("u0",), None)


@pytest.mark.parametrize(
    ("extra", "match"),
    [
        ({"states": ["a"]}, r"system.states: expected 2 names \(n = 2\)"),
        ({"outputs": ["a", "b"]}, r"system.outputs: expected 1 names"),
        ({"units": {"q": "m"}}, r"system.units: 'q' is not a channel"),
        ({"units": {"y[0]": 1}}, r"system.units: expected a table of channel name"),
        ({"units": "m"}, r"system.units: expected a table of channel name"),
        ({"states": ["a", "a"]}, r"system.states must be distinct"),
    ],
)
def test_config_name_errors(extra: dict, match: str) -> None:
    with pytest.raises(ConfigError, match=match):
        parse_config({"system": MATRICES | extra, "design": DESIGN})


def test_cli_simulation_csv_has_the_tomls_names(tmp_path: Path) -> None:
    cfg = tmp_path / "cart.toml"
    cfg.write_text(
        '[system]\nA = [[1.0, 0.1], [0.0, 1.0]]\nB = [0.005, 0.1]\nC = [1.0, 0.0]\ndt = 0.1\n'
        'states = ["position", "velocity"]\noutputs = ["position"]\ninputs = ["force"]\n'
        'units = { position = "m", force = "N" }\n'
        '[design]\nQ = 10\nR = 1\nhorizon = 5\n[reference]\nkind = "step"\nvalue = 1.0\ntime = 1.0\n'
        '[simulation]\nduration = 3.0\n'
    )
    out = tmp_path / "out"
    proc = run_cli("simulate", str(cfg), "--out", str(out))
    assert proc.returncode == 0, proc.stderr
    header = (out / "simulation.csv").read_text().splitlines()[0]
    assert header == "t,x_position,x_velocity,y_position,u_force,r_position,e_position"


def test_a_batch_carries_the_design_model_s_names(tmp_path: Path) -> None:
    # the same names as simulate gives one member's run (second route: pc.simulate)
    from previewctl.simulation import simulate_batch

    servo = pc.models.servomechanism()
    ctrl = pc.design_preview(servo, Q=20, R=1, horizon=7)
    r = np.ones(60)
    batch = simulate_batch([pc.models.servomechanism(stiffness=k) for k in (1.0, 1.5)], ctrl, r)
    one = pc.simulate(pc.models.servomechanism(stiffness=1.5), ctrl, r)
    member = batch.member(1)
    assert member.output_names == one.output_names == ("theta_L",)
    assert member.state_names == one.state_names and dict(member.units) == dict(one.units)
    assert batch.label("y", 0) == "theta_L [rad]"
    fig = plots.plot_batch(batch, path=tmp_path / "batch.png")
    assert fig.axes[0].get_ylabel() == "theta_L [rad]"
