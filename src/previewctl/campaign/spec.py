"""The description of a robustness campaign (TOML or a dict): parsed and checked.

Everything is checked before anything runs: each error is a
:class:`~previewctl.errors.ConfigError` naming the table and key and what
was expected, and an unknown table or key is named with the closest known
one. ``docs/campaigns.md`` describes every key; ``examples/campaign_*.toml``
use most of them.

.. code-block:: toml

    [campaign]
    seed = 2026
    samples = 500                 # plant variants per grid point
    sampling = "lhs"              # or "random" (i.i.d.)

    [plant]
    model = "servo"               # "servo", "helicopter", "cart_table" or matrices A, B, C, dt
    stiffness = { dist = "uniform", low = 0.8, high = 1.7 }
    inertia_load = { dist = "lognormal", median = 1.0, sigma = 0.2 }

    [[design]]
    name = "hinf"
    kind = "preview"              # "preview", "apc", "self_tuning", "mrac" or "package.module:KIND"
    Q = 20
    R = 1
    horizon = 7
    gamma = "minimal"

    [reference]
    kind = "step"
    time = 5.0

    [simulation]
    duration = 30.0

    [metrics]
    names = ["iae", "overshoot_pct", "settling_time", "max_abs_u"]
"""

from __future__ import annotations

import dataclasses
import functools
import hashlib
import itertools
import json
from collections.abc import Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Literal

from .._checks import boolean, choice, expected, integer, is_number, number, numbers, required, table
from ..errors import ConfigError
from ..models.helicopter import HelicopterParameters
from ..options import Variant
from .distributions import Distribution, Sampling, parse_distribution
from .metrics import METRICS, kind_columns

__all__ = [
    "CampaignSpec",
    "DesignSpec",
    "PlantSpec",
    "load_campaign",
    "parse_campaign",
]

#: the controllers a campaign compares
#: the model a design is computed on: the nominal design model, or each case's true plant (an oracle)
DesignOn = Literal["nominal", "plant"]
#: the built-in models a campaign's plant can name (else: matrices A, B, C)
PlantModel = Literal["servo", "helicopter", "cart_table"]

TABLES: tuple[str, ...] = (
    "campaign",
    "plant",
    "nominal",
    "design",
    "reference",
    "simulation",
    "disturbance",
    "noise",
    "saturation",
    "metrics",
    "execution",
)
CAMPAIGN_KEYS = ("name", "seed", "samples", "sampling")
SERVO_KEYS = ("dt", "stiffness", "inertia_motor", "inertia_load", "input_gain")
HELICOPTER_KEYS = ("dt", *(f.name for f in dataclasses.fields(HelicopterParameters)))
CART_KEYS = ("dt", "zc", "g")
#: the physical parameters of each built-in model (``hold_scale`` for all: the plant's hold interval
#: is ``hold_scale * dt`` while the controller runs at ``dt``, a timing mismatch)
MODEL_KEYS: dict[str, tuple[str, ...]] = {
    "servo": (*SERVO_KEYS, "hold_scale"),
    "helicopter": (*HELICOPTER_KEYS, "hold_scale"),
    "cart_table": (*CART_KEYS, "hold_scale"),
}
#: parameters that must stay positive for the model to be physical
POSITIVE: frozenset[str] = frozenset(
    {
        "dt",
        "stiffness",
        "inertia_motor",
        "inertia_load",
        "J_p",
        "J_y",
        "m",
        "g",
        "zc",
        "hold_scale",
    }
)
MATRIX_KEYS = ("A", "B", "C", "D", "E", "dt", "continuous", "perturbation")
PERTURBATION_KEYS = (
    "matrix",
    "entries",
    "mode",
    "dist",
    "low",
    "high",
    "mean",
    "std",
    "median",
    "sigma",
    "values",
    "weights",
)
REFERENCE_KEYS: dict[str, tuple[str, ...]] = {
    "step": ("kind", "value", "time"),
    "ramp": ("kind", "slope", "time"),
    "setpoints": ("kind", "times", "values"),
}
SIMULATION_KEYS = ("duration", "steps", "divergence_bound", "stable_band")
#: the keys of [disturbance], as in a ``previewctl simulate`` configuration: a step of ``value`` from
#: ``time`` on, at the plant input (``kind = "input"``, one per input) or through E (``"previewed"``)
DISTURBANCE_KEYS = ("kind", "value", "time")
DISTURBANCE_KINDS: tuple[str, ...] = ("input", "previewed")
#: the version of the rows' columns, hashed into the fingerprint: a store of rows of another version is
#: another campaign (version 2: the disturbance, closed_loop_radius and unstable columns, the "unstable"
#: status, divergence_bound = "auto" by default)
ROWS_VERSION = 2
NOISE_KEYS = ("std", "state_std")
SATURATION_KEYS = ("u_min", "u_max")
METRICS_KEYS = ("names", "worst", "settling_band")
EXECUTION_KEYS = ("task_size",)


