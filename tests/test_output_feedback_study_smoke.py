"""The output-feedback study still runs (a smoke run at its smallest size that writes nothing; no result asserted
beyond what the run itself computes: every table row is there and output feedback did not diverge on the nominal
plant)."""

from __future__ import annotations

from pathlib import Path

from _helpers import run_script

ROOT = Path(__file__).resolve().parent.parent


def _unchanged(paths: list[Path]) -> dict[Path, bytes | None]:
    return {p: (p.read_bytes() if p.exists() else None) for p in paths}


def test_output_feedback_study_quick() -> None:
    watched = [ROOT / "docs" / "output-feedback-study.md", ROOT / "docs" / "figures" / "output-feedback-study.png"]
    before = _unchanged(watched)
    out = run_script(ROOT / "examples" / "output_feedback_study.py", "--quick")
    for law in ("LQ", "H-inf"):  # the three error sums of each law (integrate="measurement", "estimate", "filtered")
        assert f"| non-minimum phase | {law}" in out
    assert "| non-minimum phase | LQ, sum y |" in out and "| non-minimum phase | LQ, sum C x_hat |" in out
    assert "| non-minimum phase | LQ, filtered sum |" in out
    assert "| non-minimum phase | input gain x1.4 |" in out
    rows = [line for line in out.splitlines() if line.startswith("| non-minimum phase | ")]
    # LQ: the three sums, input disturbance states; H-inf: the three sums; one mismatch
    assert len(rows) == 8 and all(row.split("|")[4].strip() != "all diverged" for row in rows[:7])
    cells = rows[7].split("|")
    # the steady offset on the mismatched plant: the default (filtered sum) leaves none, summing C x_hat
    # leaves one, with disturbance states none
    assert float(cells[6]) < 1e-9 and float(cells[-4]) > 1e-3 and float(cells[-2]) < 1e-9
    assert _unchanged(watched) == before  # --quick writes nothing
