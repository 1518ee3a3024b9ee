"""Controller kinds (issue 23): one declaration per kind, read by every layer; a user's kind in one file.

References:
- the schema is checked against the design functions' own signatures (names and defaults);
- a user's static-gain kind on a first-order plant against the closed form of its loop,
  ``x(k+1) = a x + b K (r - x)``, written out in the test;
- the gamma margin of the self-tuning controller against its definition, ``gamma / gamma_min`` of the
  same design problem (``Qx`` and ``preview_disturbance`` included);
- the built-in kinds through ``[design] kind`` against the same designs called from Python, and the
  former ``[adaptive]`` table against the new form.
"""

from __future__ import annotations

import ast
import functools
import inspect
import json
import os
import sys
import textwrap
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from _helpers import parsed, run_cli

import previewctl as pc
from previewctl import kinds
from previewctl.config import design_from_config, parse_config
from previewctl.errors import ConfigError

ROOT = Path(__file__).resolve().parent.parent / "src" / "previewctl"

#: a user's kind, in a module outside the package: a static output-error gain u = K (r(k) - y(k))
STATIC_KIND = '''
from dataclasses import dataclass

import numpy as np

from previewctl.interop import as_system
from previewctl.kinds import REQUIRED, Kind, Option
from previewctl.runtime import RuntimeBase


@dataclass(frozen=True, eq=False)
class StaticGain:
    system: object
    K: np.ndarray  # (m, p)
    horizon: int = 0

    @property
    def m(self):
        return self.system.m


class StaticRuntime(RuntimeBase):
    def __init__(self, design):
        s = design.system
        self.design, self.horizon = design, 0
        self.n, self.m, self.p, self.l, self.dt = s.n, s.m, s.p, 0, s.dt

    def reset(self):
        pass

    def step(self, x, y, r_window, d_window=None):
        return self.design.K @ (np.asarray(r_window, dtype=float)[0] - np.asarray(y, dtype=float))


def design_static(system, *, K, scale=1.0):
    sysm = as_system(system)
    gain = np.broadcast_to(np.asarray(K, dtype=float), (sysm.m, sysm.p)) * scale
    return StaticGain(sysm, np.array(gain))


KIND = Kind(
    name="{name}",
    design=design_static,
    bundle=(),
    options=(Option.array("K", "the gain from r - y to u", REQUIRED),
             Option.number("scale", "a factor on K", 1.0, positive=True)),
    types=(StaticGain, StaticRuntime),
    runtime=StaticRuntime,
    doc="a static output-error gain",
)
'''

A, B, K = 0.9, 0.1, 2.0


def _closed_form(r: np.ndarray) -> np.ndarray:
    """y(k) of x(k+1) = A x + B K (r(k) - x), y = x, from x(0) = 0."""
    x, out = 0.0, []
    for rk in r:
        out.append(x)
        x = A * x + B * K * (rk - x)
    return np.array(out)


@pytest.fixture
def user_kind(tmp_path: Path, monkeypatch: pytest.MonkeyPatch, request: pytest.FixtureRequest) -> str:
    """The user's kind module on the path (here and in subprocesses); its import path."""
    name = f"static_{request.node.name.split('[')[0][-20:]}".replace("-", "_")
    module = f"userkind_{abs(hash(str(tmp_path))) % 10**8}"
    (tmp_path / f"{module}.py").write_text(STATIC_KIND.replace("{name}", name))
    monkeypatch.syspath_prepend(str(tmp_path))
    monkeypatch.setenv("PYTHONPATH", os.pathsep.join([str(tmp_path), os.environ.get("PYTHONPATH", "")]))
    yield f"{module}:KIND"
    kinds.unregister(name)
    sys.modules.pop(module, None)


PLANT = pc.DiscreteSystem([[A]], [[B]], [[1.0]], dt=0.1)


# -- the schema is the API ----------------------------------------------------------------
@pytest.mark.parametrize("name", sorted(kinds.BUILTIN))
def test_each_kind_declares_exactly_its_design_functions_keywords(name: str) -> None:
    kind = kinds.get(name)
    # every keyword after the first argument (the system, or the design an estimator reads for)
    params = dict(list(inspect.signature(kind.design).parameters.items())[1:])
    assert set(kind.keywords) == set(params), (set(kind.keywords) ^ set(params))
    for o in kind.options:  # the defaults are the function's
        default = params[o.name].default
        if o.default is kinds.REQUIRED:
            assert default is inspect.Parameter.empty, o.name
        else:
            assert default == o.default, (o.name, default, o.default)


