"""Run a task: a block of cases, on one worker; return their rows as an Arrow table.

A design of a kind the batch kernels run (``Kind.batch``: the fixed preview
law, APC and MRAC) on the nominal model runs all its cases of the task in one
:func:`~previewctl.simulation.simulate_batch` call (the batch kernels: the
time loop outside, every plant advanced at once, the design shared; the
plants of a built-in model built at once, :meth:`.plan.Plan.plant_matrices`);
a design computed on each case's plant (``on = "plant"``) is designed per
case and batched the same way; the self-tuning controller runs one
:func:`~previewctl.simulate` per case (its law is not batched), and so do
APC and MRAC with ``run_cases(..., one_by_one=True)`` (the reference route).
Each row has the case's parameters, design, seed, status, stability flags
(``stable``, ``unstable`` and the closed loop's spectral radius
``closed_loop_radius``, as :class:`~previewctl.simulation.BatchResult`
reports them), divergence time and metrics (:func:`row_schema`), and the columns the kinds of
its designs declare (``Kind.columns``: a constrained law's limit violations and solver iterations),
filled for the designs run case by case (NaN for the others).

A case that cannot be run is a row too: ``status = "design_failed"`` (the
design on the case's plant does not exist) or ``"failed"`` (the simulation
raised), with the reason in ``error`` and NaN metrics; the task goes on.

The divergence test is the library's (``divergence_bound = "auto"``: 1e8
times the largest magnitude of the case's own reference, disturbance and
noise), per case: a batch checks its members against the largest of their
bounds and then each member against its own, so that a row does not depend
on the other cases of its task.
"""

from __future__ import annotations

from typing import Any

import numpy as np

from .. import kinds
from .._validation import FloatArray
from ..errors import DesignError
from ..simulation import PlantBatch, simulate, simulate_batch
from ..simulation.batch import PER_MEMBER_MAX
from ..simulation.kernels.linear import REASONS
from ..simulation.signals import AUTO_BOUND_FACTOR
from .metrics import batch_metrics, kind_columns, kind_values
from .plan import Plan, design_on

__all__ = ["STATUSES", "row_schema", "run_cases"]

#: a case's outcome: ran to the end and settled; ran to the end without settling (bounded, e.g. a limit
#: cycle under saturation); ran to the end within the bound although its closed loop is unstable
#: (``closed_loop_radius > 1``: too short a run to blow up); diverged (flagged); no design on its
#: plant; the run raised
STATUSES: tuple[str, ...] = ("ok", "unsettled", "unstable", "diverged", "design_failed", "failed")
#: the statuses of a run that reached its last sample: their metrics are kept
RAN: tuple[str, ...] = ("ok", "unsettled", "unstable")
#: the tail of a run (this fraction of its samples) whose error decides "ok" against "unsettled"
TAIL = 0.1


def row_schema(plan: Plan) -> Any:
    """The Arrow schema of the rows: identifiers, parameters, design, outcome, metrics, error."""
    import pyarrow as pa

    fields = [
        pa.field("case_id", pa.int64()),
        pa.field("variant", pa.int64()),
        pa.field("design_index", pa.int32()),
        pa.field("design", pa.string()),
        pa.field("controller", pa.string()),
        pa.field("seed", pa.int64()),
        *(pa.field(c, pa.float64()) for c in plan.columns),
        *(pa.field(f"design.{k}", pa.float64()) for k in plan.axis_keys),
        pa.field("gamma", pa.float64()),
        pa.field("status", pa.string()),
        pa.field("stable", pa.bool_()),
        pa.field("unstable", pa.bool_()),
        pa.field("closed_loop_radius", pa.float64()),
        pa.field("diverged_at", pa.int64()),
        pa.field("divergence_time", pa.float64()),
        *(pa.field(m, pa.float64()) for m in plan.spec.metrics),
        pa.field("error", pa.string()),
        *(pa.field(c.name, pa.float64()) for c in kind_columns(plan.spec.designs)),  # the kinds' own
    ]
    return pa.schema(fields, metadata={"previewctl.fingerprint": plan.spec.fingerprint})


class _Block:
    """The outcome arrays of the cases of one design in a task, filled case by case or at once."""

    def __init__(self, size: int, plan: Plan) -> None:
        N, p, m = plan.steps, plan.nominal.p, plan.nominal.m
        self.y = np.full((size, N, p), np.nan)
        self.r = np.zeros((size, N, p))
        self.u = np.full((size, N, m), np.nan)
        self.status = ["ok"] * size
        self.at = np.full(size, -1, dtype=np.int64)
        self.error = [""] * size
        self.gamma = np.full(size, np.nan)
        self.radius = np.full(size, np.nan)
        self.extra = {c.name: np.full(size, np.nan) for c in kind_columns(plan.spec.designs)}


