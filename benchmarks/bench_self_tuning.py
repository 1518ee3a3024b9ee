"""Self-tuning preview control: samples per second of the loop and the cost of a redesign.

The servomechanism of section 4.1 with the design of the study (``Q = 20, R = 1, h = 7,
gamma = 27.36``, integral form), the 4000-sample square wave 0/1 of period 200, each case in
two variants: *numpy* (the runtime as constructed) and *compiled* (after
``rt.compile()``: the redesign and the prediction test compiled with numba; ``pc.simulate``
takes that route by itself once the pieces are in the process):

* ``pc.simulate`` (plain loop) of ``design_self_tuning(servo, ...)`` on the nominal plant (no
  redesign), on the servo with 0.7 times its input gain (a few redesigns), and with the
  safeguards off (``margin=0.0, tolerance=0.0``) on that plant with noise 0.01 on y and x (a
  redesign whenever the estimate predicts the window better at all), each against the fixed
  controller's plain Python loop in the same process,
  ``pc.simulate(servo, IncrementalPreviewRuntime(ctrl), r, fast=False)`` (the same
  velocity-form law, step by step);
* a user's loop (``rt = runtime_for(st); rt.step(x, y, r_window)``, ``x+ = A x + B u``) on the
  nominal plant and on a plant whose input gain drifts from -1 to -0.5 over the run with the
  safeguards off (redesigns at most checks), against the same loop with the fixed runtime;
* one redesign as the runtime makes it, on a sequence of nearby estimates, each warm-started
  from the previous one: the numpy fast path
  (``previewctl.design.preview.fast_design``: no input validation, the existence certificate
  instead of the separate rank tests, Newton's method warm-started from the last design's
  Riccati solution), the compiled kernel (``previewctl.design._compiled.redesign`` through
  ``compiled_gains``), and ``st.redesign(system)`` (a whole ``design_preview`` call, cold)
  for reference, against the sample period 0.2 s.

Redesigns are counted from what the runs did (``res.redesign == 1``), not assumed. Prints the
numbers and writes its section of docs/benchmarks.md. Run:
``python benchmarks/bench_self_tuning.py`` (about two minutes; ``--quick`` for a smoke run that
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
from previewctl.design.preview import compiled_gains
from previewctl.runtime import IncrementalPreviewRuntime, runtime_for

sys.path.insert(0, str(Path(__file__).resolve().parent))
from _report import best_cpu_time, machine, write_section

TARGET = 1e4  # servo samples per second with a redesign every 10 samples (the issue)
DESIGN = {"Q": 20, "R": 1, "horizon": 7, "gamma": 27.36}
FORCED = {"margin": 0.0, "tolerance": 0.0}


def square(N: int) -> np.ndarray:
    return np.tile(np.r_[np.zeros(100), np.ones(100)], -(-N // 200))[:N]


def noise(N: int) -> dict[str, np.ndarray]:
    rng = np.random.default_rng(3)
    return {"noise": 0.01 * rng.standard_normal((N, 1)), "state_noise": 0.01 * rng.standard_normal((N, 4))}


def user_loop(design: Any, r: np.ndarray, drift: bool, compiled: bool = False) -> tuple[int, int]:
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
    if compiled:
        assert rt.compile(), "numba is needed for the compiled variant"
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
    st_model = pc.design_self_tuning(servo, **DESIGN, model=servo_model())
    out: dict[str, Any] = {"N": N, "sim": [], "user": []}
    # the compiled pieces, compiled (or loaded from numba's cache) before any timing
    assert st.runtime().compile(), "numba is needed for the compiled variants"

    def fixed_sim() -> object:
        return pc.simulate(servo, IncrementalPreviewRuntime(ctrl), r, fast=False)

    out["fixed_sim"] = N / best_cpu_time(fixed_sim, repeat=repeat, budget=10.0)
    sim_cases = [
        ("nominal plant", servo, st, {}),
        ("input gain x0.7", weak, st, {}),
        ("input gain x0.7, noise 0.01, margin=0, tolerance=0", weak, st_forced, nz),
    ]
    sim_cases += [
        ("parametrized model, nominal plant", servo, st_model, {}),
        ("parametrized model, input gain x0.7", weak, st_model, {}),
    ]
    for name, plant, design, kw in sim_cases:
        row: dict[str, Any] = {"name": name}
        for variant, fast in (("numpy", False), ("compiled", True)):
            # fast=False: the plain loop with the runtime as constructed (numpy); fast=True: simulate
            # compiles the runtime (the pieces are in this process)
            res = pc.simulate(plant, design, r, fast=fast, **kw)
            codes = np.asarray(res.redesign, dtype=int)

            def sim(plant: Any = plant, design: Any = design, kw: Any = kw, fast: bool = fast) -> object:
                return pc.simulate(plant, design, r, fast=fast, **kw)

            row[variant] = N / best_cpu_time(sim, repeat=repeat, budget=15.0)
            row["redesigns"], row["checks"] = int((codes == 1).sum()), int((codes != 0).sum())
        out["sim"].append(row)
        print(
            f"simulate  {name:<52} numpy {row['numpy']:8.4g}/s  compiled {row['compiled']:8.4g}/s  "
            f"(fixed {out['fixed_sim']:.4g}/s)  {row['redesigns']} redesigns / {row['checks']} checks",
            flush=True,
        )

    user_cases = [
        ("fixed runtime, nominal plant", ctrl, False),
        ("self-tuning, nominal plant", st, False),
        ("self-tuning, drifting input gain, margin=0, tolerance=0", st_forced, True),
    ]
    for name, design, drift in user_cases:
        row = {"name": name}
        variants = (("numpy", False),) if isinstance(design, pc.PreviewController) else (
            ("numpy", False), ("compiled", True))
        for variant, compiled in variants:
            red, checks = user_loop(design, r, drift, compiled)

            def loop(design: Any = design, drift: bool = drift, compiled: bool = compiled) -> object:
                return user_loop(design, r, drift, compiled)

            t = best_cpu_time(loop, repeat=2 * repeat, budget=15.0)
            row[variant] = {"us": 1e6 * t / N, "rate": N / t}
            row["redesigns"], row["checks"] = red, checks
        out["user"].append(row)
        print(
            f"user loop {name:<52} "
            + "  ".join(f"{v} {row[v]['us']:6.1f} us/step {row[v]['rate']:8.4g}/s" for v, _ in variants)
            + f"  {row['redesigns']} redesigns",
            flush=True,
        )

    systems = [pc.models.servomechanism(input_gain=g) for g in (-0.7, -0.85, -1.3)]
    i = iter(range(10**9))

    def one() -> object:
        return st.redesign(systems[next(i) % len(systems)])

    out["redesign_public"] = best_cpu_time(one, repeat=max(3 * repeat, 3), budget=5.0)
    # the runtime's redesign: consecutive estimates 0.5 % apart in the input gain (a redesign every
    # 10 samples sees estimates that moved less), each warm-started from the previous one
    rt = st.runtime()
    nearby = [pc.models.servomechanism(input_gain=-0.9 - 0.005 * j) for j in range(3)]
    rt._design(nearby[0], DESIGN["gamma"])
    j = iter(range(10**9))

    def fast() -> object:
        return rt._design(nearby[next(j) % len(nearby)], DESIGN["gamma"])

    out["redesign"] = best_cpu_time(fast, repeat=max(60 * repeat, 3), budget=5.0)
    template, warm = rt._template, rt._warm
    state = {"warm": warm}
    jc = iter(range(10**9))

    def compiled() -> object:
        est = nearby[next(jc) % len(nearby)]
        got = compiled_gains(template, est.A, est.B, DESIGN["gamma"], state["warm"])
        assert got is not None, "the compiled kernel declined a nearby estimate"
        state["warm"] = got.warm
        return got

    out["redesign_compiled"] = best_cpu_time(compiled, repeat=max(300 * repeat, 3), budget=5.0)
    print(
        f"one redesign: numpy fast path {1e3 * out['redesign']:.3f} ms, compiled "
        f"{1e3 * out['redesign_compiled']:.3f} ms ({out['redesign'] / out['redesign_compiled']:.1f}x), "
        f"st.redesign = design_preview {1e3 * out['redesign_public']:.2f} ms; sample period 200 ms"
    )
    # what a redesign adds to a check, measured directly on a runtime: the candidate's prediction
    # test and the whole redesign (the design and putting its gains in force), numpy and compiled
    nominal, forced = out["user"][1], out["user"][2]
    rng = np.random.default_rng(0)
    Xw, Uw = rng.standard_normal((101, 4)), rng.standard_normal((100, 1))
    scale = np.sqrt(np.mean(Xw * Xw, axis=0))
    for variant in ("numpy", "compiled"):
        rt = st.runtime()
        if variant == "compiled":
            assert rt.compile()
        rt._redesign(*_ab(nearby[0]))
        jr = iter(range(10**9))

        def redesign(rt: Any = rt, jr: Any = jr) -> object:
            return rt._redesign(*_ab(nearby[next(jr) % len(nearby)]))

        def test(rt: Any = rt) -> object:
            return rt._lookahead(servo.A, servo.B, Xw, Uw, None, scale)

        extra = best_cpu_time(redesign, repeat=300 * repeat, budget=5.0) + best_cpu_time(test, repeat=300 * repeat,
                                                                                  budget=3.0)
        out[f"extra_{variant}"] = extra
        # a redesign every 10 samples: the no-redesign loop (one prediction test per check already in
        # it) plus a tenth of what a redesign adds
        out[f"every10_{variant}"] = 1.0 / (nominal[variant]["us"] / 1e6 + extra / 10.0)
        out[f"every10_sim_{variant}"] = 1.0 / (1.0 / out["sim"][0][variant] + extra / 10.0)
    print(
        f"a redesign adds {1e3 * out['extra_compiled']:.3f} ms compiled, {1e3 * out['extra_numpy']:.3f} ms "
        f"numpy to a check; estimated user-loop rate with a redesign every 10 samples: numpy "
        f"{out['every10_numpy']:.3g}/s, compiled {out['every10_compiled']:.3g}/s (target {TARGET:.0e}); "
        f"measured with one every {N / max(forced['redesigns'], 1):.0f}: "
        f"{forced['compiled']['rate']:.3g}/s compiled"
    )
    return out


def param_rounds(N: int, rounds: int) -> dict[str, tuple[float, float, float]]:
    """The parametrized model against the unstructured estimate in ``pc.simulate`` (numpy route), per round.

    Each round runs the two on the same plant one after the other (the order turning), CPU time; the
    ratio of each round is read under one load. Returns, per plant, the median ratio and its range.
    """
    r = square(N)
    servo = pc.models.servomechanism()
    st = pc.design_self_tuning(servo, **DESIGN)
    st_model = pc.design_self_tuning(servo, **DESIGN, model=servo_model())
    out = {}
    for name, plant in (("nominal plant", servo), ("input gain x0.7", pc.models.servomechanism(input_gain=-0.7))):
        ratios = []
        for k in range(rounds):
            t = {}
            for which in (("base", "model") if k % 2 == 0 else ("model", "base")):
                design = st if which == "base" else st_model
                c0 = time.process_time()
                pc.simulate(plant, design, r, fast=False)
                t[which] = time.process_time() - c0
            ratios.append(t["model"] / t["base"])
        out[name] = (statistics.median(ratios), min(ratios), max(ratios))
        print(f"parametrized / unstructured, {name}: median {out[name][0]:.2f} "
              f"(range {out[name][1]:.2f}-{out[name][2]:.2f}) over {rounds} rounds", flush=True)
    return out


def servo_model() -> pc.adaptive.Parametrization:
    """The servo's three physical parameters (stiffness, load inertia, input gain) as the user's model."""
    return pc.adaptive.Parametrization(
        lambda th: pc.models.servomechanism(stiffness=th[0], inertia_load=th[1], input_gain=th[2]),
        theta0=[1.25, 1.0, -1.0], lower=[0.05, 0.05, -20.0], upper=[20.0, 20.0, -0.05],
        names=["stiffness", "inertia_load", "input_gain"],
    )


def _ab(system: pc.DiscreteSystem) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """``(ab, A, B)`` of an estimate, as ``SelfTuningRuntime._redesign`` takes them."""
    ab = np.hstack([system.A, system.B])
    return ab, ab[:, :4], ab[:, 4:]


def _g(v: float) -> str:
    return f"{v:.3g}"


def table(out: dict[str, Any]) -> str:
    N = out["N"]
    fixed = out["fixed_sim"]
    lines = [
        "| `pc.simulate` on the servo | numpy: samples/s | compiled: samples/s | compiled / fixed | "
        "redesigns | checks |",
        "|---|---:|---:|---:|---:|---:|",
        f"| fixed controller, `IncrementalPreviewRuntime`, `fast=False` | {_g(fixed)} | - | 1 | - | - |",
    ]
    for s in out["sim"]:
        if s["name"].startswith("parametrized"):
            continue
        lines.append(
            f"| self-tuning, {s['name']} | {_g(s['numpy'])} | {_g(s['compiled'])} | "
            f"{s['compiled'] / fixed:.2f} | {s['redesigns']} | {s['checks']} |"
        )
    unstructured = {s["name"]: s for s in out["sim"]}
    lines += [
        "",
        "| `pc.simulate`, the user's parametrized model (3 parameters) | numpy: samples/s | time / "
        "`[A B]`'s | compiled: samples/s | time / `[A B]`'s | redesigns | checks |",
        "|---|---:|---:|---:|---:|---:|---:|",
    ]
    for s in out["sim"]:
        if not s["name"].startswith("parametrized"):
            continue
        # the same plant with the unstructured estimate [A B]: the row without the model
        base = unstructured[s["name"].replace("parametrized model, ", "")]
        lines.append(
            f"| {s['name'].replace('parametrized model, ', '')} | {_g(s['numpy'])} | "
            f"{base['numpy'] / s['numpy']:.2f} | {_g(s['compiled'])} | {base['compiled'] / s['compiled']:.2f} | "
            f"{s['redesigns']} | {s['checks']} |"
        )
    lines += [
        "",
        f"| user loop ({N} samples) | numpy: us per step | compiled: us per step | compiled: samples/s "
        "| redesigns | checks |",
        "|---|---:|---:|---:|---:|---:|",
    ]
    for u in out["user"]:
        c = u.get("compiled")
        c_us = f"{c['us']:.1f}" if c else "-"
        rate = _g(c["rate"]) if c else f"{_g(u['numpy']['rate'])} (numpy)"
        lines.append(
            f"| {u['name']} | {u['numpy']['us']:.1f} | {c_us} | {rate} | {u['redesigns']} | {u['checks'] or '-'} |"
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
    rounds = param_rounds(4000, 15)
    forced = out["user"][2]
    every = out["every10_compiled"]
    met = every is not None and every >= TARGET
    ec, en = out["extra_compiled"], out["extra_numpy"]
    sims = {s["name"]: s for s in out["sim"]}
    # issue 25: the parametrized model at most 2x the unstructured estimate per sample in pc.simulate
    # (its default route at this length is the numpy one: adaptive.kernels.tiering)
    param = max(v[0] for v in rounds.values())
    param_c = max(sims[k.replace("parametrized model, ", "")]["compiled"] / sims[k]["compiled"]
                  for k in sims if k.startswith("parametrized"))
    body = "\n".join(
        [
            "## Self-tuning preview control: samples per second and the cost of a redesign",
            "",
            "`benchmarks/bench_self_tuning.py`: the servo of section 4.1, `design_self_tuning(servo, Q=20,",
            "R=1, horizon=7, gamma=27.36)` (integral form, velocity law), the 4000-sample square wave 0/1",
            "of period 200, the best CPU time of repeated runs with `OPENBLAS_NUM_THREADS=1`, setup",
            "included. *numpy*: the runtime as constructed; *compiled*: after `rt.compile()` (the redesign,",
            "the prediction test and the per-sample learning and law compiled with numba; `pc.simulate`",
            "compiles the runtime itself once the pieces are in the process, or from numba's cache for",
            "runs long enough to pay for loading it). `pc.simulate` runs the self-tuning runtime in its",
            "plain loop; the reference",
            "point is the fixed controller's plain loop in the same process,",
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
            f"One redesign as the runtime makes it (H-infinity, h = 7, on estimates 0.5 % apart, each "
            f"warm-started from the previous one): the compiled kernel "
            f"{1e3 * out['redesign_compiled']:.3f} ms, the numpy fast path "
            f"{1e3 * out['redesign']:.3f} ms ({out['redesign'] / out['redesign_compiled']:.1f}x the "
            f"compiled), a whole cold `design_preview` call (`st.redesign(system)`, the public route with "
            f"the unit-free rank tests) {1e3 * out['redesign_public']:.2f} ms; the sample period is "
            f"200 ms. The three give the same gains (tests/test_self_tuning_fast.py and "
            f"tests/test_self_tuning_compiled.py, to 1e-10), and compiled and numpy runs make the same "
            f"redesign decisions. What a redesign adds to a check (the candidate's prediction test, the "
            f"design and putting its gains in force, timed on a runtime): {1e3 * ec:.3f} ms compiled, "
            f"{1e3 * en:.3f} ms numpy.",
            "",
            f"Target of the issue: at least {TARGET:.0e} servo samples per second with a redesign every 10",
            f"samples. User loop, compiled: measured with redesigns at {forced['redesigns']} of the "
            f"{forced['checks']} checks (one every {out['N'] / max(forced['redesigns'], 1):.0f} samples, "
            f"drifting plant): {forced['compiled']['rate']:.3g} samples/s; estimated for one every 10 "
            f"(the nominal loop plus a tenth of what a redesign adds to a check): "
            f"{'n/a' if every is None else f'{every:.3g}'} samples/s "
            f"(numpy: {out['every10_numpy']:.3g}). `pc.simulate`, estimated the same way from its nominal "
            f"run: {out['every10_sim_compiled']:.3g} samples/s compiled (numpy: "
            f"{out['every10_sim_numpy']:.3g}). "
            + ("**Met.**" if met and out["every10_sim_compiled"] >= TARGET else "**Not met.**"),
            "",
            "The parametrized model against the unstructured estimate, measured again in 15 rounds of the "
            "two runs one after the other (numpy route, the order turning), the median of the per-round "
            "ratios (range): " + "; ".join(f"{k} {v[0]:.2f} ({v[1]:.2f}-{v[2]:.2f})" for k, v in rounds.items())
            + " (the table's *time / `[A B]`'s* columns are ratios of best times taken apart).",
            "",
            f"Target of issue 25: the user's parametrized model at most 2x the unstructured estimate per "
            f"sample in `pc.simulate` (its route at this length is the numpy one): {param:.2f} at worst "
            "(the per-round medians), "
            f"**{'met' if param <= 2.0 else 'not met'}**; compiled (`rt.compile()`, where the "
            f"unstructured estimate also learns compiled and the parametrized one does not) {param_c:.2f}.",
            "",
            "Reading: real time is not the issue (a redesign takes well under a millisecond compiled,",
            "one or two numpy, against a 200 ms sample period); throughput for studies is. With the compiled",
            "pieces the redesigns cost little, and the samples/s are set by the per-sample Python calls",
            "(the input checks of `step` and two compiled calls) and, in `pc.simulate`, by the plain",
            "loop, the plant and the records. Rates vary by up to 2x from run to run",
            "on this shared machine (and more under the load given above); the ratios within one run",
            "are steadier.",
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
