r"""The cart-table model of a walking robot (Kajita et al. 2003).

The centre of mass (CoM) is a cart of height :math:`z_c` on a massless table;
per horizontal axis its state is position, velocity and acceleration, the
input is the jerk :math:`u = \dddot c`, and the output is the zero-moment
point (ZMP)

.. math::

    \frac{d}{dt}\begin{bmatrix} c \\ \dot c \\ \ddot c \end{bmatrix}
    = \begin{bmatrix} 0 & 1 & 0 \\ 0 & 0 & 1 \\ 0 & 0 & 0 \end{bmatrix}
      \begin{bmatrix} c \\ \dot c \\ \ddot c \end{bmatrix}
    + \begin{bmatrix} 0 \\ 0 \\ 1 \end{bmatrix} u, \qquad
    p = \begin{bmatrix} 1 & 0 & -z_c / g \end{bmatrix}
        \begin{bmatrix} c \\ \dot c \\ \ddot c \end{bmatrix}.

Sampled with a zero-order hold on the jerk (exact for a triple integrator, as in
Kajita 2003):

.. math::

    A = \begin{bmatrix} 1 & T & T^2/2 \\ 0 & 1 & T \\ 0 & 0 & 1 \end{bmatrix},
    \qquad B = \begin{bmatrix} T^3/6 \\ T^2/2 \\ T \end{bmatrix}.

The x and y axes are decoupled and identical, so one model (and one preview
design) serves both.
"""

from __future__ import annotations

import math
import sys
from typing import Any

import numpy as np

from ..system import DiscreteSystem

__all__ = ["GRAVITY", "cart_table", "check_height", "check_sampling"]

#: the channel names and units of one axis
CHANNELS: dict[str, Any] = {
    "states": ("c", "c_dot", "c_ddot"),
    "inputs": ("jerk",),
    "outputs": ("zmp",),
    "units": {"c": "m", "c_dot": "m/s", "c_ddot": "m/s^2", "jerk": "m/s^3", "zmp": "m"},
}

#: standard gravity in m/s^2 (the default ``g``)
GRAVITY = 9.80665


def _positive(name: str, value: Any, unit: str) -> float:
    try:
        v = float(value)
    except (TypeError, ValueError):
        raise ValueError(f"{name} must be a positive number ({unit}), got {value!r}") from None
    if isinstance(value, bool) or not math.isfinite(v) or v <= 0.0:
        raise ValueError(f"{name} must be a positive finite number ({unit}), got {value!r}")
    if v < sys.float_info.min:  # a subnormal: its reciprocal overflows
        raise ValueError(f"{name} must be at least {sys.float_info.min:.4g} ({unit}; the smallest normal "
                         f"double), got {value!r}")
    return v


def check_height(zc: Any, g: Any = GRAVITY, *, name: str = "zc") -> tuple[float, float]:
    """Validate a CoM height and gravity; return them as floats.

    Raises
    ------
    ValueError
        ``zc <= 0`` or ``g <= 0`` (or not finite numbers), naming the argument.
    """
    return _positive(name, zc, "CoM height in m"), _positive("g", g, "gravity in m/s^2")


def check_sampling(dt: Any) -> float:
    """Validate the sampling time ``dt > 0`` (seconds)."""
    return _positive("dt", dt, "sampling time in s")


def cart_table(*, zc: float, dt: float, g: float = GRAVITY) -> DiscreteSystem:
    r"""The sampled cart-table model of one horizontal axis.

    Parameters
    ----------
    zc : float
        Height of the CoM above the floor, in m (Kajita 2003: 0.814 m).
    dt : float
        Sampling time in s (Kajita 2003: 5 ms).
    g : float
        Gravity in m/s^2.

    Returns
    -------
    DiscreteSystem
        State ``[c, c', c'']``, input the jerk ``c'''``, output the ZMP
        ``p = c - (zc/g) c''``; the matrices of the module docstring.
        Named ``states = [c, c_dot, c_ddot]`` (m, m/s, m/s^2),
        ``inputs = [jerk]`` (m/s^3), ``outputs = [zmp]`` (m).

    Raises
    ------
    ValueError
        ``zc``, ``dt`` or ``g`` not positive.

    Examples
    --------
    >>> from previewctl.walking import cart_table
    >>> sys = cart_table(zc=0.8, dt=0.1, g=10.0)
    >>> sys.A[0].tolist(), sys.B.ravel().round(6).tolist(), sys.C.ravel().tolist()
    ([1.0, 0.1, 0.005], [0.000167, 0.005, 0.1], [1.0, 0.0, -0.08])
    """
    z, gv = check_height(zc, g)
    T = check_sampling(dt)
    # exact ZOH sampling of the triple integrator (Kajita 2003)
    A = np.array([[1.0, T, T * T / 2.0], [0.0, 1.0, T], [0.0, 0.0, 1.0]])
    B = np.array([[T**3 / 6.0], [T * T / 2.0], [T]])
    # ZMP of the cart on the table: p = c - (zc / g) c''   (Kajita 2003)
    C = np.array([[1.0, 0.0, -z / gv]])
    return DiscreteSystem(A, B, C, dt=T, **CHANNELS)
