"""How far each hot path is from the machine's measured flop rate.

The limits, measured here on one thread (``threadpoolctl`` and ``OPENBLAS_NUM_THREADS=1``):

* **peak**: a large float64 GEMM, ``C = A @ B`` with ``A, B`` of ``n x n`` (``2 n^3`` flops);
* **matvec**: a small matrix-vector product called from Python, ``y = M @ x`` with ``M``
  of ``8 x 8`` (``2 * 8^2`` flops a call): the rate a loop of one small product per step
  can reach, Python's call included.

Each hot path's work is counted by a stated formula (the flops a direct implementation
must do, a lower bound: no checks, no refinements, no copies), divided by its measured
time, and compared with both limits: ``x from peak = peak rate / achieved rate``. The
sizes: ``n`` states, ``m`` inputs, ``p`` outputs, ``h`` preview length, ``n_a = n + p``
(the error system), ``N`` samples, ``S`` members.

==========================  ===============================================================
path                        flops counted
==========================  ===============================================================
LQ design, h                ``25 n_a^3`` (a Schur-method DARE) ``+ h (2 n_a^2 p + 2 m n_a p)``
                            (the preview recursion: ``X_{i+1} = A_c' X_i``, ``Kd[i] = G X_i``)
H-infinity design, h        the same count as LQ (what the converged route must do)
fixed ``simulate``          ``N (2 n_z^2 + 2 (h+1) m p + 2 p n)``, ``n_z = n + p``: the folded
                            closed loop, the preview sum and the output
``simulate_batch``          ``S N (2 n^2 + 2 n m + 2 p n + 2 m n_z + 2 p)``: ``A x, B u, C x``,
                            the law and the error sum, per member and sample
adaptive compiled kernel    ``N (2 n_z^2 + 6 m (n + (h+1) p + p))``: the plant and the law
                            with its gradient update (the regressor's norm, ``u``, the gains)
``PreviewRuntime.step``     ``2 m (n + (h+1) p + p)``: the law of eq (2) once
==========================  ===============================================================

Run: ``python benchmarks/limits.py`` (about a minute; ``--quick`` for tiny sizes that
write nothing). Writes the section "limits" of docs/benchmarks.md.
"""

from __future__ import annotations

import argparse
import statistics
import sys
import time
import warnings
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np
from threadpoolctl import threadpool_limits

import previewctl as pc
from previewctl.adaptive.kernels.loop import simulate_adaptive_linear
from previewctl.runtime import PreviewRuntime
from previewctl.simulation import PlantBatch, simulate_batch

sys.path.insert(0, str(Path(__file__).resolve().parent))
from _report import machine, write_section
from bench_simulate import servo_reference, servo_sample

SERVO = {"Q": 20, "R": 1}
GAMMA = 27.36  # the paper's servo level (section 4.1)


def cpu_median(fn: Callable[[], object], repeat: int) -> float:
    """Median CPU time of ``fn`` over ``repeat`` runs (after one untimed run)."""
    fn()
    times = []
    for _ in range(repeat):
        t0 = time.process_time()
        fn()
        times.append(time.process_time() - t0)
    return statistics.median(times)


def peak_rate(n: int, repeat: int) -> float:
    """Flop/s of a float64 ``n x n`` GEMM on one thread."""
    rng = np.random.default_rng(0)
    A, B = rng.standard_normal((n, n)), rng.standard_normal((n, n))
    return 2.0 * n**3 / cpu_median(lambda: A @ B, repeat)


def matvec_rate(calls: int, repeat: int) -> float:
    """Flop/s of ``8 x 8`` matrix-vector products called one at a time from Python."""
    rng = np.random.default_rng(1)
    M, x = rng.standard_normal((8, 8)), rng.standard_normal(8)

    def loop() -> None:
        for _ in range(calls):
            M @ x

    return 2.0 * 64 * calls / cpu_median(loop, repeat)


def lq_flops(n: int, m: int, p: int, h: int) -> float:
    na = n + p
    return 25.0 * na**3 + h * (2.0 * na * na * p + 2.0 * m * na * p)


