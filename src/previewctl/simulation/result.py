"""What a run returns: :class:`SimulationResult`, and :class:`SimulationError` when it diverges."""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from .._atomic import atomic_path
from .._validation import FloatArray, readonly
from .signals import Signals

__all__ = ["SimulationError", "SimulationResult"]


class SimulationError(RuntimeError):
    """The simulated closed loop diverged (or the ODE solver failed).

    Attributes
    ----------
    step : int
        The first sample ``k`` whose values are not finite, whose state
        exceeds ``divergence_bound``, or that the solver could not reach.
    reason : str
    result : SimulationResult
        The run up to ``step`` (rows ``0..step-1``).
    """

    def __init__(self, message: str, *, step: int, reason: str, result: SimulationResult) -> None:
        super().__init__(message)
        self.step = step
        self.reason = reason
        self.result = result


@dataclass(frozen=True, eq=False)
class SimulationResult:
    """A simulated run, one row per sample ``k = 0, ..., N-1``.

    Attributes
    ----------
    t : ndarray, (N,)
        ``k dt``.
    x, y, u, r, e : ndarray, (N, n), (N, p), (N, m), (N, p), (N, p)
        True state and output, applied (saturated) control, reference and
        ``e = y - r``.
    y_measured : ndarray, (N, p)
        What the controller read: ``C x(k) + D u_p(k-1) + n_y(k)``.
    d : ndarray, (N, l)
        The disturbance through ``E`` (zeros when not given).
    dt : float
    extra : dict of str to ndarray
        What the controller's ``record()`` returned, stacked over time
        (``(N, ...)``); also readable as attributes (``res.gains``).
    diverged : bool
    diverged_at : int or None
        The sample where the run diverged (``on_divergence="flag"``); the
        arrays then hold samples ``0..diverged_at-1``.
    """

    t: FloatArray
    x: FloatArray
    y: FloatArray
    u: FloatArray
    r: FloatArray
    e: FloatArray
    y_measured: FloatArray
    d: FloatArray
    dt: float
    extra: dict[str, FloatArray] = field(default_factory=dict)
    diverged: bool = False
    diverged_at: int | None = None

    def __getattr__(self, name: str) -> Any:
        # only called for missing attributes: expose the controller's records
        if name.startswith("__") or name == "extra":
            raise AttributeError(name)
        extra = self.__dict__.get("extra", {})
        if name in extra:
            return extra[name]
        raise AttributeError(f"SimulationResult has no attribute or recorded trace {name!r}")

    @property
    def steps(self) -> int:
        """Number of samples ``N`` in the result."""
        return int(self.t.shape[0])

    def columns(self) -> list[str]:
        """CSV header: ``t, x0.., y0.., u0.., r0.., e0..``."""
        names = ["t"]
        for key in ("x", "y", "u", "r", "e"):
            names += [f"{key}{i}" for i in range(getattr(self, key).shape[1])]
        return names

    def to_csv(self, path: str | Path) -> None:
        """Write the columns of :meth:`columns` to ``path`` (comma separated, one header line).

        Read back with ``np.loadtxt(path, delimiter=",", skiprows=1)``.
        """
        data = np.column_stack([self.t, self.x, self.y, self.u, self.r, self.e])
        with atomic_path(path) as tmp:  # a temporary name renamed when complete (docs/reliability.md)
            np.savetxt(tmp, data, delimiter=",", header=",".join(self.columns()), comments="", fmt="%.17g")

    def to_dict(self) -> dict[str, Any]:
        """The fields as a dict of arrays (copies), ``extra`` as a nested dict."""
        out: dict[str, Any] = {
            k: np.array(getattr(self, k)) for k in ("t", "x", "y", "u", "r", "e", "y_measured", "d")
        }
        out.update(
            dt=self.dt,
            extra={k: np.array(v) for k, v in self.extra.items()},
            diverged=self.diverged,
            diverged_at=self.diverged_at,
        )
        return out


@dataclass
class Trace:
    """The rows a loop produced, before they become a result."""

    x: FloatArray
    u: FloatArray
    y: FloatArray
    y_measured: FloatArray
    extra: dict[str, FloatArray]
    diverged_at: int | None = None
    reason: str = ""


def make_result(trace: Trace, sig: Signals, dt: float) -> SimulationResult:
    k = trace.x.shape[0]
    r = sig.r[:k]
    return SimulationResult(
        t=readonly(np.arange(k) * dt),
        x=readonly(trace.x),
        y=readonly(trace.y),
        u=readonly(trace.u),
        r=readonly(r),
        e=readonly(trace.y - r),
        y_measured=readonly(trace.y_measured),
        d=readonly(sig.d[:k]),
        dt=dt,
        extra={name: readonly(v) for name, v in trace.extra.items()},
        diverged=trace.diverged_at is not None,
        diverged_at=trace.diverged_at,
    )


def divergence_error(trace: Trace, res: SimulationResult, dt: float) -> SimulationError:
    k = int(trace.diverged_at or 0)
    return SimulationError(
        f"the simulation diverged at step {k} (t = {k * dt:g} s): {trace.reason}; "
        "pass on_divergence='flag' to get the run up to that step",
        step=k,
        reason=trace.reason,
        result=res,
    )
