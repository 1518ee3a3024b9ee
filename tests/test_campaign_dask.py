"""Campaigns on a real Dask LocalCluster: workers, resumption after interruptions, faults, the CLI."""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import threading
import time
from pathlib import Path

import numpy as np
import pytest
from _campaign import same_rows, servo
from _campaign import toml_text as _toml  # also imported from here by test_campaign_execution and _faults
from _helpers import interactive_signals

pytest.importorskip("distributed")
pytest.importorskip("pyarrow")

from distributed import Client, LocalCluster

from previewctl.campaign import (
    finished_cases,
    parse_campaign,
    read_cases,
    run_campaign,
    run_serial,
    summarize,
    write_report,
)
from previewctl.cli import main

ROOT = Path(__file__).resolve().parent.parent


@pytest.fixture(scope="module")
def clients() -> dict[int, Client]:
    """Two in-process clusters (thread workers: fast to start), of 1 and 2 workers."""
    out, clusters = {}, []
    for n in (1, 2):
        cluster = LocalCluster(n_workers=n, threads_per_worker=1, processes=False, dashboard_address=":0")
        clusters.append(cluster)
        out[n] = Client(cluster)
    yield out
    for c in out.values():
        c.close()
    for cl in clusters:
        cl.close()


def test_one_and_two_workers_and_any_task_size_give_the_same_table(clients: dict, tmp_path: Path) -> None:
    # bitwise: the same rows as the serial route in this process (run_serial), whatever the split
    spec = parse_campaign(servo(campaign={"samples": 9}))
    expect = run_serial(spec)
    tables = []
    for n, size in ((1, 5), (2, 5), (2, 2), (2, 50)):
        store = tmp_path / f"w{n}-t{size}"
        run = run_campaign(spec, store, client=clients[n], task_size=size)
        assert run.ran == 18 and run.skipped == 0 and run.workers == n
        assert len(list((store / "cases").glob("part-*.parquet"))) == -(-18 // size)
        tables.append(read_cases(store))
    for t in tables:
        assert same_rows(t, expect) == []


def test_interrupted_run_keeps_finished_parts_and_resumes(clients: dict, tmp_path: Path) -> None:
    # Ctrl-C reaches the driver while it waits for tasks: here the progress callback raises it after
    # the second stored part. The store keeps those parts only; a rerun runs the rest, and the table
    # equals an uninterrupted run's, with no row lost or duplicated
    spec = parse_campaign(servo(campaign={"samples": 10}))
    store = tmp_path / "s"
    seen = []

    def interrupt(p: object) -> None:
        seen.append(p)
        if len(seen) == 2:
            raise KeyboardInterrupt

    with pytest.raises(KeyboardInterrupt):
        run_campaign(spec, store, client=clients[2], task_size=3, progress=interrupt)
    stored = finished_cases(store)
    assert stored.size == 6 and not list((store / "cases").glob(".tmp-*"))
    again = run_campaign(spec, store, client=clients[2], task_size=4)
    assert again.skipped == 6 and again.ran == 14
    assert same_rows(read_cases(store), run_serial(spec)) == []
    # a third run has nothing left to do
    assert run_campaign(spec, store, client=clients[2]).ran == 0


def test_a_store_of_another_campaign_is_refused(clients: dict, tmp_path: Path) -> None:
    from previewctl.errors import ConfigError

    run_campaign(parse_campaign(servo(campaign={"samples": 1})), tmp_path, client=clients[1])
    other = parse_campaign(servo(campaign={"samples": 1, "seed": 12}))
    with pytest.raises(ConfigError, match=r"the store holds another campaign .* --fresh"):
        run_campaign(other, tmp_path, client=clients[1])
    assert run_campaign(other, tmp_path, client=clients[1], fresh=True).ran == 2


def test_a_scheduler_that_does_not_answer_fails_within_seconds(tmp_path: Path) -> None:
    # port 9 (discard) on this machine has no Dask scheduler
    t0 = time.perf_counter()
    with pytest.raises(ConnectionError, match=r"no Dask scheduler answers at tcp://127.0.0.1:9 within 2 s"):
        run_campaign(servo(campaign={"samples": 1}), tmp_path, scheduler="tcp://127.0.0.1:9", timeout=2.0)
    assert time.perf_counter() - t0 < 15.0


def test_report_tables_and_worst_cases(clients: dict, tmp_path: Path) -> None:
    # the metrics it reads (every metric's value is checked against a direct run in test_campaign_run.py)
    spec = parse_campaign(servo(campaign={"samples": 6}, metrics={"names": ["iae", "overshoot_pct"]}))
    run_campaign(spec, tmp_path, client=clients[2], task_size=4)
    path = write_report(tmp_path)
    text = path.read_text()
    rows = read_cases(tmp_path).to_pylist()
    s = {x.design: x for x in summarize(tmp_path, worst=2)}
    # the stability table: counts per status, and the largest closed-loop radius (an independent max
    # over the rows' column; APC adapts only its preview gains, so its loop has its LQ design's radius)
    rho = max(r["closed_loop_radius"] for r in rows if r["design"] == "hinf")
    rho_apc = max(r["closed_loop_radius"] for r in rows if r["design"] == "apc")
    assert s["hinf"].max_radius == rho < 1 and s["hinf"].unstable == 0 and s["apc"].max_radius == rho_apc < 1
    assert f"| hinf | 6 | 6 | 100.0 % | 0 | 0 | 0 | 0 | {rho:.4g} |" in text and "## overshoot_pct" in text
    assert f"| apc | 6 | 6 | 100.0 % | 0 | 0 | 0 | 0 | {rho_apc:.4g} |" in text
    for name in ("ecdf.png", "stability_map.png", "worst_cases.png"):
        assert (tmp_path / "figures" / name).stat().st_size > 1000
    # the worst iae of hinf is the largest iae among its rows (an independent max over the table)
    iae = [(r["iae"], r["case_id"]) for r in rows if r["design"] == "hinf"]
    assert s["hinf"].worst["iae"][0] == (max(iae)[1], max(iae)[0])
    assert s["hinf"].quantiles["iae"][-1] == max(iae)[0]
    import pyarrow.parquet as pq

    traces = pq.read_table(tmp_path / "worst" / "traces.parquet").to_pylist()
    # the re-simulated worst case's trace gives back the stored metric (trapezoid of |e| over t)
    worst = [t for t in traces if t["design"] == "hinf" and t["metric"] == "iae" and t["rank"] == 0]
    tt = np.array([t["t"] for t in worst])
    e = np.abs(np.array([t["y"] - t["r"] for t in worst]))
    assert float(np.trapezoid(e, tt)) == pytest.approx(max(iae)[0], rel=1e-8)


def _sweep(args: list[str], **kw: object) -> subprocess.Popen:
    env = dict(os.environ, OPENBLAS_NUM_THREADS="1")
    return subprocess.Popen([sys.executable, "-m", "previewctl", "sweep", *args], env=env, cwd=ROOT,
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, start_new_session=True,
                            preexec_fn=interactive_signals, **kw)


def _campaign_file(tmp_path: Path, samples: int) -> Path:
    raw = servo(campaign={"samples": samples})
    # the self-tuning controller: one simulate per case, slow enough to interrupt (APC and MRAC run
    # batched, a task of a few cases in milliseconds)
    raw["design"] = [{"name": "st", "kind": "self_tuning", "Q": 20, "R": 1, "horizon": 7}]
    path = tmp_path / "campaign.toml"
    path.write_text(_toml(raw))
    return path


def test_killed_driver_then_rerun_gives_the_uninterrupted_table(
        tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    # the whole `previewctl sweep` process group (driver and its LocalCluster) is killed with SIGKILL
    # once two parts are stored; the rerun (the same command, here in this process, where it runs the
    # rest without a cluster) completes the store, equal to the serial route's table
    camp = _campaign_file(tmp_path, 30)
    store = tmp_path / "store"
    proc = _sweep([str(camp), "--out", str(store), "--workers", "1", "--task-size", "3", "--no-report"])
    deadline = time.time() + 240
    parts: list[Path] = []
    while time.time() < deadline and proc.poll() is None:
        parts = list((store / "cases").glob("part-*.parquet")) if store.exists() else []
        if len(parts) >= 2:
            break
        time.sleep(0.05)
    assert proc.poll() is None, f"the sweep ended before it could be interrupted: {proc.communicate()}"
    os.killpg(proc.pid, signal.SIGKILL)
    proc.wait(timeout=30)
    stored = finished_cases(store)
    assert 6 <= stored.size < 30
    code = main(["sweep", str(camp), "--out", str(store), "--task-size", "7"])
    out, err = capsys.readouterr()
    assert code == 0, err
    assert f"{30 - stored.size} cases run, {stored.size} already stored, 30 in all" in out
    from previewctl.campaign import load_campaign

    assert same_rows(read_cases(store), run_serial(load_campaign(camp))) == []
    assert (store / "report.md").is_file()


def test_cli_bad_campaign_is_a_usage_error(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    bad = tmp_path / "bad.toml"
    bad.write_text('[plant]\nmodel = "servo"\nstifness = 1.0\n')
    assert main(["sweep", str(bad), "--out", str(tmp_path / "s")]) == 2
    assert "unknown key plant.stifness (did you mean stiffness?)" in capsys.readouterr().err
    assert main(["sweep", "report", str(tmp_path)]) == 2


def test_cli_unreachable_scheduler_exits_1(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    camp = _campaign_file(tmp_path, 1)
    code = main(["sweep", str(camp), "--out", str(tmp_path / "s"), "--scheduler", "tcp://127.0.0.1:9",
                 "--timeout", "2"])
    assert code == 1
    assert "no Dask scheduler answers at tcp://127.0.0.1:9" in capsys.readouterr().err


#: the sweep's command line with a gate: the driver stores its first part, then waits before storing
#: the second until a SIGINT comes (the gate prints GATED when it is reached)
_GATED_SWEEP = """
import sys, time
import previewctl.campaign.execute as execute

real, calls = execute.write_part, []

def gated(root, table):
    calls.append(table.num_rows)
    if len(calls) >= 2:
        print("\\nGATED", file=sys.stderr, flush=True)
        while True:  # the driver waits here, between two stored parts, for Ctrl-C
            time.sleep(0.01)
    return real(root, table)

execute.write_part = gated
from previewctl.cli import main

sys.exit(main(sys.argv[1:]))
"""


def test_ctrl_c_keeps_complete_parts_and_exits_130(tmp_path: Path) -> None:
    # SIGINT to the driver (what Ctrl-C sends): it cancels the tasks, closes its LocalCluster, exits
    # with 130 and says how to resume; the store holds complete parts only, and a rerun finishes it.
    # Deterministic: the SIGINT is sent when the driver, having stored its first part, waits at a
    # gate before the second (not at a time that may fall inside a write under load)
    camp = _campaign_file(tmp_path, 6)
    store = tmp_path / "store"
    env = dict(os.environ, OPENBLAS_NUM_THREADS="1")
    proc = subprocess.Popen([sys.executable, "-c", _GATED_SWEEP, "sweep", str(camp), "--out", str(store),
                             "--workers", "1", "--task-size", "3", "--no-report"], env=env, cwd=ROOT,
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, start_new_session=True,
                            preexec_fn=interactive_signals, text=True)
    # a bound on the whole run: the process group is killed after 180 s whatever happens
    guard = threading.Timer(180.0, lambda: os.killpg(proc.pid, signal.SIGKILL))
    guard.start()
    try:
        assert proc.stderr is not None
        seen = []
        for line in proc.stderr:  # ends at the gate, or at the end of the output if it never comes
            seen.append(line)
            if line.strip() == "GATED":
                break
        assert seen and seen[-1].strip() == "GATED", "".join(seen)
        os.kill(proc.pid, signal.SIGINT)
        _, rest = proc.communicate(timeout=120)
    finally:
        guard.cancel()
        if proc.poll() is None:
            os.killpg(proc.pid, signal.SIGKILL)
    err = "".join(seen) + rest
    assert proc.returncode == 130, err
    assert "interrupted: the finished tasks are stored" in err
    assert not list((store / "cases").glob(".tmp-*"))
    stored = finished_cases(store)
    assert stored.size == 3  # the first part: the second task's rows were held at the gate
    from previewctl.campaign import load_campaign

    spec = load_campaign(camp)
    run = run_campaign(spec, store, n_workers=1, processes=False, task_size=8)
    assert run.skipped == 3 and run.ran == 6 - 3
    assert same_rows(read_cases(store), run_serial(spec)) == []
