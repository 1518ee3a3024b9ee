"""Output-feedback preview control with noisy measured outputs, on plants the tests do not tune on.

Four plants that no test or default was chosen on (a lightly damped 4-mass chain, an unstable
levitated mass with an actuator lag, a third-order non-minimum-phase plant, the 2x2 quadruple
tank of Johansson 2000), each with white noise of std 0.01 (1 % of the reference step) on every
measured output, and 20 seeded noise draws per case:

* **the limit**: the state-feedback preview design (``design_preview``, LQ and H-infinity at
  1.5 times the smallest feasible gamma) fed the true state without noise, against the same
  design read through a Kalman filter (``design_preview(..., estimator=est)``) that sees only
  the noisy outputs;
* **mismatches** (LQ): input gain x0.7 and x1.4, output gain x1.3. The fixed output-feedback
  design of the nominal model against the output-feedback design of the true plant (the oracle,
  same filter settings), against the state-feedback design fed the true state, and against
  direct adaptive preview control through the same filter (``design_apc(..., Gamma="rule",
  estimator=est)``, its safe defaults). The self-tuning controller reads the state; fed the
  filter's estimate it would identify the filter's own model (the estimate obeys the nominal
  model plus innovations), so it is not run: self-tuning from the outputs is not built yet.

The filter: ``design_kalman(plant, W=1e-4 I, V=1e-4 I, G=B)`` (process noise on the input, the
measurement noise's true variance; the settings of docs/estimation.md section 4). The designs:
Q = 10, R = 1, h = 20, integral form. The reference: the square wave 0/1 of period 200 samples
(the 2x2 plant: 1 and 0.5 on its two channels), 2000 samples. Metric: IAE = sum |y - r| with
the true output.

Writes ``docs/output-feedback-study.md`` and ``docs/figures/output-feedback-study.png``.
Run from the repository root (several minutes)::

    python examples/output_feedback_study.py           # --docs DIR to write elsewhere
    python examples/output_feedback_study.py --quick   # smoke run: one plant, 2 draws, short, writes nothing
    python examples/output_feedback_study.py --jobs 1  # in this process only (default: 4 workers, a plant each)
"""

from __future__ import annotations

import argparse
import time
from collections.abc import Callable, Sequence
from concurrent.futures import ProcessPoolExecutor
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import matplotlib

matplotlib.use("Agg")
import control as ct
import matplotlib.pyplot as plt
import numpy as np

import previewctl as pc
from previewctl._atomic import savefig, write_text

ROOT = Path(__file__).resolve().parents[1]
DESIGN = {"Q": 10.0, "R": 1.0, "horizon": 20}
NOISE_STD = 0.01
W_INPUT, V_OUTPUT = 1e-4, NOISE_STD**2
W_WIDE = 1e-2  # the mismatch column "a filter that trusts the model less": 100 times the process noise
DIST_W = 1e-6  # the random-walk variance of the input-disturbance states (a study setting, not a default)
GAMMA_FACTOR = 1.5
CRITERION = 1.3
SEEDS = tuple(range(1, 21))
STEPS = 2000


# -- the plants ---------------------------------------------------------------------------------
def four_mass_chain() -> pc.DiscreteSystem:
    """Four unit masses, springs 1.5, dampers 0.03 (damping ratio <= 1 %), force on mass 1, position of mass 4."""
    k, c = 1.5, 0.03
    K = k * (2 * np.eye(4) - np.eye(4, k=1) - np.eye(4, k=-1))
    K[3, 3] = k
    A = np.block([[np.zeros((4, 4)), np.eye(4)], [-K, -(c / k) * K]])
    B = np.zeros((8, 1))
    B[4, 0] = 1.0
    C = np.zeros((1, 8))
    C[0, 3] = 1.0
    return pc.DiscreteSystem.from_continuous(A, B, C, dt=0.1)


def levitated_mass() -> pc.DiscreteSystem:
    """p'' = 9 p + 5 i, i' = (u - i) / 0.05: an open-loop pole at +3 rad/s and an actuator lag; p measured."""
    A = [[0, 1.0, 0], [9.0, 0, 5.0], [0, 0, -20.0]]
    return pc.DiscreteSystem.from_continuous(A, [[0], [0], [20.0]], [[1.0, 0, 0]], dt=0.02)


