r"""Transient metrics of step responses: rise and settling time, overshoot, error integrals.

:func:`step_metrics` follows MATLAB's ``stepinfo`` (and python-control's
``step_info``) for the shape metrics, and adds the error integrals IAE, ISE
and ITAE, both as trapezoid-rule integrals over time and as per-sample sums
for discrete-time signals.

Conventions
-----------
Let :math:`y_0` be the initial value (``initial_value``, default 0, as in
MATLAB), :math:`y_\infty` the steady-state value (``final_value`` if given,
else the last sample of :math:`y`, as in MATLAB) and :math:`\Delta` the step
size, :math:`\Delta = y_\infty - y_0`. Every shape metric is computed on the
normalised response

.. math:: z(t) = \frac{y(t) - y_0}{\Delta},

which rises from 0 towards 1 for a positive *and* for a negative step, so
that a negative step's overshoot is positive when :math:`y` goes beyond the
final value (MATLAB's convention).

Times are measured from the step instant :math:`t_s`: :math:`t_s = t_0`
(the first sample) unless a ``reference`` is given, in which case
:math:`t_s` is the first sample at which the reference differs from its
initial value (MATLAB's convention for a step applied at the start of the
record, extended to a step applied later).
"""

from __future__ import annotations

import warnings
from dataclasses import dataclass
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

from .errors import NotAStepWarning, ShapeError

__all__ = ["StepMetrics", "step_metrics"]

FloatArray = NDArray[np.float64]
Metric = float | FloatArray

# A step smaller than this many ulps of the signal level counts as no step.
_ZERO_STEP_ULPS = 8.0
# A response whose last sample is the steady state has settled if it stays in the settling band
# around it over at least this fraction of the record after the step, and this many samples.
SETTLED_FRACTION = 0.05
SETTLED_SAMPLES = 2


@dataclass(frozen=True)
class StepMetrics:
    r"""Transient characteristics of a step response (see :func:`step_metrics`).

    For a response ``y`` of shape ``(N,)`` every attribute is a ``float``;
    for ``y`` of shape ``(N, p)`` every attribute is an array of shape
    ``(p,)``, one entry per output channel. Notation as in the module
    docstring: :math:`z = (y - y_0)/\Delta` is the normalised response,
    :math:`t_s` the step instant, :math:`\beta` the settling band
    (``settling_band``), :math:`(\ell, h)` the rise limits (``rise_limits``)
    and :math:`e` the tracking error.

    Attributes
    ----------
    rise_time : float or ndarray
        :math:`t_h - t_\ell`, where :math:`t_\lambda` is the first time
        :math:`z(t) \ge \lambda`, located by linear interpolation between
        the two samples that bracket the crossing (as MATLAB does). NaN if
        the response never reaches the upper limit :math:`h`.
    settling_time : float or ndarray
        :math:`t_\beta - t_s`, where :math:`t_\beta` is the last time
        :math:`|y(t) - y_\infty| > \beta\,|\Delta|`, i.e. the last exit from
        the band, located by linear interpolation between the last sample
        outside and the next one (inside). If no sample is outside,
        :math:`t_\beta = t_0`. NaN if the last sample is outside the band
        (the response never settles within the record), and NaN if the
        response never moves (every sample equal: there is no transient to
        settle). It can be negative only if the response enters the band
        for good before the reference steps (preview), and is then reported
        as is.
    settling_min : float or ndarray
        :math:`\min_{k \ge k_h} y_k`, the smallest sample once the response
        has risen, :math:`k_h` being the first sample with :math:`z_k \ge h`
        (MATLAB's definition; python-control also clips it at
        :math:`y_\infty`, this module does not). NaN if the response never
        rises.
    settling_max : float or ndarray
        :math:`\max_{k \ge k_h} y_k`, as ``settling_min``.
    overshoot_pct : float or ndarray
        :math:`100\,\max(0,\ \max_k z_k - z_\infty)`, with
        :math:`z_\infty = (y_\infty - y_0)/\Delta` (equal to 1 except when
        the step size is taken from the reference, see :func:`step_metrics`):
        the largest excursion beyond the final value, in percent of the
        step size :math:`|\Delta|`.
    undershoot_pct : float or ndarray
        :math:`100\,\max(0,\ -\min_k z_k)`: the largest excursion on the
        wrong side of the initial value, in percent of :math:`|\Delta|`.
    peak : float or ndarray
        :math:`\max_k |y_k|`, the peak absolute value of :math:`y` (MATLAB's
        definition; it is not measured from :math:`y_0`).
    peak_time : float or ndarray
        :math:`t_{k^*} - t_s` with :math:`k^*` the first sample at which
        the peak is attained (a sample time, not interpolated); NaN if the
        response never moves (every sample equal: there is no peak).
    steady_state : float or ndarray
        :math:`y_\infty`: ``final_value`` if given, else the last sample of
        :math:`y` (MATLAB). A reference does not change it.
    step_time : float or ndarray
        The step instant :math:`t_s` from which times are measured.
    step_size : float or ndarray
        The signed step size :math:`\Delta` used for the percentages, the
        rise levels and the settling band.
    iae : float or ndarray
        :math:`\int_{t_0}^{t_{N-1}} |e(t)|\,dt`, trapezoid rule on the
        samples of :math:`|e|`.
    ise : float or ndarray
        :math:`\int_{t_0}^{t_{N-1}} e(t)^2\,dt`, trapezoid rule.
    itae : float or ndarray
        :math:`\int_{t_0}^{t_{N-1}} |t - t_s|\,|e(t)|\,dt`, trapezoid rule;
        the weight is measured from the step instant (and is :math:`|t -
        t_s|` so that error before the step, e.g. a preview controller
        moving early, is weighted positively).
    iae_sum : float or ndarray
        :math:`\sum_{k=0}^{N-1} |e_k|` (no factor :math:`\delta t`).
    ise_sum : float or ndarray
        :math:`\sum_{k=0}^{N-1} e_k^2`.
    itae_sum : float or ndarray
        :math:`\sum_{k=0}^{N-1} |k - k_s|\,|e_k|`, with :math:`k_s` the
        index of the step instant. On a uniform grid of step
        :math:`\delta t` these are the rectangle-rule counterparts of the
        integrals: IAE :math:`\approx \delta t\,\mathrm{IAE_{sum}}`, ISE
        :math:`\approx \delta t\,\mathrm{ISE_{sum}}`, ITAE :math:`\approx
        \delta t^2\,\mathrm{ITAE_{sum}}`.
    """

    rise_time: Metric
    settling_time: Metric
    settling_min: Metric
    settling_max: Metric
    overshoot_pct: Metric
    undershoot_pct: Metric
    peak: Metric
    peak_time: Metric
    steady_state: Metric
    step_time: Metric
    step_size: Metric
    iae: Metric
    ise: Metric
    itae: Metric
    iae_sum: Metric
    ise_sum: Metric
    itae_sum: Metric


