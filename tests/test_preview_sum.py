"""The preview sums of the vectorized kernel: numpy's correlation, the same sums as scipy.signal's."""

from __future__ import annotations

import subprocess
import sys

import numpy as np
import pytest
import scipy.signal as ssig

from previewctl.simulation.kernels.linear import preview_sum


@pytest.mark.parametrize(("steps", "h"), [(1, 0), (50, 7), (2000, 320)])
def test_direct_preview_sum_equals_scipy_correlate(steps: int, h: int) -> None:
    # reference: the route used before, scipy.signal.correlate(method="direct") per channel pair,
    # whose 1-D direct path is numpy's correlate: the sums agree bit for bit
    rng = np.random.default_rng(h)
    gains, padded = rng.standard_normal((h + 1, 2, 3)), rng.standard_normal((steps + h, 3))
    gains[:, 1, 2] = 0.0  # a zero channel pair is skipped
    want = np.zeros((steps, 2))
    for a in range(2):
        for b in range(3):
            if np.any(gains[:, a, b] != 0.0):
                want[:, a] += ssig.correlate(padded[:, b], gains[:, a, b], mode="valid", method="direct")
    np.testing.assert_array_equal(preview_sum(gains, padded, steps), want)
    # the FFT route ("auto", the walking generator's) agrees to round-off of the largest term
    np.testing.assert_allclose(preview_sum(gains, padded, steps, "auto"), want, rtol=0,
                               atol=1e-12 * np.abs(want).max())


def test_simulate_does_not_import_scipy_signal() -> None:
    # scipy.signal costs 0.3 s to import (seconds on a loaded machine): a plain simulate needs none
    code = ("import sys, numpy as np, previewctl as pc\n"
            "servo = pc.models.servomechanism()\n"
            "pc.simulate(servo, pc.design_preview(servo, Q=20, R=1, horizon=7), np.ones(100))\n"
            "print('scipy.signal' in sys.modules)\n")
    proc = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=300)
    assert proc.returncode == 0, proc.stderr
    assert proc.stdout.strip() == "False"
