"""The controller a configuration describes, and what the CLI writes of it.

:func:`design_from_config` designs what a :class:`~previewctl.config.Config`
names (preview, APC or MRAC, with ``gamma = "minimal"`` resolved);
:func:`design_dict` and :func:`metrics_dict` are the contents of ``gains.json``
and ``metrics.json``. The CLI (:mod:`previewctl.cli`) only parses and prints.
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass
from typing import Any

import numpy as np

from ..adaptive import AdaptiveController, design_apc, design_mrac
from ..adaptive.self_tuning import SelfTuningController, design_self_tuning
from ..design import PreviewController, design_preview, minimal_gamma
from ..errors import ConfigError, DesignError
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
]


def gains_dict(ctrl: PreviewController) -> dict[str, Any]:
    """The gains of a preview design as JSON-ready lists (the poles as [re, im] pairs)."""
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

    ``kind`` is ``"preview"``, ``"apc"`` or ``"mrac"``; ``gamma`` the level
    used (``None`` for LQ and MRAC); ``minimal_gamma`` is set when the
    configuration asked for ``gamma = "minimal"``.
    """

    controller: PreviewController | AdaptiveController | SelfTuningController
    kind: str
    gamma: float | None
    minimal_gamma: float | None = None

    @property
    def preview(self) -> PreviewController | None:
        """The (initial) preview design: the controller itself, or APC's; ``None`` for MRAC."""
        if isinstance(self.controller, PreviewController):
            return self.controller
        if isinstance(self.controller, SelfTuningController):
            return self.controller.initial
        return self.controller.preview


def design_from_config(cfg: Config) -> UserDesign:
    """Design the controller a :class:`~previewctl.config.Config` describes.

    ``gamma = "minimal"`` is ``margin * minimal_gamma(...)`` for the same
    weights, horizon and form. A design that does not exist raises
    :class:`~previewctl.DesignError`; a size the library rejects (``Gamma``)
    a :class:`~previewctl.config.ConfigError`.
    """
    d, a, sysm = cfg.design, cfg.adaptive, cfg.model
    try:
        if a is not None and a.kind == "mrac":
            return UserDesign(design_mrac(sysm, Q=d.Q, R=d.R, Qx=d.Qx, **a.keywords()), "mrac", None)
        common: dict[str, Any] = {"Q": d.Q, "R": d.R, "horizon": d.horizon, "form": d.form, "Qx": d.Qx,
                                  "preview_disturbance": d.preview_disturbance}
        gmin = minimal_gamma(sysm, **common) if d.gamma == "minimal" else None
        gamma = d.margin * gmin if gmin is not None else None if d.gamma is None else float(d.gamma)
        if a is None:
            return UserDesign(design_preview(sysm, gamma=gamma, method=d.method, **common), "preview",
                              gamma, gmin)
        if a.kind == "self_tuning":
            st = design_self_tuning(sysm, gamma=gamma, method=d.method, **common, **a.keywords())
            return UserDesign(st, "self_tuning", gamma, gmin)
        apc = design_apc(sysm, gamma=gamma, method=d.method, **common, **a.keywords())
        return UserDesign(apc, "apc", gamma, gmin)
    except DesignError:
        raise
    except ValueError as exc:
        raise ConfigError(f"{'design' if a is None else 'adaptive'}: {exc}") from None


def describe(cfg: Config, des: UserDesign) -> str:
    """One line saying which design this is (LQ or H-infinity, how gamma was chosen, form, h)."""
    if des.kind == "mrac":
        return f"MRAC (adaptive control without preview, {cfg.adaptive.law if cfg.adaptive else ''} law)"
    kind = "LQ" if des.gamma is None else f"H-infinity (gamma = {des.gamma:.6g}"
    if des.minimal_gamma is not None:
        kind += f" = {cfg.design.margin:g} x minimal {des.minimal_gamma:.6g}"
    kind += "" if des.gamma is None else ")"
    heads = {"apc": "adaptive preview control (APC) on the ",
             "self_tuning": "self-tuning preview control, redesigning the "}
    head = heads.get(des.kind, "")
    return f"{head}{kind} preview, {cfg.design.form} form, h = {cfg.design.horizon}"


def _adaptive_dict(ctrl: AdaptiveController) -> dict[str, Any]:
    G = ctrl.law.Gamma
    diagonal = not np.any(G - np.diag(np.diag(G)))
    return {
        "kind": ctrl.kind,
        "law": ctrl.law.kind,
        "error_model": ctrl.error_model,
        "Gamma_diagonal" if diagonal else "Gamma": np.diag(G).tolist() if diagonal else G.tolist(),
        "step": ctrl.law.step,
        "projection": ctrl.law.projection,
        "sigma": ctrl.law.sigma,
        "dead_zone": ctrl.law.dead_zone,
        "blocks": [[name, i, j] for name, i, j in ctrl.blocks],
        "K0": ctrl.K0.tolist(),
    }


def design_dict(cfg: Config, des: UserDesign) -> dict[str, Any]:
    """The gains as written to JSON: those of :func:`gains_dict`, how gamma was chosen, the adaptation."""
    sysm = cfg.model
    out: dict[str, Any] = {
        "design": des.kind,
        "system": {"model": cfg.system.model, "n": sysm.n, "m": sysm.m, "p": sysm.p, "l": sysm.l,
                   "dt": sysm.dt, "outputs": list(cfg.outputs), "inputs": list(cfg.inputs)},
    }
    ctrl = des.controller
    preview = des.preview
    if preview is not None:
        rule = "lq" if des.gamma is None else "minimal" if des.minimal_gamma is not None else "given"
        out |= gains_dict(preview) | {"gamma_rule": rule, "minimal_gamma": des.minimal_gamma,
                                       "margin": cfg.design.margin if rule == "minimal" else None}
    elif isinstance(ctrl, AdaptiveController):  # MRAC: u = Kx x + Kr r, the reference model's poles
        poles = np.linalg.eigvals(ctrl.A_m)
        out |= {"Kx": ctrl.block(ctrl.K0, "x").tolist(), "Kr": ctrl.block(ctrl.K0, "r").tolist(),
                "closed_loop_poles": [[float(z.real), float(z.imag)] for z in poles],
                "spectral_radius": float(np.max(np.abs(poles)))}
    if isinstance(ctrl, AdaptiveController):
        out["adaptive"] = _adaptive_dict(ctrl)
    if isinstance(ctrl, SelfTuningController):
        out["adaptive"] = {
            "kind": "self_tuning", "estimates": "[A B]" if ctrl.model is None else "parameters",
            "forgetting": ctrl.forgetting, "prior_weight": ctrl.prior_weight,
            "redesign_every": ctrl.redesign_every, "window": ctrl.window, "lookahead": ctrl.lookahead,
            "margin": ctrl.margin, "tolerance": ctrl.tolerance, "gamma_rule": ctrl.gamma_rule,
        }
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
    integrals, with the shape fields ``None`` and a ``note`` saying why.
    """
    if step_like(r):
        try:
            m = step_metrics(t, y, reference=r)
            return {f: _finite(getattr(m, f)) for f in _FIELDS}
        except ValueError:
            pass
        note = "no step: the reference and the output end where they started; only the error integrals"
    else:
        note = NOT_A_STEP
    # the error integrals against the reference do not depend on the step size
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
