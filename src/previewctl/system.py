"""Discrete-time plant models, paper eq (1).

.. math::

    x(k+1) = A x(k) + B u(k) + E d(k), \\qquad y(k) = C x(k) + D u(k)

with ``x`` in R^n, ``u`` in R^m, ``y`` in R^p and the previewed exogenous
signal ``d`` in R^l (Takaba 2003; the paper's eq (1)).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np
import scipy.linalg as sla

from ._lti import discretize, lti_data
from ._validation import FloatArray, as_matrix, check_shape, readonly
from .errors import ShapeError
from .options import Discretization, check_option

__all__ = ["DiscreteSystem"]


def _matrices(A: Any, B: Any, C: Any, D: Any, E: Any) -> tuple[FloatArray, ...]:
    """Validate the shapes of (A, B, C, D, E); ``None`` for D or E means zero."""
    a = as_matrix("A", A)
    n = a.shape[0]
    check_shape("A", a, (n, n), "A must be square")
    if n == 0:
        raise ShapeError("A must be at least 1 x 1 (a system needs n >= 1 states), got 0 x 0")
    b = as_matrix("B", B, vector_as="column")
    if b.shape[0] != n:
        raise ShapeError(f"B must have n = {n} rows (A is {n} x {n}), got {b.shape[0]} x {b.shape[1]}")
    m = b.shape[1]
    c = as_matrix("C", C, vector_as="row")
    if c.shape[1] != n:
        raise ShapeError(f"C must have n = {n} columns (A is {n} x {n}), got {c.shape[0]} x {c.shape[1]}")
    p = c.shape[0]
    if D is None:
        d = np.zeros((p, m))
    else:
        d = as_matrix("D", D)
        if d.shape == (1, 1) and (p, m) != (1, 1) and d[0, 0] == 0.0:
            d = np.zeros((p, m))
        check_shape("D", d, (p, m), f"p = {p} outputs by m = {m} inputs")
    if E is None:
        e = np.zeros((n, 0))
    else:
        e = as_matrix("E", E, vector_as="column")
        if e.shape[0] != n:
            raise ShapeError(f"E must have n = {n} rows (A is {n} x {n}), got {e.shape[0]} x {e.shape[1]}")
    if m == 0:
        raise ShapeError("B must have at least one column (one input)")
    if p == 0:
        raise ShapeError("C must have at least one row (one output)")
    return a, b, c, d, e


def _check_dt(dt: Any) -> float:
    if isinstance(dt, (bool, np.bool_, str)):
        raise ShapeError(f"dt must be a positive sampling time in seconds (a number), got {dt!r}")
    try:
        value = float(dt)
    except (TypeError, ValueError) as exc:
        raise ShapeError(f"dt must be a positive sampling time in seconds, got {dt!r}") from exc
    if not np.isfinite(value) or value <= 0.0:
        raise ShapeError(f"dt must be a positive finite sampling time in seconds, got {dt!r}")
    return value


@dataclass(frozen=True, eq=False, init=False)
class DiscreteSystem:
    """A discrete-time linear plant ``x+ = A x + B u + E d``, ``y = C x + D u``.

    Parameters
    ----------
    A : array_like, (n, n)
    B : array_like, (n, m)
        A 1-D array is taken as a column.
    C : array_like, (p, n)
        A 1-D array is taken as a row.
    D : array_like, (p, m), optional
        Feedthrough; ``None`` means zero.
    E : array_like, (n, l), optional
        Input matrix of the previewed disturbance ``d`` of eq (1); ``None``
        means the plant has no disturbance input (``l = 0``).
    dt : float
        Sampling time in seconds.

    The matrices are stored as read-only float arrays; the object is frozen.

    Examples
    --------
    >>> import previewctl as pc
    >>> sys = pc.DiscreteSystem([[1.0, 0.1], [0.0, 1.0]], [0.005, 0.1], [1.0, 0.0], dt=0.1)
    >>> sys.n, sys.m, sys.p, sys.l
    (2, 1, 1, 0)
    """

    A: FloatArray
    B: FloatArray
    C: FloatArray
    D: FloatArray
    E: FloatArray
    dt: float

    def __init__(
        self, A: Any, B: Any, C: Any, D: Any = None, E: Any = None, *, dt: float
    ) -> None:
        a, b, c, d, e = _matrices(A, B, C, D, E)
        object.__setattr__(self, "A", readonly(a))
        object.__setattr__(self, "B", readonly(b))
        object.__setattr__(self, "C", readonly(c))
        object.__setattr__(self, "D", readonly(d))
        object.__setattr__(self, "E", readonly(e))
        object.__setattr__(self, "dt", _check_dt(dt))

    # -- sizes -----------------------------------------------------------
    @property
    def n(self) -> int:
        """Number of states."""
        return int(self.A.shape[0])

    @property
    def m(self) -> int:
        """Number of control inputs."""
        return int(self.B.shape[1])

    @property
    def p(self) -> int:
        """Number of outputs."""
        return int(self.C.shape[0])

    @property
    def l(self) -> int:  # noqa: E743 - the paper's symbol
        """Number of (previewed) disturbance inputs, the columns of ``E``."""
        return int(self.E.shape[1])

    def __repr__(self) -> str:
        return f"DiscreteSystem(n={self.n}, m={self.m}, p={self.p}, l={self.l}, dt={self.dt:g})"

    # -- constructors ----------------------------------------------------
    @classmethod
    def from_continuous(
        cls, A: Any, B: Any, C: Any, D: Any = None, E: Any = None, *, dt: float
    ) -> DiscreteSystem:
        """Discretize ``x' = A x + B u + E d`` with a zero-order hold.

        The inputs ``u`` and ``d`` are held constant over each sample, so

        .. math::

            A_d = e^{A T}, \\qquad [B_d \\; E_d] = \\int_0^T e^{A s}\\, ds\\, [B \\; E],

        computed exactly from the exponential of the block matrix
        ``[[A, B, E], [0, 0, 0]] T`` (Van Loan 1978). ``C`` and ``D`` are
        unchanged.

        Examples
        --------
        >>> import previewctl as pc
        >>> sys = pc.DiscreteSystem.from_continuous([[0.0, 1.0], [0.0, 0.0]], [0.0, 1.0],
        ...                                         [1.0, 0.0], dt=0.5)
        >>> sys.A.tolist(), sys.B.ravel().tolist()
        ([[1.0, 0.5], [0.0, 1.0]], [0.125, 0.5])
        """
        a, b, c, d, e = _matrices(A, B, C, D, E)
        t = _check_dt(dt)
        n, m, l = a.shape[0], b.shape[1], e.shape[1]
        block = np.zeros((n + m + l, n + m + l))
        block[:n, :n] = a
        block[:n, n : n + m] = b
        block[:n, n + m :] = e
        phi = sla.expm(block * t)
        ad, bd, ed = phi[:n, :n], phi[:n, n : n + m], phi[:n, n + m :]
        return cls(ad, bd, c, d, ed if l else None, dt=t)

    @classmethod
    def from_control(
        cls,
        ss: Any,
        *,
        dt: float | None = None,
        disturbance_inputs: list[int] | tuple[int, ...] | None = None,
        method: Discretization = "zoh",
    ) -> DiscreteSystem:
        """Build from a python-control or scipy.signal LTI model.

        The one conversion of a foreign model (the design functions,
        :func:`~previewctl.simulate` and the TOML ``num``/``den`` keys all
        come here).

        Parameters
        ----------
        ss : control.StateSpace, control.TransferFunction, scipy.signal.lti or dlti, or DiscreteSystem
            Discrete (``ss.dt > 0``) or continuous (``ss.dt == 0``; scipy's
            ``lti``). A transfer function is realized in one way, a
            controllable canonical block per input column (it fixes no
            state coordinates; a continuous one is sampled as a transfer
            function first, so ``G`` at ``dt`` and
            ``control.sample_system(G, dt)`` give the same matrices). A
            ``DiscreteSystem`` is returned as it is.
        dt : float, optional
            Sampling time for a continuous ``ss`` (discretized by ``method``)
            or for a discrete one with an unspecified sampling time
            (``dt=True`` in python-control). For a discrete ``ss`` with a
            numeric ``dt`` it must be omitted or equal.
        disturbance_inputs : sequence of int, optional
            Indices of the inputs of ``ss`` that are the previewed
            disturbance ``d`` (they become the columns of ``E``); the others
            are control inputs.
        method : {"zoh", "foh", "tustin", "bilinear", "euler", "backward_diff", "impulse"}
            How a continuous ``ss`` is sampled: ``"zoh"`` (default, exact for
            inputs held by a DAC, :meth:`from_continuous`) or one of
            :func:`scipy.signal.cont2discrete`'s methods (``"tustin"`` is
            ``"bilinear"``); ignored for a discrete ``ss``.

        Returns
        -------
        DiscreteSystem

        Raises
        ------
        ShapeError
            ``ss`` is not an LTI model, a continuous one has no ``dt``, the
            ``dt`` disagrees with a discrete one's, or a disturbance input
            has a feedthrough.

        Examples
        --------
        >>> import control as ct
        >>> import previewctl as pc
        >>> motor = ct.tf([1], [0.5, 1, 0])              # 1 / (s (0.5 s + 1))
        >>> sys = pc.DiscreteSystem.from_control(motor, dt=0.01)   # zero-order hold
        >>> sys.n, sys.m, sys.p, sys.dt
        (2, 1, 1, 0.01)
        """
        if isinstance(ss, DiscreteSystem):
            if disturbance_inputs:
                raise ShapeError("disturbance_inputs is for a python-control or scipy model; a "
                                 "DiscreteSystem already has its E (use with_matrices to change it)")
            if dt is not None and not np.isclose(float(dt), ss.dt):
                raise ShapeError(f"dt={dt} disagrees with the DiscreteSystem's sampling time {ss.dt}")
            return ss
        check_option("method", method, Discretization)
        data = lti_data(ss, dt=dt, method=method)
        a, b, c, d = data.A, data.B, data.C, data.D
        cols = list(range(b.shape[1]))
        dist = sorted(set(disturbance_inputs or ()))
        if any(i not in cols for i in dist):
            raise ShapeError(f"disturbance_inputs {dist} out of range for {b.shape[1]} inputs")
        ctrl_cols = [i for i in cols if i not in dist]
        bu, du = b[:, ctrl_cols], d[:, ctrl_cols]
        if dist and np.any(d[:, dist] != 0.0):
            raise ShapeError("disturbance inputs with a direct feedthrough (D columns) are not supported")
        e = b[:, dist] if dist else None
        if data.dt is None:
            if dt is None:
                raise ShapeError(
                    f"a continuous-time {data.kind.split()[-1]} needs dt= to be discretized "
                    f"({method!r}): DiscreteSystem.from_control(sys, dt=...)"
                )
            if method == "zoh":
                return cls.from_continuous(a, bu, c, du, e, dt=dt)
            t = _check_dt(dt)
            ad, bd, cd, dd = discretize(a, b, c, d, t, method)
            if dist and np.any(dd[:, dist] != 0.0):
                raise ShapeError(f"method={method!r} gives the disturbance inputs a feedthrough; use 'zoh'")
            return cls(ad, bd[:, ctrl_cols], cd, dd[:, ctrl_cols], bd[:, dist] if dist else None, dt=t)
        if data.dt is True:  # discrete, sampling time unspecified
            if dt is None:
                raise ShapeError(f"the {data.kind} has an unspecified sampling time (dt=True); pass dt=")
            return cls(a, bu, c, du, e, dt=dt)
        if dt is not None and not np.isclose(float(dt), float(data.dt)):
            raise ShapeError(f"dt={dt} disagrees with the {data.kind}'s sampling time {data.dt}")
        return cls(a, bu, c, du, e, dt=float(data.dt))

    def to_control(self) -> Any:
        """Return a discrete python-control ``StateSpace``.

        Its inputs are ``u`` followed, when ``E`` is present, by ``d``
        (named ``u[i]`` and ``d[i]``).
        """
        import control

        b = np.hstack([self.B, self.E])
        d = np.hstack([self.D, np.zeros((self.p, self.l))])
        names = [f"u[{i}]" for i in range(self.m)] + [f"d[{i}]" for i in range(self.l)]
        return control.ss(self.A, b, self.C, d, self.dt, inputs=names)

    def with_matrices(self, **changes: Any) -> DiscreteSystem:
        """A copy with some of ``A, B, C, D, E, dt`` replaced."""
        kw: dict[str, Any] = {k: getattr(self, k) for k in ("A", "B", "C", "D", "E")}
        if self.l == 0:
            kw["E"] = None
        dt = changes.pop("dt", self.dt)
        unknown = set(changes) - set(kw)
        if unknown:
            raise TypeError(f"unknown matrices {sorted(unknown)}; expected A, B, C, D, E or dt")
        kw.update(changes)
        return DiscreteSystem(kw["A"], kw["B"], kw["C"], kw["D"], kw["E"], dt=dt)
