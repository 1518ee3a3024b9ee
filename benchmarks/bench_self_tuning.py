"""Self-tuning preview control: samples per second of the loop and the cost of a redesign.

The servomechanism of section 4.1 with the design of the study (``Q = 20, R = 1, h = 7,
gamma = 27.36``, integral form), the 4000-sample square wave 0/1 of period 200:

* ``pc.simulate`` (plain loop: the self-tuning runtime has no compiled kernel) of
  ``design_self_tuning(servo, ...)`` on the nominal plant (no redesign), on the servo with
  0.7 times its input gain (a few redesigns), and with the safeguards off
  (``margin=0.0, tolerance=0.0``) on that plant with noise 0.01 on y and x (a redesign
  whenever the estimate predicts the window better at all), each against the fixed
  controller's plain Python loop in the same process,
  ``pc.simulate(servo, IncrementalPreviewRuntime(ctrl), r, fast=False)`` (the same
  velocity-form law, step by step);
* a user's loop (``rt = runtime_for(st); rt.step(x, y, r_window)``, ``x+ = A x + B u``) on the
  nominal plant and on a plant whose input gain drifts from -1 to -0.5 over the run with the
  safeguards off (redesigns at most checks), against the same loop with the fixed runtime;
* one redesign as the runtime makes it (the fast path, ``previewctl.design.preview._fast_design``:
  no input validation, the existence certificate instead of the separate rank tests, Newton's
  method warm-started from the last design's Riccati solution) on a sequence of nearby
  estimates, and ``st.redesign(system)`` (a whole ``design_preview`` call, cold) for
  reference, against the sample period 0.2 s.

Redesigns are counted from what the runs did (``res.redesign == 1``), not assumed. Prints the
numbers and writes its section of docs/benchmarks.md. Run:
``python benchmarks/bench_self_tuning.py`` (about a minute; ``--quick`` for a smoke run that
writes nothing).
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
from previewctl.runtime import IncrementalPreviewRuntime, runtime_for

sys.path.insert(0, str(Path(__file__).resolve().parent))
from _report import machine, write_section

TARGET = 1e4  # servo samples per second with a redesign every 10 samples (the issue)
DESIGN = {"Q": 20, "R": 1, "horizon": 7, "gamma": 27.36}
FORCED = {"margin": 0.0, "tolerance": 0.0}


def median_time(fn: Any, *, repeat: int, budget: float = 5.0) -> float:
    """Median CPU time (``time.process_time``) of ``fn`` over up to ``repeat`` runs within ``budget`` s.

    CPU time, not wall time: on a shared, loaded machine the wall time of a Python loop counts the
    waits for a core; the CPU time counts the work (still inflated by contention, so read the ratios).
    """
    times: list[float] = []
    start = time.process_time()
    for _ in range(max(repeat, 1)):
        t0 = time.process_time()
        fn()
        times.append(time.process_time() - t0)
        if time.process_time() - start > budget:
            break
    return statistics.median(times)


def square(N: int) -> np.ndarray:
    return np.tile(np.r_[np.zeros(100), np.ones(100)], -(-N // 200))[:N]


def noise(N: int) -> dict[str, np.ndarray]:
    rng = np.random.default_rng(3)
    return {"noise": 0.01 * rng.standard_normal((N, 1)), "state_noise": 0.01 * rng.standard_normal((N, 4))}


def user_loop(design: Any, r: np.ndarray, drift: bool) -> tuple[int, int]:
    """A user's loop; the input gain drifts from -1 to -0.5 if ``drift``. Returns (redesigns, checks)."""
    servo = pc.models.servomechanism()
    A, B, C = servo.A, servo.B, servo.C
    N, h1 = len(r), DESIGN["horizon"] + 1
    r_pad = np.r_[r, np.full(h1, r[-1])][:, None]
    rt = (
        runtime_for(design)
        if not isinstance(design, pc.PreviewController)
        else IncrementalPreviewRuntime(design)
    )
    rt.reset()
    x = np.zeros(4)
    for k in range(N):
        u = rt.step(x, C @ x, r_pad[k : k + h1])
        x = A @ x + ((1.0 - 0.5 * k / N) if drift else 1.0) * (B @ u)
    log = getattr(rt, "log", [])
    return sum(1 for _, code, _ in log if code == 1), len(log)


