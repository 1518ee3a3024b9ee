"""The controller a configuration describes, and what the CLI writes of it.

:func:`design_from_config` designs what a :class:`~previewctl.config.Config`
names (preview, APC or MRAC, with ``gamma = "minimal"`` resolved);
:func:`design_dict` and :func:`metrics_dict` are the contents of ``gains.json``
and ``metrics.json``. The CLI (:mod:`previewctl.cli`) only parses and prints.
"""

from __future__ import annotations

import dataclasses
import math
import warnings
from dataclasses import dataclass
from typing import Any

import numpy as np

from ..errors import ConfigError, DesignError, NotAStepWarning
from ..kinds import Kind, get
from ..metrics import StepMetrics, step_metrics
from ..simulation import SimulationResult
from .parse import Config

__all__ = [
    "UserDesign",
    "channel_metrics",
    "describe",
    "design_dict",
    "design_from_config",
    "gains_dict",
    "metrics_dict",
    "summary_lines",
]


def gains_dict(ctrl: Any) -> dict[str, Any]:
    """A preview design's gains (a kind's ``preview``) as JSON-ready lists (poles as [re, im] pairs)."""
    return {
        "form": ctrl.form,
        "horizon": ctrl.horizon,
        "gamma": ctrl.gamma,
        "method": ctrl.method,
        "Kx": ctrl.Kx.tolist(),
        "Ki": None if ctrl.Ki is None else ctrl.Ki.tolist(),
        "Kd": ctrl.Kd.tolist(),
        "closed_loop_poles": [[float(z.real), float(z.imag)] for z in ctrl.closed_loop_poles],
        "spectral_radius": ctrl.spectral_radius,
    }


@dataclass(frozen=True, eq=False)
class UserDesign:
    """The controller designed from a configuration, with how gamma was chosen.

    ``kind`` is the controller kind's name (``"preview"``, ``"apc"``,
    ``"mrac"``, ``"self_tuning"`` or a user's); ``gamma`` the level used
    (``None`` for LQ and MRAC); ``minimal_gamma`` is set when the
    configuration asked for ``gamma = "minimal"``.
    """

    controller: Any
    kind: str
    gamma: float | None
    minimal_gamma: float | None = None

    @property
    def spec(self) -> Kind:
        """The kind's declaration (:mod:`previewctl.kinds`)."""
        return get(self.kind)

    @property
    def preview(self) -> Any:
        """The (initial) preview design: the controller itself, or APC's; ``None`` for MRAC."""
        hook = self.spec.preview
        return None if hook is None else hook(self.controller)


def design_from_config(cfg: Config) -> UserDesign:
    """Design the controller a :class:`~previewctl.config.Config` describes.

    The kind's design function gets the design-bundle keys it takes and the
    kind's options (``[design.options]``). ``gamma = "minimal"`` is ``margin *
    minimal_gamma(...)`` of the same bundle (every problem keyword). A design
    that does not exist raises :class:`~previewctl.DesignError`; a value the
    library rejects a :class:`~previewctl.config.ConfigError`.
    """
    d, sysm, kind = cfg.design, cfg.model, cfg.kind
    head = "design" if cfg.adaptive is None else "adaptive"
    est = cfg.estimator
    own: dict[str, Any] = {}
    if est is not None and kind.takes_estimator:
        # the kind reads y itself (the self-tuning controller from outputs): the filter goes to its design
        try:
            own = est.own_options(sysm, kind.name)
        except (DesignError, ConfigError):
            raise
        except (ValueError, TypeError) as exc:
            raise ConfigError(f"estimator: {exc}") from None
    try:
        kw: dict[str, Any] = {}
        gamma = gmin = None
        if "gamma" in kind.bundle:
            gamma, gmin = d.bundle().resolve_gamma(sysm)
        for key in kind.bundle:
            kw[key] = gamma if key == "gamma" else getattr(d, key)
        ctrl = kind.design(sysm, **kw, **d.options, **own)
    except DesignError:
        raise
    except (ValueError, TypeError) as exc:
        raise ConfigError(f"{head}: {exc}") from None
    if est is None or own:
        return UserDesign(ctrl, kind.name, gamma, gmin)
    # [estimator]: the design read through a Kalman filter (the output-feedback kind wraps it)
    wrap = get("output_feedback")
    try:
        filt = est.design(sysm)
        ctrl = wrap.design(ctrl, filt, **est.wrap_options())
    except DesignError:
        raise
    except (ValueError, TypeError) as exc:
        raise ConfigError(f"estimator: {exc}") from None
    return UserDesign(ctrl, wrap.name, gamma, gmin)


