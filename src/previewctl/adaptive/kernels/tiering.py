"""When the compiled adaptive kernel pays: a cost estimate against the plain loop.

The compiled adaptive loop (:mod:`._compiled`) runs a sample in about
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

__all__ = [
    "COMPILE_SECONDS", "compile_now", "estimated_costs", "use_compiled", "use_compiled_self_tuning",
]

PLAIN_BASE = 40e-6  # s per sample of the plain adaptive loop (servo, h = 7: 40-75 us)
PLAIN_PER_ENTRY = 0.15e-6  # s per sample and regressor entry (cart-table, h = 320: about 90 us)
COMPILED_STEP = 0.5e-6  # s per sample of the compiled loop (servo and cart-table, 0.5-1.3 us)
IMPORT_SECONDS = 0.3  # importing numba and the kernel module
LOAD_SECONDS = 0.25  # loading the compiled kernel from numba's cache
COMPILE_SECONDS = 10.0  # compiling it with a cold cache

_MODULE = Path(__file__).with_name("_compiled.py")
#: estimated plain-loop seconds spent in this process on adaptive runs the kernel could have taken
_spent = 0.0


def _numba_available() -> bool:
    return "numba" in sys.modules or importlib.util.find_spec("numba") is not None


def _compiled_in_process() -> bool:
    mod = sys.modules.get(f"{__package__}._compiled")
    return bool(mod is not None and mod.HAVE_NUMBA and getattr(mod.loop, "signatures", None))


def _cache_dirs(module: Path = _MODULE) -> list[Path]:
    """Where numba may keep a kernel's cache, in its own order of preference.

    ``NUMBA_CACHE_DIR`` when set (numba then uses only it), else ``__pycache__`` beside the
    module, else the user-wide cache; outside the tree numba names the folder after the source
    folder and the SHA-1 of its path (``numba.core.caching._CacheLocator``).
    """
    source_dir = str(module.parent.resolve())
    sub = "_".join([os.path.basename(source_dir), hashlib.sha1(source_dir.encode()).hexdigest()])
    chosen = os.environ.get("NUMBA_CACHE_DIR")
    if chosen:
        return [Path(chosen) / sub]
    user = Path(os.environ.get("XDG_CACHE_HOME") or Path.home() / ".cache") / "numba" / sub
    return [module.parent / "__pycache__", user]


@functools.cache
def _def_line(module: Path, name: str) -> int | None:
    """The line numba names ``name``'s cache after: its (one-line) decorator's, read once per process."""
    try:
        text = module.read_text()
    except OSError:
        return None
    match = re.search(rf"^def {name}\(", text, re.M)
    return None if match is None else text.count("\n", 0, match.start())


def index_path(folder: Path, module: Path = _MODULE, name: str = "loop") -> Path | None:
    """numba's index file of ``name`` in ``folder``: ``<module>.<name>-<first line>.py<XY>.nbi``."""
    line = _def_line(module, name)
    if line is None:
        return None
    return folder / f"{module.stem}.{name}-{line}.py{sys.version_info.major}{sys.version_info.minor}.nbi"


def _cached_on_disk(module: Path = _MODULE, name: str = "loop") -> bool:
    """A numba cache index of ``name`` for the current source exists (checked without importing numba).

    numba stores the source's modification time in the index; an index older than the source
    is stale and counts as absent.
    """
    try:
        mtime = module.stat().st_mtime
        for folder in _cache_dirs(module):
            index = index_path(folder, module, name)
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


#: the compiled pieces of the self-tuning runtime (:meth:`SelfTuningRuntime.compile`): the redesign
#: and the prediction test, each with its numba cache
SELF_TUNING_KERNELS: tuple[tuple[Path, str], ...] = (
    (_MODULE.parent.parent.parent / "design" / "_compiled.py", "redesign"),
    (_MODULE.parent.parent.parent / "adaptive" / "_self_tuning_compiled.py", "lookahead_error"),
)
SELF_TUNING_SAVING = 20e-6  # s per sample the compiled pieces save (servo, h = 7: 8-90 us)
SELF_TUNING_LOAD = 1.0  # s to import numba and load the compiled pieces from numba's cache


def _self_tuning_in_process() -> bool:
    mod = sys.modules.get("previewctl.design._compiled")
    return bool(mod is not None and mod.HAVE_NUMBA and getattr(mod.redesign, "signatures", None))


def use_compiled_self_tuning(steps: int) -> bool:
    """Whether ``simulate`` should compile a self-tuning runtime for a run of ``steps`` samples.

    Yes when the compiled pieces are in this process already (someone called
    :meth:`~previewctl.adaptive.SelfTuningRuntime.compile`), or when numba's cache holds them and
    the run is long enough to pay for loading them (:data:`SELF_TUNING_LOAD` against
    :data:`SELF_TUNING_SAVING` per sample). Never a cold compilation (about half a minute):
    that is the user's call, once, by ``rt.compile()`` or :func:`compile_now`.
    """
    if not _numba_available():
        return False
    if _self_tuning_in_process():
        return True
    cached = all(_cached_on_disk(module, name) for module, name in SELF_TUNING_KERNELS)
    return cached and steps * SELF_TUNING_SAVING > SELF_TUNING_LOAD


def compile_now(*, self_tuning: bool = True) -> bool:
    """Compile the adaptive kernel and the self-tuning pieces (numba caches them); ``False`` without numba.

    Later runs in this process, and first runs of later processes (from the
    cache), then take the compiled route whenever it is the cheaper one.
    ``self_tuning=False`` compiles the adaptive kernel only (about 10 s cold
    against about a minute for both).
    """
    if not _numba_available():
        return False
    import numpy as np

    from ... import models
    from ..design import design_apc
    from ..self_tuning import design_self_tuning
    from .loop import simulate_adaptive_linear

    servo = models.servomechanism()
    design = design_apc(servo, Q=1.0, R=1.0, horizon=1, Gamma=0.01)
    simulate_adaptive_linear(servo, design, np.ones(2), backend="numba")
    for gamma in (None, 30.0) if self_tuning else ():  # LQ and H-infinity: both paths of the kernel
        design_self_tuning(servo, Q=1.0, R=1.0, horizon=1, gamma=gamma).runtime().compile()
    return True
