"""Helpers shared by the tests (imported as ``from _helpers import ...``)."""

from __future__ import annotations

import ast
import functools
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


def parsed(path: Path) -> ast.Module:
    """``ast.parse`` of the file at ``path``, parsed once per process for its contents.

    The source checks (tests/test_layers.py, tests/test_kinds.py) read every module of the package:
    about 1 s of CPU a full parse, which each of them paid again.
    """
    st = path.stat()
    return _parsed(path.resolve(), st.st_mtime_ns, st.st_size)


@functools.cache
def _parsed(path: Path, mtime_ns: int, size: int) -> ast.Module:
    return ast.parse(path.read_text(encoding="utf-8"))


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

def run_script(script: Path | str, *args: str) -> str:
    """Run ``python script args...`` in this process, as ``__main__`` (``runpy``); its stdout.

    A smoke run of a benchmark or study script pays for the script's own work only: in a subprocess
    it paid again for an interpreter and the imports of numpy, scipy and the library (0.8-2.3 s of
    CPU a script on the 2-core machine, docs/reliability.md). The script sees the ``sys.argv`` and
    ``sys.path[0]`` that ``python script`` gives it (both restored after), and its warnings are
    ignored, as the subprocess's were; a nonzero ``SystemExit`` or an exception fails the test, with
    the script's traceback.
    """
    import contextlib
    import io
    import runpy
    import warnings

    out = io.StringIO()
    argv, path = sys.argv[:], sys.path[:]
    sys.argv[:] = [str(script), *args]
    sys.path.insert(0, str(Path(script).resolve().parent))
    try:
        with contextlib.redirect_stdout(out), warnings.catch_warnings():
            # as in the subprocess it replaces, whose stderr no test read: a script's warnings are not
            # the suite's errors (pyproject's filterwarnings), e.g. a benchmark's deliberate mid-step start
            warnings.simplefilter("ignore")
            runpy.run_path(str(script), run_name="__main__")
    except SystemExit as exc:
        if exc.code not in (None, 0):
            raise AssertionError(f"{script} exited with {exc.code}: {out.getvalue()[-2000:]}") from exc
    finally:
        sys.argv[:], sys.path[:] = argv, path
    return out.getvalue()


def run_cli(*args: str) -> subprocess.CompletedProcess[str]:
    """``previewctl args...`` run by :func:`previewctl.cli.main` in this process: its exit code, stdout, stderr.

    The command's messages, files and exit codes without an interpreter start and the library's
    import of its own (0.7-1 s of CPU each); tests/test_cli.py runs the real entry point in a subprocess.
    """
    import contextlib
    import io

    from previewctl.cli import main

    out, err = io.StringIO(), io.StringIO()
    with contextlib.redirect_stdout(out), contextlib.redirect_stderr(err):
        code = main(list(args))
    return subprocess.CompletedProcess(list(args), code, out.getvalue(), err.getvalue())


def quick_run_writes_nothing(script: str) -> str:
    """Run ``benchmarks/script --quick`` (in this process, :func:`run_script`); check it succeeds and
    leaves docs/benchmarks.md as it was; its stdout."""
    doc = BENCH.parent / "docs" / "benchmarks.md"
    before = doc.read_bytes()
    out = run_script(BENCH / script, "--quick")
    assert doc.read_bytes() == before  # --quick writes nothing
    return out
