"""``simulate_batch`` against a plain vectorized numpy loop over the same closed loops.

A Monte Carlo over plant mismatch, the same design for every member:

* servo: ``design_preview(servo, Q=20, R=1, horizon=7)`` (integral form) on 1000
  servomechanisms with stiffness in [1.0, 1.5] and inertias in [0.8, 1.2] (seed 1),
  1000 samples of unit steps up and down every 200 samples;
* cart-table: the ZMP preview design of biped walking (h = 320, 5 ms) on 1000
  cart-tables with zc in [0.7, 0.93] (seed 2), 1000 samples of the lateral sway.

The baseline is the loop a numpy user writes for many plants at once, time-major
``(channel, member)`` arrays, one sample per Python step::

    y = einsum("pnb,nb->pb", C, x);  s += y - r(k)
    u = Kx @ x + Ki @ s + Kd2 @ r(k..k+h)
    x = einsum("ijb,jb->ib", A, x) + einsum("imb,mb->ib", B, u)

storing x, u, y; no divergence checks, no closed-loop radius (``simulate_batch``
does both). The member-major layout (``einsum("bij,bj->bi")``) was measured too and
is slower on this machine; the faster of the two is the baseline. Both are timed
alternately in one process, CPU time, medians; the baseline's x, u, y are checked
against ``simulate_batch``'s on every member that did not diverge.

Run: ``python benchmarks/bench_batch.py`` (about a minute; ``--quick`` for a smoke run
that writes nothing). Writes the section "batch-vs-numpy" of docs/benchmarks.md.
"""

from __future__ import annotations

import argparse
import os
import statistics
import subprocess
import sys
import tempfile
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np

import previewctl as pc
from previewctl.simulation import PlantBatch, simulate_batch
from previewctl.simulation import batch as batch_module

sys.path.insert(0, str(Path(__file__).resolve().parent))
from _report import load, machine, write_section
from bench_simulate import cart_sample, servo_reference, servo_sample, sway

TARGET = 1.1  # issue 25 (issue 14: 1.0): simulate_batch at least 1.1x the plain vectorized numpy loop


def _cpu(fn: Callable[[], object]) -> float:
    t0 = time.process_time()
    fn()
    return time.process_time() - t0


def numpy_loops(plants: PlantBatch, ctrl: pc.PreviewController, r: np.ndarray) -> dict[str, Callable[[], Any]]:
    """The plain vectorized loops (time-major and member-major) of the module docstring."""
    size, n, m, p = plants.size, plants.n, plants.m, plants.p
    N, h1 = r.shape[0], ctrl.horizon + 1
    rr = r.reshape(N, p)
    rpad = np.vstack([rr, np.repeat(rr[-1:], h1, axis=0)])
    Kx = np.array(ctrl.Kx)
    Ki = np.zeros((m, p)) if ctrl.Ki is None else np.array(ctrl.Ki)
    Kd2 = np.ascontiguousarray(np.transpose(ctrl.Kd, (1, 0, 2)).reshape(m, h1 * p))
    A, B, C = plants.A, plants.B, plants.C
    At, Bt, Ct = (np.ascontiguousarray(M.transpose(1, 2, 0)) for M in (A, B, C))

    def time_major() -> tuple[np.ndarray, ...]:
        X, U, Y = np.empty((N, n, size)), np.empty((N, m, size)), np.empty((N, p, size))
        x, s = np.zeros((n, size)), np.zeros((p, size))
        for k in range(N):
            y = np.einsum("pnb,nb->pb", Ct, x)
            s += y - rr[k][:, None]
            u = Kx @ x + Ki @ s + (Kd2 @ rpad[k : k + h1].ravel())[:, None]
            X[k], U[k], Y[k] = x, u, y
            x = np.einsum("ijb,jb->ib", At, x) + np.einsum("imb,mb->ib", Bt, u)
        return X.transpose(2, 0, 1), U.transpose(2, 0, 1), Y.transpose(2, 0, 1)

    def member_major() -> tuple[np.ndarray, ...]:
        X, U, Y = np.empty((N, size, n)), np.empty((N, size, m)), np.empty((N, size, p))
        x, s = np.zeros((size, n)), np.zeros((size, p))
        for k in range(N):
            y = np.einsum("bpn,bn->bp", C, x)
            s += y - rr[k]
            u = x @ Kx.T + s @ Ki.T + Kd2 @ rpad[k : k + h1].ravel()
            X[k], U[k], Y[k] = x, u, y
            x = np.einsum("bij,bj->bi", A, x) + np.einsum("bim,bm->bi", B, u)
        return X.transpose(1, 0, 2), U.transpose(1, 0, 2), Y.transpose(1, 0, 2)

    return {"time-major": time_major, "member-major": member_major}