@dataclass(frozen=True)
class Perturbation:
    """Element-wise perturbations of one matrix: each chosen entry gets its own draw of ``dist``.

    ``mode = "relative"`` gives ``M[i, j] (1 + delta)``, ``"absolute"`` ``M[i, j] + delta``.
    """

    matrix: str
    entries: tuple[tuple[int, int], ...]
    mode: str
    dist: Distribution


@dataclass(frozen=True, eq=False)
class PlantSpec:
    """The parametrized plant.

    Attributes
    ----------
    model : {"servo", "helicopter", "cart_table", "matrices"}
    fixed : dict
        Fixed parameters (numbers), shared by the plants and the design model.
    uncertain : dict of str to Distribution
        The drawn and gridded parameters (by key, e.g. ``"stiffness"``, ``"A[0,1]"``).
    nominal : dict
        The design model's values that differ from the model's defaults and ``fixed``.
    matrices : dict
        ``A, B, C`` (``D, E``) as nested lists (matrices only).
    perturbations : tuple of Perturbation
    variant : str
        The helicopter's input-matrix reading.
    continuous : bool
        The matrices are continuous-time (zero-order hold at ``dt``).
    """

    model: str
    fixed: dict[str, float]
    uncertain: dict[str, Distribution]
    nominal: dict[str, float]
    matrices: dict[str, Any]
    perturbations: tuple[Perturbation, ...]
    variant: str = "printed"
    continuous: bool = False


@dataclass(frozen=True, eq=False)
class DesignSpec:
    """One controller to compare (one point of a ``[design.axes]`` grid).

    Attributes
    ----------
    label : str
        ``name``, with the axis values for a grid point: ``"apc[Gamma=0.1]"``.
    kind : str
        The controller kind as given: a name or an import path (:func:`previewctl.kinds.get` resolves it,
        on a Dask worker too).
    on : {"nominal", "plant"}
    args : dict
        The keywords of the design function (``Q, R, horizon, gamma, form, Gamma`` and ``options``),
        and ``estimator``: an ``[estimator]`` table (docs/cli.md) the law is read through;
        ``gamma`` may be ``"minimal"`` (times ``margin``, found by :func:`~previewctl.minimal_gamma`).
    axes : dict
        This point's axis values (empty without ``[design.axes]``).
    """

    label: str
    kind: str
    on: str
    args: dict[str, Any]
    axes: dict[str, float]

    @property
    def batch(self) -> bool:
        """A fixed linear law that one ``simulate_batch`` runs for many cases (its kind's ``batch``,
        and no estimator in front of it)."""
        from .. import kinds

        return kinds.get(self.kind).batch and "estimator" not in self.args


