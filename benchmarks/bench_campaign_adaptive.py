"""Adaptive campaigns at batch speed: the batched APC, MRAC and self-tuning laws against the case-by-case route.

The servo campaign of ``bench_campaign.py`` (stiffness, load inertia and input gain from a Latin
hypercube, a unit step at 2 s, 151 samples of 0.2 s, noise 0.001) under APC (``Q = 20, R = 1,
h = 7, Gamma = 0.01``), 1000 cases, and the same under MRAC and under the self-tuning controller
(``Q = 20, R = 1, h = 7``, its defaults; the batched route the lockstep kernel of
``adaptive/kernels/batch_self_tuning.py``, each member's own redesign checks). Timed in this process, in CPU
seconds (``time.process_time``), the plan (draws and designs) not timed:

* the case-by-case route of earlier versions: ``run_cases(..., one_by_one=True)`` (one
  ``pc.simulate`` per case, the plant built per case), the baseline;
* the batched route: ``run_cases`` (the campaign's default: one ``simulate_batch`` per task of
  1024 cases, the plants built at once by ``pc.models.servo_variants``).

Both produce the campaign's rows; the largest difference of their numbers (relative to each
value, 1 at least) is reported. Also: the plants alone (``servo_variants`` against one
``servomechanism`` per variant) and the kernel alone (``simulate_batch`` against a loop over
``pc.simulate``). Three rounds, each route against the baseline of its own round, medians.
Run: ``python benchmarks/bench_campaign_adaptive.py`` (a minute or two; ``--quick`` for a smoke
run that writes nothing).
"""

from __future__ import annotations

import argparse
import os
import sys
import time
from pathlib import Path
from typing import Any

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))
from _report import load, machine, write_section

import previewctl as pc
from previewctl.campaign import make_plan, parse_campaign
from previewctl.campaign.evaluate import run_cases
from previewctl.campaign.execute import plan_tasks
from previewctl.simulation import NoiseSpec, simulate_batch

DESIGNS = {
    "apc": {"name": "apc", "kind": "apc", "Q": 20, "R": 1, "horizon": 7, "Gamma": 0.01},
    "mrac": {"name": "mrac", "kind": "mrac", "Q": 20, "R": 1, "Gamma": 0.01},
    "self_tuning": {"name": "st", "kind": "self_tuning", "Q": 20, "R": 1, "horizon": 7},
}
LABELS = {
    "apc": "APC (`apc`, Gamma = 0.01)",
    "mrac": "MRAC (`mrac`, Gamma = 0.01)",
    "self_tuning": "self-tuning (`self_tuning`, defaults: a check every 10 samples)",
}


def campaign(samples: int, design: str) -> dict[str, Any]:
    return {
        "campaign": {"name": "bench-adaptive", "seed": 1, "samples": samples, "sampling": "lhs"},
        "plant": {
            "model": "servo",
            "stiffness": {"dist": "uniform", "low": 0.8, "high": 2.0},
            "inertia_load": {"dist": "lognormal", "median": 1.0, "sigma": 0.2},
            "input_gain": {"dist": "uniform", "low": -1.3, "high": -0.7},
        },
        "design": [DESIGNS[design]],
        "reference": {"kind": "step", "time": 2.0},
        "simulation": {"duration": 30.0},
        "noise": {"std": 0.001},
        "metrics": {"names": ["iae", "overshoot_pct", "settling_time", "max_abs_u"]},
    }


def rows(plan: Any, params: Any, one_by_one: bool) -> tuple[Any, float]:
    """The campaign's rows by one route, and its CPU seconds."""
    import pyarrow as pa

    tasks = plan_tasks(plan, np.arange(plan.cases, dtype=np.int64))
    c0 = time.process_time()
    table = pa.concat_tables([run_cases(plan, ids, params[ids % plan.variants], one_by_one=one_by_one)
                              for ids in tasks])
    return table, time.process_time() - c0


def largest_difference(a: Any, b: Any) -> float:
    """The largest difference of two row tables' numbers, relative to each value (1 at least);
    inf when a status or another text column differs."""
    worst = 0.0
    for name in a.column_names:
        x, y = a.column(name).to_pylist(), b.column(name).to_pylist()
        if any(isinstance(v, float) for v in y):
            xa, ya = np.array(x, dtype=float), np.array(y, dtype=float)
            if not np.array_equal(np.isnan(xa), np.isnan(ya)):
                return float("inf")
            ok = ~np.isnan(ya)
            if ok.any():
                worst = max(worst, float((np.abs(xa[ok] - ya[ok]) / np.maximum(np.abs(ya[ok]), 1.0)).max()))
        elif name != "error" and x != y:
            return float("inf")
    return worst


def plants(plan: Any, params: Any) -> tuple[float, float]:
    """CPU seconds of the plants of every variant: one servomechanism each, and servo_variants at once."""
    values = [plan.values(p) for p in params]
    c0 = time.process_time()
    for v in values:
        plan.plant(v)
    one = time.process_time() - c0
    c0 = time.process_time()
    plan.plant_matrices(values)
    return one, time.process_time() - c0


