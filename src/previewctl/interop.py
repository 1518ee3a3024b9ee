"""python-control and scipy.signal in, python-control out.

In: :func:`as_system` is what every design function and :func:`as_plant` what
:func:`~previewctl.simulate` calls on the model it is given; both end in
:meth:`~previewctl.DiscreteSystem.from_control`, the one conversion (a
continuous model is sampled there, by a zero-order hold unless another
``method`` is asked for). :func:`transfer_system` builds the ``num``/``den``
and ``zeros``/``poles``/``gain`` models of the TOML configurations.

Out: :func:`controller_system` and :func:`closed_loop_systems` are the
matrices behind :meth:`PreviewController.to_control
<previewctl.design.controller.PreviewController.to_control>` and
:meth:`~previewctl.design.controller.PreviewController.closed_loop`.

The preview as an FIR filter
----------------------------
A preview controller reads ``r(k), ..., r(k+h)``: it is not causal in ``r``.
As an LTI system its reference input is the *previewed* reference
``r_ahead(k) = r(k+h)``, the sample ``h`` steps ahead, and the controller keeps
the window in a delay line of ``h p`` states, so the preview part is the FIR
filter ``sum_i Kd[i] z^-(h-i)`` on ``r_ahead``. A step of ``r_ahead`` at
``k = 0`` is a step of ``r`` at ``k = h``: the responses of
:func:`closed_loop_systems` are those of :func:`~previewctl.simulate` with the
reference delayed by ``h`` samples (tested).

The law is the positional one of eq (2), with previewctl's sign:
``u = Kx x + Ki s + sum_i Kd[i] r(k+i)``, ``s(k) = sum_{j<=k} (y(j) - r(j))``,
so ``Kx = -K`` of ``control.dlqr`` (``u = -K x``) and the integrator sums the
error without a factor ``dt`` (MATLAB's ``lqi`` integrates ``Ts (r - y)``).
A plant with a feedthrough ``D`` is measured as :func:`~previewctl.simulate`
measures it, ``y_m(k) = C x(k) + D u(k-1)``, which adds ``m`` states.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np

from ._docs import accepts_models
from ._lti import is_lti
from .nonlinear import NonlinearPlant
from .options import Discretization
from .system import DiscreteSystem

__all__ = [
    "ClosedLoop",
    "as_plant",
    "as_system",
    "closed_loop_systems",
    "controller_system",
    "transfer_system",
]


@accepts_models
def as_system(system: Any, *, what: str = "system") -> DiscreteSystem:
    """The design model: a :class:`~previewctl.DiscreteSystem`, or a discrete LTI model converted.

    A continuous model needs a sampling time, which a design does not have:
    the error says to sample it first with
    ``DiscreteSystem.from_control(sys, dt=...)``.

    Parameters
    ----------
    system : DiscreteSystem or discrete-time LTI model
        The model:
        {accepted models}
    what : str
        Its name in the error messages.

    Returns
    -------
    DiscreteSystem
        ``system`` itself, or :meth:`~previewctl.DiscreteSystem.from_control` of it.

    Raises
    ------
    TypeError
        ``system`` is not a model.
    ShapeError
        A continuous model (or one with an unspecified sampling time).

    Examples
    --------
    >>> import control as ct
    >>> from previewctl.interop import as_system
    >>> as_system(ct.tf([0.1], [1.0, -0.9], 0.1))
    DiscreteSystem(n=1, m=1, p=1, l=0, dt=0.1)
    """
    if isinstance(system, DiscreteSystem):
        return system
    if is_lti(system):
        return DiscreteSystem.from_control(system)
    raise TypeError(
        f"{what} must be a previewctl.DiscreteSystem, a python-control StateSpace or TransferFunction "
        f"or a scipy.signal lti/dlti object, got {type(system).__name__}"
    )


def _sampling_time(controller: Any) -> float | None:
    for obj in (controller, getattr(controller, "system", None)):
        dt = getattr(obj, "dt", None)
        if isinstance(dt, (int, float)) and not isinstance(dt, bool) and dt > 0:
            return float(dt)
    return None


def as_plant(plant: Any, controller: Any = None) -> Any:
    """The simulated plant: an LTI model becomes a ``DiscreteSystem``; anything else is returned as is.

    A continuous python-control or scipy.signal model is sampled with a
    zero-order hold at the controller's sampling time (the controller's
    ``dt`` or its design model's): the input of a sampled-data loop is held
    between samples, so the ZOH model is exact for it.

    Parameters
    ----------
    plant : DiscreteSystem, NonlinearPlant or an LTI model
        What :func:`~previewctl.simulate` was given.
    controller : design or runtime, optional
        Gives the sampling time of a continuous ``plant``.

    Returns
    -------
    DiscreteSystem or the object given
        Objects that are not LTI models pass through (``simulate`` checks them).

    Raises
    ------
    ShapeError
        A continuous model and no sampling time in ``controller``.

    Examples
    --------
    >>> import control as ct
    >>> import previewctl as pc
    >>> from previewctl.interop import as_plant
    >>> ctrl = pc.design_preview(pc.DiscreteSystem.from_control(ct.tf([1.0], [1.0, 1.0]), dt=0.1),
    ...                          Q=1, R=1, horizon=2)
    >>> as_plant(ct.tf([1.0], [1.0, 1.0]), ctrl).dt
    0.1
    """
    if isinstance(plant, (DiscreteSystem, NonlinearPlant)) or not is_lti(plant):
        return plant
    try:
        return DiscreteSystem.from_control(plant)
    except ValueError:
        dt = _sampling_time(controller)
        if dt is None:
            raise
        return DiscreteSystem.from_control(plant, dt=dt)


def transfer_system(
    *,
    dt: float,
    num: Any = None,
    den: Any = None,
    zeros: Any = None,
    poles: Any = None,
    gain: Any = None,
    continuous: bool = False,
    method: Discretization = "zoh",
) -> DiscreteSystem:
    """A SISO plant from ``num``/``den`` (descending powers) or ``zeros``/``poles``/``gain``.

    ``continuous=True``: the polynomials are in ``s``, sampled at ``dt`` by
    ``method``; otherwise they are in ``z`` with sampling time ``dt``.

    Parameters
    ----------
    dt : float
        Sampling time in seconds.
    num, den : sequence of float
        Coefficients in descending powers.
    zeros, poles : sequence of float, gain : float
        Instead of ``num`` and ``den``.
    continuous : bool
        The polynomials are in ``s``.
    method : {"zoh", "foh", "tustin", "bilinear", "euler", "backward_diff", "impulse"}
        How a continuous one is sampled.

    Returns
    -------
    DiscreteSystem
        The realization of :meth:`~previewctl.DiscreteSystem.from_control`.

    Raises
    ------
    ShapeError
        An improper transfer function.

    Examples
    --------
    >>> from previewctl.interop import transfer_system
    >>> sys = transfer_system(num=[1.0], den=[0.5, 1.0, 0.0], dt=0.01, continuous=True)
    >>> sys.n, sys.dt
    (2, 0.01)
    """
    import scipy.signal as signal

    args = (num, den) if zeros is None and poles is None and gain is None else (zeros, poles, gain)
    model = signal.lti(*args) if continuous else signal.dlti(*args, dt=dt)
    return DiscreteSystem.from_control(model, dt=dt, method=method)


# -- out: the controller and the closed loop -------------------------------------------------
def _law(
    Kx: np.ndarray, Ki: np.ndarray | None, Kd: np.ndarray, Kdist: np.ndarray | None
) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, dict[str, slice], int]:
    """The controller's ``(Ac, Bc, Cc, Dc)`` on inputs ``[x; y; r_ahead; d_ahead]`` and its layout.

    States ``[s (p, integral form only); r(k..k+h-1) (h p); d(k..k+h-1) (h l)]``.
    """
    n = Kx.shape[1]
    h1, _, p = Kd.shape
    h = h1 - 1
    l = 0 if Kdist is None else Kdist.shape[2]
    ns = 0 if Ki is None else p
    nz = ns + h * p + h * l
    cols: dict[str, slice] = {}
    at = 0
    for name, size in (("s", ns), ("wr", h * p), ("wd", h * l), ("x", n), ("y", p), ("ra", p), ("da", l)):
        cols[name] = slice(at, at + size)
        at += size
    width = at

    def sel(name: str, size: int, offset: int = 0) -> np.ndarray:
        out = np.zeros((size, width))
        start = cols[name].start + offset
        out[:, start : start + size] = np.eye(size)
        return out

    def ahead(i: int, line: str, inp: str, size: int) -> np.ndarray:  # r(k+i) or d(k+i)
        return sel(inp, size) if i == h else sel(line, size, i * size)

    u = Kx @ sel("x", n)
    for i in range(h1):
        u = u + Kd[i] @ ahead(i, "wr", "ra", p)
        if Kdist is not None:
            u = u + Kdist[i] @ ahead(i, "wd", "da", l)
    rows = []
    if Ki is not None:
        s_next = sel("s", p) + sel("y", p) - ahead(0, "wr", "ra", p)  # s(k) = s(k-1) + y(k) - r(k)
        u = u + Ki @ s_next
        rows.append(s_next)
    for line, inp, size in (("wr", "ra", p), ("wd", "da", l)):
        for i in range(h if size else 0):  # the delay line shifts; r_ahead enters at its end
            rows.append(ahead(i + 1, line, inp, size))
    nxt = np.vstack(rows) if rows else np.zeros((0, width))
    return nxt[:, :nz], nxt[:, nz:], u[:, :nz], u[:, nz:], cols, nz


def controller_system(
    Kx: Any, Ki: Any, Kd: Any, Kdist: Any, dt: float
) -> Any:
    """The preview law as a discrete python-control ``StateSpace`` from ``[x; y; r_ahead; d_ahead]`` to ``u``.

    ``r_ahead(k) = r(k+h)`` (and ``d_ahead(k) = d(k+h)`` when the design
    previews ``d``); see the module docstring for the delay line and the sign.

    Parameters
    ----------
    Kx, Ki, Kd, Kdist : array_like
        The gains of :class:`~previewctl.PreviewController` (``Ki``, ``Kdist`` may be ``None``).
    dt : float
        Sampling time.

    Returns
    -------
    control.StateSpace
        States: the error sum ``s`` (integral form), then the delay lines.

    Raises
    ------
    ValueError
        Gains of inconsistent shapes.

    Examples
    --------
    >>> import numpy as np
    >>> from previewctl.interop import controller_system
    >>> K = controller_system(np.array([[-1.0]]), None, np.array([[[0.5]], [[0.25]]]), None, 0.1)
    >>> K.nstates, K.input_labels
    (1, ['x[0]', 'y[0]', 'r_ahead[0]'])
    """
    import control

    Kx, Kd = np.asarray(Kx, dtype=float), np.asarray(Kd, dtype=float)
    m, n = Kx.shape
    p, h = Kd.shape[2], Kd.shape[0] - 1
    l = 0 if Kdist is None else np.asarray(Kdist).shape[2]
    Ac, Bc, Cc, Dc, _, _ = _law(Kx, None if Ki is None else np.asarray(Ki, dtype=float), Kd,
                                 None if Kdist is None else np.asarray(Kdist, dtype=float))
    inputs = ([f"x[{i}]" for i in range(n)] + [f"y[{i}]" for i in range(p)]
              + [f"r_ahead[{i}]" for i in range(p)] + [f"d_ahead[{i}]" for i in range(l)])
    states = ([f"s[{i}]" for i in range(p if Ki is not None else 0)]
              + [f"r[k+{j}][{i}]" for j in range(h) for i in range(p)]
              + [f"d[k+{j}][{i}]" for j in range(h if l else 0) for i in range(l)])
    return control.ss(Ac, Bc, Cc, Dc, dt, inputs=inputs, outputs=[f"u[{i}]" for i in range(m)],
                      states=states, name="preview_controller")


@dataclass(frozen=True, eq=False)
class ClosedLoop:
    """A preview controller and a plant in closed loop, as python-control systems.

    Attributes
    ----------
    system : control.StateSpace
        From ``r_ahead`` (``r(k+h)``, ``p`` inputs; then ``d_ahead`` or ``d``
        when the plant has a disturbance input) to ``[y; u; e]`` (``e = y - r``):
        ``control.step_response(cl.system)`` is :func:`~previewctl.simulate`
        with the reference delayed by ``horizon`` samples. Its signals carry
        the plant's channel names: outputs ``theta_L, u, e_theta_L`` and input
        ``r_ahead_theta_L`` for the servo; ``y[0], u[0], e[0]`` and
        ``r_ahead[0]`` for an unnamed plant.
    loop : control.StateSpace
        The loop broken at the plant input, ``L = -K P`` (``m`` inputs
        ``u_in_<name>``, ``m`` outputs ``-<name>``) in python-control's
        negative-feedback convention, so
        ``control.margin(cl.loop)`` gives the margins at the plant input (SISO)
        and ``I + L`` is the return difference.
    horizon : int
        ``h``: the reference input leads ``r`` by ``h`` samples.
    """

    system: Any
    loop: Any
    horizon: int


def closed_loop_systems(
    Kx: Any, Ki: Any, Kd: Any, Kdist: Any, plant: DiscreteSystem
) -> ClosedLoop:
    """The closed loop of the law ``(Kx, Ki, Kd, Kdist)`` with ``plant`` (see :class:`ClosedLoop`).

    Parameters
    ----------
    Kx, Ki, Kd, Kdist : array_like
        The gains (``Ki``, ``Kdist`` may be ``None``).
    plant : DiscreteSystem
        The plant the loop is closed around (the design model or another).

    Returns
    -------
    ClosedLoop

    Raises
    ------
    ValueError
        The gains do not fit the plant's sizes.

    Examples
    --------
    >>> import previewctl as pc
    >>> from previewctl.interop import closed_loop_systems
    >>> servo = pc.models.servomechanism()
    >>> ctrl = pc.design_preview(servo, Q=20, R=1, horizon=7, gamma=27.36)
    >>> cl = closed_loop_systems(ctrl.Kx, ctrl.Ki, ctrl.Kd, ctrl.Kdist, servo)
    >>> cl.system.ninputs, cl.system.noutputs
    (1, 3)
    """
    import control

    Kx, Kd = np.asarray(Kx, dtype=float), np.asarray(Kd, dtype=float)
    Ki_ = None if Ki is None else np.asarray(Ki, dtype=float)
    Kdist_ = None if Kdist is None else np.asarray(Kdist, dtype=float)
    Ac, Bc, Cc, Dc, cols, nz = _law(Kx, Ki_, Kd, Kdist_)
    A, B, C, D, E = plant.A, plant.B, plant.C, plant.D, plant.E
    n, m, p, h = plant.n, plant.m, plant.p, Kd.shape[0] - 1
    lc = 0 if Kdist_ is None else Kdist_.shape[2]
    l = plant.l
    if Kx.shape != (m, n) or Kd.shape[2] != p or lc not in (0, l):
        raise ValueError(f"the controller (m, n, p) = {(Kx.shape[0], Kx.shape[1], Kd.shape[2])} does not "
                         f"fit the plant's {(m, n, p)}")
    nq = m if np.any(D != 0.0) else 0
    # the closed-loop state X = [x; z; q] (q = u(k-1) when D != 0), inputs w = [r_ahead; d_ahead or d]
    nX, nw = n + nz + nq, p + l
    width = nX + nw

    def block(start: int, size: int) -> np.ndarray:
        out = np.zeros((size, width))
        out[:, start : start + size] = np.eye(size)
        return out

    X, Z, Q = block(0, n), block(n, nz), block(n + nz, nq)
    R, Dw = block(nX, p), block(nX + p, l)
    y_meas = C @ X + D @ Q if nq else C @ X

    def dx(name: str) -> np.ndarray:  # the controller's feedthrough from input ``name``
        return Dc[:, cols[name].start - nz : cols[name].stop - nz]

    def bx(name: str) -> np.ndarray:  # the controller's state input from ``name``
        return Bc[:, cols[name].start - nz : cols[name].stop - nz]

    da = Dw if lc else np.zeros((0, width))
    u = Cc @ Z + dx("x") @ X + dx("y") @ y_meas + dx("ra") @ R + (dx("da") @ da if lc else 0.0)
    z_next = Ac @ Z + bx("x") @ X + bx("y") @ y_meas + bx("ra") @ R + (bx("da") @ da if lc else 0.0)
    # the plant sees d(k): the oldest sample of the controller's line (previewed d, h > 0), else the input
    d_now = Z[cols["wd"].start : cols["wd"].start + l] if lc and h > 0 else Dw
    x_next = A @ X + B @ u + (E @ d_now if l else 0.0)
    nxt = np.vstack([x_next, z_next, u if nq else np.zeros((0, width))])
    r_now = R if h == 0 else Z[cols["wr"].start : cols["wr"].start + p]
    y = C @ X + D @ u
    out = np.vstack([y, u, y - r_now])
    ys, us, ds = plant.output_names, plant.input_names, plant.disturbance_names
    names_in = (_signals("r_ahead", p, ys) + _signals("d_ahead" if lc else "d", l, ds))
    names_out = _signals("y", p, ys, bare=True) + _signals("u", m, us, bare=True) + _signals("e", p, ys)
    if len(set(names_out)) < len(names_out):  # an output and an input of the same name: the generic ones
        names_out = _signals("y", p, None) + _signals("u", m, None) + _signals("e", p, None)
    system = control.ss(nxt[:, :nX], nxt[:, nX:], out[:, :nX], out[:, nX:], plant.dt,
                        inputs=names_in, outputs=names_out, name="preview_closed_loop")
    # broken at the plant input: u_in drives the plant, the controller's u_c is the output (w = 0);
    # the delay lines stay at zero and drop out
    keep = np.r_[np.arange(n), np.arange(n, n + (p if Ki_ is not None else 0)), np.arange(n + nz, nX)]
    Xb = np.zeros((nX, len(keep) + m))
    Xb[keep, np.arange(len(keep))] = 1.0
    Ub = np.zeros((m, len(keep) + m))
    Ub[:, len(keep):] = np.eye(m)

    def on_broken(M: np.ndarray) -> np.ndarray:
        return M[:, :nX] @ Xb

    uc = on_broken(u)
    xb_next = on_broken(A @ X) + B @ Ub
    zb_next = on_broken(z_next)
    rows = [xb_next]
    if Ki_ is not None:
        rows.append(zb_next[: p])
    if nq:
        rows.append(Ub)
    nb = np.vstack(rows)
    k = len(keep)
    loop = control.ss(nb[:, :k], nb[:, k:], -uc[:, :k], -uc[:, k:], plant.dt,
                      inputs=_signals("u_in", m, us),
                      outputs=[f"-{u}" for u in _signals("u", m, us, bare=True)],
                      name="loop_at_plant_input")
    return ClosedLoop(system=system, loop=loop, horizon=h)


def _signals(prefix: str, size: int, names: tuple[str, ...] | None, *, bare: bool = False) -> list[str]:
    """python-control's ``prefix[i]`` for unnamed channels; ``prefix_name`` (or ``name``) for named ones."""
    if names is None:
        return [f"{prefix}[{i}]" for i in range(size)]
    return list(names) if bare else [f"{prefix}_{n}" for n in names]
