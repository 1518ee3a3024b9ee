"""previewctl tune without a browser: the session, its export, the server's checks.

The reproduction tests compare the page's metrics table with what ``previewctl
simulate`` prints for the exported TOML (an independent route: the CLI reads the
file from disk, the page's document never leaves memory); they agree to the last
printed digit. The server tests send requests a browser would not (no token, a
foreign Host header, not JSON) and read the answers.
"""

from __future__ import annotations

import base64
import copy
import json
import tomllib
import urllib.error
import urllib.request
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from click.testing import CliRunner

from previewctl import kinds
from previewctl.cli import cli
from previewctl.options import Law
from previewctl.tune import Session, default_document, load_document, start
from previewctl.tune.toml import dumps
from previewctl.walking.cart_table import cart_table

EXAMPLES = Path(__file__).resolve().parent.parent / "examples"


def cart_table_document(*, steps: int = 2000, horizon: int = 320, at: float = 2.0) -> dict[str, Any]:
    """Kajita's cart-table at 5 ms (zc = 0.814 m), Q = 1, R = 1e-6, a 0.1 m ZMP step at ``at`` s."""
    m = cart_table(zc=0.814, dt=0.005)
    return {"system": {"A": m.A.tolist(), "B": m.B.tolist(), "C": m.C.tolist(), "dt": 0.005,
                       "outputs": ["zmp"], "inputs": ["jerk"], "units": {"zmp": "m"}},
            "design": {"Q": 1.0, "R": 1e-6, "horizon": horizon},
            "reference": {"kind": "step", "value": 0.1, "time": at},
            "simulation": {"steps": steps}}


def reproduce(session: Session, doc: dict[str, Any], tmp_path: Path) -> tuple[list[str], list[str]]:
    """The page's summary lines, and those ``previewctl simulate`` prints for the exported file."""
    page = session.run(doc)
    assert "error" not in page, page.get("error")
    out = session.export(doc)
    (tmp_path / "tuned.toml").write_text(out["toml"], encoding="utf-8")
    if out["csv"] is not None:
        (tmp_path / out["csv_name"]).write_text(out["csv"], encoding="utf-8")
    res = CliRunner().invoke(cli, ["simulate", str(tmp_path / "tuned.toml"), "--out", str(tmp_path / "out")])
    assert res.exit_code == 0, res.output
    printed = res.output.splitlines()
    start_at = next(i for i, line in enumerate(printed) if "overshoot [%]" in line)
    return page["summary"], printed[start_at:start_at + len(page["summary"])]


def test_toml_round_trip_of_every_value_kind() -> None:
    # tomllib (the standard library's reader) is the second route: it reads back what dumps wrote
    doc = {"system": {"A": [[1.0, 0.005, 1.25e-05], [0.0, 1.0, 0.005], [0.0, 0.0, 1.0]], "dt": 0.005,
                      "continuous": False, "outputs": ["zmp"], "units": {"zmp": "m", "a b": "rad/s"}},
           "design": {"kind": "apc", "Q": [1.0, 2.5], "R": 1e-06, "horizon": 320, "gamma": "minimal",
                      "margin": 1.1, "options": {"Gamma": [[0.01, 0.0], [0.0, 0.02]], "law": "paper",
                                                 "projection": "none"}},
           "reference": {"kind": "setpoints", "times": [0.0, 5.0], "values": [1.0, -0.1]},
           "simulation": {"duration": 30.0, "x0": [0.1, 0.2, 0.3]}}
    assert tomllib.loads(dumps(doc)) == doc


def test_export_reproduces_the_page_with_simulate(tmp_path: Path) -> None:
    s = Session(default_document())
    page, cli_lines = reproduce(s, s.document, tmp_path)
    assert page == cli_lines
    assert page[1].split()[1] == "3.347"  # the servo at 1.1 x minimal gamma (the page's own first run)


@pytest.mark.parametrize("example", ["custom_matrices.toml", "csv_reference.toml", "servo_simulate.toml",
                                     "setpoints_mrac.toml"])
def test_export_reproduces_the_examples(example: str, tmp_path: Path) -> None:
    # several plants and kinds: a ZOH cart with a ramp and a disturbance, a CSV reference, a
    # mismatched plant with saturation, MRAC on a weaker motor
    doc, csv_text = load_document(EXAMPLES / example)
    s = Session(doc, csv_text=csv_text, source=example)
    page, cli_lines = reproduce(s, doc, tmp_path)
    assert page == cli_lines


