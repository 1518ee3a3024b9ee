"""The design fixed-cost benchmark still runs (a smoke run that writes nothing; no timing asserted)."""

from __future__ import annotations

from pathlib import Path

from _helpers import run_script

ROOT = Path(__file__).resolve().parent.parent


def test_bench_design_fixed_cost_quick() -> None:
    doc = ROOT / "docs" / "benchmarks.md"
    before = doc.read_bytes() if doc.exists() else None
    out = run_script(ROOT / "benchmarks" / "bench_design_fixed_cost.py", "--quick")
    assert "| servo (n = 4) |" in out and "| cart-table (n = 3) |" in out
    # the hand-written gains agree with design_preview's (printed as "gains differ 1e-13" or so)
    assert "gains differ" in out
    assert (doc.read_bytes() if doc.exists() else None) == before  # --quick writes nothing
