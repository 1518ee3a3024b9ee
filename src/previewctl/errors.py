"""Exceptions raised by previewctl.

Every exception is a :class:`ValueError` subclass so that callers who only
know the standard library can still catch bad input, while callers who care
can tell a malformed matrix from a design that does not exist.
"""

from __future__ import annotations

__all__ = [
    "BindingLimitWarning",
    "ConfigError",
    "ConstraintError",
    "DesignError",
    "EstimatorDesignError",
    "InfeasibleConstraintsError",
    "InfeasibleGammaError",
    "NotAStepWarning",
    "PreviewStartWarning",
    "ShapeError",
    "SizeLimitError",
]


class ConfigError(ValueError):
    """A configuration (a TOML file of the CLI) that cannot be used; the message names the table and key.

    One class for every configuration (``previewctl design``/``simulate`` and
    ``previewctl walk``), importable as ``previewctl.config.ConfigError`` too;
    the CLI exits with code 2 on it.
    """


class ShapeError(ValueError):
    """A matrix has the wrong shape, or holds NaN or infinite entries.

    The message names the matrix and gives the expected and the actual shape.
    """


class DesignError(ValueError):
    """The requested controller does not exist or cannot be computed.

    Raised when an assumption of the design fails (H1 stabilizability, H2 the
    unit-circle rank condition, no plant zero at z = 1 for the integral
    form), when a Riccati equation has no stabilizing solution, or when the
    resulting closed loop is unstable. The message says which condition
    failed and what to try.
    """


class EstimatorDesignError(DesignError):
    """The requested state estimator (a steady-state Kalman filter) does not exist.

    Raised when ``(C, A)`` is not detectable (an unstable or marginal mode the
    outputs do not see), when a mode on the unit circle has no process noise
    (the filter's Riccati equation then has no stabilizing solution), when the
    Riccati solution fails its residual or stability check, or when the
    disturbance states of an offset-free model cannot be told apart from the
    plant's state. The message says which condition failed and what to try.
    """


class ConstraintError(ValueError):
    """Limits of a constrained preview design that cannot be used (:class:`previewctl.Constraints`).

    An unknown channel name, a bound that is NaN or inverted (lower above
    upper), a signal of the wrong shape; the message names the limit.
    """


class InfeasibleConstraintsError(DesignError):
    """The hard limits of a constrained preview controller admit no input at this step.

    Raised by the runtime with ``on_infeasible="raise"`` (the default
    ``"soften"`` gives way on the hard output and state limits instead, at the
    documented penalty, and flags the step). What to try: make the output or
    state limits soft (``Constraints(..., soft=("y", "x"))``), widen them, or
    start from a state inside them.

    Attributes
    ----------
    step : int
        The sample ``k`` of the run at which no input met the limits.
    limit : str
        The limit that could not be met (``"y zmp at stage 3"``).
    """

    def __init__(self, message: str, *, step: int, limit: str) -> None:
        super().__init__(message)
        self.step = step
        self.limit = limit


class InfeasibleGammaError(DesignError):
    """The H-infinity level ``gamma`` is below the achievable level.

    Attributes
    ----------
    gamma : float
        The level that was asked for.
    minimal_gamma : float or None
        The smallest feasible level found by bisection, when it could be
        computed while raising; otherwise ``None`` and the message says to
        call :func:`previewctl.minimal_gamma`.
    reason : str
        Which existence condition of eq (8)-(9) failed.
    """

    def __init__(
        self, message: str, *, gamma: float, reason: str, minimal_gamma: float | None = None
    ) -> None:
        super().__init__(message)
        self.gamma = gamma
        self.reason = reason
        self.minimal_gamma = minimal_gamma


class SizeLimitError(ValueError, MemoryError):
    """A call would need more memory than the documented limit (docs/reliability.md).

    Raised before anything is allocated; the message gives the size asked
    for, the estimated memory, the limit and what to do (a shorter run, the
    structured method). The limit is the environment variable
    ``PREVIEWCTL_MEMORY_LIMIT`` (default 2 GiB; ``"none"`` for no limit).
    Also a :class:`MemoryError`, so code that handles running out of memory
    handles this too.
    """


class PreviewStartWarning(UserWarning):
    """The reference (or previewed disturbance) moves inside the first preview window of a run
    that starts the positional law from zero: ``u(0)`` then acts as if the whole window had just
    jumped from zero (a jolt). ``simulate(..., start="rest")`` starts from rest instead."""


class BindingLimitWarning(UserWarning):
    """A linear view of a constrained preview controller (``to_control()``, ``closed_loop()``) was asked
    for, and one of its limits binds at rest (``x = 0``, ``u = 0``, ``r = 0``): the linear system is the
    controller only where no limit binds, and the rest point is not such a place at every sample (a
    limit that excludes zero, or a moving window that leaves it). The message names the limit and the
    first such sample."""


class NotAStepWarning(UserWarning):
    """:func:`previewctl.step_metrics` was given something that is not one settled step.

    The reference changes more than once (a ramp, a staircase, a second step in the record), or
    the response is still moving at the end of the record, where its last sample, the default
    steady state, is no steady state (a record cut before the response settles, or after a
    preview controller has started towards the next reference change). The figures are still
    MATLAB's ``stepinfo`` definitions applied to the data, but they do not describe a step
    response; the message says which case and what to pass instead.
    """
