"""Self-tuning preview control from the measured outputs: the issue's measurement (issue 21, item 4).

``pc.design_self_tuning(system, ..., estimator=est)`` reads the noisy measured output only,
identifies the plant's transfer function from ``u`` and ``y`` (a gain model, an output-error model,
an instrumental-variable ARX model: the first that describes the data; docs/adaptive.md section 6)
and redesigns the preview gains and the Kalman filter on it. Each
case runs three controllers on the same true plant and the same noise draw:

* **fixed**: ``design_preview(nominal, ..., estimator=design_kalman(nominal, ...))`` with the
  measured ``y`` in its error sum (``integrate="measurement"``, as the self-tuning runtime sums it);
* **oracle**: the same output-feedback design of the true plant (same filter settings);
* **self-tuning**: ``design_self_tuning(nominal, ..., estimator=...)`` with its defaults.

The filter everywhere: ``W = 1e-2`` on the input (``G = B``), ``V = 1e-4`` (the noise's true
variance). Noise: white, std 0.01 (1 % of the reference step) on the measured output only,
20 seeded draws per nominal case (docs/output-self-tuning-study.md: ``--mismatch-draws 5``).
The reference: the square wave 0/1 of period 200, 4000 samples.
IAE = sum |y - r| with the true output, over the whole run and over its last quarter.

The issue's criteria: on a nominal plant, the self-tuning IAE never more than 2 % above the fixed
controller's in any draw, max |u| at most 1.2 x the fixed one's; on a mismatch, the last
quarter's IAE within 10 % of the oracle's.

The plants (none of them used to choose a default): the issue's transfer function ``1 / (z^2 +
0.8 z)`` at 0.1 s (its gain lands in ``C``), the paper's servo measuring the load angle, a
the servo with a known load input (zero here: it sends the servo through the multi-channel
models of docs/adaptive.md section 6b), a lightly damped 3-mass chain, an unstable pendulum, a
non-minimum-phase plant, and three 2x2
plants: the quadruple tank (Johansson 2000, minimum-phase setting, both lower levels measured),
two coupled masses, lightly damped, a force on each and both positions measured, and two coupled
inverted pendula (unstable), a torque on each and both angles measured;
mismatches of 30-60 % in ``A``, ``B`` and ``C``. With two outputs the reference is a square wave
on each, the second a quarter period later, and the IAE sums both outputs.

Writes ``docs/output-self-tuning-study.md``. Run from the repository root (a few minutes)::

    python examples/output_self_tuning_study.py   # --draws N, --mismatch-draws M, --jobs J, --docs DIR
    python examples/output_self_tuning_study.py --quick    # smoke run: two cases, 1 draw, writes nothing
"""

from __future__ import annotations

import argparse
import time
from collections.abc import Callable
from concurrent.futures import ProcessPoolExecutor
from dataclasses import dataclass, replace
from pathlib import Path
from typing import Any

import control as ct
import numpy as np

import previewctl as pc
from previewctl._atomic import write_text

ROOT = Path(__file__).resolve().parents[1]
NOISE_STD = 0.01
W_INPUT, V_OUTPUT = 1e-2, NOISE_STD**2
NOMINAL_BOUND, INPUT_BOUND, ORACLE_BOUND = 1.02, 1.2, 1.10
#: what the self-tuning runtime's error sum adds up by default (``OutputSelfTuningController.integrate``)
SUMS = pc.adaptive.output_tuning.OutputSelfTuningController.integrate
#: how the runtime's log names the model of a redesign (docs/adaptive.md, section 6)
MODELS = (("gain model", "channel-gain model"), ("output-error model",), ("ARX model",),
          ("closed-loop output-error model",))


def tf_plant(num: list[float], den: list[float]) -> pc.DiscreteSystem:
    return pc.DiscreteSystem.from_control(ct.tf(num, den, 0.1))