def kernel(plan: Any, params: Any, count: int) -> tuple[float, float]:
    """CPU seconds per case of the kernel alone: a loop over pc.simulate and one simulate_batch."""
    ctrl = plan.designs[0]
    r = plan.reference({})
    systems = [plan.plant(plan.values(p)) for p in params[:count]]
    noise = np.stack([NoiseSpec(0.001, seed=plan.seed_of(v)).sample(plan.steps, 1) for v in range(count)])
    c0 = time.process_time()
    for i, s in enumerate(systems):
        pc.simulate(s, ctrl, r, noise=noise[i], on_divergence="flag")
    loop = (time.process_time() - c0) / count
    c0 = time.process_time()
    simulate_batch(systems, ctrl, r, noise=noise)
    return loop, (time.process_time() - c0) / count


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--quick", action="store_true", help="small runs, write nothing")
    args = ap.parse_args()
    os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")
    cases, rounds = (24, 1) if args.quick else (1000, 3)
    load_start = load()
    lines = [
        "## Adaptive campaigns: the batched laws against the case-by-case route",
        "",
        f"`benchmarks/bench_campaign_adaptive.py`: {cases} servo cases (3 uncertain parameters, 151 samples "
        "with noise) under one adaptive design, every case's plant built, simulated and measured into the "
        "campaign's rows, in this process; CPU seconds (`time.process_time`), the plan not timed. The "
        "baseline is the case-by-case route of earlier versions (`run_cases(..., one_by_one=True)`: one "
        "`pc.simulate` per case), the batched route the campaign's default (one `simulate_batch` per task "
        f"of 1024 cases, the plants from `pc.models.servo_variants`). Medians of {rounds} rounds, each "
        f"ratio against the baseline of its own round (range in brackets). {machine()}.",
        "",
        "| design | case by case: cases per CPU-s | batched: cases per CPU-s | speed-up (range) | "
        "largest difference of the rows |",
        "|---|---|---|---|---|",
    ]
    speed: dict[str, float] = {}
    for name in DESIGNS:
        plan, params = make_plan(parse_campaign(campaign(cases, name)))
        small, small_params = make_plan(parse_campaign(campaign(12, name)))
        rows(small, small_params, False)  # warm up: first calls
        rows(small, small_params, True)
        base, fast, ratio, diff = [], [], [], 0.0
        for _ in range(rounds):
            slow_rows, c_slow = rows(plan, params, True)
            fast_rows, c_fast = rows(plan, params, False)
            base.append(c_slow)
            fast.append(c_fast)
            ratio.append(c_slow / c_fast)
            diff = max(diff, largest_difference(fast_rows, slow_rows))
        speed[name] = float(np.median(ratio))
        print(f"{name}: rounds {', '.join(f'{r:.2f}' for r in ratio)}", flush=True)
        lines.append(f"| {LABELS[name]} | "
                     f"{cases / np.median(base):.0f} | {cases / np.median(fast):.0f} | {speed[name]:.1f} x "
                     f"({min(ratio):.1f}-{max(ratio):.1f}) | {diff:.1e} |")
    plan, params = make_plan(parse_campaign(campaign(cases, "apc")))
    p_one, p_many = zip(*(plants(plan, params) for _ in range(rounds)), strict=True)
    k_loop, k_batch = zip(*(kernel(plan, params, min(cases, 200)) for _ in range(rounds)), strict=True)
    lines += [
        "",
        f"- The plants of {cases} servo variants: {1e6 * np.median(p_one) / cases:.0f} us each by "
        f"`servomechanism`, {1e6 * np.median(p_many) / cases:.1f} us by `servo_variants` (one stacked "
        f"`expm`; the same numbers), {np.median(np.array(p_one) / np.array(p_many)):.0f} x.",
        f"- The kernel alone, APC: {1e3 * np.median(k_loop):.2f} ms per case by `pc.simulate`, "
        f"{1e3 * np.median(k_batch):.3f} ms by `simulate_batch` ({min(cases, 200)} members), "
        f"{np.median(np.array(k_loop) / np.array(k_batch)):.0f} x.",
        f"- Target of issue 25, an APC campaign of 1000 servo cases at least 5 x faster per CPU-second than "
        f"the case-by-case route with the same rows to 1e-9: {'met' if speed['apc'] >= 5 else 'not met'} "
        f"({speed['apc']:.1f} x); a self-tuning one at least 3 x with the same redesign decisions: "
        f"{'met' if speed['self_tuning'] >= 3 else 'not met'} ({speed['self_tuning']:.1f} x; the decisions "
        "are tested equal member by member in tests/test_batch_self_tuning.py, the rows here).",
        f"- Load average of the machine (2 cores shared with other jobs): {load_start} at the start, "
        f"{load()} at the end.",
    ]
    text = "\n".join(lines)
    print(text)
    if not args.quick:
        print(f"wrote {write_section('campaign-adaptive', text)}")


if __name__ == "__main__":
    main()
