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

import dataclasses
import functools
import math
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any, Literal

import numpy as np

from ..adaptive import design_apc, design_mrac, design_self_tuning
from ..adaptive.design import PAPER_APC
from ..design import design_preview, minimal_gamma
from ..models import SERVO_PAPER, helicopter, helicopter_nonlinear, servomechanism
from ..options import HelicopterDiscretization, Variant
from ..simulation import SimulationResult, simulate
from .common import BenchmarkResult, MetricRow, gamma_by_rule, metric_rows
from .paper import PAPER_TABLES

#: the fitted rows' APC: the paper's law (15), repaired, with the reproduction's other options
PAPER_LAW_APC = {**PAPER_APC, "law": "paper"}

__all__ = [
    "CLASSICAL_TARGETS",
    "COMMAND",
    "FITTED",
    "FITTED_PLANT",
    "GAMMA_SCAN",
    "HORIZON",
    "OVERSHOOT_TOL",
    "ClassicalNumbers",
    "FittedReading",
    "apc_wins",
    "classical_numbers",
    "run_helicopter",
]

COMMAND = (0.9, 0.5)  # [theta, psi], rad
HORIZON = 10
FITTED_PLANT = "fitted-raw"  # the plant name of the fitted reading's rows
STEP_SAMPLE = 10  # the command starts at t = 5 s, after the start, so the preview sees it
SAMPLES = 120  # 60 s at 0.5 s


@functools.cache
def gamma_margin() -> float:
    """The servo's printed gamma over its minimal gamma without preview (1.113)."""
    P = SERVO_PAPER
    return P.gamma / minimal_gamma(servomechanism(), Q=P.Q, R=P.R, horizon=0)


# -- the fit of the classical preview rows (benchmarks/fit_helicopter.py) -------------------

Synthesis = Literal["lq", "hinf"]

#: the paper's classical-preview numbers the fit matches: (settling sample, IAE sum) per channel,
#: Tables 2-3; both print "-" for the overshoot
CLASSICAL_TARGETS: dict[str, tuple[float, float]] = {
    ch: (float(PAPER_TABLES["helicopter"][ch]["preview"]["settling_time"] or math.nan),
         float(PAPER_TABLES["helicopter"][ch]["preview"]["iae"] or math.nan))
    for ch in ("theta", "psi")
}
#: the overshoot (%) below which a response counts as the paper's "-" in the constrained fit
OVERSHOOT_TOL = 0.5


@dataclass(frozen=True)
class ClassicalNumbers:
    """The classical preview design of one reading, weights and synthesis, on its own plant.

    ``overshoot``, ``settling`` (sample index, 2 % band, interpolated) and ``iae``
    (sum over samples) are ``(theta, psi)`` pairs, in the conventions of the
    report's rows (:func:`~previewctl.reproduce.common.metric_rows`); ``u_max``
    is the largest input deviation (V). ``ok`` is False when the design is
    infeasible or the run diverges (the errors are then infinite).
    """

    overshoot: tuple[float, float]
    settling: tuple[float, float]
    iae: tuple[float, float]
    u_max: float
    gamma: float | None
    ok: bool

    @property
    def errors(self) -> tuple[float, float, float, float]:
        """Relative errors of theta settling, theta IAE, psi settling, psi IAE against the paper."""
        out = []
        for c, ch in enumerate(("theta", "psi")):
            ts, iae = CLASSICAL_TARGETS[ch]
            out += [abs(self.settling[c] / ts - 1.0), abs(self.iae[c] / iae - 1.0)]
        return (out[0], out[1], out[2], out[3]) if self.ok else (math.inf,) * 4

    @property
    def error(self) -> float:
        """The fit error: the worst of the four relative errors (:attr:`errors`)."""
        return max(self.errors)

    def objective(self, overshoot_tol: float | None = OVERSHOOT_TOL) -> float:
        """:attr:`error`, plus, with ``overshoot_tol``, each point (%) of overshoot above it.

        The paper prints "-" for both overshoots; with ``overshoot_tol = 0.5`` a
        response overshooting by 1.5 % pays 1.0 (a 100 % error) on top of its
        four-number error. ``None``: the four numbers only.
        """
        excess = 0.0 if overshoot_tol is None else max(0.0, max(self.overshoot) - overshoot_tol)
        return self.error + excess


