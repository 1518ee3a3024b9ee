"""The compiled kernel of the adaptive closed loop (numba, optional), and its codes.

One function, :func:`loop`, runs the whole loop of
:mod:`previewctl.adaptive.kernels.loop` with explicit loops and no allocation per
step, in the sequence of :class:`~previewctl.adaptive.controller.AdaptiveRuntime`
and the plain loop of :mod:`previewctl.simulation`. No ``fastmath``; the long
sums (``K zeta``, ``zeta' Gamma zeta``) use four partial sums as BLAS does,
so the results agree with numpy to round-off, not to the last bit. Without
numba the functions stay plain Python (correct and slow;
:mod:`previewctl.adaptive.kernels._numpy` is what runs then).
"""

from __future__ import annotations

import math

import numpy as np

from ..._numba import HAVE_NUMBA
from ..._numba import inline as _inline
from ..._numba import jit as _jit
from ..._validation import FloatArray

# the codes and data records, shared with the numpy loop and the batch (numba-free, in ._data)
from ._data import B_DW, B_R0, B_RW, B_S, B_X, MODELS, REASONS, LawData, PlantData, Records, SignalData  # noqa: F401

__all__ = ["HAVE_NUMBA", "LawData", "PlantData", "Records", "SignalData", "cached", "loop"]


# -- the compiled kernel: explicit loops, no allocation per step ---------------------------
@_jit
def _matvec(M: FloatArray, v: FloatArray, out: FloatArray) -> None:
    for i in range(M.shape[0]):
        acc = 0.0
        for j in range(M.shape[1]):
            acc += M[i, j] * v[j]
        out[i] = acc


@_jit
def _quad(v: FloatArray, M: FloatArray) -> float:
    """``(v' M) v``, in numpy's order of ``v @ M @ v``."""
    acc = 0.0
    for j in range(M.shape[1]):
        t = 0.0
        for i in range(M.shape[0]):
            t += v[i] * M[i, j]
        acc += t * v[j]
    return acc


