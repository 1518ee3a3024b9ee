r"""Many parameter variants of a built-in model at once: one stacked zero-order hold.

A robustness campaign builds thousands of variants of one model (a Monte Carlo
draw of the servo's stiffness, inertias and input gain). One
:func:`~previewctl.models.servomechanism` call per variant costs a block
exponential and a :class:`~previewctl.DiscreteSystem` (its checks and names)
each; :func:`servo_variants` builds the continuous matrices of all variants as
arrays and discretizes them with one call of scipy's stacked ``expm`` on the
blocks of Van Loan (1978),

.. math::

    \exp\!\left(\begin{bmatrix} A_i & B_i & E_i \\ 0 & 0 & 0 \end{bmatrix} T_i\right)
    = \begin{bmatrix} A_{d,i} & B_{d,i} & E_{d,i} \\ 0 & I & 0 \\ 0 & 0 & I \end{bmatrix},

the computation of :meth:`DiscreteSystem.from_continuous
<previewctl.DiscreteSystem.from_continuous>` member by member (the same
Pade approximant and scaling per block: the same numbers).
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass
from typing import Any

import numpy as np

from .._validation import FloatArray, readonly
from ..errors import ShapeError
from ..options import Variant, check_option
from ..system import DiscreteSystem
from .helicopter import CHANNELS as HELICOPTER_CHANNELS
from .helicopter import HELICOPTER_PARAMETERS, HelicopterParameters, helicopter_continuous
from .servo import CHANNELS

__all__ = ["ModelVariants", "helicopter_variants", "servo_variants", "zero_order_hold"]


def zero_order_hold(
    A: Any, B: Any, E: Any = None, *, dt: Any
) -> tuple[FloatArray, FloatArray, FloatArray]:
    """The zero-order hold of many continuous systems at once: ``(A_d, B_d, E_d)`` stacked.

    Parameters
    ----------
    A : array_like, (size, n, n)
    B : array_like, (size, n, m)
    E : array_like, (size, n, l), optional
    dt : float or array_like, (size,)
        The hold of each member (s).

    Returns
    -------
    (A_d, B_d, E_d) : ndarrays, (size, n, n), (size, n, m), (size, n, l)

    Raises
    ------
    ShapeError
        Inconsistent shapes, a ``dt`` that is not positive, or a hold that overflows (naming the
        first member).

    Examples
    --------
    >>> import numpy as np
    >>> from previewctl.models import zero_order_hold
    >>> A = np.array([[[0.0, 1.0], [0.0, 0.0]], [[0.0, 1.0], [0.0, -1.0]]])
    >>> Ad, Bd, _ = zero_order_hold(A, np.array([[[0.0], [1.0]]] * 2), dt=0.5)
    >>> Ad[0].tolist(), Bd[0].ravel().tolist()
    ([[1.0, 0.5], [0.0, 1.0]], [0.125, 0.5])
    """
    import scipy.linalg as sla

    a, b = np.asarray(A, dtype=float), np.asarray(B, dtype=float)
    if a.ndim != 3 or a.shape[1] != a.shape[2]:
        raise ShapeError(f"A must be (size, n, n), got {a.shape}")
    size, n = a.shape[0], a.shape[1]
    e = np.zeros((size, n, 0)) if E is None else np.asarray(E, dtype=float)
    for name, M in (("B", b), ("E", e)):
        if M.ndim != 3 or M.shape[:2] != (size, n):
            raise ShapeError(f"{name} must be ({size}, {n}, .), got {M.shape}")
    t = np.broadcast_to(np.asarray(dt, dtype=float), (size,))
    if not np.all(np.isfinite(t) & (t > 0.0)):
        bad = int(np.flatnonzero(~(np.isfinite(t) & (t > 0.0)))[0])
        raise ShapeError(f"dt must be positive finite sampling times in seconds, member {bad} has {t[bad]!r}")
    m, l = b.shape[2], e.shape[2]
    block = np.zeros((size, n + m + l, n + m + l))
    block[:, :n, :n] = a
    block[:, :n, n : n + m] = b
    block[:, :n, n + m :] = e
    with np.errstate(over="ignore", invalid="ignore"):
        # one Pade approximant and scaling per block (scipy's stacked expm): from_continuous's numbers
        phi = sla.expm(block * t[:, None, None])
    finite = np.isfinite(phi).all(axis=(1, 2))
    if not finite.all():
        bad = int(np.flatnonzero(~finite)[0])
        raise ShapeError(f"the zero-order hold of member {bad} overflows: e^(A dt) has entries beyond the "
                         "largest float; choose a smaller dt or rescale the model")
    return phi[:, :n, :n], phi[:, :n, n : n + m], phi[:, :n, n + m :]


@dataclass(frozen=True, eq=False)
class ModelVariants:
    """``size`` variants of a model: stacked discrete-time matrices, the hold of each, the names.

    Attributes
    ----------
    A, B, C, D, E : ndarray, (size, ., .)
        ``x(k+1) = A x + B u + E d``, ``y = C x + D u`` per variant (read-only).
    dt : ndarray, (size,)
        The sampling time (the hold) of each variant.
    names : dict
        The keywords of names and units of :class:`~previewctl.DiscreteSystem`.
    """

    A: FloatArray
    B: FloatArray
    C: FloatArray
    D: FloatArray
    E: FloatArray
    dt: FloatArray
    names: dict[str, Any]

    @property
    def size(self) -> int:
        """The number of variants."""
        return int(self.A.shape[0])

    def __len__(self) -> int:
        return self.size

    def system(self, i: int) -> DiscreteSystem:
        """Variant ``i`` as a :class:`~previewctl.DiscreteSystem` (named as the model's)."""
        E = self.E[i] if self.E.shape[2] else None
        return DiscreteSystem(self.A[i], self.B[i], self.C[i], self.D[i], E, dt=float(self.dt[i]),
                              **self.names)


def _column(name: str, value: Any, size: int | None) -> FloatArray:
    arr = np.asarray(value, dtype=float)
    if arr.ndim > 1 or (size is not None and arr.ndim == 1 and arr.shape[0] != size):
        raise ShapeError(f"{name} must be a number or a vector of one value per variant ({size}), got shape "
                         f"{arr.shape}")
    if not np.all(np.isfinite(arr)):
        raise ShapeError(f"{name} has non-finite values")
    return arr


def _columns(given: dict[str, Any]) -> tuple[int, dict[str, FloatArray]]:
    """The keywords as columns of one length (numbers broadcast), and that length."""
    lengths = {np.size(v) for v in given.values() if np.ndim(v) == 1}
    if len(lengths) > 1:
        raise ShapeError(f"the vectors of values must have one length (one value per variant), got "
                         f"{sorted(lengths)}")
    size = lengths.pop() if lengths else 1
    return size, {k: np.broadcast_to(_column(k, v, size), (size,)) for k, v in given.items()}


def servo_variants(
    *,
    dt: Any = 0.2,
    stiffness: Any = 1.25,
    inertia_motor: Any = 1.0,
    inertia_load: Any = 1.0,
    input_gain: Any = -1.0,
) -> ModelVariants:
    """Variants of the servomechanism of section 4.1 (:func:`~previewctl.models.servomechanism`), at once.

    Every keyword is a number (shared) or a vector of one value per variant; variant ``i`` equals
    ``servomechanism(dt=dt[i], stiffness=stiffness[i], ...)`` (tested to 1e-12), built with one
    stacked exponential (module docstring) instead of one per variant.

    Parameters
    ----------
    dt, stiffness, inertia_motor, inertia_load, input_gain : float or array_like, (size,)
        As in :func:`~previewctl.models.servomechanism`; ``dt`` is each variant's hold.

    Returns
    -------
    ModelVariants

    Raises
    ------
    ShapeError
        Vectors of different lengths, non-finite values, a ``dt`` that is not positive.

    Examples
    --------
    >>> import numpy as np
    >>> import previewctl as pc
    >>> many = pc.models.servo_variants(stiffness=np.linspace(1.0, 1.5, 3))
    >>> one = pc.models.servomechanism(stiffness=1.25)
    >>> many.A.shape, bool(np.abs(many.A[1] - one.A).max() < 1e-12)
    ((3, 4, 4), True)
    """
    size, cols = _columns({"dt": dt, "stiffness": stiffness, "inertia_motor": inertia_motor,
                           "inertia_load": inertia_load, "input_gain": input_gain})
    k, jm, jl = cols["stiffness"], cols["inertia_motor"], cols["inertia_load"]
    A = np.zeros((size, 4, 4))
    A[:, 0, 2] = A[:, 1, 3] = 1.0
    A[:, 2, 0], A[:, 2, 1] = -k / jm, k / jm
    A[:, 3, 0], A[:, 3, 1] = k / jl, -k / jl
    B = np.zeros((size, 4, 1))
    B[:, 2, 0] = cols["input_gain"] / jm
    Ad, Bd, Ed = zero_order_hold(A, B, dt=cols["dt"])
    C = np.broadcast_to(np.array([[0.0, 1.0, 0.0, 0.0]]), (size, 1, 4))
    return ModelVariants(readonly(Ad), readonly(Bd), readonly(C), readonly(np.zeros((size, 1, 1))),
                         readonly(Ed), readonly(np.array(cols["dt"], dtype=float)), dict(CHANNELS))


def helicopter_variants(*, variant: Variant = "printed", dt: Any = 0.5, **parameters: Any) -> ModelVariants:
    """Variants of the 2DOF helicopter of section 4.2 (:func:`~previewctl.models.helicopter`), at once.

    ``parameters`` are fields of :class:`~previewctl.models.HelicopterParameters` (Table 4), each a
    number or a vector of one value per variant (the others at Table 4's values); variant ``i``
    equals ``helicopter(variant=variant, dt=dt[i], params=replace(HELICOPTER_PARAMETERS, ...))``
    with the zero-order hold (tested to 1e-12). The continuous matrices are built per variant
    (appendix A, a few microseconds), the holds in one stacked exponential.

    Parameters
    ----------
    variant : str
        The reading of the input matrix (:mod:`previewctl.models.helicopter`).
    dt : float or array_like, (size,)
        Each variant's hold (s).
    **parameters : float or array_like, (size,)
        Fields of ``HelicopterParameters``.

    Returns
    -------
    ModelVariants

    Raises
    ------
    ShapeError
        Vectors of different lengths, non-finite values, a ``dt`` that is not positive, or a name
        that is not a field of ``HelicopterParameters``.

    Examples
    --------
    >>> import numpy as np
    >>> import previewctl as pc
    >>> many = pc.models.helicopter_variants(J_p=[0.045, 0.05])
    >>> bool(np.abs(many.B[1] - pc.models.helicopter().B).max() < 1e-12)
    True
    """
    check_option("variant", variant, Variant)
    fields = {f.name for f in dataclasses.fields(HelicopterParameters)}
    unknown = sorted(set(parameters) - fields)
    if unknown:
        raise ShapeError(f"{unknown[0]!r} is not a helicopter parameter (HelicopterParameters: "
                         f"{', '.join(sorted(fields))})")
    size, cols = _columns({"dt": dt, **parameters})
    base = HELICOPTER_PARAMETERS
    mats = [helicopter_continuous(variant=variant, params=dataclasses.replace(
        base, **{k: float(v[i]) for k, v in cols.items() if k != "dt"})) for i in range(size)]
    A, B, C = (np.stack([mat[j] for mat in mats]) for j in range(3))
    Ad, Bd, Ed = zero_order_hold(A, B, dt=cols["dt"])
    D = np.zeros((size, C.shape[1], B.shape[2]))
    return ModelVariants(readonly(Ad), readonly(Bd), readonly(C), readonly(D), readonly(Ed),
                         readonly(np.array(cols["dt"], dtype=float)), dict(HELICOPTER_CHANNELS))
