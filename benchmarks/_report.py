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


def load() -> str:
    """The machine's 1-minute load average (``os.getloadavg``), for the text of a section."""
    try:
        return f"{os.getloadavg()[0]:.1f}"
    except OSError:  # pragma: no cover - not on every platform
        return "unknown"


def _runs(fn: Callable[[], object], repeat: int, budget: float, clock: Callable[[], float]) -> list[float]:
    """Times of ``fn`` by ``clock`` over up to ``repeat`` runs, stopping once ``budget`` seconds are spent."""
    times: list[float] = []
    start = clock()
    for _ in range(max(repeat, 1)):
        t0 = clock()
        fn()
        times.append(clock() - t0)
        if clock() - start > budget:
            break
    return times


def median_time(fn: Callable[[], object], *, repeat: int, budget: float = 5.0) -> float:
    """Median wall time of ``fn`` over up to ``repeat`` runs within ``budget`` seconds."""
    return statistics.median(_runs(fn, repeat, budget, time.perf_counter))


def best_cpu_time(fn: Callable[[], object], *, repeat: int, budget: float = 5.0) -> float:
    """Smallest CPU time (``time.process_time``) of ``fn`` over up to ``repeat`` runs within ``budget`` s.

    CPU time, not wall time: on a shared, loaded machine the wall time of a Python loop counts the
    waits for a core; the CPU time counts the work, still inflated by contention (caches, clock),
    which on this machine moves single runs by up to 2x: the best of several runs is the steadiest
    figure (``timeit``'s choice).
    """
    return min(_runs(fn, repeat, budget, time.process_time))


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
