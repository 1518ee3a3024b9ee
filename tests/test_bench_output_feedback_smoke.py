"""benchmarks/bench_output_feedback.py runs at its smallest size and writes nothing (--quick)."""

from __future__ import annotations

from _helpers import quick_run_writes_nothing


def test_bench_output_feedback_quick() -> None:
    out = quick_run_writes_nothing("bench_output_feedback.py")
    assert "| servo | 7 |" in out and "| cart-table | 20 |" in out and "ratio" in out
