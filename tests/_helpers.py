"""Helpers shared by the tests (imported as ``from _helpers import ...``)."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import numpy as np

import previewctl as pc


def random_system(seed: int, n: int, m: int, p: int, l: int = 0, radius: float = 1.3) -> pc.DiscreteSystem:
    """A random plant with spectral radius ``radius`` (seeded)."""
    rng = np.random.default_rng(seed)
    A = rng.standard_normal((n, n))
    A *= radius / max(abs(np.linalg.eigvals(A)))
    B = rng.standard_normal((n, m))
    C = rng.standard_normal((p, n))
    E = rng.standard_normal((n, l)) if l else None
    return pc.DiscreteSystem(A, B, C, None, E, dt=0.1)


def full_gain(ctrl: pc.PreviewController) -> np.ndarray:
    """The gain on the augmented state [X; s_0; ...; s_{L-1}] as one matrix."""
    return np.hstack([ctrl.K_core, *ctrl.K_slots])


def rel_diff(a: np.ndarray, b: np.ndarray) -> float:
    """Largest entry of |a - b| relative to the largest entry of |b|."""
    return float(np.abs(a - b).max() / max(np.abs(b).max(), 1e-300))


def interactive_signals() -> None:
    """``preexec_fn`` of a subprocess that must see Ctrl-C as a terminal user's command does.

    A shell starts background jobs with SIGINT ignored, and Python keeps an ignored SIGINT
    ignored: a test suite run in the background (as CI may be) would otherwise send SIGINT into
    the void. Restore the default before the child starts, as an interactive shell would.
    """
    import signal

    signal.signal(signal.SIGINT, signal.SIG_DFL)


BENCH = Path(__file__).resolve().parent.parent / "benchmarks"
TESTS = Path(__file__).resolve().parent

#: runs ``sys.argv[1]`` as ``python SCRIPT ARGS...`` would, numba's compilations locked first
_LAUNCH = ("import runpy, sys; sys.path.insert(0, {tests!r}); import _numba_lock; _numba_lock.install(); "
           "script = sys.argv[1]; sys.argv = sys.argv[1:]; sys.path.insert(0, __import__('os').path.dirname("
           "script)); runpy.run_path(script, run_name='__main__')")


def script_command(script: Path | str, *args: str) -> list[str]:
    """The command that runs ``python script args...`` with the tests' numba compile lock (tests/_numba_lock.py).

    A benchmark script that compiles a kernel then waits for a worker compiling the same one (and
    loads its cache), instead of compiling it a second time at once.
    """
    return [sys.executable, "-c", _LAUNCH.format(tests=str(TESTS)), str(script), *args]


def quick_run_writes_nothing(script: str, timeout: float) -> str:
    """Run ``benchmarks/script --quick``; check it succeeds and leaves docs/benchmarks.md as it was; its stdout."""
    doc = BENCH.parent / "docs" / "benchmarks.md"
    before = doc.read_bytes()
    proc = subprocess.run(script_command(BENCH / script, "--quick"), capture_output=True, text=True,
                          timeout=timeout)
    assert proc.returncode == 0, proc.stderr
    assert doc.read_bytes() == before  # --quick writes nothing
    return proc.stdout
