"""Preview gains without forming the augmented system.

LQ (Katayama et al. 1985; Tomizuka & Rosenthal 1979)
----------------------------------------------------
The delay line is autonomous and its samples enter the core only through
``s_0``, so the core block of the augmented solution is the plant-sized DARE
solution ``X`` and the cross blocks follow a linear recursion,

.. math::

    N_0 = A_c^T X \\Psi + (C_z + D_z K_X)^T H_s, \\qquad N_j = A_c^T N_{j-1},

with ``A_c = Phi + G K_X``, ``R_b = D_z'D_z + G'XG``. The gains are

.. math::

    K_X = -R_b^{-1}(G^T X \\Phi + D_z^T C_z), \\quad
    K_{s_0} = -R_b^{-1}(G^T X \\Psi + D_z^T H_s), \\quad
    K_{s_j} = -R_b^{-1} G^T N_{j-1} \\; (j \\ge 1),

O(L N0^2) work and memory O(L N0 q).

H-infinity (the game equation (8) and gains (9))
------------------------------------------------
Write the value of the game with the penalty ``-gamma^2 |s|^2`` charged when
a sample *reaches the core* (``U = xi' P xi - gamma^2 sum_j |s_j|^2``) and
let ``U^(j)`` be ``U`` maximized over all but the first ``j`` samples of the
delay line. Because a sample chosen by the maximizer travels ``L`` steps
before it acts, one finds ``U^(j)(X, s_0..s_{j-1}) = min_u [|z|^2 -
gamma^2 |s_0|^2 + U^(j-1)(X+, s_1..s_{j-1})]``: each level is one *LQ*
Riccati step of the core, and the bottom level ``U^(0)`` is the value of the
core game in which the disturbance ``s_0`` is known to the controller,
``X_0`` the stabilizing solution of the plant-sized game equation

.. math::

    X = \\Phi^T X \\Phi + C_z^T C_z - Y^T V^{-1} Y,\\;
    V = \\begin{bmatrix} D_z^T D_z & D_z^T H_s \\\\ H_s^T D_z & H_s^T H_s - \\gamma^2 I
    \\end{bmatrix} + [G\\;\\Psi]^T X [G\\;\\Psi],\\;
    Y = [G\\;\\Psi]^T X \\Phi + [D_z\\;H_s]^T C_z.

Hence the core block of ``P`` is ``X_L``, the LQ Riccati map applied ``L``
times to ``X_0``; the controller is the minimizer of the top level (it is
eq (9)'s gain); the cross blocks are products of the level closed loops
``A_{c,j}``; and ``W`` of eq (9) is the last diagonal block, obtained by a
rank-``q`` downdate per level:

.. math::

    W = -D_L,\\quad D_1 = S_{ss}(X_0) - \\gamma^2 I,\\quad
    D_{j} = D_{j-1} - T_{j-1}^T G R_{b,j}^{-1} G^T T_{j-1},\\quad
    T_j = A_{c,j}^T T_{j-1},\\; T_1 = N_0^{(1)}.

The levels converge to the stabilizing LQ solution (each is one LQ Riccati
step), and from there on every level is the LQ one. The recursion therefore
stops at the first level ``c`` at which the test of
:mod:`previewctl.design.convergence` proves every later level within
``LEVEL_RTOL ||X||`` of the limit, and finishes in closed form: the top
gains and cross blocks are the LQ block recursion, the rest are the ``c``
bottom vectors times one power of the LQ closed loop, and ``W`` adds a
Stein sum by doubling. Cost: ``c`` levels (the servo: 134-190) plus
``O(sqrt L)`` small products, instead of ``L`` levels.

The existence conditions of eq (8)-(9) are then checked on this data: ``X_0``
stabilizing (which makes ``P`` stabilizing), ``W > 0``, and ``Phi + G K_X``
stable (with ``W > 0`` the Lyapunov identity ``P - A_cl' P A_cl >= 0`` makes
this equivalent to ``P >= 0``). The derivation is in ``docs/design.md``;
``tests/test_structured_vs_augmented.py`` checks every block against the
augmented solve.
"""

from __future__ import annotations

import math

import numpy as np
from scipy.linalg import lapack

from .._validation import FloatArray
from .augmentation import PreviewProblem
from .convergence import (
    LEVEL_RTOL,
    START_RTOL,
    LevelLimit,
    certified_stable,
    level_bound,
    level_bounds,
    limit_of,
    powers_rows,
    stein_sum,
    w_tail_bound,
)
from .riccati import RESIDUAL_TOL, RiccatiSolution, solve_dare, warm_dare
from .solution import (
    DEFINITE_TOL,
    STABILITY_MARGIN,
    GainSolution,
    Infeasible,
    check_closed_loop,
    check_w,
)

__all__ = ["structured_hinf", "structured_lq"]

_posv = lapack.dposv
#: horizons from which the levels are formed at once (:meth:`_Levels._closed_form`); below, one by one
CLOSED_FORM_MIN = 64


