"""Run a campaign on Dask distributed (a LocalCluster, or any cluster by address), on worker
processes forked from this one, or in this process.

The driver (this process) lays the campaign out (:func:`~.plan.make_plan`), reads which cases
the store already holds, cuts the missing ones into tasks of consecutive cases of one design
(``task_size``, by default :meth:`~.plan.Plan.task_size`: 1024 cases of a fixed design, about
20000 samples of an adaptive one),
sends the plan (pickled once, about 10 kB) and the parameters with each task, and writes each
task's rows as a Parquet part as soon as it finishes. The same code runs on a ``LocalCluster`` it
starts itself (``n_workers`` processes, one thread each) and on an existing cluster given by
its scheduler address; only the :class:`distributed.Client` differs. No task depends on data
held by a worker (nothing is scattered), so a campaign survives the loss of every worker at
once: the scheduler reruns the lost tasks on the workers that come back (a nanny restarts its
worker within a second or two).

On this machine, without a cluster named or sized by the caller, ``execution = "auto"`` runs the
tasks on a pool of worker processes forked from the driver (Linux: milliseconds to start, the library
and the plan inherited, where a LocalCluster takes seconds), or in this process when their estimated
work is below what the pool would save (:func:`choose_execution`). The driver alone writes the store
on every route.

An interrupted run (Ctrl-C, a crash, a killed driver) keeps every part written so far: a part
is written to a temporary name and renamed. A worker that dies is replaced by Dask, which
reruns its tasks; a rerun of the campaign runs only the cases the store does not hold.
"""

from __future__ import annotations

import contextlib
import hashlib
import importlib
import multiprocessing
import os
import pickle
import signal
import sys
import time
import warnings
from collections.abc import Callable, Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Literal

import numpy as np

from .._validation import FloatArray
from ..errors import ConfigError
from ..options import check_option
from .evaluate import run_cases
from .lock import store_lock
from .plan import Plan, make_plan
from .spec import CampaignSpec, load_campaign, parse_campaign
from .store import finished_cases, open_store, write_part

__all__ = [
    "CASE_COST",
    "DASK_START_COST",
    "POOL_START_COST",
    "CampaignRun",
    "Execution",
    "Progress",
    "can_fork",
    "choose_execution",
    "plan_tasks",
    "run_campaign",
    "run_serial",
    "task_cost",
    "tasks_of",
    "tune_memory",
]

#: the Dask settings of the LocalCluster a campaign starts: no statistical profiler on the workers (it
#: samples their stacks every 10 ms, CPU the cases pay for), and glibc's own malloc thresholds
#: instead of Dask's MALLOC_TRIM_THRESHOLD_=65536, which hands every freed block over 64 kB back to
#: the system: the batch kernel's arrays (MBs per task) then cost page faults each time, 8 % of a
#: task's CPU on the servo benchmark (docs/campaigns.md says how to set the same on a cluster)
LOCAL_CLUSTER_CONFIG: dict[str, Any] = {
    "distributed.worker.profile.enabled": False,
    "distributed.nanny.pre-spawn-environ.MALLOC_TRIM_THRESHOLD_": None,
}
#: what the forkserver of the LocalCluster a campaign starts imports once, before it forks each worker
#: (process start method ``forkserver`` on POSIX): the workers, and those a nanny restarts, start
#: with the library loaded instead of importing it each (a LocalCluster of 2 workers started and
#: warmed up in 11-13 s instead of 21-23 s on this machine under a load of 12 to 17)
WORKER_PRELOAD: tuple[str, ...] = ("previewctl.campaign.evaluate", "pyarrow.parquet", "scipy.signal")


@dataclass(frozen=True)
class Progress:
    """Where a running campaign is: cases stored (of ``total``), this run's rate and the time left."""

    done: int
    total: int
    ran: int
    elapsed: float
    left: float = float("nan")

    @property
    def rate(self) -> float:
        """Cases per second of this run (from its start, the start-up included)."""
        return self.ran / self.elapsed if self.elapsed > 0 else 0.0

    @property
    def eta(self) -> float:
        """Seconds left: ``left``, the driver's estimate from the cost of the tasks still to run
        (:func:`task_cost`, calibrated per design kind on the finished tasks), or at this run's rate
        without one (``inf`` before the first task)."""
        if np.isfinite(self.left):
            return self.left
        return (self.total - self.done) / self.rate if self.rate > 0 else float("inf")

    def __str__(self) -> str:
        eta = "?" if not np.isfinite(self.eta) else f"{self.eta:.0f} s"
        return f"{self.done}/{self.total} cases, {self.rate:.1f} cases/s, {eta} left"


@dataclass(frozen=True)
class CampaignRun:
    """What a call of :func:`run_campaign` did.

    Attributes
    ----------
    store : Path
    total : int
        Cases of the campaign.
    skipped : int
        Cases already in the store (not run again).
    ran : int
        Cases run and stored by this call.
    tasks : int
    elapsed : float
        Wall time of the call, s, from its start to its end (the plan, the cluster's start and the
        tasks).
    workers : int
        Dask workers, or 1 in process.
    execution : {"dask", "pool", "process", "none"}
        Where the tasks ran ("dask" also when the driver ran some while its LocalCluster started;
        "pool": on worker processes forked from this one; "none": nothing was left to run).
    start_up : float
        Seconds from the call's start to the cluster's first task (the plan, the store, the
        cluster's start, during which the driver runs tasks itself) or to the pool's start; the
        whole call in process.
    """

    store: Path
    total: int
    skipped: int
    ran: int
    tasks: int
    elapsed: float
    workers: int
    execution: str = "dask"
    start_up: float = 0.0

    @property
    def cases_per_second(self) -> float:
        return self.ran / self.elapsed if self.elapsed > 0 else 0.0


