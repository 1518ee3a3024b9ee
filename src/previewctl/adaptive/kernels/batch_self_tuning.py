r"""Many linear plants under self-tuning preview controllers, simulated in lockstep.

:func:`run` advances the plain loop of :func:`~previewctl.simulation.simulate` with a
:class:`~previewctl.adaptive.self_tuning.SelfTuningRuntime` for every member of a batch
together. What runs every sample is vectorized over the members (the member the last axis,
as in :mod:`.batch`): the plant, the measured signals, the estimator's update

.. math::

    M_b(k) = \lambda M_b(k-1) + (1 - \lambda) M_{0} + [\phi_b; x_b(k)]\, \phi_b^T,
    \qquad M = [H; G],

(:class:`~previewctl.adaptive.estimation.RegularizedRLS`, each member's ``M`` a slice of one
stacked array), the window's ring and the preview law with each member's gains in force. What
runs every ``redesign_every`` samples is the runtime's own code, member by member: each member
keeps its :class:`SelfTuningRuntime`, whose estimator and ring *are* the member's slices of the
stacked arrays, and its redesign check (``_consider``: the prediction tests, the F-tests, the
redesign and its fall-backs) reads them as in a single run. The redesign decisions are
therefore those of the case-by-case route, and the rows equal to round-off (the law's products
sum in another order than one run's BLAS calls).

The lockstep route takes the state-measuring controller without a disturbance input; a
``Parametrization`` estimate updates member by member (its own code) inside the same loop.
Anything else (the controller from outputs, a plant with a disturbance input) runs member by
member through :func:`~previewctl.simulation.kernels.plain_loop`, the case-by-case route itself.
The records of one run (estimates, gains, redesign codes) are not kept; the runtimes' logs are
returned beside the rows.
"""

from __future__ import annotations

import copy
from collections.abc import Sequence
from typing import Any

import numpy as np

from ..._validation import FloatArray
from ...simulation.batch import member_by_member
from ...simulation.kernels.batch import Rows, time_major
from ...simulation.kernels.plain import plain_loop, state_problem
from ..estimation import RegularizedRLS, lookahead_error
from ..self_tuning import SelfTuningController, SelfTuningRuntime

__all__ = ["lockstep", "run"]

_REASONS = (
    "the state is not finite",
    "|x| exceeded divergence_bound = {bound:g}",
    "the controller returned a non-finite u",
    "the output is not finite",
)


def lockstep(plants: Any, designs: Sequence[Any]) -> bool:
    """Whether :func:`run` takes the lockstep route (else member by member through the plain loop)."""
    return plants.l == 0 and all(type(d) is SelfTuningController and d.system.l == 0 for d in designs)


def _runtimes(designs: Sequence[Any], size: int) -> list[SelfTuningRuntime]:
    """A fresh runtime per member: one built per distinct design, the members' copies reset.

    A copy shares the design's read-only data (the problem template, the warm start) and gets
    its own estimator, ring and gains (``reset`` allocates them).
    """
    built: dict[int, SelfTuningRuntime] = {}
    out = []
    for i in range(size):
        d = designs[i if len(designs) > 1 else 0]
        if id(d) not in built:
            built[id(d)] = d.runtime()
            out.append(built[id(d)])
            continue
        rt = copy.copy(built[id(d)])
        rt._est = copy.copy(rt._est)
        rt.reset()
        out.append(rt)
    return out


Result = tuple[Rows, FloatArray, list[str], list[Any]]


def _one_by_one(plants: Any, designs: Sequence[Any], sig: Any, bound: float) -> Result:
    """Each member by :func:`plain_loop` with its own fresh runtime: the case-by-case route."""
    logs: list[Any] = []

    def run(i: int, plant: Any, member: Any) -> Any:
        rt = designs[i if len(designs) > 1 else 0].runtime()
        tr = plain_loop(plant, rt, member, bound)
        logs.append(list(getattr(rt, "log", [])))
        return tr

    out, first, reasons = member_by_member(plants, sig, run)
    return Rows(*out), first, reasons, logs