def nonminimum_phase() -> pc.DiscreteSystem:
    """G(s) = (1 - 0.5 s) / ((s + 1)(0.5 s + 1)(0.2 s + 1)) at 0.05 s."""
    den = np.polymul(np.polymul([1.0, 1.0], [0.5, 1.0]), [0.2, 1.0])
    return pc.DiscreteSystem.from_control(ct.tf([-0.5, 1.0], den), dt=0.05)


def quadruple_tank() -> pc.DiscreteSystem:
    """Johansson's quadruple tank, minimum-phase setting (IEEE TCST 8(3), 2000), one state per lag, at 3 s.

    G = [[2.6 / (62 s + 1), 1.5 / ((23 s + 1)(62 s + 1))], [1.4 / ((30 s + 1)(90 s + 1)), 2.8 / (90 s + 1)]].
    States: x1 (62 s, from u1), a (23 s, from u2) -> b (62 s), c (30 s, from u1) -> d (90 s), x2 (90 s, from u2).
    """
    A = np.diag([-1 / 62, -1 / 23, -1 / 62, -1 / 30, -1 / 90, -1 / 90])
    A[2, 1] = 1 / 62  # a -> b
    A[4, 3] = 1 / 90  # c -> d
    B = np.zeros((6, 2))
    B[0, 0] = 2.6 / 62
    B[1, 1] = 1.5 / 23
    B[3, 0] = 1.4 / 30
    B[5, 1] = 2.8 / 90
    C = np.array([[1.0, 0, 1.0, 0, 0, 0], [0, 0, 0, 0, 1.0, 1.0]])
    return pc.DiscreteSystem.from_continuous(A, B, C, dt=3.0)


PLANTS: dict[str, Callable[[], pc.DiscreteSystem]] = {
    "4-mass chain": four_mass_chain,
    "levitated mass (unstable)": levitated_mass,
    "non-minimum phase": nonminimum_phase,
    "2x2 quadruple tank": quadruple_tank,
}

MISMATCHES: dict[str, Callable[[pc.DiscreteSystem], pc.DiscreteSystem]] = {
    "input gain x0.7": lambda s: s.with_matrices(B=0.7 * s.B),
    "input gain x1.4": lambda s: s.with_matrices(B=1.4 * s.B),
    "output gain x1.3": lambda s: s.with_matrices(C=1.3 * s.C),
}


