"""The adaptive closed loop in numpy: the fallback of the compiled kernel without numba.

:func:`loop` takes the data objects of :func:`previewctl.adaptive.kernels._compiled.loop`
and runs the same algorithm with vector operations, one Python iteration per
sample, written as :class:`~previewctl.adaptive.controller.AdaptiveRuntime`
writes it.
"""

from __future__ import annotations

import math

import numpy as np
from numpy.lib.stride_tricks import sliding_window_view

from ..._validation import FloatArray
from ._data import B_R0, B_RW, B_S, B_X, LawData, PlantData, Records, SignalData

__all__ = ["loop"]


def loop(plant: PlantData, sig: SignalData, law: LawData, rec: Records) -> tuple[int, int]:
    """The loop of :func:`~previewctl.adaptive.kernels._compiled.loop` with vector operations."""
    A, B, C, D, E = plant
    x0, r_pad, d_pad, r_flat, d_flat, noise_y, noise_x, w_u, w_x, u_lo, u_hi = sig
    K0, K_ideal, Gam, gam_d, Gp, gp_d, A_m, M_dir = law[:8]
    P, Q_l, A_ref, B_ref, Ad, Bd, Cd, Ed = law[8:16]
    blocks = law.blocks
    X, U, Y, YM, G, EPE, LYAP, LYAPP, COND = rec
    N, m, p, nz = X.shape[0], B.shape[1], C.shape[0], K0.shape[1]
    model, integral = law.model, law.integral
    normalized = law.normalized and law.active
    paper = not law.normalized and law.active
    proj, ideal, gdiag, gpdiag = law.proj, law.ideal, law.gdiag, law.gpdiag
    ld, h1, stride, rec_g = law.ld, law.h1, law.stride, law.rec_g
    le = Ed.shape[1] > 0 and Ed.shape[1] == d_pad.shape[1] and bool(d_pad.any())
    mu, radius, sigma, dead, bound = law.mu, law.radius, law.sigma, law.dead, law.bound
    # the windows r(k..k+h), d(k..k+h) flattened sample by sample: row k of a strided view
    r_win = sliding_window_view(r_flat, h1 * p)[::p]
    d_win = sliding_window_view(d_flat, h1 * ld)[::ld] if ld else None
    parts = [(int(c), int(i), int(j)) for c, i, j in blocks]
    # Gamma is zero outside the adapted span lo:hi
    ad = slice(law.lo, law.hi)
    Gam_a, Gp_a = Gam[ad, ad], Gp[ad, ad]
    gam_a, gp_a = gam_d[ad], gp_d[ad]
    # exact zeros need not be added: skip what is absent
    has_D, has_E = bool(D.any()), E.shape[1] > 0 and bool(E.any())
    has_ny, has_nx, has_wu, has_wx = (bool(a.any()) for a in (noise_y, noise_x, w_u, w_x))
    clip = bool(np.isfinite(u_lo).any() or np.isfinite(u_hi).any())

    def regressor(xx: FloatArray, ss: FloatArray, k: int) -> FloatArray:
        z = np.empty(nz)
        for code, i, j in parts:
            if code == B_X:
                z[i:j] = xx
            elif code == B_S:
                z[i:j] = ss
            elif code == B_R0:
                z[i:j] = r_pad[k]
            elif code == B_RW:
                z[i:j] = r_win[k]
            else:
                assert d_win is not None
                z[i:j] = d_win[k]
        return z

    def gamma_times(z: FloatArray) -> tuple[FloatArray, float]:
        # Gamma z, zero outside the adapted span
        Gz = np.zeros(nz)
        Gz[ad] = gam_a * z[ad] if gdiag else Gam_a @ z[ad]
        return Gz, float(z @ Gz)

    def update(Km: FloatArray, direction: FloatArray, Gz: FloatArray, scale: float, move: bool) -> FloatArray:
        # AdaptationLaw.increment: gradient step, leakage, radial projection
        new = Km.copy()
        if move:
            new -= scale * np.outer(direction, Gz)
        if sigma:
            new -= sigma * (Km - K0)
        if proj:
            Dm = new - K0
            Da = Dm[:, ad]
            n2 = float(np.sum(Da * gp_a * Da)) if gpdiag else float(np.trace(Da @ Gp_a @ Da.T))
            size = math.sqrt(max(n2, 0.0))
            if size > radius:
                new = K0 + Dm * (radius / size)
        return new

    x, u_prev, s = x0.copy(), np.zeros(m), np.zeros(p)
    xm, sm = np.zeros(Ad.shape[0]), np.zeros(p)
    K = K0.copy()
    E_prev: FloatArray | None = None
    z_prev = np.zeros(nz)
    V_prev = 0.0
    for k in range(N):
        big = float(np.abs(x).max())
        if not math.isfinite(big):
            return k, 1
        if big > bound:
            return k, 2
        ym = C @ x + D @ u_prev if has_D else C @ x
        if has_ny:
            ym = ym + noise_y[k]
        xv = x + noise_x[k] if has_nx else x
        r0 = r_pad[k]
        # -- AdaptiveRuntime.step --------------------------------------------------------
        if integral:
            s = s + (ym - r0)
        zeta = regressor(xv, s, k)
        if model == 0:  # e = x - x_m   (19)
            Ek = xv - xm
        elif model == 1:  # the nominal closed loop, with its own error sum
            if integral:
                sm = sm + (Cd @ xm - r0)
                Ek = np.concatenate([xv - xm, s - sm])
            else:
                Ek = xv - xm
        else:  # the ideal servo
            Ek = np.concatenate([ym - r0, xv - xm])
        if normalized and E_prev is not None:
            # eps(k) = E(k) - A_m E(k-1), normalized gradient with zeta(k-1)
            eps = Ek - A_m @ E_prev
            Gz, zGz = gamma_times(z_prev)
            size = math.sqrt(max(float(eps @ P @ eps), 0.0) / (1.0 + zGz))
            K = update(K, M_dir @ eps, Gz, mu / (1.0 + zGz), size > dead)
        u = K @ zeta
        ePe = float(Ek @ P @ Ek)
        EPE[k] = ePe
        if rec_g and k % stride == 0:
            G[k // stride] = K.reshape(-1)
        if ideal:
            phi = K - K_ideal
            vp = float(np.sum(phi * gp_d * phi)) if gpdiag else float(np.trace(phi @ Gp @ phi.T))
            V = ePe + vp
            LYAP[k], LYAPP[k] = V, vp
            if E_prev is not None:
                lim = -float(E_prev @ Q_l @ E_prev)
                tol = 1e-9 * max(abs(V), abs(V_prev), 1e-300)
                COND[k] = 1.0 if V - V_prev <= lim + tol else 0.0
            else:
                COND[k] = np.nan
            V_prev = V
        if paper:
            # K(k+1) = K(k) - Bbar' P A_m E(k) zeta(k)' Gamma   (15), repaired
            Gz, _ = gamma_times(zeta)
            K = update(K, M_dir @ Ek, Gz, mu, math.sqrt(max(ePe, 0.0)) > dead)
        if model == 0:  # x_m(k+1) = A_m x_m(k) + B_m r(k)   (12)
            xm = A_ref @ xm + B_ref @ r0
        elif model == 1:
            nxt = Ad @ xm + Bd @ (K0 @ regressor(xm, sm, k))
            # the design model's E d(k), previewed or not (as AdaptiveRuntime's nominal model)
            xm = nxt + Ed @ d_pad[k] if le else nxt
        else:
            xm = xv
        E_prev, z_prev = Ek, zeta
        # -- the plant ---------------------------------------------------------------------
        if not np.isfinite(u).all():
            return k, 3
        uk = np.minimum(np.maximum(u, u_lo), u_hi) if clip else u
        upk = uk + w_u[k] if has_wu else uk
        yk = C @ x + D @ upk if has_D else C @ x
        if not np.isfinite(yk).all():
            return k, 4
        X[k], U[k], Y[k], YM[k] = x, uk, yk, ym
        if k + 1 < N:
            nxt = A @ x + B @ upk
            if has_E:
                nxt = nxt + E @ d_pad[k]
            x = nxt + w_x[k] if has_wx else nxt
        u_prev = upk
    return -1, 0
