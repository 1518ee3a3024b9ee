"""One source per law (issue 23, item 3): what a numpy-style body costs when numba compiles it.

Three laws, each timed per call from Python, the routes alternated round by round in one process;
each route's figure is its best round (``timeit``'s choice: on this shared machine a round's time
counts the waits for a core, and the best round is the steadiest figure), the ratio that of the
best rounds:

- the self-tuning runtime's fixed preview law (servo, ``design_self_tuning(Q=20, R=1)``, integral
  form, h = 7 and h = 320): the element-loop twin ``_self_tuning_compiled.law`` (the baseline, in
  force) against the one-source candidate, the numpy route's body ``adaptive/_preview_law.preview_law``
  compiled by numba with its two vector primitives given element loops (``register_primitives``,
  here), and against the first one-source body (written here: numpy concatenations); the numpy
  route, ``preview_law`` run as it is, against that first body run as
  it is;
- the self-tuning prediction test (servo, a 100-sample window, 20 steps ahead): the element-loop
  twin ``_self_tuning_compiled.lookahead_error`` (the baseline) against the numpy route's body
  (``adaptive.estimation.lookahead_error``, written here with the known terms as a zero-row array,
  ``numpy_lookahead``) compiled by numba, and against the numpy route;
- the APC step from a user's loop (servo, h = 7, ``Gamma = 0.01``, the tracking error model):
  ``AdaptiveRuntime.step`` after ``compile()`` (the element-loop body ``_step_compiled.step``: the
  baseline) against the same runtime with a numpy-style body of the same law (written here,
  ``numpy_style_step``) compiled by numba in its place, and that body run by Python against the
  numpy step (``_lean_step``): the one-source candidate in each direction.

Run: ``python benchmarks/bench_twins.py`` (about a minute; ``--quick`` for a smoke run that
writes nothing). Writes its section of docs/benchmarks.md.
"""

from __future__ import annotations

import argparse
import math
import os
import sys
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np

import previewctl as pc

sys.path.insert(0, str(Path(__file__).resolve().parent))
from _report import machine, write_section


