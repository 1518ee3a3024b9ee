"""The work behind ``previewctl tune``: a configuration document, redesigned and re-simulated.

The page edits one document, the TOML configuration of ``previewctl simulate``
as a JSON object (tables of keys). Every request carries the whole document;
:meth:`Session.run` checks it with :func:`~previewctl.config.parse_config`,
designs with :func:`~previewctl.config.design_from_config` and simulates as
``previewctl simulate`` does, so that :meth:`Session.export` (the same document
written as TOML) reproduces the page's metrics exactly. Bad input comes back as
the library's own message (``{"error": ...}``), never as a traceback.

>>> from previewctl.tune.session import Session, default_document
>>> s = Session(default_document())
>>> out = s.run(s.document)
>>> out["summary"][1].split()[:2], out["t"]["n"]
(['theta_L', '3.347'], 151)
>>> s.run({"system": {"model": "servo"}, "design": {"Q": 20, "R": -1, "horizon": 7},
...        "reference": {"kind": "step", "value": 1.0}, "simulation": {"duration": 5.0}})["error"]
'design.R must be positive definite (smallest eigenvalue -1)'
>>> s.close()
"""

from __future__ import annotations

import base64
import copy
import inspect
import math
import tempfile
import threading
import time
import tomllib
import warnings
from collections.abc import Mapping
from pathlib import Path
from typing import Any

import numpy as np

from .. import kinds
from ..config import (
    ConfigError,
    describe,
    design_from_config,
    metrics_dict,
    parse_config,
    summary_lines,
)
from ..config.parse import HELICOPTER_KEYS, SERVO_KEYS
from ..errors import DesignError
from ..estimator.table import ESTIMATOR_OPTIONS
from ..models import servomechanism
from ..models.helicopter import HELICOPTER_PARAMETERS
from ..simulation import SimulationError, simulate
from ..system import DiscreteSystem
from .toml import dumps

__all__ = ["CSV_NAME", "Session", "default_document", "load_document"]

#: the file name of an uploaded CSV reference (in the session's folder, and beside an exported TOML)
CSV_NAME = "reference.csv"

#: the preview gains drawn at most (input-output pairs)
MAX_GAIN_CURVES = 12

#: loops of at most this many states get their poles on the simulated plant (an eigenvalue problem)
MAX_LOOP_POLES = 200


def default_document() -> dict[str, Any]:
    """The servomechanism of the paper (Q = 20, R = 1, h = 7, gamma 1.1 x minimal), a unit step at 5 s."""
    return {
        "system": {"model": "servo"},
        "design": {"kind": "preview", "Q": 20.0, "R": 1.0, "horizon": 7, "gamma": "minimal", "margin": 1.1},
        "reference": {"kind": "step", "value": 1.0, "time": 5.0},
        "simulation": {"duration": 30.0},
    }


def load_document(path: str | Path) -> tuple[dict[str, Any], str | None]:
    """A configuration file as a document, checked, and the text of its CSV reference if it has one.

    A file without a ``[reference]`` gets a unit step at 10 % of a duration of
    200 samples (the page needs a run to draw).

    Raises
    ------
    ConfigError
        The file does not read or does not check (the message starts with its name).
    """
    from ..config import load_config

    p = Path(path)
    load_config(p)  # checked as previewctl design / simulate check it
    doc = tomllib.loads(p.read_text(encoding="utf-8"))
    csv_text = None
    ref = doc.get("reference")
    if ref is None:
        dt = load_config(p).model.dt
        doc["reference"] = {"kind": "step", "value": 1.0, "time": round(20 * dt, 12)}
        doc["simulation"] = {**doc.get("simulation", {}), "duration": round(200 * dt, 12)}
    elif ref.get("kind") == "csv":
        csv_text = (p.parent / str(ref["path"])).read_text(encoding="utf-8")
        ref["path"] = CSV_NAME
    return doc, csv_text


def _b64(x: np.ndarray) -> dict[str, Any]:
    """A float array as little-endian float64 bytes in base64 (the page reads it as a Float64Array)."""
    a = np.ascontiguousarray(x, dtype="<f8")
    return {"b64": base64.b64encode(a.tobytes()).decode("ascii"), "n": int(a.size)}


def _finite(v: Any) -> float | None:
    f = float(v)
    return f if math.isfinite(f) else None


