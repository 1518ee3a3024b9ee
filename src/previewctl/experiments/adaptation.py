r"""Where adaptation matters: the servo of section 4.1 under plant mismatch and disturbance.

The scenario study of issue 4. The servomechanism of section 4.1 (Takaba
2003) is designed once on its nominal model, with the paper's parameters
``Q = 20, R = 1, gamma = 27.36, h = 7`` (integral form), and the designs below
run on plants that differ from that model:

``"preview"``
    The fixed H-infinity preview controller (:func:`~previewctl.design_preview`).
``"lq"``
    MRAC's nominal controller with ``Gamma = 0`` (LQ state feedback and a
    unit-DC-gain feedforward, no preview): the fixed counterpart of ``"mrac"``,
    so that what MRAC gains from its *design* and from its *adaptation* can
    be told apart.
``"mrac"``
    :func:`~previewctl.design_mrac`, no preview, reference model (12) the
    nominal LQ closed loop.
``"apc"``
    :func:`~previewctl.design_apc` with the reproduction's options
    (:data:`~previewctl.adaptive.design.PAPER_APC`): ``error_model="tracking"``
    (the ideal servo, model error ``[y - r; dx]``), ``adapt="preview"``, the
    preview gains in a ball of their own size (``projection_fraction=1``;
    the library's safe default is 0.02, ``docs/adaptive.md`` section 3b).
``"apc_nominal"``
    :func:`~previewctl.design_apc` with ``error_model="nominal"`` and
    ``adapt="all"``: model following of the nominal preview closed loop.

Scenario families (:class:`Scenario`): the spring stiffness ``k`` and the
load inertia ``J_L`` scaled by ``1 + value``, the input gain ``b`` scaled by
``value``, and a constant unknown input disturbance ``w_u = value`` added at
the plant input from ``t = 0``. The reference is a unit step at ``t_step``
(after the start, so the preview sees it coming).

Adaptation gains (:meth:`AdaptationGains.by_rule`), chosen once, without
looking at any scenario result: the normalized law with step ``mu = 1`` and
``Gamma = g I`` on the adapted regressor entries, with

.. math::  g = 1 / \max_k |\zeta_a(k)|^2

where ``zeta_a`` are the adapted entries of the design's regressor along its
*nominal* step response (design model, ``Gamma = 0``). Then
``Gamma |zeta|^2 <= 1`` on the nominal run, equal to 1 at its peak, where the
normalized step ``mu zeta' Gamma zeta / (1 + zeta' Gamma zeta)`` takes half of
the full one-step correction.

Examples
--------
>>> from previewctl.experiments.adaptation import Scenario, run_scenario
>>> rows = run_scenario(Scenario("input_gain", 0.75))
>>> [row.design for row in rows]
['preview', 'lq', 'mrac', 'apc', 'apc_nominal']
>>> all(row.status == "ok" for row in rows)
True
"""

from __future__ import annotations

import math
from collections.abc import Iterable, Mapping, Sequence
from dataclasses import dataclass, field
from typing import Any, cast

import numpy as np

from .._validation import FloatArray
from ..adaptive import AdaptiveController, design_apc, design_mrac
from ..adaptive.design import PAPER_APC
from ..adaptive.gain_rule import gamma_by_rule
from ..design import PreviewController, design_preview
from ..metrics import step_metrics
from ..models import SERVO_PAPER, servomechanism
from ..options import DesignName, Family, check_option, choices
from ..simulation import SimulationResult, simulate
from ..system import DiscreteSystem

__all__ = [
    "ADAPTIVE",
    "DESIGNS",
    "FAMILIES",
    "AdaptationGains",
    "DesignName",
    "Family",
    "ResultRow",
    "Scenario",
    "StudySetup",
    "closed_loop_radius",
    "default_grid",
    "design_controllers",
    "markdown_pivot",
    "markdown_table",
    "run_grid",
    "run_scenario",
    "simulate_design",
]

FAMILIES: tuple[str, ...] = choices(Family)
DESIGNS: tuple[DesignName, ...] = cast(tuple[DesignName, ...], choices(DesignName))
ADAPTIVE: tuple[DesignName, ...] = ("mrac", "apc", "apc_nominal")

Controller = PreviewController | AdaptiveController


