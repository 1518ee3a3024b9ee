"""Small BLAS work on a loaded machine: the default OpenBLAS threads against one thread.

Runs with the BLAS libraries' *default* thread count (the script re-runs itself
without ``OPENBLAS_NUM_THREADS`` / ``OMP_NUM_THREADS`` when they are set) while
one busy process of its own loads a core (on top of whatever else the machine
runs), and times, in one process, wall time (medians):

* a 5 x 5 ``scipy.linalg.solve_discrete_are``, default threads against
  ``threadpool_limits(1)``;
* ``pc.design_preview`` (servo, integral form, Q = 20, R = 1): LQ at h = 1000 and
  H-infinity (gamma = 27.36) at h = 1000, and a random single-input plant of order
  100 (plain form, h = 10; one run each, seconds with the default threads), with the library's limit off
  (``configure_small_blas(threads=None)``) against on (the default: 1 thread up to
  order 300);
* the augmented route at h = 600 (order 605, above the limit's order, so it keeps the
  default threads): default against a forced limit, to show that large work is not made
  slower.

Writes the section ``blas-threads`` of docs/benchmarks.md. Run:
``python benchmarks/bench_threads.py`` (a few minutes; ``--quick`` for a smoke run
that writes nothing).
"""

from __future__ import annotations

import argparse
import os
import statistics
import subprocess
import sys
import time
from collections.abc import Callable
from pathlib import Path

THREAD_VARS = ("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS", "MKL_NUM_THREADS")


def _reexec_without_thread_vars() -> None:
    if any(v in os.environ for v in THREAD_VARS) and "_BENCH_THREADS_CHILD" not in os.environ:
        env = {k: v for k, v in os.environ.items() if k not in THREAD_VARS}
        env["_BENCH_THREADS_CHILD"] = "1"
        sys.exit(subprocess.call([sys.executable, *sys.argv], env=env))


_reexec_without_thread_vars()

import numpy as np  # noqa: E402
import scipy.linalg as sla  # noqa: E402
from threadpoolctl import threadpool_info, threadpool_limits  # noqa: E402

import previewctl as pc  # noqa: E402
from previewctl.design.threads import configure_small_blas  # noqa: E402

sys.path.insert(0, str(Path(__file__).resolve().parent))
from _report import machine, write_section  # noqa: E402


def wall_median(fn: Callable[[], object], repeat: int, budget: float) -> float:
    times: list[float] = []
    start = time.perf_counter()
    for _ in range(max(repeat, 1)):
        t0 = time.perf_counter()
        fn()
        times.append(time.perf_counter() - t0)
        if time.perf_counter() - start > budget:
            break
    return statistics.median(times)


def random_plant(n: int, seed: int = 0) -> pc.DiscreteSystem:
    rng = np.random.default_rng(seed)
    A = rng.standard_normal((n, n))
    A *= 0.98 / max(abs(np.linalg.eigvals(A)))
    return pc.DiscreteSystem(A, rng.standard_normal((n, 1)), rng.standard_normal((1, n)), None, None, dt=0.1)