def chain(k: float = 1.0, gain: float = 1.0, sensor: float = 1.0) -> pc.DiscreteSystem:
    """Three masses, springs ``k``, dampers 0.02, force on mass 1, position of mass 3."""
    K = k * np.array([[2.0, -1, 0], [-1, 2, -1], [0, -1, 1]])
    A = np.block([[np.zeros((3, 3)), np.eye(3)], [-K, -0.02 * K / k]])
    B = gain * np.array([[0, 0, 0, 1.0, 0, 0]]).T
    C = sensor * np.array([[0, 0, 1.0, 0, 0, 0]])
    return pc.DiscreteSystem.from_continuous(A, B, C, dt=0.1)


def pendulum(a: float = 2.0, gain: float = 1.0, sensor: float = 1.0) -> pc.DiscreteSystem:
    """An inverted pendulum (poles +-sqrt(a) rad/s) at 0.05 s, the angle measured."""
    return pc.DiscreteSystem.from_continuous([[0, 1.0], [a, 0]], [[0], [gain]], [[sensor, 0]], dt=0.05)


def nmp(K: float = 1.0, pole: float = 1.0) -> pc.DiscreteSystem:
    """``K (1 - s) / ((s + pole)(s + 2))`` at 0.1 s."""
    return pc.DiscreteSystem.from_control(ct.tf([-K, K], np.polymul([1.0, pole], [1.0, 2.0])), dt=0.1)


def tank(k1: float = 3.33, gamma1: float = 0.7, sensor1: float = 1.0, T1: float = 62.0,
         T3: float = 23.0) -> pc.DiscreteSystem:
    """The quadruple tank (Johansson 2000, minimum-phase point) at 5 s: pumps 1, 2; levels 1, 2 measured."""
    A1, A2, A3, A4 = 28.0, 32.0, 28.0, 32.0
    T2, T4, k2, gamma2, kc = 90.0, 30.0, 3.35, 0.6, 0.5
    A = np.array([[-1 / T1, 0, A3 / (A1 * T3), 0], [0, -1 / T2, 0, A4 / (A2 * T4)],
                  [0, 0, -1 / T3, 0], [0, 0, 0, -1 / T4]])
    B = np.array([[gamma1 * k1 / A1, 0], [0, gamma2 * k2 / A2], [0, (1 - gamma2) * k2 / A3],
                  [(1 - gamma1) * k1 / A4, 0]])
    C = np.array([[kc * sensor1, 0, 0, 0], [0, kc, 0, 0]])
    return pc.DiscreteSystem.from_continuous(A, B, C, dt=5.0)


def masses(k: float = 1.0, gain1: float = 1.0, sensor2: float = 1.0) -> pc.DiscreteSystem:
    """Two unit masses on springs 1 to the ground and ``k`` between them, dampers 0.02, at 0.1 s."""
    K = np.array([[1.0 + k, -k], [-k, 1.0 + k]])
    A = np.block([[np.zeros((2, 2)), np.eye(2)], [-K, -0.02 * np.eye(2)]])
    B = np.vstack([np.zeros((2, 2)), np.diag([gain1, 1.0])])
    C = np.hstack([np.diag([1.0, sensor2]), np.zeros((2, 2))])
    return pc.DiscreteSystem.from_continuous(A, B, C, dt=0.1)


def pendula(a: float = 2.0, sensor1: float = 1.0, gain2: float = 1.0) -> pc.DiscreteSystem:
    """Two inverted pendula (``a`` on each, coupled by 0.5), a torque on each, both angles measured."""
    A = np.array([[0, 1.0, 0, 0], [a, 0, 0.5, 0], [0, 0, 0, 1.0], [0.5, 0, a, 0]])
    B = np.array([[0, 0], [1.0, 0], [0, 0], [0, gain2]])
    C = np.array([[sensor1, 0, 0, 0], [0, 0, 1.0, 0]])
    return pc.DiscreteSystem.from_continuous(A, B, C, dt=0.05)


def servo_load(stiffness: float | None = None) -> pc.DiscreteSystem:
    """The servo with a known load input (``E = B / 2``, zero in the study): the multi-channel models (6b)."""
    s = pc.models.servomechanism() if stiffness is None else pc.models.servomechanism(stiffness=stiffness)
    return s.with_matrices(E=0.5 * s.B)