def paths(quick: bool) -> list[dict[str, Any]]:
    """Each hot path: its name, its flop count (by the module docstring's formula) and its work."""
    servo = pc.models.servomechanism()
    n, m, p = servo.n, servo.m, servo.p
    nz = n + p
    h_lq, h_hinf = (50, [50, 200]) if quick else (1000, [1000, 100_000])
    N, S, Nb = (500, 20, 100) if quick else (20_000, 1000, 1000)
    h = 7
    out: list[dict[str, Any]] = [
        {"path": f"LQ design, h = {h_lq}", "flops": lq_flops(n, m, p, h_lq),
         "run": lambda: pc.design_preview(servo, **SERVO, horizon=h_lq)},
    ]
    for hh in h_hinf:
        out.append({"path": f"H-infinity design, h = {hh:g}", "flops": lq_flops(n, m, p, hh),
                    "run": lambda hh=hh: pc.design_preview(servo, **SERVO, horizon=hh, gamma=GAMMA)})
    ctrl = pc.design_preview(servo, **SERVO, horizon=h)
    r = servo_reference(N)
    out.append({"path": f"fixed `simulate`, servo h = {h}, {N} steps",
                "flops": N * (2.0 * nz * nz + 2.0 * (h + 1) * m * p + 2.0 * p * n),
                "run": lambda: pc.simulate(servo, ctrl, r)})
    plants = PlantBatch.from_systems(servo_sample(S, 1))
    rb = servo_reference(Nb)
    out.append({"path": f"`simulate_batch`, {S} x {Nb}",
                "flops": S * Nb * (2.0 * n * n + 2.0 * n * m + 2.0 * p * n + 2.0 * m * nz + 2.0 * p),
                "run": lambda: simulate_batch(plants, ctrl, rb)})
    apc = pc.design_apc(servo, **SERVO, horizon=h, gamma=GAMMA, Gamma=0.01)
    slow = pc.models.servomechanism(input_gain=-0.7)  # the mismatch of bench_adaptive: the gains move
    try:
        import numba  # noqa: F401

        backend = "numba"
    except ImportError:  # pragma: no cover - the [fast] extra is not installed
        backend = "numpy"
    out.append({"path": f"adaptive kernel ({backend}, APC), servo h = {h}, {N} steps",
                "flops": N * (2.0 * nz * nz + 6.0 * m * (n + (h + 1) * p + p)),
                "run": lambda: simulate_adaptive_linear(slow, apc, r, backend=backend)})
    rt = PreviewRuntime(ctrl)
    x, y, rw = np.zeros(n), np.zeros(p), np.ones((h + 1, p))
    calls = 200 if quick else 20_000

    def steps() -> None:
        step = rt.step
        for _ in range(calls):
            step(x, y, rw)

    out.append({"path": f"`PreviewRuntime.step`, servo h = {h} (per call)",
                "flops": calls * 2.0 * m * (n + (h + 1) * p + p), "run": steps, "per": calls})
    return out


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--quick", action="store_true", help="tiny sizes, write nothing")
    args = ap.parse_args()
    repeat = 1 if args.quick else 5
    warnings.simplefilter("ignore", pc.errors.PreviewStartWarning)
    with threadpool_limits(1):
        peak = peak_rate(200 if args.quick else 1000, repeat)
        mv = matvec_rate(1000 if args.quick else 100_000, repeat)
        print(f"peak (GEMM, 1 thread): {peak:.3g} flop/s; small matvec from Python: {mv:.3g} flop/s")
        rows = []
        for case in paths(args.quick):
            t = cpu_median(case["run"], repeat)
            rate = case["flops"] / t
            per = case.get("per", 1)
            rows.append({"path": case["path"], "time": t / per, "flops": case["flops"] / per, "rate": rate,
                         "x_peak": peak / rate, "x_mv": mv / rate})
            r = rows[-1]
            print(f"| {r['path']} | {_t(r['time'])} | {r['flops']:.3g} | {r['rate']:.3g} | "
                  f"{r['x_peak']:.3g} | {r['x_mv']:.3g} |", flush=True)
    if args.quick:
        return
    lines = [
        "## Distance from the machine's limits",
        "",
        "`benchmarks/limits.py`: each hot path's work counted by a stated formula (the flops a direct "
        "implementation must do; formulas in the script's docstring), divided by its CPU time (median of "
        f"{repeat}, one thread), against the machine's measured rates: **peak** {peak:.3g} flop/s (a "
        f"1000 x 1000 float64 GEMM) and **matvec** {mv:.3g} flop/s (an 8 x 8 matrix-vector product "
        "called from Python, the pace of one small product per Python step). *x from peak* is the peak "
        "rate over the achieved one: the gap left if the work were done at the hardware's pace; the "
        "matvec column is the gap to the best a loop of one small numpy product per step can do (below 1: "
        "the path is vectorized past that pace). The design rows are far from both: their work is "
        "small (n = 4) and the time is fixed cost (checks, the DARE's refinement, object construction), "
        "which is where the next gain is.",
        "",
        f"Machine: {machine()}.",
        "",
        "| hot path | time | flops counted | flop/s | x from peak | x from matvec |",
        "|---|---:|---:|---:|---:|---:|",
        *(f"| {r['path']} | {_t(r['time'])} | {r['flops']:.3g} | {r['rate']:.3g} | {r['x_peak']:.3g} | "
          f"{r['x_mv']:.3g} |" for r in rows),
    ]
    print(f"written to {write_section('limits', chr(10).join(lines))}")


def _t(x: float) -> str:
    if x < 1e-3:
        return f"{x * 1e6:.3g} us"
    return f"{x * 1e3:.3g} ms" if x < 1 else f"{x:.3g} s"


if __name__ == "__main__":
    main()