def structured_lq(prob: PreviewProblem, *, warm: FloatArray | None = None) -> GainSolution:
    """LQ preview gains from the plant-sized DARE and the recursion above.

    ``warm``: a solution of a nearby core equation to start Newton's method
    from (:func:`~previewctl.design.riccati.warm_dare`; the same solution, the
    same checks, a fraction of the cost).
    """
    Phi, G, Psi, Cz, Dz, Hs, L = prob.Phi, prob.G, prob.Psi, prob.Cz, prob.Dz, prob.Hs, prob.L
    if warm is None:
        sol = solve_dare(Phi, G, Cz.T @ Cz, Dz.T @ Dz, Cz.T @ Dz)
    else:
        sol = warm_dare(Phi, G, Cz.T @ Cz, Dz.T @ Dz, Cz.T @ Dz, warm)
    if sol is None or sol.residual > RESIDUAL_TOL:
        raise Infeasible(
            "the LQ Riccati equation of the core has no stabilizing solution", "riccati"
        )
    if sol.radius >= 1.0 - STABILITY_MARGIN:
        raise Infeasible(
            f"the LQ closed loop is not stable (spectral radius {sol.radius:.6g})", "stability"
        )
    X, Kx = sol.X, sol.K
    Rb = Dz.T @ Dz + G.T @ X @ G
    Ac = Phi + G @ Kx
    m, N0, q = G.shape[1], Phi.shape[0], Psi.shape[1]
    K_slots = np.empty((L, m, q))
    P_cross = np.empty((L, N0, q))
    if L:
        # N_0 = Ac' X Psi + (Cz + Dz Kx)' Hs ; K_s0 = -Rb^-1 (G' X Psi + Dz' Hs)
        N = Ac.T @ X @ Psi + (Cz + Dz @ Kx).T @ Hs
        K_slots[0] = -np.linalg.solve(Rb, G.T @ X @ Psi + Dz.T @ Hs)
        # N_j = Ac'^j N_0 by doubling: with the columns N_0 .. N_{s-1} known, the next s are
        # Ac'^s times them (one product) and Ac'^2s = (Ac'^s)^2 -- about 2 log2(L) small products
        # instead of L (the long-horizon walking designs have L in the thousands). The blocks are
        # the columns of one (N0, L q) matrix, N_j in columns j q .. (j + 1) q
        cols = np.empty((N0, L * q))
        cols[:, :q] = N
        power = Ac.T
        done = 1
        while done < L:
            step = min(done, L - done)
            np.matmul(power, cols[:, : step * q], out=cols[:, done * q : (done + step) * q])
            done += step
            if done < L:
                power = power @ power
        P_cross[:] = cols.reshape(N0, L, q).transpose(1, 0, 2)
        # K_sj = -Rb^-1 G' N_{j-1}, j >= 1
        RbG = np.linalg.solve(Rb, G.T)
        K_slots[1:] = (-RbG @ cols[:, : (L - 1) * q]).reshape(m, L - 1, q).transpose(1, 0, 2)
    return GainSolution(
        K_core=Kx,
        K_slots=K_slots,
        P_core=X,
        P_cross=P_cross,
        W=None,
        closed_loop_poles=np.linalg.eigvals(Ac),
        game_radius=None,
        residual=sol.residual,
    )


def core_game(prob: PreviewProblem, gamma: float, warm: FloatArray | None = None) -> RiccatiSolution:
    """Stabilizing solution of the plant-sized game equation; raises Infeasible.

    ``warm``: the solution of a nearby game equation to start Newton's method from
    (:func:`~previewctl.design.riccati.warm_dare`).
    """
    Phi, G, Psi, Cz, Dz, Hs = prob.Phi, prob.G, prob.Psi, prob.Cz, prob.Dz, prob.Hs
    m, q = G.shape[1], Psi.shape[1]
    Bg = np.hstack([G, Psi])
    Dg = np.hstack([Dz, Hs])
    Rg = Dg.T @ Dg
    Rg[m:, m:] -= gamma**2 * np.eye(q)
    if warm is None:
        sol = solve_dare(Phi, Bg, Cz.T @ Cz, Rg, Cz.T @ Dg)
    else:
        sol = warm_dare(Phi, Bg, Cz.T @ Cz, Rg, Cz.T @ Dg, warm)
    if sol is None or sol.residual > RESIDUAL_TOL:
        raise Infeasible(
            "the game Riccati equation (8) has no stabilizing solution at this gamma", "riccati"
        )
    if sol.radius >= 1.0 - STABILITY_MARGIN:
        raise Infeasible(
            "the solution of the game Riccati equation (8) is not stabilizing "
            f"(worst-case closed-loop spectral radius {sol.radius:.6g})",
            "stabilizing",
        )
    return sol


