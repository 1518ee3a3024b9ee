"""Section 4.2 and appendix A: the 2DOF helicopter, Tables 2-3 and Figures 3(a)-(b).

The paper gives neither the weights nor gamma for this case. We take the only
ones it prints, the servo's (Q = 20 on each tracking error, R = 1 on each
input increment), and gamma with the servo's printed margin over its
no-preview minimum: 27.36 / gamma_min(servo, h = 0) = 1.113, applied to the
helicopter's gamma_min at h = 0. The same designs run on the linear model
(printed variant), on the nonlinear equations of motion of appendix A about
the equilibrium voltages, and, as a named variant, on the "physical" reading
of the input matrix (models.helicopter docstring).
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

import numpy as np

from ..adaptive import design_apc, design_mrac
from ..adaptive.design import PAPER_APC
from ..design import design_preview, minimal_gamma
from ..models import SERVO_PAPER, helicopter, helicopter_nonlinear, servomechanism
from ..simulation import SimulationResult, simulate
from .common import BenchmarkResult, MetricRow, gamma_by_rule, metric_rows

__all__ = ["COMMAND", "HORIZON", "run_helicopter"]

COMMAND = (0.9, 0.5)  # [theta, psi], rad
HORIZON = 10
STEP_SAMPLE = 10  # the command starts at t = 5 s, after the start, so the preview sees it
SAMPLES = 120  # 60 s at 0.5 s


def gamma_margin() -> float:
    """The servo's printed gamma over its minimal gamma without preview (1.113)."""
    P = SERVO_PAPER
    return P.gamma / minimal_gamma(servomechanism(), Q=P.Q, R=P.R, horizon=0)


def _designs(model: Any, r: np.ndarray, gamma: float) -> tuple[dict[str, Any], dict[str, float]]:
    P = SERVO_PAPER
    Q, R = P.Q * np.eye(2), P.R * np.eye(2)
    mrac0 = design_mrac(model, Q=Q, R=R, Gamma=0.0)
    apc0 = design_apc(model, Q=Q, R=R, horizon=HORIZON, gamma=gamma, Gamma=0.0, **PAPER_APC)
    g_mrac = gamma_by_rule(mrac0, simulate(model, mrac0, r))
    g_apc = gamma_by_rule(apc0, simulate(model, apc0, r))
    designs = {
        "adaptive": design_mrac(model, Q=Q, R=R, Gamma=g_mrac),
        "preview": design_preview(model, Q=Q, R=R, horizon=HORIZON, gamma=gamma),
        "apc": design_apc(model, Q=Q, R=R, horizon=HORIZON, gamma=gamma, Gamma=g_apc, **PAPER_APC),
    }
    return designs, {"Gamma_adaptive": g_mrac, "Gamma_apc": g_apc}


def run_helicopter(progress: Callable[[str], None] | None = None) -> BenchmarkResult:
    """The three designs on the linear, nonlinear and physical-variant helicopter."""
    tick = progress or (lambda _msg: None)
    P = SERVO_PAPER
    r = np.zeros((SAMPLES, 2))
    r[STEP_SAMPLE:] = COMMAND
    margin = gamma_margin()
    rows: list[MetricRow] = []
    runs: dict[str, dict[str, SimulationResult]] = {}
    choices: dict[str, Any] = {
        "dt": 0.5, "horizon": HORIZON, "command": list(COMMAND), "step_sample": STEP_SAMPLE,
        "samples": SAMPLES, "Q": f"{P.Q:g} I", "R": f"{P.R:g} I", "gamma_margin": margin,
        "form": "integral (error system)",
        "Gamma_rule": "as the servo: g = 1 / max_k |zeta_a(k)|^2 on the nominal run with Gamma = 0",
    }
    for variant in ("printed", "physical"):
        model = helicopter(variant=variant)
        g0 = minimal_gamma(model, Q=P.Q * np.eye(2), R=P.R * np.eye(2), horizon=0)
        gamma = margin * g0
        designs, gains = _designs(model, r, gamma)
        choices[variant] = {"gamma_min_h0": g0, "gamma": gamma, **gains}
        plants: dict[str, Any] = {"linear" if variant == "printed" else "linear-physical": model}
        if variant == "printed":
            plants["nonlinear"] = helicopter_nonlinear(variant="printed")
        for plant_name, plant in plants.items():
            runs[plant_name] = {}
            for name, ctrl in designs.items():
                # the nonlinear helicopter can flip over; a run whose state leaves
                # |x| < 20 (rad, rad/s) is reported as diverged, not integrated further
                runs[plant_name][name] = simulate(plant, ctrl, r, on_divergence="flag", divergence_bound=20.0)
                tick(f"helicopter: {name} on the {plant_name} plant")
            rows += metric_rows("helicopter", plant_name, runs[plant_name], ("theta", "psi"), STEP_SAMPLE)
    return BenchmarkResult("helicopter", tuple(rows), runs, ("theta", "psi"), choices, STEP_SAMPLE)
