"""One-off verification: structured against augmented gains at long horizons.

Too slow for the test suite (one augmented H-infinity solve at h = 2000 takes
minutes): it checks the API's promise that ``method="structured"`` agrees with
``method="augmented"`` to 1e-8 relative up to h = 2000, at gamma = 1.001 times
the minimal gamma, at the paper's gamma and for LQ, on the servomechanism in
the integral form, and writes the result to docs/benchmarks.md.

Run: ``python benchmarks/verify_long_horizon.py [--horizons 300 1000 2000]``.
"""

from __future__ import annotations

import argparse
import os
import sys
import time
from pathlib import Path

import numpy as np

# the augmented reference at h = 1000 and 2000 (order 1005, 2005) is past the default limit on a
# dense Riccati order (docs/reliability.md): this verification asks for it on purpose
os.environ.setdefault("PREVIEWCTL_ORDER_LIMIT", "none")

import previewctl as pc

sys.path.insert(0, str(Path(__file__).resolve().parent))
from _report import machine, write_section


def gain(c: pc.PreviewController) -> np.ndarray:
    return np.hstack([c.K_core, *c.K_slots])


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--horizons", type=int, nargs="+", default=[300, 1000, 2000])
    ap.add_argument("--no-write", action="store_true")
    args = ap.parse_args()
    servo = pc.models.servomechanism()
    rows = []
    for h in args.horizons:
        g_min = pc.minimal_gamma(servo, Q=20, R=1, horizon=h, rtol=1e-8)
        for label, gamma in (("LQ", None), ("1.001 gamma_min", 1.001 * g_min), ("gamma = 27.36", 27.36)):
            t0 = time.perf_counter()
            s = pc.design_preview(servo, Q=20, R=1, horizon=h, gamma=gamma)
            t_s = time.perf_counter() - t0
            t0 = time.perf_counter()
            a = pc.design_preview(servo, Q=20, R=1, horizon=h, gamma=gamma, method="augmented")
            t_a = time.perf_counter() - t0
            diff = float(np.abs(gain(s) - gain(a)).max() / np.abs(gain(a)).max())
            pdiff = float(np.abs(s.P - a.P).max() / np.abs(a.P).max())
            rows.append((h, label, g_min, t_s, t_a, diff, pdiff))
            print(f"h={h:5d} {label:>16}  structured {t_s:8.3f} s  augmented {t_a:8.1f} s  "
                  f"gain diff {diff:.1e}  P diff {pdiff:.1e}", flush=True)
    lines = [
        "## Long horizons: structured against augmented (verification)",
        "",
        "`benchmarks/verify_long_horizon.py`: servomechanism, integral form, Q = 20, R = 1.",
        "*gain diff*: largest |K_structured - K_augmented| / largest |K_augmented| over the whole",
        "gain; *P diff* the same for the core block of P. Both routes include their checks.",
        "",
        f"Machine: {machine()}.",
        "",
        "| h | design | gamma_min(h) | structured | augmented | gain diff | P diff |",
        "|---:|---|---:|---:|---:|---:|---:|",
    ]
    for h, label, g_min, t_s, t_a, diff, pdiff in rows:
        lines.append(f"| {h} | {label} | {g_min:.6g} | {t_s * 1e3:.1f} ms | {t_a:.1f} s | {diff:.1e} | {pdiff:.1e} |")
    if not args.no_write:
        print(f"written to {write_section('long-horizon', chr(10).join(lines))}")


if __name__ == "__main__":
    main()