_FIELDS = tuple(StepMetrics.__dataclass_fields__)


def step_metrics(
    t: ArrayLike,
    y: ArrayLike,
    *,
    reference: ArrayLike | None = None,
    final_value: ArrayLike | None = None,
    initial_value: ArrayLike = 0.0,
    settling_band: float = 0.02,
    rise_limits: tuple[float, float] = (0.1, 0.9),
) -> StepMetrics:
    r"""Rise time, settling time, overshoot, peak and error integrals of a step response.

    The definitions are MATLAB's ``stepinfo`` (Control System Toolbox),
    which python-control's ``step_info`` also follows; they are written out
    in :class:`StepMetrics`. With :math:`y_0` = ``initial_value``,
    :math:`y_\infty` = ``final_value`` (default: the last sample of ``y``)
    and the step size :math:`\Delta = y_\infty - y_0`:

    * rise time: from :math:`y_0 + \ell\Delta` to :math:`y_0 + h\Delta`,
      :math:`(\ell, h)` = ``rise_limits``;
    * settling time: last exit from the band :math:`|y - y_\infty| \le
      \beta|\Delta|`, :math:`\beta` = ``settling_band``, measured from the
      step instant :math:`t_s` (the first sample, or the first change of the
      reference when one is given);
    * overshoot / undershoot: in percent of :math:`|\Delta|`, signed so
      that both are positive for a negative step too;
    * peak: :math:`\max |y|` and its time, also measured from :math:`t_s`.

    Crossing times (rise and settling) are linearly interpolated between
    samples, as MATLAB does; the peak and its time are sample values.

    Parameters
    ----------
    t : array_like, shape (N,)
        Sample times, finite and strictly increasing, ``N >= 2``.
    y : array_like, shape (N,) or (N, p)
        The response; a 2-D array holds one output channel per column.
    reference : array_like, optional
        The reference the response tracks: a scalar, shape ``(N,)`` (one
        signal shared by all channels), ``(N, 1)``, ``(N, p)``, or anything
        else that broadcasts to the shape of ``y``. When given, (a) the
        tracking error is :math:`e = r - y` and (b) times are measured
        from the step instant :math:`t_s`, the first sample at which the
        reference differs from its first sample (per channel); a constant
        reference gives :math:`t_s = t_0`. The steady state stays
        :math:`y_\infty` (MATLAB's choice); the target of the error
        integrals is the reference itself.
    final_value : float or array_like of shape (p,), optional
        Steady-state value :math:`y_\infty`; default the last sample of
        ``y`` (per channel).
    initial_value : float or array_like of shape (p,), optional
        Value :math:`y_0` before the step, default 0 (MATLAB's ``yinit``).
    settling_band : float, optional
        Half-width :math:`\beta \in (0, 1)` of the settling band as a
        fraction of :math:`|\Delta|`, default 0.02 (2 %).
    rise_limits : tuple of two floats, optional
        Fractions :math:`0 < \ell < h < 1` of the step, default (0.1, 0.9).

    Returns
    -------
    StepMetrics
        Floats for a 1-D ``y``; arrays of shape ``(p,)`` for a 2-D ``y``.
        Fields that do not exist for the data (a response that never rises
        to :math:`h`, or never settles in the record; the settling and
        peak times of a response that never moves) are NaN, as in MATLAB;
        all others are finite, except that an error integral or sum whose
        value exceeds the largest float (about 1.8e308, e.g. ISE of an
        error of 1e160) is ``inf``, computed without a spurious overflow
        on the way and without a warning.

    Raises
    ------
    ShapeError
        If ``t``, ``y``, ``reference``, ``final_value`` or
        ``initial_value`` has the wrong shape or a non-finite entry (a
        :class:`ValueError`).
    ValueError
        If ``t`` is not strictly increasing, ``settling_band`` or
        ``rise_limits`` is out of range, or a channel has zero step size
        (:math:`y_\infty = y_0`) and no reference with a non-zero step
        :math:`r_{N-1} - r_0` is given. With such a reference, that
        reference step is used as :math:`\Delta` for the channel (the
        response is then measured against the commanded step, and
        :math:`z_\infty = 0`).

    Warns
    -----
    NotAStepWarning
        If the input is not one settled step, with the reason: the
        ``reference`` changes more than once (a ramp, a staircase, a second
        step inside the record), or, when the steady state is the last
        sample (no ``final_value``), the response stays in the settling band
        around it over less than 5 % of the record after the step
        (:data:`SETTLED_FRACTION`) or fewer than 2 samples: it is still
        moving, as when the record is cut before the response settles or
        after a preview controller has started towards the next reference
        change. The figures are returned all the same (MATLAB's definitions
        applied to the data); a real step keeps MATLAB's conventions and
        gives no warning.

    Notes
    -----
    The tracking error is :math:`e_k = r_k - y_k` with a reference and
    :math:`e_k = y_\infty - y_k` without one. The integrals run over the
    whole record (the trapezoid rule on the samples), the sums over all
    samples; see :class:`StepMetrics` for the exact formulas, including the
    per-sample sums ``iae_sum``, ``ise_sum`` and ``itae_sum`` meant for
    discrete-time signals. The trapezoid rule joins the error samples by
    straight lines, so a reference that jumps between two samples is
    integrated as a ramp over that interval: a step of the reference at
    :math:`t_s > t_0` adds about :math:`\delta t\,|e(t_s)|/2` to IAE
    (:math:`\delta t\,e(t_s)^2/2` to ISE, and almost nothing to ITAE, whose
    weight vanishes there), :math:`\delta t` being the sampling interval,
    compared with the same response recorded from :math:`t_s`. The
    per-sample sums have no such ambiguity.

    All shape metrics are computed over the whole record too, so that a
    preview controller's motion before the step (which can be an
    undershoot) is seen; ``peak_time`` and ``settling_time`` are then
    negative if the peak, or the final entry into the band, comes before
    the reference steps.

    Examples
    --------
    A first-order lag :math:`1 - e^{-t}`: rise time :math:`\ln 9`, 2 %
    settling time :math:`\ln 50`, IAE :math:`\approx 1`.

    >>> import numpy as np
    >>> from previewctl.metrics import step_metrics
    >>> t = np.linspace(0.0, 20.0, 20001)
    >>> m = step_metrics(t, 1.0 - np.exp(-t), final_value=1.0)
    >>> round(m.rise_time, 4), round(m.settling_time, 4), round(m.iae, 4)
    (2.1972, 3.912, 1.0)
    >>> m.overshoot_pct
    0.0
    """
    tt = _check_time(t)
    yy, is_1d = _check_response(y, tt.size)
    n_ch = yy.shape[1]
    beta = _check_settling_band(settling_band)
    lo, hi = _check_rise_limits(rise_limits)
    y0 = _per_channel("initial_value", initial_value, n_ch)
    y_inf = yy[-1].copy() if final_value is None else _per_channel("final_value", final_value, n_ch)
    rr = None if reference is None else _check_reference(reference, yy.shape, is_1d)

    columns = [
        _channel(
            tt,
            yy[:, j],
            None if rr is None else rr[:, j],
            float(y0[j]),
            float(y_inf[j]),
            beta,
            lo,
            hi,
            j if not is_1d else None,
        )
        for j in range(n_ch)
    ]
    reasons = [
        why
        for j in range(n_ch)
        if (why := _not_a_step(tt, yy[:, j], None if rr is None else rr[:, j], columns[j]["step_size"],
                               float(y_inf[j]), beta, final_value is None, j if not is_1d else None))
    ]
    if reasons:
        warnings.warn("step_metrics: " + "; ".join(reasons), NotAStepWarning, stacklevel=2)
    values = {name: np.array([col[name] for col in columns]) for name in _FIELDS}
    if is_1d:
        return StepMetrics(**{name: float(v[0]) for name, v in values.items()})
    return StepMetrics(**values)


