"""Campaigns under faults: every worker lost at once, a second sweep into one store, foreign and damaged
parts, plans too large to run, a corrupted campaign.json. Each fault ends with every case stored exactly
once (or a clean refusal in one line)."""

from __future__ import annotations

import contextlib
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest
from _campaign import ctrl_c_stops_in_one_message, same_rows, servo, sweep_until_a_part

pytest.importorskip("distributed")
pytest.importorskip("pyarrow")

from distributed import Client, LocalCluster

from previewctl.campaign import parse_campaign, read_cases, run_campaign, run_serial

ROOT = Path(__file__).resolve().parent.parent
#: the self-tuning controller: one simulate per case, slow enough to kill workers mid-run (APC and MRAC
#: run batched, a task of a few cases in milliseconds)
ADAPTIVE = [{"name": "st", "kind": "self_tuning", "Q": 20, "R": 1, "horizon": 7}]


@pytest.fixture(scope="module")
def cluster() -> Client:
    """The LocalCluster a sweep starts (execute.connect: two process workers with nannies, which restart
    a killed worker, forked from the forkserver that has imported the library, started with SIGINT
    ignored as the sweep starts it), warmed up; shared by this module."""
    from previewctl.campaign.execute import _start_forkserver, _warm_up, connect

    _start_forkserver()
    client, own = connect(None, 2, True, 10.0)
    client.run(_warm_up)
    yield client
    client.close()
    own.close()


@pytest.fixture(autouse=True)
def deadline() -> None:
    """A hard time limit per test (SIGALRM raises in the main thread, where the driver waits)."""
    def expire(signum: int, frame: object) -> None:
        raise TimeoutError("the test ran past its 150 s limit")

    old = signal.signal(signal.SIGALRM, expire)
    signal.alarm(150)
    yield
    signal.alarm(0)
    signal.signal(signal.SIGALRM, old)


def _ids(store: Path) -> np.ndarray:
    return np.sort(read_cases(store).column("case_id").to_numpy())


@pytest.mark.xdist_group("dask")
def test_one_worker_then_every_worker_killed_loses_no_row(cluster: Client, tmp_path: Path) -> None:
    # one worker process is killed after the first stored part (the scheduler moves its tasks to the
    # other one), then both together after the third: the nannies restart them and the scheduler
    # reruns the lost tasks, whose plan travels with them (nothing scattered to lose)
    spec = parse_campaign(servo(campaign={"samples": 12}, design=ADAPTIVE))
    pids = sorted(cluster.run(os.getpid).values())
    killed: list[int] = []
    stored = [0]

    def kill(p: object) -> None:
        stored[0] += 1
        if stored[0] == 1:
            os.kill(pids[0], signal.SIGKILL)
            killed.append(pids[0])
        elif stored[0] == 3:
            # every worker alive now (both once the first one's nanny has restarted it), at once
            now = sorted(cluster.run(os.getpid).values())
            for pid in now:
                os.kill(pid, signal.SIGKILL)
            killed.extend(now)

    run = run_campaign(spec, tmp_path, client=cluster, task_size=2, progress=kill)
    assert len(killed) >= 2 and run.ran == 12
    np.testing.assert_array_equal(_ids(tmp_path), np.arange(12))
    assert same_rows(read_cases(tmp_path), run_serial(spec)) == []
    cluster.wait_for_workers(1, timeout=120)
    assert set(cluster.run(os.getpid).values()).isdisjoint(killed)  # new processes did the rest


def _settings(client: Client) -> dict[str, dict[str, object]]:
    from previewctl.campaign.memory import memory_tuned

    return client.run(memory_tuned)


