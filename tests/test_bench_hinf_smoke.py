"""benchmarks/bench_hinf.py still runs (a smoke run that writes nothing; no timing asserted)."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

BENCH = Path(__file__).resolve().parent.parent / "benchmarks"


def test_bench_hinf_quick() -> None:
    proc = subprocess.run(
        [sys.executable, str(BENCH / "bench_hinf.py"), "--quick"], capture_output=True, text=True, timeout=300
    )
    assert proc.returncode == 0, proc.stderr
    # the converged route ran, and agreed with the full recursion in the table
    assert "| 400 |" in proc.stdout and "| 134 |" in proc.stdout
