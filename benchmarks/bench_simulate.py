"""Simulation speed: closed-loop steps per second against a plain Python loop, one run and batched.

One run (``pc.simulate``, vectorized path) on

* the servomechanism of section 4.1, ``design_preview(servo, Q=20, R=1, horizon=7)``;
* the cart-table model of biped walking (Kajita et al. 2003): state [c, c', c''],
  jerk input, ZMP output p = c - (zc/g) c'', zc = 0.814 m, g = 9.81, dt = 5 ms,
  exact ZOH of the triple integrator, integral form, Q = 1, R = 1e-6, h = 320
  (1.6 s of preview), tracking a lateral ZMP reference (+-0.1 m, a step every 0.8 s)
  and a forward one (0.3 m per step, which takes the CoM far from the origin);

against the same loop written plainly in Python (one step per sample, the preview
sum as one matrix product) and against ``simulate(..., fast=False)`` (the
library's plain loop through ``PreviewRuntime.step``). Then the candidate
evaluations of the folded linear recursion alone, which decided the technique;
then the batched mode (``simulate_batch``): a Monte Carlo over plant mismatch
(servos with stiffness in [1.0, 1.5] and inertias in [0.8, 1.2], cart-tables with
zc in [0.7, 0.93]), the same design for all, against looping ``simulate`` over
the plants and against the plain loop on a subset.

*max diff* is max over x, u, y (and members) of max|a - b| / max(max|b|, 1)
against the plain loop. Writes the tables and the machine to docs/benchmarks.md
(section "simulate"). Run: ``python benchmarks/bench_simulate.py`` (about two
minutes; ``--quick`` for a smoke run that writes nothing).
"""

from __future__ import annotations

import argparse
import sys
import time
from collections.abc import Callable
from functools import partial
from pathlib import Path
from typing import Any

import numpy as np
import scipy.signal as ssig

import previewctl as pc
from previewctl.simulation import PlantBatch, simulate_batch
from previewctl.simulation.kernels.linear import Exo, Mats, fold, preview_sum
from previewctl.simulation.kernels.recursion import chunked, sequential
from previewctl.simulation.signals import Exogenous, prepare

sys.path.insert(0, str(Path(__file__).resolve().parent))
from _report import machine, median_time, write_section

ZC, G, DT = 0.814, 9.81, 0.005


def cart_table(zc: float = ZC) -> pc.DiscreteSystem:
    """The exact ZOH of the triple integrator c''' = u, output p = c - (zc/g) c'' (Kajita et al. 2003)."""
    T = DT
    A = [[1.0, T, T * T / 2], [0.0, 1.0, T], [0.0, 0.0, 1.0]]
    B = [T**3 / 6, T * T / 2, T]
    return pc.DiscreteSystem(A, B, [1.0, 0.0, -zc / G], dt=T)


