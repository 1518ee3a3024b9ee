"""Adaptation against a CoM-height mismatch: fixed LQ and H-infinity preview walks against APC.

The default walk of ``docs/walking.md`` (six steps of 0.3 m, ``zc = 0.814`` m, 5 ms,
1.6 s of preview, Q = 1, R = 1e-6, start from rest) is designed for ``zc`` and run
on robots whose CoM is at ``zc_true = ratio * zc``, ratio in 0.8 .. 1.25, under:

* the fixed LQ preview servo (``walking.generate_walk``);
* the fixed H-infinity preview servo at ``gamma = 1.2`` (the minimal level is 1.097);
* APC (``walking.generate_adaptive_walk``) with the nominal reference model
  (model following of the nominal walk), adapting all gains or the preview gains,
  and with the tracking reference model (the ideal servo), adapting the preview
  gains or all gains; ``Gamma`` by the rule of ``previewctl.walking.adaptive``
  (per axis, from the nominal walk, before any mismatched run), law "normalized".

It prints the tables of the section "Adaptation against a CoM-height mismatch" of
``docs/walking.md``, a sensitivity check of the tracking model to ``Gamma`` (not used
to choose it), and the check of the 0.1 m ZMP staircase with ``Gamma = 0.01``.
``--write`` replaces the generated block of that section. Run from the repository
root (about 30 s)::

    python examples/walking_adaptation.py [--write]
"""

from __future__ import annotations

import argparse
from pathlib import Path
from typing import Any

import numpy as np

import previewctl as pc
from previewctl import walking
from previewctl.simulation import SimulationError

ROOT = Path(__file__).resolve().parents[1]
DOC = ROOT / "docs" / "walking.md"
START, END = "<!-- walking-adaptation:start -->", "<!-- walking-adaptation:end -->"

ZC = 0.814
RATIOS = (0.8, 0.9, 1.0, 1.1, 1.25)
GAMMA_HINF = 1.2
PLAN = walking.straight_walk(6, stride=0.3, width=0.2)

#: (name, gamma of the fixed servo or None, APC options or None for a fixed walk)
CONTROLLERS: tuple[tuple[str, float | None, dict[str, Any] | None], ...] = (
    ("LQ", None, None),
    (f"H-inf, gamma {GAMMA_HINF:g}", GAMMA_HINF, None),
    ("APC nominal, all", None, {"error_model": "nominal", "adapt": "all"}),
    ("APC nominal, preview", None, {"error_model": "nominal", "adapt": "preview"}),
    ("APC tracking, preview", None, {"error_model": "tracking", "adapt": "preview"}),
    ("APC tracking, all", None, {"error_model": "tracking", "adapt": "all"}),
)


def walk(
    gamma: float | None, options: dict[str, Any] | None, zc_true: float, **kw: Any
) -> walking.WalkResult:
    """The fixed walk (``options`` None) or the adaptive one, designed for ``ZC``."""
    if options is None:
        return walking.generate_walk(PLAN, zc=ZC, zc_true=zc_true, gamma=gamma)
    return walking.generate_adaptive_walk(PLAN, zc=ZC, zc_true=zc_true, **options, **kw)


def com_final_error(w: walking.WalkResult) -> float:
    return float(np.hypot(*(w.com[-1] - w.plan.final_midpoint)))


def run(gamma: float | None, options: dict[str, Any] | None, ratio: float) -> dict[str, Any]:
    """The three metrics in mm, or where the run diverged."""
    try:
        w = walk(gamma, options, ratio * ZC)
    except SimulationError as exc:
        return {"diverged": exc.step * 0.005}
    out: dict[str, Any] = {
        "err": 1e3 * w.max_tracking_error,
        "margin": 1e3 * w.min_margin,
        "com": 1e3 * com_final_error(w),
    }
    if isinstance(w, walking.AdaptiveWalkResult):
        out["Gamma"] = tuple(float(v) for v in w.Gamma)
        out["change"] = tuple(float(v) for v in w.gain_change[-1])
        out["ePe"] = float(w.ePe.sum())
    return out


def cell(r: dict[str, Any], key: str) -> str:
    if "diverged" in r:
        return f"diverged ({r['diverged']:.2f} s)"
    v = float(r[key])
    if abs(v) >= 1e4:
        return f"{v:.3g}"
    return f"{v:.2f}" if key == "com" else f"{v:.1f}"


