"""The command line, run as a user runs it: the real entry point, in a subprocess."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import numpy as np

import previewctl as pc


def run(*args: str) -> subprocess.CompletedProcess[str]:
    return subprocess.run([sys.executable, "-m", "previewctl", *args], capture_output=True, text=True, timeout=120)


def test_example_servo_writes_the_gains(tmp_path: Path) -> None:
    out = tmp_path / "gains.json"
    proc = run("example", "servo", "--json-out", str(out))
    assert proc.returncode == 0, proc.stderr
    assert "H-infinity, gamma = 27.36" in proc.stdout and "minimal feasible gamma" in proc.stdout
    data = json.loads(out.read_text())
    # the numbers written are the library's own
    ctrl = pc.design_preview(pc.models.servomechanism(), Q=20, R=1, horizon=7, gamma=27.36)
    np.testing.assert_allclose(np.array(data["hinf"]["Kd"]), ctrl.Kd, rtol=1e-12)
    assert data["hinf"]["augmented_rel_diff"] < 1e-8
    assert data["minimal_gamma"] == pc.minimal_gamma(pc.models.servomechanism(), Q=20, R=1, horizon=7)


def test_usage_error_exits_2() -> None:
    proc = run("example", "nosuchmodel")
    assert proc.returncode == 2
    assert "Invalid value" in proc.stderr


def test_help_and_version() -> None:
    helped = run("--help")
    assert helped.returncode == 0
    assert "example" in helped.stdout
    proc = run("--version")
    assert proc.returncode == 0 and pc.__version__ in proc.stdout


def test_walk_default_plan_writes_csv_and_figures(tmp_path: Path) -> None:
    proc = run("walk", "--out", str(tmp_path))
    assert proc.returncode == 0, proc.stderr
    header = (tmp_path / "walk.csv").read_text().splitlines()[0]
    # the API's columns first, then the CoM velocity, acceleration and jerk (issue 12)
    assert header.replace(" ", "") == ("t,zmp_ref_x,zmp_ref_y,zmp_x,zmp_y,com_x,com_y,"
                                       "com_vx,com_vy,com_ax,com_ay,jerk_x,jerk_y")
    data = np.loadtxt(tmp_path / "walk.csv", delimiter=",", skiprows=1)
    assert data.shape[1] == 13 and data.shape[0] > 1000
    assert sorted(p.name for p in tmp_path.glob("*.png"))


def test_walk_config_error_exits_2(tmp_path: Path) -> None:
    cfg = tmp_path / "bad.toml"
    cfg.write_text("[robot]\nzcc = 0.8\n")
    proc = run("walk", str(cfg), "--out", str(tmp_path / "out"))
    assert proc.returncode == 2
    assert "zcc" in proc.stderr
