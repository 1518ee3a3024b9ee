r"""Footstep plans and the ZMP reference they define.

A plan is a list of footsteps on alternating sides and a timing. The first
two footsteps are the *initial stance* (the robot stands on both feet), every
further footstep is a step, and the last two footsteps are the *final stance*.
Footstep ``j >= 2`` is taken by the foot standing on footstep ``j - 2``, while
the robot is supported by footstep ``j - 1``. The timeline is

========================  ============================  =========================================
phase                     feet on the floor             ZMP reference
========================  ============================  =========================================
standing (``initial``)    0 and 1                       midpoint of 0 and 1
double support (``j``)    ``j-2`` and ``j-1``           transfer from where it was to ``j-1``
single support (``j``)    ``j-1`` (``j-2`` swings)      centre of ``j-1``
double support (last)     ``N-2`` and ``N-1``           transfer from ``N-2`` to their midpoint
standing (``final``)      ``N-2`` and ``N-1``           midpoint of ``N-2`` and ``N-1``
========================  ============================  =========================================

so the first and the last steps are the half-steps that start from and end
on both feet. In double support the reference moves between its end points
:math:`a` and :math:`b` along

.. math::

    p_{ref}(t) = a + \sigma(s)\,(b - a), \qquad s = \frac{t - t_0}{t_1 - t_0},

with :math:`\sigma(s) = [s \ge 1/2]` (``"constant"``: a piecewise-constant
reference that jumps in the middle of the double support, as in Kajita et al.
2003), :math:`\sigma(s) = s` (``"linear"``) or :math:`\sigma(s) = 3s^2 - 2s^3`
(``"cubic"``: continuous velocity, zero at both ends).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from .._validation import FloatArray
from ..options import PhaseKind, Side, Transfer, check_option, choices
from .support import convex_hull, rectangle, rectangles_overlap, signed_distance

__all__ = [
    "SIDES",
    "TRANSFERS",
    "Footprint",
    "Footstep",
    "FootstepPlan",
    "Side",
    "StepTiming",
    "SupportPhase",
    "Transfer",
    "straight_walk",
]

SIDES: tuple[str, ...] = choices(Side)
TRANSFERS: tuple[str, ...] = choices(Transfer)


# -- validation helpers -------------------------------------------------------
def _number(name: str, value: Any) -> float:
    if isinstance(value, bool):
        raise ValueError(f"{name} must be a number, got {value!r}")
    try:
        v = float(value)
    except (TypeError, ValueError):
        raise ValueError(f"{name} must be a number, got {value!r}") from None
    if not math.isfinite(v):
        raise ValueError(f"{name} must be finite, got {value!r}")
    return v


def _duration(name: str, value: Any, *, allow_zero: bool) -> float:
    v = _number(name, value)
    if v < 0.0 or (v == 0.0 and not allow_zero):
        need = "non-negative" if allow_zero else "positive"
        raise ValueError(f"{name} must be a {need} duration in s, got {value!r}")
    return v


def _length(name: str, value: Any) -> float:
    v = _number(name, value)
    if v <= 0.0:
        raise ValueError(f"{name} must be a positive length in m, got {value!r}")
    return v


def _side(name: str, value: Any) -> str:
    return str(check_option(name, value, Side))


def _check_footsteps(steps: Any, footprint: Footprint) -> tuple[Footstep, ...]:
    """A tuple of at least three footsteps on alternating sides whose neighbours do not overlap."""
    try:
        out = tuple(steps)
    except TypeError:
        raise ValueError(f"footsteps must be a sequence of Footstep, got {type(steps).__name__}") from None
    for i, f in enumerate(out):
        if not isinstance(f, Footstep):
            raise ValueError(f"footsteps[{i}] must be a Footstep, got {type(f).__name__}")
    if len(out) < 3:
        raise ValueError(
            f"a plan needs at least 3 footsteps (the two feet of the initial stance and one step), "
            f"got {len(out)}"
        )
    for i in range(1, len(out)):
        if out[i].side == out[i - 1].side:
            raise ValueError(
                f"footsteps[{i}] is a {out[i].side!r} footstep after a {out[i - 1].side!r} one: "
                "the sides must alternate"
            )
    for i in range(1, len(out)):
        a, b = out[i - 1].corners(footprint), out[i].corners(footprint)
        if rectangles_overlap(a, b, tol=1e-9 * max(footprint.length, footprint.width)):
            raise ValueError(
                f"the footprints of footsteps[{i - 1}] at ({out[i - 1].x:g}, {out[i - 1].y:g}) and "
                f"footsteps[{i}] at ({out[i].x:g}, {out[i].y:g}) overlap "
                f"(footprint {footprint.length:g} x {footprint.width:g} m): both are on the floor together"
            )
    return out


def _check_transfer(transfer: Any) -> str:
    return str(check_option("transfer", transfer, Transfer))


# -- the plan's parts ---------------------------------------------------------
@dataclass(frozen=True)
class Footprint:
    """The rectangular sole of a foot, centred on the footstep position.

    Parameters
    ----------
    length : float
        Along the foot's heading, in m.
    width : float
        Across it, in m.
    """

    length: float = 0.24
    width: float = 0.14

    def __post_init__(self) -> None:
        object.__setattr__(self, "length", _length("Footprint.length", self.length))
        object.__setattr__(self, "width", _length("Footprint.width", self.width))


@dataclass(frozen=True)
class Footstep:
    """Where a foot is placed: the centre of its footprint and its heading.

    Parameters
    ----------
    x, y : float
        Position of the footprint's centre on the floor, in m; the ZMP
        reference of a single-support phase on this foot.
    side : {"left", "right"}
    yaw : float
        Heading of the foot in rad (0: along x).
    """

    x: float
    y: float
    side: Side
    yaw: float = 0.0

    def __post_init__(self) -> None:
        object.__setattr__(self, "x", _number("Footstep.x", self.x))
        object.__setattr__(self, "y", _number("Footstep.y", self.y))
        object.__setattr__(self, "side", _side("Footstep.side", self.side))
        object.__setattr__(self, "yaw", _number("Footstep.yaw", self.yaw))

    @property
    def position(self) -> FloatArray:
        """``[x, y]``."""
        return np.array([self.x, self.y])

    def corners(self, footprint: Footprint) -> FloatArray:
        """The footprint's corners (4, 2), counter-clockwise."""
        return rectangle(self.x, self.y, self.yaw, footprint.length, footprint.width)


