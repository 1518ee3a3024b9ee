"""Campaigns: cases per second on a Dask LocalCluster against plain loops in one process.

The servomechanism of section 4.1 under its fixed H-infinity preview controller (``Q = 20,
R = 1, h = 7``, gamma 10 % above the minimal one), 10240 plant variants (stiffness, load
inertia and input gain from a Latin hypercube), a unit step at 2 s, 151 samples of 0.2 s,
measurement noise 0.001; every case's plant is built, simulated and measured (IAE, overshoot,
settling time, max |u|), in tasks of the campaign's default size (``task_size = "auto"``: 1024
cases of a fixed design). Timed, in this process:

* a plain loop over ``pc.simulate`` (one case after the other; a sample of 1000 cases);
* the batch kernel alone: the same plants built and run by ``simulate_batch`` in blocks of
  ``task_size`` (the baseline of the issue's target: no metrics, no table);
* ``run_serial``: the campaign's own tasks (batch kernel, metrics, Arrow rows) in a loop, no Dask;

and on the ``LocalCluster`` ``run_campaign`` starts (``execute.connect``: its settings,
``execute.LOCAL_CLUSTER_CONFIG``; process workers, one thread each, forked from a forkserver that has
imported the library): 1 and 2 workers, the
tasks' wall time and the workers' CPU time (the cluster's start-up is given apart); then 1
worker with Dask's default worker settings, to show what those settings change. Three rounds of
all of them, each route's CPU time against the batch kernel's of its round (the load of the
shared machine drifts), medians reported. The per-task overhead is the slope of the workers' CPU
time against the number of tasks: the same 2048 cases in tasks of 8 and of 1024 on one worker (the
1-worker cluster of the last round). Prints the numbers and writes its section of docs/benchmarks.md.
Run: ``python benchmarks/bench_campaign.py`` (a few minutes; ``--quick`` for a smoke run that
writes nothing).
"""

from __future__ import annotations

import argparse
import contextlib
import os
import sys
import tempfile
import time
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import numpy as np

import previewctl as pc
from previewctl.campaign import make_plan, parse_campaign, run_campaign, run_serial
from previewctl.campaign.execute import _start_forkserver, _warm_up, connect
from previewctl.campaign.plan import FIXED_TASK_CASES
from previewctl.simulation import NoiseSpec, PlantBatch, simulate_batch

sys.path.insert(0, str(Path(__file__).resolve().parent))
from _report import machine, write_section

#: the design's gamma: ``"minimal"`` (``--quick``: the paper's 27.36 above it, without the bisection each
#: plan would run again, a tenth of a second each)
GAMMA: list[float | str] = ["minimal"]


def campaign(samples: int, task_size: int | str) -> dict[str, Any]:
    return {
        "campaign": {"name": "bench", "seed": 1, "samples": samples, "sampling": "lhs"},
        "plant": {
            "model": "servo",
            "stiffness": {"dist": "uniform", "low": 0.8, "high": 2.0},
            "inertia_load": {"dist": "lognormal", "median": 1.0, "sigma": 0.2},
            "input_gain": {"dist": "uniform", "low": -1.3, "high": -0.7},
        },
        "design": [{"name": "hinf", "kind": "preview", "Q": 20, "R": 1, "horizon": 7, "gamma": GAMMA[0]}],
        "reference": {"kind": "step", "time": 2.0},
        "simulation": {"duration": 30.0},
        "noise": {"std": 0.001},
        "metrics": {"names": ["iae", "overshoot_pct", "settling_time", "max_abs_u"]},
        "execution": {"task_size": task_size},
    }


def plain_loop(spec: Any, count: int) -> tuple[float, float]:
    """Wall and CPU seconds per case of pc.simulate + pc.step_metrics, one case after the other (the
    plan, drawn and designed once, not timed)."""
    plan, params = make_plan(spec)
    ctrl = plan.designs[0]
    t0, c0 = time.perf_counter(), time.process_time()
    for v in range(count):
        values = plan.values(params[v])
        res = pc.simulate(plan.plant(values), ctrl, plan.reference(values),
                          noise=NoiseSpec(0.001, seed=plan.seed_of(v)), on_divergence="flag")
        pc.step_metrics(res.t, res.y[:, 0], reference=res.r[:, 0])
    return (time.perf_counter() - t0) / count, (time.process_time() - c0) / count


