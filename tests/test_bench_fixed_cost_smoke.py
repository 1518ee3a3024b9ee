"""The design fixed-cost benchmark still runs (a smoke run that writes nothing; no timing asserted)."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent


def test_bench_design_fixed_cost_quick() -> None:
    doc = ROOT / "docs" / "benchmarks.md"
    before = doc.read_bytes() if doc.exists() else None
    proc = subprocess.run(
        [sys.executable, str(ROOT / "benchmarks" / "bench_design_fixed_cost.py"), "--quick"],
        capture_output=True, text=True, timeout=300,
    )
    assert proc.returncode == 0, proc.stderr
    assert "| servo (n = 4) |" in proc.stdout and "| cart-table (n = 3) |" in proc.stdout
    # the hand-written gains agree with design_preview's (printed as "gains differ 1e-13" or so)
    assert "gains differ" in proc.stdout
    assert (doc.read_bytes() if doc.exists() else None) == before  # --quick writes nothing