@dataclass(frozen=True, eq=False)
class CampaignSpec:
    """A checked campaign description (see the module docstring and ``docs/campaigns.md``)."""

    name: str
    seed: int
    samples: int
    sampling: str
    plant: PlantSpec
    designs: tuple[DesignSpec, ...]
    reference: dict[str, Any]
    reference_uncertain: dict[str, Distribution]
    duration: float | None
    steps: int | None
    divergence_bound: float | Literal["auto"]
    stable_band: float
    noise: dict[str, Any]
    noise_uncertain: dict[str, Distribution]
    saturation: dict[str, Any]
    metrics: tuple[str, ...]
    worst: int
    settling_band: float
    task_size: int | None
    raw: dict[str, Any]
    disturbance: dict[str, Any] = dataclasses.field(default_factory=dict)
    disturbance_uncertain: dict[str, Distribution] = dataclasses.field(default_factory=dict)

    @functools.cached_property
    def fingerprint(self) -> str:
        """A hash of what decides the cases' results (not ``[execution]`` or the report's ``worst``);
        computed once (every task's rows carry it)."""
        keep = {k: v for k, v in self.raw.items() if k != "execution"}
        if "metrics" in keep:
            keep["metrics"] = {k: v for k, v in keep["metrics"].items() if k != "worst"}
        keep["previewctl.rows"] = ROWS_VERSION
        text = json.dumps(keep, sort_keys=True, default=str)
        return hashlib.sha256(text.encode()).hexdigest()[:16]

    @property
    def uncertain(self) -> dict[str, Distribution]:
        """Every drawn or gridded parameter by its column name (``plant.``, ``reference.``, ``noise.``)."""
        out = {f"plant.{k}": d for k, d in self.plant.uncertain.items()}
        out.update({f"reference.{k}": d for k, d in self.reference_uncertain.items()})
        out.update({f"disturbance.{k}": d for k, d in self.disturbance_uncertain.items()})
        out.update({f"noise.{k}": d for k, d in self.noise_uncertain.items()})
        return out


# -- the plant ------------------------------------------------------------------------
def _entries(key: str, raw: Any, shape: tuple[int, int], values: Any) -> tuple[tuple[int, int], ...]:
    rows, cols = shape
    if raw in (None, "nonzero"):
        return tuple((i, j) for i in range(rows) for j in range(cols) if values[i][j] != 0)
    if raw == "all":
        return tuple((i, j) for i in range(rows) for j in range(cols))
    what = '"nonzero", "all" or a list of [row, column] pairs'
    if not isinstance(raw, list) or not raw:
        raise expected(key, what, raw)
    out = []
    for pair in raw:
        if (
            not isinstance(pair, list)
            or len(pair) != 2
            or not all(isinstance(v, int) for v in pair)
            or not (0 <= pair[0] < rows and 0 <= pair[1] < cols)
        ):
            raise expected(key, f"{what} inside the {rows} x {cols} matrix", pair)
        out.append((pair[0], pair[1]))
    return tuple(out)


def _matrix(key: str, raw: Any) -> list[list[float]]:
    if is_number(raw):
        return [[float(raw)]]
    if isinstance(raw, list) and raw and all(is_number(v) for v in raw):
        return [[float(v)] for v in raw] if key.endswith(("B", "E")) else [[float(v) for v in raw]]
    if (
        isinstance(raw, list)
        and raw
        and all(isinstance(r, list) and r and all(is_number(v) for v in r) for r in raw)
        and len({len(r) for r in raw}) == 1
    ):
        return [[float(v) for v in r] for r in raw]
    raise expected(key, "a number, a list of numbers or a matrix (a list of rows of equal length)", raw)


