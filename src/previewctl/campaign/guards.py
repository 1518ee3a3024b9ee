"""Size guards on a campaign's plan, checked before anything is drawn or any cluster starts.

A mistyped ``samples = 10**12`` would ask the driver for the parameter table of 10**12
variants, a ``duration = 1e12`` every task for the arrays of 5e12 samples: both are refused
here with a one-line :class:`CampaignSizeError` (a :class:`~previewctl.errors.ConfigError`, so
the CLI exits with code 2, and a :class:`~previewctl.errors.SizeLimitError`) that names the key,
the size, the memory it needs and the limit (``PREVIEWCTL_MEMORY_LIMIT``, 2 GiB by default, as
for every size guard of the library).

>>> from previewctl.campaign import parse_campaign
>>> spec = parse_campaign({
...     "campaign": {"samples": 10**12},
...     "plant": {"model": "servo", "stiffness": {"dist": "uniform", "low": 1.0, "high": 1.5}},
...     "design": [{"name": "lq", "kind": "preview", "Q": 20, "R": 1, "horizon": 7}],
...     "reference": {"kind": "step"}, "simulation": {"duration": 20.0}})
>>> try:
...     check_variants(spec)
... except CampaignSizeError as exc:
...     print(str(exc)[:62])
campaign.samples: 1000000000000 draws x 1 grid points = 1e+12
"""

from __future__ import annotations

import math
from typing import TYPE_CHECKING

from .._limits import check_memory, run_bytes
from ..errors import ConfigError, SizeLimitError

if TYPE_CHECKING:
    from .spec import CampaignSpec

__all__ = ["CampaignSizeError", "check_steps", "check_variants"]

_F8 = 8
#: the driver keeps about this many float64 per variant and uncertain parameter while it draws them
#: (the unit points, the mapped draws, the table) and per case a few more (the store's ids)
DRAW_COPIES = 3


class CampaignSizeError(ConfigError, SizeLimitError):
    """A campaign too large to lay out or to run (the key, the size, the memory and the limit)."""


def _check(what: str, nbytes: float, advice: str) -> None:
    try:
        check_memory(what, nbytes, advice=advice)
    except SizeLimitError as exc:
        raise CampaignSizeError(str(exc)) from None


def check_variants(spec: CampaignSpec) -> int:
    """The number of variants of ``spec``, refused when their table would not fit the memory limit."""
    grid = math.prod(len(d.grid_values) for d in spec.uncertain.values() if d.is_grid)
    variants = spec.samples * grid
    cases = variants * len(spec.designs)
    columns = len(spec.uncertain) + 1
    nbytes = float(variants) * columns * _F8 * DRAW_COPIES + float(cases) * _F8 * 2
    _check(
        f"campaign.samples: {spec.samples} draws x {grid} grid points = {float(variants):.3g} variants "
        f"({float(cases):.3g} cases)",
        nbytes,
        "draw fewer samples or split the campaign",
    )
    return variants


def check_steps(
    spec: CampaignSpec, steps: int, dt: float, *, n: int, m: int, p: int, l: int = 0, horizon: int = 0,
    cases_per_task: int, batch: bool = True,
) -> None:
    """A task of ``cases_per_task`` cases of ``steps`` samples must fit the memory limit.

    A ``batch`` design's task is one ``simulate_batch`` of its cases: the estimate is the one
    ``simulate_batch`` checks before it allocates (:func:`previewctl._limits.run_bytes`, a run's signals
    and result, times the cases), so a campaign let through here has no task that fails there. Another
    design's task runs one ``simulate`` at a time and keeps, per case and sample, the output, reference
    and input (``2 p + m`` floats, twice over while the rows are built), beside one run.
    """
    key = "simulation.steps" if spec.steps is not None else "simulation.duration"
    given = (
        f"{spec.steps} samples"
        if spec.steps is not None
        else f"{spec.duration:g} s = {float(steps):.3g} samples"
    )
    one = run_bytes(steps, n=n, m=m, p=p, l=l, horizon=horizon)
    cases = max(1, cases_per_task)
    nbytes = cases * one if batch else one + 2.0 * _F8 * float(steps) * (2 * p + m) * cases
    _check(
        f"{key}: {given} at dt = {dt:g} s, for tasks of {cases_per_task} cases,",
        nbytes,
        "shorten the run (or give [execution] task_size = 1)",
    )