def register_primitives() -> None:
    """Give numba element loops for ``_preview_law``'s ``subtract`` and ``gemv_add`` (the candidate).

    The one-source candidate of issue 23: with these, numba compiles the numpy route's own body
    ``preview_law`` with no temporary but its one regressor vector.
    """
    from numba.extending import overload

    from previewctl.adaptive._preview_law import gemv_add, subtract

    @overload(subtract)
    def _subtract(a: Any, b: Any, out: Any) -> Any:
        if a.ndim == 1:
            def vec(a: Any, b: Any, out: Any) -> None:
                for i in range(out.shape[0]):
                    out[i] = a[i] - b[i]
            return vec

        def mat(a: Any, b: Any, out: Any) -> None:
            for i in range(out.shape[0]):
                for j in range(out.shape[1]):
                    out[i, j] = a[i, j] - b[i, j]
        return mat

    @overload(gemv_add)
    def _gemv_add(K: Any, v: Any, c: Any, base: Any, out: Any) -> Any:
        def impl(K: Any, v: Any, c: Any, base: Any, out: Any) -> None:
            # four partial sums, as BLAS's dot does: the long rows of h = 320 do not wait on one
            # accumulator (the order differs from numpy's by round-off only)
            top = 4 * (K.shape[1] // 4)
            for i in range(K.shape[0]):
                s0, s1, s2, s3 = 0.0, 0.0, 0.0, 0.0
                for j in range(0, top, 4):
                    s0 += K[i, j] * v[j]
                    s1 += K[i, j + 1] * v[j + 1]
                    s2 += K[i, j + 2] * v[j + 2]
                    s3 += K[i, j + 3] * v[j + 3]
                for j in range(top, K.shape[1]):
                    s0 += K[i, j] * v[j]
                out[i] = base[i] + (((s0 + s1) + (s2 + s3)) + c[i])
        return impl


def first_body(
    integral: bool, first: bool, x: Any, y: Any, rw: Any, K_law: Any, Kd_flat: Any, x_prev: Any,
    r_prev: Any, u_last: Any, esum: Any, u: Any, dist: Any, dist_first: Any,
) -> None:
    """The first one-source body of the preview law (issue 23): numpy concatenations."""
    p = y.shape[0]
    rflat = np.ascontiguousarray(rw).reshape(-1)
    if integral:
        if first:
            u_last[:] = np.ascontiguousarray(Kd_flat[:, p:]) @ rflat[:-p] + dist_first
        e = y - rw[0]
        esum += e
        dr = rflat - np.concatenate((r_prev, rflat[:-p]))
        du = K_law @ np.concatenate((x - x_prev, e, dr)) + dist
        u[:] = u_last + du
    else:
        u[:] = K_law @ np.concatenate((x, rflat)) + dist
    x_prev[:] = x
    r_prev[:] = rw[0]
    u_last[:] = u


def numpy_style_step(
    kind: int, integral: bool, update: bool, x: Any, y: Any, rw: Any, K: Any, K0: Any, s: Any, z: Any,
    z_prev: Any, E: Any, E_prev: Any, state: Any, A_m: Any, B_m: Any, Mn: Any, gdiag: Any, pdiag: Any,
    proj: float, mu: float, sigma: float, slots: Any, r_all: bool, Knew: Any, u: Any, s_m: Any, A: Any,
    B: Any, C: Any, z_m: Any,
) -> None:
    """The lean APC step (tracking error model) in numpy style: ``_step_compiled.step``'s arguments.

    ``eps = E - A_m E(k-1)``, ``K <- K - mu (Mn eps) (Gamma z(k-1))' / (1 + z(k-1)' Gamma z(k-1))``,
    leakage, radial projection, ``u = K z``; the ideal servo's state is ``x(k-1)``.
    """
    n, p = x.shape[0], y.shape[0]
    x0, s0, r0, r1 = int(slots[0]), int(slots[2]), int(slots[4]), int(slots[5])
    if integral:
        s += y - rw[:p]
        z[s0 : s0 + p] = s
    z[x0 : x0 + n] = x
    z[r0 : r1 if r_all else r0 + p] = rw if r_all else rw[:p]
    E[:p] = y - rw[:p]
    E[p:] = x - state
    if update:
        Gz = gdiag * z_prev
        scale = mu / (1.0 + z_prev @ Gz)
        Knew[:, :] = K - scale * np.outer(Mn @ (E - A_m @ E_prev), Gz)
        if sigma != 0.0:
            Knew -= sigma * (K - K0)
        if proj >= 0.0:
            D = Knew - K0
            size = math.sqrt(max(float(((D * D) @ pdiag).sum()), 0.0))
            if size > proj:
                Knew[:, :] = K0 + D * (proj / size)
        K[:, :] = Knew
    u[:] = K @ z
    state[:] = x
    z_prev[:] = z
    E_prev[:] = E


def numpy_lookahead(A: Any, B: Any, X: Any, U: Any, W: Any, steps: int, scale: Any) -> float:
    """``adaptive.estimation.lookahead_error``'s body, ``W`` always an array (zero rows: no known terms)."""
    T = X.shape[0]
    S = T - steps
    if S < 1:
        return math.nan
    inv = 1.0 / scale
    AsT = np.ascontiguousarray((A * scale[None, :] * inv[:, None]).T)
    drive = U @ B.T
    if W.shape[0]:
        drive = drive + W
    drive = drive * inv
    Xs = X * inv
    Z = np.ascontiguousarray(Xs[:S])
    total = 0.0
    for j in range(steps):
        Z = Z @ AsT
        Z += drive[j : j + S]
        err = Z - Xs[j + 1 : j + 1 + S]
        total += float(np.sum(err * err))
    return total


def _per_call(fn: Callable[[], object], calls: int) -> float:
    t0 = time.perf_counter()
    for _ in range(calls):
        fn()
    return (time.perf_counter() - t0) / calls


def rounds(routes: dict[str, Callable[[], object]], calls: int, repeat: int) -> dict[str, list[float]]:
    """Seconds per call of each route, the routes alternated in each of ``repeat`` rounds."""
    for fn in routes.values():  # compile / warm outside the timing
        fn()
    out: dict[str, list[float]] = {k: [] for k in routes}
    for _ in range(repeat):
        for k, fn in routes.items():
            out[k].append(_per_call(fn, calls))
    return out


def ratio(times: dict[str, list[float]], a: str, b: str) -> float:
    """``a / b`` of the best rounds."""
    return min(times[a]) / min(times[b])


def law_case(h: int, calls: int, repeat: int, numba: Any) -> dict[str, Any]:
    from previewctl import _numba
    from previewctl.adaptive import _self_tuning_compiled as stc
    from previewctl.adaptive._preview_law import preview_law

    servo = pc.models.servomechanism()
    rt = pc.design_self_tuning(servo, Q=20, R=1, horizon=h).runtime()
    K_law, Kd_flat = rt._K_law, rt._Kd_flat  # type: ignore[attr-defined]
    rng = np.random.default_rng(0)
    x, y, rw = rng.standard_normal(4), rng.standard_normal(1), rng.standard_normal((h + 1, 1))
    state = [rng.standard_normal(4), rng.standard_normal(1), rng.standard_normal(1), rng.standard_normal(1)]
    u, z = np.empty(1), np.zeros(1)
    args = (True, False, x, y, rw, K_law, Kd_flat, *state, u)
    # the candidate with the twin's own explicit signature (previewctl._numba's letters), without
    # numba's cache: the benchmark writes nothing beside itself
    register_primitives()
    kinds = _numba._kinds()
    one = numba.njit(numba.types.void(*(kinds[c] for c in "bbvvmOOVVVVVvv")), cache=False)(preview_law)
    first_c = numba.njit(first_body)
    # all the routes give the same u (checked; the twin sums in another order: round-off)
    outs = []
    for fn in (stc.law, one, first_c, preview_law):
        st = [a.copy() for a in state]
        fn(True, False, x, y, rw, K_law, Kd_flat, *st, u, z, z)
        outs.append(u.copy())
    spread = float(np.abs(np.array(outs) - outs[0]).max() / np.abs(outs[0]).max())
    routes = {
        "twin": lambda: stc.law(*args, z, z),
        "one": lambda: one(*args, z, z),
        "first": lambda: first_c(*args, z, z),
        "one_py": lambda: preview_law(*args, z, z),
        "first_py": lambda: first_body(*args, z, z),
    }
    t = rounds(routes, calls, repeat)
    med = {k: min(v) for k, v in t.items()}
    return {"h": h, **med, "r_one": ratio(t, "one", "twin"), "r_first": ratio(t, "first", "twin"),
            "r_py": ratio(t, "one_py", "first_py"), "spread": spread}


def lookahead_case(calls: int, repeat: int, numba: Any) -> dict[str, Any]:
    from previewctl.adaptive import _self_tuning_compiled as stc
    from previewctl.adaptive.estimation import lookahead_error

    servo = pc.models.servomechanism()
    rng = np.random.default_rng(5)
    X, U = rng.standard_normal((101, 4)), rng.standard_normal((100, 1))  # a 100-sample window
    scale, no_w, steps = np.sqrt(np.mean(X * X, axis=0)), np.zeros((0, 4)), 20  # the default lookahead
    A, B = servo.A, servo.B
    styled = numba.njit(cache=False)(numpy_lookahead)
    ref = lookahead_error(A, B, X, U, None, steps, scale)
    got = [stc.lookahead_error(A, B, X, U, no_w, steps, scale), styled(A, B, X, U, no_w, steps, scale)]
    routes = {
        "loops": lambda: stc.lookahead_error(A, B, X, U, no_w, steps, scale),
        "styled": lambda: styled(A, B, X, U, no_w, steps, scale),
        "numpy": lambda: lookahead_error(A, B, X, U, None, steps, scale),
    }
    t = rounds(routes, max(calls // 10, 20), repeat)
    return {**{k: min(v) for k, v in t.items()}, "r_styled": ratio(t, "styled", "loops"),
            "r_numpy": ratio(t, "numpy", "loops"), "spread": max(abs(g - ref) / abs(ref) for g in got)}


def step_case(steps: int, repeat: int, numba: Any) -> dict[str, Any]:
    servo = pc.models.servomechanism()
    design = pc.design_apc(servo, Q=20, R=1, horizon=7, gamma=27.36, Gamma=0.01)
    h1 = design.horizon + 1
    r = np.sign(np.sin(np.arange(steps + h1) * 2 * np.pi / 200))[:, None]
    plant = servo.with_matrices(B=0.8 * servo.B)  # the law adapts: the update runs every step
    A, B, C = plant.A, plant.B, plant.C
    styled = numba.njit(cache=False)(numpy_style_step)

    def runtime(body: str) -> Any:
        rt = design.runtime()
        if body != "numpy":
            assert rt.compile()
            if body == "styled":
                rt._cstep = styled  # type: ignore[attr-defined]
            elif body == "styled_py":
                rt._cstep = numpy_style_step  # type: ignore[attr-defined]
        return rt

    def run(body: str) -> np.ndarray:
        rt = runtime(body)
        x = np.zeros(4)
        us = np.empty(steps)
        for k in range(steps):
            u = rt.step(x, C @ x, r[k : k + h1])
            us[k] = u[0]
            x = A @ x + B @ u
        return us

    ref = run("compiled")
    spread = max(float(np.abs(run(b) - ref).max() / np.abs(ref).max()) for b in ("styled", "numpy", "styled_py"))
    routes = {b: (lambda b=b: run(b)) for b in ("compiled", "styled", "numpy", "styled_py")}
    t = rounds(routes, 1, repeat)
    med = {k: min(v) / steps for k, v in t.items()}
    return {**med, "r_styled": ratio(t, "styled", "compiled"), "r_py": ratio(t, "styled_py", "numpy"),
            "spread": spread}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--quick", action="store_true", help="short runs, write nothing")
    args = ap.parse_args()
    try:
        import numba
    except ImportError:
        print("numba is not installed: nothing to compare")
        return
    calls, repeat, steps = (200, 2, 200) if args.quick else (1000, 45, 1000)
    load0 = os.getloadavg()[0]
    laws = [law_case(h, calls, repeat, numba) for h in (7, 320)]
    for c in laws:
        print(f"| {c['h']} | {c['twin'] * 1e6:.2f} us | {c['one'] * 1e6:.2f} us | {c['r_one']:.2f} | "
              f"{c['first'] * 1e6:.2f} us | {c['r_first']:.2f} | {c['one_py'] * 1e6:.2f} us | "
              f"{c['first_py'] * 1e6:.2f} us | {c['r_py']:.2f} | {c['spread']:.1e} |", flush=True)
    la = lookahead_case(calls, repeat, numba)
    print(f"| lookahead | {la['loops'] * 1e6:.1f} us | {la['styled'] * 1e6:.1f} us | {la['r_styled']:.2f} | "
          f"{la['numpy'] * 1e6:.1f} us | {la['r_numpy']:.2f} | {la['spread']:.1e} |", flush=True)
    st = step_case(steps, max(repeat // 3, 2), numba)
    print(f"| step | {st['compiled'] * 1e6:.2f} us | {st['styled'] * 1e6:.2f} us | {st['r_styled']:.2f} | "
          f"{st['numpy'] * 1e6:.2f} us | {st['styled_py'] * 1e6:.2f} us | {st['r_py']:.2f} | {st['spread']:.1e} |",
          flush=True)
    load1 = os.getloadavg()[0]
    if args.quick:
        return
    lines = [
        "## One source per law: a numpy-style body compiled by numba, against the element-loop twin",
        "",
        "`benchmarks/bench_twins.py` (issue 23, item 3): per call from Python, the routes alternated in "
        f"{repeat} rounds of {calls} calls, the best round of each (the steadiest figure on this shared "
        "machine), the ratio that of the best rounds. "
        "The self-tuning runtime's preview law (servo, `design_self_tuning(Q=20, R=1)`, integral form): "
        "*element-loop twin*, `_self_tuning_compiled.law`, the compiled law in force (the baseline); "
        "*one source*, the candidate issue 23 tried: the numpy route's body `adaptive/_preview_law.preview_law` "
        "compiled by numba (one new vector, written by two vector primitives given element loops, "
        "`register_primitives` in the benchmark); *first body*, the first one-source body (numpy concatenations) compiled; the numpy "
        "route, `preview_law` run by Python against the first body run by Python. The differences are "
        "those of the sums' order (BLAS's against a loop's). The ratios of one run move by up to 2x at "
        "load averages above 5 on this machine; docs/architecture.md reads them over several runs.",
        "",
        f"Machine: {machine()}; load average {load0:.1f} at the start, {load1:.1f} at the end.",
        "",
        "| h | element-loop twin | one source | / twin | first body | / twin | numpy: one source | "
        "numpy: first body | / first | largest difference |",
        "|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|",
        *(f"| {c['h']} | {c['twin'] * 1e6:.2f} us | {c['one'] * 1e6:.2f} us | {c['r_one']:.2f} | "
          f"{c['first'] * 1e6:.2f} us | {c['r_first']:.2f} | {c['one_py'] * 1e6:.2f} us | "
          f"{c['first_py'] * 1e6:.2f} us | {c['r_py']:.2f} | {c['spread']:.1e} |" for c in laws),
        "",
        "The self-tuning prediction test (`lookahead_error`, servo, n = 4, a 100-sample window, 20 steps "
        "ahead): the element-loop twin `_self_tuning_compiled.lookahead_error` (the baseline) against the "
        "numpy route's body (`adaptive.estimation.lookahead_error`, the known terms as a zero-row array) "
        "compiled by numba, and the numpy route itself.",
        "",
        "| compiled: element loops | compiled: numpy style | / element loops | numpy route | / element loops "
        "| largest difference |",
        "|---:|---:|---:|---:|---:|---:|",
        f"| {la['loops'] * 1e6:.1f} us | {la['styled'] * 1e6:.1f} us | {la['r_styled']:.2f} | "
        f"{la['numpy'] * 1e6:.1f} us | {la['r_numpy']:.2f} | {la['spread']:.1e} |",
        "",
        "The APC step from a user's loop (servo, h = 7, `Gamma = 0.01`, tracking error model, the plant's "
        f"input gain 0.8x so that the law adapts every step; per step of {steps}-step loops, plant included): "
        "`AdaptiveRuntime.step` after `compile()` (the element-loop body `_step_compiled.step`, the baseline) "
        "against the same runtime with a numpy-style body of the same law (`numpy_style_step`, in the "
        "benchmark) compiled by numba in its place; and that body run by Python against the numpy step "
        "(`_lean_step`).",
        "",
        "| compiled: element loops | compiled: numpy style | / element loops | numpy step | numpy-style body "
        "in Python | / numpy step | largest difference |",
        "|---:|---:|---:|---:|---:|---:|---:|",
        f"| {st['compiled'] * 1e6:.2f} us | {st['styled'] * 1e6:.2f} us | {st['r_styled']:.2f} | "
        f"{st['numpy'] * 1e6:.2f} us | {st['styled_py'] * 1e6:.2f} us | {st['r_py']:.2f} | {st['spread']:.1e} |",
    ]
    print(f"written to {write_section('twins', chr(10).join(lines))}")


if __name__ == "__main__":
    main()
