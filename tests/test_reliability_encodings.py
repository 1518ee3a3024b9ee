"""Encodings and malformed text files: one line naming the file and the problem, exit code 2.

The fault class "encodings" of issue 11 item 3 (docs/reliability.md, docs/cli.md): a config or a
CSV saved as latin-1, a UTF-8 byte-order mark, a header-less CSV whose first row is bad. The
commands run in-process through ``previewctl.cli.main`` (the entry point).
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from previewctl.cli import main

SERVO_TOML = """[system]
model = "servo"
[design]
Q = 20
R = 1
horizon = 7
"""


def one_line(err: str) -> str:
    """The one error line of ``err``; besides it only click's usage preamble."""
    assert "Traceback" not in err, err
    lines = [ln for ln in err.splitlines() if ln.startswith("Error")]
    assert len(lines) == 1, err
    return lines[0]


def test_a_latin1_config_is_one_line_and_exit_2(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    p = tmp_path / "latin.toml"
    p.write_bytes(("# r\xe9glage du servo\n" + SERVO_TOML).encode("latin-1"))
    assert main(["design", str(p)]) == 2
    line = one_line(capsys.readouterr().err)
    assert str(p) in line and "not UTF-8 text (byte 0xe9 on line 1)" in line and "save the file as UTF-8" in line


def test_a_latin1_walk_config_is_one_line_and_exit_2(tmp_path: Path,
                                                     capsys: pytest.CaptureFixture[str]) -> None:
    p = tmp_path / "walk.toml"
    p.write_bytes("[robot]\n# hauteur du centre de gravit\xe9\nzc = 0.8\n".encode("latin-1"))
    assert main(["walk", str(p), "--out", str(tmp_path / "out")]) == 2
    line = one_line(capsys.readouterr().err)
    assert "walk.toml" in line and "byte 0xe9 on line 2" in line
    assert not (tmp_path / "out").exists()


def test_a_utf8_config_with_a_byte_order_mark_is_read(tmp_path: Path) -> None:
    p = tmp_path / "bom.toml"
    p.write_bytes(b"\xef\xbb\xbf" + SERVO_TOML.encode())
    assert main(["design", str(p)]) == 0


def _csv_config(tmp_path: Path, data: bytes) -> Path:
    (tmp_path / "ref.csv").write_bytes(data)
    p = tmp_path / "csv.toml"
    p.write_text(SERVO_TOML + '[reference]\nkind = "csv"\npath = "ref.csv"\n')
    return p


def test_a_latin1_csv_is_one_line_and_exit_2(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    p = _csv_config(tmp_path, "t,\xe9chelon\n0,0\n1,1\n".encode("latin-1"))
    assert main(["simulate", str(p), "--out", str(tmp_path / "out")]) == 2
    line = one_line(capsys.readouterr().err)
    assert "reference.path" in line and "ref.csv" in line and "not UTF-8 text (byte 0xe9 on line 1)" in line


def test_a_headerless_csv_with_a_bad_first_row_is_an_error_not_a_header(
        tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    p = _csv_config(tmp_path, b"0,1x\n1,1\n2,1\n")
    assert main(["simulate", str(p), "--out", str(tmp_path / "out")]) == 2
    line = one_line(capsys.readouterr().err)
    assert "ref.csv line 1: expected numbers, got '1x'" in line


def test_a_header_line_is_still_skipped_and_a_headerless_file_keeps_its_first_row(tmp_path: Path) -> None:
    from previewctl.config.signals import _read_csv

    (tmp_path / "h.csv").write_text("t,theta\n0,0.5\n2,1\n")
    (tmp_path / "n.csv").write_text("0,0.5\n2,1\n")
    # both files hold the same two rows (written above): the header is the only difference
    for name in ("h.csv", "n.csv"):
        t, r = _read_csv(tmp_path / name, 1)
        np.testing.assert_array_equal(t, [0.0, 2.0])
        np.testing.assert_array_equal(r[:, 0], [0.5, 1.0])