@dataclass(frozen=True)
class StepTiming:
    """Durations of the phases of a walk, in s.

    Parameters
    ----------
    single : float
        Single support (one foot on the floor, the other swinging); > 0.
    double : float
        Double support between two single supports, and before the first and
        after the last; the ZMP reference moves to the next foot during it; >= 0.
    initial : float
        Standing on both feet before the first double support; >= 0.
    final : float
        Standing on both feet at the end, for the CoM to come to rest; >= 0.
    """

    single: float = 0.8
    double: float = 0.2
    initial: float = 1.0
    final: float = 1.5

    def __post_init__(self) -> None:
        object.__setattr__(self, "single", _duration("StepTiming.single", self.single, allow_zero=False))
        for name in ("double", "initial", "final"):
            value = _duration(f"StepTiming.{name}", getattr(self, name), allow_zero=True)
            object.__setattr__(self, name, value)


@dataclass(frozen=True, eq=False)
class SupportPhase:
    """One phase of the timeline of a :class:`FootstepPlan`.

    Attributes
    ----------
    kind : {"standing", "double", "single"}
    start, end : float
        The phase covers ``start <= t < end`` (s).
    feet : tuple of int
        Indices of the footsteps on the floor.
    swing : tuple of int or None
        In single support, ``(from, to)``: the footstep the swing foot leaves
        and the one it lands on.
    zmp_start, zmp_end : ndarray, (2,)
        The ZMP reference at the start and at the end of the phase.
    polygon : ndarray, (K, 2)
        The support polygon, counter-clockwise (the convex hull of the
        footprints of ``feet``).
    """

    kind: PhaseKind
    start: float
    end: float
    feet: tuple[int, ...]
    swing: tuple[int, int] | None
    zmp_start: FloatArray
    zmp_end: FloatArray
    polygon: FloatArray

    @property
    def duration(self) -> float:
        return self.end - self.start


def _groups(idx: FloatArray, count: int) -> list[tuple[int, FloatArray]]:
    """``(i, positions of idx == i)`` for each phase ``i`` that occurs in ``idx``."""
    order = np.argsort(idx, kind="stable")
    bounds = np.concatenate([[0], np.cumsum(np.bincount(idx, minlength=count))])
    return [(i, order[bounds[i] : bounds[i + 1]]) for i in range(count) if bounds[i + 1] > bounds[i]]


def _smooth(s: FloatArray, transfer: str) -> FloatArray:
    """The transfer shape sigma(s) of the module docstring, for s in [0, 1]."""
    if transfer == "constant":
        return (s >= 0.5).astype(float)
    if transfer == "linear":
        return s
    # sigma = 3 s^2 - 2 s^3: zero slope at both ends
    return s * s * (3.0 - 2.0 * s)


