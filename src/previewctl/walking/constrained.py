"""Walking with the ZMP constrained to the support region: :func:`generate_constrained_walk`.

The cart-table model of each axis (:func:`~previewctl.walking.cart_table`) has the ZMP as its
output, so a support region is an output limit of a constrained preview design
(:func:`previewctl.constrained.design_constrained_preview`). The region of each axis is the
footprint's extent around the plan's ZMP reference, a box that moves with the reference:

.. math::

    r_a(t) - w_a \\le p_a(t) \\le r_a(t) + w_a, \\qquad
    (w_x, w_y) = (\\ell / 2, w / 2) - \\text{margin},

inside the support polygon at every sample: the reference lies on the segment between the
supporting feet's centres, and the convex hull of two translates of a convex set ``K`` is the
segment plus ``K`` (``conv(K + a, K + b) = [a, b] + K``), so ``K`` centred anywhere on the segment
is inside the double-support polygon. With a rotated foot (``yaw != 0``) ``K`` is the square
inscribed in the footprint's inscribed circle, ``w_x = w_y = width / (2 sqrt 2)`` (conservative,
the same for every heading). A push (a CoM velocity impulse) can be absorbed inside the box
only while the capture point ``xi = c + c_dot / omega`` can be held in it (``docs/constrained.md``
section 7); past that the ZMP limits give way (flagged) or the step raises, as the design says.

Examples
--------
>>> from previewctl import walking
>>> from previewctl.walking import generate_constrained_walk
>>> kw = dict(zc=0.8, dt=0.01, preview=0.8, push=(1.5, (0.0, 0.1)))
>>> held = generate_constrained_walk(walking.straight_walk(3), **kw)
>>> free = generate_constrained_walk(walking.straight_walk(3), **kw, constrained=False)
>>> bool(held.min_margin >= -1e-9), bool(free.min_margin < -0.1), int(held.status.max())
(True, True, 0)
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

import numpy as np

from .._limits import check_memory, walk_bytes
from .._validation import FloatArray, readonly
from ..constrained import ConstrainedPreviewRuntime, Constraints, design_constrained_preview
from ..runtime import IncrementalPreviewRuntime
from .cart_table import GRAVITY, cart_table, check_height, check_sampling
from .generator import WalkResult, _as_plan, preview_horizon, trajectory_fields

__all__ = ["ConstrainedWalkResult", "generate_constrained_walk"]


@dataclass(frozen=True, eq=False, repr=False)
class ConstrainedWalkResult(WalkResult):
    """A walk generated under ZMP limits (:func:`generate_constrained_walk`).

    Attributes
    ----------
    half_width : ndarray, (2,)
        The box's half-sizes ``(w_x, w_y)`` around the reference, in m.
    status : ndarray, (N, 2)
        Each step's status per axis (0 optimal, 1 softened, 2 iteration cap, 3 infeasible; all 0 for
        ``constrained=False``).
    n_active : ndarray, (N, 2)
        Active limits per step and axis.
    constrained : bool
        ``False``: the unconstrained preview law from rest under the same plan and push.
    """

    half_width: FloatArray
    status: FloatArray
    n_active: FloatArray
    constrained: bool


def _push(push: Any, duration: float) -> tuple[float, FloatArray] | None:
    if push is None:
        return None
    try:
        when, dv = float(push[0]), np.asarray(push[1], dtype=float).reshape(2)
    except (TypeError, ValueError, IndexError):
        raise ValueError(f"push must be (time in s, (dvx, dvy) in m/s), got {push!r}") from None
    if not (math.isfinite(when) and 0.0 <= when <= duration and np.all(np.isfinite(dv))):
        raise ValueError(
            f"push must be at a time in [0, {duration:g}] s with a finite velocity, got {push!r}"
        )
    return when, dv


def generate_constrained_walk(
    footsteps: Any,
    *,
    zc: float,
    dt: float = 0.005,
    preview: float = 1.6,
    Q: float = 1.0,
    R: float = 1e-6,
    g: float = GRAVITY,
    margin: float = 0.0,
    push: Any = None,
    soft: bool = False,
    constrained: bool = True,
) -> ConstrainedWalkResult:
    """Generate a walk whose ZMP is held inside the support region by constrained preview control.

    Parameters
    ----------
    footsteps : FootstepPlan or sequence of Footstep
        The plan (as :func:`~previewctl.walking.generate_walk`).
    zc, dt, preview, Q, R, g
        As :func:`~previewctl.walking.generate_walk` (the integral-form LQ servo of Kajita 2003).
    margin : float
        Safety distance from the box's edges, in m (the box is the footprint's extent less it).
    push : (float, (float, float)), optional
        ``(t, (dvx, dvy))``: a CoM velocity impulse at time ``t`` (s) of ``(dvx, dvy)`` m/s.
    soft : bool
        Soft ZMP limits (they give way at the exact-penalty price instead of making a step
        infeasible); hard by default, softened and flagged only when no input meets them.
    constrained : bool
        ``False`` runs the unconstrained preview law (from rest) under the same plan and push,
        for comparison.

    Returns
    -------
    ConstrainedWalkResult
        The walk (its ``margin`` is the signed distance of the ZMP to the support polygon), the
        box, and each step's status and active limits.

    Raises
    ------
    ValueError
        A bad plan, parameter or push; a margin that leaves no box.

    Examples
    --------
    >>> from previewctl import walking
    >>> w = walking.generate_constrained_walk(walking.straight_walk(2), zc=0.8, dt=0.02, preview=0.6)
    >>> w.half_width.tolist(), bool(w.min_margin >= -1e-9)
    ([0.12, 0.07], True)
    """
    plan = _as_plan(footsteps)
    z, gv = check_height(zc, g)
    T = check_sampling(dt)
    h = preview_horizon(preview, T)
    fp = plan.footprint
    if any(step.yaw != 0.0 for step in plan.footsteps):
        half = np.full(2, fp.width / (2.0 * math.sqrt(2.0)))
    else:
        half = np.array([fp.length / 2.0, fp.width / 2.0])
    try:
        mg = float(margin)
    except (TypeError, ValueError):
        raise ValueError(f"margin must be a distance in m, got {margin!r}") from None
    if not (math.isfinite(mg) and 0.0 <= mg < float(np.min(half))):
        raise ValueError(
            f"margin must be in [0, {float(np.min(half)):g}) m (the box's half-size), got {margin!r}"
        )
    half = half - mg
    model = cart_table(zc=z, dt=T, g=gv)
    N = math.floor(plan.duration / T + 1e-9) + 1
    check_memory(f"generate_constrained_walk: {N} samples", walk_bytes(N), advice="plan fewer steps")
    kick = _push(push, plan.duration)
    t = np.arange(N) * T
    ref = plan.zmp_reference(t)
    origin = ref[0].copy()
    rel = ref - origin
    ctrls = [
        design_constrained_preview(
            model,
            Q=Q,
            R=R,
            horizon=h,
            constraints=Constraints(
                model, y={"zmp": (rel[:, a] - half[a], rel[:, a] + half[a])}, soft=("y",) if soft else ()
            ),
        )
        for a in range(2)
    ]
    runtimes: list[Any] = [
        ConstrainedPreviewRuntime(c, initial="zero")
        if constrained
        else IncrementalPreviewRuntime(c.preview, initial="zero")
        for c in ctrls
    ]
    X = np.zeros((N, 3, 2))
    U = np.zeros((N, 2))
    status = np.zeros((N, 2))
    active = np.zeros((N, 2))
    x = np.zeros((3, 2))
    k_push = -1 if kick is None else round(kick[0] / T)
    for k in range(N):
        X[k] = x
        idx = np.minimum(np.arange(k, k + h + 1), N - 1)
        for a, rt in enumerate(runtimes):
            xa = np.ascontiguousarray(x[:, a])
            U[k, a] = rt.step(xa, model.C @ xa, np.ascontiguousarray(rel[idx, a : a + 1]))[0]
            if constrained:
                rec = rt.record()
                status[k, a], active[k, a] = rec["status"], rec["n_active"]
        x = model.A @ x + model.B @ U[k : k + 1]
        if k == k_push and kick is not None:
            x[1] += kick[1]
    return ConstrainedWalkResult(
        **trajectory_fields(plan, model, t, ref, origin, X, U),
        controller=ctrls[0].preview,
        zc=z,
        zc_true=z,
        g=gv,
        dt=T,
        start="rest",
        half_width=readonly(half),
        status=readonly(status),
        n_active=readonly(active),
        constrained=constrained,
    )