# ---------------------------------------------------------------------------
# one channel


def _channel(
    t: FloatArray,
    y: FloatArray,
    r: FloatArray | None,
    y0: float,
    y_inf: float,
    beta: float,
    lo: float,
    hi: float,
    channel: int | None,
) -> dict[str, float]:
    """All metrics of one channel, as a dict keyed by the StepMetrics fields."""
    k_s = _step_index(r)
    t_s = float(t[k_s])
    delta = _step_size(y0, y_inf, r, channel)
    z = (y - y0) / delta
    z_inf = (y_inf - y0) / delta

    t_lo, _ = _first_crossing(t, z, lo)
    t_hi, k_hi = _first_crossing(t, z, hi)
    risen = y[k_hi:] if k_hi is not None else None

    k_peak = int(np.argmax(np.abs(y)))
    # a response that never moves has no transient: no settling instant and no peak time
    still = _is_zero_step(float(np.ptp(y)), float(np.abs(y).max()))
    err = (r - y) if r is not None else (y_inf - y)
    abs_err = np.abs(err)
    e_max = float(abs_err.max())
    unit = abs_err / e_max if e_max > 0.0 else abs_err  # scaled: |e|^2 cannot overflow on the way
    with np.errstate(over="ignore"):
        ise = e_max * (e_max * _trapezoid(unit * unit, t))
        ise_sum = e_max * (e_max * float((unit * unit).sum()))
    return {
        "rise_time": t_hi - t_lo,
        "settling_time": np.nan if still else _settling_instant(t, np.abs(z - z_inf), beta) - t_s,
        "settling_min": float(risen.min()) if risen is not None else np.nan,
        "settling_max": float(risen.max()) if risen is not None else np.nan,
        "overshoot_pct": 100.0 * max(0.0, float(z.max()) - z_inf),
        "undershoot_pct": 100.0 * max(0.0, -float(z.min())),
        "peak": float(np.abs(y[k_peak])),
        "peak_time": np.nan if still else float(t[k_peak]) - t_s,
        "steady_state": y_inf,
        "step_time": t_s,
        "step_size": delta,
        "iae": e_max * _trapezoid(unit, t),
        "ise": ise,
        "itae": e_max * _trapezoid(np.abs(t - t_s) * unit, t),
        "iae_sum": e_max * float(unit.sum()),
        "ise_sum": ise_sum,
        "itae_sum": e_max * float((np.abs(np.arange(t.size) - k_s) * unit).sum()),
    }


