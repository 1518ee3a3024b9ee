"""The constrained preview controller everywhere a design goes: campaign columns, limits on the figures,
its linear law (to_control) while no limit binds.

References: each campaign row rebuilt from its parameters and run by pc.simulate, its violations written
out here from the limits' definitions (max(u - upper, lower - u) at every sample) and its iterations read
from the run's own records; the figures' limit lines against the Constraints given; the linear law
against design_preview's to_control, by the frequency response of both systems (python-control).
"""

from __future__ import annotations

import numpy as np
import pytest

import previewctl as pc
from previewctl import kinds

SERVO = pc.models.servomechanism()
U_LIM, Y_HI = 1.0, 1.05


def _campaign() -> dict:
    return {
        "campaign": {"name": "constrained-columns", "seed": 5, "samples": 3},
        "plant": {"model": "servo", "stiffness": {"dist": "uniform", "low": 0.9, "high": 2.0}},
        "design": [
            {"name": "limited", "kind": "constrained", "Q": 20, "R": 1, "horizon": 7,
             "options": {"constraints": {"u": {"u": [-U_LIM, U_LIM]}, "y": {"theta_L": [-2.0, Y_HI]}}}},
            {"name": "free", "kind": "preview", "Q": 20, "R": 1, "horizon": 7},
        ],
        "reference": {"kind": "step", "time": 1.0},
        "simulation": {"duration": 16.0},
        "metrics": {"names": ["iae", "max_abs_u"], "worst": 1},
    }


def _direct(stiffness: float) -> tuple[pc.SimulationResult, float, float]:
    """The case on its own plant by pc.simulate: the run, its largest |u| over the limit and y over it."""
    ctrl = pc.design_constrained_preview(
        SERVO, Q=20, R=1, horizon=7,
        constraints=pc.Constraints(SERVO, u={"u": (-U_LIM, U_LIM)}, y={"theta_L": (-2.0, Y_HI)}))
    plant = pc.models.servomechanism(stiffness=stiffness)
    steps = 81
    r = np.where(np.arange(steps) * 0.2 >= 1.0, 1.0, 0.0)
    res = pc.simulate(plant, ctrl, r, steps=steps, on_divergence="flag")
    u_over = max(0.0, float(np.max(np.abs(res.u[:, 0]) - U_LIM)))
    y = res.y[1:, 0]  # y(0) is the initial state's: no input reaches it
    y_over = max(0.0, float(np.max(np.maximum(y - Y_HI, -2.0 - y))))
    return res, u_over, y_over


def test_a_campaign_of_a_constrained_design_records_its_violations_and_iterations(tmp_path) -> None:
    raw = _campaign()
    rows = pc.campaign.run_serial(raw).to_pydict()
    kind_cols = [c.name for c in kinds.get("constrained").columns]
    assert kind_cols == ["violation_hard", "violation_soft", "qp_iterations_max", "qp_iterations_mean",
                         "qp_cap_steps", "qp_softened_steps"]
    mine = [i for i, d in enumerate(rows["design"]) if d == "limited"]
    others = [i for i, d in enumerate(rows["design"]) if d == "free"]
    assert len(mine) == 3 and len(others) == 3
    for c in kind_cols:  # the preview kind declares none: its rows have no value
        assert all(np.isnan(rows[c][i]) for i in others)
    hard_y_violated = 0
    for i in mine:
        res, u_over, y_over = _direct(rows["plant.stiffness"][i])
        assert u_over <= 1e-8  # hard input limits hold on every plant
        assert rows["violation_hard"][i] == pytest.approx(max(u_over, y_over), abs=1e-12)
        assert rows["violation_soft"][i] == 0.0  # no soft limit
        it = res.extra["iterations"]
        assert rows["qp_iterations_max"][i] == it.max() and rows["qp_iterations_mean"][i] == pytest.approx(it.mean())
        assert rows["qp_cap_steps"][i] == np.count_nonzero(res.extra["status"] == 2) == 0
        assert rows["qp_softened_steps"][i] == np.count_nonzero(res.extra["status"] == 1)
        assert rows["qp_iterations_max"][i] >= 1  # the limits were active
        hard_y_violated += y_over > 1e-6
    # the controller plans on the nominal model: another stiffness leaves the hard output limit (its
    # steps softened, flagged), the nominal plant (stiffness 1.25) never does, every step optimal
    assert hard_y_violated >= 1
    nominal, _, y_over = _direct(1.25)
    assert y_over <= 1e-8 and not np.any(nominal.extra["status"])
    # the report shows them, per design, with what they mean
    run = pc.campaign.run_campaign(raw, tmp_path / "store")
    text = pc.campaign.write_report(run.store, figures=False).read_text()
    section = text.split("## The kinds' own columns")[1]
    worst = max(rows["violation_hard"][i] for i in mine)
    assert "| limited | violation_hard |" in section and f"{worst:.4g}" in section
    assert "| free |" not in section