@dataclass(frozen=True)
class StudySetup:
    """The fixed part of the study: nominal servo, design parameters, reference, run.

    Attributes
    ----------
    Q, R, gamma, horizon : float, float, float, int
        The design of section 4.1 (``SERVO_PAPER``): tracking-error weight,
        weight of the control increment (integral form), H-infinity level of
        eq (7) and preview length.
    dt, t_step, t_end : float
        Sample time, time of the unit step of the reference, length of the
        run (``round(t_end / dt)`` samples).
    stiffness, inertia_motor, inertia_load, input_gain : float
        The nominal servo (:func:`~previewctl.models.servomechanism`).
    step : float
        ``mu`` of the normalized law, in (0, 2).
    divergence_bound : float
        A run counts as diverged when ``max |x|`` exceeds it (the states are
        angles and rates, and a working loop moves them by about the unit
        step; 100 is two orders of magnitude beyond that).
    """

    Q: float = SERVO_PAPER.Q
    R: float = SERVO_PAPER.R
    gamma: float | None = SERVO_PAPER.gamma
    horizon: int = SERVO_PAPER.horizon
    dt: float = 0.2
    t_step: float = 5.0
    t_end: float = 60.0
    stiffness: float = 1.25
    inertia_motor: float = 1.0
    inertia_load: float = 1.0
    input_gain: float = -1.0
    step: float = 1.0
    divergence_bound: float = 100.0

    @property
    def steps(self) -> int:
        """Number of samples of a run."""
        return round(self.t_end / self.dt)

    def reference(self) -> FloatArray:
        """The unit step ``r(k) = 1`` for ``k dt >= t_step``, else 0."""
        r = np.zeros(self.steps)
        r[round(self.t_step / self.dt) :] = 1.0
        return r

    def servo(self, **changes: float) -> DiscreteSystem:
        """The servo with the nominal parameters, some of them replaced."""
        kw = {
            "stiffness": self.stiffness,
            "inertia_motor": self.inertia_motor,
            "inertia_load": self.inertia_load,
            "input_gain": self.input_gain,
        }
        kw.update(changes)
        return servomechanism(dt=self.dt, **kw)


@dataclass(frozen=True)
class Scenario:
    """One plant mismatch or disturbance.

    Attributes
    ----------
    family : {"stiffness", "inertia", "input_gain", "disturbance"}
    value : float
        ``stiffness``/``inertia``: relative change, the plant's ``k`` (or
        ``J_L``) is ``(1 + value)`` times the design's (``-0.5`` is -50 %);
        ``input_gain``: the factor on ``b``; ``disturbance``: the constant
        ``w_u`` added to the applied input (in units of ``u``).
    """

    family: Family
    value: float

    def __post_init__(self) -> None:
        check_option("family", self.family, Family)
        v = float(self.value)
        if not math.isfinite(v):
            raise ValueError(f"value must be finite, got {self.value!r}")
        if self.family in ("stiffness", "inertia") and v <= -1.0:
            raise ValueError(f"a relative change of the {self.family} must be > -1 (-100 %), got {v}")
        if self.family == "input_gain" and v <= 0.0:
            raise ValueError(f"the input-gain factor must be positive, got {v}")
        object.__setattr__(self, "value", v)

    @property
    def label(self) -> str:
        """A short name: ``"stiffness -50 %"``, ``"input gain x0.5"``, ``"disturbance 0.3"``."""
        if self.family in ("stiffness", "inertia"):
            return f"{self.family} {100 * self.value:+.0f} %"
        if self.family == "input_gain":
            return f"input gain x{self.value:g}"
        return f"disturbance {self.value:g}"

    @property
    def disturbance(self) -> float:
        """The constant input disturbance ``w_u`` (0 outside the disturbance family)."""
        return self.value if self.family == "disturbance" else 0.0

    def plant(self, setup: StudySetup | None = None) -> DiscreteSystem:
        """The true plant of this scenario."""
        s = StudySetup() if setup is None else setup
        if self.family == "stiffness":
            return s.servo(stiffness=s.stiffness * (1.0 + self.value))
        if self.family == "inertia":
            return s.servo(inertia_load=s.inertia_load * (1.0 + self.value))
        if self.family == "input_gain":
            return s.servo(input_gain=s.input_gain * self.value)
        return s.servo()


