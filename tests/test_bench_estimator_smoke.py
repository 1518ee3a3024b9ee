"""The estimator benchmark still runs (a smoke run that writes nothing; no timing asserted)."""

from __future__ import annotations

from _helpers import quick_run_writes_nothing


def test_bench_estimator_quick() -> None:
    out = quick_run_writes_nothing("bench_estimator.py")
    assert "| servo (n = 4, p = 1) |" in out and "| 2x2 (n = 4, p = 2), with S |" in out