def force_errors(rts: Sequence[SelfTuningRuntime], members: FloatArray, x_now: FloatArray) -> FloatArray:
    """The prediction test of the model in force (:func:`~previewctl.adaptive.estimation.lookahead_error`)
    of every member in ``members`` at once, on the window its next check reads.

    The members run in lockstep, so their windows are the same rows of their rings; the states, the
    scales and the models are each member's own, given to ``lookahead_error`` with a member axis in
    front (its sums then run in another order: equal to round-off). ``x_now``: ``(n, size)``.
    """
    rt0 = rts[0]
    n, m, W = rt0.n, rt0.m, rt0._W
    pos, filled = int(rt0._ring[0]), int(rt0._ring[1])
    rows = slice(pos + W - filled, pos + W) if filled < W else slice(pos + 1, pos + W)
    bufs = np.stack([rts[i]._buf[rows] for i in members])  # (B, T - 1, 2n + m)
    X = np.concatenate([bufs[:, :, :n], x_now[:, members].T[:, None, :]], axis=1)  # (B, T, n)
    U = bufs[:, :, n : n + m]
    scale = np.sqrt(np.mean(X * X, axis=1)) + 1e-12 * (1.0 + np.abs(X).max(axis=(1, 2)))[:, None]
    A = np.stack([rts[i]._A_f for i in members])
    B = np.stack([rts[i]._B_f for i in members])
    out: FloatArray = lookahead_error(A, B, X, U, None, rt0.design.lookahead, scale)
    return out


def _signal(a: FloatArray | None) -> FloatArray | None:
    """``(Bs, N, c)`` to a contiguous time-major ``(N, c, Bs)`` (``None``: zero)."""
    return None if a is None or not a.any() else time_major(a)


