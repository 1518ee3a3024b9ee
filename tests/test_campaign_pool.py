"""The pool route (``execution = "pool"``): worker processes forked from the driver, which alone writes
the store. The same rows as the LocalCluster route to the bit, a lost worker's tasks run again (no case
lost or stored twice), the lock and resume as on the other routes, Ctrl-C to the process group, a killed
driver leaves no worker behind."""

from __future__ import annotations

import os
import signal
from pathlib import Path

import numpy as np
import pytest
from _campaign import ctrl_c_stops_in_one_message, same_rows, servo, sweep_until_a_part

pytest.importorskip("pyarrow")

from previewctl.campaign import execute, parse_campaign, pool, read_cases, run_campaign, run_serial
from previewctl.campaign.execute import choose_execution, plan_tasks
from previewctl.campaign.lock import StoreLocked, store_lock
from previewctl.campaign.plan import make_plan
from previewctl.campaign.pool import POOL_START_COST, can_fork

pytestmark = pytest.mark.skipif(not can_fork(), reason="the pool route forks (Linux)")

ROOT = Path(__file__).resolve().parent.parent
#: the options of the pool tests' sweeps
POOL = ("--task-size", "2", "--execution", "pool")


def _exit_once(marker: Path, real):  # type: ignore[no-untyped-def]
    """``run_cases`` that kills the worker process running it the first time (the marker file says so)."""

    def run(plan, ids, params):  # type: ignore[no-untyped-def]
        try:
            os.close(os.open(marker, os.O_CREAT | os.O_EXCL | os.O_WRONLY))
        except FileExistsError:
            return real(plan, ids, params)
        os._exit(9)  # as a worker killed by the system: no exception, no result

    return run


def test_auto_chooses_the_pool_above_its_start_cost() -> None:
    plan, _ = make_plan(parse_campaign(servo(campaign={"samples": 8})))
    tasks = plan_tasks(plan, np.arange(plan.cases))
    assert choose_execution(plan, tasks, 2)[0] == "process"  # 16 cases: below the pool's start cost
    big = [np.arange(plan.variants, plan.cases)] * 400
    kind, work = choose_execution(plan, big, 2)
    assert kind == "pool" and work * 0.5 > POOL_START_COST
    assert choose_execution(plan, big, 1)[0] == "process"  # one core: the workers cannot win


def test_without_a_fork_auto_weighs_a_local_cluster_and_pool_is_refused(monkeypatch, tmp_path: Path) -> None:
    from previewctl.errors import ConfigError

    monkeypatch.setattr(execute, "can_fork", lambda: False)  # as on macOS or Windows
    plan, _ = make_plan(parse_campaign(servo(campaign={"samples": 8})))
    big = [np.arange(plan.variants, plan.cases)] * 400  # above the pool's cost, below a LocalCluster's
    assert choose_execution(plan, big, 2)[0] == "process"
    assert choose_execution(plan, big * 100, 2)[0] == "dask"
    with pytest.raises(ConfigError, match=r"execution: 'pool' forks worker processes, which needs Linux"):
        run_campaign(parse_campaign(servo(campaign={"samples": 2})), tmp_path / "s", execution="pool")
    assert not (tmp_path / "s").exists()  # refused before the store


_POOL_TASK = pool._pool_task


def _starved(ids):  # type: ignore[no-untyped-def]
    """The pool's task, as a worker that got a quarter of a core says it (a module's function: pickled by name)."""
    table, seconds, _ = _POOL_TASK(ids)
    return table, seconds, seconds / 4


def test_the_width_drops_while_the_workers_share_a_core_and_probes_back() -> None:
    from previewctl.campaign.pool import POOL_WIDTH_PROBE, _Width

    free = _Width(2)
    assert all(free.finished(1.0, 0.97) == "" for _ in range(10)) and free.now == 2  # each its core
    shared = _Width(2)
    notes = [shared.finished(1.0, 0.5) for _ in range(4)]  # two tasks at once on one core's worth
    assert shared.now == 1 and "got 1.00 cores of the 2" in notes[3] and notes[:3] == ["", "", ""]
    for _ in range(POOL_WIDTH_PROBE):  # alone it gets its core; then it tries two at once again
        shared.finished(1.0, 1.0)
    assert shared.now == 2
    assert _Width(1).finished(1.0, 0.1) == "" and _Width(1).now == 1


