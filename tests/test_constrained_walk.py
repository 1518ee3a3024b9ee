"""Walking with the ZMP constrained to the support region (previewctl.walking.constrained).

Reference: the plan's own support polygons (``WalkResult.margin``, the signed distance of the ZMP to
the polygon of each phase, ``walking.support``), not the boxes the controller was given.
"""

from __future__ import annotations

import numpy as np
import pytest

from previewctl import walking
from previewctl.walking import Footstep, FootstepPlan, StepTiming, generate_constrained_walk

KW = {"zc": 0.8, "dt": 0.02, "preview": 1.2}


@pytest.mark.parametrize("dv", [0.05, 0.15])
def test_push_recovery_keeps_the_zmp_in_the_support_polygon(dv: float) -> None:
    # a lateral CoM velocity impulse mid-walk: the unconstrained preview law's ZMP leaves the support
    # polygon, the constrained one stays inside it at every sample (capture point 0.15 / omega = 4.3 cm,
    # inside the foot's 7 cm half-width)
    plan = walking.straight_walk(4)
    push = (plan.duration / 2, (0.0, dv))
    held = generate_constrained_walk(plan, **KW, push=push)
    free = generate_constrained_walk(plan, **KW, push=push, constrained=False)
    out = free.margin < 0
    assert np.count_nonzero(out) > 0
    assert np.all(held.margin[out] >= -1e-8) and held.min_margin >= -1e-8
    assert np.all(held.status == 0) and held.n_active.max() > 0
    # the box moved with the reference: the footprint's extent (0.24 x 0.14 m) around it
    assert held.half_width.tolist() == [0.12, 0.07]
    assert np.all(np.abs(held.zmp - held.zmp_ref) <= held.half_width + 1e-8)


def test_without_a_push_the_constrained_walk_is_the_preview_walk() -> None:
    # nothing binds in a nominal walk: the same ZMP as the unconstrained law from rest
    plan = walking.straight_walk(3)
    held = generate_constrained_walk(plan, **KW)
    free = generate_constrained_walk(plan, **KW, constrained=False)
    ref = walking.generate_walk(plan, **KW, start="rest")
    assert np.max(np.abs(held.zmp - free.zmp)) <= 1e-9 and np.max(held.n_active) == 0
    assert np.max(np.abs(free.zmp - ref.zmp)) <= 1e-9


def test_rotated_feet_use_the_inscribed_square() -> None:
    steps = [Footstep(0.0, 0.1, "left", 0.0), Footstep(0.0, -0.1, "right", 0.0),
             Footstep(0.25, 0.12, "left", 0.3), Footstep(0.45, -0.05, "right", 0.5),
             Footstep(0.55, 0.18, "left", 0.6)]
    plan = FootstepPlan(steps, timing=StepTiming(single=0.7, double=0.2, initial=1.0, final=1.0))
    held = generate_constrained_walk(plan, **KW, push=(2.5, (0.08, -0.08)))
    assert np.allclose(held.half_width, 0.14 / (2 * np.sqrt(2)))
    assert held.min_margin >= -1e-8 and np.all(held.status == 0)


def test_bad_push_and_margin() -> None:
    plan = walking.straight_walk(2)
    with pytest.raises(ValueError, match="push must be"):
        generate_constrained_walk(plan, **KW, push=(1.0, 0.1))
    with pytest.raises(ValueError, match="push must be at a time"):
        generate_constrained_walk(plan, **KW, push=(1e3, (0.0, 0.1)))
    with pytest.raises(ValueError, match="margin must be in"):
        generate_constrained_walk(plan, **KW, margin=0.1)
