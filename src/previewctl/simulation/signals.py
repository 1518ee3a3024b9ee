"""The exogenous signals of a run: reference, disturbances, noise, limits; their checks.

Every input check of :func:`~previewctl.simulation.simulate` and
:func:`~previewctl.simulation.simulate_batch` on signals lives here, away from
the loops (scipy's ``_are_validate_args`` habit). Each error is a
``ValueError`` naming the argument with the expected and the actual shape.
Only :class:`NoiseSpec` is public; the rest is used by the sibling modules.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass
from typing import Any

import numpy as np

from .._validation import FloatArray

__all__ = ["NoiseSpec"]


@dataclass(frozen=True)
class NoiseSpec:
    """White Gaussian noise with standard deviation ``std`` and a seed.

    ``sample(N, c)`` is ``np.random.default_rng(seed).standard_normal((N, c)) * std``;
    in :func:`~previewctl.simulation.simulate_batch` the draw is
    ``standard_normal((size, N, c)) * std``, one slice per member.

    Parameters
    ----------
    std : float or array_like (c,)
        Standard deviation, one for all channels or one per channel.
    seed : int or None
        Seed of :func:`numpy.random.default_rng`; ``None`` draws fresh
        entropy (not reproducible). Two specs with the same seed draw the
        same stream: give ``noise`` and ``state_noise`` different seeds.
    """

    std: Any
    seed: int | None

    def __post_init__(self) -> None:
        seed = self.seed
        if seed is not None and (isinstance(seed, (bool, np.bool_))
                                 or not isinstance(seed, (int, np.integer)) or seed < 0):
            raise ValueError(f"NoiseSpec.seed must be a non-negative integer or None, got {seed!r}")

    def sample(self, rows: int, cols: int, name: str = "noise", *, members: int | None = None) -> FloatArray:
        """Draw ``(rows, cols)`` samples, or ``(members, rows, cols)`` when ``members`` is given."""
        std = np.asarray(self.std, dtype=float)
        if std.ndim > 1 or (std.ndim == 1 and std.shape != (cols,)):
            raise ValueError(f"{name}.std must be a scalar or have shape ({cols},), got {std.shape}")
        if not np.all(np.isfinite(std)) or np.any(std < 0.0):
            raise ValueError(f"{name}.std must be finite and non-negative, got {self.std!r}")
        rng = np.random.default_rng(self.seed)
        shape = (rows, cols) if members is None else (members, rows, cols)
        return rng.standard_normal(shape) * std


#: the keywords of every simulate variant that carry exogenous inputs, in their documented order
SIGNAL_KEYWORDS: tuple[str, ...] = (
    "steps", "x0", "disturbance", "noise", "state_noise", "input_disturbance", "state_disturbance",
    "u_min", "u_max",
)


@dataclass(frozen=True)
class Exogenous:
    """The exogenous inputs of a run as the user gave them (unchecked): one bundle for every
    simulate variant (:func:`~previewctl.simulation.simulate`,
    :func:`~previewctl.simulation.simulate_batch`,
    :func:`~previewctl.adaptive.simulate_adaptive_linear`).

    The fields are the keywords of :data:`SIGNAL_KEYWORDS`, with the meaning of
    :func:`~previewctl.simulation.simulate`'s parameters; :func:`prepare` and
    :func:`prepare_batch` check and expand them.
    """

    steps: Any = None
    x0: Any = None
    disturbance: Any = None
    noise: Any = None
    state_noise: Any = None
    input_disturbance: Any = None
    state_disturbance: Any = None
    u_min: Any = None
    u_max: Any = None

    @classmethod
    def of(cls, arguments: Mapping[str, Any]) -> Exogenous:
        """The bundle of a simulate variant's arguments (e.g. its ``locals()``)."""
        return cls(**{k: arguments[k] for k in SIGNAL_KEYWORDS})


@dataclass(frozen=True)
class Signals:
    """The exogenous signals over ``N`` samples, checked and expanded (one run)."""

    steps: int
    x0: FloatArray  # (n,)
    r: FloatArray  # (N, p)
    r_pad: FloatArray  # (N + h, p), last value held
    d: FloatArray  # (N, l)
    d_pad: FloatArray  # (N + h, l)
    noise_y: FloatArray  # (N, p)
    noise_x: FloatArray  # (N, n)
    w_u: FloatArray  # (N, m)
    w_x: FloatArray  # (N, n)
    u_lo: FloatArray  # (m,)
    u_hi: FloatArray  # (m,)

    @property
    def saturated(self) -> bool:
        return saturated(self.u_lo, self.u_hi)