def test_workers_starved_of_cpu_run_one_task_at_once_with_the_same_rows(monkeypatch, tmp_path: Path) -> None:
    spec = parse_campaign(servo(campaign={"samples": 12}))
    monkeypatch.setattr(pool, "_pool_task", _starved)  # what the driver hands the workers
    notes: list[str] = []
    run = run_campaign(spec, tmp_path, execution="pool", n_workers=2, task_size=2, notify=notes.append)
    assert any("the workers got 0.50 cores of the 2 (other jobs): 1 task at once" in n for n in notes), notes
    assert run.ran == 24 and same_rows(read_cases(tmp_path), run_serial(spec)) == []


def test_a_worker_killed_mid_run_loses_and_duplicates_no_row(monkeypatch, tmp_path: Path) -> None:
    spec = parse_campaign(servo(campaign={"samples": 9}))
    expect = run_serial(spec)
    # forked workers inherit this process's modules: the first task to start kills its worker
    monkeypatch.setattr(pool, "run_cases", _exit_once(tmp_path / "killed", pool.run_cases))
    notes: list[str] = []
    run = run_campaign(spec, tmp_path / "s", execution="pool", n_workers=2, task_size=2, notify=notes.append)
    assert (tmp_path / "killed").exists() and any("a worker process died" in n for n in notes)
    assert run.execution == "pool" and run.ran == 18 and run.workers == 2
    got = read_cases(tmp_path / "s")
    assert np.array_equal(np.sort(got.column("case_id").to_numpy()), np.arange(18))
    assert same_rows(got, expect) == []


def test_a_task_that_always_kills_its_worker_fails_the_run_which_a_rerun_completes(
        monkeypatch, tmp_path: Path) -> None:
    spec = parse_campaign(servo(campaign={"samples": 6}))
    real = pool.run_cases

    def deadly(plan, ids, params):  # type: ignore[no-untyped-def]
        if 0 in ids:
            os._exit(9)
        return real(plan, ids, params)

    monkeypatch.setattr(pool, "run_cases", deadly)
    with pytest.raises(RuntimeError, match=r"^1 of 4 tasks failed .* its worker process died running it \(the task of case 0\)"):
        run_campaign(spec, tmp_path, execution="pool", n_workers=2, task_size=3)
    monkeypatch.setattr(pool, "run_cases", real)
    again = run_campaign(spec, tmp_path, execution="pool", n_workers=2, task_size=3)
    assert again.ran == 3 and again.skipped == 9  # the task of case 0 alone was missing
    assert same_rows(read_cases(tmp_path), run_serial(spec)) == []


def test_an_interrupted_pool_stops_its_workers_keeps_its_parts_and_resumes(tmp_path: Path) -> None:
    import multiprocessing

    spec = parse_campaign(servo(campaign={"samples": 6}))
    with pytest.raises(KeyboardInterrupt):  # as Ctrl-C in the driver after the first stored part
        run_campaign(spec, tmp_path, execution="pool", n_workers=2, task_size=4, progress=_stop_after(1))
    assert multiprocessing.active_children() == []  # the workers were stopped with the driver
    assert read_cases(tmp_path).num_rows == 4
    again = run_campaign(spec, tmp_path, execution="pool", n_workers=2, task_size=3)
    assert again.skipped == 4 and again.ran == 8 and again.execution == "pool"
    assert same_rows(read_cases(tmp_path), run_serial(spec)) == []


def test_a_locked_store_refuses_the_pool(tmp_path: Path) -> None:
    spec = parse_campaign(servo(campaign={"samples": 6}))
    with store_lock(tmp_path / "locked"), pytest.raises(StoreLocked):
        run_campaign(spec, tmp_path / "locked", execution="pool", n_workers=2)


def _stop_after(parts: int):  # type: ignore[no-untyped-def]
    seen = [0]

    def progress(_p) -> None:  # type: ignore[no-untyped-def]
        seen[0] += 1
        if seen[0] >= parts:
            raise KeyboardInterrupt

    return progress