def test_a_kind_column_may_not_take_a_metrics_name() -> None:
    col = kinds.Column("iae", "a clash", lambda d, r: 0.0)
    k = kinds.register(kinds.Kind("clash_probe", lambda s: None, bundle=(), columns=(col,)))
    raw = _campaign()
    raw["design"] = [{"name": "probe", "kind": "clash_probe"}]
    try:  # refused when the campaign is read, before anything runs
        with pytest.raises(pc.ConfigError, match=r"kind 'clash_probe' declares a column 'iae', the name of a metric"):
            pc.campaign.parse_campaign(raw)
    finally:
        kinds.unregister(k.name)
    with pytest.raises(ValueError, match=r"Column.name must be an identifier"):
        kinds.Column("two words", "", lambda d, r: 0.0)
    with pytest.raises(ValueError, match=r"columns must be distinct"):
        kinds.Kind("twice", lambda s: None, columns=(col, col))


# -- the linear law while no limit binds ---------------------------------------------------
def _freqresp(sys, w: np.ndarray) -> np.ndarray:
    import control

    return np.asarray(control.frequency_response(sys, w).complex)


@pytest.mark.parametrize("form", ["integral", "plain"])
@pytest.mark.parametrize("plant", ["servo", "mimo"])
def test_to_control_is_the_preview_law_where_no_limit_binds(form: str, plant: str) -> None:
    pytest.importorskip("control")
    if plant == "servo":
        sysm = SERVO
        cons = pc.Constraints(sysm, u={"u": (-0.5, 0.5)}, du={"u": (-0.2, 0.2)}, y={"theta_L": (-2.0, 2.0)})
        Q, R = 20.0, 1.0
    else:  # the helicopter: 2 inputs, 2 outputs
        sysm = pc.models.helicopter()
        cons = pc.Constraints(sysm, u={sysm.input_labels[0]: (-1.0, 1.0)}, y={sysm.output_labels[1]: (-3.0, 3.0)})
        Q, R = 20.0, 1.0
    ctrl = pc.design_constrained_preview(sysm, Q=Q, R=R, horizon=5, constraints=cons, form=form)
    ref = pc.design_preview(sysm, Q=Q, R=R, horizon=5, form=form)
    import warnings

    with warnings.catch_warnings():
        warnings.simplefilter("error")  # the rest point is inside every limit: no warning
        K, loop = ctrl.to_control(), ctrl.closed_loop()
    w = np.linspace(1e-3, np.pi / sysm.dt, 40)
    a, b = _freqresp(K, w), _freqresp(ref.to_control(), w)
    assert np.max(np.abs(a - b)) <= 1e-9 * max(1.0, np.max(np.abs(b)))
    c, d = _freqresp(loop.system, w), _freqresp(ref.closed_loop().system, w)
    assert np.max(np.abs(c - d)) <= 1e-9 * max(1.0, np.max(np.abs(d)))


def test_to_control_warns_when_a_limit_binds_at_rest() -> None:
    pytest.importorskip("control")
    # an actuator that cannot go below 0.1: the rest input u = 0 is outside its box
    ctrl = pc.design_constrained_preview(SERVO, Q=20, R=1, horizon=7,
                                         constraints=pc.Constraints(SERVO, u={"u": (0.1, 0.5)}))
    with pytest.warns(pc.BindingLimitWarning, match=r"the u u limit does not hold the rest point .* at sample 0"):
        ctrl.to_control()
    # a window that moves off zero at sample 30
    lo = np.r_[np.full(30, -1.0), np.full(30, 0.5)]
    moving = pc.design_constrained_preview(SERVO, Q=20, R=1, horizon=7,
                                           constraints=pc.Constraints(SERVO, y={"theta_L": (lo, lo + 2.0)}))
    with pytest.warns(pc.BindingLimitWarning, match=r"theta_L limit .* at sample 30"):
        moving.closed_loop()


