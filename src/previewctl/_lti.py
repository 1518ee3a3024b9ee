"""Reading the LTI objects of other libraries: python-control and scipy.signal.

The one place where a foreign model becomes matrices: :func:`lti_data` reads a
python-control ``StateSpace`` or ``TransferFunction`` or a scipy.signal
``lti``/``dlti`` (``StateSpace``, ``TransferFunction``, ``ZerosPolesGain``)
into ``(A, B, C, D)`` with its time base, and :func:`discretize` samples a
continuous model by one of scipy's ``cont2discrete`` methods.
:meth:`previewctl.DiscreteSystem.from_control` is built on them.

Neither library is imported here unless the object is one of theirs (then it
is already loaded), so ``import previewctl`` stays cheap.

This module is layer 0: it imports nothing from previewctl but the errors and
the options.
"""

from __future__ import annotations

import contextlib
import sys
import warnings
from collections.abc import Iterator
from dataclasses import dataclass
from typing import Any

import numpy as np

from .errors import ShapeError
from .options import Discretization, check_option

__all__ = ["LtiData", "discretize", "is_lti", "is_transfer_function", "lti_data", "realize_columns"]


@dataclass(frozen=True)
class LtiData:
    """The matrices of a foreign LTI model and its time base.

    Attributes
    ----------
    A, B, C, D : ndarray
    dt : float, True or None
        ``None``: continuous time; ``True``: discrete with an unspecified
        sampling time (python-control's ``dt=True``); a float: discrete.
    kind : str
        What the object was (``"python-control TransferFunction"``, ...), for messages.
    """

    A: np.ndarray
    B: np.ndarray
    C: np.ndarray
    D: np.ndarray
    dt: float | bool | None
    kind: str


def _control_classes() -> tuple[type, ...]:
    ct = sys.modules.get("control")
    if ct is None:
        return ()
    return tuple(c for c in (getattr(ct, "StateSpace", None), getattr(ct, "TransferFunction", None)) if c)


def _scipy_classes() -> tuple[type, ...]:
    sig = sys.modules.get("scipy.signal")
    if sig is None:
        return ()
    return tuple(c for c in (getattr(sig, "lti", None), getattr(sig, "dlti", None)) if c)


def is_lti(obj: Any) -> bool:
    """``obj`` is a python-control ``StateSpace``/``TransferFunction`` or a scipy.signal LTI object."""
    classes = _control_classes() + _scipy_classes()
    return bool(classes) and isinstance(obj, classes)


def _time_base(dt: Any) -> float | bool | None:
    if dt is None or isinstance(dt, bool):
        return None if dt is None or dt is False else True
    value = float(dt)
    return None if value == 0.0 else value


def realize_columns(num: list[list[Any]], den: list[list[Any]]) -> tuple[np.ndarray, ...]:
    """A state-space realization of a (p x m) transfer matrix, one block per input column.

    Each column gets the controllable canonical form of its outputs over the
    product of its distinct denominators (equal ones are used once), so the
    realization is controllable; it is minimal when every column's
    denominators are equal or coprime (python-control needs Slycot for a
    minimal MIMO realization; it is used instead when installed).
    """
    import scipy.signal as signal

    p, m = len(num), len(num[0])
    blocks = []
    for j in range(m):
        dens = [np.trim_zeros(np.atleast_1d(np.asarray(den[i][j], dtype=float)), "f") for i in range(p)]
        unique: list[np.ndarray] = []
        for d in dens:
            dn = d / d[0]
            if not any(u.shape == dn.shape and np.allclose(u, dn, rtol=1e-12, atol=0.0) for u in unique):
                unique.append(dn)
        common = np.array([1.0])
        for u in unique:
            common = np.polymul(common, u)
        nums = []
        for i in range(p):
            dn = dens[i] / dens[i][0]
            rest = np.array([1.0])
            for u in unique:
                if not (u.shape == dn.shape and np.allclose(u, dn, rtol=1e-12, atol=0.0)):
                    rest = np.polymul(rest, u)
            q = np.atleast_1d(np.asarray(num[i][j], dtype=float)) / dens[i][0]
            # a sampled strictly proper transfer function leaves round-off leading coefficients
            big = np.abs(q) > 1e-12 * max(float(np.max(np.abs(q), initial=0.0)), 1e-300)
            q = q[int(np.argmax(big)) :] if big.any() else np.zeros(1)
            nums.append(np.polymul(q, rest))
        width = max(len(common), *(len(q) for q in nums))
        N = np.array([np.r_[np.zeros(width - len(q)), q] for q in nums])
        if width > len(common):
            raise ShapeError(f"the transfer function from input {j} is improper (numerator degree above "
                             "the denominator's); it has no state-space realization")
        with _quiet():
            blocks.append(signal.tf2ss(N, common))
    n = sum(b[0].shape[0] for b in blocks)
    A, B, C, D = np.zeros((n, n)), np.zeros((n, m)), np.zeros((p, n)), np.zeros((p, m))
    at = 0
    for j, (a, b, c, d) in enumerate(blocks):
        k = a.shape[0]
        A[at : at + k, at : at + k], B[at : at + k, j : j + 1] = a, b
        C[:, at : at + k], D[:, j : j + 1] = c, d
        at += k
    return A, B, C, D