@pytest.mark.xdist_group("dask")
@pytest.mark.skipif(not sys.platform.startswith("linux"), reason="the settings are glibc's and Linux's")
def test_every_worker_of_the_sweeps_cluster_runs_tuned_memory_a_restarted_one_too(cluster: Client) -> None:
    # the LocalCluster a sweep starts registers memory.memory_plugin: each worker process has run
    # tune_memory (its marker: the malloc settings took) and numpy asks for no huge pages; a worker
    # killed by its PID and restarted by its nanny is a new process that gets the plugin from the
    # scheduler. The control: a fresh interpreter has numpy's default (huge pages asked for, on Linux)
    # and no marker, so the check below fails for a worker the plugin missed
    fresh = subprocess.run([sys.executable, "-c", "from previewctl.campaign.memory import memory_tuned; "
                            "print(memory_tuned())"], capture_output=True, text=True, timeout=120)
    assert fresh.stdout.strip() == "{'tuned': None, 'hugepages': True}", fresh.stderr
    tuned = {"tuned": True, "hugepages": False}
    cluster.wait_for_workers(2, timeout=120)  # a test before may have left a worker restarting
    before = _settings(cluster)
    assert len(before) == 2 and all(v == tuned for v in before.values()), before
    plugins = cluster.run_on_scheduler(lambda dask_scheduler: sorted(dask_scheduler.worker_plugins))
    assert "previewctl-tune-memory" in plugins
    pids = cluster.run(os.getpid)
    victim = sorted(pids.values())[0]
    os.kill(victim, signal.SIGKILL)
    t0 = time.time()
    now: dict[str, int] = {}
    while time.time() - t0 < 120:  # until two workers answer again, none of them the killed process
        with contextlib.suppress(OSError):  # the dead worker is still listed: the call cannot reach it
            now = cluster.run(os.getpid)
        if len(now) == 2 and victim not in now.values():
            break
        time.sleep(0.2)
    assert len(now) == 2 and victim not in now.values(), now
    after = _settings(cluster)
    assert len(after) == 2 and all(v == tuned for v in after.values()), after


def test_a_cluster_of_threads_leaves_the_callers_process_alone() -> None:
    # processes=False: the workers are threads of this process, which the plugin would tune; it is
    # not registered (the scheduler's plugin list says so)
    from previewctl.campaign.execute import connect

    client, own = connect(None, 1, False, 10.0)
    try:
        plugins = client.run_on_scheduler(lambda dask_scheduler: sorted(dask_scheduler.worker_plugins))
        assert "previewctl-quiet-on-ctrl-c" in plugins and "previewctl-tune-memory" not in plugins
    finally:
        client.close()
        own.close()


def _dask(kind: str, *args: str) -> subprocess.Popen:
    env = dict(os.environ, OPENBLAS_NUM_THREADS="1")
    return subprocess.Popen([sys.executable, "-m", f"distributed.cli.dask_{kind}", *args], env=env,
                            stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL, start_new_session=True)


@pytest.mark.xdist_group("dask")
def test_external_scheduler_waits_for_workers_and_survives_losing_them_all(tmp_path: Path) -> None:
    # a scheduler started alone on 127.0.0.1 (no worker yet: the sweep waits for one), a worker started
    # a second later, killed by its PID after the first stored part (no worker left at all), and a
    # new worker started: the campaign completes with every case once, equal to the serial rows. The
    # sweep registers no memory plugin on a cluster it is pointed at (its workers are the user's); the
    # new worker asks for the settings itself (dask worker --preload previewctl.campaign.memory)
    spec = parse_campaign(servo(campaign={"samples": 10}, design=ADAPTIVE))
    sched_file = tmp_path / "scheduler.json"
    procs = [_dask("scheduler", "--host", "127.0.0.1", "--port", "0", "--no-dashboard",
                   "--scheduler-file", str(sched_file))]
    worker = ["--scheduler-file", str(sched_file), "--nthreads", "1", "--no-nanny", "--no-dashboard",
              "--host", "127.0.0.1"]
    try:
        t0 = time.time()
        while not sched_file.exists() and time.time() - t0 < 60:
            time.sleep(0.05)
        import json

        address = json.loads(sched_file.read_text())["address"]
        notes: list[str] = []
        killed: list[int] = []

        def start_worker(note: str) -> None:
            notes.append(note)
            procs.append(_dask("worker", *worker))

        def kill_then_replace(p: object) -> None:
            if not killed:
                os.kill(procs[1].pid, signal.SIGKILL)
                killed.append(procs[1].pid)
                procs[1].wait(timeout=30)
                procs.append(_dask("worker", *worker, "--preload", "previewctl.campaign.memory"))

        run = run_campaign(spec, tmp_path / "store", scheduler=address, task_size=2, wait_workers=90,
                           progress=kill_then_replace, notify=start_worker)
        assert notes == [f"waiting up to 90 s for a worker at {address}"] and killed
        assert run.ran == 10
        np.testing.assert_array_equal(_ids(tmp_path / "store"), np.arange(10))
        assert same_rows(read_cases(tmp_path / "store"), run_serial(spec)) == []
        with Client(address, timeout=30) as client:
            plugins = client.run_on_scheduler(lambda dask_scheduler: sorted(dask_scheduler.worker_plugins))
            assert "previewctl-tune-memory" not in plugins
            assert list(_settings(client).values()) == [{"tuned": True, "hugepages": False}]
    finally:
        for proc in procs:
            if proc.poll() is None:
                os.kill(proc.pid, signal.SIGKILL)
                proc.wait(timeout=30)