@pytest.mark.parametrize("name", sorted(n for n in kinds.BUILTIN if not kinds.get(n).wraps))
def test_the_toml_keys_are_the_schemas(name: str) -> None:
    # the [design.options] table takes exactly the kind's file-settable options: the error lists them
    kind = kinds.get(name)
    design = {"kind": name, "Q": 20, "R": 1, "options": {"no_such_option": 1}}
    if "horizon" in kind.bundle:
        design["horizon"] = 7
    with pytest.raises(ConfigError) as err:
        parse_config({"system": {"model": "servo"}, "design": design})
    listed = [k for k in str(err.value).split("takes: ")[1].split(", ") if k]
    assert listed == list(kind.toml_options())
    # the campaign's [[design]] table takes the same option names (a sub-set test: its generic keys too)
    from previewctl.campaign.spec import _kind_keys
    assert set(kind.toml_options()) <= set(_kind_keys(kind))


def test_self_tuning_options_once_missing_from_toml_are_settable() -> None:
    # issue 23: early_check, held_rows and model could not be set from a file
    cfg = parse_config({"system": {"model": "servo"},
                        "design": {"kind": "self_tuning", "Q": 20, "R": 1, "horizon": 7,
                                   "options": {"early_check": "none", "held_rows": [0, 1],
                                               "model": "previewctl.adaptive.estimation:Parametrization"}}})
    assert cfg.design.options["early_check"] is None and cfg.design.options["held_rows"] == (0, 1)
    assert cfg.design.options["model"] is pc.adaptive.Parametrization
    st = design_from_config(parse_config({"system": {"model": "servo"},
                                          "design": {"kind": "self_tuning", "Q": 20, "R": 1, "horizon": 7,
                                                     "options": {"early_check": "none",
                                                                 "held_rows": [0, 1]}}})).controller
    assert st.early_check is None and st.held_rows == (0, 1)


# -- the gamma-margin bug -------------------------------------------------------------------
def test_self_tuning_gamma_margin_is_that_of_the_whole_bundle() -> None:
    # expected value: the definition, gamma / gamma_min of this very problem (Qx and a previewed d)
    servo = pc.models.servomechanism()
    plant = pc.DiscreteSystem(servo.A, servo.B, servo.C, E=servo.B, dt=servo.dt)
    Qx = 10 * np.eye(plant.n)
    bundle: dict[str, Any] = {"Q": 20, "R": 1, "horizon": 7, "Qx": Qx, "preview_disturbance": True}
    gmin = pc.minimal_gamma(plant, **bundle)
    st = pc.design_self_tuning(plant, gamma=1.1 * gmin, **bundle)
    assert st.gamma_margin == pytest.approx(1.1, rel=2e-4)
    # the same bundle without Qx has another minimal gamma: the bug used it (1.344 here)
    assert abs(1.1 * gmin / pc.minimal_gamma(plant, Q=20, R=1, horizon=7) - 1.1) > 0.05
    spec = pc.design.PreviewSpec(gamma="minimal", margin=1.1, **bundle)
    assert spec.resolve_gamma(plant)[0] == pytest.approx(1.1 * gmin, rel=1e-12)


def test_campaign_minimal_gamma_uses_the_whole_bundle() -> None:
    from previewctl.campaign.plan import design_on
    from previewctl.campaign.spec import DesignSpec

    servo = pc.models.servomechanism()
    Qx = 10 * np.eye(servo.n)
    d = DesignSpec("h", "preview", "nominal",
                   {"Q": 20, "R": 1, "horizon": 7, "gamma": "minimal", "margin": 1.2, "Qx": Qx}, {})
    _, gamma = design_on(d, servo)
    assert gamma == pytest.approx(1.2 * pc.minimal_gamma(servo, Q=20, R=1, horizon=7, Qx=Qx), rel=1e-12)


# -- the built-in kinds through [design] kind ---------------------------------------------------
BUILT = {
    "preview": ({}, lambda s: pc.design_preview(s, Q=20, R=1, horizon=7, gamma=30.0)),
    "apc": ({"Gamma": 0.01}, lambda s: pc.design_apc(s, Q=20, R=1, horizon=7, gamma=30.0, Gamma=0.01)),
    "mrac": ({"Gamma": 0.5}, lambda s: pc.design_mrac(s, Q=20, R=1, Gamma=0.5)),
    "self_tuning": ({"forgetting": 0.99},
                    lambda s: pc.design_self_tuning(s, Q=20, R=1, horizon=7, gamma=30.0, forgetting=0.99)),
}


