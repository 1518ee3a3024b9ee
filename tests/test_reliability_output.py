"""Interrupted output: files appear complete or not at all, Ctrl-C exits 130, inputs are never overwritten.

The fault class of issue 11 item 2 (docs/reliability.md). The Ctrl-C cases send a real SIGINT to
the real console command in a subprocess; the fault-injection test kills ``previewctl reproduce
servo`` at random points (seeded) and checks that no file under a final name is ever partial.
"""

from __future__ import annotations

import json
import os
import shutil
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest
from _helpers import interactive_signals

from previewctl import _atomic
from previewctl.cli import main

EXE = shutil.which("previewctl", path=str(Path(sys.executable).parent))
needs_exe = pytest.mark.skipif(EXE is None, reason="the previewctl console script is not installed")
posix_only = pytest.mark.skipif(os.name != "posix", reason="POSIX signals")
ENV = {**os.environ, "OPENBLAS_NUM_THREADS": "1"}


def leftovers(folder: Path) -> list[str]:
    return sorted(p.name for p in folder.rglob("*") if _atomic.PARTIAL in p.name or "staging" in p.name)


# -- the writers -------------------------------------------------------------------------
def test_a_failed_write_keeps_the_previous_file(tmp_path: Path) -> None:
    target = tmp_path / "metrics.json"
    _atomic.write_json(target, {"old": 1})

    def interrupted_write() -> None:
        with _atomic.open_atomic(target) as fh:
            fh.write('{"new": ')
            raise RuntimeError("boom")

    with pytest.raises(RuntimeError, match="boom"):
        interrupted_write()
    assert json.loads(target.read_text()) == {"old": 1}
    assert leftovers(tmp_path) == []


def test_json_that_cannot_be_written_touches_nothing(tmp_path: Path) -> None:
    target = tmp_path / "gains.json"
    with pytest.raises(ValueError, match="Out of range float values"):
        _atomic.write_json(target, {"K": float("nan")}, allow_nan=False)
    assert not target.exists() and leftovers(tmp_path) == []


def test_a_figure_that_fails_while_saving_keeps_the_previous_png(tmp_path: Path) -> None:
    target = tmp_path / "figure.png"
    _atomic.write_bytes(target, b"previous")

    class HalfFigure:
        def savefig(self, path: Path, **kw: object) -> None:
            Path(path).write_bytes(b"\x89PNG half")  # a partial file under the temporary name ...
            raise KeyboardInterrupt  # ... then Ctrl-C

    with pytest.raises(KeyboardInterrupt):
        _atomic.savefig(HalfFigure(), target)
    assert target.read_bytes() == b"previous" and leftovers(tmp_path) == []


def test_savefig_writes_a_complete_png_with_the_format_of_the_suffix(tmp_path: Path) -> None:
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    fig = Figure(figsize=(2, 2))
    FigureCanvasAgg(fig)
    fig.subplots().plot([0, 1], [0, 1])
    out = _atomic.savefig(fig, tmp_path / "sub" / "f.png", dpi=50)
    data = out.read_bytes()
    # a PNG starts with its signature and ends with the IEND chunk (PNG specification, section 5)
    assert data.startswith(b"\x89PNG\r\n\x1a\n") and data.endswith(b"IEND\xaeB`\x82")
    assert leftovers(tmp_path) == []


def test_staged_folder_swaps_whole_or_not_at_all(tmp_path: Path) -> None:
    final = tmp_path / "servo"
    with _atomic.staged_folder(final) as d:
        (d / "a.txt").write_text("one")
    assert (final / "a.txt").read_text() == "one"
    # an interrupted second build leaves the first complete folder and no staging folder

    def interrupted_build() -> None:
        with _atomic.staged_folder(final) as d:
            (d / "a.txt").write_text("two")
            raise KeyboardInterrupt

    with pytest.raises(KeyboardInterrupt):
        interrupted_build()
    assert sorted(p.name for p in tmp_path.iterdir()) == ["servo"]
    assert (final / "a.txt").read_text() == "one"
    # a staging folder a killed run left is replaced; the new set replaces the old one whole
    (tmp_path / "servo.incomplete").mkdir()
    (tmp_path / "servo.incomplete" / "stale.txt").write_text("x")
    with _atomic.staged_folder(final) as d:
        (d / "b.txt").write_text("three")
    assert sorted(p.name for p in final.iterdir()) == ["b.txt"]
    assert sorted(p.name for p in tmp_path.iterdir()) == ["servo"]


