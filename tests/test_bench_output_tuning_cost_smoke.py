"""benchmarks/bench_output_tuning_cost.py runs at its smallest size and writes nothing (--quick)."""

from __future__ import annotations

from _helpers import quick_run_writes_nothing


def test_bench_output_tuning_cost_quick() -> None:
    out = quick_run_writes_nothing("bench_output_tuning_cost.py")
    assert "| servo with load input, stiffness x0.6 (A) |" in out and "ratio to fixed" in out