@dataclass(frozen=True, eq=False)  # its arrays have no equality to compare by
class _Run:
    """What every runner of a call's tasks takes (in this process, on the forked workers, on Dask, on
    a LocalCluster being started): the plan and its parameter rows, the store, the tasks (slowest
    first), the cases the store held before, the caller's callbacks and the call's start."""

    plan: Plan
    params: FloatArray
    root: Path
    tasks: tuple[FloatArray, ...]
    skipped: int
    t_start: float
    progress: Callable[[Progress], None] | None = None
    notify: Callable[[str], None] | None = None

    def rows_of(self, ids: FloatArray) -> FloatArray:
        """The parameter rows of the cases ``ids``."""
        return self.params[ids % self.plan.variants]

    def store(self, table: Any, ran: int, left: float) -> int:
        """Write a finished task's rows as a part and report the progress (``left``: the estimated
        seconds still to run); the cases run with them (``ran`` before)."""
        write_part(self.root, table)
        ran += table.num_rows
        if self.progress is not None:
            now = time.perf_counter() - self.t_start
            self.progress(Progress(self.skipped + ran, self.plan.cases, ran, now, left))
        return ran

    def say(self, note: str) -> None:
        if note and self.notify is not None:
            self.notify(note)

    def result(self, ran: int, workers: int, execution: str, start_up: float | None = None,
               errors: list[str] | None = None) -> CampaignRun:
        """The call's :class:`CampaignRun` (``start_up``: the whole call when not given), or the
        ``RuntimeError`` of the tasks that failed (their cases stay missing: a rerun retries them)."""
        if errors:
            raise RuntimeError(
                f"{len(errors)} of {len(self.tasks)} tasks failed (their cases are not stored; a rerun "
                f"retries them); the first: {errors[0]}"
            )
        elapsed = time.perf_counter() - self.t_start
        return CampaignRun(self.root, self.plan.cases, self.skipped, ran, len(self.tasks), elapsed, workers,
                           execution, elapsed if start_up is None else start_up)


def tasks_of(todo: FloatArray, task_size: int) -> list[FloatArray]:
    """``todo`` (sorted case ids) cut into blocks of at most ``task_size`` consecutive entries."""
    return [todo[i : i + task_size] for i in range(0, todo.size, task_size)]


def plan_tasks(plan: Plan, todo: FloatArray, task_size: int | None = None) -> list[FloatArray]:
    """``todo`` cut into tasks: blocks of ``task_size`` (any design), or per design of its
    :meth:`~.plan.Plan.task_size` (``[execution] task_size``, or by the design's kind)."""
    if task_size is not None:
        return tasks_of(todo, task_size)
    index = todo // plan.variants
    out: list[FloatArray] = []
    for d in range(len(plan.spec.designs)):
        out += tasks_of(todo[index == d], plan.task_size(d))
    return out


#: the estimated cost of a case, in seconds: a fixed part and a part per sample, by design kind (the
#: servo on this 2-core machine, CPU time of ``run_cases`` at 151 and 601 samples, tasks of 1000 cases;
#: docs/campaigns.md). Fixed designs, APC and MRAC run in one batch-kernel call per task (the noise
#: draws, the plants and the metrics are most of a fixed case's time); the self-tuning controller runs
#: one ``simulate`` per case. They order the tasks (slow ones first), start the time-left estimate
#: (which then follows the finished tasks) and decide ``execution = "auto"``.
CASE_COST: dict[str, tuple[float, float]] = {
    "preview": (6e-5, 0.15e-6),
    "apc": (5e-5, 0.3e-6),
    "mrac": (4e-5, 0.27e-6),
    "self_tuning": (8e-4, 31e-6),  # batched (adaptive.kernels.batch_self_tuning): a quarter of one by one
}
#: what a LocalCluster costs before its first task: start the workers, import and warm up (1-7 s here,
#: with the load of the shared machine); where there is no pool of forked workers, ``execution =
#: "auto"`` runs in this process when the estimated work is smaller than what the workers would save
DASK_START_COST = 4.0
#: what a pool of worker processes forked from the driver costs before its first task and in all
#: beyond the cases (the forks of a process that has the library loaded and the plan laid out: 5-15 ms
#: each here; the rows pickled back, 1-3 ms a task); ``execution = "auto"`` runs in this process when
#: the estimated work is smaller than what the workers would save over it
POOL_START_COST = 0.05
#: pools the pool route lets break (a worker lost) before it runs each lost task alone
POOL_RESTARTS = 3
#: glibc's malloc settings of the processes a sweep owns (``mallopt``: ``M_MMAP_THRESHOLD``,
#: ``M_TRIM_THRESHOLD``, ``M_MMAP_MAX``): arrays up to 32 MB from the heap, and up to 256 MB of freed
#: heap kept, where the defaults map and unmap the batch kernel's large arrays on every call (fresh
#: pages, each a page fault: 25-30 % of a task's CPU as system time on the long benchmark campaign,
#: 8-13 % after); and no array mapped on its own at all (``M_MMAP_MAX = 0``: the largest ones, over the
#: 32 MB glibc lets the threshold reach, were still mapped afresh for each task of 1024 cases of 1501
#: samples; from the heap, reused: on 8000 such cases in process 0.18-0.21 s of system time instead of
#: 0.48-0.52 s, 87000 page faults instead of 204000, the peak memory 497 MB instead of 439 MB); the
#: reason of :data:`LOCAL_CLUSTER_CONFIG`'s malloc setting, for the forked workers and the command
MALLOC_SETTINGS: dict[int, int] = {-3: 32 << 20, -1: 256 << 20, -4: 0}
#: whether numpy asks the kernel for transparent huge pages for its large arrays (``madvise``) in the
#: processes a sweep owns: not. Where the kernel then compacts memory to find them (``defrag`` =
#: ``madvise``, as on this machine), each first touch of a fresh 2 MB page costs far more than the 512
#: small pages it replaces: on the long benchmark campaign 1.7-1.9 s of system time of the 2 forked
#: workers' 6.7 s of CPU (0.9 s without), 1.0 s of the 6.0 s in process (0.7 s without), the user time
#: the same; the batch kernel's arrays over 32 MB (mapped afresh for each task) are the pages concerned
NUMPY_HUGEPAGES = False
#: what one more task at once must gain, in cores, for the pool to keep it (see ``_Width``)
POOL_WIDTH_GAIN = 0.25
#: tasks run at a lower width before the pool tries one more at once again
POOL_WIDTH_PROBE = 16
#: seconds between two checks, in a pool worker, that the driver that forked it still lives
POOL_WATCH_EVERY = 0.25
#: the GIL's switch interval (s) while the driver runs tasks beside the start of its LocalCluster
OVERLAP_SWITCH_INTERVAL = 1e-4
#: how ``run_campaign`` runs the tasks: on Dask, on a pool of worker processes forked from this one, in
#: this process, or chosen by the estimated work
Execution = Literal["auto", "dask", "pool", "process"]


