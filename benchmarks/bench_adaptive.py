"""Adaptive closed loop: steps per second of the compiled loop against the plain Python loop.

Cases (the designs of issue 4):

* the servomechanism of section 4.1, h = 7: APC with the tracking reference model
  (``design_apc(servo, Q=20, R=1, horizon=7, gamma=27.36, Gamma=0.01)``), APC with the
  nominal reference model (the same, ``error_model="nominal"``) and MRAC
  (``design_mrac(servo, Q=20, R=1, Gamma=1.0)``), each on the servo with its input gain
  0.7 times the design's, under a square-wave reference, so that the gains move;
* the cart-table model of biped walking, h = 320 (dt = 5 ms, zc = 0.814 m, 1.6 s of preview):
  ``design_apc(cart, Q=1, R=1e-6, horizon=320, Gamma=0.01)``, a ZMP staircase (0.1 m per
  0.8 s step), with the gains recorded and with ``record_gains=False``.

Loops, in one run: the plain loop (``AdaptiveRuntime.step`` per sample, the window
``r(k..k+h)`` sliced from the held reference, ``x(k+1) = A x + B u``, the record kept),
``simulate_adaptive_linear(..., backend="numpy")`` (the fallback) and
``backend="numba"`` (the compiled kernel). Prints steps per second, the ratios to the
plain loop and the largest difference to it, and writes the table with the machine to
docs/benchmarks.md. Run: ``python benchmarks/bench_adaptive.py`` (about a minute;
``--quick`` for a smoke run that writes nothing).
"""

from __future__ import annotations

import argparse
import os
import sys
import time
from pathlib import Path
from typing import Any

import numpy as np

import previewctl as pc
from previewctl.adaptive.kernels import loop as fastloop
from previewctl.adaptive.kernels.loop import simulate_adaptive_linear

sys.path.insert(0, str(Path(__file__).resolve().parent))
from _report import machine, median_time, write_section

TARGET = 5e5  # steps per second on the servo (issue 4)


def cart_table(zc: float = 0.814, g: float = 9.81, dt: float = 0.005) -> pc.DiscreteSystem:
    """State [c, c', c''], jerk input, ZMP output p = c - (zc/g) c''; exact ZOH of the triple integrator."""
    A = np.array([[1.0, dt, dt**2 / 2], [0.0, 1.0, dt], [0.0, 0.0, 1.0]])
    B = np.array([[dt**3 / 6], [dt**2 / 2], [dt]])
    return pc.DiscreteSystem(A, B, np.array([[1.0, 0.0, -zc / g]]), dt=dt)


def plain_loop(plant: pc.DiscreteSystem, design: Any, r: np.ndarray) -> dict[str, np.ndarray]:
    """The baseline: the runtime driven step by step from Python."""
    rt = design.runtime()
    h1 = rt.horizon + 1
    r2 = r.reshape(len(r), -1)
    r_pad = np.vstack([r2, np.repeat(r2[-1:], h1, axis=0)])
    A, B, C = plant.A, plant.B, plant.C
    x = np.zeros(plant.n)
    X, U, recs = [], [], []
    for k in range(len(r2)):
        y = C @ x
        u = rt.step(x, y, r_pad[k : k + h1])
        X.append(x)
        U.append(u)
        recs.append(rt.record())
        x = A @ x + B @ u
    return {"x": np.array(X), "u": np.array(U), "gains": np.array([q["gains"] for q in recs]),
            "ePe": np.array([q["ePe"] for q in recs])}


def largest_difference(fast: dict[str, Any], ref: dict[str, np.ndarray]) -> float:
    """Largest |fast - plain| over x, u, the gains and E'PE, relative to each signal's largest value."""
    out = 0.0
    for key, b in ref.items():
        if key in fast:
            a = np.asarray(fast[key])
            out = max(out, float(np.abs(a - b).max() / max(float(np.abs(b).max()), 1e-300)))
    return out


