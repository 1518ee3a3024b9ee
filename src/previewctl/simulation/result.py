"""What a run returns: :class:`SimulationResult`, and :class:`SimulationError` when it diverges."""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass, field
from pathlib import Path
from types import MappingProxyType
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
    state_names, input_names, output_names : tuple of str or None
        The channel names of the run (:attr:`~previewctl.DiscreteSystem.output_names`, ...):
        per group, the controller's design model's when it has them, else
        the simulated plant's (a :class:`~previewctl.DiscreteSystem`);
        ``None`` for an unnamed group. :meth:`columns` and the figures of
        :mod:`previewctl.plots` use them.
    units : mapping of str to str
        The units of the channels by name, from the same model(s).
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
    # set by simulate (make_result), not constructor arguments: a run is named by its models
    state_names: tuple[str, ...] | None = field(default=None, init=False)
    input_names: tuple[str, ...] | None = field(default=None, init=False)
    output_names: tuple[str, ...] | None = field(default=None, init=False)
    units: Mapping[str, str] = field(default_factory=dict, init=False)

    def __getstate__(self) -> dict[str, Any]:  # pickling: the units as a plain dict
        return {**self.__dict__, "units": dict(self.units)}

    def __setstate__(self, state: dict[str, Any]) -> None:
        for key, value in state.items():
            object.__setattr__(self, key, MappingProxyType(dict(value)) if key == "units" else value)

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
        """CSV header: ``t, x0.., y0.., u0.., r0.., e0..``, or with the channel names.

        A named group's columns are ``<key>_<name>``: ``t, x_theta_M, ...,
        y_theta_L, u_u, r_theta_L, e_theta_L`` for the servo (``r`` and ``e``
        take the output names).

        Parameters
        ----------
        outputs, inputs : sequence of str, optional
            Names over the run's own (:attr:`output_names`, :attr:`input_names`).

        Returns
        -------
        list of str

        Raises
        ------
        ValueError
            ``outputs`` or ``inputs`` without one name per channel.
        """
        outputs = self.output_names if outputs is None else outputs
        inputs = self.input_names if inputs is None else inputs
        states = self.state_names
        if states is not None and len(states) != self.x.shape[1]:
            states = None
        names = ["t"] + ([f"x{i}" for i in range(self.x.shape[1])] if states is None
                         else [f"x_{g}" for g in states])
        labels = {"y": outputs, "u": inputs, "r": outputs, "e": outputs}
        for key in ("y", "u", "r", "e"):
            size, given = getattr(self, key).shape[1], labels[key]
            if given is not None and len(given) != size:
                what = "inputs" if key == "u" else "outputs"
                raise ValueError(f"{what} must have {size} names, got {len(given)}")
            names += [f"{key}{i}" for i in range(size)] if given is None else [f"{key}_{g}" for g in given]
        return names

    def label(self, key: str, channel: int) -> str | None:
        """The axis label of channel ``channel`` of ``key`` (``"y"``, ``"u"``, ``"x"``), or ``None`` unnamed.

        ``"theta_L [rad]"``: the name with its unit (:func:`~previewctl.system.axis_label`).

        Parameters
        ----------
        key : {"y", "e", "r", "u", "x"}
            Outputs (``e`` and ``r`` are in the outputs' units), inputs or states.
        channel : int

        Returns
        -------
        str or None
        """
        names = {"state_names": self.state_names, "input_names": self.input_names,
                 "output_names": self.output_names, "units": self.units}
        return channel_label(names, key, channel)

    def to_csv(self, path: str | Path, *, outputs: Any = None, inputs: Any = None) -> None:
        """Write the columns of :meth:`columns` to ``path`` (comma separated, one header line).

        Read back with ``np.loadtxt(path, delimiter=",", skiprows=1)``.

        Parameters
        ----------
        path : str or Path
            Written atomically (a temporary name renamed when complete).
        outputs, inputs : sequence of str, optional
            As in :meth:`columns`.

        Returns
        -------
        None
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
            state_names=self.state_names,
            input_names=self.input_names,
            output_names=self.output_names,
            units=dict(self.units),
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


def channel_label(names: Mapping[str, Any], key: str, channel: int) -> str | None:
    """``"theta_L [rad]"``: channel ``channel`` of ``key`` by the names of :func:`channel_names` (or None)."""
    group = names.get({"y": "output_names", "e": "output_names", "r": "output_names",
                       "u": "input_names", "x": "state_names"}[key])
    if group is None or not 0 <= channel < len(group):
        return None
    unit = names.get("units", {}).get(group[channel])
    return f"{group[channel]} [{unit}]" if unit else str(group[channel])


def channel_names(plant: Any, controller: Any) -> dict[str, Any]:
    """The names of a run (:class:`SimulationResult`'s ``state_names``, ... and ``units``).

    Per group, the design model's (``controller.system``, or its runtime's
    design's) when it is named and of the plant's size, else the plant's
    (a named :class:`~previewctl.DiscreteSystem`).
    """
    from ..system import DiscreteSystem

    design = getattr(controller, "system", None)
    if design is None:
        design = getattr(getattr(controller, "controller", None), "system", None)
    models = [m for m in (design, plant) if isinstance(m, DiscreteSystem)]
    out: dict[str, Any] = {"state_names": None, "input_names": None, "output_names": None}
    units: dict[str, str] = {}
    sizes = {"state_names": "n", "input_names": "m", "output_names": "p"}
    for key, size in sizes.items():
        for model in models:
            names = getattr(model, key)
            if names is not None and getattr(model, size) == getattr(plant, size, None):
                out[key] = names
                units |= {n: model.units[n] for n in names if n in model.units and n not in units}
                break
    return out | {"units": units}


def make_result(
    trace: Trace, sig: Signals, dt: float, radius: float | None = None, names: dict[str, Any] | None = None
) -> SimulationResult:
    k = trace.x.shape[0]
    r = sig.r[:k]
    growing = radius is not None and radius > 1.0 + RADIUS_TOL
    reason = trace.reason if trace.diverged_at is not None else ""
    if radius is not None and growing and not reason:
        reason = radius_reason(radius)
    res = SimulationResult(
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
    return named(res, names)


def named(res: SimulationResult, names: dict[str, Any] | None) -> SimulationResult:
    """``res`` with the channel names of :func:`channel_names` (its init-free fields, set once)."""
    for key, value in (names or {}).items():
        object.__setattr__(res, key, MappingProxyType(dict(value)) if key == "units" else value)
    return res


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