def _matrices_plant(raw: dict[str, Any]) -> PlantSpec:
    table("plant", raw, MATRIX_KEYS, "a plant given by matrices")
    mats: dict[str, Any] = {k: _matrix(f"plant.{k}", raw[k]) for k in ("A", "B", "C", "D", "E") if k in raw}
    for k in ("A", "B", "C"):
        if k not in mats:
            raise ConfigError(
                f"plant.{k}: required (a plant given by matrices needs A, B, C and dt; "
                'or give model = "servo", "helicopter" or "cart_table")'
            )
    dt = number("plant.dt", required("plant", raw, "dt", "the sampling time in s"), positive=True)
    continuous = boolean("plant.continuous", raw.get("continuous", False))
    perts, uncertain = [], {}
    items = raw.get("perturbation", [])
    if isinstance(items, dict):
        items = [items]
    if not isinstance(items, list):
        raise expected("plant.perturbation", "[[plant.perturbation]] tables", items)
    for i, item in enumerate(items):
        key = f"plant.perturbation[{i}]"
        table(key, item, PERTURBATION_KEYS, "a perturbation")
        name = choice(f"{key}.matrix", required(key, item, "matrix", "A, B, C, D or E"), tuple(mats))
        values = mats[name]
        entries = _entries(f"{key}.entries", item.get("entries"), (len(values), len(values[0])), values)
        mode = choice(f"{key}.mode", item.get("mode", "relative"), ("relative", "absolute"))
        dist = parse_distribution(
            key, {k: v for k, v in item.items() if k not in ("matrix", "entries", "mode")}
        )
        if not isinstance(dist, Distribution) or dist.is_grid:
            raise ConfigError(f"{key}: expected a drawn distribution (uniform, normal, lognormal, discrete)")
        perts.append(Perturbation(name, entries, mode, dist))
        for r, c in entries:
            col = f"{name}[{r},{c}]"
            if col in uncertain:
                raise ConfigError(f"{key}: the entry {col} is already perturbed by an earlier perturbation")
            uncertain[col] = dist
    return PlantSpec("matrices", {"dt": dt}, uncertain, {}, mats, tuple(perts), continuous=continuous)


def _plant(raw: Any, nominal: Any) -> PlantSpec:
    if not isinstance(raw, dict):
        raise expected("plant", "a table [plant]", raw)
    if "model" not in raw:
        if any(k in raw for k in ("A", "B", "C")):
            if nominal is not None:
                raise ConfigError(
                    "nominal: a plant given by matrices has its design model in plant.A, B, C "
                    "(the unperturbed matrices); remove [nominal]"
                )
            return _matrices_plant(raw)
        raise ConfigError(
            'plant: give model = "servo", "helicopter" or "cart_table", or the matrices A, B, C and dt'
        )
    model = choice("plant.model", raw["model"], PlantModel)
    keys = MODEL_KEYS[model]
    extra = ("variant",) if model == "helicopter" else ()
    table("plant", raw, ("model", *extra, *keys), f'a model = "{model}" plant')
    variant = choice("plant.variant", raw.get("variant", "printed"), Variant) if extra else "printed"
    fixed, uncertain = {}, {}
    for key in keys:
        if key in raw:
            value = parse_distribution(f"plant.{key}", raw[key])
            if isinstance(value, Distribution):
                uncertain[key] = value
            else:
                fixed[key] = _physical(f"plant.{key}", key, value)
    if "dt" in uncertain:
        raise ConfigError(
            "plant.dt: the sampling time is the controller's and cannot be uncertain; "
            "give hold_scale a distribution for a timing mismatch"
        )
    nom = {}
    if nominal is not None:
        table(
            "nominal",
            nominal,
            tuple(k for k in keys if k not in ("dt", "hold_scale")),
            f"the design model of a {model} plant",
        )
        nom = {k: _physical(f"nominal.{k}", k, number(f"nominal.{k}", v)) for k, v in nominal.items()}
    if model == "cart_table" and "zc" not in fixed and "zc" not in uncertain and "zc" not in nom:
        raise ConfigError("plant.zc: required (the CoM height in m of the cart-table, e.g. 0.814)")
    return PlantSpec(model, fixed, uncertain, nom, {}, (), variant=variant)


def _physical(key: str, name: str, value: float) -> float:
    if name in POSITIVE and not value > 0:
        raise expected(key, "a positive number (a physical plant)", value)
    if name == "input_gain" and value == 0:
        raise expected(key, "a non-zero number", value)
    return value


# -- the designs ----------------------------------------------------------------------
#: the [[design]] keys of every kind; the rest come from the kind's declaration (previewctl.kinds)
GENERIC_KEYS = ("name", "kind", "on", "options", "axes", "estimator")
#: the design-bundle keys an axis may sweep (and any numeric option of the kind)
BUNDLE_AXES = ("Q", "R", "horizon", "gamma", "margin")


