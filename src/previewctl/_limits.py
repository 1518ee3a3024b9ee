"""Size guards: estimate the memory a call needs before allocating it, refuse past a limit.

A run of ``duration = 1e12`` or a dense augmented Riccati solve at
``h = 100000`` would ask for terabytes; numpy would then fail with a bare
``MemoryError`` after minutes of swapping, or not fail at all until the
machine does. The functions that allocate in proportion to a size the user
chose (the samples of a run, the preview horizon) call :func:`check_memory`
with an estimate first. Past the limit it raises :class:`SizeLimitError`,
which says the size, the estimate, the limit and what to do.

The limit is 2 GiB unless the environment variable
``PREVIEWCTL_MEMORY_LIMIT`` says otherwise: a number of bytes or a size
with a unit (``"500MB"``, ``"8GiB"``, ``"1.5 TB"``), or ``"none"`` for no
limit (docs/reliability.md). It guards against a mistyped size; it is no
promise that a call under it fits the machine.

Time is guarded where it grows fastest: a dense Riccati equation of order
``N`` (the plant's states, plus its outputs in the integral form, plus the
preview slots on the augmented route) costs ``N^3``, and past
``PREVIEWCTL_ORDER_LIMIT`` (default 1000) :func:`check_order` refuses it
with the order, the limit and the estimated time.
"""

from __future__ import annotations

import os
import re

from .errors import SizeLimitError

__all__ = [
    "DEFAULT_LIMIT",
    "DEFAULT_ORDER_LIMIT",
    "ENV",
    "ORDER_ENV",
    "REDUCE_ADVICE",
    "RUN_ADVICE",
    "augmented_design_bytes",
    "check_memory",
    "check_order",
    "check_run",
    "format_bytes",
    "memory_limit",
    "order_limit",
    "run_bytes",
    "samples_of",
    "structured_design_bytes",
    "walk_bytes",
]

#: the environment variable that sets the limit
ENV = "PREVIEWCTL_MEMORY_LIMIT"
#: the limit when ``PREVIEWCTL_MEMORY_LIMIT`` is not set: 2 GiB
DEFAULT_LIMIT = 2 * 1024**3

_UNITS = {"": 1, "b": 1, "k": 1000, "kb": 1000, "m": 1000**2, "mb": 1000**2, "g": 1000**3, "gb": 1000**3,
          "t": 1000**4, "tb": 1000**4, "kib": 1024, "mib": 1024**2, "gib": 1024**3, "tib": 1024**4}
_SIZE = re.compile(r"^\s*([0-9]*\.?[0-9]+(?:e[+-]?[0-9]+)?)\s*([a-z]*)\s*$", re.IGNORECASE)


def _parse(text: str) -> float | None:
    if text.strip().lower() in ("none", "off", "unlimited", "inf"):
        return None
    match = _SIZE.match(text)
    unit = match.group(2).lower() if match else ""
    if match is None or unit not in _UNITS:
        raise SizeLimitError(f"{ENV} = {text!r} is not a size: give bytes (2147483648), a size with a "
                             "unit (500MB, 8GiB) or 'none'")
    value = float(match.group(1)) * _UNITS[unit]
    if value <= 0:
        raise SizeLimitError(f"{ENV} = {text!r} must be positive (or 'none')")
    return value


def memory_limit() -> float | None:
    """The limit in bytes (``None``: no limit), read from ``PREVIEWCTL_MEMORY_LIMIT`` on every call."""
    raw = os.environ.get(ENV)
    return DEFAULT_LIMIT if raw is None or not raw.strip() else _parse(raw)


def format_bytes(n: float) -> str:
    """``n`` bytes in binary units: ``'36.4 TiB'``."""
    for unit in ("B", "KiB", "MiB", "GiB", "TiB", "PiB"):
        if abs(n) < 1024 or unit == "PiB":
            return f"{n:.0f} {unit}" if unit == "B" else f"{n:.3g} {unit}"
        n /= 1024
    raise AssertionError("unreachable")  # pragma: no cover


def check_memory(what: str, nbytes: float, *, advice: str) -> None:
    """Raise :class:`SizeLimitError` if ``nbytes`` exceeds :func:`memory_limit`.

    Parameters
    ----------
    what : str
        The request in the user's terms: ``"simulate: 5000000001 samples"``.
    nbytes : float
        The estimate of the memory it needs.
    advice : str
        What to do instead (a shorter run, the structured method, ...).
    """
    limit = memory_limit()
    if limit is not None and nbytes > limit:
        raise SizeLimitError(
            f"{what} needs about {format_bytes(nbytes)} of memory, over the limit of {format_bytes(limit)}; "
            f"{advice} (or raise the limit: {ENV}=16GiB, or 'none')"
        )


# -- the order of a dense Riccati solve ---------------------------------------------------
#: the environment variable that sets the largest order of a dense Riccati equation
ORDER_ENV = "PREVIEWCTL_ORDER_LIMIT"
#: the largest order when ``PREVIEWCTL_ORDER_LIMIT`` is not set
DEFAULT_ORDER_LIMIT = 1000
#: CPU seconds of one dense Riccati solve (scipy's QZ on the 2N x 2N pencil) at order 400, one core
_SECONDS_AT_400 = 7.0


#: what to do about a plant too large for a dense Riccati solve
REDUCE_ADVICE = ("reduce the model first (a balanced truncation keeps its dominant dynamics: "
                 "python-control's balred)")


