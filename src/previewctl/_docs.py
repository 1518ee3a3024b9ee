"""Docstring fragments written once: the models the design entries accept.

:func:`accepts_models` puts :data:`ACCEPTED_MODELS` where a docstring has the
line ``{accepted models}``, wrapped at that line's indentation, so every entry
that takes a system says the same thing (tests/test_docstrings.py checks it
says what the entry does).
"""

from __future__ import annotations

import textwrap
from collections.abc import Callable
from typing import Any, TypeVar

__all__ = ["ACCEPTED_MODELS", "accepts_models"]

_F = TypeVar("_F", bound=Callable[..., Any])

#: what :func:`previewctl.interop.as_system` takes: one description for every docstring
ACCEPTED_MODELS = (
    "a :class:`~previewctl.DiscreteSystem`, or a discrete-time python-control ``StateSpace`` or "
    "``TransferFunction`` or scipy.signal ``dlti`` (``StateSpace``, ``TransferFunction``, "
    "``ZerosPolesGain``) with a numeric ``dt``, converted by "
    ":meth:`~previewctl.DiscreteSystem.from_control` (names kept; "
    ":func:`~previewctl.interop.as_system`). A continuous-time model, or one with ``dt=True``, raises "
    ":class:`~previewctl.ShapeError`: sample it first, ``DiscreteSystem.from_control(G, dt=...)``."
)
_MARK = "{accepted models}"


def accepts_models(fn: _F) -> _F:
    """``fn`` with :data:`ACCEPTED_MODELS` in place of its docstring's ``{accepted models}`` line."""
    doc = fn.__doc__ or ""
    lines = doc.split("\n")
    for i, line in enumerate(lines):
        if line.strip() == _MARK:
            indent = line[: len(line) - len(line.lstrip())]
            lines[i] = textwrap.fill(ACCEPTED_MODELS, width=max(40, 79 - len(indent)) + len(indent),
                                     initial_indent=indent, subsequent_indent=indent, break_on_hyphens=False)
            break
    else:
        raise ValueError(f"{fn.__qualname__}: no {_MARK!r} line in the docstring")
    fn.__doc__ = "\n".join(lines)
    return fn