def test_staged_files_leave_the_folder_as_it_was_on_failure(tmp_path: Path) -> None:
    (tmp_path / "keep.txt").write_text("mine")
    (tmp_path / "metrics.json").write_text("old")

    def failed_set() -> None:
        with _atomic.staged_files(tmp_path) as d:
            (d / "metrics.json").write_text("new")
            raise OSError("disk full")

    with pytest.raises(OSError, match="disk full"):
        failed_set()
    assert sorted(p.name for p in tmp_path.iterdir()) == ["keep.txt", "metrics.json"]
    assert (tmp_path / "metrics.json").read_text() == "old"
    with _atomic.staged_files(tmp_path) as d:
        (d / "metrics.json").write_text("new")
    assert (tmp_path / "metrics.json").read_text() == "new" and (tmp_path / "keep.txt").exists()


# -- an output over an input ---------------------------------------------------------------
SERVO_TOML = """[system]
model = "servo"
[design]
Q = 20
R = 1
horizon = 7
"""


def test_design_refuses_to_write_its_json_over_the_config(tmp_path: Path, capsys: pytest.CaptureFixture[str],
                                                           monkeypatch: pytest.MonkeyPatch) -> None:
    cfg = tmp_path / "x.toml"
    cfg.write_text(SERVO_TOML)
    monkeypatch.chdir(tmp_path)
    for out in ("x.toml", str(cfg), "./sub/../x.toml"):
        (tmp_path / "sub").mkdir(exist_ok=True)
        assert main(["design", "x.toml", "--json-out", out]) == 2
        err = capsys.readouterr().err
        assert "refusing to write over the input file" in err and "x.toml" in err
        assert cfg.read_text() == SERVO_TOML
    os.symlink(cfg, tmp_path / "link.json")
    assert main(["design", "x.toml", "--json-out", "link.json"]) == 2
    assert cfg.read_text() == SERVO_TOML


def test_simulate_refuses_to_write_over_its_csv_reference(tmp_path: Path,
                                                          capsys: pytest.CaptureFixture[str]) -> None:
    data = "t,theta\n0,0\n1,1\n10,1\n"
    (tmp_path / "simulation.csv").write_text(data)
    cfg = tmp_path / "c.toml"
    cfg.write_text(SERVO_TOML + '[reference]\nkind = "csv"\npath = "simulation.csv"\n')
    assert main(["simulate", str(cfg), "--out", str(tmp_path)]) == 2
    assert "refusing to write over the input file" in capsys.readouterr().err
    assert (tmp_path / "simulation.csv").read_text() == data
    assert sorted(p.name for p in tmp_path.iterdir()) == ["c.toml", "simulation.csv"]


# -- Ctrl-C and SIGTERM, real signals to the real command ------------------------------------
def _start(args: list[str], **kw: object) -> subprocess.Popen[str]:
    return subprocess.Popen(args, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, env=ENV,
                            preexec_fn=interactive_signals, **kw)  # type: ignore[call-overload]


def _wait_for(proc: subprocess.Popen[str], line: str, timeout: float = 60.0) -> None:
    """Read stderr until ``line`` appears (the command got that far)."""
    assert proc.stderr is not None
    end = time.monotonic() + timeout
    while time.monotonic() < end:
        got = proc.stderr.readline()
        if line in got:
            return
        if not got and proc.poll() is not None:
            break
    raise AssertionError(f"never saw {line!r}")


@posix_only
@needs_exe
def test_ctrl_c_during_a_run_exits_130_with_one_line(tmp_path: Path) -> None:
    assert EXE is not None
    proc = _start([EXE, "reproduce", "servo", "--out", str(tmp_path)])
    _wait_for(proc, "simulating")  # the progress label: the run has started
    proc.send_signal(signal.SIGINT)
    _, err = proc.communicate(timeout=60)
    assert proc.returncode == 130, err
    assert "Traceback" not in err
    assert err.strip().splitlines()[-1] == "previewctl: interrupted"
    assert leftovers(tmp_path) == [] and not (tmp_path / "servo.incomplete").exists()


@posix_only
@needs_exe
def test_ctrl_c_while_the_package_is_imported_exits_130(tmp_path: Path) -> None:
    # the console command's module, started the way its script starts it; the signal is sent
    # 20 ms after its main() is called, while previewctl, numpy and scipy are being imported
    # (which takes several times longer)
    code = ("import sys, _previewctl_entry as e; sys.argv = ['previewctl', 'reproduce', 'servo', '--out', "
            "sys.argv[1]]; sys.stderr.write('ready\\n'); sys.stderr.flush(); sys.exit(e.main())")
    proc = _start([sys.executable, "-c", code, str(tmp_path)])
    _wait_for(proc, "ready")
    time.sleep(0.02)
    proc.send_signal(signal.SIGINT)
    _, err = proc.communicate(timeout=60)
    assert proc.returncode == 130, err
    assert "Traceback" not in err and err.strip().splitlines()[-1] == "previewctl: interrupted"
    assert not (tmp_path / "servo").exists()