def _weight(key: str, value: Any) -> Any:
    if is_number(value):
        return float(value)
    if isinstance(value, list) and value:
        return value  # a diagonal or a matrix: the design checks its size against the plant
    raise expected(key, "a number, a list (the diagonal) or a matrix", value)


def _bundle_value(key: str, name: str, value: Any) -> Any:
    """A design-bundle key's value (:class:`~previewctl.design.PreviewSpec`'s fields and ``margin``)."""
    if name in ("Q", "R", "Qx"):
        return _weight(key, value)
    if name == "horizon":
        return integer(key, value)
    if name == "gamma":
        if value == "minimal":
            return value
        return number(key, value, positive=True)
    if name == "margin":
        value = number(key, value)
        if value <= 1:
            raise expected(key, "a number > 1 (gamma = margin x the minimal gamma)", value)
        return value
    if name == "form":
        return choice(key, value, ("integral", "plain"))
    if name == "method":
        return choice(key, value, ("structured", "augmented"))
    if name == "preview_disturbance":
        return boolean(key, value)
    raise AssertionError(name)  # pragma: no cover - the caller checks the keys


def _kind_keys(kind: Any) -> tuple[str, ...]:
    """The keys of a [[design]] of ``kind`` besides the generic ones: its bundle (with ``margin`` when
    it takes gamma) and its options (either here or in the ``options`` table)."""
    bundle = tuple(kind.bundle) + (("margin",) if "gamma" in kind.bundle else ())
    return (*bundle, *kind.toml_options())


def _value(kind: Any, key: str, name: str, value: Any) -> Any:
    if name in kind.bundle or name == "margin":
        return _bundle_value(key, name, value)
    return kind.option(name).parse(key, value)


def _designs(raw: Any) -> tuple[DesignSpec, ...]:
    from .. import kinds

    if isinstance(raw, dict):
        raw = [raw]
    if not isinstance(raw, list) or not raw:
        raise ConfigError("design: expected one or more [[design]] tables (the controllers to compare)")
    out: list[DesignSpec] = []
    for i, item in enumerate(raw):
        key = f"design[{i}]"
        if not isinstance(item, dict):
            raise expected(key, "a [[design]] table", item)
        given = required(key, item, "kind", f"{', '.join(kinds.names())} or an import path")
        kind = kinds.get(given, key=f"{key}.kind")
        if kind.wraps:
            raise ConfigError(f'{key}.kind: "{kind.name}" wraps another design; give that design\'s kind')
        allowed = _kind_keys(kind)
        name = item.get("name", kind.name)
        if not isinstance(name, str) or not name:
            raise expected(f"{key}.name", "a non-empty string", name)
        key = f"design[{i}] ({name})"
        for k in item:
            if k in (*kinds.BUNDLE, "margin") and k not in allowed:
                raise ConfigError(f"{key}.{k}: a {kind.name} design does not take {k}; it takes "
                                  + ", ".join(allowed))
        table(f"design[{i}]", item, (*GENERIC_KEYS, *allowed), f"a {kind.name} [[design]] table")
        on = choice(f"{key}.on", item.get("on", "nominal"), DesignOn)
        options = item.get("options", {})
        if not isinstance(options, dict):
            raise expected(f"{key}.options", "a table of the design function's keywords", options)
        table(f"{key}.options", options, allowed, f"a {kind.name} design's options")
        both = sorted(set(options) & set(item))
        if both:
            raise ConfigError(f"{key}.options.{both[0]}: given twice (here and in the [[design]] table)")
        merged = {k: v for k, v in item.items() if k not in GENERIC_KEYS} | options
        estimator = item.get("estimator")
        if estimator is not None:  # the law read through a Kalman filter: checked on the model in the plan
            from ..estimator.table import ESTIMATOR_KEYS

            if not kind.reads_state:
                raise ConfigError(f"{key}.estimator: a {kind.name} design does not read the state")
            table(f"{key}.estimator", estimator, ESTIMATOR_KEYS, "an estimator table")
        for k in ("Q", "R", "horizon"):
            if k in kind.bundle:
                required(key, merged, k, f"a {kind.name} design needs {k}")
        for o in kind.options:
            if o.default is kinds.REQUIRED:
                required(key, merged, o.name, f"a {kind.name} design needs {o.name}: {o.doc}")
        args = {k: _value(kind, f"{key}.{k}", k, v) for k, v in merged.items()}
        margin = args.pop("margin", 1.1)
        if "margin" in merged and args.get("gamma") != "minimal":
            raise ConfigError(
                f'{key}.margin: only with gamma = "minimal" (gamma = margin x the minimal gamma)'
            )
        if "gamma" in kind.bundle:
            args["margin"] = margin
        axes_raw = item.get("axes", {})
        axis_keys = tuple(k for k in allowed if k in BUNDLE_AXES or k not in kind.bundle)
        table(f"{key}.axes", axes_raw, axis_keys, f"the axes of a {kind.name} design")
        for k, vals in axes_raw.items():
            if not isinstance(vals, list) or not vals or not all(is_number(v) for v in vals):
                raise expected(f"{key}.axes.{k}", "a non-empty list of numbers", vals)
        axes = {k: [_value(kind, f"{key}.axes.{k}", k, v) for v in vals] for k, vals in axes_raw.items()}
        for point in itertools.product(*axes.values()) if axes else [()]:
            values = dict(zip(axes, point, strict=True))
            label = (
                name if not values else name + "[" + ",".join(f"{k}={v:g}" for k, v in values.items()) + "]"
            )
            a = dict(args)
            a.update(values)
            if estimator is not None:
                a["estimator"] = dict(estimator)
            out.append(DesignSpec(label, given, on, a, {k: float(v) for k, v in values.items()}))
    labels = [d.label for d in out]
    dup = sorted({x for x in labels if labels.count(x) > 1})
    if dup:
        raise ConfigError(f"design: the names must differ, {dup[0]!r} is given twice (give each a name)")
    kind_columns(out)  # the kinds' own columns: checked here, before anything runs
    return tuple(out)