def agreement(res: Any, loop: tuple[np.ndarray, ...]) -> float:
    """max |a - b| / max(max |b|, 1) over x, u, y of the members that did not diverge."""
    keep = ~np.asarray(res.diverged)
    worst = 0.0
    for a, b in zip(loop, (res.x, res.u, res.y), strict=True):
        a, b = a[keep], b[keep]
        worst = max(worst, float(np.abs(a - b).max() / max(np.abs(b).max(), 1.0)))
    return worst


def case(name: str, systems: list[pc.DiscreteSystem], ctrl: pc.PreviewController, r: np.ndarray,
         repeat: int) -> dict[str, Any]:
    plants = PlantBatch.from_systems(systems)
    loops = numpy_loops(plants, ctrl, r)
    res = simulate_batch(plants, ctrl, r)
    diffs = {key: agreement(res, fn()) for key, fn in loops.items()}
    res_np = simulate_batch(plants, ctrl, r, kernel="numpy")
    steps_diff = agreement(res, (res_np.x, res_np.u, res_np.y))  # the two steps of simulate_batch
    times: dict[str, list[float]] = {"batch": [], "numpy step": [], "radius": [], **{key: [] for key in loops}}
    for _ in range(repeat):  # alternate, so all see the same machine
        times["batch"].append(_cpu(lambda: simulate_batch(plants, ctrl, r)))
        times["numpy step"].append(_cpu(lambda: simulate_batch(plants, ctrl, r, kernel="numpy")))
        fresh = simulate_batch(plants, ctrl, r)
        times["radius"].append(_cpu(lambda fresh=fresh: fresh.closed_loop_radius))  # computed when asked
        for key, fn in loops.items():
            times[key].append(_cpu(fn))
    med = {key: statistics.median(v) for key, v in times.items()}
    base = min(loops, key=lambda key: med[key])
    # the ratio of each round (the baseline and simulate_batch a few ms apart, under the same load)
    rounds = [b / a for a, b in zip(times["batch"], times[base], strict=True)]
    row = {"name": name, "size": plants.size, "N": r.shape[0], "h": ctrl.horizon, "batch": med["batch"],
           "base": base, "numpy": med[base], "radius": med["radius"], "other": med[next(k for k in loops if k != base)],
           "diff": diffs[base], "diverged": int(np.sum(res.diverged)), "numpy_step": med["numpy step"],
           "steps_diff": steps_diff}
    row["ratio"] = row["numpy"] / row["batch"]
    row["round_ratio"] = statistics.median(rounds)
    row["round_range"] = (min(rounds), max(rounds))
    step_rounds = [b / a for a, b in zip(times["numpy step"], times[base], strict=True)]
    row["step_round_ratio"] = statistics.median(step_rounds)
    steps = row["size"] * row["N"]
    print(f"| {name} | {row['size']} x {row['N']} | {row['batch'] * 1e3:.1f} ms | {steps / row['batch']:.3g} | "
          f"{row['numpy'] * 1e3:.1f} ms ({base}) | {steps / row['numpy']:.3g} | {row['ratio']:.2f} | "
          f"{row['round_ratio']:.2f} ({row['round_range'][0]:.2f}-{row['round_range'][1]:.2f}) | "
          f"{row['other'] * 1e3:.1f} ms | {row['diff']:.1e} | {row['diverged']} | "
          f"{row['numpy_step'] * 1e3:.1f} ms ({row['step_round_ratio']:.2f}) | {row['steps_diff']:.1e} |", flush=True)
    return row


_FIRST = """
import time
t0 = time.process_time()
import numpy as np, previewctl as pc
from previewctl.simulation import simulate_batch
s = pc.models.servomechanism(); c = pc.design_preview(s, Q=20, R=1, horizon=7)
plants, r = [s] * 20, np.ones(50)
simulate_batch(plants, c, r, kernel="numpy")
t1 = time.process_time()
simulate_batch(plants, c, r, kernel="numba")
t2 = time.process_time()
print(t2 - t1, t1 - t0)
"""


