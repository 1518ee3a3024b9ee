"""The designed preview controller, the result of :func:`design_preview`."""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np

from .._docs import accepts_models
from .._validation import FloatArray, frozen_in_place, readonly, readonly_or_none
from ..interop import ClosedLoop, as_system, closed_loop_systems, controller_system
from ..system import DiscreteSystem
from .assumptions import AssumptionReport
from .augmentation import PreviewProblem
from .solution import GainSolution

__all__ = ["PreviewController"]


def named_gains(
    prob: PreviewProblem, K_core: FloatArray, K_slots: FloatArray
) -> tuple[FloatArray, FloatArray | None, FloatArray, FloatArray | None]:
    """``(Kx, Ki, Kd, Kdist)`` of eq (2) from the law on the augmented state of ``prob``'s form.

    Plain form: ``u = K_core x + sum_j K_slots[j] [r(k+j); d(k+j)]``. Integral form:
    ``du = Ki e + Kx dx + sum_j K_slots[j] [dr(k+j+1); dd(k+j)]``, summed over time, so
    ``Kd[0] = 0`` and the disturbance gains end one sample earlier.
    """
    sysm, h, p = prob.system, prob.horizon, prob.system.p
    m = sysm.m
    l = sysm.l if prob.preview_disturbance else 0
    Kd = np.zeros((h + 1, m, p))
    Kdist = np.zeros((h + 1, m, l)) if l else None
    if prob.form == "plain":
        Kx, Ki = K_core, None
        Kd[:] = K_slots[:, :, :p]
        if Kdist is not None:
            Kdist[:] = K_slots[:, :, p:]
    else:
        Ki, Kx = K_core[:, :p], K_core[:, p:]
        Kd[1:] = K_slots[:, :, :p]
        if Kdist is not None:
            Kdist[:h] = K_slots[:, :, p:]
    return Kx, Ki, Kd, Kdist


