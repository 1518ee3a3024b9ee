"""Constrained preview control: per-step CPU time of the dual active-set step against OSQP on the same QP.

The cart-table walking problem of the issue (5 ms sampling, 1.6 s preview: N = 320 stages, the
lateral ZMP inside a box of +-5 cm around each footstep's reference: moving footstep boxes), one
``rt.step`` per sample from a user's loop, its thread CPU time (``time.thread_time_ns``); in the
same run, on the same QP of every step, OSQP warm-started from the previous step's solution shifted
by one stage. Two walks: nominal, and pushed (a lateral CoM velocity impulse mid-walk). The servo
at N = 7 with ``|u| <= 0.5``. Run: ``python benchmarks/bench_constrained.py`` (about a minute;
``--quick`` for a smoke run at the smallest size that writes nothing, on the interpreted solver).
"""

from __future__ import annotations

import argparse
import time
from typing import Any

import numpy as np
import scipy.sparse as sp
from _report import machine, write_section

import previewctl as pc
from previewctl.constrained import ConstrainedPreviewRuntime
from previewctl.runtime import PreviewRuntime

#: the issue's targets, in microseconds
TARGET_MEDIAN, TARGET_P99, TARGET_RATIO, TARGET_SERVO = 100.0, 1000.0, 20.0, 20.0


def _osqp(ctrl: Any) -> Any:
    """OSQP on the step's QP in the controller's coordinates: ``min mu' blkdiag(R_bar) mu``, ``lo <= c0 + A mu <= hi``."""
    import osqp

    qp = ctrl.qp
    P = sp.csc_matrix(sp.kron(sp.eye(qp.N), 2.0 * np.asarray(qp.Rb)))
    A = sp.csc_matrix(np.asarray(qp.A))
    solver = osqp.OSQP()
    solver.setup(
        P=P,
        q=np.zeros(A.shape[1]),
        A=A,
        l=-np.ones(A.shape[0]),
        u=np.ones(A.shape[0]),
        verbose=False,
        eps_abs=1e-6,
        eps_rel=1e-6,
        max_iter=20000,
        polish=False,
        warm_starting=True,
    )
    return solver


def walk(h: int, n_steps: int, push: float, with_osqp: bool, backend: str = "auto",
         samples: int | None = None) -> dict[str, Any]:
    """One walk under the constrained controller; per-step times (us) of it, OSQP and the unconstrained law.

    ``samples``: only the walk's first samples (the smoke run's), the push in their middle.
    """
    dt = 0.005
    model = pc.walking.cart_table(zc=0.8, dt=dt)
    plan = pc.walking.straight_walk(n_steps)
    ref = plan.zmp_reference(np.arange(0.0, plan.duration, dt))[:, 1][:samples]
    lim = pc.Constraints(model, y={"zmp": (ref - 0.05, ref + 0.05)})
    ctrl = pc.design_constrained_preview(model, Q=1, R=1e-6, horizon=h, constraints=lim, backend=backend)
    rt = ConstrainedPreviewRuntime(ctrl, initial="zero")
    free = PreviewRuntime(ctrl.preview)
    solver = _osqp(ctrl) if with_osqp else None
    qp = ctrl.qp
    kick = len(ref) // 2
    x = np.zeros(3)
    mine, law, active, iters, problems = [], [], [], [], []
    # the controller's own loop first (nothing else touching the caches between its steps), keeping
    # each step's QP; then OSQP on the same QPs, in the same process
    for k in range(len(ref)):
        rw = np.ascontiguousarray(ref[np.minimum(np.arange(k, k + h + 1), len(ref) - 1)][:, None])
        y = model.C @ x
        t0 = time.thread_time_ns()
        u = rt.step(x, y, rw)
        mine.append(time.thread_time_ns() - t0)
        lam, state, c, lo, hi = rt._sol[:5]
        active.append(int(np.count_nonzero(state)))
        iters.append(rt._sol[6])
        # this step's unconstrained prediction (c = c0 - M lambda) and bounds, and the first input's deviation
        problems.append((c + qp.M @ lam, lo, hi, float((qp.Amu0 @ lam)[0])))
        x = model.A @ x + model.B @ u
        if k == kick:
            x[1] += push
    for k in range(len(ref)):
        rw = np.ascontiguousarray(ref[np.minimum(np.arange(k, k + h + 1), len(ref) - 1)][:, None])
        t0 = time.thread_time_ns()
        free.step(np.zeros(3), np.zeros(1), rw)
        law.append(time.thread_time_ns() - t0)
    theirs, agree, unsolved = [], [], 0
    mu_prev = np.zeros(qp.N * qp.m)
    if solver is not None:
        for c0, lo, hi, mu0 in problems:
            warm = np.concatenate([mu_prev[qp.m :], np.zeros(qp.m)])
            t0 = time.thread_time_ns()
            solver.update(l=lo - c0, u=hi - c0)
            solver.warm_start(x=warm)
            res = solver.solve()
            theirs.append(time.thread_time_ns() - t0)
            if res.info.status_val != 1:  # not solved (OSQP_SOLVED == 1)
                unsolved += 1
                mu_prev = np.zeros(qp.N * qp.m)
                continue
            mu_prev = np.asarray(res.x)
            agree.append(abs(float(mu_prev[0] - mu0)) / max(1.0, abs(mu0)))
    skip = 3  # the first steps load and warm the code
    return {
        "unsolved": unsolved,
        "N": qp.N,
        "samples": len(ref),
        "mine": np.array(mine[skip:]) / 1e3,
        "osqp": np.array(theirs[skip:]) / 1e3 if theirs else None,
        "law": np.array(law[skip:]) / 1e3,
        "active": np.array(active),
        "iters": np.array(iters),
        "agree": max(agree) if agree else None,
    }