@_inline
def _dot(a: FloatArray, b: FloatArray) -> float:
    """``sum_j a[j] b[j]`` with four partial sums (as BLAS ``ddot`` does).

    The order differs from numpy's by round-off only; the four independent
    sums let the long sums of the h = 320 regressor run without waiting on
    one accumulator.
    """
    s0, s1, s2, s3 = 0.0, 0.0, 0.0, 0.0
    top = 4 * (a.shape[0] // 4)
    for j in range(0, top, 4):
        s0 += a[j] * b[j]
        s1 += a[j + 1] * b[j + 1]
        s2 += a[j + 2] * b[j + 2]
        s3 += a[j + 3] * b[j + 3]
    for j in range(top, a.shape[0]):
        s0 += a[j] * b[j]
    return (s0 + s1) + (s2 + s3)


# The helpers below loop from 0 over views (``out[i:j]``): with a start that
# may be negative, numba's index wrap-around check keeps LLVM from vectorizing.
@_inline
def _copy(src: FloatArray, dst: FloatArray) -> None:
    for j in range(src.shape[0]):
        dst[j] = src[j]


@_jit
def _regressor(
    blocks: FloatArray, x: FloatArray, s: FloatArray, r_flat: FloatArray, d_flat: FloatArray, k: int,
    h1: int, p: int, ld: int, out: FloatArray,
) -> None:
    """``zeta = [x; s; r(k..k+h); d(k..k+h)]`` (blocks in the design's order).

    ``r_flat``, ``d_flat`` are the padded signals flattened sample by sample, so
    the window ``r(k..k+h)`` is the run ``r_flat[k p : (k + h + 1) p]``.
    """
    for b in range(blocks.shape[0]):
        code, start, stop = blocks[b, 0], blocks[b, 1], blocks[b, 2]
        dst = out[start:stop]
        if code == B_X:
            _copy(x, dst)
        elif code == B_S:
            _copy(s, dst)
        elif code == B_R0:
            _copy(r_flat[k * p : (k + 1) * p], dst)
        elif code == B_RW:
            _copy(r_flat[k * p : (k + h1) * p], dst)
        else:
            _copy(d_flat[k * ld : (k + h1) * ld], dst)


@_jit
def _gamma_times(
    Gam: FloatArray, gam_d: FloatArray, diag: bool, lo: int, hi: int, z: FloatArray, out: FloatArray
) -> float:
    """``out = Gamma z`` on the adapted span ``lo:hi`` (zero elsewhere); returns ``z' Gamma z``."""
    za, oa = z[lo:hi], out[lo:hi]
    if diag:
        ga = gam_d[lo:hi]
        for j in range(za.shape[0]):
            oa[j] = ga[j] * za[j]
    else:
        for j in range(za.shape[0]):
            oa[j] = _dot(Gam[lo + j, lo:hi], za)
    return _dot(za, oa)


@_jit
def _norm2(D: FloatArray, Gp: FloatArray, gp_d: FloatArray, diag: bool, lo: int, hi: int) -> float:
    """``tr(D Gamma^+ D')`` over the columns ``lo:hi``."""
    acc = 0.0
    for a in range(D.shape[0]):
        Da = D[a, lo:hi]
        if diag:
            ga = gp_d[lo:hi]
            for j in range(Da.shape[0]):
                acc += (Da[j] * ga[j]) * Da[j]
        else:
            for j in range(Da.shape[0]):
                t = 0.0
                for i in range(Da.shape[0]):
                    t += Da[i] * Gp[lo + i, lo + j]
                acc += t * Da[j]
    return acc


@_jit
def _update(
    K: FloatArray, K0: FloatArray, direction: FloatArray, Gz: FloatArray, scale: float, move: bool,
    sigma: float, proj: bool, radius: float, Gp: FloatArray, gp_d: FloatArray, gpdiag: bool,
    lo: int, hi: int, work: FloatArray,
) -> None:
    """``K <- K - scale d (Gamma zeta)' - sigma (K - K0)``, then the projection (in place).

    Only the columns ``lo:hi`` can move: ``Gamma`` is zero outside them.
    """
    Ga = Gz[lo:hi]
    for a in range(K.shape[0]):
        Ka, K0a, da = K[a, lo:hi], K0[a, lo:hi], direction[a]
        if sigma != 0.0:
            for j in range(Ka.shape[0]):
                old = Ka[j]
                new = old - scale * (da * Ga[j]) if move else old
                Ka[j] = new - sigma * (old - K0a[j])
        elif move:
            for j in range(Ka.shape[0]):
                Ka[j] = Ka[j] - scale * (da * Ga[j])
    if proj:
        for a in range(K.shape[0]):
            Ka, K0a, Wa = K[a, lo:hi], K0[a, lo:hi], work[a, lo:hi]
            for j in range(Ka.shape[0]):
                Wa[j] = Ka[j] - K0a[j]
        size = math.sqrt(max(_norm2(work, Gp, gp_d, gpdiag, lo, hi), 0.0))
        if size > radius:
            ratio = radius / size
            for a in range(K.shape[0]):
                Ka, K0a, Wa = K[a, lo:hi], K0[a, lo:hi], work[a, lo:hi]
                for j in range(Ka.shape[0]):
                    Ka[j] = K0a[j] + Wa[j] * ratio


@_jit
def loop(plant: PlantData, sig: SignalData, law: LawData, rec: Records) -> tuple[int, int]:
    """The closed loop, sample by sample; returns ``(stop step or -1, reason code)``."""
    A, B, C, D, E = plant
    x0, r_pad, d_pad, r_flat, d_flat, noise_y, noise_x, w_u, w_x, u_lo, u_hi = sig
    K0, K_ideal, Gam, gam_d, Gp, gp_d = law.K0, law.K_ideal, law.Gam, law.gam_d, law.Gp, law.gp_d
    A_m, M_dir, P, Q_l = law.A_m, law.M_dir, law.P, law.Q_l
    A_ref, B_ref, Ad, Bd, Cd, Ed = law.A_ref, law.B_ref, law.Ad, law.Bd, law.Cd, law.Ed
    blocks = law.blocks
    X, U, Y, YM, G, EPE, LYAP, LYAPP, COND = rec
    N, n, m, p, lp = X.shape[0], A.shape[0], B.shape[1], C.shape[0], E.shape[1]
    nz, ne, nd = K0.shape[1], A_m.shape[0], Ad.shape[0]
    model, normalized, active, integral = law.model, law.normalized, law.active, law.integral
    proj, ideal, gdiag, gpdiag = law.proj, law.ideal, law.gdiag, law.gpdiag
    ld, h1, stride, rec_g, lo, hi = law.ld, law.h1, law.stride, law.rec_g, law.lo, law.hi
    # the nominal loop's E d(k): the design model's E on the plant's disturbance, previewed or not
    # (as AdaptiveRuntime's model, which reads the d window the loop gives whenever the plant has one)
    le = Ed.shape[1] if Ed.shape[1] == d_pad.shape[1] else 0
    mu, radius, sigma, dead, bound = law.mu, law.radius, law.sigma, law.dead, law.bound
    x, xv, xn = x0.copy(), np.zeros(n), np.zeros(n)
    ym, y, s = np.zeros(p), np.zeros(p), np.zeros(p)
    u, up, u_prev = np.zeros(m), np.zeros(m), np.zeros(m)
    zeta, z_prev, Gz = np.zeros(nz), np.zeros(nz), np.zeros(nz)
    Ek, E_prev, eps, tmp = np.zeros(ne), np.zeros(ne), np.zeros(ne), np.zeros(ne)
    direction, work = np.zeros(m), np.zeros((m, nz))
    xm, xm_next, sm, zm, um = np.zeros(nd), np.zeros(nd), np.zeros(p), np.zeros(nz), np.zeros(m)
    K = K0.copy()
    V_prev = 0.0
    # 0 as an int64 variable: a constant 0 passed to _norm2 is typed as a literal, and _norm2 would
    # compile a second time for it (0.3-0.6 s of a cold compilation)
    first = nz - nz
    for k in range(N):
        # the state check of the plain loop, before the controller reads x(k)
        finite, big = True, 0.0
        for i in range(n):
            if not math.isfinite(x[i]):
                finite = False
            elif abs(x[i]) > big:
                big = abs(x[i])
        if not finite:
            return k, 1
        if big > bound:
            return k, 2
        # y_m(k) = C x(k) + D u_p(k-1) + n_y(k);  the controller reads x(k) + n_x(k)
        for i in range(p):
            acc = 0.0
            for j in range(n):
                acc += C[i, j] * x[j]
            acc2 = 0.0
            for j in range(m):
                acc2 += D[i, j] * u_prev[j]
            ym[i] = (acc + acc2) + noise_y[k, i]
        for i in range(n):
            xv[i] = x[i] + noise_x[k, i]
        # -- AdaptiveRuntime.step --------------------------------------------------------
        if integral:
            for i in range(p):
                s[i] = s[i] + (ym[i] - r_pad[k, i])
        _regressor(blocks, xv, s, r_flat, d_flat, k, h1, p, ld, zeta)
        if model == 0:  # e(k) = x(k) - x_m(k)   (19)
            for i in range(n):
                Ek[i] = xv[i] - xm[i]
        elif model == 1:  # [x - x_m; s - s_m], the model's error sum with y_m = C x_m
            for i in range(n):
                Ek[i] = xv[i] - xm[i]
            if integral:
                for i in range(p):
                    acc = 0.0
                    for j in range(nd):
                        acc += Cd[i, j] * xm[j]
                    sm[i] = sm[i] + (acc - r_pad[k, i])
                    Ek[n + i] = s[i] - sm[i]
        else:  # the ideal servo: [y - r(k); x(k) - x(k-1)]
            for i in range(p):
                Ek[i] = ym[i] - r_pad[k, i]
            for i in range(n):
                Ek[p + i] = xv[i] - xm[i]
        if normalized and active and k > 0:
            # eps(k) = E(k) - A_m E(k-1), normalized gradient with zeta(k-1)
            _matvec(A_m, E_prev, tmp)
            for i in range(ne):
                eps[i] = Ek[i] - tmp[i]
            _matvec(M_dir, eps, direction)
            zGz = _gamma_times(Gam, gam_d, gdiag, lo, hi, z_prev, Gz)
            size = math.sqrt(max(_quad(eps, P), 0.0) / (1.0 + zGz))
            _update(K, K0, direction, Gz, mu / (1.0 + zGz), size > dead, sigma, proj, radius, Gp, gp_d,
                    gpdiag, lo, hi, work)
        uc = 0.0
        for a in range(m):
            u[a] = _dot(K[a], zeta)
            uc += 0.0 if math.isfinite(u[a]) else 1.0
        # the records: K(k), E'PE, the Lyapunov function (24) and the check of (14)
        ePe = _quad(Ek, P)
        EPE[k] = ePe
        if rec_g and k % stride == 0:
            _copy(K.reshape(-1), G[k // stride])
        if ideal:
            for a in range(m):
                for j in range(nz):
                    work[a, j] = K[a, j] - K_ideal[a, j]
            vp = _norm2(work, Gp, gp_d, gpdiag, first, nz)
            V = ePe + vp
            LYAP[k] = V
            LYAPP[k] = vp
            if k > 0:
                lim = -_quad(E_prev, Q_l)
                tol = 1e-9 * max(abs(V), abs(V_prev), 1e-300)
                COND[k] = 1.0 if V - V_prev <= lim + tol else 0.0
            else:
                COND[k] = np.nan
            V_prev = V
        if not normalized and active:
            # K(k+1) = K(k) - Bbar' P A_m E(k) zeta(k)' Gamma   (15), repaired
            _matvec(M_dir, Ek, direction)
            _gamma_times(Gam, gam_d, gdiag, lo, hi, zeta, Gz)
            _update(K, K0, direction, Gz, mu, math.sqrt(max(ePe, 0.0)) > dead, sigma, proj, radius, Gp,
                    gp_d, gpdiag, lo, hi, work)
        # the model advances
        if model == 0:  # x_m(k+1) = A_m x_m(k) + B_m r(k)   (12)
            for i in range(nd):
                acc = 0.0
                for j in range(nd):
                    acc += A_ref[i, j] * xm[j]
                acc2 = 0.0
                for c in range(p):
                    acc2 += B_ref[i, c] * r_pad[k, c]
                xm_next[i] = acc + acc2
            for i in range(nd):
                xm[i] = xm_next[i]
        elif model == 1:  # the nominal closed loop: x_m+ = A x_m + B K0 zeta_m (+ E d(k))
            _regressor(blocks, xm, sm, r_flat, d_flat, k, h1, p, ld, zm)
            _matvec(K0, zm, um)
            for i in range(nd):
                acc = 0.0
                for j in range(nd):
                    acc += Ad[i, j] * xm[j]
                acc2 = 0.0
                for a in range(m):
                    acc2 += Bd[i, a] * um[a]
                xm_next[i] = acc + acc2
                if le > 0:
                    acc3 = 0.0
                    for c in range(le):
                        acc3 += Ed[i, c] * d_pad[k, c]
                    xm_next[i] = xm_next[i] + acc3
            for i in range(nd):
                xm[i] = xm_next[i]
        else:  # x(k-1) for the next sample
            for i in range(n):
                xm[i] = xv[i]
        # E(k), zeta(k) become the previous ones: swap the buffers
        Ek, E_prev = E_prev, Ek
        zeta, z_prev = z_prev, zeta
        # -- the plant ---------------------------------------------------------------------
        if uc != 0.0:
            return k, 3
        out_bad = False
        for a in range(m):
            v = u[a]
            if v < u_lo[a]:
                v = u_lo[a]
            if v > u_hi[a]:
                v = u_hi[a]
            U[k, a] = v
            up[a] = v + w_u[k, a]
        for i in range(p):
            acc = 0.0
            for j in range(n):
                acc += C[i, j] * x[j]
            acc2 = 0.0
            for a in range(m):
                acc2 += D[i, a] * up[a]
            y[i] = acc + acc2
            if not math.isfinite(y[i]):
                out_bad = True
        if out_bad:
            return k, 4
        for i in range(n):
            X[k, i] = x[i]
        for i in range(p):
            Y[k, i] = y[i]
            YM[k, i] = ym[i]
        if k + 1 < N:
            # x(k+1) = A x + B u_p + E d(k) + w_x(k)
            for i in range(n):
                acc = 0.0
                for j in range(n):
                    acc += A[i, j] * x[j]
                acc2 = 0.0
                for a in range(m):
                    acc2 += B[i, a] * up[a]
                acc3 = 0.0
                for c in range(lp):
                    acc3 += E[i, c] * d_pad[k, c]
                xn[i] = ((acc + acc2) + acc3) + w_x[k, i]
            for i in range(n):
                x[i] = xn[i]
        for a in range(m):
            u_prev[a] = up[a]
    return -1, 0




def cached() -> bool:
    """Whether numba's on-disk cache holds :func:`loop` compiled from this source for this machine.

    A question about files, answered by numba's own cache object of :func:`loop` (no cache path
    rebuilt here): its index exists, is of this numba version, is not older than this source file
    (numba's stamp), and holds an entry for this bytecode and this CPU (numba's index key). It
    compiles and loads nothing. ``False`` without numba, and if numba's cache internals are not
    the ones this reads (then :mod:`.tiering` decides as for a cold cache).
    """
    if not HAVE_NUMBA:
        return False
    try:
        cache = loop._cache  # type: ignore[attr-defined]
        index = cache._cache_file._load_index()  # {} when absent, of another version or stale
        if not index:
            return False
        _, magic, code = cache._index_key(None, loop.targetctx.codegen())  # type: ignore[attr-defined]
        return any(key[1] == magic and key[2] == code for key in index)
    except Exception:  # numba's private cache API moved: no answer, decide as for a cold cache
        return False
