"""Checks of the paper's assumptions H1-H3 for a preview design problem.

H1  (A, B) is stabilizable.
H2  [[A - e^{j theta} I, B], [C_z, D_z]] has full column rank for every theta,
    where (C_z, D_z) map the state and the control into the weighted output
    z of the chosen form (the paper's eq (1) calls z "the controlled output or
    the tracking error"). With R > 0 this holds if and only if the pair
    (C~, A~), A~ = A - B (D_z' D_z)^{-1} D_z' C_z, C~ = (I - D_z D_z^+) C_z,
    has no unobservable mode on the unit circle. It is the condition under
    which the Riccati equations have a stabilizing solution.
H3  The preview length h is a non-negative integer.

The integral (error-system) form also needs, for the core (Phi, G) to be
stabilizable, rank [[A - I, B], [C, D]] = n + p: no transmission zero of the
plant at z = 1 and at least as many inputs as outputs (Katayama et al. 1985).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import scipy.linalg as sla

from ._validation import FloatArray, check_horizon
from .augmentation import PreviewProblem, build_problem
from .errors import DesignError
from .model import DiscreteSystem
from .options import Form

__all__ = ["AssumptionCheck", "AssumptionReport", "check_assumptions"]

_UNIT_TOL = 1e-6  # |lambda| within this of 1 counts as on the unit circle


@dataclass(frozen=True)
class AssumptionCheck:
    """One assumption: its name, whether it holds, and a readable detail."""

    name: str
    holds: bool
    detail: str
    remedy: str = ""


@dataclass(frozen=True)
class AssumptionReport:
    """The result of :func:`check_assumptions`, one line per assumption."""

    form: str
    checks: tuple[AssumptionCheck, ...]

    @property
    def ok(self) -> bool:
        """True when every assumption holds."""
        return all(c.holds for c in self.checks)

    @property
    def failed(self) -> tuple[AssumptionCheck, ...]:
        return tuple(c for c in self.checks if not c.holds)

    def __str__(self) -> str:
        width = max(len(c.name) for c in self.checks)
        lines = [f"Assumptions for the {self.form} preview design:"]
        for c in self.checks:
            mark = "ok  " if c.holds else "FAIL"
            lines.append(f"  [{mark}] {c.name:<{width}}  {c.detail}")
        return "\n".join(lines)

    def raise_if_failed(self) -> None:
        """Raise :class:`DesignError` naming the first failed assumption."""
        for c in self.checks:
            if not c.holds:
                hint = f"; {c.remedy}" if c.remedy else ""
                raise DesignError(f"assumption {c.name} fails: {c.detail}{hint}")


def _orth(M: FloatArray, tol: float) -> FloatArray:
    if M.size == 0:
        return np.zeros((M.shape[0], 0))
    u, s, _ = np.linalg.svd(M, full_matrices=False)
    return u[:, s > tol]


def _uncontrollable_modes(A: FloatArray, B: FloatArray) -> FloatArray:
    """Eigenvalues of A on the complement of the controllable subspace of (A, B).

    Built with an orthogonal Krylov staircase, so the rank decisions are made
    on singular values of [B, AB, ...], not on perturbed eigenvalues.
    """
    n = A.shape[0]
    scale = max(float(np.abs(A).max()), float(np.abs(B).max()) if B.size else 0.0, 1e-300)
    tol = 1e-10 * scale * max(n, 1)
    V = _orth(B, tol)
    while 0 < V.shape[1] < n:
        W = A @ V
        W = W - V @ (V.T @ W)
        W = W - V @ (V.T @ W)  # re-orthogonalize once
        new = _orth(W, tol)
        if new.shape[1] == 0:
            break
        V = _orth(np.hstack([V, new]), tol)
    if V.shape[1] >= n:
        return np.zeros(0, dtype=complex)
    U = sla.null_space(V.T) if V.shape[1] else np.eye(n)
    return np.linalg.eigvals(U.T @ A @ U)


def _fmt(vals: FloatArray) -> str:
    return ", ".join(f"{complex(v).real:.4g}{complex(v).imag:+.4g}j" for v in vals)


def _h1(A: FloatArray, B: FloatArray) -> AssumptionCheck:
    modes = _uncontrollable_modes(A, B)
    bad = modes[np.abs(modes) >= 1.0 - 1e-9]
    if bad.size:
        return AssumptionCheck(
            "H1",
            False,
            f"(A, B) is not stabilizable: uncontrollable modes on or outside the unit circle at "
            f"z = {_fmt(bad)}",
            "check B (an actuator missing?) or remove the uncontrollable unstable mode",
        )
    return AssumptionCheck("H1", True, "(A, B) is stabilizable")


def _h2(prob: PreviewProblem) -> AssumptionCheck:
    Phi, G, Cz, Dz = prob.Phi, prob.G, prob.Cz, prob.Dz
    DtD = Dz.T @ Dz
    At = Phi - G @ np.linalg.solve(DtD, Dz.T @ Cz)
    Ct = Cz - Dz @ np.linalg.solve(DtD, Dz.T @ Cz)
    modes = _uncontrollable_modes(At.T, Ct.T)  # unobservable modes of (Ct, At)
    bad = modes[np.abs(np.abs(modes) - 1.0) < _UNIT_TOL]
    if bad.size:
        return AssumptionCheck(
            "H2",
            False,
            "[A - e^{j theta} I, B; C_z, D_z] loses column rank on the unit circle: modes at "
            f"z = {_fmt(bad)} are not seen by the weighted output",
            "weigh the states that carry these modes (Q on the output, or Qx)",
        )
    return AssumptionCheck("H2", True, "full column rank on the unit circle for the weighted output")


def _zero_at_one(sysm: DiscreteSystem) -> AssumptionCheck:
    n, p = sysm.n, sysm.p
    M = np.block([[sysm.A - np.eye(n), sysm.B], [sysm.C, sysm.D]])
    s = np.linalg.svd(M, compute_uv=False)
    tol = 1e-10 * max(float(s.max()), 1e-300) * max(M.shape)
    rank = int((s > tol).sum())
    if rank < n + p:
        why = (
            f"fewer inputs (m = {sysm.m}) than outputs (p = {p})"
            if sysm.m < p
            else "the plant has a transmission zero at z = 1"
        )
        return AssumptionCheck(
            "no zero at z=1",
            False,
            f"rank [A - I, B; C, D] = {rank} < n + p = {n + p}: {why}, so integral action "
            "cannot be stabilized",
            "use form='plain', or remove the zero at z = 1",
        )
    return AssumptionCheck("no zero at z=1", True, "rank [A - I, B; C, D] = n + p")


def assumptions_of(prob: PreviewProblem) -> AssumptionReport:
    """The assumption report for an already built design problem."""
    sysm = prob.system
    checks = [_h1(sysm.A, sysm.B)]
    if prob.form == "integral":
        checks.append(_zero_at_one(sysm))
    if all(c.holds for c in checks):
        checks.append(_h2(prob))
    else:
        checks.append(AssumptionCheck("H2", False, "not checked: the core is not stabilizable"))
    checks.append(AssumptionCheck("H3", True, f"preview length h = {prob.horizon} >= 0"))
    return AssumptionReport(prob.form, tuple(checks))


def check_assumptions(
    system: DiscreteSystem,
    *,
    Q: object = 1.0,
    R: object = 1.0,
    horizon: int = 0,
    form: Form = "integral",
    Qx: object = None,
) -> AssumptionReport:
    """Check H1-H3 (and, for the integral form, no zero at z = 1).

    Examples
    --------
    >>> import previewctl as pc
    >>> print(pc.check_assumptions(pc.models.servomechanism(), Q=20, R=1, horizon=7))
    Assumptions for the integral preview design:
      [ok  ] H1              (A, B) is stabilizable
      [ok  ] no zero at z=1  rank [A - I, B; C, D] = n + p
      [ok  ] H2              full column rank on the unit circle for the weighted output
      [ok  ] H3              preview length h = 7 >= 0
    """
    h = check_horizon(horizon)
    try:
        prob = build_problem(system, Q=Q, R=R, horizon=h, form=form, Qx=Qx)
    except DesignError as exc:
        return AssumptionReport(form, (AssumptionCheck("form", False, str(exc)),))
    return assumptions_of(prob)
