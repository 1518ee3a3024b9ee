"""The adaptive controllers: the design result and its runtime.

Both MRAC and APC are a gain ``K`` on a regressor ``zeta`` (``u = K zeta``),
a model error ``E`` with its matched dynamics ``(A_m, Bbar)``, the solution
``P`` of the Lyapunov equation (13), and an update law
(:mod:`previewctl.adaptive.laws`). :class:`AdaptiveRuntime` implements the
runtime protocol of :mod:`previewctl.runtime`, so the controllers run in
:func:`previewctl.simulate` and in a user's own loop alike, and records per
step the gains, ``E' P E``, and, when the ideal gains are known, the
Lyapunov function (24) ``V = E'PE + tr(phi Gamma^+ phi')`` with the check of
the condition (14).
"""

from __future__ import annotations

import dataclasses
import math
import warnings
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

import numpy as np

from .._validation import FloatArray, readonly, vector, window
from ..design.controller import PreviewController
from ..errors import DesignError
from ..runtime import RuntimeBase, state_given
from ..system import DiscreteSystem
from .error_models import ErrorModel, ModelFollowing, NominalClosedLoop, ServoTracking
from .laws import AdaptationLaw

_F8 = np.dtype(float)

__all__ = ["AdaptiveController", "AdaptiveRuntime"]

Regressor = Callable[[FloatArray, FloatArray, FloatArray, "FloatArray | None"], FloatArray]