def run(N: int, repeat: int) -> dict[str, Any]:
    servo = pc.models.servomechanism()
    weak = pc.models.servomechanism(input_gain=-0.7)
    r = square(N)
    nz = noise(N)
    ctrl = pc.design_preview(servo, **DESIGN)
    st = pc.design_self_tuning(servo, **DESIGN)
    st_forced = pc.design_self_tuning(servo, **DESIGN, **FORCED)
    out: dict[str, Any] = {"N": N, "sim": [], "user": []}

    def fixed_sim() -> object:
        return pc.simulate(servo, IncrementalPreviewRuntime(ctrl), r, fast=False)

    out["fixed_sim"] = N / median_time(fixed_sim, repeat=repeat, budget=10.0)
    sim_cases = [
        ("nominal plant", servo, st, {}),
        ("input gain x0.7", weak, st, {}),
        ("input gain x0.7, noise 0.01, margin=0, tolerance=0", weak, st_forced, nz),
    ]
    for name, plant, design, kw in sim_cases:
        res = pc.simulate(plant, design, r, **kw)
        codes = np.asarray(res.redesign, dtype=int)

        def sim(plant: Any = plant, design: Any = design, kw: Any = kw) -> object:
            return pc.simulate(plant, design, r, **kw)

        rate = N / median_time(sim, repeat=repeat, budget=15.0)
        out["sim"].append(
            {
                "name": name,
                "rate": rate,
                "redesigns": int((codes == 1).sum()),
                "checks": int((codes != 0).sum()),
                "ratio": rate / out["fixed_sim"],
            }
        )
        print(
            f"simulate  {name:<52} {rate:8.4g} samples/s  x{rate / out['fixed_sim']:.2f} of fixed  "
            f"{out['sim'][-1]['redesigns']} redesigns / {out['sim'][-1]['checks']} checks",
            flush=True,
        )
    print(f"simulate  {'fixed, IncrementalPreviewRuntime, fast=False':<52} {out['fixed_sim']:8.4g} samples/s")

    user_cases = [
        ("fixed runtime, nominal plant", ctrl, False),
        ("self-tuning, nominal plant", st, False),
        ("self-tuning, drifting input gain, margin=0, tolerance=0", st_forced, True),
    ]
    for name, design, drift in user_cases:
        red, checks = user_loop(design, r, drift)

        def loop(design: Any = design, drift: bool = drift) -> object:
            return user_loop(design, r, drift)

        t = median_time(loop, repeat=repeat, budget=15.0)
        out["user"].append(
            {"name": name, "us": 1e6 * t / N, "rate": N / t, "redesigns": red, "checks": checks}
        )
        print(
            f"user loop {name:<52} {1e6 * t / N:7.1f} us/step  {N / t:8.4g} samples/s  {red} redesigns",
            flush=True,
        )

    systems = [pc.models.servomechanism(input_gain=g) for g in (-0.7, -0.85, -1.3)]
    i = iter(range(10**9))

    def one() -> object:
        return st.redesign(systems[next(i) % len(systems)])

    out["redesign_public"] = median_time(one, repeat=max(3 * repeat, 3), budget=5.0)
    # the runtime's redesign: consecutive estimates 1.4 % apart in the input gain (a redesign
    # every 10 samples sees estimates that moved less), each warm-started from the previous one
    rt = st.runtime()
    nearby = [pc.models.servomechanism(input_gain=-0.7 - 0.01 * j) for j in range(3)]
    rt._design(nearby[0], DESIGN["gamma"])
    j = iter(range(10**9))

    def fast() -> object:
        return rt._design(nearby[next(j) % len(nearby)], DESIGN["gamma"])

    out["redesign"] = median_time(fast, repeat=max(60 * repeat, 3), budget=5.0)
    print(
        f"one redesign (the runtime's fast path, warm): {1e3 * out['redesign']:.3f} ms "
        f"= {out['redesign'] / 0.2:.2%} of the 0.2 s sample period; "
        f"st.redesign = design_preview: {1e3 * out['redesign_public']:.2f} ms "
        f"({out['redesign_public'] / out['redesign']:.1f}x)"
    )
    # a redesign every 10 samples: the no-redesign loop plus a tenth of a redesign per sample
    step = 1.0 / out["sim"][0]["rate"]
    out["every10"] = 1.0 / (step + out["redesign"] / 10.0)
    forced = out["user"][2]
    base = out["user"][1]
    out["marginal"] = (
        ((forced["us"] - base["us"]) * N / 1e6 / forced["redesigns"]) if forced["redesigns"] else None
    )
    print(
        f"estimated rate with a redesign every 10 samples: {out['every10']:.3g} samples/s (target {TARGET:.0e})"
    )
    return out


def _g(v: float) -> str:
    return f"{v:.3g}"