def structured_hinf(
    prob: PreviewProblem,
    gamma: float,
    *,
    gains: bool = True,
    converge: bool = True,
    warm: FloatArray | None = None,
) -> GainSolution:
    """H-infinity preview gains by the level recursion of the module docstring.

    With ``converge=True`` the recursion stops at the first level allowed by
    the test of :mod:`previewctl.design.convergence` and finishes with the LQ
    block recursion and a closed-form tail; ``converge=False`` runs all ``L``
    levels (the reference of the tests). ``warm``: the core game solution ``X_0``
    of a nearby problem (``GainSolution.game_X``), to start Newton's method from.
    """
    Phi, G, Psi, Hs, L = prob.Phi, prob.G, prob.Psi, prob.Hs, prob.L
    m, N0, q = G.shape[1], Phi.shape[0], Psi.shape[1]
    sol0 = core_game(prob, gamma, warm)
    X0 = sol0.X
    g2 = gamma**2
    if L == 0:
        # no delay line: u acts before w, so the w-block must be concave:
        # W = gamma^2 I - Hs'Hs - Psi' X Psi > 0   (eq (9) with Lbar = Psi)
        W = g2 * np.eye(q) - Hs.T @ Hs - Psi.T @ X0 @ Psi
        check_w(W, g2)
        Kx = sol0.K[:m]
        Ac = Phi + G @ Kx
        check_closed_loop(Ac)
        return GainSolution(
            K_core=Kx,
            K_slots=np.empty((0, m, q)),
            P_core=X0,
            P_cross=np.empty((0, N0, q)),
            W=W,
            closed_loop_poles=np.linalg.eigvals(Ac),
            game_radius=sol0.radius,
            residual=sol0.residual,
            game_X=X0,
        )
    lv = _Levels(prob, X0, g2, converge)
    if lv.limit is not None:
        short = _assemble_converged(prob, lv, g2, gains)
        if short is not None:
            K_core, K_slots, P_core, P_cross, W, poles = short
            return GainSolution(
                K_core=K_core,
                K_slots=K_slots,
                P_core=P_core,
                P_cross=P_cross,
                W=W,
                closed_loop_poles=poles,
                game_radius=sol0.radius,
                residual=sol0.residual,
                levels=lv.stop,
                game_X=X0,
            )
        # the shortened checks could not decide: run every level
        lv = _Levels(prob, X0, g2, converge=False)
    return _assemble_full(prob, lv, g2, gains, sol0)


def _spd_inverse(Rb: FloatArray, Im: FloatArray) -> FloatArray:
    """``Rb^{-1}`` by Cholesky (LAPACK ``posv``, a fraction of ``np.linalg.solve``'s call cost)."""
    inv, info = _posv(Rb, Im)[1:]
    if info == 0:
        return inv
    return np.linalg.solve(Rb, Im)  # not positive definite: as the plain solve would