def _noise_arrays(
    plan: Plan, rows: list[dict[str, float]], variants: FloatArray, seeds: list[int]
) -> tuple[Any, Any]:
    """Per-member noise arrays ``(size, N, .)`` drawn exactly as ``simulate`` draws each case's NoiseSpec."""
    N, p, n = plan.steps, plan.nominal.p, plan.nominal.n
    specs = [plan.noise(v, int(k), s) for v, k, s in zip(rows, variants, seeds, strict=True)]
    out: list[FloatArray | None] = [None, None]
    for j, cols in ((0, p), (1, n)):
        if any(s[j] is not None for s in specs):
            draws = [s[j] for s in specs]
            zero = np.zeros((N, cols))
            out[j] = np.stack([zero if d is None else d.sample(N, cols, "noise") for d in draws])
    return out[0], out[1]


def _disturbances(plan: Plan, rows: list[dict[str, float]]) -> dict[str, FloatArray]:
    """The members' disturbance keyword: one series for all, or ``(size, N, .)`` when it is uncertain."""
    if not plan.spec.disturbance:
        return {}
    if not plan.spec.disturbance_uncertain:
        return plan.disturbance(rows[0])
    per = [plan.disturbance(v) for v in rows]
    return {key: np.stack([d[key] for d in per]) for key in per[0]}


def _peak(a: FloatArray | None, size: int) -> FloatArray:
    """``max |a|`` of each member of ``a`` (shared 2-D, or 3-D per member; zero for ``None``)."""
    if a is None:
        return np.zeros(size)
    if a.ndim == 2:
        return np.full(size, float(np.abs(a).max()) if a.size else 0.0)
    return np.abs(a).reshape(a.shape[0], -1).max(axis=1) if a.size else np.zeros(size)


def _bounds(plan: Plan, size: int, signals: list[FloatArray | None]) -> FloatArray:
    """Each member's divergence bound: the given number, or as ``simulate``'s ``"auto"``
    (:data:`~previewctl.simulation.signals.AUTO_BOUND_FACTOR` times the largest magnitude of the
    member's own signals; 1 when they are all zero)."""
    bound = plan.spec.divergence_bound
    if bound != "auto":
        return np.full(size, float(bound))
    big = np.max([_peak(a, size) for a in signals], axis=0)
    return AUTO_BOUND_FACTOR * np.where((big > 0) & np.isfinite(big), big, 1.0)


def _plant(plan: Plan, values: dict[str, float], blk: _Block, i: int) -> Any:
    """The case's plant, or ``None`` with the case marked failed when it cannot be built."""
    try:
        return plan.plant(values)
    except ValueError as exc:
        blk.status[i], blk.error[i] = "failed", f"the plant cannot be built: {type(exc).__name__}: {exc}"
        return None


def _batched(
    plan: Plan, index: int, rows: list[dict[str, float]], variants: FloatArray, seeds: list[int], blk: _Block
) -> None:
    """A kind that simulate_batch runs (fixed preview designs, APC, MRAC): one call over the cases that
    have a design."""
    d = plan.spec.designs[index]
    # the plants at once (a built-in model's vectorized constructor) when no case needs its own system
    mats = plan.plant_matrices(rows) if d.on == "nominal" else None
    plants: list[Any] = [True] * len(rows) if mats is not None else [
        _plant(plan, v, blk, i) for i, v in enumerate(rows)]
    ctrls: list[Any]
    if d.on == "nominal":
        ctrls = [plan.designs[index] if p is not None else None for p in plants]
        blk.gamma[:] = np.nan if plan.gammas[index] is None else plan.gammas[index]
    else:
        ctrls = []
        for i, sysm in enumerate(plants):
            if sysm is None:
                ctrls.append(None)
                continue
            try:
                c, g = design_on(d, sysm)
                ctrls.append(c)
                blk.gamma[i] = np.nan if g is None else g
            except (DesignError, ValueError) as exc:
                ctrls.append(None)
                blk.status[i], blk.error[i] = "design_failed", f"{type(exc).__name__}: {exc}"
    ok = [i for i, c in enumerate(ctrls) if c is not None]
    same_ref = not plan.spec.reference_uncertain
    if same_ref:
        blk.r[:] = plan.reference(rows[0])  # one reference for every case: built once
    else:
        for i in range(len(rows)):
            blk.r[i] = plan.reference(rows[i])
    if not ok:
        return
    # the fixed batch kernel runs up to PER_MEMBER_MAX members one by one and more all at once: two
    # algorithms, equal only to round-off (and a batch of one member sums in another order than a
    # larger one in the adaptive kernel). Padding a small group with copies of its first member
    # sends every group through the same one, so that a case's row does not depend on the task size.
    members = ok + [ok[0]] * max(0, PER_MEMBER_MAX + 1 - len(ok))
    ny, nx = _noise_arrays(plan, [rows[i] for i in members], variants[members], [seeds[i] for i in members])
    dist = _disturbances(plan, [rows[i] for i in members])
    ref = blk.r[ok[0]] if same_ref else blk.r[members]
    bounds = _bounds(plan, len(members), [ref if same_ref else blk.r[members], ny, nx, *dist.values()])
    if mats is not None:
        A, B, C, D, E = (M[members] for M in mats)
        batch = PlantBatch(A, B, C, D, E if E.shape[2] else None, dt=plan.dt)
    else:
        batch = PlantBatch.from_systems([plants[i] for i in members])
    design: Any = ctrls[ok[0]] if d.on == "nominal" else [ctrls[i] for i in members]
    sat = plan.spec.saturation
    res = simulate_batch(
        batch,
        design,
        ref,
        steps=plan.steps,
        noise=ny,
        state_noise=nx,
        u_min=sat.get("u_min"),
        u_max=sat.get("u_max"),
        divergence_bound=float(bounds.max()),
        **dist,
    )
    first, reasons = _own_bounds(res, bounds)
    blk.y[ok], blk.u[ok] = res.y[: len(ok)], res.u[: len(ok)]
    blk.radius[ok] = res.closed_loop_radius[: len(ok)]
    for j, i in enumerate(ok):
        if first[j] >= 0:
            blk.status[i], blk.at[i], blk.error[i] = "diverged", int(first[j]), reasons[j]
            blk.y[i, first[j] :] = np.nan
            blk.u[i, first[j] :] = np.nan
        elif res.unstable[j]:
            blk.status[i], blk.error[i] = "unstable", res.reasons[j]


