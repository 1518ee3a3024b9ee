"""Input checks shared by the models and the design functions.

All checks live here, away from the algorithms (scipy's ``_are_validate_args``
habit). Each raises :class:`~previewctl.errors.ShapeError` (a ``ValueError``)
with a message that names the argument and gives the expected and the actual
shape.
"""

from __future__ import annotations

from typing import Any

import numpy as np
from numpy.typing import NDArray

from .errors import ShapeError

#: numpy arrays of floats (complex for poles); dtypes are not tracked by the type checker
FloatArray = NDArray[Any]


def _show(value: Any) -> str:
    text = repr(value)
    return text if len(text) <= 60 else text[:57] + "..."


def real_array(name: str, value: Any, expected: str = "a real number or an array of them") -> FloatArray:
    """``value`` as a float array, or a :class:`ShapeError` naming it, the expected and the actual value.

    Refuses what numpy would take or half-take: strings (``'abc'``, even
    ``'1.5'``), booleans, ``None``, ragged lists, and complex numbers (numpy
    would drop the imaginary part with only a warning).
    """
    raw = np.asarray(value) if not isinstance(value, np.ndarray) else value
    if raw.dtype.kind == "c":
        if np.any(np.imag(raw) != 0):
            first = complex(raw.flat[int(np.flatnonzero(np.imag(raw))[0])])
            raise ShapeError(f"{name} must be real, got complex entries (e.g. {first}); "
                             "pass the real matrix (a complex plant is not supported)")
        raw = np.real(raw)
    if raw.dtype.kind not in "iuf":
        what = "booleans" if raw.dtype.kind == "b" else type(value).__name__
        raise ShapeError(f"{name} must be {expected}, got {what} {_show(value)}")
    return np.array(raw, dtype=float)


def as_matrix(name: str, value: Any, *, vector_as: str = "column") -> FloatArray:
    """Return ``value`` as a finite 2-D float array.

    Scalars become 1 x 1 matrices; 1-D arrays become a column
    (``vector_as="column"``) or a row (``vector_as="row"``). Strings,
    booleans and complex entries are refused (:func:`real_array`).
    """
    try:
        arr = real_array(name, value, "a real numeric matrix")
    except ValueError as exc:
        if isinstance(exc, ShapeError):
            raise
        raise ShapeError(f"{name} must be a real numeric matrix, got {type(value).__name__}") from exc
    if arr.ndim == 0:
        arr = arr.reshape(1, 1)
    elif arr.ndim == 1:
        arr = arr.reshape(-1, 1) if vector_as == "column" else arr.reshape(1, -1)
    elif arr.ndim != 2:
        raise ShapeError(f"{name} must be 2-D, got an array of shape {arr.shape}")
    check_finite(name, arr)
    return arr


def check_finite(name: str, arr: FloatArray) -> None:
    """Raise if ``arr`` holds NaN or infinite entries, naming the first one."""
    bad = ~np.isfinite(arr)
    if bad.any():
        idx = tuple(int(i) for i in np.argwhere(bad)[0])
        raise ShapeError(f"{name} has a non-finite entry {float(arr[idx])} at index {idx}")


def check_shape(name: str, arr: FloatArray, expected: tuple[int, int], why: str = "") -> None:
    """Raise unless ``arr.shape == expected``."""
    if arr.shape != expected:
        extra = f" ({why})" if why else ""
        raise ShapeError(
            f"{name} must have shape {expected[0]} x {expected[1]}{extra}, "
            f"got {arr.shape[0]} x {arr.shape[1]}"
        )


def weight_matrix(name: str, value: Any, size: int, *, definite: bool) -> FloatArray:
    """Return a symmetric weight of order ``size`` from a scalar or a matrix.

    A scalar ``w`` means ``w I``; a 1-D array of length ``size`` means a
    diagonal matrix. ``definite=True`` requires positive definiteness,
    otherwise positive semi-definiteness, both to a tolerance relative to the
    weight's own scale.
    """
    try:
        arr = real_array(name, value, "a number, a diagonal or a matrix of real numbers")
    except ShapeError:
        raise
    except ValueError as exc:  # a ragged list
        raise ShapeError(f"{name} must be a number, a diagonal or a matrix of real numbers, "
                         f"got {_show(value)}") from exc
    if arr.ndim == 0:
        mat = float(arr) * np.eye(size)
    elif arr.ndim == 1:
        if arr.shape[0] != size:
            raise ShapeError(f"{name} given as a diagonal must have length {size}, got {arr.shape[0]}")
        mat = np.diag(arr)
    elif arr.ndim == 2:
        mat = arr
    else:
        raise ShapeError(f"{name} must be a scalar, a diagonal or a matrix, got shape {arr.shape}")
    check_finite(name, mat)
    check_shape(name, mat, (size, size))
    scale = max(float(np.abs(mat).max()), 1e-300)
    if arr.ndim < 2:  # w I or diag(w): symmetric, its eigenvalues are its diagonal
        eig_min = float(np.diagonal(mat).min()) if size else 0.0
    else:
        if not np.allclose(mat, mat.T, rtol=0.0, atol=1e-12 * scale):
            raise ShapeError(f"{name} must be symmetric")
        mat = 0.5 * mat + 0.5 * mat.T  # not 0.5 * (mat + mat.T): that overflows past 9e307
        eig_min = float(np.linalg.eigvalsh(mat).min()) if size else 0.0
    if definite and eig_min <= 1e-14 * scale:
        if eig_min > 0.0:  # positive, yet numerically singular: say which bound it is under, and what helps
            if scale <= 1e-300:
                bound, fix = ("1e-300 (past it its inverse and the Riccati solution overflow double "
                              "precision)", "multiply the weights by a common factor (no gain changes)")
            else:
                bound, fix = (f"1e-14 of its largest entry ({scale:.3g}): numerically singular",
                              "raise that eigenvalue (a weight on every input)")
            raise ShapeError(f"{name} must be positive definite: its smallest eigenvalue {eig_min:.3g} is "
                             f"not above {bound}; {fix}")
        raise ShapeError(f"{name} must be positive definite (smallest eigenvalue {eig_min:.3g})")
    if not definite and eig_min < -1e-12 * scale:
        raise ShapeError(f"{name} must be positive semi-definite (smallest eigenvalue {eig_min:.3g})")
    return mat