def servo_sensor(gain: float) -> pc.DiscreteSystem:
    s = pc.models.servomechanism()
    return s.with_matrices(C=gain * s.C)


@dataclass(frozen=True)
class Case:
    plant: str
    variant: str
    nominal: Callable[[], pc.DiscreteSystem]
    true: Callable[[], pc.DiscreteSystem]
    design: dict[str, Any]

    @property
    def is_nominal(self) -> bool:
        return self.variant == "nominal"


@dataclass(frozen=True)
class Label:
    """What a result says of its case (a worker returns it: a Case's lambdas do not pickle)."""

    plant: str
    variant: str
    is_nominal: bool


TF = {"Q": 10.0, "R": 1.0, "horizon": 10}
SERVO = {"Q": 20.0, "R": 1.0, "horizon": 7}
CHAIN = {"Q": 10.0, "R": 1.0, "horizon": 20}
PEND = {"Q": 10.0, "R": 1.0, "horizon": 20}
NMP = {"Q": 10.0, "R": 1.0, "horizon": 20}
TANK = {"Q": 10.0, "R": 1.0, "horizon": 20}
MASSES = {"Q": 10.0, "R": 1.0, "horizon": 20}


def cases() -> list[Case]:
    tf0 = lambda: tf_plant([1.0], [1.0, 0.8, 0.0])  # noqa: E731
    servo = pc.models.servomechanism
    out = [
        Case("1/(z^2+0.8z)", "nominal", tf0, tf0, TF),
        Case("1/(z^2+0.8z)", "gain x0.7 (in C)", tf0, lambda: tf_plant([0.7], [1.0, 0.8, 0.0]), TF),
        Case("1/(z^2+0.8z)", "gain x1.5 (in C)", tf0, lambda: tf_plant([1.5], [1.0, 0.8, 0.0]), TF),
        Case("1/(z^2+0.8z)", "pole -0.8 -> -0.4 (A)", tf0, lambda: tf_plant([1.0], [1.0, 0.4, 0.0]), TF),
        Case("servo", "nominal", servo, servo, SERVO),
        Case("servo", "sensor gain x0.6 (C)", servo, lambda: servo_sensor(0.6), SERVO),
        Case("servo", "sensor gain x1.4 (C)", servo, lambda: servo_sensor(1.4), SERVO),
        Case("servo", "input gain x0.6 (B)", servo, lambda: servo(input_gain=-0.6), SERVO),
        Case("servo", "stiffness x0.6 (A)", servo, lambda: servo(stiffness=0.75), SERVO),
        Case("servo with load input", "nominal", servo_load, servo_load, SERVO),
        Case("servo with load input", "stiffness x0.6 (A)", servo_load, lambda: servo_load(0.75), SERVO),
        Case("servo with load input", "stiffness x0.52 (A)", servo_load, lambda: servo_load(0.65), SERVO),
        Case("3-mass chain", "nominal", chain, chain, CHAIN),
        Case("3-mass chain", "input gain x1.4 (B)", chain, lambda: chain(gain=1.4), CHAIN),
        Case("3-mass chain", "sensor gain x0.7 (C)", chain, lambda: chain(sensor=0.7), CHAIN),
        Case("3-mass chain", "springs x0.7 (A)", chain, lambda: chain(k=0.7), CHAIN),
        Case("unstable pendulum", "nominal", pendulum, pendulum, PEND),
        Case("unstable pendulum", "input gain x1.5 (B)", pendulum, lambda: pendulum(gain=1.5), PEND),
        Case("unstable pendulum", "sensor gain x0.6 (C)", pendulum, lambda: pendulum(sensor=0.6), PEND),
        Case("unstable pendulum", "a = 2 -> 3 (A)", pendulum, lambda: pendulum(a=3.0), PEND),
        Case("non-minimum phase", "nominal", nmp, nmp, NMP),
        Case("non-minimum phase", "gain x1.5", nmp, lambda: nmp(K=1.5), NMP),
        Case("non-minimum phase", "gain x0.6", nmp, lambda: nmp(K=0.6), NMP),
        Case("non-minimum phase", "pole 1 -> 0.6 (A)", nmp, lambda: nmp(pole=0.6), NMP),
        Case("quadruple tank 2x2", "nominal", tank, tank, TANK),
        Case("quadruple tank 2x2", "sensor 1 x0.6 (C)", tank, lambda: tank(sensor1=0.6), TANK),
        Case("quadruple tank 2x2", "pump 1 x0.6 (B)", tank, lambda: tank(k1=0.6 * 3.33), TANK),
        Case("quadruple tank 2x2", "valve gamma1 0.7 -> 0.5 (B)", tank, lambda: tank(gamma1=0.5), TANK),
        Case("quadruple tank 2x2", "T1 x1.5, T3 x0.6 (A)", tank, lambda: tank(T1=93.0, T3=13.8), TANK),
        Case("coupled masses 2x2", "nominal", masses, masses, MASSES),
        Case("coupled masses 2x2", "sensor 2 x1.4 (C)", masses, lambda: masses(sensor2=1.4), MASSES),
        Case("coupled masses 2x2", "force 1 x0.6 (B)", masses, lambda: masses(gain1=0.6), MASSES),
        Case("coupled masses 2x2", "coupling spring x0.6 (A)", masses, lambda: masses(k=0.6), MASSES),
        Case("coupled pendula 2x2", "nominal", pendula, pendula, PEND),
        Case("coupled pendula 2x2", "sensor 1 x0.6 (C)", pendula, lambda: pendula(sensor1=0.6), PEND),
        Case("coupled pendula 2x2", "actuator 2 x1.5 (B)", pendula, lambda: pendula(gain2=1.5), PEND),
        Case("coupled pendula 2x2", "a = 2 -> 3 (A)", pendula, lambda: pendula(a=3.0), PEND),
    ]
    return out


