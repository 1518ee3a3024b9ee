"""benchmarks/bench_batch.py and benchmarks/limits.py still run (smoke runs that write nothing; no timing asserted)."""

from __future__ import annotations

from pathlib import Path

from _helpers import quick_run_writes_nothing

BENCH = Path(__file__).resolve().parent.parent / "benchmarks"


def test_bench_batch_quick() -> None:
    out = quick_run_writes_nothing("bench_batch.py")
    # both cases ran, and the baseline loop agreed with simulate_batch (diff column, round-off only)
    rows = [line for line in out.splitlines() if line.startswith("| servo mismatch") or line.startswith("| cart")]
    assert len(rows) == 2
    for row in rows:
        diff = float(row.split("|")[10])  # the columns of bench_batch.case's line
        assert diff < 1e-10, row


def test_limits_quick() -> None:
    out = quick_run_writes_nothing("limits.py")
    assert "peak (GEMM, 1 thread):" in out
    rows = [line for line in out.splitlines() if line.startswith("| ")]
    names = [row.split("|")[1].strip() for row in rows]
    for start in ("LQ design", "H-infinity design", "fixed `simulate`", "`simulate_batch`", "adaptive kernel",
                  "`PreviewRuntime.step`"):
        assert any(name.startswith(start) for name in names), (start, names)
    for row in rows:
        # no path can beat the measured peak: x from peak >= 1 (a failed count or timing would show here)
        assert float(row.split("|")[5]) >= 1.0, row
