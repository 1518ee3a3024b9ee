"""The API reference site (docs/api, Sphinx) builds from the numpydoc docstrings with warnings as errors.

So a docstring that breaks the reference (bad reST, a missing object) fails the tests, not a reader.
"""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import pytest

pytest.importorskip("sphinx")  # in the [test] extra; CI installs it

DOCS = Path(__file__).resolve().parent.parent / "docs" / "api"


def test_api_site_builds_without_warnings(tmp_path: Path) -> None:
    proc = subprocess.run(
        [sys.executable, "-m", "sphinx", "-b", "html", "-W", "--keep-going", "-q", "-d", str(tmp_path / "doctrees"),
         str(DOCS), str(tmp_path / "html")],
        capture_output=True, text=True, timeout=600,
    )
    assert proc.returncode == 0, proc.stderr
    page = (tmp_path / "html" / "interop.html").read_text()
    assert 'id="previewctl.interop.ClosedLoop"' in page and 'id="previewctl.interop.as_system"' in page
    design = (tmp_path / "html" / "design.html").read_text()
    assert "Parameters" in design and "design_preview" in design
