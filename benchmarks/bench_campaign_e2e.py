"""Campaigns end to end: ``previewctl sweep --no-report`` against ``run_serial`` in one process.

Two servo campaigns (stiffness, load inertia and input gain uncertain, a unit step at 2 s, 151
samples of 0.2 s, noise 0.001), each timed by wall clock from the command's start to its end
(the interpreter, the imports, the plan, the cluster's start, the tasks, the store) against
``run_serial`` on the same description in this process (the plan included, the imports not):

* adaptive-dominated, 5000 cases: 1250 variants under a fixed H-infinity design, APC at two
  adaptation gains and MRAC (3750 adaptive cases, one ``simulate`` each): the sweep runs on a
  LocalCluster of 2 workers (``execution = "auto"`` chooses it);
* fixed-design, 1000 cases: the H-infinity design alone; ``"auto"`` runs it in process.

Targets (issue 27): at most 0.6 x run_serial's wall time for the first, within 1.5 s of it for
the second. Since APC and MRAC run batched (``simulate_batch``), ``run_serial`` itself runs them
batched; the first campaign is also timed by the case-by-case route of earlier versions in this
process (``run_cases(..., one_by_one=True)`` over the same tasks: the ``run_serial`` the issue
measured against), and the sweep is reported against both. Three rounds, medians. Run: ``python benchmarks/bench_campaign_e2e.py`` (a few
minutes; ``--quick`` for a smoke run that writes nothing).
"""

from __future__ import annotations

import argparse
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path
from typing import Any

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))
from _report import machine, write_section

from previewctl.campaign import make_plan, parse_campaign, run_serial
from previewctl.campaign.evaluate import run_cases
from previewctl.campaign.execute import plan_tasks

HINF = {"name": "hinf", "kind": "preview", "Q": 20, "R": 1, "horizon": 7, "gamma": "minimal"}
ADAPTIVE = [
    {"name": "apc", "kind": "apc", "Q": 20, "R": 1, "horizon": 7, "Gamma": 0.01},
    {"name": "apc_fast", "kind": "apc", "Q": 20, "R": 1, "horizon": 7, "Gamma": 0.05},
    {"name": "mrac", "kind": "mrac", "Q": 20, "R": 1, "Gamma": 0.01},
]


def campaign(samples: int, adaptive: bool) -> dict[str, Any]:
    return {
        "campaign": {"name": "e2e", "seed": 3, "samples": samples, "sampling": "lhs"},
        "plant": {
            "model": "servo",
            "stiffness": {"dist": "uniform", "low": 0.8, "high": 2.0},
            "inertia_load": {"dist": "lognormal", "median": 1.0, "sigma": 0.2},
            "input_gain": {"dist": "uniform", "low": -1.3, "high": -0.7},
        },
        "design": [HINF, *(ADAPTIVE if adaptive else [])],
        "reference": {"kind": "step", "time": 2.0},
        "simulation": {"duration": 30.0},
        "noise": {"std": 0.001},
        "metrics": {"names": ["iae", "overshoot_pct", "settling_time", "max_abs_u"]},
    }


def _toml(raw: dict[str, Any]) -> str:
    def value(v: Any) -> str:
        if isinstance(v, dict):
            return "{ " + ", ".join(f"{k} = {value(x)}" for k, x in v.items()) + " }"
        if isinstance(v, str):
            return f'"{v}"'
        return repr(v)

    lines = []
    for name, tab in raw.items():
        for item in tab if isinstance(tab, list) else [tab]:
            lines.append(f"[[{name}]]" if isinstance(tab, list) else f"[{name}]")
            lines += [f"{k} = {value(v) if not isinstance(v, list) else repr(v).replace(chr(39), chr(34))}"
                      for k, v in item.items()]
    return "\n".join(lines) + "\n"


def sweep(raw: dict[str, Any]) -> tuple[float, str]:
    """Wall seconds of ``previewctl sweep CAMPAIGN --out STORE --no-report`` (a new process), its stderr."""
    with tempfile.TemporaryDirectory() as tmp:
        path = Path(tmp) / "c.toml"
        path.write_text(_toml(raw))
        env = dict(os.environ, OPENBLAS_NUM_THREADS="1")
        t0 = time.perf_counter()
        proc = subprocess.run([sys.executable, "-m", "previewctl", "sweep", str(path), "--out",
                               str(Path(tmp) / "store"), "--no-report"], env=env, capture_output=True,
                              text=True, timeout=1800)
        wall = time.perf_counter() - t0
    if proc.returncode != 0:
        raise RuntimeError(proc.stderr)
    return wall, proc.stderr + proc.stdout


def serial(raw: dict[str, Any]) -> float:
    """Wall seconds of ``run_serial`` in this (warm) process, the plan included."""
    t0 = time.perf_counter()
    run_serial(parse_campaign(raw))
    return time.perf_counter() - t0


