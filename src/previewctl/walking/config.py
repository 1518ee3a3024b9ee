"""The TOML configuration of ``previewctl walk``: parsed, checked, turned into a walk.

Every table and key is optional; what is missing takes the default of the
library (Kajita et al. 2003's robot and controller, a six-step straight walk).
Unknown tables and keys are rejected with a message that names them.

.. code-block:: toml

    [robot]
    zc = 0.814            # CoM height of the model (m)
    zc_true = 0.814       # CoM height of the simulated robot (m), for a mismatch run
    g = 9.80665           # gravity (m/s^2)
    foot_length = 0.24    # footprint (m)
    foot_width = 0.14

    [controller]
    dt = 0.005            # sampling time (s)
    preview = 1.6         # preview length (s)
    Q = 1.0               # weight of the ZMP error
    R = 1e-6              # weight of the jerk increment
    # gamma = 2.0         # H-infinity level (omit for LQ)
    start = "rest"        # or "positional"

    [timing]
    single = 0.8          # s
    double = 0.2
    initial = 1.0
    final = 1.5
    transfer = "cubic"    # or "linear", "constant"

    [walk]                # a straight walk, unless [[footsteps]] are given
    n_steps = 6
    stride = 0.3
    width = 0.2
    first = "right"

    # [[footsteps]]       # or an explicit plan: at least three, alternating sides
    # x = 0.0
    # y = -0.1
    # side = "right"
    # yaw = 0.0
"""

from __future__ import annotations

import math
import sys
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from .._atomic import load_toml
from .._limits import check_memory, walk_bytes
from ..errors import ConfigError, DesignError
from ..options import Side, Start, Transfer, check_option, unknown
from .cart_table import GRAVITY, check_height, check_sampling
from .footsteps import Footprint, Footstep, FootstepPlan, StepTiming, straight_walk
from .generator import WalkResult, generate_walk, preview_horizon

__all__ = ["ConfigError", "WalkConfig", "load_config", "parse_config"]


# the schema: table -> key -> kind ("number", "int", or an option alias of previewctl.options)
_SCHEMA: dict[str, dict[str, Any]] = {
    "robot": {"zc": "number", "zc_true": "number", "g": "number", "foot_length": "number",
              "foot_width": "number"},
    "controller": {"dt": "number", "preview": "number", "Q": "number", "R": "number", "gamma": "number",
                   "start": Start},
    "timing": {"single": "number", "double": "number", "initial": "number", "final": "number",
               "transfer": Transfer},
    "walk": {"n_steps": "int", "stride": "number", "width": "number", "first": Side},
}
_FOOTSTEP_KEYS: dict[str, Any] = {"x": "number", "y": "number", "side": Side, "yaw": "number"}


@dataclass(frozen=True, eq=False)
class WalkConfig:
    """A checked configuration: the plan and the parameters of :func:`generate_walk`."""

    plan: FootstepPlan = field(default_factory=straight_walk)
    zc: float = 0.814
    zc_true: float | None = None
    g: float = GRAVITY
    dt: float = 0.005
    preview: float = 1.6
    Q: float = 1.0
    R: float = 1e-6
    gamma: float | None = None
    start: Start = "rest"

    def generate(self) -> WalkResult:
        """Run :func:`generate_walk`; a :class:`~previewctl.DesignError` propagates."""
        return generate_walk(
            self.plan, zc=self.zc, dt=self.dt, preview=self.preview, Q=self.Q, R=self.R, gamma=self.gamma,
            g=self.g, zc_true=self.zc_true, start=self.start,
        )


def _check_value(where: str, value: Any, kind: Any) -> Any:
    if kind == "number":
        if isinstance(value, bool) or not isinstance(value, int | float) or not math.isfinite(value):
            raise ConfigError(f"{where} must be a finite number, got {value!r}")
        return float(value)
    if kind == "int":
        if isinstance(value, bool) or not isinstance(value, int):
            raise ConfigError(f"{where} must be an integer, got {value!r}")
        return value
    try:
        return check_option(where, value, kind)
    except ValueError as exc:
        raise ConfigError(str(exc)) from None


def _table(name: str, raw: Any, schema: dict[str, Any]) -> dict[str, Any]:
    if not isinstance(raw, dict):
        raise ConfigError(f"{name} must be a table, got {raw!r}")
    extra = [k for k in raw if k not in schema]
    if extra:
        raise ConfigError(f"{unknown(f'key {name}.', str(extra[0]), list(schema))}; "
                          f"the {name} table takes: {', '.join(schema)}")
    return {k: _check_value(f"{name}.{k}", v, schema[k]) for k, v in raw.items()}


def _positive(where: str, value: float) -> float:
    if value <= 0.0:
        raise ConfigError(f"{where} must be positive, got {value!r}")
    if value < sys.float_info.min:  # a subnormal: its reciprocal overflows
        raise ConfigError(f"{where} must be at least {sys.float_info.min:.4g} (the smallest normal double), "
                          f"got {value!r}")
    return value


