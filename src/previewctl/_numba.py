"""numba, optional: the one place the compiled kernels get it from.

Importing this module imports numba (when installed), so only the compiled
modules import it, and only they are imported lazily (``import previewctl``
never loads numba: ``tests/test_import.py``). Without numba the decorators
return the plain function: correct and slow.

- :func:`jit`: ``numba.njit(cache=True)``, typed by the first call;
- :func:`inline`: the same, inlined into its callers;
- :func:`typed`: one explicit signature written as letters, so that numba
  compiles the function once (at import, or from its on-disk cache) and no
  argument layout ever compiles a second version later, inside a step.
"""

from __future__ import annotations

import importlib
from collections.abc import Callable
from typing import Any, TypeVar, cast

__all__ = ["HAVE_NUMBA", "inline", "jit", "typed"]


def _load() -> Any:
    try:
        return importlib.import_module("numba")
    except ImportError:  # the accelerator is optional
        return None


numba: Any = _load()
#: True when numba is importable.
HAVE_NUMBA: bool = numba is not None

_F = TypeVar("_F", bound=Callable[..., Any])


def jit(fn: _F) -> _F:
    """``numba.njit(cache=True)`` when numba is there, the plain function otherwise."""
    if numba is None:
        return fn
    return cast(_F, numba.njit(cache=True, error_model="numpy")(fn))


def inline(fn: _F) -> _F:
    """A helper of a kernel, inlined into it by numba (a call would pass every array
    argument as a struct and count references around it: most of the time of a small loop)."""
    if numba is None:
        return fn
    return cast(_F, numba.njit(cache=True, error_model="numpy", inline="always")(fn))


def _kinds() -> dict[str, Any]:
    t = numba.types
    return {
        # read-only arrays of any layout (numba's readonly layout "A" takes C, F, sliced and
        # read-only arrays alike), writable ones, and new C-ordered results
        "m": t.Array(t.float64, 2, "A", readonly=True), "v": t.Array(t.float64, 1, "A", readonly=True),
        "M": t.Array(t.float64, 2, "A"), "V": t.Array(t.float64, 1, "A"), "I": t.Array(t.int64, 1, "A"),
        "O": t.Array(t.float64, 2, "C"),
        "f": t.float64, "i": t.int64, "b": t.boolean,
    }


def typed(spec: str) -> Callable[[_F], _F]:
    """``numba.njit`` with the one signature ``spec``, cached on disk.

    ``spec`` is ``"<result>:<arguments>"``, one letter per value: ``m``/``v`` a read-only
    float64 matrix/vector of any layout, ``M``/``V`` a writable one, ``I`` a writable int64
    vector, ``O`` a new C-ordered float64 matrix, ``f`` float64, ``i`` int64, ``b`` bool. An
    empty result is ``None``; several letters are a tuple. ``"O:mm"``: a matrix from two.
    """

    def wrap(fn: _F) -> _F:
        if numba is None:
            return fn
        kinds = _kinds()
        result, _, args = spec.partition(":")
        if not result:
            res = numba.types.void
        elif len(result) == 1:
            res = kinds[result]
        else:
            res = numba.types.Tuple(tuple(kinds[c] for c in result))
        signature = res(*(kinds[c] for c in args))
        return cast(_F, numba.njit(signature, cache=True, error_model="numpy")(fn))

    return wrap
