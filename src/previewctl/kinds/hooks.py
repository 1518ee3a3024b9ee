"""What a kind's optional campaign and figure hooks hand back: :class:`Column` and :class:`LimitSeries`.

A kind that has numbers of its own per run (a constrained law's limit violations and solver
iterations) declares them as :class:`Column` objects (``Kind.columns``): a campaign adds one column
per name to its rows and fills it from each run's design and
:class:`~previewctl.simulation.SimulationResult`. A kind whose designs carry limits
(``Kind.limits``) hands the figures :class:`LimitSeries` to draw on the panels of their quantities.
Neither names a controller class: the kind's own module computes them.

>>> import numpy as np
>>> from previewctl.kinds import Column, LimitSeries
>>> col = Column("peak_u", "max |u| of the run", lambda design, res: float(np.abs(res.u).max()))
>>> col.name
'peak_u'
>>> LimitSeries("u", 0, np.full(3, -0.5), np.full(3, 0.5), "u").quantity
'u'

This module is layer 0: it imports nothing of the package.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

__all__ = ["Column", "LimitSeries"]

#: the quantities a :class:`LimitSeries` bounds
QUANTITIES = ("u", "du", "y", "x")


@dataclass(frozen=True)
class Column:
    """A number of one run that a campaign records for the designs of a kind (``Kind.columns``).

    Attributes
    ----------
    name : str
        The column's name in the campaign's rows (``NaN`` for the designs of other kinds).
    doc : str
        What it is, with its unit.
    value : callable
        ``value(design, result) -> float``: from the run's design (as the campaign made it, an
        estimator's wrapper included) and its :class:`~previewctl.simulation.SimulationResult`
        (its ``extra`` records: what the runtime's ``record()`` returned at every step).
    """

    name: str
    doc: str
    value: Callable[[Any, Any], float]

    def __post_init__(self) -> None:
        if not isinstance(self.name, str) or not self.name.isidentifier():
            raise ValueError(f"Column.name must be an identifier, got {self.name!r}")
        if not callable(self.value):
            raise TypeError(f"Column.value must be callable, got {type(self.value).__name__}")


@dataclass(frozen=True, eq=False)
class LimitSeries:
    """One limit of a design over a run's samples, for the figures (``Kind.limits``).

    Attributes
    ----------
    quantity : {"u", "du", "y", "x"}
        What it bounds: an input, its increment ``u(k) - u(k-1)``, an output, a state.
    channel : int
        The index of the input, output or state.
    lower, upper : ndarray, (N,)
        The bounds at every sample of the run (``-inf`` / ``inf`` where there is none); a window
        that moves is drawn as the step line it is.
    label : str
        The channel's name, as the limit names it.
    soft : bool
        A soft limit (it may give way at a price); hard otherwise.
    """

    quantity: str
    channel: int
    lower: Any
    upper: Any
    label: str
    soft: bool = False

    def __post_init__(self) -> None:
        if self.quantity not in QUANTITIES:
            raise ValueError(f"LimitSeries.quantity must be one of {QUANTITIES}, got {self.quantity!r}")
