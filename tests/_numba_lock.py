"""One cold numba compilation of a kernel per test run, not one per process that needs it.

A kernel with numba's on-disk cache (``cache=True``) compiles where it is first needed; two
processes that need it at once (two xdist workers, or a worker and a benchmark script it runs)
both compile it: the constrained solver, 16 s of CPU cold, was compiled three times in one run,
the self-tuning pieces (46 s) twice. :func:`install` puts a file lock per function beside numba's
cache around numba's ``Dispatcher.compile``: the second process waits for the first and then
loads the cache. numba is patched when it is imported, never imported here
(``tests/test_import.py`` checks that previewctl does not import it). Test infrastructure only:
the library compiles as numba does.
"""

from __future__ import annotations

import contextlib
import importlib.abc
import importlib.util
import os
import sys
from typing import Any

__all__ = ["install"]


def _lock_numba_compiles(dispatcher: Any) -> None:
    import fcntl
    import hashlib

    compile_ = dispatcher.Dispatcher.compile
    held: dict[str, tuple[int, int]] = {}  # lock path -> (fd, depth); numba compiles under its own lock

    def compile(self: Any, sig: Any) -> Any:
        folder = getattr(getattr(self, "_cache", None), "_cache_path", None)
        if not folder or not os.path.isdir(folder):
            return compile_(self, sig)
        key = hashlib.sha1(f"{self.py_func.__module__}.{self.py_func.__qualname__}".encode()).hexdigest()[:16]
        path = os.path.join(folder, f".previewctl-tests-compile-{key}.lock")
        fd, depth = held.get(path, (-1, 0))
        if depth == 0:
            fd = os.open(path, os.O_RDWR | os.O_CREAT, 0o644)
            fcntl.flock(fd, fcntl.LOCK_EX)  # another process compiling it: wait, then load its cache
        held[path] = (fd, depth + 1)
        try:
            return compile_(self, sig)
        finally:
            fd, depth = held.pop(path)
            if depth > 1:
                held[path] = (fd, depth - 1)
            else:
                fcntl.flock(fd, fcntl.LOCK_UN)
                os.close(fd)

    dispatcher.Dispatcher.compile = compile


class _PatchOnImport(importlib.abc.MetaPathFinder):
    """Calls ``patch(module)`` right after ``name`` is imported (and leaves the import system alone)."""

    def __init__(self, name: str, patch: Any) -> None:
        self.name, self.patch = name, patch

    def find_spec(self, fullname: str, path: Any, target: Any = None) -> Any:
        if fullname != self.name:
            return None
        sys.meta_path.remove(self)
        spec = importlib.util.find_spec(fullname)
        if spec is None or spec.loader is None:
            return spec
        exec_module = spec.loader.exec_module
        patch = self.patch

        def exec_and_patch(module: Any) -> None:
            exec_module(module)
            with contextlib.suppress(Exception):  # another numba's internals: compile as it does
                patch(module)

        spec.loader.exec_module = exec_and_patch  # type: ignore[method-assign]
        return spec


def install() -> None:
    """Lock numba's compilations in this process (now, or when numba is imported); idempotent."""
    if any(isinstance(f, _PatchOnImport) for f in sys.meta_path) or getattr(install, "done", False):
        return
    install.done = True  # type: ignore[attr-defined]
    if "numba.core.dispatcher" in sys.modules:  # a plugin imported numba first
        _lock_numba_compiles(sys.modules["numba.core.dispatcher"])
    else:
        sys.meta_path.insert(0, _PatchOnImport("numba.core.dispatcher", _lock_numba_compiles))