def sqrt_psd(mat: FloatArray) -> FloatArray:
    """Symmetric square root of a positive semi-definite matrix."""
    d = np.diagonal(mat)
    if np.count_nonzero(mat) == np.count_nonzero(d):  # diagonal (the scalar and diagonal weights)
        return np.diag(np.sqrt(np.clip(d, 0.0, None)))
    w, v = np.linalg.eigh(mat)
    w = np.clip(w, 0.0, None)
    return (v * np.sqrt(w)) @ v.T


def check_horizon(horizon: Any) -> int:
    """Return the preview length ``h`` (assumption H3) as a non-negative int."""
    if isinstance(horizon, bool) or not isinstance(horizon, (int, np.integer)):
        raise ShapeError(f"horizon must be a non-negative integer, got {horizon!r}")
    if horizon < 0:
        raise ShapeError(f"horizon must be a non-negative integer (H3: h >= 0), got {horizon}")
    return int(horizon)


def check_gamma(gamma: Any) -> float | None:
    """Return ``gamma`` as a positive finite float, or ``None`` for LQ."""
    if gamma is None:
        return None
    if isinstance(gamma, (bool, np.bool_, str)):
        raise ShapeError(f"gamma must be a positive number or None, got {gamma!r}")
    try:
        g = float(gamma)
    except (TypeError, ValueError) as exc:
        raise ShapeError(f"gamma must be a positive number or None, got {gamma!r}") from exc
    if not np.isfinite(g) or g <= 0.0:
        raise ShapeError(f"gamma must be a positive finite number or None (LQ), got {gamma!r}")
    if g > GAMMA_LIMIT:
        raise ShapeError(f"gamma = {g:g} is too large: above {GAMMA_LIMIT:g} gamma**2 overflows, and the "
                         "H-infinity design has long become the LQ one: use gamma=None")
    return g


#: the largest H-infinity level accepted relative to the weights' scale (gamma / sqrt(||R||)):
#: gamma**2 and its products with the weights stay finite (the design checks it)
GAMMA_MAX = 1e100
#: the largest H-infinity level accepted at all: gamma**2 is finite
GAMMA_LIMIT = 1e154


def vector(name: str, value: Any, size: int) -> FloatArray:
    """``value`` as a float vector of shape ``(size,)``, or a ``ValueError`` naming ``name``."""
    arr = np.asarray(value, dtype=float)
    if arr.shape != (size,):
        raise ValueError(f"{name} must have shape ({size},), got {arr.shape}")
    return arr


def window(name: str, value: Any, rows: int, cols: int) -> FloatArray:
    """A preview window ``(rows, cols)`` (samples k..k+h by channels), or a ``ValueError``."""
    arr = np.asarray(value, dtype=float)
    if arr.shape != (rows, cols):
        raise ValueError(
            f"{name} must have shape ({rows}, {cols}) (samples k..k+h by channels), got {arr.shape}"
        )
    return arr


def readonly(value: Any, *, dtype: Any = float) -> FloatArray:
    """A read-only copy of ``value`` (the arrays of frozen results), of ``dtype``.

    ``dtype=None`` keeps the array's own type (complex poles, integer indices,
    boolean flags).
    """
    arr = np.array(value, dtype=dtype, copy=True)
    arr.setflags(write=False)
    return arr


def frozen_in_place(value: Any) -> FloatArray:
    """``value`` itself made read-only when it is a float64 array that owns its data, else
    :func:`readonly` of it.

    For the large arrays a computation has just made and hands over (a design's cross blocks and
    preview gains, O(h)): no copy. The caller must not keep a writable alias: a later write through
    ``value`` then raises ``ValueError: assignment destination is read-only``, never changes a result.
    """
    if isinstance(value, np.ndarray) and value.dtype == np.float64 and value.flags.owndata:
        value.setflags(write=False)
        return value
    return readonly(value)


def readonly_or_none(value: Any, *, dtype: Any = float) -> FloatArray | None:
    """:func:`readonly`, with ``None`` (an absent optional block) kept as ``None``."""
    return None if value is None else readonly(value, dtype=dtype)
