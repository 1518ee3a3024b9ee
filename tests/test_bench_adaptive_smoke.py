"""The adaptive benchmark still runs (a smoke run that writes nothing; no timing asserted)."""

from __future__ import annotations

from pathlib import Path

from _helpers import run_script

BENCH = Path(__file__).resolve().parent.parent / "benchmarks"


def test_bench_adaptive_quick() -> None:
    doc = BENCH.parent / "docs" / "benchmarks.md"
    before = doc.read_text() if doc.exists() else None
    out = run_script(BENCH / "bench_adaptive.py", "--quick")
    assert "| servo, APC tracking | 7 | 13 |" in out
    assert "| cart-table, APC tracking | 320 | 325 |" in out
    assert (doc.read_text() if doc.exists() else None) == before  # --quick writes nothing
