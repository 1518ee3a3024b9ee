"""One step of a runtime controller driven from a user's own loop: adaptive against fixed.

A user who runs the controller on a machine calls ``rt.step(x, y, r_window)`` once a
sample. This script times that call for the fixed preview runtime
(``runtime_for(design_preview(...))``) and for the adaptive runtimes built on the same
design (APC with the tracking and the nominal error model, MRAC), on the servomechanism
(h = 7) and on the cart-table of ZMP walking (h = 320, 5 ms), with the default options
(normalized law, Gamma = 0.01 I, projection "auto"). The two are timed alternately in one
process (medians of the per-step time over repeated runs of 2000 steps), so the ratio
``adaptive / fixed`` is what to read on a noisy machine. Target (issue 10): at most 3.

Run: ``python benchmarks/bench_runtime_step.py`` (about half a minute; ``--quick`` for a
smoke run that writes nothing). Writes its section of docs/benchmarks.md.
"""

from __future__ import annotations

import argparse
import statistics
import sys
import time
from pathlib import Path
from typing import Any

import numpy as np

import previewctl as pc
from previewctl.runtime import runtime_for

sys.path.insert(0, str(Path(__file__).resolve().parent))
from _report import machine, write_section

TARGET = 3.0


def cart_table(zc: float = 0.814, g: float = 9.81, dt: float = 0.005) -> pc.DiscreteSystem:
    """State [c, c', c''], jerk input, ZMP output p = c - (zc/g) c''; exact ZOH of the triple integrator."""
    A = np.array([[1.0, dt, dt**2 / 2], [0.0, 1.0, dt], [0.0, 0.0, 1.0]])
    B = np.array([[dt**3 / 6], [dt**2 / 2], [dt]])
    return pc.DiscreteSystem(A, B, np.array([[1.0, 0.0, -zc / g]]), dt=dt)


def per_step(design: Any, steps: int) -> float:
    """Seconds per ``step`` call over ``steps`` samples of a closed loop on the design model."""
    rt = runtime_for(design)
    sysm = design.system
    h1 = rt.horizon + 1
    r = np.sign(np.sin(np.arange(steps + h1) * 2 * np.pi / 200))[:, None] * np.ones(sysm.p)
    A, B, C = sysm.A, sysm.B, sysm.C
    x = np.zeros(sysm.n)
    rt.reset()
    t0 = time.perf_counter()
    for k in range(steps):
        u = rt.step(x, C @ x, r[k : k + h1])
        x = A @ x + B @ u
    dt = time.perf_counter() - t0
    # the plant's two products are in both timings; take them out
    t1 = time.perf_counter()
    for _ in range(steps):
        x2 = A @ x + B @ u
        C @ x2
    return (dt - (time.perf_counter() - t1)) / steps


def cases() -> list[dict[str, Any]]:
    servo = pc.models.servomechanism()
    cart = cart_table()
    sd = {"Q": 20, "R": 1, "horizon": 7, "gamma": 27.36}
    cd = {"Q": 1, "R": 1e-6, "horizon": 320}
    return [
        {"name": "servo, h = 7: APC tracking", "fixed": pc.design_preview(servo, **sd),
         "adaptive": pc.design_apc(servo, **sd, Gamma=0.01)},
        {"name": "servo, h = 7: APC nominal", "fixed": pc.design_preview(servo, **sd),
         "adaptive": pc.design_apc(servo, **sd, Gamma=0.01, error_model="nominal")},
        {"name": "servo: MRAC", "fixed": pc.design_preview(servo, Q=20, R=1, horizon=0),
         "adaptive": pc.design_mrac(servo, Q=20, R=1, Gamma=1.0)},
        {"name": "cart-table, h = 320: APC tracking", "fixed": pc.design_preview(cart, **cd),
         "adaptive": pc.design_apc(cart, **cd, Gamma=0.01)},
    ]


def measure(c: dict[str, Any], steps: int, repeat: int) -> dict[str, Any]:
    fixed, adaptive = [], []
    for _ in range(repeat):  # alternate, so both see the same machine
        fixed.append(per_step(c["fixed"], steps))
        adaptive.append(per_step(c["adaptive"], steps))
    f, a = statistics.median(fixed), statistics.median(adaptive)
    return {"name": c["name"], "fixed": f, "adaptive": a, "ratio": a / f}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--quick", action="store_true", help="short runs, write nothing")
    args = ap.parse_args()
    steps, repeat = (200, 2) if args.quick else (2000, 9)
    rows = []
    for c in cases():
        rows.append(measure(c, steps, repeat))
        r = rows[-1]
        print(f"| {r['name']} | {r['fixed'] * 1e6:.1f} us | {r['adaptive'] * 1e6:.1f} us | {r['ratio']:.2f} |",
              flush=True)
    if args.quick:
        return
    worst = max(r["ratio"] for r in rows)
    lines = [
        "## A runtime step from a user's loop: adaptive against fixed",
        "",
        "`benchmarks/bench_runtime_step.py`: `rt = runtime_for(design)`, then `rt.step(x, y, r_window)` once a "
        "sample in a Python loop (the plant's own products subtracted), the fixed preview runtime and the "
        "adaptive one on the same design timed alternately, medians of 9 runs of 2000 steps. Default options "
        "(normalized law, Gamma = 0.01 I, projection \"auto\"); the MRAC row's fixed baseline is the h = 0 design "
        "it starts from. The record of a step (`rt.record()`) is built only when asked for.",
        "",
        f"Machine: {machine()}.",
        "",
        "| case | fixed step | adaptive step | ratio |",
        "|---|---:|---:|---:|",
        *(f"| {r['name']} | {r['fixed'] * 1e6:.1f} us | {r['adaptive'] * 1e6:.1f} us | {r['ratio']:.2f} |"
          for r in rows),
        "",
        f"Target of issue 10: at most {TARGET:g}x the fixed step: worst ratio {worst:.2f}, "
        f"**{'met' if worst <= TARGET else 'not met'}**. (Before this issue: 24 us on the servo and 89 us on "
        "the cart-table, where a scalar Gamma was stored as a dense 325 x 325 matrix and scanned twice a step.)",
    ]
    print(f"written to {write_section('runtime-step', chr(10).join(lines))}")


if __name__ == "__main__":
    main()
