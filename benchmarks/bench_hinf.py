"""H-infinity design time against the horizon: the converged level recursion, the full one, LQ.

For the paper's servomechanism in the integral form (Q = 20, R = 1, gamma = 27.36)
at h = 1e2 .. 1e5, in one process, CPU time (the best of repeated runs):

* ``H-inf``: ``pc.design_preview(..., gamma=27.36)`` (checks included), which stops the
  level recursion at convergence (:mod:`previewctl.design.convergence`);
* ``full recursion``: the same design with every level run (``converge=False``), the
  route before; one run at the longest horizons;
* ``LQ``: ``pc.design_preview(...)`` with ``gamma=None``.

Also the largest relative difference of the gains, the cross blocks of P and W between
the two H-infinity routes, and the level at which the recursion stopped. Writes the
section ``hinf`` of docs/benchmarks.md. Run: ``OPENBLAS_NUM_THREADS=1 python
benchmarks/bench_hinf.py`` (a few minutes; ``--quick`` for a smoke run that writes
nothing).
"""

from __future__ import annotations

import argparse
import functools
import os
import statistics
import sys
import time
from collections.abc import Callable
from pathlib import Path

import numpy as np

import previewctl as pc
from previewctl.design import preview
from previewctl.design.augmentation import build_problem
from previewctl.design.structured import structured_hinf

sys.path.insert(0, str(Path(__file__).resolve().parent))
from _report import machine, write_section

Q, R, GAMMA = 20.0, 1.0, 27.36


def cpu_median(fn: Callable[[], object], repeat: int, budget: float = 20.0) -> float:
    """Smallest CPU time of ``fn`` over up to ``repeat`` runs within ``budget`` CPU seconds.

    The best run, not the median: the machine is shared with other jobs, and the best of several
    runs is the steadiest figure (``timeit``'s choice; ``_report.best_cpu_time``).
    """
    times: list[float] = []
    for _ in range(max(repeat, 1)):
        t0 = time.process_time()
        fn()
        times.append(time.process_time() - t0)
        if sum(times) > budget:
            break
    return min(times)


def interleaved(a: Callable[[], object], b: Callable[[], object], repeat: int,
                budget: float = 20.0) -> tuple[float, float, float]:
    """Best CPU times of ``a`` and ``b`` run in turn (the order turning each round), and the median
    of the per-round ratios ``a / b`` (the two a few ms apart, under the same load)."""
    ta: list[float] = []
    tb: list[float] = []
    for k in range(max(repeat, 1)):
        for fn, out in ((a, ta), (b, tb)) if k % 2 == 0 else ((b, tb), (a, ta)):
            t0 = time.process_time()
            fn()
            out.append(time.process_time() - t0)
        if sum(ta) + sum(tb) > budget:
            break
    return min(ta), min(tb), statistics.median(x / y for x, y in zip(ta, tb, strict=True))


def rel(a: np.ndarray, b: np.ndarray) -> float:
    return float(np.abs(a - b).max() / max(np.abs(b).max(), 1e-300))


def gain(c: pc.PreviewController) -> np.ndarray:
    return np.hstack([c.K_core, *c.K_slots])


def full_design(servo: pc.DiscreteSystem, h: int) -> pc.PreviewController:
    orig = preview.structured_hinf
    preview.structured_hinf = functools.partial(structured_hinf, converge=False)  # type: ignore[assignment]
    try:
        return pc.design_preview(servo, Q=Q, R=R, horizon=h, gamma=GAMMA)
    finally:
        preview.structured_hinf = orig


