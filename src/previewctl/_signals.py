"""Ctrl-C and SIGTERM held back over the few steps that must not be cut in the middle.

Two kinds of step:

- renames that belong together (a folder of results swapped in, :mod:`previewctl._atomic`);
- the initialization of a compiled extension module (matplotlib's ``ft2font`` imported on the
  first figure, numpy's and scipy's parts). A ``KeyboardInterrupt`` raised inside an
  extension's initialization does not end as one: the import fails with
  ``ImportError: initialization failed`` and the interpreter can abort at exit (``Fatal Python
  error: PyThreadState_Get``). The command line therefore installs :func:`extension_imports_held`
  for the length of a command, and a Ctrl-C lands before or after such an import, never
  inside it (docs/reliability.md).

The signals are held at the level of Python's handlers (a handler that notes the signal), not
with the thread's signal mask: the kernel hands a process-directed signal to any thread that
does not block it (a BLAS thread), and Python then runs its handler in the main thread all
the same. A signal noted while held is raised again, once, when the block ends, so the handler
in force (``KeyboardInterrupt``, the CLI's SIGTERM handler, the default action) acts then.
Outside the main thread (where Python's handlers cannot be changed) nothing is held.
"""

from __future__ import annotations

import contextlib
import importlib.abc
import importlib.machinery
import signal
import sys
import threading
from collections.abc import Iterator, Sequence
from types import FrameType, ModuleType
from typing import Any

__all__ = ["extension_imports_held", "held"]

#: the signals held back: Ctrl-C and a polite kill (SIGTERM)
HELD = (signal.SIGINT, signal.SIGTERM)


@contextlib.contextmanager
def held(signums: Sequence[int] = HELD) -> Iterator[None]:
    """Hold ``signums`` back over the block; one that came is raised again when it ends.

    Nested blocks hold until the outermost ends. Outside the main thread this does nothing.
    """
    if threading.current_thread() is not threading.main_thread():
        yield
        return
    pending: list[int] = []

    def note(signum: int, frame: FrameType | None) -> None:
        pending.append(signum)

    previous: dict[int, Any] = {}
    try:
        for s in signums:
            previous[s] = signal.signal(s, note)
        yield
    finally:
        for s, handler in previous.items():
            # None: a handler installed from C, which Python cannot restore; the default then
            signal.signal(s, signal.SIG_DFL if handler is None else handler)
        for s in dict.fromkeys(pending):
            signal.raise_signal(s)


class _HeldExtensionLoader(importlib.machinery.ExtensionFileLoader):
    """An extension module's loader that holds Ctrl-C and SIGTERM over its initialization."""

    def create_module(self, spec: importlib.machinery.ModuleSpec) -> ModuleType:
        with held():
            return super().create_module(spec)

    def exec_module(self, module: ModuleType) -> None:
        with held():
            super().exec_module(module)


class _HeldExtensionFinder(importlib.abc.MetaPathFinder):
    """Finds what the path finder finds; an extension module gets :class:`_HeldExtensionLoader`."""

    @staticmethod
    def find_spec(name: str, path: Sequence[str] | None = None,
                  target: ModuleType | None = None) -> importlib.machinery.ModuleSpec | None:
        spec = importlib.machinery.PathFinder.find_spec(name, path, target)
        if spec is None or type(spec.loader) is not importlib.machinery.ExtensionFileLoader:
            return None  # the path finder's own turn finds it again (cached: microseconds)
        spec.loader = _HeldExtensionLoader(spec.loader.name, spec.loader.path)
        return spec


@contextlib.contextmanager
def extension_imports_held() -> Iterator[None]:
    """Within the block, every compiled extension module imported from ``sys.path`` is
    initialized with Ctrl-C and SIGTERM held (module docstring)."""
    finder = _HeldExtensionFinder()
    at = next((i for i, f in enumerate(sys.meta_path) if f is importlib.machinery.PathFinder),
              len(sys.meta_path))
    sys.meta_path.insert(at, finder)
    try:
        yield
    finally:
        with contextlib.suppress(ValueError):
            sys.meta_path.remove(finder)