def run(quick: bool) -> tuple[list[tuple[str, float, float]], int]:
    servo = pc.models.servomechanism()
    rng = np.random.default_rng(1)
    A5 = rng.standard_normal((5, 5))
    B5 = rng.standard_normal((5, 2))
    rep, budget = (3, 2.0) if quick else (25, 30.0)
    h = 100 if quick else 1000
    big = random_plant(30 if quick else 100)
    rows: list[tuple[str, float, float]] = []

    def pair(label: str, off: Callable[[], object], on: Callable[[], object], r: int = rep, warm: bool = True) -> None:
        if warm:
            off()
            on()
        t_off = wall_median(off, r, budget)
        t_on = wall_median(on, r, budget)
        rows.append((label, t_off, t_on))
        print(f"{label:60s} default {t_off * 1e3:9.2f} ms  limited {t_on * 1e3:9.2f} ms  ratio {t_off / t_on:6.2f}", flush=True)

    def dare() -> object:
        return sla.solve_discrete_are(A5, B5, np.eye(5), np.eye(2))

    def dare_one() -> object:
        with threadpool_limits(limits=1, user_api="blas"):
            return dare()

    pair("5 x 5 `solve_discrete_are` (scipy; limited: threadpool_limits(1))", dare, dare_one)

    def lib(fn: Callable[[], object], threads: int | None, max_order: int = 300) -> Callable[[], object]:
        def run_it() -> object:
            prev = configure_small_blas(threads=threads, max_order=max_order)
            try:
                return fn()
            finally:
                configure_small_blas(prev.threads, prev.max_order)

        return run_it

    lq = lambda: pc.design_preview(servo, Q=20, R=1, horizon=h)  # noqa: E731
    hinf = lambda: pc.design_preview(servo, Q=20, R=1, horizon=h, gamma=27.36)  # noqa: E731
    rnd = lambda: pc.design_preview(big, Q=1.0, R=1.0, horizon=10, form="plain")  # noqa: E731
    pair(f"`design_preview` LQ, servo, h = {h}", lib(lq, None), lib(lq, 1))
    pair(f"`design_preview` H-infinity, servo, h = {h}", lib(hinf, None), lib(hinf, 1))
    # seconds per run with the default threads under load: one run each, no warm-up
    pair(f"`design_preview` LQ, random single-input plant n = {big.n}, h = 10", lib(rnd, None), lib(rnd, 1), r=1, warm=False)
    ha = 300 if quick else 600
    aug = lambda: pc.design_preview(servo, Q=20, R=1, horizon=ha, method="augmented")  # noqa: E731
    pair(
        f"augmented route, servo, h = {ha} (order {ha + 5}): default (not limited) vs forced limit",
        lib(aug, 1),
        lib(aug, 1, max_order=10**9),
        r=3,
    )
    blas = [lib_["num_threads"] for lib_ in threadpool_info() if lib_["user_api"] == "blas"]
    return rows, max(blas) if blas else 0


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--quick", action="store_true", help="small sizes, write nothing")
    ap.add_argument("--no-load", action="store_true", help="do not start the busy process")
    args = ap.parse_args()
    busy = None
    if not args.no_load:
        busy = subprocess.Popen([sys.executable, "-c", "while True: pass"])
    try:
        rows, default_threads = run(args.quick)
        load = os.getloadavg()[0]
    finally:
        if busy is not None:
            busy.kill()
            busy.wait()
    lines = [
        "| work | default BLAS threads | limited | ratio default / limited |",
        "|---|---:|---:|---:|",
    ]
    for label, t_off, t_on in rows:
        lines.append(f"| {label} | {t_off * 1e3:.3g} ms | {t_on * 1e3:.3g} ms | {t_off / t_on:.2f} |")
    table = "\n".join(lines)
    if args.quick:
        print(table)
        return
    body = "\n".join(
        [
            "## Small BLAS work on a loaded machine: one thread against the default",
            "",
            "`benchmarks/bench_threads.py`: wall time, medians, one process, with OpenBLAS's default",
            f"thread count ({default_threads} here; no `OPENBLAS_NUM_THREADS`), while the script's own busy",
            f"process loads a core on top of the other work of the machine (load average {load:.1f} at",
            "the end of the run). *limited*: scipy's DARE inside `threadpool_limits(1)`; the designs with",
            "the library's limit on (the default: `previewctl.design.threads`, 1 thread for work up to order",
            "300) against off (`configure_small_blas(threads=None)`). The last row is large work",
            "(the augmented route, order above 300): the library leaves it on the default threads",
            "(first column) -- the second column forces the limit on it for comparison. Its ratio says",
            "whether one thread would pay for large work too on the machine as loaded during the run;",
            "the limit stops at order 300 so that a quiet machine's threads still serve large work",
            "(`PREVIEWCTL_SMALL_BLAS_ORDER` moves the bound, `PREVIEWCTL_SMALL_BLAS_THREADS=off` removes",
            "the limit).",
            "",
            f"Machine: {machine()}.",
            "",
            table,
        ]
    )
    print(body)
    print(f"written to {write_section('blas-threads', body)}")


if __name__ == "__main__":
    main()