def table(out: dict[str, Any]) -> str:
    N = out["N"]
    lines = [
        "| `pc.simulate` on the servo | samples/s | ratio to the fixed plain loop | redesigns | checks |",
        "|---|---:|---:|---:|---:|",
        f"| fixed controller, `IncrementalPreviewRuntime`, `fast=False` | {_g(out['fixed_sim'])} | 1 | - | - |",
    ]
    for s in out["sim"]:
        lines.append(
            f"| self-tuning, {s['name']} | {_g(s['rate'])} | {s['ratio']:.2f} | {s['redesigns']} "
            f"| {s['checks']} |"
        )
    lines += [
        "",
        f"| user loop ({N} samples) | us per step | samples/s | redesigns | checks |",
        "|---|---:|---:|---:|---:|",
    ]
    for u in out["user"]:
        lines.append(
            f"| {u['name']} | {u['us']:.1f} | {_g(u['rate'])} | {u['redesigns']} | {u['checks'] or '-'} |"
        )
    return "\n".join(lines)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--quick", action="store_true", help="short runs, write nothing")
    args = ap.parse_args()
    if args.quick:
        out = run(600, repeat=1)
        print(table(out))
        return
    out = run(4000, repeat=5)
    forced = out["user"][2]
    met = out["every10"] >= TARGET
    marginal = "n/a" if out["marginal"] is None else f"{1e3 * out['marginal']:.2f} ms"
    body = "\n".join(
        [
            "## Self-tuning preview control: samples per second and the cost of a redesign",
            "",
            "`benchmarks/bench_self_tuning.py`: the servo of section 4.1, `design_self_tuning(servo, Q=20,",
            "R=1, horizon=7, gamma=27.36)` (integral form, velocity law), the 4000-sample square wave 0/1",
            "of period 200, medians of the CPU time of repeated runs with `OPENBLAS_NUM_THREADS=1`, setup included. The",
            "self-tuning runtime has no compiled kernel: `pc.simulate` runs it in its plain loop, and the",
            "reference point is the fixed controller's plain loop in the same process,",
            "`pc.simulate(servo, IncrementalPreviewRuntime(ctrl), r, fast=False)` (the same velocity-form",
            "law, step by step). *redesigns*: samples with `res.redesign == 1` in the run (what the",
            "controller actually did); *checks*: samples with any redesign check (every 10 samples once",
            "the 100-sample window is full). `margin=0, tolerance=0` switches the safeguards off: a",
            "redesign whenever the estimate predicts the window better at all.",
            "",
            f"Machine: {machine()}; load average {_load()} during the run.",
            "",
            table(out),
            "",
            f"One redesign as the runtime makes it (H-infinity, h = 7; the fast path "
            f"`previewctl.design.preview._fast_design`: no input validation, the existence certificate "
            f"instead of the separate rank tests, Newton's method warm-started from the last design, on "
            f"estimates 1.4 % apart): {1e3 * out['redesign']:.3f} ms, {out['redesign'] / 0.2:.2%} of the "
            f"0.2 s sample period; a whole cold `design_preview` call (`st.redesign(system)`, the public "
            f"route with the unit-free rank tests): {1e3 * out['redesign_public']:.2f} ms "
            f"({out['redesign_public'] / out['redesign']:.1f}x). The two give the same gains "
            f"(tests/test_self_tuning_fast.py, to 1e-10). In the drifting user loop with the safeguards "
            f"off, each redesign added {marginal} to the run (against the same loop on the nominal plant, "
            "whose checks stop at the first safeguard): the design and the candidate's prediction test.",
            "",
            f"Target of the issue: at least {TARGET:.0e} servo samples per second with a redesign every 10",
            f"samples. Estimated from the no-redesign loop plus a tenth of a redesign per sample: "
            f"{out['every10']:.3g} samples/s; measured with redesigns at {forced['redesigns']} of the "
            f"{forced['checks']} checks (drifting plant, user loop): {forced['rate']:.3g} samples/s. "
            + ("**Met.**" if met else "**Not met**: ")
            + (
                ""
                if met
                else f"without redesigns the self-tuning loop runs at {out['sim'][0]['rate']:.3g} samples/s "
                f"({'above' if out['sim'][0]['rate'] >= TARGET else 'already below'} the target; the estimator "
                f"update, the window bookkeeping, the checks and the records in Python, about "
                f"{1e6 / out['sim'][0]['rate']:.0f} us a sample), and one redesign every 10 samples adds "
                f"{1e5 * out['redesign']:.0f} us a sample on top: the design alone caps the rate at "
                f"{10 / out['redesign']:.3g} samples/s."
            ),
            "",
            "Reading: real time is not the issue (a redesign takes a few ms against a 200 ms sample",
            "period, and a whole step with a redesign stays far below it); throughput for studies is.",
            "The samples/s of the no-redesign loop are set by the per-sample Python work, and the",
            "redesign rate by the fast redesign and the candidate's prediction test; the ratio to the",
            "fixed plain loop shows the price of the estimator and the records. Rates vary by up to 2x",
            "from run to run on this shared machine (and more under the load given above); the ratios",
            "within one run are steadier.",
        ]
    )
    print(f"written to {write_section('self-tuning', body)}")


def _load() -> str:
    try:
        return f"{os.getloadavg()[0]:.1f}"
    except OSError:
        return "unknown"


if __name__ == "__main__":
    main()