@dataclass(frozen=True, eq=False, repr=False)
class AdaptiveController:
    """An adaptive (MRAC) or adaptive preview (APC) controller design.

    Attributes
    ----------
    kind : {"mrac", "apc"}
    law : AdaptationLaw
        The update law, its ``Gamma`` and robust modifications.
    K0 : ndarray (m, nz)
        Initial gains on the regressor (the nominal design, ``K*`` of the
        paper's proof for model following).
    blocks : tuple of (name, start, stop)
        The layout of the regressor: ``x``, ``r`` (MRAC); ``x``, ``s`` (the
        error sum, integral form), ``r`` (the window r(k..k+h), flattened
        sample by sample), ``d`` (APC).
    error_model : {"model", "nominal", "tracking"}
        The model error used (:mod:`previewctl.adaptive.error_models`):
        MRAC's reference model, or APC's ``error_model`` keyword.
    A_m, B_bar, P : ndarray
        The matched error dynamics and the solution of eq (13),
        ``A_m' P A_m - P + L'L = -Q``.
    lyapunov_Q, lyapunov_LL : ndarray
        ``Q`` and ``L'L`` of eq (13).
    A_ref, B_ref : ndarray or None
        The reference model (12) of MRAC.
    preview : PreviewController or None
        The underlying preview design (APC).
    system : DiscreteSystem
        The design model.
    ideal_gains : ndarray or None
        ``K*`` for the plant the controller runs on, when it is known (set
        by :meth:`with_plant` for a matched mismatch); enables the recorded
        Lyapunov function (24).
    """

    kind: str
    law: AdaptationLaw
    K0: FloatArray
    blocks: tuple[tuple[str, int, int], ...]
    error_model: str
    A_m: FloatArray
    B_bar: FloatArray
    P: FloatArray
    lyapunov_Q: FloatArray
    lyapunov_LL: FloatArray
    system: DiscreteSystem
    horizon: int
    integral: bool
    preview: PreviewController | None = None
    A_ref: FloatArray | None = None
    B_ref: FloatArray | None = None
    ideal_gains: FloatArray | None = None

    @property
    def m(self) -> int:
        return int(self.K0.shape[0])

    @property
    def regressor_size(self) -> int:
        return int(self.K0.shape[1])

    def __repr__(self) -> str:
        return (
            f"AdaptiveController(kind={self.kind!r}, law={self.law.kind!r}, "
            f"error_model={self.error_model!r}, horizon={self.horizon}, regressor={self.regressor_size})"
        )

    # -- pieces ---------------------------------------------------------
    @property
    def adapted(self) -> FloatArray:
        """The regressor entries the law adapts (a non-zero column of ``Gamma``), ``(nz,)`` bools."""
        return np.asarray(np.any(self.law.Gamma != 0.0, axis=0))

    def fixed_feedback(self) -> tuple[FloatArray, FloatArray | None] | None:
        """``(Kx, Ki)`` when the law never moves the feedback gains, else ``None``.

        With ``adapt="preview"`` (APC's default) the columns of ``x`` and of the
        error sum ``s`` have a zero ``Gamma``, so every law (leakage and
        projection included: they act on ``K - K0``, zero there) keeps them at
        ``K0``'s: the loop's own dynamics are the fixed design's, and its
        spectral radius is known before the run; the adapted preview gains
        only drive it (``Ki`` is ``None`` without an error sum).
        """
        adapted = self.adapted
        names = {name for name, _, _ in self.blocks}
        if any(self.block(adapted, name).any() for name in ("x", "s") if name in names):
            return None
        return self.block(self.K0, "x"), self.block(self.K0, "s") if "s" in names else None

    def block(self, K: FloatArray, name: str) -> FloatArray:
        """The columns of a gain ``K`` (m, nz) that act on block ``name``."""
        for b, i, j in self.blocks:
            if b == name:
                return K[..., i:j]
        raise KeyError(f"no regressor block {name!r}; blocks are {[b for b, _, _ in self.blocks]}")

    def regressor(
        self, x: FloatArray, s: FloatArray, r_window: FloatArray, d_window: FloatArray | None
    ) -> FloatArray:
        """Stack ``zeta`` from the state, the error sum and the windows."""
        parts = []
        for name, _, _ in self.blocks:
            if name == "x":
                parts.append(x)
            elif name == "s":
                parts.append(s)
            elif name == "r":
                parts.append(r_window[0] if self.kind == "mrac" else r_window.reshape(-1))
            elif name == "d":
                assert d_window is not None
                parts.append(d_window.reshape(-1))
        return np.concatenate(parts)

    def regressors_along(self, res: Any) -> FloatArray:
        """``zeta(k)`` (N, nz) along a simulated run, rebuilt as the runtime builds it.

        ``res`` is a :class:`~previewctl.SimulationResult`; the error sum uses the
        measured output (it includes ``e(k)``), the windows hold the last sample
        past the end.
        """
        r = np.asarray(res.r, dtype=float)
        N, h = r.shape[0], self.horizon
        y = np.asarray(getattr(res, "y_measured", res.y), dtype=float)
        s = np.cumsum(y - r, axis=0)
        idx = np.minimum(np.arange(N)[:, None] + np.arange(h + 1)[None, :], N - 1)
        d = np.asarray(res.d, dtype=float) if any(b == "d" for b, _, _ in self.blocks) else None
        return np.stack(
            [self.regressor(res.x[k], s[k], r[idx[k]], None if d is None else d[idx[k]]) for k in range(N)]
        )

    @property
    def reference(self) -> str:
        """The former name of :attr:`error_model` (deprecated: ``reference`` is the signal)."""
        warnings.warn("AdaptiveController.reference is now AdaptiveController.error_model",
                      DeprecationWarning, stacklevel=2)
        return self.error_model

    def error_dynamics(self) -> ErrorModel:
        """The model error's dynamics (:mod:`previewctl.adaptive.error_models`) of :attr:`error_model`."""
        if self.error_model == "model":
            assert self.A_ref is not None and self.B_ref is not None
            return ModelFollowing(self.A_ref, self.B_ref)
        sysm = self.system
        if self.error_model == "nominal":
            return NominalClosedLoop(sysm.A, sysm.B, sysm.C, sysm.E, self.K0, self.regressor, self.integral)
        return ServoTracking(sysm.n, sysm.p)

    def runtime(self) -> AdaptiveRuntime:
        """A fresh runtime controller (for :func:`previewctl.simulate` or your own loop)."""
        return AdaptiveRuntime(self)

    # -- the ideal gains of a matched plant -------------------------------------
    def with_plant(self, plant: DiscreteSystem, *, rtol: float = 1e-9) -> AdaptiveController:
        """A copy that knows the ideal gains ``K*`` for ``plant``.

        ``K*`` makes the closed loop of ``plant`` equal to the reference
        (model following: ``A_t + B_t Kx* = A_m``, ``B_t Kr* = B_m``; APC
        nominal: the nominal closed loop). It exists when the mismatch is
        matched (in the range of ``B_t``); otherwise :class:`DesignError`.
        With it the runtime records the Lyapunov function (24).
        """
        if self.error_model == "tracking":
            raise DesignError(
                "the tracking reference model has no ideal gains (perfect tracking is not reachable "
                "by a gain); the Lyapunov function (24) is not defined for it, E'PE is recorded"
            )
        if (plant.n, plant.m, plant.p) != (self.system.n, self.system.m, self.system.p):
            raise ValueError(
                f"plant sizes (n, m, p) = {(plant.n, plant.m, plant.p)} differ from the design's "
                f"{(self.system.n, self.system.m, self.system.p)}"
            )
        target = self._ideal_target(plant)
        K_ideal, *_ = np.linalg.lstsq(plant.B, target, rcond=None)
        miss = float(np.abs(plant.B @ K_ideal - target).max())
        if miss > rtol * max(float(np.abs(target).max()), 1.0):
            raise DesignError(
                f"the plant mismatch is not matched (residual {miss:.3g} outside the range of B): "
                "no ideal gains exist, so the Lyapunov function (24) cannot be evaluated"
            )
        mask = self.adapted
        fixed_miss = float(np.abs((K_ideal - self.K0)[:, ~mask]).max()) if (~mask).any() else 0.0
        if fixed_miss > 1e-9 * max(float(np.abs(self.K0).max()), 1.0):
            raise DesignError(
                "the ideal gains differ from the initial ones in entries that are not adapted "
                f"(by {fixed_miss:.3g}); adapt them (adapt='all') to have an ideal parameter error"
            )
        return dataclasses.replace(self, ideal_gains=readonly(K_ideal))

    def _ideal_target(self, plant: DiscreteSystem) -> FloatArray:
        """The matrix ``B_t K*`` must equal, from the matching conditions."""
        sysm = self.system
        if self.error_model == "model":
            assert self.A_ref is not None and self.B_ref is not None
            return np.hstack([self.A_ref - plant.A, self.B_ref])
        if not np.allclose(plant.C, sysm.C):
            raise DesignError("the ideal gains of the nominal model need the same output matrix C")
        target = sysm.B @ self.K0
        target[:, : sysm.n] += sysm.A - plant.A
        for name, i, _ in self.blocks:
            if name == "d":
                # B_t Kdist0* + E_t = B Kdist0 + E on the d(k) sample
                target[:, i : i + sysm.l] += sysm.E - plant.E
        return target


