"""Small dense work on one BLAS thread.

The design functions work on plant-sized matrices (a few to a few hundred
rows): Riccati equations, the level recursions, the assumption checks. For
such sizes a multi-threaded BLAS gains nothing and, on a shared machine, loses
a great deal: every call hands work to threads that must first be scheduled,
so a 5 x 5 DARE that takes 0.8 ms on one thread took 48 ms with OpenBLAS's
default threads on a loaded 2-core machine (issue 14, ``benchmarks/bench_threads.py``).

:func:`small_blas` limits the BLAS libraries that numpy and scipy load to
``threads`` threads (default 1) for the duration of a block whose largest
matrix order is at most ``max_order`` (default 300), through threadpoolctl;
larger work (the augmented route at long horizons) keeps the default threads.
The limit is process-wide while a block runs (BLAS has one thread setting per
library) and is restored by the last block to leave. Both numbers come from
the environment, ``PREVIEWCTL_SMALL_BLAS_THREADS`` (``0`` or ``off``: never
limit) and ``PREVIEWCTL_SMALL_BLAS_ORDER``, or from :func:`configure_small_blas`.
"""

from __future__ import annotations

import os
import threading
from collections.abc import Iterator
from contextlib import contextmanager
from dataclasses import dataclass
from typing import Any

__all__ = ["SmallBlasConfig", "configure_small_blas", "small_blas", "small_blas_config"]

ENV_THREADS = "PREVIEWCTL_SMALL_BLAS_THREADS"
ENV_ORDER = "PREVIEWCTL_SMALL_BLAS_ORDER"
DEFAULT_THREADS = 1
DEFAULT_MAX_ORDER = 300


@dataclass(frozen=True)
class SmallBlasConfig:
    """The thread limit of small dense work: ``threads`` (``None``: no limit) up to ``max_order``."""

    threads: int | None
    max_order: int


def _parse_threads(value: str | None) -> int | None:
    if value is None or value.strip() == "":
        return DEFAULT_THREADS
    v = value.strip().lower()
    if v in ("0", "off", "none", "no", "false"):
        return None
    try:
        n = int(v)
    except ValueError:
        raise ValueError(
            f"{ENV_THREADS} must be a positive integer or 'off', got {value!r}"
        ) from None
    if n < 0:
        raise ValueError(f"{ENV_THREADS} must be a positive integer or 'off', got {value!r}")
    return n or None


def _parse_order(value: str | None) -> int:
    if value is None or value.strip() == "":
        return DEFAULT_MAX_ORDER
    try:
        n = int(value)
    except ValueError:
        raise ValueError(f"{ENV_ORDER} must be a non-negative integer, got {value!r}") from None
    if n < 0:
        raise ValueError(f"{ENV_ORDER} must be a non-negative integer, got {value!r}")
    return n


_lock = threading.Lock()
_config: SmallBlasConfig | None = None
_controller: Any = None  # threadpoolctl.ThreadpoolController, made on first use (~30 ms)
_depth = 0
_saved: list[tuple[Any, int]] = []


def small_blas_config() -> SmallBlasConfig:
    """The limit in force (read from the environment on first use)."""
    global _config
    if _config is None:
        _config = SmallBlasConfig(
            threads=_parse_threads(os.environ.get(ENV_THREADS)),
            max_order=_parse_order(os.environ.get(ENV_ORDER)),
        )
    return _config


def configure_small_blas(
    threads: int | None = DEFAULT_THREADS, max_order: int = DEFAULT_MAX_ORDER
) -> SmallBlasConfig:
    """Set the limit; returns the previous one (pass its fields back to restore it).

    Parameters
    ----------
    threads : int or None
        BLAS threads for small dense work; ``None`` (or 0) never limits.
    max_order : int
        Work whose largest matrix order exceeds this keeps the default threads.
    """
    global _config
    if threads is not None and (not isinstance(threads, int) or isinstance(threads, bool) or threads < 0):
        raise ValueError(f"threads must be a positive integer or None, got {threads!r}")
    if not isinstance(max_order, int) or isinstance(max_order, bool) or max_order < 0:
        raise ValueError(f"max_order must be a non-negative integer, got {max_order!r}")
    previous = small_blas_config()
    _config = SmallBlasConfig(threads=threads or None, max_order=max_order)
    return previous


def _blas_libraries() -> list[Any]:
    global _controller
    if _controller is None:
        try:
            from threadpoolctl import ThreadpoolController
        except ImportError:  # pragma: no cover - a declared dependency
            _controller = False
        else:
            _controller = ThreadpoolController()
    if _controller is False:
        return []
    return [lib for lib in _controller.lib_controllers if lib.user_api == "blas"]


@contextmanager
def small_blas(order: int) -> Iterator[None]:
    """Run the block with the BLAS thread limit if its largest matrix order is small."""
    global _depth
    cfg = small_blas_config()
    if cfg.threads is None or order > cfg.max_order:
        yield
        return
    with _lock:
        if _depth == 0:
            _saved.clear()
            for lib in _blas_libraries():
                n = lib.get_num_threads()
                if n is not None and n > cfg.threads:
                    lib.set_num_threads(cfg.threads)
                    _saved.append((lib, n))
        _depth += 1
    try:
        yield
    finally:
        with _lock:
            _depth -= 1
            if _depth == 0:
                for lib, n in _saved:
                    lib.set_num_threads(n)
                _saved.clear()
