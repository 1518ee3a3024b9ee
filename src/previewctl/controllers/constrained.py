"""Constrained preview control (limits on u, du, y and H x, solved per step) as a kind: ``"constrained"``.

The design and the solver are :mod:`previewctl.constrained`; this module declares the kind, so that
``[design] kind = "constrained"`` with ``[design.options] constraints = {...}`` works in a TOML
file and a campaign, and :func:`previewctl.simulate` finds its runtime. The constraints from a file
are a table ``{u = {name = [lo, hi]}, du = {...}, y = {...}, soft = ["y"], soft_weight = ...}``,
built into :class:`~previewctl.constrained.Constraints` on the design model (its channel names).

The kind also declares a campaign's columns of a constrained run (:data:`COLUMNS`: the limits'
violation in the closed loop, hard and soft, and the solver's iterations) and the limits the
response figures draw (:func:`limit_series`).
"""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any

import numpy as np

from .._checks import expected, is_number, table
from ..constrained import (
    ConstrainedPreviewController,
    ConstrainedPreviewRuntime,
    Constraints,
    design_constrained_preview,
)
from ..interop import as_system
from ..kinds import REQUIRED, Column, Kind, LimitSeries, Option
from ..options import Backend, Form, OnInfeasible

__all__ = ["COLUMNS", "KIND", "design", "limit_series", "violations"]

#: the keys of a constraints table from a file
TABLE_KEYS = ("u", "du", "y", "x", "soft", "soft_weight")


def _check_constraints(key: str, value: Any) -> Any:
    """A constraints table from a file: the limits by channel as ``[lo, hi]`` (checked again, by name,
    when :class:`Constraints` is built on the design model)."""
    if isinstance(value, Constraints):
        return value
    raw = table(key, value, TABLE_KEYS, "a constraints table")
    for group in ("u", "du", "y", "x"):
        limits = raw.get(group, {})
        table(f"{key}.{group}", limits, tuple(limits), f"the {group} limits")  # a table of channel -> bound
        for name, bound in limits.items():
            if group == "x":
                continue  # a row of H x: {row = [...], lower = ..., upper = ...}, checked by Constraints
            ok = isinstance(bound, list) and len(bound) == 2 and all(is_number(v) for v in bound)
            if not ok:
                raise expected(f"{key}.{group}.{name}", "[lower, upper] (two numbers)", bound)
    if "soft" in raw and not (isinstance(raw["soft"], list) and all(s in ("y", "x") for s in raw["soft"])):
        raise expected(f"{key}.soft", 'a list of "y" and "x"', raw["soft"])
    return dict(raw)


def design(
    system: Any, *, Q: Any, R: Any, horizon: int, constraints: Any, form: Form = "integral", Qx: Any = None,
    max_iter: int | None = None, on_infeasible: OnInfeasible = "soften", tol: float = 1e-9,
    backend: Backend = "auto",
) -> ConstrainedPreviewController:
    """:func:`~previewctl.design_constrained_preview`, with ``constraints`` also as a table from a file."""
    if isinstance(constraints, Mapping):
        sysm = as_system(system)
        tab = {g: {n: tuple(b) if isinstance(b, list) else b for n, b in constraints.get(g, {}).items()}
               for g in ("u", "du", "y", "x") if g in constraints}
        constraints = Constraints(sysm, **tab, soft=tuple(constraints.get("soft", ())),
                                  soft_weight=constraints.get("soft_weight"))
        system = sysm
    return design_constrained_preview(system, Q=Q, R=R, horizon=horizon, constraints=constraints, form=form,
                                      Qx=Qx, max_iter=max_iter, on_infeasible=on_infeasible, tol=tol,
                                      backend=backend)


def _constrained(ctrl: Any) -> ConstrainedPreviewController:
    """The constrained design of ``ctrl`` (itself, or the one an estimator's wrapper reads through)."""
    inner = ctrl if isinstance(ctrl, ConstrainedPreviewController) else getattr(ctrl, "controller", None)
    if not isinstance(inner, ConstrainedPreviewController):
        raise TypeError(f"expected a constrained preview design, got {type(ctrl).__name__}")
    return inner