def order_limit() -> int | None:
    """The largest order of a dense Riccati equation (``None``: no limit), read from
    ``PREVIEWCTL_ORDER_LIMIT`` on every call: a positive integer or ``none``."""
    raw = os.environ.get(ORDER_ENV)
    if raw is None or not raw.strip():
        return DEFAULT_ORDER_LIMIT
    text = raw.strip().lower()
    if text in ("none", "off", "unlimited", "inf"):
        return None
    if not text.isdigit() or int(text) <= 0:
        raise SizeLimitError(f"{ORDER_ENV} = {raw!r} is not an order: give a positive integer (2000) "
                             "or 'none'")
    return int(text)


def _duration(seconds: float) -> str:
    if seconds < 120:
        return f"{seconds:.2g} s"
    if seconds < 7200:
        return f"{seconds / 60:.2g} minutes"
    return f"{seconds / 3600:.3g} hours"


def check_order(what: str, order: int, *, advice: str) -> None:
    """Raise :class:`SizeLimitError` if a dense Riccati equation of ``order`` exceeds :func:`order_limit`.

    The dense solve (scipy's QZ of the ``2N x 2N`` pencil, then the
    checks) takes time growing as the cube of the order ``N``: about 7 s of
    one core at ``N = 400`` here, so about 15 minutes at 2000, with no
    progress to show. Memory is not the issue (``N = 2000`` needs about
    1.8 GiB); the limit guards against a model far larger than meant, and
    the message says how to raise it.

    Parameters
    ----------
    what : str
        The request in the user's terms: ``"design_preview: the Riccati equation of order 2001
        (2000 states + 1 output, integral form)"``.
    order : int
        The order ``N`` of the equation.
    advice : str
        What to do instead (a reduced model, the structured method, ...).
    """
    limit = order_limit()
    if limit is not None and order > limit:
        estimate = _SECONDS_AT_400 * (order / 400.0) ** 3
        raise SizeLimitError(
            f"{what}: order {order} is over the limit of {limit} for a dense Riccati solve, whose time grows "
            f"as the cube of the order (about {_duration(estimate)} of one core here at {order}); {advice} "
            f"(or raise the limit: {ORDER_ENV}={order}, or 'none')"
        )


# -- the estimates ------------------------------------------------------------------------
_F8 = 8  # bytes per float64


def run_bytes(steps: float, *, n: int, m: int, p: int, l: int = 0, horizon: int = 0, extra: int = 0) -> float:
    """Memory of one simulated run of ``steps`` samples (engine, signals and result together).

    Per sample the loop keeps the state, input, output, measured output,
    reference and its preview padding, the disturbances and their padding,
    the noises, the unpreviewed disturbances and the error, about
    ``4n + 3m + 7p + 3l`` floats, plus ``extra`` (an adaptive controller's
    recorded gains); the result copies most of them once more, hence a
    factor of 2. ``tests/test_reliability_sizes.py`` checks the estimate
    against the measured peak of a real run.
    """
    per_sample = 4 * n + 3 * m + 7 * p + 3 * l + extra + 2
    return 2.0 * _F8 * (float(steps) + horizon) * per_sample


def augmented_design_bytes(order: int) -> float:
    """Memory of the dense augmented Riccati solve of order ``N`` (the augmented state's size).

    The augmented system's dense matrices and scipy's ``solve_discrete_are``
    on a ``2N x 2N`` pencil with its QZ factors: measured (tracemalloc peak,
    the servo at h = 100 to 400, LQ and H-infinity alike) at 54 ``N^2``
    floats, rounded up to 56.
    """
    return 56.0 * _F8 * float(order) ** 2


def structured_design_bytes(horizon: int, *, N0: int, q: int, m: int) -> float:
    """Memory of the structured recursion over ``L = h + 1`` preview slots.

    It keeps, per slot, the closed-loop core matrix ``A_c,j`` (``N0 x N0``),
    the cross terms and the gains: ``N0^2 + 3 N0 q + m q`` floats (the
    H-infinity recursion when every level runs; measured at 0.9 of this, the
    LQ one at 0.35, and the H-infinity one at 0.35 when it stops at its
    proven convergence level, :mod:`previewctl.design.convergence`).
    """
    return float(_F8) * (horizon + 1) * (N0 * N0 + 3 * N0 * q + m * q)


def walk_bytes(samples: float) -> float:
    """Memory of a generated walk of ``samples`` samples: about 640 bytes (80 floats) per sample.

    Measured (tracemalloc peak of :func:`previewctl.walking.generate_walk`,
    602-613 bytes per sample for 20 to 160 steps with the earlier closed
    loop, about 360 with the kernel layer's; linear in the samples) and
    rounded up.
    """
    return 640.0 * float(samples)


#: what to do about a run that is too long
RUN_ADVICE = ("simulate a shorter run, or the run in pieces (each piece's x0 = the previous piece's last "
              "state)")


def samples_of(steps: object, reference: object) -> int | None:
    """The number of samples a run asks for: ``steps`` if it is an integer, else the reference's length.

    A 3-D reference is a batch's ``(size, N, p)``: its length is ``N``.
    """
    if isinstance(steps, int) and not isinstance(steps, bool):
        return steps
    if steps is None:
        shape = getattr(reference, "shape", None)
        if shape is None and isinstance(reference, (list, tuple)):
            shape = (len(reference),)
        if shape:
            return int(shape[1] if len(shape) == 3 else shape[0])
    return None  # left to the argument checks


def check_run(what: str, samples: int | None, *, n: int, m: int, p: int, l: int = 0, horizon: int = 0,
              extra: int = 0, members: int = 1) -> None:
    """:func:`check_memory` of ``members`` runs of ``samples`` samples (:func:`run_bytes`); ``None`` skips."""
    if samples is not None:
        size = f"{members} x {samples}" if members > 1 else f"{samples}"
        check_memory(f"{what}: {size} samples", members * run_bytes(samples, n=n, m=m, p=p, l=l,
                                                                    horizon=horizon, extra=extra),
                     advice=RUN_ADVICE)
