"""Which route an adaptive run takes: a function of the call and of numba's cache files.

:func:`previewctl.simulate` takes ``kernel="auto" | "numpy" | "numba"``
(checked by :func:`previewctl.simulation.kernels.check_kernel`), and the
adaptive kinds decide with the functions here, from the call (the option, the
run's length, the law's size), whether numba is installed and, for the direct
laws in one band of lengths, whether numba's on-disk cache already holds the
compiled loop. No count of what the process ran before: the same call with the
same cache files takes the same route in any process (``tests/test_tiering.py``).

- ``"numpy"``: never compiled code (the plain loop, one ``step`` per sample);
- ``"numba"``: the compiled route on a linear plant, whatever the run's length
  (an ``ImportError`` without numba); numba compiles it on first use, or loads
  it from its own on-disk cache (``cache=True``);
- ``"auto"``: the compiled route when numba is installed and the run is long
  enough to pay for it, i.e. when the estimated time of the plain loop reaches
  what the compiled route costs before its first sample:

  - direct adaptive laws (APC, MRAC), with ``T = N (PLAIN_BASE + PLAIN_PER_ENTRY nz)``
    (:func:`adaptive_compiled`): compiled when ``T >= IMPORT_SECONDS + COMPILE_SECONDS``
    (a *cold* compilation pays; the servo's APC at h = 7, ``nz = 13``: 245 531
    samples and more); for ``CACHE_CHECK_SECONDS <= T`` below that, compiled
    when :func:`adaptive_cached` says numba's cache holds the loop (then the route
    costs numba's import and the load, about 0.6 s; the servo: 35 757 samples and
    more); shorter runs never import numba;
  - the self-tuning controller's compiled redesign and prediction test:
    ``N SELF_TUNING_SAVING >= SELF_TUNING_COMPILE`` (:func:`self_tuning_compiled`:
    3 million samples and more; its pieces compile when their module is imported,
    so their cache cannot be asked without compiling a cold one).

A shorter run that should take the compiled route asks for it
(``kernel="numba"``); :func:`compile_now` compiles the pieces ahead, once per
machine, so that later processes load them from numba's cache in about a
second. Both routes give the plain loop's numbers to round-off (1e-12 of each
signal's scale in the tests), so the choice changes times, not results.
"""

from __future__ import annotations

from typing import Any

from ...simulation.kernels import check_kernel, numba_installed

__all__ = [
    "CACHE_CHECK_SECONDS", "COMPILE_SECONDS", "IMPORT_SECONDS", "PLAIN_BASE", "PLAIN_PER_ENTRY",
    "SELF_TUNING_COMPILE", "SELF_TUNING_SAVING", "adaptive_cached", "adaptive_compiled", "compile_now",
    "self_tuning_compiled",
]

PLAIN_BASE = 40e-6  # s per sample of the plain adaptive loop (servo, h = 7: 40-75 us)
PLAIN_PER_ENTRY = 0.15e-6  # s per sample and regressor entry (cart-table, h = 320: about 90 us)
IMPORT_SECONDS = 0.3  # importing numba and the kernel module
COMPILE_SECONDS = 10.0  # compiling the adaptive loop with a cold cache (docs/benchmarks.md, "cold start")
#: from this estimated plain-loop time on, "auto" asks numba's cache: with the cache cold the question
#: costs numba's import (IMPORT_SECONDS), at most a fifth of the run; warm, the compiled route costs
#: the import and the load (about 0.6 s in all) against the plain loop's 1.5 s and more
CACHE_CHECK_SECONDS = 5 * IMPORT_SECONDS
SELF_TUNING_SAVING = 20e-6  # s per sample the compiled self-tuning pieces save (servo, h = 7: 8-90 us)
SELF_TUNING_COMPILE = 60.0  # s to compile them with a cold cache (about a minute)


def adaptive_compiled(choice: Any, steps: int, regressor_size: int) -> bool:
    """Whether a direct adaptive run of ``steps`` samples takes the compiled loop.

    Parameters
    ----------
    choice : {"auto", "numpy", "numba"}
        :func:`previewctl.simulate`'s ``kernel``.
    steps : int
        The run's length ``N``.
    regressor_size : int
        ``nz``, the adapted gain's column count.

    Returns
    -------
    bool
        ``"numba"``: ``True``; ``"numpy"``: ``False``; ``"auto"``: numba is installed and the
        plain loop's estimated time ``T = N (PLAIN_BASE + PLAIN_PER_ENTRY nz)`` reaches
        ``IMPORT_SECONDS + COMPILE_SECONDS``, or reaches ``CACHE_CHECK_SECONDS`` and
        :func:`adaptive_cached` is true.

    Examples
    --------
    >>> adaptive_compiled("numpy", 10**9, 13), adaptive_compiled("numba", 10, 13)
    (False, True)
    >>> adaptive_compiled("auto", 6000, 13)
    False
    """
    choice = check_kernel(choice)
    if choice != "auto":
        return choice == "numba"
    plain = steps * (PLAIN_BASE + PLAIN_PER_ENTRY * regressor_size)
    if plain < CACHE_CHECK_SECONDS or not numba_installed():
        return False
    return plain >= IMPORT_SECONDS + COMPILE_SECONDS or adaptive_cached()


def adaptive_cached() -> bool:
    """Whether numba's on-disk cache holds the compiled adaptive loop for this source and machine.

    A question about files (:func:`previewctl.adaptive.kernels._compiled.cached`, asked of numba's
    own cache object): it imports numba and the kernel's module, and compiles nothing. ``False``
    without numba.
    """
    if not numba_installed():
        return False
    from . import _compiled  # imports numba

    return _compiled.cached()


def self_tuning_compiled(choice: Any, steps: int) -> bool:
    """Whether a self-tuning run of ``steps`` samples compiles the runtime's redesign and prediction test.

    ``"numba"``: ``True``; ``"numpy"``: ``False``; ``"auto"``: numba is installed and
    ``N SELF_TUNING_SAVING >= SELF_TUNING_COMPILE``. A runtime compiled by its user
    (:meth:`~previewctl.adaptive.SelfTuningRuntime.compile`) stays compiled: the choice is for the
    runtime :func:`previewctl.simulate` makes of a design.

    Examples
    --------
    >>> self_tuning_compiled("auto", 1000), self_tuning_compiled("numba", 1000)
    (False, True)
    """
    choice = check_kernel(choice)
    if choice != "auto":
        return choice == "numba"
    return numba_installed() and steps * SELF_TUNING_SAVING >= SELF_TUNING_COMPILE


def compile_now(*, self_tuning: bool = True) -> bool:
    """Compile the adaptive kernel and the self-tuning pieces (numba caches them); ``False`` without numba.

    Later processes then load them from numba's cache (about a second) when a run asks for them
    (``kernel="numba"``, or ``"auto"`` on a run whose plain loop would take ``CACHE_CHECK_SECONDS``
    or more: the servo's APC from 35 757 samples on). ``self_tuning=False`` compiles the
    adaptive kernel only (about 10 s cold against about a minute for both).
    """
    if not numba_installed():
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
