"""Campaigns end to end: ``previewctl sweep --no-report`` against ``run_serial``, in a new process and in this one.

Two servo campaigns (stiffness, load inertia and input gain uncertain, a unit step at 2 s, 151
samples of 0.2 s, noise 0.001), each timed from a command's start to its end:

* adaptive-dominated, 5000 cases: 1250 variants under a fixed H-infinity design, APC at two
  adaptation gains and MRAC (3750 adaptive cases, batched);
* fixed-design, 1000 cases: the H-infinity design alone.

Routes, every round, each campaign:

* ``run_serial`` in this process (warm: the library imported, the kernels loaded), the plan included;
* ``run_serial`` in a new process (``python -c "... run_serial(load_campaign(FILE))"``: what a user's
  script pays: the interpreter and the imports, then the same work);
* ``previewctl sweep FILE --out STORE --no-report`` (a new process: the interpreter, the imports, the
  plan, the store and its lock, the tasks, the parts written with fsync);
* the start-up alone (once a round): a new process that imports ``previewctl.campaign`` and does nothing else.

Wall seconds (``time.perf_counter``) and CPU seconds (the new process's, from ``getrusage``; this
process's ``time.process_time`` for the warm route). The machine's load average is read before and
after every round. The case-by-case route of earlier versions (``run_cases(..., one_by_one=True)``,
one ``pc.simulate`` per adaptive case: the ``run_serial`` issue 27 measured against) is timed once,
in the first round (about 100 s).

Targets (issue 27): at most 0.6 x run_serial's wall time for the first campaign, within 1.5 s of it
for the second. Run: ``python benchmarks/bench_campaign_e2e.py`` (a few minutes; ``--quick`` for a
smoke run that writes nothing).
"""

from __future__ import annotations

import argparse
import os
import resource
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
ROUTES = ("serial", "script", "sweep")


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


def _children_cpu() -> float:
    r = resource.getrusage(resource.RUSAGE_CHILDREN)
    return r.ru_utime + r.ru_stime


def _new_process(args: list[str]) -> tuple[float, float, str]:
    """Wall and CPU seconds of a new Python process running ``args``, and its output."""
    env = dict(os.environ, OPENBLAS_NUM_THREADS="1")
    cpu, t0 = _children_cpu(), time.perf_counter()
    proc = subprocess.run([sys.executable, *args], env=env, capture_output=True, text=True, timeout=1800)
    wall = time.perf_counter() - t0
    if proc.returncode != 0:
        raise RuntimeError(proc.stderr)
    return wall, _children_cpu() - cpu, proc.stderr + proc.stdout


def sweep(path: Path, store: Path) -> tuple[float, float, str]:
    """``previewctl sweep CAMPAIGN --out STORE --no-report`` in a new process."""
    return _new_process(["-m", "previewctl", "sweep", str(path), "--out", str(store), "--no-report"])


def serial_script(path: Path) -> tuple[float, float, str]:
    """``run_serial`` on the campaign file in a new process (a user's script)."""
    return _new_process(["-c", f"import previewctl.campaign as c; c.run_serial(c.load_campaign({str(path)!r}))"])


def start_only() -> tuple[float, float, str]:
    """A new process that imports ``previewctl.campaign`` and nothing else: the start-up both routes pay."""
    return _new_process(["-c", "import previewctl.campaign"])


def serial(raw: dict[str, Any]) -> tuple[float, float]:
    """Wall and CPU seconds of ``run_serial`` in this (warm) process, the plan included."""
    cpu, t0 = time.process_time(), time.perf_counter()
    run_serial(parse_campaign(raw))
    return time.perf_counter() - t0, time.process_time() - cpu


