"""Campaign tasks on a pool of worker processes forked from the driver (Linux).

A fork of a driver that has the library loaded and the plan laid out starts a worker in milliseconds
(a LocalCluster takes seconds): each worker inherits the plan and the parameter rows, ignores SIGINT
(the driver alone handles Ctrl-C), runs :func:`~.memory.tune_memory` and ends itself once the driver
that forked it is gone. The driver hands out the tasks (slowest first), stores each task's rows as a
part as they come back (the store is written by the driver only, as on Dask), runs fewer tasks at once
while the machine's other jobs leave the workers less than a core each (``_Width``), and runs the
tasks of a pool that broke (a worker lost) again on a new one, so that no case is lost or stored
twice.
"""

from __future__ import annotations

import contextlib
import multiprocessing
import os
import signal
import sys
import time
import warnings
from typing import Any, Protocol

import numpy as np

from .._validation import FloatArray
from .evaluate import run_cases
from .memory import tune_memory
from .plan import Plan
from .tasks import _Clock, task_cost

__all__ = ["POOL_START_COST", "PoolRun", "can_fork", "run_pool"]

#: what a pool of worker processes forked from the driver costs before its first task and in all
#: beyond the cases (the forks of a process that has the library loaded and the plan laid out: 5-15 ms
#: each here; the rows pickled back, 1-3 ms a task); ``execution = "auto"`` runs in this process when
#: the estimated work is smaller than what the workers would save over it
POOL_START_COST = 0.05
#: pools the pool route lets break (a worker lost) before it runs each lost task alone
POOL_RESTARTS = 3
#: what one more task at once must gain, in cores, for the pool to keep it (see ``_Width``)
POOL_WIDTH_GAIN = 0.25
#: tasks run at a lower width before the pool tries one more at once again
POOL_WIDTH_PROBE = 16
#: seconds between two checks, in a pool worker, that the driver that forked it still lives
POOL_WATCH_EVERY = 0.25


class PoolRun(Protocol):
    """What the pool takes of a call's run context (``execute._Run``): the plan, its parameter rows,
    the tasks (slowest first) and the call's start; ``store`` writes a finished task's rows as a part
    and reports the progress, ``say`` passes a one-line note to the caller."""

    @property
    def plan(self) -> Plan: ...
    @property
    def params(self) -> FloatArray: ...
    @property
    def tasks(self) -> tuple[FloatArray, ...]: ...
    @property
    def t_start(self) -> float: ...
    def store(self, table: Any, ran: int, left: float) -> int: ...
    def say(self, note: str) -> None: ...


def can_fork() -> bool:
    """Whether the pool route is there: Linux, whose ``fork`` copies the driver's loaded library and
    plan to each worker in milliseconds (elsewhere a fork of a process with threads may deadlock)."""
    return sys.platform.startswith("linux") and "fork" in multiprocessing.get_all_start_methods()


#: what a pool worker runs its tasks with: the plan and the parameter rows of the driver that forked it
_POOL: dict[str, Any] = {}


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


def _before_fork(run: PoolRun) -> None:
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
    # is freed after the pool, when the driver unfreezes (run_pool)
    gc.freeze()


def _in_flight(width: int, workers: int) -> int:
    """Tasks handed to a pool of ``workers`` at once: ``width``, and one more waiting in the pool's
    queue while every worker runs one (a worker that finishes takes it at once, without waiting for
    the driver to store the rows it sent: a part's write and fsyncs take 10-40 ms here)."""
    return width + 1 if width >= workers else width


def run_pool(run: PoolRun, workers: int) -> tuple[int, float, list[str]]:
    """The tasks of ``run`` on a pool of ``workers`` processes forked from this one (:func:`_pools`),
    the driver prepared for the forks first (:func:`_before_fork`): the cases run and stored, the
    seconds from the call's start to the pool's, and the errors of the tasks that failed."""
    import gc

    _before_fork(run)
    try:
        return _pools(run, workers)
    finally:
        gc.unfreeze()


def _pools(run: PoolRun, workers: int) -> tuple[int, float, list[str]]:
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
    return ran, start_up, errors