def saturated(lo: FloatArray, hi: FloatArray) -> bool:
    """Whether either actuator limit is finite."""
    return bool(np.any(np.isfinite(lo)) or np.any(np.isfinite(hi)))


def finite(name: str, arr: FloatArray) -> FloatArray:
    if not np.all(np.isfinite(arr)):
        raise ValueError(f"{name} has non-finite entries")
    return arr


def array(name: str, value: Any) -> FloatArray:
    if np.iscomplexobj(value):  # numpy would drop the imaginary parts with only a ComplexWarning
        raise ValueError(f"{name} must be real, got a complex array; pass its real part (np.real) "
                         "if the imaginary parts are round-off")
    try:
        return np.asarray(value, dtype=float)
    except (TypeError, ValueError) as exc:
        raise ValueError(f"{name} must be a real numeric array, got {type(value).__name__}") from exc


def as_rows(name: str, value: Any, cols: int) -> FloatArray:
    """A time series ``(N, cols)``; ``(N,)`` is accepted when ``cols == 1``."""
    arr = array(name, value)
    if arr.ndim == 1 and cols == 1:
        arr = arr[:, None]
    if arr.ndim != 2 or arr.shape[1] != cols or arr.shape[0] == 0:
        one = " or (N,)" if cols == 1 else ""
        raise ValueError(f"{name} must have shape (N, {cols}){one} with N >= 1, got {arr.shape}")
    return finite(name, arr)


def hold(arr: FloatArray, total: int) -> FloatArray:
    """First ``total`` rows (axis -2) of ``arr``, its last row held past its end."""
    rows = arr.shape[-2]
    if rows >= total:
        return arr[..., :total, :].copy()
    tail = np.repeat(arr[..., -1:, :], total - rows, axis=-2)
    return np.concatenate([arr, tail], axis=-2)


def held(name: str, value: Any, cols: int, total: int) -> FloatArray:
    """First ``total`` rows of a series, its last row held past its end."""
    return hold(as_rows(name, value, cols), total)


def series(name: str, value: Any, steps: int, cols: int) -> FloatArray:
    """Noise: None (zeros), a NoiseSpec, or an array with at least ``steps`` rows."""
    if value is None:
        return np.zeros((steps, cols))
    if isinstance(value, NoiseSpec):
        return value.sample(steps, cols, name)
    arr = as_rows(name, value, cols)
    if arr.shape[0] < steps:
        raise ValueError(f"{name} must have at least steps = {steps} rows, got {arr.shape[0]}")
    return arr[:steps].copy()


def constant_or_series(name: str, value: Any, steps: int, cols: int) -> FloatArray:
    """None, a scalar or ``(cols,)`` held constant, or a series ``(>= steps, cols)``."""
    if value is None:
        return np.zeros((steps, cols))
    arr = array(name, value)
    if arr.ndim == 0 or arr.shape == (cols,):
        return np.tile(finite(name, np.broadcast_to(arr, (cols,))), (steps, 1))
    if arr.ndim != 2:
        raise ValueError(
            f"{name} must be a scalar, a constant of shape ({cols},) or a series "
            f"of shape (N, {cols}), got {arr.shape}"
        )
    return series(name, arr, steps, cols)


def limits(u_min: Any, u_max: Any, m: int) -> tuple[FloatArray, FloatArray]:
    """Actuator limits ``(lo, hi)`` of shape ``(m,)``; ``None`` is unbounded."""
    lo = _limit("u_min", u_min, m, -np.inf)
    hi = _limit("u_max", u_max, m, np.inf)
    if np.any(lo > hi):
        raise ValueError(f"u_min must not exceed u_max, got u_min={lo} and u_max={hi}")
    return lo, hi


def _limit(name: str, value: Any, m: int, default: float) -> FloatArray:
    if value is None:
        return np.full(m, default)
    arr = array(name, value)
    if arr.ndim > 1 or (arr.ndim == 1 and arr.shape != (m,)):
        raise ValueError(f"{name} must be a scalar or have shape ({m},), got {arr.shape}")
    if np.any(np.isnan(arr)):
        raise ValueError(f"{name} has NaN entries")
    return np.broadcast_to(arr, (m,)).copy()


