"""Design time: the structured route against one Riccati solve of the augmented system.

For the paper's servomechanism in the integral form (Q = 20, R = 1), LQ and
H-infinity (gamma = 27.36, the paper's value), at several preview lengths:

* ``structured``: ``pc.design_preview(..., method="structured")`` (checks included);
* ``scipy``: ``scipy.linalg.solve_discrete_are`` on the augmented system (6) and the
  gain formula (LQ gain; eq (9) for H-infinity), without our existence checks;
* ``dlqr``: python-control's ``dlqr`` on the augmented system (LQ only).

Prints the ratios and the largest relative gain difference, and writes the table
with the machine to docs/benchmarks.md. Run: ``python benchmarks/bench_design.py``
(about two minutes; ``--quick`` for a smoke run that writes nothing).
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

import control
import numpy as np
import scipy.linalg as sla

import previewctl as pc
from previewctl.design.augmentation import build_problem

sys.path.insert(0, str(Path(__file__).resolve().parent))
from _report import best_cpu_time, load, machine, write_section

Q, R, GAMMA = 20.0, 1.0, 27.36


def scipy_lq(F: np.ndarray, G: np.ndarray, H: np.ndarray, D: np.ndarray) -> np.ndarray:
    P = sla.solve_discrete_are(F, G, H.T @ H, D.T @ D, s=H.T @ D)
    return -np.linalg.solve(D.T @ D + G.T @ P @ G, G.T @ P @ F + D.T @ H)


def scipy_hinf(F: np.ndarray, G: np.ndarray, Lb: np.ndarray, H: np.ndarray, D: np.ndarray) -> np.ndarray:
    m, q = G.shape[1], Lb.shape[1]
    Bb = np.hstack([G, Lb])
    Rg = np.zeros((m + q, m + q))
    Rg[:m, :m] = D.T @ D
    Rg[m:, m:] = -(GAMMA**2) * np.eye(q)
    S = np.hstack([H.T @ D, np.zeros((F.shape[0], q))])
    P = sla.solve_discrete_are(F, Bb, H.T @ H, Rg, s=S)
    W = GAMMA**2 * np.eye(q) - Lb.T @ P @ Lb
    Pt = P + P @ Lb @ np.linalg.solve(W, Lb.T @ P)
    return -np.linalg.solve(D.T @ D + G.T @ Pt @ G, G.T @ Pt @ F + D.T @ H)


def gain(ctrl: pc.PreviewController) -> np.ndarray:
    return np.hstack([ctrl.K_core, *ctrl.K_slots])


def rel(a: np.ndarray, b: np.ndarray) -> float:
    return float(np.abs(a - b).max() / np.abs(b).max())


def run(horizons_aug: dict[str, list[int]], horizons_struct: list[int], repeat: int) -> list[dict]:
    servo = pc.models.servomechanism()
    rows = []
    for kind in ("LQ", "Hinf"):
        gamma = None if kind == "LQ" else GAMMA
        for h in horizons_struct:
            t_s = best_cpu_time(
                lambda h=h, gamma=gamma: pc.design_preview(servo, Q=Q, R=R, horizon=h, gamma=gamma),
                repeat=repeat,
            )
            ctrl = pc.design_preview(servo, Q=Q, R=R, horizon=h, gamma=gamma)
            row = {"kind": kind, "h": h, "order": 5 + h, "structured": t_s}
            if h in horizons_aug[kind]:
                aug = build_problem(servo, Q=Q, R=R, horizon=h, form="integral").augmented()
                reps = 3 if h <= 100 else 1
                if kind == "LQ":
                    fn = lambda aug=aug: scipy_lq(aug.F, aug.G, aug.H, aug.D)  # noqa: E731
                else:
                    fn = lambda aug=aug: scipy_hinf(aug.F, aug.G, aug.Lbar, aug.H, aug.D)  # noqa: E731
                t0 = time.process_time()
                K_scipy = fn()
                t_a = time.process_time() - t0
                if reps > 1:
                    t_a = min(t_a, best_cpu_time(fn, repeat=reps))
                row.update(scipy=t_a, diff_scipy=rel(gain(ctrl), K_scipy))
                if kind == "LQ":
                    H, D = aug.H, aug.D
                    t0 = time.process_time()
                    K_dlqr, _, _ = control.dlqr(aug.F, aug.G, H.T @ H, D.T @ D, H.T @ D)
                    row.update(dlqr=time.process_time() - t0, diff_dlqr=rel(gain(ctrl), -K_dlqr))
            rows.append(row)
            print(_line(row), flush=True)
    return rows


def _fmt_t(t: float | None) -> str:
    if t is None:
        return "-"
    return f"{t * 1e3:.3g} ms" if t < 1 else f"{t:.3g} s"


def _ratio(x: float) -> str:
    return f"{x:.2g}" if x < 10 else f"{x:.0f}"


def _line(r: dict) -> str:
    parts = [f"{r['kind']:>4} h={r['h']:>4}  structured {_fmt_t(r['structured']):>9}"]
    if "scipy" in r:
        parts.append(f"scipy {_fmt_t(r['scipy']):>9} (x{_ratio(r['scipy'] / r['structured'])}, diff {r['diff_scipy']:.1e})")
    if "dlqr" in r:
        parts.append(f"dlqr {_fmt_t(r['dlqr']):>9} (x{_ratio(r['dlqr'] / r['structured'])}, diff {r['diff_dlqr']:.1e})")
    return "  ".join(parts)


def table(rows: list[dict]) -> str:
    out = [
        "| design | h | augmented order | structured | scipy augmented | ratio | gain diff | dlqr augmented | ratio | gain diff |",
        "|---|---:|---:|---:|---:|---:|---:|---:|---:|---:|",
    ]
    for r in rows:
        sc = (f"{_fmt_t(r['scipy'])} | {_ratio(r['scipy'] / r['structured'])} | {r['diff_scipy']:.1e}"
              if "scipy" in r else "skipped | | ")
        dl = (f"{_fmt_t(r['dlqr'])} | {_ratio(r['dlqr'] / r['structured'])} | {r['diff_dlqr']:.1e}"
              if "dlqr" in r else "- | | ")
        kind = "LQ" if r["kind"] == "LQ" else "H-inf"
        out.append(f"| {kind} | {r['h']} | {r['order']} | {_fmt_t(r['structured'])} | {sc} | {dl} |")
    return "\n".join(out)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--quick", action="store_true", help="small horizons, write nothing")
    args = ap.parse_args()
    load_start = load()
    if args.quick:
        rows = run({"LQ": [10], "Hinf": [10]}, [10, 50], repeat=3)
        print(table(rows))
        return
    rows = run(
        {"LQ": [10, 100, 300, 500, 1000], "Hinf": [10, 100, 300, 500]},
        [10, 100, 300, 500, 1000, 2000],
        repeat=50,
    )
    body = "\n".join(
        [
            "## Design: structured recursion against the augmented Riccati solve",
            "",
            "`benchmarks/bench_design.py`: the servomechanism of section 4.1, integral form,",
            f"Q = {Q:g}, R = {R:g}; H-infinity at the paper's gamma = {GAMMA}. *ratio* = baseline time /",
            "structured time; *gain diff* = largest |K_structured - K_baseline| / largest |K_baseline|",
            "over the whole gain on the augmented state. The structured time includes our existence",
            "checks; the baselines are the bare solves. H-infinity with the augmented solve is skipped",
            "at h = 1000 and 2000 (minutes per solve), LQ at 2000; python-control's `dlqr` has no",
            "game version.",
            "",
            f"Machine: {machine()}. Times are the best CPU time (`time.process_time`) of up to 50",
            "runs for the structured route, of one run (three up to h = 100) for the baselines; the",
            "machine is shared with other jobs, so the best run is the steadiest figure. Load average "
            f"{load_start} at the start of the run, {load()} at the end (2 cores shared).",
            "",
            table(rows),
            "",
            "Targets of issue 2: LQ at h = 1000 at least 1000x faster than the augmented scipy solve",
            "with the same gains; H-infinity at least 100x faster at h = 500.",
        ]
    )
    print(f"written to {write_section('design', body)}")


if __name__ == "__main__":
    main()