def _model_parameters(doc: Mapping[str, Any]) -> list[dict[str, Any]]:
    """The physical parameters of the design model the mismatch panel scales: name, nominal value."""
    system = doc.get("system", {})
    model = system.get("model")
    if model == "servo":
        sig = inspect.signature(servomechanism).parameters
        names = [k for k in SERVO_KEYS if k != "dt"]
        return [{"name": k, "nominal": float(system.get(k, sig[k].default))} for k in names]
    if model == "helicopter":
        names = [k for k in HELICOPTER_KEYS if k not in ("variant", "dt", "discretization")]
        return [{"name": k, "nominal": float(system.get(k, getattr(HELICOPTER_PARAMETERS, k)))}
                for k in names]
    out = []
    for key in ("A", "B", "num", "gain"):
        if key in system:  # A of a sampled model is scaled as I + f (A - I) on the page, f A if continuous
            out.append({"name": key, "nominal": system[key], "matrix": True,
                        "continuous": bool(system.get("continuous", False))})
    return out


class Session:
    """One tuning session: the document the page started from, a folder for its CSV reference.

    Parameters
    ----------
    document : dict
        The configuration as tables of keys (:func:`default_document`, :func:`load_document`).
    csv_text : str, optional
        The CSV reference (written to ``CSV_NAME`` in the session's folder).
    source : str, optional
        Where the document came from (shown on the page).
    """

    def __init__(self, document: dict[str, Any], *, csv_text: str | None = None,
                 source: str | None = None) -> None:
        self.document = copy.deepcopy(document)
        self.source = source
        self._dir = tempfile.TemporaryDirectory(prefix="previewctl-tune-")
        self.folder = Path(self._dir.name)
        self.csv_text: str | None = None
        self._lock = threading.Lock()
        if csv_text is not None:
            self.set_csv(csv_text)

    def close(self) -> None:
        """Remove the session's folder."""
        self._dir.cleanup()

    # -- what the page asks ---------------------------------------------------------------
    def set_csv(self, text: Any) -> dict[str, Any]:
        """Keep an uploaded CSV reference (checked when a run reads it)."""
        if not isinstance(text, str):
            return {"error": f"csv: expected the text of a CSV file, got {type(text).__name__}"}
        with self._lock:
            (self.folder / CSV_NAME).write_text(text, encoding="utf-8")
            self.csv_text = text
        return {"ok": True, "path": CSV_NAME}

    def schema(self, doc: Any) -> dict[str, Any]:
        """What the page draws controls for: the kinds, the chosen kind's bundle and options, the channels."""
        try:
            if not isinstance(doc, dict) or not isinstance(doc.get("design"), dict):
                raise ConfigError("the document: expected a table of tables with [system] and [design]")
            kind = kinds.get(doc["design"].get("kind", "preview"), key="design.kind")
            # the channels of the [system] alone: the kind's options may be missing or wrong (the
            # controls are there to set them)
            cfg = self._config({"system": doc.get("system"),
                                "design": {"kind": "preview", "Q": 1.0, "R": 1.0, "horizon": 0}})
        except (ValueError, TypeError) as exc:
            return {"error": str(exc)}
        model = cfg.model
        options = [_option_json(o) for o in kind.options if o.toml]
        return {
            "kinds": [k for k in kinds.names() if not kinds.get(k).wraps],
            "kind": kind.name,
            "adaptive": kind.adaptive,
            "bundle": list(kind.bundle),
            "options": options,
            "outputs": list(cfg.outputs),
            "inputs": list(cfg.inputs),
            "units": dict(model.units),
            "dt": model.dt,
            "has_disturbance": model.l > 0,
            "parameters": _model_parameters(doc),
            "source": self.source,
            "csv": self.csv_text is not None,
            # the [estimator] table's keys (estimator/table.py): a kind that reads the state may read it
            # through a Kalman filter
            "estimator": {"available": bool(kind.reads_state),
                          "options": [_option_json(o) for o in ESTIMATOR_OPTIONS]},
        }

    def run(self, doc: Any, *, provisional_gamma: Any = None) -> dict[str, Any]:
        """Design and simulate ``doc`` as ``previewctl simulate`` does; what the page draws, or ``{"error"}``.

        ``provisional_gamma``: while a control is being moved, a document with
        ``gamma = "minimal"`` is designed at this gamma instead (the last
        minimal gamma times the margin; the result says ``"provisional": true``),
        so that the minimal gamma is computed when the weights settle only.
        """
        provisional = False
        if provisional_gamma is not None and isinstance(doc, dict) \
                and isinstance(doc.get("design"), dict) and doc["design"].get("gamma") == "minimal":
            doc = {**doc, "design": {k: v for k, v in doc["design"].items() if k != "margin"}
                   | {"gamma": provisional_gamma}}
            provisional = True
        with warnings.catch_warnings(record=True) as caught:
            warnings.simplefilter("always")
            try:
                out = self._run(doc) | {"provisional": provisional}
            except (ValueError, TypeError) as exc:  # ConfigError, DesignError, SimulationError, a bad value
                out = {"error": str(exc), "provisional": provisional}
        # what previewctl simulate writes on stderr, shown on the page
        out["warnings"] = list(dict.fromkeys(str(w.message) for w in caught))
        return out

    def analysis(self, doc: Any) -> dict[str, Any]:
        """The slower figures, asked for when the controls settle: the minimal gamma, the loop's margins."""
        try:
            cfg = self._config(doc)
            out: dict[str, Any] = {"minimal_gamma": None, "margins": None}
            if "gamma" in cfg.kind.bundle:
                out["minimal_gamma"] = cfg.design.bundle().minimal_gamma(cfg.model)
            out["margins"] = self._margins(cfg)
            return out
        except (ValueError, TypeError) as exc:
            return {"error": str(exc)}

    def export(self, doc: Any, *, name: str = "tuned") -> dict[str, Any]:
        """The TOML that ``previewctl simulate`` reproduces the page with, and a Python snippet."""
        try:
            cfg = self._config(doc)
            des = design_from_config(cfg)
        except (ValueError, TypeError) as exc:
            return {"error": str(exc)}
        head = (f"# previewctl simulate {name}.toml\n#\n# Written by previewctl tune"
                + (f" from {self.source}" if self.source else "") + f": {describe(cfg, des)}.\n")
        uses_csv = doc.get("reference", {}).get("kind") == "csv"
        if uses_csv:
            head += f"# The reference is read from {CSV_NAME} beside this file (exported with it).\n"
        text = head + "\n" + dumps(doc)
        return {"toml": text, "python": python_snippet(cfg, des, f"{name}.toml"),
                "csv": self.csv_text if uses_csv else None, "csv_name": CSV_NAME if uses_csv else None}

    # -- the work -------------------------------------------------------------------------
    def _config(self, doc: Any) -> Any:
        if not isinstance(doc, dict):
            raise ConfigError(f"the document: expected a table of tables, got {type(doc).__name__}")
        return parse_config(doc, base_dir=self.folder)

    def _run(self, doc: Any) -> dict[str, Any]:
        t0 = time.perf_counter()
        cfg = self._config(doc)
        sim = cfg.simulation
        if sim is None:
            raise ConfigError('the page needs a [reference] table (kind = "step", "ramp", "setpoints" '
                              'or "csv")')
        des = design_from_config(cfg)
        t1 = time.perf_counter()
        plant = cfg.model if sim.plant is None else sim.plant
        try:
            res = simulate(plant, des.controller, sim.reference, **sim.keywords())
        except SimulationError as exc:
            at = f"step {exc.step} (t = {exc.step * cfg.model.dt:g} s)"
            what = f"the closed loop diverged at {at}: {exc.reason}" if exc.result.diverged else exc.reason
            raise SimulationError(f"simulation failed: {what}", result=exc.result, step=exc.step,
                                  reason=exc.reason) from None
        t2 = time.perf_counter()
        metrics = metrics_dict(cfg, des, res)
        out: dict[str, Any] = {
            "describe": describe(cfg, des),
            "kind": des.kind,
            "steps": res.steps,
            "dt": res.dt,
            "t": _b64(res.t),
            "y": [_b64(res.y[:, j]) for j in range(res.y.shape[1])],
            "r": [_b64(res.r[:, j]) for j in range(res.r.shape[1])],
            "u": [_b64(res.u[:, i]) for i in range(res.u.shape[1])],
            "outputs": list(cfg.outputs),
            "inputs": list(cfg.inputs),
            "labels": dict(zip(("outputs", "inputs"), cfg.labels(), strict=True)),
            "metrics": metrics,
            "summary": summary_lines(metrics),
            "gamma": des.gamma,
            "minimal_gamma": des.minimal_gamma,
            "radius": _finite(res.closed_loop_radius) if res.closed_loop_radius is not None else None,
        }
        out |= self._gains_and_poles(cfg, des, res, plant)
        out["timing"] = {"design_ms": 1e3 * (t1 - t0), "simulate_ms": 1e3 * (t2 - t1),
                         "total_ms": 1e3 * (time.perf_counter() - t0)}
        return out

    def _gains_and_poles(self, cfg: Any, des: Any, res: Any, plant: Any) -> dict[str, Any]:
        from ..plots import preview_gains

        preview = des.preview
        out: dict[str, Any] = {"gains": None, "poles": None, "plant_poles": None, "plant_poles_note": None,
                               "design_radius": None}
        if preview is None:
            return out
        Kd, _ = preview_gains(des.controller)
        curves: dict[str, dict[str, Any]] = {}
        m, p = Kd.shape[1], Kd.shape[2]
        for i in range(m):
            for j in range(p):
                if len(curves) < MAX_GAIN_CURVES:
                    curves[f"{cfg.inputs[i]} <- {cfg.outputs[j]}"] = _b64(Kd[:, i, j])
        final = None
        if "gains" in res.extra and len(res.extra["gains"]) and des.controller is not preview:
            with_end = preview_gains(des.controller, res.extra["gains"][-1])[0]
            final = {name: _b64(with_end[:, i, j]) for (name, _), (i, j) in
                     zip(curves.items(), ((i, j) for i in range(m) for j in range(p)), strict=False)}
        z = np.asarray(preview.closed_loop_poles)
        out["gains"] = {"lag": Kd.shape[0], "initial": curves, "final": final}
        out["poles"] = [[float(v.real), float(v.imag)] for v in z]
        out["design_radius"] = float(preview.spectral_radius)
        # the loop on the simulated plant, when it is linear and another one (a mismatch)
        if des.controller is preview and isinstance(plant, DiscreteSystem) and plant is not cfg.model:
            cl = preview.closed_loop(plant).system
            if cl.nstates <= MAX_LOOP_POLES:
                zp = np.linalg.eigvals(np.asarray(cl.A))
                zp = zp[np.abs(zp) > 1e-12]  # the delay line's poles at the origin are not drawn
                out["plant_poles"] = [[float(v.real), float(v.imag)] for v in zp]
            else:
                out["plant_poles_note"] = (f"the simulated plant's loop has {cl.nstates} states: its poles "
                                           "are not drawn, its radius is in the table")
        return out

    def _margins(self, cfg: Any) -> dict[str, Any] | None:
        """python-control's margins of the loop broken at the plant input (one input, a fixed design)."""
        import control

        try:
            des = design_from_config(cfg)
        except DesignError:
            return None
        preview = des.preview
        sim = cfg.simulation
        plant = cfg.model if sim is None or sim.plant is None else sim.plant
        if preview is None or des.controller is not preview or cfg.model.m != 1 \
                or not isinstance(plant, DiscreteSystem):
            return None
        gm, pm, wg, wp = control.margin(preview.closed_loop(plant).loop)
        return {"gain_margin": _finite(gm), "phase_margin_deg": _finite(pm),
                "gain_crossover": _finite(wg), "phase_crossover": _finite(wp)}