def test_a_scheduler_without_workers_is_an_error_after_the_stated_wait(tmp_path: Path) -> None:
    with LocalCluster(n_workers=0, processes=False, dashboard_address=":0") as lc:
        t0 = time.perf_counter()
        with pytest.raises(ConnectionError, match=r"has no worker after 0.5 s; start workers"):
            run_campaign(servo(campaign={"samples": 1}), tmp_path, scheduler=lc.scheduler_address,
                         wait_workers=0.5)
        assert time.perf_counter() - t0 < 10


# -- the store: lock, fingerprints, versions, damage (in process: no cluster needed) ---------------
#: the store tests' campaigns: few cases and metrics, one worst case (the report stays cheap)
FEW = {"names": ["iae", "settling_time"], "worst": 1}


def _small(**changes: object) -> object:
    return parse_campaign(servo(campaign={"samples": 3, **changes}, metrics=FEW))


def _cli(args: list[str], capsys: pytest.CaptureFixture[str]) -> tuple[int, str, str]:
    from previewctl.cli import main

    code = main(args)
    out, err = capsys.readouterr()
    return code, out, err


def _toml(tmp_path: Path, name: str = "c.toml", **changes: object) -> Path:
    from test_campaign_dask import _toml as toml

    path = tmp_path / name
    path.write_text(toml(servo(campaign={"samples": 3, **changes}, metrics=FEW)))
    return path


def test_a_second_sweep_into_a_locked_store_refuses_in_one_line(tmp_path: Path, capsys) -> None:
    from previewctl.campaign.lock import store_lock

    camp, store = _toml(tmp_path), tmp_path / "store"
    with store_lock(store):  # a live sweep (this process) holds the store
        code, _, err = _cli(["sweep", str(camp), "--out", str(store), "--no-report"], capsys)
        assert code == 2 and err.count("\n") == 1
        assert err.startswith(f"error: {store} is in use by another sweep (pid {os.getpid()} on ")
        code, _, err = _cli(["sweep", str(camp), "--out", str(store), "--fresh"], capsys)  # --fresh too
        assert code == 2 and "is in use by another sweep" in err
    assert not (store / "cases").exists() or not list((store / "cases").glob("part-*"))
    # a stale lock (its PID no longer exists on this host) is taken over, with a note
    dead = subprocess.Popen([sys.executable, "-c", "pass"])
    dead.wait()
    import json
    import socket

    (store / ".lock").write_text(json.dumps({"host": socket.gethostname(), "pid": dead.pid, "since": "then"}))
    code, out, err = _cli(["sweep", str(camp), "--out", str(store), "--no-report", "--execution", "process"],
                          capsys)
    assert code == 0, err
    assert f"took over the stale lock of a sweep that is gone (pid {dead.pid} on " in err
    assert "6 cases run, 0 already stored" in out and not (store / ".lock").exists()
    np.testing.assert_array_equal(_ids(store), np.arange(6))


def test_rows_of_another_campaign_are_never_adopted_even_without_campaign_json(tmp_path: Path, capsys) -> None:
    run_campaign(_small(), tmp_path, execution="process")
    (tmp_path / "campaign.json").unlink()
    other = _toml(tmp_path, seed=12)
    code, _, err = _cli(["sweep", str(other), "--out", str(tmp_path), "--no-report"], capsys)
    assert code == 2 and err.count("\n") == 1
    assert "parts hold rows of another campaign" in err and "--fresh" in err
    # the same campaign adopts its own rows back (their fingerprint is in every part)
    again = run_campaign(_small(), tmp_path, execution="process")
    assert again.ran == 0 and again.skipped == 6


def test_a_store_of_another_library_version_refuses_to_resume(tmp_path: Path, monkeypatch, capsys) -> None:
    from previewctl.campaign import store

    run_campaign(_small(), tmp_path / "s", execution="process", task_size=2)
    [first, *_] = sorted((tmp_path / "s" / "cases").glob("part-*.parquet"))
    first.unlink()  # a case left to run
    monkeypatch.setattr(store, "__version__", "0.0.1-other")
    code, _, err = _cli(["sweep", str(_toml(tmp_path)), "--out", str(tmp_path / "s"), "--no-report"], capsys)
    assert code == 2 and err.count("\n") == 1
    assert "were written by previewctl " in err and ", this is 0.0.1-other" in err and "give a new store" in err