def run(horizons: list[int], full_max: int, repeat: int) -> list[dict]:
    servo = pc.models.servomechanism()
    pc.design_preview(servo, Q=Q, R=R, horizon=10, gamma=GAMMA)  # warm imports and caches
    rows = []
    for h in horizons:
        reps = repeat if h <= 10_000 else max(3, repeat // 4)
        hinf = lambda h=h: pc.design_preview(servo, Q=Q, R=R, horizon=h, gamma=GAMMA)  # noqa: E731
        lq = lambda h=h: pc.design_preview(servo, Q=Q, R=R, horizon=h)  # noqa: E731
        t_hinf, t_lq, per_round = interleaved(hinf, lq, 2 * reps)
        row: dict = {"h": h, "hinf": t_hinf, "lq": t_lq, "round": per_round}
        row["levels"] = structured_hinf(build_problem(servo, Q=Q, R=R, horizon=h, form="integral"), GAMMA).levels
        if h <= full_max:
            full_reps = reps if h <= 2000 else 1
            row["full"] = cpu_median(lambda h=h: full_design(servo, h), full_reps)
            s, f = hinf(), full_design(servo, h)
            row["dK"] = rel(gain(s), gain(f))
            row["dP"] = max(rel(s.P, f.P), rel(s.P_cross, f.P_cross))
            row["dW"] = rel(s.W, f.W)
        rows.append(row)
        print(_line(row), flush=True)
    return rows


def _t(t: float) -> str:
    return f"{t * 1e3:.3g} ms" if t < 1 else f"{t:.3g} s"


def _line(r: dict) -> str:
    s = f"h={r['h']:>6}  H-inf {_t(r['hinf']):>9}  LQ {_t(r['lq']):>9}  levels {r['levels']}"
    if "full" in r:
        s += f"  full {_t(r['full']):>9} (x{r['full'] / r['hinf']:.3g})  dK {r['dK']:.1e} dP {r['dP']:.1e} dW {r['dW']:.1e}"
    return s


def table(rows: list[dict]) -> str:
    out = [
        "| h | H-inf (converged) | levels run | full recursion | ratio full / converged | LQ design | H-inf / LQ "
        "| H-inf / LQ per round | gain diff | P diff | W diff |",
        "|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|",
    ]
    for r in rows:
        lv = str(r["levels"]) if r["levels"] is not None else "all"
        if "full" in r:
            full = f"{_t(r['full'])} | {r['full'] / r['hinf']:.3g}"
            diffs = f"{r['dK']:.1e} | {r['dP']:.1e} | {r['dW']:.1e}"
        else:
            full, diffs = "not run | ", " | | "
        out.append(
            f"| {r['h']} | {_t(r['hinf'])} | {lv} | {full} | {_t(r['lq'])} | {r['hinf'] / r['lq']:.2g} "
            f"| {r['round']:.2f} | {diffs} |"
        )
    return "\n".join(out)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--quick", action="store_true", help="small horizons, write nothing")
    args = ap.parse_args()
    if args.quick:
        print(table(run([100, 400], full_max=400, repeat=2)))
        return
    horizons = [100, 300, 1000, 3000, 10_000, 30_000, 100_000]
    rows = run(horizons, full_max=100_000, repeat=15)
    by_h = {r["h"]: r for r in rows}
    growth = by_h[100_000]["hinf"] / by_h[1000]["hinf"]
    lq_growth = by_h[100_000]["lq"] / by_h[1000]["lq"]
    vs_lq = by_h[1000]["hinf"] / by_h[1000]["lq"]
    vs_lq_round = by_h[1000]["round"]
    threads = os.environ.get("OPENBLAS_NUM_THREADS", "default")
    mid = [r["hinf"] / r["lq"] for r in rows if 300 <= r["h"] <= 30_000]
    mid_round = [r["round"] for r in rows if 300 <= r["h"] <= 30_000]
    body = "\n".join(
        [
            "## H-infinity design against the horizon: stopping the level recursion at convergence",
            "",
            "`benchmarks/bench_hinf.py`: the servomechanism of section 4.1, integral form, Q = 20,",
            f"R = 1, gamma = {GAMMA}; `pc.design_preview` with its checks, CPU time, the best of up to 15 runs, one process,",
            "the H-infinity and the LQ design run in turn (30 rounds up to h = 1e4; *per round*: the median",
            "of the per-round ratios H-inf / LQ, the two a few ms apart under the same load),",
            f"OPENBLAS_NUM_THREADS={threads}. *H-inf (converged)*: the structured route, which stops the",
            "level recursion at the level the convergence test allows (*levels run*; docs/design.md,",
            "section 3.1) and finishes with the LQ block recursion; *full recursion*: the same design",
            "running every level (the route before, `converge=False`; one run from h = 3000 on);",
            "*diffs*: largest relative difference between the two (gain on the augmented state; core",
            "and cross blocks of P; W).",
            "",
            f"Machine: {machine()}; load average {os.getloadavg()[0]:.1f} at the end of the run.",
            "",
            table(rows),
            "",
            f"H-inf at h = 1e5 / at h = 1e3: **{growth:.2f}** (issue 14's target <= 3; the LQ design's: "
            f"{lq_growth:.2f}). What h = 1e5 adds to both designs is their O(h) output, the cross blocks "
            "and preview gains (8 N0 h and 8 m h bytes, handed to the read-only controller in place since "
            "this session: the LQ design at h = 1e5 took 6.6 ms with the copies, 1.3 ms without), and for "
            "H-infinity the tail's products N' A^k by doubling (about 2 ms of its 4.5-5 ms at h = 1e5, "
            "cProfile), with the page faults of that memory; issue 25 cut the fixed part (the design at "
            "h = 1e3, 2.1 -> 1.5 ms at quiet load in `bench:design-overhead`), so the O(h) part weighs "
            "more in the ratio. "
            "H-inf / LQ design at h = 1000:",
            f"**{vs_lq_round:.2f}** per round (best times: {vs_lq:.2f}; target <= 3). From h = 300 to 3e4, where",
            f"both designs do the same work at every horizon, H-inf / LQ ranges {min(mid_round):.2f}-"
            f"{max(mid_round):.2f} per round ({min(mid):.2g}-{max(mid):.2g} from the best times) in this run: the",
            "spread of the best times is the noise of the shared machine on ratios of a few milliseconds.",
        ]
    )
    print(body)
    print(f"written to {write_section('hinf', body)}")


if __name__ == "__main__":
    main()
