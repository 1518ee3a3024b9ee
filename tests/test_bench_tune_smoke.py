"""The tuning page's latency benchmark still runs (a smoke run that writes nothing; no timing asserted)."""

from __future__ import annotations

import pytest
from _helpers import quick_run_writes_nothing

from previewctl.tune.browser import missing


@pytest.mark.skipif(missing() is not None, reason=f"no browser to drive: {missing()}")
def test_bench_tune_quick() -> None:
    out = quick_run_writes_nothing("bench_tune.py")
    assert "| servo | 151 | 7 | 1 |" in out and "| cart-table | 300 | 40 | 1 |" in out