def default_grid() -> tuple[Scenario, ...]:
    """The study's grid: ``k``, ``J_L`` -50, -25, 0, +50, +100 %; ``b`` x 0.5 .. 1.5; ``w_u`` 0, 0.1, 0.3."""
    rel = (-0.5, -0.25, 0.0, 0.5, 1.0)
    return (
        *(Scenario("stiffness", v) for v in rel),
        *(Scenario("inertia", v) for v in rel),
        *(Scenario("input_gain", v) for v in (0.5, 0.75, 1.0, 1.25, 1.5)),
        *(Scenario("disturbance", v) for v in (0.0, 0.1, 0.3)),
    )


# -- designs ----------------------------------------------------------------------------------
def _design(name: DesignName, setup: StudySetup, Gamma: float) -> Controller:
    s = setup
    model = s.servo()
    if name == "preview":
        return design_preview(model, Q=s.Q, R=s.R, horizon=s.horizon, gamma=s.gamma)
    if name in ("lq", "mrac"):
        return design_mrac(model, Q=s.Q, R=s.R, Gamma=Gamma if name == "mrac" else 0.0, step=s.step)
    if name == "apc":
        return design_apc(model, Q=s.Q, R=s.R, horizon=s.horizon, gamma=s.gamma, Gamma=Gamma,
                          **{**PAPER_APC, "step": s.step})
    return design_apc(
        model, Q=s.Q, R=s.R, horizon=s.horizon, gamma=s.gamma, Gamma=Gamma, step=s.step,
        error_model="nominal", adapt="all",
    )


@dataclass(frozen=True)
class AdaptationGains:
    """The scalar adaptation gain ``g`` (``Gamma = g I`` on the adapted entries) of each adaptive design.

    Attributes
    ----------
    mrac, apc, apc_nominal : float
    rule : str
        How the values were chosen.
    """

    mrac: float
    apc: float
    apc_nominal: float
    rule: str = field(default="given", compare=False)

    def of(self, design: DesignName) -> float:
        """``g`` of ``design`` (0 for the fixed designs)."""
        return float(getattr(self, design)) if design in ADAPTIVE else 0.0

    def scaled(self, factor: float) -> AdaptationGains:
        """All gains times ``factor`` (``0`` gives the fixed controllers)."""
        return AdaptationGains(
            factor * self.mrac, factor * self.apc, factor * self.apc_nominal,
            rule=f"{factor:g} x ({self.rule})",
        )

    @classmethod
    def by_rule(cls, setup: StudySetup | None = None) -> AdaptationGains:
        """``g = 1 / max_k |zeta_a(k)|^2`` on each design's nominal step response (module docstring)."""
        s = StudySetup() if setup is None else setup
        model, r = s.servo(), s.reference()
        values: dict[str, float] = {}
        for name in ADAPTIVE:
            probe = _design(name, s, 1.0)
            assert isinstance(probe, AdaptiveController)
            adapted = np.diag(probe.law.Gamma) != 0.0
            fixed = _design(name, s, 0.0)
            assert isinstance(fixed, AdaptiveController)
            values[name] = gamma_by_rule(fixed, simulate(model, fixed, r), adapted=adapted)
        return cls(
            values["mrac"], values["apc"], values["apc_nominal"],
            rule="normalized law, mu = 1, Gamma = I / max_k |zeta_a(k)|^2 on the nominal step response",
        )


def design_controllers(
    setup: StudySetup | None = None,
    gains: AdaptationGains | None = None,
    designs: Sequence[DesignName] = DESIGNS,
) -> dict[str, Controller]:
    """The designs of the study, on the nominal model (they do not depend on the scenario)."""
    s = StudySetup() if setup is None else setup
    g = AdaptationGains.by_rule(s) if gains is None else gains
    for name in designs:
        check_option("design", name, DesignName)
    return {name: _design(name, s, g.of(name)) for name in designs}


# -- one run ----------------------------------------------------------------------------------
def simulate_design(
    scenario: Scenario, controller: Controller, setup: StudySetup | None = None, **kw: Any
) -> SimulationResult:
    """Run ``controller`` on the scenario's plant; a divergence is flagged, not raised.

    Extra keywords go to :func:`~previewctl.simulate` (e.g. ``fast=False``).
    """
    s = StudySetup() if setup is None else setup
    return simulate(
        scenario.plant(s), controller, s.reference(), input_disturbance=scenario.disturbance,
        on_divergence="flag", divergence_bound=s.divergence_bound, **kw,
    )


