"""Reproduction of the paper's section 4: the servomechanism and the 2DOF helicopter.

``previewctl reproduce servo|helicopter|all --out DIR`` writes, per benchmark,
``metrics.json``, ``metrics.csv``, the figures and ``report.md``
(:func:`reproduce`). The conventions and every interpretation are written into
the reports and ``docs/reproduction.md``.
"""

from __future__ import annotations

from collections.abc import Callable
from pathlib import Path

from .common import BenchmarkResult, MetricRow
from .helicopter import run_helicopter
from .notes import HELICOPTER_NOTES, SERVO_NOTES
from .report import summary_table, write_benchmark
from .servo import run_servo

__all__ = ["BENCHMARKS", "BenchmarkResult", "MetricRow", "reproduce"]

BENCHMARKS: dict[str, tuple[Callable[..., BenchmarkResult], str, int]] = {
    "servo": (run_servo, SERVO_NOTES, 4),
    "helicopter": (run_helicopter, HELICOPTER_NOTES, 13),
}


def reproduce(
    which: str, out: Path, *, progress: Callable[[str], None] | None = None
) -> tuple[list[BenchmarkResult], list[Path]]:
    """Run the benchmarks (``"servo"``, ``"helicopter"`` or ``"all"``) and write their files."""
    names = list(BENCHMARKS) if which == "all" else [which]
    unknown = [n for n in names if n not in BENCHMARKS]
    if unknown:
        raise ValueError(f"unknown benchmark {unknown[0]!r}; choose servo, helicopter or all")
    results, files = [], []
    for name in names:
        run, notes, _ = BENCHMARKS[name]
        res = run(progress)
        results.append(res)
        files += write_benchmark(res, Path(out), notes)
    return results, files


def summary(results: list[BenchmarkResult]) -> str:
    """The terminal summary of :func:`reproduce`."""
    return "\n".join(summary_table(r) for r in results)