def tables(results: dict[tuple[str, float], dict[str, Any]]) -> list[str]:
    names = [n for n, _, _ in CONTROLLERS]
    lines: list[str] = []
    titles = (("err", "Max ZMP tracking error, mm"),
              ("margin", "Min support-polygon margin, mm (negative: the ZMP left the foot)"),
              ("com", "CoM final error |com(end) - final midpoint|, mm"))
    for key, title in titles:
        lines += [f"**{title}**", "", "| zc_true / zc | " + " | ".join(names) + " |",
                  "|---:|" + "---:|" * len(names)]
        for ratio in RATIOS:
            lines.append(f"| {ratio:g} | " + " | ".join(cell(results[n, ratio], key) for n in names) + " |")
        lines.append("")
    lines += ["**Gamma (by the rule) and how far the gains moved** (`|K(end) - K0| / |K0|` per axis, "
              "at zc_true / zc = 1.25; sum of E'PE over both axes, with Gamma = 0 in brackets)", "",
              "| controller | Gamma x | Gamma y | gain change x | gain change y | sum E'PE (Gamma = 0) |",
              "|---|---:|---:|---:|---:|---:|"]
    for name, gamma, options in CONTROLLERS[2:]:
        r = results[name, 1.25]
        if "Gamma" not in r:
            lines.append(f"| {name} | | | diverged | | |")
            continue
        zero = walk(gamma, options, 1.25 * ZC, Gamma=0.0)
        assert isinstance(zero, walking.AdaptiveWalkResult)
        lines.append(f"| {name} | {r['Gamma'][0]:.3g} | {r['Gamma'][1]:.3g} | {r['change'][0]:.2g} | "
                     f"{r['change'][1]:.2g} | {r['ePe']:.4g} ({float(zero.ePe.sum()):.4g}) |")
    lines.append("")
    return lines


def sensitivity() -> list[str]:
    """The tracking model with Gamma scaled down from the rule (a check, not a choice)."""
    rule = walking.generate_adaptive_walk(PLAN, zc=ZC, error_model="tracking", adapt="preview").Gamma
    lines = ["**Sensitivity check (not used to choose Gamma): APC tracking, preview, Gamma = factor x rule**",
             "", "| factor | zc_true / zc | max ZMP error, mm | min margin, mm |", "|---:|---:|---:|---:|"]
    for factor in (0.0, 0.01, 0.1, 1.0):
        for ratio in (1.0, 1.25):
            w = walking.generate_adaptive_walk(PLAN, zc=ZC, zc_true=ratio * ZC, error_model="tracking",
                                               adapt="preview", Gamma=tuple(factor * rule))
            lines.append(f"| {factor:g} | {ratio:g} | {1e3 * w.max_tracking_error:.1f} | "
                         f"{1e3 * w.min_margin:.1f} |")
    lines.append("")
    return lines


def staircase() -> list[str]:
    """The 0.1 m ZMP staircase of benchmarks/bench_adaptive.py, nominal plant, Gamma = 0.01."""
    cart = walking.cart_table(zc=ZC, dt=0.005, g=9.81)  # the benchmark's model (g = 9.81)
    lq = pc.design_preview(cart, Q=1, R=1e-6, horizon=320, form="integral")
    ad = pc.design_apc(cart, Q=1, R=1e-6, horizon=320, Gamma=0.01)  # tracking, adapt preview
    N, step = 40000, 160  # 200 s, a 0.1 m step every 0.8 s
    r = 0.1 * (np.arange(N) // step)
    e = {name: np.abs(pc.simulate(cart, ctrl, r).e[:, 0]) for name, ctrl in (("lq", lq), ("apc", ad))}
    lines = ["**The 0.1 m ZMP staircase** (a 0.1 m step every 0.8 s for 200 s, cart-table with g = 9.81 "
             "as in `benchmarks/bench_adaptive.py`, `pc.simulate` from zero, positional law; peak of "
             "|ZMP - reference| in m over the 0.8 s step that starts at t)", "",
             "| t | fixed LQ | APC tracking, Gamma = 0.01 |", "|---:|---:|---:|",
             f"| whole run | {e['lq'].max():.3f} | {e['apc'].max():.3f} |"]
    for t in (0.0, 2.4, 4.8, 9.6, 19.2, 28.0, 48.0, 96.0, 192.0):
        k = round(t / 0.005)
        lines.append(f"| {t:g} s | {e['lq'][k : k + step].max():.3f} | {e['apc'][k : k + step].max():.3f} |")
    lines.append("")
    return lines


def block() -> str:
    results = {(name, ratio): run(gamma, options, ratio) for name, gamma, options in CONTROLLERS
               for ratio in RATIOS}
    body = [START, "", *tables(results), *sensitivity(), *staircase(), END]
    return "\n".join(body)


def write(text: str) -> None:
    doc = DOC.read_text()
    if START not in doc or END not in doc:
        raise SystemExit(f"{DOC} has no {START} ... {END} block to replace")
    head, rest = doc.split(START, 1)
    _, tail = rest.split(END, 1)
    DOC.write_text(head + text + tail)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--write", action="store_true", help=f"replace the generated block of {DOC.name}")
    args = parser.parse_args()
    text = block()
    print(text)
    if args.write:
        write(text)
        print(f"wrote {DOC}")


if __name__ == "__main__":
    main()
