"""Shared by the campaign tests: small campaigns and a NaN-aware comparison of row tables."""

from __future__ import annotations

import copy
import os
import signal
import subprocess
import sys
import time
from pathlib import Path
from typing import Any

import numpy as np

import previewctl as pc
from previewctl.simulation import NoiseSpec

#: a small servo campaign: two uncertain parameters, a fixed H-infinity design and APC, noise, saturation
SERVO: dict[str, Any] = {
    "campaign": {"name": "test-servo", "seed": 11, "samples": 12, "sampling": "lhs"},
    "plant": {
        "model": "servo",
        "stiffness": {"dist": "uniform", "low": 0.9, "high": 2.0},
        "inertia_load": {"dist": "lognormal", "median": 1.0, "sigma": 0.15},
    },
    "design": [
        {"name": "hinf", "kind": "preview", "Q": 20, "R": 1, "horizon": 7, "gamma": "minimal", "margin": 1.2},
        {"name": "apc", "kind": "apc", "Q": 20, "R": 1, "horizon": 7, "Gamma": 0.01},
    ],
    "reference": {"kind": "step", "time": 2.0},
    "simulation": {"duration": 20.0},
    "noise": {"std": 0.002},
    "saturation": {"u_min": -4.0, "u_max": 4.0},
    "metrics": {"names": ["iae", "ise", "itae", "iae_sum", "overshoot_pct", "undershoot_pct", "rise_time",
                          "settling_time", "peak", "max_abs_error", "final_abs_error", "max_abs_u", "u_energy"],
                "worst": 2},
}


def servo(**changes: Any) -> dict[str, Any]:
    """A copy of :data:`SERVO` with tables updated (``campaign={"samples": 3}``); a new ``plant`` replaces it."""
    raw = copy.deepcopy(SERVO)
    for key, value in changes.items():
        if isinstance(value, dict) and isinstance(raw.get(key), dict) and not (key == "plant" and ("model" in value or "A" in value)):
            raw[key].update(value)
        else:
            raw[key] = value
    return raw


def same_rows(a: Any, b: Any) -> list[str]:
    """The columns in which two row tables differ (bitwise; NaN equals NaN); empty when equal."""
    if a.column_names != b.column_names or a.num_rows != b.num_rows:
        return ["<shape or columns>"]
    out = []
    for name in a.column_names:
        x, y = a.column(name).to_pylist(), b.column(name).to_pylist()
        if isinstance(x[0], float):
            if not np.array_equal(np.array(x, dtype=float), np.array(y, dtype=float), equal_nan=True):
                out.append(name)
        elif x != y:
            out.append(name)
    return out


def servo_designs() -> dict[str, Any]:
    """The designs of :data:`SERVO`, computed here on the nominal servo by the public functions."""
    nominal = pc.models.servomechanism()
    gamma = 1.2 * pc.minimal_gamma(nominal, Q=20, R=1, horizon=7)
    return {"hinf": pc.design_preview(nominal, Q=20, R=1, horizon=7, gamma=gamma),
            "apc": pc.design_apc(nominal, Q=20, R=1, horizon=7, Gamma=0.01)}


def direct(row: dict[str, Any], design: Any, *, steps: int = 101, noise: float = 0.002, u_lim: float = 4.0,
           **signals: Any) -> pc.SimulationResult:
    """The case of ``row`` (of a :data:`SERVO`-like campaign: a unit step at 2 s, dt = 0.2) rebuilt from
    its parameters and seed alone, run by pc.simulate (``signals``: a disturbance, say)."""
    plant = pc.models.servomechanism(stiffness=row["plant.stiffness"], inertia_load=row["plant.inertia_load"])
    r = np.where(np.arange(steps) * 0.2 >= 2.0, 1.0, 0.0)  # the step of [reference] at 2 s
    return pc.simulate(plant, design, r, noise=NoiseSpec(noise, seed=row["seed"]), u_min=-u_lim, u_max=u_lim,
                       on_divergence="flag", **signals)


def toml_text(raw: dict) -> str:
    """A tiny TOML writer for the test configs and campaigns (tables, arrays of tables, inline tables, numbers)."""
    def value(v: object) -> str:
        if isinstance(v, dict):
            return "{ " + ", ".join(f"{k} = {value(x)}" for k, x in v.items()) + " }"
        if isinstance(v, list):
            return "[" + ", ".join(value(x) for x in v) + "]"
        if isinstance(v, str):
            return f'"{v}"'
        if isinstance(v, bool):
            return "true" if v else "false"
        return repr(v)

    lines = []
    for name, tab in raw.items():
        items = tab if isinstance(tab, list) else [tab]
        for item in items:
            lines.append(f"[[{name}]]" if isinstance(tab, list) else f"[{name}]")
            lines += [f"{k} = {value(v)}" for k, v in item.items()]
    return "\n".join(lines) + "\n"


def sweep_until_a_part(camp: Path, store: Path, *options: str) -> subprocess.Popen[bytes]:
    """``previewctl sweep camp --out store --no-report *options`` in its own process group, returned
    once the store holds a part (the run is under way), with interactive signals restored."""
    from _helpers import interactive_signals

    env = dict(os.environ, OPENBLAS_NUM_THREADS="1")
    proc = subprocess.Popen([sys.executable, "-m", "previewctl", "sweep", str(camp), "--out", str(store),
                             "--no-report", *options],
                            env=env, cwd=Path(__file__).resolve().parent.parent, stdout=subprocess.PIPE,
                            stderr=subprocess.PIPE, start_new_session=True, preexec_fn=interactive_signals)
    t0 = time.time()
    while time.time() - t0 < 120 and proc.poll() is None:
        if store.exists() and list((store / "cases").glob("part-*.parquet")):
            break
        time.sleep(0.02)
    assert proc.poll() is None, proc.communicate()
    return proc


def ctrl_c_stops_in_one_message(proc: subprocess.Popen[bytes], store: Path, *, parts: int) -> None:
    """A terminal's Ctrl-C (SIGINT to the whole process group): exit 130, one message and no
    traceback, and the store holds every stored case once (at least ``parts`` of them)."""
    from previewctl.campaign import read_cases

    try:
        os.killpg(proc.pid, signal.SIGINT)
        _, err = proc.communicate(timeout=60)
    finally:
        if proc.poll() is None:
            os.killpg(proc.pid, signal.SIGKILL)
            proc.wait(timeout=30)
    text = err.decode()
    assert proc.returncode == 130, text
    assert "Traceback" not in text and "KeyboardInterrupt" not in text
    assert "interrupted: the finished tasks are stored" in text
    ids = read_cases(store).column("case_id").to_numpy()
    assert ids.size == np.unique(ids).size >= parts