def _library(where: str, build: Any) -> Any:
    """Build a library object, naming the table in the library's ValueError."""
    try:
        return build()
    except DesignError:  # pragma: no cover - nothing here designs
        raise
    except ValueError as exc:
        raise ConfigError(f"[{where}]: {exc}") from None


def parse_config(data: dict[str, Any]) -> WalkConfig:
    """Check a parsed TOML document and turn it into a :class:`WalkConfig`.

    Raises
    ------
    ConfigError
        Unknown table or key, a value of the wrong type or out of range, or a
        plan the library rejects; the message names the key.

    Examples
    --------
    >>> from previewctl.walking.config import parse_config
    >>> cfg = parse_config({"robot": {"zc": 0.7}, "walk": {"n_steps": 8}})
    >>> cfg.zc, len(cfg.plan.footsteps)
    (0.7, 10)
    >>> parse_config({"robot": {"height": 0.7}})  # doctest: +ELLIPSIS
    Traceback (most recent call last):
    ...
    previewctl.errors.ConfigError: unknown key robot.height; the robot table takes: zc, ...
    """
    tables = set(_SCHEMA) | {"footsteps"}
    extra = [k for k in data if k not in tables]
    if extra:
        raise ConfigError(f"{unknown('table ', str(extra[0]), sorted(tables), brackets=True)}; "
                          f"the tables are: {', '.join(sorted(tables))}")
    robot = _table("robot", data.get("robot", {}), _SCHEMA["robot"])
    ctl = _table("controller", data.get("controller", {}), _SCHEMA["controller"])
    timing = _table("timing", data.get("timing", {}), _SCHEMA["timing"])
    transfer = timing.pop("transfer", "cubic")
    if "walk" in data and "footsteps" in data:
        raise ConfigError("give either a [walk] table or [[footsteps]], not both")

    z, g = _library(
        "robot", lambda: check_height(robot.get("zc", 0.814), robot.get("g", GRAVITY), name="robot.zc")
    )
    zc_true = robot.get("zc_true")
    if zc_true is not None:
        _library("robot", lambda: check_height(zc_true, g, name="robot.zc_true"))
    dt = _library("controller", lambda: check_sampling(ctl.get("dt", 0.005)))
    preview = ctl.get("preview", 1.6)
    _library("controller", lambda: preview_horizon(preview, dt))
    Q = _positive("controller.Q", ctl.get("Q", 1.0))
    R = _positive("controller.R", ctl.get("R", 1e-6))
    gamma = ctl.get("gamma")
    if gamma is not None:
        _positive("controller.gamma", gamma)

    step_timing = _library("timing", lambda: StepTiming(**timing))
    footprint = _library("robot", lambda: Footprint(length=robot.get("foot_length", 0.24),
                                                     width=robot.get("foot_width", 0.14)))
    if "footsteps" in data:
        raw = data["footsteps"]
        if not isinstance(raw, list):
            raise ConfigError("footsteps must be an array of tables ([[footsteps]] entries)")
        steps = []
        for i, entry in enumerate(raw):
            fs = _table(f"footsteps[{i}]", entry, _FOOTSTEP_KEYS)
            missing = [k for k in ("x", "y", "side") if k not in fs]
            if missing:
                raise ConfigError(f"footsteps[{i}] needs the key {missing[0]} (x, y and side are required)")
            steps.append(Footstep(**fs))
        plan = _library("footsteps", lambda: FootstepPlan(tuple(steps), timing=step_timing,
                                                          footprint=footprint, transfer=transfer))
    else:
        walk = _table("walk", data.get("walk", {}), _SCHEMA["walk"])
        _check_walk_size(walk.get("n_steps", 6), step_timing, dt)
        plan = _library("walk", lambda: straight_walk(timing=step_timing, footprint=footprint,
                                                      transfer=transfer, **walk))
    return WalkConfig(plan=plan, zc=z, zc_true=zc_true, g=g, dt=dt, preview=preview, Q=Q, R=R, gamma=gamma,
                      start=ctl.get("start", "rest"))


def _check_walk_size(n_steps: Any, timing: StepTiming, dt: float) -> None:
    """The memory of the walk of ``n_steps`` steps, before its plan is built (which alone takes
    about 0.5 ms a step): the standing phases plus one single and one double support per step."""
    if isinstance(n_steps, int) and not isinstance(n_steps, bool):
        duration = timing.initial + timing.final + timing.double + n_steps * (timing.single + timing.double)
        samples = math.floor(min(duration / dt, 1e18)) + 1
        what = (f"walk.n_steps = {n_steps} with timing initial = {timing.initial:g}, "
                f"single = {timing.single:g}, double = {timing.double:g}, final = {timing.final:g} s: "
                f"about {samples} samples "
                f"({duration:g} s at dt = {dt:g} s)")
        check_memory(what, walk_bytes(samples),
                     advice="plan fewer or shorter steps, or walk the plan in pieces")


def load_config(path: str | Path) -> WalkConfig:
    """Read and check a TOML file (:func:`parse_config`); the message starts with the file name."""
    result: WalkConfig = load_toml(path, parse_config)
    return result