@dataclass(frozen=True)
class FittedReading:
    """A reading of the appendix model and the weights fitted to the classical rows.

    Found by ``benchmarks/fit_helicopter.py`` (``docs/reproduction.md``), not
    chosen by hand; ``tests/test_helicopter_fit.py`` reruns the search on this
    reading and checks these weights are its minimum.
    """

    variant: Variant
    discretization: HelicopterDiscretization
    q: tuple[float, float]
    r: tuple[float, float]
    error: float  # the fit error the script reports (ClassicalNumbers.error)


#: the fitted reading of benchmarks/fit_helicopter.py (of the best "-" fits, the tie with the smallest
#: input), LQ synthesis; the weights to the 4 digits the script prints
FITTED = FittedReading("equations-no-l", "raw", (4.622, 1.300), (1.0, 0.5337), 0.0094)


_INF2 = (math.inf, math.inf)
_FAILED = ClassicalNumbers(_INF2, _INF2, _INF2, math.inf, None, False)


def classical_numbers(
    variant: Variant,
    discretization: HelicopterDiscretization,
    q: tuple[float, float],
    r: tuple[float, float],
    synthesis: Synthesis = "lq",
) -> ClassicalNumbers:
    """The classical preview row of one reading: ``Q = diag(q)``, ``R = diag(r)``, h = 10.

    ``synthesis="lq"`` is the LQ preview design (``gamma = None``); ``"hinf"``
    the H-infinity design at the servo's margin over the no-preview minimal
    gamma (:func:`gamma_margin`), the rule of the report's other rows.
    Integral form, the command of :data:`COMMAND` from :data:`STEP_SAMPLE`.
    """
    model = helicopter(variant=variant, discretization=discretization)
    Q, R = np.diag(np.asarray(q, dtype=float)), np.diag(np.asarray(r, dtype=float))
    try:
        gamma = None if synthesis == "lq" else gamma_margin() * minimal_gamma(model, Q=Q, R=R, horizon=0)
        ctrl = design_preview(model, Q=Q, R=R, horizon=HORIZON, gamma=gamma)
    except (ValueError, np.linalg.LinAlgError):
        return _FAILED
    res = simulate(model, ctrl, _command(), on_divergence="flag", divergence_bound=1e3, start="positional")
    return dataclasses.replace(_numbers(res), gamma=gamma)


def _command() -> np.ndarray:
    r = np.zeros((SAMPLES, 2))
    r[STEP_SAMPLE:] = COMMAND
    return r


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


Runs = ClassicalNumbers | SimulationResult


def apc_wins(apc: Runs, classical: Runs) -> bool:
    """Whether APC beats classical preview on all four: theta and psi IAE and settling sample."""
    a, c = (_numbers(x) if isinstance(x, SimulationResult) else x for x in (apc, classical))
    return all(a.iae[i] < c.iae[i] and a.settling[i] < c.settling[i] for i in range(2))


def _numbers(res: SimulationResult) -> ClassicalNumbers:
    """The four numbers (and overshoots) of one run, in the conventions of the report's rows."""
    if res.diverged:
        return _FAILED
    rows = metric_rows("helicopter", "-", {"-": res}, ("theta", "psi"), STEP_SAMPLE)
    settle = [math.inf if x.settling_sample is None else x.settling_sample for x in rows]
    return ClassicalNumbers((rows[0].overshoot_pct, rows[1].overshoot_pct), (settle[0], settle[1]),
                            (rows[0].iae_sum, rows[1].iae_sum), float(np.abs(res.u).max()), None, True)


_DISCRETIZATIONS = {"zoh": "zero-order hold at 0.5 s", "euler": "forward Euler at 0.5 s",
                    "raw": "the continuous A, B of appendix A used as the discrete model"}

#: the Gammas of the scan for the window in which APC beats classical preview (fitted plant)
GAMMA_SCAN = np.geomspace(1e-4, 1.0, 41)


