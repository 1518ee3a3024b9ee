"""The checks of the estimator designs, away from the algorithms.

:func:`noise_model` reads and checks the noise covariances of
:func:`~previewctl.estimator.design_kalman` (shapes, symmetry, definiteness,
the joint covariance). :func:`require_detectable` and
:func:`require_noise_on_circle` are the two existence conditions of the
filter's stabilizing Riccati solution (Chan, Goodwin & Sin 1984; de Souza,
Gevers & Goodwin 1986):

1. ``(C, A)`` is detectable;
2. ``(A_s, G W_s^{1/2})``, with the cross term removed
   (``A_s = A - G S V^-1 C``, ``W_s = W - S V^-1 S'``), has no uncontrollable
   mode on the unit circle.

Both are balanced PBH rank tests, made with the machinery (and the
tolerances ``RANK_TOL``, ``CIRCLE_BAND``) of :mod:`previewctl.design.assumptions`,
which decides the control design's H1 and H2 the same way.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

import numpy as np

from .._validation import FloatArray, as_matrix, check_shape, sqrt_psd, weight_matrix
from ..design.assumptions import (
    CIRCLE_BAND,
    RANK_TOL,
    _balance,
    _Balanced,
    _fmt,
    _key,
    _pbh_margins,
    _plant_balance,
    _plant_eigs,
    _upper_half,
    _with_conjugates,
)
from ..errors import EstimatorDesignError, ShapeError
from ..system import DiscreteSystem

__all__ = ["NoiseModel", "noise_model", "pbh_failures", "require_detectable", "require_noise_on_circle"]


@dataclass(frozen=True, eq=False)
class NoiseModel:
    """The checked noise data of a Kalman design, and what the Riccati equation is built from.

    ``W`` (q x q), ``V`` (p x p), ``S`` (q x p) and ``G`` (n x q) as given (``G = I``, ``S = 0`` by
    default); ``GWG = G W G'``, ``GS = G S`` (n x p); ``W_s = W - S V^-1 S'`` (the process noise left
    once the part correlated with ``v`` is removed, positive semi-definite) and
    ``A_s = A - G S V^-1 C``.
    """

    W: FloatArray
    V: FloatArray
    S: FloatArray
    G: FloatArray
    GWG: FloatArray
    GS: FloatArray
    W_s: FloatArray
    A_s: FloatArray


def noise_model(sysm: DiscreteSystem, *, W: Any, V: Any, S: Any, G: Any) -> NoiseModel:
    """Check ``W``, ``V``, ``S``, ``G`` against ``sysm`` and build the :class:`NoiseModel`.

    ``W`` and ``V`` may be a scalar (``w I``), a diagonal (1-D) or a matrix;
    ``V`` must be positive definite, ``W`` positive semi-definite, and the
    joint covariance ``[[W, S], [S', V]]`` positive semi-definite.
    """
    n, p = sysm.n, sysm.p
    if G is None:
        Gm = np.eye(n)
    else:
        Gm = as_matrix("G", G)
        if Gm.shape[0] != n:
            raise ShapeError(f"G must have n = {n} rows (the process noise enters the state as G w), "
                             f"got {Gm.shape[0]} x {Gm.shape[1]}")
    q = Gm.shape[1]
    what = f"q = {q}, the columns of G" if G is not None else f"n = {n}, the states"
    Wm = _scalar_weight(W, q, definite=False)
    try:
        if Wm is None:
            Wm = weight_matrix("W", W, q, definite=False)
    except ShapeError as exc:
        raise ShapeError(f"{exc} (W is the process-noise covariance, of order {what})") from None
    Vm = _scalar_weight(V, p, definite=True)
    try:
        if Vm is None:
            Vm = weight_matrix("V", V, p, definite=True)
    except ShapeError as exc:
        raise ShapeError(f"{exc} (V is the measurement-noise covariance, of order p = {p}, the outputs; "
                         "a measurement without noise is not supported: give it a small variance)") from None
    if S is None or not np.any(S):
        Sm = np.zeros((q, p))
        if S is not None:
            check_shape("S", as_matrix("S", S), (q, p), f"E[w v'], {what} by p = {p} outputs")
        # no cross term: W_s = W (checked above), A_s = A
        return NoiseModel(W=Wm, V=Vm, S=Sm, G=Gm, GWG=Gm @ Wm @ Gm.T, GS=np.zeros((n, p)), W_s=Wm, A_s=sysm.A)
    Sm = as_matrix("S", S)
    check_shape("S", Sm, (q, p), f"E[w v'], {what} by p = {p} outputs")
    # W_s = W - S V^-1 S', the Schur complement of V in [[W, S], [S', V]]
    SVi = np.linalg.solve(Vm, Sm.T).T
    SVS = SVi @ Sm.T
    W_s = Wm - 0.5 * (SVS + SVS.T)
    scale = max(float(np.abs(Wm).max(initial=0.0)), float(np.abs(SVS).max(initial=0.0)), 1e-300)
    eig_min = float(np.linalg.eigvalsh(W_s).min()) if q else 0.0
    if eig_min < -1e-12 * scale:
        raise ShapeError(
            "the joint covariance [[W, S], [S', V]] must be positive semi-definite: W - S V^-1 S' has "
            f"smallest eigenvalue {eig_min:.3g}, so the cross-covariance S is larger than W and V allow "
            "(|S_ij|^2 <= W_ii V_jj at least)")
    A_s = sysm.A - Gm @ SVi @ sysm.C
    return NoiseModel(W=Wm, V=Vm, S=Sm, G=Gm, GWG=Gm @ Wm @ Gm.T, GS=Gm @ Sm, W_s=W_s, A_s=A_s)


def _scalar_weight(value: Any, size: int, *, definite: bool) -> FloatArray | None:
    """``w I`` for a finite real scalar ``w`` that :func:`weight_matrix` would accept, else ``None``.

    The common case (``W=1e-4``) without the general reader's conversions; ``None`` sends every other
    value (arrays, a negative or non-finite number, a bool) through :func:`weight_matrix` and its errors.
    """
    if type(value) is not float and type(value) is not int and not isinstance(value, np.floating):
        return None
    w = float(value)
    # weight_matrix's own tests on w I: finite, w >= 0, and w > 1e-14 max(w, 1e-300) when definite
    if not math.isfinite(w) or w < 0.0 or (definite and w <= 1e-14 * max(w, 1e-300)):
        return None
    return w * np.eye(size)


def pbh_failures(
    A: FloatArray,
    C: FloatArray,
    *,
    on: str,
    eigs: FloatArray | None = None,
    balance: Callable[[], _Balanced] | None = None,
) -> tuple[FloatArray, float]:
    """The unobservable modes of ``(C, A)`` outside (``on="exterior"``) or on (``on="circle"``) the circle.

    Returns the failing eigenvalues (with their conjugates) and the smallest
    PBH margin among them (``inf`` when none fails). ``"exterior"``: every
    eigenvalue with ``|z| >= 1 - CIRCLE_BAND``, tested at itself when
    ``|z| >= 1`` and at ``z/|z|`` just inside (detectability, the dual of
    :mod:`~previewctl.design.assumptions`' H1). ``"circle"``: the eigenvalues within
    ``CIRCLE_BAND`` of the circle, at their projections on it.

    ``eigs`` (the eigenvalues of ``A``) and ``balance`` (a balancing of the
    pair, any similarity and output scaling: the rank does not depend on it)
    may come from a cache; by default they are computed here.
    """
    n = A.shape[0]
    if n == 0:
        return np.zeros(0, dtype=complex), np.inf
    eigs = _upper_half(np.linalg.eigvals(A) if eigs is None else eigs)
    radius = np.abs(eigs)
    if on == "exterior":
        cand = eigs[radius >= 1.0 - CIRCLE_BAND]
        r = np.abs(cand)
        points = np.where(r >= 1.0, cand, cand / np.where(r > 0.0, r, 1.0))
    else:
        cand = eigs[np.abs(radius - 1.0) <= CIRCLE_BAND]
        points = cand / np.abs(cand)
    if not points.size:
        return np.zeros(0, dtype=complex), np.inf
    bal = _balance(A, np.zeros((n, 0)), C) if balance is None else balance()
    margins = _pbh_margins(bal.A, bal.C, bal.nu, points)
    failed = margins <= RANK_TOL
    if not np.any(failed):
        return np.zeros(0, dtype=complex), np.inf
    return _with_conjugates(cand[failed]), float(margins[failed].min())


def require_detectable(A: FloatArray, C: FloatArray, *, what: str = "(C, A)",
                       system: DiscreteSystem | None = None) -> None:
    """Raise :class:`EstimatorDesignError` unless ``(C, A)`` is detectable.

    With ``system`` (whose ``A`` and ``C`` these are), the eigenvalues and the
    balancing come from the system's cache, shared with the control design's
    H1 (:mod:`previewctl.design.assumptions`): the balancing of ``(A, B, C)``
    is a similarity and an output scaling, under which the PBH rank is the
    same; the result is kept there too (it depends on ``A`` and ``C`` only).
    """
    if system is not None and A is system.A and C is system.C:
        modes, margin = system._derived("estimator:detectable", lambda: pbh_failures(
            A, C, on="exterior", eigs=_plant_eigs(system), balance=lambda: _plant_balance(system)))
    else:
        modes, margin = pbh_failures(A, C, on="exterior")
    if modes.size:
        raise EstimatorDesignError(
            f"{what} is not detectable: the outputs do not see the modes at z = {_fmt(modes)} "
            f"(on or outside the unit circle; PBH margin {margin:.2g} <= {RANK_TOL:g} relative), so no "
            "estimator can make its error converge; measure an output that sees them (a row of C), or "
            "remove the unobservable unstable mode from the model")


def require_noise_on_circle(noise: NoiseModel, system: DiscreteSystem | None = None) -> None:
    """Raise :class:`EstimatorDesignError` if a mode on the unit circle gets no process noise.

    The test: ``(A_s, G W_s^{1/2})`` has no uncontrollable mode on the unit
    circle (PBH on the transposed pair). With ``system``, its result is kept
    on the system for this noise model (a second design with the same ``W``,
    ``S``, ``G`` does not repeat it), and without a cross term (``A_s = A``)
    the eigenvalues are the system's own, cached.
    """
    def test() -> tuple[FloatArray, float]:
        Gs = noise.G @ sqrt_psd(noise.W_s)
        return pbh_failures(noise.A_s.T, Gs.T, on="circle", eigs=eigs)

    eigs = None
    if system is None:
        modes, margin = test()
    else:
        eigs = _plant_eigs(system) if noise.A_s is system.A else None
        key = ("estimator:circle", *(_key(M) for M in (noise.A_s, noise.G, noise.W_s)))
        modes, margin = system._derived(key, test)
    if modes.size:
        cross = " (once the part of w correlated with v, S V^-1, is removed)" if np.any(noise.S) else ""
        raise EstimatorDesignError(
            f"the modes at z = {_fmt(modes)} lie on the unit circle and get no process noise{cross} "
            f"(PBH margin {margin:.2g} <= {RANK_TOL:g} relative): the filter's Riccati equation has no "
            "stabilizing solution (its gain would go to zero and the estimate of these modes never "
            "converge); give them process noise, e.g. a small variance in W on the states that carry them "
            "(for a disturbance state of with_disturbance_states, its random-walk variance)")
