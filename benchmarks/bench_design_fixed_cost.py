"""The fixed cost of a short-horizon LQ design against a hand-written structured LQ.

Issue 14 item 4: "the LQ design at h = 10 at most 1.5x a hand-written structured LQ with
the same checks disabled". Two plants, LQ, integral form, horizon 10:

* the servomechanism of section 4.1 (Q = 20, R = 1);
* the cart-table of ZMP walking (Kajita 2003: zc = 0.814 m, dt = 5 ms, Q = 1, R = 1e-6).

Timed in one process, alternating, medians of CPU time, OpenBLAS on one thread:

* ``hand-written``: written here -- the core ``Phi = [[I, C A], [0, A]]``, ``G = [C B; B]``,
  ``scipy.linalg.solve_discrete_are``, the gain and the preview-gain recursion
  ``K_j = -Rb^-1 G' (Ac')^(j-1) Ac' X Psi``; no check of any kind;
* ``design_preview``: ``pc.design_preview(plant, Q, R, horizon=10)``, everything included
  (input validation, the unit-free assumption checks, the Riccati solve with its Newton
  polish and the existence certificate, the frozen controller);
* ``without the rank tests``: the same solve and existence certificate on the built problem
  (``previewctl.design.preview.fast_design``), i.e. ``design_preview`` with the assumption
  checks of ``assumptions_of`` disabled and nothing else;
* ``assumption checks``: ``assumptions_of(problem)`` alone.

The gains of the hand-written route are compared with ``design_preview``'s (printed). Prints
the ratios and writes its section of docs/benchmarks.md. Run:
``python benchmarks/bench_design_fixed_cost.py`` (under a minute; ``--quick`` for a smoke run
that writes nothing).
"""

from __future__ import annotations

import argparse
import os
import statistics
import sys
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np
import scipy.linalg as sla

import previewctl as pc
from previewctl.design.assumptions import assumptions_of
from previewctl.design.augmentation import build_problem
from previewctl.design.preview import fast_design

sys.path.insert(0, str(Path(__file__).resolve().parent))
from _report import machine, write_section

TARGET = 1.5
HORIZON = 10


def hand_lq(A: np.ndarray, B: np.ndarray, C: np.ndarray, Q: float, R: float, h: int) -> np.ndarray:
    """Structured LQ preview gains ``[Ki, Kx, K_1 .. K_h]`` of the integral form, no checks."""
    n, m, p = A.shape[0], B.shape[1], C.shape[0]
    Phi = np.zeros((p + n, p + n))
    Phi[:p, :p] = np.eye(p)
    Phi[:p, p:] = C @ A
    Phi[p:, p:] = A
    G = np.vstack([C @ B, B])
    Psi = np.vstack([-np.eye(p), np.zeros((n, p))])
    Qz = np.zeros((p + n, p + n))
    Qz[:p, :p] = Q * np.eye(p)
    Rm = R * np.eye(m)
    X = sla.solve_discrete_are(Phi, G, Qz, Rm)
    Rb = Rm + G.T @ X @ G
    K = -np.linalg.solve(Rb, G.T @ X @ Phi)
    Ac = Phi + G @ K
    RbG = np.linalg.solve(Rb, G.T)
    slots = [-RbG @ X @ Psi]  # K_1 = -Rb^-1 G' X Psi (the first previewed increment)
    N = Ac.T @ X @ Psi
    for _ in range(h - 1):
        slots.append(-RbG @ N)
        N = Ac.T @ N
    return np.hstack([K, *slots])


def servo() -> tuple[str, pc.DiscreteSystem, float, float]:
    return "servo (n = 4)", pc.models.servomechanism(), 20.0, 1.0


def cart() -> tuple[str, pc.DiscreteSystem, float, float]:
    return "cart-table (n = 3)", pc.walking.cart_table(zc=0.814, dt=0.005), 1.0, 1e-6


def cpu_medians(fns: dict[str, Callable[[], object]], rounds: int) -> dict[str, float]:
    """CPU-time medians, the functions alternating within each round."""
    times: dict[str, list[float]] = {k: [] for k in fns}
    for _ in range(rounds):
        for k, fn in fns.items():
            t0 = time.process_time()
            fn()
            times[k].append(time.process_time() - t0)
    return {k: statistics.median(v) for k, v in times.items()}


def run(rounds: int, inner: int) -> list[dict[str, Any]]:
    rows = []
    for name, plant, Q, R in (servo(), cart()):
        prob = build_problem(plant, Q=Q, R=R, horizon=HORIZON, form="integral")
        ref = pc.design_preview(plant, Q=Q, R=R, horizon=HORIZON)
        hand = hand_lq(plant.A, plant.B, plant.C, Q, R, HORIZON)
        ours = np.hstack([ref.K_core, *ref.K_slots])
        diff = float(np.abs(hand - ours).max() / np.abs(ours).max())

        def rep(fn: Callable[[], object]) -> Callable[[], object]:
            def many() -> object:
                for _ in range(inner):
                    fn()
                return None

            return many

        def fresh(sysm: pc.DiscreteSystem) -> pc.DiscreteSystem:
            sysm.__dict__.pop("_derived_values", None)  # the checks the system keeps (issue 25)
            return sysm

        fns = {
            "hand": rep(lambda plant=plant, Q=Q, R=R: hand_lq(plant.A, plant.B, plant.C, Q, R, HORIZON)),
            "design": rep(lambda plant=plant, Q=Q, R=R: pc.design_preview(plant, Q=Q, R=R, horizon=HORIZON)),
            "design_new": rep(
                lambda plant=plant, Q=Q, R=R: pc.design_preview(fresh(plant), Q=Q, R=R, horizon=HORIZON)
            ),
            "no_rank": rep(lambda prob=prob: fast_design(prob, None)),
            "checks": rep(lambda prob=prob: (fresh(prob.system), assumptions_of(prob))),
        }
        t = {k: v / inner for k, v in cpu_medians(fns, rounds).items()}
        row = {"name": name, "diff": diff, **t}
        rows.append(row)
        print(
            f"{name:<20} hand {1e3 * t['hand']:.3f} ms  design_preview {1e3 * t['design']:.3f} ms "
            f"(x{t['design'] / t['hand']:.2f}; a new system {1e3 * t['design_new']:.3f} ms, "
            f"x{t['design_new'] / t['hand']:.2f})  without the rank tests {1e3 * t['no_rank']:.3f} ms "
            f"(x{t['no_rank'] / t['hand']:.2f})  checks {1e3 * t['checks']:.3f} ms  gains differ {diff:.1e}",
            flush=True,
        )
    return rows


