"""Output-feedback preview control against the state-feedback design it reads through a filter (issue 21).

Two ratios, each against its baseline measured alternately in the same process:

* a design with an estimator, ``design_preview(..., estimator=design_kalman(...))``, against the same
  design without one, at h = 1000 on the servo (the issue's bound: 1.5x);
* one sample of the output-feedback runtime from a user's loop, ``step(None, y, r_window)`` then
  ``applied(u)``, against one sample of the state-feedback runtime, ``step(x, y, r_window)`` then
  ``applied(u)``, on the servo at h = 7 and the cart-table walking model at h = 320 (the issue's bound:
  2x).

Run: ``python benchmarks/bench_output_feedback.py`` (about 20 s; ``--quick`` for a smoke run that
writes nothing). Writes its section of docs/benchmarks.md. Medians over alternating rounds; read the
ratios (2 shared cores).
"""

from __future__ import annotations

import argparse
import os
import statistics
import sys
import time
from pathlib import Path
from typing import Any

import numpy as np

import previewctl as pc
from previewctl.kinds import runtime_of

sys.path.insert(0, str(Path(__file__).resolve().parent))
from _report import machine, write_section


def user_loop(rt: Any, reads_state: bool, ys: np.ndarray, r: np.ndarray) -> float:
    """Seconds per sample of ``step`` + ``applied`` from a user's loop."""
    x = np.zeros(rt.n)
    rt.reset()
    t0 = time.perf_counter()
    for k in range(len(ys)):
        u = rt.step(x if reads_state else None, ys[k], r)
        rt.applied(u)
    return (time.perf_counter() - t0) / len(ys)


def step_ratio(name: str, plant: pc.DiscreteSystem, h: int, steps: int, rounds: int) -> dict[str, Any]:
    est = pc.design_kalman(plant, W=1e-4, V=1e-4)
    sf = pc.design_preview(plant, Q=20, R=1, horizon=h)
    of = pc.design_preview(plant, Q=20, R=1, horizon=h, estimator=est)
    a, b = runtime_of(sf), runtime_of(of)
    ys = 1e-3 * np.random.default_rng(0).standard_normal((steps, plant.p))
    r = np.ones((h + 1, plant.p))
    times: dict[str, list[float]] = {"state": [], "output": []}
    for _ in range(rounds):
        times["state"].append(user_loop(a, True, ys, r))
        times["output"].append(user_loop(b, False, ys, r))
    med = {k: statistics.median(v) for k, v in times.items()}
    return {"name": name, "h": h, **med}


def batch(fn: Any, calls: int) -> float:
    """Seconds per call of ``calls`` calls in a row (one timing: the clock's and the scheduler's noise
    spread over the batch)."""
    t0 = time.perf_counter()
    for _ in range(calls):
        fn()
    return (time.perf_counter() - t0) / calls


def design_ratio(rounds: int, calls: int = 10) -> dict[str, float]:
    """Per round, a batch without the estimator, one with it, one of ``design_kalman`` alone, in turn; the
    medians over the rounds, and the median of the per-round ratios (the two batches of a round see about
    the same load)."""
    servo = pc.models.servomechanism()
    without = lambda: pc.design_preview(servo, Q=20, R=1, horizon=1000)  # noqa: E731
    kalman = lambda: pc.design_kalman(servo, W=1e-4, V=1e-4)  # noqa: E731
    with_ = lambda: pc.design_preview(servo, Q=20, R=1, horizon=1000, estimator=kalman())  # noqa: E731
    for fn in (without, with_):  # warm: the plant's cached checks are computed once, by either
        fn()
    times: dict[str, list[float]] = {"without": [], "with": [], "kalman": [], "ratio": []}
    for _ in range(rounds):
        a, b, c = batch(without, calls), batch(with_, calls), batch(kalman, calls)
        times["without"].append(a)
        times["with"].append(b)
        times["kalman"].append(c)
        times["ratio"].append(b / a)
    return {k: statistics.median(v) for k, v in times.items()}


def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--quick", action="store_true", help="a smoke run: few steps, nothing written")
    args = parser.parse_args(argv)
    steps, rounds = (100, 1) if args.quick else (5000, 7)
    load = os.getloadavg()[0]  # the machine is shared: the ratios are the figures to read
    cart = pc.walking.cart_table(zc=0.814, dt=0.005)
    rows = [step_ratio("servo", pc.models.servomechanism(), 7, steps, rounds),
            step_ratio("cart-table", cart, 20 if args.quick else 320, steps, rounds)]
    d = design_ratio(1 if args.quick else 31, 2 if args.quick else 10)
    lines = ["| plant | h | state feedback: step + applied (us) | output feedback (us) | ratio |",
             "|---|---|---|---|---|"]
    for r in rows:
        lines.append(f"| {r['name']} | {r['h']} | {r['state'] * 1e6:.2f} | {r['output'] * 1e6:.2f} "
                     f"| {r['output'] / r['state']:.2f} |")
    body = "\n".join([
        "## Output feedback (`benchmarks/bench_output_feedback.py`)",
        "",
        f"Machine: {machine()}. Medians of {rounds} alternating rounds of {steps} samples; "
        f"`OPENBLAS_NUM_THREADS` as set by the caller; load average {load:.1f} at the start.",
        "",
        *lines,
        "",
        f"`design_preview(servo, Q=20, R=1, horizon=1000)`: {d['without'] * 1e3:.2f} ms without an estimator, "
        f"{d['with'] * 1e3:.2f} ms with `estimator=design_kalman(servo, W=1e-4, V=1e-4)` "
        f"(median of the per-round ratios {d['ratio']:.2f}; the issue's bound 1.5); `design_kalman` alone "
        f"{d['kalman'] * 1e3:.2f} ms. Medians of {1 if args.quick else 31} rounds of batches of "
        f"{2 if args.quick else 10} calls, the three batches of a round in turn; the plant's cached checks "
        "(eigenvalues, balancing, detectability, the unit-circle test of a noise model) are warm, as in a "
        "sweep or a second design of one plant. The filter's Riccati equation is solved from the stable "
        "eigenvectors of its symplectic pencil (one `dggev` of order 2 n), accepted at round-off, where "
        "the ordered QZ of order 2 n + p it replaced was 75 % of `design_kalman` (docs/estimation.md "
        "section 1).",
        "",
        "The output-feedback sample is the folded path of `OutputFeedbackRuntime`: one product per sample "
        "(the previous time update and error sum, this update and the law), `applied(u)` a write of the "
        "input (docs/estimation.md section 4); the state-feedback sample is `PreviewRuntime`'s one product.",
    ])
    print(body)
    if not args.quick:
        write_section("output-feedback", body)


if __name__ == "__main__":
    main()