def _final_gains(controller: Controller, res: SimulationResult) -> tuple[FloatArray, FloatArray | None]:
    """``(Kx, Ki)`` in force at the end of the run (``Ki`` None without integral action)."""
    if isinstance(controller, PreviewController):
        return controller.Kx, controller.Ki
    K = res.gains[-1] if res.steps else controller.K0
    Ki = controller.block(K, "s") if controller.integral else None
    return controller.block(K, "x"), Ki


def closed_loop_radius(plant: DiscreteSystem, Kx: FloatArray, Ki: FloatArray | None) -> float:
    """Spectral radius of ``plant`` under ``u = Kx x + Ki s`` (frozen gains, ``D = 0``).

    With ``s(k) = s(k-1) + C x(k) - r(k)`` the state ``[x(k); s(k-1)]`` has
    ``A_cl = [[A + B (Kx + Ki C), B Ki], [C, I]]``; without integral action
    ``A_cl = A + B Kx``.
    """
    A, B, C = plant.A, plant.B, plant.C
    if Ki is None:
        return float(np.max(np.abs(np.linalg.eigvals(A + B @ Kx))))
    Acl = np.block([[A + B @ (Kx + Ki @ C), B @ Ki], [C, np.eye(C.shape[0])]])
    return float(np.max(np.abs(np.linalg.eigvals(Acl))))


@dataclass(frozen=True)
class ResultRow:
    """The outcome of one design on one scenario.

    Attributes
    ----------
    scenario : Scenario
    design : str
    Gamma : float
        The scalar adaptation gain used (0 for the fixed designs).
    iae : float
        ``int |y - r| dt`` (:func:`~previewctl.step_metrics`; the paper's
        tables print the per-sample sum, ``iae / dt``).
    overshoot_pct, settling_time : float
        MATLAB ``stepinfo`` definitions (2 % band, time from the step), with
        the target ``r = 1`` as the final value (not the last sample);
        ``settling_time`` is NaN when the response has not settled by the end.
    effort : float
        ``sum_k u(k)^2 dt``, the applied (controller) input.
    u_max : float
        ``max_k |u(k)|``.
    final_error : float
        ``|y - r|`` at the last sample.
    rho_final : float
        Spectral radius of the true plant's closed loop with the gains in
        force at the end of the run, frozen (exact stability for the fixed
        designs, a diagnostic for the adaptive ones).
    diverged_at : float or None
        Time at which the run diverged (``max |x|`` beyond the bound); the
        metrics are then NaN.
    """

    scenario: Scenario
    design: str
    Gamma: float
    iae: float
    overshoot_pct: float
    settling_time: float
    effort: float
    u_max: float
    final_error: float
    rho_final: float
    diverged_at: float | None = None

    @property
    def status(self) -> str:
        """``"diverged"``, ``"unstable"`` (``rho_final >= 1``) or ``"ok"``."""
        if self.diverged_at is not None:
            return "diverged"
        return "unstable" if self.rho_final >= 1.0 else "ok"


def _row(scenario: Scenario, name: str, Gamma: float, controller: Controller, res: SimulationResult,
         setup: StudySetup) -> ResultRow:
    Kx, Ki = _final_gains(controller, res)
    rho = closed_loop_radius(scenario.plant(setup), Kx, Ki)
    if res.diverged:
        nan = math.nan
        t_div = float(res.diverged_at or 0) * setup.dt
        return ResultRow(scenario, name, Gamma, nan, nan, nan, nan, nan, nan, rho, t_div)
    # shape metrics against the target r = 1, not the last sample: an offset or a slow
    # oscillation then shows as "not settled" instead of settling on itself
    m = step_metrics(res.t, res.y[:, 0], reference=res.r[:, 0], final_value=res.r[-1, 0])
    return ResultRow(
        scenario, name, Gamma,
        iae=float(m.iae),
        overshoot_pct=float(m.overshoot_pct),
        settling_time=float(m.settling_time),
        effort=float(np.sum(res.u**2) * setup.dt),
        u_max=float(np.max(np.abs(res.u))),
        final_error=float(np.abs(res.e[-1]).max()),
        rho_final=rho,
    )


