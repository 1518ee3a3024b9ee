"""Shared fixtures and helpers for the previewctl tests.

The tests run their BLAS on one thread: the matrices are small, where more threads only cost
(one test took 8.2 s on two threads, 1.3 s on one), and pytest-xdist already runs a test per
core. The variables reach the subprocesses the tests start; threadpoolctl sets the libraries
already loaded in this process (a test may still raise the limit inside a block, as
tests/test_threads.py does).
"""

from __future__ import annotations

import os
import sys

for _var in ("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ.setdefault(_var, "1")

# numba's on-disk cache of the kernels the tests compile: beside pytest's cache, out of the source
# tree (numba's default is a __pycache__ beside each source file, in src/); set before numba is
# imported, and inherited by the xdist workers and the subprocesses the tests start, so that one
# compilation serves them all (tests/_numba_lock.py). A cache the user chose is kept.
os.environ.setdefault(
    "NUMBA_CACHE_DIR", os.path.join(os.path.dirname(os.path.dirname(os.path.abspath(__file__))), ".pytest_cache", "numba")
)

import _numba_lock  # noqa: E402
import pytest  # noqa: E402
from threadpoolctl import threadpool_limits  # noqa: E402

import previewctl as pc  # noqa: E402

threadpool_limits(limits=1, user_api="blas")


@pytest.fixture
def servo() -> pc.DiscreteSystem:
    """The servomechanism of the paper's section 4.1."""
    return pc.models.servomechanism()


@pytest.fixture(autouse=True)
def _close_pyplot_figures():
    """Figures made without a path are pyplot's (previewctl.plots): close them after every test."""
    yield
    if "matplotlib.pyplot" in sys.modules:
        import matplotlib.pyplot as plt

        plt.close("all")


# -- numba: one cold compilation of a kernel per run, not one per xdist worker (tests/_numba_lock.py;
# the benchmark scripts run in the workers' processes: _helpers.run_script)
_numba_lock.install()


#: modules whose module-scoped fixtures are expensive (a batch of CLI subprocesses, Dask clusters,
#: whole reproductions): each runs in one xdist worker, so that the fixture is built once per run
#: and not once in every worker that gets one of its tests
ONE_WORKER_MODULES = frozenset({"test_cli_config", "test_campaign_dask", "test_reproduce", "test_metrics"})


#: ``PREVIEWCTL_TEST_CPU=FILE``: append each test's CPU seconds (this process and the subprocesses it
#: waited for, setup and teardown included) and wall seconds to ``FILE.<worker>`` as
#: ``nodeid<TAB>cpu<TAB>wall`` lines: the suite's CPU budget is read from them (docs/reliability.md),
#: since the wall times of a loaded machine say little
_CPU_LOG = os.environ.get("PREVIEWCTL_TEST_CPU")


if _CPU_LOG:
    import resource
    import time

    def _cpu() -> float:
        own, kids = resource.getrusage(resource.RUSAGE_SELF), resource.getrusage(resource.RUSAGE_CHILDREN)
        return own.ru_utime + own.ru_stime + kids.ru_utime + kids.ru_stime

    @pytest.hookimpl(hookwrapper=True)
    def pytest_runtest_protocol(item: pytest.Item, nextitem: pytest.Item | None):  # type: ignore[no-untyped-def]
        cpu, wall = _cpu(), time.perf_counter()
        yield
        worker = os.environ.get("PYTEST_XDIST_WORKER", "main")
        with open(f"{_CPU_LOG}.{worker}", "a", encoding="utf-8") as fh:
            fh.write(f"{item.nodeid}\t{_cpu() - cpu:.3f}\t{time.perf_counter() - wall:.3f}\n")


def pytest_collection_modifyitems(config: pytest.Config, items: list[pytest.Item]) -> None:
    for item in items:
        module = getattr(item, "module", None)
        name = getattr(module, "__name__", "")
        if name in ONE_WORKER_MODULES and not item.get_closest_marker("xdist_group"):
            item.add_marker(pytest.mark.xdist_group(name))
