"""The metrics of a campaign's cases, computed for a whole batch of runs at once.

The shape metrics and the error integrals follow
:func:`previewctl.step_metrics` called as ``step_metrics(t, y, reference=r,
settling_band=band)`` (MATLAB's ``stepinfo`` definitions, :math:`y_0 = 0`,
:math:`y_\\infty` the last sample), evaluated on every row of a batch
with array operations instead of one call per case and channel (which
would cost more than the simulation of a fixed design); the tests hold
them equal to :func:`~previewctl.step_metrics` case by case. A run with
several outputs (or inputs) gives one number per case: the integrals are
summed over the channels, the other metrics take the worst channel (the
largest value; NaN when a channel has none, e.g. it never settles).
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

import numpy as np

from .. import kinds
from .._validation import FloatArray
from ..errors import ConfigError

__all__ = ["METRICS", "batch_metrics", "kind_columns", "kind_values"]

#: every metric a campaign can record, with what it is
METRICS: dict[str, str] = {
    "iae": "integral of |e| over the run (trapezoid rule), summed over the outputs",
    "ise": "integral of e^2 over the run, summed over the outputs",
    "itae": "integral of |t - t_s| |e|, t_s the reference's step instant, summed over the outputs",
    "iae_sum": "sum of |e| over the samples (the paper's IAE), summed over the outputs",
    "overshoot_pct": "overshoot in percent of the step (stepinfo), worst output",
    "undershoot_pct": "undershoot in percent of the step (stepinfo), worst output",
    "rise_time": "10-90 % rise time in s, worst output",
    "settling_time": "settling time in s from the step instant (the settling_band), worst output",
    "peak": "max |y|, worst output",
    "max_abs_error": "max |e| over the run, worst output",
    "final_abs_error": "|e| at the last sample, worst output",
    "max_abs_u": "max |u| (the applied, saturated input), worst input",
    "u_energy": "integral of u^2 over the run, summed over the inputs",
}
SUMMED: frozenset[str] = frozenset({"iae", "ise", "itae", "iae_sum", "u_energy"})
_ZERO_STEP_ULPS = 8.0  # as previewctl.metrics: a step this many ulps of the level is no step


def _trapezoid(f: FloatArray, t: FloatArray) -> FloatArray:
    """The trapezoid rule along the last axis."""
    return np.sum(0.5 * (f[..., 1:] + f[..., :-1]) * np.diff(t), axis=-1)


def _first_crossing(t: FloatArray, z: FloatArray, level: float) -> tuple[FloatArray, FloatArray]:
    """First time each row of ``z`` reaches ``level`` (interpolated; NaN if never) and its index (-1)."""
    above = z >= level
    hit = above.any(axis=1)
    k = np.where(hit, above.argmax(axis=1), -1)
    rows = np.arange(z.shape[0])
    km = np.maximum(k - 1, 0)
    z0, z1 = z[rows, km], z[rows, np.maximum(k, 0)]
    with np.errstate(invalid="ignore", divide="ignore"):
        frac = (level - z0) / (z1 - z0)
    tk = np.where(k <= 0, t[0], t[km] + frac * (t[np.maximum(k, 0)] - t[km]))
    return np.where(hit, tk, np.nan), k


def _settling_instant(t: FloatArray, dist: FloatArray, beta: float) -> FloatArray:
    """Last exit of each row from ``[0, beta]``, interp.; ``t[0]`` if never out, NaN if out at the end."""
    N = dist.shape[1]
    outside = dist > beta
    anyout = outside.any(axis=1)
    k = N - 1 - outside[:, ::-1].argmax(axis=1)
    rows = np.arange(dist.shape[0])
    kk = np.minimum(k + 1, N - 1)
    d0, d1 = dist[rows, k], dist[rows, kk]
    with np.errstate(invalid="ignore", divide="ignore"):
        frac = (d0 - beta) / (d0 - d1)
    tk = t[k] + frac * (t[kk] - t[k])
    return np.where(~anyout, t[0], np.where(k == N - 1, np.nan, tk))


def _channels(
    t: FloatArray, y: FloatArray, r: FloatArray, names: set[str], band: float
) -> dict[str, FloatArray]:
    """The per-row metrics of rows ``y`` (rows, N) against ``r`` (rows, N)."""
    out: dict[str, FloatArray] = {}
    err = r - y
    abs_err = np.abs(err)
    changed = r != r[:, :1]
    k_s = np.where(changed.any(axis=1), changed.argmax(axis=1), 0)
    t_s = t[k_s]
    if "iae" in names:
        out["iae"] = _trapezoid(abs_err, t)
    if "ise" in names:
        out["ise"] = _trapezoid(err * err, t)
    if "itae" in names:
        out["itae"] = _trapezoid(np.abs(t[None, :] - t_s[:, None]) * abs_err, t)
    if "iae_sum" in names:
        out["iae_sum"] = abs_err.sum(axis=1)
    if "max_abs_error" in names:
        out["max_abs_error"] = abs_err.max(axis=1)
    if "final_abs_error" in names:
        out["final_abs_error"] = abs_err[:, -1]
    if "peak" in names:
        out["peak"] = np.abs(y).max(axis=1)
    shape = {"overshoot_pct", "undershoot_pct", "rise_time", "settling_time"} & names
    if shape:
        y_inf = y[:, -1]
        eps = np.finfo(float).eps
        delta = y_inf.copy()
        zero = np.abs(delta) <= _ZERO_STEP_ULPS * eps * np.abs(y_inf)
        ref_step = r[:, -1] - r[:, 0]
        ref_zero = np.abs(ref_step) <= _ZERO_STEP_ULPS * eps * np.maximum(np.abs(r[:, 0]), np.abs(r[:, -1]))
        delta = np.where(zero, ref_step, delta)
        none = zero & ref_zero  # step_metrics raises: no step to measure against
        delta = np.where(none, 1.0, delta)
        z = y / delta[:, None]
        z_inf = y_inf / delta
        if "overshoot_pct" in names:
            out["overshoot_pct"] = 100.0 * np.maximum(0.0, z.max(axis=1) - z_inf)
        if "undershoot_pct" in names:
            out["undershoot_pct"] = 100.0 * np.maximum(0.0, -z.min(axis=1))
        if "rise_time" in names:
            out["rise_time"] = _first_crossing(t, z, 0.9)[0] - _first_crossing(t, z, 0.1)[0]
        if "settling_time" in names:
            out["settling_time"] = _settling_instant(t, np.abs(z - z_inf[:, None]), band) - t_s
        for key in shape:
            out[key] = np.where(none, np.nan, out[key])
    return out


def batch_metrics(
    t: FloatArray, y: FloatArray, r: FloatArray, u: FloatArray, names: tuple[str, ...], band: float
) -> dict[str, FloatArray]:
    """The metrics ``names`` of every run of a batch, ``(size,)`` each.

    Parameters
    ----------
    t : ndarray, (N,)
    y, r : ndarray, (size, N, p)
        The outputs and the reference.
    u : ndarray, (size, N, m)
        The applied inputs.
    names : tuple of str
        Keys of :data:`METRICS`.
    band : float
        The settling band (fraction of the step).
    """
    size, N, p = y.shape
    wanted = set(names)
    rows = _channels(
        t, y.transpose(0, 2, 1).reshape(size * p, N), r.transpose(0, 2, 1).reshape(size * p, N), wanted, band
    )
    out: dict[str, FloatArray] = {}
    for key, v in rows.items():
        per = v.reshape(size, p)
        out[key] = per.sum(axis=1) if key in SUMMED else per.max(axis=1)
    if "max_abs_u" in wanted:
        out["max_abs_u"] = np.abs(u).max(axis=(1, 2))
    if "u_energy" in wanted:
        out["u_energy"] = _trapezoid((u * u).transpose(0, 2, 1), t).sum(axis=1)
    return {key: out[key] for key in names}


def kind_columns(designs: Sequence[Any]) -> tuple[kinds.Column, ...]:
    """The columns the kinds of a campaign's designs declare (``Kind.columns``), each once, in order.

    Parameters
    ----------
    designs : sequence of DesignSpec
        The ``[[design]]`` tables (their ``kind``).

    Returns
    -------
    tuple of Column

    Raises
    ------
    ConfigError
        A declared column takes a metric's name, or two kinds declare one name with different meanings.
    """
    out: dict[str, kinds.Column] = {}
    for d in designs:
        for col in kinds.get(d.kind).columns:
            if col.name in METRICS:
                raise ConfigError(f"kind {d.kind!r} declares a column {col.name!r}, the name of a metric")
            seen = out.setdefault(col.name, col)
            if seen.doc != col.doc:
                raise ConfigError(f"two kinds declare the column {col.name!r} with different meanings")
    return tuple(out.values())


def kind_values(kind_name: str, design: Any, result: Any) -> dict[str, float]:
    """The values of the columns of ``kind_name`` for one run (its design and ``SimulationResult``)."""
    return {col.name: float(col.value(design, result)) for col in kinds.get(kind_name).columns}