def task_cost(plan: Plan, ids: FloatArray) -> float:
    """The estimated seconds of the task ``ids`` on one core (:data:`CASE_COST`; one design per task
    under ``task_size = "auto"``, else per case)."""
    designs = np.asarray(ids) // plan.variants
    total = 0.0
    for d, count in zip(*np.unique(designs, return_counts=True), strict=True):
        fixed, per_sample = CASE_COST.get(plan.spec.designs[int(d)].kind, CASE_COST["apc"])
        total += float(count) * (fixed + per_sample * plan.steps)
    return total


def _kind(plan: Plan, ids: FloatArray) -> str:
    return plan.spec.designs[int(ids[0]) // plan.variants].kind


class _Clock:
    """The time left: the estimated cost of the tasks still to run, each kind's estimate scaled by
    what its finished tasks took (their measured seconds over their estimates), over the workers."""

    def __init__(
        self, plan: Plan, tasks: list[FloatArray], workers: int, seen: dict[str, list[float]] | None = None
    ) -> None:
        self.plan, self.workers = plan, max(1, workers)
        self.left = {int(t[0]): (_kind(plan, t), task_cost(plan, t)) for t in tasks}
        self.seen: dict[str, list[float]] = {k: list(v) for k, v in (seen or {}).items()}

    def finished(self, first: int, seconds: float) -> float:
        kind, cost = self.left.pop(first, ("apc", 0.0))
        acc = self.seen.setdefault(kind, [0.0, 0.0])
        acc[0] += seconds
        acc[1] += cost
        every = [sum(v[0] for v in self.seen.values()), sum(v[1] for v in self.seen.values())]
        total = 0.0
        for k, c in self.left.values():
            done, est = self.seen.get(k, every)
            total += c * (done / est if est > 0 else 1.0)
        return total / self.workers


def choose_execution(plan: Plan, tasks: list[FloatArray], workers: int) -> tuple[str, float]:
    """Where ``execution = "auto"`` runs ``tasks`` on this machine's ``workers`` cores, and their
    estimated work on one core (s, :func:`task_cost`).

    ``"pool"`` (worker processes forked from this one, where the system forks: :func:`can_fork`) unless
    the estimated work is below what they would save over this process (``work (1 - 1 / workers) <
    POOL_START_COST``); without a fork, ``"dask"`` (a LocalCluster) unless ``work (1 - 1 / workers) <
    DASK_START_COST``; else ``"process"``. One core: ``"process"``.
    """
    work = sum(task_cost(plan, t) for t in tasks)
    parallel, start = ("pool", POOL_START_COST) if can_fork() else ("dask", DASK_START_COST)
    if workers <= 1 or len(tasks) <= 1 or work * (1.0 - 1.0 / workers) < start:
        return "process", work
    return parallel, work


def can_fork() -> bool:
    """Whether the pool route is there: Linux, whose ``fork`` copies the driver's loaded library and
    plan to each worker in milliseconds (elsewhere a fork of a process with threads may deadlock)."""
    return sys.platform.startswith("linux") and "fork" in multiprocessing.get_all_start_methods()


def _spec(campaign: CampaignSpec | Mapping[str, Any] | str | Path) -> CampaignSpec:
    if isinstance(campaign, CampaignSpec):
        return campaign
    if isinstance(campaign, str | Path):
        return load_campaign(campaign)
    return parse_campaign(campaign)


def connect(scheduler: str | None, n_workers: int | None, processes: bool, timeout: float) -> tuple[Any, Any]:
    """A client of the cluster at ``scheduler``, or of a new LocalCluster (returned to be closed)."""
    from distributed import Client, LocalCluster

    if scheduler is not None:
        try:
            return Client(scheduler, timeout=timeout), None
        except (OSError, TimeoutError) as exc:
            raise ConnectionError(
                f"no Dask scheduler answers at {scheduler} within {timeout:g} s ({type(exc).__name__}); "
                "check the address (tcp://host:8786) and that the scheduler runs, or leave --scheduler out "
                "for a LocalCluster on this machine"
            ) from None
    import dask

    workers = n_workers or os.cpu_count() or 1
    # SIGINT blocked in this thread while the cluster starts: the cluster's event-loop thread, born
    # here, inherits the mask, so that the kernel hands a Ctrl-C to the main thread. (A mask does not
    # survive the spawn of the forkserver: its workers ignore SIGINT through _start_forkserver.)
    masked = signal.pthread_sigmask(signal.SIG_BLOCK, {signal.SIGINT})
    config = _cluster_config()
    try:
        with dask.config.set(config):
            if processes and config.get("distributed.worker.multiprocessing-method") == "forkserver":
                _preload_forkserver()
            cluster = LocalCluster(
                n_workers=workers,
                threads_per_worker=1,
                processes=processes,
                dashboard_address=":0",
                silence_logs=40,
            )
    finally:
        signal.pthread_sigmask(signal.SIG_SETMASK, masked)
    client = Client(cluster)
    client.register_plugin(_quiet_on_ctrl_c(), name="previewctl-quiet-on-ctrl-c")
    return client, cluster


def _cluster_config() -> dict[str, Any]:
    """The dask configuration of the LocalCluster a campaign starts (forkserver where there is one)."""
    config = dict(LOCAL_CLUSTER_CONFIG)
    if "forkserver" in multiprocessing.get_all_start_methods():
        config["distributed.worker.multiprocessing-method"] = "forkserver"
    return config


def _start_forkserver() -> None:
    """Start multiprocessing's forkserver (importing :data:`WORKER_PRELOAD`) with SIGINT ignored.

    Called in the main thread before the LocalCluster starts in its own thread. A Ctrl-C to the
    terminal's process group reaches every process of the campaign. The forkserver imports the
    library for seconds before it installs its own handlers, and a signal mask does not survive its
    spawn, so it would die of that Ctrl-C with a traceback, and the worker it was about to fork with
    it (seen as the nanny's "Failed to start process"; on a slow machine the cluster's start then
    hung for over a minute). An ignored SIGINT is kept across ``exec``: the forkserver, and every
    worker it forks, ignore it from birth. The driver's own handler is restored at once (the spawn
    takes milliseconds; a Ctrl-C inside them is lost). Does nothing outside the main thread, or
    where there is no forkserver, or when it already runs.
    """
    import threading

    config = _cluster_config()
    if config.get("distributed.worker.multiprocessing-method") != "forkserver":
        return
    if threading.current_thread() is not threading.main_thread():
        return
    import multiprocessing.forkserver as forkserver

    import dask
    import distributed  # noqa: F401 - its defaults in dask's config first, or the set below would hide them

    with dask.config.set(config):
        _preload_forkserver()
    previous = signal.signal(signal.SIGINT, signal.SIG_IGN)
    try:
        forkserver.ensure_running()
    finally:
        signal.signal(signal.SIGINT, previous)


def _preload_forkserver() -> None:
    """Add :data:`WORKER_PRELOAD` to the modules the forkserver imports (once, before it starts)."""
    import multiprocessing.forkserver as forkserver

    from distributed.utils import get_mp_context

    ctx = get_mp_context()  # under "forkserver": sets distributed's own preload list first
    listed = list(getattr(forkserver._forkserver, "_preload_modules", None) or [])
    ctx.set_forkserver_preload(list(dict.fromkeys([*listed, *WORKER_PRELOAD])))


def _quiet_on_ctrl_c() -> Any:
    """A worker plugin of the LocalCluster a campaign starts: its worker processes ignore SIGINT.

    They share the terminal's process group with the driver, so Ctrl-C reaches them too, and each
    would print a KeyboardInterrupt traceback; the driver alone handles it (it cancels the tasks and
    closes the cluster, which stops the workers). Registered with the scheduler, the plugin also
    reaches the workers a nanny restarts. (The workers a campaign's forkserver forks are born with
    SIGINT ignored, see :func:`_start_forkserver`; the plugin covers the other start methods.)
    """
    from distributed import WorkerPlugin

    class QuietOnCtrlC(WorkerPlugin):
        def setup(self, worker: Any) -> None:
            import signal
            import threading

            if threading.current_thread() is threading.main_thread():
                signal.signal(signal.SIGINT, signal.SIG_IGN)

    return QuietOnCtrlC()


def run_campaign(
    campaign: CampaignSpec | Mapping[str, Any] | str | Path,
    store: str | Path,
    *,
    scheduler: str | None = None,
    client: Any = None,
    n_workers: int | None = None,
    processes: bool = True,
    task_size: int | None = None,
    fresh: bool = False,
    progress: Callable[[Progress], None] | None = None,
    timeout: float = 10.0,
    wait_workers: float = 60.0,
    notify: Callable[[str], None] | None = None,
    execution: Execution = "auto",
) -> CampaignRun:
    """Run the cases of ``campaign`` the store does not hold yet, on Dask, writing Parquet parts.

    Parameters
    ----------
    campaign : CampaignSpec, dict or path
        A checked description, the dict of one (as read from TOML), or a TOML file.
    store : path
        The store directory (created; a store of this campaign is resumed).
    scheduler : str, optional
        The address of a running Dask scheduler (``tcp://host:8786``); by default a
        ``LocalCluster`` of ``n_workers`` processes is started (and closed at the end).
    client : distributed.Client, optional
        An existing client to use instead (not closed).
    n_workers : int, optional
        Workers of the LocalCluster (default: the machine's cores).
    processes : bool
        LocalCluster workers as processes (default) or threads in this process.
    task_size : int, optional
        Cases per task (default ``[execution] task_size``; ``"auto"`` there: per design,
        :meth:`~.plan.Plan.task_size`).
    fresh : bool
        Delete the store's rows first and run every case.
    progress : callable, optional
        Called with a :class:`Progress` after each stored task.
    timeout : float
        Seconds to wait for the scheduler at ``scheduler``.
    wait_workers : float
        Seconds to wait for a first worker on a cluster that has none yet (``scheduler`` or
        ``client``): a scheduler started before its workers is waited for, not an error.
    notify : callable, optional
        Called with a one-line note when the run does something the user should know of
        (waiting for workers, a stale lock taken over, a damaged part moved aside, the choice of
        ``execution = "auto"``).
    execution : {"auto", "dask", "pool", "process"}
        ``"dask"``: on the cluster; ``"pool"``: on ``n_workers`` (default: the cores) worker
        processes forked from this one (Linux), the store written here; ``"process"``: every task in
        this process, one after the other (no Dask); ``"auto"`` (the default): on Dask when a
        ``scheduler``, ``client`` or ``n_workers`` is given, else by :func:`choose_execution` (the
        pool, or this process when the estimated work is below what the pool would save).

    Returns
    -------
    CampaignRun

    Raises
    ------
    ConfigError
        A bad description, a design that fails on the nominal model, a drawn plant that is not
        physical, a campaign too large (:class:`~.guards.CampaignSizeError`), a store of another
        campaign or version, a store another sweep holds (:class:`~.lock.StoreLocked`), or
        ``execution="pool"`` where the system does not fork (:func:`can_fork`).
    ConnectionError
        No scheduler answers at ``scheduler`` within ``timeout``, or it has no worker after
        ``wait_workers`` seconds.
    RuntimeError
        Tasks failed (their cases are not stored; a rerun retries them).
    """
    check_option("execution", execution, Execution)
    if execution == "pool" and not can_fork():
        raise ConfigError(
            f"execution: 'pool' forks worker processes, which needs Linux (this is {sys.platform}); "
            "use 'dask' or 'process'"
        )
    t_start = time.perf_counter()
    spec = _spec(campaign)
    plan, params = make_plan(spec)
    info = {
        "fingerprint": spec.fingerprint,
        "name": spec.name,
        "cases": plan.cases,
        "variants": plan.variants,
        "designs": [d.label for d in spec.designs],
        "columns": list(plan.columns),
        "description": spec.raw,
    }
    with store_lock(Path(store), notify=notify):
        root = open_store(store, info, fresh=fresh, notify=notify)
        done = finished_cases(root)
        todo = np.setdiff1d(np.arange(plan.cases, dtype=np.int64), done)
        # the slow tasks first: the last ones to finish are then short, and the cores stay busy
        tasks = sorted(plan_tasks(plan, todo, task_size), key=lambda t: -task_cost(plan, t))
        if not tasks:
            return CampaignRun(root, plan.cases, int(done.size), 0, 0, 0.0, 0, "none")
        cores = os.cpu_count() or 1
        if execution == "auto":
            if client is not None or scheduler is not None or n_workers is not None:
                execution = "dask"  # a cluster named or sized by the caller
            else:
                execution, work = choose_execution(plan, tasks, cores)  # type: ignore[assignment]
                if notify is not None:
                    below = (
                        f"below the ~{POOL_START_COST:g} s a pool of worker processes costs"
                        if can_fork()
                        else f"below the ~{DASK_START_COST:g} s a LocalCluster takes to start"
                    )
                    where = {
                        "process": f"in this process ({below})",
                        "pool": f"on {cores} worker processes forked from this one",
                        "dask": f"on a LocalCluster of {cores} workers",
                    }[execution]
                    notify(f"about {work:.3g} s of work on one core: running {where}")
        run = _Run(plan, params, root, tuple(tasks), int(done.size), t_start, progress, notify)
        if execution == "process" or (execution == "pool" and (n_workers or cores) <= 1):
            return run.result(_run_here(run, list(tasks), 0, _Clock(plan, tasks, 1)), 1, "process")
        if execution == "pool":
            return _run_pool(run, n_workers or cores)
        if client is not None or scheduler is not None:  # a cluster that is there (or is being started)
            if client is None:
                client = connect(scheduler, n_workers, processes, timeout)[0]
            try:
                _wait_for_workers(client, scheduler, wait_workers, notify)
                client.run(_warm_up)  # the imports of a fresh worker are start-up, not the tasks' time
                return _run(client, run, list(tasks), 0)
            finally:
                if scheduler is not None:
                    client.close()
        return _run_starting(run, n_workers, processes)


def _start_local(n_workers: int | None, processes: bool) -> tuple[Any, Any]:
    """A new LocalCluster and its client, its workers warmed up (run in a thread by the driver)."""
    client, own = connect(None, n_workers, processes, 10.0)
    try:
        client.run(_warm_up)
    except BaseException:
        client.close()
        own.close()
        raise
    return client, own


def _run_starting(run: _Run, n_workers: int | None, processes: bool) -> CampaignRun:
    """On a LocalCluster this call starts: while it starts (seconds: its workers import the library),
    the driver runs the first tasks (the slowest) itself, then hands the rest to the workers."""
    from concurrent.futures import ThreadPoolExecutor

    queue = list(run.tasks)
    if processes:
        _start_forkserver()
    pool = ThreadPoolExecutor(1, thread_name_prefix="previewctl-cluster-start")
    starting = pool.submit(_start_local, n_workers, processes)
    clock = _Clock(run.plan, queue, 1)
    # the cluster's scheduler and nannies run on an event loop in this process: switching the GIL
    # every 0.1 ms instead of 5 keeps the tasks here from starving it (the convoy of a CPU-bound thread)
    switch = sys.getswitchinterval()
    sys.setswitchinterval(OVERLAP_SWITCH_INTERVAL)
    try:
        ran = _run_here(run, queue, 0, clock, stop=starting.done)
        sys.setswitchinterval(switch)
        client, own = starting.result()
    except BaseException:
        sys.setswitchinterval(switch)
        pool.shutdown(wait=True)  # a Ctrl-C while the cluster starts: close it once it is there
        if starting.exception() is None:
            client, own = starting.result()
            client.close()
            own.close()
        raise
    pool.shutdown(wait=False)
    try:
        if not queue:
            return run.result(ran, 1, "process")
        return _run(client, run, queue, ran, clock.seen)
    finally:
        client.close()
        own.close()


def _run_here(
    run: _Run, queue: list[FloatArray], ran: int, clock: _Clock, stop: Callable[[], bool] | None = None
) -> int:
    """Run tasks from the front of ``queue`` in this process, each stored as it finishes, until the
    queue is empty or ``stop()`` says so; the cases run (with ``ran`` before)."""
    while queue and not (stop is not None and stop()):
        ids = queue.pop(0)
        t0 = time.perf_counter()
        table = run_cases(run.plan, ids, run.rows_of(ids))
        ran = run.store(table, ran, clock.finished(int(ids[0]), time.perf_counter() - t0))
    return ran


#: what a pool worker runs its tasks with: the plan and the parameter rows of the driver that forked it
_POOL: dict[str, Any] = {}


def tune_memory() -> bool:
    """Set :data:`MALLOC_SETTINGS` (glibc on Linux; elsewhere nothing) and :data:`NUMPY_HUGEPAGES` in
    this process; whether the malloc settings took.

    For a process that runs campaign tasks and nothing else: a pool worker, the ``previewctl sweep``
    command. It keeps up to 256 MB of freed memory for reuse instead of returning it to the system.
    """
    if not sys.platform.startswith("linux"):
        return False
    for where in ("numpy._core.multiarray", "numpy.core.multiarray"):  # numpy 2, numpy 1
        with contextlib.suppress(ImportError, AttributeError):
            importlib.import_module(where)._set_madvise_hugepage(NUMPY_HUGEPAGES)
            break
    import ctypes

    try:
        mallopt = ctypes.CDLL(None).mallopt
    except (OSError, AttributeError):  # pragma: no cover - a libc without mallopt
        return False
    return all(mallopt(option, value) == 1 for option, value in MALLOC_SETTINGS.items())


def _pool_init(plan: Plan, params: FloatArray, driver: int) -> None:
    """A pool worker's start: the plan and parameters (inherited through the fork, not pickled),
    SIGINT ignored (a terminal's Ctrl-C reaches the whole process group: the driver alone handles it),
    :func:`tune_memory`, and a watch that ends the worker once the driver that forked it is gone (a
    killed driver leaves no orphan behind)."""
    import threading

    signal.signal(signal.SIGINT, signal.SIG_IGN)
    signal.pthread_sigmask(signal.SIG_UNBLOCK, {signal.SIGINT})
    _POOL.update(plan=plan, params=params)
    tune_memory()

    def watch() -> None:
        while os.getppid() == driver:
            time.sleep(POOL_WATCH_EVERY)
        os._exit(1)

    threading.Thread(target=watch, name="previewctl-watch-driver", daemon=True).start()


def _pool_task(case_ids: FloatArray) -> tuple[Any, float, float]:
    """A task in a pool worker: its rows, the seconds they took and the worker's CPU seconds in them."""
    plan, params = _POOL["plan"], _POOL["params"]
    t0, c0 = time.perf_counter(), time.process_time()
    table = run_cases(plan, case_ids, params[case_ids % plan.variants])
    return table, time.perf_counter() - t0, time.process_time() - c0


class _Width:
    """How many tasks the pool runs at once: all its workers while each gets its core, fewer while the
    machine's other jobs leave them less (a shared machine: two workers on one core's worth each take
    longer than one worker alone, their caches thrashed: 26 % more CPU on the long benchmark campaign).

    The cores the running tasks got are their CPU seconds over their wall seconds times the tasks at
    once, over the last ``2 x width`` tasks: below ``width - 1 + POOL_WIDTH_GAIN``, one task fewer at
    once; after ``POOL_WIDTH_PROBE`` tasks at a lower width, one more again, to see whether the cores
    came back.
    """

    def __init__(self, workers: int) -> None:
        self.workers = self.now = workers
        self.seen: list[tuple[float, float]] = []

    def finished(self, seconds: float, cpu: float) -> str:
        """Take a finished task's wall and CPU seconds; a note when the width changes, else ``""``."""
        self.seen.append((seconds, cpu))
        window = self.seen[-2 * self.now :]
        if self.now > 1 and len(window) >= 2 * self.now:
            got = self.now * sum(c for _, c in window) / max(sum(w for w, _ in window), 1e-9)
            if got < self.now - 1 + POOL_WIDTH_GAIN:
                self.now, self.seen = self.now - 1, []
                return (f"the workers got {got:.2f} cores of the {self.workers} (other jobs): "
                        f"{self.now} task{'s' if self.now > 1 else ''} at once")
        if self.now < self.workers and len(self.seen) >= POOL_WIDTH_PROBE:
            self.now, self.seen = self.now + 1, []
        return ""


def _start_pool(plan: Plan, params: FloatArray, workers: int) -> Any:
    """A pool of ``workers`` processes forked from this one, each with the plan, SIGINT ignored from
    birth (blocked here while they fork: the mask is inherited, the worker then ignores and unblocks it)."""
    from concurrent.futures import ProcessPoolExecutor

    ctx = multiprocessing.get_context("fork")
    init = (plan, params, os.getpid())
    return ProcessPoolExecutor(workers, mp_context=ctx, initializer=_pool_init, initargs=init)


def _feed(pool: Any, queue: list[FloatArray], running: dict[Any, FloatArray], lost: list[FloatArray],
          width: int) -> None:
    """Hand tasks from the front of ``queue`` to ``pool`` until ``width`` run at once; a pool that broke
    takes no more, and the task it refused and the rest of the queue wait (``lost``) for a new one."""
    from concurrent.futures.process import BrokenProcessPool

    while queue and len(running) < width:
        ids = queue.pop(0)
        try:
            running[pool.submit(_pool_task, ids)] = ids
        except BrokenProcessPool:  # a worker died already
            lost.append(ids)
            lost.extend(queue)
            queue.clear()


def _stop_pool(pool: Any) -> None:
    """End a pool now: its workers killed (a task cannot be cancelled while it runs), then shut down."""
    for proc in list((getattr(pool, "_processes", None) or {}).values()):
        if proc.is_alive():
            proc.kill()
    pool.shutdown(wait=True, cancel_futures=True)


def _before_fork(run: _Run) -> None:
    """What the driver does once before it forks its workers, so that they inherit it instead of each
    doing it again: the compiled step of the fixed designs loaded (numba's import and the cache's load,
    0.3-0.5 s of CPU per process here; its compilation, with a cold cache, 1-2 s), when a task will
    run it, and the driver's objects moved out of the collector's reach (``gc.freeze``: a collection
    in a worker would otherwise write to every inherited object, each write a page copied)."""
    import gc

    from ..simulation import PlantBatch, simulate_batch
    from ..simulation.batch import COMPILED_FROM
    from ..simulation.kernels import numba_installed

    plan = run.plan
    compiled = [
        d for d in {int(t[0]) // plan.variants for t in run.tasks if t.size * plan.steps >= COMPILED_FROM}
        if plan.spec.designs[d].kind == "preview" and plan.spec.designs[d].on == "nominal"
    ]
    if compiled and numba_installed() and not plan.spec.saturation:
        nominal = plan.nominal
        batch = PlantBatch.from_systems([nominal, nominal])
        # the same compiled function and argument types as a task's (any size loads them); a warm-up
        # only: whatever fails here fails (and is reported) in the tasks
        with contextlib.suppress(Exception):
            simulate_batch(batch, plan.designs[min(compiled)], np.zeros((4, nominal.p)), kernel="numba")
    # no gc.collect() first (0.1-0.15 s here once numba is loaded): what garbage is frozen with the rest
    # is freed after the pool, when the driver unfreezes (_run_pool)
    gc.freeze()


def _in_flight(width: int, workers: int) -> int:
    """Tasks handed to a pool of ``workers`` at once: ``width``, and one more waiting in the pool's
    queue while every worker runs one (a worker that finishes takes it at once, without waiting for
    the driver to store the rows it sent: a part's write and fsyncs take 10-40 ms here)."""
    return width + 1 if width >= workers else width


def _run_pool(run: _Run, workers: int) -> CampaignRun:
    """The tasks on a pool of ``workers`` processes forked from this one (:func:`_pools`), the driver
    prepared for the forks first (:func:`_before_fork`)."""
    import gc

    _before_fork(run)
    try:
        return _pools(run, workers)
    finally:
        gc.unfreeze()


def _pools(run: _Run, workers: int) -> CampaignRun:
    """The tasks on a pool of ``workers`` processes forked from this one, each task's rows stored by
    the driver as they come back (the store is written here only, as on Dask).

    A worker that dies breaks the pool: the tasks whose rows have not come back run again on a new
    pool, so no case is lost or stored twice; after :data:`POOL_RESTARTS` broken pools each of them
    runs alone on a pool of one worker, and one whose worker dies again fails (its cases stay
    missing, as a task that raises). Ctrl-C kills the workers and keeps the parts stored so far.
    """
    from concurrent.futures import FIRST_COMPLETED, wait
    from concurrent.futures.process import BrokenProcessPool

    plan = run.plan
    ran, breaks = 0, 0
    clock = _Clock(plan, list(run.tasks), workers)
    pending, errors = list(run.tasks), []
    start_up = -1.0
    width = _Width(workers)
    while pending:
        # after POOL_RESTARTS broken pools, each lost task runs alone on a pool of one worker: one that
        # kills its worker every time then fails by itself, and the others are stored
        alone = breaks >= POOL_RESTARTS
        size = 1 if alone else workers
        queue = pending[:1] if alone else list(pending)
        pool: Any = None
        lost: list[FloatArray] = []
        running: dict[Any, FloatArray] = {}

        try:  # whatever stops the driver (Ctrl-C, a failed write) stops the workers too
            masked = signal.pthread_sigmask(signal.SIG_BLOCK, {signal.SIGINT})
            try:
                with warnings.catch_warnings():
                    # Python 3.12+ warns of a fork in a process with threads: the driver's are Arrow's
                    # own pool (which Arrow starts again in a forked child), none of Python's
                    warnings.filterwarnings("ignore", r".*multi-threaded, use of fork", DeprecationWarning)
                    pool = _start_pool(plan, run.params, size)
                    _feed(pool, queue, running, lost, _in_flight(1 if alone else width.now, size))
            finally:
                signal.pthread_sigmask(signal.SIG_SETMASK, masked)
            if start_up < 0:
                start_up = time.perf_counter() - run.t_start
            while running:
                done, _ = wait(running, return_when=FIRST_COMPLETED)
                back: list[tuple[FloatArray, Any, float]] = []
                for fut in done:
                    ids = running.pop(fut)
                    try:
                        table, seconds, cpu = fut.result()
                    except BrokenProcessPool:  # a worker died: this task runs again on a new pool
                        if alone:
                            first = int(ids[0])
                            errors.append(f"its worker process died running it (the task of case {first})")
                        else:
                            lost.append(ids)
                        continue
                    except Exception as exc:  # a task that raised: its cases stay missing, the rest goes on
                        errors.append(f"{type(exc).__name__}: {exc}")
                        continue
                    run.say(width.finished(seconds, cpu))
                    back.append((ids, table, seconds))
                # the next tasks first, then the parts: the workers compute while the driver writes
                _feed(pool, queue, running, lost, _in_flight(1 if alone else width.now, size))
                for ids, table, seconds in back:
                    ran = run.store(table, ran, clock.finished(int(ids[0]), seconds))
        except BaseException:
            if pool is not None:
                _stop_pool(pool)
            raise
        pool.shutdown(wait=True)
        if alone:
            if lost:  # the pool of one broke before it took the task
                errors.append(f"its worker process died before it ran (the task of case {int(lost[0][0])})")
            pending = pending[1:]
        elif lost:
            breaks += 1
            pending = sorted(lost, key=lambda t: -task_cost(plan, t))
            run.say(f"a worker process died: {len(pending)} tasks run again on a new pool")
        else:
            pending = []
    return run.result(ran, workers, "pool", start_up, errors)


def _wait_for_workers(
    client: Any, scheduler: str | None, wait: float, notify: Callable[[str], None] | None
) -> None:
    """Return once the cluster has a worker; ``ConnectionError`` after ``wait`` seconds without one."""
    if client.scheduler_info().get("workers"):
        return
    where = scheduler or (getattr(client, "scheduler", None) and client.scheduler.address) or "the cluster"
    if notify is not None:
        notify(f"waiting up to {wait:g} s for a worker at {where}")
    try:
        client.wait_for_workers(1, timeout=wait)
    except TimeoutError:
        raise ConnectionError(
            f"the Dask scheduler at {where} has no worker after {wait:g} s; start workers "
            f"(dask worker {where} --nthreads 1) or wait longer (--wait-workers)"
        ) from None


def _warm_up() -> None:
    """Import on a worker what a task uses (pyarrow, the kernels, scipy.signal: 3 s on a loaded core)."""
    import pyarrow  # noqa: F401
    import scipy.signal  # noqa: F401

    from . import evaluate  # noqa: F401


#: the plans a worker process has unpickled, by digest (a worker runs the tasks of one campaign: a few)
_PLANS: dict[str, Plan] = {}


def _run_task(blob: bytes, digest: str, case_ids: FloatArray, params: FloatArray) -> tuple[Any, float]:
    """A task on a worker: the plan travels pickled with the task and is unpickled once per worker.

    Nothing a task needs is held by a worker beforehand (no scattered data), so the loss of
    every worker at once only makes the scheduler run the lost tasks again on the workers that
    come back.
    """
    plan = _PLANS.get(digest)
    if plan is None:
        if len(_PLANS) > 4:
            _PLANS.clear()
        plan = _PLANS[digest] = pickle.loads(blob)
    t0 = time.perf_counter()
    table = run_cases(plan, case_ids, params)
    return table, time.perf_counter() - t0


def _run(
    client: Any, run: _Run, tasks: list[FloatArray], ran: int, seen: dict[str, list[float]] | None = None
) -> CampaignRun:
    """The ``tasks`` (of ``run.tasks``) on the cluster of ``client``, each stored as it finishes (``ran``
    cases before them in this call; ``seen``: the costs of the tasks run here before)."""
    from distributed import as_completed

    plan = run.plan

    workers = len(client.scheduler_info().get("workers", {}))
    # the plan goes with every task (10 kB pickled for a servo campaign, less than a task's parameter
    # rows): a scattered copy would live on the workers only and die with them all
    blob = pickle.dumps(plan, protocol=pickle.HIGHEST_PROTOCOL)
    digest = hashlib.sha256(blob).hexdigest()[:16]
    clock = _Clock(plan, tasks, workers, seen)
    start_up = time.perf_counter() - run.t_start
    futures = [
        client.submit(
            _run_task,
            blob,
            digest,
            ids,
            run.rows_of(ids),
            pure=False,
            key=f"previewctl-campaign-{plan.spec.fingerprint}-{int(ids[0])}-{os.getpid()}",
        )
        for ids in tasks
    ]
    errors: list[str] = []
    try:
        for fut in as_completed(futures, loop=client.loop):  # not default_client()'s loop
            try:
                table, seconds = fut.result()
            except Exception as exc:  # a task that raised: its cases stay missing, the rest goes on
                errors.append(f"{type(exc).__name__}: {exc}")
                continue
            fut.release()
            ran = run.store(table, ran, clock.finished(int(table.column("case_id")[0].as_py()), seconds))
    except BaseException:
        client.cancel(futures)
        raise
    return run.result(ran, workers, "dask", start_up, errors)


def run_serial(
    campaign: CampaignSpec | Mapping[str, Any] | str | Path, *, task_size: int | None = None
) -> Any:
    """Every case of ``campaign`` in this process, task by task, without Dask or a store.

    The rows (a ``pyarrow.Table`` sorted by ``case_id``) are those :func:`run_campaign` stores:
    the same tasks run by the same :func:`~.evaluate.run_cases`; for notebooks, small
    campaigns and as the serial baseline of ``benchmarks/bench_campaign.py``.
    """
    import pyarrow as pa

    spec = _spec(campaign)
    plan, params = make_plan(spec)
    tasks = plan_tasks(plan, np.arange(plan.cases, dtype=np.int64), task_size)
    return pa.concat_tables([run_cases(plan, ids, params[ids % plan.variants]) for ids in tasks])