# -- signals, metrics, execution --------------------------------------------------------
def _reference(raw: Any) -> tuple[dict[str, Any], dict[str, Distribution]]:
    if not isinstance(raw, dict):
        raise expected("reference", "a table [reference]", raw)
    kind = choice(
        "reference.kind",
        required("reference", raw, "kind", '"step", "ramp" or "setpoints"'),
        tuple(REFERENCE_KEYS),
    )
    table("reference", raw, REFERENCE_KEYS[kind], f'a kind = "{kind}" reference')
    fixed: dict[str, Any] = {"kind": kind}
    uncertain: dict[str, Distribution] = {}
    if kind == "setpoints":
        times = numbers("reference.times", required("reference", raw, "times", "the set-point times in s"))
        values = numbers("reference.values", required("reference", raw, "values", "the set-point values"))
        if len(times) != len(values) or any(b <= a for a, b in itertools.pairwise(times)):
            raise ConfigError(
                "reference: expected as many values as times, the times increasing; got "
                f"{len(times)} times and {len(values)} values"
            )
        fixed.update(times=times, values=values)
        return fixed, uncertain
    defaults = {"value": 1.0, "slope": 1.0, "time": 0.0}
    for key in REFERENCE_KEYS[kind][1:]:
        value = parse_distribution(f"reference.{key}", raw.get(key, defaults[key]))
        if isinstance(value, Distribution):
            uncertain[key] = value
        else:
            fixed[key] = value
    if fixed.get("time", 0.0) < 0:
        raise expected("reference.time", "a non-negative number", fixed["time"])
    return fixed, uncertain


