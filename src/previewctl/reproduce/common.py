"""What the two benchmarks share: metric rows and the paper's conventions.

The rule for Gamma is :func:`previewctl.adaptive.gain_rule.gamma_by_rule`.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from ..adaptive.gain_rule import gamma_by_rule
from ..metrics import step_metrics
from ..simulation import SimulationResult
from .paper import PAPER_TABLES

__all__ = ["FIELDS", "BenchmarkResult", "MetricRow", "gamma_by_rule", "metric_rows"]

FIELDS: tuple[str, ...] = ("overshoot_pct", "peak_time", "settling_time", "iae")


@dataclass(frozen=True)
class MetricRow:
    """One design on one output channel (one row of metrics.json).

    ``iae`` is the time integral of ``|e|`` (trapezoid rule, as
    :func:`~previewctl.step_metrics`), ``iae_sum`` the per-sample sum
    ``sum_k |e(k)|``, the convention of the paper's tables, which
    ``paper_iae`` (the printed value) sits beside (docs/reproduction.md). ``peak_time``
    and ``settling_time`` are in seconds from the reference step;
    ``peak_sample`` and ``settling_sample`` are sample indices from the start
    of the run, the unit in which the paper's "(s)" columns are consistent.
    ``peak_time`` is None when there is no overshoot (the paper's "-").
    """

    benchmark: str
    plant: str
    design: str
    channel: str
    overshoot_pct: float
    peak_time: float | None
    settling_time: float | None
    iae: float
    iae_sum: float
    peak_sample: int | None
    settling_sample: float | None
    effort: float
    paper: dict[str, float | None] = field(default_factory=dict)
    diverged_at: float | None = None

    def as_dict(self) -> dict[str, Any]:
        out: dict[str, Any] = {
            "benchmark": self.benchmark,
            "plant": self.plant,
            "design": self.design,
            "channel": self.channel,
            "overshoot_pct": self.overshoot_pct,
            "peak_time": self.peak_time,
            "settling_time": self.settling_time,
            "iae": self.iae,
            "iae_sum": self.iae_sum,
            "peak_sample": self.peak_sample,
            "settling_sample": self.settling_sample,
            "effort": self.effort,
            "diverged_at": self.diverged_at,
        }
        for f in FIELDS:
            out[f"paper_{f}"] = self.paper.get(f)
        return out


@dataclass(frozen=True, eq=False)
class BenchmarkResult:
    """Everything one benchmark produced: rows, runs, the choices made."""

    name: str
    rows: tuple[MetricRow, ...]
    runs: dict[str, dict[str, SimulationResult]]  # plant -> design -> result
    channels: tuple[str, ...]
    choices: dict[str, Any]
    step_sample: int


def _none_if_nan(v: float) -> float | None:
    return None if not math.isfinite(v) else float(v)


def metric_rows(
    benchmark: str, plant: str, runs: dict[str, SimulationResult], channels: tuple[str, ...], step_sample: int
) -> list[MetricRow]:
    """Rows of every design and channel of one plant's runs."""
    rows = []
    for design, res in runs.items():
        if res.diverged:
            at = float(res.diverged_at or 0) * (float(res.t[1] - res.t[0]) if len(res.t) > 1 else 0.0)
            for ch in channels:
                paper = dict(PAPER_TABLES.get(benchmark, {}).get(ch, {}).get(design, {}))
                rows.append(MetricRow(benchmark, plant, design, ch, math.nan, None, None, math.nan, math.nan,
                                      None, None, math.nan, paper, diverged_at=at))
            continue
        target = res.r[-1]
        m = step_metrics(res.t, res.y, reference=res.r, final_value=target)
        dt = float(res.t[1] - res.t[0])
        for c, ch in enumerate(channels):
            os_pct = float(np.atleast_1d(m.overshoot_pct)[c])
            peak = float(np.atleast_1d(m.peak_time)[c]) if os_pct > 0.0 else math.nan
            settle = float(np.atleast_1d(m.settling_time)[c])
            e = res.y[:, c] - res.r[:, c]
            rows.append(
                MetricRow(
                    benchmark=benchmark,
                    plant=plant,
                    design=design,
                    channel=ch,
                    overshoot_pct=os_pct,
                    peak_time=_none_if_nan(peak),
                    settling_time=_none_if_nan(settle),
                    iae=float(np.atleast_1d(m.iae)[c]),
                    iae_sum=float(np.sum(np.abs(e))),
                    peak_sample=None if math.isnan(peak) else round(peak / dt) + step_sample,
                    settling_sample=None if math.isnan(settle) else settle / dt + step_sample,
                    effort=float(np.sum(res.u**2) * dt),
                    paper=dict(PAPER_TABLES.get(benchmark, {}).get(ch, {}).get(design, {})),
                )
            )
    return rows