def test_a_mismatch_and_a_square_wave_reproduce(tmp_path: Path) -> None:
    # what the page writes for a plant-mismatch slider and the square-wave editor
    doc = copy.deepcopy(default_document())
    doc["plant"] = {"stiffness": 1.25 * 0.8, "inertia_load": 1.0 * 1.3}
    doc["reference"] = {"kind": "setpoints", "times": [0.0, 5.0, 10.0, 15.0, 20.0, 25.0, 30.0],
                        "values": [1.0, 0.0, 1.0, 0.0, 1.0, 0.0, 1.0]}
    s = Session(default_document())
    page, cli_lines = reproduce(s, doc, tmp_path)
    assert page == cli_lines
    out = s.run(doc)
    assert out["plant_poles"] is not None and out["radius"] is not None
    # the simulated loop's radius is the largest of the poles the page draws for the plant
    assert max(abs(complex(a, b)) for a, b in out["plant_poles"]) == pytest.approx(out["radius"], rel=1e-9)


def test_cart_table_reproduces(tmp_path: Path) -> None:
    s = Session(cart_table_document(steps=400, horizon=80, at=0.5))
    page, cli_lines = reproduce(s, s.document, tmp_path)
    assert page == cli_lines


def test_bad_input_is_the_library_message() -> None:
    s = Session(default_document())
    doc = copy.deepcopy(default_document())
    doc["design"]["gamma"] = 1.0
    del doc["design"]["margin"]
    err = s.run(doc)["error"]
    assert "minimal" in err and "gamma" in err  # InfeasibleGammaError: says the level to use
    doc["design"]["horizon"] = -1
    assert "design.horizon" in s.run(doc)["error"]
    assert "design" in s.run({"system": {"model": "servo"}})["error"]
    assert s.run("not a table")["error"].startswith("the document: expected a table")
    assert "Traceback" not in json.dumps(s.schema({"system": 1, "design": {}}))


def test_provisional_gamma_is_used_while_dragging() -> None:
    s = Session(default_document())
    settled = s.run(s.document)
    assert settled["provisional"] is False and settled["minimal_gamma"] is not None
    drag = s.run(s.document, provisional_gamma=1.1 * settled["minimal_gamma"])
    assert drag["provisional"] is True and drag["minimal_gamma"] is None
    # the same gamma, so the same run
    assert drag["summary"] == settled["summary"]


@pytest.mark.parametrize("name", ["preview", "apc", "mrac", "self_tuning"])
def test_schema_has_a_control_for_every_option(name: str) -> None:
    doc = copy.deepcopy(default_document())
    doc["design"]["kind"] = name
    if name == "mrac":
        for k in ("horizon", "gamma", "margin"):
            del doc["design"][k]
    schema = Session(doc).schema(doc)
    kind = kinds.get(name)
    assert [o["name"] for o in schema["options"]] == [o.name for o in kind.options if o.toml]
    assert schema["bundle"] == list(kind.bundle)
    assert all(o["type"] != "any" for o in schema["options"])  # every built-in option says its type


def test_analysis_gives_the_minimal_gamma_and_python_controls_margins() -> None:
    import control

    import previewctl as pc

    s = Session(default_document())
    out = s.analysis(s.document)
    servo = pc.models.servomechanism()
    assert out["minimal_gamma"] == pytest.approx(pc.minimal_gamma(servo, Q=20, R=1, horizon=7), rel=1e-9)
    ctrl = pc.design_preview(servo, Q=20, R=1, horizon=7, gamma=1.1 * out["minimal_gamma"])
    gm, pm, _, _ = control.margin(ctrl.closed_loop().loop)
    assert out["margins"]["gain_margin"] == pytest.approx(gm) and out["margins"]["phase_margin_deg"] == pytest.approx(pm)


def _request(srv: Any, path: str, body: Any = None, *, token: str | None = "good",
             host: str | None = None) -> tuple[int, dict[str, Any]]:
    headers = {"Content-Type": "application/json"}
    if token is not None:
        headers["X-Tune-Token"] = srv.token if token == "good" else token
    if host is not None:
        headers["Host"] = host
    data = None if body is None else (body if isinstance(body, bytes) else json.dumps(body).encode())
    req = urllib.request.Request(f"http://127.0.0.1:{srv.port}{path}", data=data, headers=headers,
                                 method="GET" if data is None else "POST")
    try:
        with urllib.request.urlopen(req, timeout=20) as r:
            raw = r.read()
            return r.status, json.loads(raw) if r.headers.get("Content-Type") == "application/json" else {}
    except urllib.error.HTTPError as exc:
        raw = exc.read()
        return exc.code, json.loads(raw) if exc.headers.get("Content-Type") == "application/json" else {}