class AdaptiveRuntime(RuntimeBase):
    """Adaptive control at run time: the update law applied sample by sample.

    Per sample ``k``: the error sum (integral form), the regressor
    ``zeta(k)``, the model error ``E(k)``; for the normalized law the update
    ``K(k-1) -> K(k)`` with ``eps(k) = E(k) - A_m E(k-1)`` and ``zeta(k-1)``;
    ``u(k) = K(k) zeta(k)``; for the paper's law the update ``K(k) -> K(k+1)``
    with ``E(k)``, ``zeta(k)`` (eq (15)); then the model advances.

    :meth:`record` gives ``gains`` (m, nz), ``ePe``, and with known ideal
    gains ``lyapunov`` (eq (24)), ``lyapunov_parameter``
    (``tr(phi Gamma^+ phi')``) and ``condition14_ok`` (1 when
    ``V(k) - V(k-1) <= -E(k-1)' Q E(k-1)``, which is what (14) guarantees in
    the proof of Theorem 3.1; 0 when violated; NaN at ``k = 0``).
    """

    def __init__(self, design: AdaptiveController) -> None:
        self.design = design
        self.horizon = design.horizon
        self.m = design.m
        sysm = design.system
        self.n, self.p = sysm.n, sysm.p
        self.dt: float | None = float(sysm.dt)
        self.l = 0
        for name, i, j in design.blocks:
            if name == "d":
                self.l = (j - i) // (design.horizon + 1)
        P, Bb, Am = design.P, design.B_bar, design.A_m
        BtP = Bb.T @ P
        BPB = BtP @ Bb
        # normalized: (Bbar'P Bbar)^-1 Bbar'P ; paper: Bbar' P A_m
        self._Mn = np.linalg.solve(BPB, BtP)
        self._Mp = BtP @ Am
        self._model = design.error_dynamics()
        law = design.law
        # what every step asks, decided once
        self._normalized = law.kind == "normalized" and law.active
        self._paper = law.kind == "paper" and law.active
        self._sized = law.dead_zone > 0.0  # the error size matters only with a dead zone
        self._ideal = design.ideal_gains is not None
        self._E_prev: FloatArray | None = None
        self._z_prev: FloatArray | None = None
        self._V_prev: float | None = None
        self._rec: dict[str, Any] = {}
        self._last: tuple[FloatArray, FloatArray] | None = None
        self._build_lean()
        self.reset()

    def _build_lean(self) -> None:
        """The lean step's data: the usual case (normalized law or none, diagonal Gamma, no dead zone).

        Its regressor is written into one of two preallocated vectors (the
        other holds ``zeta(k-1)``), and the update of the normalized law is
        written out for a diagonal ``Gamma``: the same arithmetic as
        :meth:`AdaptationLaw.increment`, without its general cases.
        """
        d, law = self.design, self.design.law
        self._lean = (
            law.kind == "normalized" or not law.active
        ) and law._diag is not None and not self._sized and not self._ideal
        nz, h1 = d.regressor_size, self.horizon + 1
        self._zbuf = (np.zeros(nz), np.zeros(nz))
        self._flip = 0
        self._slots = {name: slice(i, j) for name, i, j in d.blocks}
        self._r_all = d.kind != "mrac"  # APC: the window r(k..k+h); MRAC: r(k)
        self._gdiag = law._diag
        self._proj = law.projection
        self._pdiag = law._pdiag
        self._shapes = ((self.n,), (self.p,), (h1, self.p), (h1, self.l))
        self._cstep: Any = None

    def compile(self) -> bool:
        """Run the lean step compiled with numba from now on; ``True`` when it is in use.

        For the usual case of the lean step (the normalized law with a diagonal
        ``Gamma``, no dead zone) with APC's error models (``error_model="tracking"``,
        the default, or ``"nominal"``) or MRAC's reference model, without
        disturbance preview:
        a step from your own loop then costs about one function call
        (``benchmarks/bench_runtime_step.py``) instead of some twenty small
        numpy operations. The numbers agree with the numpy step to round-off.
        It compiles now, in this call: seconds the first time on a machine
        (numba caches the result on disk), a fraction of a second later; so
        call it before a real-time loop, not inside it. ``False`` (and the
        numpy step stays) without numba or for another case.

        Returns
        -------
        bool

        Examples
        --------
        >>> import numpy as np
        >>> import previewctl as pc
        >>> servo = pc.models.servomechanism()
        >>> rt = pc.design_apc(servo, Q=20, R=1, horizon=7, gamma=27.36, Gamma=0.01).runtime()
        >>> on = rt.compile()  # False without numba
        >>> u = rt.step(np.zeros(4), np.zeros(1), np.ones((8, 1)))
        >>> u.shape
        (1,)
        """
        from ._step_compiled import MODEL, NOMINAL, TRACKING, compiled_step

        d = self.design
        kind = {"tracking": TRACKING, "model": MODEL, "nominal": NOMINAL}.get(d.error_model)
        if not self._lean or kind is None or "d" in self._slots:
            return False
        if kind == NOMINAL and d.system.l:  # the nominal loop's E d(k): the compiled step has no d
            return False
        if kind == MODEL and not (np.array_equal(d.A_m, self._model.A_m)):  # type: ignore[attr-defined]
            return False
        fn = compiled_step()
        if fn is None:
            return False
        nz, nE = d.regressor_size, d.A_m.shape[0]
        self._ckind = kind
        self._zb, self._zpb = np.zeros(nz), np.zeros(nz)
        self._Eb, self._Epb = np.zeros(nE), np.zeros(nE)
        self._Knew = np.zeros_like(d.K0)
        sl = self._slots
        s_slot = sl.get("s", slice(0, 0))
        self._cslots = np.array([sl["x"].start, sl["x"].stop, s_slot.start, s_slot.stop,
                                 sl["r"].start, sl["r"].stop], dtype=float)
        law = d.law
        self._cpdiag = np.zeros(nz) if law._pdiag is None else np.ascontiguousarray(law._pdiag)
        self._cgdiag = np.ascontiguousarray(law._diag)
        self._cBm = (np.ascontiguousarray(self._model.B_m) if kind == MODEL  # type: ignore[attr-defined]
                     else np.zeros((self.n, self.p)))
        sysm = d.system
        self._cplant = (sysm.A, sysm.B, sysm.C, np.zeros(nz))  # the nominal loop's plant, its scratch
        # compile (or load numba's cache) now, on scratch arrays of the same types, so that no step
        # of the loop pays for it
        fn(kind, d.integral, True, np.zeros(self.n), np.zeros(self.p), np.zeros((self.horizon + 1) * self.p),
           d.K0.copy(), d.K0, np.zeros(self.p), np.zeros(nz), np.zeros(nz), np.zeros(nE), np.zeros(nE),
           np.zeros(self.n), d.A_m, self._cBm, self._Mn, self._cgdiag, self._cpdiag, 1.0, 1.0, 0.0,
           self._cslots, self._r_all, np.zeros_like(d.K0), np.zeros(self.m), np.zeros(self.p), *self._cplant)
        self._cstep = fn
        return True

    def __getstate__(self) -> dict[str, Any]:
        # a copy or a pickle runs the numpy step (a compiled function is this process's), until compile()
        return {**self.__dict__, "_cstep": None}

    def _compiled_step(self, x: FloatArray, y: FloatArray, rw: FloatArray) -> FloatArray:
        """The lean step through the compiled :func:`~previewctl.adaptive._step_compiled.step`."""
        d = self.design
        law = d.law
        update = self._normalized and self._E_prev is not None and self._z_prev is not None
        if update and self._E_prev is not self._Epb:  # the previous step was the general one
            self._Epb[...] = self._E_prev
            self._zpb[...] = self._z_prev
        model = self._model
        state = model.x_prev if self._ckind == 2 else model.x_m  # type: ignore[attr-defined]
        s_m = model.s_m if self._ckind == 1 else self._s  # type: ignore[attr-defined]
        u = np.empty(self.m)
        self._cstep(self._ckind, d.integral, update, np.ascontiguousarray(x), np.ascontiguousarray(y),
                    rw.reshape(-1), self.K, d.K0, self._s, self._zb, self._zpb, self._Eb, self._Epb, state,
                    d.A_m, self._cBm, self._Mn, self._cgdiag, self._cpdiag,
                    -1.0 if self._proj is None else float(self._proj), float(law.step), float(law.sigma),
                    self._cslots, self._r_all, self._Knew, u, s_m, *self._cplant)
        self._E_prev, self._z_prev = self._Epb, self._zpb
        self._last = (self._Eb, self.K)
        return u

    def __repr__(self) -> str:
        return f"AdaptiveRuntime({self.design!r})"

    def reset(self) -> None:
        self.K = np.array(self.design.K0, dtype=float, copy=True)
        self._model.reset()
        self._s = np.zeros(self.p)
        self._E_prev = None
        self._z_prev = None
        self._V_prev = None
        self._rec = {}
        self._last = None

    @property
    def gains(self) -> FloatArray:
        """The current gain ``K`` (a copy)."""
        return self.K.copy()

    def record(self) -> dict[str, Any]:
        if self._last is not None:
            # computed on demand: a user's loop that never asks pays nothing for it
            E, K = self._last
            self._rec = {"gains": K.copy(), "ePe": float(E @ self.design.P @ E)}
            self._last = None
        return dict(self._rec)

    def kernel_data(self) -> AdaptiveController:
        """The design: a linear plant under it may run in the compiled adaptive kernel."""
        return self.design

    def step(
        self, x: Any, y: Any, r_window: Any, d_window: Any = None
    ) -> FloatArray:
        """One sample of the adaptive law; returns ``u(k)``."""
        if self._lean:
            xs, ys, rs, ds = self._shapes
            try:  # float64 arrays of the right shapes: the lean step (the full checks otherwise)
                ok = (x.dtype is _F8 and y.dtype is _F8 and r_window.dtype is _F8
                      and x.shape == xs and y.shape == ys and r_window.shape == rs)
                if ok and self.l:
                    ok = d_window.dtype is _F8 and d_window.shape == ds
            except AttributeError:
                ok = False
            if ok:
                return self._lean_step(x, y, r_window, d_window)
        d = self.design
        law = d.law
        xv = vector("x", state_given(x), self.n)
        yv = vector("y", y, self.p)
        rw = window("r_window", r_window, self.horizon + 1, self.p)
        dw = window("d_window", d_window, self.horizon + 1, self.l) if self.l else None
        if d.integral:
            self._s = self._s + (yv - rw[0])
        zeta = d.regressor(xv, self._s, rw, dw)
        E = self._model.error(xv, yv, rw, self._s)
        if self._normalized and self._E_prev is not None:
            z_prev = self._z_prev
            assert z_prev is not None
            # eps(k) = E(k) - A_m E(k-1), normalized gradient with zeta(k-1)
            eps = E - d.A_m @ self._E_prev
            Gz = law.gamma_times(z_prev)
            size = math.inf
            if self._sized:
                size = math.sqrt(max(float(eps @ d.P @ eps), 0.0) / (1.0 + float(z_prev @ Gz)))
            self.K = law.increment(
                K=self.K, K0=d.K0, direction=self._Mn @ eps, zeta=z_prev, error_size=size, Gz=Gz
            )
        u = self.K @ zeta
        if self._ideal:
            self._record(E, self.K)
        else:
            self._last = (E, self.K)
        if self._paper:
            # K(k+1) = K(k) - Bbar' P A_m E(k) zeta(k)' Gamma   (15), repaired
            size = math.sqrt(max(float(E @ d.P @ E), 0.0)) if self._sized else math.inf
            self.K = law.increment(K=self.K, K0=d.K0, direction=self._Mp @ E, zeta=zeta, error_size=size)
        self._model.advance(rw, dw)
        self._E_prev, self._z_prev = E, zeta
        return u

    def _lean_step(self, x: FloatArray, y: FloatArray, rw: FloatArray, dw: FloatArray | None) -> FloatArray:
        """:meth:`step` for the usual case (``_build_lean``); the same numbers as the general step."""
        if self._cstep is not None:
            return self._compiled_step(x, y, rw)
        d = self.design
        slots = self._slots
        if d.integral:
            self._s = self._s + (y - rw[0])
        z = self._zbuf[self._flip]
        self._flip ^= 1
        z[slots["x"]] = x
        if d.integral:
            z[slots["s"]] = self._s
        z[slots["r"]] = rw.reshape(-1) if self._r_all else rw[0]
        if dw is not None and "d" in slots:
            z[slots["d"]] = dw.reshape(-1)
        E = self._model.error(x, y, rw, self._s)
        z_prev, E_prev = self._z_prev, self._E_prev
        if self._normalized and E_prev is not None and z_prev is not None:
            # eps(k) = E(k) - A_m E(k-1); K(k) = K(k-1) - mu (Mn eps) (Gamma z(k-1))' / (1 + z'Gamma z),
            # in AdaptationLaw.increment's order of operations (the same rounding)
            Gz = self._gdiag * z_prev
            law = d.law
            scale = law.step / (1.0 + float(z_prev.dot(Gz)))
            K_old = self.K
            K = K_old - scale * np.multiply.outer(self._Mn.dot(E - d.A_m.dot(E_prev)), Gz)
            if law.sigma:
                K -= law.sigma * (K_old - d.K0)
            if self._proj is not None:
                D = K - d.K0
                size = math.sqrt(max(float(((D * D).dot(self._pdiag)).sum()), 0.0))
                if size > self._proj:
                    K = d.K0 + D * (self._proj / size)
            self.K = K
        u: FloatArray = self.K.dot(z)
        self._last = (E, self.K)
        self._model.advance(rw, dw)
        self._E_prev, self._z_prev = E, z
        return u

    def _record(self, E: FloatArray, K: FloatArray) -> None:
        d = self.design
        ePe = float(E @ d.P @ E)
        rec: dict[str, Any] = {"gains": K.copy(), "ePe": ePe}
        if d.ideal_gains is not None:
            vp = d.law.parameter_norm2(K - d.ideal_gains)
            V = ePe + vp
            ok = np.nan
            if self._V_prev is not None and self._E_prev is not None:
                bound = -float(self._E_prev @ d.lyapunov_Q @ self._E_prev)
                tol = 1e-9 * max(abs(V), abs(float(self._V_prev)), 1e-300)
                ok = 1.0 if V - self._V_prev <= bound + tol else 0.0
            rec.update(lyapunov=V, lyapunov_parameter=vp, condition14_ok=ok)
            self._V_prev = V
        self._rec = rec
