"""A campaign laid out as cases: the variants, the designs, the seeds; the plant and signals of a case.

A *variant* is one draw of the uncertain parameters (one point of the grid
times one of ``samples`` draws); a *case* is a variant under one design.
Cases are numbered design-major, ``case_id = design_index * variants +
variant``, so that a task of consecutive cases runs one design on many
plants (one call of the batch kernel for a fixed design). Every random
number of a case comes from the campaign's seed and the case's variant
alone -- the draw of the parameters from ``seed`` (:func:`.unit_points`),
the noise from :meth:`Plan.seed_of` -- never from how the cases were split
into tasks or from the number of workers.
"""

from __future__ import annotations

import dataclasses
import itertools
import math
from dataclasses import dataclass
from typing import Any, cast

import numpy as np

from .. import kinds
from .._checks import expected
from .._limits import memory_limit, run_bytes
from .._validation import FloatArray
from ..errors import ConfigError, DesignError
from ..models import helicopter, helicopter_variants, servo_variants, servomechanism
from ..models.helicopter import HELICOPTER_PARAMETERS
from ..options import Variant
from ..simulation import NoiseSpec
from ..system import DiscreteSystem
from .distributions import unit_points
from .guards import check_steps, check_variants
from .spec import POSITIVE, CampaignSpec, DesignSpec

__all__ = ["Plan", "auto_task_size", "make_plan"]

#: the noise seed of a variant is this plus one for the state noise (the output noise has the seed)
STATE_NOISE_OFFSET = 2**32
#: ``[execution] task_size = "auto"``: the cases per task of a design of a kind the batch kernels run
#: (the fixed preview law, APC, MRAC). Its cases run in one batch-kernel call, and a task costs about
#: 8 ms on a Dask worker besides its cases (0.2 ms each on the servo): 2 to 4 % at this size, 14 % at
#: 256 (docs/benchmarks.md)
FIXED_TASK_CASES = 1024
#: ``task_size = "auto"`` for the other adaptive designs (the self-tuning controller: one simulate per
#: case, 0.1-0.5 ms a sample): about
#: this many samples per task, a few seconds, so that progress, load balance and a rerun after a lost
#: worker stay fine-grained
ADAPTIVE_TASK_SAMPLES = 20_000
#: the share of the memory limit (``PREVIEWCTL_MEMORY_LIMIT``) one task of a batch design may take
#: under ``task_size = "auto"``: two workers run a task each at once, beside the driver
TASK_MEMORY_SHARE = 0.5


def _horizon_of(design: DesignSpec) -> int:
    """The preview horizon a design asks for (0 where it gives none): the padding of its runs."""
    h = design.args.get("horizon", 0)
    return h if isinstance(h, int) and not isinstance(h, bool) and h > 0 else 0