def _gains(ctrl: Any) -> np.ndarray:
    kind = kinds.kind_of(ctrl)
    assert kind is not None
    preview = kind.preview(ctrl) if kind.preview else None
    return np.asarray(preview.Kx if preview is not None else ctrl.K0)


@pytest.mark.parametrize("name", sorted(BUILT))
def test_each_builtin_kind_from_a_file_equals_the_python_call(name: str) -> None:
    options, direct = BUILT[name]
    design: dict[str, Any] = {"kind": name, "Q": 20, "R": 1, "options": options}
    if name != "mrac":
        design |= {"horizon": 7, "gamma": 30.0}
    cfg = parse_config({"system": {"model": "servo"}, "design": design})
    des = design_from_config(cfg)
    ref = direct(cfg.model)
    assert kinds.kind_of(des.controller).name == name
    np.testing.assert_array_equal(_gains(des.controller), _gains(ref))
    r = np.r_[np.zeros(5), np.ones(45)]
    a = pc.simulate(cfg.model, des.controller, r, start="positional")
    b = pc.simulate(cfg.model, ref, r, start="positional")
    np.testing.assert_array_equal(a.u, b.u)


@pytest.mark.parametrize("name", ["apc", "mrac", "self_tuning"])
def test_the_former_adaptive_table_gives_the_same_design_with_a_warning(name: str) -> None:
    options, _ = BUILT[name]
    design: dict[str, Any] = {"Q": 20, "R": 1}
    if name != "mrac":
        design |= {"horizon": 7, "gamma": 30.0}
    new = design_from_config(parse_config({"system": {"model": "servo"},
                                           "design": design | {"kind": name, "options": options}}))
    with pytest.warns(FutureWarning, match=r"the \[adaptive\] table is now \[design\] kind"):
        old = design_from_config(parse_config({"system": {"model": "servo"}, "design": design,
                                               "adaptive": {"kind": name, **options}}))
    np.testing.assert_array_equal(_gains(new.controller), _gains(old.controller))
    with pytest.raises(ConfigError, match=r"give design\.kind and"):
        parse_config({"system": {"model": "servo"}, "design": design | {"kind": "preview"},
                      "adaptive": {"kind": name, **options}})


# -- a user's kind in one file ------------------------------------------------------------------
def test_a_users_kind_runs_through_simulate_and_a_users_loop(user_kind: str) -> None:
    kind = kinds.get(user_kind)
    assert kinds.get(kind.name) is kind and kind.name in kinds.names()
    ctrl = kind.design(PLANT, K=K)
    assert kinds.kind_of(ctrl) is kind
    r = np.r_[np.zeros(3), np.ones(57)]
    res = pc.simulate(PLANT, ctrl, r)
    np.testing.assert_allclose(res.y[:, 0], _closed_form(r), rtol=0, atol=1e-14)
    assert res.closed_loop_radius is None  # the kind declares no radius
    rt = kinds.runtime_of(ctrl)
    x, ys = np.zeros(1), []
    for k in range(len(r)):
        y = PLANT.C @ x
        ys.append(y[0])
        x = PLANT.A @ x + PLANT.B @ rt.step(x, y, r[k:k + 1, None])
    np.testing.assert_allclose(ys, _closed_form(r), rtol=0, atol=1e-14)


def test_a_users_kind_is_refused_a_name_taken() -> None:
    with pytest.raises(ValueError, match="registered already"):
        kinds.register(kinds.Kind("preview", lambda system: None))
    with pytest.raises(ValueError, match="must be an identifier"):
        kinds.Kind("not a name", lambda system: None)
    with pytest.raises(ConfigError, match=r"is a function, not a previewctl\.kinds\.Kind"):
        kinds.get("previewctl.models:servomechanism")


def _toml(kind: str, **extra: str) -> str:
    return textwrap.dedent(f"""
        [system]
        A = [[{A}]]
        B = [[{B}]]
        C = [[1.0]]
        dt = 0.1

        [design]
        kind = "{kind}"

        [design.options]
        K = {K}

        [reference]
        kind = "step"
        value = 1.0
        time = 0.3

        [simulation]
        steps = 60
    """)


