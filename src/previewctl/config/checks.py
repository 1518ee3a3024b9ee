"""The checks of a TOML configuration's values and tables: each error names the key and what was expected.

Shared by the configurations of :mod:`previewctl.config`. A value is checked
where it is read, with the dotted key (``design.horizon``) that the message
starts with: ``design.horizon: expected a non-negative integer, got -3``.
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from typing import Any

import numpy as np

from .._validation import FloatArray
from ..errors import ConfigError
from ..options import choices, close_match, unknown

__all__ = [
    "ConfigError",
    "Shape",
    "array",
    "boolean",
    "choice",
    "expected",
    "integer",
    "is_number",
    "number",
    "required",
    "strings",
    "table",
    "unknown",
    "vector",
]


# -- values ---------------------------------------------------------------------------
def show(value: Any) -> str:
    text = repr(value)
    return text if len(text) <= 60 else text[:57] + "..."


def expected(key: str, what: str, value: Any) -> ConfigError:
    return ConfigError(f"{key}: expected {what}, got {show(value)}")


def is_number(value: Any) -> bool:
    return isinstance(value, int | float) and not isinstance(value, bool) and math.isfinite(value)


def number(key: str, value: Any, *, minimum: float | None = None, positive: bool = False) -> float:
    """A finite number; ``positive`` (> 0) or at least ``minimum``."""
    if positive and not (is_number(value) and value > 0):
        raise expected(key, "a positive number", value)
    if minimum is not None and not (is_number(value) and value >= minimum):
        what = "a non-negative number" if minimum == 0 else f"a number >= {minimum:g}"
        raise expected(key, what, value)
    if not is_number(value):
        raise expected(key, "a finite number", value)
    return float(value)


def integer(key: str, value: Any, *, minimum: int = 0) -> int:
    if isinstance(value, bool) or not isinstance(value, int) or value < minimum:
        what = "a non-negative integer" if minimum == 0 else f"an integer >= {minimum}"
        raise expected(key, what, value)
    return value


def choice(key: str, value: Any, allowed: Any) -> str:
    """``value`` if it is one of ``allowed``: a tuple of strings or an alias of :mod:`previewctl.options`."""
    names: tuple[str, ...] = tuple(allowed) if isinstance(allowed, tuple | list) else choices(allowed)
    if not isinstance(value, str) or value not in names:
        close = close_match(value, names)
        hint = f' (did you mean "{close}"?)' if close else ""
        raise ConfigError(f"{key}: expected one of " + ", ".join(f'"{c}"' for c in names)
                          + f", got {show(value)}{hint}")
    return value


def boolean(key: str, value: Any) -> bool:
    if not isinstance(value, bool):
        raise expected(key, "true or false", value)
    return value


def strings(key: str, value: Any) -> tuple[str, ...]:
    if not isinstance(value, list) or not all(isinstance(v, str) for v in value):
        raise expected(key, "a list of strings", value)
    return tuple(value)


def array(key: str, value: Any) -> FloatArray:
    """A number, a list of numbers or a matrix (a list of rows of equal length) as a float array."""
    what = "a number, a list of numbers or a matrix (a list of rows of equal length)"
    if is_number(value):
        return np.array(float(value))
    if not isinstance(value, list) or not value:
        raise expected(key, what, value)
    if all(is_number(v) for v in value):
        return np.array(value, dtype=float)
    if not all(isinstance(row, list) and row and all(is_number(v) for v in row) for row in value):
        raise expected(key, what, value)
    lengths = sorted({len(row) for row in value})
    if len(lengths) > 1:
        raise ConfigError(f"{key}: expected a matrix with rows of equal length, got rows of lengths "
                          + ", ".join(str(len(row)) for row in value))
    return np.array(value, dtype=float)


def vector(key: str, value: FloatArray, size: int, what: str) -> FloatArray:
    """A scalar (the same for every entry) or a list of ``size`` numbers, as ``(size,)``."""
    if value.ndim == 0:
        return np.full(size, float(value))
    if value.shape != (size,):
        shown = value.tolist()
        raise expected(key, f"a number or a list of {size} numbers ({what})", shown)
    return value.copy()


class Shape:
    """Shows an array as its shape in a message: ``got shape 3 x 1``."""

    def __init__(self, arr: FloatArray) -> None:
        self.arr = arr

    def __repr__(self) -> str:
        return "shape " + " x ".join(str(s) for s in self.arr.shape) if self.arr.ndim else "a number"


# -- tables ---------------------------------------------------------------------------
def table(name: str, raw: Any, allowed: Sequence[str], takes: str | None = None) -> dict[str, Any]:
    """Check that ``raw`` is a table whose keys are all in ``allowed``."""
    if not isinstance(raw, dict):
        raise expected(name, f"a table [{name}]", raw)
    for key in raw:
        if key not in allowed:
            message = unknown(f"key {name}.", key, allowed)
            raise ConfigError(f"{message}; {takes or f'the {name} table'} takes: {', '.join(allowed)}")
    return raw


def required(name: str, raw: Mapping[str, Any], key: str, what: str) -> Any:
    if key not in raw:
        raise ConfigError(f"{name}.{key}: required ({what})")
    return raw[key]

