"""The 2DOF helicopter of section 4.2 and appendix A (Quanser 2DOF Helicopter).

The appendix gives the equations of motion, a linear model "about the level
flight" and the parameters of Table 4. They do not agree with each other;
the printed model is the default and the other readings are named variants
(all listed in ``docs/models.md``):

1. The B matrix uses ``k_py`` in both columns of both rows and puts
   ``l k_yy`` (the yaw motor's constant) in the *pitch*-voltage column of the
   yaw row; Table 4 lists ``k_yp`` (pitch voltage to yaw torque) which the
   matrix never uses.
2. The yaw equation of motion has ``v_y`` in both input terms
   (``l k_yy v_y cos(theta) + k_py v_y cos(theta)``), which disagrees with the
   printed B matrix.
3. The linear model divides the yaw terms by ``J_y = J_p + J_shaft`` while
   the nonlinear yaw inertia is ``J_p cos(theta)^2 + J_shaft``: consistent at
   theta = 0; Table 4 gives ``J_y`` directly (0.0539), so ``J_shaft = 0.0039``.
4. Signs of the coupling terms: the pitch equation has
   ``+ J_y sin cos psi'^2`` on the left (the usual centrifugal term of a
   body yawing at psi' appears with the opposite sign); we keep the printed
   signs.

Variants of the input matrix (rows: pitch, yaw accelerations; columns: the
pitch and yaw voltages; every row divided by its inertia, ``J_p`` and ``J_y``):

================  =================================  ===========================================
``"printed"``     ``[[l k_pp, k_py], [l k_yy, k_py]]`` the appendix matrix (the default)
``"equations"``   ``[[l k_pp, k_py], [0, l k_yy + k_py]]`` the printed equations of motion, linearized
``"physical"``    ``[[l k_pp, k_py], [k_yp, l k_yy]]`` each Table 4 constant used once, as in the
                                                       Quanser model (pitch torque ``K_pp V_p + K_py V_y``,
                                                       yaw torque ``K_yp V_p + K_yy V_y``)
``"swapped"``     ``[[l k_pp, k_py], [k_py, l k_yy]]`` the printed yaw row with its columns swapped
``"kyp-yaw"``     ``[[l k_pp, k_py], [l k_yy, k_yp]]`` the printed matrix, the yaw row's ``k_py`` read
                                                       as ``k_yp``
``"kyp-pitch"``   ``[[l k_pp, k_yp], [l k_yy, k_py]]`` the printed matrix, the pitch row's ``k_py``
                                                       read as ``k_yp``
``"diagonal"``    ``[[l k_pp, 0], [0, l k_yy]]``       no cross-coupling of the voltages
================  =================================  ===========================================

Each has a ``"-no-l"`` twin (``"printed-no-l"``, ...) with the moment arm ``l``
left out of the motor terms: Table 4's ``k_pp = 0.185 * 0.20962`` already
reads as a torque constant (an arm of 0.185 m times a thrust constant), and
``l = 0.0168`` m multiplying it again makes the pitch input gain tiny.

The discretization (:func:`helicopter`'s ``discretization``) is a second,
independent choice: the paper says "discretized with sample time 0.5 s" and
prints only the continuous matrices. ``"zoh"`` (default) is the exact
zero-order hold, ``"euler"`` the forward difference ``(I + T A, T B)``, and
``"raw"`` takes the printed continuous ``A, B`` as the discrete model, as
MATLAB's ``ss(A, B, C, D, 0.5)`` would (``docs/reproduction.md``: the reading
that comes closest to the paper's classical-preview rows).
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

import numpy as np

from ..nonlinear import NonlinearPlant
from ..options import HelicopterDiscretization, Variant, check_option, choices
from ..system import DiscreteSystem

__all__ = [
    "HELICOPTER_DISCRETIZATIONS",
    "HELICOPTER_PARAMETERS",
    "HELICOPTER_VARIANTS",
    "HelicopterParameters",
    "helicopter",
    "helicopter_continuous",
    "helicopter_nonlinear",
]

#: the helicopter's channel names and units (appendix A; the inputs are voltage deviations)
CHANNELS: dict[str, Any] = {
    "states": ("theta", "psi", "theta_dot", "psi_dot"),
    "inputs": ("dv_p", "dv_y"),
    "outputs": ("theta", "psi"),
    "units": {"theta": "rad", "psi": "rad", "theta_dot": "rad/s", "psi_dot": "rad/s",
              "dv_p": "V", "dv_y": "V"},
}

HELICOPTER_VARIANTS: tuple[str, ...] = choices(Variant)
HELICOPTER_DISCRETIZATIONS: tuple[str, ...] = choices(HelicopterDiscretization)


@dataclass(frozen=True)
class HelicopterParameters:
    """Table 4 of the paper (SI units).

    Attributes
    ----------
    k_pp, k_yy : float
        Thrust constants of the pitch and yaw motors times the arm 0.185 m, N/V.
    k_yp, k_py : float
        Cross torque constants (pitch voltage to yaw torque, yaw voltage to pitch torque), N m/V.
    J_p, J_y : float
        Pitch and yaw inertias, kg m^2 (``J_y = J_p + J_shaft``).
    c_p, c_y : float
        Viscous friction of pitch and yaw, kg m^2/s.
    m : float
        Mass, kg.
    l, h, R_c : float
        Moment arm of the motors, height and offset of the centre of mass, m.
    g : float
        Gravity, m/s^2.
    """

    k_pp: float = 0.185 * 0.20962  # N/V
    k_yy: float = 0.185 * 0.050271  # N/V
    k_yp: float = 0.0083316  # N m/V
    k_py: float = 0.0041362  # N m/V
    J_p: float = 0.0500  # kg m^2
    J_y: float = 0.0500 + 0.0039  # kg m^2, = J_p + J_shaft
    c_p: float = 0.0100000  # kg m^2/s
    c_y: float = 0.0071428  # kg m^2/s
    m: float = 1.326  # kg
    l: float = 0.0168  # m
    h: float = 0.0139  # m
    R_c: float = 0.0094  # m
    g: float = 9.81  # m/s^2

    @property
    def J_shaft(self) -> float:
        return self.J_y - self.J_p

    def input_matrix(self, variant: Variant) -> np.ndarray:
        """The 2 x 2 map from ``[dv_p, dv_y]`` to ``[theta'', psi'']`` of ``variant`` (module docstring)."""
        check_option("variant", variant, Variant)
        base, arm = (variant[: -len("-no-l")], 1.0) if variant.endswith("-no-l") else (variant, self.l)
        pp, yy = arm * self.k_pp, arm * self.k_yy
        rows = {
            "printed": ([pp, self.k_py], [yy, self.k_py]),
            "equations": ([pp, self.k_py], [0.0, yy + self.k_py]),
            "physical": ([pp, self.k_py], [self.k_yp, yy]),
            "swapped": ([pp, self.k_py], [self.k_py, yy]),
            "kyp-yaw": ([pp, self.k_py], [yy, self.k_yp]),
            "kyp-pitch": ([pp, self.k_yp], [yy, self.k_py]),
            "diagonal": ([pp, 0.0], [0.0, yy]),
        }
        pitch, yaw = rows[base]
        return np.vstack([np.array(pitch) / self.J_p, np.array(yaw) / self.J_y])

    def equilibrium_voltages(self, variant: Variant) -> np.ndarray:
        """``[v_pe, v_ye]`` holding level flight (theta = 0, psi' = 0).

        Pitch: ``m g R_c`` is the gravity torque at theta = 0; yaw: no net
        torque. Solved with the input map of ``variant``.
        """
        Bt = self.input_matrix(variant) * np.array([[self.J_p], [self.J_y]])
        return np.linalg.solve(Bt, np.array([self.m * self.g * self.R_c, 0.0]))


HELICOPTER_PARAMETERS = HelicopterParameters()


def helicopter_continuous(
    *, variant: Variant = "printed", params: HelicopterParameters = HELICOPTER_PARAMETERS
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The linear model of appendix A: ``x = [theta, psi, theta', psi']``, ``u = [dv_p, dv_y]``.

    Parameters
    ----------
    variant : str, optional
        The reading of the input matrix (module docstring).
    params : HelicopterParameters, optional
        Table 4.

    Returns
    -------
    (A, B, C) : tuple of ndarray, (4, 4), (4, 2), (2, 4)
        The continuous-time matrices of ``x' = A x + B u``, ``y = C x``
        (``y = [theta, psi]``).

    Raises
    ------
    ValueError
        An unknown ``variant``.

    Examples
    --------
    >>> from previewctl.models import helicopter_continuous
    >>> A, B, C = helicopter_continuous()
    >>> A.shape, B.shape, C.tolist()
    ((4, 4), (4, 2), [[1.0, 0.0, 0.0, 0.0], [0.0, 1.0, 0.0, 0.0]])
    """
    P = params
    A = np.array(
        [
            [0.0, 0.0, 1.0, 0.0],
            [0.0, 0.0, 0.0, 1.0],
            [-P.m * P.g * P.h / P.J_p, 0.0, -P.c_p / P.J_p, 0.0],
            [0.0, 0.0, 0.0, -P.c_y / P.J_y],
        ]
    )
    B = np.vstack([np.zeros((2, 2)), P.input_matrix(variant)])
    C = np.hstack([np.eye(2), np.zeros((2, 2))])
    return A, B, C


def helicopter(
    *,
    variant: Variant = "printed",
    dt: float = 0.5,
    params: HelicopterParameters = HELICOPTER_PARAMETERS,
    discretization: HelicopterDiscretization = "zoh",
) -> DiscreteSystem:
    """The 2DOF helicopter of section 4.2 as a discrete-time plant.

    Outputs ``[theta, psi]`` (pitch, yaw), inputs ``[dv_p, dv_y]`` (deviations of
    the pitch and yaw motor voltages from the equilibrium).

    Parameters
    ----------
    variant : str, optional
        The reading of the input matrix (module docstring); the paper's is
        ``"printed"``.
    dt : float, optional
        The sampling time, 0.5 s in the paper.
    params : HelicopterParameters, optional
        Table 4.
    discretization : {"zoh", "euler", "raw"}, optional
        ``"zoh"``: ``A_d = e^{A T}``, ``B_d = int_0^T e^{A s} ds B``
        (:meth:`DiscreteSystem.from_continuous`); ``"euler"``:
        ``A_d = I + T A``, ``B_d = T B``; ``"raw"``: ``A_d = A``, ``B_d = B``,
        the printed continuous matrices read as a discrete model with sample
        time ``dt`` (what ``ss(A, B, C, D, 0.5)`` does in MATLAB).

    Returns
    -------
    DiscreteSystem
        ``n = 4``, ``m = p = 2``, named ``states = [theta, psi, theta_dot,
        psi_dot]`` (rad, rad/s), ``outputs = [theta, psi]``,
        ``inputs = [dv_p, dv_y]`` (V).

    Raises
    ------
    ValueError
        An unknown ``variant`` or ``discretization``, or ``dt`` not positive.

    Examples
    --------
    >>> import previewctl as pc
    >>> heli = pc.models.helicopter()
    >>> heli.n, heli.m, heli.p, heli.dt
    (4, 2, 2, 0.5)
    >>> raw = pc.models.helicopter(variant="equations-no-l", discretization="raw")
    >>> float(raw.A[0, 2]), float(raw.B[3, 1])  # the continuous A and B, entry for entry
    (1.0, 0.2493)
    """
    check_option("discretization", discretization, HelicopterDiscretization)
    A, B, C = helicopter_continuous(variant=variant, params=params)
    if discretization == "zoh":
        return DiscreteSystem.from_continuous(A, B, C, dt=dt, **CHANNELS)
    T = DiscreteSystem(A, B, C, dt=dt).dt  # the one check of dt
    if discretization == "euler":
        return DiscreteSystem(np.eye(4) + T * A, T * B, C, dt=T, **CHANNELS)
    return DiscreteSystem(A, B, C, dt=T, **CHANNELS)


def helicopter_nonlinear(
    *,
    variant: Variant = "printed",
    dt: float = 0.5,
    params: HelicopterParameters = HELICOPTER_PARAMETERS,
    **solver: Any,
) -> Any:
    """The equations of motion of appendix A as a :class:`~previewctl.NonlinearPlant`.

    .. math::

        J_p \\ddot\\theta + J_y \\sin\\theta\\cos\\theta\\,\\dot\\psi^2
            + m g (h \\sin\\theta + R_c \\cos\\theta) + c_p \\dot\\theta = \\tau_p

        (J_p \\cos^2\\theta + J_{shaft}) \\ddot\\psi
            - 2 J_p \\cos\\theta\\sin\\theta\\,\\dot\\theta\\dot\\psi + c_y \\dot\\psi = \\tau_y \\cos\\theta

    with the torques ``[tau_p, tau_y] = diag(J_p, J_y) B_v v`` of the chosen input
    map ``B_v`` (the printed equations' ``tau_y`` for ``variant="equations"``) and
    ``v = v_e + u``: the controller's ``u`` is the deviation from the equilibrium
    voltages, as in the linear model. Linearized at the equilibrium this plant is
    :func:`helicopter_continuous` of the same variant (tested).

    Parameters
    ----------
    variant : str, optional
        The input map (module docstring).
    dt : float, optional
        The sampling time of the controller that drives it, s.
    params : HelicopterParameters, optional
        Table 4.
    **solver
        Options of :class:`~previewctl.NonlinearPlant` (the ODE solver's).

    Returns
    -------
    NonlinearPlant
        State ``[theta, psi, theta', psi']``, input the voltage deviations
        ``[dv_p, dv_y]``, output ``[theta, psi]``; :func:`~previewctl.simulate`
        labels its runs with the design model's names.

    Raises
    ------
    ValueError
        An unknown ``variant``, or bad solver options.

    Examples
    --------
    >>> import numpy as np
    >>> import previewctl as pc
    >>> plant = pc.models.helicopter_nonlinear()
    >>> plant.n, plant.m, plant.p, plant.dt
    (4, 2, 2, 0.5)
    >>> ctrl = pc.design_preview(pc.models.helicopter(), Q=1, R=1, horizon=4)
    >>> res = pc.simulate(plant, ctrl, np.tile([0.1, 0.2], (40, 1)), start="positional")
    >>> res.y.shape, bool(abs(res.y[-1, 1] - 0.2) < 0.01)  # yaw at its set-point after 20 s
    ((40, 2), True)
    """
    P = params
    Bt = P.input_matrix(variant) * np.array([[P.J_p], [P.J_y]])  # torques per volt
    v_e = P.equilibrium_voltages(variant)

    def f(t: float, x: np.ndarray, u: np.ndarray) -> np.ndarray:
        th, _, dth, dps = x
        tau = Bt @ (v_e + u)
        s, c = np.sin(th), np.cos(th)
        ddth = (tau[0] - P.J_y * s * c * dps**2 - P.m * P.g * (P.h * s + P.R_c * c) - P.c_p * dth) / P.J_p
        ddps = (tau[1] * c + 2.0 * P.J_p * c * s * dth * dps - P.c_y * dps) / (P.J_p * c**2 + P.J_shaft)
        return np.array([dth, dps, ddth, ddps])

    output: Callable[[np.ndarray, np.ndarray], np.ndarray] = lambda x, u: x[:2]  # noqa: E731
    return NonlinearPlant(f=f, output=output, n=4, m=2, p=2, dt=dt, **solver)