# -- the limits on the figures -------------------------------------------------------------
def _lines(ax, color: str) -> list[np.ndarray]:
    return [np.asarray(ln.get_ydata(), dtype=float) for ln in ax.get_lines() if ln.get_color() == color]


def test_the_figures_draw_a_constrained_designs_limits() -> None:
    pytest.importorskip("matplotlib")
    from previewctl import plots

    N = 120
    r = np.where(np.arange(N) * 0.2 >= 2.0, 1.0, 0.0)
    lo = np.where(np.arange(N) < 80, -2.0, -0.5)  # a window that moves at sample 80
    cons = pc.Constraints(SERVO, u={"u": (-0.5, 0.5)}, du={"u": (-0.2, 0.2)}, y={"theta_L": (lo, 1.05)},
                          soft=("y",))
    ctrl = pc.design_constrained_preview(SERVO, Q=20, R=1, horizon=7, constraints=cons)
    res = pc.simulate(SERVO, ctrl, r)
    clipped = pc.simulate(SERVO, pc.design_preview(SERVO, Q=20, R=1, horizon=7), r, u_min=-0.5, u_max=0.5)
    fig = plots.plot_overview({"constrained": res, "clipped": clipped}, limits=ctrl,
                              fig=plots.new_figure(figsize=(8.0, 8.0), managed=False))
    ay, ae, au = fig.axes[:3]
    # the output's soft window: the moving lower bound as a step line at the run's samples, and the upper
    soft = _lines(ay, "darkred")
    assert len(soft) == 2 and np.array_equal(soft[0], lo) and np.array_equal(soft[1], np.full(N, 1.05))
    assert next(ln.get_label() for ln in ay.get_lines() if ln.get_color() == "darkred") == "soft limit"
    assert {ln.get_drawstyle() for ln in ay.get_lines() if ln.get_color() == "darkred"} == {"steps-post"}
    assert not _lines(ae, "darkred")  # no limit on the error panel
    hard = _lines(au, "darkred")
    assert len(hard) == 2 and np.array_equal(hard[0], np.full(N, -0.5)) and np.array_equal(hard[1], np.full(N, 0.5))
    # the rate band around the constrained run's own input u(k-1)
    band = _lines(au, "0.2")
    np.testing.assert_allclose(band[0], res.u[:-1, 0] - 0.2, rtol=0, atol=1e-15)
    np.testing.assert_allclose(band[1], res.u[:-1, 0] + 0.2, rtol=0, atol=1e-15)
    assert np.all(np.diff(res.u[:, 0]) >= -0.2 - 1e-8) and np.all(np.abs(res.u) <= 0.5 + 1e-8)
    legend = [t.get_text() for a in fig.axes for lg in [a.get_legend()] if lg for t in lg.get_texts()]
    assert {"soft limit", "hard limit", "rate limit (from u(k-1))"} <= set(legend)
    # the response figure draws the output's; a design of a kind without limits draws none
    fig2 = plots.plot_response(res, limits=ctrl, fig=plots.new_figure(figsize=(6.0, 3.0), managed=False))
    assert len(_lines(fig2.axes[0], "darkred")) == 2
    fig3 = plots.plot_response(clipped, limits=pc.design_preview(SERVO, Q=20, R=1, horizon=7),
                               fig=plots.new_figure(figsize=(6.0, 3.0), managed=False))
    assert not _lines(fig3.axes[0], "darkred")
    with pytest.raises(ValueError, match=r"limits: no run named 'other'; the runs are \['constrained'\]"):
        plots.plot_response({"constrained": res}, limits={"other": ctrl})
    with pytest.raises(TypeError, match=r"limits must be a design of a registered kind"):
        plots.plot_response(res, limits=object())


def test_a_state_limit_is_drawn_on_its_state_panel() -> None:
    pytest.importorskip("matplotlib")
    from previewctl import plots

    name = SERVO.state_labels[1]
    cons = pc.Constraints(SERVO, u={"u": (-1.0, 1.0)}, x={"speed": (name, -0.3, 0.3)})
    ctrl = pc.design_constrained_preview(SERVO, Q=20, R=1, horizon=7, constraints=cons)
    res = pc.simulate(SERVO, ctrl, np.ones(60))
    fig = plots.plot_states(res, limits=ctrl, fig=plots.new_figure(figsize=(6.0, 8.0), managed=False))
    drawn = [i for i, a in enumerate(fig.axes) if _lines(a, "darkred")]
    assert drawn == [1]
    assert [float(v[0]) for v in _lines(fig.axes[1], "darkred")] == [-0.3, 0.3]
    assert np.all(np.abs(res.x[1:, 1]) <= 0.3 + 1e-8)  # held on the nominal plant


