"""Ctrl-C held back over renames and over a compiled module's initialization (previewctl._signals).

The CI failure these tests pin down: a Ctrl-C sent to ``previewctl reproduce`` while matplotlib's
``ft2font`` was being initialized (the first figure) ended as ``ImportError: initialization
failed`` and exit code 1 instead of 130, and once as an abort at exit. The interrupted
initialization is reproduced here by an extension loader that raises SIGINT in the middle of
its work and then runs Python code, where Python's handler acts.
"""

from __future__ import annotations

import importlib
import importlib.machinery
import signal
import sys
import threading

import pytest

from previewctl._signals import extension_imports_held, held

main_thread_only = pytest.mark.skipif(threading.current_thread() is not threading.main_thread(),
                                      reason="Python's signal handlers are set from the main thread")


@main_thread_only
def test_a_signal_inside_the_block_acts_when_it_ends() -> None:
    steps: list[object] = []

    def block() -> None:
        with held():
            signal.raise_signal(signal.SIGINT)
            steps.extend(range(100))  # bytecode where Python's handler would have raised
            steps.append("end of block")

    with pytest.raises(KeyboardInterrupt):
        block()
    assert steps[-1] == "end of block" and len(steps) == 101
    assert signal.getsignal(signal.SIGINT) is signal.default_int_handler


@main_thread_only
def test_nested_blocks_hold_until_the_outermost_ends() -> None:
    steps = []

    def block() -> None:
        with held():
            with held():
                signal.raise_signal(signal.SIGINT)
            steps.append("after the inner block")

    with pytest.raises(KeyboardInterrupt):
        block()
    assert steps == ["after the inner block"]


@main_thread_only
def test_no_signal_no_exception_and_the_handlers_come_back() -> None:
    before = {s: signal.getsignal(s) for s in (signal.SIGINT, signal.SIGTERM)}
    with held():
        assert signal.getsignal(signal.SIGINT) is not before[signal.SIGINT]
    assert {s: signal.getsignal(s) for s in before} == before


def test_outside_the_main_thread_nothing_is_held() -> None:
    seen = []

    def run() -> None:
        with held():
            seen.append(signal.getsignal(signal.SIGINT))

    before = signal.getsignal(signal.SIGINT)
    t = threading.Thread(target=run)
    t.start()
    t.join()
    assert seen == [before]


#: leaf extension modules of the standard library that import nothing and that nothing in the suite
#: uses (CPython's example modules first): one can be imported here and left as it is
LEAF_EXTENSIONS = ("xxlimited", "xxlimited_35", "audioop", "_statistics", "_lsprof", "_bz2", "_lzma")


def _unimported_extension() -> str:
    """The name of a leaf extension module of the standard library (a file) not imported yet."""
    for name in LEAF_EXTENSIONS:
        if name in sys.modules:
            continue
        spec = importlib.machinery.PathFinder.find_spec(name)
        if spec is not None and type(spec.loader) is importlib.machinery.ExtensionFileLoader:
            return name
    pytest.skip("no leaf extension module of the standard library left to import")


def _interrupted_loader(monkeypatch: pytest.MonkeyPatch) -> list[str]:
    """Patch the extension loader so that SIGINT comes in the middle of a module's creation."""
    original = importlib.machinery.ExtensionFileLoader.create_module
    done: list[str] = []

    def create_module(self, spec):  # type: ignore[no-untyped-def]
        signal.raise_signal(signal.SIGINT)
        sum(range(1000))  # the rest of the initialization: Python's handler acts here, unless held
        done.append(spec.name)
        return original(self, spec)

    monkeypatch.setattr(importlib.machinery.ExtensionFileLoader, "create_module", create_module)
    return done


@main_thread_only
def test_without_the_hold_a_ctrl_c_cuts_the_initialization(monkeypatch: pytest.MonkeyPatch) -> None:
    # the control: the patched loader does reproduce the fault the hold prevents
    name = _unimported_extension()
    done = _interrupted_loader(monkeypatch)
    with pytest.raises(KeyboardInterrupt):
        importlib.import_module(name)
    assert done == [] and name not in sys.modules


@main_thread_only
def test_a_ctrl_c_during_an_extension_import_waits_for_its_initialization(monkeypatch: pytest.MonkeyPatch) -> None:
    name = _unimported_extension()
    done = _interrupted_loader(monkeypatch)
    def load() -> None:
        with extension_imports_held():
            importlib.import_module(name)

    with pytest.raises(KeyboardInterrupt):
        load()
    assert done == [name]  # its initialization ran to its end; the KeyboardInterrupt came after
    # the finder is gone after the block
    assert not any(type(f).__name__ == "_HeldExtensionFinder" for f in sys.meta_path)


def test_the_finder_leaves_python_modules_to_the_path_finder() -> None:
    from previewctl._signals import _HeldExtensionFinder

    assert _HeldExtensionFinder.find_spec("json") is None
    assert _HeldExtensionFinder.find_spec("no_such_module_here") is None
