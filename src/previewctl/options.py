"""Every enumerated option of previewctl, defined once, and the one check of them.

Each option is a :data:`typing.Literal` alias; its allowed values are read from
the alias with :func:`typing.get_args` (:func:`choices`), never typed twice.
:func:`check_option` is the only check of an option's value::

    >>> from previewctl.options import Form, check_option
    >>> check_option("form", "integral", Form)
    'integral'
    >>> check_option("form", "integrale", Form)
    Traceback (most recent call last):
    ...
    ValueError: form must be one of ('plain', 'integral'), got 'integrale' (did you mean 'integral'?)

This module is layer 0: it imports nothing from previewctl.
"""

from __future__ import annotations

import difflib
import warnings
from collections.abc import Sequence
from typing import Any, Literal, get_args

__all__ = [
    "Adapt",
    "AdaptiveKind",
    "Backend",
    "DesignName",
    "Discretization",
    "DisturbanceEntry",
    "ErrorModelName",
    "EstimatorForm",
    "Family",
    "Form",
    "GammaRule",
    "HelicopterDiscretization",
    "Implementation",
    "Initial",
    "IntegrateSource",
    "Law",
    "Method",
    "ModelName",
    "OnDivergence",
    "PhaseKind",
    "Reference",
    "Side",
    "Start",
    "Transfer",
    "Variant",
    "check_option",
    "choices",
    "close_match",
    "unknown",
]

# -- design (augmentation, design.preview, adaptive.design) ---------------------------
#: the augmentation: Takaba's delay line ("plain") or the error-system servo ("integral")
Form = Literal["plain", "integral"]
#: the route to the gains: plant-sized recursions or one Riccati solve of the augmented system
Method = Literal["structured", "augmented"]
#: sampling a continuous model (scipy.signal.cont2discrete's methods; "tustin" is "bilinear")
Discretization = Literal["zoh", "foh", "tustin", "bilinear", "euler", "backward_diff", "impulse"]

# -- estimation (estimator/) ------------------------------------------------------------
#: the Kalman filter's estimate: x(k|k) ("current", MATLAB's current estimator) or x(k|k-1) ("predictor",
#: MATLAB's delayed one)
EstimatorForm = Literal["current", "predictor"]
#: where the constant disturbance states of an offset-free estimator enter: the input (through B) or
#: the output
DisturbanceEntry = Literal["input", "output"]
#: what the integral form's error sum of an output-feedback controller adds up: the measured y(k), the
#: filter's output C x_hat, the filter's output plus the low-passed residual ("filtered"), or "auto" (the
#: estimate when the filter carries p disturbance states, filtered otherwise: docs/estimation.md section 5)
IntegrateSource = Literal["auto", "measurement", "estimate", "filtered"]

# -- adaptive control -------------------------------------------------------------------
#: the adaptation law: the paper's gradient law or the normalized one
Law = Literal["paper", "normalized"]
#: the adapted gains: the preview gains only, or all of them
Adapt = Literal["preview", "all"]
#: APC's error model: the ideal servo ("tracking") or the nominal preview closed loop
ErrorModelName = Literal["tracking", "nominal"]
#: the former name of :data:`ErrorModelName` (``design_apc(reference=...)`` in 0.1), kept as an alias
Reference = ErrorModelName
#: the adaptive designs of a configuration
AdaptiveKind = Literal["apc", "mrac", "self_tuning"]
#: what the self-tuning controller does when gamma is infeasible for an estimate
GammaRule = Literal["margin", "keep"]

# -- run time and simulation ------------------------------------------------------------
#: the error sum of a positional runtime at reset: matched to the state, or zero
Initial = Literal["positional", "zero"]
#: the law in force: positional ``u = K zeta`` or incremental ``du = K dzeta``
Implementation = Literal["positional", "incremental"]
#: what :func:`~previewctl.simulate` does with a diverging run
OnDivergence = Literal["raise", "flag"]
#: the adaptive closed loop's kernel
Backend = Literal["auto", "numba", "numpy"]

