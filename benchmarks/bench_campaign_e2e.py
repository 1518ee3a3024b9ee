"""Campaigns end to end: ``previewctl sweep --no-report`` against ``run_serial``, in a new process and in this one.

Three servo campaigns (stiffness, load inertia and input gain uncertain, a unit step at 2 s, noise
0.001), each timed from a command's start to its end:

* adaptive-dominated, 5000 cases, 151 samples (30 s of 0.2 s): 1250 variants under a fixed
  H-infinity design, APC at two adaptation gains and MRAC (3750 adaptive cases, batched);
* fixed-design, 1000 cases, 151 samples: the H-infinity design alone;
* long: the first campaign's designs over 14000 variants (56000 cases) of 1501 samples (300 s), about
  20 s of ``run_serial`` on one core: what two workers are worth once the work outweighs the start-up.

Routes, every round, each campaign:

* ``run_serial`` in this process (warm: the library imported, the kernels loaded), the plan included;
* ``run_serial`` in a new process (``python -c "... run_serial(load_campaign(FILE))"``: what a user's
  script pays: the interpreter and the imports, then the same work);
* ``previewctl sweep FILE --out STORE --no-report`` (a new process: the interpreter, the imports, the
  plan, the store and its lock, the tasks, the parts written with fsync), as ``--execution auto``
  chooses, and with ``--execution process`` (every task in the command's process); on the long
  campaign also ``--execution dask`` (a LocalCluster of 2 workers);
* the start-up alone (once a round): a new process that imports ``previewctl.campaign`` and does nothing else;
* where the sweep's time goes (once a round, the first campaign, ``auto`` and ``process``): the same
  command in a new process that times its own phases (the imports, the plan, the store, the tasks, the
  parts written), the interpreter's start and exit being what the outside clock sees beyond them.

The new processes run with Python's bytecode cache (as an installed package has it; this machine's
environment sets ``PYTHONDONTWRITEBYTECODE``, which would add some 0.2 s of compiling to every start),
in a temporary folder (``PYTHONPYCACHEPREFIX``) filled by one untimed start.

Wall seconds (``time.perf_counter``) and CPU seconds (the new process's and its children's, from
``getrusage``; this process's ``time.process_time`` for the warm route). The machine's load average is
read before and after every round. The case-by-case route of earlier versions (``run_cases(...,
one_by_one=True)``, one ``pc.simulate`` per adaptive case: the ``run_serial`` issue 27 measured
against) is timed once, in the first round (about 50-100 s).

Targets (issue 27): at most 0.6 x run_serial's wall time for the first campaign, within 1.5 s of it
for the second. Run: ``python benchmarks/bench_campaign_e2e.py`` (10-15 minutes; ``--quick`` for a
smoke run that writes nothing).
"""

from __future__ import annotations

import argparse
import json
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
from previewctl.campaign.pool import POOL_START_COST, _start_pool

