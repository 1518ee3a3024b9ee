r"""Many linear plants under direct adaptive laws (APC, MRAC), simulated at once.

:func:`run` advances the loop of :mod:`.adaptive` (the sequence of
:class:`~previewctl.adaptive.controller.AdaptiveRuntime` in the plain loop,
written member by member in :mod:`._adaptive_numpy`) for every member of a
batch together: the time loop is outside, and each of its steps is some fifty
numpy operations over arrays whose last axis is the member, the layout of the
fixed batch (:mod:`.batch`). Each member has its own plant, signals and
adaptive state ``K(k)`` and may have its own design (the same regressor
layout, error model and law, other numbers: ``K0``, ``Gamma``, ``P``,
``A_m``, the step, the projection radius, the leakage, the dead zone).

A step of every member, with ``b`` the member axis (the normalized law):

.. math::

    \epsilon_b(k) = E_b(k) - A_{m,b} E_b(k-1), \qquad
    K_b(k) = K_b(k-1) - \frac{\mu_b\, M_b \epsilon_b(k)\, (\Gamma_b \zeta_b(k-1))^T}
    {1 + \zeta_b(k-1)^T \Gamma_b \zeta_b(k-1)}, \qquad u_b(k) = K_b(k) \zeta_b(k),

with ``M = (Bbar' P Bbar)^-1 Bbar' P``, then the leakage and the radial
projection of :mod:`previewctl.adaptive.laws`, per member. The products over
the small axes are numpy's ``einsum`` over ``(row, column, member)`` blocks;
a member's numbers do not depend on the other members (the same operations
in the same order for any batch of more than one member), and agree with the
case-by-case route to round-off (their sums run in another order than the
BLAS calls of one run).

A member that diverges (the tests of the plain loop, in its order: the state,
the input, the output) is flagged at its first bad sample and its rows from
there on are NaN; the others go on. The records of one run (the gains,
``E'PE``) are not kept.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

import numpy as np

from ..._validation import FloatArray
from ...simulation.kernels.batch import Rows, _einsum, time_major
from ._data import B_R0, B_RW, B_S, B_X, REASONS, LawData
from .loop import AdaptiveLaw, _check_fit, law_data

__all__ = ["run"]

#: what every member of one batch must share (the structure of the loop); the rest may differ
_STRUCTURE = ("model", "normalized", "active", "integral", "proj", "gdiag", "gpdiag", "ld", "h1", "lo", "hi")
_STEP = "ijb,jb->ib"
#: the per-member arrays of LawData the loop reads (member-last after stacking)
_ARRAYS = ("K0", "Gam", "gam_d", "Gp", "gp_d", "A_m", "M_dir", "P", "A_ref", "B_ref", "Ad", "Bd", "Cd", "Ed")
_SCALARS = ("mu", "radius", "sigma", "dead")


def _laws(
    designs: Sequence[AdaptiveLaw], plant: Any, bound: float, size: int
) -> tuple[LawData, dict[str, Any]]:
    """The law of every member: the first design's :class:`LawData` (its structure) and the members'
    arrays ``(..., size)`` and scalars (a float when shared, else ``(size,)``)."""
    unique = {id(d): d for d in designs}
    datas = {}
    for key, d in unique.items():
        ld = _check_fit(plant, d)
        datas[key] = law_data(d, ld, bound, 1, False)
    first = datas[id(designs[0])]
    blocks = first.blocks
    for key, data in datas.items():
        d = unique[key]
        same = (d.kind, d.horizon) == (designs[0].kind, designs[0].horizon)
        same = same and np.array_equal(data.blocks, blocks)
        diff = [f for f in _STRUCTURE if getattr(data, f) != getattr(first, f)]
        shapes = any(np.shape(getattr(data, a)) != np.shape(getattr(first, a)) for a in _ARRAYS)
        if not same or diff or shapes:
            what = diff[0] if diff else "kind, horizon or regressor layout"
            raise ValueError(
                f"the adaptive designs of one batch differ in their structure ({what}): design "
                f"{designs.index(d)} against design 0; give them the same kind, horizon, error model, law "
                "and adapted gains, or run them in separate batches"
            )
    out: dict[str, Any] = {}
    if len(unique) == 1:
        for a in _ARRAYS:
            v = np.asarray(getattr(first, a))
            out[a] = np.ascontiguousarray(np.broadcast_to(v[..., None], (*v.shape, size)))
        for s in _SCALARS:
            out[s] = float(getattr(first, s))
    else:
        per = [datas[id(d)] for d in designs]
        for a in _ARRAYS:
            out[a] = np.ascontiguousarray(np.stack([getattr(p, a) for p in per], axis=-1))
        for s in _SCALARS:
            vals = np.array([getattr(p, s) for p in per], dtype=float)
            out[s] = float(vals[0]) if np.all(vals == vals[0]) else vals
    return first, out


def _signal(a: FloatArray | None) -> FloatArray | None:
    """``(Bs, N, c)`` to a contiguous time-major ``(N, c, Bs)`` (``None``: zero)."""
    return None if a is None or not a.any() else time_major(a)


def run(
    plants: Any, designs: Sequence[AdaptiveLaw], sig: Any, bound: float
) -> tuple[Rows, FloatArray, list[str]]:
    """Every member of ``plants`` under its adaptive design: time-major rows, first bad samples, reasons.

    Parameters
    ----------
    plants : PlantBatch
    designs : sequence of AdaptiveLaw
        One design for all members (a sequence of one) or one per member.
    sig : BatchSignals
        The checked signals of :func:`~previewctl.simulation.signals.prepare_batch`.
    bound : float
        The divergence bound on ``max |x(k)|``.

    Returns
    -------
    rows : Rows
        ``x, u, y, y_measured`` as ``(N, ., size)``, NaN from a member's first bad sample on.
    first : ndarray of int, (size,)
        The first bad sample of each member, -1 for none.
    reasons : list of str
        Why each member stopped (``""`` for none), the plain loop's words.
    """
    size, n, m, p = plants.size, plants.n, plants.m, plants.p
    N = sig.steps
    law, L = _laws(designs, plants.system(0), bound, size)
    nz = int(L["K0"].shape[1])
    model, integral, ld, h1 = law.model, law.integral, law.ld, law.h1
    normalized = law.normalized and law.active
    paper = not law.normalized and law.active
    sized = bool(np.any(np.asarray(L["dead"]) > 0.0))
    proj, gdiag, gpdiag = law.proj, law.gdiag, law.gpdiag
    ad = slice(law.lo, law.hi)
    mu, radius, sigma, dead = L["mu"], L["radius"], L["sigma"], L["dead"]
    K0, Gam, gam, Gp, gp = L["K0"], L["Gam"], L["gam_d"], L["Gp"], L["gp_d"]
    A_m, M_dir, P = L["A_m"], L["M_dir"], L["P"]
    A_ref, B_ref, Ad, Bd, Cd, Ed = L["A_ref"], L["B_ref"], L["Ad"], L["Bd"], L["Cd"], L["Ed"]
    Gp_a = np.ascontiguousarray(Gp[ad, ad])
    gp_a = np.ascontiguousarray(gp[ad])
    parts = [(int(c), int(i), int(j)) for c, i, j in law.blocks]
    # the plants and signals, member (or shared signal) last
    A, Bm, C, D, E = (time_major(M) for M in (plants.A, plants.B, plants.C, plants.D, plants.E))
    has_D, has_E = bool(D.any()), plants.l > 0 and bool(E.any())
    r_t = time_major(sig.r_pad)  # (N + h, p, Bs)
    d_t = None if sig.d_pad is None else time_major(sig.d_pad)
    ny, nx, wu, wx = (_signal(a) for a in (sig.noise_y, sig.noise_x, sig.w_u, sig.w_x))
    lo, hi = sig.u_lo[:, None], sig.u_hi[:, None]
    clip = bool(np.isfinite(sig.u_lo).any() or np.isfinite(sig.u_hi).any())
    zeros_d = np.zeros((h1 * ld, 1)) if ld else None
    step = _einsum()

    X, U = np.empty((N, n, size)), np.empty((N, m, size))
    Y, YM = np.empty((N, p, size)), np.empty((N, p, size))
    first = np.full(size, -1, dtype=np.int64)
    code = np.zeros(size, dtype=np.int64)
    alive = np.ones(size, dtype=bool)

    def stop(bad: FloatArray, k: int, why: Any) -> None:
        new = alive & bad
        if new.any():
            first[new] = k
            code[new] = why if np.ndim(why) == 0 else np.asarray(why)[new]
            alive[new] = False

    def regressor(xx: FloatArray, ss: FloatArray, k: int) -> FloatArray:
        z = np.empty((nz, size))
        for c, i, j in parts:
            if c == B_X:
                z[i:j] = xx
            elif c == B_S:
                z[i:j] = ss
            elif c == B_R0:
                z[i:j] = r_t[k]
            elif c == B_RW:
                z[i:j] = r_t[k : k + h1].reshape(h1 * p, -1)
            else:
                z[i:j] = zeros_d if d_t is None else d_t[k : k + h1].reshape(h1 * ld, -1)
        return z

    def gamma_times(z: FloatArray) -> FloatArray:
        # Gamma z, zero outside the adapted span
        Gz = np.zeros((nz, size))
        Gz[ad] = gam[ad] * z[ad] if gdiag else step(_STEP, Gam[ad, ad], np.ascontiguousarray(z[ad]))
        return Gz

    def update(K: FloatArray, direction: FloatArray, Gz: FloatArray, scale: Any, move: Any) -> FloatArray:
        # AdaptationLaw.increment for every member: gradient step, leakage, radial projection
        new = K - scale * (direction[:, None] * Gz[None])
        if move is not None:
            new = np.where(move, new, K)
        if np.any(sigma):
            new -= sigma * (K - K0)
        if proj:
            Dm = new - K0
            Da = Dm[:, ad]
            if gpdiag:
                n2 = (Da * gp_a * Da).sum(axis=(0, 1))
            else:
                n2 = (np.einsum("ijb,jkb->ikb", Da, Gp_a) * Da).sum(axis=(0, 1))
            length = np.sqrt(np.maximum(n2, 0.0))
            out = length > radius
            if out.any():
                new = np.where(out, K0 + Dm * (radius / np.where(out, length, 1.0)), new)
        return new

    x = np.ascontiguousarray(np.broadcast_to(sig.x0.T, (n, size)))
    u_prev = np.zeros((m, size))
    s = np.zeros((p, size))
    xm = np.zeros((Ad.shape[0], size))
    sm = np.zeros((p, size))
    K = K0.copy()
    E_prev: FloatArray | None = None
    z_prev = np.zeros((nz, size))
    for k in range(N):
        big = np.abs(x).max(axis=0)
        ok = big <= bound  # NaN fails it
        if not ok.all():
            stop(~ok, k, np.where(np.isfinite(big), 2, 1))
            if not alive.any():
                break
        Cx = step(_STEP, C, x)
        ym = Cx + step(_STEP, D, u_prev) if has_D else Cx
        if ny is not None:
            ym = ym + ny[k]
        xv = x + nx[k] if nx is not None else x
        r0 = r_t[k]
        # -- AdaptiveRuntime.step, every member -------------------------------------------
        if integral:
            s = s + (ym - r0)
        zeta = regressor(xv, s, k)
        if model == 0:  # e = x - x_m   (19)
            Ek = xv - xm
        elif model == 1:  # the nominal closed loop, with its own error sum
            if integral:
                sm = sm + (step(_STEP, Cd, xm) - r0)
                Ek = np.concatenate([xv - xm, s - sm])
            else:
                Ek = xv - xm
        else:  # the ideal servo
            Ek = np.concatenate([np.broadcast_to(ym - r0, (p, size)), xv - xm])
        if normalized and E_prev is not None:
            # eps(k) = E(k) - A_m E(k-1), normalized gradient with zeta(k-1)
            eps = Ek - step(_STEP, A_m, E_prev)
            Gz = gamma_times(z_prev)
            norm = 1.0 + (z_prev * Gz).sum(axis=0)
            move = None
            if sized:
                ePe = (eps * step(_STEP, P, eps)).sum(axis=0)
                move = (np.sqrt(np.maximum(ePe, 0.0) / norm) > dead) | (dead == 0.0)
            K = update(K, step(_STEP, M_dir, eps), Gz, mu / norm, move)
        u = step(_STEP, K, zeta)
        if paper:
            # K(k+1) = K(k) - Bbar' P A_m E(k) zeta(k)' Gamma   (15), repaired
            move = None
            if sized:
                ePe = (Ek * step(_STEP, P, Ek)).sum(axis=0)
                move = (np.sqrt(np.maximum(ePe, 0.0)) > dead) | (dead == 0.0)
            K = update(K, step(_STEP, M_dir, Ek), gamma_times(zeta), mu, move)
        if model == 0:  # x_m(k+1) = A_m x_m(k) + B_m r(k)   (12)
            xm = step(_STEP, A_ref, xm) + step(_STEP, B_ref, np.broadcast_to(r0, (p, size)))
        elif model == 1:
            nxt = step(_STEP, Ad, xm) + step(_STEP, Bd, step(_STEP, K0, regressor(xm, sm, k)))
            if d_t is not None and Ed.shape[1] == plants.l:
                # the design model's E d(k), previewed or not (as AdaptiveRuntime's nominal model)
                nxt = nxt + step(_STEP, Ed, np.ascontiguousarray(np.broadcast_to(d_t[k], (plants.l, size))))
            xm = nxt
        else:
            xm = xv
        E_prev, z_prev = Ek, zeta
        # -- the plants ---------------------------------------------------------------------
        fin = np.isfinite(u).all(axis=0)
        if not fin.all():
            stop(~fin, k, 3)
        uk = np.minimum(np.maximum(u, lo), hi) if clip else u
        upk = uk + wu[k] if wu is not None else uk
        yk = Cx + step(_STEP, D, upk) if has_D else Cx
        fin = np.isfinite(yk).all(axis=0)
        if not fin.all():
            stop(~fin, k, 4)
        X[k], U[k], Y[k], YM[k] = x, uk, yk, ym
        if k + 1 < N:
            nxt = step(_STEP, A, x) + step(_STEP, Bm, upk)
            if has_E and d_t is not None:
                nxt = nxt + step(_STEP, E, np.ascontiguousarray(np.broadcast_to(d_t[k], (plants.l, size))))
            x = nxt + wx[k] if wx is not None else nxt
        u_prev = upk
    for i in np.flatnonzero(first >= 0):
        for a in (X, U, Y, YM):
            a[first[i] :, :, i] = np.nan
    reasons = [REASONS[int(c)].format(bound=bound) if f >= 0 else ""
               for c, f in zip(code, first, strict=True)]
    return Rows(X, U, Y, YM), first, reasons
