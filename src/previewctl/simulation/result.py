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

#: a loop counts as unstable when its spectral radius exceeds 1 by more than this (the eigenvalues
#: of a designed loop carry round-off of about 1e-15 times its conditioning)
RADIUS_TOL = 1e-9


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
    closed_loop_radius : float or None
        Spectral radius of the closed loop of this plant under this
        controller, when it is known before the run (a fixed preview design
        on a ``DiscreteSystem``); ``None`` otherwise.
    unstable : bool
        The loop is unstable: it diverged, or ``closed_loop_radius > 1``
        (a run too short to blow up is still unstable).
    reason : str
        Why the run diverged or is unstable (``""`` when neither).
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
    closed_loop_radius: float | None = None
    unstable: bool = False
    reason: str = ""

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

    def columns(self, *, outputs: Any = None, inputs: Any = None) -> list[str]:
        """CSV header: ``t, x0.., y0.., u0.., r0.., e0..``.

        With channel names (``outputs``, ``inputs``): ``t, x0.., y_<out>..,
        u_<in>.., r_<out>.., e_<out>..``.
        """
        names = ["t"] + [f"x{i}" for i in range(self.x.shape[1])]
        labels = {"y": outputs, "u": inputs, "r": outputs, "e": outputs}
        for key in ("y", "u", "r", "e"):
            size, given = getattr(self, key).shape[1], labels[key]
            if given is not None and len(given) != size:
                what = "inputs" if key == "u" else "outputs"
                raise ValueError(f"{what} must have {size} names, got {len(given)}")
            names += [f"{key}{i}" for i in range(size)] if given is None else [f"{key}_{g}" for g in given]
        return names

    def to_csv(self, path: str | Path, *, outputs: Any = None, inputs: Any = None) -> None:
        """Write the columns of :meth:`columns` to ``path`` (comma separated, one header line).

        Read back with ``np.loadtxt(path, delimiter=",", skiprows=1)``.
        """
        data = np.column_stack([self.t, self.x, self.y, self.u, self.r, self.e])
        header = ",".join(self.columns(outputs=outputs, inputs=inputs))
        with atomic_path(path) as tmp:  # a temporary name renamed when complete (docs/reliability.md)
            np.savetxt(tmp, data, delimiter=",", header=header, comments="", fmt="%.17g")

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
            closed_loop_radius=self.closed_loop_radius,
            unstable=self.unstable,
            reason=self.reason,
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


def make_result(trace: Trace, sig: Signals, dt: float, radius: float | None = None) -> SimulationResult:
    k = trace.x.shape[0]
    r = sig.r[:k]
    growing = radius is not None and radius > 1.0 + RADIUS_TOL
    reason = trace.reason if trace.diverged_at is not None else ""
    if radius is not None and growing and not reason:
        reason = radius_reason(radius)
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
        closed_loop_radius=radius,
        unstable=trace.diverged_at is not None or growing,
        reason=reason,
    )


def radius_reason(radius: float) -> str:
    return (
        f"the closed loop is unstable: spectral radius {radius:.6g} > 1, so the state grows without "
        "bound however long the run"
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


def instability_error(res: SimulationResult) -> SimulationError:
    """A run that stayed within the bound although its loop is unstable (``closed_loop_radius > 1``)."""
    return SimulationError(
        f"{res.reason} (max |y| = {float(np.max(np.abs(res.y))) if res.y.size else 0.0:.3g} after "
        f"{res.steps} samples); pass on_divergence='flag' to get the run",
        step=res.steps,
        reason=res.reason,
        result=res,
    )
