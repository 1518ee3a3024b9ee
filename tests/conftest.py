"""Shared fixtures and helpers for the previewctl tests.

The tests run their BLAS on one thread: the matrices are small, where more threads only cost
(one test took 8.2 s on two threads, 1.3 s on one), and pytest-xdist already runs a test per
core. The variables reach the subprocesses the tests start; threadpoolctl sets the libraries
already loaded in this process (a test may still raise the limit inside a block, as
tests/test_threads.py does).
"""

from __future__ import annotations

import contextlib
import importlib.abc
import importlib.util
import os
import sys
from typing import Any

for _var in ("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ.setdefault(_var, "1")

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


# -- numba: one cold compilation of a kernel per run, not one per xdist worker ----------------------
# A kernel with numba's on-disk cache (cache=True) compiles where it is first needed; two workers that
# need it at once both compile it (the constrained solver, 16 s of CPU cold, was compiled three times
# in one run). A file lock per function, beside numba's cache, makes the second wait for the first and
# then load the cache. numba is patched when it is imported, never imported here
# (tests/test_import.py checks that previewctl does not import it).
def _lock_numba_compiles(dispatcher: Any) -> None:
    import fcntl
    import hashlib

    compile_ = dispatcher.Dispatcher.compile
    held: dict[str, tuple[int, int]] = {}  # lock path -> (fd, depth); numba compiles under its own lock

    def compile(self: Any, sig: Any) -> Any:
        folder = getattr(getattr(self, "_cache", None), "_cache_path", None)
        if not folder or not os.path.isdir(folder):
            return compile_(self, sig)
        key = hashlib.sha1(f"{self.py_func.__module__}.{self.py_func.__qualname__}".encode()).hexdigest()[:16]
        path = os.path.join(folder, f".previewctl-tests-compile-{key}.lock")
        fd, depth = held.get(path, (-1, 0))
        if depth == 0:
            fd = os.open(path, os.O_RDWR | os.O_CREAT, 0o644)
            fcntl.flock(fd, fcntl.LOCK_EX)  # another process compiling it: wait, then load its cache
        held[path] = (fd, depth + 1)
        try:
            return compile_(self, sig)
        finally:
            fd, depth = held.pop(path)
            if depth > 1:
                held[path] = (fd, depth - 1)
            else:
                fcntl.flock(fd, fcntl.LOCK_UN)
                os.close(fd)

    dispatcher.Dispatcher.compile = compile


class _PatchOnImport(importlib.abc.MetaPathFinder):
    """Calls ``patch(module)`` right after ``name`` is imported (and leaves the import system alone)."""

    def __init__(self, name: str, patch: Any) -> None:
        self.name, self.patch = name, patch

    def find_spec(self, fullname: str, path: Any, target: Any = None) -> Any:
        if fullname != self.name:
            return None
        sys.meta_path.remove(self)
        spec = importlib.util.find_spec(fullname)
        if spec is None or spec.loader is None:
            return spec
        exec_module = spec.loader.exec_module
        patch = self.patch

        def exec_and_patch(module: Any) -> None:
            exec_module(module)
            with contextlib.suppress(Exception):  # another numba's internals: compile as it does
                patch(module)

        spec.loader.exec_module = exec_and_patch  # type: ignore[method-assign]
        return spec


if "numba.core.dispatcher" in sys.modules:  # pragma: no cover (a plugin imported numba first)
    _lock_numba_compiles(sys.modules["numba.core.dispatcher"])
else:
    sys.meta_path.insert(0, _PatchOnImport("numba.core.dispatcher", _lock_numba_compiles))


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