HINF = {"name": "hinf", "kind": "preview", "Q": 20, "R": 1, "horizon": 7, "gamma": "minimal"}
ADAPTIVE = [
    {"name": "apc", "kind": "apc", "Q": 20, "R": 1, "horizon": 7, "Gamma": 0.01},
    {"name": "apc_fast", "kind": "apc", "Q": 20, "R": 1, "horizon": 7, "Gamma": 0.05},
    {"name": "mrac", "kind": "mrac", "Q": 20, "R": 1, "Gamma": 0.01},
]
#: what the sweep's own phases are timed by (a new process: ``python -c PHASES FILE STORE EXECUTION``):
#: the functions the driver calls, wrapped, their seconds summed; the rest of the command is ``other``
PHASES = r"""
import json, os, sys, time
t0 = time.perf_counter()
import previewctl.cli
from previewctl.campaign import execute, spec
t1 = time.perf_counter()
spent = {}
def timed(module, name, key):
    real = getattr(module, name)
    def wrapper(*args, **kwargs):
        start = time.perf_counter()
        try:
            return real(*args, **kwargs)
        finally:
            spent[key] = spent.get(key, 0.0) + time.perf_counter() - start
    setattr(module, name, wrapper)
timed(spec, "load_campaign", "plan")
timed(execute, "make_plan", "plan")
for name in ("store_lock", "open_store", "finished_cases"):
    timed(execute, name, "store")
timed(execute, "run_cases", "tasks")
timed(execute, "run_pool", "pool")
timed(execute, "write_part", "writes")
# the command's own command line, so that it ends the process as `previewctl sweep` does (os._exit once
# done): the phases are written first, straight to the file descriptor
sys.argv = ["previewctl", "sweep", sys.argv[1], "--out", sys.argv[2], "--no-report", "--execution", sys.argv[3]]
end, main = os._exit, os.getpid()
def report(code):
    if os.getpid() == main:  # not a forked worker
        spent.update(imports=t1 - t0, total=time.perf_counter() - t0, code=code)
        os.write(1, ("PHASES " + json.dumps(spent) + "\n").encode())
    end(code)
os._exit = report
report(previewctl.cli.main())
"""
#: a ``previewctl sweep --execution dask`` (a LocalCluster of 2 workers) in a new process
#: (``python -c DASK_MEMORY FILE STORE on|off``) that reads its workers' CPU and page faults
#: (``getrusage`` on each worker, before and after the tasks the workers run) and whether they run
#: tuned (``memory.memory_tuned``); ``off``: the cluster's memory plugin not registered
DASK_MEMORY = r"""
import json, os, sys
import previewctl.cli
from previewctl.campaign import execute
from previewctl.campaign.memory import memory_tuned
if sys.argv[3] == "off":
    execute._tune_workers = lambda client: None
elif sys.argv[3] == "arena":  # the plugin and one malloc arena (M_ARENA_MAX = 1), tried, not adopted
    from distributed import WorkerPlugin
    class OneArena(WorkerPlugin):
        def setup(self, worker):
            import ctypes
            from previewctl.campaign.memory import tune_memory
            tune_memory()
            ctypes.CDLL(None).mallopt(-8, 1)
    execute._tune_workers = lambda client: client.register_plugin(OneArena(), name="one-arena")
got = {}
def usage():
    import resource
    r = resource.getrusage(resource.RUSAGE_SELF)
    return [r.ru_utime, r.ru_stime, r.ru_minflt]
real = execute._run
def run(client, run, tasks, ran, seen=None):
    before = client.run(usage)
    got["tuned"] = list(client.run(memory_tuned).values())
    try:
        return real(client, run, tasks, ran, seen)
    finally:
        after = client.run(usage)
        spent = [[a - b for a, b in zip(after[w], before[w])] for w in after if w in before]
        got.update(user=sum(u for u, _, _ in spent), sys=sum(s for _, s, _ in spent),
                   faults=sum(f for _, _, f in spent), tasks=len(tasks), cases=int(sum(t.size for t in tasks)))
execute._run = run
sys.argv = ["previewctl", "sweep", sys.argv[1], "--out", sys.argv[2], "--no-report", "--execution", "dask"]
end, main = os._exit, os.getpid()
def report(code):
    if os.getpid() == main:
        os.write(1, ("DASK " + json.dumps(dict(got, code=code)) + "\n").encode())
    end(code)
os._exit = report
report(previewctl.cli.main())
"""
PHASE_ROWS = (
    ("start", "interpreter start and exit (outside the command's own clock)"),
    ("imports", "imports (`previewctl.cli`, `previewctl.campaign`: numpy, scipy.linalg, the library)"),
    ("plan", "campaign file and plan (the designs on the nominal model, the draws)"),
    ("store", "store: lock, `campaign.json`, the parts already there"),
    ("tasks", "tasks in the command's process (`run_cases`, their first-call imports: pyarrow)"),
    ("wait", "waiting for the forked workers (the pool's start, the tasks, the rows back)"),
    ("writes", "parts written (Parquet, checksum, fsync of part, manifest, folder)"),
    ("other", "the rest (command line, progress, summary)"),
)


def campaign(samples: int, adaptive: bool, duration: float = 30.0) -> dict[str, Any]:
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
        "simulation": {"duration": duration},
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


#: the new processes' environment: one BLAS thread, Python's bytecode cache in a temporary folder
ENV: dict[str, str] = {}


def _new_process(args: list[str]) -> tuple[float, float, str]:
    """Wall and CPU seconds of a new Python process running ``args`` (its children included), and its output."""
    cpu, t0 = _children_cpu(), time.perf_counter()
    proc = subprocess.run([sys.executable, *args], env=ENV, capture_output=True, text=True, timeout=1800)
    wall = time.perf_counter() - t0
    if proc.returncode != 0:
        raise RuntimeError(proc.stderr)
    return wall, _children_cpu() - cpu, proc.stderr + proc.stdout