def check_steps(steps: Any, default: int) -> int:
    if steps is None:
        return default
    if isinstance(steps, bool) or not isinstance(steps, (int, np.integer)) or steps < 1:
        raise ValueError(f"steps must be a positive integer, got {steps!r}")
    return int(steps)


#: ``divergence_bound="auto"``: a run diverges when ``max |x|`` exceeds this many times the size
#: of what drives it (:func:`signal_scale`)
AUTO_BOUND_FACTOR = 1e8


def check_bound(divergence_bound: Any) -> float | None:
    """The absolute bound on ``max |x|``, or ``None`` for ``"auto"`` (resolved by :func:`resolve_bound`)."""
    if isinstance(divergence_bound, str):
        if divergence_bound == "auto":
            return None
        raise ValueError(f'divergence_bound must be "auto" or a positive number, got {divergence_bound!r}')
    if isinstance(divergence_bound, bool):
        raise ValueError(f'divergence_bound must be "auto" or a positive number, got {divergence_bound!r}')
    try:
        bound = float(divergence_bound)
    except (TypeError, ValueError):
        raise ValueError(
            f'divergence_bound must be "auto" or a positive number, got {divergence_bound!r}'
        ) from None
    if not bound > 0.0:
        raise ValueError(f'divergence_bound must be "auto" or a positive number, got {divergence_bound!r}')
    return bound


def signal_scale(*arrays: FloatArray | None) -> float:
    """The largest magnitude among the exogenous signals and the initial state; 1 when all are zero.

    What a stable loop's state can reach is proportional to it (linear
    plants), whatever the units, so a bound relative to it does not depend
    on them.
    """
    big = max((float(np.max(np.abs(a))) for a in arrays if a is not None and a.size), default=0.0)
    return big if big > 0.0 and math.isfinite(big) else 1.0


def resolve_bound(bound: float | None, sig: Signals | BatchSignals) -> float:
    """``bound``, or for ``"auto"`` :data:`AUTO_BOUND_FACTOR` times the run's :func:`signal_scale`."""
    if bound is not None:
        return bound
    return AUTO_BOUND_FACTOR * signal_scale(
        sig.x0, sig.r_pad, sig.d_pad, sig.noise_y, sig.noise_x, sig.w_u, sig.w_x
    )


def prepare(sizes: tuple[int, int, int, int], horizon: int, reference: Any, exo: Exogenous) -> Signals:
    """Check and expand the signals of one run; ``sizes = (n, m, p, l)``."""
    n, m, p, l = sizes
    r_given = as_rows("reference", reference, p)
    N = check_steps(exo.steps, r_given.shape[0])
    r_pad = hold(r_given, N + horizon)
    if exo.disturbance is not None and l == 0:
        raise ValueError("disturbance was given but the plant has no disturbance input (l = 0)")
    d_src = np.zeros((1, l)) if exo.disturbance is None else exo.disturbance
    d_pad = held("disturbance", d_src, l, N + horizon)
    x0 = np.zeros(n) if exo.x0 is None else array("x0", exo.x0)
    if x0.shape != (n,):
        raise ValueError(f"x0 must have shape ({n},), got {x0.shape}")
    lo, hi = limits(exo.u_min, exo.u_max, m)
    return Signals(
        steps=N,
        x0=finite("x0", x0.copy()),
        r=r_pad[:N],
        r_pad=r_pad,
        d=d_pad[:N],
        d_pad=d_pad,
        noise_y=series("noise", exo.noise, N, p),
        noise_x=series("state_noise", exo.state_noise, N, n),
        w_u=constant_or_series("input_disturbance", exo.input_disturbance, N, m),
        w_x=constant_or_series("state_disturbance", exo.state_disturbance, N, n),
        u_lo=lo,
        u_hi=hi,
    )