@pytest.fixture(scope="module")
def server() -> Any:
    srv, thread = start(Session(default_document()))
    yield srv
    srv.shutdown()
    srv.server_close()
    thread.join(5)


def test_server_checks_the_token_and_the_host(server: Any) -> None:
    doc = {"document": default_document()}
    assert server.server_address[0] == "127.0.0.1"
    assert _request(server, "/api/run", doc, token=None)[0] == 403
    assert _request(server, "/api/run", doc, token="wrong")[0] == 403
    status, out = _request(server, "/api/run", doc, host=f"evil.example:{server.port}")
    assert status == 403 and "127.0.0.1" in out["error"]
    assert _request(server, "/", token=None)[0] == 403  # the page needs ?token=
    assert _request(server, f"/?token={server.token}", token=None)[0] == 200
    status, out = _request(server, "/api/run", doc)
    assert status == 200 and out["steps"] == 151


def test_server_answers_bad_requests_with_a_message(server: Any) -> None:
    status, out = _request(server, "/api/run", b"{not json")
    assert status == 400 and out["error"].startswith("the request is not JSON")
    status, out = _request(server, "/api/nothing", {})
    assert status == 404
    status, out = _request(server, "/api/run", {"document": {"system": {"model": "servo"},
                                                            "design": {"Q": 20, "R": 1, "horizn": 7}}})
    assert status == 200 and out["error"].startswith("unknown key design.horizn (did you mean horizon?)")


def test_the_bundled_files_are_served(server: Any) -> None:
    for name in ("tune.js", "uPlot.iife.min.js", "uPlot.min.css", "uPlot.LICENSE", "tune.css"):
        req = urllib.request.Request(f"http://127.0.0.1:{server.port}/static/{name}")
        with urllib.request.urlopen(req, timeout=10) as r:
            assert r.status == 200 and len(r.read()) > 100
    html = (Path(__file__).resolve().parent.parent / "src/previewctl/tune/static/index.html").read_text()
    assert "http" not in html.replace("http-equiv", "")  # nothing from the network


def test_cli_tune_refuses_a_bad_config(tmp_path: Path) -> None:
    bad = tmp_path / "bad.toml"
    bad.write_text('[system]\nmodel = "servo"\n[design]\nQ = 20\nR = 1\nhorizn = 7\n', encoding="utf-8")
    res = CliRunner().invoke(cli, ["tune", str(bad), "--no-browser", "--port", "0"])
    assert res.exit_code == 2 and "horizn" in res.output


def test_cli_tune_serves_the_page_and_stops_on_ctrl_c(tmp_path: Path) -> None:
    import signal
    import subprocess
    import sys

    from _helpers import interactive_signals

    proc = subprocess.Popen([sys.executable, "-m", "previewctl", "tune", str(EXAMPLES / "servo_design.toml"),
                             "--no-browser", "--port", "0"], stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                            text=True, cwd=tmp_path, preexec_fn=interactive_signals)  # a background suite ignores SIGINT
    try:
        assert proc.stdout is not None
        line = proc.stdout.readline()  # "previewctl tune: open http://127.0.0.1:PORT/?token=..."
        assert line.startswith("previewctl tune: open http://127.0.0.1:"), line
        url = line.split("open ", 1)[1].strip()
        with urllib.request.urlopen(url, timeout=20) as r:
            assert r.status == 200 and b"previewctl tune" in r.read()
        token = url.split("token=", 1)[1]
        port = int(url.split(":")[2].split("/")[0])
        req = urllib.request.Request(f"http://127.0.0.1:{port}/api/document", headers={"X-Tune-Token": token})
        with urllib.request.urlopen(req, timeout=20) as r:
            doc = json.load(r)
        # the file has no [reference]: the page gets a unit step; its own keys are as written
        assert doc["source"] == "servo_design.toml" and doc["document"]["design"]["gamma"] == 27.36
        assert doc["document"]["reference"]["kind"] == "step"
    finally:
        proc.send_signal(signal.SIGINT)
        _, err = proc.communicate(timeout=60)
    assert proc.returncode == 130, err