def cases() -> list[dict[str, Any]]:
    servo = pc.models.servomechanism()
    weak = servo.with_matrices(B=0.7 * servo.B)
    cart = cart_table()
    apc = {"Q": 20, "R": 1, "horizon": 7, "gamma": 27.36, "Gamma": 0.01}
    square = lambda N: np.sign(np.sin(np.arange(N) * 2 * np.pi / 300))  # noqa: E731
    walk = lambda N: 0.1 * (np.arange(N) // 160)  # noqa: E731
    walker = pc.design_apc(cart, Q=1, R=1e-6, horizon=320, Gamma=0.01)
    return [
        {"name": "servo, APC tracking", "plant": weak, "design": pc.design_apc(servo, **apc), "ref": square,
         "servo": True},
        {"name": "servo, APC nominal", "plant": weak, "design": pc.design_apc(servo, **apc, error_model="nominal"),
         "ref": square, "servo": True},
        {"name": "servo, MRAC", "plant": weak, "design": pc.design_mrac(servo, Q=20, R=1, Gamma=1.0), "ref": square,
         "servo": True},
        {"name": "cart-table, APC tracking", "plant": cart, "design": walker, "ref": walk, "servo": False},
        {"name": "cart-table, APC tracking, record_gains=False", "plant": cart, "design": walker, "ref": walk,
         "servo": False, "kw": {"record_gains": False}},
    ]


def run(steps: dict[str, tuple[int, int, int]], repeat: int) -> tuple[list[dict[str, Any]], float | None]:
    """``steps[kind] = (plain, numpy, numba)`` sample counts for the servo and the cart-table."""
    compile_time = None
    todo = cases()
    if fastloop.HAVE_NUMBA:
        c0 = todo[0]
        t0 = time.perf_counter()
        simulate_adaptive_linear(c0["plant"], c0["design"], c0["ref"](10), backend="numba")
        compile_time = time.perf_counter() - t0
    rows = []
    for c in todo:
        n_plain, n_numpy, n_numba = steps["servo" if c["servo"] else "cart"]
        rows.append(_measure(c, {"plain": n_plain, "numpy": n_numpy, "numba": n_numba}, repeat))
        print(_line(rows[-1]), flush=True)
    return rows, compile_time


def _measure(c: dict[str, Any], steps: dict[str, int], repeat: int) -> dict[str, Any]:
    plant, design, kw = c["plant"], c["design"], c.get("kw", {})
    row: dict[str, Any] = {"name": c["name"], "h": design.horizon, "nz": design.regressor_size}
    r = c["ref"](steps["plain"])

    def plain() -> object:
        return plain_loop(plant, design, r)

    row["plain"] = steps["plain"] / median_time(plain, repeat=max(repeat // 3, 1), budget=10.0)

    def simulate() -> object:
        return pc.simulate(plant, design, r, fast=False)

    row["simulate"] = steps["plain"] / median_time(simulate, repeat=max(repeat // 3, 1), budget=10.0)
    ref = plain_loop(plant, design, r)
    if not kw.get("record_gains", True):
        ref.pop("gains")
    for backend in ["numpy"] + (["numba"] if fastloop.HAVE_NUMBA else []):
        rb = c["ref"](steps[backend])

        def fast(rb: np.ndarray = rb, backend: Any = backend) -> dict[str, Any]:
            return simulate_adaptive_linear(plant, design, rb, backend=backend, **kw)

        row[backend] = steps[backend] / median_time(fast, repeat=repeat, budget=10.0)
        row[f"diff_{backend}"] = largest_difference(fast(r), ref)
    return row


def _rate(v: float | None) -> str:
    return "n/a" if v is None else f"{v:.3g}"


def _ratio(x: float) -> str:
    return f"{x:.2g}" if x < 10 else f"{x:.0f}"


def _line(r: dict[str, Any]) -> str:
    parts = [f"{r['name']:<46} h={r['h']:>3}  plain {_rate(r['plain']):>7}/s  simulate {_rate(r['simulate']):>7}/s"]
    for b in ("numpy", "numba"):
        if b in r:
            parts.append(f"{b} {_rate(r[b]):>7}/s (x{_ratio(r[b] / r['plain'])}, diff {r[f'diff_{b}']:.1e})")
    return "  ".join(parts)


def table(rows: list[dict[str, Any]]) -> str:
    out = [
        "| case | h | regressor | plain loop (steps/s) | simulate, fast=False | numpy fallback (steps/s) | ratio "
        "| diff | numba (steps/s) | ratio | diff |",
        "|---|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|",
    ]
    for r in rows:
        cells = [r["name"], str(r["h"]), str(r["nz"]), _rate(r["plain"]), _rate(r["simulate"])]
        for b in ("numpy", "numba"):
            if b in r:
                cells += [_rate(r[b]), _ratio(r[b] / r["plain"]), f"{r[f'diff_{b}']:.1e}"]
            else:
                cells += ["n/a", "", ""]
        out.append("| " + " | ".join(cells) + " |")
    return "\n".join(out)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--quick", action="store_true", help="short runs, write nothing")
    args = ap.parse_args()
    if args.quick:
        rows, _ = run({"servo": (200, 500, 5_000), "cart": (100, 200, 1_000)}, repeat=2)
        print(table(rows))
        return
    rows, compile_time = run({"servo": (5_000, 20_000, 400_000), "cart": (2_000, 5_000, 40_000)}, repeat=7)
    servo_rates = [r["numba"] for r in rows if r["name"].startswith("servo") and "numba" in r]
    worst = max(max(r.get("diff_numpy", 0.0), r.get("diff_numba", 0.0)) for r in rows)
    comp = "numba not installed" if compile_time is None else f"{compile_time:.2g} s"
    body = "\n".join(
        [
            "## Adaptive closed loop: compiled kernel against the plain Python loop",
            "",
            "`benchmarks/bench_adaptive.py`: adaptive closed-loop samples per second (median of repeated",
            "runs, wall time, setup included). *plain loop*: `AdaptiveRuntime.step` driven sample by",
            "sample from Python (window sliced from the held reference, `x+ = A x + B u`, records kept);",
            "*simulate, fast=False*: the same through `pc.simulate`'s plain loop (its checks, noise and",
            "saturation handling, the records stacked), for reference;",
            "*numpy fallback* and *numba*: `previewctl.adaptive.simulate_adaptive_linear` with",
            "`backend=\"numpy\"` and `backend=\"numba\"` (gains recorded unless stated). *ratio* = steps/s",
            "over the plain loop's; *diff* = largest |fast - plain| over x, u, the gains and E'PE on the",
            "plain loop's run, relative to each signal's largest value. Servo: the section 4.1 designs",
            "(APC: Q = 20, R = 1, h = 7, gamma = 27.36, Gamma = 0.01; MRAC: Q = 20, R = 1, Gamma = 1) on the",
            "servo with 0.7 times the input gain, square-wave reference. Cart-table: zc = 0.814 m,",
            "dt = 5 ms, Q = 1, R = 1e-6, h = 320, Gamma = 0.01, a 0.1 m ZMP staircase.",
            "",
            f"Machine: {machine()}; numba {_numba_version()}; load average {_load()} during the run.",
            "First numba call in the process (compilation, or loading the cache that `cache=True`",
            f"keeps in `__pycache__`): {comp}.",
            "",
            table(rows),
            "",
            f"Target of issue 4: at least {TARGET:.0e} adaptive closed-loop steps per second on the servo;",
            "measured with numba: "
            + (", ".join(f"{v:.2g}" for v in servo_rates) if servo_rates else "n/a (numba not installed)")
            + f". Largest difference to the plain loop in any case: {worst:.1e}.",
            "",
            "Reading: the kernel's sums run in another order than numpy's BLAS calls, so it agrees with",
            "the plain loop to round-off; the largest difference is `u` on the cart-table, where",
            "`u = K zeta` adds 325 terms of up to 1e5 into a few hundred, and any two summation orders",
            "differ by that much. The numpy fallback runs the runtime's own numpy operations (equal to",
            "the last bit in most cases): at h = 7 it runs at about the bare plain loop's rate and",
            "faster than `simulate`'s plain loop (which also spends on its checks and the stacking of",
            "the records); at h = 320 it gains from using the diagonal of Gamma where the runtime",
            "multiplies by the full 325 x 325 matrix. Rates vary by 2x from run to run on this shared",
            "machine; the ratios within one run are steadier.",
            "Recording the gains at h = 320 writes 325 floats per sample (`record_gains=False` or",
            "`gain_stride` for long runs).",
        ]
    )
    print(f"written to {write_section('adaptive', body)}")


def _load() -> str:
    try:
        return f"{os.getloadavg()[0]:.1f}"
    except OSError:
        return "unknown"


def _numba_version() -> str:
    try:
        import numba
    except ImportError:
        return "not installed"
    return str(numba.__version__)


if __name__ == "__main__":
    main()
