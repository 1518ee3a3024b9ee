"""Ready-made plant models of the paper and the literature."""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np

from ..system import DiscreteSystem

__all__ = ["SERVO_PAPER", "PaperDesign", "servomechanism"]

#: the servo's channel names and units (the input is normalized by ``b = -1``, ``J_M = 1``: no unit)
CHANNELS: dict[str, Any] = {
    "states": ("theta_M", "theta_L", "w_M", "w_L"),
    "inputs": ("u",),
    "outputs": ("theta_L",),
    "units": {"theta_M": "rad", "theta_L": "rad", "w_M": "rad/s", "w_L": "rad/s"},
}


@dataclass(frozen=True)
class PaperDesign:
    """Design parameters printed in the paper for a benchmark.

    Attributes
    ----------
    Q, R : float
        The weights of the tracking error and of the control.
    gamma : float
        The H-infinity level of eq (7).
    horizon : int
        The preview length ``h``.
    """

    Q: float
    R: float
    gamma: float
    horizon: int


#: Section 4.1: "Q = 20, R = 1, gamma = 27.36", preview length h = 7.
SERVO_PAPER = PaperDesign(Q=20.0, R=1.0, gamma=27.36, horizon=7)


def servomechanism(
    *,
    dt: float = 0.2,
    stiffness: float = 1.25,
    inertia_motor: float = 1.0,
    inertia_load: float = 1.0,
    input_gain: float = -1.0,
) -> DiscreteSystem:
    """The 4th-order servomechanism of section 4.1 (Takaba 2003).

    Two inertias coupled by an undamped spring, driven on the motor side:

    .. math::

        J_M \\ddot\\theta_M = -k(\\theta_M - \\theta_L) + b u, \\qquad
        J_L \\ddot\\theta_L = k(\\theta_M - \\theta_L),

    with state ``[theta_M, theta_L, w_M, w_L]``, output ``y = theta_L``, and
    by default ``k = 1.25``, ``J_M = J_L = 1``, ``b = -1``, discretized with
    a zero-order hold at ``dt = 0.2`` s. These values reproduce the printed
    A and B of section 4.1 to their four decimals (checked in
    ``tests/test_models.py``); the keywords give mismatched plants.

    Parameters
    ----------
    dt : float
        Sampling time in s.
    stiffness : float
        The spring constant ``k``.
    inertia_motor, inertia_load : float
        ``J_M`` and ``J_L``.
    input_gain : float
        ``b``.

    Returns
    -------
    DiscreteSystem
        ``n = 4``, ``m = p = 1``; named ``states = [theta_M, theta_L, w_M,
        w_L]`` (rad, rad/s), ``outputs = [theta_L]``, ``inputs = [u]`` (no
        unit: the model is normalized).

    Raises
    ------
    ShapeError
        ``dt`` not a positive number.

    Examples
    --------
    >>> import previewctl as pc
    >>> servo = pc.models.servomechanism()
    >>> servo.A.round(4)[0].tolist(), servo.B.round(4).ravel().tolist()
    ([0.9752, 0.0248, 0.1983, 0.0017], [-0.0199, -0.0001, -0.1983, -0.0017])
    """
    k, jm, jl = stiffness, inertia_motor, inertia_load
    A = np.array(
        [
            [0.0, 0.0, 1.0, 0.0],
            [0.0, 0.0, 0.0, 1.0],
            [-k / jm, k / jm, 0.0, 0.0],
            [k / jl, -k / jl, 0.0, 0.0],
        ]
    )
    B = np.array([[0.0], [0.0], [input_gain / jm], [0.0]])
    C = np.array([[0.0, 1.0, 0.0, 0.0]])
    return DiscreteSystem.from_continuous(A, B, C, dt=dt, **CHANNELS)
