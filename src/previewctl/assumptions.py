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
   balances the system matrix ``[[A, B], [C, 0]]`` (Osborne's iteration on
   the off-diagonal entries, first of ``A`` alone, then with one input/output
   node carrying ``B`` and ``C``, whose common size is tied to the size of
   ``A``; see ``_osborne``). A diagonal change of units ``A' = T^-1 A T``,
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
3. *The decision.* The assumption fails at a point ``mu`` when the smallest
   singular value of the balanced PBH matrix (``[A - mu I, B]``,
   ``[A~ - mu I; C~]`` or ``[A - I, B; C, D]``) is at most
   ``RANK_TOL * nu``: by Eckart-Young that is exactly when a perturbation of
   the balanced data of relative size ``RANK_TOL`` makes ``mu`` an
   uncontrollable mode, an unobservable mode or a zero. See
   ``RANK_TOL`` and ``CIRCLE_BAND`` for why these values.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np
import scipy.linalg as sla

from ._docs import accepts_models
from ._validation import FloatArray, check_horizon
from .augmentation import PreviewProblem, build_problem
from .errors import DesignError
from .interop import as_system
from .options import Form
from .system import DiscreteSystem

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

_BALANCE_SWEEPS = 500  # Osborne sweeps at most (units over 1e+-30 take about 100)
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
    would stay as it is), all indices at once: ``x_k`` moves by an eighth of
    ``log2(r_k^2 / c_k^2)`` (half the exact move of an isolated index, which
    keeps the simultaneous update from oscillating). With ``size2 > 0``,
    ``g`` makes ``|b|^2 + |c|^2 = 2 size2``: the size of ``B C`` is a choice of
    the input and output units, fixed here by the size of ``A`` (``size2`` is
    its squared Frobenius norm, diagonal included, which the similarity does not
    shrink) so that it is unit-free. Stops when every row and column norm agree to 4 % (at most
    ``_BALANCE_SWEEPS`` sweeps of two matrix-vector products; any diagonal
    scaling is a similarity, so stopping early costs invariance, never
    correctness). Indices with a zero row or column keep their scale.
    """
    n = W.shape[0]
    x, xn, g = np.zeros(n), 0.0, 0.0
    WT = W.T
    lo, hi = -_MAX_LOG2_SCALE, _MAX_LOG2_SCALE
    with np.errstate(divide="ignore"):
        lb, lc = np.log2(b2), np.log2(c2)  # -inf for a zero row of B / column of C
        node = bool(np.any(b2 > 0.0) and np.any(c2 > 0.0))
        log2_size = float(np.log2(2.0 * size2)) if size2 > 0.0 else 0.0
        for _ in range(_BALANCE_SWEEPS):
            # in log2, each product formed as 2^(exponent - its max): no overflow at any scale
            lbn = lb + 2.0 * (xn + g - x)  # squared balanced entries of b ...
            lcn = lc + 2.0 * (g - xn + x)  # ... and of c
            col2 = _log2_rows(WT, -2.0 * x) + 2.0 * x  # column norms^2 of the A part
            row2 = _log2_rows(W, 2.0 * x) - 2.0 * x
            col2, row2 = np.logaddexp2(col2, lcn), np.logaddexp2(row2, lbn)
            live = np.isfinite(col2) & np.isfinite(row2)
            if live.all():
                lr = row2 - col2
            else:
                lr = np.zeros(n)
                lr[live] = row2[live] - col2[live]
            lrn = lgn = 0.0
            if node:
                sb, sc = _log2_sum(lbn), _log2_sum(lcn)
                lrn = sc - sb
                lgn = log2_size - float(np.logaddexp2(sb, sc)) if size2 > 0.0 else 0.0
            if max(float(np.abs(lr).max(initial=0.0)), abs(lrn), abs(lgn)) < 0.1:
                break
            x = np.minimum(np.maximum(x + 0.125 * lr, lo), hi)
            xn = min(max(xn + 0.125 * lrn, lo), hi)
            g = min(max(g + 0.25 * lgn, lo), hi)
    return x, xn, g


def _log2_rows(W: FloatArray, v: FloatArray) -> FloatArray:
    """:func:`_log2_sum_rows` inside the caller's ``np.errstate(divide="ignore")``."""
    top = float(v.max(initial=0.0))
    return np.asarray(np.log2(W @ np.exp2(v - top)) + top)


def _log2_sum(v: FloatArray) -> float:
    """``log2(sum(2^v))`` without overflow (-inf for an empty or all -inf ``v``)."""
    top = float(np.max(v, initial=-np.inf))
    if not np.isfinite(top):
        return -np.inf
    return top + float(np.log2(np.sum(np.exp2(v - top))))


def _log2_sum_rows(W: FloatArray, v: FloatArray) -> FloatArray:
    """``log2(W @ 2^v)`` for ``W >= 0`` without overflow (-inf for a zero row)."""
    top = float(np.max(v, initial=0.0))
    with np.errstate(divide="ignore"):
        return np.asarray(np.log2(W @ np.exp2(v - top)) + top)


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
    A: FloatArray, B: FloatArray, C: FloatArray, eigs: FloatArray, bal: _Balanced | None = None
) -> AssumptionCheck:
    cand = _upper_half(eigs)
    cand = cand[np.abs(cand) >= 1.0 - CIRCLE_BAND]
    radius = np.abs(cand)
    # on or outside the circle: the eigenvalue itself; just inside: the nearest point of |z| >= 1
    points = np.where(radius >= 1.0, cand, cand / np.where(radius > 0.0, radius, 1.0))
    if not points.size:
        return AssumptionCheck("H1", True, "(A, B) is stabilizable")  # nothing to test: A is stable
    bal = _balance(A, B, C) if bal is None else bal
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
    """The assumption report for an already built design problem."""
    sysm = prob.system
    eigs = np.linalg.eigvals(sysm.A) if sysm.n else np.zeros(0, dtype=complex)
    # H1 and the zero at z = 1 balance the same (A, B, C): once
    bal = _balance(sysm.A, sysm.B, sysm.C) if prob.form == "integral" else None
    checks = [_h1(sysm.A, sysm.B, sysm.C, eigs, bal)]
    if prob.form == "integral":
        checks.append(_zero_at_one(sysm, bal))
    if all(c.holds for c in checks):
        checks.append(_h2(prob, eigs))
    else:
        checks.append(AssumptionCheck("H2", False, "not checked: the core is not stabilizable"))
    checks.append(AssumptionCheck("H3", True, f"preview length h = {prob.horizon} >= 0"))
    return AssumptionReport(prob.form, tuple(checks))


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