@posix_only
@needs_exe
def test_sigterm_exits_143_and_cleans_up(tmp_path: Path) -> None:
    assert EXE is not None
    proc = _start([EXE, "reproduce", "servo", "--out", str(tmp_path)])
    _wait_for(proc, "simulating")
    proc.send_signal(signal.SIGTERM)
    _, err = proc.communicate(timeout=60)
    assert proc.returncode == 143, err
    assert "Traceback" not in err and err.strip().splitlines()[-1] == "previewctl: terminated"
    assert leftovers(tmp_path) == [] and not (tmp_path / "servo.incomplete").exists()


# -- fault injection: kill `previewctl reproduce servo` at random points -----------------------
@posix_only
@needs_exe
def test_reproduce_killed_at_random_points_never_leaves_a_partial_file(tmp_path: Path) -> None:
    assert EXE is not None
    ref_dir = tmp_path / "reference"
    t0 = time.monotonic()
    done = subprocess.run([EXE, "reproduce", "servo", "--out", str(ref_dir)], capture_output=True,
                          text=True, env=ENV, timeout=300)
    duration = time.monotonic() - t0
    assert done.returncode == 0, done.stderr
    # the run is deterministic (same machine, same libraries): a complete file equals the reference
    reference = {p.name: p.read_bytes() for p in (ref_dir / "servo").iterdir()}
    assert sorted(reference) == ["figure2.png", "metrics.csv", "metrics.json", "report.md"]

    out = tmp_path / "out"
    rng = np.random.default_rng(11)
    # kill points over the whole run, most of them late, where the files are written
    delays = np.sort(rng.uniform(0.3, 1.1, size=3)) * duration
    kinds = [signal.SIGKILL, signal.SIGINT, signal.SIGKILL]
    outcomes = []
    for delay, kind in zip(delays, kinds, strict=True):
        proc = _start([EXE, "reproduce", "servo", "--out", str(out)])
        time.sleep(float(delay))
        proc.send_signal(kind)
        proc.communicate(timeout=120)
        outcomes.append(proc.returncode)
        final = out / "servo"
        if final.exists():
            files = {p.name: p.read_bytes() for p in final.iterdir()}
            assert files == reference, f"a partial or mixed folder after a kill at {delay:.2f} s"
        # nothing else under a final name: only the staging or previous folder of the swap
        for p in out.iterdir() if out.exists() else ():
            assert p.name in ("servo", "servo.incomplete", "servo.previous"), p.name
            if p.name == "servo.previous":
                assert {q.name: q.read_bytes() for q in p.iterdir()} == reference
        if kind == signal.SIGINT:
            assert proc.returncode in (0, 130), proc.returncode
    # the next complete run clears what the kills left
    again = subprocess.run([EXE, "reproduce", "servo", "--out", str(out)], capture_output=True, text=True,
                           env=ENV, timeout=300)
    assert again.returncode == 0, again.stderr
    assert sorted(p.name for p in out.iterdir()) == ["servo"]
    assert {p.name: p.read_bytes() for p in (out / "servo").iterdir()} == reference
    assert len(outcomes) == 3


def test_staged_folder_replaces_a_file_in_the_way(tmp_path: Path) -> None:
    (tmp_path / "servo").write_text("a file where the results go")
    with _atomic.staged_folder(tmp_path / "servo") as d:
        (d / "report.md").write_text("new")
    assert sorted(p.name for p in tmp_path.iterdir()) == ["servo"]
    assert (tmp_path / "servo" / "report.md").read_text() == "new"


def test_a_run_killed_inside_the_swap_gets_its_previous_result_back(tmp_path: Path) -> None:
    # what a SIGKILL between the two renames leaves: the previous result as servo.previous
    (tmp_path / "servo.previous").mkdir()
    (tmp_path / "servo.previous" / "report.md").write_text("previous")

    def failed_build() -> None:
        with _atomic.staged_folder(tmp_path / "servo"):
            raise RuntimeError("the next run fails too")

    with pytest.raises(RuntimeError):
        failed_build()
    assert sorted(p.name for p in tmp_path.iterdir()) == ["servo"]
    assert (tmp_path / "servo" / "report.md").read_text() == "previous"