def auto_task_size(design: DesignSpec, steps: int, nominal: DiscreteSystem) -> int:
    """Cases per task of ``design`` under ``[execution] task_size = "auto"``.

    A batch design: :data:`FIXED_TASK_CASES`, or fewer where one ``simulate_batch`` of that many runs
    of ``steps`` samples would take more than :data:`TASK_MEMORY_SHARE` of the memory limit (the
    estimate ``simulate_batch`` itself checks, :func:`previewctl._limits.run_bytes`): a long run
    gives smaller tasks, not tasks that fail. Another design: about :data:`ADAPTIVE_TASK_SAMPLES`
    samples a task.
    """
    if not design.batch:
        return max(1, ADAPTIVE_TASK_SAMPLES // max(1, steps))
    limit = memory_limit()
    if limit is None:
        return FIXED_TASK_CASES
    one = run_bytes(steps, n=nominal.n, m=nominal.m, p=nominal.p, l=nominal.l, horizon=_horizon_of(design))
    return int(max(1, min(FIXED_TASK_CASES, (TASK_MEMORY_SHARE * limit) // one)))


def _model(model: str, values: dict[str, float], variant: str) -> DiscreteSystem:
    """The built-in model with the parameters ``values`` (``hold_scale``: the hold lasts ``scale dt``)."""
    kw = dict(values)
    scale = kw.pop("hold_scale", 1.0)
    if model == "servo":
        dt = kw.pop("dt", 0.2)
        sysm = servomechanism(dt=dt * scale, **kw)
    elif model == "helicopter":
        dt = kw.pop("dt", 0.5)
        sysm = helicopter(
            variant=cast(Variant, variant),
            dt=dt * scale,
            params=dataclasses.replace(HELICOPTER_PARAMETERS, **kw),
        )
    else:
        from ..walking.cart_table import cart_table

        dt = kw.pop("dt", 0.005)
        sysm = cart_table(dt=dt * scale, **kw)
    if scale == 1.0:
        return sysm
    return DiscreteSystem(sysm.A, sysm.B, sysm.C, sysm.D, sysm.E, dt=dt)


@dataclass(frozen=True, eq=False)
class Plan:
    """Everything a worker needs to run cases (sent to the workers once; the parameters go with each task).

    Attributes
    ----------
    spec : CampaignSpec
    nominal : DiscreteSystem
        The design model.
    designs : tuple
        Per design: the design computed on the nominal model (``None`` for ``on = "plant"``).
    gammas : tuple of float or None
        The H-infinity level of each design (``"minimal"`` resolved on the nominal model).
    columns : tuple of str
        The uncertain parameters' column names, in the order of the parameter rows.
    variants : int
    steps : int
    axis_keys : tuple of str
        Every design axis (the ``design.<key>`` columns).
    """

    spec: CampaignSpec
    nominal: DiscreteSystem
    designs: tuple[Any, ...]
    gammas: tuple[float | None, ...]
    columns: tuple[str, ...]
    variants: int
    steps: int
    axis_keys: tuple[str, ...]

    @property
    def cases(self) -> int:
        return self.variants * len(self.spec.designs)

    @property
    def dt(self) -> float:
        return float(self.nominal.dt)

    def split(self, case_id: int) -> tuple[int, int]:
        """``(design_index, variant)`` of a case."""
        return divmod(int(case_id), self.variants)

    def seed_of(self, variant: int) -> int:
        """The noise seed of a variant: from the campaign's seed and the variant index only."""
        ss = np.random.SeedSequence(entropy=self.spec.seed, spawn_key=(int(variant),))
        return int(ss.generate_state(1)[0])

    def task_size(self, index: int) -> int:
        """Cases per task of design ``index``: ``[execution] task_size``, or by its kind for ``"auto"``
        (:func:`auto_task_size`: :data:`FIXED_TASK_CASES` while it fits the memory limit;
        :data:`ADAPTIVE_TASK_SAMPLES` samples for the adaptive kinds)."""
        if self.spec.task_size is not None:
            return self.spec.task_size
        return auto_task_size(self.spec.designs[index], self.steps, self.nominal)

    def values(self, row: FloatArray) -> dict[str, float]:
        """A parameter row as ``{column: value}``."""
        return {c: float(v) for c, v in zip(self.columns, row, strict=True)}

    # -- one case -----------------------------------------------------------------------
    def plant(self, values: dict[str, float]) -> DiscreteSystem:
        """The true plant of a variant."""
        ps = self.spec.plant
        if ps.model != "matrices":
            kw = dict(ps.fixed)
            kw.update({k[len("plant.") :]: v for k, v in values.items() if k.startswith("plant.")})
            return _model(ps.model, kw, ps.variant)
        mats = {k: np.array(v, dtype=float) for k, v in ps.matrices.items()}
        for p in ps.perturbations:
            for i, j in p.entries:
                delta = values[f"plant.{p.matrix}[{i},{j}]"]
                mats[p.matrix][i, j] = (
                    mats[p.matrix][i, j] * (1.0 + delta)
                    if p.mode == "relative"
                    else (mats[p.matrix][i, j] + delta)
                )
        make = DiscreteSystem.from_continuous if ps.continuous else DiscreteSystem
        return make(mats["A"], mats["B"], mats["C"], mats.get("D"), mats.get("E"), dt=ps.fixed["dt"])

    def plant_matrices(self, rows: list[dict[str, float]]) -> tuple[FloatArray, ...] | None:
        """The true plants of many variants as stacked matrices ``(A, B, C, D, E)``, built at once.

        For the built-in models with a vectorized constructor (the servo and the helicopter:
        :func:`~previewctl.models.servo_variants`, :func:`~previewctl.models.helicopter_variants`,
        one stacked zero-order hold, the numbers of :meth:`plant` for each variant); ``None`` for
        the others (the cart-table's matrices are a closed form, a user's are perturbed entry by
        entry), or when a variant cannot be built (then each case is built by :meth:`plant`, and
        a failure is its own row's).
        """
        ps = self.spec.plant
        if ps.model not in ("servo", "helicopter") or not rows:
            return None
        drawn = {k[len("plant.") :] for k in rows[0] if k.startswith("plant.")}
        given: dict[str, Any] = {k: float(v) for k, v in ps.fixed.items()}
        # a drawn parameter is a column of the parameter rows (the same keys in every row of a plan)
        given.update({k: np.array([v[f"plant.{k}"] for v in rows], dtype=float) for k in drawn})
        scale = given.pop("hold_scale", 1.0)
        # the hold lasts scale x dt; the controller samples at dt (as _model)
        given["dt"] = np.asarray(given.get("dt", 0.2 if ps.model == "servo" else 0.5)) * scale
        try:
            if ps.model == "servo":
                many = servo_variants(**given)
            else:
                many = helicopter_variants(variant=cast(Variant, ps.variant), **given)
        except (ValueError, TypeError):
            return None
        return many.A, many.B, many.C, many.D, many.E

    def reference(self, values: dict[str, float]) -> FloatArray:
        """The reference ``(N, p)`` of a variant."""
        ref = dict(self.spec.reference)
        ref.update({k[len("reference.") :]: v for k, v in values.items() if k.startswith("reference.")})
        t = np.arange(self.steps) * self.dt
        p = self.nominal.p
        if ref["kind"] == "step":
            r = np.where(t >= ref["time"] - 1e-9 * self.dt, ref["value"], 0.0)
        elif ref["kind"] == "ramp":
            r = np.maximum(t - ref["time"], 0.0) * ref["slope"]
        else:
            idx = np.searchsorted(np.asarray(ref["times"]) - 1e-9 * self.dt, t, side="right") - 1
            r = np.where(idx >= 0, np.asarray(ref["values"])[np.maximum(idx, 0)], 0.0)
        return np.repeat(r[:, None], p, axis=1)

    def noise(
        self, values: dict[str, float], variant: int, seed: int | None = None
    ) -> tuple[NoiseSpec | None, NoiseSpec | None]:
        """The output and state noise of a variant (seeded from :meth:`seed_of`, or ``seed`` if given)."""
        nz = dict(self.spec.noise)
        nz.update({k[len("noise.") :]: v for k, v in values.items() if k.startswith("noise.")})
        seed = self.seed_of(variant) if seed is None else seed
        out = NoiseSpec(std=nz["std"], seed=seed) if nz.get("std") else None
        state = (
            NoiseSpec(std=nz["state_std"], seed=seed + STATE_NOISE_OFFSET) if nz.get("state_std") else None
        )
        return out, state

    def disturbance(self, values: dict[str, float]) -> dict[str, FloatArray]:
        """The ``[disturbance]`` of a variant as the keyword of ``simulate`` it goes to.

        A step of ``value`` from the first sample at or after ``time`` (as a ``previewctl simulate``
        configuration's): ``{"input_disturbance": (N, m)}`` for ``kind = "input"``,
        ``{"disturbance": (N, l)}`` through ``E`` for ``"previewed"``; ``{}`` without the table.
        """
        if not self.spec.disturbance:
            return {}
        dist = dict(self.spec.disturbance)
        dist.update({k[len("disturbance.") :]: v for k, v in values.items() if k.startswith("disturbance.")})
        size = self.nominal.m if dist["kind"] == "input" else self.nominal.l
        series = np.zeros((self.steps, size))
        k = dist["time"] / self.dt  # a drawn time may fall past the run: then no step in it
        series[self.steps if not k < self.steps else max(0, math.ceil(k - 1e-9)) :] = dist["value"]
        return {"input_disturbance" if dist["kind"] == "input" else "disturbance": series}

    def exogenous(self, values: dict[str, float], variant: int, seed: int | None = None) -> dict[str, Any]:
        """The keywords of ``simulate`` for a case besides the plant, controller and reference: the
        steps, noise, disturbance, saturation and divergence bound."""
        ny, nx = self.noise(values, variant, seed)
        sat = self.spec.saturation
        return {
            "steps": self.steps,
            "noise": ny,
            "state_noise": nx,
            **self.disturbance(values),
            "u_min": sat.get("u_min"),
            "u_max": sat.get("u_max"),
            "divergence_bound": self.spec.divergence_bound,
        }

    def design(self, index: int, system: DiscreteSystem) -> Any:
        """Design ``index`` computed on ``system``: a :class:`~previewctl.DesignError` propagates."""
        return design_on(self.spec.designs[index], system)[0]


def design_on(d: DesignSpec, system: DiscreteSystem) -> tuple[Any, float | None]:
    """The controller ``d`` describes, designed on ``system``, and its gamma (``"minimal"`` resolved).

    The kind (:func:`previewctl.kinds.get`, which imports a user's kind by its path on a worker too)
    designs it; ``gamma = "minimal"`` is ``margin`` times the minimal gamma of the whole design bundle
    (:class:`~previewctl.design.PreviewSpec`: ``Qx`` and ``preview_disturbance`` included).
    """
    from ..design import PreviewSpec

    kind = kinds.get(d.kind)
    kw = dict(d.args)
    margin = kw.pop("margin", 1.1)
    table = kw.pop("estimator", None)
    if kw.get("gamma") == "minimal":
        kw["gamma"] = PreviewSpec.of(kw | {"margin": margin}).resolve_gamma(system)[0]
    est = None
    if table is not None:
        from ..estimator.table import parse_estimator

        est = parse_estimator(table, system, key=f"design ({d.label}).estimator")
    if est is not None and kind.takes_estimator:
        # the kind reads y itself (the self-tuning controller from outputs): the filter goes to its
        # design, as config.design_from_config does
        own = est.own_options(system, kind.name, key=f"design ({d.label}).estimator")
        return kind.design(system, **kw, **own), kw.get("gamma")
    ctrl = kind.design(system, **kw)
    if est is not None:  # read through a Kalman filter designed on the same model
        ctrl = kinds.get("output_feedback").design(ctrl, est.design(system), **est.wrap_options())
    return ctrl, kw.get("gamma")


def parameter_table(spec: CampaignSpec) -> tuple[tuple[str, ...], FloatArray]:
    """The uncertain parameters' columns and their values, one row per variant.

    Variant ``v = g * samples + s`` is grid point ``g`` (the grid parameters' product, the first one
    slowest) with draw ``s``; the draws are the same for every grid point.
    """
    unc = spec.uncertain
    grid = {k: d for k, d in unc.items() if d.is_grid}
    drawn = {k: d for k, d in unc.items() if not d.is_grid}
    U = unit_points(spec.samples, len(drawn), spec.seed, spec.sampling)
    draws = (
        np.column_stack([d.ppf(U[:, j]) for j, d in enumerate(drawn.values())])
        if drawn
        else np.zeros((spec.samples, 0))
    )
    points = list(itertools.product(*(d.grid_values for d in grid.values()))) or [()]
    rows = []
    for point in points:
        block = np.empty((spec.samples, len(unc)))
        for j, key in enumerate(unc):
            if key in grid:
                block[:, j] = point[list(grid).index(key)]
            else:
                block[:, j] = draws[:, list(drawn).index(key)]
        rows.append(block)
    return tuple(unc), np.vstack(rows)


def _check_drawn(spec: CampaignSpec, columns: tuple[str, ...], table: FloatArray) -> None:
    """Every drawn plant is physical: a bad value names the parameter, the variant and the value."""
    for j, col in enumerate(columns):
        key = col.split(".", 1)[1]
        if col.startswith("plant.") and key in POSITIVE:
            bad = np.flatnonzero(~(table[:, j] > 0))
            if bad.size:
                raise ConfigError(
                    f"{col}: variant {bad[0]} draws {table[bad[0], j]:g} ({bad.size} variants "
                    f"in all), and the plant needs {key} > 0; bound the distribution"
                )


def _check_disturbance(spec: CampaignSpec, nominal: DiscreteSystem) -> None:
    """The ``[disturbance]`` fits the plant: ``value`` a number or one per input (per column of ``E``)."""
    dist = spec.disturbance
    if not dist:
        return
    if dist["kind"] == "previewed" and nominal.l == 0:
        raise ConfigError(
            'disturbance.kind: "previewed" enters through E, and the plant has none '
            '(give plant.E, or use kind = "input")'
        )
    size, what = (
        (nominal.m, f"one per input, m = {nominal.m}")
        if dist["kind"] == "input"
        else (nominal.l, f"one per column of E, l = {nominal.l}")
    )
    value = dist.get("value")
    if isinstance(value, tuple) and len(value) != size:
        raise ConfigError(
            f"disturbance.value: expected a number or a list of {size} numbers ({what}), got {list(value)}"
        )


def _steps_of(spec: CampaignSpec, nominal: DiscreteSystem) -> int:
    """The samples of every run: ``simulation.steps``, or ``duration / dt + 1``."""
    return spec.steps if spec.steps is not None else round((spec.duration or 0.0) / nominal.dt) + 1


def _check_times(spec: CampaignSpec, nominal: DiscreteSystem) -> None:
    """A fixed ``reference.time`` or ``disturbance.time`` falls within the run, as in a ``previewctl
    simulate`` configuration (a step after the last sample would never act)."""
    steps = _steps_of(spec, nominal)
    end = (steps - 1) * nominal.dt
    for key, tab in (("reference", spec.reference), ("disturbance", spec.disturbance)):
        time = (tab or {}).get("time")
        if isinstance(time, (int, float)) and not time <= end * (1 + 1e-12):
            raise expected(f"{key}.time", f"a time within the run (0 to {end:g} s)", time)


def _check_task_memory(spec: CampaignSpec, nominal: DiscreteSystem, variants: int) -> None:
    """Every design's tasks fit the memory limit (:func:`.guards.check_steps`), before any design."""
    steps = _steps_of(spec, nominal)
    for d in spec.designs:
        size = min(spec.task_size or auto_task_size(d, steps, nominal), variants)
        check_steps(spec, steps, nominal.dt, n=nominal.n, m=nominal.m, p=nominal.p, l=nominal.l,
                    horizon=_horizon_of(d), cases_per_task=size, batch=d.batch)


def make_plan(spec: CampaignSpec) -> tuple[Plan, FloatArray]:
    """The plan of ``spec`` and its parameter table ``(variants, len(plan.columns))``.

    The designs on the nominal model are computed here, once; one that fails is a
    :class:`~previewctl.errors.ConfigError` naming the design (every case would fail).
    """
    variants = check_variants(spec)  # before anything is drawn
    columns, table = parameter_table(spec)
    _check_drawn(spec, columns, table)
    ps = spec.plant
    try:
        if ps.model == "matrices":
            mats = ps.matrices
            make = DiscreteSystem.from_continuous if ps.continuous else DiscreteSystem
            nominal = make(mats["A"], mats["B"], mats["C"], mats.get("D"), mats.get("E"), dt=ps.fixed["dt"])
        else:
            nominal = _model(ps.model, {**ps.fixed, **ps.nominal, "hold_scale": 1.0}, ps.variant)
    except ValueError as exc:
        raise ConfigError(f"plant: the design model cannot be built: {exc}") from None
    _check_disturbance(spec, nominal)
    _check_times(spec, nominal)
    _check_task_memory(spec, nominal, variants)
    designs: list[Any] = []
    gammas: list[float | None] = []
    for d in spec.designs:
        if d.on == "plant":
            designs.append(None)
            gammas.append(None)
            continue
        try:
            ctrl, gamma = design_on(d, nominal)
        except DesignError as exc:
            raise ConfigError(f"design {d.label!r}: no design on the nominal model: {exc}") from None
        except (ValueError, TypeError) as exc:
            raise ConfigError(f"design {d.label!r}: {exc}") from None
        designs.append(ctrl)
        gammas.append(gamma)
    steps = _steps_of(spec, nominal)
    axis_keys = tuple(dict.fromkeys(k for d in spec.designs for k in d.axes))
    plan = Plan(spec, nominal, tuple(designs), tuple(gammas), columns, table.shape[0], steps, axis_keys)
    return plan, table
