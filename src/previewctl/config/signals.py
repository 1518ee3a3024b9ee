"""The exogenous signals of a ``previewctl simulate`` configuration, sampled at ``k dt``.

The ``[reference]`` (a step, a ramp, set-points or a CSV file), the
``[disturbance]``, ``[noise]`` and ``[saturation]`` tables, checked against
the sizes of the design model; used by :func:`previewctl.config.parse_config`.
"""

from __future__ import annotations

import csv
import io
import math
from collections.abc import Mapping
from pathlib import Path
from typing import Any

import numpy as np

from .._atomic import read_text
from .._limits import check_run
from .._validation import FloatArray
from ..simulation import NoiseSpec
from ..system import DiscreteSystem
from .checks import ConfigError, array, choice, expected, integer, number, required, table, vector

__all__ = ["disturbance_series", "noise_specs", "reference_samples", "saturation_limits", "steps_of"]

REFERENCE_KEYS: dict[str, tuple[str, ...]] = {
    "step": ("kind", "value", "time"),
    "ramp": ("kind", "slope", "start", "stop"),
    "setpoints": ("kind", "times", "values"),
    "csv": ("kind", "path", "interpolation"),
}
INTERPOLATIONS: tuple[str, ...] = ("hold", "linear")
SIMULATION_KEYS: tuple[str, ...] = ("duration", "steps", "x0", "start")
DISTURBANCE_KEYS: tuple[str, ...] = ("kind", "value", "time")
DISTURBANCE_KINDS: tuple[str, ...] = ("input", "previewed")
NOISE_KEYS: tuple[str, ...] = ("std", "seed", "state_std")
SATURATION_KEYS: tuple[str, ...] = ("u_min", "u_max")


def steps_of(raw: Mapping[str, Any], dt: float, default: int | None) -> int:
    """The number of samples: ``steps``, or ``floor(duration / dt) + 1`` (the last at ``<= duration``)."""
    if "duration" in raw and "steps" in raw:
        raise ConfigError("simulation: give duration or steps, not both")
    if "steps" in raw:
        steps = integer("simulation.steps", raw["steps"], minimum=2)
        # a lower bound of the run's memory (one state, input and output), before the signals are built
        check_run(f"simulation.steps = {steps}", steps, n=1, m=1, p=1)
        return steps
    if "duration" in raw:
        duration = number("simulation.duration", raw["duration"], positive=True)
        # capped before the floor: a huge duration is a size error, not an OverflowError
        steps = math.floor(min(duration / dt, 1e18) + 1e-9) + 1
        check_run(f"simulation.duration = {duration:g} s at dt = {dt:g} s", steps, n=1, m=1, p=1)
        if steps < 2:
            raise ConfigError(f"simulation.duration: {duration:g} s at dt = {dt:g} s gives {steps} sample; "
                              f"a run needs at least 2 (duration >= dt = {dt:g} s)")
        return steps
    if default is None:
        raise ConfigError("simulation.duration: required (the length of the run in seconds), "
                          "or give simulation.steps")
    return default


def _first_sample(time: float, dt: float) -> int:
    """The first sample ``k`` with ``k dt >= time`` (to round-off)."""
    return max(0, math.ceil(time / dt - 1e-9))


def _values(key: str, raw: Any, p: int) -> FloatArray:
    return vector(key, array(key, raw), p, f"one per output, p = {p}")


def _is_number(text: str) -> bool:
    try:
        float(text)
    except ValueError:
        return False
    return True


