"""benchmarks/_report.write_section: replaces its own section and writes atomically."""

from __future__ import annotations

import importlib.util
import os
from pathlib import Path
from types import ModuleType

import pytest

BENCH = Path(__file__).resolve().parent.parent / "benchmarks"


def _report() -> ModuleType:
    spec = importlib.util.spec_from_file_location("_bench_report", BENCH / "_report.py")
    assert spec is not None and spec.loader is not None
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return mod


def test_write_section_appends_then_replaces_only_its_block(tmp_path: Path) -> None:
    rep = _report()
    doc = tmp_path / "benchmarks.md"
    rep.write_section("a", "first A", doc)
    rep.write_section("b", "only B", doc)
    rep.write_section("a", "second A", doc)
    text = doc.read_text()
    assert text.startswith("# Benchmarks")
    assert "first A" not in text and text.count("<!-- bench:a:start -->") == 1
    assert "second A" in text and "only B" in text
    assert text.index("second A") < text.index("only B")  # replaced in place, not moved


def test_write_section_failure_leaves_previous_file(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    rep = _report()
    doc = tmp_path / "benchmarks.md"
    rep.write_section("a", "kept", doc)
    before = doc.read_bytes()

    def fail(*_: object) -> None:
        raise OSError(28, "No space left on device")

    monkeypatch.setattr(os, "replace", fail)  # the rename of the temporary file onto docs fails
    with pytest.raises(OSError, match="No space left"):
        rep.write_section("a", "lost", doc)
    assert doc.read_bytes() == before
    assert sorted(p.name for p in tmp_path.iterdir()) == ["benchmarks.md"]  # no temporary left behind