def first_batch() -> tuple[float, float]:
    """CPU seconds of the first compiled batch of a new process (its cost past a numpy batch's):
    with an empty numba cache (compilation) and with that cache warm (numba's import, the load)."""
    with tempfile.TemporaryDirectory() as cache:
        env = {**os.environ, "NUMBA_CACHE_DIR": cache}
        costs = []
        for _ in range(2):  # cold, then warm
            out = subprocess.run([sys.executable, "-c", _FIRST], capture_output=True, text=True, env=env,
                                 check=True, timeout=600)
            costs.append(float(out.stdout.split()[0]))
    return costs[0], costs[1]


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--quick", action="store_true", help="short runs, write nothing")
    args = ap.parse_args()
    size, N, repeat = (20, 250, 1) if args.quick else (1000, 1000, 9)
    load_start = load()
    servo = pc.models.servomechanism()
    servo_ctrl = pc.design_preview(servo, Q=20, R=1, horizon=7)
    from bench_simulate import cart_table

    cart_ctrl = pc.design_preview(cart_table(), Q=1, R=1e-6, horizon=320)
    rows = [
        case("servo mismatch, h = 7", servo_sample(size, 1), servo_ctrl, servo_reference(N), repeat),
        case("cart-table zc mismatch, h = 320", cart_sample(size, 2), cart_ctrl, sway(N), repeat),
    ]
    if args.quick:
        return
    cold, warm = first_batch()
    worst = min(r["ratio"] for r in rows)
    worst_round = min(r["round_ratio"] for r in rows)
    load_end = load()
    lines = [
        "## `simulate_batch` against a plain vectorized numpy loop",
        "",
        "`benchmarks/bench_batch.py`: a Monte Carlo over plant mismatch, one design for all members "
        "(servos with stiffness in [1.0, 1.5] and inertias in [0.8, 1.2]; cart-tables with zc in "
        "[0.7, 0.93]), against the loop a numpy user writes for many plants at once: one sample per "
        "Python step, `einsum` over `(channel, member)` arrays for `C x`, `A x` and `B u`, the preview "
        "sum as one product, x, u, y stored; no divergence checks and no closed-loop radius "
        "(`simulate_batch` checks divergence; its members' closed-loop radius, `unstable` and `reasons` "
        "are computed when first asked for: the column *radius when asked*). The faster of its time-major and member-major layouts is the "
        f"baseline. CPU time, medians of {repeat} alternated runs; *diff* is max |a - b| / max(max |b|, 1) "
        "over x, u, y of the members that did not diverge.",
        "",
        f"Machine: {machine()}; load average {load_start} at the start, {load_end} at the end "
        "(2 cores shared with other jobs).",
        "",
        "| case | members x steps | `simulate_batch` | plant-steps/s | numpy loop (layout) | plant-steps/s | "
        "ratio | ratio per round: median (range) | radius when asked | other layout | diff | diverged | "
        "`kernel=\"numpy\"` (ratio per round) | diff of the two steps |",
        "|---|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|",
        *(f"| {r['name']} | {r['size']} x {r['N']} | {r['batch'] * 1e3:.1f} ms | "
          f"{r['size'] * r['N'] / r['batch']:.3g} | {r['numpy'] * 1e3:.1f} ms ({r['base']}) | "
          f"{r['size'] * r['N'] / r['numpy']:.3g} | {r['ratio']:.2f} | "
          f"{r['round_ratio']:.2f} ({r['round_range'][0]:.2f}-{r['round_range'][1]:.2f}) | {r['radius'] * 1e3:.1f} ms | "
          f"{r['other'] * 1e3:.1f} ms | {r['diff']:.1e} | {r['diverged']} | "
          f"{r['numpy_step'] * 1e3:.1f} ms ({r['step_round_ratio']:.2f}) | {r['steps_diff']:.1e} |" for r in rows),
        "",
        f"Target of issue 25: `simulate_batch` at least {TARGET:g} x the plain vectorized numpy loop (issue 14 "
        f"asked for 1; it was 0.65, 1.51e7 against 2.33e7 plant-steps/s on the servo): worst ratio of the "
        f"medians {worst:.2f}, worst median of the per-round ratios {worst_round:.2f}, "
        f"**{'met' if min(worst, worst_round) >= TARGET else 'not met'}**. At these sizes (above "
        f"`COMPILED_FROM` = {batch_module.COMPILED_FROM:,} member-steps) `simulate_batch` runs its unsaturated "
        "loop compiled (`simulation/kernels/_batch_compiled.folded`, numba): the step's matrix `G` per member "
        "entry by entry over the contiguous member axis, the entries zero in every member skipped and those "
        "every member shares (the design's gains, `C`, the error sum's identity) one number times a row, "
        "the state kept in one work array, each sample's x, u, C x written straight into the result and their "
        "squares summed on the way (the divergence screen). On the servo 24 of the step's 42 entries are "
        "read per member, against the numpy step's 42 and the numpy loop's 24 (plus its four calls a sample). "
        "The numpy step (`kernel=\"numpy\"`, the route without numba and below `COMPILED_FROM`) is still about "
        "the numpy loop's speed (its column; issue 25 measured 0.93 and 0.92 per round on the servo before the "
        "compiled step). The two steps give the same numbers to round-off (*diff of the two steps*; "
        "tests/test_batch.py runs every route of the batch both ways to 1e-12). "
        f"One-time costs, in new processes (CPU): the first compiled batch costs {cold:.2f} s more than a numpy "
        f"batch with an empty numba cache (compilation) and {warm:.2f} s with the cache warm (numba's import "
        "and the cache's load): a process pays it once, and a batch below `COMPILED_FROM` (the test suite's, a "
        "campaign's small tasks) never imports numba. The radius, about a tenth of a servo batch, is computed "
        "when first asked for.",
    ]
    print(f"written to {write_section('batch-vs-numpy', chr(10).join(lines))}")


if __name__ == "__main__":
    main()
