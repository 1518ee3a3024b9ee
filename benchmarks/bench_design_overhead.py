"""What the checks add to a design: ``design_preview`` against the same design without them and one DARE.

Issue 25: the servomechanism of section 4.1, integral form, Q = 20, R = 1, LQ at h = 10, 1000
and 3000 and H-infinity (gamma = 27.36, the paper's value) at the same horizons. Timed in one
process, the tasks alternating, the best of N runs of CPU time (``time.process_time``,
OpenBLAS on one thread; the machine is shared, so the best run is the steadiest figure):

* ``design``: ``pc.design_preview(servo, Q=20, R=1, horizon=h)``, everything included (input
  validation, the unit-free assumption checks, the solve with its existence certificate, the
  frozen controller); the checks of a system are kept on it, so from the second design of
  the same system on (another horizon, another gamma) they are looked up;
* ``checks off``: the same call with only ``assumptions_of`` left out (validation, build,
  solve, certificate and controller as in ``design_preview``);
* ``DARE``: ``scipy.linalg.solve_discrete_are`` on the 5 x 5 integral-form core
  ``(Phi, G, Cz'Cz, Dz'Dz)``, the one plant-sized solve any design needs;
* ``H-infinity``: ``pc.design_preview(..., gamma=27.36)``;
* ``checks, new system``: ``assumptions_of(problem)`` with the system's stored values cleared
  before each run (what the first design of a system pays), and ``checks, kept``: the same call
  again (what the later designs pay).

Targets (issue 25): ``design`` at most 1.5 x ``checks off`` and at most 2 x ``DARE``; H-infinity
at most 3 x the LQ design. Prints the table and writes its section of docs/benchmarks.md. Run:
``python benchmarks/bench_design_overhead.py`` (about a minute; ``--quick`` for a smoke run that
writes nothing).
"""

from __future__ import annotations

import os

os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")  # before numpy loads BLAS

import argparse
import statistics
import sys
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

import scipy.linalg as sla

import previewctl as pc
from previewctl.design.assumptions import assumptions_of
from previewctl.design.augmentation import build_problem
from previewctl.design.controller import PreviewController
from previewctl.design.preview import _certified_report, _problem, _solve
from previewctl.design.threads import small_blas

sys.path.insert(0, str(Path(__file__).resolve().parent))
from _report import machine, write_section

Q, R, GAMMA = 20.0, 1.0, 27.36
HORIZONS = (10, 1000, 3000)
TARGET_OFF, TARGET_DARE, TARGET_HINF = 1.5, 2.0, 3.0


def round_times(tasks: dict[str, Callable[[], object]], runs: int) -> dict[str, list[float]]:
    """The CPU time of each task in each of ``runs`` rounds, the tasks alternating in each.

    The order turns by one task per round, so that no task always follows the same one (a task
    after one that freed megabytes pays the page faults of its first allocations).
    """
    times: dict[str, list[float]] = {name: [] for name in tasks}
    names = list(tasks)
    for k in range(runs):
        for name in names[k % len(names) :] + names[: k % len(names)]:
            t0 = time.process_time()
            tasks[name]()
            times[name].append(time.process_time() - t0)
    return times


def best_times(tasks: dict[str, Callable[[], object]], runs: int) -> dict[str, float]:
    """The smallest CPU time of each task over ``runs`` alternating rounds (:func:`round_times`)."""
    return {name: min(v) for name, v in round_times(tasks, runs).items()}


def checks_off(system: pc.DiscreteSystem, h: int) -> PreviewController:
    """``design_preview`` (LQ, structured) with ``assumptions_of`` left out and nothing else."""
    prob = _problem(system, Q, R, h, "integral", None, False)
    with small_blas(prob.N0):
        sol = _solve(prob, None, "structured")
    return PreviewController.from_solution(
        prob, sol, gamma=None, method="structured", assumptions=_certified_report("integral", h)
    )


