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
tasks on a pool of worker processes forked from the driver (:mod:`.pool`; Linux: milliseconds to
start, the library and the plan inherited, where a LocalCluster takes seconds), or in this process
when their estimated work is below what the pool would save (:func:`choose_execution`, by the tasks'
estimated cost, :mod:`.tasks`). The driver alone writes the store on every route. The workers of the
forked pool and of the LocalCluster a campaign starts run with the memory settings of
:mod:`.memory` (:func:`~.memory.tune_memory`).

An interrupted run (Ctrl-C, a crash, a killed driver) keeps every part written so far: a part
is written to a temporary name and renamed. A worker that dies is replaced by Dask, which
reruns its tasks; a rerun of the campaign runs only the cases the store does not hold.
"""

from __future__ import annotations

import hashlib
import multiprocessing
import os
import pickle
import signal
import sys
import time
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
from .memory import memory_plugin, tune_memory
from .plan import Plan, make_plan
from .pool import POOL_START_COST, can_fork, run_pool
from .spec import CampaignSpec, load_campaign, parse_campaign
from .store import finished_cases, open_store, write_part
from .tasks import CASE_COST, _Clock, plan_tasks, task_cost

# CASE_COST, POOL_START_COST, can_fork, plan_tasks, task_cost and tune_memory live in .tasks, .pool and
# .memory; they stay importable from here, where the command, the tests and the benchmarks read them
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


#: what a LocalCluster costs before its first task: start the workers, import and warm up (1-7 s here,
#: with the load of the shared machine); where there is no pool of forked workers, ``execution =
#: "auto"`` runs in this process when the estimated work is smaller than what the workers would save
DASK_START_COST = 4.0
#: the GIL's switch interval (s) while the driver runs tasks beside the start of its LocalCluster
OVERLAP_SWITCH_INTERVAL = 1e-4
#: how ``run_campaign`` runs the tasks: on Dask, on a pool of worker processes forked from this one, in
#: this process, or chosen by the estimated work
Execution = Literal["auto", "dask", "pool", "process"]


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
    if processes:  # thread workers would tune this process, the caller's
        _tune_workers(client)
    return client, cluster


def _tune_workers(client: Any) -> None:
    """Register :func:`~.memory.memory_plugin` on the LocalCluster a campaign starts: its workers, and
    those a nanny restarts, run :func:`~.memory.tune_memory` as the forked pool's workers do. Not on a
    cluster named by the caller (``scheduler``, ``client``): its workers are the user's, see
    docs/campaigns.md."""
    client.register_plugin(memory_plugin(), name="previewctl-tune-memory")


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
            workers = n_workers or cores
            ran, start_up, errors = run_pool(run, workers)
            return run.result(ran, workers, "pool", start_up, errors)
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
