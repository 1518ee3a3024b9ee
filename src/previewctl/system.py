"""Discrete-time plant models, paper eq (1).

.. math::

    x(k+1) = A x(k) + B u(k) + E d(k), \\qquad y(k) = C x(k) + D u(k)

with ``x`` in R^n, ``u`` in R^m, ``y`` in R^p and the previewed exogenous
signal ``d`` in R^l (Takaba 2003; the paper's eq (1)).
"""

from __future__ import annotations

import re
import sys
from collections.abc import Callable, Hashable, Mapping, Sequence
from dataclasses import dataclass
from types import MappingProxyType
from typing import Any, TypeVar

import numpy as np
import scipy.linalg as sla

from ._lti import discretize, lti_data
from ._validation import FloatArray, as_matrix, check_shape, readonly
from .errors import ShapeError
from .options import Discretization, check_option

__all__ = ["DiscreteSystem", "axis_label"]

#: the channel groups: keyword (python-control's ``states``, ``inputs``, ``outputs``, and the
#: previewed disturbances), the size attribute and python-control's generic name prefix
GROUPS: tuple[tuple[str, str, str], ...] = (
    ("states", "n", "x"), ("inputs", "m", "u"), ("outputs", "p", "y"), ("disturbances", "l", "d"),
)

#: values kept per system by :meth:`DiscreteSystem._derived` (the oldest go first)
DERIVED_MAX = 16
_DERIVED = "_derived_values"
_T = TypeVar("_T")

#: a name accepted for a group: a sequence of strings, or one string for a one-channel group
Names = Sequence[str] | str | None


def _check_names(key: str, value: Any, size: int) -> tuple[str, ...] | None:
    """``value`` as a tuple of ``size`` distinct non-empty strings (``None`` stays ``None``)."""
    if value is None:
        return None
    if type(value) in (tuple, list) and len(value) == size and len(set(value)) == size and all(
        type(v) is str and v.strip() for v in value
    ):
        return tuple(value)  # the usual case, checked at once (the checks below say what is wrong)
    names = [value] if isinstance(value, str) else value
    if not isinstance(names, Sequence | np.ndarray) or isinstance(names, bytes):
        raise TypeError(f"{key} must be a list of {size} strings (one name per channel), "
                        f"got {type(value).__name__} {value!r}")
    names = list(names)
    bad = [v for v in names if not isinstance(v, str)]
    if bad:
        raise TypeError(f"{key} must be strings, got {type(bad[0]).__name__} {bad[0]!r} in {names!r}")
    if len(names) != size:
        raise ShapeError(f"{key} must have {size} names (one per channel), got {len(names)}: {names!r}")
    blank = [i for i, v in enumerate(names) if not v.strip()]
    if blank:
        raise ValueError(f"{key}[{blank[0]}] is an empty name; every channel needs a non-empty name")
    seen: dict[str, int] = {}
    for i, v in enumerate(names):
        if v in seen:
            raise ValueError(f"{key} must be distinct: {v!r} is both {key}[{seen[v]}] and {key}[{i}]")
        seen[v] = i
    return tuple(str(v) for v in names)  # numpy's str_ as plain str


def _generic(names: Sequence[str], prefixes: str) -> bool:
    """All of ``names`` are python-control's generic ones (``u[0]``, ``y[1]``, ...): no real names."""
    pattern = re.compile(rf"[{prefixes}]\[\d+\]")
    return all(pattern.fullmatch(v) for v in names)


def _labels(names: Mapping[str, Any], sizes: Mapping[str, int]) -> list[str]:
    """Every channel label of the groups ``names`` (``None``: the generic ones) of ``sizes``."""
    out: list[str] = []
    for key, _, prefix in GROUPS:
        given = names.get(key)
        out += list([given] if isinstance(given, str) else given) if given is not None else [
            f"{prefix}[{i}]" for i in range(sizes[key])]
    return out


