"""Shared helpers of the benchmarks: timing, machine description, docs/benchmarks.md sections."""

from __future__ import annotations

import os
import platform
import re
import statistics
import time
from collections.abc import Callable
from pathlib import Path

import numpy as np
import scipy

from previewctl._atomic import write_text

DOC = Path(__file__).resolve().parent.parent / "docs" / "benchmarks.md"

HEADER = """# Benchmarks

Written by the scripts in `benchmarks/`; each section is replaced when its script
runs again. Times are medians of repeated runs in one process; ratios compare
methods measured in the same run on the same machine, which is noisy (2 shared
cores), so read the ratios, not the absolute times.
"""


def machine() -> str:
    """One line describing the machine and the numerical stack."""
    cpu = platform.processor() or "unknown CPU"
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith("model name"):
                cpu = line.split(":", 1)[1].strip()
                break
    except OSError:
        pass
    return (
        f"{cpu}, {os.cpu_count()} cores, Python {platform.python_version()}, "
        f"numpy {np.__version__}, scipy {scipy.__version__}, {platform.system()} {platform.machine()}"
    )


def median_time(fn: Callable[[], object], *, repeat: int, budget: float = 5.0) -> float:
    """Median wall time of ``fn`` over up to ``repeat`` runs within ``budget`` seconds."""
    times: list[float] = []
    start = time.perf_counter()
    for _ in range(max(repeat, 1)):
        t0 = time.perf_counter()
        fn()
        times.append(time.perf_counter() - t0)
        if time.perf_counter() - start > budget:
            break
    return statistics.median(times)


def write_section(name: str, body: str, doc: Path = DOC) -> Path:
    """Replace (or append) the section ``name`` of ``doc`` with ``body``, atomically.

    The new text is written to a temporary file beside ``doc`` and renamed onto it
    (:func:`previewctl._atomic.write_text`), so an interrupted run leaves the previous
    file whole (never a half-written one).
    """
    start, end = f"<!-- bench:{name}:start -->", f"<!-- bench:{name}:end -->"
    text = doc.read_text() if doc.exists() else HEADER
    block = f"{start}\n{body.rstrip()}\n{end}"
    pattern = re.compile(re.escape(start) + ".*?" + re.escape(end), re.S)
    text = pattern.sub(lambda _: block, text) if pattern.search(text) else text.rstrip() + "\n\n" + block + "\n"
    write_text(doc, text)
    return doc
