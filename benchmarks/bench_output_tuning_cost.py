"""The self-tuning controller from outputs against the fixed controller on the same plant and data (issue 21).

Per case, in one process: the fixed output-feedback controller's run (``st.fixed``) and the self-tuning
runtime's run on the same true plant, reference and noise draw (seed 1000), and the ratio of the two
times; the self-tuning run twice, with the output-error models' refit schedule
(``previewctl.adaptive.output_tuning.OE_SCHEDULE``, the default) and without it (``OE_SCHEDULE = 1``:
a fit at every check, the behaviour before the schedule), so that the before and after ratios are
measured side by side. The cases are those of ``examples/output_self_tuning_study.py`` whose cost issue 21
reported: the servo with a load input at stiffness x0.6 (the output-error model of several channels, (I20)),
the coupled masses with the coupling spring at x0.6 (the same model), the coupled pendula with ``a`` 2 -> 3
(the closed-loop output-error model, already on its own schedule) and the one-channel servo at stiffness
x0.6 (the output-error model (I12)).

Run: ``python benchmarks/bench_output_tuning_cost.py`` (about 2 minutes on a loaded machine; ``--quick``
for a smoke run of one case at 400 samples that writes nothing). Writes its section of docs/benchmarks.md.
The fixed run is the median of 3; each self-tuning run is timed once (seconds long); read the ratios.
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path
from typing import Any

import previewctl as pc
from previewctl.adaptive import output_tuning

HERE = Path(__file__).resolve().parent
sys.path.insert(0, str(HERE))
sys.path.insert(0, str(HERE.parent / "examples"))
import output_self_tuning_study as study  # noqa: E402
from _report import load, machine, median_time, write_section  # noqa: E402

CASES = (("servo with load input", "stiffness x0.6 (A)"), ("coupled masses 2x2", "coupling spring x0.6 (A)"),
         ("coupled pendula 2x2", "a = 2 -> 3 (A)"), ("servo", "stiffness x0.6 (A)"))


def timed(fn: Any) -> tuple[float, Any]:
    t0 = time.perf_counter()
    out = fn()
    return time.perf_counter() - t0, out


def one_case(plant: str, variant: str, steps: int) -> dict[str, Any]:
    """The fixed run's median time, the self-tuning run's with and without the schedule, and their redesigns."""
    case = next(c for c in study.cases() if (c.plant, c.variant) == (plant, variant))
    nominal, true = case.nominal(), case.true()
    st = pc.design_self_tuning(nominal, **case.design, estimator=study.filt(nominal))
    r = study.reference(steps, nominal.p)
    kw = {"noise": pc.NoiseSpec(std=study.NOISE_STD, seed=1000), "on_divergence": "flag"}
    fixed = median_time(lambda: pc.simulate(true, st.fixed, r, start="positional", **kw), repeat=3)
    out: dict[str, Any] = {"plant": plant, "variant": variant, "fixed": fixed}
    saved = output_tuning.OE_SCHEDULE
    try:
        for key, schedule in (("after", saved), ("before", 1.0)):
            output_tuning.OE_SCHEDULE = schedule
            rt = st.runtime()
            seconds, _ = timed(lambda rt=rt: pc.simulate(true, rt, r, **kw))
            fits = sum(1 for _, code, detail in rt.log if not (code == 6 and "held" in detail))
            out[key] = seconds
            out[key + "_redesigns"] = [k for k, code, _ in rt.log if code == 1]
            out[key + "_tested"] = fits
    finally:
        output_tuning.OE_SCHEDULE = saved
    return out


def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--quick", action="store_true", help="a smoke run: one case, 400 samples, nothing written")
    args = parser.parse_args(argv)
    steps = 400 if args.quick else 4000
    cases = CASES[:1] if args.quick else CASES
    start_load = load()
    rows = [one_case(p, v, steps) for p, v in cases]
    lines = ["| case | fixed run (s) | self-tuning, refit at every check (s) | ratio to fixed | "
             "self-tuning, `OE_SCHEDULE` (s) | ratio to fixed | checks that did not hold the last fit, every "
             "check / schedule | first redesigns (samples), every check / schedule |",
             "|---|---:|---:|---:|---:|---:|---|---|"]
    for r in rows:
        lines.append(
            f"| {r['plant']}, {r['variant']} | {r['fixed']:.3f} | {r['before']:.2f} | "
            f"{r['before'] / r['fixed']:.0f} | {r['after']:.2f} | {r['after'] / r['fixed']:.0f} | "
            f"{r['before_tested']} / {r['after_tested']} | "
            f"{', '.join(map(str, r['before_redesigns'][:4])) or '-'} / "
            f"{', '.join(map(str, r['after_redesigns'][:4])) or '-'} |")
    body = "\n".join([
        "## Self-tuning from outputs: the run's cost against the fixed controller's "
        "(`benchmarks/bench_output_tuning_cost.py`)",
        "",
        f"Machine: {machine()}. {steps} samples of the study's square wave, one noise draw (seed 1000), "
        "the cases of `examples/output_self_tuning_study.py`; `OPENBLAS_NUM_THREADS` as set by the caller; "
        f"load average {start_load} at the start, {load()} at the end. The fixed run (`st.fixed`, the "
        "median of 3) and the self-tuning runs in the same process on the same plant, reference and draw; "
        "the self-tuning run once with the output-error models refitted at every check (`OE_SCHEDULE = 1`, "
        "the rule before the schedule, with this revision's simulation of the model: the code before it "
        "took 41.3 s on the first case at load 0.6, docs/adaptive.md section 6b, *Cost*) and once on the schedule "
        f"(`OE_SCHEDULE = {output_tuning.OE_SCHEDULE:g}`, the default: docs/adaptive.md section 6).",
        "",
        *lines,
        "",
        "The coupled pendula's error in `A` is learned by the closed-loop output-error model, whose schedule "
        "(`CLOE_SCHEDULE`) was already in force: its two columns measure the same code. A redesign changes "
        "the data that follow it, so the two self-tuning runs part after their first differing redesign.",
    ])
    print(body)
    if not args.quick:
        write_section("output-tuning-cost", body)


if __name__ == "__main__":
    main()