class _Levels:
    """The levels ``j = 0 .. c-1`` of the recursion (``c = L`` unless it converged).

    ``Acs[j] = A_{c,j}`` (set when the levels ran one by one), ``n0s[j] = N_0^{(j)}`` (arrays over
    ``j``); ``D = -W_c`` and ``T = T_c`` (the
    cross block of the last sample at level ``c``); ``X = X_c``, ``X_prev =
    X_{c-1}``; ``limit`` is set when the recursion stopped at ``c = stop < L``
    by the convergence test, with ``beta`` its bound.
    """

    def __init__(self, prob: PreviewProblem, X0: FloatArray, g2: float, converge: bool) -> None:
        Phi, G, Psi, Cz, Dz, Hs, L = prob.Phi, prob.G, prob.Psi, prob.Cz, prob.Dz, prob.Hs, prob.L
        m, N0, q = G.shape[1], Phi.shape[0], Psi.shape[1]
        # one product gives every block a level needs:
        # H = [G Phi Psi]' X [G Phi Psi] + [Dz Cz Hs]' [Dz Cz Hs]
        Bc = np.hstack([G, Phi, Psi])
        Ec = np.hstack([Dz, Cz, Hs])
        EcE = Ec.T @ Ec
        iu, ix, i_s = slice(0, m), slice(m, m + N0), slice(m + N0, m + N0 + q)
        self.limit: LevelLimit | None = None
        self.beta = math.inf
        self.stop = L
        self._next_check = 0
        searching = converge and L > 1
        start2 = START_RTOL**2
        X = X_prev = X0
        BcT = Bc.T
        Im = np.eye(m)
        # per level, what the rest of the recursion needs: the first m rows of H (Rb, Yx, Ys), the
        # block H[x, s], Rb^-1 and Rb^-1 Yx; the closed loops, the cross blocks, D and T are formed
        # from them afterwards, for all levels at once (_finish): the loop keeps only the Riccati map
        self._g2I, self._ix, self._is = g2 * np.eye(q), ix, i_s
        self._Hu = np.empty((L, m, m + N0 + q))
        self._Hxs = np.empty((L, N0, q))
        self._RbI = np.empty((L, m, m))
        self._RbYx = np.empty((L, m, N0))
        self._Phi, self._G, self._L = Phi, G, L
        self._done = -1
        self.V: FloatArray | None = None
        # the levels at once when there are enough of them to pay for finding the limit first
        self._lim0: LevelLimit | None = None  # the limit found by _closed_form, for the loop to reuse
        # the closed form's stacks (Delta_j, S_j, A'^j), for _finish's products of the closed loops
        self._cf: tuple[FloatArray, FloatArray, FloatArray] | None = None
        if searching and L >= CLOSED_FORM_MIN and self._closed_form(prob, X0, Bc, EcE):
            return
        H = np.empty((m + N0 + q, m + N0 + q))
        for j in range(L):
            np.matmul(BcT @ X, Bc, out=H)
            H += EcE
            if j == 0:
                self._Hss0 = H[i_s, i_s].copy()
            self._Hu[j] = H[iu]
            self._Hxs[j] = H[ix, i_s]
            Rb, Yx = H[iu, iu], H[iu, ix]
            RbI = self._RbI[j]
            if m == 1:
                RbI[0, 0] = 1.0 / Rb[0, 0]
            else:
                RbI[:] = _spd_inverse(Rb, Im)
            RbYx = np.matmul(RbI, Yx, out=self._RbYx[j])  # = -K_x
            # X_{j+1} = LQ Riccati map of X_j
            X_prev = X
            X = H[ix, ix] - Yx.T @ RbYx
            X += X.T
            X *= 0.5
            c = j + 1  # the level just reached
            if searching and c < L:
                if self.limit is None and j % 4 == 0:
                    dX = X - X_prev
                    if np.vdot(dX, dX) <= start2 * np.vdot(X, X):
                        # the bound falls geometrically: reaching LEVEL_RTOL takes about as many
                        # levels again as reaching START_RTOL did; when fewer remain, stopping
                        # early cannot pay for finding the limit (a cost rule, not an accuracy one)
                        lim = None
                        if L - c >= c:
                            lim = self._lim0 if self._lim0 is not None else limit_of(prob, X)
                        if lim is None:
                            searching = False  # no (trusted) limit: run every level
                        else:
                            self.limit = lim
                if self.limit is not None and c >= self._next_check and self._converged(c, X):
                    self.stop = c
                    break
        else:
            self.limit = None
        self.X, self.X_prev = X, X_prev
        self._finish(self.stop)
        if self.stop == L:
            top = L - 1
            self.Rb_top = self._Hu[top, :, iu].copy()
            self.Kx_top = -self._RbYx[top]
            self.Ys_top = self._Hu[top, :, i_s].copy()

    def _closed_form(self, prob: PreviewProblem, X0: FloatArray, Bc: FloatArray, EcE: FloatArray) -> bool:
        """Every level needed at once, from the LQ limit: ``False`` (nothing set) when unsure.

        With ``X_inf``, ``A``, ``Rb_inf`` the limit's data (:func:`~.convergence.limit_of`),
        ``Delta_0 = X_0 - X_inf = F F'`` and ``S_j = sum_{i<j} A^i G Rb_inf^{-1} G' A'^i``, the
        levels are ``X_j = X_inf + Delta_j``,

        ``Delta_j = A'^j (I + Delta_0 S_j)^{-1} Delta_0 A^j = E_j' (I + F' S_j F)^{-1} E_j``,
        ``E_j = F' A^j``:

        the closed-form solution of the Riccati difference equation (the identity ``Delta_{j+1}
        = A' Delta_j (I + M Delta_j)^{-1} A``, ``M = G Rb_inf^{-1} G'``, of :mod:`~.convergence`,
        iterated). Only for ``Delta_0 >= 0`` (the servo's case), where ``I + F' S_j F`` is positive
        definite and its Cholesky factor needs no pivoting; ``A^j`` and ``S_j`` come by doubling
        and the factorizations run on the whole stack at once, so the levels cost some fifty numpy
        calls on stacks of plant-sized matrices instead of a dozen per level (issue 25). The stack stops
        where ``tr(A'^j |Delta_0| A^j Z)`` (a bound of the error of every later level when
        ``Delta_0 >= 0``) reaches the target; the stop level is then the first of them that passes
        the test of :meth:`_converged` (every level is screened, not every fourth), and the level
        data are those of the loop, to round-off. ``False`` sends the design to the loop: no
        trusted limit, an indefinite ``Delta_0``, no level of the stack that passes, or a horizon
        that ends first.
        """
        G, L = prob.G, prob.L
        N0 = prob.Phi.shape[0]
        lim = self._lim0 = limit_of(prob, X0)
        if lim is None:
            return False
        D0 = X0 - lim.X
        lam, V = np.linalg.eigh(0.5 * (D0 + D0.T))
        target = LEVEL_RTOL * lim.x_norm
        big = float(np.abs(lam).max(initial=0.0))
        if not np.all(np.isfinite(lam)):
            return False
        keep = np.abs(lam) > 1e-15 * max(big, lim.x_norm)
        # Delta_0 = F F' (round-off-sized eigenvalues dropped)
        F = V[:, keep] * np.sqrt(np.abs(lam[keep]))
        r = F.shape[1]
        if r == 0 or not np.all(lam[keep] > 0):
            # an indefinite Delta_0 (the integral form's game can lie below the LQ value in some
            # directions): the levels can move far away before they converge, I + Delta_0 S_j nears
            # singularity there, and the closed form loses digits the loop keeps (1e-12 of the
            # levels, measured on a non-minimum-phase plant): the loop
            return False
        # powers A'^j (stored transposed: A'^(a+b) = A'^a A'^b is one product on the stack) up to a cap
        # where the decay rho(A)^2 per level, with room for a transient, must have reached the target
        rate = -2.0 * math.log(min(max(lim.radius, 1e-3), 0.999))
        need = 1 + int(math.log(max(lim.z_cond * big, target) / target) / rate)
        # first up to need + 16 levels, then, if no level passes there, up to the cap (issue 25: the
        # servo's first passing level is within the first part, 137 of need = 169)
        cap = min(L, 2 * need + 16)
        AT = lim.A.T
        PT = np.empty((cap + 1, N0, N0))
        PT[0], PT[1] = np.eye(N0), AT
        Et = np.empty((cap + 1, N0, r))
        t = np.empty(cap + 1)
        done = 1
        passing = np.empty(0, dtype=np.intp)
        for part in (min(cap, need + 16), cap):
            first = done + 1 if done > 1 else 0
            while done < part:
                step = min(done, part - done)
                block = PT[1 : step + 1].reshape(-1, N0) @ PT[done]
                PT[done + 1 : done + 1 + step] = block.reshape(step, N0, N0)
                done += step
            # E_j' = A'^j F; t_j = tr(A'^j Delta_0 A^j Z) bounds every level's error from j on
            # (products of a stack and one matrix as one product of the stacked rows: numpy's broadcast
            # matmul on small matrices runs a slow loop)
            n = done + 1 - first
            Et[first : done + 1] = (PT[first : done + 1].reshape(-1, N0) @ F).reshape(n, N0, r)
            Enew = Et[first : done + 1]
            ZEt = (lim.Z @ Enew.transpose(1, 0, 2).reshape(N0, -1)).reshape(N0, n, r).transpose(1, 0, 2)
            t[first : done + 1] = np.einsum("jar,jar->j", Enew, ZEt)
            passing = np.flatnonzero(t[1 : done + 1] <= target)
            if passing.size or done >= cap:
                break
        if passing.size == 0:
            # not converged within the horizon (or the cap): the loop runs every level, bit for bit the
            # full recursion, as it did before the levels were formed at once
            return False
        # a few more: the computed bound carries round-off (within the powers formed)
        C = min(L, int(passing[0]) + 1 + 4, done)
        # S_j = sum_{i<j} A^i M A'^i, j <= C, M = G Rb^-1 G' = Gh Gh' (Gh = G Lr'^-1, Rb = Lr Lr'):
        # the prefix sums of h_i h_i', h_i = A^i Gh = (A'^i)' Gh, and with them K_j = I + F' S_j F,
        # the prefix sums of (F' h_i)(F' h_i)' (issue 25: before, S_j by doubling and F' S_j F from it)
        m = G.shape[1]
        Gh: FloatArray
        if m == 1:
            rb = float(lim.Rb[0, 0])
            if not rb > 0.0:
                return False
            Gh = G / math.sqrt(rb)
        else:
            try:
                Lr = np.linalg.cholesky(lim.Rb)
            except np.linalg.LinAlgError:
                return False
            Gh = np.linalg.solve(Lr, G.T).T
        h = (Gh.T @ PT[:C].transpose(1, 0, 2).reshape(N0, -1)).reshape(m, C, N0).transpose(1, 2, 0)
        S = np.empty((C + 1, N0, N0))
        S[0] = 0.0
        np.cumsum(h * h.transpose(0, 2, 1) if m == 1 else h @ h.transpose(0, 2, 1), axis=0, out=S[1:])
        u = (F.T @ h.transpose(1, 0, 2).reshape(N0, -1)).reshape(r, C, m).transpose(1, 0, 2)  # F' h_i
        K = np.empty((C + 1, r, r))  # F' S_j F, then I + F' S_j F
        K[0] = 0.0
        np.cumsum(u * u.transpose(0, 2, 1) if m == 1 else u @ u.transpose(0, 2, 1), axis=0, out=K[1:])
        K[:, np.arange(r), np.arange(r)] += 1.0
        Ej = Et[: C + 1].transpose(0, 2, 1)  # E_j = F' A^j (r, N0)
        # K_j = I + F' S_j F is positive definite: its Cholesky factors L_j (over the whole stack),
        # W_j = L_j^-1 E_j by forward substitution (one row of all levels at a time), Delta_j = W_j' W_j
        try:
            Lk = np.linalg.cholesky(K)
        except np.linalg.LinAlgError:
            return False
        Wt = np.empty((C + 1, r, N0))
        Wt[:, 0] = Ej[:, 0] / Lk[:, 0, 0, None]
        for k in range(1, r):
            Wt[:, k] = (Ej[:, k] - (Lk[:, k, None, :k] @ Wt[:, :k])[:, 0]) / Lk[:, k, k, None]
        Dj = Wt.transpose(0, 2, 1) @ Wt
        if not np.all(np.isfinite(Dj)):
            return False
        Xs = lim.X + Dj
        Xs[0] = X0
        self.limit = lim
        self._cf = (Dj, S, PT)
        self._fill(Xs[:C], Bc, EcE)
        # the first level whose bound reaches the target and whose W_c > 0: the screen of the loop
        # (a lower bound of the bound) first, then the bounds of the screened levels at once
        screens = np.sqrt(np.einsum("jab,jab->j", Dj[1:C], Dj[1:C])) * lim.screen
        cand = np.flatnonzero(screens <= target) + 1
        if cand.size:
            betas = level_bounds(lim, Dj[cand])
            for c, beta in zip(cand[betas <= target], betas[betas <= target], strict=True):
                self._finish(int(c))
                if float(np.linalg.eigvalsh(-0.5 * (self.D + self.D.T)).min()) > 0.0:
                    self.beta, self.stop = float(beta), int(c)
                    self.X, self.X_prev = Xs[c], Xs[c - 1]
                    return True
        # no level within those formed passes: the loop decides
        self.limit = None
        self._done = -1
        self._cf = None
        return False

    def _fill(self, Xs: FloatArray, Bc: FloatArray, EcE: FloatArray) -> None:
        """The per-level data of the loop below for the levels ``X_0 .. X_{c-1}`` given at once."""
        c = Xs.shape[0]
        m = self._Hu.shape[1]
        n0, k = Bc.shape
        XB = (Xs.reshape(-1, n0) @ Bc).reshape(c, n0, k)
        H = (np.ascontiguousarray(XB.transpose(0, 2, 1)).reshape(-1, n0) @ Bc).reshape(c, k, k)  # Bc' X_j Bc
        H += EcE
        self._Hss0 = H[0, self._is, self._is].copy()
        self._Hu[:c] = H[:, :m]
        self._Hxs[:c] = H[:, self._ix, self._is]
        Rb, Yx = H[:, :m, :m], H[:, :m, self._ix]
        if m == 1:
            self._RbI[:c] = 1.0 / Rb
        else:
            self._RbI[:c] = np.linalg.inv(Rb)
        np.matmul(self._RbI[:c], Yx, out=self._RbYx[:c])

    def _finish(self, c: int) -> None:
        """``Acs``, ``n0s`` of the levels ``0 .. c-1``, ``D = -W_c``, ``T = T_c``, ``V`` (all levels at once).

        ``A_{c,j} = Phi - G Rb_j^-1 Yx_j``; ``N_0^{(j)} = H_j[x, s] - (Rb_j^-1 Yx_j)' Ys_j`` (``= Ac' X
        Psi + (Cz + Dz Kx)' Hs``); ``D_1`` the ``s_0`` block of ``U^(1)`` minus ``gamma^2``, ``T_1 =
        N_0^{(0)}``, then ``D_j = D_{j-1} - v' Rb_j^-1 v`` with ``v = G' T_{j-1}`` and ``T_j = A_{c,j}'
        T_{j-1}``. When the recursion stopped early (``c < L``) also ``V[i] = A_{c,c-1}' ... A_{c,i+1}'
        N_0^{(i)}`` (:func:`_assemble_converged`): one pass over the levels gives both, the columns
        ``[N_0^{(0)} .. N_0^{(j-1)}]`` multiplied by ``A_{c,j}'`` at level ``j``, the first of them
        being ``T_j`` (:meth:`_products`; issue 25: before, a second pass of matrix products). When
        the levels were formed at once and stopped early, the closed form gives them without the
        pass and without ``Acs`` (:meth:`_closed_form_products`).
        """
        if c == self._done:
            return
        i_s = self._is
        RbYx, RbI = self._RbYx[:c], self._RbI[:c]
        Ys = self._Hu[:c, :, i_s]
        if RbYx.shape[1] == 1:  # one input: an outer product per level, broadcast
            self.n0s = self._Hxs[:c] - RbYx.transpose(0, 2, 1) * Ys
        else:
            self.n0s = self._Hxs[:c] - RbYx.transpose(0, 2, 1) @ Ys
        # the s_0 block of U^(1): the u-minimized core game block minus gamma^2
        D = self._Hss0 - self._g2I - Ys[0].T @ RbI[0] @ Ys[0]
        T = self.n0s[0]
        q = T.shape[1]
        self.V = None
        if self._cf is not None and 1 < c < self._L:
            downdate, T = self._closed_form_products(c)
            D = D - downdate
        else:
            self.Acs = self._Phi - self._G @ RbYx
            if c > 1:
                Ts, T = self._products(c)
                V = self._G.T @ Ts  # v_j = G' T_{j-1}, j = 1 .. c-1, (c-1, m, q)
                # sum_j v_j' Rb_j^-1 v_j as one product of the stacked rows
                RV = V * RbI[1:] if V.shape[1] == 1 else RbI[1:] @ V
                D = D - V.reshape(-1, q).T @ RV.reshape(-1, q)
        self.D, self.T = D, T
        self._done = c

    def _products(self, c: int) -> tuple[FloatArray, FloatArray]:
        """``T_0 .. T_{c-2}`` and ``T_c`` (and ``V`` when ``c < L``) from the closed loops, level by level."""
        T = self.n0s[0]
        N0, q = T.shape
        Ts = np.empty((c - 1, N0, q))  # T_0 .. T_{c-2}
        AcT = self.Acs.transpose(0, 2, 1)
        if c < self._L:
            # cols[:, i q : (i + 1) q] holds N_0^{(i)} times the closed loops A_{c,j}' of the
            # levels j = i+1 .. j_now: after level j the first block is T_j
            cols = np.ascontiguousarray(self.n0s.transpose(1, 0, 2)).reshape(N0, c * q)
            Ts[0] = T
            for j in range(1, c):
                cols[:, : j * q] = AcT[j] @ cols[:, : j * q]
                if j < c - 1:
                    Ts[j] = cols[:, :q]
            T = cols[:, :q].copy()
            self.V = cols.reshape(N0, c, q).transpose(1, 0, 2)
        else:
            Ts[0] = T
            for j in range(1, c - 1):
                np.matmul(AcT[j], Ts[j - 1], out=Ts[j])
            T = self.Acs[c - 1].T @ Ts[c - 2]
        return Ts, T

    def _closed_form_products(self, c: int) -> tuple[FloatArray, FloatArray]:
        """:meth:`_products`' sums and products from the closed form's stacks, without a pass over the levels.

        The closed loop of level ``j`` is ``A_{c,j} = (I + M Delta_j)^{-1} A`` and its input weight
        ``G Rb_j^{-1} G' = (I + M Delta_j)^{-1} M`` (``K_j - K_inf = -Rb_j^{-1} G' Delta_j A``,
        ``Rb_j = Rb_inf + G' Delta_j G`` and the push-through identity). By induction on ``n``, with
        ``Delta_{j+1} = A' Delta_j A_{c,j}`` and ``S_{n+1} = M + A S_n A'``, the products of
        consecutive closed loops and their Gramians are

        ``Pi_{a,n} = A_{c,a} ... A_{c,a+n-1} = (I + S_n Delta_a)^{-1} A^n``,
        ``sum_{k<n} Pi_{a,k} G Rb_{a+k}^{-1} G' Pi_{a,k}' = (I + S_n Delta_a)^{-1} S_n``,

        so ``V_i = A'^{c-1-i} (I + Delta_{i+1} S_{c-1-i})^{-1} N_0^{(i)}``, ``T_c = V_0`` and the
        downdate of ``D`` is ``sum_{j=1}^{c-1} v_j' Rb_j^{-1} v_j = N' S_{c-1} (I + Delta_1
        S_{c-1})^{-1} N`` (``N = N_0^{(0)}``): one stacked solve of ``c`` plant-sized systems and
        one stacked product, in place of ``c`` products of growing width (issue 25: 0.25 of a
        1.8 ms design at h = 1000). ``Delta_j >= 0`` and ``S_j >= 0`` here (the closed form's
        case), so the eigenvalues of ``I + Delta S`` are real and at least 1. Returns the downdate
        and ``T_c``; sets ``V``.
        """
        Dj, S, PT = self._cf  # type: ignore[misc]
        n0s = self.n0s
        N0 = n0s.shape[1]
        up = np.arange(c - 1, -1, -1)  # c-1-i for i = 0 .. c-1
        # (I + Delta_{i+1} S_{c-1-i}) y_i = N_0^{(i)}, i < c
        lhs = np.matmul(Dj[1 : c + 1], S[up])
        lhs[:, np.arange(N0), np.arange(N0)] += 1.0
        y = np.linalg.solve(lhs, n0s)
        self.V = PT[up] @ y
        downdate = (S[c - 1] @ n0s[0]).T @ y[0]
        return downdate, self.V[0].copy()

    def _converged(self, c: int, X: FloatArray) -> bool:
        lim = self.limit
        assert lim is not None
        if c < self._next_check:
            return False
        target = LEVEL_RTOL * lim.x_norm
        # the levels approach the limit about as rho(A)^2 per level: after a failed look, do not
        # look again before the bound can have reached the tolerance (a cost rule; stopping
        # later than the first passing level is always allowed)
        rate = -2.0 * math.log(min(max(lim.radius, 1e-3), 0.999))
        # cheap screen first: the bound is at least ||Delta||_F min(1, cond Z / sqrt(N0))
        dX = X - lim.X
        screen = math.sqrt(float(np.vdot(dX, dX))) * lim.screen
        if screen > target:
            self._next_check = c + max(1, int(math.log(screen / target) / rate))
            return False
        beta = level_bound(lim, X)
        if beta > target:
            self._next_check = c + max(1, int(math.log(beta / target) / rate))
            return False
        # Delta_c >= 0 (which the bound needs) holds when W_c > 0
        self._finish(c)
        D = self.D
        if float(np.linalg.eigvalsh(-0.5 * (D + D.T)).min()) <= 0.0:
            return False
        self.beta = beta
        return True


