"""The checks of a description's values and tables (TOML configurations and campaigns).

Shared by :mod:`previewctl.config` (layer 11) and :mod:`previewctl.campaign`
(layer 10), so it sits at layer 0 with the other input checks. A value is
checked where it is read, with the dotted key (``design.horizon``) the
message starts with; each message names the key, what was expected and the
value given: ``design.horizon: expected a non-negative integer, got -3``.
The error is a :class:`~previewctl.errors.ConfigError`.
"""

from __future__ import annotations

import math
import sys
from collections.abc import Mapping, Sequence
from typing import Any

import numpy as np

from ._validation import FloatArray
from .errors import ConfigError
from .options import choices, close_match, unknown

__all__ = [
    "array",
    "boolean",
    "choice",
    "expected",
    "integer",
    "is_number",
    "number",
    "numbers",
    "required",
    "show",
    "table",
]


# -- values ---------------------------------------------------------------------------
def show(value: Any) -> str:
    """``repr(value)``, cut to 60 characters."""
    text = repr(value)
    return text if len(text) <= 60 else text[:57] + "..."


def expected(key: str, what: str, value: Any) -> ConfigError:
    """The error ``key: expected <what>, got <value>``."""
    return ConfigError(f"{key}: expected {what}, got {show(value)}")


def is_number(value: Any) -> bool:
    """A finite ``int`` or ``float`` (not a ``bool``)."""
    return isinstance(value, int | float) and not isinstance(value, bool) and math.isfinite(value)


def number(key: str, value: Any, *, minimum: float | None = None, positive: bool = False) -> float:
    """A finite number; ``positive`` (> 0) or at least ``minimum``.

    The message names the whole expectation, whichever part ``value`` fails:
    ``"x"`` and ``-1`` for a positive key both give ``expected a positive
    number``; ``a finite number`` when there is no bound.
    """
    if positive:
        what = "a positive number"
    elif minimum is not None:
        what = "a non-negative number" if minimum == 0 else f"a number >= {minimum:g}"
    else:
        what = "a finite number"
    if (
        not is_number(value)
        or (positive and not value > 0)
        or (minimum is not None and not value >= minimum)
    ):
        raise expected(key, what, value)
    if positive and value < sys.float_info.min:
        # a subnormal: no arithmetic on it keeps its digits (its reciprocal overflows)
        raise ConfigError(f"{key}: expected {what} of at least {sys.float_info.min:.4g} (the smallest "
                          f"normal double), got {show(value)}")
    return float(value)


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


def numbers(key: str, value: Any, *, least: int = 1) -> tuple[float, ...]:
    """A list of at least ``least`` finite numbers."""
    if not isinstance(value, list) or len(value) < least or not all(is_number(v) for v in value):
        raise expected(key, f"a list of at least {least} finite number{'s' if least > 1 else ''}", value)
    return tuple(float(v) for v in value)


def integer(key: str, value: Any, *, minimum: int = 0) -> int:
    """An ``int`` (not a ``bool``) of at least ``minimum``."""
    if isinstance(value, bool) or not isinstance(value, int) or value < minimum:
        what = "a non-negative integer" if minimum == 0 else f"an integer >= {minimum}"
        raise expected(key, what, value)
    return value


def boolean(key: str, value: Any) -> bool:
    """``true`` or ``false``."""
    if not isinstance(value, bool):
        raise expected(key, "true or false", value)
    return value


def choice(key: str, value: Any, allowed: Any) -> str:
    """``value`` if it is one of ``allowed`` (a tuple of strings or an option alias), with did-you-mean."""
    names: tuple[str, ...] = tuple(allowed) if isinstance(allowed, tuple | list) else choices(allowed)
    if not isinstance(value, str) or value not in names:
        close = close_match(value, names)
        hint = f' (did you mean "{close}"?)' if close else ""
        raise ConfigError(
            f"{key}: expected one of " + ", ".join(f'"{c}"' for c in names) + f", got {show(value)}{hint}"
        )
    return value


# -- tables ---------------------------------------------------------------------------
def table(name: str, raw: Any, allowed: Sequence[str], takes: str | None = None) -> dict[str, Any]:
    """``raw`` if it is a table whose keys are all in ``allowed`` (an unknown key named, did-you-mean)."""
    if not isinstance(raw, dict):
        raise expected(name, f"a table [{name}]", raw)
    for key in raw:
        if key not in allowed:
            message = unknown(f"key {name}.", key, allowed)
            raise ConfigError(f"{message}; {takes or f'the {name} table'} takes: {', '.join(allowed)}")
    return raw


def required(name: str, raw: Mapping[str, Any], key: str, what: str) -> Any:
    """``raw[key]``, or the error ``name.key: required (what)``."""
    if key not in raw:
        raise ConfigError(f"{name}.{key}: required ({what})")
    return raw[key]
