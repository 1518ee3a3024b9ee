"""The self-tuning benchmark and study still run (smoke runs that write nothing; no timing or result asserted)."""

from __future__ import annotations

from pathlib import Path

import pytest
from _helpers import run_script

# the numba kernels compile (cold: about a minute) in one xdist worker, once per run; the
# other tests of the group load them from numba's cache (pyproject: --dist loadgroup)
pytestmark = pytest.mark.xdist_group("numba")

ROOT = Path(__file__).resolve().parent.parent


def _unchanged(paths: list[Path]) -> dict[Path, bytes | None]:
    return {p: (p.read_bytes() if p.exists() else None) for p in paths}


def test_bench_self_tuning_quick() -> None:
    watched = [ROOT / "docs" / "benchmarks.md"]
    before = _unchanged(watched)
    out = run_script(ROOT / "benchmarks" / "bench_self_tuning.py", "--quick")
    assert "| self-tuning, nominal plant |" in out
    assert "one redesign" in out
    assert "the user's parametrized model (3 parameters)" in out  # issue 25's comparison
    assert _unchanged(watched) == before  # --quick writes nothing


def test_self_tuning_study_quick() -> None:
    watched = [ROOT / "docs" / "adaptation-scenarios.md", ROOT / "docs" / "figures" / "self-tuning-study.png"]
    before = _unchanged(watched)
    assert "| stiffness x2 |" in run_script(ROOT / "examples" / "self_tuning_study.py", "--quick")
    assert _unchanged(watched) == before  # --quick writes nothing
