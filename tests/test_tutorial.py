"""docs/tutorial.md runs as written: its Python blocks in order, in one namespace, in a temporary folder.

The tutorial's own ``assert`` lines are its checks (against python-control's dlqr, sample_system and
step_response); this test adds that the figure it saves is a real PNG.
"""

from __future__ import annotations

import os
import re
from pathlib import Path

TUTORIAL = Path(__file__).resolve().parent.parent / "docs" / "tutorial.md"


def test_tutorial_runs(tmp_path: Path) -> None:
    blocks = re.findall(r"```python\n(.*?)```", TUTORIAL.read_text(), re.S)
    assert len(blocks) >= 6
    namespace: dict[str, object] = {}
    cwd = os.getcwd()
    os.chdir(tmp_path)
    try:
        for i, code in enumerate(blocks):
            exec(compile(code, f"docs/tutorial.md block {i + 1}", "exec"), namespace)
    finally:
        os.chdir(cwd)
    assert (tmp_path / "motor_loop_bode.png").read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    assert (tmp_path / "motor_step.png").read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    assert (tmp_path / "servo_limits.png").read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    # the figure is labelled with the names and units the tutorial gave the plant
    assert [a.get_ylabel() for a in namespace["fig"].axes] == [  # type: ignore[attr-defined]
        "theta [rad]", "error y - r: theta [rad]", "v [V]"]