def case_by_case(raw: dict[str, Any]) -> float:
    """Wall seconds of the case-by-case route of earlier versions (one ``pc.simulate`` per adaptive
    case) in this process, the plan included: the ``run_serial`` of the issue's measurement."""
    t0 = time.perf_counter()
    plan, params = make_plan(parse_campaign(raw))
    for ids in plan_tasks(plan, np.arange(plan.cases, dtype=np.int64)):
        run_cases(plan, ids, params[ids % plan.variants], one_by_one=True)
    return time.perf_counter() - t0


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--quick", action="store_true", help="small runs, write nothing")
    args = ap.parse_args()
    os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")
    rounds, big, fixed = (1, 16, 40) if args.quick else (3, 1250, 1000)
    run_serial(parse_campaign(campaign(4, True)))  # warm up: imports, compiled kernels from their cache
    cases = {"adaptive": campaign(big, True), "fixed": campaign(fixed, False)}
    wall: dict[str, dict[str, list[float]]] = {k: {r: [] for r in ROUTES} for k in cases}
    cpu: dict[str, dict[str, list[float]]] = {k: {r: [] for r in ROUTES} for k in cases}
    old: list[float] = []
    start_wall: list[float] = []
    start_cpu: list[float] = []
    notes: dict[str, str] = {}
    loads: list[float] = []
    with tempfile.TemporaryDirectory() as tmp:
        files = {}
        for key, raw in cases.items():
            files[key] = Path(tmp) / f"{key}.toml"
            files[key].write_text(_toml(raw))
        for r in range(rounds):
            loads.append(os.getloadavg()[0])
            sw, sc, _ = start_only()  # the same for both campaigns
            start_wall.append(sw)
            start_cpu.append(sc)
            for key, raw in cases.items():
                w, c = serial(raw)
                wall[key]["serial"].append(w)
                cpu[key]["serial"].append(c)
                if key == "adaptive" and r == 0:
                    old.append(case_by_case(raw))
                for route, (w, c, text) in (
                    ("script", serial_script(files[key])),
                    ("sweep", sweep(files[key], Path(tmp) / f"store-{key}-{r}")),
                ):
                    wall[key][route].append(w)
                    cpu[key][route].append(c)
                    if route == "sweep":
                        notes[key] = next((ln for ln in text.splitlines() if ln.startswith("about ")), "")
            loads.append(os.getloadavg()[0])
    w = {k: {r: float(np.median(v)) for r, v in d.items()} for k, d in wall.items()}
    c = {k: {r: float(np.median(v)) for r, v in d.items()} for k, d in cpu.items()}
    a, f = w["adaptive"], w["fixed"]
    st_w, st_c = float(np.median(start_wall)), float(np.median(start_cpu))
    n_big = 4 * big

    def row(name: str, key: str, old_s: str) -> str:
        x, y = w[key], c[key]
        ratio = f"{x['sweep'] / x['serial']:.2f} x" if key == "adaptive" else f"{x['sweep'] - x['serial']:+.2f} s"
        ratio_new = (f"{x['sweep'] / x['script']:.2f} x" if key == "adaptive"
                     else f"{x['sweep'] - x['script']:+.2f} s")
        return (f"| {name} | {old_s} | {x['serial']:.2f} ({y['serial']:.2f}) | {x['script']:.2f} ({y['script']:.2f}) | "
                f"{x['sweep']:.2f} ({y['sweep']:.2f}) | {st_w:.2f} ({st_c:.2f}) | {ratio} | {ratio_new} | "
                f"{notes[key]} |")

    rounds_of = ", ".join(f"{s / r:.2f}" for s, r in zip(wall["adaptive"]["sweep"], wall["adaptive"]["serial"],
                                                        strict=True))
    lines = [
        "## Campaigns end to end: `previewctl sweep` against `run_serial`",
        "",
        "`benchmarks/bench_campaign_e2e.py`: wall seconds (CPU seconds in brackets) from a command's start to "
        "its end. `run_serial` runs in the benchmark's process (warm: the library imported) and in a new "
        "process (`python -c \"import previewctl.campaign as c; c.run_serial(c.load_campaign(FILE))\"`, as a "
        "user's script runs it); `sweep --no-report` is the whole command in a new process (interpreter, "
        "imports, plan, lock, store, tasks, parts written with fsync); `start-up` a new process that imports "
        f"`previewctl.campaign` and does nothing. Medians of {rounds} rounds; load average "
        f"{min(loads):.1f} to {max(loads):.1f} (read before and after each round) on the 2 cores. {machine()}.",
        "",
        "| campaign | case by case (earlier `run_serial`, this process, once) | `run_serial`, this process | "
        "`run_serial`, a new process | `sweep --no-report` | start-up | sweep against `run_serial` here | "
        "sweep against `run_serial` in a new process | the sweep's choice |",
        "|---|---|---|---|---|---|---|---|---|",
        row(f"{n_big} cases, 75 % adaptive (H-infinity, APC x 2, MRAC)", "adaptive",
            f"{old[0]:.1f} s ({a['sweep'] / old[0]:.2f} x)"),
        row(f"{fixed} cases, fixed H-infinity", "fixed", "-"),
        "",
        f"Targets of issue 27: the first campaign's sweep at most 0.6 x `run_serial`'s wall time: against "
        f"`run_serial` in this process {'met' if a['sweep'] <= 0.6 * a['serial'] else 'not met'} "
        f"({a['sweep'] / a['serial']:.2f} x; rounds {rounds_of}), against `run_serial` in a new process "
        f"{'met' if a['sweep'] <= 0.6 * a['script'] else 'not met'} ({a['sweep'] / a['script']:.2f} x), against "
        f"the case-by-case route the issue measured {'met' if a['sweep'] <= 0.6 * old[0] else 'not met'} "
        f"({a['sweep'] / old[0]:.2f} x). The second within 1.5 s of `run_serial`: against this process's "
        f"{'met' if f['sweep'] - f['serial'] <= 1.5 else 'not met'} ({f['sweep'] - f['serial']:+.2f} s), against a "
        f"new process's {'met' if f['sweep'] - f['script'] <= 1.5 else 'not met'} "
        f"({f['sweep'] - f['script']:+.2f} s).",
        "",
        f"Both campaigns are now below a second of work on one core (APC and MRAC run batched: "
        f"`run_serial` is {old[0] / a['serial']:.0f} x faster than the case-by-case route), far below a "
        "LocalCluster's start-up, so the sweep runs them in its own process, and a new process starts "
        f"({st_w:.2f} s here for the imports alone, {st_c:.2f} s of CPU) before any "
        "case: a warm process does not pay that, hence a sweep over 0.6 x of a warm `run_serial` for a "
        "campaign whose work is shorter than the start-up. Against `run_serial` as a script (the same start-up), "
        "the sweep's own costs (the store, its lock and checksums, the parts' fsync, the command line) are "
        f"the difference: {a['sweep'] - a['script']:+.2f} s and {f['sweep'] - f['script']:+.2f} s.",
    ]
    text = "\n".join(lines)
    print(text)
    if not args.quick:
        print(f"wrote {write_section('campaign-e2e', text)}")


if __name__ == "__main__":
    main()