def _read_csv(path: Path, p: int) -> tuple[FloatArray, FloatArray]:
    """Times and values ``(rows, p)`` of a reference CSV: ``t, r0, ..., r{p-1}``, a header line allowed.

    The first line is a header only if none of its fields is a number
    (``t,theta``); a first line with a number in it (``0,1x``) is data, and
    a bad entry there is an error, not a header silently dropped.
    """
    key = "reference.path"
    if not path.is_file():
        raise ConfigError(f"{key}: file not found: {path} (a path relative to the config file's folder)")
    rows: list[list[float]] = []
    text = read_text(path, key=key)
    for lineno, fields in enumerate(csv.reader(io.StringIO(text, newline="")), start=1):
        if not fields or all(not f.strip() for f in fields):
            continue
        try:
            values = [float(f) for f in fields]
        except ValueError:
            if lineno == 1 and not any(_is_number(f) for f in fields):
                continue  # the header line
            bad = next(f for f in fields if not _is_number(f))
            raise ConfigError(f"{key}: {path.name} line {lineno}: expected numbers, got {bad!r} in "
                              f"{fields}" + (" (a header line may hold no number)" if lineno == 1 else "")
                              ) from None
        if len(values) != p + 1:
            raise ConfigError(f"{key}: {path.name} line {lineno}: expected {p + 1} columns (t and "
                              f"one per output, p = {p}), got {len(values)}")
        rows.append(values)
    if not rows:
        raise ConfigError(f"{key}: {path.name} has no data rows")
    data = np.array(rows)
    t = data[:, 0]
    if not np.all(np.isfinite(data)):
        raise ConfigError(f"{key}: {path.name} has non-finite entries")
    if np.any(np.diff(t) <= 0):
        raise ConfigError(f"{key}: {path.name}: the times (first column) must be strictly increasing")
    if t[0] < 0.0:
        raise ConfigError(f"{key}: {path.name}: the times (first column, t) start at {t[0]:g} s; "
                          "they must be 0 or later (the run starts at t = 0)")
    return t, data[:, 1:]


def _csv(ref: Mapping[str, Any], sim: Mapping[str, Any], dt: float, p: int, base: Path) -> FloatArray:
    path_value = required("reference", ref, "path", "the CSV file, relative to the config file")
    if not isinstance(path_value, str):
        raise expected("reference.path", "a file name (a string)", path_value)
    how = choice("reference.interpolation", ref.get("interpolation", "hold"), INTERPOLATIONS)
    times, values = _read_csv(base / path_value, p)
    last = math.floor(times[-1] / dt + 1e-9) + 1
    if "duration" not in sim and "steps" not in sim:  # the run's length from the file's last time
        check_run(f"reference.path: {path_value}'s last time {times[-1]:g} s at dt = {dt:g} s", last,
                  n=1, m=1, p=p)
    t = np.arange(steps_of(sim, dt, last)) * dt
    if how == "linear":
        return np.column_stack([np.interp(t, times, values[:, j]) for j in range(p)])
    # hold: the last row at or before each sample (the first row before the file starts)
    idx = np.clip(np.searchsorted(times, t + 1e-9 * dt, side="right") - 1, 0, None)
    return values[idx]


def _at(key: str, time: Any, t: FloatArray) -> int:
    """The first sample at or after ``time``, which must fall within the run."""
    value = number(key, time, minimum=0.0)
    dt = t[1] - t[0] if t.size > 1 else 1.0
    if value > t[-1] + 1e-9 * dt:
        raise expected(key, f"a time within the run (0 to {t[-1]:g} s)", time)
    return _first_sample(value, dt)


def _step(ref: Mapping[str, Any], t: FloatArray, p: int) -> FloatArray:
    r = np.zeros((t.size, p))
    value = _values("reference.value", required("reference", ref, "value", "the set-point per output"), p)
    r[_at("reference.time", ref.get("time", 0.0), t):] = value
    return r


def _ramp(ref: Mapping[str, Any], t: FloatArray, p: int) -> FloatArray:
    slope = _values("reference.slope", required("reference", ref, "slope", "per second, one per output"), p)
    start = number("reference.start", ref.get("start", 0.0), minimum=0.0)
    stop = math.inf
    if "stop" in ref:
        stop = number("reference.stop", ref["stop"])
        if stop <= start:
            raise expected("reference.stop", f"a time after reference.start = {start:g}", stop)
    # r(t) = slope (t - start) from start to stop, held after stop
    return np.clip(t - start, 0.0, stop - start)[:, None] * slope


def _setpoints(ref: Mapping[str, Any], t: FloatArray, p: int) -> FloatArray:
    times = array("reference.times", required("reference", ref, "times", "the switching times in s"))
    if times.ndim != 1 or np.any(times < 0) or np.any(np.diff(times) <= 0):
        raise expected("reference.times", "a list of increasing non-negative times (s)", times.tolist())
    values = required("reference", ref, "values", "one set-point per time")
    if not isinstance(values, list) or len(values) != times.size:
        raise expected("reference.values", f"a list of {times.size} set-points (one per time)", values)
    r = np.zeros((t.size, p))
    for i, (ti, vi) in enumerate(zip(times, values, strict=True)):
        r[_at(f"reference.times[{i}]", float(ti), t):] = _values(f"reference.values[{i}]", vi, p)
    return r