def limit_series(ctrl: Any, steps: int) -> tuple[LimitSeries, ...]:
    """The limits of a constrained design over ``steps`` samples, for the figures (``Kind.limits``).

    The bound on a quantity at sample ``k`` is its signal's value at ``k`` (the last value held), the
    bound the controller plans with for that sample; a state limit is drawn when its row selects
    one state (a combination ``H x`` has no panel of its own).
    """
    cons = _constrained(ctrl).constraints
    k = np.arange(int(steps))
    out = []
    for lim in cons.limits:
        nz = np.flatnonzero(lim.row)
        if lim.kind == "x" and not (nz.size == 1 and lim.row[nz[0]] == 1.0):
            continue
        lo, hi = lim.bounds_at(k)
        out.append(LimitSeries(lim.kind, int(nz[0]), lo, hi, lim.name, lim.soft))
    return tuple(out)


def violations(ctrl: Any, res: Any) -> tuple[float, float]:
    """The largest violation of the hard and of the soft limits in a run's closed loop, in each limit's
    units: ``u`` and ``du`` at the applied inputs (``du`` from the second sample), ``y`` and ``H x`` on
    the plant's true outputs and states from the second sample (the first is the initial state's)."""
    cons = _constrained(ctrl).constraints
    worst = {False: 0.0, True: 0.0}
    N = res.u.shape[0]
    if N == 0:
        return 0.0, 0.0
    k = np.arange(N)
    for lim in cons.limits:
        j = int(np.argmax(np.abs(lim.row)))
        if lim.kind == "u":
            q, first = res.u[:, j], 0
        elif lim.kind == "du":
            q, first = np.r_[np.nan, np.diff(res.u[:, j])], 1
        elif lim.kind == "y":
            q, first = res.y[:, j], 1
        else:
            q, first = res.x @ lim.row, 1
        lo, hi = lim.bounds_at(k)
        with np.errstate(invalid="ignore"):
            over = np.maximum(q - hi, lo - q)[first:]
        over = over[np.isfinite(over)]
        if over.size:
            worst[lim.soft] = max(worst[lim.soft], float(over.max()))
    return worst[False], worst[True]


def _record(res: Any, key: str) -> Any:
    rec = res.extra.get(key)
    return np.zeros(0) if rec is None else np.asarray(rec, dtype=float).reshape(-1)


def _iterations(res: Any, how: str) -> float:
    it = _record(res, "iterations")
    if not it.size:
        return float("nan")
    return float(it.max() if how == "max" else it.mean())


#: the columns of a constrained run in a campaign's rows (``docs/campaigns.md``)
COLUMNS: tuple[Column, ...] = (
    Column("violation_hard", "largest violation of a hard limit in the closed loop, in the limit's units "
           "(u, du at the applied input; y, H x on the plant's outputs and states from the second sample)",
           lambda ctrl, res: violations(ctrl, res)[0]),
    Column("violation_soft", "largest violation of a soft limit in the closed loop, in the limit's units "
           "(0 with no soft limit)",
           lambda ctrl, res: violations(ctrl, res)[1]),
    Column("qp_iterations_max", "most solver iterations of one step (changes of the active set)",
           lambda ctrl, res: _iterations(res, "max")),
    Column("qp_iterations_mean", "solver iterations per step, mean over the run",
           lambda ctrl, res: _iterations(res, "mean")),
    Column("qp_cap_steps", "steps that reached the iteration cap (status 2: a flagged, clipped input)",
           lambda ctrl, res: float(np.count_nonzero(_record(res, "status") == 2))),
    Column("qp_softened_steps", "steps whose hard output and state limits admitted no input and gave way "
           "(status 1)",
           lambda ctrl, res: float(np.count_nonzero(_record(res, "status") == 1))),
)


KIND = Kind(
    name="constrained",
    design=design,
    bundle=("Q", "R", "horizon", "form", "Qx"),
    options=(
        Option("constraints", "the limits: a Constraints, or from a file {u = {name = [lo, hi]}, du, y, x, "
               "soft}", REQUIRED, _check_constraints),
        Option.integer("max_iter", "the solver's iteration cap per step (default 4 rows + 50)", None,
                       minimum=1),
        Option.choice("on_infeasible", 'hard output/state limits that admit nothing: "soften" or "raise"',
                      "soften", OnInfeasible),
        Option.number("tol", "the solver's tolerance", 1e-9, positive=True),
        Option.choice("backend", 'the solver: "auto", "numba" or "numpy"', "auto", Backend),
    ),
    types=(ConstrainedPreviewController, ConstrainedPreviewRuntime),
    preview=lambda ctrl: ctrl.preview,
    preview_gains=lambda ctrl, K: (ctrl.preview.Kd, float(ctrl.system.dt)),
    describe=lambda ctrl: "constrained (a QP each step) ",
    columns=COLUMNS,
    limits=limit_series,
    doc="the preview law with limits on u, du, y and H x, a QP solved at every step",
)
