"""Section 4.1: the servomechanism, Table 1 and Figure 2."""

from __future__ import annotations

from collections.abc import Callable

import numpy as np

from ..adaptive import design_apc, design_mrac, design_self_tuning
from ..adaptive.design import PAPER_APC
from ..design import design_preview
from ..models import SERVO_PAPER, servomechanism
from ..simulation import SimulationResult, simulate
from .common import BenchmarkResult, gamma_by_rule, metric_rows

__all__ = ["STEP_SAMPLE", "run_servo"]

#: The reference steps at sample 17 (t = 3.4 s). Inferred, not printed: the paper's peak
#: times 25 and 33 for the preview and the adaptive designs differ by the 8 samples our
#: designs' peaks differ by, and both fit sample indices with a step at sample 17.
STEP_SAMPLE = 17
SAMPLES = 200  # 40 s


def run_servo(progress: Callable[[str], None] | None = None) -> BenchmarkResult:
    """The three designs of Table 1 on the nominal servo, stepped after the start."""
    tick = progress or (lambda _msg: None)
    servo = servomechanism()
    P = SERVO_PAPER
    r = np.zeros(SAMPLES)
    r[STEP_SAMPLE:] = 1.0
    runs: dict[str, SimulationResult] = {}

    # Adaptive control without preview (Theorem 3.1, model (12) = the nominal LQ loop)
    mrac0 = design_mrac(servo, Q=P.Q, R=P.R, Gamma=0.0)
    g_mrac = gamma_by_rule(mrac0, simulate(servo, mrac0, r))
    runs["adaptive"] = simulate(servo, design_mrac(servo, Q=P.Q, R=P.R, Gamma=g_mrac), r)
    tick("servo: adaptive control")
    # Classical H-infinity preview, h = 7, Q = 20, R = 1, gamma = 27.36
    preview = design_preview(servo, Q=P.Q, R=P.R, horizon=P.horizon, gamma=P.gamma)
    runs["preview"] = simulate(servo, preview, r)
    tick("servo: classical preview")
    # Adaptive preview control, h = 7, on the same H-infinity design
    # the reproduction's reading of the paper's APC: normalized law, tracking model, preview gains
    # adapted inside a ball of their own size (projection_fraction=1), not the library's safe default
    apc0 = design_apc(servo, Q=P.Q, R=P.R, horizon=P.horizon, gamma=P.gamma, Gamma=0.0, **PAPER_APC)
    g_apc = gamma_by_rule(apc0, simulate(servo, apc0, r))
    runs["apc"] = simulate(servo, design_apc(servo, Q=P.Q, R=P.R, horizon=P.horizon, gamma=P.gamma,
                                             Gamma=g_apc, **PAPER_APC), r)
    tick("servo: adaptive preview")
    # beyond the paper: the self-tuning preview controller with its defaults, on the same design;
    # on the nominal plant it has nothing to learn and should stay the classical controller
    runs["self_tuning"] = simulate(servo, design_self_tuning(servo, Q=P.Q, R=P.R, horizon=P.horizon,
                                                             gamma=P.gamma), r)
    tick("servo: self-tuning preview")
    rows = metric_rows("servo", "linear", runs, ("theta_L",), STEP_SAMPLE)
    choices = {
        "model": "ZOH at 0.2 s of two unit inertias, spring 1.25, input -1 on the motor "
                 "(the printed A, B to their 4 decimals)",
        "form": "integral (error system, Katayama et al. 1985)",
        "Q": P.Q, "R": P.R, "gamma": P.gamma, "horizon": P.horizon,
        "step_sample": STEP_SAMPLE, "samples": SAMPLES, "dt": servo.dt,
        "Gamma_adaptive": g_mrac, "Gamma_apc": g_apc,
        "Gamma_rule": "normalized law, mu = 1, Gamma = g I on the adapted entries, "
                      "g = 1 / max_k |zeta_a(k)|^2 on the design's own nominal run with Gamma = 0",
        "adaptive_reference_model": "(12): A_m = A + B Kx*, B_m = B Kr* (LQ with C'QC, R; unit DC gain)",
        "apc_reference_model": "tracking: the ideal servo (docs/adaptive.md), projection 'auto'",
    }
    return BenchmarkResult("servo", tuple(rows), {"linear": runs}, ("theta_L",), choices, STEP_SAMPLE)