def _disturbance(raw: Any) -> tuple[dict[str, Any], dict[str, Distribution]]:
    """``[disturbance]``: the keys and meaning of a ``previewctl simulate`` configuration's; a scalar
    ``value`` and the ``time`` may be distributions (``disturbance.value``, ``disturbance.time``)."""
    table("disturbance", raw, DISTURBANCE_KEYS)
    kind = choice("disturbance.kind", raw.get("kind", "input"), DISTURBANCE_KINDS)
    what = "the step, one per input" if kind == "input" else "the step, one per column of E"
    value = required("disturbance", raw, "value", what)
    fixed: dict[str, Any] = {"kind": kind}
    uncertain: dict[str, Distribution] = {}
    if isinstance(value, list):
        fixed["value"] = numbers("disturbance.value", value)
    else:
        parsed = parse_distribution("disturbance.value", value)
        if isinstance(parsed, Distribution):
            uncertain["value"] = parsed
        else:
            fixed["value"] = parsed
    time = parse_distribution("disturbance.time", raw.get("time", 0.0))
    if isinstance(time, Distribution):
        if time.support[0] < 0:
            raise ConfigError(
                f"disturbance.time: a time must stay >= 0; the {time.name} distribution reaches "
                f"{time.support[0]:g}"
            )
        uncertain["time"] = time
    else:
        fixed["time"] = number("disturbance.time", time, minimum=0)
    return fixed, uncertain


def _bound(raw: Any) -> float | Literal["auto"]:
    """``simulation.divergence_bound``: ``"auto"`` (the library's rule) or a positive number."""
    if raw == "auto":
        return "auto"
    if not is_number(raw) or not raw > 0:
        raise expected("simulation.divergence_bound", '"auto" or a positive number', raw)
    return float(raw)


def _noise(raw: Any) -> tuple[dict[str, Any], dict[str, Distribution]]:
    table("noise", raw, NOISE_KEYS)
    fixed, uncertain = {}, {}
    for key, value in raw.items():
        parsed = parse_distribution(f"noise.{key}", value)
        if isinstance(parsed, Distribution):
            if parsed.support[0] < 0:
                raise ConfigError(
                    f"noise.{key}: a standard deviation must stay >= 0; the {parsed.name} "
                    f"distribution reaches {parsed.support[0]:g}"
                )
            uncertain[key] = parsed
        else:
            fixed[key] = number(f"noise.{key}", parsed, minimum=0)
    return fixed, uncertain


def _saturation(raw: Any) -> dict[str, Any]:
    table("saturation", raw, SATURATION_KEYS)
    out: dict[str, Any] = {}
    for key, value in raw.items():
        out[key] = (
            number(f"saturation.{key}", value)
            if is_number(value)
            else list(numbers(f"saturation.{key}", value))
        )
    if is_number(out.get("u_min")) and is_number(out.get("u_max")) and out["u_min"] >= out["u_max"]:
        raise ConfigError(f"saturation: expected u_min < u_max, got {out['u_min']:g} and {out['u_max']:g}")
    return out