def staircase(N: int) -> np.ndarray:
    """Forward ZMP reference: 1 s standing, then a 0.3 m step forward every 0.8 s (160 samples)."""
    k = np.arange(N)
    return 0.3 * np.maximum(0, (k - 200) // 160 + 1)


def sway(N: int) -> np.ndarray:
    """Lateral ZMP reference: 1 s standing, then on the left/right foot (+-0.1 m) for 0.8 s each."""
    k = np.arange(N)
    side = np.where(((k - 200) // 160) % 2 == 0, 0.1, -0.1)
    return np.where(k < 200, 0.0, side)


def servo_reference(N: int) -> np.ndarray:
    """Unit steps up and down every 40 s (200 samples of 0.2 s)."""
    return ((np.arange(N) // 200) % 2).astype(float)


# -- the baselines -----------------------------------------------------------------
def plain_loop(
    plant: pc.DiscreteSystem, ctrl: pc.PreviewController, r: np.ndarray, dtype: type = float
) -> dict[str, np.ndarray]:
    """Eq (2) step by step, as a user writes it: u = Kx x + Ki sum e + Kd-window product."""
    A, B, C = (M.astype(dtype) for M in (plant.A, plant.B, plant.C))
    N, h1 = r.shape[0], ctrl.horizon + 1
    r_pad: np.ndarray = np.concatenate([r, np.full(h1, r[-1])])[:, None].astype(dtype)
    m, p = ctrl.Kx.shape[0], C.shape[0]
    Kd = ctrl.Kd.transpose(1, 0, 2).reshape(m, h1 * p).astype(dtype)  # u_ff = Kd @ [r(k); ...; r(k+h)]
    Kx, Ki = ctrl.Kx.astype(dtype), ctrl.Ki.astype(dtype)
    X, U, Y = np.empty((N, plant.n), dtype), np.empty((N, m), dtype), np.empty((N, p), dtype)
    x, esum = np.zeros(plant.n, dtype), np.zeros(p, dtype)
    for k in range(N):
        y = C @ x
        esum = esum + (y - r_pad[k])
        u = Kx @ x + Ki @ esum + Kd @ r_pad[k : k + h1].ravel()
        X[k], U[k], Y[k] = x, u, y
        x = A @ x + B @ u
    return {"x": X.astype(float), "u": U.astype(float), "y": Y.astype(float)}


def rel(a: np.ndarray, b: np.ndarray) -> float:
    return float(np.abs(a - b).max() / max(np.abs(b).max(), 1.0))


def fields(run: object) -> dict[str, np.ndarray]:
    return run if isinstance(run, dict) else {k: getattr(run, k) for k in ("x", "u", "y")}


def diff(a: object, b: object) -> float:
    fa, fb = fields(a), fields(b)
    return max(rel(fa[k], fb[k]) for k in ("x", "u", "y"))


def timed(fn: Callable[[], object], repeat: int) -> float:
    return median_time(fn, repeat=repeat, budget=10.0)


# -- one run -------------------------------------------------------------------------
def single(name: str, plant: pc.DiscreteSystem, ctrl: pc.PreviewController, r: np.ndarray, repeat: int) -> dict:
    N = r.shape[0]
    res = pc.simulate(plant, ctrl, r)
    t_fast = timed(lambda: pc.simulate(plant, ctrl, r), repeat)
    t0 = time.perf_counter()
    ref = plain_loop(plant, ctrl, r)
    t_plain = time.perf_counter() - t0
    t0 = time.perf_counter()
    lib = pc.simulate(plant, ctrl, r, fast=False)
    t_lib = time.perf_counter() - t0
    # the plain loop's own round-off: against the same loop in extended precision (80-bit on x86)
    exact = plain_loop(plant, ctrl, r, np.longdouble)
    row = {
        "case": name, "h": ctrl.horizon, "N": N, "fast": t_fast, "plain": t_plain, "lib_plain": t_lib,
        "diff": max(diff(res, ref), diff(res, lib)), "own": diff(ref, exact),
    }
    print(
        f"{name:>10} h={ctrl.horizon:>3} N={N}: simulate {N / t_fast:.3g} steps/s, plain loop "
        f"{N / t_plain:.3g}/s (x{t_plain / t_fast:.0f}), fast=False {N / t_lib:.3g}/s, diff {row['diff']:.1e} "
        f"(plain loop's own round-off {row['own']:.1e})",
        flush=True,
    )
    return row


def modal(Acl: np.ndarray, b: np.ndarray, z0: np.ndarray) -> np.ndarray:
    """The recursion on the eigenbasis, one first-order ``lfilter`` per mode (the rejected candidate)."""
    lam, V = np.linalg.eig(Acl)
    q = np.linalg.solve(V, b.T.astype(complex))
    w0 = np.linalg.solve(V, z0.astype(complex))
    W = np.empty_like(q)
    for i, li in enumerate(lam):
        W[i] = ssig.lfilter([1.0], [1.0, -li], np.concatenate([[w0[i]], q[i, :-1]]))
    return (V @ W).real.T


def techniques(name: str, plant: pc.DiscreteSystem, ctrl: pc.PreviewController, r: np.ndarray, repeat: int) -> dict:
    """The folded recursion z+ = A_cl z + b(k) alone, three ways, against one product per step."""
    sig = prepare((plant.n, plant.m, plant.p, plant.l), ctrl.horizon, r, Exogenous())
    ff = preview_sum(ctrl.Kd, sig.r_pad, sig.steps)
    loop = fold(Mats.of(plant), ctrl.Kx[None], ctrl.Ki[None], ff[None], Exo.of(sig), 1)
    Acl, b = loop.folded()
    Acl, b, z0 = Acl[0], b[0], loop.z0[0]
    ref = sequential(Acl, b, z0)
    row: dict = {"case": name, "cond": float(np.linalg.cond(np.linalg.eig(Acl)[1]))}
    candidates: dict[str, Callable[[np.ndarray, np.ndarray, np.ndarray], np.ndarray]] = {
        "sequential": sequential, "chunked": chunked, "modal": modal,
    }
    for key, fn in candidates.items():
        row[key] = timed(partial(fn, Acl, b, z0), 1 if key == "sequential" else repeat)
        row[f"{key}_diff"] = rel(fn(Acl, b, z0), ref)
    print(
        f"{name:>10} recursion: one product/step {row['sequential'] * 1e3:.3g} ms, blocks "
        f"{row['chunked'] * 1e3:.3g} ms (diff {row['chunked_diff']:.1e}), modal lfilter "
        f"{row['modal'] * 1e3:.3g} ms (diff {row['modal_diff']:.1e}, cond(V) {row['cond']:.1e})",
        flush=True,
    )
    return row


# -- batched -------------------------------------------------------------------------
def servo_sample(size: int, seed: int) -> list[pc.DiscreteSystem]:
    rng = np.random.default_rng(seed)
    k, jm, jl = rng.uniform(1.0, 1.5, size), rng.uniform(0.8, 1.2, size), rng.uniform(0.8, 1.2, size)
    return [
        pc.models.servomechanism(stiffness=a, inertia_motor=b, inertia_load=c)
        for a, b, c in zip(k, jm, jl, strict=True)
    ]


def cart_sample(size: int, seed: int) -> list[pc.DiscreteSystem]:
    rng = np.random.default_rng(seed)
    return [cart_table(zc) for zc in rng.uniform(0.7, 0.93, size)]


def batched(
    name: str, systems: list[pc.DiscreteSystem], ctrl: pc.PreviewController, r: np.ndarray,
    repeat: int, subset: int, **kw: Any,
) -> dict:
    plants = PlantBatch.from_systems(systems)
    size, N = plants.size, r.shape[0]
    res = simulate_batch(plants, ctrl, r, **kw)
    t_batch = timed(lambda: simulate_batch(plants, ctrl, r, **kw), repeat)
    t0 = time.perf_counter()
    for s in systems:
        pc.simulate(s, ctrl, r, on_divergence="flag", **kw)
    t_loop = time.perf_counter() - t0
    picks = np.linspace(0, size - 1, subset).astype(int)
    worst, t_plain, flags_agree = 0.0, 0.0, True
    for i in picks:
        t0 = time.perf_counter()
        ref = pc.simulate(systems[i], ctrl, r, fast=False, on_divergence="flag", **kw)
        t_plain += time.perf_counter() - t0
        mem = res.member(int(i))
        flags_agree &= mem.diverged_at == ref.diverged_at
        if mem.steps == ref.steps:
            worst = max(worst, diff(mem, ref))
    row = {
        "case": name, "size": size, "N": N, "batch": t_batch, "loop": t_loop, "plain": t_plain * size / subset,
        "subset": subset, "diff": worst, "diverged": int(res.diverged.sum()), "flags": flags_agree,
    }
    print(
        f"{name:>24}: {size} x {N}: {size * N / t_batch:.3g} plant-steps/s; loop of simulate x"
        f"{t_loop / t_batch:.1f}; plain loop x{row['plain'] / t_batch:.0f}; diff {worst:.1e} on {subset}; "
        f"{row['diverged']} diverged (flags agree: {flags_agree})",
        flush=True,
    )
    return row


# -- report --------------------------------------------------------------------------
def _rate(x: float) -> str:
    return f"{x:.2e}"


def _t(x: float) -> str:
    return f"{x * 1e3:.3g} ms" if x < 1 else f"{x:.3g} s"


def tables(single_rows: list[dict], tech_rows: list[dict], batch_rows: list[dict]) -> str:
    out = [
        "| case | h | steps | `simulate` | steps/s | plain Python loop | steps/s | ratio | "
        "`simulate(fast=False)` | ratio | max diff | plain loop's own round-off |",
        "|---|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|",
    ]
    for r in single_rows:
        out.append(
            f"| {r['case']} | {r['h']} | {r['N']} | {_t(r['fast'])} | {_rate(r['N'] / r['fast'])} | "
            f"{_t(r['plain'])} | {_rate(r['N'] / r['plain'])} | {r['plain'] / r['fast']:.0f} | "
            f"{_t(r['lib_plain'])} | {r['lib_plain'] / r['fast']:.0f} | {r['diff']:.1e} | {r['own']:.1e} |"
        )
    out += [
        "",
        "The folded recursion alone (same runs), the candidates measured:",
        "",
        "| case | one product per step | blocks of sqrt(N) (chosen) | diff | modal form + `lfilter` | diff | "
        "cond(eigenvectors) |",
        "|---|---:|---:|---:|---:|---:|---:|",
    ]
    for r in tech_rows:
        out.append(
            f"| {r['case']} | {_t(r['sequential'])} | {_t(r['chunked'])} | {r['chunked_diff']:.1e} | "
            f"{_t(r['modal'])} | {r['modal_diff']:.1e} | {r['cond']:.1e} |"
        )
    out += [
        "",
        "| batch | members x steps | `simulate_batch` | plant-steps/s | loop of `simulate` | ratio | "
        "plain loop (from a subset) | ratio | max diff (subset) | diverged (flagged) |",
        "|---|---:|---:|---:|---:|---:|---:|---:|---:|---:|",
    ]
    for r in batch_rows:
        out.append(
            f"| {r['case']} | {r['size']} x {r['N']} | {_t(r['batch'])} | {_rate(r['size'] * r['N'] / r['batch'])} | "
            f"{_t(r['loop'])} | {r['loop'] / r['batch']:.1f} | {_t(r['plain'])} | {r['plain'] / r['batch']:.0f} | "
            f"{r['diff']:.1e} ({r['subset']}) | {r['diverged']}{'' if r['flags'] else ' (flags differ!)'} |"
        )
    return "\n".join(out)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--quick", action="store_true", help="short runs, write nothing")
    args = ap.parse_args()
    N, size, Nb, subset, repeat = (600, 12, 100, 2, 1) if args.quick else (20000, 1000, 1000, 20, 15)
    servo = pc.models.servomechanism()
    servo_ctrl = pc.design_preview(servo, Q=20, R=1, horizon=7)
    cart = cart_table()
    cart_ctrl = pc.design_preview(cart, Q=1, R=1e-6, horizon=320)
    cases = [
        ("servo", servo, servo_ctrl, servo_reference(N)),
        ("cart-table, lateral sway", cart, cart_ctrl, sway(N)),
        (f"cart-table, forward to {staircase(N)[-1]:.0f} m", cart, cart_ctrl, staircase(N)),
    ]
    single_rows = [single(name, p, c, r, repeat) for name, p, c, r in cases]
    tech_rows = [techniques(name, p, c, r, repeat) for name, p, c, r in cases[:2]]
    batch_rows = [
        batched("servo mismatch", servo_sample(size, 1), servo_ctrl, servo_reference(Nb), repeat, subset),
        batched("servo mismatch, \\|u\\| <= 3", servo_sample(size, 1), servo_ctrl, servo_reference(Nb), repeat,
                subset, u_min=-3.0, u_max=3.0),
        batched("cart-table zc mismatch, sway", cart_sample(size, 2), cart_ctrl, sway(2 * Nb), repeat, subset),
    ]
    text = tables(single_rows, tech_rows, batch_rows)
    print(text)
    if args.quick:
        return
    body = "\n".join(
        [
            "## Simulation: closed-loop steps per second",
            "",
            "`benchmarks/bench_simulate.py`. *servo*: section 4.1, `design_preview(servo, Q=20, R=1,",
            "horizon=7)`, unit steps up and down. *cart-table*: biped walking (Kajita et al. 2003), state",
            "[c, c', c''], jerk input, ZMP p = c - (zc/g) c'', zc = 0.814 m, dt = 5 ms, exact ZOH, integral",
            "form Q = 1, R = 1e-6, h = 320 (1.6 s); ZMP references with a step every 0.8 s: lateral",
            "(+-0.1 m) and forward (0.3 m per step).",
            "*plain Python loop*: eq (2) one sample at a time, the preview sum as one matrix product;",
            "`simulate(fast=False)`: the library's plain loop through `PreviewRuntime.step`. *ratio*: their",
            "time / the vectorized time. *max diff*: max over x, u, y of max|a - b| / max(max|b|, 1)",
            "against both plain loops; *own round-off*: the same measure between the plain loop and",
            f"itself in extended precision (`np.longdouble`, a {np.finfo(np.longdouble).nmant + 1}-bit significand here),",
            "i.e. the error of the reference itself. Times are medians (the plain loops: one run).",
            "",
            f"Machine: {machine()}.",
            "",
            text,
            "",
            "Technique (chosen on these measurements): the preview sums are direct correlations of the",
            "padded reference with the gains (no FFT), and the law folds into z+ = A_cl z + b(k) on",
            "z = [x; sum e] (plus u(k-1) when D != 0). One run evaluates that recursion in blocks of",
            "L ~ sqrt(N) samples: all blocks advance together from zero (L products on (N/L, nz) arrays),",
            "the block starts follow from N/L products with A_cl^L, and one matrix product adds",
            "A_cl^i z(block start): L + N/L Python steps instead of N, the same sums up to round-off. The",
            "modal form with one `lfilter` per mode is slower here and loses accuracy with the conditioning",
            "of the eigenvectors (the cart-table loop has a nearly double pole at 0.983). With saturation",
            "the loop runs step by step. A batch of more than 8 members runs one time loop for all of",
            "them, arrays laid out (time, channel, member), a few elementwise products per step; members",
            "never mix, and one that diverges is flagged (its rows NaN from there) while the others go on.",
            "The servo sample includes plants that the nominal design does not stabilize.",
            "",
            "Accuracy: the forward walk is the one case above 1e-12. Its positional law multiplies the CoM",
            "position (tens of metres) by gains of ~7e4 and takes differences of the products, so every",
            "double-precision evaluation loses digits: the plain loop itself is as far from its",
            "extended-precision run (last column) as the vectorized path is from the plain loop. Bounded",
            "signals (the lateral sway, the servo) agree to round-off.",
            "",
            "Targets of issue 3: at least 1e6 closed-loop steps/s for a fixed linear preview controller",
            "on the servo, 1e7 plant-steps/s batched, results equal to the plain loop to 1e-12.",
        ]
    )
    print(f"written to {write_section('simulate', body)}")


if __name__ == "__main__":
    main()