def test_a_users_kind_gets_its_controls() -> None:
    # a kind declared outside the library: the page's controls come from its option schema alone
    def design_static(system: Any, *, K: Any, scale: float = 1.0, law: str = "plain") -> Any:
        raise NotImplementedError  # never designed here: only its schema is read

    kind = kinds.register(kinds.Kind(
        "static_tune_test", design_static, bundle=("Q",),
        options=(kinds.Option.array("K", "the gain", kinds.REQUIRED),
                 kinds.Option.number("scale", "a factor", 1.0, positive=True),
                 kinds.Option.choice("law", "the adaptation law", "paper", Law),
                 kinds.Option.internal("hidden", "Python only", None))))
    try:
        doc = {"system": {"model": "servo"}, "design": {"kind": kind.name, "Q": 1.0}}
        schema = Session(doc).schema(doc)
        assert schema["kind"] == "static_tune_test" and schema["bundle"] == ["Q"]
        got = {o["name"]: (o["type"], o["required"], o["values"]) for o in schema["options"]}
        assert got == {"K": ("array", True, []), "scale": ("number", False, []),
                       "law": ("choice", False, ["paper", "normalized"])}
    finally:
        kinds.unregister(kind.name)


def test_the_constrained_kind_reproduces(tmp_path: Path) -> None:
    # a kind whose option is a table (constraints by channel name): written as a sub-table, read back
    doc = {"system": {"model": "servo"},
           "design": {"kind": "constrained", "Q": 20.0, "R": 1.0, "horizon": 7,
                      "options": {"constraints": {"u": {"u": [-0.5, 0.5]}}}},
           "reference": {"kind": "step", "value": 1.0, "time": 5.0}, "simulation": {"duration": 20.0}}
    s = Session(doc)
    assert s.schema(doc)["options"][0]["name"] == "constraints"
    page, cli_lines = reproduce(s, doc, tmp_path)
    assert page == cli_lines
    u = np.frombuffer(base64.b64decode(s.run(doc)["u"][0]["b64"]), dtype="<f8")
    assert np.max(np.abs(u)) <= 0.5 + 1e-9  # the page's input is the limited one


# -- the estimator panel ---------------------------------------------------------------------------
def test_the_estimator_panel_is_the_tables_schema() -> None:
    # the page draws the [estimator] controls from estimator/table.py's options, the keys the TOML reads
    from previewctl.estimator.table import ESTIMATOR_KEYS, ESTIMATOR_OPTIONS

    s = Session(default_document())
    est = s.schema(s.document)["estimator"]
    assert est["available"] is True
    assert [o["name"] for o in est["options"]] == list(ESTIMATOR_KEYS)
    for got, o in zip(est["options"], ESTIMATOR_OPTIONS, strict=True):
        assert (got["type"], got["values"]) == (o.type, list(o.values))
        assert got["required"] == (o.name in ("V", "W"))
    by_name = {o["name"]: o for o in est["options"]}
    assert by_name["integrate"]["default"] == "auto" and by_name["form"]["values"] == ["current", "predictor"]
    # offered where [estimator] is accepted: for a kind that reads the state (config.parse refuses it for
    # the others)
    for name in kinds.names():
        if kinds.get(name).wraps:
            continue
        doc = copy.deepcopy(s.document)
        doc["design"]["kind"] = name
        assert s.schema(doc)["estimator"]["available"] is kinds.get(name).reads_state


@pytest.mark.parametrize("table", [
    {"V": 1e-4, "W": 1e-5, "G": "B"},
    {"V": 1e-4, "W": 1e-5, "G": "B", "integrate": "estimate", "form": "predictor"},
    {"V": 1e-4, "W": 1e-4, "disturbance": "input", "disturbance_W": 1e-6},
])
def test_an_estimator_from_the_panel_reproduces(table: dict[str, Any], tmp_path: Path) -> None:
    # what the panel writes (an [estimator] table and [noise] on the outputs): the exported TOML run by
    # previewctl simulate prints the page's table to the last digit, and the page reads y only
    doc = copy.deepcopy(default_document())
    doc["estimator"] = table
    doc["noise"] = {"std": 0.01, "seed": 3}
    s = Session(default_document())
    page, cli_lines = reproduce(s, doc, tmp_path)
    assert page == cli_lines
    out = s.run(doc)
    assert out["kind"] == "output_feedback" and out["describe"].startswith("output feedback")
    assert out["gains"] is not None  # the law's preview gains, drawn as for state feedback
    plain = s.run(default_document())
    assert out["summary"] != plain["summary"]
    bad = copy.deepcopy(doc)
    bad["estimator"]["integrate"] = "smoothed"
    assert s.run(bad)["error"].startswith('estimator.integrate: expected one of "auto", "measurement"')