def test_duplicate_rows_are_flagged_by_read_cases_and_the_report(tmp_path: Path, capsys) -> None:
    import shutil

    from previewctl.campaign import write_report
    from previewctl.campaign.store import StoreWarning

    run_campaign(_small(), tmp_path, execution="process", task_size=2)
    part = sorted((tmp_path / "cases").glob("part-*.parquet"))[0]
    shutil.copy(part, part.with_name(part.name.replace("part-", "part-9")))  # copied by hand: unlisted
    with pytest.warns(StoreWarning, match=r"2 rows store a case that another row stores already"):
        table = read_cases(tmp_path)
    assert table.num_rows == 6
    with pytest.warns(StoreWarning):
        text = write_report(tmp_path, worst=0, figures=False).read_text()
    assert "**2 duplicate rows**" in text


def test_size_guards_refuse_before_any_cluster_starts(tmp_path: Path, capsys) -> None:
    for changes, key in (({"campaign": {"samples": 10**12}}, "campaign.samples: "),
                         ({"simulation": {"duration": 1e12}}, "simulation.duration: 1e+12 s")):
        from test_campaign_dask import _toml as toml

        path = tmp_path / "big.toml"
        path.write_text(toml(servo(**changes)))
        t0 = time.process_time()
        code, _, err = _cli(["sweep", str(path), "--out", str(tmp_path / "s"), "--execution", "dask"], capsys)
        assert code == 2 and err.count("\n") == 1 and err.startswith(f"error: {key}")
        assert "of memory, over the limit of" in err and time.process_time() - t0 < 5