def sweep(path: Path, store: Path, execution: str = "auto") -> tuple[float, float, str]:
    """``previewctl sweep CAMPAIGN --out STORE --no-report --execution EXECUTION`` in a new process."""
    return _new_process(["-m", "previewctl", "sweep", str(path), "--out", str(store), "--no-report",
                         "--execution", execution])


def serial_script(path: Path) -> tuple[float, float, str]:
    """``run_serial`` on the campaign file in a new process (a user's script)."""
    return _new_process(["-c", f"import previewctl.campaign as c; c.run_serial(c.load_campaign({str(path)!r}))"])


def start_only() -> tuple[float, float, str]:
    """A new process that imports ``previewctl.campaign`` and nothing else: the start-up both routes pay."""
    return _new_process(["-c", "import previewctl.campaign"])


def phases(path: Path, store: Path, execution: str) -> dict[str, Any]:
    """A sweep in a new process that times its phases (:data:`PHASES`), the outside clock for the rest;
    also its wall and CPU seconds and its output, as :func:`sweep` gives them."""
    wall, cpu, text = _new_process(["-c", PHASES, str(path), str(store), execution])
    got = json.loads(next(ln for ln in text.splitlines() if ln.startswith("PHASES "))[7:])
    pool = got.pop("pool", 0.0)
    wait = max(pool - got.get("writes", 0.0), 0.0) if pool else 0.0
    inside = got["total"]
    out = {"start": wall - inside, "imports": got["imports"], "plan": got.get("plan", 0.0),
           "store": got.get("store", 0.0), "tasks": got.get("tasks", 0.0), "wait": wait,
           "writes": got.get("writes", 0.0)}
    out["other"] = inside - sum(v for k, v in out.items() if k != "start")
    return {**out, "wall": wall, "cpu": cpu, "text": text}


def serial(raw: dict[str, Any]) -> tuple[float, float]:
    """Wall and CPU seconds of ``run_serial`` in this (warm) process, the plan included."""
    cpu, t0 = time.process_time(), time.perf_counter()
    run_serial(parse_campaign(raw))
    return time.perf_counter() - t0, time.process_time() - cpu


def pool_start() -> float:
    """Wall seconds of a pool of 2 workers forked from this process: started, a no-op task each, shut down."""
    plan, params = make_plan(parse_campaign(campaign(4, True)))
    t0 = time.perf_counter()
    pool = _start_pool(plan, params, 2)
    for fut in [pool.submit(os.getpid) for _ in range(2)]:
        fut.result()
    pool.shutdown(wait=True)
    return time.perf_counter() - t0


def _spin(n: int) -> float:
    t0, x = time.perf_counter(), 0
    for i in range(n):
        x += i
    return time.perf_counter() - t0


def cores_free(n: int = 3_000_000) -> float:
    """How many cores two processes got just now: twice one spin loop's time alone over the time of two
    run at once (2.0: both cores free; 1.0: the other jobs leave one core's worth)."""
    import multiprocessing

    alone = _spin(n)
    with multiprocessing.get_context("fork").Pool(2) as pool:
        t0 = time.perf_counter()
        pool.map(_spin, [n, n])
        both = time.perf_counter() - t0
    return 2 * alone / both


def case_by_case(raw: dict[str, Any]) -> float:
    """Wall seconds of the case-by-case route of earlier versions (one ``pc.simulate`` per adaptive
    case) in this process, the plan included: the ``run_serial`` of the issue's measurement."""
    t0 = time.perf_counter()
    plan, params = make_plan(parse_campaign(raw))
    for ids in plan_tasks(plan, np.arange(plan.cases, dtype=np.int64)):
        run_cases(plan, ids, params[ids % plan.variants], one_by_one=True)
    return time.perf_counter() - t0


#: the variants of ``--dask-memory``: no plugin, the sweep's plugin, the plugin and one malloc arena (a Dask
#: worker runs its tasks on a thread, which glibc gives an arena of its own; tried, not adopted)
DASK_MODES = {"off": "without the plugin", "on": "the plugin (`memory.memory_plugin`)",
              "arena": "the plugin and `M_ARENA_MAX = 1`"}