@dataclass(frozen=True, eq=False)
class FootstepPlan:
    """A footstep plan: footsteps, timing, footprint and the ZMP transfer.

    Parameters
    ----------
    footsteps : sequence of Footstep
        At least three, on alternating sides; ``footsteps[0]`` and
        ``footsteps[1]`` are the initial stance (``footsteps[0]`` is the foot
        that steps first), the last two the final stance. Footprints of
        consecutive footsteps (on the floor together) must not overlap.
    timing : StepTiming
    footprint : Footprint
    transfer : {"cubic", "linear", "constant"}
        Shape of the ZMP reference's move in double support (module docstring).

    Attributes
    ----------
    phases : tuple of SupportPhase
        The timeline of the module docstring; phases of zero length are omitted.
    duration : float
        End of the last phase, in s.

    Raises
    ------
    ValueError
        Fewer than three footsteps, sides that do not alternate, overlapping
        footprints, an unknown transfer; bad durations or sizes are rejected by
        :class:`StepTiming` and :class:`Footprint` themselves.

    Examples
    --------
    >>> from previewctl.walking import Footstep, FootstepPlan, StepTiming
    >>> plan = FootstepPlan([Footstep(0, 0.1, "left"), Footstep(0, -0.1, "right"),
    ...                      Footstep(0.3, 0.1, "left"), Footstep(0.3, -0.1, "right")],
    ...                     timing=StepTiming(single=0.8, double=0.2, initial=1.0, final=1.0))
    >>> [p.kind for p in plan.phases]
    ['standing', 'double', 'single', 'double', 'single', 'double', 'standing']
    >>> round(plan.duration, 9), plan.zmp_reference([0.0, 1.5, 4.5]).tolist()
    (4.2, [[0.0, 0.0], [0.0, -0.1], [0.3, 0.0]])
    """

    footsteps: tuple[Footstep, ...]
    timing: StepTiming = field(default_factory=StepTiming)
    footprint: Footprint = field(default_factory=Footprint)
    transfer: Transfer = "cubic"
    phases: tuple[SupportPhase, ...] = field(init=False, repr=False)

    def __post_init__(self) -> None:
        if not isinstance(self.timing, StepTiming):
            raise ValueError(f"timing must be a StepTiming, got {type(self.timing).__name__}")
        if not isinstance(self.footprint, Footprint):
            raise ValueError(f"footprint must be a Footprint, got {type(self.footprint).__name__}")
        object.__setattr__(self, "footsteps", _check_footsteps(self.footsteps, self.footprint))
        object.__setattr__(self, "transfer", _check_transfer(self.transfer))
        object.__setattr__(self, "phases", self._timeline())

    # -- construction of the timeline ---------------------------------------
    def _polygon(self, feet: tuple[int, ...]) -> FloatArray:
        corners = np.vstack([self.footsteps[i].corners(self.footprint) for i in feet])
        return convex_hull(corners)

    def _timeline(self) -> tuple[SupportPhase, ...]:
        steps, T = self.footsteps, self.timing
        pos = [f.position for f in steps]
        n = len(steps)
        phases: list[SupportPhase] = []
        t = 0.0

        def add(kind: PhaseKind, dur: float, feet: tuple[int, ...], a: FloatArray, b: FloatArray,
                swing: tuple[int, int] | None = None) -> None:
            nonlocal t
            if dur > 0.0:
                phases.append(SupportPhase(kind, t, t + dur, feet, swing, a, b, self._polygon(feet)))
            t += dur

        zmp = 0.5 * (pos[0] + pos[1])
        add("standing", T.initial, (0, 1), zmp, zmp)
        for j in range(2, n):
            # move the ZMP onto the support foot j-1, then swing foot j-2 to footstep j
            add("double", T.double, (j - 2, j - 1), zmp, pos[j - 1])
            zmp = pos[j - 1]
            add("single", T.single, (j - 1,), zmp, zmp, swing=(j - 2, j))
        end = 0.5 * (pos[n - 2] + pos[n - 1])
        add("double", T.double, (n - 2, n - 1), zmp, end)
        add("standing", T.final, (n - 2, n - 1), end, end)
        if not phases:  # pragma: no cover - single > 0 always leaves a phase
            raise ValueError("the plan has no phase of positive duration")
        return tuple(phases)

    # -- queries ---------------------------------------------------------------
    @property
    def duration(self) -> float:
        return self.phases[-1].end

    @property
    def final_midpoint(self) -> FloatArray:
        """Midpoint of the last two footsteps, where the CoM comes to rest."""
        return 0.5 * (self.footsteps[-2].position + self.footsteps[-1].position)

    def phase_index(self, t: Any) -> FloatArray:
        """Index into :attr:`phases` of each time in ``t`` (clipped to the first and last phase)."""
        tt = np.asarray(t, dtype=float).reshape(-1)
        starts = np.array([p.start for p in self.phases])
        # a time within round-off of a boundary belongs to the phase that starts there
        eps = 1e-9 * max(self.duration, 1.0)
        idx = np.searchsorted(starts, tt + eps, side="right") - 1
        return np.clip(idx, 0, len(self.phases) - 1)

    def zmp_reference(self, t: Any) -> FloatArray:
        """The ZMP reference (N, 2) at the times ``t`` (N,), in m; held after the end."""
        tt = np.asarray(t, dtype=float).reshape(-1)
        idx = self.phase_index(tt)
        out = np.empty((tt.size, 2))
        for i, sel in _groups(idx, len(self.phases)):
            ph = self.phases[i]
            if ph.kind == "double":
                s = np.clip((tt[sel] - ph.start) / ph.duration, 0.0, 1.0)
                sig = _smooth(s, self.transfer)
                out[sel] = ph.zmp_start + sig[:, None] * (ph.zmp_end - ph.zmp_start)
            else:
                out[sel] = ph.zmp_start
        return out

    def margin(self, points: Any, t: Any) -> FloatArray:
        """Signed distance (N,) of ``points`` (N, 2) to the support polygon at times ``t`` (N,).

        Positive inside, negative outside, in m (:func:`~previewctl.walking.support.signed_distance`).
        """
        P = np.asarray(points, dtype=float).reshape(-1, 2)
        idx = self.phase_index(t)
        if idx.size != P.shape[0]:
            raise ValueError(f"points has {P.shape[0]} rows but t has {idx.size} samples")
        out = np.empty(P.shape[0])
        for i, sel in _groups(idx, len(self.phases)):
            out[sel] = signed_distance(P[sel], self.phases[i].polygon)
        return out


