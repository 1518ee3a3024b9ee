"""design_apc's defaults never make things worse (issue 9, item 2).

On the servo and mismatches where the fixed design is stable, for any Gamma from 1e-4 to 1e6, the
default APC (normalized law, tracking model, preview gains, projection "auto" at 2 % of the preview
gains' size) is never more than 5 % worse than the fixed controller in sum |e| and never diverges.
The expected values are the fixed design's own runs on the same plants and signals (an independent
computation: the fixed law, no adaptation), not stored outputs.
"""

from __future__ import annotations

import numpy as np
import pytest

import previewctl as pc

DESIGN = {"Q": 20, "R": 1, "horizon": 7, "gamma": 27.36}
R_SQUARE = ((np.arange(4000) // 100) % 2).astype(float)  # the square wave 0/1, period 200

PLANTS = {
    "nominal": {},
    "stiffness x1.5": {"stiffness": 1.25 * 1.5},
    "load inertia x0.7": {"inertia_load": 0.7},
    "input gain x0.7": {"input_gain": -0.7},
    "input gain x1.5": {"input_gain": -1.5},
    "all three x0.7": {"stiffness": 1.25 * 0.7, "inertia_load": 0.7, "input_gain": -0.7},
}


def total_error(plant: pc.DiscreteSystem, ctrl: object, **kw: object) -> tuple[float, pc.SimulationResult]:
    res = pc.simulate(plant, ctrl, R_SQUARE, on_divergence="flag", **kw)
    return float(np.abs(res.e).sum()), res


@pytest.mark.parametrize("name", list(PLANTS))
def test_the_default_apc_is_never_noticeably_worse_than_fixed(name: str) -> None:
    servo = pc.models.servomechanism()
    plant = pc.models.servomechanism(**PLANTS[name])
    fixed, fixed_run = total_error(plant, pc.design_preview(servo, **DESIGN))
    # the premise: the fixed design is stable on this plant (its loop's spectral radius, known in advance)
    assert fixed_run.closed_loop_radius is not None and fixed_run.closed_loop_radius < 1
    for Gamma in (1e-4, 1.0, 1e6):
        apc = pc.design_apc(servo, **DESIGN, Gamma=Gamma)
        err, res = total_error(plant, apc)
        assert not res.diverged
        assert err <= 1.05 * fixed, (name, Gamma, err / fixed)
        # the preview gains never leave the ball of 2 % of their nominal size
        D = apc.block(res.gains - apc.K0, "r")
        K0a = apc.block(apc.K0, "r")
        assert np.linalg.norm(D, axis=(1, 2)).max() <= 0.02 * np.linalg.norm(K0a) * (1 + 1e-9)


def test_with_measurement_noise() -> None:
    servo = pc.models.servomechanism()
    noise = pc.NoiseSpec(std=0.01, seed=1)
    fixed, _ = total_error(servo, pc.design_preview(servo, **DESIGN), noise=noise)
    for Gamma in (1e-2, 1e4):
        err, res = total_error(servo, pc.design_apc(servo, **DESIGN, Gamma=Gamma), noise=noise)
        assert not res.diverged and err <= 1.05 * fixed


def test_the_previous_default_was_the_problem() -> None:
    # the ball of the gains' own size (projection_fraction=1, the earlier default, still what the
    # reproduction uses) is 2.3x worse than fixed on the nominal plant: the reason for the change
    servo = pc.models.servomechanism()
    fixed, _ = total_error(servo, pc.design_preview(servo, **DESIGN))
    err, _ = total_error(servo, pc.design_apc(servo, **DESIGN, Gamma=1.0, projection_fraction=1.0))
    assert err > 2.0 * fixed


def test_bad_projection_fraction() -> None:
    servo = pc.models.servomechanism()
    for bad in (0.0, -1.0, float("nan"), "big", True):
        with pytest.raises(ValueError, match="projection_fraction must be a positive"):
            pc.design_apc(servo, **DESIGN, Gamma=1.0, projection_fraction=bad)  # type: ignore[arg-type]