def _slow_campaign(tmp_path: Path) -> Path:
    from _campaign import toml_text

    raw = servo(campaign={"samples": 30})
    # the self-tuning controller over a long run: tens of ms a case, slow enough to interrupt
    raw["design"] = [{"name": "st", "kind": "self_tuning", "Q": 20, "R": 1, "horizon": 7}]
    raw["simulation"] = {"duration": 120.0}
    path = tmp_path / "campaign.toml"
    path.write_text(toml_text(raw))
    return path


def test_ctrl_c_to_the_process_group_stops_the_pool_in_one_message(tmp_path: Path) -> None:
    # a terminal's Ctrl-C: the driver and its workers at once
    camp, store = _slow_campaign(tmp_path), tmp_path / "store"
    ctrl_c_stops_in_one_message(sweep_until_a_part(camp, store, *POOL), store, parts=2)


def test_a_killed_driver_leaves_no_worker_and_a_rerun_completes_the_store(tmp_path: Path) -> None:
    psutil = pytest.importorskip("psutil")
    camp, store = _slow_campaign(tmp_path), tmp_path / "store"
    proc = sweep_until_a_part(camp, store, *POOL)
    try:
        workers = psutil.Process(proc.pid).children()
        assert workers
        os.kill(proc.pid, signal.SIGKILL)  # the driver alone: its workers must notice and end
        proc.wait(timeout=30)
        _, alive = psutil.wait_procs(workers, timeout=20)
        assert not alive, alive
    finally:
        if proc.poll() is None:
            os.killpg(proc.pid, signal.SIGKILL)
            proc.wait(timeout=30)
    from previewctl.campaign import load_campaign

    spec = load_campaign(camp)
    stored = read_cases(store).num_rows
    assert 2 <= stored < 30
    again = run_campaign(spec, store, execution="pool", n_workers=2)  # the dead driver's lock is stale
    assert again.skipped == stored and again.ran == 30 - stored
    assert same_rows(read_cases(store), run_serial(spec)) == []


def test_the_driver_loads_the_compiled_step_and_freezes_gc_before_it_forks() -> None:
    # a new process (this one may have loaded numba already): a task of 1024 cases of 751 samples runs
    # the fixed design's compiled step (COMPILED_FROM member-steps), so the driver loads it before the
    # fork, once, where each worker would load it again; the frozen objects are what the workers inherit
    pytest.importorskip("numba")
    import subprocess
    import sys

    code = (
        "import gc, sys, numpy as np\n"
        "from _campaign import servo\n"
        "from previewctl.campaign import execute, make_plan, parse_campaign, pool\n"
        "raw = servo(simulation={'duration': 150.0}); raw.pop('saturation')  # a saturated loop runs in numpy\n"
        "plan, params = make_plan(parse_campaign(raw))\n"
        "small = execute._Run(plan, params, None, (np.arange(2),), 0, 0.0)\n"
        "pool._before_fork(small)\n"
        "print('small', 'previewctl.simulation.kernels._batch_compiled' in sys.modules, gc.get_freeze_count() > 0)\n"
        "gc.unfreeze()\n"
        "big = execute._Run(plan, params, None, (np.zeros(1024, dtype=np.int64),), 0, 0.0)\n"
        "pool._before_fork(big)\n"
        "from previewctl.simulation.kernels import _batch_compiled\n"
        "print('big', len(_batch_compiled.folded.signatures), gc.get_freeze_count() > 0)\n"
        "ids = np.arange(1024) % plan.variants\n"
        "execute.run_cases(plan, ids, params[ids % plan.variants])  # a task: the same specialization\n"
        "print('task', len(_batch_compiled.folded.signatures))\n"
    )
    env = dict(os.environ, PYTHONPATH=os.pathsep.join([str(ROOT / "tests"), os.environ.get("PYTHONPATH", "")]))
    proc = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=300, env=env)
    assert proc.returncode == 0, proc.stderr
    assert "small False True" in proc.stdout  # tasks below COMPILED_FROM: no numba in the driver
    assert "big 1 True" in proc.stdout and "task 1" in proc.stdout, proc.stdout


def test_the_pool_keeps_one_task_queued_while_every_worker_runs_one() -> None:
    from previewctl.campaign.pool import _in_flight

    assert _in_flight(2, 2) == 3 and _in_flight(4, 4) == 5  # the full width: one more waits in the queue
    assert _in_flight(1, 2) == 1  # a lower width (a shared machine): no more at once than it says