def table(rows: list[dict[str, Any]]) -> str:
    lines = [
        "| plant (LQ, integral, h = 10) | hand-written | `design_preview` | ratio | `design_preview`, a new "
        "system | ratio | without the rank tests | ratio | assumption checks alone, a new system | gains: hand vs "
        "ours |",
        "|---|---:|---:|---:|---:|---:|---:|---:|---:|---:|",
    ]
    for r in rows:
        lines.append(
            f"| {r['name']} | {1e3 * r['hand']:.3f} ms | {1e3 * r['design']:.3f} ms | {r['design'] / r['hand']:.2f} "
            f"| {1e3 * r['design_new']:.3f} ms | {r['design_new'] / r['hand']:.2f} "
            f"| {1e3 * r['no_rank']:.3f} ms | {r['no_rank'] / r['hand']:.2f} | {1e3 * r['checks']:.3f} ms "
            f"| {r['diff']:.1e} |"
        )
    return "\n".join(lines)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--quick", action="store_true", help="short runs, write nothing")
    args = ap.parse_args()
    if args.quick:
        print(table(run(rounds=3, inner=2)))
        return
    rows = run(rounds=31, inner=10)
    worst = max(r["design"] / r["hand"] for r in rows)
    worst_new = max(r["design_new"] / r["hand"] for r in rows)
    worst_nr = max(r["no_rank"] / r["hand"] for r in rows)
    body = "\n".join(
        [
            "## The fixed cost of a short-horizon LQ design",
            "",
            "`benchmarks/bench_design_fixed_cost.py` (issue 14, item 4): LQ, integral form, horizon 10, on the",
            "servomechanism (Q = 20, R = 1) and the cart-table of ZMP walking (zc = 0.814 m, dt = 5 ms,",
            "Q = 1, R = 1e-6). *hand-written*: the core, `scipy.linalg.solve_discrete_are` and the",
            "preview-gain recursion written in the benchmark, no check of any kind; *`design_preview`*:",
            "the public call, everything included, repeated on the same plant (whose assumption checks",
            "it keeps after the first call, issue 25); *a new system*: the same call with the checks the",
            "plant keeps cleared before each call (what the first design of a system pays); *without the",
            "rank tests*: the same solve, Newton polish and existence certificate on the built problem",
            "(no input validation, no assumption checks); *assumption checks alone, a new system*:",
            "`assumptions_of(problem)` with the stored checks cleared. Medians of CPU time over 31",
            "alternating rounds of 10 calls, OpenBLAS on one thread, one process.",
            "",
            f"Machine: {machine()}; load average {_load()} during the run.",
            "",
            table(rows),
            "",
            f"Target of the issue: at most {TARGET}x the hand-written design. With the assumption checks "
            f"disabled (the existence certificate kept): {worst_nr:.2f}x at worst, "
            + ("**met**." if worst_nr <= TARGET else "**not met**.")
            + f" The whole `design_preview`: {worst:.2f}x at worst, "
            + ("**met**" if worst <= TARGET else "**not met**")
            + f"; the first design of a system, its assumption checks included: {worst_new:.2f}x at worst "
            "(the balancings of the plant and of the core are most of that difference; docs/design.md, What "
            "the checks cost).",
            "",
            "Which checks are necessary. *For a correct design*: the existence certificate only -- a",
            "relative Riccati residual at `RESIDUAL_TOL` and a Schur-stable closed loop make the computed",
            "`X` the stabilizing solution (scipy's solver returns a non-stabilizing solution or garbage",
            "without complaint), and it implies H1, H2 and no zero at z = 1. It costs the Newton polish",
            "and one eigenvalue computation, the difference between the *without the rank tests* and",
            "*hand-written* columns. *For the library's behaviour*: the assumption checks decide which",
            "assumption fails and say so (the `DesignError` messages name H1, H2 or the zero at z = 1",
            "with the modes and a remedy), in any units, and reject problems within `RANK_TOL` = 1e-9",
            "of a violation, whose Riccati solution would be meaningless; `design_preview` keeps them",
            "before the solve. The self-tuning controller's redesigns skip them (the certificate",
            "decides, and a failure falls back to the checked route), see `bench:self-tuning`.",
        ]
    )
    print(f"written to {write_section('design-fixed-cost', body)}")


def _load() -> str:
    try:
        return f"{os.getloadavg()[0]:.1f}"
    except OSError:
        return "unknown"


if __name__ == "__main__":
    main()