def square(p: int, steps: int) -> np.ndarray:
    r = ((np.arange(steps) // 100) % 2).astype(float)
    return np.tile(r[:, None], (1, p)) * np.linspace(1.0, 0.5, p)[None]


def kalman(s: pc.DiscreteSystem, w: float = W_INPUT) -> Any:
    return pc.design_kalman(s, W=w * np.eye(s.m), V=V_OUTPUT * np.eye(s.p), G=s.B)


def kalman_disturbed(s: pc.DiscreteSystem) -> Any:
    """The filter on the model with one input-disturbance state per input (m = p on every plant here, so
    ``integrate="auto"`` sums C x_hat, offset-free by (O4)); their random-walk variance DIST_W."""
    aug = pc.estimator.with_disturbance_states(s, where="input")
    G = np.block([[s.B, np.zeros((s.n, s.m))], [np.zeros((s.m, s.m)), np.eye(s.m)]])
    W = np.diag([W_INPUT] * s.m + [DIST_W] * s.m)
    return pc.design_kalman(aug, W=W, V=V_OUTPUT * np.eye(s.p), G=G)


# -- the runs -----------------------------------------------------------------------------------
@dataclass(frozen=True)
class Draws:
    """One controller on one plant over the noise draws."""

    iae: np.ndarray
    max_u: np.ndarray
    diverged: int
    radius: float | None


def run(plant: pc.DiscreteSystem, ctrl: Any, r: np.ndarray, seeds: Sequence[int] | None) -> Draws:
    iae, mu, div, rad = [], [], 0, None
    for seed in (None,) if seeds is None else seeds:
        noise = None if seed is None else pc.NoiseSpec(std=NOISE_STD, seed=seed)
        res = pc.simulate(plant, ctrl, r, noise=noise, on_divergence="flag")
        rad = res.closed_loop_radius
        if res.diverged or not np.all(np.isfinite(res.e)) or np.abs(res.y).max() > 1e3:
            div += 1
            iae.append(np.inf)
            mu.append(np.inf)
            continue
        iae.append(float(np.abs(res.e).sum()))
        mu.append(float(np.abs(res.u).max()))
    return Draws(np.array(iae), np.array(mu), div, rad)


@dataclass
class LimitRow:
    plant: str
    design: str
    iae_sf: float
    ratio: np.ndarray
    excess: np.ndarray  # (IAE_of - IAE_sf) / (N p sigma): the added error in noise stds per sample
    max_u_ratio: np.ndarray
    diverged: int


@dataclass
class MismatchRow:
    plant: str
    mismatch: str
    radius_sf: float | None
    radius_of: float | None
    iae_sf: float
    fixed: Draws
    fixed_offset: float  # the default's (the filtered sum's) steady |e| of a held step, max over outputs
    oracle: Draws
    apc: Draws
    wide: Draws
    by_estimate: Draws
    by_estimate_offset: float  # the steady |e| of a held reference step (the loop's DC gain), max over outputs
    disturbed: Draws
    disturbed_offset: float
    notes: list[str] = field(default_factory=list)


#: the error sum of the integral form: the measured y, the filter's output C x_hat, or C x_hat plus the
#: low-passed residual (the default without disturbance states; docs/estimation.md section 5, (O3)-(O4))
INTEGRATE = {"measurement": "sum y", "estimate": "sum C x_hat", "filtered": "filtered sum"}
#: the label of the filter with one input-disturbance state per input (the default sum there: C x_hat)
DISTURBED = "input disturbance states, sum C x_hat"


def limit_rows(name: str, s: pc.DiscreteSystem, r: np.ndarray, seeds: Sequence[int]) -> list[LimitRow]:
    est = kalman(s)
    g_min = pc.minimal_gamma(s, **DESIGN)
    rows = []
    for label, gamma in (
        ("LQ", None),
        (f"H-inf (gamma = {GAMMA_FACTOR} x {g_min:.3g})", GAMMA_FACTOR * g_min),
    ):
        law = pc.design_preview(s, **DESIGN, gamma=gamma)
        sf = run(s, law, r, None)
        i0 = float(sf.iae[0])
        variants = [(pc.estimator.with_estimator(law, est, integrate=k), how) for k, how in INTEGRATE.items()]
        if gamma is None:
            variants.append((pc.estimator.with_estimator(law, kalman_disturbed(s)), DISTURBED))
        for ctrl, how in variants:
            of = run(s, ctrl, r, seeds)
            rows.append(
                LimitRow(
                    name,
                    f"{label}, {how}",
                    i0,
                    of.iae / i0,
                    (of.iae - i0) / (r.shape[0] * s.p * NOISE_STD),
                    of.max_u / sf.max_u[0],
                    of.diverged,
                )
            )
    return rows


def steady_offset(plant: pc.DiscreteSystem, ctrl: Any) -> float:
    """The steady error of the reference held at the square wave's high level: the DC gain of the whole loop
    (plant, filter and law; ``ctrl.closed_loop(plant)``) from r to e, largest entry in absolute value."""
    dc = np.real(np.atleast_2d(ct.dcgain(ctrl.closed_loop(plant).system)))
    high = np.linspace(1.0, 0.5, plant.p)
    return float(np.abs(dc[-plant.p:] @ high).max())


def mismatch_rows(
    name: str, s: pc.DiscreteSystem, r: np.ndarray, seeds: Sequence[int], mismatches: Sequence[str]
) -> list[MismatchRow]:
    est = kalman(s)
    sf = pc.design_preview(s, **DESIGN)
    of = pc.design_preview(s, **DESIGN, estimator=est)
    apc = pc.design_apc(s, **DESIGN, Gamma="rule", estimator=est)
    wide = pc.design_preview(s, **DESIGN, estimator=kalman(s, W_WIDE))
    by_estimate = pc.estimator.with_estimator(of.controller, est, integrate="estimate")
    disturbed = pc.estimator.with_estimator(of.controller, kalman_disturbed(s))
    rows = []
    for label in mismatches:
        plant = MISMATCHES[label](s)
        sf_run = run(plant, sf, r, None)
        oracle = pc.design_preview(plant, **DESIGN, estimator=kalman(plant))
        fixed = run(plant, of, r, seeds)
        rows.append(
            MismatchRow(
                name,
                label,
                sf_run.radius,
                fixed.radius,
                float(sf_run.iae[0]),
                fixed,
                steady_offset(plant, of) if _stable(fixed.radius) else float("nan"),
                run(plant, oracle, r, seeds),
                run(plant, apc, r, seeds),
                run(plant, wide, r, seeds),
                run(plant, by_estimate, r, seeds),
                steady_offset(plant, by_estimate),
                run(plant, disturbed, r, seeds),
                steady_offset(plant, disturbed),
            )
        )
    return rows


# -- the report ---------------------------------------------------------------------------------
def spread(values: np.ndarray, digits: int = 3) -> str:
    """``median [min, max]`` of the finite values, and how many diverged."""
    fin = values[np.isfinite(values)]
    if fin.size == 0:
        return "all diverged"
    text = f"{np.median(fin):.{digits}f} [{fin.min():.{digits}f}, {fin.max():.{digits}f}]"
    if fin.size < values.size:
        text += f", {values.size - fin.size} div."
    return text


def _short(design: str) -> str:
    """``"LQ, sum y"`` or ``"H-inf, sum C x_hat"``: the design label without gamma."""
    head, _, how = design.partition(", ")
    return f"{head.split(' ')[0]}, {how}" if how else head.split(" ")[0]


def _stable(radius: float | None) -> bool:
    return radius is not None and radius < 1.0


def _offset(value: float, radius: float | None, spec: str) -> str:
    """The steady error of a stable loop; an unstable loop has none (its DC gain is not a steady state)."""
    return format(value, spec) if _stable(radius) else "none (unstable)"


def _unstable(x: float | None) -> str:
    return f" (loop radius {x:.4f})" if x is not None and x >= 1.0 else ""


def _radius(x: float | None) -> str:
    return "n/a" if x is None else f"{x:.4f}"


def limit_table(rows: Sequence[LimitRow]) -> str:
    out = [
        "| plant | design | IAE, state feedback (true state, no noise) | IAE ratio, output feedback / state "
        "feedback | draws within 1.3x | added error per sample (noise stds) | max abs(u) ratio |",
        "|---|---|---:|---|---:|---|---|",
    ]
    for w in rows:
        within = int(np.sum(w.ratio <= CRITERION))
        out.append(
            f"| {w.plant} | {w.design} | {w.iae_sf:.3f} | {spread(w.ratio)} | {within}/{w.ratio.size} | "
            f"{spread(w.excess, 2)} | {spread(w.max_u_ratio, 2)} |"
        )
    return "\n".join(out)


def mismatch_table(rows: Sequence[MismatchRow]) -> str:
    out = [
        "| plant | mismatch | loop radius, state feedback | loop radius, output feedback | fixed OF / oracle OF "
        "| its final abs(e) | fixed OF / state feedback | APC through the filter / fixed OF | fixed OF, W x100 / oracle OF "
        "| fixed OF summing C x_hat / oracle OF | its final abs(e), max over outputs "
        "| fixed OF with input disturbance states / oracle OF | its final abs(e) |",
        "|---|---|---:|---:|---|---|---|---|---|---|---|---|---|",
    ]
    for w in rows:
        ratio_oracle = w.fixed.iae / w.oracle.iae
        out.append(
            f"| {w.plant} | {w.mismatch} | {_radius(w.radius_sf)} | {_radius(w.radius_of)} | "
            f"{spread(ratio_oracle)} | {_offset(w.fixed_offset, w.radius_of, '.1g')} | "
            f"{spread(w.fixed.iae / w.iae_sf)} | {spread(w.apc.iae / w.fixed.iae)} | "
            f"{spread(w.wide.iae / w.oracle.iae)}{_unstable(w.wide.radius)} | "
            f"{spread(w.by_estimate.iae / w.oracle.iae)}{_unstable(w.by_estimate.radius)} | "
            f"{_offset(w.by_estimate_offset, w.by_estimate.radius, '.2g')} | "
            f"{spread(w.disturbed.iae / w.oracle.iae)}{_unstable(w.disturbed.radius)} "
            f"| {_offset(w.disturbed_offset, w.disturbed.radius, '.1g')} |"
        )
    return "\n".join(out)


def findings(limit: Sequence[LimitRow], mism: Sequence[MismatchRow]) -> list[str]:
    lines = []
    holds = [w for w in limit if np.all(w.ratio <= CRITERION)]
    fails = [w for w in limit if not np.all(w.ratio <= CRITERION)]
    if holds:
        lines.append(
            "- The 1.3x criterion holds in every draw for: "
            + "; ".join(f"{w.plant}, {_short(w.design)} (worst {np.max(w.ratio):.3f})" for w in holds)
            + "."
        )
    for w in fails:
        within = int(np.sum(w.ratio <= CRITERION))
        lines.append(
            f"- It does not hold for {w.plant}, {_short(w.design)}: median {np.median(w.ratio):.3f}, "
            f"{within}/{w.ratio.size} draws within 1.3x; the noise-free IAE there is {w.iae_sf:.3f} "
            f"and the filtered loop adds {np.median(w.excess):.2f} noise stds of error per sample and "
            "output (median)."
        )
    for name in dict.fromkeys(w.plant for w in limit):
        pairs = [(a, b) for a in limit for b in limit if a.plant == b.plant == name
                 and a.design.endswith(", " + INTEGRATE["measurement"])
                 and b.design == a.design.split(", ")[0] + ", " + INTEGRATE["estimate"]]
        if pairs:
            lines.append(
                f"- {name}: summing C x_hat instead of y takes the median ratio from "
                + "; ".join(f"{np.median(a.ratio):.3f} to {np.median(b.ratio):.3f} ({_short(a.design).split(',')[0]})"
                            for a, b in pairs)
                + "."
            )
    same = sorted(
        {
            w.plant
            for w in limit
            if w.design.startswith("H-inf")
            and any(
                v.plant == w.plant and v.design.startswith("LQ") and abs(v.iae_sf / w.iae_sf - 1) < 1e-4
                for v in limit
            )
        }
    )
    for name in same:
        lines.append(
            f"- {name}: the H-infinity design at {GAMMA_FACTOR} times the smallest gamma tracks as the LQ "
            "design does (noise-free IAE equal to 1e-4): its rows coincide."
        )
    if mism:
        fo = [float(np.median(w.fixed.iae / w.oracle.iae)) for w in mism]
        wide = [w for w in mism if w.wide.radius is not None and w.wide.radius < 1.0]
        wo = [float(np.median(w.wide.iae / w.oracle.iae)) for w in wide] or [np.nan]
        fs = [float(np.median(w.fixed.iae / w.iae_sf)) for w in mism]
        lines.append(
            f"- Under the mismatches the fixed output-feedback loop is {min(fo):.2f}-{max(fo):.2f} "
            f"times its oracle and {min(fs):.2f}-{max(fs):.2f} times the nominal state-feedback design "
            f"fed the true state (medians): the filter (W = {W_INPUT:g}) trusts the nominal model. "
            + (f"With W = {W_WIDE:g} the fixed design is {min(wo):.2f}-{max(wo):.2f} times the oracle "
               "where it stays stable." if wide else "")
        )
        for w in mism:
            if w.wide.radius is not None and w.wide.radius >= 1.0:
                lines.append(
                    f"- {w.plant}, {w.mismatch}: with W = {W_WIDE:g} the nominal output-feedback loop is "
                    f"unstable (radius {_radius(w.wide.radius)}; {w.wide.diverged}/{w.wide.iae.size} draws "
                    "flagged as diverged within the run): a faster filter is not a more robust loop here."
                )
    if mism:
        offs = [w.by_estimate_offset for w in mism if _stable(w.by_estimate.radius)] or [np.nan]
        lines.append(
            "- Summing C x_hat without disturbance states is not offset-free under a mismatch: with the "
            f"reference held, the steady |e| of the nominal filter's loop is {min(offs):.2g}-{max(offs):.2g} "
            "(the loop's DC gain); summing y or the filtered sum (the default) leaves none "
            f"(the default's steady |e| at most {max([w.fixed_offset for w in mism if np.isfinite(w.fixed_offset)] or [np.nan]):.1g}). "
            "That is why it is not the default (docs/estimation.md section 5a): `integrate=\"auto\"` sums "
            "C x_hat only when the filter carries one disturbance state per output."
        )
        stable = [w for w in mism if _stable(w.disturbed.radius)]
        unstable_d = [w for w in mism if not _stable(w.disturbed.radius)]
        doffs = [w.disturbed_offset for w in stable] or [np.nan]
        dr = [float(np.median(w.disturbed.iae / w.oracle.iae)) for w in stable] or [np.nan]
        lines.append(
            f"- With one input-disturbance state per input (random-walk variance {DIST_W:g}) the same sum of "
            f"C x_hat is offset-free on every mismatch whose loop is stable (steady |e| at most "
            f"{max(doffs):.1g}, {len(stable)} of {len(mism)}), but the disturbance estimate takes up the model "
            f"error only at the pace its variance allows: {min(dr):.2f}-{max(dr):.2f} times the oracle "
            "(medians). The variance trades the noise on the nominal plant (the first table) against that "
            "pace; the filtered sum needs no such choice."
            + ("" if not unstable_d else " The extra states cost robustness too: the loop is unstable on "
               + "; ".join(f"{w.plant}, {w.mismatch} (radius {_radius(w.disturbed.radius)})" for w in unstable_d)
               + ", where the filter without them is stable.")
        )
    unstable = [w for w in mism if w.radius_of is not None and w.radius_of >= 1.0]
    for w in unstable:
        lines.append(
            f"- {w.plant}, {w.mismatch}: the output-feedback loop is unstable (radius "
            f"{w.radius_of:.4f}) where state feedback is not ({_radius(w.radius_sf)}): the filter's "
            "nominal model breaks the separation; the direct adaptive law cannot help (its feedback "
            "gains are fixed)."
        )
    stable = [w for w in mism if w.radius_of is not None and w.radius_of < 1.0]
    if stable:
        worst = max(
            float(np.nanmax(np.where(np.isfinite(w.apc.iae / w.fixed.iae), w.apc.iae / w.fixed.iae, np.nan)))
            for w in stable
        )
        best = min(float(np.nanmin(w.apc.iae / w.fixed.iae)) for w in stable)
        lines.append(
            f"- Where the fixed output-feedback loop is stable, APC through the filter ends "
            f"between {best:.3f} and {worst:.3f} times the fixed output-feedback IAE over all draws: "
            "its safe defaults change little, for better or worse."
        )
    return lines


def document(
    limit: Sequence[LimitRow], mism: Sequence[MismatchRow], seeds: Sequence[int], steps: int, seconds: float
) -> str:
    return "\n".join(
        [
            "# Output-feedback preview control under measurement noise: a study",
            "",
            "Written by `examples/output_feedback_study.py` (the whole page; run it again to refresh it,",
            f"about {seconds / 60:.0f} minutes here). The question of issue 21, item 6: how much does a preview",
            "controller lose when it reads noisy measured outputs through a Kalman filter instead of the",
            "true state, and what happens under a model mismatch.",
            "",
            "## Set-up",
            "",
            "- Plants (none of them used by a test or to choose a default): a lightly damped chain of four",
            "  unit masses (springs 1.5, dampers 0.03, damping ratio at most 1 %, force on mass 1, position",
            "  of mass 4, dt = 0.1 s); a levitated mass with an open-loop pole at +3 rad/s and an actuator",
            "  lag of 0.05 s (position measured, dt = 0.02 s); the non-minimum-phase",
            "  `(1 - 0.5 s) / ((s + 1)(0.5 s + 1)(0.2 s + 1))` (dt = 0.05 s); the 2x2 quadruple tank of",
            "  Johansson (2000), minimum-phase setting, one state per lag (dt = 3 s).",
            f"- Designs: Q = {DESIGN['Q']:g}, R = {DESIGN['R']:g}, h = {DESIGN['horizon']}, integral form; LQ, and"
            f" H-infinity at {GAMMA_FACTOR} times",
            "  the smallest feasible gamma (`pc.minimal_gamma`). The filter:",
            f"  `pc.design_kalman(plant, W={W_INPUT:g} I, V={V_OUTPUT:g} I, G=B)` (process noise on the input;",
            "  V the true noise variance: the settings of [estimation.md](estimation.md) section 4), current",
            "  form; the output-feedback controller is `design_preview(..., estimator=est)`, whose error sum",
            "  adds up the filter's output plus the low-passed residual (*filtered sum*, `integrate=\"auto\"`",
            "  without disturbance states), and the same with `integrate=\"measurement\"` (*sum y*) and",
            "  `integrate=\"estimate\"` (*sum C x_hat*: the error sum reads the filter's output); for LQ",
            "  also the filter on the model with one input-disturbance state per input (`with_disturbance_states`,",
            f"  random-walk variance {DIST_W:g}, a setting of this study), where the default sums C x_hat.",
            f"- Reference: the square wave 0/1 of period 200 samples, {steps} samples (the 2x2 plant: 1 and",
            f"  0.5 on its two channels). Noise: white, std {NOISE_STD} (1 % of the reference step) on every",
            f"  measured output, {len(seeds)} seeded draws (seeds {seeds[0]}-{seeds[-1]}); the state-feedback",
            "  limit has neither noise nor estimator. IAE = sum over the run of |y - r| with the **true** output.",
            "- Cells are `median [min, max]` over the draws. *Added error per sample* =",
            "  (IAE of output feedback - IAE of the limit) / (N p sigma): how many noise standard deviations",
            "  the filtered loop adds to |e| per sample and output. It is the second metric for plants whose",
            "  noise-free IAE is small, where the ratio is large although the loop is good.",
            "",
            "## Output feedback against the state-feedback limit (nominal plants)",
            "",
            limit_table(limit),
            "",
            "## Mismatches (LQ)",
            "",
            "The fixed designs are those of the nominal model, with the default error sum (the filtered sum;",
            "*its final abs(e)*: the steady error with the reference held, the loop's DC gain). *Oracle OF* =",
            "the output-feedback design of",
            "the true plant with the same filter settings (what a user who knew the plant would run);",
            "*state feedback* = the nominal state-feedback design fed the true state of the mismatched",
            'plant, without noise; *APC through the filter* = `design_apc(nominal, ..., Gamma="rule",',
            "estimator=est)` with its safe defaults (docs/adaptive.md section 3b); *fixed OF, W x100* = the",
            f"nominal output-feedback design with a filter of process noise {W_WIDE:g} (a filter that trusts",
            "the model less), against the same oracle; *summing C x_hat* = the nominal design with",
            '`integrate="estimate"`, and its steady error with the reference held at the high level (the',
            "loop's DC gain from r to e); *with input disturbance states* = the nominal design through the",
            "filter with disturbance states (the default sum there: C x_hat), and its steady error. Loop",
            "radii are the true loops' (plant, filter, law:",
            "`res.closed_loop_radius`); a radius of 1 or more is an unstable loop, whose run grows",
            "(`div.`, or `all diverged`, where `simulate` flagged it within the run).",
            "",
            mismatch_table(mism),
            "",
            "## Findings (computed from the tables)",
            "",
            *findings(limit, mism),
            "",
            "## What it shows, and the caveats",
            "",
            "- The ratio to the noise-free state-feedback limit mixes two losses: the estimator's lag on",
            "  the transitions, and the noise that reaches the input through the filter. The second is a",
            "  floor set by the noise and the filter, so a loop that tracks the square wave almost",
            "  perfectly without noise (a small IAE) gets a large ratio however good its filter; read the",
            "  added error per sample there.",
            "- Summing y puts the measurement noise into the integrator, and the integral gain passes it",
            "  to the input; summing the filter's output C x(k|k) passes only what the filter lets through.",
            "  The price is offset-freeness under a mismatch (the last columns of the mismatch table), unless",
            "  the filter carries one disturbance state per output, where the innovation, and with it the",
            "  difference between the two sums, vanishes at steady state.",
            "- The filtered sum (the default without disturbance states) is the measurement below the",
            "  law's slowest pole and the estimate above it: offset-free as summing y is, with most of the",
            "  noise benefit of summing C x_hat. Under a mismatch it removes the error at the law's pace,",
            "  not at once: against its own oracle it is better than summing y on some plants and up to",
            "  about twice as far from it on others (docs/estimation.md section 5a compares the two).",
            "- The filter settings are one rule for all plants (process noise 1e-4 on the input). A user",
            "  would tune W per plant: a larger W follows transitions faster and passes more noise.",
            "- Under a mismatch the Kalman filter's model is wrong: the loop of plant, filter and law is",
            "  no longer the separation of the nominal design, and its radius is not the state-feedback",
            "  loop's. Integral action keeps the steady state offset-free where the loop is stable, but",
            "  the transitions follow the filter's model: a filter with small process noise trusts it. A",
            "  larger W is not a cure: it follows the plant faster, and it makes some mismatched loops",
            "  unstable (the last column). The filter is part of the loop's robustness; under a suspected",
            "  mismatch, check the true loop's radius (`closed_loop_radius`) on the plants you fear.",
            "- Self-tuning from the outputs is not built yet (issue 21, item 4). The state-reading",
            "  self-tuning controller is not run on the filter's estimate: that estimate obeys the filter's",
            "  nominal model driven by the innovations, so a least-squares fit of `[A B]` on it would",
            "  learn the filter, not the plant.",
            "- One reference, one filter setting per plant, 20 draws: the spreads are over the noise only.",
            "",
            "![Output feedback against the state-feedback limit](figures/output-feedback-study.png)",
            "",
        ]
    )


def figure(limit: Sequence[LimitRow], path: Path) -> None:
    fig, axes = plt.subplots(1, 2, figsize=(13, 4.8))
    labels = [f"{w.plant}\n{_short(w.design)}" for w in limit]
    for ax, attr, title in (
        (axes[0], "ratio", "IAE ratio, output feedback / state-feedback limit"),
        (axes[1], "excess", "added |e| per sample and output (noise stds)"),
    ):
        data = [np.asarray(getattr(w, attr))[np.isfinite(getattr(w, attr))] for w in limit]
        ax.boxplot(data, showfliers=True)
        ax.set_xticks(range(1, len(labels) + 1), labels, fontsize=7, rotation=30, ha="right")
        ax.set_title(title, fontsize=9)
        ax.grid(axis="y", alpha=0.3)
    axes[0].axhline(CRITERION, color="tab:red", ls="--", lw=1, label="1.3x (issue 21)")
    axes[0].axhline(1.0, color="k", lw=0.5)
    axes[0].legend(fontsize=8)
    fig.suptitle(f"{len(limit[0].ratio)} noise draws, std {NOISE_STD} on the measured outputs", fontsize=9)
    fig.tight_layout()
    savefig(fig, path, dpi=100)
    plt.close(fig)


def plant_rows(
    name: str, seeds: Sequence[int], steps: int, mismatches: Sequence[str]
) -> tuple[list[LimitRow], list[MismatchRow]]:
    """Every row of one plant (one worker's share)."""
    s = PLANTS[name]()
    r = square(s.p, steps)
    return limit_rows(name, s, r, seeds), mismatch_rows(name, s, r, seeds, mismatches)


class _Serial:
    """``map`` in this process (``--jobs 1``), with the pool's context-manager protocol."""

    def __enter__(self) -> _Serial:
        return self

    def __exit__(self, *exc: object) -> None:
        return None

    def map(self, fn: Callable[..., Any], *iterables: Any) -> Any:
        return map(fn, *iterables)


def main(argv: Sequence[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--quick", action="store_true", help="one plant, 2 draws, 400 samples; writes nothing")
    ap.add_argument("--docs", type=Path, default=ROOT / "docs", help="where to write the page and figure")
    ap.add_argument("--jobs", type=int, default=4, help="worker processes, one plant each (default 4)")
    args = ap.parse_args(argv)
    t0 = time.perf_counter()
    if args.quick:
        plants, seeds, steps, mismatches = ["non-minimum phase"], SEEDS[:2], 400, ["input gain x1.4"]
    else:
        plants, seeds, steps, mismatches = list(PLANTS), SEEDS, STEPS, list(MISMATCHES)
    limit: list[LimitRow] = []
    mism: list[MismatchRow] = []
    jobs = max(1, min(args.jobs, len(plants)))
    with ProcessPoolExecutor(max_workers=jobs) if jobs > 1 else _Serial() as pool:
        n = len(plants)
        results = pool.map(plant_rows, plants, [seeds] * n, [steps] * n, [mismatches] * n)
        for name, (lim, mis) in zip(plants, results, strict=True):
            limit += lim
            mism += mis
            print(f"{name}: done at {time.perf_counter() - t0:.0f} s", flush=True)
    print(limit_table(limit))
    print()
    print(mismatch_table(mism))
    print()
    print("\n".join(findings(limit, mism)))
    if not args.quick:
        text = document(limit, mism, seeds, steps, time.perf_counter() - t0)
        write_text(args.docs / "output-feedback-study.md", text)
        figure(limit, args.docs / "figures" / "output-feedback-study.png")
        print(f"wrote {args.docs / 'output-feedback-study.md'}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