def _not_a_step(t: FloatArray, y: FloatArray, r: FloatArray | None, delta: float, y_inf: float,
                beta: float, from_last: bool, channel: int | None) -> str | None:
    """Why one channel is not a settled step response (:class:`NotAStepWarning`), or ``None``.

    (a) The reference changes more than once: a ramp, a staircase, a second step. (b) With the
    last sample as the steady state (``from_last``), the response is in the settling band
    around it over less than :data:`SETTLED_FRACTION` of the record after the step, or fewer
    than :data:`SETTLED_SAMPLES` samples: it is still moving, and the last sample is no steady
    state (the overshoot is then relative to a sample in motion).
    """
    where = "" if channel is None else f"channel {channel}: "
    if r is not None:
        changes = np.flatnonzero(np.diff(r) != 0.0)
        if changes.size > 1:
            first, again = float(t[changes[0] + 1]), float(t[changes[1] + 1])
            kind = ("a second step" if changes.size == 2 else
                    f"{changes.size} changes of value in all, as a ramp or a staircase has")
            return (f"{where}the reference is not one step: after its step at t = {first:g} it changes "
                    f"again at t = {again:g} ({kind}); overshoot, rise, settling and peak are defined for "
                    f"one step: end the record before t = {again:g}, or read only the error integrals")
    if not from_last:
        return None
    outside = np.flatnonzero(np.abs(y - y_inf) > beta * abs(delta))
    if outside.size == 0:
        return None
    k_in = int(outside[-1]) + 1  # the first sample of the final stay in the band
    t_s = float(t[_step_index(r)])
    span = float(t[-1]) - (t_s if t_s < t[-1] else float(t[0]))
    stay = float(t[-1] - t[k_in])
    if t.size - k_in >= SETTLED_SAMPLES and stay >= SETTLED_FRACTION * span:
        return None
    when = (f"only at its last sample, t = {float(t[-1]):g}" if k_in == t.size - 1 else
            f"only from t = {float(t[k_in]):g} to {float(t[-1]):g}")
    return (f"{where}the response has not settled by the end of the record: it stays within the "
            f"{100 * beta:g} % band around its last sample (the steady state, as final_value is not "
            f"given) {when}, {100 * stay / span:.2g} % of "
            f"the record after the step (at least {100 * SETTLED_FRACTION:g} % and {SETTLED_SAMPLES} "
            "samples are needed), so the figures are relative to a sample in motion: record until the "
            "response settles (and end it before a next reference change, which a preview controller "
            "starts towards early), or give final_value")


