"""The campaign benchmark still runs (a smoke run that writes nothing; no timing asserted)."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent


def test_bench_campaign_quick() -> None:
    doc = ROOT / "docs" / "benchmarks.md"
    before = doc.read_bytes()
    proc = subprocess.run([sys.executable, str(ROOT / "benchmarks" / "bench_campaign.py"), "--quick"],
                          capture_output=True, text=True, timeout=600)
    assert proc.returncode == 0, proc.stderr
    assert "| `run_campaign`, LocalCluster, 2 workers |" in proc.stdout
    assert "Per-task overhead" in proc.stdout
    assert doc.read_bytes() == before  # --quick writes nothing


def test_bench_campaign_e2e_quick() -> None:
    doc = ROOT / "docs" / "benchmarks.md"
    before = doc.read_bytes()
    proc = subprocess.run([sys.executable, str(ROOT / "benchmarks" / "bench_campaign_e2e.py"), "--quick"],
                          capture_output=True, text=True, timeout=600)
    assert proc.returncode == 0, proc.stderr
    assert "| 64 cases, 75 % adaptive" in proc.stdout and "running in this process" in proc.stdout
    assert doc.read_bytes() == before  # --quick writes nothing


def test_bench_campaign_adaptive_quick() -> None:
    doc = ROOT / "docs" / "benchmarks.md"
    before = doc.read_bytes()
    proc = subprocess.run([sys.executable, str(ROOT / "benchmarks" / "bench_campaign_adaptive.py"), "--quick"],
                          capture_output=True, text=True, timeout=600)
    assert proc.returncode == 0, proc.stderr
    assert "| APC (`apc`, Gamma = 0.01) |" in proc.stdout and "Target of issue 25" in proc.stdout
    assert doc.read_bytes() == before  # --quick writes nothing
