"""A campaign's tasks: the missing cases cut into tasks, the estimated cost of each (the order the
tasks run in and ``execution = "auto"``'s choice) and the time left of a running campaign."""

from __future__ import annotations

import numpy as np

from .._validation import FloatArray
from .plan import Plan

__all__ = ["CASE_COST", "plan_tasks", "task_cost", "tasks_of"]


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


