"""The memory settings of the processes that run campaign tasks: glibc's malloc thresholds and numpy's
requests for transparent huge pages (docs/campaigns.md, "Campaigns on two cores").

:func:`tune_memory` applies them in the process that calls it: the ``previewctl sweep`` command, each
worker of the forked pool (:mod:`.pool`) and each worker of a Dask cluster a sweep registers
:func:`memory_plugin` with (a worker its nanny restarts included).
"""

from __future__ import annotations

import contextlib
import importlib
import sys
from typing import Any

__all__ = [
    "MALLOC_SETTINGS",
    "NUMPY_HUGEPAGES",
    "dask_setup",
    "memory_plugin",
    "memory_tuned",
    "tune_memory",
]

#: glibc's malloc settings of the processes a sweep owns (``mallopt``: ``M_MMAP_THRESHOLD``,
#: ``M_TRIM_THRESHOLD``, ``M_MMAP_MAX``): arrays up to 32 MB from the heap, and up to 256 MB of freed
#: heap kept, where the defaults map and unmap the batch kernel's large arrays on every call (fresh
#: pages, each a page fault: 25-30 % of a task's CPU as system time on the long benchmark campaign,
#: 8-13 % after); and no array mapped on its own at all (``M_MMAP_MAX = 0``: the largest ones, over the
#: 32 MB glibc lets the threshold reach, were still mapped afresh for each task of 1024 cases of 1501
#: samples; from the heap, reused: on 8000 such cases in process 0.18-0.21 s of system time instead of
#: 0.48-0.52 s, 87000 page faults instead of 204000, the peak memory 497 MB instead of 439 MB); the
#: reason of ``execute.LOCAL_CLUSTER_CONFIG``'s malloc setting, for the forked workers and the command
MALLOC_SETTINGS: dict[int, int] = {-3: 32 << 20, -1: 256 << 20, -4: 0}
#: whether numpy asks the kernel for transparent huge pages for its large arrays (``madvise``) in the
#: processes a sweep owns: not. Where the kernel then compacts memory to find them (``defrag`` =
#: ``madvise``, as on this machine), each first touch of a fresh 2 MB page costs far more than the 512
#: small pages it replaces: on the long benchmark campaign 1.7-1.9 s of system time of the 2 forked
#: workers' 6.7 s of CPU (0.9 s without), 1.0 s of the 6.0 s in process (0.7 s without), the user time
#: the same; the batch kernel's arrays over 32 MB (mapped afresh for each task) are the pages concerned
NUMPY_HUGEPAGES = False

#: what :func:`tune_memory` did in this process: ``None`` before its first call, else whether the malloc
#: settings took (read on a worker by :func:`memory_tuned`)
_TUNED: list[bool] = []


def tune_memory() -> bool:
    """Set :data:`MALLOC_SETTINGS` (glibc on Linux; elsewhere nothing) and :data:`NUMPY_HUGEPAGES` in
    this process; whether the malloc settings took.

    For a process that runs campaign tasks and nothing else: a pool worker, a Dask worker of a sweep
    (:func:`memory_plugin`), the ``previewctl sweep`` command. It keeps up to 256 MB of freed memory
    for reuse instead of returning it to the system.
    """
    took = _tune()
    _TUNED[:] = [took]
    return took


def _tune() -> bool:
    if not sys.platform.startswith("linux"):
        return False
    with contextlib.suppress(AttributeError):  # a numpy without the flag
        _multiarray()._set_madvise_hugepage(NUMPY_HUGEPAGES)
    import ctypes

    try:
        mallopt = ctypes.CDLL(None).mallopt
    except (OSError, AttributeError):  # pragma: no cover - a libc without mallopt
        return False
    return all(mallopt(option, value) == 1 for option, value in MALLOC_SETTINGS.items())


def _multiarray() -> Any:
    """numpy's ``multiarray`` module, where its huge-page flag lives (numpy 2's path, else numpy 1's)."""
    try:
        return importlib.import_module("numpy._core.multiarray")
    except ImportError:
        return importlib.import_module("numpy.core.multiarray")


def memory_tuned() -> dict[str, Any]:
    """What this process runs with: whether :func:`tune_memory` ran in it (``tuned``: ``None`` before,
    else whether the malloc settings took) and whether numpy asks for huge pages (``hugepages``: numpy's
    own flag, ``None`` where numpy has none). For ``client.run(memory_tuned)`` on a cluster's workers."""
    flag = getattr(_multiarray(), "_get_madvise_hugepage", None)
    hugepages = None if flag is None else bool(flag())
    return {"tuned": _TUNED[0] if _TUNED else None, "hugepages": hugepages}


def memory_plugin() -> Any:
    """A Dask worker plugin whose ``setup`` runs :func:`tune_memory` on the worker process.

    Registered on a client (``client.register_plugin``), it goes to the scheduler, which hands it to
    every worker that joins, so a worker its nanny restarts gets the settings too. The worker must run
    its tasks in its own process (a LocalCluster's process workers, ``dask worker``): on a thread of
    the client's process (``processes=False``) it would change the client's process.
    """
    from distributed import WorkerPlugin

    class TuneMemory(WorkerPlugin):
        name = "previewctl-tune-memory"

        def setup(self, worker: Any) -> None:
            tune_memory()

    return TuneMemory()


def dask_setup(worker: Any) -> None:
    """What ``dask worker ADDRESS --preload previewctl.campaign.memory`` runs in each worker process it
    starts (Dask's preload hook): :func:`tune_memory`, for a cluster of one's own whose workers run
    campaign tasks (docs/campaigns.md)."""
    tune_memory()