def case_by_case(raw: dict[str, Any]) -> float:
    """Wall seconds of the case-by-case route of earlier versions (one ``pc.simulate`` per adaptive
    case) in this process, the plan included: the ``run_serial`` of the issue's measurement."""
    t0 = time.perf_counter()
    plan, params = make_plan(parse_campaign(raw))
    for ids in plan_tasks(plan, np.arange(plan.cases, dtype=np.int64)):
        run_cases(plan, ids, params[ids % plan.variants], one_by_one=True)
    return time.perf_counter() - t0


def serial_script(raw: dict[str, Any]) -> float:
    """Wall seconds of a new process running ``run_serial`` on the campaign file (a user's script:
    the interpreter and the imports included, as for the sweep)."""
    with tempfile.TemporaryDirectory() as tmp:
        path = Path(tmp) / "c.toml"
        path.write_text(_toml(raw))
        code = f"import previewctl.campaign as c; c.run_serial(c.load_campaign({str(path)!r}))"
        env = dict(os.environ, OPENBLAS_NUM_THREADS="1")
        t0 = time.perf_counter()
        subprocess.run([sys.executable, "-c", code], env=env, check=True, timeout=1800)
        return time.perf_counter() - t0


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--quick", action="store_true", help="small runs, write nothing")
    args = ap.parse_args()
    os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")
    rounds, big, fixed = (1, 16, 40) if args.quick else (3, 1250, 1000)
    run_serial(parse_campaign(campaign(4, True)))  # warm up: imports, compilation
    cases = {"adaptive": campaign(big, True), "fixed": campaign(fixed, False)}
    got: dict[str, dict[str, list[float]]] = {k: {"serial": [], "script": [], "sweep": [], "old": []}
                                              for k in cases}
    notes: dict[str, str] = {}
    for _ in range(rounds):
        for key, raw in cases.items():
            got[key]["serial"].append(serial(raw))
            if key == "adaptive":
                got[key]["old"].append(case_by_case(raw))
            got[key]["script"].append(serial_script(raw))
            wall, text = sweep(raw)
            got[key]["sweep"].append(wall)
            notes[key] = next((ln for ln in text.splitlines() if ln.startswith("about ")), "")
    med = {k: {r: float(np.median(v)) if v else float("nan") for r, v in d.items()} for k, d in got.items()}
    n_big = 4 * big
    a, f = med["adaptive"], med["fixed"]
    lines = [
        "## Campaigns end to end: `previewctl sweep` against `run_serial`",
        "",
        f"`benchmarks/bench_campaign_e2e.py`: wall time of `previewctl sweep CAMPAIGN --no-report` (a new "
        "process: interpreter, imports, plan, cluster, tasks, store) against `run_serial` on the same "
        f"campaign in the benchmark's process, medians of {rounds} rounds. {machine()}.",
        "",
        "| campaign | case by case (earlier `run_serial`, this process) | `run_serial` (this process) | "
        "`run_serial` (a new process) | `sweep --no-report` | sweep / case by case | sweep / run_serial | "
        "the sweep's choice |",
        "|---|---|---|---|---|---|---|---|",
        f"| {n_big} cases, 75 % adaptive (H-infinity, APC x 2, MRAC) | {a['old']:.1f} s | {a['serial']:.2f} s | "
        f"{a['script']:.2f} s | {a['sweep']:.2f} s | {a['sweep'] / a['old']:.2f} | {a['sweep'] / a['serial']:.2f} | "
        f"{notes['adaptive']} |",
        f"| {fixed} cases, fixed H-infinity | - | {f['serial']:.2f} s | {f['script']:.2f} s | {f['sweep']:.2f} s | - | "
        f"{f['sweep'] - f['serial']:+.2f} s | {notes['fixed']} |",
        "",
        "Since APC and MRAC run batched, `run_serial` runs them batched too: the first campaign's "
        f"`run_serial` is {a['old'] / a['serial']:.0f} x faster than the case-by-case route of earlier "
        "versions, the one issue 27 measured the sweep against, and its whole work is now below a "
        "LocalCluster's start-up, so the sweep runs it in process and pays the interpreter and the "
        "imports on top of it.",
        "",
        f"Targets of issue 27: at most 0.6 x for the first: against the case-by-case `run_serial` "
        f"{'met' if a['sweep'] <= 0.6 * a['old'] else 'not met'} ({a['sweep'] / a['old']:.2f}; rounds "
        f"{', '.join(f'{s / r:.2f}' for s, r in zip(got['adaptive']['sweep'], got['adaptive']['old'], strict=True))}), "
        f"against today's batched `run_serial` {'met' if a['sweep'] <= 0.6 * a['serial'] else 'not met'} "
        f"({a['sweep'] / a['serial']:.2f}; a new process's `run_serial` takes {a['script']:.2f} s); "
        f"within 1.5 s for the second ({'met' if f['sweep'] - f['serial'] <= 1.5 else 'not met'}, "
        f"{f['sweep'] - f['serial']:+.2f} s against this process's run_serial; "
        f"{f['sweep'] - f['script']:+.2f} s against a new process's). A new process pays the interpreter and "
        "the imports (about 1 s here) before any case.",
    ]
    text = "\n".join(lines)
    print(text)
    if not args.quick:
        print(f"wrote {write_section('campaign-e2e', text)}")


if __name__ == "__main__":
    main()