def describe(cfg: Config, des: UserDesign) -> str:
    """One line saying which design this is (LQ or H-infinity, how gamma was chosen, form, h)."""
    kind = des.spec
    head = kind.describe(des.controller) if kind.describe is not None else f"{kind.name} on the "
    if des.preview is None:  # no preview law: the kind says it all
        return kind.describe(des.controller) if kind.describe is not None else (
            f"{kind.name} ({kind.doc})" if kind.doc else kind.name)
    law = "LQ" if des.gamma is None else f"H-infinity (gamma = {des.gamma:.6g}"
    if des.minimal_gamma is not None:
        law += f" = {cfg.design.margin:g} x minimal {des.minimal_gamma:.6g}"
    law += "" if des.gamma is None else ")"
    return f"{head}{law} preview, {cfg.design.form} form, h = {cfg.design.horizon}"


def design_dict(cfg: Config, des: UserDesign) -> dict[str, Any]:
    """The gains as written to JSON: :func:`gains_dict`, how gamma was chosen, the kind's own part."""
    sysm = cfg.model
    out: dict[str, Any] = {
        "design": des.kind,
        "system": {"model": cfg.system.model, "n": sysm.n, "m": sysm.m, "p": sysm.p, "l": sysm.l,
                   "dt": sysm.dt, "outputs": list(cfg.outputs), "inputs": list(cfg.inputs)},
    }
    preview = des.preview
    if preview is not None:
        rule = "lq" if des.gamma is None else "minimal" if des.minimal_gamma is not None else "given"
        out |= gains_dict(preview) | {"gamma_rule": rule, "minimal_gamma": des.minimal_gamma,
                                       "margin": cfg.design.margin if rule == "minimal" else None}
    hook = des.spec.to_dict
    if hook is not None:
        out |= hook(des.controller)
    return out


# the step_metrics fields that exist without a step: the error integrals against the reference
_INTEGRALS: tuple[str, ...] = ("iae", "ise", "itae", "iae_sum", "ise_sum", "itae_sum")
_FIELDS: tuple[str, ...] = tuple(f.name for f in dataclasses.fields(StepMetrics))


def _finite(value: Any) -> float | None:
    v = float(value)
    return v if math.isfinite(v) else None


def step_like(r: np.ndarray) -> bool:
    """A reference with at most one change of value (a step, or constant): shape metrics mean something."""
    return int(np.count_nonzero(np.diff(np.asarray(r, dtype=float)) != 0.0)) <= 1


#: the note of a channel whose reference is not a single step
NOT_A_STEP = ("the reference is not a single step: overshoot, rise, settling and peak are not given "
              "(they are defined for one step); iae, ise and itae are the error integrals against it")


