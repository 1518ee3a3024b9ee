"""The constrained preview controller (:class:`ConstrainedPreviewController`) at run time:
:class:`ConstrainedPreviewRuntime`, with a :class:`StepCertificate` per step.

Examples
--------
From a user's loop: the window ``r(k..k+h)`` as for :class:`~previewctl.runtime.PreviewRuntime`,
the certificate of every step in :attr:`ConstrainedPreviewRuntime.certificate`.

>>> import numpy as np
>>> import previewctl as pc
>>> servo = pc.models.servomechanism()
>>> lim = pc.Constraints(servo, u={"u": (-0.5, 0.5)})
>>> rt = pc.design_constrained_preview(servo, Q=20, R=1, horizon=7, constraints=lim).runtime()
>>> x = np.zeros(servo.n)
>>> for k in range(5):
...     u = rt.step(x, servo.C @ x, np.ones((8, 1)))
...     x = servo.A @ x + servo.B @ u
>>> rt.certificate.status, float(u[0]) <= 0.5
('optimal', True)
"""

from __future__ import annotations

import warnings
from dataclasses import dataclass
from typing import Any

import numpy as np

from .._validation import FloatArray, real_array, vector, window
from ..design import PreviewController
from ..errors import BindingLimitWarning, InfeasibleConstraintsError
from ..options import Initial, check_option
from ..runtime import RestStart, RuntimeBase, state_given
from ..system import DiscreteSystem
from . import _solver
from .constraints import INPUT_KINDS, Constraints
from .horizon import HorizonQP

__all__ = [
    "ConstrainedPreviewController",
    "ConstrainedPreviewRuntime",
    "StepCertificate",
]

_F8 = np.dtype(float)
_NONE = np.zeros(0)
#: a row joins the active set only if its Schur complement exceeds this fraction of ``M_jj``
DEPENDENT = 1e-12
#: without a warm start, as many rows violated by the unconstrained prediction seed the active set
SEED = 4
#: the status of a step: its code in :meth:`ConstrainedPreviewRuntime.record` and its name
STATUS = {0: "optimal", 1: "softened", 2: "iteration_cap", 3: "infeasible"}


@dataclass(frozen=True)
class StepCertificate:
    """What one constrained step solved, and how well.

    Attributes
    ----------
    status : {"optimal", "softened", "iteration_cap", "infeasible"}
        ``"softened"``: the hard limits admitted no input and the hard output and
        state limits gave way at the soft price; ``"iteration_cap"``: the cap was
        reached (the applied input is the iterate's, clipped into the hard input
        and rate limits of the stage); ``"infeasible"``: not even the input and
        rate limits could be met by the plan (the unconstrained input, clipped).
    iterations : int
        Solver iterations (one per change of the active set).
    kkt_residual : float
        The largest violation of the optimality conditions (primal feasibility of
        every row, its bound for the active rows), relative to the bounds' size.
    gap : float
        Duality gap, primal minus dual objective (0 at the solution, to round-off).
    max_violation : float
        Largest violation of a hard limit over the plan (in the limit's units).
    soft_violation : float
        Largest violation of a soft limit over the plan.
    cost_increase : float
        The plan's cost above the unconstrained optimum (soft penalty included).
    active : tuple of str
        The active limits (``"y zmp at stage 12 upper"``), the saturated soft ones
        marked ``"(gives way)"``.
    """

    status: str
    iterations: int
    kkt_residual: float
    gap: float
    max_violation: float
    soft_violation: float
    cost_increase: float
    active: tuple[str, ...]