def dask_memory(quick: bool, variants: int, runs: int) -> None:
    """The LocalCluster's workers with and without the memory plugin (``memory.memory_plugin``, which
    runs ``tune_memory`` on each worker), ``runs`` sweeps of each variant (:data:`DASK_MODES`), their
    order rotated from run to run, of the long campaign: the sweep's wall seconds, the workers' user and
    system CPU seconds and minor page faults in the tasks they ran (the driver runs the first tasks
    itself while the cluster starts, so per case)."""
    raw = campaign(variants, True, duration=30.0 if quick else 300.0)
    modes = list(DASK_MODES)
    got: dict[str, list[dict[str, Any]]] = {m: [] for m in modes}  # by mode, the runs in order
    loads = []
    with tempfile.TemporaryDirectory() as tmp:
        ENV.update(os.environ, OPENBLAS_NUM_THREADS="1")
        path = Path(tmp) / "long.toml"
        path.write_text(_toml(raw))
        for r in range(runs):
            for mode in modes[r % len(modes):] + modes[: r % len(modes)]:
                loads.append(os.getloadavg()[0])
                wall, _, text = _new_process(["-c", DASK_MEMORY, str(path), str(Path(tmp) / f"s-{mode}-{r}"), mode])
                row = json.loads(next(ln for ln in text.splitlines() if ln.startswith("DASK "))[5:])
                # a campaign the driver finished before its cluster started: nothing ran on the workers
                row = {"user": 0.0, "sys": 0.0, "faults": 0, "cases": 0, "tuned": [], **row, "wall": wall}
                got[mode].append(row)
                print(mode, f"wall {wall:.2f} s, workers: user {row['user']:.2f} s, sys {row['sys']:.2f} s, "
                      f"{row['faults']} faults, {row['cases']} cases, tuned {row['tuned']}", flush=True)
        loads.append(os.getloadavg()[0])
    text = dask_section(got, min(loads), max(loads), raw, runs)
    print(text)
    if not quick:
        print(f"wrote {write_section('campaign-dask-memory', text)}")