def servo(samples: int, backend: str = "auto") -> np.ndarray:
    s = pc.models.servomechanism()
    lim = pc.Constraints(s, u={"u": (-0.5, 0.5)})
    ctrl = pc.design_constrained_preview(s, Q=20, R=1, horizon=7, constraints=lim, backend=backend)
    rt = ctrl.runtime()
    r = np.where((np.arange(samples) // 100) % 2 == 0, 1.0, 0.0)
    x = np.zeros(s.n)
    out = []
    for k in range(samples):
        rw = np.ascontiguousarray(r[np.minimum(np.arange(k, k + 8), samples - 1)][:, None])
        t0 = time.thread_time_ns()
        u = rt.step(x, s.C @ x, rw)
        out.append(time.thread_time_ns() - t0)
        x = s.A @ x + s.B @ u
    return np.array(out[3:]) / 1e3


def row(name: str, w: dict[str, Any]) -> str:
    t, o = w["mine"], w["osqp"]
    med, p99 = np.median(t), np.percentile(t, 99)
    if o is None:
        return f"| {name} | {w['N']} | {med:.1f} | {p99:.1f} | {t.max():.0f} | n/a | n/a | n/a |"
    return (
        f"| {name} | {w['N']} | {med:.1f} | {p99:.1f} | {t.max():.0f} | {np.median(o):.0f} | "
        f"{np.percentile(o, 99):.0f} | {np.median(o) / med:.0f}x |"
    )


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--quick", action="store_true", help="the smallest size, write nothing")
    args = ap.parse_args()
    # --quick: the first 200 samples (1 s) of a one-step walk, a push at 0.5 s
    h, steps, ns, samples = (20, 1, 100, 200) if args.quick else (320, 6, 4000, None)
    # --quick: the interpreted solver, the same lines as the compiled one (constrained/_compiled.py), so
    # that a smoke run pays no numba compilation (16 s of CPU cold); the compiled route is the one
    # tests/test_constrained.py holds equal to it (test_numpy_and_numba_routes_are_equal)
    backend = "numpy" if args.quick else "auto"
    nominal = walk(h, steps, 0.0, True, backend, samples)
    pushed = walk(h, steps, 0.1, True, backend, samples)
    sv = servo(ns, backend)
    header = [
        "| walk | N | median us | p99 us | max us | OSQP median us | OSQP p99 us | speed-up at the median |",
        "|---|---:|---:|---:|---:|---:|---:|---:|",
    ]
    table = "\n".join(
        [*header, row("nominal, footstep boxes +-5 cm", nominal), row("pushed 0.1 m/s mid-walk", pushed)]
    )
    print(table)
    print(
        f"| servo N = 7, abs(u) <= 0.5 | median {np.median(sv):.1f} us | p99 {np.percentile(sv, 99):.1f} us |"
    )
    if args.quick:
        return
    med, p99 = np.median(nominal["mine"]), np.percentile(nominal["mine"], 99)
    ratio = np.median(nominal["osqp"]) / med
    pmed, pp99 = np.median(pushed["mine"]), np.percentile(pushed["mine"], 99)
    hard = pushed["mine"][pushed["active"][3:] > 0]
    met = [med <= TARGET_MEDIAN, p99 <= TARGET_P99, ratio >= TARGET_RATIO, np.median(sv) <= TARGET_SERVO]
    body = "\n".join(
        [
            "## Constrained preview control: one step against OSQP on the same QP",
            "",
            "`benchmarks/bench_constrained.py`: the cart-table walking problem (`cart_table(zc=0.8, dt=0.005)`,",
            f"`Q=1, R=1e-6`, integral form, preview 1.6 s: N = {nominal['N']} stages), the lateral ZMP inside",
            "`reference +- 5 cm` (a box that moves with each footstep), `straight_walk(6)` "
            f"({nominal['samples']} samples); per step the thread CPU time (`time.thread_time_ns`) of",
            "`rt.step(x, y, r_window)` from a user's loop (compiled route, warm-started from the previous",
            "active set), and, in the same run on the same QP of every step (the controller's deviation",
            "coordinates: `min mu' blkdiag(R_bar) mu`, `lo <= c0 + A mu <= hi`), OSQP 1.x warm-started from the",
            "previous solution shifted by one stage (`eps_abs = eps_rel = 1e-6`, no polishing), timing its",
            "`update` and `solve` only (the prediction `c0` it needs is not charged to it), over the QPs the",
            "controller's own loop kept (its steps timed first, nothing else running between them). *pushed*: a",
            "lateral CoM velocity impulse of 0.1 m/s at mid-walk (capture-point offset 2.9 cm).",
            "",
            f"Machine: {machine()}; 2 cores shared with other work, so the tails are noisy.",
            "",
            table,
            "",
            f"The unconstrained preview law's step (`PreviewRuntime.step`, same run): median "
            f"{np.median(nominal['law']):.1f} us. Steps of the nominal walk with an active limit: "
            f"{int(np.count_nonzero(nominal['active']))} of {nominal['samples']} (the solver's iterations "
            f"at most {int(nominal['iters'].max())}); pushed walk: {int(np.count_nonzero(pushed['active']))} steps "
            f"with an active limit, up to {int(pushed['active'].max())} active rows and "
            f"{int(pushed['iters'].max())} iterations at the push (median of those steps "
            f"{np.median(hard) if hard.size else float('nan'):.0f} us, max {pushed['mine'].max() / 1e3:.1f} ms);"
            f" median {pmed:.1f} us, p99 {pp99:.1f} us over the walk. OSQP's first input agrees with the "
            f"controller's to {max(nominal['agree'], pushed['agree']):.1e} relative to the input's size where it "
            f"solved (its tolerances are 1e-6 on the residuals); it "
            f"did not solve within its 20000 iterations at {nominal['unsolved']} steps of the nominal walk and "
            f"{pushed['unsolved']} of the pushed one.",
            "",
            f"Servo (section 4.1, `Q=20, R=1, h=7`, integral form, `abs(u) <= 0.5`, square wave 0/1 of period "
            f"200, {ns} samples): median {np.median(sv):.1f} us, p99 {np.percentile(sv, 99):.1f} us.",
            "",
            f"Targets of the issue: walking median <= {TARGET_MEDIAN:.0f} us ({'met' if met[0] else 'not met'}: "
            f"{med:.1f}), p99 <= {TARGET_P99:.0f} us ({'met' if met[1] else 'not met'}: {p99:.0f}), >= "
            f"{TARGET_RATIO:.0f}x OSQP at the median ({'met' if met[2] else 'not met'}: {ratio:.0f}x); servo median "
            f"<= {TARGET_SERVO:.0f} us ({'met' if met[3] else 'not met'}: {np.median(sv):.1f}). The pushed walk's "
            "worst step, when the push makes most of the horizon's limits active at once, is the one the "
            "targets do not cover: the rows the unconstrained prediction violates seed the active set (one "
            "factorization), and the dual active-set method then changes it one row per iteration, "
            "O(rows x active) each (docs/constrained.md, section 3).",
        ]
    )
    print(f"written to {write_section('constrained', body)}")


if __name__ == "__main__":
    main()