def straight_walk(
    n_steps: int = 6,
    *,
    stride: float = 0.3,
    width: float = 0.2,
    first: Side = "right",
    timing: StepTiming | None = None,
    footprint: Footprint | None = None,
    transfer: Transfer = "cubic",
) -> FootstepPlan:
    """A straight walk along x from a stance on both feet at the origin.

    The feet start side by side at ``y = +-width/2``; steps ``1 .. n_steps-1``
    land ``stride`` apart (the first one a half-step, one stride ahead of the
    standing foot) and the last step brings the trailing foot beside the
    leading one, so the walk travels ``(n_steps - 1) * stride``.

    Parameters
    ----------
    n_steps : int
        Number of steps taken, >= 1.
    stride : float
        Distance along x between consecutive footsteps, in m (negative: walk backwards).
    width : float
        Lateral distance between the feet's centres, in m.
    first : {"right", "left"}
        The foot that steps first.
    timing, footprint, transfer
        As in :class:`FootstepPlan` (defaults ``StepTiming()``, ``Footprint()``).

    Returns
    -------
    FootstepPlan
        The two standing feet, then the ``n_steps`` steps.

    Raises
    ------
    ValueError
        ``n_steps`` not an integer >= 1, a ``stride``, ``width`` or ``first``
        that is not valid (naming it).

    Examples
    --------
    >>> from previewctl.walking import straight_walk
    >>> plan = straight_walk(4, stride=0.3, width=0.2)
    >>> [(f.x, f.y, f.side) for f in plan.footsteps]  # doctest: +NORMALIZE_WHITESPACE
    [(0.0, -0.1, 'right'), (0.0, 0.1, 'left'), (0.3, -0.1, 'right'), (0.6, 0.1, 'left'),
     (0.9, -0.1, 'right'), (0.9, 0.1, 'left')]
    """
    if isinstance(n_steps, bool) or not isinstance(n_steps, (int, np.integer)) or n_steps < 1:
        raise ValueError(f"n_steps must be an integer >= 1, got {n_steps!r}")
    s = _number("stride", stride)
    w = _length("width", width)
    side0 = _side("first", first)
    other = "left" if side0 == "right" else "right"
    sign = {"left": 1.0, "right": -1.0}
    sides = [side0, other]
    xs = [0.0, 0.0]
    for k in range(1, int(n_steps) + 1):
        sides.append(sides[-2])
        xs.append(xs[-1] if k == n_steps else k * s)
    steps = tuple(Footstep(x, sign[sd] * w / 2.0, sd) for x, sd in zip(xs, sides, strict=True))  # type: ignore[arg-type]
    return FootstepPlan(
        steps,
        timing=timing if timing is not None else StepTiming(),
        footprint=footprint if footprint is not None else Footprint(),
        transfer=transfer,
    )
