"""The plants a run can drive: a :class:`~previewctl.DiscreteSystem`, a sampled nonlinear ODE, a batch.

:class:`~previewctl.nonlinear.NonlinearPlant` (defined with the systems, re-exported
here) is a continuous-time plant ``x' = f(t, x, u[, d])`` sampled with a
zero-order hold; :func:`plant_ops` gives both kinds the same
two operations the plain loop needs (measure and advance one sample).
:class:`PlantBatch` stacks linear plants of the same sizes for
:func:`~previewctl.simulation.simulate_batch`.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np

from .._validation import FloatArray
from ..errors import ShapeError
from ..nonlinear import NonlinearPlant
from ..system import DiscreteSystem
from .signals import array

__all__ = ["NonlinearPlant", "Plant", "PlantBatch"]


Plant = DiscreteSystem | NonlinearPlant


@dataclass(frozen=True)
class Dims:
    """Sizes and sampling time of a plant."""

    n: int
    m: int
    p: int
    l: int
    dt: float

    @property
    def sizes(self) -> tuple[int, int, int, int]:
        return self.n, self.m, self.p, self.l


def dims(plant: Any) -> Dims:
    if isinstance(plant, DiscreteSystem):
        return Dims(plant.n, plant.m, plant.p, plant.l, plant.dt)
    if isinstance(plant, NonlinearPlant):
        return Dims(plant.n, plant.m, plant.p, plant.l, float(plant.dt))
    raise TypeError(f"plant must be a DiscreteSystem or a NonlinearPlant, got {type(plant).__name__}")


Output = Callable[[FloatArray, FloatArray], FloatArray]
Advance = Callable[[int, FloatArray, FloatArray, FloatArray], tuple[FloatArray | None, str]]


def plant_ops(plant: Plant) -> tuple[Output, Advance]:
    """``output(x, u_p)`` and ``advance(k, x, u_p, d) -> (x(k+1) or None, why)``."""
    if isinstance(plant, DiscreteSystem):
        A, B, C, D, E = plant.A, plant.B, plant.C, plant.D, plant.E
        # the terms of a zero D or of no disturbance input add exact zeros (u and d are finite here:
        # the loop stops at a non-finite input first), so they are left out
        if D.any():

            def out_lin(x: FloatArray, u: FloatArray) -> FloatArray:
                return C @ x + D @ u

        else:

            def out_lin(x: FloatArray, u: FloatArray) -> FloatArray:
                return C @ x

        if E.shape[1]:

            def adv_lin(k: int, x: FloatArray, u: FloatArray, d: FloatArray) -> tuple[FloatArray | None, str]:
                return A @ x + B @ u + E @ d, ""

        else:

            def adv_lin(k: int, x: FloatArray, u: FloatArray, d: FloatArray) -> tuple[FloatArray | None, str]:
                return A @ x + B @ u, ""

        return out_lin, adv_lin
    dt = float(plant.dt)

    def adv_nl(k: int, x: FloatArray, u: FloatArray, d: FloatArray) -> tuple[FloatArray | None, str]:
        return plant.advance(k * dt, x, u, d)

    return plant.measure, adv_nl


# -- a batch of linear plants ----------------------------------------------------
def _stack(name: str, value: Any, size: int | None) -> FloatArray:
    arr = array(name, value)
    if arr.ndim not in (2, 3):
        raise ShapeError(f"{name} must be (size, rows, cols) or a shared (rows, cols), got {arr.shape}")
    if arr.ndim == 3 and size is not None and arr.shape[0] != size:
        raise ShapeError(f"{name} must have {size} members on its first axis, got {arr.shape[0]}")
    if not np.all(np.isfinite(arr)):
        raise ShapeError(f"{name} has non-finite entries")
    return arr


@dataclass(frozen=True, eq=False, init=False)
class PlantBatch:
    """``size`` linear plants of the same sizes and sampling time, matrices stacked.

    Parameters
    ----------
    A : array_like, (size, n, n)
    B : array_like, (size, n, m)
    C : array_like, (size, p, n)
    D, E : array_like, (size, p, m) and (size, n, l), optional
        Zero (``l = 0``) when omitted.
    dt : float
        Sampling time in seconds.

    Any matrix may be 2-D instead: one shared by all members. At least one
    must be 3-D, which fixes ``size``.

    Examples
    --------
    >>> import numpy as np
    >>> from previewctl.simulation import PlantBatch
    >>> A = np.stack([[[a]] for a in (0.5, 0.9)])
    >>> PlantBatch(A, [[1.0]], [[1.0]], dt=0.1).size
    2
    """

    A: FloatArray
    B: FloatArray
    C: FloatArray
    D: FloatArray
    E: FloatArray
    dt: float

    def __init__(self, A: Any, B: Any, C: Any, D: Any = None, E: Any = None, *, dt: float) -> None:
        given = {"A": A, "B": B, "C": C, "D": D, "E": E}
        arrs = {k: _stack(k, v, None) for k, v in given.items() if v is not None}
        sizes = {a.shape[0] for a in arrs.values() if a.ndim == 3}
        if not sizes:
            raise ShapeError("PlantBatch needs at least one 3-D matrix (size, rows, cols)")
        if len(sizes) > 1:
            raise ShapeError(f"the 3-D matrices must have the same number of members, got {sorted(sizes)}")
        size = sizes.pop()
        full = {k: np.broadcast_to(v, (size, *v.shape[-2:])) for k, v in arrs.items()}
        n, m, p = full["A"].shape[1], full["B"].shape[2], full["C"].shape[1]
        l = full["E"].shape[2] if "E" in full else 0
        expected = {"A": (n, n), "B": (n, m), "C": (p, n), "D": (p, m), "E": (n, l)}
        for k, v in full.items():
            if v.shape[1:] != expected[k]:
                raise ShapeError(f"{k} must have members of shape {expected[k]}, got {v.shape[1:]}")
        if m == 0 or p == 0:
            raise ShapeError("B needs at least one column and C at least one row")
        full.setdefault("D", np.zeros((size, p, m)))
        full.setdefault("E", np.zeros((size, n, 0)))
        for k, v in full.items():
            out = np.array(v, dtype=float)
            out.setflags(write=False)
            object.__setattr__(self, k, out)
        if isinstance(dt, bool) or not isinstance(dt, (int, float)) or not (math.isfinite(dt) and dt > 0):
            raise ShapeError(f"dt must be a positive finite sampling time in seconds, got {dt!r}")
        object.__setattr__(self, "dt", float(dt))

    @classmethod
    def from_systems(cls, systems: Sequence[DiscreteSystem]) -> PlantBatch:
        """Stack ``DiscreteSystem`` objects of the same sizes and sampling time."""
        systems = list(systems)
        if not systems or not all(isinstance(s, DiscreteSystem) for s in systems):
            raise TypeError("from_systems needs a non-empty sequence of DiscreteSystem")
        first = systems[0]
        for i, s in enumerate(systems):
            if (s.n, s.m, s.p, s.l) != (first.n, first.m, first.p, first.l):
                raise ShapeError(
                    f"plant {i} has (n, m, p, l) = {(s.n, s.m, s.p, s.l)}, plant 0 has "
                    f"{(first.n, first.m, first.p, first.l)}"
                )
            if not math.isclose(s.dt, first.dt, rel_tol=1e-9):
                raise ShapeError(f"plant {i} samples at dt = {s.dt:g}, plant 0 at {first.dt:g}")
        A, B, C, D, E = (np.stack([getattr(s, k) for s in systems]) for k in ("A", "B", "C", "D", "E"))
        return cls(A, B, C, D, E if first.l else None, dt=first.dt)

    @property
    def size(self) -> int:
        """Number of members."""
        return int(self.A.shape[0])

    def __len__(self) -> int:
        return self.size

    @property
    def n(self) -> int:
        return int(self.A.shape[1])

    @property
    def m(self) -> int:
        return int(self.B.shape[2])

    @property
    def p(self) -> int:
        return int(self.C.shape[1])

    @property
    def l(self) -> int:  # noqa: E743 - the paper's symbol
        return int(self.E.shape[2])

    def system(self, i: int) -> DiscreteSystem:
        """Member ``i`` as a :class:`~previewctl.DiscreteSystem`."""
        E = self.E[i] if self.l else None
        return DiscreteSystem(self.A[i], self.B[i], self.C[i], self.D[i], E, dt=self.dt)

    def __repr__(self) -> str:
        return f"PlantBatch(size={self.size}, n={self.n}, m={self.m}, p={self.p}, l={self.l}, dt={self.dt:g})"