@dataclass(frozen=True, eq=False)
class ConstrainedPreviewController:
    """A receding-horizon preview controller under limits (from :func:`design_constrained_preview`).

    Attributes
    ----------
    preview : PreviewController
        The unconstrained design: its law is what the controller applies when
        no limit binds, its Riccati solution ``P`` the terminal cost.
    constraints : Constraints
    qp : HorizonQP
        The structured problem of every step (:mod:`previewctl.constrained.horizon`).
    max_iter : int
        The iteration cap of the solver at each step.
    on_infeasible : {"soften", "raise"}
    tol : float
        Relative feasibility tolerance of a limit (times the size of its bounds).
    backend : {"auto", "numba", "numpy"}
    """

    preview: PreviewController
    constraints: Constraints
    qp: HorizonQP
    max_iter: int
    on_infeasible: str
    tol: float
    backend: str

    @property
    def horizon(self) -> int:
        return int(self.preview.horizon)

    @property
    def form(self) -> str:
        return str(self.preview.form)

    @property
    def system(self) -> DiscreteSystem:
        return self.preview.system

    def runtime(self) -> ConstrainedPreviewRuntime:
        """A fresh runtime (what :func:`~previewctl.simulate` and ``runtime_for`` use)."""
        return ConstrainedPreviewRuntime(self)

    def binding_at_rest(self) -> tuple[str, int] | None:
        """The first limit that the rest point (``x = 0``, ``u = 0``, ``du = 0``, ``y = 0``) does not
        hold strictly inside, and the first sample where it does not, or ``None``.

        Returns
        -------
        (str, int) or None
            ``("y zmp", 120)``: the limit's kind and channel, and the sample.
        """
        for lim in self.constraints.limits:
            out = ~((lim.lower < 0.0) & (lim.upper > 0.0))
            if np.any(out):
                return f"{lim.kind} {lim.name}", int(np.argmax(out))
        return None

    def _linear_only(self, what: str) -> None:
        at = self.binding_at_rest()
        if at is not None:
            warnings.warn(
                f"{what} is the unconstrained preview law: the constrained controller only where no limit "
                f"binds, and the {at[0]} limit does not hold the rest point (x = 0, u = 0, r = 0) strictly "
                f"inside at sample {at[1]}; check that no limit binds along the motion you analyse "
                "(res.extra['n_active'] == 0 in a simulation)",
                BindingLimitWarning,
                stacklevel=3,
            )

    def to_control(self) -> Any:
        """The controller's linear law as a python-control ``StateSpace``, valid only while no limit binds.

        With no limit active the minimizer of the constrained problem is the unconstrained preview
        law (``docs/constrained.md`` eq (2): zero deviations ``mu``), so the controller *is*
        ``self.preview`` there: this returns ``self.preview.to_control()`` (inputs ``[x; y;
        r_ahead]``, output ``u``, :meth:`previewctl.PreviewController.to_control`). Once a limit
        binds the controller is a piecewise-affine law that no linear system represents; check
        ``res.extra["n_active"] == 0`` along the motion you analyse.

        Returns
        -------
        control.StateSpace

        Warns
        -----
        BindingLimitWarning
            A limit does not hold the rest point (``x = 0``, ``u = 0``, ``r = 0``) strictly inside at
            some sample (it excludes zero, or a moving window leaves it): the linear law is then not
            the controller even at rest at that sample.

        Examples
        --------
        >>> import numpy as np
        >>> import previewctl as pc
        >>> servo = pc.models.servomechanism()
        >>> lim = pc.Constraints(servo, u={"u": (-0.5, 0.5)})
        >>> ctrl = pc.design_constrained_preview(servo, Q=20, R=1, horizon=7, constraints=lim)
        >>> K = ctrl.to_control()
        >>> bool(np.allclose(K.D, ctrl.preview.to_control().D)), K.nstates
        (True, 8)
        """
        self._linear_only("to_control()")
        return self.preview.to_control()

    def closed_loop(self, plant: Any = None) -> Any:
        """The loop of the linear law with ``plant``, valid **only while no limit binds**
        (:meth:`previewctl.PreviewController.closed_loop` of ``self.preview``; see :meth:`to_control`).

        Parameters
        ----------
        plant : DiscreteSystem or discrete-time LTI model, optional
            Default: the design model.

        Returns
        -------
        ClosedLoop

        Warns
        -----
        BindingLimitWarning
            As :meth:`to_control`.
        """
        self._linear_only("closed_loop()")
        return self.preview.closed_loop(plant)

    def __repr__(self) -> str:
        return (
            f"ConstrainedPreviewController(form={self.form!r}, horizon={self.horizon}, "
            f"limits={len(self.constraints.limits)}, rows={self.qp.rows})"
        )