def run_scenario(
    scenario: Scenario,
    *,
    setup: StudySetup | None = None,
    gains: AdaptationGains | None = None,
    designs: Sequence[DesignName] = DESIGNS,
    controllers: Mapping[str, Controller] | None = None,
) -> list[ResultRow]:
    """One row per design on ``scenario`` (designs built by :func:`design_controllers` unless given)."""
    s = StudySetup() if setup is None else setup
    g = AdaptationGains.by_rule(s) if gains is None else gains
    ctrls = design_controllers(s, g, designs) if controllers is None else controllers
    rows = []
    for name in designs:
        res = simulate_design(scenario, ctrls[name], s)
        rows.append(_row(scenario, name, g.of(name), ctrls[name], res, s))
    return rows


def run_grid(
    scenarios: Iterable[Scenario] | None = None,
    *,
    setup: StudySetup | None = None,
    gains: AdaptationGains | None = None,
    designs: Sequence[DesignName] = DESIGNS,
) -> list[ResultRow]:
    """Rows for every scenario (default :func:`default_grid`) and design, the same gains for all."""
    s = StudySetup() if setup is None else setup
    g = AdaptationGains.by_rule(s) if gains is None else gains
    ctrls = design_controllers(s, g, designs)
    grid = default_grid() if scenarios is None else tuple(scenarios)
    rows: list[ResultRow] = []
    for sc in grid:
        rows += run_scenario(sc, setup=s, gains=g, designs=designs, controllers=ctrls)
    return rows


# -- rendering --------------------------------------------------------------------------------
def _fmt(v: float, nan: str = "-") -> str:
    """Three significant digits; integers from 100 up, exponent below 1e-3 and from 1e5 up."""
    if not math.isfinite(v):
        return nan
    a = abs(v)
    if a == 0.0:
        return "0"
    if a >= 1e5 or a < 1e-3:
        return f"{v:.1e}"
    return f"{v:.0f}" if a >= 100 else f"{v:.3g}"


def _status(row: ResultRow) -> str:
    if row.status == "diverged":
        return f"**diverged** at t = {row.diverged_at:.1f} s"
    return "**unstable**" if row.status == "unstable" else "ok"


def markdown_table(rows: Sequence[ResultRow]) -> str:
    """All metrics, one line per row (design and scenario), as a Markdown table.

    ``-`` marks a metric that does not exist: a diverged run, or a response
    that has not settled by the end of the run (settling time).
    """
    head = (
        "| scenario | design | Gamma | IAE | overshoot % | settling s | sum u^2 dt | max abs(u) "
        "| final abs(e) | rho_final | status |"
    )
    lines = [head, "|" + "---|" * 11]
    for r in rows:
        cells = [
            r.scenario.label, r.design, _fmt(r.Gamma), _fmt(r.iae), _fmt(r.overshoot_pct),
            _fmt(r.settling_time), _fmt(r.effort), _fmt(r.u_max), _fmt(r.final_error), f"{r.rho_final:.4f}",
            _status(r),
        ]
        lines.append("| " + " | ".join(cells) + " |")
    return "\n".join(lines) + "\n"


def markdown_pivot(rows: Sequence[ResultRow], metric: str = "iae") -> str:
    """One metric as a scenario x design table; ``div`` for diverged runs, ``*`` for ``rho_final >= 1``."""
    designs = list(dict.fromkeys(r.design for r in rows))
    scenarios = list(dict.fromkeys(r.scenario for r in rows))
    cell = {(r.scenario, r.design): r for r in rows}
    lines = ["| scenario | " + " | ".join(designs) + " |", "|" + "---|" * (len(designs) + 1)]
    for sc in scenarios:
        out = []
        for d in designs:
            r = cell.get((sc, d))
            if r is None:
                out.append("")
            elif r.status == "diverged":
                out.append(f"div ({r.diverged_at:.0f} s)")
            else:
                out.append(_fmt(float(getattr(r, metric))) + ("*" if r.status == "unstable" else ""))
        lines.append(f"| {sc.label} | " + " | ".join(out) + " |")
    return "\n".join(lines) + "\n"
