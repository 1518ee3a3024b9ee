"""Data loss / leftovers: a part write interrupted by Ctrl-C (issue 27).

A part is written to ``cases/.tmp-<token>-part-...`` flushed to disk, listed in the manifest and
renamed into place. A Ctrl-C (``KeyboardInterrupt``) inside that write used to leave the
``.tmp-*`` file behind; now the writer removes it before the interrupt goes on, and only a hard
kill can leave one, which the next sweep removes (``test_campaign_faults.py``). Run in process
(no Dask): the interrupt is raised inside the driver's write, where a Ctrl-C lands.
"""

from __future__ import annotations

import os
from pathlib import Path

import pytest
from _campaign import same_rows, servo

pytest.importorskip("pyarrow")

from previewctl.campaign import parse_campaign, read_cases, run_campaign, run_serial
from previewctl.campaign import store as store_module
from previewctl.campaign.store import scan_parts

SPEC = {"campaign": {"samples": 3}, "metrics": {"names": ["iae", "overshoot_pct"]}}


def _spec() -> object:
    return parse_campaign(servo(**SPEC))


def _interrupt_fsync(monkeypatch: pytest.MonkeyPatch, *, at: int) -> list[int]:
    """Raise KeyboardInterrupt at the ``at``-th ``os.fsync`` of the store's writers (1-based)."""
    calls: list[int] = []
    real = os.fsync

    def fsync(fd: int) -> None:
        calls.append(fd)
        if len(calls) == at:
            raise KeyboardInterrupt
        real(fd)

    monkeypatch.setattr(store_module.os, "fsync", fsync)
    return calls


@pytest.mark.parametrize(("at", "where"), [(2, "the part's own flush"), (3, "the manifest's flush")])
def test_ctrl_c_inside_a_part_write_leaves_no_temporary_file(tmp_path: Path, monkeypatch: pytest.MonkeyPatch,
                                                             at: int, where: str) -> None:
    # the store's fsyncs in order: campaign.json, then per part: the part's data, the manifest line
    calls = _interrupt_fsync(monkeypatch, at=at)
    with pytest.raises(KeyboardInterrupt):
        run_campaign(_spec(), tmp_path, execution="process", task_size=2)
    assert len(calls) == at, where
    assert not list(tmp_path.rglob(".tmp-*")), where
    scan = scan_parts(tmp_path)
    assert scan.damaged == [] and scan.sound == []  # the interrupted part is absent, not half there
    monkeypatch.undo()
    # the next sweep completes the campaign: every case once, equal to the serial run
    run_campaign(_spec(), tmp_path, execution="process", task_size=2)
    assert same_rows(read_cases(tmp_path), run_serial(_spec())) == []
    assert not list(tmp_path.rglob(".tmp-*"))


def test_ctrl_c_inside_the_campaign_file_write_leaves_no_temporary_file(
        tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    _interrupt_fsync(monkeypatch, at=1)
    with pytest.raises(KeyboardInterrupt):
        run_campaign(_spec(), tmp_path, execution="process", task_size=2)
    assert not list(tmp_path.rglob(".tmp-*")) and not (tmp_path / "campaign.json").exists()