# -- the signals of a batch: shared (as above) or one per member (a leading axis) --------
@dataclass(frozen=True)
class BatchSignals:
    """The signals of ``size`` runs; the leading axis is 1 (shared) or ``size``; ``None`` is zero."""

    steps: int
    x0: FloatArray  # (., n)
    r_pad: FloatArray  # (., N + h, p)
    d_pad: FloatArray | None  # (., N + h, l)
    noise_y: FloatArray | None  # (., N, p)
    noise_x: FloatArray | None  # (., N, n)
    w_u: FloatArray | None  # (., N, m)
    w_x: FloatArray | None  # (., N, n)
    u_lo: FloatArray  # (m,)
    u_hi: FloatArray  # (m,)

    @property
    def r(self) -> FloatArray:
        return self.r_pad[:, : self.steps]

    @property
    def d(self) -> FloatArray | None:
        return None if self.d_pad is None else self.d_pad[:, : self.steps]

    def member(self, i: int, sizes: tuple[int, int, int, int]) -> Signals:
        """The signals of member ``i`` alone, as :func:`prepare` would give them."""
        n, m, p, l = sizes
        N, total = self.steps, self.r_pad.shape[1]

        def pick(a: FloatArray | None, rows: int, cols: int) -> FloatArray:
            return np.zeros((rows, cols)) if a is None else a[i if a.shape[0] > 1 else 0]

        d_pad = pick(self.d_pad, total, l)
        return Signals(
            steps=N,
            x0=self.x0[i if self.x0.shape[0] > 1 else 0],
            r=pick(self.r_pad, total, p)[:N],
            r_pad=pick(self.r_pad, total, p),
            d=d_pad[:N],
            d_pad=d_pad,
            noise_y=pick(self.noise_y, N, p),
            noise_x=pick(self.noise_x, N, n),
            w_u=pick(self.w_u, N, m),
            w_x=pick(self.w_x, N, n),
            u_lo=self.u_lo,
            u_hi=self.u_hi,
        )


def _members(name: str, arr: FloatArray, size: int, cols: int) -> FloatArray:
    if arr.shape[0] != size or arr.shape[2] != cols or arr.shape[1] == 0:
        raise ValueError(
            f"{name} per member must have shape ({size}, N, {cols}) with N >= 1, got {arr.shape}"
        )
    return finite(name, arr)


def _batch_rows(name: str, value: Any, size: int, cols: int) -> FloatArray:
    """A shared series ``(1, N, cols)`` or one per member ``(size, N, cols)``."""
    arr = array(name, value)
    if arr.ndim == 3:
        return _members(name, arr, size, cols)
    return as_rows(name, arr, cols)[None]


def _batch_series(name: str, value: Any, size: int, steps: int, cols: int) -> FloatArray | None:
    if value is None:
        return None
    if isinstance(value, NoiseSpec):
        return value.sample(steps, cols, name, members=size)
    arr = array(name, value)
    if arr.ndim != 3:
        return series(name, arr, steps, cols)[None]
    arr = _members(name, arr, size, cols)
    if arr.shape[1] < steps:
        raise ValueError(f"{name} must have at least steps = {steps} rows per member, got {arr.shape[1]}")
    return arr[:, :steps].copy()


def _batch_constant_or_series(name: str, value: Any, size: int, steps: int, cols: int) -> FloatArray | None:
    if value is None:
        return None
    arr = array(name, value)
    if arr.ndim == 3:
        return _batch_series(name, arr, size, steps, cols)
    return constant_or_series(name, arr, steps, cols)[None]


def prepare_batch(
    size: int, sizes: tuple[int, int, int, int], horizon: int, reference: Any, exo: Exogenous
) -> BatchSignals:
    """Check and expand the signals of a batch; each may be shared or given per member."""
    n, m, p, l = sizes
    r_given = _batch_rows("reference", reference, size, p)
    N = check_steps(exo.steps, r_given.shape[1])
    d_pad = None
    if exo.disturbance is not None:
        if l == 0:
            raise ValueError("disturbance was given but the plants have no disturbance input (l = 0)")
        d_pad = hold(_batch_rows("disturbance", exo.disturbance, size, l), N + horizon)
    x0 = np.zeros((1, n)) if exo.x0 is None else array("x0", exo.x0)
    if x0.shape == (n,):
        x0 = x0[None]
    if x0.shape not in ((1, n), (size, n)):
        raise ValueError(f"x0 must have shape ({n},) or ({size}, {n}), got {x0.shape}")
    lo, hi = limits(exo.u_min, exo.u_max, m)
    return BatchSignals(
        steps=N,
        x0=finite("x0", x0.copy()),
        r_pad=hold(r_given, N + horizon),
        d_pad=d_pad,
        noise_y=_batch_series("noise", exo.noise, size, N, p),
        noise_x=_batch_series("state_noise", exo.state_noise, size, N, n),
        w_u=_batch_constant_or_series("input_disturbance", exo.input_disturbance, size, N, m),
        w_x=_batch_constant_or_series("state_disturbance", exo.state_disturbance, size, N, n),
        u_lo=lo,
        u_hi=hi,
    )