def _option_json(o: Any) -> dict[str, Any]:
    """One :class:`~previewctl.kinds.Option` as the page's control description."""
    default = None if o.default is kinds.REQUIRED else o.default
    return {"name": o.name, "doc": o.doc, "type": o.type, "values": list(o.values),
            "default": _jsonable(default), "required": o.default is kinds.REQUIRED}


def _jsonable(v: Any) -> Any:
    if isinstance(v, tuple):
        return [_jsonable(x) for x in v]
    if isinstance(v, float) and not math.isfinite(v):
        return str(v)
    if v is None or isinstance(v, (bool, int, float, str, list, dict)):
        return v
    return repr(v)


def python_snippet(cfg: Any, des: Any, toml_name: str) -> str:
    """The same design and run in Python: the configuration read back, and the design call it makes."""
    kind = cfg.kind
    kw: list[str] = []
    d = cfg.design
    for key in kind.bundle:
        value = des.gamma if key == "gamma" else getattr(d, key)
        default = {"method": "structured", "form": "integral", "preview_disturbance": False}
        if value is None or (key in default and value == default[key]):
            continue
        if isinstance(value, np.ndarray):
            value = value.tolist()
        kw.append(f"{key}={value!r}")
    kw += [f"{k}={(v.tolist() if isinstance(v, np.ndarray) else v)!r}" for k, v in d.options.items()]
    fn = getattr(kind.design, "__name__", "design")
    call = f"pc.{fn}(cfg.model, {', '.join(kw)})" if kind.name in kinds.BUILTIN else \
        f"pc.kinds.get({kind.name!r}).design(cfg.model, {', '.join(kw)})"
    return "\n".join([
        "import previewctl as pc",
        "from previewctl.config import load_config, metrics_dict, design_from_config",
        "",
        f'cfg = load_config("{toml_name}")         # the exported file',
        "des = design_from_config(cfg)            # the design it describes, which is",
        f"ctrl = {call}",
        "sim = cfg.simulation",
        "plant = cfg.model if sim.plant is None else sim.plant",
        "res = pc.simulate(plant, ctrl, sim.reference, **sim.keywords())",
        "print(metrics_dict(cfg, des, res)[\"iae_total\"])",
        "",
    ])

