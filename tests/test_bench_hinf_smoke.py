"""benchmarks/bench_hinf.py still runs (a smoke run that writes nothing; no timing asserted)."""

from __future__ import annotations

from pathlib import Path

from _helpers import run_script

BENCH = Path(__file__).resolve().parent.parent / "benchmarks"


def test_bench_hinf_quick() -> None:
    out = run_script(BENCH / "bench_hinf.py", "--quick")
    # the converged route ran, and agreed with the full recursion in the table
    assert "| 400 |" in out and "| 134 |" in out