Assembled = tuple[FloatArray, FloatArray, FloatArray, FloatArray, FloatArray, FloatArray]


def _assemble_converged(prob: PreviewProblem, lv: _Levels, g2: float, gains: bool) -> Assembled | None:
    """Gains, blocks and W when the levels ``c .. L-1`` are the LQ limit; ``None`` if undecided.

    With ``A``, ``K``, ``Rb``, ``N = A' X Psi + (Cz + Dz K)' Hs`` the limit's data and
    ``V_i = A_{c,c-1}' ... A_{c,i+1}' N_0^{(i)}`` (``i < c``, independent of ``L``):

    * ``P_cross[k] = A'^k N`` (``k <= L-1-c``), ``P_cross[L-1-i] = A'^{L-c} V_i``;
    * ``K_slots[0] = -Rb^{-1} (G' X Psi + Dz' Hs)``, ``K_slots[k+1] = -Rb^{-1} G' A'^k N``
      (``k <= L-2-c``), ``K_slots[L-1-i] = -Rb^{-1} G' A'^{L-1-c} V_i``;
    * ``W = W_c + T_c' S_{L-c} T_c``, ``S_n = sum_{i<n} A^i G Rb^{-1} G' A'^i``.
    """
    lim = lv.limit
    assert lim is not None
    Phi, G, Psi, Cz, Dz, Hs, L = prob.Phi, prob.G, prob.Psi, prob.Cz, prob.Dz, prob.Hs, prob.L
    m, N0, q = G.shape[1], Phi.shape[0], Psi.shape[1]
    c = lv.stop
    A, Rb, X = lim.A, lim.Rb, lim.X
    # the existence conditions, decided as the full recursion would decide them
    if not certified_stable(lim, lv.beta):
        return None
    RbG = np.linalg.solve(Rb, G.T)
    M = G @ RbG
    # S_{L-c} = S_{L-1-c} + A^(L-1-c) M A'^(L-1-c); A^(L-1-c) is also the tail's power
    S, A_pow = stein_sum(A, M, L - 1 - c)
    S = S + A_pow @ M @ A_pow.T
    S = 0.5 * (S + S.T)
    Wc = -0.5 * (lv.D + lv.D.T)
    T = lv.T
    W = Wc + T.T @ S @ T
    W = 0.5 * (W + W.T)
    e_w = w_tail_bound(lim, T, lv.X_prev, float(np.linalg.eigvalsh(Wc).max()))
    if e_w is None:
        return None
    margin = float(np.linalg.eigvalsh(W).min()) - DEFINITE_TOL * g2
    if margin <= e_w:
        if margin > -e_w:
            return None  # within the bound of the threshold: let the full recursion decide
        check_w(W, g2)  # raises: the full W is below the threshold too
    if not gains:
        return lim.K, np.empty((L, m, q)), X, np.empty((L, N0, q)), W, lim.poles
    AT = A.T
    N = AT @ X @ Psi + (Cz + Dz @ lim.K).T @ Hs
    # the blocks transposed, one row block each (Pt[k] = P_cross[k]', Kt[k] = K_slots[k]'): for one
    # previewed channel (q = 1) the rows are the blocks' own memory, so the powers are written where
    # the result is read, with no strided copy of the 8 N0 L bytes between the doubling's products
    # (issue 25: the servo at h = 1e5, 6.2 ms against 8.1 with the copies)
    Pt = np.empty((L, q, N0))
    Kt = np.empty((L, q, m))
    rows, krows = Pt.reshape(L * q, N0), Kt.reshape(L * q, m)
    # the LQ part: P_cross[k]' = N' A^k, k = 0 .. L-1-c, and K_slots[k + 1]' = -P_cross[k]' G Rb^-1
    powers_rows(A, N.T, L - c, rows)
    Kt[0] = -np.linalg.solve(Rb, G.T @ X @ Psi + Dz.T @ Hs).T
    np.matmul(rows[: (L - 1 - c) * q], -RbG.T, out=krows[q : (L - c) * q])
    # the tail: V_i for i = c-1 .. 0 (formed with T_c by _finish), then one power of A' for all
    V = lv.V
    if V is None:  # c = 1: no closed loop between the bottom level and the top
        V = lv.n0s[:c]
    Vs = V[::-1].transpose(1, 0, 2).reshape(N0, c * q)  # i = c-1, ..., 0
    ATp = A_pow.T  # A'^(L-1-c), from the Stein sum's doubling
    Kt[L - c :] = (-RbG @ ATp @ Vs).reshape(m, c, q).transpose(1, 2, 0)
    Pt[L - c :] = (AT @ ATp @ Vs).reshape(N0, c, q).transpose(1, 2, 0)
    K_slots = np.ascontiguousarray(Kt.transpose(0, 2, 1))  # a view when m = 1 or q = 1
    P_cross = np.ascontiguousarray(Pt.transpose(0, 2, 1))
    return lim.K, K_slots, X, P_cross, W, lim.poles