def square(steps: int, period: int = 200) -> np.ndarray:
    base = np.r_[np.zeros(period // 2), np.ones(period // 2)]
    return np.resize(base, steps)


def reference(steps: int, p: int, period: int = 200) -> np.ndarray:
    """``(steps, p)``: the square wave on output 1, the same a quarter period later on the others."""
    r = np.empty((steps, p))
    for i in range(p):
        r[:, i] = np.roll(square(steps + period, period), (period // 4) * i)[:steps]
    return r


def filt(system: pc.DiscreteSystem) -> Any:
    return pc.design_kalman(system, W=W_INPUT, V=V_OUTPUT, G=system.B)


def run_case(case: Case, draws: int, steps: int, seed0: int = 1000, integrate: str = "") -> dict[str, Any]:
    """The three controllers on ``case``, ``draws`` noise draws (seeds ``seed0``, ``seed0 + 1``, ...).

    ``integrate``: the self-tuning runtime's error sum (``""``: its default).
    """
    nominal, true = case.nominal(), case.true()
    est = filt(nominal)
    st = pc.design_self_tuning(nominal, **case.design, estimator=est)
    if integrate:
        st = replace(st, integrate=integrate)
    # the fixed controller and the oracle sum what the self-tuning runtime sums (st.integrate), so that
    # only the model differs (docs/estimation.md 5a)
    fixed = st.fixed
    oracle = pc.estimator.with_estimator(pc.design_preview(true, **case.design), filt(true),
                                         integrate=st.integrate)
    r = reference(steps, nominal.p)
    q = steps - steps // 4

    def iae(res: Any, start: int = 0) -> float:
        if res.diverged:
            return np.inf
        return float(np.abs(res.y[start:] - r[start:]).sum())

    rows = []
    for seed in range(draws):
        noise = pc.NoiseSpec(std=NOISE_STD, seed=seed0 + seed)
        kw = {"noise": noise, "on_divergence": "flag"}
        rf = pc.simulate(true, fixed, r, start="positional", **kw)
        ro = pc.simulate(true, oracle, r, start="positional", **kw)
        rt = st.runtime()
        rs = pc.simulate(true, rt, r, **kw)
        codes = np.asarray(rs.redesign, dtype=int)
        first = np.flatnonzero(codes == 1)
        made = [detail for _, code, detail in rt.log if code == 1]
        rows.append({
            "st_fixed": iae(rs) / iae(rf) if np.isfinite(iae(rf)) else np.nan,
            "st_oracle_last": iae(rs, q) / iae(ro, q),
            "fixed_oracle_last": iae(rf, q) / iae(ro, q) if np.isfinite(iae(rf, q)) else np.inf,
            "umax_ratio": float(np.abs(rs.u).max() / np.abs(rf.u).max()) if not rf.diverged else np.nan,
            "redesigns": int(first.size),
            "first": int(first[0]) if first.size else -1,
            "by_model": [sum(m.startswith(names) for m in made) for names in MODELS],
        })
    return {"case": Label(case.plant, case.variant, case.is_nominal), "rows": rows}


def run_index(index: int, draws: int, steps: int, seed0: int = 1000, integrate: str = "") -> dict[str, Any]:
    """:func:`run_case` of ``cases()[index]`` (a worker is sent the index: a lambda does not pickle)."""
    return run_case(cases()[index], draws, steps, seed0, integrate)


def _nan(f: Callable[[np.ndarray], float], a: np.ndarray) -> float:
    """``f`` over the finite-or-inf entries (nan: a ratio over a diverged fixed run), nan if none."""
    a = a[~np.isnan(a)]
    return float(f(a)) if a.size else np.nan


def _fmt(v: float) -> str:
    return "inf" if v == np.inf else ("-" if not np.isfinite(v) else f"{v:.3f}")


def table(results: list[dict[str, Any]]) -> str:
    lines = [
        "| plant | variant | draws | self-tuning / fixed, whole run: worst (median) | "
        "max abs u / fixed's: worst | last quarter / oracle: worst (median) | "
        "fixed / oracle, last quarter (median) | redesigns per run: "
        "median (max) | first redesign (median sample) | redesigns on the gain (channel-gain) / "
        "output-error / ARX / closed-loop output-error model (all draws) |",
        "|---|---|---:|---:|---:|---:|---:|---:|---:|---|",
    ]
    for res in results:
        c, rows = res["case"], res["rows"]
        sf = np.array([x["st_fixed"] for x in rows])
        so = np.array([x["st_oracle_last"] for x in rows])
        fo = np.array([x["fixed_oracle_last"] for x in rows])
        um = np.array([x["umax_ratio"] for x in rows])
        nr = np.array([x["redesigns"] for x in rows])
        first = [x["first"] for x in rows if x["first"] >= 0]
        by = np.sum([x["by_model"] for x in rows], axis=0)
        lines.append(
            f"| {c.plant} | {c.variant} | {len(rows)} | "
            f"{_fmt(_nan(np.max, sf))} ({_fmt(_nan(np.median, sf))}) | "
            f"{_fmt(_nan(np.max, um))} | {_fmt(so.max())} ({_fmt(np.median(so))}) | {_fmt(np.median(fo))} | "
            f"{int(np.median(nr))} ({nr.max()}) | {int(np.median(first)) if first else '-'} | "
            f"{' / '.join(str(int(b)) for b in by)} |")
    return "\n".join(lines)


def verdict(results: list[dict[str, Any]]) -> list[str]:
    out = []
    for res in results:
        c, rows = res["case"], res["rows"]
        if c.is_nominal:
            sf = max(x["st_fixed"] for x in rows)
            um = max(x["umax_ratio"] for x in rows)
            ok = sf <= NOMINAL_BOUND and um <= INPUT_BOUND
            out.append(f"- {c.plant}, nominal: worst {sf:.4f} x fixed, max |u| {um:.3f} x: "
                       f"{'meets' if ok else 'misses'} the criterion")
        else:
            so = max(x["st_oracle_last"] for x in rows)
            out.append(f"- {c.plant}, {c.variant}: worst last quarter {so:.3f} x oracle: "
                       f"{'meets' if so <= ORACLE_BOUND else 'misses'} the criterion")
    return out


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--draws", type=int, default=20, help="noise draws per nominal case")
    ap.add_argument("--mismatch-draws", type=int, default=None,
                    help="noise draws per mismatch (default: --draws)")
    ap.add_argument("--jobs", type=int, default=2, help="worker processes (a case each)")
    ap.add_argument("--reduced", default="", help="plants (comma-separated) whose nominal case also runs "
                    "--mismatch-draws draws")
    ap.add_argument("--steps", type=int, default=4000)
    ap.add_argument("--docs", type=Path, default=ROOT / "docs")
    ap.add_argument("--quick", action="store_true", help="four cases, 1 draw, 800 samples; writes nothing")
    ap.add_argument("--plants", default="", help="run only these plants (comma-separated); writes nothing")
    ap.add_argument("--integrate", default="", choices=["", "measurement", "filtered"],
                    help="the self-tuning error sum (default: the controller's); given, writes nothing")
    args = ap.parse_args(argv)
    selected = cases()
    mismatch = args.draws if args.mismatch_draws is None else args.mismatch_draws
    if args.quick:
        selected = ([c for c in selected if c.plant == "1/(z^2+0.8z)"][:2]
                    + [c for c in selected if c.plant == "quadruple tank 2x2"][:2])
        args.draws, mismatch, args.steps, args.jobs = 1, 1, 800, 1
    only = {p for p in args.plants.split(",") if p}
    if only:
        selected = [c for c in selected if c.plant in only]
    t0 = time.perf_counter()
    reduced = {p for p in args.reduced.split(",") if p}
    draws = [args.draws if c.is_nominal and c.plant not in reduced else mismatch for c in selected]
    if args.jobs > 1:
        with ProcessPoolExecutor(args.jobs) as pool:
            keys = [(c.plant, c.variant) for c in cases()]
            index = [keys.index((c.plant, c.variant)) for c in selected]
            results = list(pool.map(run_index, index, draws, [args.steps] * len(selected),
                                    [1000] * len(selected), [args.integrate] * len(selected)))
    else:
        results = [run_case(c, d, args.steps, integrate=args.integrate)
                   for c, d in zip(selected, draws, strict=True)]
    body = table(results)
    lines = verdict(results)
    elapsed = time.perf_counter() - t0
    print(body)
    print("\n".join(lines))
    print(f"({elapsed:.0f} s)")
    if args.quick or only or args.integrate:
        return 0
    text = "\n".join([
        "# Self-tuning preview control from outputs: the measurement",
        "",
        "Generated by `examples/output_self_tuning_study.py` (do not edit by hand); the method is in",
        "[adaptive.md](adaptive.md), section 6. "
        f"{args.draws} noise draws per nominal case and {mismatch} per mismatch (seeds 1000, 1001, ...), "
        f"{args.steps} samples of the "
        "square wave 0/1 of period 200 (with two outputs, on each, the second a quarter period later; the "
        "IAE sums both), white noise of std 0.01 on each measured output only; the filter "
        "`design_kalman(model, W=1e-2, V=1e-4, G=B)` for every controller (on the nominal model for the "
        "fixed and self-tuning ones, on the true plant for the oracle); `design_self_tuning`'s defaults; "
        "the fixed controller and the oracle sum in their error sums what the self-tuning runtime sums "
        f"(`integrate=\"{SUMS}\"`). "
        "A diverged run (|y| past the simulator's bound) has IAE inf; a ratio over a diverged fixed run "
        "is shown as -.",
        "",
        "IAE = sum |y - r| of the true output. *self-tuning / fixed*: over the whole run, the worst "
        "and the median draw; *last quarter / oracle*: the self-tuning IAE over the last "
        f"{args.steps // 4} samples over the oracle's (the output-feedback design of the true plant).",
        "",
        body,
        "",
        "Against the issue's criteria (nominal: at most 1.02 x fixed in every draw and max |u| at most "
        "1.2 x; mismatch: last quarter within 1.10 x the oracle):",
        "",
        *lines,
        "",
    ])
    write_text(args.docs / "output-self-tuning-study.md", text)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