def axis_label(name: str, unit: str | None) -> str:
    """``"name [unit]"``, or ``name`` alone without a unit: the axis labels of the figures.

    Parameters
    ----------
    name : str
        The channel's name.
    unit : str or None
        Its unit (``""`` or ``None``: none).

    Returns
    -------
    str

    Examples
    --------
    >>> from previewctl.system import axis_label
    >>> axis_label("theta_L", "rad"), axis_label("u", "")
    ('theta_L [rad]', 'u')
    """
    return f"{name} [{unit}]" if unit else name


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
    if value < sys.float_info.min:  # a subnormal: 1 / dt overflows
        raise ShapeError(f"dt must be at least {sys.float_info.min:.4g} s (the smallest normal double), "
                         f"got {dt!r}")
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
    states, inputs, outputs : sequence of str, optional
        Channel names, as python-control's ``ct.ss(..., states=[...],
        inputs=[...], outputs=[...])`` takes them: one distinct non-empty
        string per state, control input and output (a single string for a
        one-channel group). ``None`` (default): unnamed, read as
        python-control's generic ``x[i]``, ``u[i]``, ``y[i]``.
    disturbances : sequence of str, optional
        Names of the previewed disturbances ``d`` (the columns of ``E``;
        generic ``d[i]``).
    units : mapping of str to str, optional
        The unit of a channel, by its name: ``{"theta_L": "rad", "u": "V"}``.
        A name has one unit in every group it appears in (a state ``theta``
        that is also the output ``theta``); channels left out have none.
        The keys must be channel labels (given names, or the generic ones of
        an unnamed group). python-control models carry no units.

    Attributes
    ----------
    A, B, C, D, E : ndarray
        The matrices, read-only float arrays.
    dt : float
    state_names, input_names, output_names, disturbance_names : tuple of str or None
        The names given (``None``: the group is unnamed).
    units : mapping of str to str
        Read-only; empty without units.

    Notes
    -----
    The object is frozen. Equality and hashing are by identity (two
    systems with equal matrices are distinct objects), so names and units
    never change how a system compares; they are descriptive, carried to
    python-control (:meth:`to_control`), to the results of
    :func:`~previewctl.simulate` (CSV headers and figure labels) and through
    :meth:`with_matrices`. The ``repr`` shows the names when there are any.

    Examples
    --------
    >>> import previewctl as pc
    >>> sys = pc.DiscreteSystem([[1.0, 0.1], [0.0, 1.0]], [0.005, 0.1], [1.0, 0.0], dt=0.1)
    >>> sys.n, sys.m, sys.p, sys.l
    (2, 1, 1, 0)
    >>> cart = pc.DiscreteSystem([[1.0, 0.1], [0.0, 1.0]], [0.005, 0.1], [1.0, 0.0], dt=0.1,
    ...                          states=["pos", "vel"], inputs=["force"], outputs=["pos"],
    ...                          units={"pos": "m", "vel": "m/s", "force": "N"})
    >>> cart.output_labels, cart.units["pos"]
    (['pos'], 'm')
    """

    A: FloatArray
    B: FloatArray
    C: FloatArray
    D: FloatArray
    E: FloatArray
    dt: float
    state_names: tuple[str, ...] | None
    input_names: tuple[str, ...] | None
    output_names: tuple[str, ...] | None
    disturbance_names: tuple[str, ...] | None
    units: Mapping[str, str]

    def __init__(
        self, A: Any, B: Any, C: Any, D: Any = None, E: Any = None, *, dt: float,
        states: Names = None, inputs: Names = None, outputs: Names = None, disturbances: Names = None,
        units: Mapping[str, str] | None = None,
    ) -> None:
        a, b, c, d, e = _matrices(A, B, C, D, E)
        self._set_matrices(a, b, c, d, e, _check_dt(dt))
        self._set_names(states=states, inputs=inputs, outputs=outputs, disturbances=disturbances, units=units)

    def _set_matrices(
        self, A: FloatArray, B: FloatArray, C: FloatArray, D: FloatArray, E: FloatArray, dt: float
    ) -> None:
        """Set ``A, B, C, D, E`` (checked by :func:`_matrices`) as read-only copies, and ``dt``."""
        for key, value in (("A", A), ("B", B), ("C", C), ("D", D), ("E", E)):
            object.__setattr__(self, key, readonly(value))
        object.__setattr__(self, "dt", float(dt))

    def _set_names(self, **names: Any) -> None:
        """Check and set the names and units (only on an object that has not escaped yet)."""
        for key, size, _ in GROUPS:
            object.__setattr__(self, f"{key[:-1]}_names", _check_names(key, names[key], getattr(self, size)))
        object.__setattr__(self, "units", MappingProxyType(self._check_units(names["units"])))

    def _renamed(self, names: dict[str, Any]) -> DiscreteSystem:
        """A copy sharing the (read-only) matrices, with ``names`` (the constructor's keywords)."""
        new = object.__new__(DiscreteSystem)
        for key in ("A", "B", "C", "D", "E", "dt"):
            object.__setattr__(new, key, getattr(self, key))
        new._set_names(**names)
        return new

    def __getstate__(self) -> dict[str, Any]:  # pickling (Dask campaigns): the units as a plain dict
        state = {**self.__dict__, "units": dict(self.units)}
        state.pop(_DERIVED, None)  # a cache, rebuilt on demand
        return state

    def _derived(self, key: Hashable, make: Callable[[], _T]) -> _T:
        """``make()``, computed once per ``key`` for this system and kept on it.

        For values that depend only on the (read-only, copied) matrices, such as the
        eigenvalues and balancings of :func:`~previewctl.check_assumptions`. The store is
        private: not a field (equality and hashing stay by identity, ``repr`` unchanged),
        not pickled, not carried by :meth:`with_matrices` or the renaming copies; it keeps
        the last :data:`DERIVED_MAX` keys.
        """
        store: dict[Hashable, Any] = self.__dict__.setdefault(_DERIVED, {})
        try:
            return store[key]
        except KeyError:
            pass
        value = make()
        if len(store) >= DERIVED_MAX:
            store.pop(next(iter(store)), None)
        store[key] = value
        return value

    def __setstate__(self, state: dict[str, Any]) -> None:
        for key, value in state.items():
            if key in ("A", "B", "C", "D", "E"):
                value = readonly(value)
            object.__setattr__(self, key, MappingProxyType(dict(value)) if key == "units" else value)

    def _check_units(self, units: Any) -> dict[str, str]:
        if units is None:
            return {}
        if not isinstance(units, Mapping):
            raise TypeError(f"units must be a mapping of channel name to unit, e.g. {{'y': 'm'}}, "
                            f"got {type(units).__name__} {units!r}")
        labels = [*self.state_labels, *self.input_labels, *self.output_labels, *self.disturbance_labels]
        out: dict[str, str] = {}
        for name, unit in units.items():
            if name not in labels:
                raise ValueError(f"units: {name!r} is not a channel of the system; the channels are "
                                 + ", ".join(dict.fromkeys(labels)))
            if not isinstance(unit, str):
                raise TypeError(f"units[{name!r}] must be a string (e.g. 'rad'), got "
                                f"{type(unit).__name__} {unit!r}")
            out[name] = unit
        return out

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

    # -- names -----------------------------------------------------------
    @property
    def state_labels(self) -> list[str]:
        """The state names, or python-control's generic ``x[i]`` (its ``state_labels``)."""
        return list(self.state_names) if self.state_names else [f"x[{i}]" for i in range(self.n)]

    @property
    def input_labels(self) -> list[str]:
        """The control input names, or ``u[i]`` (python-control's ``input_labels``)."""
        return list(self.input_names) if self.input_names else [f"u[{i}]" for i in range(self.m)]

    @property
    def output_labels(self) -> list[str]:
        """The output names, or ``y[i]`` (python-control's ``output_labels``)."""
        return list(self.output_names) if self.output_names else [f"y[{i}]" for i in range(self.p)]

    @property
    def disturbance_labels(self) -> list[str]:
        """The names of the previewed disturbances, or ``d[i]``."""
        return list(self.disturbance_names) if self.disturbance_names else [f"d[{i}]" for i in range(self.l)]

    def names(self) -> dict[str, Any]:
        """The names and units as keywords of the constructor (``states=``, ..., ``units=``).

        Returns
        -------
        dict
            ``{"states": ..., "inputs": ..., "outputs": ..., "disturbances": ..., "units": ...}``;
            ``None`` for an unnamed group.
        """
        return {"states": self.state_names, "inputs": self.input_names, "outputs": self.output_names,
                "disturbances": self.disturbance_names, "units": dict(self.units) or None}

    def with_names(
        self, *, states: Names = None, inputs: Names = None, outputs: Names = None,
        disturbances: Names = None, units: Mapping[str, str] | None = None,
    ) -> DiscreteSystem:
        """A copy with the given names (and units) set; the groups not given keep theirs.

        Parameters
        ----------
        states, inputs, outputs, disturbances : sequence of str, optional
            As in the constructor.
        units : mapping of str to str, optional
            Merged over the current units.

        Returns
        -------
        DiscreteSystem
            The same matrices (shared, read-only) and ``dt``.

        Raises
        ------
        ShapeError, TypeError, ValueError
            As the constructor: a wrong number of names, a name that is not a
            string, a repeated name, a unit for no channel.

        Examples
        --------
        >>> import previewctl as pc
        >>> servo = pc.models.servomechanism().with_names(inputs=["torque"], units={"torque": "N m"})
        >>> servo.input_labels, servo.units["torque"], servo.units["theta_L"]
        (['torque'], 'N m', 'rad')
        """
        kw = self.names()
        for key, value in (("states", states), ("inputs", inputs), ("outputs", outputs),
                           ("disturbances", disturbances)):
            if value is not None:
                kw[key] = value
        # the units of names that are gone (a renamed group) go with them; the new ones are checked
        keep = set(_labels(kw, {"states": self.n, "inputs": self.m, "outputs": self.p,
                                "disturbances": self.l}))
        kw["units"] = {k: v for k, v in (kw["units"] or {}).items() if k in keep} | dict(units or {})
        return self._renamed(kw)

    def __repr__(self) -> str:
        text = f"DiscreteSystem(n={self.n}, m={self.m}, p={self.p}, l={self.l}, dt={self.dt:g}"
        for key, _, _ in GROUPS:
            names = getattr(self, f"{key[:-1]}_names")
            if names is not None:
                text += f", {key}={list(names)!r}"
        return text + ")"

    # -- constructors ----------------------------------------------------
    @classmethod
    def from_continuous(
        cls, A: Any, B: Any, C: Any, D: Any = None, E: Any = None, *, dt: float,
        states: Names = None, inputs: Names = None, outputs: Names = None, disturbances: Names = None,
        units: Mapping[str, str] | None = None,
    ) -> DiscreteSystem:
        """Discretize ``x' = A x + B u + E d`` with a zero-order hold.

        The inputs ``u`` and ``d`` are held constant over each sample, so

        .. math::

            A_d = e^{A T}, \\qquad [B_d \\; E_d] = \\int_0^T e^{A s}\\, ds\\, [B \\; E],

        computed exactly from the exponential of the block matrix
        ``[[A, B, E], [0, 0, 0]] T`` (Van Loan 1978). ``C`` and ``D`` are
        unchanged. The sampled state is the continuous one at the sampling
        instants, so the names keep their meaning.

        Parameters
        ----------
        A, B, C, D, E : array_like
            The continuous-time matrices, shaped as in the constructor.
        dt : float
            Sampling time in seconds.
        states, inputs, outputs, disturbances, units
            Names and units, as in the constructor.

        Returns
        -------
        DiscreteSystem

        Raises
        ------
        ShapeError
            Inconsistent shapes, a ``dt`` that is not a positive number, or a
            zero-order hold that overflows (``e^(A dt)`` beyond the largest float).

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
        with np.errstate(over="ignore", invalid="ignore"):
            phi = sla.expm(block * t)
        if not np.all(np.isfinite(phi)):
            # e^(A dt) beyond the largest float: a mode grows by more than 1e308 in one sample
            growth = float(np.max(np.linalg.eigvals(a).real)) * t
            raise ShapeError(
                f"the zero-order hold overflows: e^(A dt) has entries beyond the largest float (the "
                f"fastest mode grows by e^{growth:.4g} in one sample of dt = {t:g}); choose a smaller dt "
                "or rescale the model"
            )
        ad, bd, ed = phi[:n, :n], phi[:n, n : n + m], phi[:n, n + m :]
        if not np.all(np.isfinite(phi)):  # an overflow of the exponential: as the constructor says it
            return cls(ad, bd, c, d, ed if l else None, dt=t, states=states, inputs=inputs, outputs=outputs,
                       disturbances=disturbances, units=units)
        # the shapes and values are checked already: set them without a second pass (a
        # parametrized model is rebuilt 2 q + 1 times per re-linearization of a self-tuning run)
        new = object.__new__(cls)
        new._set_matrices(ad, bd, c, d, ed, t)
        new._set_names(states=states, inputs=inputs, outputs=outputs, disturbances=disturbances, units=units)
        return new

    @classmethod
    def from_control(
        cls,
        ss: Any,
        *,
        dt: float | None = None,
        disturbance_inputs: list[int] | tuple[int, ...] | None = None,
        method: Discretization = "zoh",
        states: Names = None,
        inputs: Names = None,
        outputs: Names = None,
        disturbances: Names = None,
        units: Mapping[str, str] | None = None,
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
        states, inputs, outputs, disturbances : sequence of str, optional
            Channel names, over those of ``ss``. By default a python-control
            model's ``state_labels``, ``input_labels`` and ``output_labels``
            are kept (its inputs split into ``inputs`` and ``disturbances``
            by ``disturbance_inputs``); its generic names (``x[0]``,
            ``u[0]``, ``y[0]``, ...) and a transfer function's states (the
            realization is previewctl's) count as no names. scipy.signal
            models have none.
        units : mapping of str to str, optional
            Units by channel name (see the class); an LTI model has none.

        Returns
        -------
        DiscreteSystem

        Raises
        ------
        ShapeError
            ``ss`` is not an LTI model, a continuous one has no ``dt``, the
            ``dt`` disagrees with a discrete one's, or a disturbance input
            has a feedthrough.
        ValueError, TypeError
            Bad names or units (see the class).

        Examples
        --------
        >>> import control as ct
        >>> import previewctl as pc
        >>> motor = ct.tf([1], [0.5, 1, 0])              # 1 / (s (0.5 s + 1))
        >>> sys = pc.DiscreteSystem.from_control(motor, dt=0.01)   # zero-order hold
        >>> sys.n, sys.m, sys.p, sys.dt
        (2, 1, 1, 0.01)
        >>> named = ct.tf([1], [0.5, 1, 0], inputs="v", outputs="theta")
        >>> pc.DiscreteSystem.from_control(named, dt=0.01, units={"theta": "rad", "v": "V"}).output_labels
        ['theta']
        """
        given = {"states": states, "inputs": inputs, "outputs": outputs, "disturbances": disturbances}
        if isinstance(ss, DiscreteSystem):
            if disturbance_inputs:
                raise ShapeError("disturbance_inputs is for a python-control or scipy model; a "
                                 "DiscreteSystem already has its E (use with_matrices to change it)")
            if dt is not None and not np.isclose(float(dt), ss.dt):
                raise ShapeError(f"dt={dt} disagrees with the DiscreteSystem's sampling time {ss.dt}")
            if any(v is not None for v in given.values()) or units:
                return ss.with_names(units=units, **given)
            return ss
        check_option("method", method, Discretization)
        data = lti_data(ss, dt=dt, method=method)
        a, b, c, d = data.A, data.B, data.C, data.D
        cols = list(range(b.shape[1]))
        dist = sorted(set(disturbance_inputs or ()))
        if any(i not in cols for i in dist):
            raise ShapeError(f"disturbance_inputs {dist} out of range for {b.shape[1]} inputs")
        ctrl_cols = [i for i in cols if i not in dist]
        found = _foreign_names(ss, ctrl_cols, dist)
        kw: dict[str, Any] = {k: v if v is not None else found[k] for k, v in given.items()}
        kw["units"] = units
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
                return cls.from_continuous(a, bu, c, du, e, dt=dt, **kw)
            t = _check_dt(dt)
            ad, bd, cd, dd = discretize(a, b, c, d, t, method)
            if dist and np.any(dd[:, dist] != 0.0):
                raise ShapeError(f"method={method!r} gives the disturbance inputs a feedthrough; use 'zoh'")
            return cls(ad, bd[:, ctrl_cols], cd, dd[:, ctrl_cols], bd[:, dist] if dist else None, dt=t,
                       **kw)
        if data.dt is True:  # discrete, sampling time unspecified
            if dt is None:
                raise ShapeError(f"the {data.kind} has an unspecified sampling time (dt=True); pass dt=")
            return cls(a, bu, c, du, e, dt=dt, **kw)
        if dt is not None and not np.isclose(float(dt), float(data.dt)):
            raise ShapeError(f"dt={dt} disagrees with the {data.kind}'s sampling time {data.dt}")
        return cls(a, bu, c, du, e, dt=float(data.dt), **kw)

    def to_control(self) -> Any:
        """Return a discrete python-control ``StateSpace`` with this system's names.

        Its inputs are ``u`` followed, when ``E`` is present, by ``d``;
        ``input_labels``, ``output_labels`` and ``state_labels`` are the names
        (python-control's generic ``u[i]``, ``y[i]``, ``x[i]`` and ``d[i]``
        for unnamed groups), so ``DiscreteSystem.from_control(ss,
        disturbance_inputs=range(m, m + l))`` gives the names back. python-control
        has no units: they stay here.

        Returns
        -------
        control.StateSpace

        Examples
        --------
        >>> import previewctl as pc
        >>> ss = pc.models.servomechanism().to_control()
        >>> ss.input_labels, ss.output_labels, ss.state_labels
        (['u'], ['theta_L'], ['theta_M', 'theta_L', 'w_M', 'w_L'])
        """
        import control

        b = np.hstack([self.B, self.E])
        d = np.hstack([self.D, np.zeros((self.p, self.l))])
        return control.ss(self.A, b, self.C, d, self.dt, inputs=self.input_labels + self.disturbance_labels,
                          outputs=self.output_labels, states=self.state_labels)

    def with_matrices(self, **changes: Any) -> DiscreteSystem:
        """A copy with some of ``A, B, C, D, E, dt`` replaced.

        The names and units of every group whose size is unchanged are kept
        (a new ``A`` of another size drops the state names, with their units).

        Parameters
        ----------
        **changes : array_like or float
            New ``A``, ``B``, ``C``, ``D``, ``E`` or ``dt``.

        Returns
        -------
        DiscreteSystem

        Raises
        ------
        TypeError
            A keyword that is not one of the matrices or ``dt``.
        ShapeError
            The new matrices do not fit together.

        Examples
        --------
        >>> import previewctl as pc
        >>> servo = pc.models.servomechanism()
        >>> weaker = servo.with_matrices(B=0.7 * servo.B)
        >>> weaker.output_labels, weaker.units["theta_L"]
        (['theta_L'], 'rad')
        """
        kw: dict[str, Any] = {k: getattr(self, k) for k in ("A", "B", "C", "D", "E")}
        if self.l == 0:
            kw["E"] = None
        dt = changes.pop("dt", self.dt)
        unknown = set(changes) - set(kw)
        if unknown:
            raise TypeError(f"unknown matrices {sorted(unknown)}; expected A, B, C, D, E or dt")
        kw.update(changes)
        bare = DiscreteSystem(kw["A"], kw["B"], kw["C"], kw["D"], kw["E"], dt=dt)
        names = self.names()
        sizes = {"states": (self.n, bare.n), "inputs": (self.m, bare.m), "outputs": (self.p, bare.p),
                 "disturbances": (self.l, bare.l)}
        for key, (old, new) in sizes.items():
            if old != new:
                names[key] = None
        keep = set(_labels(names, {k: new for k, (_, new) in sizes.items()}))
        names["units"] = {k: v for k, v in (names["units"] or {}).items() if k in keep}
        if not any(names.values()):
            return bare
        return bare._renamed(names)


def _foreign_names(ss: Any, ctrl_cols: list[int], dist: list[int]) -> dict[str, tuple[str, ...] | None]:
    """The channel names of a python-control model (``None`` for generic ones, and for scipy's)."""
    out: dict[str, tuple[str, ...] | None] = dict.fromkeys(("states", "inputs", "outputs", "disturbances"))
    ins, outs = getattr(ss, "input_labels", None), getattr(ss, "output_labels", None)
    if ins is None or outs is None:  # scipy.signal: no names
        return out
    from ._lti import is_transfer_function

    groups = {"inputs": ([ins[i] for i in ctrl_cols], "u"), "disturbances": ([ins[i] for i in dist], "ud"),
              "outputs": (list(outs), "y")}
    if not is_transfer_function(ss):  # a transfer function's states are previewctl's realization
        groups["states"] = (list(getattr(ss, "state_labels", [])), "x")
    for key, (names, prefixes) in groups.items():
        if names and not _generic(names, prefixes):
            out[key] = tuple(names)
    return out