def test_previewctl_simulate_draws_the_limits_of_a_constrained_config(tmp_path, monkeypatch) -> None:
    pytest.importorskip("matplotlib")
    from click.testing import CliRunner

    from previewctl import plots
    from previewctl.cli import cli

    cfg = tmp_path / "servo_lim.toml"
    cfg.write_text('[system]\nmodel = "servo"\n\n[design]\nkind = "constrained"\nQ = 20\nR = 1\nhorizon = 7\n\n'
                   '[design.options]\nconstraints = { u = { u = [-0.5, 0.5] }, y = { theta_L = [-0.2, 1.1] } }\n\n'
                   '[reference]\nkind = "step"\nvalue = 1.0\ntime = 2.0\n\n[simulation]\nduration = 20.0\n')
    made = {}
    original = plots.plot_overview

    def keep(*args, **kw):
        made["overview"] = fig = original(*args, **kw)
        return fig

    monkeypatch.setattr(plots, "plot_overview", keep)
    out = CliRunner().invoke(cli, ["simulate", str(cfg), "--out", str(tmp_path / "out")])
    assert out.exit_code == 0, out.output
    ay, _, au = made["overview"].axes[:3]
    assert [float(v[0]) for v in _lines(ay, "darkred")] == [-0.2, 1.1]
    assert [float(v[0]) for v in _lines(au, "darkred")] == [-0.5, 0.5]
    assert (tmp_path / "out" / "overview.png").read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"


# -- with an estimator: the hard input and rate limits hold whatever the estimate ------------
@pytest.mark.parametrize("plant", ["servo", "helicopter"])
def test_an_estimator_given_to_the_design_is_with_estimator_and_keeps_hard_input_limits(plant: str) -> None:
    sysm = SERVO if plant == "servo" else pc.models.helicopter()
    u0 = sysm.input_labels[0]
    cons = pc.Constraints(sysm, u={u0: (-0.4, 0.4)}, du={u0: (-0.1, 0.1)})
    est = pc.design_kalman(sysm, W=1e-3, V=1e-4)
    of = pc.design_constrained_preview(sysm, Q=20, R=1, horizon=5, constraints=cons, estimator=est)
    ref = pc.estimator.with_estimator(
        pc.design_constrained_preview(sysm, Q=20, R=1, horizon=5, constraints=cons), est)
    assert kinds.kind_of(of).name == "output_feedback"
    N = 120
    r = np.zeros((N, sysm.p))
    r[10:, 0] = 1.0
    noise = pc.NoiseSpec(std=0.02, seed=7)  # measurement noise the filter reads
    a = pc.simulate(sysm, of, r, noise=noise)
    b = pc.simulate(sysm, ref, r, noise=noise)
    np.testing.assert_array_equal(a.u, b.u)
    assert np.max(np.abs(a.u[:, 0])) <= 0.4 + 1e-8
    assert np.max(np.abs(np.diff(a.u[:, 0]))) <= 0.1 + 1e-8
    assert np.max(np.abs(a.u[:, 0])) >= 0.4 - 1e-8  # the limit binds
    assert "x_hat" in a.extra and a.extra["status"].max() == 0


def test_the_limits_of_a_constrained_law_read_through_a_filter_are_drawn() -> None:
    pytest.importorskip("matplotlib")
    from previewctl import plots

    cons = pc.Constraints(SERVO, u={"u": (-0.5, 0.5)})
    of = pc.design_constrained_preview(SERVO, Q=20, R=1, horizon=7, constraints=cons,
                                       estimator=pc.design_kalman(SERVO, W=1e-4, V=1e-4))
    res = pc.simulate(SERVO, of, np.r_[np.zeros(10), np.ones(50)])
    fig = plots.plot_control(res, limits=of, fig=plots.new_figure(figsize=(6.0, 3.0), managed=False))
    assert [float(v[0]) for v in _lines(fig.axes[0], "darkred")] == [-0.5, 0.5]
