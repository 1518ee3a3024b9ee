"""Robustness campaigns: Monte Carlo and grid sweeps over plant uncertainty, on Dask, into Parquet.

A campaign draws plant variants from distributions of the built-in models' physical
parameters (or element-wise perturbations of a user's matrices), runs every variant under
each design it compares (fixed LQ / H-infinity preview, APC, the self-tuning controller,
MRAC) with a reference, noise and saturation, and stores one Parquet row per case: its
parameters, design, seed, status, stability flag, divergence time and metrics. It runs on
worker processes forked from the driver (by default, on Linux), in the driver's process (small
campaigns) or on Dask distributed (a ``LocalCluster``, or a cluster by address), writes a part as
each task finishes and resumes where it stopped. ``docs/campaigns.md`` is the guide.

>>> import previewctl as pc
>>> spec = pc.campaign.parse_campaign({
...     "campaign": {"seed": 1, "samples": 4},
...     "plant": {"model": "servo", "stiffness": {"dist": "uniform", "low": 1.0, "high": 1.5}},
...     "design": [{"name": "lq", "kind": "preview", "Q": 20, "R": 1, "horizon": 7}],
...     "reference": {"kind": "step", "time": 1.0},
...     "simulation": {"duration": 20.0},
... })
>>> rows = pc.campaign.run_serial(spec)        # in this process, no Dask: the same rows
>>> rows.num_rows, rows.column("status").to_pylist()
(4, ['ok', 'ok', 'ok', 'ok'])

``run_campaign(spec, "store")`` runs the same cases on Dask and writes them under ``store``.
"""

from .distributions import Distribution
from .evaluate import run_cases
from .execute import CampaignRun, Progress, run_campaign, run_serial
from .metrics import METRICS, batch_metrics
from .plan import Plan, make_plan
from .report import ControllerSummary, summarize, write_report
from .spec import CampaignSpec, DesignSpec, PlantSpec, load_campaign, parse_campaign
from .store import finished_cases, read_cases

__all__ = [
    "METRICS",
    "CampaignRun",
    "CampaignSpec",
    "ControllerSummary",
    "DesignSpec",
    "Distribution",
    "Plan",
    "PlantSpec",
    "Progress",
    "batch_metrics",
    "finished_cases",
    "load_campaign",
    "make_plan",
    "parse_campaign",
    "read_cases",
    "run_campaign",
    "run_cases",
    "run_serial",
    "summarize",
    "write_report",
]