# -- models -----------------------------------------------------------------------------
#: the helicopter's input matrix: the reading, and "-no-l" without the moment arm l (docs/models.md)
Variant = Literal[
    "printed", "equations", "physical", "swapped", "kyp-yaw", "kyp-pitch", "diagonal",
    "printed-no-l", "equations-no-l", "physical-no-l", "swapped-no-l", "kyp-yaw-no-l", "kyp-pitch-no-l",
    "diagonal-no-l",
]
#: the helicopter's continuous model to a discrete one: zero-order hold, forward Euler, or A, B taken
#: as they are (the appendix's readings, docs/models.md)
HelicopterDiscretization = Literal["zoh", "euler", "raw"]
#: the built-in models a configuration names (``[system] model = ...``)
ModelName = Literal["servo", "helicopter"]

# -- walking ----------------------------------------------------------------------------
Side = Literal["left", "right"]
#: the ZMP reference between two footprints in double support
Transfer = Literal["constant", "linear", "cubic"]
PhaseKind = Literal["standing", "double", "single"]
#: the walk's start: at rest, or the positional law from zero
Start = Literal["rest", "positional"]

# -- experiments ------------------------------------------------------------------------
#: the families of plant mismatch of the adaptation study
Family = Literal["stiffness", "inertia", "input_gain", "disturbance"]
#: the designs the adaptation study compares
DesignName = Literal["preview", "lq", "mrac", "apc", "apc_nominal"]


def choices(alias: Any) -> tuple[str, ...]:
    """The allowed values of an option alias, in the order it lists them."""
    values = get_args(alias)
    if not values or not all(isinstance(v, str) for v in values):
        raise TypeError(f"not an option alias (a Literal of strings): {alias!r}")
    return values


def close_match(value: Any, allowed: Sequence[str]) -> str | None:
    """The allowed value closest to ``value`` (:func:`difflib.get_close_matches`), or ``None``."""
    if not isinstance(value, str):
        return None
    found = difflib.get_close_matches(value, allowed, n=1)
    return found[0] if found else None


def unknown(prefix: str, name: str, allowed: Sequence[str], *, brackets: bool = False) -> str:
    """``unknown <prefix><name>``, with the closest allowed name; ``brackets`` for tables: ``[name]``.

    >>> unknown("key design.", "horizn", ("form", "horizon"))
    'unknown key design.horizn (did you mean horizon?)'
    """
    def show(n: str) -> str:
        return f"[{n}]" if brackets else n

    close = close_match(name, allowed)
    return f"unknown {prefix}{show(name)}" + (f" (did you mean {show(close)}?)" if close else "")


def check_option(name: str, value: object, alias: Any) -> str:
    """Return ``value`` if it is one of the values of ``alias``, else raise a ``ValueError``.

    The message names the option, lists the allowed values and gives the
    closest one when there is one:
    ``form must be one of ('plain', 'integral'), got 'integrale' (did you mean 'integral'?)``.
    """
    allowed = choices(alias)
    if isinstance(value, str) and value in allowed:
        return value
    close = close_match(value, allowed)
    hint = f" (did you mean {close!r}?)" if close else ""
    raise ValueError(f"{name} must be one of {allowed}, got {value!r}{hint}")


def renamed_keyword(function: str, old: str, new: str, old_value: Any, new_value: Any, default: Any,
                    why: str = "") -> Any:
    """The value of keyword ``new`` of ``function``, given under its former name ``old`` or not.

    ``old_value`` is ``None`` when the former name was not used: ``new_value``
    is returned. Otherwise a :class:`DeprecationWarning` (pointing at the
    caller of ``function``) and ``old_value``; both names with different
    values (``new_value`` not its ``default``) are a :class:`ValueError`.
    """
    if old_value is None:
        return new_value
    message = f"{function}({old}=...) is now {function}({new}=...){why}"
    warnings.warn(message, DeprecationWarning, stacklevel=3)
    if new_value != default and new_value != old_value:
        raise ValueError(f"{function} got {new}={new_value!r} and its former name {old}={old_value!r}; "
                         f"give {new} only")
    return old_value

# -- constrained preview control (previewctl.constrained) -------------------------------
#: the kinds of limit that may be soft (input and rate limits are always hard)
SoftKind = Literal["y", "x"]
#: what the constrained controller does when its hard limits admit no input at a step
OnInfeasible = Literal["soften", "raise"]
