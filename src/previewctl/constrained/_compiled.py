"""The compiled twins of :mod:`._solver`: the same source, compiled by numba.

The helpers of :mod:`._solver` are plain functions (its interpreted route, the
reference, calls them as such); here each is rebuilt on one namespace in which
the helpers are numba functions inlined into their callers, so the compiled
:func:`predict` and :func:`dual_active_set` run the same lines; :func:`step_kernel`
calls those two compiled functions. Importing this
module imports numba (:mod:`previewctl._numba`); without numba it returns the
interpreted functions.
"""

from __future__ import annotations

import types
from typing import Any

from .._numba import HAVE_NUMBA, inline, jit
from . import _solver

__all__ = ["HAVE_NUMBA", "dual_active_set", "predict", "step_kernel"]

_HELPERS = ("_mv", "_mv_add", "_forward", "_backward", "_column", "_append", "_delete", "_recompute")
#: the two pieces, compiled on their own and called (not inlined) by the one-call step: inlined, the
#: step took 40 s of CPU to compile cold against 14 s, for 0.4 us a step (servo: 13.1 against 12.8 us;
#: the cart-table walk at N = 320 within noise)
_PIECES = ("predict", "dual_active_set")


def _rebound(fn: Any, namespace: dict[str, Any]) -> Any:
    out = types.FunctionType(fn.__code__, namespace, fn.__name__, fn.__defaults__, fn.__closure__)
    out.__qualname__ = fn.__qualname__
    out.__module__ = fn.__module__
    return out


_NS: dict[str, Any] = dict(vars(_solver))
for _name in _HELPERS:
    _NS[_name] = inline(_rebound(getattr(_solver, _name), _NS))

predict = jit(_rebound(_solver.predict, _NS))
dual_active_set = jit(_rebound(_solver.dual_active_set, _NS))
_NS_STEP: dict[str, Any] = dict(_NS)
for _name in _PIECES:
    _NS_STEP[_name] = globals()[_name]
step_kernel = jit(_rebound(_solver.step_kernel, _NS_STEP))
