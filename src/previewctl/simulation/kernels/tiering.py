"""When the compiled adaptive kernel pays: a cost estimate against the plain loop.

The compiled adaptive loop (:mod:`._adaptive_compiled`) runs a sample in about
0.5 us where the plain loop needs 40-100 us, but its first call in a process
must import numba (about 0.3 s of CPU) and either load the kernel from
numba's on-disk cache (about 0.2 s) or, with a cold cache, compile it (about
10 s of CPU here; ``docs/benchmarks.md``, section "cold start"). So
:func:`use_compiled` compares the estimated costs of the two routes for the
run at hand and picks the cheaper:

- plain: ``N * (PLAIN_BASE + PLAIN_PER_ENTRY * nz)`` (``nz`` the regressor's size);
- compiled: ``N * COMPILED_STEP``, plus what the process still lacks: the numba
  import (:data:`IMPORT_SECONDS`), the cache load (:data:`LOAD_SECONDS`) when a
  cache entry of the kernel is on disk, the compilation (:data:`COMPILE_SECONDS`)
  when it is not.

A cold compilation is also started once the plain-loop time already spent in
this process on runs that the kernel could have taken reaches
:data:`COMPILE_SECONDS` (many medium runs pay for it together), and
:func:`compile_now` compiles (and caches) it on request, for example once
after installation. No numba import happens unless the compiled route wins.
"""

from __future__ import annotations

import functools
import hashlib
import importlib.util
import os
import re
import sys
from pathlib import Path

__all__ = ["COMPILE_SECONDS", "compile_now", "estimated_costs", "use_compiled"]

PLAIN_BASE = 40e-6  # s per sample of the plain adaptive loop (servo, h = 7: 40-75 us)
PLAIN_PER_ENTRY = 0.15e-6  # s per sample and regressor entry (cart-table, h = 320: about 90 us)
COMPILED_STEP = 0.5e-6  # s per sample of the compiled loop (servo and cart-table, 0.5-1.3 us)
IMPORT_SECONDS = 0.3  # importing numba and the kernel module
LOAD_SECONDS = 0.25  # loading the compiled kernel from numba's cache
COMPILE_SECONDS = 10.0  # compiling it with a cold cache

_MODULE = Path(__file__).with_name("_adaptive_compiled.py")
#: estimated plain-loop seconds spent in this process on adaptive runs the kernel could have taken
_spent = 0.0


def _numba_available() -> bool:
    return "numba" in sys.modules or importlib.util.find_spec("numba") is not None


def _compiled_in_process() -> bool:
    mod = sys.modules.get(f"{__package__}._adaptive_compiled")
    return bool(mod is not None and mod.HAVE_NUMBA and getattr(mod.loop, "signatures", None))


def _cache_dirs() -> list[Path]:
    """Where numba may keep the kernel's cache, in its own order of preference.

    ``NUMBA_CACHE_DIR`` when set (numba then uses only it), else ``__pycache__`` beside the
    module, else the user-wide cache; outside the tree numba names the folder after the source
    folder and the SHA-1 of its path (``numba.core.caching._CacheLocator``).
    """
    source_dir = str(_MODULE.parent.resolve())
    sub = "_".join([os.path.basename(source_dir), hashlib.sha1(source_dir.encode()).hexdigest()])
    chosen = os.environ.get("NUMBA_CACHE_DIR")
    if chosen:
        return [Path(chosen) / sub]
    user = Path(os.environ.get("XDG_CACHE_HOME") or Path.home() / ".cache") / "numba" / sub
    return [_MODULE.parent / "__pycache__", user]


@functools.cache
def _loop_line() -> int | None:
    """The line numba names ``loop``'s cache after: its decorator's (read once per process)."""
    try:
        text = _MODULE.read_text()
    except OSError:
        return None
    match = re.search(r"^def loop\(", text, re.M)
    return None if match is None else text.count("\n", 0, match.start())


def index_path(folder: Path) -> Path | None:
    """numba's index file of ``loop`` in ``folder``: ``<module>.loop-<first line>.py<XY>.nbi``."""
    line = _loop_line()
    if line is None:
        return None
    return folder / f"{_MODULE.stem}.loop-{line}.py{sys.version_info.major}{sys.version_info.minor}.nbi"


def _cached_on_disk() -> bool:
    """A numba cache index of ``loop`` for the current source exists (checked without importing numba).

    numba stores the source's modification time in the index; an index older than the source
    is stale and counts as absent.
    """
    try:
        mtime = _MODULE.stat().st_mtime
        for folder in _cache_dirs():
            index = index_path(folder)
            if index is not None and index.exists() and index.stat().st_mtime >= mtime:
                return True
    except OSError:
        pass
    return False


def estimated_costs(steps: int, regressor_size: int) -> tuple[float, float]:
    """Estimated seconds of ``(plain, compiled)`` for a run, given what this process already has."""
    plain = steps * (PLAIN_BASE + PLAIN_PER_ENTRY * regressor_size)
    compiled = steps * COMPILED_STEP
    if not _compiled_in_process():
        compiled += 0.0 if "numba" in sys.modules else IMPORT_SECONDS
        compiled += LOAD_SECONDS if _cached_on_disk() else COMPILE_SECONDS
    return plain, compiled


def use_compiled(steps: int, regressor_size: int) -> bool:
    """Whether the compiled kernel should run this adaptive run (and record the plain time if not)."""
    global _spent
    if not _numba_available():
        return False
    plain, compiled = estimated_costs(steps, regressor_size)
    if compiled < plain or _spent + plain >= COMPILE_SECONDS:
        return True
    _spent += plain
    return False


def compile_now() -> bool:
    """Compile the adaptive kernel (and write numba's cache) now; ``False`` without numba.

    Later runs in this process, and first runs of later processes (from the
    cache), then take the compiled route whenever it is the cheaper one.
    """
    if not _numba_available():
        return False
    import numpy as np

    from ... import models
    from ...adaptive.design import design_apc
    from .adaptive import simulate_adaptive_linear

    servo = models.servomechanism()
    design = design_apc(servo, Q=1.0, R=1.0, horizon=1, Gamma=0.01)
    simulate_adaptive_linear(servo, design, np.ones(2), backend="numba")
    return True