def dask_section(got: dict[str, list[dict[str, Any]]], low: float, high: float, raw: dict[str, Any],
                 runs: int) -> str:
    """The section of :func:`dask_memory`'s runs ``got`` (by mode), the load average from ``low`` to ``high``."""
    modes = list(DASK_MODES)

    def per(mode: str, key: str, scale: float = 1.0) -> list[float]:
        return [scale * x[key] / max(x["cases"], 1) for x in got[mode]]

    def cell(values: list[float], fmt: str) -> str:
        return f"{np.median(values):{fmt}} ({', '.join(f'{v:{fmt}}' for v in values)})"

    rows = [
        ("sweep, wall s", {m: [x["wall"] for x in got[m]] for m in modes}, ".2f"),
        ("workers' system CPU, ms per 1000 cases", {m: per(m, "sys", 1e6) for m in modes}, ".0f"),
        ("workers' user CPU, ms per 1000 cases", {m: per(m, "user", 1e6) for m in modes}, ".0f"),
        ("workers' minor page faults per case", {m: per(m, "faults") for m in modes}, ".1f"),
        ("cases the workers ran", {m: [x["cases"] for x in got[m]] for m in modes}, ".0f"),
    ]
    lines = [
        "## Campaigns on a LocalCluster: the workers' memory settings",
        "",
        f"`benchmarks/bench_campaign_e2e.py --dask-memory`: `previewctl sweep --no-report --execution dask` (a "
        f"LocalCluster of 2 workers, the driver running the first tasks while it starts) of the long campaign "
        f"({4 * raw['campaign']['samples']} cases, the first campaign's designs, {raw['simulation']['duration'] / 0.2 + 1:.0f} "
        "samples), in a new process, without the cluster's memory plugin, with it (`campaign.memory.memory_plugin`: "
        "`tune_memory` on each worker, numpy's huge pages off and glibc's `mallopt` settings), and with it and "
        "glibc's `M_ARENA_MAX = 1` (the tasks run on a thread of the worker, which glibc gives a malloc arena of "
        f"its own; tried, not adopted); {runs} runs each, their order rotated. The workers' CPU and page faults are read on each worker "
        "(`getrusage`) before and after the tasks they ran, per case (how many tasks the driver runs while the "
        "cluster starts varies). Medians, the runs in brackets; load average "
        f"{low:.1f} to {high:.1f} on the 2 shared cores. {machine()}.",
        "",
        "| | " + " | ".join(DASK_MODES.values()) + " |",
        "|---|" + "---|" * len(modes),
        *(f"| {name} | " + " | ".join(cell(v[m], fmt) for m in modes) + " |" for name, v, fmt in rows),
    ]
    return "\n".join(lines)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--quick", action="store_true", help="small runs, write nothing")
    ap.add_argument("--long-samples", type=int, default=14000, help="variants of the long campaign")
    ap.add_argument("--dask-memory", action="store_true",
                    help="only the LocalCluster's workers with and without the memory plugin (the long campaign)")
    ap.add_argument("--runs", type=int, default=4, help="runs of each with --dask-memory")
    args = ap.parse_args()
    os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")
    if args.dask_memory:
        dask_memory(args.quick, 400 if args.quick else args.long_samples, 1 if args.quick else args.runs)
        return
    rounds, big, fixed, long_n = (1, 16, 40, 8) if args.quick else (3, 1250, 1000, args.long_samples)
    spin = 200_000 if args.quick else 3_000_000
    run_serial(parse_campaign(campaign(4, True)))  # warm up: imports, compiled kernels from their cache
    cases = {"adaptive": campaign(big, True), "fixed": campaign(fixed, False),
             "long": campaign(long_n, True, duration=300.0 if not args.quick else 30.0)}
    # the first campaign's sweeps (auto, process) are the runs that time their phases; a quick run
    # leaves out what goes through the same code
    routes = {"adaptive": ("serial", "script", "sweep", "process"), "fixed": ("serial", "script", "sweep", "process"),
              "long": ("serial", "script", "sweep", "process", "dask")}
    if args.quick:  # the smoke run (about 2 s of CPU): one new process, the first campaign's sweep
        routes.update(adaptive=("serial", "sweep"), fixed=("serial",), long=("serial",))
    wall: dict[str, dict[str, list[float]]] = {k: {r: [] for r in routes[k]} for k in cases}
    cpu: dict[str, dict[str, list[float]]] = {k: {r: [] for r in routes[k]} for k in cases}
    old: list[float] = []
    start_wall: list[float] = []
    start_cpu: list[float] = []
    pools: list[float] = []
    free: list[float] = []
    prof: dict[str, list[dict[str, float]]] = {"auto": [], "process": []}
    notes: dict[str, str] = {}
    loads: list[float] = []
    with tempfile.TemporaryDirectory() as tmp:
        ENV.update(os.environ, OPENBLAS_NUM_THREADS="1")
        if not args.quick:  # a smoke run has no untimed start to fill a new cache: the installed one
            ENV.update(PYTHONPYCACHEPREFIX=str(Path(tmp) / "pycache"))
            ENV.pop("PYTHONDONTWRITEBYTECODE", None)
        files = {}
        for key, raw in cases.items():
            files[key] = Path(tmp) / f"{key}.toml"
            files[key].write_text(_toml(raw))
        if not args.quick:
            sweep(files["fixed"], Path(tmp) / "store-cache", "process")  # fills the bytecode cache, untimed
        for r in range(rounds):
            loads.append(os.getloadavg()[0])
            sw, sc, _ = start_only() if not args.quick else (np.nan, np.nan, "")  # the same for every campaign
            start_wall.append(sw)
            start_cpu.append(sc)
            pools.append(pool_start())
            free.append(cores_free(spin))
            for key, raw in cases.items():
                w, c = serial(raw)
                wall[key]["serial"].append(w)
                cpu[key]["serial"].append(c)
                if key == "adaptive" and r == 0:
                    old.append(case_by_case(raw) if not args.quick else np.nan)
                for route in routes[key][1:]:
                    store = Path(tmp) / f"store-{key}-{route}-{r}"
                    execution = {"sweep": "auto"}.get(route, route)
                    if route == "script":
                        w, c, text = serial_script(files[key])
                    elif key == "adaptive":
                        got = phases(files[key], store, execution)
                        prof[execution].append(got)
                        w, c, text = got["wall"], got["cpu"], got["text"]
                    else:
                        w, c, text = sweep(files[key], store, execution)
                    wall[key][route].append(w)
                    cpu[key][route].append(c)
                    if route == "sweep":
                        notes[key] = next((ln for ln in text.splitlines() if ln.startswith("about ")), "")
            loads.append(os.getloadavg()[0])
            free.append(cores_free(spin))
    every = ("serial", "script", "sweep", "process", "dask")  # a route not run (--quick): NaN, shown "-"
    w = {k: {r: float(np.median(d[r])) if d.get(r) else np.nan for r in every} for k, d in wall.items()}
    c = {k: {r: float(np.median(d[r])) if d.get(r) else np.nan for r in every} for k, d in cpu.items()}
    a, f, g = w["adaptive"], w["fixed"], w["long"]
    st_w, st_c = float(np.median(start_wall)), float(np.median(start_cpu))
    n_big, n_long = 4 * big, 4 * long_n

    def cell(key: str, route: str) -> str:
        return f"{w[key][route]:.2f} ({c[key][route]:.2f})" if np.isfinite(w[key][route]) else "-"

    def against(key: str, route: str, base: str) -> str:
        x = w[key]
        if not np.isfinite(x[base] + x[route]):
            return "-"
        return f"{x[route] / x[base]:.2f} x" if key != "fixed" else f"{x[route] - x[base]:+.2f} s"

    def row(name: str, key: str) -> str:
        return (f"| {name} | {cell(key, 'serial')} | {cell(key, 'script')} | {cell(key, 'sweep')} | "
                f"{cell(key, 'process')} | {cell(key, 'dask')} | {against(key, 'sweep', 'serial')} | "
                f"{against(key, 'sweep', 'script')} | {notes.get(key, '-')} |")

    def rounds_of(key: str, base: str) -> str:
        return ", ".join(f"{s / b:.2f}" for s, b in zip(wall[key].get("sweep", []), wall[key].get(base, []),
                                                          strict=False))

    def cpu_ratio(key: str, route: str) -> str:
        return f"{c[key][route] / c[key]['script']:.2f} x"

    def cpu_rounds(key: str, route: str) -> str:
        return ", ".join(f"{s / b:.2f}" for s, b in zip(cpu[key].get(route, []), cpu[key].get("script", []),
                                                          strict=False))

    def ratio(key: str, base: str) -> float:
        return w[key]["sweep"] / w[key][base]

    keys = ["wall", "cpu", *(k for k, _ in PHASE_ROWS)]
    med = {e: {k: float(np.median([p[k] for p in prof[e]])) if prof[e] else np.nan for k in keys} for e in prof}
    # the floor of a new process on the first campaign: its start-up, then the work shared by two cores
    floor = st_w + a["serial"] / 2
    lines = [
        "## Campaigns end to end: `previewctl sweep` against `run_serial`",
        "",
        "`benchmarks/bench_campaign_e2e.py`: wall seconds (CPU seconds in brackets, a new process's with its "
        "children's) from a command's start to its end. `run_serial` runs in the benchmark's process (warm: the "
        "library imported) and in a new process (`python -c \"import previewctl.campaign as c; "
        "c.run_serial(c.load_campaign(FILE))\"`, as a user's script runs it); `sweep --no-report` is the whole "
        "command in a new process (interpreter, imports, plan, lock, store, tasks, parts written with fsync), as "
        "`--execution auto` chooses, and with `--execution process` (every task in its own process) and, on the "
        "long campaign, `dask` (a LocalCluster of 2 workers); `start-up` a new process that imports "
        "`previewctl.campaign` and does nothing. New processes use Python's bytecode cache (as an installed "
        f"package does). Medians of {rounds} rounds; load average {min(loads):.1f} to {max(loads):.1f} (read "
        f"before and after each round) on the 2 cores, shared with other jobs; the cores two processes got at "
        f"those times (two spin loops at once against one alone) {min(free):.1f} to {max(free):.1f}. {machine()}.",
        "",
        "| campaign | `run_serial`, this process | `run_serial`, a new process | `sweep` (auto) | "
        "`sweep --execution process` | `sweep --execution dask` | sweep against `run_serial` here | "
        "sweep against `run_serial` in a new process | the sweep's choice |",
        "|---|---|---|---|---|---|---|---|---|",
        row(f"{n_big} cases, 75 % adaptive (H-infinity, APC x 2, MRAC), 151 samples", "adaptive"),
        row(f"{fixed} cases, fixed H-infinity, 151 samples", "fixed"),
        row(f"{n_long} cases, the first campaign's designs, 1501 samples", "long"),
        "",
        f"Start-up (a new process importing `previewctl.campaign`): {st_w:.2f} s ({st_c:.2f} s of CPU). A pool of "
        f"2 workers forked from a warm process, started, a no-op task each and shut down: "
        f"{1e3 * float(np.median(pools)):.0f} ms (`POOL_START_COST` = {POOL_START_COST:g} s). The case-by-case "
        f"route of earlier versions (the `run_serial` of the issue's 0.73 x) on the first campaign: {old[0]:.1f} s, "
        f"against which the sweep takes {a['sweep'] / old[0]:.2f} x.",
        "",
        f"Where the sweep's wall time goes, first campaign ({n_big} cases; seconds, medians of {rounds} runs "
        "of the command timing its own phases):",
        "",
        "| phase | `--execution process` | auto (forked workers) |",
        "|---|---|---|",
        *(f"| {label} | {med['process'][k]:.3f} | {med['auto'][k]:.3f} |" for k, label in PHASE_ROWS),
        f"| the command, outside clock | {med['process']['wall']:.3f} | {med['auto']['wall']:.3f} |",
        "",
        f"Targets of issue 27: the first campaign's sweep at most 0.6 x `run_serial`'s wall time: against "
        f"`run_serial` in this process {'met' if a['sweep'] <= 0.6 * a['serial'] else 'not met'} "
        f"({a['sweep'] / a['serial']:.2f} x; rounds {rounds_of('adaptive', 'serial')}), against `run_serial` in a "
        f"new process {'met' if a['sweep'] <= 0.6 * a['script'] else 'not met'} ({a['sweep'] / a['script']:.2f} x; "
        f"rounds {rounds_of('adaptive', 'script')}). The second within 1.5 s of `run_serial`: against this "
        f"process's {'met' if f['sweep'] - f['serial'] <= 1.5 else 'not met'} ({f['sweep'] - f['serial']:+.2f} s), "
        f"against a new process's {'met' if f['sweep'] - f.get('script', np.nan) <= 1.5 else 'not met'} "
        f"({f['sweep'] - f.get('script', np.nan):+.2f} s). The long campaign: {ratio('long', 'serial'):.2f} x "
        f"`run_serial` here (rounds {rounds_of('long', 'serial')}), {ratio('long', 'script'):.2f} x in a new process "
        f"(rounds {rounds_of('long', 'script')}); 0.6 x of a warm `run_serial` "
        f"{'met' if g['sweep'] <= 0.6 * g['serial'] else 'not met'}, of `run_serial` in a new process "
        f"{'met' if g['sweep'] <= 0.6 * g['script'] else 'not met'}. What does not depend on the load: the CPU "
        f"seconds of the sweep's whole process tree (the command and its forked workers) over those of "
        f"`run_serial` in a new process, {cpu_ratio('long', 'sweep')} (rounds {cpu_rounds('long', 'sweep')}; "
        f"`--execution process`: {cpu_ratio('long', 'process')}); two cores give at best half the CPU seconds "
        "as wall seconds, so the sweep reaches 0.6 x only below 1.2 x. (The LocalCluster's workers are not the "
        "command's children: the CPU seconds of `--execution dask` leave them out.)",
        "",
        f"The floor of the first campaign, on two free cores: a new process's start-up ({st_w:.2f} s) before any "
        f"case, then the work ({a['serial']:.2f} s on one core) split in two, {floor:.2f} s: "
        f"{floor / a['serial']:.2f} x a warm `run_serial` (the start-up alone is {st_w / a['serial']:.2f} x: 0.6 x is "
        f"out of any new process's reach while the work is shorter than its start), {floor / a['script']:.2f} x "
        "one in a new process, before the pool's and the store's own costs (the phases above) and with both "
        "cores free (the probe above says how far they were).",
    ]
    text = "\n".join(lines)
    print(text)
    if not args.quick:
        print(f"wrote {write_section('campaign-e2e', text)}")


if __name__ == "__main__":
    main()