def _fitted(r: np.ndarray, tick: Callable[[str], None]) -> tuple[dict[str, SimulationResult], dict[str, Any]]:
    """The fitted reading (:data:`FITTED`): classical (LQ) preview, APC (paper's law), MRAC, self-tuning."""
    F = FITTED
    model = helicopter(variant=F.variant, discretization=F.discretization)
    Q, R = np.diag(F.q), np.diag(F.r)
    mrac0 = design_mrac(model, Q=Q, R=R, Gamma=0.0)
    apc0 = design_apc(model, Q=Q, R=R, horizon=HORIZON, Gamma=0.0, **PAPER_LAW_APC)
    g_mrac = gamma_by_rule(mrac0, simulate(model, mrac0, r))
    g_apc = gamma_by_rule(apc0, simulate(model, apc0, r))
    designs = {
        "adaptive": design_mrac(model, Q=Q, R=R, Gamma=g_mrac),
        "preview": design_preview(model, Q=Q, R=R, horizon=HORIZON),
        "apc": design_apc(model, Q=Q, R=R, horizon=HORIZON, Gamma=g_apc, **PAPER_LAW_APC),
        "self_tuning": design_self_tuning(model, Q=Q, R=R, horizon=HORIZON),
    }
    runs = {}
    for name, ctrl in designs.items():
        runs[name] = simulate(model, ctrl, r, on_divergence="flag", divergence_bound=1e3, start="positional")
        tick(f"helicopter: {name} on the {FITTED_PLANT} plant")
    # where in Gamma APC (paper's law) beats the classical row on all four numbers, and on the three
    # other than psi's IAE (which moves by fractions of a percent, docs/reproduction.md)
    classical = _numbers(runs["preview"])
    scan = [(float(g), _numbers(simulate(model, design_apc(model, Q=Q, R=R, horizon=HORIZON, Gamma=float(g),
                                                           **PAPER_LAW_APC), r, on_divergence="flag",
                                         divergence_bound=1e3))) for g in GAMMA_SCAN]
    wins = [g for g, a in scan if apc_wins(a, classical)]
    three = [g for g, a in scan if a.iae[0] < classical.iae[0] and a.settling[0] < classical.settling[0]
             and a.settling[1] < classical.settling[1]]
    window = f"[{min(wins):.3g}, {max(wins):.3g}]" if wins else "none"
    window3 = f"[{min(three):.3g}, {max(three):.3g}]" if three else "none"
    choice = {
        "reading": f"variant={F.variant!r}, discretization={F.discretization!r} "
                   f"({_DISCRETIZATIONS[F.discretization]})",
        "Q": f"diag{F.q}", "R": f"diag{F.r}",
        "fitted": "3 free weights (q_theta, q_psi, r_psi) against 4 printed numbers (theta and psi "
                  "settling and IAE of the classical row) and its two '-' overshoots, after a search "
                  "over 14 readings x 3 discretizations (benchmarks/fit_helicopter.py)",
        "fit_error": f"{F.error:.4f} (worst relative error of the four numbers)",
        "preview": "LQ preview (gamma = infinity), the synthesis of the fit",
        "apc": "law='paper', error_model='tracking', adapt='preview', on the same LQ design",
        "Gamma_adaptive": g_mrac, "Gamma_apc": g_apc,
        "Gamma_apc_rule_wins": apc_wins(runs["apc"], runs["preview"]),
        "Gamma_window_apc_wins": f"{window} (of {len(GAMMA_SCAN)} log-spaced Gammas in [1e-4, 1], "
                                 f"{len(wins)} beat classical preview on theta and psi IAE and settling; "
                                 "as Gamma -> 0 APC tends to the classical design)",
        "Gamma_window_apc_wins_but_psi_iae": f"{window3} ({len(three)} Gammas: theta IAE and both settling "
                                             "samples better)",
    }
    return runs, choice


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
                # |x| < 20 (rad, rad/s) is reported as diverged, not integrated further; the
                # paper's positional law (2) from zero, chosen, so no PreviewStartWarning
                runs[plant_name][name] = simulate(plant, ctrl, r, on_divergence="flag", divergence_bound=20.0,
                                                  start="positional")
                tick(f"helicopter: {name} on the {plant_name} plant")
            rows += metric_rows("helicopter", plant_name, runs[plant_name], ("theta", "psi"), STEP_SAMPLE)
    fitted_runs, choices[FITTED_PLANT] = _fitted(r, tick)
    runs[FITTED_PLANT] = fitted_runs
    rows += metric_rows("helicopter", FITTED_PLANT, fitted_runs, ("theta", "psi"), STEP_SAMPLE)
    return BenchmarkResult("helicopter", tuple(rows), runs, ("theta", "psi"), choices, STEP_SAMPLE)