@dataclass(frozen=True, eq=False, repr=False)
class PreviewController:
    """A preview controller in the positional form of the paper's eq (2).

    .. math::

        u(k) = K_x x(k) + K_i \\sum_{j=0}^{k} e(j) + \\sum_{i=0}^{h} K_d[i]\\, r(k+i)
               + \\sum_{i=0}^{h} K_{dist}[i]\\, d(k+i), \\qquad e = y - r.

    Attributes
    ----------
    Kx : ndarray, (m, n)
        State feedback (eq (2)'s ``K_x``).
    Ki : ndarray, (m, p) or None
        Gain on the summed tracking error; ``None`` in the plain form.
    Kd : ndarray, (h+1, m, p)
        Preview gains on ``r(k), ..., r(k+h)`` (eq (2)'s ``K_{d0} .. K_{dh}``).
        In the integral form ``Kd[0]`` is zero: the increment ``dr(k)`` is
        already in ``e(k)``.
    Kdist : ndarray, (h+1, m, l) or None
        Preview gains on the disturbance ``d(k), ..., d(k+h)`` when it was
        previewed (``preview_disturbance=True``), else ``None``.
    gamma : float or None
        The H-infinity level of eq (7); ``None`` for the LQ design.
    form : {"plain", "integral"}
    horizon : int
        The preview length ``h``.
    method : {"structured", "augmented"}
        The method asked for.
    route : {"structured", "augmented"}
        The computation that produced the gains: ``"augmented"`` for
        ``method="augmented"``, and also when the structured method fell back
        to the augmented solve because scipy could not solve its plant-sized
        Riccati equation.
    P : ndarray, (N0, N0)
        The core block of the solution of eq (8) (of the LQ equation when
        ``gamma`` is None); ``N0 = n`` (plain) or ``p + n`` (integral).
    P_cross : ndarray, (L, N0, q)
        The blocks of that solution between the core and each sample of the
        delay line.
    P_full : ndarray or None
        The whole augmented solution, from ``method="augmented"`` only.
    W : ndarray or None
        ``gamma^2 I - Lbar' P Lbar`` of eq (9) (positive definite).
    closed_loop_poles : ndarray
        Eigenvalues of the core closed loop (``A + B Kx`` in the plain form,
        the error system's in the integral form); the delay line adds only
        poles at zero.
    K_core, K_slots : ndarray
        The same law on the augmented state of eq (5): ``v = K_core X +
        sum_j K_slots[j] s(k+j)`` with ``v = u`` (plain) or ``du``
        (integral).
    """

    Kx: FloatArray
    Ki: FloatArray | None
    Kd: FloatArray
    Kdist: FloatArray | None
    gamma: float | None
    form: str
    horizon: int
    method: str
    route: str
    P: FloatArray
    P_cross: FloatArray
    P_full: FloatArray | None
    W: FloatArray | None
    closed_loop_poles: FloatArray
    K_core: FloatArray
    K_slots: FloatArray
    system: DiscreteSystem
    Q: FloatArray
    R: FloatArray
    Qx: FloatArray
    assumptions: AssumptionReport
    riccati_residual: float

    @classmethod
    def from_solution(
        cls,
        prob: PreviewProblem,
        sol: GainSolution,
        *,
        gamma: float | None,
        method: str,
        assumptions: AssumptionReport,
    ) -> PreviewController:
        """Name the gains of ``sol`` after eq (2) for the problem's form."""
        sysm, h = prob.system, prob.horizon
        Kx, Ki, Kd, Kdist = named_gains(prob, sol.K_core, sol.K_slots)
        return cls(
            Kx=readonly(Kx),
            Ki=readonly_or_none(Ki),
            Kd=frozen_in_place(Kd),  # made here, O(h): not copied
            Kdist=readonly_or_none(Kdist),
            gamma=gamma,
            form=prob.form,
            horizon=h,
            method=method,
            route=sol.route,
            P=readonly(sol.P_core),
            P_cross=frozen_in_place(sol.P_cross),  # the solution's, O(h): handed over
            P_full=readonly_or_none(sol.P_full),
            W=readonly_or_none(sol.W),
            closed_loop_poles=readonly(sol.closed_loop_poles, dtype=None),
            K_core=readonly(sol.K_core),
            K_slots=frozen_in_place(sol.K_slots),
            system=sysm,
            Q=readonly(prob.Q),
            R=readonly(prob.R),
            Qx=readonly(prob.Qx),
            assumptions=assumptions,
            riccati_residual=sol.residual,
        )

    @property
    def spectral_radius(self) -> float:
        """Largest modulus of the closed-loop poles (below 1: stable)."""
        return float(np.max(np.abs(self.closed_loop_poles)))

    def to_control(self) -> Any:
        """The controller as a discrete python-control ``StateSpace``.

        Inputs ``[x; y; r_ahead]`` (and ``d_ahead`` when ``d`` is previewed),
        output ``u``; the preview part is an FIR filter on the previewed
        reference ``r_ahead(k) = r(k+h)`` (:mod:`previewctl.interop`). The
        sign is previewctl's, ``u = +Kx x + ...``: ``Kx = -K`` of
        ``control.dlqr``.

        Examples
        --------
        >>> import previewctl as pc
        >>> ctrl = pc.design_preview(pc.models.servomechanism(), Q=20, R=1, horizon=7)
        >>> K = ctrl.to_control()
        >>> K.ninputs, K.noutputs, K.nstates          # x (4), y, r_ahead; s (1) + 7 delays
        (6, 1, 8)
        """
        return controller_system(self.Kx, self.Ki, self.Kd, self.Kdist, self.system.dt)

    @accepts_models
    def closed_loop(self, plant: Any = None) -> ClosedLoop:
        """The loop with ``plant`` (the design model by default) as python-control systems.

        Returns a :class:`~previewctl.interop.ClosedLoop`: ``.system`` from the
        previewed reference ``r(k+h)`` to ``[y; u; e]``, ``.loop`` the loop
        broken at the plant input for ``control.margin``/``control.bode``.

        Parameters
        ----------
        plant : DiscreteSystem or discrete-time LTI model, optional
            The plant the loop is closed around (default: the design model):
            {accepted models}

        Returns
        -------
        ClosedLoop

        Raises
        ------
        ValueError
            ``plant`` does not fit the controller's sizes (or is continuous).

        Examples
        --------
        >>> import control as ct
        >>> import previewctl as pc
        >>> servo = pc.models.servomechanism()
        >>> cl = pc.design_preview(servo, Q=20, R=1, horizon=7).closed_loop()
        >>> gm, pm, wg, wp = ct.margin(cl.loop)   # gm < 1: the loop stands a gain *reduction* to gm
        >>> round(float(gm), 3), round(float(pm), 1)
        (0.578, 33.8)
        """
        return closed_loop_systems(self.Kx, self.Ki, self.Kd, self.Kdist,
                                   self.system if plant is None else as_system(plant, what="plant"))

    def __repr__(self) -> str:
        kind = "LQ" if self.gamma is None else f"H-infinity gamma={self.gamma:g}"
        return (
            f"PreviewController({kind}, form={self.form!r}, horizon={self.horizon}, "
            f"method={self.method!r}, spectral_radius={self.spectral_radius:.4f})"
        )