def _own_bounds(res: Any, bounds: FloatArray) -> tuple[FloatArray, list[str]]:
    """Each member's first bad sample against its own bound (-1: none) and why.

    The batch ran against the largest bound, so a member's rows up to its first bad sample there are
    all valid; below it, the first sample whose ``max |x|`` exceeds the member's own bound (the
    test of ``simulate``'s ``first_bad``) comes first when there is one.
    """
    first = np.asarray(res.diverged_at).copy()
    reasons = list(res.reasons)
    lower = np.flatnonzero(bounds < bounds.max())
    if lower.size:
        with np.errstate(invalid="ignore"):
            over = np.abs(res.x[lower]).max(axis=2) > bounds[lower, None]
        for j, row in zip(lower, over, strict=True):
            if row.any() and (first[j] < 0 or row.argmax() < first[j]):
                first[j] = int(row.argmax())
                reasons[j] = REASONS[1].format(bound=bounds[j])
    return first, reasons


def _adaptive(
    plan: Plan, index: int, rows: list[dict[str, float]], variants: FloatArray, seeds: list[int], blk: _Block
) -> None:
    """Adaptive laws: one simulate per case, flagged on divergence."""
    d = plan.spec.designs[index]
    for i, (values, k) in enumerate(zip(rows, variants, strict=True)):
        blk.r[i] = plan.reference(values)
        sysm = _plant(plan, values, blk, i)
        if sysm is None:
            continue
        try:
            if d.on == "nominal":
                ctrl = plan.designs[index]
                g = plan.gammas[index]
            else:
                ctrl, g = design_on(d, sysm)
            blk.gamma[i] = np.nan if g is None else g
        except (DesignError, ValueError) as exc:
            blk.status[i], blk.error[i] = "design_failed", f"{type(exc).__name__}: {exc}"
            continue
        try:
            res = simulate(
                sysm, ctrl, blk.r[i], on_divergence="flag", **plan.exogenous(values, int(k), seeds[i])
            )
        except (ValueError, ArithmeticError) as exc:
            blk.status[i], blk.error[i] = "failed", f"{type(exc).__name__}: {exc}"
            continue
        rows_done = res.y.shape[0]
        blk.y[i, :rows_done], blk.u[i, :rows_done] = res.y, res.u
        for name, value in kind_values(d.kind, ctrl, res).items():  # the kind's columns (Kind.columns)
            blk.extra[name][i] = value
        if res.closed_loop_radius is not None:
            blk.radius[i] = res.closed_loop_radius
        if res.diverged:
            blk.status[i], blk.at[i] = "diverged", int(res.diverged_at)  # type: ignore[arg-type]
            blk.error[i] = res.reason or "diverged"
        elif res.unstable:
            blk.status[i], blk.error[i] = "unstable", res.reason


