"""The first adaptive ``simulate`` of a process: cold and warm numba cache against the plain loop.

Each measurement is a fresh interpreter (``NUMBA_CACHE_DIR`` pointing at a new empty folder for
the cold runs, at the folder the cold run filled for the warm ones) that runs APC on the servo
(h = 7, Gamma = 0.01) for N samples with ``pc.simulate`` (the route the rule of
``previewctl.adaptive.kernels.tiering`` picks: compiled from N = 245 531 on, and from N = 35 757 on
when numba's cache already holds the loop) and then with ``fast=False`` (the plain loop),
and reports the CPU time of each call. The ratio first-call / plain-loop is the number to read:
the rule's promise is that it never exceeds 1 by more than a small margin (the compiled route is
taken only where a cold compilation pays, or a warm cache's load), and that long runs, and
medium ones with a warm cache, get the compiled speed.

Run: ``python benchmarks/bench_cold_start.py`` (2-3 minutes; ``--quick`` for a smoke run that
writes nothing). Writes its section of docs/benchmarks.md.
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import tempfile
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))
from _report import machine, write_section

CHILD = """
import json, sys, time
import numpy as np
t0 = time.process_time()
import previewctl as pc
t_import = time.process_time() - t0
s = pc.models.servomechanism()
d = pc.design_apc(s, Q=20, R=1, horizon=7, gamma=27.36, Gamma=0.01)
r = np.sign(np.sin(np.arange({N}) * 2 * np.pi / 200))
t0 = time.process_time(); first = pc.simulate(s, d, r); t_first = time.process_time() - t0
t0 = time.process_time(); plain = pc.simulate(s, d, r, fast=False); t_plain = time.process_time() - t0
diff = float(np.abs(first.u - plain.u).max() / np.abs(plain.u).max())
# the compiled route imports the kernel's loop module (asking numba's cache imports numba, not it)
compiled = "previewctl.adaptive.kernels.loop" in sys.modules
print(json.dumps({{"first": t_first, "plain": t_plain, "numba": compiled, "diff": diff}}))
"""


def child(N: int, cache: str) -> dict[str, float]:
    env = {**os.environ, "NUMBA_CACHE_DIR": cache, "OPENBLAS_NUM_THREADS": "1"}
    out = subprocess.run([sys.executable, "-c", CHILD.format(N=N)], capture_output=True, text=True, env=env,
                         timeout=900, check=True)
    return json.loads(out.stdout.strip().splitlines()[-1])


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--quick", action="store_true", help="one small run, write nothing")
    args = ap.parse_args()
    sizes = [5000] if args.quick else [5000, 30_000, 50_000, 300_000]
    rows = []
    load0 = os.getloadavg()[0]
    for N in sizes:
        with tempfile.TemporaryDirectory() as cache:
            for state in ("cold", "warm"):
                # warm: the cold run of this N compiled (or not) into this cache; compile it for sure first
                # (--quick: numba's own cache, which a test run has already compiled into, so the smoke
                # run exercises every step without paying a second cold compilation)
                warm_cache = os.environ.get("NUMBA_CACHE_DIR", "") if args.quick else cache
                if state == "warm" and args.quick:
                    # numba's own cache is this process's: compile (or load) the loop here, without an
                    # interpreter start of its own
                    from previewctl.adaptive.kernels import tiering

                    tiering.compile_now(self_tuning=False)
                elif state == "warm":
                    code = "from previewctl.adaptive.kernels import tiering; tiering.compile_now(self_tuning=False)"
                    subprocess.run([sys.executable, "-c", code], env={**os.environ, "NUMBA_CACHE_DIR": warm_cache},
                                   check=True, timeout=900)
                m = child(N, cache if state == "cold" else warm_cache)
                rows.append({"N": N, "state": state, **m})
                print(f"| {N} | {state} | {m['first']:.2f} s | {m['plain']:.2f} s | {m['first'] / m['plain']:.2f} | "
                      f"{'compiled' if m['numba'] else 'plain'} | {m['diff']:.1e} |", flush=True)
    if args.quick:
        return
    lines = [
        "## Cold start: the first adaptive `simulate` of a process",
        "",
        "`benchmarks/bench_cold_start.py`: a fresh interpreter per row, APC on the servo (h = 7), "
        "`pc.simulate` (the route `adaptive.kernels.tiering` picks) then `fast=False` (the plain loop) "
        "on the same run, CPU time of each call. *cold*: an empty numba cache "
        "(`NUMBA_CACHE_DIR`); *warm*: the kernel compiled into it beforehand. *route*: whether the first "
        "call took the compiled kernel or the plain loop: a function of the call and of numba's cache files "
        "(`kernel=\"auto\"`: compiled when N (40 + 0.15 nz) us reaches the 10.3 s of a cold compilation, "
        "here N >= 245 531; from 1.5 s, N >= 35 757, when numba's cache holds the loop: "
        "`tiering.adaptive_cached`, which imports numba to ask, so a cold cache costs such a run numba's "
        "import). Before any rule, a cold "
        "first call of 5000 samples compiled: 6.4 s CPU (26 s wall on a loaded machine) where the plain "
        "loop needs 0.27 s.",
        "",
        f"Machine: {machine()}; load average {load0:.1f} at the start, {os.getloadavg()[0]:.1f} at the end.",
        "",
        "| N | cache | first call | plain loop | ratio | route | largest difference |",
        "|---:|---|---:|---:|---:|---|---:|",
        *(f"| {r['N']} | {r['state']} | {r['first']:.2f} s | {r['plain']:.2f} s | {r['first'] / r['plain']:.2f} | "
          f"{'compiled' if r['numba'] else 'plain'} | {r['diff']:.1e} |" for r in rows),
    ]
    print(f"written to {write_section('cold-start', chr(10).join(lines))}")


if __name__ == "__main__":
    main()