def batch_kernel(spec: Any, task_size: int) -> tuple[float, float]:
    """Wall and CPU seconds per case of building the plants and simulate_batch, in blocks of
    task_size (the plan not timed)."""
    plan, params = make_plan(spec)
    ctrl = plan.designs[0]
    r = plan.reference({})
    t0, c0 = time.perf_counter(), time.process_time()
    for start in range(0, plan.variants, task_size):
        idx = range(start, min(start + task_size, plan.variants))
        plants = PlantBatch.from_systems([plan.plant(plan.values(params[v])) for v in idx])
        noise = np.stack([NoiseSpec(0.001, seed=plan.seed_of(v)).sample(plan.steps, 1) for v in idx])
        # the radius too: a campaign row carries it (BatchResult computes it when asked for)
        _ = simulate_batch(plants, ctrl, r, noise=noise).closed_loop_radius
    return (time.perf_counter() - t0) / plan.variants, (time.process_time() - c0) / plan.variants


def _cpu() -> float:
    return time.process_time()


#: whether the LocalClusters run process workers (``--quick``: threads of this process, the smoke run's
#: few seconds of CPU; the same code paths but the workers' start)
PROCESSES = [True]


@contextlib.contextmanager
def local_cluster(workers: int, *, defaults: bool = False) -> Iterator[tuple[Any, float]]:
    """A new LocalCluster of process workers, warmed up as run_campaign warms its own, and its start-up
    time: the one run_campaign starts (``execute.connect``: the campaign's settings, the workers forked
    from a forkserver that has imported the library), or one with Dask's ``defaults`` (each worker
    spawned, importing the library itself)."""
    import dask
    from distributed import Client, LocalCluster

    t0 = time.perf_counter()
    processes = PROCESSES[0]
    if not defaults:
        if processes:
            _start_forkserver()  # as run_campaign starts it, before the cluster
        client, cluster = connect(None, workers, processes, 60.0)
        try:
            start = time.perf_counter() - t0
            client.run(_warm_up)  # as run_campaign does: the imports are start-up, not the tasks' CPU
            yield client, start
        finally:
            client.close()
            cluster.close()
        return
    with dask.config.set({}), LocalCluster(
            n_workers=workers, threads_per_worker=1, processes=processes, dashboard_address=":0",
            silence_logs=40) as cluster, Client(cluster) as client:
        start = time.perf_counter() - t0
        client.run(_warm_up)
        yield client, start


def dask_run(client: Any, spec: Any, task_size: int) -> tuple[float, float]:
    """On the cluster of ``client``: wall seconds per case of run_campaign's tasks and the workers' CPU
    seconds per case (all their threads)."""
    with tempfile.TemporaryDirectory() as store:
        before = client.run(_cpu)
        run = run_campaign(spec, store, client=client, task_size=task_size)
        after = client.run(_cpu)
    cpu = sum(after[w] - before[w] for w in after)
    return (run.elapsed - run.start_up) / run.ran, cpu / run.ran


