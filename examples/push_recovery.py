"""Push recovery: the lateral ZMP of a pushed walk, unconstrained and constrained preview control.

The cart-table walk of ``docs/walking.md`` (``straight_walk(4)``, ``zc = 0.8`` m, 10 ms, 1.6 s of
preview, Q = 1, R = 1e-6, from rest), a lateral CoM velocity impulse of 0.1 m/s mid-walk. The
unconstrained preview law's ZMP leaves the support polygon; the constrained one
(``previewctl.walking.generate_constrained_walk``, the ZMP inside the footprint's
extent around the reference) stays inside at every sample. Writes
``docs/figures/push-recovery.png`` (or ``--out PATH``) and prints the margins. Run from the
repository root (about 10 s)::

    python examples/push_recovery.py [--out PATH]
"""

from __future__ import annotations

import argparse
from pathlib import Path

import numpy as np
from matplotlib.figure import Figure

from previewctl import walking
from previewctl._atomic import savefig
from previewctl.walking import generate_constrained_walk

ROOT = Path(__file__).resolve().parent.parent


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--out", type=Path, default=ROOT / "docs" / "figures" / "push-recovery.png")
    args = ap.parse_args()
    plan = walking.straight_walk(4)
    kw = {"zc": 0.8, "dt": 0.01, "preview": 1.6, "push": (plan.duration / 2, (0.0, 0.1))}
    held = generate_constrained_walk(plan, **kw)
    free = generate_constrained_walk(plan, **kw, constrained=False)
    fig = Figure(figsize=(8.0, 5.5))
    ax, bx = fig.subplots(2, 1, sharex=True)
    t = held.t
    ax.fill_between(
        t,
        held.zmp_ref[:, 1] - held.half_width[1],
        held.zmp_ref[:, 1] + held.half_width[1],
        color="0.88",
        label="ZMP limits (footprint around the reference)",
    )
    ax.plot(t, held.zmp_ref[:, 1], "k:", lw=1, label="ZMP reference")
    ax.plot(t, free.zmp[:, 1], color="tab:red", label="unconstrained preview law")
    ax.plot(t, held.zmp[:, 1], color="tab:blue", label="constrained")
    ax.axvline(kw["push"][0], color="0.4", lw=0.8)
    ax.set_ylabel("lateral ZMP (m)")
    ax.set_ylim(-0.4, 0.4)
    ax.legend(loc="lower left", fontsize=8)
    ax.set_title("Lateral push of 0.1 m/s at mid-walk")
    bx.plot(t, free.margin, color="tab:red", label="unconstrained")
    bx.plot(t, held.margin, color="tab:blue", label="constrained")
    bx.axhline(0.0, color="k", lw=0.8)
    bx.set_ylabel("ZMP margin to the\nsupport polygon (m)")
    bx.set_xlabel("t (s)")
    bx.set_ylim(-0.3, 0.15)
    bx.legend(loc="lower left", fontsize=8)
    fig.tight_layout()
    print(
        f"min margin: unconstrained {free.min_margin:.3f} m (outside at {int(np.sum(free.margin < 0))} "
        f"samples), constrained {held.min_margin:.2e} m; steps with an active limit: "
        f"{int(np.sum(held.n_active.max(1) > 0))}"
    )
    print(f"written to {savefig(fig, args.out, dpi=110)}")


if __name__ == "__main__":
    main()
