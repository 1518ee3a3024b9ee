"""The receding-horizon problem of a constrained preview design, built once: :class:`HorizonQP`.

The cost is the library's preview cost (``docs/design.md`` section 1) over the
``N = L`` stages of the delay line, with the unconstrained design's Riccati
solution ``P`` as terminal cost,

.. math::

    J = \\sum_{i=0}^{N-1} |C_z X_i + D_z v_i + H_s s_i|^2 + X_N' P X_N,

which is the infinite-horizon cost of the preview design (after ``N`` stages
the delay line is empty). With the stationary ``P`` the Riccati recursion is
constant, and completing the square stage by stage gives the exact identity

.. math::

    J(v) = J(v^*) + \\sum_{i=0}^{N-1} \\mu_i' \\bar R \\mu_i, \\qquad
    \\mu_i = v_i - K X_i - k_i, \\quad \\bar R = D_z'D_z + G'PG,

where ``v_i* = K X_i + k_i`` is the unconstrained preview law at the state the
plan reaches (``K = K_core``; ``k_i`` its preview terms). In the deviations
``mu`` the Hessian is block diagonal and constant; every constraint row is
``c = c0 + A mu`` with ``c0`` the unconstrained prediction and ``A`` the
Markov parameters of the closed loop ``Phi + G K`` (stable). Its dual is the
problem of :func:`~._solver.dual_active_set` with the constant
``M = 1/2 A blkdiag(R_bar)^-1 A'``, formed here once.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .._limits import check_memory
from .._validation import FloatArray, readonly
from ..design.augmentation import PreviewProblem
from ..design.controller import PreviewController
from ..errors import ConstraintError
from .constraints import INPUT_KINDS, Constraints, Limit

__all__ = ["HorizonQP", "build_horizon"]

#: a row whose sensitivity ``M_jj`` is below this fraction of the largest is out of the inputs' reach
REACH_RTOL = 1e-12


@dataclass(frozen=True, eq=False)
class HorizonQP:
    """The structured QP of every step (matrices fixed at design time; bounds and ``c0`` per step).

    Attributes
    ----------
    N : int
        Stages (the length ``L`` of the delay line: ``h + 1`` plain, ``h`` integral).
    form : str
    Kx, Ks0, Krho, AcT, PPsi, CH : ndarray
        The unconstrained law and its costate recursion (:func:`~._solver.predict`).
    Phix, Gx, Psix : ndarray
        The extended prediction model ``Z = [X; x (integral, state limits); u(k-1) (when needed)]``.
    Cl, Dl : ndarray
        Each limit's quantity as ``Cl Z_t + Dl v_t``.
    row_slot, row_lim : ndarray
        Stage and limit of every row of the QP (sorted by stage).
    M : ndarray, (nr, nr)
        ``1/2 A blkdiag(R_bar)^-1 A'``.
    Amu0 : ndarray, (m, nr)
        ``mu_0 = Amu0 lambda`` (``-1/2 R_bar^-1`` times the stage-0 block of ``A'``).
    Mu : ndarray, (N m, nr)
        ``mu = Mu lambda`` over the whole horizon.
    A : ndarray, (nr, N m)
        The Markov parameters ``c = c0 + A mu``.
    Rb : ndarray, (m, m)
    rho : ndarray, (nr,)
        The L1 price of each row (``inf`` for hard rows).
    rho_fallback : ndarray, (nr,)
        The price when the hard output and state rows give way (``on_infeasible="soften"``).
    tol, inv_norm : ndarray, (nr,)
        Feasibility tolerance of each row (``tol * scale``) and ``1 / sqrt(M_jj)``.
    offset_ch : ndarray, (nr,)
        Output channel of a ``y`` row of the integral form (``y = e + r``), else ``-1``.
    """

    N: int
    form: str
    m: int
    N0: int
    nZ: int
    Kx: FloatArray
    Ks0: FloatArray
    Krho: FloatArray
    AcT: FloatArray
    PPsi: FloatArray
    CH: FloatArray
    Phix: FloatArray
    Gx: FloatArray
    Psix: FloatArray
    Cl: FloatArray
    Dl: FloatArray
    row_slot: FloatArray
    row_lim: FloatArray
    M: FloatArray
    Amu0: FloatArray
    Mu: FloatArray
    A: FloatArray
    Rb: FloatArray
    Rb_inv: FloatArray
    rho: FloatArray
    rho_fallback: FloatArray
    tol: FloatArray
    inv_norm: FloatArray
    offset_ch: FloatArray
    limits: tuple[Limit, ...]
    x_at: int
    u_at: int

    @property
    def rows(self) -> int:
        return int(self.row_slot.shape[0])

    def row_name(self, j: int) -> str:
        lim = self.limits[int(self.row_lim[j])]
        return f"{lim.kind} {lim.name} at stage {int(self.row_slot[j])}"


def _extended(
    prob: PreviewProblem, need_x: bool, need_u: bool
) -> tuple[FloatArray, FloatArray, FloatArray, int, int]:
    """``(Phix, Gx, Psix, x_at, u_at)``: the core with the absolute state and the last input appended."""
    sysm, N0, m, q = prob.system, prob.N0, prob.m, prob.q
    n = sysm.n
    integral = prob.form == "integral"
    x_at = N0 if (integral and need_x) else -1
    u_at = N0 + (n if x_at >= 0 else 0) if need_u else -1
    nZ = N0 + (n if x_at >= 0 else 0) + (m if need_u else 0)
    Phix = np.zeros((nZ, nZ))
    Gx = np.zeros((nZ, m))
    Psix = np.zeros((nZ, q))
    Phix[:N0, :N0] = prob.Phi
    Gx[:N0] = prob.G
    Psix[:N0] = prob.Psi
    p = sysm.p
    if x_at >= 0:
        # x(k+i+1) = x(k+i) + dx(k+i+1) = x + A dx + B du   (the core holds [e; dx])
        Phix[x_at : x_at + n, x_at : x_at + n] = np.eye(n)
        Phix[x_at : x_at + n, p:N0] = sysm.A
        Gx[x_at : x_at + n] = sysm.B
    if u_at >= 0:
        if integral:  # u(k+i) = u(k+i-1) + du(k+i)
            Phix[u_at : u_at + m, u_at : u_at + m] = np.eye(m)
        Gx[u_at : u_at + m] = np.eye(m)  # plain: the slot holds the last u
    return Phix, Gx, Psix, x_at, u_at


def _quantity(
    lim: Limit, prob: PreviewProblem, nZ: int, x_at: int, u_at: int
) -> tuple[FloatArray, FloatArray]:
    """``(Cl row, Dl row)`` of a limit: its quantity at a stage is ``Cl Z_t + Dl v_t``."""
    sysm, m = prob.system, prob.m
    p = sysm.p
    cl, dl = np.zeros(nZ), np.zeros(m)
    integral = prob.form == "integral"
    if lim.kind == "u":
        if integral:
            cl[u_at : u_at + m] = lim.row
        dl[:] = lim.row
    elif lim.kind == "du":
        dl[:] = lim.row
        if not integral:
            cl[u_at : u_at + m] = -lim.row
    elif lim.kind == "y":
        if integral:
            cl[:p] = lim.row  # y = e + r: the reference enters as an offset
        else:
            cl[: sysm.n] = lim.row @ sysm.C
    else:
        if integral:
            cl[x_at : x_at + sysm.n] = lim.row
        else:
            cl[: sysm.n] = lim.row
    return cl, dl


def build_horizon(
    ctrl: PreviewController,
    prob: PreviewProblem,
    constraints: Constraints,
    *,
    tol: float,
) -> HorizonQP:
    """The structured QP of ``ctrl`` (built on ``prob``) under ``constraints``."""
    sysm = prob.system
    if constraints.n != sysm.n or constraints.m != sysm.m or constraints.p != sysm.p:
        raise ConstraintError(
            f"the constraints were built for a system with (n, m, p) = ({constraints.n}, {constraints.m}, "
            f"{constraints.p}), the design model has ({sysm.n}, {sysm.m}, {sysm.p})"
        )
    if constraints.of("y") and prob.form == "plain" and np.any(sysm.D != 0.0):
        raise ConstraintError(
            "output limits need a strictly proper plant (D = 0): y(k+i) would depend on u(k+i)"
        )
    N, N0, m = prob.L, prob.N0, prob.m
    if N < 1:
        raise ConstraintError(
            "a constrained integral-form design needs horizon >= 1 (the horizon has h stages)"
        )
    limits = constraints.limits
    need_x = any(lim.kind == "x" for lim in limits)
    need_u = (
        any(lim.kind == "u" for lim in limits)
        if prob.form == "integral"
        else any(lim.kind == "du" for lim in limits)
    )
    Phix, Gx, Psix, x_at, u_at = _extended(prob, need_x, need_u)
    nZ = Phix.shape[0]
    K = np.asarray(ctrl.K_core, dtype=float)
    P = np.asarray(ctrl.P, dtype=float)
    G, Phi, Psi, Cz, Dz, Hs = prob.G, prob.Phi, prob.Psi, prob.Cz, prob.Dz, prob.Hs
    Rb = Dz.T @ Dz + G.T @ P @ G
    Rb = 0.5 * (Rb + Rb.T)
    Rb_inv = np.linalg.inv(Rb)
    Ac = Phi + G @ K
    # the costate recursion of the previewed samples (docs/design.md section 2)
    Ks0 = -Rb_inv @ (Dz.T @ Hs + G.T @ P @ Psi)
    Krho = -Rb_inv @ G.T
    PPsi = P @ Psi
    CH = (Cz + Dz @ K).T @ Hs
    Kx = np.zeros((m, nZ))
    Kx[:, :N0] = K
    Cl = np.zeros((len(limits), nZ))
    Dl = np.zeros((len(limits), m))
    for a, lim in enumerate(limits):
        Cl[a], Dl[a] = _quantity(lim, prob, nZ, x_at, u_at)
    # the rows, stage by stage: input kinds at 0..N-1, the others at 1..N
    slots, lims = [], []
    for t in range(N + 1):
        for a, lim in enumerate(limits):
            if (lim.kind in INPUT_KINDS and t < N) or (lim.kind not in INPUT_KINDS and t >= 1):
                slots.append(t)
                lims.append(a)
    nr_all = len(slots)
    check_memory(
        f"design_constrained_preview: {nr_all} constraint rows over {N} stages",
        8.0 * nr_all * (2 * nr_all + N * m),
        advice="use fewer limits or a shorter horizon",
    )
    # Markov parameters of the closed loop Phix + Gx Kx: Y_0 = Dl, Y_d = (Cl + Dl Kx) Acx^(d-1) Gx
    Acx = Phix + Gx @ Kx
    Ccl = Cl + Dl @ Kx
    Y = np.zeros((N + 1, len(limits), m))
    Y[0] = Dl
    T = Gx.copy()
    for dd in range(1, N + 1):
        Y[dd] = Ccl @ T
        T = Acx @ T
    A = np.zeros((nr_all, N * m))
    for j, (t, a) in enumerate(zip(slots, lims, strict=True)):
        for l_ in range(min(t, N - 1) + 1):
            A[j, l_ * m : (l_ + 1) * m] = Y[t - l_, a]
    Hinv_At = np.zeros((N * m, nr_all))
    for l_ in range(N):
        Hinv_At[l_ * m : (l_ + 1) * m] = Rb_inv @ A[:, l_ * m : (l_ + 1) * m].T
    M = 0.5 * (A @ Hinv_At)
    diag = np.diag(M).copy()
    keep = diag > REACH_RTOL * max(float(np.max(diag, initial=0.0)), 1e-300)
    idx = np.nonzero(keep)[0]
    A, M, Hinv_At = A[idx], M[np.ix_(idx, idx)], Hinv_At[:, idx]
    M = 0.5 * (M + M.T)
    row_slot = np.asarray(slots, dtype=float)[idx]
    row_lim = np.asarray(lims, dtype=float)[idx]
    scale = np.array([limits[int(a)].scale for a in row_lim])
    inv_norm = 1.0 / np.sqrt(np.diag(M))
    # the price of a soft row: the multiplier that moves the row alone by 1e3 times its bounds' size
    # (its sensitivity is M_jj), or the weight given; the same price for the fallback of hard rows
    default = 1e3 * scale / np.diag(M)
    weight = constraints.soft_weight
    soft_price = default if weight is None else np.full(idx.size, weight)
    soft = np.array([limits[int(a)].soft for a in row_lim], dtype=bool)
    rho = np.where(soft, soft_price, np.inf)
    outputs = np.array([limits[int(a)].kind not in INPUT_KINDS for a in row_lim], dtype=bool)
    rho_fallback = np.where(outputs, soft_price, np.inf)
    offset_ch = np.full(idx.size, -1.0)
    if prob.form == "integral":
        for j, a in enumerate(row_lim):
            lim = limits[int(a)]
            if lim.kind == "y":
                offset_ch[j] = float(np.argmax(lim.row))
    Amu0 = -0.5 * Hinv_At[:m]
    return HorizonQP(
        N=N,
        form=prob.form,
        m=m,
        N0=N0,
        nZ=nZ,
        Kx=readonly(Kx),
        Ks0=readonly(Ks0),
        Krho=readonly(Krho),
        AcT=readonly(Ac.T.copy()),
        PPsi=readonly(PPsi),
        CH=readonly(CH),
        Phix=readonly(Phix),
        Gx=readonly(Gx),
        Psix=readonly(Psix),
        Cl=readonly(Cl),
        Dl=readonly(Dl),
        row_slot=readonly(row_slot),
        row_lim=readonly(row_lim),
        M=readonly(np.ascontiguousarray(M)),
        Amu0=readonly(np.ascontiguousarray(Amu0)),
        Mu=readonly(-0.5 * Hinv_At),
        A=readonly(A),
        Rb=readonly(Rb),
        Rb_inv=readonly(Rb_inv),
        rho=readonly(rho),
        rho_fallback=readonly(rho_fallback),
        tol=readonly(tol * scale),
        inv_norm=readonly(inv_norm),
        offset_ch=readonly(offset_ch),
        limits=limits,
        x_at=x_at,
        u_at=u_at,
    )
