"""The API reference site (docs/api, Sphinx) builds from the numpydoc docstrings with warnings as errors.

So a docstring that breaks the reference (bad reST, a missing object) fails the tests, not a reader.
"""

from __future__ import annotations

import contextlib
import io
import warnings
from html import unescape
from pathlib import Path

import pytest

pytest.importorskip("sphinx")  # in the [test] extra; CI installs it

DOCS = Path(__file__).resolve().parent.parent / "docs" / "api"


def test_api_site_builds_without_warnings(tmp_path: Path) -> None:
    # `sphinx-build -W` in this process (sphinx.cmd.build.build_main, the command's own entry): the
    # same build and exit status, without an interpreter and the library's import of its own
    from sphinx.cmd.build import build_main

    err = io.StringIO()
    with contextlib.redirect_stderr(err), contextlib.redirect_stdout(io.StringIO()), warnings.catch_warnings():
        warnings.simplefilter("ignore")  # Sphinx's own deprecations (napoleon), as the command's stderr had them
        status = build_main(["-b", "html", "-W", "--keep-going", "-q", "-d", str(tmp_path / "doctrees"),
                             str(DOCS), str(tmp_path / "html")])
    assert status == 0, err.getvalue()
    page = (tmp_path / "html" / "interop.html").read_text()
    assert 'id="previewctl.interop.ClosedLoop"' in page and 'id="previewctl.interop.as_system"' in page
    design = (tmp_path / "html" / "design.html").read_text()
    assert "Parameters" in design and "design_preview" in design
    # issue 26: the campaigns and the self-tuning redesign codes have their pages, and the math is
    # rendered offline by the MathJax bundled in docs/api/_static (no CDN)
    from previewctl.adaptive.self_tuning import REDESIGN_CODES

    html = tmp_path / "html"
    campaign = (html / "campaign.html").read_text()
    assert 'id="previewctl.campaign.run_campaign"' in campaign and 'id="previewctl.campaign.parse_campaign"' in campaign
    # the page's text with Sphinx's typographic quotes made plain again
    adaptive = unescape((html / "adaptive.html").read_text()).replace("\u2018", "'").replace("\u2019", "'")
    for code, meaning in REDESIGN_CODES.items():  # the table says what the library says
        assert meaning in adaptive, (code, meaning)
    assert "_static/mathjax/tex-svg.js" in design and "cdn." not in design
    assert (html / "_static" / "mathjax" / "tex-svg.js").stat().st_size > 1_000_000