def _settled(blk: _Block, band: float) -> None:
    """Mark "unsettled" the runs whose error over the last :data:`TAIL` of the samples leaves
    ``band`` times the largest ``|r|`` of the run (a bounded run that does not track)."""
    N = blk.y.shape[1]
    k = N - max(1, int(np.ceil(TAIL * N)))
    with np.errstate(invalid="ignore"):
        tail = np.abs(blk.y[:, k:] - blk.r[:, k:]).max(axis=(1, 2))
    scale = np.maximum(np.abs(blk.r).max(axis=(1, 2)), np.finfo(float).tiny)
    for i, s in enumerate(blk.status):
        if s == "ok" and not tail[i] <= band * scale[i]:
            blk.status[i] = "unsettled"
            blk.error[i] = f"max |e| over the last {N - k} samples is {tail[i]:.3g} > stable_band x max |r|"


def run_cases(plan: Plan, case_ids: FloatArray, params: FloatArray, *, one_by_one: bool = False) -> Any:
    """The rows of the cases ``case_ids`` (their parameter rows ``params``) as a ``pyarrow.Table``.

    The rows come out in the order of ``case_ids``; each depends only on its case (its variant's
    parameters and seed and its design), not on the other cases of the task. A design whose kind
    ``simulate_batch`` runs (``Kind.batch``: the fixed preview law, APC, MRAC) runs its cases in one
    batch call, the others one ``simulate`` per case; ``one_by_one=True`` runs every adaptive design
    case by case too (the reference route of the tests and benchmarks: the same rows to round-off).
    """
    import pyarrow as pa

    case_ids = np.asarray(case_ids, dtype=np.int64)
    params = np.asarray(params, dtype=float).reshape(case_ids.size, len(plan.columns))
    design_index, variant = np.divmod(case_ids, plan.variants)
    spec = plan.spec
    t = np.arange(plan.steps) * plan.dt
    cols: dict[str, list[Any]] = {}
    seeds = [plan.seed_of(v) for v in variant]  # once per case: the noise and the seed column
    parts = []
    for index in np.unique(design_index):
        sel = np.flatnonzero(design_index == index)
        rows = [plan.values(params[i]) for i in sel]
        blk = _Block(sel.size, plan)
        # a kind whose laws simulate_batch runs many at once, or case by case
        design = spec.designs[index]
        batched = design.batch and not (one_by_one and kinds.get(design.kind).batch_kernel is not None)
        run = _batched if batched else _adaptive
        run(plan, int(index), rows, variant[sel], [seeds[i] for i in sel], blk)
        with np.errstate(invalid="ignore", over="ignore"):
            mets = batch_metrics(t, blk.y, blk.r, blk.u, spec.metrics, spec.settling_band)
        _settled(blk, spec.stable_band)
        bad = np.array([s not in RAN for s in blk.status])
        for key in mets:
            mets[key] = np.where(bad, np.nan, mets[key])
        parts.append((sel, index, rows, blk, mets))
    order = np.concatenate([p[0] for p in parts])
    inverse = np.argsort(order, kind="stable")

    def gather(values: list[Any]) -> list[Any]:
        flat = [v for part in values for v in part]
        return [flat[i] for i in inverse]

    d = spec.designs
    cols["case_id"] = case_ids.tolist()
    cols["variant"] = variant.tolist()
    cols["design_index"] = design_index.tolist()
    cols["design"] = [d[i].label for i in design_index]
    names = {i: "output_feedback" if "estimator" in d[i].args else kinds.get(d[i].kind).name
             for i in np.unique(design_index).tolist()}
    cols["controller"] = [names[int(i)] for i in design_index]
    cols["seed"] = seeds
    for j, c in enumerate(plan.columns):
        cols[c] = params[:, j].tolist()
    for k in plan.axis_keys:
        cols[f"design.{k}"] = [d[i].axes.get(k, np.nan) for i in design_index]
    cols["gamma"] = gather([p[3].gamma.tolist() for p in parts])
    status = gather([p[3].status for p in parts])
    cols["status"] = status
    ran = [s not in ("design_failed", "failed") for s in status]
    cols["stable"] = [s == "ok" if r else None for s, r in zip(status, ran, strict=True)]
    grows = ("unstable", "diverged")
    cols["unstable"] = [s in grows if r else None for s, r in zip(status, ran, strict=True)]
    cols["closed_loop_radius"] = gather([p[3].radius.tolist() for p in parts])
    at = gather([p[3].at.tolist() for p in parts])
    cols["diverged_at"] = at
    cols["divergence_time"] = [a * plan.dt if a >= 0 else np.nan for a in at]
    for m in spec.metrics:
        cols[m] = gather([p[4][m].tolist() for p in parts])
    cols["error"] = gather([p[3].error for p in parts])
    for col in kind_columns(spec.designs):
        cols[col.name] = gather([p[3].extra[col.name].tolist() for p in parts])
    return pa.Table.from_pydict(cols, schema=row_schema(plan))