def _step_index(r: FloatArray | None) -> int:
    """Index of the first sample where ``r`` differs from ``r[0]`` (0 if none or no r)."""
    if r is None:
        return 0
    changed = np.flatnonzero(r != r[0])
    return int(changed[0]) if changed.size else 0


def _is_zero_step(step: float, *levels: float) -> bool:
    scale = max((abs(v) for v in levels), default=0.0)
    return bool(abs(step) <= _ZERO_STEP_ULPS * np.finfo(float).eps * scale)


def _step_size(y0: float, y_inf: float, r: FloatArray | None, channel: int | None) -> float:
    """The step size Delta, falling back to the reference step when y_inf == y0."""
    delta = y_inf - y0
    if not _is_zero_step(delta, y0, y_inf):
        return delta
    where = "" if channel is None else f" in channel {channel}"
    if r is not None:
        ref_step = float(r[-1] - r[0])
        if not _is_zero_step(ref_step, float(r[0]), float(r[-1])):
            return ref_step
        raise ValueError(
            f"zero step size{where}: the steady state {y_inf!r} equals initial_value {y0!r} "
            f"and the reference does not step either (first and last value {float(r[0])!r}); "
            "step metrics are relative to the step size"
        )
    raise ValueError(
        f"zero step size{where}: the steady state {y_inf!r} (final_value, or the last "
        f"sample of y) equals initial_value {y0!r}; pass the correct final_value or "
        "initial_value, or a reference with a non-zero step"
    )


def _first_crossing(t: FloatArray, z: FloatArray, level: float) -> tuple[float, int | None]:
    """First time ``z >= level``, linearly interpolated, and the first index at or above.

    Returns ``(nan, None)`` if ``z`` never reaches ``level``.
    """
    above = np.flatnonzero(z >= level)
    if above.size == 0:
        return np.nan, None
    k = int(above[0])
    if k == 0:
        return float(t[0]), 0
    frac = (level - z[k - 1]) / (z[k] - z[k - 1])  # z[k-1] < level <= z[k]
    return float(t[k - 1] + frac * (t[k] - t[k - 1])), k


def _settling_instant(t: FloatArray, dist: FloatArray, beta: float) -> float:
    """Last time ``dist`` exits ``[0, beta]``, interpolated; ``t[0]`` if never out, NaN if out at the end."""
    outside = np.flatnonzero(dist > beta)
    if outside.size == 0:
        return float(t[0])
    k = int(outside[-1])
    if k == t.size - 1:
        return np.nan
    frac = (dist[k] - beta) / (dist[k] - dist[k + 1])  # dist[k] > beta >= dist[k+1]
    return float(t[k] + frac * (t[k + 1] - t[k]))


