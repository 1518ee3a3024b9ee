"""The self-tuning-from-outputs study still runs (its smallest size, writing nothing): the nominal row equals the
fixed controller (no redesign without evidence) and the gain-in-C row redesigns and beats the fixed controller."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent


def test_output_self_tuning_study_quick() -> None:
    doc = ROOT / "docs" / "output-self-tuning-study.md"
    before = doc.read_bytes() if doc.exists() else None
    proc = subprocess.run([sys.executable, str(ROOT / "examples" / "output_self_tuning_study.py"), "--quick"],
                          capture_output=True, text=True, timeout=300)
    assert proc.returncode == 0, proc.stderr
    rows = [line.split("|") for line in proc.stdout.splitlines() if line.startswith("| 1/(z^2+0.8z) |")]
    assert [r[2].strip() for r in rows] == ["nominal", "gain x0.7 (in C)"]
    nominal, gain = rows
    assert nominal[4].strip() == "1.000 (1.000)" and nominal[8].strip() == "0 (0)"
    assert float(gain[4].split()[0]) < 1.0 and int(gain[8].split()[0]) >= 1
    assert (doc.read_bytes() if doc.exists() else None) == before  # --quick writes nothing
