"""How a campaign runs, without a cluster: the in-process choice, slow tasks first, the time-left estimate,
the progress of the CLI in a log file."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
from _campaign import same_rows, servo

pytest.importorskip("pyarrow")

from previewctl.campaign import execute, make_plan, parse_campaign, read_cases, run_campaign, run_serial
from previewctl.campaign.execute import (
    CASE_COST,
    DASK_START_COST,
    _Clock,
    can_fork,
    choose_execution,
    plan_tasks,
    task_cost,
)


def test_task_cost_is_the_per_kind_model_and_auto_chooses_by_it() -> None:
    spec = parse_campaign(servo(campaign={"samples": 8}))
    plan, _ = make_plan(spec)
    ids = np.arange(plan.cases)
    tasks = plan_tasks(plan, ids)
    hinf, apc = tasks  # one task per design under task_size = "auto"
    fixed, per = CASE_COST["preview"]
    assert task_cost(plan, hinf) == pytest.approx(8 * (fixed + per * plan.steps))
    fixed, per = CASE_COST["apc"]
    assert task_cost(plan, apc) == pytest.approx(8 * (fixed + per * plan.steps))
    # 16 cases: far below a LocalCluster's start-up, in process; 10**5 APC cases: on forked workers
    # (test_campaign_pool), or on Dask where the system does not fork
    assert choose_execution(plan, tasks, 2)[0] == "process"
    big = [np.arange(plan.variants, plan.cases)] * 20000
    kind, work = choose_execution(plan, big, 2)
    assert kind == ("pool" if can_fork() else "dask") and work * 0.5 > DASK_START_COST
    assert choose_execution(plan, big, 1)[0] == "process"  # one core: the workers cannot win


def test_slow_tasks_run_first_and_the_time_left_follows_the_finished_ones(monkeypatch, tmp_path: Path) -> None:
    spec = parse_campaign(servo(campaign={"samples": 6}))
    seen: list[int] = []
    real = execute.run_cases

    def record(plan, ids, params):  # type: ignore[no-untyped-def]
        seen.append(int(ids[0]) // plan.variants)
        return real(plan, ids, params)

    monkeypatch.setattr(execute, "run_cases", record)
    lefts: list[float] = []
    run = run_campaign(spec, tmp_path, execution="process", task_size=2, progress=lambda p: lefts.append(p.eta))
    assert run.execution == "process" and run.ran == 12 and run.workers == 1
    assert seen == [1, 1, 1, 0, 0, 0]  # APC (design 1) before the fixed design
    assert lefts[-1] == 0.0 and all(np.isfinite(lefts))
    assert run.elapsed >= run.start_up > 0


def test_the_clock_scales_each_kind_by_its_finished_tasks() -> None:
    plan, _ = make_plan(parse_campaign(servo(campaign={"samples": 4})))
    tasks = [np.array([4, 5]), np.array([6, 7]), np.array([0, 1]), np.array([2, 3])]  # apc, apc, hinf, hinf
    clock = _Clock(plan, tasks, 2)
    cost = {int(t[0]): task_cost(plan, t) for t in tasks}
    # the first APC task took 3 times its estimate: the other APC task is expected to, and the fixed
    # ones (no kind seen yet) scale by the same overall factor; two workers share the rest
    left = clock.finished(4, 3 * cost[4])
    assert left == pytest.approx(3 * (cost[6] + cost[0] + cost[2]) / 2)
    # a fixed task at half its estimate: the fixed kind now has its own factor
    left = clock.finished(0, 0.5 * cost[0])
    assert left == pytest.approx((3 * cost[6] + 0.5 * cost[2]) / 2)


#: what a sweep that runs in this process must not import: the Dask stack (the LocalCluster's route only)
#: and the other commands' packages (previewctl.cli imports them on use)
NOT_IN_PROCESS = ("dask", "distributed", "tornado", "matplotlib", "previewctl.walking", "previewctl.config")


def test_cli_in_a_log_file_says_where_it_runs_prints_lines_imports_no_dask_and_ends_at_once(
        tmp_path: Path) -> None:
    # a new process, as a user runs it (previewctl.cli.main() on its command line): its stderr a pipe (a
    # log file: no carriage returns). The command ends the process with os._exit once it is done, here
    # replaced by one that first writes the modules loaded (the in-process route's start-up is imports)
    # straight to the file descriptor (unbuffered: the summary line is there only if the command flushed
    # it itself); the interpreter's teardown, and so the atexit handler, never runs
    import subprocess
    import sys

    from test_campaign_dask import _toml

    path = tmp_path / "c.toml"
    path.write_text(_toml(servo(campaign={"samples": 3})))
    loaded = (f"sorted(m for m in sys.modules if m.split('.')[0] in {NOT_IN_PROCESS!r} "
              f"or m.startswith({NOT_IN_PROCESS!r}))")
    code = ("import atexit, os, sys; atexit.register(print, 'teardown ran'); end = os._exit; "
            f"os._exit = lambda c: (os.write(1, ('loaded: %s\\n' % {loaded}).encode()), end(c)); "
            "from previewctl.cli import main; sys.exit(main())")
    proc = subprocess.run([sys.executable, "-c", code, "sweep", str(path), "--out", str(tmp_path / "s"),
                           "--no-report", "--task-size", "2"], capture_output=True, text=True, timeout=300)
    out, err = proc.stdout, proc.stderr
    assert proc.returncode == 0, err
    assert "teardown ran" not in out and not (tmp_path / "s" / ".lock").exists()  # ended at once, lock released
    assert "\r" not in err and "\r" not in out
    below = "~0.05 s a pool of worker processes costs" if can_fork() else "~4 s a LocalCluster takes"
    assert f"s of work on one core: running in this process (below the {below}" in err
    assert "6/6 cases" in err  # the last progress line, always printed
    assert "6 cases run, 0 already stored, 6 in all; " in out and "from start to end (" in out
    assert "loaded: []" in out, out
    assert same_rows(read_cases(tmp_path / "s"), run_serial(servo(campaign={"samples": 3}))) == []
