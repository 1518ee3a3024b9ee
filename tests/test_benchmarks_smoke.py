"""The benchmark scripts still run (a smoke run that writes nothing; no timing asserted; in this process,
_helpers.run_script)."""

from __future__ import annotations

from pathlib import Path

import pytest
from _helpers import quick_run_writes_nothing, run_script

BENCH = Path(__file__).resolve().parent.parent / "benchmarks"


def test_bench_design_quick() -> None:
    assert "| LQ | 10 |" in run_script(BENCH / "bench_design.py", "--quick")


def test_bench_import_quick() -> None:
    # the script times each import in a fresh interpreter of its own
    assert "| `import previewctl` |" in run_script(BENCH / "bench_import.py", "--quick")


@pytest.mark.xdist_group("numba")  # compiles the runtime's numba step: in the one worker that does
def test_bench_runtime_step_quick() -> None:
    out = quick_run_writes_nothing("bench_runtime_step.py")
    assert "| cart-table, h = 320: APC tracking |" in out


@pytest.mark.xdist_group("numba")  # compiles the numba kernels: in the one worker that does
def test_bench_cold_start_quick() -> None:
    out = quick_run_writes_nothing("bench_cold_start.py")
    assert "| 5000 | cold |" in out and "| 5000 | warm |" in out


def test_bench_constrained_quick() -> None:
    pytest.importorskip("osqp")
    out = quick_run_writes_nothing("bench_constrained.py")
    # the interpreted solver at h = 20 (the compiled one: tests/test_constrained.py, routes equal)
    assert "| nominal, footstep boxes +-5 cm | 20 |" in out and "| servo N = 7" in out


def test_bench_design_overhead_quick() -> None:
    # issue 25's design, checks-off, DARE and H-infinity rows (no timing asserted)
    out = quick_run_writes_nothing("bench_design_overhead.py")
    assert "| 10 |" in out and "| 100 |" in out and "checks, new system" in out
