"""``import previewctl`` is cheap and its public surface small (issue 10).

The slow optional modules load on first use only; ``__all__`` is the contract's
names plus the documented subpackages, and every name dropped from it is still
reachable as ``pc.<name>``.
"""

from __future__ import annotations

import subprocess
import sys

import pytest

import previewctl as pc

SLOW = "('matplotlib', 'numba', 'scipy.signal', 'click')"

#: the names of the public contract (API.md)
CONTRACT = {
    "DiscreteSystem", "design_preview", "minimal_gamma", "PreviewController", "DesignError",
    "InfeasibleGammaError", "ShapeError", "simulate", "SimulationResult", "SimulationError",
    "step_metrics", "StepMetrics", "design_mrac", "design_apc", "design_self_tuning",
    "AdaptiveController", "check_assumptions", "__version__",
}
SUBPACKAGES = {"adaptive", "kinds", "models", "plots", "runtime", "simulation", "walking"}


def _fresh(code: str) -> str:
    proc = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=120)
    assert proc.returncode == 0, proc.stderr
    return proc.stdout.strip()


def test_import_loads_no_slow_module() -> None:
    out = _fresh(f"import previewctl, sys; print(sorted(m for m in sys.modules if m.startswith({SLOW})))")
    assert out == "[]"


def test_all_is_the_contract() -> None:
    assert set(pc.__all__) == CONTRACT | SUBPACKAGES
    for name in pc.__all__:
        assert getattr(pc, name) is not None


@pytest.mark.parametrize(
    "name",
    ["NoiseSpec", "simulate_batch", "PlantBatch", "NonlinearPlant", "BatchResult", "runtime_for",
     "PreviewRuntime", "IncrementalPreviewRuntime", "RuntimeController", "AssumptionCheck",
     "AssumptionReport", "ConfigError", "design_kalman", "KalmanEstimator", "KalmanFilterRuntime",
     "EstimatorDesignError"],
)
def test_dropped_names_stay_reachable(name: str) -> None:
    assert getattr(pc, name) is not None
    assert name in dir(pc)


def test_unknown_name_is_an_attribute_error() -> None:
    with pytest.raises(AttributeError, match="has no attribute 'nonsense'"):
        pc.nonsense  # noqa: B018


def test_lazy_subpackages_load_on_use() -> None:
    out = _fresh("import previewctl as pc, sys; pc.walking.generate_walk; pc.plots.plot_response; "
                 "print('matplotlib' in sys.modules or 'previewctl.plots' in sys.modules)")
    assert out == "True"


def test_the_numpy_and_batched_adaptive_routes_import_no_numba() -> None:
    # a campaign's worker and a short adaptive run read the kernels' codes and records
    # (adaptive/kernels/_data.py) without importing numba (0.1 s of CPU in each new process)
    code = ("import sys; import previewctl.adaptive.kernels.batch, previewctl.adaptive.kernels.loop, "
            "previewctl.adaptive.kernels._numpy; print('numba' in sys.modules)")
    assert _fresh(code) == "False"
