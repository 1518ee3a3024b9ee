"""The campaign benchmarks still run (smoke runs that write nothing; no timing asserted).

Each runs in this process (``runpy``, ``--quick``), whose library is loaded already: about 2 s of
CPU each, where a new interpreter would pay its imports first.
"""

from __future__ import annotations

import runpy
import sys
import warnings
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parent.parent

pytest.importorskip("pyarrow")


def _quick(name: str, capsys: pytest.CaptureFixture[str], monkeypatch: pytest.MonkeyPatch) -> str:
    """The stdout of ``benchmarks/NAME.py --quick`` run here; docs/benchmarks.md left as it was."""
    doc = ROOT / "docs" / "benchmarks.md"
    before = doc.read_bytes()
    monkeypatch.setattr(sys, "argv", [name, "--quick"])
    monkeypatch.setattr(sys, "path", [str(ROOT / "benchmarks"), *sys.path])
    monkeypatch.setenv("OPENBLAS_NUM_THREADS", "1")
    with warnings.catch_warnings():  # as a script sees them: printed, not the suite's errors
        warnings.simplefilter("ignore")
        runpy.run_path(str(ROOT / "benchmarks" / f"{name}.py"), run_name="__main__")
    assert doc.read_bytes() == before  # --quick writes nothing
    return capsys.readouterr().out


def test_bench_campaign_quick(capsys, monkeypatch) -> None:
    pytest.importorskip("distributed")
    out = _quick("bench_campaign", capsys, monkeypatch)
    assert "| `run_campaign`, LocalCluster, 2 workers |" in out
    assert "Per-task overhead" in out


def test_bench_campaign_e2e_quick(capsys, monkeypatch) -> None:
    out = _quick("bench_campaign_e2e", capsys, monkeypatch)
    assert "| 64 cases, 75 % adaptive" in out and "running in this process" in out
    assert "| imports (`previewctl.cli`" in out  # the sweep in a new process timed its phases


def test_bench_campaign_adaptive_quick(capsys, monkeypatch) -> None:
    out = _quick("bench_campaign_adaptive", capsys, monkeypatch)
    assert "| APC (`apc`, Gamma = 0.01) |" in out and "Target of issue 25" in out