def _assemble_full(
    prob: PreviewProblem, lv: _Levels, g2: float, gains: bool, sol0: RiccatiSolution
) -> GainSolution:
    Phi, G, Psi, L = prob.Phi, prob.G, prob.Psi, prob.L
    m, N0, q = G.shape[1], Phi.shape[0], Psi.shape[1]
    Acs, n0s = lv.Acs, lv.n0s
    W = -0.5 * (lv.D + lv.D.T)
    check_w(W, g2)
    check_closed_loop(Acs[L - 1])
    Rb_top, Kx_top, Ys_top = lv.Rb_top, lv.Kx_top, lv.Ys_top

    K_slots = np.empty((L, m, q))
    P_cross = np.empty((L, N0, q))
    if gains:
        # slot 0: -Rb^-1 (G' X_{L-1} Psi + Dz' Hs)
        K_slots[0] = -np.linalg.solve(Rb_top, Ys_top)
        # slot k+1: -Rb^-1 G' N^(L-1)_k, N^(L-1)_k = Ac_{L-1}' ... Ac_{L-k}' N^(L-1-k)_0
        Z = G.T.copy()
        RbI = np.linalg.inv(Rb_top)
        for k in range(L - 1):
            if k:
                Z = Z @ Acs[L - 1 - k].T  # A_{c,L-k} is stored at index L-k-1
            K_slots[k + 1] = -RbI @ (Z @ n0s[L - 2 - k])
        # cross blocks of P at the top level: N^(L)_k = Ac_L' ... Ac_{L-k+1}' N^(L-k)_0
        M = np.eye(N0)
        for k in range(L):
            if k:
                M = M @ Acs[L - k].T  # A_{c,L-k+1}
            P_cross[k] = M @ n0s[L - 1 - k]
    return GainSolution(
        K_core=Kx_top,
        K_slots=K_slots,
        P_core=lv.X,
        P_cross=P_cross,
        W=W,
        closed_loop_poles=np.linalg.eigvals(Acs[L - 1]),
        game_radius=sol0.radius,
        residual=sol0.residual,
        game_X=sol0.X,
    )