def test_a_long_run_gets_tasks_that_fit_the_memory_limit(tmp_path: Path, monkeypatch) -> None:
    """A batch design's 1024-case task of a long run would pass the memory limit in ``simulate_batch``
    (every such task failed: 1250 draws of 7501 samples, 3.2 GiB a task against 2 GiB); under
    ``task_size = "auto"`` it is cut into tasks that fit. The expected size is the closed form
    ``floor(TASK_MEMORY_SHARE * limit / run_bytes(steps))``, and the rows equal those of explicit tasks
    of that size (bitwise)."""
    from previewctl._limits import run_bytes
    from previewctl.campaign.execute import plan_tasks
    from previewctl.campaign.plan import TASK_MEMORY_SHARE, make_plan
    from previewctl.errors import SizeLimitError

    spec = parse_campaign(servo(campaign={"samples": 40}, design=[servo()["design"][1]]))  # APC: batched
    plan, _ = make_plan(spec)
    nominal = plan.nominal
    one = run_bytes(plan.steps, n=nominal.n, m=nominal.m, p=nominal.p, horizon=7)
    monkeypatch.setenv("PREVIEWCTL_MEMORY_LIMIT", str(int(12.5 * one)))  # tasks of 6 cases fit, 40 do not
    assert plan.task_size(0) == int(TASK_MEMORY_SHARE * 12.5 * one // one) == 6
    tasks = plan_tasks(plan, np.arange(plan.cases, dtype=np.int64))
    assert [t.size for t in tasks] == [6] * 6 + [4]
    rows = run_serial(spec)  # no task fails
    assert rows.num_rows == 40 and same_rows(rows, run_serial(spec, task_size=6)) == []
    with pytest.raises(SizeLimitError, match="over the limit"):  # the one task the old size gave
        run_serial(spec, task_size=40)
    # the plan's guard: a batch design's explicit 40-case task is one simulate_batch of 40 runs, refused
    # before any design; a case-by-case design's keeps one run and the 40 cases' y, r, u (about 5.3 runs)
    with pytest.raises(SizeLimitError, match="for tasks of 40 cases, needs about"):
        make_plan(parse_campaign(servo(campaign={"samples": 40}, design=[servo()["design"][1]],
                                       execution={"task_size": 40})))
    of = {"name": "of", "kind": "preview", "Q": 20, "R": 1, "horizon": 7, "estimator": {"W": 1e-4, "V": 1e-4}}
    plan, _ = make_plan(parse_campaign(servo(campaign={"samples": 40}, execution={"task_size": 40}, design=[of])))
    assert not plan.spec.designs[0].batch  # output feedback: one simulate per case


def test_a_corrupted_campaign_json_is_a_one_line_error(tmp_path: Path, capsys) -> None:
    run_campaign(_small(), tmp_path / "s", execution="process")
    (tmp_path / "s" / "campaign.json").write_text('{"fingerprint": "abc", "na')
    for args in (["sweep", str(_toml(tmp_path)), "--out", str(tmp_path / "s")], ["sweep", "report", str(tmp_path / "s")]):
        code, _, err = _cli(args, capsys)
        assert code == 2 and err.count("\n") == 1 and "campaign.json is damaged (JSONDecodeError" in err


@pytest.mark.parametrize("damage", ["truncate", "flip"])
def test_a_damaged_part_is_reported_moved_aside_and_recomputed(tmp_path: Path, capsys, damage: str) -> None:
    spec = _small()
    run_campaign(spec, tmp_path, execution="process", task_size=2)
    part = sorted((tmp_path / "cases").glob("part-*.parquet"))[1]
    data = bytearray(part.read_bytes())
    if damage == "truncate":
        part.write_bytes(bytes(data[: len(data) // 2]))
    else:
        data[len(data) // 2] ^= 0x40  # one bit inside the data pages: Parquet itself would not notice
        part.write_bytes(bytes(data))
    # the report: no traceback, one warning line, the sound rows only
    code, out, err = _cli(["sweep", "report", str(tmp_path)], capsys)
    assert code == 0 and err.count("\n") == 1 and f"warning: {part}: damaged (" in err
    assert "**1 damaged parts**" in (tmp_path / "report.md").read_text()
    # the sweep: one line, the part moved aside, its two cases run again; the table equals the serial one
    code, out, err = _cli(["sweep", str(_toml(tmp_path)), "--out", str(tmp_path), "--no-report",
                           "--execution", "process"], capsys)
    assert code == 0, err
    assert f"{part}: damaged (" in err and "moved to" in err and "2 cases run, 4 already stored" in out
    assert (tmp_path / "damaged" / part.name).is_file() and not part.exists()
    assert same_rows(read_cases(tmp_path), run_serial(spec)) == []


def test_leftover_temporary_files_are_removed_by_the_next_sweep(tmp_path: Path) -> None:
    run_campaign(_small(), tmp_path, execution="process")
    for junk in (tmp_path / "cases" / ".tmp-1234abcd-part-0000000000-x.parquet",
                 tmp_path / ".campaign.partial-00ff.json"):
        junk.write_bytes(b"half")
    run_campaign(_small(), tmp_path, execution="process")
    assert not list(tmp_path.rglob(".tmp-*")) and not list(tmp_path.rglob("*.partial-*"))


@pytest.mark.xdist_group("dask")
def test_ctrl_c_to_the_process_group_prints_no_worker_traceback(tmp_path: Path) -> None:
    # what a terminal's Ctrl-C does: SIGINT to the driver and to its LocalCluster's workers at once.
    # The workers ignore it (a worker plugin); the driver stops in one message, exit code 130
    from test_campaign_dask import _campaign_file

    camp, store = _campaign_file(tmp_path, 40), tmp_path / "store"
    proc = sweep_until_a_part(camp, store, "--workers", "1", "--task-size", "3", "--execution", "dask")
    ctrl_c_stops_in_one_message(proc, store, parts=3)


def _ignores_sigint() -> bool:
    import signal as sig

    return sig.getsignal(sig.SIGINT) == sig.SIG_IGN


@pytest.mark.xdist_group("dask")
@pytest.mark.skipif(sys.platform != "linux", reason="reads the forkserver's signal state in /proc")
def test_the_forkserver_and_its_workers_ignore_sigint_from_birth() -> None:
    # a Ctrl-C to the process group while the forkserver imports the library killed it (a traceback,
    # then the nanny's "Failed to start process"; on a slow machine the cluster's start hung): it is
    # spawned with SIGINT ignored, which exec keeps, and the driver's own handler comes back at once
    import multiprocessing
    import multiprocessing.forkserver as forkserver

    from previewctl.campaign.execute import _start_forkserver

    handler = signal.getsignal(signal.SIGINT)
    _start_forkserver()
    assert signal.getsignal(signal.SIGINT) is handler
    pid = forkserver._forkserver._forkserver_pid
    status = Path(f"/proc/{pid}/status").read_text()
    ignored = int(next(line for line in status.splitlines() if line.startswith("SigIgn:")).split()[1], 16)
    assert ignored & (1 << (signal.SIGINT - 1)), status
    with multiprocessing.get_context("forkserver").Pool(1) as pool:  # a child it forks: a worker's birth
        assert pool.apply(_ignores_sigint)
