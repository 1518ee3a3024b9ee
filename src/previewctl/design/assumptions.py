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

How they are decided
--------------------
Each check is a Popov-Belevitch-Hautus (PBH) rank test at the points that
matter, made on data that no longer carries the units of the state:

1. *Balancing.* The state is rescaled by a diagonal of powers of two that
   balances the system matrix ``[[A, B], [C, 0]]`` (Osborne's balance of
   the off-diagonal entries, first of ``A`` alone, then with one input/output
   node carrying ``B`` and ``C``, whose common size is tied to the size of
   ``A``; found by Newton's method on a convex function, see ``_osborne``).
   A diagonal change of units ``A' = T^-1 A T``,
   ``B' = T^-1 B S_u``, ``C' = S_y C T`` is undone up to powers of two (the
   rank conditions are invariant under all three), so the verdicts do not
   depend on the units. Powers of two scale without rounding.
2. *The points that matter.* H1: every eigenvalue ``lambda`` of ``A`` with
   ``|lambda| >= 1 - CIRCLE_BAND``, tested at ``lambda`` itself when it is on
   or outside the unit circle and at its radial projection ``lambda/|lambda|``
   (the nearest point of the closed exterior) when it is just inside. H2:
   every eigenvalue of ``A~`` within ``CIRCLE_BAND`` of the unit circle,
   tested at its projection on the circle, and ``z = 1`` for the integral
   form (the integrators of the error system). The zero check: ``z = 1``.
   Eigenvalues are computed once, in O(n^3); each test is one SVD without
   vectors, or past ``_DIRECT_POINTS`` points, O(n^2) on one Schur form (see
   ``_pbh_margins``): O(n^3 + points n^2), where the old Krylov staircase
   made one SVD per step, O(n^4).
   The checks are functions of read-only data and are kept on the system
   (``DiscreteSystem._derived``): a second design of it looks them up.
3. *The decision.* The assumption fails at a point ``mu`` when the smallest
   singular value of the balanced PBH matrix (``[A - mu I, B]``,
   ``[A~ - mu I; C~]`` or ``[A - I, B; C, D]``) is at most
   ``RANK_TOL * nu``: by Eckart-Young that is exactly when a perturbation of
   the balanced data of relative size ``RANK_TOL`` makes ``mu`` an
   uncontrollable mode, an unobservable mode or a zero. See
   ``RANK_TOL`` and ``CIRCLE_BAND`` for why these values.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

import numpy as np
import scipy.linalg as sla

from .._docs import accepts_models
from .._validation import FloatArray, check_horizon
from ..errors import DesignError
from ..interop import as_system
from ..options import Form
from ..system import DiscreteSystem
from .augmentation import PreviewProblem, build_problem

__all__ = ["CIRCLE_BAND", "RANK_TOL", "AssumptionCheck", "AssumptionReport", "check_assumptions"]

#: Relative distance to a violating system at which an assumption counts as failed.
#: Floor: a system that violates the assumption exactly, stored in double precision,
#: gives a smallest singular value of order ``kappa * n * eps * nu`` after balancing
#: (backward-stable eigenvalue and SVD routines; ``kappa`` the condition number of the
#: offending eigenvalue), below 1e-9 for n up to ~1000 and kappa up to ~4e3. Ceiling: a
#: system within 1e-9 of a violating one has a Riccati solution of size ~1e18 relative,
#: or a closed-loop pole within ~1e-18 of the unit circle, which no double-precision
#: solver resolves; the design would fail or be meaningless there anyway.
RANK_TOL = 1e-9

#: Eigenvalues this close to the unit circle (in modulus) are tested as if they could be
#: on it: the computed eigenvalues of a Jordan block of size k on the circle are off by
#: about eps^(1/k) (1.5e-8 for k = 2, 6e-6 for k = 3, 6e-4 for k = 5). The band only
#: chooses where to test: a mode well inside it but off the circle passes, since its
#: PBH matrix at the projected point is far from singular.
CIRCLE_BAND = 1e-3

_BALANCE_STEPS = 60  # Newton steps at most (from gebal's start: 2-6 on the plants of the tests)
_BALANCE_MAX_STEP = 2.0  # the largest move of one Newton step, in powers of two (4^2 in the squares)
#: balanced: every row and column norm squared within a factor 2^0.1 (3.5 % relative
#: difference, Osborne's own stopping rule)
_BALANCE_RTOL = (2.0**0.1 - 1.0) / (2.0**0.1 + 1.0)
_TWO_LN2 = 2.0 * math.log(2.0)
_gebal = sla.lapack.dgebal
_posv = sla.lapack.dposv
_GEBAL_ROUNDS = 2  # the start of the node's pass: gebal, g, gebal again
_EMPTY = np.zeros(0)
_DIRECT_POINTS = 12  # above: one Schur form, then O(n^2) per point (break-even ~ 10 points at n = 200)
_INVERSE_STEPS = 5  # inverse-iteration steps for the smallest singular value of a triangular factor
_MAX_LOG2_SCALE = 250.0  # each index within 2^+-250 (1e+-75): the log2 sums stay above underflow


@dataclass(frozen=True)
class AssumptionCheck:
    """One assumption: its name, whether it holds, and a readable detail.

    Attributes
    ----------
    name : str
        ``"H1"``, ``"H2"``, ``"H3"``, ``"no zero at z=1"``, ...
    holds : bool
    detail : str
        What was checked (a rank, an eigenvalue).
    remedy : str
        What to change when it fails (``""`` when it holds).
    """

    name: str
    holds: bool
    detail: str
    remedy: str = ""


@dataclass(frozen=True)
class AssumptionReport:
    """The result of :func:`check_assumptions`, one line per assumption.

    Attributes
    ----------
    form : str
        The design form checked (``"integral"`` or ``"plain"``).
    checks : tuple of AssumptionCheck
    """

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


# ----------------------------------------------------------------------------- scaling


def _osborne(
    W: FloatArray, b2: FloatArray, c2: FloatArray, size2: float = 0.0
) -> tuple[FloatArray, float, float]:
    """Balance ``[[A, b], [c', 0]]`` (squared entries ``W``, ``b2``, ``c2``) by a diagonal similarity.

    Returns ``(x, x_node, g)``: the state ``i`` is scaled by ``2^x_i``, the
    input/output node by ``2^x_node``, and ``b`` and ``c`` both by ``2^g``.
    Osborne's balancing in the 2-norm *without* the diagonal (LAPACK's
    ``gebal`` counts the diagonal since 3.5, which leaves a dominant-diagonal
    state in whatever units it came: a decoupled ``x+ = 1.2 x + 1e-12 u``
    would stay as it is): every row and column norm equal. With ``size2 > 0``,
    ``g`` makes ``|b|^2 + |c|^2 = 2 size2``: the size of ``B C`` is a choice of
    the input and output units, fixed here by the size of ``A`` (``size2`` is
    its squared Frobenius norm, diagonal included, which the similarity does not
    shrink) so that it is unit-free. Indices with a zero row or column keep
    their scale (they cannot be balanced).

    The balanced point is the minimum of the convex function

    .. math::

        F(x, x_n, g) = \\sum_{i \\ne j} W_{ij} 4^{x_j - x_i}
            + \\sum_i b_i^2 4^{x_n + g - x_i} + \\sum_i c_i^2 4^{g - x_n + x_i}
            - 2\\,\\mathrm{size2}\\, (2 \\ln 2)\\, g

    (its gradient in ``x_i`` is the column norm squared minus the row norm
    squared of index ``i``; in ``g``, ``|b|^2 + |c|^2 - 2 size2``), found by
    Newton's method with a backtracking line search (Kalantari, Khachiyan and
    Shokoufandeh 1997 for the convexity), started at LAPACK ``gebal``'s power-of-two
    balancing of the matrix with a zero diagonal (``_gebal_start``), which
    already is within a factor of about two of the balanced scales: a few Newton
    steps instead of the tens to hundreds of Osborne sweeps of the first-order
    iteration. Stops when every squared row and column norm agree to a factor ``2^0.1`` (any diagonal
    scaling is a similarity, so stopping early costs invariance, never
    correctness).
    """
    n = W.shape[0]
    node = bool(np.any(b2 > 0.0) and np.any(c2 > 0.0))
    k = n + 2 if node else n
    # the indices that can move: a non-zero row and a non-zero column (B counts in the row, C
    # in the column); the others keep their scale, as in Osborne's iteration
    rows, cols = W.sum(axis=1), W.sum(axis=0)
    if node:
        rows, cols = rows + b2, cols + c2
    live = np.ones(k, dtype=bool)
    live[:n] = (rows > 0.0) & (cols > 0.0)
    if node and size2 <= 0.0:
        live[n + 1] = False
    y = _gebal_start(W, b2, c2, size2, node)
    y[~live] = 0.0
    moves_g = node and bool(live[n + 1])
    # the system matrix's squared entries without the scales: A's, and b's (column n) and c's
    # (row n), which the node's size 2^g multiplies
    if node:
        Wa = np.zeros((n + 1, n + 1))
        Wa[:n, :n] = W
        Wbc = np.zeros((n + 1, n + 1))
        Wbc[:n, n] = b2
        Wbc[n, :n] = c2
        terms = _Terms(Wa, Wbc, size2, live, moves_g)
    else:
        terms = _Terms(W, None, size2, live, moves_g)
    lo, hi = -_MAX_LOG2_SCALE, _MAX_LOG2_SCALE
    every = bool(live.all())
    diag = np.diag_indices(k)
    with np.errstate(over="ignore", invalid="ignore"):
        F, r, J, mismatch = terms(y, True)
        for _ in range(_BALANCE_STEPS):
            if mismatch < _BALANCE_RTOL:
                break
            if not every:
                r[~live] = 0.0
                J[~live, :] = 0.0
                J[:, ~live] = 0.0
            ridge = 1e-12 * float(J[diag].max(initial=0.0)) + 1e-300
            J[diag] += np.where(live, ridge, 1.0) if not every else ridge
            # the Newton step of F: its gradient is 2 ln 2 r, its Hessian 4 ln2^2 J (J + ridge > 0)
            sol, info = _posv(J, r)[1:]
            step = -(sol if info == 0 else np.linalg.lstsq(J, r, rcond=None)[0]) / _TWO_LN2
            cap = float(np.abs(step).max(initial=0.0))
            if cap > _BALANCE_MAX_STEP:
                step *= _BALANCE_MAX_STEP / cap
            slope = _TWO_LN2 * float(r @ step)
            t = 1.0
            y_new = np.clip(y + step, lo, hi)
            F_new, r_new, J_new, m_new = terms(y_new, True)
            while not F_new <= F + 1e-4 * t * slope and t >= 1e-3:  # backtracking (F is convex)
                t *= 0.5
                y_new = np.clip(y + t * step, lo, hi)
                F_new = terms(y_new, False)[0]
            if not F_new < F:
                break  # no decrease left at round-off: as balanced as the data allows
            if t < 1.0:
                F_new, r_new, J_new, m_new = terms(y_new, True)
            y, F, r, J, mismatch = y_new, F_new, r_new, J_new, m_new
    if not node:
        return y[:n], 0.0, 0.0
    return y[:n], float(y[n]), float(y[n + 1]) if size2 > 0.0 else 0.0


class _Terms:
    """``F`` of :func:`_osborne` at ``y = [x, x_n, g]``, with ``r``, ``J`` and the mismatch on request.

    ``2 ln 2 r`` is the gradient of ``F`` and ``4 ln2^2 J`` its Hessian; the mismatch is the
    largest ``|col_i^2 - row_i^2| / (col_i^2 + row_i^2)`` over the live indices of the system
    matrix (and ``| |b|^2 + |c|^2 - 2 size2 |`` relative for ``g``). When ``g`` moves it is
    first set, in ``y``, to its closed-form minimum for the given ``x, x_n`` (``|b|^2 + |c|^2 =
    2 size2``): an exact line search in ``g``, which only lowers ``F``.
    """

    def __init__(
        self, Wa: FloatArray, Wbc: FloatArray | None, size2: float, live: FloatArray, moves_g: bool
    ) -> None:
        self.Wa, self.Wbc, self.size2, self.live, self.moves_g = Wa, Wbc, size2, live, moves_g
        self.k1 = Wa.shape[0]  # the states, and the node when there is one

    def __call__(self, y: FloatArray, derivatives: bool) -> tuple[float, FloatArray, FloatArray, float]:
        k1, Wbc, size2 = self.k1, self.Wbc, self.size2
        s = np.exp2(2.0 * y[:k1])
        O = np.multiply.outer(1.0 / s, s)
        T = self.Wa * O  # squared balanced entries of A ...
        sbc = 0.0
        Tbc = _EMPTY
        if Wbc is None:
            F = float(T.sum())
        else:
            Tbc = Wbc * O  # ... and of b and c, at g = 0
            sbc = float(Tbc.sum())
            if self.moves_g and sbc > 0.0 and math.isfinite(sbc):
                y[k1] = 0.5 * math.log2(2.0 * size2 / sbc)
            g = float(y[k1])
            f = 2.0 ** (2.0 * g)
            Tbc *= f
            sbc *= f
            T += Tbc
            F = float(T.sum()) - 2.0 * size2 * _TWO_LN2 * g
        if not derivatives:
            return F, _EMPTY, _EMPTY, 0.0
        col, row = T.sum(axis=0), T.sum(axis=1)
        d = col + row
        J = -(T + T.T)
        J[np.diag_indices(k1)] = d
        if Wbc is None:
            r = col - row
        else:
            k = k1 + 1
            r = np.empty(k)
            r[:k1] = col - row
            r[k1] = sbc - 2.0 * size2
            Jg = np.empty((k, k))
            Jg[:k1, :k1] = J
            Jg[:k1, k1] = Jg[k1, :k1] = Tbc.sum(axis=0) - Tbc.sum(axis=1)
            Jg[k1, k1] = sbc
            J = Jg
            d = np.append(d, sbc)
        live = self.live
        rel = np.abs(r[live]) / np.where(d[live] > 0.0, d[live], 1.0)
        return F, r, J, float(rel.max(initial=0.0))


def _g_correction(b2: FloatArray, c2: FloatArray, size2: float, y: FloatArray, n: int) -> float:
    """The change of ``g`` that makes ``|b|^2 + |c|^2 = 2 size2`` at ``y`` (the minimum of F in g)."""
    x, xn, g = y[:n], y[n], y[n + 1]
    with np.errstate(over="ignore"):
        s = float(np.sum(b2 * np.exp2(2.0 * (xn + g - x))) + np.sum(c2 * np.exp2(2.0 * (g - xn + x))))
    if not (s > 0.0 and np.isfinite(s)):
        return 0.0
    return 0.5 * math.log2(2.0 * size2 / s)


def _gebal_start(W: FloatArray, b2: FloatArray, c2: FloatArray, size2: float, node: bool) -> FloatArray:
    """A starting point for :func:`_osborne`: LAPACK ``gebal``'s scaling of the zero-diagonal matrix.

    ``gebal`` (no permutation) balances the 2-norms of the rows and columns to
    within a factor of about two in one pass over large ranges; with the node,
    ``g`` starts at the value that makes ``|b|^2 + |c|^2 = 2 size2`` for it.
    """
    n = W.shape[0]
    k = n + 2 if node else n
    y = np.zeros(k)
    A = np.sqrt(W)
    if not node:
        return _gebal_log2(A, y)
    M = np.zeros((n + 1, n + 1))
    M[:n, :n] = A
    b, c = np.sqrt(b2), np.sqrt(c2)
    for _ in range(_GEBAL_ROUNDS):  # gebal for the node's size g, then g for gebal's scales
        if size2 > 0.0:
            y[n + 1] += _g_correction(b2, c2, size2, y, n)
        M[:n, n] = b * 2.0 ** y[n + 1]
        M[n, :n] = c * 2.0 ** y[n + 1]
        y[: n + 1] = 0.0
        _gebal_log2(M, y)
    return y


def _gebal_log2(M: FloatArray, y: FloatArray) -> FloatArray:
    """``y[:len(M)]`` = log2 of ``gebal``'s scales of ``M`` (left as they are past the double range)."""
    if np.all(np.isfinite(M)):
        scale, info = _gebal(M, scale=1, permute=0)[3:]
        if info == 0:
            y[: M.shape[0]] = np.log2(scale)
    return y


def _scaled(A: FloatArray, d: FloatArray) -> FloatArray:
    """``diag(d)^-1 A diag(d)`` (exact for powers of two)."""
    return np.asarray(A * (d[None, :] / d[:, None]))


def _equal_columns(M: FloatArray) -> FloatArray:
    """The non-zero columns of ``M``, scaled to a common 2-norm (a change of units).

    The common norm is the geometric mean of theirs, so a single column is
    left as it is: its size is then fixed with the state's by the balancing.
    """
    norms = np.linalg.norm(M, axis=0)
    keep = norms > 0.0
    if not np.any(keep):
        return np.asarray(M[:, keep])
    common = np.exp(np.mean(np.log(norms[keep])))
    return np.asarray(M[:, keep] * (common / norms[keep]))


@dataclass(frozen=True)
class _Balanced:
    """A system without its units: ``A = D^-1 A D``, ``B = D^-1 B S_u``, ``C = S_y C D``.

    ``D`` (powers of two) balances the system matrix ``[[A, B], [C, 0]]``;
    zero columns of ``B`` and rows of ``C`` are dropped (they carry nothing),
    the others have comparable norms, and ``|B|^2 + |C|^2 = 2 nu^2`` where
    ``nu`` is the Frobenius norm of the balanced ``A``.
    """

    A: FloatArray
    B: FloatArray
    C: FloatArray
    nu: float


def _balance(A: FloatArray, B: FloatArray, C: FloatArray) -> _Balanced:
    """Balance ``(A, B, C)``: first ``A`` alone, then the system matrix with the inputs and outputs.

    The first pass fixes the state units that ``A`` ties together, so that the
    input columns and output rows can be compared in units that do not
    depend on the user's (the relative units of several inputs or outputs);
    the second ties the rest through ``B`` and ``C``. The squared entries are
    formed after dividing by a common factor (``_middle``, which changes no
    balancing) so that they stay inside the double range.
    """
    n = A.shape[0]
    zero = np.zeros(n)
    x0, _, _ = _osborne(_off_diagonal_squares(A, _middle(A)), zero, zero)
    d0 = np.exp2(np.round(x0))
    A0 = _scaled(A, d0)
    if not np.all(np.isfinite(A0)):  # pragma: no cover - a scaling past the overflow threshold
        d0, A0 = np.ones(n), A
    B0 = _equal_columns(B / d0[:, None])
    C0 = _equal_columns((C * d0[None, :]).T).T
    a0, b0, c0 = _middle(A0), _middle(B0), _middle(C0)
    size2 = float(np.sum((A0 / a0) ** 2))
    x, xn, g = _osborne(
        _off_diagonal_squares(A0, a0), np.sum((B0 / b0) ** 2, axis=1), np.sum((C0 / c0) ** 2, axis=0), size2
    )
    d = np.exp2(np.round(x))
    Ab = _scaled(A0, d)
    if not np.all(np.isfinite(Ab)):  # pragma: no cover - as above
        d, Ab = np.ones(n), A0
    nu = float(np.linalg.norm(Ab)) or 1.0
    Bb = (B0 / b0) / d[:, None] * (2.0 ** (xn + g) * a0)
    Cb = (C0 / c0) * d[None, :] * (2.0 ** (g - xn) * a0)
    return _Balanced(Ab, Bb, Cb, nu)


def _middle(M: FloatArray) -> float:
    """The geometric mean of the largest and smallest non-zero ``|M_ij|`` (1 for ``M = 0``).

    Dividing by it before squaring keeps entries spread over up to 1e+-154
    around it inside the double range (dividing by the largest would let the
    small ones underflow, which would hide them from the balancing).
    """
    mags = np.abs(M[M != 0.0])
    return float(np.sqrt(mags.max() * mags.min())) if mags.size else 1.0


def _off_diagonal_squares(A: FloatArray, scale: float) -> FloatArray:
    """The squared entries of ``A / scale`` with a zero diagonal (Osborne's weights)."""
    W = (A / scale) ** 2
    np.fill_diagonal(W, 0.0)
    return np.asarray(W)


# ----------------------------------------------------------------------------- PBH tests


def _pbh_margins(A: FloatArray, C: FloatArray, nu: float, points: FloatArray) -> FloatArray:
    """``sigma_min([A - mu I; C]) / nu`` for each ``mu`` in ``points`` (balanced data).

    A value at most :data:`RANK_TOL` means that a perturbation of relative
    size ``RANK_TOL`` makes ``mu`` an unobservable mode of ``(C, A)``
    (Eckart-Young); for the uncontrollable modes of ``(A, B)`` pass
    ``(A', B')`` (a matrix and its transpose have the same singular values).

    Up to ``_DIRECT_POINTS`` points: one SVD (no vectors) per point. More
    (many eigenvalues on the circle, or outside it for H1): one complex Schur
    form ``A = Z T Z^H`` first, then per point the triangular factor of
    ``[T - mu I; C Z]`` (LAPACK ``tpqrt``, O(n^2 p)) and its smallest singular
    value by inverse iteration (``_smallest_singular_value``), so the whole
    test costs O(n^3 + points n^2) instead of O(points n^3).
    """
    n = A.shape[0]
    out = np.empty(points.size)
    if points.size <= _DIRECT_POINTS:
        for k, mu in enumerate(points):
            shift = A - mu * np.eye(n) if mu.imag != 0.0 else A - mu.real * np.eye(n)
            s = np.linalg.svd(np.vstack([shift, C.astype(shift.dtype)]), compute_uv=False)
            out[k] = float(s[n - 1]) / nu
        return out
    T, Z = sla.schur(A, output="complex")
    CZ = np.asarray(C @ Z, dtype=complex)
    rows = np.arange(n)
    for k, mu in enumerate(points):
        R0 = T.copy()
        R0[rows, rows] -= mu
        if CZ.shape[0]:
            R0, _, _, info = sla.lapack.ztpqrt(0, 1, R0, CZ)
            if info != 0:  # pragma: no cover - LAPACK argument error
                raise RuntimeError(f"ztpqrt failed with info = {info}")
        out[k] = _smallest_singular_value(np.triu(R0)) / nu
    return out


def _smallest_singular_value(R: FloatArray) -> float:
    """The smallest singular value of the upper triangular ``R``, from above.

    Inverse iteration on ``R^H R`` (``_INVERSE_STEPS`` steps, two triangular
    solves each) from a fixed pseudo-random start; the result ``|R x|`` with
    ``|x| = 1`` is never below the true value, and converges to it at the rate
    ``(sigma_min / sigma_2)^2`` per step: immediately for the rank-deficient
    matrices the test is there to catch (``sigma_min`` ~ eps), to within a
    few per cent otherwise.
    """
    n = R.shape[0]
    if np.any(np.diag(R) == 0.0):
        return 0.0
    start = np.random.default_rng(0).standard_normal(n)
    x: FloatArray = (start / np.linalg.norm(start)).astype(complex)
    for _ in range(_INVERSE_STEPS):
        y = sla.solve_triangular(R, x, trans="C", check_finite=False)
        y /= np.linalg.norm(y)
        x = sla.solve_triangular(R, y, check_finite=False)
        norm = np.linalg.norm(x)
        if not np.isfinite(norm):
            return 0.0
        x /= norm
    return float(np.linalg.norm(R @ x))


def _upper_half(eigs: FloatArray) -> FloatArray:
    """One of each conjugate pair (the PBH margin of a real pair is the same at both)."""
    eigs = np.asarray(eigs, dtype=complex)
    return eigs[eigs.imag >= 0.0]


def _with_conjugates(vals: FloatArray) -> FloatArray:
    vals = np.asarray(vals, dtype=complex)
    return np.concatenate([vals, np.conj(vals[vals.imag > 0.0])])


def _fmt(vals: FloatArray) -> str:
    """The values to 4 significant digits of their modulus, each printed once.

    The computed eigenvalues of a Jordan block differ by ~eps^(1/k); shown to
    four digits they are the one eigenvalue they stand for.
    """
    seen: list[str] = []
    for v in np.asarray(vals, dtype=complex):
        tiny = 1e-4 * abs(v)
        re = v.real if abs(v.real) > tiny else 0.0
        im = v.imag if abs(v.imag) > tiny else 0.0
        text = f"{re:.4g}{im:+.4g}j"
        if text not in seen:
            seen.append(text)
    return ", ".join(seen)


def _h1(
    A: FloatArray, B: FloatArray, C: FloatArray, eigs: FloatArray,
    balance: Callable[[], _Balanced] | None = None,
) -> AssumptionCheck:
    cand = _upper_half(eigs)
    cand = cand[np.abs(cand) >= 1.0 - CIRCLE_BAND]
    radius = np.abs(cand)
    # on or outside the circle: the eigenvalue itself; just inside: the nearest point of |z| >= 1
    points = np.where(radius >= 1.0, cand, cand / np.where(radius > 0.0, radius, 1.0))
    if not points.size:
        return AssumptionCheck("H1", True, "(A, B) is stabilizable")  # nothing to test: A is stable
    bal = _balance(A, B, C) if balance is None else balance()  # only when there is a point to test
    margins = _pbh_margins(bal.A.T, bal.B.T, bal.nu, points)  # uncontrollable modes
    failed = margins <= RANK_TOL
    if np.any(failed):
        return AssumptionCheck(
            "H1",
            False,
            f"(A, B) is not stabilizable: uncontrollable modes on or outside the unit circle at "
            f"z = {_fmt(_with_conjugates(cand[failed]))} (PBH margin {margins[failed].min():.2g} "
            f"<= {RANK_TOL:g} relative)",
            "check B (an actuator missing?) or remove the uncontrollable unstable mode",
        )
    return AssumptionCheck("H1", True, "(A, B) is stabilizable")


def _h2(prob: PreviewProblem, eigs_A: FloatArray) -> AssumptionCheck:
    Phi, G, Cz, Dz = prob.Phi, prob.G, prob.Cz, prob.Dz
    DtD = Dz.T @ Dz
    cross = Dz.T @ Cz
    At = Phi - G @ np.linalg.solve(DtD, cross)
    Ct = Cz - Dz @ np.linalg.solve(DtD, cross)
    if prob.form == "integral":
        # Dz' Cz = 0 there, so A~ = Phi = [[I, CA], [0, A]]: eig(A) and the integrators at 1
        eigs = np.concatenate([np.asarray(eigs_A, dtype=complex), [1.0 + 0.0j]])
    elif not np.any(cross):
        eigs = np.asarray(eigs_A, dtype=complex)  # A~ = A
    else:
        eigs = np.linalg.eigvals(At)
    cand = _upper_half(eigs)
    cand = cand[np.abs(np.abs(cand) - 1.0) <= CIRCLE_BAND]
    points = np.unique(np.round(cand / np.abs(cand), 15))
    bal = _balance(At, G, Ct)
    margins = _pbh_margins(bal.A, bal.C, bal.nu, points)  # unobservable modes of (C~, A~)
    failed = margins <= RANK_TOL
    if np.any(failed):
        return AssumptionCheck(
            "H2",
            False,
            "[A - e^{j theta} I, B; C_z, D_z] loses column rank on the unit circle: modes at "
            f"z = {_fmt(_with_conjugates(points[failed]))} are not seen by the weighted output "
            f"(PBH margin {margins[failed].min():.2g} <= {RANK_TOL:g} relative)",
            "weigh the states that carry these modes (Q on the output, or Qx)",
        )
    return AssumptionCheck("H2", True, "full column rank on the unit circle for the weighted output")


def _zero_at_one_margins(sysm: DiscreteSystem, bal: _Balanced | None = None) -> tuple[FloatArray, float]:
    """The singular values of the balanced ``[A - I, B; C, D]`` and its Frobenius norm.

    The system is balanced as for H1; then ``B`` and ``C`` are scaled by a
    common ``kappa`` to the size of ``A - I`` (``[[X, k B], [k C, k^2 D]]`` is
    ``diag(I, k) [[X, B], [C, D]] diag(I, k)``, of the same rank).
    """
    A, B, C, D = sysm.A, sysm.B, sysm.C, sysm.D
    n = A.shape[0]
    if B.size and C.size and np.any(B) and np.any(C) and np.any(D):
        # D couples the inputs and outputs: keep them whole (no column dropped), scale as a block
        bal = _Balanced(A, B, C, float(np.linalg.norm(A)) or 1.0)
    else:
        bal = _balance(A, B, C) if bal is None else bal
        D = np.zeros((bal.C.shape[0], bal.B.shape[1]))
    X = bal.A - np.eye(n)
    kappa = (float(np.linalg.norm(X)) or 1.0) / bal.nu
    M = np.block([[X, kappa * bal.B], [kappa * bal.C, kappa**2 * D]])
    s = np.linalg.svd(M, compute_uv=False) if M.size else np.zeros(0)
    # dropped zero rows of C are outputs the rank cannot reach
    missing = sysm.p - bal.C.shape[0]
    if missing > 0:
        s = np.concatenate([s, np.zeros(missing)])
    return s, float(np.linalg.norm(M))


def _zero_at_one(sysm: DiscreteSystem, bal: _Balanced | None = None) -> AssumptionCheck:
    n, p = sysm.n, sysm.p
    s, size = _zero_at_one_margins(sysm, bal)
    rank = int((s > RANK_TOL * size).sum()) if size > 0.0 else 0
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
    """The assumption report for an already built design problem.

    The checks are functions of read-only data, kept on the system
    (``DiscreteSystem._derived``): H1 and the zero at ``z = 1`` depend on the
    plant alone, H2 on the core ``(Phi, G)`` and the weighted output
    ``(C_z, D_z)``; a second design of the same system with the same weights
    (another horizon, another gamma, the other method) reuses them.
    """
    sysm = prob.system
    checks = [sysm._derived("assumptions:H1", lambda: _h1_of(sysm))]
    if prob.form == "integral":
        checks.append(sysm._derived("assumptions:zero", lambda: _zero_at_one(sysm, _plant_balance(sysm))))
    if all(c.holds for c in checks):
        key = ("assumptions:H2", prob.form, *(_key(M) for M in (prob.Phi, prob.G, prob.Cz, prob.Dz)))
        checks.append(sysm._derived(key, lambda: _h2(prob, _plant_eigs(sysm))))
    else:
        checks.append(AssumptionCheck("H2", False, "not checked: the core is not stabilizable"))
    checks.append(AssumptionCheck("H3", True, f"preview length h = {prob.horizon} >= 0"))
    return AssumptionReport(prob.form, tuple(checks))


def _key(M: FloatArray) -> tuple[tuple[int, ...], bytes]:
    return M.shape, np.ascontiguousarray(M).tobytes()


def _plant_eigs(sysm: DiscreteSystem) -> FloatArray:
    """The eigenvalues of ``A``, once per system."""
    return sysm._derived("assumptions:eig", lambda: np.linalg.eigvals(sysm.A))


def _plant_balance(sysm: DiscreteSystem) -> _Balanced:
    """The balanced ``(A, B, C)`` of H1 and the zero at ``z = 1``, once per system."""
    return sysm._derived("assumptions:balance", lambda: _balance(sysm.A, sysm.B, sysm.C))


def _h1_of(sysm: DiscreteSystem) -> AssumptionCheck:
    return _h1(sysm.A, sysm.B, sysm.C, _plant_eigs(sysm), lambda: _plant_balance(sysm))


@accepts_models
def check_assumptions(
    system: Any,
    *,
    Q: object = 1.0,
    R: object = 1.0,
    horizon: int = 0,
    form: Form = "integral",
    Qx: object = None,
) -> AssumptionReport:
    """Check H1-H3 (and, for the integral form, no zero at z = 1).

    The assumptions of the paper's preview design (eq (1)-(6)): H1, ``(A, B)``
    stabilizable; H2, the weighted output has no invariant zeros on the unit
    circle (full column rank of the Rosenbrock matrix there); H3, a preview
    length ``h >= 0``; and, for the integral form (the error system of
    Katayama et al. 1985), no transmission zero at ``z = 1``.

    Parameters
    ----------
    system : DiscreteSystem or discrete-time LTI model
        The design model, eq (1):
        {accepted models}
    Q, R : float or array_like
        The weights of :func:`~previewctl.design_preview`.
    horizon : int
        The preview length ``h``.
    form : {"integral", "plain"}
        The design form whose assumptions are checked.
    Qx : float or array_like (n, n), optional
        Extra state weight, as in :func:`~previewctl.design_preview`.

    Returns
    -------
    AssumptionReport
        ``report.ok`` when every assumption holds; ``report.failed`` the
        others, each with a remedy. A problem that cannot even be set up
        (e.g. the form's requirements) is one failed check named ``"form"``.

    Raises
    ------
    ValueError
        A negative ``horizon``.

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
    system = as_system(system)
    try:
        prob = build_problem(system, Q=Q, R=R, horizon=h, form=form, Qx=Qx)
    except DesignError as exc:
        return AssumptionReport(form, (AssumptionCheck("form", False, str(exc)),))
    return assumptions_of(prob)