def parse_campaign(raw: Mapping[str, Any]) -> CampaignSpec:
    """Check a campaign description (the dict of a TOML file) and return its :class:`CampaignSpec`.

    Raises
    ------
    ConfigError
        A missing, unknown or ill-typed table or key (named, with the closest known name).
    """
    raw = dict(raw)
    for name in raw:
        if name not in TABLES:
            from ..options import unknown

            raise ConfigError(
                unknown("table ", name, TABLES, brackets=True)
                + "; a campaign has the tables "
                + ", ".join(f"[{t}]" for t in TABLES)
            )
    camp = table("campaign", raw.get("campaign", {}), CAMPAIGN_KEYS)
    seed = integer("campaign.seed", camp.get("seed", 0))
    samples = integer("campaign.samples", camp.get("samples", 1), minimum=1)
    sampling: Sampling = choice(
        "campaign.sampling",
        camp.get("sampling", "random"),  # type: ignore[assignment]
        Sampling,
    )
    name = camp.get("name", "campaign")
    if not isinstance(name, str):
        raise expected("campaign.name", "a string", name)
    plant = _plant(required("campaign", raw, "plant", "the [plant] table"), raw.get("nominal"))
    designs = _designs(required("campaign", raw, "design", "one or more [[design]] tables"))
    ref, ref_unc = _reference(required("campaign", raw, "reference", "the [reference] table"))
    sim = table(
        "simulation", required("campaign", raw, "simulation", "the [simulation] table"), SIMULATION_KEYS
    )
    if ("duration" in sim) == ("steps" in sim):
        raise ConfigError("simulation: give exactly one of duration (s) and steps")
    duration = number("simulation.duration", sim["duration"], positive=True) if "duration" in sim else None
    steps = integer("simulation.steps", sim["steps"], minimum=2) if "steps" in sim else None
    bound = _bound(sim.get("divergence_bound", "auto"))
    stable_band = number("simulation.stable_band", sim.get("stable_band", 0.1), positive=True)
    dist, dist_unc = _disturbance(raw["disturbance"]) if "disturbance" in raw else ({}, {})
    noise, noise_unc = _noise(raw.get("noise", {}))
    saturation = _saturation(raw.get("saturation", {}))
    met = table("metrics", raw.get("metrics", {}), METRICS_KEYS)
    names = met.get("names", ["iae", "ise", "overshoot_pct", "settling_time", "max_abs_u"])
    if not isinstance(names, list) or not names or not all(isinstance(n, str) for n in names):
        raise expected("metrics.names", "a non-empty list of metric names", names)
    for i, n in enumerate(names):
        choice(f"metrics.names[{i}]", n, tuple(METRICS))
    band = number("metrics.settling_band", met.get("settling_band", 0.02), positive=True)
    if band >= 1:
        raise expected("metrics.settling_band", "a fraction in (0, 1)", band)
    ex = table("execution", raw.get("execution", {}), EXECUTION_KEYS)
    spec = CampaignSpec(
        name=name,
        seed=seed,
        samples=samples,
        sampling=sampling,
        plant=plant,
        designs=designs,
        reference=ref,
        reference_uncertain=ref_unc,
        duration=duration,
        steps=steps,
        divergence_bound=bound,
        stable_band=stable_band,
        noise=noise,
        noise_uncertain=noise_unc,
        saturation=saturation,
        metrics=tuple(dict.fromkeys(names)),
        worst=integer("metrics.worst", met.get("worst", 3)),
        settling_band=band,
        task_size=_task_size(ex.get("task_size", "auto")),
        raw=raw,
        disturbance=dist,
        disturbance_uncertain=dist_unc,
    )
    _check_physical(spec)
    return spec


def _task_size(raw: Any) -> int | None:
    """``execution.task_size``: cases per task, or ``"auto"`` (``None``: by design kind, see ``plan``)."""
    if raw == "auto":
        return None
    if isinstance(raw, bool) or not isinstance(raw, int) or raw < 1:
        raise expected("execution.task_size", '"auto" or an integer >= 1', raw)
    return raw


def _check_physical(spec: CampaignSpec) -> None:
    """A distribution whose support leaves the physical range is refused before anything is drawn."""
    for key, dist in spec.plant.uncertain.items():
        lo, _ = dist.support
        if key in POSITIVE and lo <= 0 and dist.name != "lognormal":  # a lognormal is > 0
            fix = (
                "bound it (uniform low > 0, a truncated normal with low > 0) or use a lognormal"
                if dist.name in ("uniform", "normal")
                else "remove the non-positive values"
            )
            raise ConfigError(
                f"plant.{key}: the {dist.name} distribution reaches {lo:g}, and the "
                f"{spec.plant.model} needs {key} > 0 (a physical plant); {fix}"
            )
        if key == "input_gain" and dist.support[0] <= 0 <= dist.support[1]:
            raise ConfigError(
                f"plant.input_gain: the {dist.name} distribution reaches 0 (an input with no "
                "effect); keep its support on one side of 0"
            )


def load_campaign(path: str | Path) -> CampaignSpec:
    """Read and check a campaign TOML file.

    Raises
    ------
    ConfigError
        The file is not valid TOML (with the parser's line and column) or the description is bad.
    """
    from .._atomic import read_toml  # one reader for every input file (docs/reliability.md)

    return parse_campaign(read_toml(Path(path)))