def channel_metrics(t: np.ndarray, y: np.ndarray, r: np.ndarray) -> dict[str, Any]:
    """:func:`~previewctl.step_metrics` of one channel against its reference; NaN is ``None``.

    The shape metrics (overshoot, rise, settling, peak) are given for a
    step-like reference only (:func:`step_like`: one step, or constant);
    otherwise, and for a channel with no step at all, only the error
    integrals, with the shape fields ``None`` and a ``note`` saying why. A
    response still moving at the end of the run keeps its figures, with the
    reason of :class:`~previewctl.errors.NotAStepWarning` as its ``note``.
    """
    if step_like(r):
        try:
            with warnings.catch_warnings(record=True) as seen:
                warnings.simplefilter("always", NotAStepWarning)
                m = step_metrics(t, y, reference=r)
            out = {f: _finite(getattr(m, f)) for f in _FIELDS}
            # a response still moving at the end: the figures with the reason, as metrics.json's note
            notes = [str(w.message).removeprefix("step_metrics: ") for w in seen
                     if issubclass(w.category, NotAStepWarning)]
            return out | ({"note": "; ".join(notes)} if notes else {})
        except ValueError:
            pass
        note = "no step: the reference and the output end where they started; only the error integrals"
    else:
        note = NOT_A_STEP
    # the error integrals against the reference do not depend on the step size; the note says why
    # the shape metrics are not given, so step_metrics' NotAStepWarning would only repeat it
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", NotAStepWarning)
        m = step_metrics(t, y, reference=r, final_value=1.0)
    return {f: _finite(getattr(m, f)) if f in _INTEGRALS else None for f in _FIELDS} | {"note": note}


def metrics_dict(cfg: Config, des: UserDesign, res: SimulationResult) -> dict[str, Any]:
    """What ``metrics.json`` holds: :func:`channel_metrics` per output and their IAE sum."""
    channels: list[dict[str, Any]] = [
        {"channel": name} | channel_metrics(res.t, res.y[:, j], res.r[:, j])
        for j, name in enumerate(cfg.outputs)
    ]
    sim = cfg.simulation
    u_min, u_max = (None, None) if sim is None else (sim.u_min, sim.u_max)
    lo = np.full(cfg.model.m, -np.inf) if u_min is None else u_min
    hi = np.full(cfg.model.m, np.inf) if u_max is None else u_max
    # the saturated u is exactly the limit
    at_limit = np.any((res.u <= lo) | (res.u >= hi), axis=1)
    spec = None if sim is None else sim.plant_spec
    plant = "design model" if spec is None else "nonlinear" if spec.nonlinear else "mismatched"
    return {
        "design": des.kind,
        "plant": plant,
        "steps": res.steps,
        "dt": res.dt,
        "channels": channels,
        "iae_total": float(sum(c["iae"] or 0.0 for c in channels)),
        "u_peak": np.max(np.abs(res.u), axis=0).tolist(),
        "saturated_fraction": None if u_min is None and u_max is None else float(np.mean(at_limit)),
        # the loop's spectral radius when known before the run (a fixed design on a linear plant)
        "closed_loop_radius": res.closed_loop_radius,
        "unstable": res.unstable,
    }


def summary_lines(metrics: dict[str, Any]) -> list[str]:
    """The metrics table that ``previewctl simulate`` prints and ``previewctl tune`` shows."""
    def show(v: float | None, fmt: str) -> str:
        return "-" if v is None else format(v, fmt)

    lines = [f"  {'channel':<10} {'overshoot [%]':>14} {'peak time [s]':>14} {'settling [s]':>13} "
             f"{'iae':>11}"]
    for c in metrics["channels"]:
        lines.append(f"  {c['channel']:<10} {show(c['overshoot_pct'], '14.3f')} "
                     f"{show(c['peak_time'], '14.3f')} {show(c['settling_time'], '13.3f')} "
                     f"{show(c['iae'], '11.5g')}")
    lines.append(f"iae (time integral of |y - r|) summed over the outputs = {metrics['iae_total']:.6g}")
    lines += [f"({note})" for note in sorted({c["note"] for c in metrics["channels"] if "note" in c})]
    if metrics["saturated_fraction"] is not None:
        share = 100 * metrics["saturated_fraction"]
        lines.append(f"the control is at a limit on {share:.1f} % of the samples")
    return lines
