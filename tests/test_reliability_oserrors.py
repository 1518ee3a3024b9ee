"""OS errors: one line naming the file and the problem, the documented exit code.

The fault class "OS errors" of issue 11 item 3 (docs/reliability.md, docs/cli.md): an output
folder that cannot be written (read-only, a file in the way), a file that cannot be read. The
commands run in-process through ``previewctl.cli.main`` (the entry point). Encodings are in
test_reliability_encodings.py.
"""

from __future__ import annotations

import os
from pathlib import Path

import pytest

from previewctl import _atomic
from previewctl.cli import main

SERVO_TOML = """[system]
model = "servo"
[design]
Q = 20
R = 1
horizon = 7
"""
STEP = '[reference]\nkind = "step"\nvalue = 1\n[simulation]\nsteps = 40\n'
root = pytest.mark.skipif(os.name != "posix" or os.geteuid() == 0,
                          reason="permissions do not bind root (the other tests here cover the path)")


def one_line(err: str) -> str:
    """The one error line of ``err``; besides it only click's usage preamble or progress labels."""
    assert "Traceback" not in err, err
    lines = [ln for ln in err.splitlines() if ln.startswith("Error")]
    assert len(lines) == 1, err
    return lines[0]


@pytest.fixture
def cfg(tmp_path: Path) -> Path:
    p = tmp_path / "servo.toml"
    p.write_text(SERVO_TOML + STEP)
    return p


# -- outputs that cannot be written ------------------------------------------------------------
@pytest.mark.parametrize("command", ["design", "simulate", "walk", "reproduce", "example"])
def test_an_output_under_a_file_is_one_line_and_exit_2(command: str, cfg: Path, tmp_path: Path,
                                                        capsys: pytest.CaptureFixture[str]) -> None:
    blocker = tmp_path / "a_file"
    blocker.write_text("not a folder")
    out = blocker / "out"
    argv = {
        "design": ["design", str(cfg), "--json-out", str(out / "g.json")],
        "simulate": ["simulate", str(cfg), "--out", str(out)],
        "walk": ["walk", "--out", str(out)],
        "reproduce": ["reproduce", "servo", "--out", str(out)],
        "example": ["example", "servo", "--json-out", str(out / "g.json")],
    }[command]
    assert main(argv) == 2
    line = one_line(capsys.readouterr().err)
    assert line.startswith("Error: ") and str(out) in line
    assert "Not a directory" in line or "File exists" in line
    assert blocker.read_text() == "not a folder"


def test_a_permission_error_names_the_final_file_not_the_temporary_one(
        cfg: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str], monkeypatch: pytest.MonkeyPatch) -> None:
    # what a read-only folder does to the rename, simulated so that it binds root too
    def refuse(src: object, dst: object) -> None:
        raise PermissionError(13, "Permission denied", str(src))

    monkeypatch.setattr(_atomic.os, "replace", refuse)
    out = tmp_path / "gains.json"
    assert main(["design", str(cfg), "--json-out", str(out)]) == 2
    line = one_line(capsys.readouterr().err)
    assert line == f"Error: {out}: cannot write: Permission denied"
    assert list(tmp_path.iterdir()) == [cfg]  # no temporary file left


@root
@pytest.mark.parametrize("command", ["design", "simulate", "walk", "reproduce"])
def test_a_read_only_folder_is_one_line_and_exit_2(command: str, cfg: Path, tmp_path: Path,
                                                    capsys: pytest.CaptureFixture[str]) -> None:
    ro = tmp_path / "ro"
    ro.mkdir()
    ro.chmod(0o555)
    try:
        argv = {
            "design": ["design", str(cfg), "--json-out", str(ro / "g.json")],
            "simulate": ["simulate", str(cfg), "--out", str(ro)],
            "walk": ["walk", "--out", str(ro)],
            "reproduce": ["reproduce", "servo", "--out", str(ro)],
        }[command]
        assert main(argv) == 2
        line = one_line(capsys.readouterr().err)
        assert str(ro) in line and "Permission denied" in line
        assert list(ro.iterdir()) == []
    finally:
        ro.chmod(0o755)


def test_an_unreadable_config_is_one_line(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    from previewctl.config import load_config
    from previewctl.errors import ConfigError

    with pytest.raises(ConfigError, match=r"missing\.toml: cannot read: No such file or directory"):
        load_config(tmp_path / "missing.toml")


@pytest.mark.skipif(os.name != "posix", reason="POSIX pipes")
def test_a_closed_stdout_pipe_ends_quietly(cfg: Path) -> None:
    # `previewctl design ... | head -0`: the reader is gone before the first line is written
    import subprocess
    import sys

    proc = subprocess.Popen([sys.executable, "-m", "previewctl", "design", str(cfg)], stdout=subprocess.PIPE,
                            stderr=subprocess.PIPE)
    assert proc.stdout is not None and proc.stderr is not None
    proc.stdout.close()
    err = proc.stderr.read().decode()
    proc.wait(timeout=120)
    assert proc.returncode == 1 and err == ""