def run(horizons: tuple[int, ...], runs: int) -> list[dict[str, Any]]:
    servo = pc.models.servomechanism()
    rows = []
    for h in horizons:
        prob = build_problem(servo, Q=Q, R=R, horizon=h, form="integral")
        Phi, G, Cz, Dz = prob.Phi, prob.G, prob.Cz, prob.Dz
        Qc, Rc = Cz.T @ Cz, Dz.T @ Dz
        cold = build_problem(pc.DiscreteSystem(servo.A, servo.B, servo.C, dt=servo.dt), Q=Q, R=R, horizon=h,
                             form="integral")

        def new_system(cold: Any = cold) -> object:
            cold.system.__dict__.pop("_derived_values", None)  # the stored checks of the system
            return assumptions_of(cold)

        # two groups, each alternating within itself: the LQ design with its two baselines, then the
        # H-infinity design (which allocates a hundred times more) with the LQ design again and the checks
        lq: dict[str, Callable[[], object]] = {
            "design": lambda h=h: pc.design_preview(servo, Q=Q, R=R, horizon=h),
            "checks off": lambda h=h: checks_off(servo, h),
            "DARE": lambda core=(Phi, G, Qc, Rc): sla.solve_discrete_are(*core),
        }
        t = best_times(lq, runs)
        hinf: dict[str, Callable[[], object]] = {
            "LQ": lq["design"],
            "H-infinity": lambda h=h: pc.design_preview(servo, Q=Q, R=R, horizon=h, gamma=GAMMA),
            "checks, new system": new_system,
            "checks, kept": lambda prob=prob: assumptions_of(prob),
        }
        per_round = round_times(hinf, max(runs // 2, 3))
        t.update({name: min(v) for name, v in per_round.items()})
        # the H-infinity design against the LQ design of the same round (the two a few ms apart,
        # under the same load): the median and the quartiles of those ratios
        ratios = sorted(a / b for a, b in zip(per_round["H-infinity"], per_round["LQ"], strict=True))
        q1, q3 = ratios[len(ratios) // 4], ratios[(3 * len(ratios)) // 4]
        t.update({"hinf_round": statistics.median(ratios), "hinf_q1": q1, "hinf_q3": q3,
                  "hinf_med": statistics.median(per_round["H-infinity"]), "lq_med": statistics.median(per_round["LQ"])})
        row = {"h": h, **t}
        rows.append(row)
        print(
            f"h = {h:>4}: design {_ms(t['design'])}, checks off {_ms(t['checks off'])} "
            f"(x{t['design'] / t['checks off']:.2f}), DARE {_ms(t['DARE'])} (x{t['design'] / t['DARE']:.2f}), "
            f"H-infinity {_ms(t['H-infinity'])} (x{t['H-infinity'] / t['LQ']:.2f} the LQ design; per round "
            f"x{t['hinf_round']:.2f}, quartiles {t['hinf_q1']:.2f}-{t['hinf_q3']:.2f}); "
            f"checks {_ms(t['checks, new system'])} on a new system, {_ms(t['checks, kept'])} kept",
            flush=True,
        )
    return rows


def _ms(t: float) -> str:
    return f"{1e3 * t:.3f} ms"


def table(rows: list[dict[str, Any]]) -> str:
    lines = [
        "| h | `design_preview` LQ | checks off | design / checks off | DARE of the core | design / DARE "
        "| H-infinity | H-infinity / LQ | H-infinity / LQ per round: median (quartiles) | medians: H-infinity, LQ "
        "| checks, new system | checks, kept |",
        "|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|",
    ]
    for r in rows:
        lines.append(
            f"| {r['h']} | {_ms(r['design'])} | {_ms(r['checks off'])} | {r['design'] / r['checks off']:.2f} "
            f"| {_ms(r['DARE'])} | {r['design'] / r['DARE']:.2f} | {_ms(r['H-infinity'])} "
            f"| {r['H-infinity'] / r['LQ']:.2f} | {r['hinf_round']:.2f} ({r['hinf_q1']:.2f}-{r['hinf_q3']:.2f}) "
            f"| {_ms(r['hinf_med'])}, {_ms(r['lq_med'])} "
            f"| {_ms(r['checks, new system'])} | {_ms(r['checks, kept'])} |"
        )
    return "\n".join(lines)


def _verdict(worst: float, target: float) -> str:
    return f"{worst:.2f} at worst (target {target:g}): " + ("**met**" if worst <= target else "**not met**")


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--quick", action="store_true", help="h = 10 and 100, a few runs, write nothing")
    ap.add_argument("--runs", type=int, default=200)
    args = ap.parse_args()
    if args.quick:
        print(table(run((10, 100), runs=3)))
        return
    load_start = _load()
    rows = run(HORIZONS, args.runs)
    off = max(r["design"] / r["checks off"] for r in rows)
    dare = max(r["design"] / r["DARE"] for r in rows)
    hinf = max(r["H-infinity"] / r["LQ"] for r in rows)
    hinf_round = max(r["hinf_round"] for r in rows)
    body = "\n".join(
        [
            "## What the checks add to a design",
            "",
            "`benchmarks/bench_design_overhead.py` (issue 25): the servomechanism, integral form, Q = 20,",
            "R = 1. *`design_preview` LQ*: the public call, everything included (its checks are kept on",
            "the system after its first design, so the repeated calls here look them up); *checks off*:",
            "the same call with only the assumption checks left out; *DARE of the core*:",
            "`scipy.linalg.solve_discrete_are` on the 5 x 5 integral-form core, the one plant-sized solve",
            "any design needs; *H-infinity*: the same call at gamma = 27.36; *checks, new system*: the",
            "assumption checks of a system seen for the first time (its stored values cleared before each",
            "run), *kept*: the same checks once stored. The best CPU time of",
            f"{args.runs} alternating runs of the LQ design and its two baselines (the order turning each",
            "round), then of the H-infinity design, the LQ design again (the H-infinity ratio's",
            f"baseline) and the checks ({max(args.runs // 2, 3)} rounds); OpenBLAS on one thread, one",
            "process; the machine is shared with other jobs, so the best run is the steadiest figure and",
            "the ratios are within one run. *per round*: the H-infinity design's time over the LQ",
            "design's of the same round (the two a few milliseconds apart, under the same load), the",
            "median and the quartiles of those ratios; *medians*: of each design's times.",
            "",
            f"Machine: {machine()}; load average {load_start} at the start, {_load()} at the end of the run "
            "(2 cores shared with other jobs).",
            "",
            table(rows),
            "",
            f"Targets of issue 25: `design_preview` at most {TARGET_OFF:g} x the design with the checks off: "
            f"{_verdict(off, TARGET_OFF)}; at most {TARGET_DARE:g} x the DARE of the core: "
            f"{_verdict(dare, TARGET_DARE)}; H-infinity at most {TARGET_HINF:g} x the LQ design: best times "
            f"{_verdict(hinf, TARGET_HINF)}, median of the per-round ratios {_verdict(hinf_round, TARGET_HINF)}.",
            "",
            "Where the time goes: the checks of a new system are one eigenvalue decomposition of `A`,",
            "four balancings (the plant and the core, each first `A` alone and then with `B` and `C`:",
            "LAPACK `gebal` and a few Newton steps on the convex balancing objective) and one SVD per",
            "test point; the LQ solve is the DARE (scipy's algorithm, `design.riccati.pencil_dare`,",
            "with the LAPACK routines called directly), one Newton step of polish with its Stein",
            "solve, and the cross blocks by doubling; the H-infinity design adds the core game's",
            "DARE, the LQ limit of the levels (Newton from the game's solution, five steps here, without",
            "an eigenvalue test of the closed loop at each step: the limit is accepted only with a",
            "stable closed loop and a residual at round-off), the levels up to the one where the",
            "convergence test stops them (134 on the servo at h >= 1000), formed at once from that",
            "limit by the closed-form solution of the Riccati difference equation",
            "(`structured._Levels._closed_form`: powers by doubling, the Stein sums as prefix sums of",
            "rank-one terms, the Cholesky factors over the stack; before, one LQ Riccati step of a",
            "dozen numpy calls per level: 1.8 ms of the 2.9), and what the gains need of the levels'",
            "closed loops, also in closed form (`_closed_form_products`: `A_{c,a} ... A_{c,a+n-1} =",
            "(I + S_n Delta_a)^-1 A^n` and the Gramian's twin identity give the tail blocks in one",
            "stacked solve and the downdate of `W` in one plant-sized solve; issue 25's last change,",
            "before which one pass of a small product per level, about 0.25 ms, made them).",
            "See docs/design.md (What the checks cost).",
        ]
    )
    print(f"written to {write_section('design-overhead', body)}")


def _load() -> str:
    try:
        return f"{os.getloadavg()[0]:.1f}"
    except OSError:
        return "unknown"


if __name__ == "__main__":
    main()