def test_a_users_kind_runs_through_the_cli(user_kind: str, tmp_path: Path) -> None:
    cfg = tmp_path / "user.toml"
    cfg.write_text(_toml(user_kind))
    # the commands in this process (previewctl.cli.main): the config names the module, which the
    # command imports (the fixture wrote it, nothing imported it yet)
    assert user_kind.split(":")[0] not in sys.modules
    for args in (["design", str(cfg), "--json-out", str(tmp_path / "gains.json")],
                 ["simulate", str(cfg), "--out", str(tmp_path / "simulate")]):
        proc = run_cli(*args)
        assert proc.returncode == 0, proc.stderr
    gains = json.loads((tmp_path / "gains.json").read_text())
    assert gains["design"] == kinds.get(user_kind).name
    metrics = json.loads((tmp_path / "simulate" / "metrics.json").read_text())
    r = np.r_[np.zeros(3), np.ones(57)]
    y = _closed_form(r)
    # the iae of metrics.json is the time integral of |y - r| (step_metrics), here of the closed form
    expected = pc.step_metrics(np.arange(60) * 0.1, y, reference=r).iae
    assert metrics["channels"][0]["iae"] == pytest.approx(expected, rel=1e-12)


def _campaign(kind: str) -> dict[str, Any]:
    return {
        "campaign": {"name": "user-kind", "seed": 3, "samples": 4},
        "plant": {"A": [[A]], "B": [[B]], "C": [[1.0]], "dt": 0.1,
                  "perturbation": [{"matrix": "B", "dist": "uniform", "low": -0.2, "high": 0.2}]},
        "design": [{"name": "static", "kind": kind, "K": K}],
        "reference": {"kind": "step", "time": 0.3},
        "simulation": {"steps": 60},
        "metrics": {"names": ["iae", "max_abs_u"]},
    }


def test_a_users_kind_runs_in_a_campaign_in_process_and_on_dask_workers(user_kind: str, tmp_path: Path) -> None:
    pytest.importorskip("distributed")
    from distributed import Client, LocalCluster

    rows = pc.campaign.run_serial(_campaign(user_kind))
    # a proportional law leaves an offset (y -> bK / (1 - a + bK) < 1): every case is "unsettled",
    # and max |u| is K, the first sample after the step (y = 0 there)
    assert rows.num_rows == 4 and set(rows.column("status").to_pylist()) == {"unsettled"}
    np.testing.assert_allclose(rows.column("max_abs_u").to_pylist(), K, rtol=0, atol=1e-12)
    assert set(rows.column("controller").to_pylist()) == {kinds.get(user_kind).name}
    # a worker process imports the kind by its path (PYTHONPATH holds the user's folder)
    with LocalCluster(n_workers=1, threads_per_worker=1, processes=True, dashboard_address=":0") as cluster, \
            Client(cluster) as client:
        run = pc.campaign.run_campaign(_campaign(user_kind), tmp_path / "store", client=client)
    stored = pc.campaign.read_cases(run.store).sort_by("case_id")
    np.testing.assert_array_equal(np.array(stored.column("iae").to_pylist()),
                                  np.array(rows.column("iae").to_pylist()))


# -- every built-in kind through the command line and a campaign ---------------------------------
#: each built-in kind's [design] table (its own options) and, for output feedback, the [estimator]
#: it is read through; a kind added to the registry without an entry here fails the first test
EVERY_KIND: dict[str, tuple[dict[str, Any], dict[str, Any] | None]] = {
    "preview": ({"horizon": 7}, None),
    "apc": ({"horizon": 7, "Gamma": 0.01}, None),
    "mrac": ({"Gamma": 0.5}, None),
    "self_tuning": ({"horizon": 7, "forgetting": 0.99}, None),
    "constrained": ({"horizon": 7, "constraints": {"u": {"u": [-0.5, 0.5]}}}, None),
    "output_feedback": ({"horizon": 7}, {"W": 1e-4, "V": 1e-4}),
}


def test_every_builtin_kind_has_a_row_here() -> None:
    assert sorted(EVERY_KIND) == sorted(kinds.BUILTIN)