def reference_samples(raw: Any, sim: Mapping[str, Any], dt: float, p: int, base: Path) -> FloatArray:
    """The reference ``(N, p)`` sampled at ``k dt`` from the ``[reference]`` table.

    ``N`` comes from ``sim`` (the ``[simulation]`` table: ``duration`` or
    ``steps``), for a CSV reference by default from the file's last time.
    Before its first time a step or set-point reference is zero.
    """
    if not isinstance(raw, dict):
        raise expected("reference", "a table [reference]", raw)
    kind = required("reference", raw, "kind", '"step", "ramp", "setpoints" or "csv"')
    kind = choice("reference.kind", kind, tuple(REFERENCE_KEYS))
    ref = table("reference", raw, REFERENCE_KEYS[kind], f'a kind = "{kind}" reference')
    if kind == "csv":
        return _csv(ref, sim, dt, p, base)
    t = np.arange(steps_of(sim, dt, None)) * dt
    build = {"step": _step, "ramp": _ramp, "setpoints": _setpoints}[kind]
    return build(ref, t, p)


def disturbance_series(raw: Any, sysm: DiscreteSystem, steps: int) -> tuple[str, FloatArray]:
    """The ``[disturbance]`` table: its kind (``"input"`` or ``"previewed"``) and a step from ``time``."""
    d = table("disturbance", raw, DISTURBANCE_KEYS)
    kind = choice("disturbance.kind", d.get("kind", "input"), DISTURBANCE_KINDS)
    size, what = (sysm.m, f"one per input, m = {sysm.m}") if kind == "input" else (sysm.l, f"l = {sysm.l}")
    if kind == "previewed" and sysm.l == 0:
        raise ConfigError('disturbance.kind: "previewed" enters through E, and the system has none '
                          '(give system.E, or use kind = "input")')
    key = "disturbance.value"
    value = vector(key, array(key, required("disturbance", d, "value", what)), size, what)
    series = np.zeros((steps, size))
    series[_first_sample(number("disturbance.time", d.get("time", 0.0), minimum=0.0), sysm.dt):] = value
    return kind, series


def _std(key: str, raw: Any, size: int, what: str) -> FloatArray:
    std = vector(key, array(key, raw), size, what)
    if np.any(std < 0):
        raise expected(key, "non-negative standard deviations", std.tolist())
    return std


def noise_specs(raw: Any, sysm: DiscreteSystem) -> tuple[NoiseSpec | None, NoiseSpec | None]:
    """The ``[noise]`` table: the output noise (``seed``) and the state noise (``seed + 1``)."""
    nz = table("noise", raw, NOISE_KEYS)
    seed = integer("noise.seed", nz.get("seed", 0))
    noise = state = None
    if "std" in nz:
        std = _std("noise.std", nz["std"], sysm.p, f"one per output, p = {sysm.p}")
        noise = NoiseSpec(std=std, seed=seed)
    if "state_std" in nz:
        std = _std("noise.state_std", nz["state_std"], sysm.n, f"one per state, n = {sysm.n}")
        state = NoiseSpec(std=std, seed=seed + 1)
    if noise is None and state is None:
        raise ConfigError("noise: give std (on the measured outputs) and/or state_std "
                          "(on the measured state)")
    return noise, state


def saturation_limits(raw: Any, m: int) -> tuple[FloatArray | None, FloatArray | None]:
    """The ``[saturation]`` table: ``u_min`` and ``u_max`` as ``(m,)`` arrays, ``None`` when absent."""
    s = table("saturation", raw, SATURATION_KEYS)
    if not s:
        raise ConfigError("saturation: give u_min and/or u_max")
    what = f"one per input, m = {m}"
    lo = hi = None
    if "u_min" in s:
        lo = vector("saturation.u_min", array("saturation.u_min", s["u_min"]), m, what)
    if "u_max" in s:
        hi = vector("saturation.u_max", array("saturation.u_max", s["u_max"]), m, what)
    if lo is not None and hi is not None and np.any(lo > hi):
        raise ConfigError(f"saturation: u_min must not exceed u_max, got u_min = {lo.tolist()}, "
                          f"u_max = {hi.tolist()}")
    return lo, hi