def _solvers(backend: str) -> tuple[Any, Any]:
    """``(step_kernel, dual_active_set)`` of the backend."""
    if backend == "numpy":
        return _solver.step_kernel, _solver.dual_active_set
    from . import _compiled

    if backend == "numba" and not _compiled.HAVE_NUMBA:
        raise ImportError("backend='numba' needs numba: pip install numba")
    return _compiled.step_kernel, _compiled.dual_active_set


class ConstrainedPreviewRuntime(RuntimeBase):
    """The constrained preview controller's state and step.

    The state is the sample counter ``k`` (the bound signals are read at
    ``k + i``), the previous state ``x(k-1)`` and input ``u(k-1)`` (integral
    form; the input the plant received, through :meth:`applied`), and the last
    active set, the warm start of the next step (shifted by one stage).

    Parameters
    ----------
    ctrl : ConstrainedPreviewController
    initial : {"positional", "zero"}
        ``u(-1)`` of the integral form, as in
        :class:`~previewctl.runtime.IncrementalPreviewRuntime`: ``"positional"``
        (default) starts where the positional law of the unconstrained design
        does, so that both give the same ``u(k)`` while no limit binds.

    Attributes
    ----------
    certificate : StepCertificate or None
        The last step's.
    """

    def __init__(self, ctrl: ConstrainedPreviewController, *, initial: Initial = "positional") -> None:
        if not isinstance(ctrl, ConstrainedPreviewController):
            raise TypeError(f"ctrl must be a ConstrainedPreviewController, got {type(ctrl).__name__}")
        check_option("initial", initial, Initial)
        self.controller = ctrl
        self.initial = initial
        pre = ctrl.preview
        sysm = pre.system
        self.horizon = int(pre.horizon)
        self.n, self.m, self.p, self.l = sysm.n, sysm.m, sysm.p, 0
        self.dt = float(sysm.dt)
        self._kernel, self._solve = _solvers(ctrl.backend)
        qp = ctrl.qp
        self._qp = qp
        nr = qp.rows
        lims = qp.limits
        # per row: its limit's bound signal, flattened, and the sample offset of its stage
        self._slot = qp.row_slot.astype(np.int64)
        self._lim = qp.row_lim.astype(np.int64)
        lengths = np.array([lim.lower.size for lim in lims], dtype=np.int64)
        starts = np.concatenate([[0], np.cumsum(lengths)[:-1]]).astype(np.int64)
        self._sig_lo = np.concatenate([lim.lower for lim in lims]) if lims else np.zeros(0)
        self._sig_hi = np.concatenate([lim.upper for lim in lims]) if lims else np.zeros(0)
        self._row_start = starts[self._lim].astype(float)
        self._row_last = (lengths[self._lim] - 1).astype(float)
        # the row of (stage t - 1, same limit): the shift of the warm start
        index = {(int(t), int(a)): j for j, (t, a) in enumerate(zip(self._slot, self._lim, strict=True))}
        self._shift = np.array(
            [index.get((int(t) - 1, int(a)), -1) for t, a in zip(self._slot, self._lim, strict=True)],
            dtype=float,
        )
        # the hard input and rate rows of stage 0: the last guard of the applied input
        # rate rows first, input rows last: when the two boxes exclude each other (a previous input outside
        # the input limits by more than the rate allows), the input limits win
        self._stage0 = sorted(
            (
                (j, int(np.argmax(lims[int(self._lim[j])].row)), lims[int(self._lim[j])].kind == "du")
                for j in range(nr)
                if self._slot[j] == 0 and lims[int(self._lim[j])].kind in INPUT_KINDS
            ),
            key=lambda item: not item[2],
        )
        self._integral = ctrl.form == "integral"
        # the fixed arguments of the compiled step, as private writable copies (numba unboxes a read-only
        # array at about twice the cost of a writable one, and a step passes thirty of them)
        own = [
            np.array(a)
            for a in (
                qp.AcT,
                qp.PPsi,
                qp.CH,
                qp.Ks0,
                qp.Krho,
                qp.Kx,
                qp.Phix,
                qp.Gx,
                qp.Psix,
                qp.Cl,
                qp.Dl,
                qp.row_slot,
                qp.row_lim,
            )
        ]
        self._model = tuple(own)
        self._M, self._rho, self._tol, self._inv_norm, self._Amu0, self._off_ch = (
            np.array(a) for a in (qp.M, qp.rho, qp.tol, qp.inv_norm, qp.Amu0, qp.offset_ch)
        )
        self._xs, self._ys, self._rs = (self.n,), (self.p,), (self.horizon + 1, self.p)
        self.reset()

    def __repr__(self) -> str:
        return f"ConstrainedPreviewRuntime({self.controller!r})"

    def reset(self) -> None:
        """Back before ``k = 0``: the counter, ``x(-1)``, ``u(-1)`` and the warm start at zero."""
        self._k = 0
        self._x_prev = np.zeros(self.n)
        self._u_prev = np.zeros(self.m)
        self._warm = np.zeros(0)
        self._lam = np.zeros(self._qp.rows)
        self._plan_v: FloatArray | None = None
        self._sol: tuple[Any, ...] | None = None
        self._cert: StepCertificate | None = None

    def _empty_record(self) -> dict[str, Any]:
        return {
            "status": 0.0,
            "iterations": 0.0,
            "kkt_residual": 0.0,
            "max_violation": 0.0,
            "soft_violation": 0.0,
            "n_active": 0.0,
            "active": np.zeros(self._qp.rows),
        }

    def applied(self, u: FloatArray) -> None:
        """The input the plant received: ``u(k-1)`` of the next step."""
        self._u_prev = np.array(u, dtype=float).reshape(self.m)

    def record(self) -> dict[str, Any]:
        """The last step's certificate as numbers (stacked over time by ``simulate`` into ``res.extra``).

        ``status`` (0 optimal, 1 softened, 2 iteration cap, 3 infeasible), ``iterations``,
        ``kkt_residual``, ``max_violation`` (hard limits, over the plan), ``soft_violation``,
        ``n_active`` and ``active`` (per QP row: ``+-1`` active at the upper / lower
        bound, ``+-2`` a soft row giving way, ``0`` inactive; rows in the order of
        ``controller.qp``).
        """
        cert = self.certificate
        if cert is None or self._sol is None:
            return self._empty_record()
        state = self._sol[1]
        return {
            "status": float(self._sol[7]),
            "iterations": float(cert.iterations),
            "kkt_residual": cert.kkt_residual,
            "max_violation": cert.max_violation,
            "soft_violation": cert.soft_violation,
            "n_active": float(np.count_nonzero(state)),
            "active": state.copy(),
        }

    def _inputs(self, x: Any, y: Any, r_window: Any) -> tuple[FloatArray, FloatArray, FloatArray]:
        h1 = self.horizon + 1
        xv = vector("x", real_array("x", state_given(x), "a real vector"), self.n)
        yv = vector("y", real_array("y", y, "a real vector"), self.p)
        rw = window("r_window", real_array("r_window", r_window, "a real array"), h1, self.p)
        return xv, yv, rw

    def step(
        self,
        x: FloatArray,
        y: FloatArray,
        r_window: FloatArray,
        d_window: FloatArray | None = None,
    ) -> FloatArray:
        """Solve this sample's constrained problem and return ``u(k)``.

        Parameters
        ----------
        x : array_like, (n,)
            Measured state ``x(k)``.
        y : array_like, (p,)
            Measured output ``y(k)`` (the integral form's ``e(k) = y(k) - r(k)``).
        r_window : array_like, (h+1, p)
            ``r(k), ..., r(k+h)``.
        d_window : array_like, optional
            Ignored (the constrained design does not preview ``d``).

        Returns
        -------
        ndarray, (m,)

        Raises
        ------
        InfeasibleConstraintsError
            With ``on_infeasible="raise"``, when the hard limits admit no input.
        """
        try:  # fast path: float64 arrays of the right shapes need no conversion
            ok = (
                x.dtype is _F8
                and y.dtype is _F8
                and r_window.dtype is _F8
                and x.shape == self._xs
                and y.shape == self._ys
                and r_window.shape == self._rs
            )
        except AttributeError:  # not an array: the full checks say what is wrong
            ok = False
        xv, yv, rw = (x, y, r_window) if ok else self._inputs(x, y, r_window)
        qp, ctrl = self._qp, self.controller
        N0 = qp.N0
        Z0 = np.zeros(qp.nZ)
        if self._integral:
            if self._k == 0 and self.initial == "positional":
                # the positional start, held inside the hard input limits (a fictitious input outside
                # them would make the rate limits of the first step unmeetable)
                self._u_prev = self._into_box(RestStart(ctrl.preview).offset(rw[:-1], None))
            p = self.p
            Z0[:p] = yv - rw[0]
            Z0[p:N0] = xv - self._x_prev
            if qp.x_at >= 0:
                Z0[qp.x_at : qp.x_at + self.n] = xv
            S = np.ascontiguousarray(rw[1:] - rw[:-1])
        else:
            Z0[:N0] = xv
            S = rw
        if qp.u_at >= 0:
            Z0[qp.u_at : qp.u_at + self.m] = self._u_prev
        shift = self._start_correction(xv) if self._integral and self._k == 0 else _NONE
        c0, V, lo, hi, lam, state, c, iters, status, warm, v0 = self._kernel(
            *self._model,
            S,
            Z0,
            self._sig_lo,
            self._sig_hi,
            self._row_start,
            self._row_last,
            self._k,
            self._off_ch,
            rw,
            shift,
            self._M,
            self._rho,
            self._tol,
            self._inv_norm,
            self._warm,
            ctrl.max_iter,
            DEPENDENT,
            self._shift,
            SEED,
            self._Amu0,
        )
        rho = qp.rho
        if status == _solver.INFEASIBLE:
            if ctrl.on_infeasible == "raise":
                raise self._infeasible(state, c, lo, hi)
            rho = qp.rho_fallback
            lam, state, c, it2, status, warm = self._solve(
                self._M,
                c0,
                lo,
                hi,
                np.array(rho),
                self._tol,
                self._inv_norm,
                np.zeros(0),
                ctrl.max_iter,
                DEPENDENT,
                self._shift,
                SEED,
            )
            iters += it2
            if status == _solver.OPTIMAL:
                status = 1
            v0 = V[0] + qp.Amu0 @ lam if status != _solver.INFEASIBLE else V[0].copy()
        u = self._u_prev + v0 if self._integral else v0
        u = self._guard(u, lo, hi)
        self._sol = (lam, state, c, lo, hi, rho, int(iters), int(status))
        self._cert = None
        self._lam = lam
        self._warm = warm
        self._plan_v = V
        self._x_prev = xv.copy()
        self._u_prev = u.copy()
        self._k += 1
        return u

    def _start_correction(self, x: FloatArray) -> FloatArray:
        """The output and state rows' correction for the start's past, ``x(-1) = 0`` and ``u(-1)``.

        The integral form predicts with the velocity model ``dx(k+1) = A dx(k) + B du(k)``, the
        plant's own motion when the past is consistent, ``x(k) = A x(k-1) + B u(k-1)``. The start's
        past is not (``x(-1) = 0``; ``u(-1)`` the positional offset): with ``delta = x(0) - B u(-1)``
        the plant's state at stage ``t`` is the model's less ``sum_{j<t} A^j delta``.
        """
        sysm = self.controller.system
        delta = x - sysm.B @ self._u_prev
        out = np.zeros(self._qp.rows)
        if not np.any(delta):
            return out
        shift = np.zeros((self._qp.N + 1, self.n))
        a, acc = delta.copy(), np.zeros(self.n)
        for t in range(1, self._qp.N + 1):
            acc = acc + a
            a = sysm.A @ a
            shift[t] = -acc
        for j in range(self._qp.rows):
            lim = self._qp.limits[int(self._lim[j])]
            if lim.kind == "y":
                out[j] = lim.row @ (sysm.C @ shift[self._slot[j]])
            elif lim.kind == "x":
                out[j] = lim.row @ shift[self._slot[j]]
        return out

    def _into_box(self, u: FloatArray) -> FloatArray:
        """``u`` clipped into the hard input limits at sample 0."""
        for lim in self.controller.constraints.of("u"):
            i = int(np.argmax(lim.row))
            u[i] = min(max(u[i], lim.lower[0]), lim.upper[0])
        return u

    def _guard(self, u: FloatArray, lo: FloatArray, hi: FloatArray) -> FloatArray:
        """Clip ``u(k)`` into the hard input and rate limits of stage 0 (round-off, or the cap's fallback)."""
        for j, i, rate in self._stage0:
            base = self._u_prev[i] if rate else 0.0
            u[i] = min(max(u[i], base + lo[j]), base + hi[j])
        return u

    def _infeasible(
        self, state: FloatArray, c: FloatArray, lo: FloatArray, hi: FloatArray
    ) -> InfeasibleConstraintsError:
        viol = np.maximum(c - hi, lo - c) * self._qp.inv_norm
        j = int(np.argmax(np.where(state == 0, viol, -np.inf)))
        name = self._qp.row_name(j)
        return InfeasibleConstraintsError(
            f"step {self._k}: the hard limits admit no input ({name} cannot be met, by {viol[j]:.3g} in the "
            "metric of the inputs); make the output and state limits soft "
            "(Constraints(..., soft=('y', 'x'))), "
            "widen them, or use on_infeasible='soften'",
            step=self._k,
            limit=name,
        )

    @property
    def certificate(self) -> StepCertificate | None:
        """The last step's :class:`StepCertificate` (``None`` before the first step)."""
        if self._sol is None:
            return None
        if self._cert is None:
            self._cert = self._certify(*self._sol)
        return self._cert

    def _certify(
        self,
        lam: FloatArray,
        state: FloatArray,
        c: FloatArray,
        lo: FloatArray,
        hi: FloatArray,
        rho: FloatArray,
        iters: int,
        status: int,
    ) -> StepCertificate:
        qp = self._qp
        over = np.maximum(np.maximum(c - hi, lo - c), 0.0)
        soft = np.isfinite(rho)
        hard_v = float(np.max(over[~soft], initial=0.0))
        soft_v = float(np.max(over[soft], initial=0.0))
        active = np.abs(state) == 1
        bound = np.where(lam > 0, hi, lo)
        nz = lam != 0  # rows without a multiplier may have an infinite bound: leave them out
        gap_rows = lam[nz] * (c[nz] - bound[nz])
        penalty = float(np.sum(rho[soft] * over[soft]))
        quad = 0.5 * float(lam @ (qp.M @ lam)) if np.any(lam) else 0.0
        gap = penalty - float(np.sum(gap_rows))
        scale = qp.tol / self.controller.tol
        resid = np.where(active, np.abs(c - bound), np.where(np.abs(state) == 2, 0.0, over))
        kkt = float(np.max(resid / scale, initial=0.0))
        names = tuple(
            f"{qp.row_name(int(j))} {'upper' if state[j] > 0 else 'lower'}"
            + (" (gives way)" if abs(state[j]) == 2 else "")
            for j in np.nonzero(state)[0]
        )
        return StepCertificate(
            status=STATUS[status],
            iterations=iters,
            kkt_residual=kkt,
            gap=gap,
            max_violation=hard_v,
            soft_violation=soft_v,
            cost_increase=quad + penalty,
            active=names,
        )

    def plan(self) -> FloatArray:
        """The last step's planned decisions ``v(k..k+N-1)`` (``u``, or ``du`` in the integral form), (N, m).

        Recomputed from the last multipliers: ``mu = -1/2 blkdiag(R_bar)^-1 A' lambda``
        and the closed loop of the unconstrained law (``docs/constrained.md``).
        """
        qp = self._qp
        if self._plan_v is None:
            raise ValueError("no step yet: call step() first")
        mu = (qp.Mu @ self._lam).reshape(qp.N, qp.m)
        dZ = np.zeros(qp.nZ)
        out = np.empty((qp.N, qp.m))
        for i in range(qp.N):
            dv = qp.Kx @ dZ + mu[i]
            out[i] = self._plan_v[i] + dv
            dZ = qp.Phix @ dZ + qp.Gx @ dv
        return out