def _trapezoid(f: FloatArray, t: FloatArray) -> float:
    return float(np.sum(0.5 * (f[1:] + f[:-1]) * np.diff(t)))


# ---------------------------------------------------------------------------
# input checks


def _as_float_array(name: str, value: Any) -> FloatArray:
    if np.iscomplexobj(value):  # numpy would drop the imaginary parts with only a ComplexWarning
        raise ShapeError(f"{name} must be real, got a complex array; pass its real part (np.real) "
                         "if the imaginary parts are round-off")
    try:
        arr = np.array(value, dtype=float)
    except (TypeError, ValueError) as exc:
        raise ShapeError(f"{name} must be a real numeric array, got {type(value).__name__}") from exc
    bad = ~np.isfinite(arr)
    if bad.any():
        idx = tuple(int(i) for i in np.argwhere(bad)[0])
        raise ShapeError(f"{name} has a non-finite entry {float(arr[idx])} at index {idx}")
    return arr


def _check_time(t: Any) -> FloatArray:
    tt = _as_float_array("t", t)
    if tt.ndim != 1 or tt.size < 2:
        raise ShapeError(f"t must have shape (N,) with N >= 2, got shape {tt.shape}")
    steps = np.diff(tt)
    if (steps <= 0).any():
        k = int(np.flatnonzero(steps <= 0)[0])
        raise ValueError(
            f"t must be strictly increasing, got t[{k}] = {tt[k]!r} >= t[{k + 1}] = {tt[k + 1]!r}"
        )
    return tt


def _check_response(y: Any, n: int) -> tuple[FloatArray, bool]:
    """``y`` as an (N, p) array, and whether it was given 1-D."""
    yy = _as_float_array("y", y)
    if yy.ndim not in (1, 2) or yy.shape[0] != n or (yy.ndim == 2 and yy.shape[1] == 0):
        raise ShapeError(
            f"y must have shape (N,) or (N, p) with N = len(t) = {n} and p >= 1, got shape {yy.shape}"
        )
    return (yy[:, None], True) if yy.ndim == 1 else (yy, False)


def _check_reference(reference: Any, shape: tuple[int, ...], is_1d: bool) -> FloatArray:
    """The reference broadcast to the (N, p) shape of the response."""
    rr = _as_float_array("reference", reference)
    given = rr.shape
    n, p = shape
    if rr.ndim == 1 and rr.shape[0] == n:
        rr = rr[:, None]  # a signal over time (shared by all channels of y)
    try:
        return np.broadcast_to(rr, shape).astype(float)
    except ValueError:
        want = "a scalar or shape (N,)" if is_1d else "a scalar or shape (N,), (N, 1) or (N, p)"
        dims = f"N = {n}" if is_1d else f"N = {n}, p = {p}"
        raise ShapeError(
            f"reference must be {want} (broadcastable to y) with {dims}, got shape {given}"
        ) from None


def _per_channel(name: str, value: Any, p: int) -> FloatArray:
    arr = _as_float_array(name, value)
    if arr.size == 1:
        return np.full(p, float(arr.reshape(-1)[0]))
    if arr.shape != (p,):
        raise ShapeError(
            f"{name} must be a scalar or have shape ({p},) (one value per channel of y), "
            f"got shape {arr.shape}"
        )
    return arr


def _check_settling_band(value: Any) -> float:
    beta = _check_real("settling_band", value)
    if not 0.0 < beta < 1.0:
        raise ValueError(f"settling_band must lie in (0, 1), got {value!r}")
    return beta


def _check_rise_limits(value: Any) -> tuple[float, float]:
    arr = _as_float_array("rise_limits", value)
    if arr.shape != (2,):
        raise ShapeError(f"rise_limits must be a pair (lo, hi), shape (2,), got shape {arr.shape}")
    lo, hi = float(arr[0]), float(arr[1])
    if not 0.0 < lo < hi < 1.0:
        raise ValueError(f"rise_limits must satisfy 0 < lo < hi < 1, got {tuple(value)!r}")
    return lo, hi


def _check_real(name: str, value: Any) -> float:
    if isinstance(value, bool):
        raise ValueError(f"{name} must be a real number, got {value!r}")
    try:
        out = float(value)
    except (TypeError, ValueError) as exc:
        raise ValueError(f"{name} must be a real number, got {value!r}") from exc
    if not np.isfinite(out):
        raise ValueError(f"{name} must be finite, got {value!r}")
    return out