def run(plants: Any, designs: Sequence[Any], sig: Any, bound: float) -> Result:
    """Every member of ``plants`` under its self-tuning design: rows, first bad samples, reasons, logs.

    The arguments and the first three results as :func:`previewctl.adaptive.kernels.batch.run`'s
    (``designs``: ``SelfTuningController`` or ``OutputSelfTuningController``, one horizon, form and
    window); ``logs``: each member's runtime log ``(k, code, detail)`` of its redesign checks.
    """
    if not lockstep(plants, designs):
        return _one_by_one(plants, designs, sig, bound)
    size, n, m, p = plants.size, plants.n, plants.m, plants.p
    N = sig.steps
    rts = _runtimes(designs, size)
    d0 = rts[0].design
    if any(rt.design.form != d0.form or rt.horizon != d0.horizon for rt in rts):
        raise ValueError("the self-tuning designs of one batch need one form and one horizon")
    integral, h1 = d0.form == "integral", d0.horizon + 1
    every = np.array([rt.design.redesign_every for rt in rts])
    r_len = n + m
    # the members' estimators and rings as slices of stacked arrays (the runtime reads its slice)
    rls = [i for i, rt in enumerate(rts) if isinstance(rt._est, RegularizedRLS)]
    ests = [e for e in (rts[i]._est for i in rls) if isinstance(e, RegularizedRLS)]
    others = [i for i in range(size) if i not in set(rls)]
    Ms = np.stack([e.moments for e in ests]) if ests else np.zeros((0, r_len + n, r_len))
    M0s = np.stack([e.increment for e in ests]) if ests else Ms
    lam = np.array([e.forgetting for e in ests])[:, None, None]
    for j, est in enumerate(ests):
        est.adopt(Ms[j])
    W = rts[0]._W
    if any(rt._W != W for rt in rts):
        raise ValueError("the self-tuning designs of one batch need one window")
    bufs = np.zeros((size, 2 * W, 2 * n + m))
    ring = np.array([0, 0, W], dtype=np.int64)
    for i, rt in enumerate(rts):
        rt._buf, rt._ring = bufs[i], ring
    K = np.stack([rt._K_law for rt in rts])  # (S, m, c): the gains in force
    Kd0 = np.stack([np.ascontiguousarray(rt._Kd_flat[:, p:]) for rt in rts])  # u(-1)'s gains
    # the plants and signals, member (or shared signal) last
    A, Bm, C, D = (time_major(M) for M in (plants.A, plants.B, plants.C, plants.D))
    has_D = bool(D.any())
    r_t = time_major(sig.r_pad)  # (N + h, p, Bs)
    ny, nx, wu, wx = (_signal(a) for a in (sig.noise_y, sig.noise_x, sig.w_u, sig.w_x))
    lo, hi = sig.u_lo[:, None], sig.u_hi[:, None]
    clip = bool(np.isfinite(sig.u_lo).any() or np.isfinite(sig.u_hi).any())

    X, U = np.empty((N, n, size)), np.empty((N, m, size))
    Y, YM = np.empty((N, p, size)), np.empty((N, p, size))
    first = np.full(size, -1, dtype=np.int64)
    reasons = [""] * size
    alive = np.ones(size, dtype=bool)

    def stop(bad: FloatArray, k: int, why: Any) -> None:
        for i in np.flatnonzero(alive & bad):
            first[i] = k
            reasons[i] = why(i) if callable(why) else _REASONS[why].format(bound=bound)
            alive[i] = False

    x = np.ascontiguousarray(np.broadcast_to(sig.x0.T, (n, size)))
    u_prev = np.zeros((m, size))
    x_prev, r_prev, u_last = np.zeros((n, size)), np.zeros((p, size)), np.zeros((m, size))
    phi = np.empty((size, r_len))
    z = np.empty((len(rls), r_len + n))
    with np.errstate(all="ignore"):
        for k in range(N):
            big = np.abs(x).max(axis=0)
            ok = big <= bound  # NaN fails it
            if not ok.all():
                stop(~ok, k, lambda i, x=x: state_problem(x[:, i], bound))
                if not alive.any():
                    break
            ym = np.einsum("ijb,jb->ib", C, x)
            if has_D:
                ym = ym + np.einsum("ijb,jb->ib", D, u_prev)
            if ny is not None:
                ym = ym + ny[k]
            xm = x + nx[k] if nx is not None else x
            rw = np.broadcast_to(r_t[k : k + h1], (h1, p, size))
            # -- SelfTuningRuntime.step, every member ---------------------------------------
            if k > 0:
                phi[:, :n], phi[:, n:] = x_prev.T, u_last.T
                if rls:
                    # M = lam M + (1 - lam) [H0; G0] + [phi; x] phi'   (RegularizedRLS.update)
                    z[:, :r_len], z[:, r_len:] = phi[rls], xm[:, rls].T
                    Ms *= lam
                    Ms += M0s
                    Ms += z[:, :, None] * phi[rls][:, None, :]
                for i in others:
                    rts[i]._est.update(phi[i].copy(), xm[:, i].copy())
                pos = int(ring[0])
                bufs[:, pos, :r_len] = phi
                bufs[:, pos + W] = bufs[:, pos]
                ring[0] = pos + 1 if pos + 1 < W else 0
                if ring[1] < W:
                    ring[1] += 1
                # the members whose check is due: the model in force's prediction test of all of them
                # at once (one lookahead for all), then each member's own check
                checked = np.flatnonzero(alive & (k % every == 0))
                if checked.size and len({rts[i].design.lookahead for i in checked}) == 1:
                    for b, j_force in zip(checked, force_errors(rts, checked, xm), strict=True):
                        rts[int(b)]._j_force = float(j_force)
                for b in checked:
                    rt = rts[int(b)]
                    rt._k = k
                    if isinstance(rt._est, RegularizedRLS):
                        rt._est.samples = k
                        rt._est.changed()
                    if rt._consider(np.ascontiguousarray(xm[:, b])) == 1:
                        K[b] = rt._K_law
                    rt._j_force = None
            # the preview law with each member's gains (preview_law, vectorized)
            rflat = rw.reshape(h1 * p, size)
            if integral:
                if k == 0:
                    u_last = np.einsum("bmc,cb->mb", Kd0, rflat[:-p])
                e = ym - rw[0]
                dr = rflat - np.concatenate((r_prev, rflat[:-p]))
                u = u_last + np.einsum("bmc,cb->mb", K, np.concatenate((xm - x_prev, e, dr)))
            else:
                u = np.einsum("bmc,cb->mb", K, np.concatenate((xm, rflat)))
            x_prev, r_prev = xm.copy(), rw[0].copy()
            # -- the plants ---------------------------------------------------------------------
            fin = np.isfinite(u).all(axis=0)
            if not fin.all():
                stop(~fin, k, 2)
            uk = np.minimum(np.maximum(u, lo), hi) if clip else u
            u_last = uk  # applied(u): the estimator learns the input after saturation
            upk = uk + wu[k] if wu is not None else uk
            yk = np.einsum("ijb,jb->ib", C, x)
            if has_D:
                yk = yk + np.einsum("ijb,jb->ib", D, upk)
            fin = np.isfinite(yk).all(axis=0)
            if not fin.all():
                stop(~fin, k, 3)
            X[k], U[k], Y[k], YM[k] = x, uk, yk, ym
            if k + 1 < N:
                nxt = np.einsum("ijb,jb->ib", A, x) + np.einsum("ijb,jb->ib", Bm, upk)
                x = nxt + wx[k] if wx is not None else nxt
            u_prev = upk
    for b in np.flatnonzero(first >= 0):
        for a in (X, U, Y, YM):
            a[first[b] :, :, b] = np.nan
    return Rows(X, U, Y, YM), first, reasons, [rt.log for rt in rts]
