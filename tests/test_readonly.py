"""Frozen results hold read-only copies (one helper: previewctl._validation.readonly)."""

from __future__ import annotations

import numpy as np
import pytest

import previewctl as pc
from previewctl._validation import frozen_in_place, readonly, readonly_or_none


def test_readonly_copies_and_freezes() -> None:
    a = np.arange(3)
    ro = readonly(a)
    assert ro.dtype == float and not ro.flags.writeable
    a[0] = 7
    assert ro[0] == 0.0
    assert readonly(np.array([1j]), dtype=None).dtype == complex
    assert readonly_or_none(None) is None
    with pytest.raises(ValueError, match="read-only"):
        ro[0] = 1.0


def test_frozen_in_place_hands_over_owned_arrays_and_copies_the_rest() -> None:
    owned = np.zeros(4)
    assert frozen_in_place(owned) is owned and not owned.flags.writeable  # no copy: O(h) gains
    with pytest.raises(ValueError, match="read-only"):
        owned[0] = 1.0  # a later write through the old name fails loudly, never changes a result
    base = np.zeros((2, 3))
    view = frozen_in_place(base[0])  # a view: copied, its base stays writable
    assert view.base is None and not view.flags.writeable and base.flags.writeable
    ints = np.arange(3)
    assert frozen_in_place(ints).dtype == float and ints.flags.writeable


def test_the_controllers_long_arrays_are_read_only(servo: pc.DiscreteSystem) -> None:
    for gamma in (None, 27.36):
        ctrl = pc.design_preview(servo, Q=20, R=1, horizon=400, gamma=gamma)
        for arr in (ctrl.Kd, ctrl.P_cross, ctrl.K_slots):
            assert not arr.flags.writeable


def test_frozen_results_keep_their_types(servo: pc.DiscreteSystem) -> None:
    ctrl = pc.design_preview(servo, Q=20, R=1, horizon=3, gamma=27.36)
    assert np.iscomplexobj(ctrl.closed_loop_poles)
    for arr in (ctrl.Kx, ctrl.Kd, ctrl.P, ctrl.closed_loop_poles, ctrl.W, servo.A):
        assert not arr.flags.writeable
    assert pc.design_preview(servo, Q=20, R=1, horizon=3, form="plain").Ki is None