@pytest.mark.parametrize("name", sorted(EVERY_KIND))
def test_every_builtin_kind_runs_through_the_cli_and_a_campaign(name: str, tmp_path: Path) -> None:
    # issue 23: what a user's kind does (above), each built-in kind does with no code: `previewctl design`
    # from a [design] kind = ... file (the gains file names the kind) and a campaign's rows (the kind's
    # name in them; the constrained kind's hard limit |u| <= 0.5 holds in every case). The numbers of
    # each kind's route are held against the Python calls in its own tests (test_campaign_*.py,
    # test_constrained_everywhere.py, test_output_feedback.py)
    from _campaign import toml_text

    from previewctl.cli import main

    table, estimator = EVERY_KIND[name]
    kind = "preview" if name == "output_feedback" else name
    options = {k: v for k, v in table.items() if k != "horizon"}
    raw: dict[str, Any] = {"system": {"model": "servo"},
                           "design": {"kind": kind, "Q": 20, "R": 1, **{k: v for k, v in table.items() if k == "horizon"},
                                      **({"options": options} if options else {})}}
    if estimator:
        raw["estimator"] = estimator
    cfg = tmp_path / "design.toml"
    cfg.write_text(toml_text(raw))
    assert main(["design", str(cfg), "--json-out", str(tmp_path / "gains.json")]) == 0
    assert json.loads((tmp_path / "gains.json").read_text())["design"] == name

    design = {"name": name, "kind": kind, "Q": 20, "R": 1, **table}
    if estimator:
        design["estimator"] = estimator
    campaign = {"campaign": {"name": "every-kind", "seed": 5, "samples": 2},
                "plant": {"model": "servo", "stiffness": {"dist": "uniform", "low": 0.9, "high": 1.5}},
                "design": [design], "reference": {"kind": "step", "time": 0.2},
                "simulation": {"steps": 40}, "metrics": {"names": ["iae", "max_abs_u"]}}
    rows = pc.campaign.run_serial(campaign)
    assert rows.num_rows == 2 and set(rows.column("controller").to_pylist()) == {name}
    assert np.all(np.isfinite(rows.column("iae").to_numpy()))
    if name == "constrained":
        assert np.all(rows.column("max_abs_u").to_numpy() <= 0.5 + 1e-8)


# -- the generic layers name no controller class ---------------------------------------------
def _defined_controller_classes() -> set[str]:
    """Every design and runtime class the package defines (``class ...Controller`` / ``...Runtime``),
    the runtime protocol aside: a kind added later is checked without an edit here."""
    out = set()
    for path in ROOT.rglob("*.py"):
        for node in ast.walk(parsed(path)):
            if isinstance(node, ast.ClassDef) and node.name.endswith(("Controller", "Runtime")):
                out.add(node.name)
    return out - {"RuntimeController"}


@functools.cache
def concrete() -> frozenset[str]:
    """The concrete classes no generic layer may name (found when a test asks, not at collection)."""
    return frozenset({"PreviewController", "AdaptiveController", "SelfTuningController", "PreviewRuntime",
                      "IncrementalPreviewRuntime", "AdaptiveRuntime", "SelfTuningRuntime", "RestStart",
                      *_defined_controller_classes()})


def _named(path: Path) -> list[str]:
    out = []
    names_of = concrete()
    for node in ast.walk(parsed(path)):
        names = [a.name for a in node.names] if isinstance(node, ast.ImportFrom) else []
        names += [node.id] if isinstance(node, ast.Name) else [node.attr] if isinstance(node, ast.Attribute) else []
        out += [f"{path.name}:{node.lineno} {n}" for n in names if n in names_of]
    return sorted(out)


@pytest.mark.xdist_group("source")  # the package's sources parsed once per run, with tests/test_layers.py's
def test_the_generic_layers_name_no_controller_class() -> None:
    files = [*ROOT.glob("simulation/**/*.py"), *ROOT.glob("config/*.py"), *ROOT.glob("campaign/*.py"),
             ROOT / "cli.py", ROOT / "plots.py", *ROOT.glob("kinds/*.py"), *ROOT.glob("tune/*.py")]
    assert len(files) > 20
    # the kinds' classes found in the package, the later ones included
    assert {"ConstrainedPreviewController", "OutputFeedbackRuntime", "OutputSelfTuningController",
            "AntiWindupRuntime"} <= concrete()
    found = [hit for f in files for hit in _named(f)]
    assert not found, found


@pytest.mark.xdist_group("source")  # concrete() parses the package: with the other source checks
def test_the_checker_sees_a_class_name(tmp_path: Path) -> None:
    probe = tmp_path / "probe.py"
    probe.write_text("from x import PreviewController\nisinstance(a, m.AdaptiveRuntime)\n")
    assert _named(probe) == ["probe.py:1 PreviewController", "probe.py:2 AdaptiveRuntime"]
