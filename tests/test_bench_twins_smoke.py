"""The one-source benchmark still runs (a smoke run that writes nothing; no timing asserted).

The run sets ``NUMBA_DISABLE_JIT=1``: the script's logic runs whole (every route, every equality
check between them) with numba's functions as Python, in seconds and without a compilation or a
cache file.
"""

from __future__ import annotations

import importlib.util
import os
import subprocess
import sys
from pathlib import Path

import pytest

BENCH = Path(__file__).resolve().parent.parent / "benchmarks"

pytestmark = pytest.mark.skipif(importlib.util.find_spec("numba") is None, reason="numba is not installed")


def test_bench_twins_quick() -> None:
    doc = BENCH.parent / "docs" / "benchmarks.md"
    before = doc.read_text() if doc.exists() else None
    proc = subprocess.run(
        [sys.executable, str(BENCH / "bench_twins.py"), "--quick"], capture_output=True, text=True, timeout=300,
        env={**os.environ, "NUMBA_DISABLE_JIT": "1", "OPENBLAS_NUM_THREADS": "1"},
    )
    assert proc.returncode == 0, proc.stderr
    rows = [line for line in proc.stdout.splitlines() if line.startswith("| ")]
    assert [r.split(" | ")[0] for r in rows] == ["| 7", "| 320", "| lookahead", "| step"]
    # every route gives the same input to round-off (the last column: the largest relative difference)
    assert all(float(r.rstrip(" |").split(" | ")[-1]) < 1e-12 for r in rows)
    assert (doc.read_text() if doc.exists() else None) == before  # --quick writes nothing