@contextlib.contextmanager
def _quiet() -> Iterator[None]:
    """Silence scipy's ``BadCoefficients`` (a tiny leading numerator coefficient, trimmed here)."""
    import scipy.signal as signal

    with warnings.catch_warnings():
        warnings.simplefilter("ignore", signal.BadCoefficients)
        yield


def _control_data(obj: Any, dt: float | None, method: str) -> LtiData:
    import control

    base = _time_base(obj.dt)
    if isinstance(obj, control.TransferFunction):
        kind = "python-control TransferFunction"
        if base is None and dt is not None:  # sample the transfer function, then realize it
            with _quiet():
                obj = control.sample_system(obj, dt, method=method)
            base = float(dt)
        A, B, C, D = realize_columns(obj.num, obj.den)
    else:
        kind = "python-control StateSpace"
        A, B, C, D = obj.A, obj.B, obj.C, obj.D
    a, b, c, d = (np.asarray(M, dtype=float) for M in (A, B, C, D))
    return LtiData(a, b, c, d, dt=base, kind=kind)


def _scipy_data(obj: Any, dt: float | None, method: str) -> LtiData:
    import scipy.signal as signal

    kind = f"scipy.signal {type(obj).__name__}"
    base = None if isinstance(obj, signal.lti) else _time_base(obj.dt)
    if isinstance(obj, signal.StateSpace):
        A, B, C, D = obj.A, obj.B, obj.C, obj.D
    else:
        if base is None and dt is not None:  # sample the transfer function, then realize it
            with _quiet():
                obj = obj.to_discrete(dt, method=method)
            base = float(dt)
        tf = obj.to_tf()
        num = np.atleast_2d(tf.num)
        A, B, C, D = realize_columns([[row] for row in num], [[tf.den] for _ in num])
    A, B, C, D = (np.atleast_2d(np.asarray(M, dtype=float)) for M in (A, B, C, D))
    return LtiData(A, B, C, D, dt=base, kind=kind)


def is_transfer_function(obj: Any) -> bool:
    """A transfer function (python-control's, or scipy's ``TransferFunction``/``ZerosPolesGain``)."""
    ct, sig = sys.modules.get("control"), sys.modules.get("scipy.signal")
    if ct is not None and isinstance(obj, ct.TransferFunction):
        return True
    return sig is not None and isinstance(obj, (sig.lti, sig.dlti)) and not isinstance(obj, sig.StateSpace)


def lti_data(obj: Any, *, dt: float | None = None, method: str = "zoh") -> LtiData:
    """The matrices and time base of a python-control or scipy.signal LTI object.

    A transfer function fixes no state coordinates; it is realized in one way
    (:func:`realize_columns`, scipy's controllable canonical form), and a
    continuous one with ``dt`` is first sampled *as a transfer function*
    (``control.sample_system``, scipy's ``to_discrete``) by ``method``, so
    a continuous transfer function at ``dt`` and its sampled transfer
    function give the same matrices (a state feedback designed on one fits
    the other). A continuous state-space model is returned continuous, for
    :meth:`~previewctl.DiscreteSystem.from_control` to sample.

    Raises
    ------
    ShapeError
        ``obj`` is neither (the message names its type).
    """
    how = "bilinear" if method == "tustin" else method
    if isinstance(obj, _control_classes()):
        return _control_data(obj, dt, how)
    if isinstance(obj, _scipy_classes()):
        return _scipy_data(obj, dt, how)
    raise ShapeError(
        "from_control expects a python-control StateSpace or TransferFunction or a scipy.signal "
        f"lti/dlti object, got {type(obj).__name__}"
    )


def discretize(
    A: np.ndarray, B: np.ndarray, C: np.ndarray, D: np.ndarray, dt: float, method: Discretization
) -> tuple[np.ndarray, ...]:
    """Sample ``x' = A x + B u``, ``y = C x + D u`` at ``dt`` by ``method``.

    ``method`` is one of scipy's :func:`scipy.signal.cont2discrete` methods
    (``"tustin"`` is ``"bilinear"``); every column of ``B`` is an input held
    or interpolated the same way.
    """
    import scipy.signal as signal

    check_option("method", method, Discretization)
    how = "bilinear" if method == "tustin" else method
    a, b, c, d, _ = signal.cont2discrete((A, B, C, D), dt, method=how)
    return a, b, c, d
