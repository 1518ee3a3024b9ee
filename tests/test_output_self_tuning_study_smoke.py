"""The self-tuning-from-outputs study still runs (its smallest size, writing nothing): the nominal rows equal the
fixed controller (no redesign without evidence) and the gain-in-C rows (the transfer function, the 2x2 quadruple
tank's first sensor) redesign and beat the fixed controller."""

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
    tank = [line.split("|") for line in proc.stdout.splitlines() if line.startswith("| quadruple tank 2x2 |")]
    assert [r[2].strip() for r in tank] == ["nominal", "sensor 1 x0.6 (C)"]
    assert tank[0][4].strip() == "1.000 (1.000)" and tank[0][8].strip() == "0 (0)"
    # the sensor gain is learned by the channel-gain model (I18), not the output-error one
    assert float(tank[1][4].split()[0]) < 1.0 and tank[1][10].strip().endswith("/ 0 / 0")
    assert (doc.read_bytes() if doc.exists() else None) == before  # --quick writes nothing
