"""Silent wrong: step figures of something that is not a step (issue 24).

``step_metrics`` used to return MATLAB's figures for any record without a word: a ramp, a second
reference step inside the record, or a record cut while the response still moves (36.6 %
overshoot reported below where 12.4 % is visible, because the last sample, in motion, was taken
as the steady state). It now warns with :class:`previewctl.errors.NotAStepWarning` and the
reason; a real step keeps MATLAB's conventions and gives no warning (the suite turns the
warning into an error, so every test that does not assert it checks that).
"""

from __future__ import annotations

import numpy as np
import pytest

import previewctl as pc
from previewctl.errors import NotAStepWarning


@pytest.fixture(scope="module")
def up_and_down() -> pc.SimulationResult:
    """The servo under H-infinity preview (h = 7): a unit step at t = 5 s, back to 0 at t = 15 s."""
    servo = pc.models.servomechanism()
    ctrl = pc.design_preview(servo, Q=20, R=1, horizon=7, gamma=27.36)
    return pc.simulate(servo, ctrl, np.r_[np.zeros(25), np.ones(50), np.zeros(75)])


def test_silent_wrong_a_ramp_reference_is_not_a_step() -> None:
    t = np.arange(100) * 0.1
    with pytest.warns(NotAStepWarning, match=r"reference is not one step: .* changes again at t = 0\.2 "
                                             r"\(99 changes of value in all, as a ramp"):
        pc.step_metrics(t, t - 0.1, reference=t)


def test_silent_wrong_a_ramp_response_without_reference_has_not_settled() -> None:
    t = np.arange(100) * 0.1
    with pytest.warns(NotAStepWarning, match=r"has not settled by the end of the record: .* only from "
                                             r"t = 9\.8 to 9\.9, 1 % of the record"):
        pc.step_metrics(t, t)


def test_silent_wrong_a_second_reference_step_in_the_record(up_and_down: pc.SimulationResult) -> None:
    res = up_and_down
    with pytest.warns(NotAStepWarning, match=r"after its step at t = 5 it changes again at t = 15 "
                                             r"\(a second step\).*end the record before t = 15"):
        pc.step_metrics(res.t, res.y[:, 0], reference=res.r[:, 0])


def test_silent_wrong_a_record_cut_after_the_preview_started_towards_the_next_change(
        up_and_down: pc.SimulationResult) -> None:
    res = up_and_down
    # the record up to t = 14.8 s, just before the reference falls at 15 s: the preview controller
    # (h = 7 samples = 1.4 s) has already started down, so the last sample is no steady state
    seen = pc.step_metrics(res.t[:70], res.y[:70, 0], reference=res.r[:70, 0])  # t <= 13.8 s: settled
    with pytest.warns(NotAStepWarning, match=r"has not settled .* only at its last sample, t = 14\.8"):
        cut = pc.step_metrics(res.t[:75], res.y[:75, 0], reference=res.r[:75, 0])
    # the overshoot against the moving last sample is three times the visible one
    assert cut.overshoot_pct > 2.5 * seen.overshoot_pct
    # the visible one is the figure against the commanded final value, with no warning
    against_target = pc.step_metrics(res.t[:75], res.y[:75, 0], reference=res.r[:75, 0], final_value=1.0)
    assert against_target.overshoot_pct == pytest.approx(seen.overshoot_pct, rel=0.05)


def test_silent_wrong_a_record_cut_before_the_response_settles() -> None:
    t = np.linspace(0.0, 1.5, 151)  # a first-order lag at 78 % of its final value
    with pytest.warns(NotAStepWarning, match=r"has not settled .* only from t = 1\.44 to 1\.5, 4 % of the record"):
        pc.step_metrics(t, 1.0 - np.exp(-t))
    # a rise to 1 at t = 1, then flat: in the 2 % band from t = 0.99 (0.98 is on its edge, outside
    # by round-off); a record to 1.02 s spends 2.9 % of itself there (not settled), one to 1.06 s
    # 6.6 % (settled, no warning)
    t = np.linspace(0.0, 1.02, 103)
    with pytest.warns(NotAStepWarning, match=r"only from t = 0\.99 to 1\.02, 2\.9 % of the record"):
        pc.step_metrics(t, np.minimum(t, 1.0))
    t = np.linspace(0.0, 1.06, 107)
    assert pc.step_metrics(t, np.minimum(t, 1.0)).settling_time == pytest.approx(0.98, abs=0.01)


def test_each_channel_is_named() -> None:
    t = np.linspace(0.0, 20.0, 201)
    settled, moving = 1.0 - np.exp(-t), 0.1 * t
    with pytest.warns(NotAStepWarning, match=r"^step_metrics: channel 1: the response has not settled") as seen:
        pc.step_metrics(t, np.column_stack([settled, moving]))
    assert "channel 0" not in str(seen[0].message)


@pytest.mark.filterwarnings("error::previewctl.errors.NotAStepWarning")
def test_real_steps_keep_matlabs_conventions_without_a_warning(up_and_down: pc.SimulationResult) -> None:
    # a first-order lag on a long record (closed form: rise ln 9, settling ln 50) and the servo's step
    t = np.linspace(0.0, 20.0, 20001)
    m = pc.step_metrics(t, 1.0 - np.exp(-t))
    assert m.rise_time == pytest.approx(np.log(9.0), abs=1e-3)
    assert m.settling_time == pytest.approx(np.log(50.0), abs=2e-3)
    res = up_and_down
    m = pc.step_metrics(res.t[:70], res.y[:70, 0], reference=res.r[:70, 0])
    assert m.overshoot_pct == pytest.approx(12.4, abs=0.05)  # README / Table 1: 12.2 at the same design
    # a constant reference (disturbance rejection) and a negative step are steps too
    pc.step_metrics(t, np.exp(-t) - 1.0, reference=np.full(t.size, -1.0))


def test_the_clis_metrics_carry_the_reason_as_a_note(up_and_down: pc.SimulationResult) -> None:
    # metrics.json (config.design.channel_metrics): the figures of a response still moving, with the
    # reason as the channel's note, and no warning on the terminal; a settled step has no note
    from previewctl.config.design import channel_metrics

    res = up_and_down
    cut = channel_metrics(res.t[:75], res.y[:75, 0], res.r[:75, 0])
    assert "has not settled" in cut["note"] and cut["overshoot_pct"] > 30.0
    assert "note" not in channel_metrics(res.t[:70], res.y[:70, 0], res.r[:70, 0])