def _defaults_run(spec: Any, task: int) -> tuple[float, float]:
    """dask_run on 1 worker with Dask's default worker settings; a nanny started so leaves
    MALLOC_TRIM_THRESHOLD_ in this process's environment, where the next clusters' workers would inherit
    it: removed again."""
    saved = os.environ.get("MALLOC_TRIM_THRESHOLD_")
    try:
        with local_cluster(1, defaults=True) as (client, _):
            return dask_run(client, spec, task)
    finally:
        if saved is None:
            os.environ.pop("MALLOC_TRIM_THRESHOLD_", None)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--quick", action="store_true", help="small runs, write nothing")
    args = ap.parse_args()
    os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")
    PROCESSES[0] = not args.quick
    GAMMA[0] = "minimal" if not args.quick else 27.36
    # --quick: the smallest sizes that still run every route with more than one task each
    cases, loop_cases, over_cases, rounds = (64, 10, 32, 1) if args.quick else (10240, 1000, 2048, 3)
    task = FIXED_TASK_CASES if not args.quick else 16
    spec = parse_campaign(campaign(cases, "auto" if not args.quick else task))
    run_serial(parse_campaign(campaign(16, 16)))  # warm up: imports, first calls
    t_loop, c_loop = plain_loop(spec, loop_cases)
    names = ["batch", "serial", "w1", "w2", "defaults"]
    wall: dict[str, list[float]] = {k: [] for k in names}
    cpu: dict[str, list[float]] = {k: [] for k in names}
    ratio: dict[str, list[float]] = {k: [] for k in names}
    starts: dict[int, list[float]] = {1: [], 2: []}
    # rounds of every route, each against the batch kernel timed before and after it in the same
    # round: the load of the shared machine drifts over minutes, a round's ratios see the same load
    small = parse_campaign(campaign(over_cases, 8))
    for r in range(rounds):
        t_b, c_b = batch_kernel(spec, task)
        t0, c0 = time.perf_counter(), time.process_time()
        run_serial(spec)  # the plan included, as a user's call
        got = {"serial": ((time.perf_counter() - t0) / cases, (time.process_time() - c0) / cases)}
        with local_cluster(1) as (client, st):
            got["w1"] = dask_run(client, spec, task)
            starts[1].append(st)
            if r == rounds - 1:  # the per-task overhead: the same cases in small and large tasks, one worker
                _, c_small = dask_run(client, small, 8)
                _, c_big = dask_run(client, small, task)
        with local_cluster(2) as (client, st):
            got["w2"] = dask_run(client, spec, task)
            starts[2].append(st)
        got["defaults"] = _defaults_run(spec, task)
        t_b2, c_b2 = batch_kernel(spec, task)
        got["batch"] = ((t_b + t_b2) / 2, (c_b + c_b2) / 2)
        for k, (t, c) in got.items():
            wall[k].append(t)
            cpu[k].append(c)
            ratio[k].append(got["batch"][1] / c)
    med = {k: (float(np.median(wall[k])), float(np.median(cpu[k])), float(np.median(ratio[k]))) for k in names}
    c_batch = med["batch"][1]
    n_small, n_big = -(-over_cases // 8), -(-over_cases // task)
    overhead = (c_small - c_big) * over_cases / (n_small - n_big)
    labels = {
        "batch": f"batch kernel alone (plants + `simulate_batch`, blocks of {task})",
        "serial": "`run_serial`: the campaign's tasks in this process, no Dask",
        "w1": "`run_campaign`, LocalCluster, 1 worker",
        "w2": "`run_campaign`, LocalCluster, 2 workers",
        "defaults": "the same, 1 worker with Dask's default worker settings (profiler, MALLOC_TRIM_THRESHOLD_)",
    }
    lines = [
        "## Campaigns: cases per second on Dask against one process",
        "",
        f"`benchmarks/bench_campaign.py`: {cases} servo cases (fixed H-infinity preview design, "
        "3 uncertain parameters, 151 samples with noise; plant built, simulated and measured per case), "
        f"tasks of {task} cases (the default, `task_size = \"auto\"`). {machine()}.",
        "",
        "Wall: cases per second of wall time (the machine's 2 cores are shared with other jobs, so "
        "the 2-worker wall rate shows the load, not the scaling). CPU: cases per CPU-second of the "
        "process(es) that ran the cases (the workers' processes, all their threads, for Dask), the "
        "per-core throughput. The LocalCluster runs with the campaign's settings (no statistical "
        "profiler on the workers, glibc's malloc thresholds instead of Dask's MALLOC_TRIM_THRESHOLD_"
        "=65536; docs/campaigns.md); the last row with Dask's defaults. "
        f"Medians of {rounds} rounds; in each round every route runs once and its CPU time is "
        "divided into the batch kernel's of the same round (timed before and after the others): "
        "the last column is the median of those ratios, with their range.",
        "",
        "| route | wall cases/s | CPU: cases per CPU-s | CPU / batch kernel (range) |",
        "|---|---|---|---|",
        f"| plain loop over `pc.simulate` + `step_metrics` (round 1) | {1.0 / t_loop:.0f} | {1.0 / c_loop:.0f} "
        f"| {cpu['batch'][0] / c_loop:.2f} |",
    ]
    for k in names:
        t, c, r = med[k]
        lines.append(f"| {labels[k]} | {1.0 / t:.0f} | {1.0 / c:.0f} | {r:.2f} "
                     f"({min(ratio[k]):.2f}-{max(ratio[k]):.2f}) |")
    r1, r2 = med["w1"][2], med["w2"][2]
    lines += [
        "",
        f"- Per-task overhead, in worker CPU (one worker; {over_cases} cases in tasks of 8 against tasks "
        f"of {task}): {overhead * 1e3:.2f} ms per task, {overhead / task * 1e6:.1f} us per case at tasks "
        f"of {task}, {100 * overhead / task / c_batch:.1f} % of a case's CPU time.",
        f"- LocalCluster start-up: {np.median(starts[1]):.1f} s (1 worker), {np.median(starts[2]):.1f} s "
        "(2 workers), not in the rates (the forkserver, which imports the library once, is started by the "
        "first cluster of this process and forks the workers of the later ones; a sweep starts its own).",
        f"- Target of issue 13, the campaign's throughput per core at least 80 % of `simulate_batch`'s on "
        f"the same cases in one process: {'met' if min(r1, r2) >= 0.8 else 'not met'} ({100 * r1:.0f} % with "
        f"1 worker, {100 * r2:.0f} % with 2, medians in CPU time). The campaign's tasks also compute the "
        "metrics and build the Arrow rows, which the kernel alone does not; they build a task's plants "
        "at once (`pc.models.servo_variants`, one stacked zero-order hold), which the kernel's baseline "
        "builds one by one (`servomechanism` per case), hence the ratios above 1.",
    ]
    text = "\n".join(lines)
    print(text)
    if not args.quick:
        print(f"wrote {write_section('campaign', text)}")


if __name__ == "__main__":
    main()
